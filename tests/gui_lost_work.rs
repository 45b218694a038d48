//! The bugs that lost work or did the wrong thing (issue 24), each driven through the real
//! application by its labels and keys (egui_kittest, no GPU needed):
//! - closing the Label dialog on a fully labelled take keeps the capture, and a run that replaces
//!   a result (tracking after a capture) is undone back to it;
//! - shortcuts match their exact modifiers (Ctrl+Shift+Z redoes, Ctrl+Shift+R captures,
//!   Ctrl+Alt+R calibrates), every shortcut of the command table triggers exactly its command, and
//!   Ctrl+Z undoes while the confirm dialog is open;
//! - ten quick → presses in one frame step ten frames;
//! - one Reject refuses that match only: the marker is identified again in the later frames.

mod common;

use std::path::{Path, PathBuf};

use egui::{Key, Modifiers};
use egui_kittest::kittest::Queryable;
use egui_kittest::Harness;
use skelcap::gui::commands::Command;
use skelcap::gui::files::FileDialogs;
use skelcap::gui::{SkelcapApp, StartOptions};

/// Answers every save dialog with the suggested name in `dir`, every open dialog with `open`.
struct Dialogs {
    dir: PathBuf,
    open: Option<PathBuf>,
}

impl FileDialogs for Dialogs {
    fn pick_folder(&mut self, _title: &str) -> Option<PathBuf> {
        None
    }
    fn pick_file(&mut self, _title: &str, _extensions: &[&str]) -> Option<PathBuf> {
        self.open.clone()
    }
    fn save_file(&mut self, _title: &str, default_name: &str, _extensions: &[&str]) -> Option<PathBuf> {
        Some(self.dir.join(default_name))
    }
}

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
                dialogs: Box::new(Dialogs { dir, open }),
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
    assert_eq!(checked, 17, "shortcuts in the table");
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
    assert!(!h.state().is_idle(), "Ctrl+Alt+R started no calibration");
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
