//! The bugs that lost work or did the wrong thing (issue 24), each driven through the real
//! application by its labels and keys (egui_kittest, no GPU needed):
//! - closing the Label dialog on a fully labelled take keeps the capture, and a run that replaces
//!   a result (tracking after a capture) is undone back to it;
//! - shortcuts match their exact modifiers (Ctrl+Shift+Z redoes, Ctrl+Shift+R captures,
//!   Ctrl+Alt+R calibrates), every shortcut of the command table triggers exactly its command, and
//!   Ctrl+Z undoes while the confirm dialog is open;
//! - ten quick → presses in one frame step ten frames;
//! - one Reject refuses that match only: the marker is identified again in the later frames.

mod cli;
mod common;

use std::path::{Path, PathBuf};

use egui::{Key, Modifiers};
use egui_kittest::kittest::Queryable;
use egui_kittest::Harness;
use skelcap::gui::commands::Command;
use skelcap::gui::files::ScriptedDialogs;
use skelcap::gui::{SkelcapApp, StartOptions};

fn harness(
    take: &Path,
    segments: Vec<skelcap::gui::body::SegmentSpec>,
    open: Option<PathBuf>,
    autostart: bool,
) -> Harness<'static, SkelcapApp> {
    let take = take.to_path_buf();
    let dir = take.clone();
    Harness::builder().with_size(egui::vec2(1500.0, 950.0)).build_eframe(move |cc| {
        SkelcapApp::new(
            cc,
            StartOptions {
                take_dir: Some(take),
                body_segments: segments,
                model_markers: Vec::new(),
                dialogs: Box::new(ScriptedDialogs { open, save_dir: Some(dir), unavailable: None }),
                autostart_tracking: autostart,
            },
        )
    })
}

/// The fixture take, labelled and tracked.
fn tracked_fixture(dir: &Path) -> Harness<'static, SkelcapApp> {
    common::write_take(dir, true);
    let mut h = harness(dir, common::segments(), None, true);
    h.state_mut().wait_for_job();
    h.run();
    h.get_by_label("Frame 0: 13/13 identified, binocular");
    h
}

fn command_of_run(h: &Harness<'static, SkelcapApp>) -> (String, f64) {
    let run = h.state().session().unwrap().run.as_ref().unwrap();
    (run.report.command.clone(), run.report.identified_percent_overall)
}

#[test]
fn closing_the_label_dialog_keeps_the_capture_and_a_run_that_replaces_it_is_undone() {
    let root = tempfile::tempdir().unwrap();
    let (take, segments) = skelcap::gui::demo::demo_take(root.path()).unwrap();
    let subject = skelcap::gui::demo::demo_subject(root.path()).unwrap();
    let mut h = harness(&take, segments, None, false);
    h.state_mut().load_subject(&subject);
    h.state_mut().run_capture();
    h.state_mut().wait_for_job();
    h.run();
    let (command, captured) = command_of_run(&h);
    assert_eq!(command, "capture");
    assert!(captured > 95.0, "the demo capture identifies {captured:.1}%");

    // The demo's labels name every first-frame point: the dialog says so; Close changes nothing.
    h.get_by_label("Label markers…").click();
    h.run();
    h.get_by_label("Every first-frame point is labelled.");
    h.get_by_label("Close").click();
    h.run_steps(3);
    assert!(h.state().is_idle(), "closing the dialog started a job");
    assert_eq!(command_of_run(&h), ("capture".to_string(), captured), "closing the dialog replaced the capture");
    assert!(h.state().session().unwrap().run.as_ref().unwrap().skeleton.is_some(), "the fitted skeleton is gone");

    // Run tracking replaces the capture; Undo brings the capture back, Redo the tracking.
    h.get_by_label("Run tracking").click();
    h.run_steps(1);
    h.state_mut().wait_for_job();
    h.run();
    let (command, tracked) = command_of_run(&h);
    assert_eq!(command, "track");
    assert!(tracked < captured, "tracking {tracked:.1}% vs capture {captured:.1}%");
    h.get_by_label("Undo").click();
    h.run();
    assert_eq!(command_of_run(&h), ("capture".to_string(), captured), "Undo did not restore the capture");
    assert!(h.state().session().unwrap().run.as_ref().unwrap().skeleton.is_some());
    h.get_by_label_contains("Undid: Tracking run");
    h.key_press_modifiers(Modifiers::COMMAND | Modifiers::SHIFT, Key::Z);
    h.run();
    assert_eq!(command_of_run(&h), ("track".to_string(), tracked), "Ctrl+Shift+Z did not redo the tracking run");
    assert!(h.state().is_idle());
}

