//! File dialogs behind a trait, so tests can answer them without a desktop portal.

use std::path::PathBuf;

/// What the application asks the user for.
pub trait FileDialogs {
    /// A folder to open (a take).
    fn pick_folder(&mut self, title: &str) -> Option<PathBuf>;
    /// An existing file with one of `extensions`.
    fn pick_file(&mut self, title: &str, extensions: &[&str]) -> Option<PathBuf>;
    /// Where to write a file, suggesting `default_name`.
    fn save_file(&mut self, title: &str, default_name: &str, extensions: &[&str]) -> Option<PathBuf>;
}

/// The desktop's dialogs through rfd (xdg-portal on Linux; with no portal it answers "cancel").
#[derive(Debug, Default)]
pub struct RfdDialogs;

impl FileDialogs for RfdDialogs {
    fn pick_folder(&mut self, title: &str) -> Option<PathBuf> {
        rfd::FileDialog::new().set_title(title).pick_folder()
    }

    fn pick_file(&mut self, title: &str, extensions: &[&str]) -> Option<PathBuf> {
        rfd::FileDialog::new().set_title(title).add_filter(extensions.join(", "), extensions).pick_file()
    }

    fn save_file(&mut self, title: &str, default_name: &str, extensions: &[&str]) -> Option<PathBuf> {
        rfd::FileDialog::new().set_title(title).set_file_name(default_name).add_filter(extensions.join(", "), extensions).save_file()
    }
}
