//! The review an animator can finish (issue 24), driven through the real application by its
//! labels (egui_kittest, no GPU needed), on the demo take captured with its subject:
//! - the queue lists episodes (a marker over a run of frames), not frames: the figures below;
//! - Next (`N`) follows the order shown, selects the episode's marker and moves to its frame;
//! - a verdict's preview names the frames it changes before it is applied;
//! - "Accept all recommended" settles the queue to zero in one step, and one Undo brings all of
//!   it back; the verdicts are project decisions and survive a re-run.

mod cli;

use std::path::{Path, PathBuf};

use egui_kittest::kittest::{NodeT, Queryable};
use egui_kittest::Harness;
use skelcap::gui::files::ScriptedDialogs;
use skelcap::gui::{SkelcapApp, StartOptions};
use skelcap_engine::tracking::review::{episodes, EpisodeConfig};

/// The demo take captured with the demo subject.
fn captured_demo(root: &Path) -> Harness<'static, SkelcapApp> {
    let (take, segments) = skelcap::gui::demo::demo_take(root).unwrap();
    captured(root, take, segments)
}

/// `take` captured with the demo subject (calibrated on the karate take, `assets/subjects`).
fn captured(root: &Path, take: PathBuf, segments: Vec<skelcap::gui::body::SegmentSpec>) -> Harness<'static, SkelcapApp> {
    let subject = skelcap::gui::demo::demo_subject(root).unwrap();
    let mut h = Harness::builder().with_size(egui::vec2(1500.0, 950.0)).build_eframe(move |cc| {
        SkelcapApp::new(
            cc,
            StartOptions {
                take_dir: Some(take),
                body_segments: segments,
                model_markers: Vec::new(),
                dialogs: Box::new(ScriptedDialogs::default()),
                autostart_tracking: false,
            },
        )
    });
    h.state_mut().load_subject(&subject);
    h.state_mut().run_capture();
    h.state_mut().wait_for_job();
    h.run();
    h
}

/// (pending decisions, episodes) of the shown run.
fn queue(h: &Harness<'static, SkelcapApp>) -> (usize, usize) {
    let run = h.state().session().unwrap().run.as_ref().unwrap();
    let pending = run.decisions.iter().filter(|d| d.doubt > 0.0).count();
    (pending, episodes(&run.decisions, run.trajectories.frame_rate, &EpisodeConfig::default()).len())
}

/// The label (or value) text of the one widget whose text contains `part`.
fn text_of(h: &Harness<'static, SkelcapApp>, part: &str) -> String {
    let node = h.get_by_label_contains(part);
    let node = node.accesskit_node();
    if node.role() == egui::accesskit::Role::Label { node.value() } else { node.label() }.unwrap_or_default()
}

/// The selected marker's name, as the side panel says it ("Selected NAME: ...").
fn selected_marker(h: &Harness<'static, SkelcapApp>) -> String {
    let text = text_of(h, "Selected ");
    text.trim_start_matches("Selected ").split(':').next().unwrap_or_default().to_string()
}

#[test]
fn the_review_is_episodes_next_follows_them_and_accept_all_settles_them_in_one_undoable_step() {
    let root = tempfile::tempdir().unwrap();
    let mut h = captured_demo(root.path());
    let (pending, count) = queue(&h);
    eprintln!("demo capture: {pending} decisions to review, {count} episodes");
    assert_eq!((pending, count), (29, 9), "the demo capture's queue");
    h.get_by_label(&format!("Review queue: {count} episodes to look at ({pending} decisions)"));

    // N steps through the episodes in the order listed: each time the frame is the episode's
    // most doubtful one and its marker is the selection.
    let listed: Vec<(String, usize)> = {
        let run = h.state().session().unwrap().run.as_ref().unwrap();
        let first = run.trajectories.first_frame;
        episodes(&run.decisions, run.trajectories.frame_rate, &EpisodeConfig::default())
            .iter()
            .map(|e| (e.marker.clone(), e.peak_frame - first))
            .collect()
    };
    for (k, (marker, frame)) in listed.iter().take(4).enumerate() {
        h.key_press(egui::Key::N);
        h.run();
        assert_eq!(h.state().frame(), *frame, "N #{k} goes to {marker}'s episode");
        assert_eq!(&selected_marker(&h), marker, "N #{k} selects the episode's marker");
    }

    // The shown episode's preview says what a verdict would change, before any is applied.
    let reject = text_of(&h, "Reject: ");
    assert!(reject.starts_with("Reject: un-identifies ") || reject == "Reject: changes no position", "{reject}");
    assert_eq!(queue(&h), (pending, count), "a preview applies nothing");

    // Accepting the shown episode settles it: one fewer.
    h.get_by_label("Accept episode").click();
    h.run();
    assert_eq!(queue(&h).1, count - 1);
    h.get_by_label_contains(&format!("Review queue: {} episodes", count - 1));

    // Accept all recommended: the plan first, then one step to zero; one Undo brings all back.
    h.get_by_label("Accept all recommended…").click();
    h.run();
    let plan = text_of(&h, "Accept all recommended: ");
    assert!(plan.starts_with(&format!("Accept all recommended: {} episodes", count - 1)), "{plan}");
    h.get_by_label("Apply all").click();
    h.run();
    assert_eq!(queue(&h), (0, 0), "accept all leaves nothing to review");
    h.get_by_label("Review queue: 0 episodes to look at (0 decisions)");
    h.get_by_label("Undo").click();
    h.run();
    assert_eq!(queue(&h).1, count - 1, "one Undo brings every episode accept-all settled back");
    h.key_press_modifiers(egui::Modifiers::COMMAND | egui::Modifiers::SHIFT, egui::Key::Z);
    h.run();
    assert_eq!(queue(&h), (0, 0), "Redo settles them again");
    assert!(h.state().decisions().verdicts.len() >= pending, "every decision has its recorded verdict");

    // The verdicts are decisions of the project: a new capture of the take keeps them.
    h.state_mut().run_capture();
    h.state_mut().wait_for_job();
    h.run();
    assert_eq!(queue(&h), (0, 0), "a re-run keeps the verdicts");
}

/// CMU's whole karate take (5,202 frames, 135_02.c3d) filmed by the simulator and captured with
/// the demo subject: the per-frame queue of the issue against episodes. Skips without
/// ../shared/data.
#[test]
fn a_long_take_reviews_in_far_fewer_episodes_than_frames() {
    let Some(c3d) = cli::shared_c3d("cmu/135_02.c3d") else { return };
    let root = tempfile::tempdir().unwrap();
    let take = root.path().join("karate");
    let truth = root.path().join("truth");
    cli::skelcap(&["simulate", "--c3d", c3d.to_str().unwrap(), "--out", take.to_str().unwrap(), "--truth", truth.to_str().unwrap()]);
    let set = skelcap_engine::skeleton::markerset::MarkerSet::cmu41().unwrap();
    let mut h = captured(root.path(), take, skelcap::gui::demo::segments_of(&set));
    let (pending, count) = queue(&h);
    eprintln!("karate capture: {pending} decisions to review, {count} episodes");
    assert_eq!((pending, count), (975, 215), "the karate capture's queue");
    h.get_by_label("Accept all recommended…").click();
    h.run();
    h.get_by_label("Apply all").click();
    h.run();
    assert_eq!(queue(&h), (0, 0));
}
