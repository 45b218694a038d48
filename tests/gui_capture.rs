//! Skeleton-based capture and calibration from the GUI (egui_kittest, no GPU needed): open the demo
//! take, load the demo subject through the (injected) file dialog or calibrate one from the GUI, run
//! capture as a background job, scrub and read a frame's status; the run carries the subject's
//! fitted skeleton and body for the viewport, the per-step plot shows the report's inventory, the
//! selected marker's rays go through its supporting views, the binocular dialog shows the
//! skeleton's opinion with its figures, and BVH export writes the fitted skeleton's motion.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use egui_kittest::kittest::{NodeT, Queryable};
use egui_kittest::Harness;
use skelcap::gui::app::Item;
use skelcap::gui::files::ScriptedDialogs;
use skelcap::gui::{SkelcapApp, StartOptions};
use skelcap_engine::io::trajectories::{Ident, Source};
use skelcap_engine::tracking::DecisionKind;

fn demo_harness(root: &Path, open: Option<PathBuf>, save_dir: &Path) -> Harness<'static, SkelcapApp> {
    let (take, segments) = skelcap::gui::demo::demo_take(root).unwrap();
    let save_dir = save_dir.to_path_buf();
    Harness::builder().with_size(egui::vec2(1500.0, 950.0)).build_eframe(move |cc| {
        SkelcapApp::new(
            cc,
            StartOptions {
                take_dir: Some(take),
                body_segments: segments,
                model_markers: Vec::new(),
                dialogs: Box::new(ScriptedDialogs { open, save_dir: Some(save_dir), unavailable: None }),
                autostart_tracking: false,
            },
        )
    })
}

/// Click a File menu item.
fn file_menu(h: &mut Harness<'static, SkelcapApp>, item: &str) {
    h.get_by_label("File").click();
    h.run();
    h.get_by_label(item).click();
    h.run();
}

/// The text of the one label that contains `part`.
fn label_text(h: &Harness<'static, SkelcapApp>, part: &str) -> String {
    let node = h.get_by_label_contains(part);
    let node = node.accesskit_node();
    // AccessKit keeps a Label's text in its value.
    if node.role() == egui::accesskit::Role::Label { node.value() } else { node.label() }.unwrap_or_default()
}

/// The joint names of a BVH file's HIERARCHY in order, and its frame count.
fn bvh_joints_and_frames(text: &str) -> (Vec<String>, usize, Vec<Vec<f64>>) {
    let mut joints = Vec::new();
    let mut lines = text.lines();
    for line in lines.by_ref() {
        let line = line.trim();
        if let Some(name) = line.strip_prefix("ROOT ").or_else(|| line.strip_prefix("JOINT ")) {
            joints.push(name.to_string());
        }
        if line == "MOTION" {
            break;
        }
    }
    let frames = lines.next().and_then(|l| l.strip_prefix("Frames: ")).and_then(|n| n.trim().parse().ok()).unwrap();
    let _frame_time = lines.next();
    let motion = lines.map(|l| l.split_whitespace().map(|v| v.parse().unwrap()).collect()).collect();
    (joints, frames, motion)
}

/// Export BVH through the File menu and check it is the run's fitted skeleton, frame by frame.
fn check_bvh_export(h: &mut Harness<'static, SkelcapApp>, exports: &Path) {
    file_menu(h, "Export BVH…");
    let text = std::fs::read_to_string(exports.join("motion.bvh")).expect("motion.bvh written");
    let (joints, frames, motion) = bvh_joints_and_frames(&text);
    let run = h.state().session().unwrap().run.as_ref().unwrap();
    let fitted = run.skeleton.as_ref().unwrap();
    let mut names: Vec<String> = fitted.subject.skeleton.joints().iter().map(|j| j.name.clone()).collect();
    assert_eq!(joints.len(), names.len(), "one BVH joint per skeleton joint, not per marker group");
    assert_eq!(joints[0], "humanoid_root");
    let mut sorted = joints.clone();
    sorted.sort();
    names.sort();
    assert_eq!(sorted, names, "the BVH's joints are the subject's");
    assert_eq!(frames, run.trajectories.frame_count());
    assert_eq!(motion.len(), frames);
    // Root position channels are the fitted root's world position, Y up, in cm (4 decimals).
    for f in [0, frames / 2, frames - 1] {
        let root = fitted.poses[f].root_translation;
        let written = glam::DVec3::new(motion[f][0], motion[f][1], motion[f][2]);
        let expected = glam::DVec3::new(root.x, root.z, -root.y) / 10.0;
        assert!((written - expected).length() < 0.0002, "frame {f}: BVH root {written} vs fitted {expected} (cm, Y up)");
        assert_eq!(motion[f].len(), 6 + 3 * (joints.len() - 1));
    }
}

