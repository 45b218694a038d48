//! The Edit panel driven through the real application by its labels (egui_kittest, no GPU): on
//! the demo clip (real CMU markers) opened as a C3D with a gap cut into LFHD,
//! - a rigid-body fill of the gap (the headband's other three markers), undone and redone;
//! - a delete over another range, and an unlabel (its sample shown as an unlabelled point), undone;
//! - the C3D exported and re-read holds the filled samples and not the deleted ones, and the BVH
//!   of the drawn body moves with the fill;
//! - a capture re-run on the file gets both edits again (the project's decisions, not the run's),
//!   and its markers.csv has them.

mod gui_steps;
use gui_steps::{export, set_in_out};

use std::path::Path;

use egui::{Key, Modifiers};
use egui_kittest::kittest::Queryable;
use egui_kittest::Harness;
use skelcap::gui::app::Item;
use skelcap::gui::files::ScriptedDialogs;
use skelcap::gui::{SkelcapApp, StartOptions};
use skelcap_engine::io::c3d::C3dPoints;
use skelcap_engine::io::trajectories::Source;

const GAP: std::ops::Range<usize> = 100..130;
const DELETED: std::ops::Range<usize> = 200..210;

/// The rows of `marker` in `frames` of the shown run: present, and whether predicted.
fn rows(h: &Harness<'static, SkelcapApp>, marker: &str, frames: std::ops::Range<usize>) -> Vec<Option<(glam::DVec3, bool)>> {
    let run = h.state().session().unwrap().run.as_ref().unwrap();
    let m = run.trajectories.marker_index(marker).unwrap();
    frames.map(|f| run.trajectories.get(f, m).map(|s| (s.position, s.source == Source::Predicted))).collect()
}

/// Worst distance of the run's `marker` from the clip's own samples over `frames`.
fn worst_error(h: &Harness<'static, SkelcapApp>, clip: &C3dPoints, marker: &str, frames: std::ops::Range<usize>) -> f64 {
    let p = clip.point_index(marker).unwrap();
    rows(h, marker, frames.clone())
        .iter()
        .zip(frames)
        .map(|(row, f)| row.unwrap().0.distance(clip.position(f, p).unwrap()))
        .fold(0.0, f64::max)
}