/// Each shortcut of the command table, pressed alone, yields exactly its own command.
#[test]
fn every_shortcut_of_the_table_triggers_exactly_its_command() {
    let mut checked = 0;
    for command in Command::ALL {
        let Some(shortcut) = command.shortcut() else { continue };
        let mut h = Harness::new_ui_state(
            |ui, seen: &mut Vec<Command>| {
                seen.extend(Command::from_shortcuts(ui.ctx()));
            },
            Vec::new(),
        );
        h.run();
        h.key_press_modifiers(shortcut.modifiers, shortcut.logical_key);
        h.run();
        assert_eq!(h.state(), &vec![command], "{} ({:?})", command.label(), shortcut);
        checked += 1;
    }
    // 17, and the timeline's 8 (zoom in/out, in, out, clear in/out, loop, faster, slower).
    assert_eq!(checked, 25, "shortcuts in the table");
}

#[test]
fn modifier_shortcuts_run_their_own_command() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = tracked_fixture(dir.path());
    // A verdict to undo and redo.
    h.get_by_label("Confirm matches…").click();
    h.run();
    h.get_by_label("Reject match").click();
    h.run();
    h.get_by_label("Frame 0: 12/13 identified, markers missing");
    // Ctrl+Z works while the confirm dialog is open.
    h.key_press_modifiers(Modifiers::COMMAND, Key::Z);
    h.run();
    h.get_by_label_contains("Undid: reject l_radiocarpal at frame 0");
    h.get_by_label("Frame 0: 13/13 identified, binocular");
    h.get_by_label("Close").click();
    h.run();
    // Ctrl+Shift+Z redoes.
    h.key_press_modifiers(Modifiers::COMMAND | Modifiers::SHIFT, Key::Z);
    h.run();
    h.get_by_label_contains("Redid: reject l_radiocarpal at frame 0");
    h.get_by_label("Frame 0: 12/13 identified, markers missing");
    assert!(h.state().is_idle());
    // Ctrl+Shift+R is Run capture (no subject: it says so, and starts no tracking).
    h.key_press_modifiers(Modifiers::COMMAND | Modifiers::SHIFT, Key::R);
    h.run();
    assert!(h.state().is_idle(), "Ctrl+Shift+R started a job without a subject");
    h.get_by_label_contains("load a subject first");
    // Ctrl+Alt+R is Calibrate subject.
    h.key_press_modifiers(Modifiers::COMMAND | Modifiers::ALT, Key::R);
    h.run_steps(2);
    // (The job may already have ended: its message tells what ran.)
    h.state_mut().wait_for_job();
    h.run();
    // The fixture is no gym: the calibration says why it cannot calibrate, and the tracking run
    // stays (no other command ran).
    h.get_by_label_contains("Calibrate failed: ");
    assert_eq!(command_of_run(&h).0, "track");
    assert!(h.query_by_label_contains("Capture").is_none());
}

/// Press `key` `times` times within one frame's input (kittest's `key_press` gives each event a
/// frame of its own; a real window delivers the presses made between two repaints together).
fn presses_in_one_frame(h: &mut Harness<'static, SkelcapApp>, key: Key, times: usize) {
    for _ in 0..times {
        for pressed in [true, false] {
            h.input_mut().events.push(egui::Event::Key { key, physical_key: None, pressed, repeat: false, modifiers: Modifiers::NONE });
        }
    }
    h.run();
}

#[test]
fn ten_quick_right_arrow_presses_step_ten_frames() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = tracked_fixture(dir.path());
    h.state_mut().set_frame(20);
    h.run();
    presses_in_one_frame(&mut h, Key::ArrowRight, 10);
    assert_eq!(h.state().frame(), 30);
    presses_in_one_frame(&mut h, Key::ArrowLeft, 4);
    assert_eq!(h.state().frame(), 26);
    h.get_by_label("Frame 26: 13/13 identified, all trinocular");
}

