//! Click-to-label in the 3-D view (issue 24), driven through the real application (egui_kittest,
//! no GPU needed: clicks are picked on the CPU) on the demo take with its labels removed:
//! - click a point where the view draws it, then type its name: that point gets the name;
//! - type a name, then click its point: the same;
//! - the dialog lists what is still unlabelled, in any order the user likes;
//! - the labels written are what calibration reads back from the take (`Take::load`), marker,
//!   joint and position, and they agree with the take's own labels.csv.
//!
//! And the whole job on the demo take, as an animator does it (issue 24's walk-through): label by
//! click and name, calibrate, capture, settle the review queue with "Accept all recommended", two
//! edits and a gap fill, export C3D and BVH, and read both back.

mod gui_steps;
use gui_steps::{export, set_in_out};

use std::path::{Path, PathBuf};

use egui::{Key, Modifiers};
use egui_kittest::kittest::Queryable;
use egui_kittest::Harness;
use glam::Vec3;
use skelcap::gui::files::ScriptedDialogs;
use skelcap::gui::{SkelcapApp, StartOptions};
use skelcap_engine::io::labels::Label;

/// The demo take without labels (its labels.csv kept aside as the reference), with the CMU set's
/// markers as the dialog's choices.
fn unlabelled_demo(root: &Path) -> (PathBuf, Vec<Label>, Harness<'static, SkelcapApp>) {
    let (take, segments) = skelcap::gui::demo::demo_take(root).unwrap();
    let manifest = std::fs::read_to_string(take.join("take.toml")).unwrap();
    std::fs::write(take.join("take.toml"), manifest.replace("labels = \"labels.csv\"\n", "")).unwrap();
    std::fs::rename(take.join("labels.csv"), root.join("reference_labels.csv")).unwrap();
    let reference = skelcap_engine::io::labels::read_csv(&root.join("reference_labels.csv"), 1.0).unwrap();
    let set = skelcap_engine::skeleton::markerset::MarkerSet::cmu41().unwrap();
    let model_markers = skelcap::gui::label_markers_dialog::marker_set_choices(&set);
    let dir = take.clone();
    let exports = root.join("exports");
    std::fs::create_dir_all(&exports).unwrap();
    let h = Harness::builder().with_size(egui::vec2(1500.0, 950.0)).build_eframe(move |cc| {
        SkelcapApp::new(
            cc,
            StartOptions {
                take_dir: Some(dir),
                body_segments: segments,
                model_markers,
                dialogs: Box::new(ScriptedDialogs { save_dir: Some(exports), ..Default::default() }),
                autostart_tracking: false,
            },
        )
    });
    (take, reference, h)
}

fn nearest_label(reference: &[Label], p: Vec3) -> (&Label, f64) {
    reference.iter().map(|l| (l, (l.position - p.as_dvec3()).length())).min_by(|a, b| a.1.total_cmp(&b.1)).unwrap()
}

/// A primary click at `pos`, as a mouse gives it (move, press, release).
fn click_at(h: &mut Harness<'static, SkelcapApp>, pos: egui::Pos2) {
    h.event(egui::Event::PointerMoved(pos));
    h.run_steps(1);
    for pressed in [true, false] {
        h.event(egui::Event::PointerButton { pos, button: egui::PointerButton::Primary, pressed, modifiers: Modifiers::NONE });
        h.run_steps(1);
    }
    h.run_steps(1);
}

/// The still unlabelled first-frame points, with where each is drawn, rightmost first (the
/// dialog's window sits at the left of the view).
fn unlabelled_on_screen(h: &Harness<'static, SkelcapApp>) -> Vec<(usize, Vec3, egui::Pos2)> {
    let app = h.state();
    let session = app.session().unwrap();
    let labels = app.decisions().labels();
    let points = session.first_frame_points.frame(0);
    let mut out: Vec<(usize, Vec3, egui::Pos2)> = session
        .unlabeled_first_frame_points(&labels)
        .into_iter()
        .filter_map(|i| Some((i, points[i].position, app.screen_position(points[i].position)?)))
        .collect();
    out.sort_by(|a, b| b.2.x.total_cmp(&a.2.x));
    // No other point within the pick radius: the click is not a toss-up.
    out.retain(|(i, _, s)| {
        points.iter().enumerate().all(|(j, q)| j == *i || app.screen_position(q.position).is_none_or(|t| t.distance(*s) > 12.0))
    });
    out
}

fn type_and_enter(h: &mut Harness<'static, SkelcapApp>, text: &str) {
    let events = &mut h.input_mut().events;
    events.push(egui::Event::Text(text.to_string()));
    for pressed in [true, false] {
        events.push(egui::Event::Key { key: Key::Enter, physical_key: None, pressed, repeat: false, modifiers: Modifiers::NONE });
    }
    h.run_steps(3);
}