/// Export glTF through the File menu: the engine's motion.glb of the run's fitted poses, with one
/// animation key per frame.
fn check_glb_export(h: &mut Harness<'static, SkelcapApp>, exports: &Path) {
    file_menu(h, "Export glTF…");
    let glb = std::fs::read(exports.join("motion.glb")).expect("motion.glb written");
    let run = h.state().session().unwrap().run.as_ref().unwrap();
    let fitted = run.skeleton.as_ref().unwrap();
    let expected =
        skelcap_engine::export::gltf::subject_glb(&fitted.subject, fitted.poses.iter().map(Some), run.trajectories.frame_rate).unwrap();
    assert!(glb == expected, "the GUI's glTF is the engine's for the run's poses");
    let json_length = u32::from_le_bytes(glb[12..16].try_into().unwrap()) as usize;
    let document: serde_json::Value = serde_json::from_slice(&glb[20..20 + json_length]).unwrap();
    let time = document["animations"][0]["samplers"][0]["input"].as_u64().unwrap() as usize;
    assert_eq!(document["accessors"][time]["count"].as_u64(), Some(run.trajectories.frame_count() as u64));
}

#[test]
fn the_demo_captures_with_its_subject_and_shows_the_fitted_skeleton() {
    let root = tempfile::tempdir().unwrap();
    let exports = tempfile::tempdir().unwrap();
    let subject = skelcap::gui::demo::demo_subject(root.path()).unwrap();
    let mut h = demo_harness(root.path(), Some(subject), exports.path());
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
    assert!(
        pose.segments.len() == 9 && pose.head.is_some(),
        "{} body cylinders (trunk and eight limbs), head {:?}",
        pose.segments.len(),
        pose.head
    );
    let (_, head_radius) = pose.head.unwrap();
    assert!((50.0..200.0).contains(&head_radius), "head radius {head_radius} mm");
    // The fitted skeleton lies among its markers: the root within half a metre of the markers' mean.
    let markers: Vec<glam::Vec3> = run.trajectories.frame(300).iter().flatten().map(|s| s.position.as_vec3()).collect();
    let mean = markers.iter().copied().sum::<glam::Vec3>() / markers.len() as f32;
    let root_joint = pose.joints[0].unwrap();
    assert!((root_joint - mean).length() < 500.0, "root {root_joint} vs markers' mean {mean}");
    assert!(session.curves.iter().any(|(c, _)| c == "capture"), "the capture's curve joins the comparison plot");
    h.get_by_label_contains("Fitted skeleton of demo_135_02_ring8");

    // Scrub to the last frame: capture places every marker; the status counts the observed ones.
    let observed_last = run.trajectories.frame(599).iter().flatten().filter(|s| s.ident != Ident::Predicted).count();
    assert!(observed_last >= 20, "{observed_last} of 41 observed in the last frame");
    h.get_by_label("Last frame").click();
    h.run();
    h.get_by_label_contains(&format!("Frame 599: {observed_last}/41 identified"));

    check_bvh_export(&mut h, exports.path());
    check_glb_export(&mut h, exports.path());
}

