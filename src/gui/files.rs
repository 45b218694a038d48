//! File dialogs: the desktop's native ones behind a trait (so tests inject a fake), and the
//! in-app chooser the application falls back to when no native one can be shown.
//!
//! rfd's native dialog on Linux goes through the desktop portal, else zenity; with neither it
//! answers "cancel" at once, exactly as a user cancelling would. [`RfdDialogs`] tells the two
//! apart ([`FileDialogs::unavailable`]): before asking, there is no session bus to reach a portal
//! on and no zenity on the PATH; after asking, the "cancel" came back sooner than a person can
//! cancel ([`NATIVE_MIN_ANSWER_SECS`]). Either way the application shows its own chooser
//! ([`InAppChooser`]) instead, and says why; it is never silent.
//! `SKELCAP_FILE_DIALOG=in-app` forces the in-app chooser.

use std::path::{Path, PathBuf};

/// A native dialog that answers "cancel" within this many seconds did not show: no person
/// cancels a file dialog that fast (a reaction takes ~0.2 s, finding the button longer).
pub const NATIVE_MIN_ANSWER_SECS: f64 = 0.3;

/// The environment variable that forces the in-app chooser (value `in-app`).
pub const FORCE_IN_APP_VAR: &str = "SKELCAP_FILE_DIALOG";

/// What the application asks the user for.
pub trait FileDialogs {
    /// A folder to open (a take).
    fn pick_folder(&mut self, title: &str) -> Option<PathBuf>;
    /// An existing file with one of `extensions`.
    fn pick_file(&mut self, title: &str, extensions: &[&str]) -> Option<PathBuf>;
    /// Where to write a file, suggesting `default_name`.
    fn save_file(&mut self, title: &str, default_name: &str, extensions: &[&str]) -> Option<PathBuf>;
    /// Why no native dialog can be shown (None: it can). Asked before a dialog and again after
    /// one answered None, to tell a dialog that never showed from a user who cancelled.
    fn unavailable(&self) -> Option<String> {
        None
    }
}

/// Dialogs answered in advance, for a headless run of the application (the GUI tests, the GUI
/// bench): every "open file" answers `open`, every "save" the suggested name in `save_dir`, no
/// folder is picked, and `unavailable` says why no native dialog can be shown (None: they can).
#[derive(Debug, Clone, Default)]
pub struct ScriptedDialogs {
    pub open: Option<PathBuf>,
    pub save_dir: Option<PathBuf>,
    pub unavailable: Option<String>,
}

impl FileDialogs for ScriptedDialogs {
    fn pick_folder(&mut self, _title: &str) -> Option<PathBuf> {
        None
    }
    fn pick_file(&mut self, _title: &str, _extensions: &[&str]) -> Option<PathBuf> {
        self.open.clone()
    }
    fn save_file(&mut self, _title: &str, default_name: &str, _extensions: &[&str]) -> Option<PathBuf> {
        self.save_dir.as_ref().map(|dir| dir.join(default_name))
    }
    fn unavailable(&self) -> Option<String> {
        self.unavailable.clone()
    }
}

/// The desktop's dialogs through rfd (xdg-portal on Linux, else zenity).
#[derive(Debug, Default)]
pub struct RfdDialogs {
    /// `SKELCAP_FILE_DIALOG=in-app` was set.
    forced: bool,
    /// The last dialog answered "cancel" too fast to have been shown.
    failed_fast: bool,
}

impl RfdDialogs {
    /// The native dialogs, unless the environment forces the in-app chooser.
    pub fn new() -> Self {
        Self { forced: std::env::var(FORCE_IN_APP_VAR).is_ok_and(|v| v == "in-app"), failed_fast: false }
    }

    /// Run one native dialog, noting whether its "cancel" came too fast to be a person's.
    fn timed(&mut self, ask: impl FnOnce() -> Option<PathBuf>) -> Option<PathBuf> {
        let clock = std::time::Instant::now();
        let answer = ask();
        self.failed_fast = answer.is_none() && clock.elapsed().as_secs_f64() < NATIVE_MIN_ANSWER_SECS;
        answer
    }
}

/// Whether a program is on the PATH.
fn on_path(program: &str) -> bool {
    std::env::var_os("PATH").is_some_and(|paths| std::env::split_paths(&paths).any(|dir| dir.join(program).is_file()))
}

