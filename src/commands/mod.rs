//! The batch commands of take-format.md ("Commands"): thin layers that read files, call the
//! engine and write outputs through a staging folder. Errors carry the file and field (anyhow
//! context); `main` prints them on one line with exit status 2.

/// `println!` that ignores a closed stdout (`skelcap evaluate … | head` must not panic on the
/// broken pipe; the outputs are already written when the summary is printed).
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), $($arg)*);
    }};
}

pub mod calibrate;
pub mod calibrate_static;
pub mod capture;
pub mod evaluate;
pub mod output_limits;
pub mod points;
pub mod progress;
pub mod simulate;
pub mod track;

/// An error chain on one line (`outer: inner: innermost`), newlines folded.
pub fn one_line(error: &anyhow::Error) -> String {
    format!("{error:#}").replace(['\n', '\r'], " ")
}