#[test]
fn fill_a_gap_undo_redo_delete_export_and_rerun() {
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().to_path_buf();
    let clip = C3dPoints::read(&Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/clips/135_02_clip.c3d")).unwrap();
    let mut gappy = clip.clone();
    let lfhd = clip.point_index("LFHD").unwrap();
    for f in GAP {
        gappy.positions[f * clip.labels.len() + lfhd] = glam::DVec3::NAN;
    }
    let path = dir.join("gappy.c3d");
    gappy.write(&path).unwrap();
    let subject = skelcap::gui::demo::demo_subject(&dir).unwrap();
    let (_, segments) = skelcap::gui::demo::demo_take(&dir).unwrap();
    let exports = dir.clone();
    let mut h = Harness::builder().with_size(egui::vec2(1500.0, 1100.0)).build_eframe(move |cc| {
        SkelcapApp::new(
            cc,
            StartOptions {
                take_dir: None,
                body_segments: segments,
                model_markers: Vec::new(),
                dialogs: Box::new(ScriptedDialogs { save_dir: Some(exports), ..Default::default() }),
                autostart_tracking: false,
            },
        )
    });
    h.state_mut().open_c3d(&path);
    h.run();
    let m = h.state().session().unwrap().run.as_ref().unwrap().trajectories.marker_index("LFHD").unwrap();
    h.state_mut().select(Some(Item::Marker(m)));
    h.run();
    assert!(rows(&h, "LFHD", GAP).iter().all(Option::is_none));

    // Fill the gap from the headband: every frame, within a millimetre or two of the real samples.
    set_in_out(&mut h, GAP.start, GAP.end - 1);
    h.get_by_label("Fill: rigid body").click();
    h.run();
    h.get_by_label("Edit: fill LFHD over frames 100..130 by rigid body of LBHD, RBHD, RFHD: 30 frames filled, 0 left unfilled");
    let filled = rows(&h, "LFHD", GAP);
    assert!(filled.iter().all(|r| r.is_some_and(|(_, predicted)| predicted)), "every gap frame filled, marked predicted");
    let error = worst_error(&h, &clip, "LFHD", GAP);
    assert!(error < 2.0, "the rigid-body fill is {error:.2} mm from the real LFHD at worst");
    eprintln!("GUI rigid-body fill of LFHD over frames 100..130: {error:.2} mm from the real samples at worst");

    // Undo takes the fill away; Ctrl+Shift+Z brings the same samples back.
    h.get_by_label("Undo").click();
    h.run();
    h.get_by_label_contains("Undid: fill LFHD over frames 100..130");
    assert!(rows(&h, "LFHD", GAP).iter().all(Option::is_none), "Undo kept the fill");
    assert!(h.state().decisions().edits.is_empty());
    h.key_press_modifiers(Modifiers::COMMAND | Modifiers::SHIFT, Key::Z);
    h.run();
    assert_eq!(rows(&h, "LFHD", GAP), filled, "Redo did not restore the fill");

    // Delete LFHD over frames 200..209.
    set_in_out(&mut h, DELETED.start, DELETED.end - 1);
    h.get_by_label("Delete").click();
    h.run();
    h.get_by_label("Edit: delete LFHD over frames 200..210: 10 samples changed, 0 unlabelled");
    assert!(rows(&h, "LFHD", DELETED).iter().all(Option::is_none));
    assert_eq!(h.state().decisions().edits.len(), 2);

    // Unlabel at frame 300: LFHD goes, its sample stays in view as an unlabelled point.
    set_in_out(&mut h, 300, 300);
    let sample = rows(&h, "LFHD", 300..301)[0].unwrap().0.as_vec3();
    h.get_by_label("Unlabel").click();
    h.run();
    h.get_by_label("Edit: unlabel LFHD over frames 300..301: 1 samples changed, 1 unlabelled");
    let view = h.state().frame_view();
    assert!(!view.items.contains(&Item::Marker(m)));
    let shown = view.items.iter().zip(&view.draws).any(|(item, draw)| matches!(item, Item::Point(_)) && draw.position == sample);
    assert!(shown, "the unlabelled sample is not shown as an unlabelled point");
    h.get_by_label("Undo").click();
    h.run();
    assert!(h.state().frame_view().items.contains(&Item::Marker(m)));

    // The exported C3D holds the edits.
    export(&mut h, "Export C3D…");
    let exported = C3dPoints::read(&dir.join("markers.c3d")).unwrap();
    let p = exported.point_index("LFHD").unwrap();
    for (f, row) in GAP.zip(&filled) {
        let back = exported.position(f, p).unwrap_or_else(|| panic!("frame {f}: the exported LFHD has no filled sample"));
        assert!(back.distance(row.unwrap().0) < 0.01, "frame {f}: exported {back}, filled {:?}", row.unwrap().0);
    }
    assert!(DELETED.clone().all(|f| exported.position(f, p).is_none()), "the deleted frames were exported");
    assert!(exported.position(DELETED.end, p).is_some());

    // The BVH of the drawn body (this run fitted no skeleton) moves the head with the filled
    // LFHD: its gap frames differ from those of the same export with the fill undone, and the
    // frames no edit touched are the same.
    export(&mut h, "Export BVH…");
    let with_fill = std::fs::read_to_string(dir.join("motion.bvh")).unwrap();
    h.get_by_label("Undo").click();
    h.run();
    h.get_by_label("Undo").click();
    h.run();
    export(&mut h, "Export BVH…");
    let without = std::fs::read_to_string(dir.join("motion.bvh")).unwrap();
    let motion =
        |text: &str| -> Vec<String> { text.lines().skip_while(|l| !l.starts_with("Frame Time")).skip(1).map(String::from).collect() };
    let (a, b) = (motion(&with_fill), motion(&without));
    assert_eq!(a.len(), clip.frame_count);
    assert!(GAP.clone().all(|f| a[f] != b[f]), "the BVH does not carry the fill");
    assert!((0..GAP.start).chain(GAP.end..DELETED.start).all(|f| a[f] == b[f]), "frames no edit touched changed");
    h.key_press_modifiers(Modifiers::COMMAND | Modifiers::SHIFT, Key::Z);
    h.run();
    h.key_press_modifiers(Modifiers::COMMAND | Modifiers::SHIFT, Key::Z);
    h.run();
    assert_eq!(h.state().decisions().edits.len(), 2);

    // A capture re-run on the file (which has the gap) gets the edits again.
    h.state_mut().load_subject(&subject);
    h.run();
    h.get_by_label("Run capture").click();
    h.run_steps(1);
    h.state_mut().wait_for_job();
    h.run();
    h.get_by_label_contains("Capture finished: ");
    let session = h.state().session().unwrap();
    assert_eq!(session.run.as_ref().unwrap().report.command, "capture");
    assert!(session.edit_outcomes.iter().all(Result::is_ok), "{:?}", session.edit_outcomes);
    assert!(rows(&h, "LFHD", DELETED).iter().all(Option::is_none), "the re-run brought the deleted samples back");
    assert!(rows(&h, "LFHD", GAP).iter().all(|r| r.is_some_and(|(_, predicted)| predicted)));
    let error = worst_error(&h, &clip, "LFHD", GAP);
    assert!(error < 2.0, "after the re-run the fill is {error:.2} mm from the real LFHD at worst");

    // Its markers.csv has the filled rows (predicted, no view) and none in the deleted frames.
    export(&mut h, "Export CSV…");
    let csv = std::fs::read_to_string(dir.join("markers.csv")).unwrap();
    let lfhd_rows: Vec<(usize, &str)> = csv
        .lines()
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f.get(1) == Some(&"LFHD")).then(|| (f[0].parse().unwrap(), f[5]))
        })
        .collect();
    assert!(GAP.clone().all(|f| lfhd_rows.contains(&(f, "predicted"))), "markers.csv lacks a filled row");
    assert!(!lfhd_rows.iter().any(|(f, _)| DELETED.contains(f)), "markers.csv has a deleted row");
    assert_eq!(lfhd_rows.len(), clip.frame_count - DELETED.len());
}
