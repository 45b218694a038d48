//! The commands' progress bar on stderr: the stage, frames done of the total, frames per second
//! and the time left, drawn with indicatif only when stderr is a terminal (in tests, pipes and
//! logs the commands stay silent and their output unchanged).
//!
//! In: the engine's own progress hook, the `progress(done, total) -> bool` closure its long loops
//! call every few frames (`track_frames`, `capture_frames`, `capture_points`; `calibrate_take`
//! passes its stage too) — the same hook the GUI's jobs feed their progress bar from
//! (`src/gui/jobs.rs`). The engine knows nothing of terminals. Out: the bar, cleared when the work
//! ends (or fails, so an error line is printed on a clean line). The closures never cancel.

use std::io::IsTerminal;
use std::time::Duration;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressState, ProgressStyle};

/// The progress bar of one command run (hidden when stderr is not a terminal).
pub struct Progress {
    bar: ProgressBar,
}

impl Progress {
    /// A bar on stderr when stderr is a terminal, else one that draws nothing.
    pub fn on_stderr() -> Self {
        // Hidden on a batch worker thread too: parallel takes would draw over each other.
        let shown = std::io::stderr().is_terminal() && !super::summaries_silenced();
        let target = if shown { ProgressDrawTarget::stderr() } else { ProgressDrawTarget::hidden() };
        let bar = ProgressBar::with_draw_target(None, target);
        let frames_per_second = |state: &ProgressState, w: &mut dyn std::fmt::Write| {
            let _ = write!(w, "{:.0} frames/s", state.per_sec());
        };
        let time_left = |state: &ProgressState, w: &mut dyn std::fmt::Write| {
            let eta = state.eta().as_secs();
            let _ = write!(w, "{}:{:02} left", eta / 60, eta % 60);
        };
        // The template is a constant: it parses. The stage is cut to what the terminal's width
        // leaves (a line that wraps would not be redrawn in place).
        if let Ok(style) = ProgressStyle::with_template("{wide_msg} [{bar:12}] {pos}/{len}, {fps}, {left}") {
            bar.set_style(style.with_key("fps", frames_per_second).with_key("left", time_left).progress_chars("=> "));
        }
        bar.enable_steady_tick(Duration::from_millis(250));
        Self { bar }
    }

    /// Start stage `name` (counted from 0) and return the engine's `progress(done, total)` hook
    /// for it.
    pub fn stage(&self, name: &str) -> impl FnMut(usize, usize) -> bool + '_ {
        self.bar.reset();
        self.bar.set_message(name.to_string());
        move |done, total| {
            self.bar.set_length(total as u64);
            self.bar.set_position(done as u64);
            true
        }
    }

    /// The hook of work that names its own stages, `progress(stage, done, total)` over one count
    /// (`calibrate_take`'s, which counts every frame once per pass: its frames/s are frames
    /// passed over).
    pub fn staged(&self) -> impl FnMut(&str, usize, usize) -> bool + '_ {
        self.bar.reset();
        move |stage, done, total| {
            if self.bar.message() != stage {
                self.bar.set_message(stage.to_string());
            }
            self.bar.set_length(total as u64);
            self.bar.set_position(done as u64);
            true
        }
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        self.bar.finish_and_clear();
    }
}