/// Whether a D-Bus session bus (where a desktop portal would listen) can be reached: its address
/// is set, or the default socket in the runtime folder exists.
fn session_bus() -> bool {
    std::env::var_os("DBUS_SESSION_BUS_ADDRESS").is_some()
        || std::env::var_os("XDG_RUNTIME_DIR").is_some_and(|dir| Path::new(&dir).join("bus").exists())
}

impl FileDialogs for RfdDialogs {
    fn pick_folder(&mut self, title: &str) -> Option<PathBuf> {
        self.timed(|| rfd::FileDialog::new().set_title(title).pick_folder())
    }

    fn pick_file(&mut self, title: &str, extensions: &[&str]) -> Option<PathBuf> {
        self.timed(|| rfd::FileDialog::new().set_title(title).add_filter(extensions.join(", "), extensions).pick_file())
    }

    fn save_file(&mut self, title: &str, default_name: &str, extensions: &[&str]) -> Option<PathBuf> {
        self.timed(|| {
            rfd::FileDialog::new().set_title(title).set_file_name(default_name).add_filter(extensions.join(", "), extensions).save_file()
        })
    }

    fn unavailable(&self) -> Option<String> {
        if self.forced {
            return Some(format!("{FORCE_IN_APP_VAR}=in-app is set"));
        }
        if cfg!(target_os = "linux") && !session_bus() && !on_path("zenity") {
            return Some("no desktop portal (no D-Bus session bus) and no zenity".into());
        }
        self.failed_fast.then(|| "the desktop's file dialog closed at once without showing (no portal file chooser, no zenity)".into())
    }
}

/// What a file dialog is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChooserKind {
    Folder,
    Open,
    Save,
}

/// The in-app file chooser: the folder's listing (folders first, then the files with one of the
/// extensions), the folder above, a name field, OK and Cancel. (egui_file 0.29 fits egui 0.37,
/// but draws emoji in its titles and listing that egui's bundled fonts do not have: boxes in the
/// window, a panic under kittest's glyph check; egui-file-dialog 0.15 needs egui 0.36.)
pub struct InAppChooser {
    kind: ChooserKind,
    title: String,
    folder: PathBuf,
    name: String,
    extensions: Vec<String>,
    /// The folder's entries: (name, is a folder), or why it cannot be read.
    listing: Result<Vec<(String, bool)>, String>,
}

/// How the in-app chooser ended this frame.
#[derive(Debug, Clone, PartialEq)]
pub enum ChooserAnswer {
    Chosen(PathBuf),
    Cancelled,
}

impl InAppChooser {
    /// Open a chooser of `kind` in `folder`, suggesting `default_name` (a save) and listing the
    /// folders and the files with one of `extensions` (all files when empty).
    pub fn open(kind: ChooserKind, title: &str, folder: &Path, default_name: &str, extensions: &[&str]) -> Self {
        let mut chooser = Self {
            kind,
            title: title.to_string(),
            folder: folder.to_path_buf(),
            name: default_name.to_string(),
            extensions: extensions.iter().map(|e| e.to_string()).collect(),
            listing: Ok(Vec::new()),
        };
        chooser.read_folder();
        chooser
    }

    fn read_folder(&mut self) {
        let wanted = |name: &str| {
            self.extensions.is_empty()
                || Path::new(name)
                    .extension()
                    .and_then(|e| e.to_str())
                    .is_some_and(|e| self.extensions.iter().any(|x| x.eq_ignore_ascii_case(e)))
        };
        self.listing = std::fs::read_dir(&self.folder).map_err(|e| format!("{}: {e}", self.folder.display())).map(|entries| {
            let mut listing: Vec<(String, bool)> = entries
                .flatten()
                .filter_map(|entry| {
                    let name = entry.file_name().to_string_lossy().into_owned();
                    let is_dir = entry.path().is_dir();
                    (!name.starts_with('.') && (is_dir || (self.kind != ChooserKind::Folder && wanted(&name)))).then_some((name, is_dir))
                })
                .collect();
            listing.sort_by(|a, b| b.1.cmp(&a.1).then_with(|| a.0.to_lowercase().cmp(&b.0.to_lowercase())));
            listing
        });
    }

    fn enter(&mut self, folder: PathBuf) {
        self.folder = folder;
        if self.kind != ChooserKind::Save {
            self.name.clear();
        }
        self.read_folder();
    }

