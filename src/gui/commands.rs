//! Every action the user can take, as one enum with its label and keyboard shortcut. Menus,
//! buttons and shortcuts all emit these; the application applies them after the frame is drawn.

use egui::{Key, KeyboardShortcut, Modifiers};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Command {
    OpenTake,
    OpenC3d,
    OpenProject,
    SaveProject,
    ExportC3d,
    ExportBvh,
    ExportGlb,
    ExportCsv,
    Undo,
    Redo,
    PlayPause,
    StepForward,
    StepBackward,
    FirstFrame,
    LastFrame,
    NextReview,
    FrameAll,
    LabelMarkers,
    ConfirmBinocular,
    RunTracking,
    LoadSubject,
    SaveSubject,
    RunCalibration,
    RunCapture,
    CancelJob,
}

impl Command {
    pub const ALL: [Command; 25] = [
        Command::OpenTake,
        Command::OpenC3d,
        Command::OpenProject,
        Command::SaveProject,
        Command::ExportC3d,
        Command::ExportBvh,
        Command::ExportGlb,
        Command::ExportCsv,
        Command::Undo,
        Command::Redo,
        Command::PlayPause,
        Command::StepForward,
        Command::StepBackward,
        Command::FirstFrame,
        Command::LastFrame,
        Command::NextReview,
        Command::FrameAll,
        Command::LabelMarkers,
        Command::ConfirmBinocular,
        Command::RunTracking,
        Command::LoadSubject,
        Command::SaveSubject,
        Command::RunCalibration,
        Command::RunCapture,
        Command::CancelJob,
    ];

    /// The text of its menu entry or button (tests click by these).
    pub fn label(self) -> &'static str {
        match self {
            Command::OpenTake => "Open take…",
            Command::OpenC3d => "Open C3D…",
            Command::OpenProject => "Open project…",
            Command::SaveProject => "Save project",
            Command::ExportC3d => "Export C3D…",
            Command::ExportBvh => "Export BVH…",
            Command::ExportGlb => "Export glTF…",
            Command::ExportCsv => "Export CSV…",
            Command::Undo => "Undo",
            Command::Redo => "Redo",
            Command::PlayPause => "Play/Pause",
            Command::StepForward => "Step forward",
            Command::StepBackward => "Step back",
            Command::FirstFrame => "First frame",
            Command::LastFrame => "Last frame",
            Command::NextReview => "Next review",
            Command::FrameAll => "Frame all",
            Command::LabelMarkers => "Label markers…",
            Command::ConfirmBinocular => "Confirm matches…",
            Command::RunTracking => "Run tracking",
            Command::LoadSubject => "Subject…",
            Command::SaveSubject => "Save subject…",
            Command::RunCalibration => "Calibrate subject",
            Command::RunCapture => "Run capture",
            Command::CancelJob => "Cancel job",
        }
    }

    pub fn shortcut(self) -> Option<KeyboardShortcut> {
        let cmd = |key| Some(KeyboardShortcut::new(Modifiers::COMMAND, key));
        let plain = |key| Some(KeyboardShortcut::new(Modifiers::NONE, key));
        match self {
            Command::OpenTake => cmd(Key::O),
            Command::SaveProject => cmd(Key::S),
            Command::Undo => cmd(Key::Z),
            Command::Redo => Some(KeyboardShortcut::new(Modifiers::COMMAND | Modifiers::SHIFT, Key::Z)),
            Command::PlayPause => plain(Key::Space),
            Command::StepForward => plain(Key::ArrowRight),
            Command::StepBackward => plain(Key::ArrowLeft),
            Command::FirstFrame => plain(Key::Home),
            Command::LastFrame => plain(Key::End),
            Command::NextReview => plain(Key::N),
            Command::FrameAll => plain(Key::F),
            Command::LabelMarkers => plain(Key::L),
            Command::ConfirmBinocular => plain(Key::B),
            Command::RunTracking => cmd(Key::R),
            Command::CancelJob => plain(Key::Escape),
            Command::RunCapture => Some(KeyboardShortcut::new(Modifiers::COMMAND | Modifiers::SHIFT, Key::R)),
            Command::RunCalibration => Some(KeyboardShortcut::new(Modifiers::COMMAND | Modifiers::ALT, Key::R)),
            Command::LoadSubject
            | Command::SaveSubject
            | Command::OpenC3d
            | Command::OpenProject
            | Command::ExportC3d
            | Command::ExportBvh
            | Command::ExportGlb
            | Command::ExportCsv => None,
        }
    }

    /// Commands whose shortcut was pressed this frame. Plain-key shortcuts are skipped while a
    /// text field has the keyboard (typing a filter must not scrub the take).
    pub fn from_shortcuts(ctx: &egui::Context) -> Vec<Command> {
        let typing = ctx.egui_wants_keyboard_input();
        ctx.input_mut(|input| {
            Command::ALL
                .into_iter()
                .filter(|c| match c.shortcut() {
                    Some(s) if typing && s.modifiers.is_none() => false,
                    Some(s) => input.consume_shortcut(&s),
                    None => false,
                })
                .collect()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_and_shortcuts_are_unique() {
        let mut labels: Vec<_> = Command::ALL.iter().map(|c| c.label()).collect();
        labels.sort();
        labels.dedup();
        assert_eq!(labels.len(), Command::ALL.len());
        let mut shortcuts: Vec<_> = Command::ALL.iter().filter_map(|c| c.shortcut()).map(|s| format!("{s:?}")).collect();
        let n = shortcuts.len();
        shortcuts.sort();
        shortcuts.dedup();
        assert_eq!(shortcuts.len(), n);
    }
}