#[test]
fn after_a_capture_the_plot_shows_the_inventory_rays_follow_the_views_and_the_skeleton_judges_a_match() {
    let root = tempfile::tempdir().unwrap();
    let exports = tempfile::tempdir().unwrap();
    let subject = skelcap::gui::demo::demo_subject(root.path()).unwrap();
    let mut h = demo_harness(root.path(), None, exports.path());
    h.state_mut().load_subject(&subject);
    h.state_mut().run_capture();
    h.state_mut().wait_for_job();
    h.run();

    // The per-step plot: the inventory's five steps by name, fed by the report's counts.
    h.get_by_label("Plots").click();
    h.run();
    h.get_by_label("Marker inventory per step (§3.2.2, Figure 6)");
    let names = ["step 1 binocular", "step 2 tracked", "step 3 joint", "step 4 bound", "step 5 predicted"];
    for name in names {
        h.get_by_label(name); // its legend entry
    }
    h.get_by_label("capture"); // the survival plot's skeleton curve
    let run = h.state().session().unwrap().run.as_ref().unwrap();
    let series = skelcap::gui::plots::step_series(run);
    assert_eq!(series.iter().map(|s| s.name.as_str()).collect::<Vec<_>>(), names);
    let inventory = run.report.inventory.as_ref().expect("a capture report has its inventory");
    assert_eq!(inventory.len(), 600);
    for (f, counts) in inventory.iter().enumerate() {
        let expected = [counts.binocular, counts.tracked, counts.joint, counts.bound, counts.predicted];
        let plotted: Vec<f64> = series.iter().map(|s| s.values[f]).collect();
        assert_eq!(plotted, expected.map(|c| c as f64), "frame {f}");
        // And the report's counts are those of the markers the views show.
        let samples: Vec<_> = run.trajectories.frame(f).iter().flatten().collect();
        assert_eq!(counts.predicted, samples.iter().filter(|s| s.ident == Ident::Predicted).count(), "frame {f}");
        assert_eq!(counts.binocular, samples.iter().filter(|s| s.source == Source::Binocular).count(), "frame {f}");
        assert_eq!(counts.tracked, samples.iter().filter(|s| s.ident == Ident::Tracked).count(), "frame {f}");
    }
    let totals: Vec<f64> = series.iter().map(|s| s.values.iter().sum()).collect();
    eprintln!("inventory totals over 600 frames (binocular, tracked, joint, bound, predicted): {totals:?}");
    assert!(totals[1] > 0.5 * 600.0 * 41.0, "step 2 (tracking) identifies most marker-frames: {totals:?}");

    // Rays: a trinocular marker at frame 300 is selected; its rays go through as many views as its
    // sample has, each through a centroid the marker projects onto.
    h.state_mut().set_frame(300);
    h.run();
    h.get_by_label_contains("Frame 300: ");
    let (marker, sample) = {
        let run = h.state().session().unwrap().run.as_ref().unwrap();
        run.trajectories
            .frame(300)
            .iter()
            .enumerate()
            .find_map(|(m, s)| s.filter(|s| s.source == Source::Trinocular && s.ident == Ident::Tracked).map(|s| (m, s)))
            .expect("a tracked trinocular marker at frame 300")
    };
    h.state_mut().select(Some(Item::Marker(marker)));
    h.run();
    let views = h.state().selection_views();
    assert_eq!(views.len(), sample.views as usize, "one ray per supporting view");
    assert!(views.len() >= 3);
    let take = Arc::clone(&h.state().session().unwrap().take);
    for &(c, px) in &views {
        let e = (take.cameras[c].project(sample.position).unwrap() - px).length();
        assert!(e < 3.0, "camera {c}: the marker projects {e:.2} px from the ray's centroid");
    }
    // A predicted marker rests on no view: no rays.
    let predicted = h
        .state()
        .session()
        .unwrap()
        .run
        .as_ref()
        .unwrap()
        .trajectories
        .frame(300)
        .iter()
        .position(|s| s.is_some_and(|s| s.ident == Ident::Predicted));
    if let Some(m) = predicted {
        h.state_mut().select(Some(Item::Marker(m)));
        assert!(h.state().selection_views().is_empty());
    }

    // The binocular dialog: a match waiting (passing over those capture bound onto their joint
    // sphere), with the skeleton's opinion as figures that are the engine's for this candidate.
    h.get_by_label("Confirm matches…").click();
    h.run();
    let mut later = 0;
    let (marker_name, frame) = loop {
        let header = label_text(&h, " at frame ");
        let rest = header.strip_prefix("Marker ").unwrap();
        let (name, frame) = rest.split_once(" at frame ").unwrap();
        let frame = frame.parse::<usize>().unwrap();
        let run = h.state().session().unwrap().run.as_ref().unwrap();
        let sample = run.trajectories.get(frame, run.trajectories.marker_index(name).unwrap()).unwrap();
        if sample.source == Source::Binocular {
            break (name.to_string(), frame);
        }
        later += 1;
        assert!(later < 30, "no unbound binocular match among the first 30");
        h.get_by_label("Later").click();
        h.run();
    };
    let text = label_text(&h, "Skeleton: ");
    eprintln!("{text}");
    let shown_mm: f64 = text.split(" at ").nth(1).and_then(|t| t.split(" mm").next()).and_then(|n| n.parse().ok()).unwrap();
    let run = h.state().session().unwrap().run.as_ref().unwrap();
    let fitted = run.skeleton.as_ref().unwrap();
    let subject = &fitted.subject;
    let m = run.trajectories.marker_index(&marker_name).unwrap();
    let candidate = run.trajectories.get(frame, m).unwrap();
    assert_eq!(candidate.source, Source::Binocular, "the candidate rests on two views");
    let observed: Vec<_> = run.trajectories.frame(frame).iter().enumerate().filter_map(|(k, s)| Some((k, (*s)?))).collect();
    let opinion = skelcap_engine::capture::skeleton_opinion(
        subject,
        &skelcap_engine::capture::CaptureConfig::default(),
        &observed,
        fitted.poses.get(frame),
        m,
        candidate.position,
    )
    .unwrap();
    eprintln!("{opinion:?}");
    assert_eq!(format!("{:.1}", opinion.nearest_distance_mm), format!("{shown_mm:.1}"));
    assert!(text.contains(&format!("nearest model marker {} at", subject.markers[opinion.nearest_marker].name)), "{text}");
    let recommendation = if opinion.recommends_accepting(m) { "accept recommended" } else { "reject recommended" };
    assert!(text.ends_with(recommendation), "{text}");
    assert_eq!(opinion.fitted_markers, observed.iter().filter(|(k, s)| *k != m && s.ident != Ident::Predicted).count());
    // Accepting it records the verdict and moves to the next match.
    let pending = label_text(&h, "Match ");
    let (position, count) = pending.strip_prefix("Match ").unwrap().split_once(" of ").unwrap();
    let (position, count): (usize, usize) = (position.parse().unwrap(), count.parse().unwrap());
    h.get_by_label("Accept match").click();
    h.run();
    h.get_by_label(&format!("Match {position} of {}", count - 1));
    assert_eq!(h.state().decisions().verdict(frame, &marker_name, DecisionKind::BinocularMatch), Some(true));
}