#[test]
fn a_reject_refuses_that_match_only_and_the_marker_is_found_again_later() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = tracked_fixture(dir.path());
    h.get_by_label("Confirm matches…").click();
    h.run();
    h.get_by_label(&format!("Marker {} at frame 0", common::BINOCULAR_MARKER));
    h.get_by_label("Reject match").click();
    h.run();
    h.get_by_label("Close").click();
    h.run();
    h.get_by_label("Frame 0: 12/13 identified, markers missing");
    let run = h.state().session().unwrap().run.as_ref().unwrap();
    let wrist = run.trajectories.marker_index(common::BINOCULAR_MARKER).unwrap();
    let present: Vec<usize> = (0..run.trajectories.frame_count()).filter(|&f| run.trajectories.get(f, wrist).is_some()).collect();
    assert_eq!(present, (1..common::FRAMES).collect::<Vec<_>>(), "the wrist after one rejected match");
    let error = (run.trajectories.get(60, wrist).unwrap().position - common::truth(60)[5]).length();
    assert!(error < 1.0, "the wrist at frame 60 is {error} mm from the truth");
    h.state_mut().set_frame(60);
    h.run();
    h.get_by_label("Frame 60: 13/13 identified, all trinocular");
}

/// The demo take with its labels.csv moved aside (the reference) and take.toml naming none, in an
/// app whose labelling dialog offers the CMU 41-marker set, as `skelcap` builds it.
fn unlabelled_demo(root: &Path) -> (PathBuf, Vec<skelcap_engine::io::labels::Label>, Harness<'static, SkelcapApp>) {
    let (take, segments) = skelcap::gui::demo::demo_take(root).unwrap();
    let manifest = std::fs::read_to_string(take.join("take.toml")).unwrap();
    std::fs::write(take.join("take.toml"), manifest.replace("labels = \"labels.csv\"\n", "")).unwrap();
    std::fs::rename(take.join("labels.csv"), root.join("reference_labels.csv")).unwrap();
    let reference = skelcap_engine::io::labels::read_csv(&root.join("reference_labels.csv"), 1.0).unwrap();
    let set = skelcap_engine::skeleton::markerset::MarkerSet::cmu41().unwrap();
    let dir = take.clone();
    let model_markers = skelcap::gui::label_markers_dialog::marker_set_choices(&set);
    let h = Harness::builder().with_size(egui::vec2(1500.0, 950.0)).build_eframe(move |cc| {
        SkelcapApp::new(
            cc,
            StartOptions {
                take_dir: Some(dir.clone()),
                body_segments: segments,
                model_markers,
                dialogs: Box::new(ScriptedDialogs { save_dir: Some(dir), ..Default::default() }),
                autostart_tracking: false,
            },
        )
    });
    (take, reference, h)
}

/// The reference label nearest `p`.
fn nearest_label(reference: &[skelcap_engine::io::labels::Label], p: glam::Vec3) -> (&skelcap_engine::io::labels::Label, f64) {
    reference.iter().map(|l| (l, (l.position - p.as_dvec3()).length())).min_by(|a, b| a.1.total_cmp(&b.1)).unwrap()
}

