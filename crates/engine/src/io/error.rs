//! The error of every take-file reader, and the helpers they share to read a file and locate a
//! TOML error: each error names the file, the line or field where one applies, and the problem.

use std::fmt;
use std::path::{Path, PathBuf};

/// One error in a take's files; always names the file, and the line or field where one applies.
#[derive(Debug, thiserror::Error)]
pub enum TakeError {
    #[error("{}: cannot read: {cause}", path.display())]
    Io { path: PathBuf, cause: std::io::Error },
    #[error("{}{}: {message}", path.display(), Line(*line))]
    Syntax { path: PathBuf, line: Option<usize>, message: String },
    #[error("{}{}: field `{field}`: {problem}", path.display(), Line(*line))]
    Field { path: PathBuf, line: Option<usize>, field: String, problem: String },
}

/// Formats an optional 1-based line number as `:N`.
struct Line(Option<usize>);
impl fmt::Display for Line {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0 {
            Some(n) => write!(f, ":{n}"),
            None => Ok(()),
        }
    }
}

impl TakeError {
    pub fn field(path: &Path, line: Option<usize>, field: impl Into<String>, problem: impl Into<String>) -> Self {
        Self::Field { path: path.to_path_buf(), line, field: field.into(), problem: problem.into() }
    }
    pub fn syntax(path: &Path, line: Option<usize>, message: impl Into<String>) -> Self {
        Self::Syntax { path: path.to_path_buf(), line, message: message.into() }
    }
    pub fn io(path: &Path, cause: std::io::Error) -> Self {
        Self::Io { path: path.to_path_buf(), cause }
    }
}

/// Read a whole text file, with the error naming it.
pub fn read_text(path: &Path) -> Result<String, TakeError> {
    std::fs::read_to_string(path).map_err(|e| TakeError::io(path, e))
}

/// The 1-based line of a TOML parse error, when it has a location.
pub(crate) fn toml_line(text: &str, error: &toml::de::Error) -> Option<usize> {
    error.span().map(|span| text[..span.start.min(text.len())].matches('\n').count() + 1)
}
