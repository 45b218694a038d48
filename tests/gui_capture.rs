//! Skeleton-based capture from the GUI (egui_kittest, no GPU needed): open the demo take, load the
//! demo subject through the (injected) file dialog, run capture as a background job, scrub and read
//! a frame's status; the run carries the subject's fitted skeleton and body for the viewport.

use std::path::PathBuf;

use egui_kittest::kittest::Queryable;
use egui_kittest::Harness;
use skelcap::gui::files::FileDialogs;
use skelcap::gui::{SkelcapApp, StartOptions};

/// Answers every open-file dialog with one file.
struct OneFile(PathBuf);

impl FileDialogs for OneFile {
    fn pick_folder(&mut self, _title: &str) -> Option<PathBuf> {
        None
    }
    fn pick_file(&mut self, _title: &str, _extensions: &[&str]) -> Option<PathBuf> {
        Some(self.0.clone())
    }
    fn save_file(&mut self, _title: &str, _default_name: &str, _extensions: &[&str]) -> Option<PathBuf> {
        None
    }
}

#[test]
fn the_demo_captures_with_its_subject_and_shows_the_fitted_skeleton() {
    let root = tempfile::tempdir().unwrap();
    let (take, segments) = skelcap::gui::demo::demo_take(root.path()).unwrap();
    let subject = skelcap::gui::demo::demo_subject(root.path()).unwrap();
    let mut h = Harness::builder().with_size(egui::vec2(1500.0, 950.0)).build_eframe(move |cc| {
        SkelcapApp::new(
            cc,
            StartOptions {
                take_dir: Some(take),
                body_segments: segments,
                model_markers: Vec::new(),
                dialogs: Box::new(OneFile(subject)),
                autostart_tracking: false,
            },
        )
    });
    h.run();
    h.get_by_label("No subject: capture needs one");
    h.get_by_label("Subject…").click();
    h.run();
    h.get_by_label("Subject: demo_135_02_ring8");

    h.get_by_label("Run capture").click();
    // Not run(): the job keeps the UI repainting.
    h.run_steps(2);
    h.get_by_label_contains("Capture…");
    let clock = std::time::Instant::now();
    h.state_mut().wait_for_job();
    eprintln!("demo capture in the GUI job: {:.2} s", clock.elapsed().as_secs_f64());
    h.run();
    h.get_by_label_contains("Capture finished: 600 frames");

    let session = h.state().session().unwrap();
    let run = session.run.as_ref().unwrap();
    assert_eq!(run.report.command, "capture");
    assert_eq!(run.trajectories.marker_count(), 41);
    let skeleton = run.skeleton.as_ref().expect("a capture run carries the fitted skeleton");
    assert_eq!(skeleton.frames.len(), 600);
    let pose = &skeleton.frames[300];
    assert_eq!(pose.joints.len(), skeleton.joint_names.len());
    assert!(pose.bones.len() + 1 == pose.joints.len(), "one bone per non-root joint");
    assert!(pose.segments.len() == 9 && pose.head.is_some(), "{} body cylinders (trunk and eight limbs), head {:?}", pose.segments.len(), pose.head);
    let (_, head_radius) = pose.head.unwrap();
    assert!((50.0..200.0).contains(&head_radius), "head radius {head_radius} mm");
    // The fitted skeleton lies among its markers: the root within half a metre of the markers' mean.
    let markers: Vec<glam::Vec3> = run.trajectories.frame(300).iter().flatten().map(|s| s.position.as_vec3()).collect();
    let mean = markers.iter().copied().sum::<glam::Vec3>() / markers.len() as f32;
    let root_joint = pose.joints[0].unwrap();
    assert!((root_joint - mean).length() < 500.0, "root {root_joint} vs markers' mean {mean}");
    assert!(session.curves.iter().any(|(c, _)| c == "capture"), "the capture's curve joins the comparison plot");
    h.get_by_label_contains("Fitted skeleton of demo_135_02_ring8");

    // Scrub to the last frame: capture places every marker in every frame.
    h.get_by_label("Last frame").click();
    h.run();
    h.get_by_label_contains("Frame 599: 41/41 identified");
}

#[test]
fn a_broken_subject_file_is_a_message_and_capture_stays_disabled() {
    let root = tempfile::tempdir().unwrap();
    let (take, segments) = skelcap::gui::demo::demo_take(root.path()).unwrap();
    let broken = root.path().join("broken.json");
    std::fs::write(&broken, "{\"format\": \"something else\"}").unwrap();
    let mut h = Harness::builder().with_size(egui::vec2(1500.0, 950.0)).build_eframe(move |cc| {
        SkelcapApp::new(
            cc,
            StartOptions { take_dir: Some(take), body_segments: segments, model_markers: Vec::new(), dialogs: Box::new(OneFile(broken)), autostart_tracking: false },
        )
    });
    h.run();
    h.get_by_label("Subject…").click();
    h.run();
    h.get_by_label_contains("cannot load the subject: ");
    assert!(h.state().subject().is_none());
    h.get_by_label("Run capture").click();
    h.run();
    assert!(h.state().is_idle(), "no capture without a subject");
}