/// Typing a marker's name and Enter labels the point as that marker, never as another marker of
/// the same joint (`t10` once picked STRN, whose joint is vt10); and the labels typed for the
/// whole demo are the take's own labels.csv: the same marker on each point, attached to the same
/// joint.
#[test]
fn labels_typed_by_marker_name_are_the_takes_own_labels() {
    let root = tempfile::tempdir().unwrap();
    let (take, reference, mut h) = unlabelled_demo(root.path());
    h.run();
    h.get_by_label("Label markers…").click();
    h.run();
    h.get_by_label_contains("matches marker names");
    let mut labelled = 0;
    while let Some(p) = h.state().labelling_position() {
        let (label, distance) = nearest_label(&reference, p);
        assert!(distance < 30.0, "point {p} is {distance:.1} mm from the nearest label {}", label.marker);
        // Typed in lower case, as a user does; Enter in the same frame as the last letter.
        let events = &mut h.input_mut().events;
        events.push(egui::Event::Text(label.marker.to_lowercase()));
        for pressed in [true, false] {
            events.push(egui::Event::Key { key: Key::Enter, physical_key: None, pressed, repeat: false, modifiers: Modifiers::NONE });
        }
        h.run_steps(3);
        labelled += 1;
        assert!(labelled <= 45, "the dialog does not advance");
    }
    h.state_mut().wait_for_job();
    h.run();
    assert_eq!(labelled, 41);
    let typed = skelcap_engine::io::labels::read_csv(&take.join("labels.csv"), 1.0).unwrap();
    assert_eq!(typed.len(), reference.len());
    for r in &reference {
        let t = typed.iter().find(|t| t.marker == r.marker).unwrap_or_else(|| panic!("{} was not labelled", r.marker));
        assert_eq!(t.joint, r.joint, "{}: typed labels attach it to {}, labels.csv to {}", r.marker, t.joint, r.joint);
        let d = (t.position - r.position).length();
        assert!(d < 30.0, "{} typed {d:.1} mm from labels.csv's position", r.marker);
    }
}

/// Labels that disagree with the take's own labels.csv (two markers swapped) are not calibrated
/// silently: the app asks first, naming the markers.
#[test]
fn calibrating_swapped_labels_asks_first() {
    let root = tempfile::tempdir().unwrap();
    let (take, segments) = skelcap::gui::demo::demo_take(root.path()).unwrap();
    let mut h = harness(&take, segments, None, false);
    h.run();
    let mut swapped = h.state().decisions().labels.clone();
    let (t10, strn) = (swapped.iter().position(|l| l.marker == "T10").unwrap(), swapped.iter().position(|l| l.marker == "STRN").unwrap());
    let (a, b) = (swapped[t10].position, swapped[strn].position);
    swapped[t10].position = b;
    swapped[strn].position = a;
    h.state_mut().set_labels(swapped);
    h.run();
    h.get_by_label("Calibrate subject").click();
    h.run();
    assert!(h.state().is_idle(), "swapped labels were calibrated without asking");
    h.get_by_label_contains("T10 is where the take's labels.csv has STRN");
    h.get_by_label("Cancel").click();
    h.run();
    assert!(h.state().is_idle());
}

/// Export C3D and Open C3D with no native dialog: the in-app chooser opens in the take folder
/// with the suggested name; Save writes the file, which reads back with the run's markers; Open
/// of that file in the chooser opens it. A write that fails says so in the messages.
#[test]
fn export_and_open_without_a_native_dialog_use_the_in_app_chooser() {
    let dir = tempfile::tempdir().unwrap();
    common::write_take(dir.path(), true);
    let take = dir.path().to_path_buf();
    let mut h = Harness::builder().with_size(egui::vec2(1500.0, 950.0)).build_eframe(move |cc| {
        SkelcapApp::new(
            cc,
            StartOptions {
                take_dir: Some(take),
                body_segments: common::segments(),
                model_markers: Vec::new(),
                dialogs: Box::new(ScriptedDialogs { unavailable: Some("no desktop portal and no zenity".into()), ..Default::default() }),
                autostart_tracking: true,
            },
        )
    });
    h.state_mut().wait_for_job();
    h.run();
    h.get_by_label("File").click();
    h.run();
    h.get_by_label("Export C3D…").click();
    h.run();
    h.get_by_label("Export C3D…: no desktop portal and no zenity; using the in-app file chooser");
    h.get_by_label("The in-app file chooser (no native file dialog could be shown).");
    h.get_by_label("Save").click();
    h.run();
    let written = dir.path().join("markers.c3d");
    h.get_by_label(&format!("Exported {}", written.display()));
    let c3d = skelcap_engine::io::c3d::C3dPoints::read(&written).unwrap();
    assert_eq!((c3d.labels.len(), c3d.frame_count, c3d.frame_rate), (13, common::FRAMES, 120.0));
    let wrist = c3d.labels.iter().position(|l| l == common::BINOCULAR_MARKER).unwrap();
    let error = (c3d.positions[60 * 13 + wrist] - common::truth(60)[5]).length();
    assert!(error < 1.0, "the exported wrist at frame 60 is {error} mm from the truth");

    // Open C3D: the chooser lists the take folder; pick the file, Open.
    h.get_by_label("File").click();
    h.run();
    h.get_by_label("Open C3D…").click();
    h.run();
    h.get_by_label("markers.c3d").click();
    h.run();
    h.get_by_label("Open").click();
    h.run();
    h.get_by_label_contains(&format!("Opened {}: 13 markers, {} frames", written.display(), common::FRAMES));

    // A cancelled chooser says so; nothing is silent.
    h.get_by_label("File").click();
    h.run();
    h.get_by_label("Export BVH…").click();
    h.run();
    h.get_by_label("Cancel").click();
    h.run();
    h.get_by_label_contains("Export BVH… cancelled");

    // A write that fails is an error in the messages: a folder is in the way of motion.bvh.
    std::fs::create_dir(dir.path().join("motion.bvh")).unwrap();
    h.get_by_label("File").click();
    h.run();
    h.get_by_label("Export BVH…").click();
    h.run();
    h.get_by_label("Save").click();
    h.run();
    h.get_by_label_contains("export failed: ");
}

