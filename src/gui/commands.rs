//! Every action the user can take, as one enum with its label and keyboard shortcut: the one
//! table of shortcuts. Menus, buttons and shortcuts all emit these; the application applies them
//! after the frame is drawn. A key press is matched to its command by key and exact modifiers
//! ([`Command::of_key`]), and every press of the frame's input counts ([`Command::from_input`]).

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
    AutoLabel,
    ConfirmBinocular,
    RunTracking,
    LoadSubject,
    SaveSubject,
    RunCalibration,
    RunCapture,
    CancelJob,
    ZoomIn,
    ZoomOut,
    MarkIn,
    MarkOut,
    ClearInOut,
    ToggleLoop,
    SpeedUp,
    SpeedDown,
}

impl Command {
    pub const ALL: [Command; 34] = [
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
        Command::AutoLabel,
        Command::ConfirmBinocular,
        Command::RunTracking,
        Command::LoadSubject,
        Command::SaveSubject,
        Command::RunCalibration,
        Command::RunCapture,
        Command::CancelJob,
        Command::ZoomIn,
        Command::ZoomOut,
        Command::MarkIn,
        Command::MarkOut,
        Command::ClearInOut,
        Command::ToggleLoop,
        Command::SpeedUp,
        Command::SpeedDown,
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
            Command::FrameAll => "Frame the performer",
            Command::LabelMarkers => "Label markers…",
            Command::AutoLabel => "Auto-label",
            Command::ConfirmBinocular => "Confirm matches…",
            Command::RunTracking => "Run tracking",
            Command::LoadSubject => "Subject…",
            Command::SaveSubject => "Save subject…",
            Command::RunCalibration => "Calibrate subject",
            Command::RunCapture => "Run capture",
            Command::CancelJob => "Cancel job",
            Command::ZoomIn => "Zoom in",
            Command::ZoomOut => "Zoom out",
            Command::MarkIn => "Set in",
            Command::MarkOut => "Set out",
            Command::ClearInOut => "Clear in/out",
            Command::ToggleLoop => "Loop",
            Command::SpeedUp => "Faster",
            Command::SpeedDown => "Slower",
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
            Command::ZoomIn => plain(Key::Equals),
            Command::ZoomOut => plain(Key::Minus),
            Command::MarkIn => plain(Key::I),
            Command::MarkOut => plain(Key::O),
            Command::ClearInOut => Some(KeyboardShortcut::new(Modifiers::ALT, Key::X)),
            Command::ToggleLoop => Some(KeyboardShortcut::new(Modifiers::SHIFT, Key::L)),
            Command::SpeedUp => plain(Key::CloseBracket),
            Command::SpeedDown => plain(Key::OpenBracket),
            Command::AutoLabel
            | Command::LoadSubject
            | Command::SaveSubject
            | Command::OpenC3d
            | Command::OpenProject
            | Command::ExportC3d
            | Command::ExportBvh
            | Command::ExportGlb
            | Command::ExportCsv => None,
        }
    }

    /// Whether holding the key down repeats the command (stepping and scrubbing do; a run, an
    /// undo or a dialog does not fire again from a key held a little long).
    pub fn repeats(self) -> bool {
        matches!(self, Command::StepForward | Command::StepBackward | Command::Undo | Command::Redo | Command::ZoomIn | Command::ZoomOut)
    }

    /// The command a key press is the shortcut of: the key, and the modifiers exactly (Ctrl+Shift+Z
    /// is Redo, never Undo; Ctrl+Alt+R is Calibrate, never Run tracking). On macOS ⌘ stands for
    /// Ctrl, as egui's `COMMAND` does.
    pub fn of_key(key: egui::Key, modifiers: Modifiers) -> Option<Command> {
        Command::ALL.into_iter().find(|c| c.shortcut().is_some_and(|s| s.logical_key == key && modifiers.matches_exact(s.modifiers)))
    }

    /// Commands whose shortcuts were pressed this frame, one per key press and in the order
    /// pressed (ten quick → presses between two repaints are ten steps), each press consumed.
    /// Plain-key shortcuts are skipped while a text field has the keyboard (typing a filter must
    /// not scrub the take), and so are they when `modified_only` (a dialog is open and the plain
    /// keys are its own; Ctrl+Z still undoes).
    pub fn from_input(ctx: &egui::Context, modified_only: bool) -> Vec<Command> {
        let plain_allowed = !modified_only && !ctx.egui_wants_keyboard_input();
        let mut commands = Vec::new();
        ctx.input_mut(|input| {
            input.events.retain(|event| {
                let egui::Event::Key { key, pressed: true, repeat, modifiers, .. } = event else { return true };
                let Some(command) = Command::of_key(*key, *modifiers) else { return true };
                let plain = command.shortcut().is_some_and(|s| s.modifiers.is_none());
                if plain && !plain_allowed {
                    return true;
                }
                if !*repeat || command.repeats() {
                    commands.push(command);
                }
                false
            });
        });
        commands
    }

    /// [`Command::from_input`] with every shortcut allowed (no dialog open).
    pub fn from_shortcuts(ctx: &egui::Context) -> Vec<Command> {
        Command::from_input(ctx, false)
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

    /// Every shortcut of the table names its own command, and no other modifier set does.
    #[test]
    fn each_key_press_is_exactly_one_command() {
        for command in Command::ALL {
            let Some(s) = command.shortcut() else { continue };
            assert_eq!(Command::of_key(s.logical_key, s.modifiers), Some(command), "{}", command.label());
        }
        let ctrl_shift = Modifiers::COMMAND | Modifiers::SHIFT;
        assert_eq!(Command::of_key(Key::Z, ctrl_shift), Some(Command::Redo));
        assert_eq!(Command::of_key(Key::Z, Modifiers::COMMAND), Some(Command::Undo));
        assert_eq!(Command::of_key(Key::R, ctrl_shift), Some(Command::RunCapture));
        assert_eq!(Command::of_key(Key::R, Modifiers::COMMAND | Modifiers::ALT), Some(Command::RunCalibration));
        assert_eq!(Command::of_key(Key::R, Modifiers::COMMAND), Some(Command::RunTracking));
        assert_eq!(Command::of_key(Key::ArrowRight, Modifiers::SHIFT), None);
        assert_eq!(Command::of_key(Key::Z, Modifiers::ALT), None);
        // The timeline's keys: I/O mark in and out (Ctrl+O still opens a take), Shift+L loops
        // (L alone still labels), = and - zoom, [ and ] change speed, Alt+X clears in/out.
        assert_eq!(Command::of_key(Key::I, Modifiers::NONE), Some(Command::MarkIn));
        assert_eq!(Command::of_key(Key::O, Modifiers::NONE), Some(Command::MarkOut));
        assert_eq!(Command::of_key(Key::O, Modifiers::COMMAND), Some(Command::OpenTake));
        assert_eq!(Command::of_key(Key::L, Modifiers::SHIFT), Some(Command::ToggleLoop));
        assert_eq!(Command::of_key(Key::L, Modifiers::NONE), Some(Command::LabelMarkers));
        assert_eq!(Command::of_key(Key::Equals, Modifiers::NONE), Some(Command::ZoomIn));
        assert_eq!(Command::of_key(Key::Minus, Modifiers::NONE), Some(Command::ZoomOut));
        assert_eq!(Command::of_key(Key::CloseBracket, Modifiers::NONE), Some(Command::SpeedUp));
        assert_eq!(Command::of_key(Key::OpenBracket, Modifiers::NONE), Some(Command::SpeedDown));
        assert_eq!(Command::of_key(Key::X, Modifiers::ALT), Some(Command::ClearInOut));
        assert_eq!(Command::of_key(Key::I, Modifiers::SHIFT), None);
    }
}