#[test]
fn clicking_a_point_and_a_name_in_either_order_labels_that_point_and_calibration_reads_the_labels() {
    let root = tempfile::tempdir().unwrap();
    let (take, reference, mut h) = unlabelled_demo(root.path());
    h.run();
    h.get_by_label("Label markers…").click();
    h.run();
    h.get_by_label_contains("Still unlabelled: 41 points, 41 names");

    // Point, then name: a click where the point is drawn highlights it; its name and Enter label it.
    let (point, position, at) = unlabelled_on_screen(&h)[0];
    assert_ne!(h.state().labelling_position(), Some(position), "pick a point that is not highlighted already");
    click_at(&mut h, at);
    assert_eq!(h.state().labelling_position(), Some(position), "the click at {at:?} did not highlight point {point}");
    let (first, d) = nearest_label(&reference, position);
    assert!(d < 30.0, "point {point} is {d:.1} mm from {}", first.marker);
    let first = first.clone();
    type_and_enter(&mut h, &first.marker.to_lowercase());
    let given = h.state().decisions().labels.clone();
    assert_eq!(given.len(), 1);
    assert_eq!((given[0].marker.as_str(), given[0].position), (first.marker.as_str(), position.as_dvec3().to_array()));
    h.get_by_label_contains("Still unlabelled: 40 points, 40 names");

    // Name, then point: type a name (no Enter), then click the point it belongs to.
    let (point, position, at) = unlabelled_on_screen(&h).into_iter().find(|(_, p, _)| Some(*p) != h.state().labelling_position()).unwrap();
    let second = nearest_label(&reference, position).0.clone();
    h.event(egui::Event::Text(second.marker.to_lowercase()));
    h.run();
    h.get_by_label_contains(&format!("Click a point in the 3-D view to label it {}", second.marker));
    click_at(&mut h, at);
    let given = h.state().decisions().labels.clone();
    assert_eq!(given.len(), 2, "the click on point {point} did not label it {}", second.marker);
    assert_eq!((given[1].marker.as_str(), given[1].joint.as_str()), (second.marker.as_str(), second.joint.as_str()));
    assert_eq!(given[1].position, position.as_dvec3().to_array());
    h.get_by_label_contains("Still unlabelled: 39 points, 39 names");

    // The rest by keyboard, then the labels are written and tracking starts.
    let mut labelled = 2;
    while let Some(p) = h.state().labelling_position() {
        type_and_enter(&mut h, &nearest_label(&reference, p).0.marker.to_lowercase());
        labelled += 1;
        assert!(labelled <= 45, "the dialog does not advance");
    }
    h.state_mut().wait_for_job();
    h.run();
    assert_eq!(labelled, 41);

    // What calibration reads (the take's labels, as Take::load gives them to `skelcap calibrate`
    // and the GUI's calibration job) is what was clicked and typed, and the take's own labels.
    let loaded = skelcap_engine::io::take::Take::load(&take).unwrap().labels;
    let decided = h.state().decisions().labels();
    assert_eq!(loaded.len(), 41);
    for l in &decided {
        let r = loaded.iter().find(|r| r.marker == l.marker).unwrap_or_else(|| panic!("{} not written", l.marker));
        assert_eq!(r.joint, l.joint);
        assert!((r.position - l.position).length() < 1e-3, "{}: written {:?}, decided {:?}", l.marker, r.position, l.position);
        let truth = reference.iter().find(|t| t.marker == l.marker).unwrap();
        assert_eq!(truth.joint, l.joint, "{}", l.marker);
        assert!(
            (truth.position - l.position).length() < 30.0,
            "{} labelled {:.1} mm off labels.csv",
            l.marker,
            (truth.position - l.position).length()
        );
    }
}

/// Label every first-frame point: the first two by a click on the point and its name, the rest
/// by their names in the dialog's order (the reference labels.csv says which is which).
fn label_by_click(h: &mut Harness<'static, SkelcapApp>, reference: &[Label]) {
    h.get_by_label("Label markers…").click();
    h.run();
    for _ in 0..2 {
        let (_, position, at) = unlabelled_on_screen(h).into_iter().find(|(_, p, _)| Some(*p) != h.state().labelling_position()).unwrap();
        click_at(h, at);
        type_and_enter(h, &nearest_label(reference, position).0.marker.to_lowercase());
    }
    let mut typed = 2;
    while let Some(p) = h.state().labelling_position() {
        type_and_enter(h, &nearest_label(reference, p).0.marker.to_lowercase());
        typed += 1;
        assert!(typed <= 45, "the dialog does not advance");
    }
    h.state_mut().wait_for_job();
    h.run();
    assert_eq!(h.state().decisions().labels.len(), 41);
}

/// The shown run's marker `m` over `frames`: (position, predicted) where it has a sample.
fn samples(h: &Harness<'static, SkelcapApp>, m: usize, frames: std::ops::Range<usize>) -> Vec<Option<(glam::DVec3, bool)>> {
    let run = h.state().session().unwrap().run.as_ref().unwrap();
    frames
        .map(|f| run.trajectories.get(f, m).map(|s| (s.position, s.source == skelcap_engine::io::trajectories::Source::Predicted)))
        .collect()
}