/// A C3D of 3-D points opened with File > Open C3D is a session like a take's: with a subject,
/// Run capture is enabled and runs the command's 3-D path (`skelcap capture FILE.c3d`: the
/// file's own labels that name subject markers, then `capture_points`), giving the same
/// trajectories as that engine call; Run tracking says why it does not apply instead of
/// claiming there are no labels.
#[test]
fn an_opened_c3d_captures_with_a_subject_as_the_command_does() {
    let root = tempfile::tempdir().unwrap();
    let clip = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/clips/135_02_clip.c3d");
    let subject_path = skelcap::gui::demo::demo_subject(root.path()).unwrap();
    let (_, segments) = skelcap::gui::demo::demo_take(root.path()).unwrap();
    let mut h = harness(root.path(), segments, Some(clip.clone()), false);
    h.run();
    h.get_by_label("File").click();
    h.run();
    h.get_by_label("Open C3D…").click();
    h.run();
    h.get_by_label_contains("Opened ");
    h.state_mut().load_subject(&subject_path);
    h.run();
    h.get_by_label("Run tracking").click();
    h.run();
    assert!(h.state().is_idle());
    h.get_by_label_contains("tracking needs a take's 2-D centroids");
    h.get_by_label("Run capture").click();
    h.run_steps(1);
    h.state_mut().wait_for_job();
    h.run();
    h.get_by_label_contains("Capture finished: ");
    let run = h.state().session().unwrap().run.as_ref().unwrap();
    assert_eq!(run.report.command, "capture");
    assert!(run.skeleton.is_some(), "the capture of a C3D carries its fitted skeleton");

    // The engine call `skelcap capture FILE.c3d --subject S` makes.
    let points = skelcap_engine::io::c3d::C3dPoints::read(&clip).unwrap();
    let subject = skelcap_engine::calibration::subject::Subject::load(&subject_path).unwrap();
    let labels = skelcap::commands::capture::labels_from_c3d(&points, &subject, 0);
    assert_eq!(labels.len(), 41);
    let frame_points = |f: usize| -> Vec<glam::DVec3> { points.frame(f).iter().copied().filter(|p| p.is_finite()).collect() };
    let range = skelcap_engine::io::take::FrameRange { start: 0, end: points.frame_count };
    let cli = skelcap_engine::capture::capture_points(
        &subject,
        skelcap_engine::io::take::PointFrames { points: &frame_points, labels: &labels, range, frame_rate: points.frame_rate },
        skelcap_engine::capture::CaptureConfig::default(),
        &mut |_, _| true,
    )
    .unwrap();
    assert_eq!(run.trajectories.frame_count(), cli.trajectories.frame_count());
    assert_eq!(run.trajectories.marker_names, cli.trajectories.marker_names);
    for f in [0, cli.trajectories.frame_count() / 2, cli.trajectories.frame_count() - 1] {
        assert_eq!(run.trajectories.frame(f), cli.trajectories.frame(f), "frame {f}");
    }
    let percent = run.report.identified_percent_overall;
    assert!(percent > 95.0, "{percent:.1}% identified");
    eprintln!("C3D capture in the GUI: {percent:.2}% of marker-frames identified, {} frames", cli.trajectories.frame_count());
}

