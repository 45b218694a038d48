//! The real application driven by its labels (egui_kittest, no GPU needed): open a take, label the
//! first frame through the dialog, run tracking, confirm or reject a binocular match, undo it,
//! scrub and read a frame's status, export BVH and CSV to a temporary folder. File dialogs are
//! answered by a fake behind the app's `FileDialogs` trait.

mod common;

use std::path::Path;

use egui_kittest::kittest::Queryable;
use egui_kittest::Harness;
use skelcap::gui::files::ScriptedDialogs;
use skelcap::gui::{SkelcapApp, StartOptions};

fn harness(take: &Path, exports: &Path) -> Harness<'static, SkelcapApp> {
    let (take, exports) = (take.to_path_buf(), exports.to_path_buf());
    Harness::builder().with_size(egui::vec2(1500.0, 950.0)).build_eframe(move |cc| {
        SkelcapApp::new(
            cc,
            StartOptions {
                take_dir: Some(take),
                body_segments: common::segments(),
                model_markers: Vec::new(),
                dialogs: Box::new(ScriptedDialogs { save_dir: Some(exports), ..Default::default() }),
                autostart_tracking: true,
            },
        )
    })
}

fn nearest_joint(p: glam::Vec3) -> (&'static str, f32) {
    common::JOINTS.iter().zip(common::truth(0)).map(|(j, q)| (*j, (q.as_vec3() - p).length())).min_by(|a, b| a.1.total_cmp(&b.1)).unwrap()
}

