//! The batch commands of take-format.md ("Commands"): thin layers that read files, call the
//! engine and write outputs through a staging folder. Errors carry the file and field (anyhow
//! context); `main` prints them on one line with exit status 2.

/// `println!` that ignores a closed stdout (`skelcap evaluate … | head` must not panic on the
/// broken pipe; the outputs are already written when the summary is printed), and stays silent on
/// a thread that [`silence_summaries`] was called on (a `skelcap batch` worker, which prints one
/// line per take instead).
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        if !$crate::commands::summaries_silenced() {
            let _ = writeln!(std::io::stdout(), $($arg)*);
        }
    }};
}

pub mod batch;
pub mod calibrate;
pub mod calibrate_static;
pub mod capture;
pub mod evaluate;
pub mod output_limits;
pub mod points;
pub mod progress;
pub mod simulate;
pub mod streamed_outputs;
pub mod track;

std::thread_local! {
    static SUMMARIES_SILENCED: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// From now on, the commands run on this thread print no summary on stdout (`say!`); their
/// warnings and errors still go to stderr.
pub fn silence_summaries() {
    SUMMARIES_SILENCED.with(|s| s.set(true));
}

/// Whether [`silence_summaries`] was called on this thread.
pub fn summaries_silenced() -> bool {
    SUMMARIES_SILENCED.with(|s| s.get())
}

/// An error chain on one line (`outer: inner: innermost`), newlines folded.
pub fn one_line(error: &anyhow::Error) -> String {
    format!("{error:#}").replace(['\n', '\r'], " ")
}