/// F frames the performer (markers and skeleton), not the capture cameras around it; and the
/// skeleton's joints have a colour of their own, distinct from every marker colour.
#[test]
fn f_frames_the_performer_and_joints_have_their_own_colour() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = tracked_fixture(dir.path());
    h.state_mut().set_frame(30);
    h.run();
    h.key_press(Key::F);
    h.run();
    let eye = h.state().eye();
    let truth = common::truth(30);
    let (lo, hi) = truth.iter().fold((truth[0], truth[0]), |(lo, hi), p| (lo.min(*p), hi.max(*p)));
    let centre = (0.5 * (lo + hi)).as_vec3();
    let radius = 0.5 * (hi - lo).length() as f32;
    assert!((eye.target - centre).length() < 50.0, "the eye looks at {} , the performer is at {centre}", eye.target);
    let fit = radius / (eye.fov_y * 0.5).sin();
    assert!(eye.distance_mm < 1.3 * fit, "eye {:.0} mm away; the performer fills the view from {fit:.0} mm", eye.distance_mm);

    use skelcap::gui::app::{ident_colour, source_colour, IMPORTED_COLOUR, LABELLED_COLOUR, UNLABELED_COLOUR};
    use skelcap::gui::viewport::scene::JOINT_COLOUR;
    use skelcap_engine::io::trajectories::{Ident, Source};
    let mut markers = vec![IMPORTED_COLOUR, LABELLED_COLOUR, UNLABELED_COLOUR];
    markers.extend([Source::Trinocular, Source::Binocular, Source::Bound, Source::Predicted].map(source_colour));
    markers.extend([Ident::Label, Ident::Tracked, Ident::Joint, Ident::Predicted].map(ident_colour));
    for c in markers {
        let d = [c.r() as i32 - JOINT_COLOUR.r() as i32, c.g() as i32 - JOINT_COLOUR.g() as i32, c.b() as i32 - JOINT_COLOUR.b() as i32];
        let distance = ((d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) as f64).sqrt();
        assert!(distance > 80.0, "joint colour {JOINT_COLOUR:?} is {distance:.0} from the marker colour {c:?}");
    }
}

/// A take of another lab's marker set (the Delaware cluster set, simulated from its real TRC)
/// opens with that set's markers as the labelling dialog's choices, not the CMU set the app
/// starts with.
#[test]
fn a_take_of_another_marker_set_offers_its_own_markers_to_label() {
    let Some(trc) = cli::shared_data("trc/delaware/subject01_walk1.trc") else { return };
    let dir = tempfile::tempdir().unwrap();
    let (take, truth) = (dir.path().join("take"), dir.path().join("truth"));
    let set = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/markersets/delaware.toml");
    cli::skelcap(&[
        "simulate",
        "--trc",
        trc.to_str().unwrap(),
        "--markerset",
        set.to_str().unwrap(),
        "--frames",
        "0..20",
        "--out",
        take.to_str().unwrap(),
        "--truth",
        truth.to_str().unwrap(),
    ]);
    let cmu = skelcap_engine::skeleton::markerset::MarkerSet::cmu41().unwrap();
    let model_markers = skelcap::gui::label_markers_dialog::marker_set_choices(&cmu);
    let dir_for_app = take.clone();
    let mut h = Harness::builder().with_size(egui::vec2(1500.0, 950.0)).build_eframe(move |cc| {
        SkelcapApp::new(
            cc,
            StartOptions {
                take_dir: Some(dir_for_app.clone()),
                body_segments: Vec::new(),
                model_markers,
                dialogs: Box::new(ScriptedDialogs { save_dir: Some(dir_for_app), ..Default::default() }),
                autostart_tracking: false,
            },
        )
    });
    h.run();
    let names: Vec<&str> = h.state().label_model().iter().map(|c| c.marker.as_str()).collect();
    assert_eq!(names.len(), 49, "{names:?}");
    assert!(names.contains(&"R.Heel") && !names.contains(&"RHEE"), "{names:?}");
    let heel = h.state().label_model().iter().find(|c| c.marker == "R.Heel").unwrap();
    assert_eq!(heel.joint, "r_talocrural");
}