/// Select marker `m` and set in/out to `first..=last`, as `I` and `O` do.
fn select_range(h: &mut Harness<'static, SkelcapApp>, m: usize, first: usize, last: usize) {
    h.state_mut().select(Some(skelcap::gui::app::Item::Marker(m)));
    set_in_out(h, first, last);
}

#[test]
fn the_whole_job_label_calibrate_capture_review_edit_export() {
    let root = tempfile::tempdir().unwrap();
    let (_take, reference, mut h) = unlabelled_demo(root.path());
    let exports = root.path().join("exports");
    h.run();
    label_by_click(&mut h, &reference);

    // Calibrate on the take, then capture with the subject it made.
    h.get_by_label("Calibrate subject").click();
    h.run_steps(1);
    h.state_mut().wait_for_job();
    h.run();
    assert!(h.state().subject().is_some(), "calibration made no subject");
    h.get_by_label("Run capture").click();
    h.run_steps(1);
    h.state_mut().wait_for_job();
    h.run();
    h.get_by_label_contains("Capture finished: ");
    let run = h.state().session().unwrap().run.as_ref().unwrap();
    assert_eq!(run.report.command, "capture");
    let frames = run.trajectories.frame_count();
    let pending = run.decisions.iter().filter(|d| d.doubt > 0.0).count();
    eprintln!("walk-through capture: {frames} frames, {pending} decisions to review");

    // Settle the review queue: the plan, then all of it in one step.
    h.get_by_label("Accept all recommended…").click();
    h.run();
    h.get_by_label("Apply all").click();
    h.run();
    h.get_by_label("Review queue: 0 episodes to look at (0 decisions)");

    // A gap fill: the longest run of frames where some marker is only predicted.
    let run = h.state().session().unwrap().run.as_ref().unwrap();
    let names = run.trajectories.marker_names.clone();
    let (gap_marker, gap) = (0..names.len())
        .flat_map(|m| {
            let predicted: Vec<bool> = (0..frames)
                .map(|f| run.trajectories.get(f, m).is_some_and(|s| s.source == skelcap_engine::io::trajectories::Source::Predicted))
                .collect();
            let mut runs = Vec::new();
            let mut start = None;
            for (f, &p) in predicted.iter().chain([&false]).enumerate() {
                match (p, start) {
                    (true, None) => start = Some(f),
                    (false, Some(s)) if s > 0 => {
                        runs.push((m, s..f));
                        start = None;
                    }
                    (false, Some(_)) => start = None,
                    _ => {}
                }
            }
            runs.into_iter().filter(|(_, r)| r.end < frames)
        })
        .max_by_key(|(_, r)| r.len())
        .expect("a captured marker with a gap");
    eprintln!("gap fill: {} over frames {gap:?}", names[gap_marker]);
    select_range(&mut h, gap_marker, gap.start, gap.end - 1);
    h.get_by_label("Fill: spline").click();
    h.run();
    let filled = samples(&h, gap_marker, gap.clone());
    assert!(filled.iter().all(Option::is_some), "the spline fill left frames of {}'s gap empty", names[gap_marker]);

    // Two edits: delete a marker over ten frames, unlabel another at one frame.
    let (deleted, unlabelled) = ((gap_marker + 1) % names.len(), (gap_marker + 2) % names.len());
    select_range(&mut h, deleted, 300, 309);
    h.get_by_label("Delete").click();
    h.run();
    select_range(&mut h, unlabelled, 400, 400);
    h.get_by_label("Unlabel").click();
    h.run();
    assert_eq!(h.state().decisions().edits.len(), 3);
    assert!(samples(&h, deleted, 300..310).iter().all(Option::is_none));
    assert!(samples(&h, unlabelled, 400..401)[0].is_none());

    // Export C3D and BVH and read them back: the C3D has the edits.
    export(&mut h, "Export C3D…");
    let c3d = skelcap_engine::io::c3d::C3dPoints::read(&exports.join("markers.c3d")).unwrap();
    assert_eq!(c3d.frame_count, frames);
    let p = |name: &str| c3d.point_index(name).unwrap();
    for (f, row) in gap.clone().zip(&filled) {
        let back = c3d.position(f, p(&names[gap_marker])).unwrap_or_else(|| panic!("frame {f}: no filled sample exported"));
        assert!(back.distance(row.unwrap().0) < 0.01, "frame {f}: exported {back}, filled {:?}", row.unwrap().0);
    }
    assert!((300..310).all(|f| c3d.position(f, p(&names[deleted])).is_none()), "the deleted samples were exported");
    assert!(c3d.position(400, p(&names[unlabelled])).is_none(), "the unlabelled sample was exported under its label");
    export(&mut h, "Export BVH…");
    let bvh = std::fs::read_to_string(exports.join("motion.bvh")).unwrap();
    let header_frames: usize = bvh.lines().find_map(|l| l.strip_prefix("Frames:")).unwrap().trim().parse().unwrap();
    let motion_lines = bvh.lines().skip_while(|l| !l.starts_with("Frame Time")).skip(1).count();
    assert_eq!((header_frames, motion_lines), (frames, frames), "the BVH's frames");
}
