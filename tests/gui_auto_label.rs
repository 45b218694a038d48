//! "Auto-label" in the GUI (issue 21), driven through the real application (egui_kittest) on the
//! demo take with its labels removed and the demo subject loaded: one click labels the first
//! frame; every label it gives is the take's own (the same marker within a point's reach of the
//! reference labels.csv), the labelling dialog then lists only what it left, and one Undo takes
//! the labels back. Without a subject the command is refused with a message, not a silent no-op.

use egui_kittest::kittest::Queryable;
use egui_kittest::Harness;
use skelcap::gui::files::ScriptedDialogs;
use skelcap::gui::{SkelcapApp, StartOptions};

#[test]
fn auto_label_labels_the_first_frame_as_the_takes_own_labels_and_undo_takes_them_back() {
    let root = tempfile::tempdir().unwrap();
    let (take, segments) = skelcap::gui::demo::demo_take(root.path()).unwrap();
    let manifest = std::fs::read_to_string(take.join("take.toml")).unwrap();
    std::fs::write(take.join("take.toml"), manifest.replace("labels = \"labels.csv\"\n", "")).unwrap();
    std::fs::rename(take.join("labels.csv"), root.path().join("reference_labels.csv")).unwrap();
    let reference = skelcap_engine::io::labels::read_csv(&root.path().join("reference_labels.csv"), 1.0).unwrap();
    let set = skelcap_engine::skeleton::markerset::MarkerSet::cmu41().unwrap();
    let model_markers = skelcap::gui::label_markers_dialog::marker_set_choices(&set);
    let dir = take.clone();
    let mut h = Harness::builder().with_size(egui::vec2(1500.0, 950.0)).build_eframe(move |cc| {
        SkelcapApp::new(
            cc,
            StartOptions {
                take_dir: Some(dir),
                body_segments: segments,
                model_markers,
                dialogs: Box::new(ScriptedDialogs::default()),
                autostart_tracking: false,
            },
        )
    });
    h.run();
    assert!(h.state().decisions().labels.is_empty());

    // No subject yet: refused with a message.
    h.state_mut().auto_label();
    h.run();
    h.get_by_label_contains("Auto-label needs an open take and a loaded subject");

    let subject = skelcap::gui::demo::demo_subject(root.path()).unwrap();
    h.state_mut().load_subject(&subject);
    h.run();
    h.get_by_label("Auto-label").click();
    h.run();
    let given = h.state().decisions().labels.clone();
    eprintln!("auto-label gave {} of {} labels", given.len(), reference.len());
    // Measured on the demo take: all 41 of its markers, every one the take's own.
    assert!(given.len() >= 38, "only {} labels", given.len());
    // Right when the reference label nearest the labelled point is the same marker (the take's
    // labels.csv places markers where a person clicked, not on the reconstructed points).
    for label in &given {
        let at = glam::DVec3::from_array(label.position);
        let nearest = reference.iter().min_by(|a, b| (a.position - at).length().total_cmp(&(b.position - at).length())).unwrap();
        assert_eq!(nearest.marker, label.marker, "{} labelled on the point nearest {}'s label", label.marker, nearest.marker);
        assert_eq!(label.joint, nearest.joint, "{}", label.marker);
    }
    h.get_by_label_contains(&format!("Auto-label: {} of 41 markers labelled in the first frame", given.len()));
    // The dialog lists what is left.
    h.get_by_label("Label markers…").click();
    h.run();
    let left = 41 - given.len();
    if left == 0 {
        h.get_by_label_contains("Every first-frame point is labelled.");
    } else {
        h.get_by_label_contains(&format!("Still unlabelled: {left} points, {left} names"));
    }

    // One undoable step.
    h.key_press(egui::Key::Escape);
    h.run();
    h.get_by_label("Undo").click();
    h.run();
    assert!(h.state().decisions().labels.is_empty(), "Undo takes the automatic labels back");
}