#[test]
fn label_track_confirm_undo_scrub_and_export() {
    let take = tempfile::tempdir().unwrap();
    let exports = tempfile::tempdir().unwrap();
    common::write_take(take.path(), false);
    let mut h = harness(take.path(), exports.path());
    h.run();
    h.get_by_label("Frame 0: not reconstructed yet");

    // Label every first-frame point: type its joint, Enter.
    h.get_by_label("Label markers…").click();
    h.run();
    let mut labelled = 0;
    while let Some(p) = h.state().labelling_position() {
        let (joint, distance) = nearest_joint(p);
        assert!(distance < 2.0, "point {p} is {distance} mm from the nearest marker {joint}");
        h.event(egui::Event::Text(joint.to_string()));
        h.run();
        h.key_press(egui::Key::Enter);
        // Not run(): after the last point a tracking job starts and keeps the UI repainting.
        h.run_steps(2);
        labelled += 1;
        assert!(labelled <= 20, "the dialog does not advance");
    }
    assert_eq!(labelled, common::JOINTS.len(), "every marker, the binocular wrist included, is offered");
    // After the last point the dialog closes, writes labels.csv and starts tracking.
    h.state_mut().wait_for_job();
    h.run();

    let labels = std::fs::read_to_string(take.path().join("labels.csv")).unwrap();
    assert_eq!(labels.lines().count(), 1 + common::JOINTS.len(), "{labels}");
    assert!(std::fs::read_to_string(take.path().join("take.toml")).unwrap().contains("labels = \"labels.csv\""));
    // The wrist rests on two views in frame 0.
    h.get_by_label("Frame 0: 13/13 identified, binocular");

    // Reject the binocular match: the wrist is no longer identified.
    h.get_by_label("Confirm matches…").click();
    h.run();
    h.get_by_label(&format!("Marker {} at frame 0", common::BINOCULAR_MARKER));
    h.get_by_label_contains("Residual: ");
    h.get_by_label("Reject match").click();
    h.run();
    h.get_by_label("Frame 0: 12/13 identified, markers missing");
    h.get_by_label("Close").click();
    h.run();
    // Undo the decision: back to 13 without re-running.
    h.get_by_label("Undo").click();
    h.run();
    h.get_by_label("Frame 0: 13/13 identified, binocular");
    assert!(h.state().is_idle(), "undoing a verdict must not start a job");

    // Scrub to the last frame and read its status.
    h.get_by_label("Last frame").click();
    h.run();
    h.get_by_label(&format!("Frame {}: 13/13 identified, all trinocular", common::FRAMES - 1));

    // Export C3D, BVH and CSV through the File menu.
    for (item, file) in [("Export C3D…", "markers.c3d"), ("Export BVH…", "motion.bvh"), ("Export CSV…", "markers.csv")] {
        h.get_by_label("File").click();
        h.run();
        h.get_by_label(item).click();
        h.run();
        assert!(exports.path().join(file).exists(), "{file} not written");
    }
    let bvh = std::fs::read_to_string(exports.path().join("motion.bvh")).unwrap();
    assert!(bvh.contains(&format!("Frames: {}\n", common::FRAMES)));
    assert_eq!(bvh.matches("JOINT").count(), 13, "one BVH joint per body joint");
    let c3d = skelcap_engine::io::c3d::C3dPoints::read(&exports.path().join("markers.c3d")).unwrap();
    assert_eq!((c3d.labels.len(), c3d.frame_count, c3d.frame_rate), (13, common::FRAMES, 120.0));
    let truth = common::truth(60);
    let wrist = c3d.labels.iter().position(|l| l == common::BINOCULAR_MARKER).unwrap();
    let error = (c3d.positions[60 * 13 + wrist] - truth[5]).length();
    assert!(error < 1.0, "the exported wrist at frame 60 is {error} mm from the truth");
    let csv = std::fs::read_to_string(exports.path().join("markers.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + common::FRAMES * common::JOINTS.len(), "every marker in every frame");

    // The exported C3D opens on its own: markers and body, no cameras.
    h.state_mut().open_c3d(&exports.path().join("markers.c3d"));
    h.run();
    h.get_by_label("Step forward").click();
    h.run();
    h.get_by_label("Frame 1: 13/13 present (imported C3D)");
    h.get_by_label_contains("No camera views: this take has no cameras");
    assert!(h.state().session().unwrap().body.as_ref().is_some_and(|b| b.bones.len() == 9 && b.head.is_some()));
}

#[test]
fn a_labelled_take_tracks_at_once_and_a_broken_take_is_a_message() {
    let take = tempfile::tempdir().unwrap();
    let exports = tempfile::tempdir().unwrap();
    common::write_take(take.path(), true);
    let mut h = harness(take.path(), exports.path());
    h.state_mut().wait_for_job();
    h.run();
    h.get_by_label_contains("Tracking finished: 120 frames");
    h.get_by_label("Next review").click();
    h.run();
    // The only decision to review is the binocular wrist label of frame 0.
    h.get_by_label("Frame 0: 13/13 identified, binocular");

    let broken = tempfile::tempdir().unwrap();
    std::fs::write(broken.path().join("take.toml"), "name = \"x\"\nframe_rate = \"fast\"\n").unwrap();
    h.state_mut().open_take(broken.path());
    h.run();
    h.get_by_label_contains("cannot open the take: ");
    // The take that was open stays open.
    h.get_by_label("Frame 0: 13/13 identified, binocular");
}

#[test]
fn the_demo_opens_tracked_with_markers_skeleton_and_body() {
    let root = tempfile::tempdir().unwrap();
    let (take, segments) = skelcap::gui::demo::demo_take(root.path()).unwrap();
    let exports = tempfile::tempdir().unwrap();
    let (take_dir, dir) = (take.clone(), exports.path().to_path_buf());
    let mut h = Harness::builder().with_size(egui::vec2(1500.0, 950.0)).build_eframe(move |cc| {
        SkelcapApp::new(
            cc,
            StartOptions {
                take_dir: Some(take_dir),
                body_segments: segments,
                model_markers: Vec::new(),
                dialogs: Box::new(ScriptedDialogs { save_dir: Some(dir), ..Default::default() }),
                autostart_tracking: true,
            },
        )
    });
    h.state_mut().wait_for_job();
    h.run();
    let session = h.state().session().unwrap();
    let run = session.run.as_ref().unwrap();
    assert_eq!(run.trajectories.marker_count(), 41);
    let body = session.body.as_ref().unwrap();
    assert!(body.bones.len() >= 12 && body.head.is_some(), "{} bones", body.bones.len());
    let identified = run.stats[0].identified;
    assert!(identified >= 38, "only {identified} of 41 demo markers identified in frame 0");
    h.get_by_label_contains(&format!("Frame 0: {identified}/41 identified"));
}

#[test]
fn verdicts_survive_a_rerun_a_save_and_a_reopen_and_are_autosaved() {
    let take = tempfile::tempdir().unwrap();
    let exports = tempfile::tempdir().unwrap();
    common::write_take(take.path(), true);
    let project = take.path().join("project.skelcap.json");
    let recovery = take.path().join("project.skelcap.json.recovery");
    {
        let (dir, out) = (take.path().to_path_buf(), exports.path().to_path_buf());
        let mut h = Harness::builder().with_size(egui::vec2(1500.0, 950.0)).build_eframe(move |cc| {
            SkelcapApp::new(
                cc,
                StartOptions {
                    take_dir: Some(dir),
                    body_segments: common::segments(),
                    model_markers: Vec::new(),
                    dialogs: Box::new(ScriptedDialogs { save_dir: Some(out), ..Default::default() }),
                    autostart_tracking: true,
                },
            )
        });
        h.state_mut().wait_for_job();
        h.run();
        h.get_by_label("Confirm matches…").click();
        h.run();
        h.get_by_label("Reject match").click();
        h.run();
        h.get_by_label("Close").click();
        h.run();
        assert!(!recovery.exists(), "no autosave before its interval");
        // The frame loop's clock, 10 minutes on.
        let later = h.ctx.input(|i| i.time) + 600.0;
        h.state_mut().autosave(later);
        assert!(recovery.exists(), "a changed project is autosaved");
        // Re-running keeps the verdict.
        h.get_by_label("Run tracking").click();
        h.run_steps(1);
        h.state_mut().wait_for_job();
        h.run();
        h.get_by_label("Frame 0: 12/13 identified, markers missing");
        h.get_by_label("File").click();
        h.run();
        h.get_by_label_contains("Save project").click();
        h.run();
        assert!(project.exists() && !recovery.exists(), "saving writes the project and retires the recovery file");
    }
    // Reopening the take reads the project: the verdict holds after the automatic run.
    let mut h = harness(take.path(), exports.path());
    h.state_mut().wait_for_job();
    h.run();
    assert_eq!(h.state().decisions().verdicts.len(), 1);
    h.get_by_label("Frame 0: 12/13 identified, markers missing");
}

#[cfg(unix)]
#[test]
fn labels_and_a_project_that_would_leave_the_take_are_refused_not_written() {
    let root = tempfile::tempdir().unwrap();
    let exports = tempfile::tempdir().unwrap();
    let (take, outside) = (root.path().join("take"), root.path().join("outside"));
    std::fs::create_dir_all(&take).unwrap();
    std::fs::create_dir_all(&outside).unwrap();
    common::write_take(&take, false);
    // take.toml names labels in a folder that does not exist yet: accepted on open, with a warning.
    let manifest = std::fs::read_to_string(take.join("take.toml")).unwrap() + "labels = \"data/labels.csv\"\n";
    std::fs::write(take.join("take.toml"), &manifest).unwrap();
    // The project file beside the take is a symlink to a file outside: neither read nor written.
    std::fs::write(outside.join("p.json"), "SECRET").unwrap();
    std::os::unix::fs::symlink(outside.join("p.json"), take.join("project.skelcap.json")).unwrap();
    let mut h = harness(&take, exports.path());
    h.run();
    h.get_by_label_contains("labels file named in take.toml does not exist");
    h.get_by_label_contains("project not loaded, starting from the take's files: ");
    // Then the labels' folder turns out to be a symlink to a folder outside the take.
    std::os::unix::fs::symlink(&outside, take.join("data")).unwrap();
    h.get_by_label("Label markers…").click();
    h.run();
    let mut labelled = 0;
    while let Some(p) = h.state().labelling_position() {
        h.event(egui::Event::Text(nearest_joint(p).0.to_string()));
        h.run();
        h.key_press(egui::Key::Enter);
        h.run_steps(2);
        labelled += 1;
        assert!(labelled <= 20, "the dialog does not advance");
    }
    h.state_mut().wait_for_job();
    h.run();
    let refusal = h.get_by_label_contains("labels not written: ").value().unwrap_or_default();
    let expected = format!("{}: field `labels`: \"data/labels.csv\" resolves to ", take.join("take.toml").display());
    assert!(refusal.contains(&expected) && refusal.ends_with("outside the take folder (a symlink)"), "{refusal}");
    assert!(!refusal.contains('\n'), "{refusal}");
    // The labels still drive the run; only the write was refused.
    assert_eq!(h.state().decisions().labels.len(), common::JOINTS.len());
    h.get_by_label("File").click();
    h.run();
    h.get_by_label_contains("Save project").click();
    h.run();
    h.get_by_label_contains("project not saved: ");
    assert_eq!(std::fs::read_dir(&outside).unwrap().count(), 1, "something was written outside the take");
    assert_eq!(std::fs::read_to_string(outside.join("p.json")).unwrap(), "SECRET");
    assert_eq!(std::fs::read_to_string(take.join("take.toml")).unwrap(), manifest);
}

#[test]
fn labelling_dialog_is_keyboard_driven() {
    use skelcap::gui::label_markers_dialog::{label_choices, label_markers_dialog, LabelAction, LabelMarkersDialog};
    let choices = label_choices(&[]);
    let state = (LabelMarkersDialog::new(vec![7, 9]), Vec::<LabelAction>::new());
    let mut h = Harness::new_ui_state(
        move |ui, state: &mut (LabelMarkersDialog, Vec<LabelAction>)| {
            if let Some(action) = label_markers_dialog(ui.ctx(), &mut state.0, &choices, "at (0, 0, 1000) mm") {
                if matches!(action, LabelAction::Accept { .. } | LabelAction::Skip) {
                    state.0.advance();
                }
                state.1.push(action);
            }
        },
        state,
    );
    h.run();
    h.get_by_label("Point 1 of 2");
    // Type to filter, move down one, accept: the second left-side joint.
    h.event(egui::Event::Text("l_".into()));
    h.run();
    h.key_press(egui::Key::ArrowDown);
    h.run();
    h.key_press(egui::Key::Enter);
    h.run();
    // Tab skips the second point.
    h.get_by_label("Point 2 of 2");
    h.key_press(egui::Key::Tab);
    h.run();
    let actions = &h.state().1;
    assert_eq!(actions.len(), 2, "{actions:?}");
    match &actions[0] {
        LabelAction::Accept { point, choice } => assert_eq!((*point, choice.joint.as_str()), (7, "l_knee")),
        other => panic!("{other:?}"),
    }
    assert_eq!(actions[1], LabelAction::Skip);
}