    /// What OK would answer now (None: nothing to answer yet).
    fn target(&self) -> Option<PathBuf> {
        match (self.kind, self.name.trim()) {
            (ChooserKind::Folder, "") => Some(self.folder.clone()),
            (_, "") => None,
            (_, name) => Some(self.folder.join(name)),
        }
    }

    /// Draw it; the answer once the user has chosen or cancelled.
    pub fn show(&mut self, ctx: &egui::Context) -> Option<ChooserAnswer> {
        let mut answer = None;
        let mut enter = None;
        let mut open = true;
        egui::Window::new(self.title.clone()).collapsible(false).default_width(460.0).open(&mut open).show(ctx, |ui| {
            ui.weak("The in-app file chooser (no native file dialog could be shown).");
            ui.horizontal(|ui| {
                if ui.add_enabled(self.folder.parent().is_some(), egui::Button::new("Up")).clicked() {
                    enter = self.folder.parent().map(Path::to_path_buf);
                }
                ui.label(self.folder.display().to_string());
            });
            egui::ScrollArea::vertical().max_height(260.0).id_salt("chooser listing").show(ui, |ui| match &self.listing {
                Ok(listing) if listing.is_empty() => {
                    ui.weak("(nothing here)");
                }
                Ok(listing) => {
                    for (name, is_dir) in listing {
                        let text = if *is_dir { format!("{name}/") } else { name.clone() };
                        let r = ui.selectable_label(!*is_dir && *name == self.name, text);
                        if *is_dir && r.clicked() {
                            enter = Some(self.folder.join(name));
                        } else if r.clicked() {
                            self.name.clone_from(name);
                        } else if r.double_clicked() {
                            answer = Some(ChooserAnswer::Chosen(self.folder.join(name)));
                        }
                    }
                }
                Err(e) => {
                    ui.colored_label(egui::Color32::from_rgb(255, 110, 100), e);
                }
            });
            if self.kind != ChooserKind::Folder {
                ui.horizontal(|ui| {
                    let label = ui.label("Name:");
                    ui.add(egui::TextEdit::singleline(&mut self.name).id_salt("chooser name")).labelled_by(label.id);
                });
            }
            ui.horizontal(|ui| {
                let ok = match self.kind {
                    ChooserKind::Folder => "Open folder",
                    ChooserKind::Open => "Open",
                    ChooserKind::Save => "Save",
                };
                let target = self.target();
                if ui.add_enabled(target.is_some(), egui::Button::new(ok)).clicked() {
                    answer = target.map(ChooserAnswer::Chosen);
                }
                if ui.button("Cancel").clicked() {
                    answer = Some(ChooserAnswer::Cancelled);
                }
            });
        });
        if let Some(folder) = enter {
            self.enter(folder);
        }
        if !open {
            answer = Some(ChooserAnswer::Cancelled);
        }
        answer
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn forcing_the_in_app_chooser_makes_the_native_dialogs_unavailable() {
        let forced = RfdDialogs { forced: true, failed_fast: false };
        assert_eq!(forced.unavailable().as_deref(), Some("SKELCAP_FILE_DIALOG=in-app is set"));
        let failed = RfdDialogs { forced: false, failed_fast: true };
        assert!(failed.unavailable().is_some());
    }

    #[test]
    fn the_chooser_lists_folders_first_then_the_wanted_files() {
        let dir = tempfile::tempdir().unwrap();
        for name in ["b.c3d", "a.C3D", "notes.txt", ".hidden.c3d"] {
            std::fs::write(dir.path().join(name), "").unwrap();
        }
        std::fs::create_dir(dir.path().join("zz")).unwrap();
        let chooser = InAppChooser::open(ChooserKind::Open, "Open", dir.path(), "", &["c3d"]);
        let names: Vec<(String, bool)> = chooser.listing.clone().unwrap();
        assert_eq!(names, vec![("zz".into(), true), ("a.C3D".into(), false), ("b.c3d".into(), false)]);
        assert_eq!(chooser.target(), None);
        let save = InAppChooser::open(ChooserKind::Save, "Save", dir.path(), "markers.c3d", &["c3d"]);
        assert_eq!(save.target(), Some(dir.path().join("markers.c3d")));
    }
}