#[test]
fn the_demo_calibrates_in_the_gui_and_captures_with_the_result() {
    let root = tempfile::tempdir().unwrap();
    let exports = tempfile::tempdir().unwrap();
    let mut h = demo_harness(root.path(), None, exports.path());
    h.run();
    h.get_by_label("No subject: capture needs one");
    h.get_by_label("Calibrate subject").click();
    h.run_steps(1);
    // The progress bar names the stage once the job has reported one.
    let mut steps = 0;
    while h.query_by_label_contains("Calibrate: ").is_none() {
        assert!(!h.state().is_idle() && steps < 500, "no stage on the progress bar after {steps} frames");
        h.run_steps(1);
        steps += 1;
    }
    let clock = std::time::Instant::now();
    h.state_mut().wait_for_job();
    eprintln!("demo calibration in the GUI job: {:.2} s", clock.elapsed().as_secs_f64());
    h.run();
    h.get_by_label_contains("Calibrate finished: 600 frames");
    h.get_by_label_contains("Subject demo_135_02_ring8 calibrated on frames 0..600: 13 of 13 key joints located");
    h.get_by_label("Subject: demo_135_02_ring8");
    // The viewport shows the calibrated skeleton, and it is the subject capture will use.
    h.get_by_label_contains("Fitted skeleton of demo_135_02_ring8: ");
    let subject = {
        let run = h.state().session().unwrap().run.as_ref().unwrap();
        assert_eq!(run.report.command, "calibrate");
        let fitted = run.skeleton.as_ref().unwrap();
        assert_eq!(fitted.frames.len(), 600);
        Arc::clone(&fitted.subject)
    };
    assert!(std::ptr::eq(h.state().subject().unwrap(), subject.as_ref()));
    // Measured 2.21 mm RMS (the command on the same take gives the same subject).
    let residual = subject.file.marker_residual_rms_mm;
    assert!(residual < 5.0, "marker residual {residual:.2} mm RMS");

    // Save subject… writes the file skelcap calibrate would, and it loads back as the same subject.
    h.get_by_label("Process").click();
    h.run();
    h.get_by_label("Save subject…").click();
    h.run();
    let saved = skelcap_engine::calibration::subject::Subject::load(&exports.path().join("subject.json")).unwrap();
    assert_eq!(saved.markers, subject.markers);
    assert_eq!(saved.skeleton.rest_positions(), subject.skeleton.rest_positions());

    h.get_by_label("Run capture").click();
    h.run_steps(2);
    let clock = std::time::Instant::now();
    h.state_mut().wait_for_job();
    eprintln!("demo capture with the calibrated subject: {:.2} s", clock.elapsed().as_secs_f64());
    h.run();
    h.get_by_label_contains("Capture finished: 600 frames");
    let run = h.state().session().unwrap().run.as_ref().unwrap();
    assert_eq!(run.report.command, "capture");
    assert!(Arc::ptr_eq(&run.skeleton.as_ref().unwrap().subject, &subject), "capture ran with the calibrated subject");
    // Measured 97.6% of marker-frames from observations by `skelcap calibrate` + `capture`, the same
    // engine calls (the bundled subject: 97.8%).
    let observed = run.report.identified_percent_overall;
    assert!(observed > 94.0, "{observed:.2}% of marker-frames observed");

    check_bvh_export(&mut h, exports.path());
}

#[test]
fn a_broken_subject_file_is_a_message_and_capture_stays_disabled() {
    let root = tempfile::tempdir().unwrap();
    let exports = tempfile::tempdir().unwrap();
    let broken = root.path().join("broken.json");
    std::fs::write(&broken, "{\"format\": \"something else\"}").unwrap();
    let mut h = demo_harness(root.path(), Some(broken), exports.path());
    h.run();
    h.get_by_label("Subject…").click();
    h.run();
    h.get_by_label_contains("cannot load the subject: ");
    assert!(h.state().subject().is_none());
    h.get_by_label("Run capture").click();
    h.run();
    assert!(h.state().is_idle(), "no capture without a subject");
}
