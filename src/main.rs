//! The `skelcap` binary: parses the command line and starts a batch command or the GUI (no
//! arguments: the demo; `open TAKE_DIR`: a take). Every failure is one line on stderr and exit
//! status 2.

use std::process::ExitCode;

use clap::error::{ContextKind, ContextValue};
use clap::{Parser, Subcommand};
use skelcap::commands;

#[derive(Parser)]
#[command(name = "skelcap", version, about = "Skeleton-based optical motion capture (Herda et al. 2000)")]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Open the GUI on a take folder.
    Open {
        /// The take folder (take.toml, calibration.toml, centroids.csv).
        take_dir: std::path::PathBuf,
    },
    /// Calibrate a subject (skeleton and marker model) from a gym take (§3.1), or from a static trial with landmarks (--static).
    Calibrate(commands::calibrate::CalibrateArgs),
    /// Skeleton-based capture of a take (or a C3D or TRC file of 3-D points) with a calibrated subject (§3.2).
    Capture(commands::capture::CaptureArgs),
    /// Skeleton-free reconstruction and tracking (the baseline of §3.1.1).
    Track(commands::track::TrackArgs),
    /// Write a synthetic take, with ground truth, from real labeled motion (a C3D or TRC file) or a subject skeleton and a routine.
    Simulate(Box<commands::simulate::SimulateArgs>),
    /// Process a whole shoot: calibrate each subject once, capture every take, on all cores; resumable.
    Batch(commands::batch::BatchArgs),
    /// Score an output folder against a simulated take's ground truth.
    Evaluate(commands::evaluate::EvaluateArgs),
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if e.use_stderr() => {
            // clap explains usage errors over several lines; the contract wants one.
            // Its first paragraph can span lines, as the names of missing required arguments do:
            // join them (the bracketed list of possible values is added below).
            let rendered = e.render().to_string();
            let first = rendered
                .lines()
                .map(str::trim)
                .skip_while(|l| l.is_empty())
                .take_while(|l| !l.is_empty())
                .filter(|l| !l.starts_with('['))
                .collect::<Vec<_>>()
                .join(" ");
            let first = if first.is_empty() { "invalid command line".to_string() } else { first };
            // A value outside a closed set (--rig, --units, --routine): clap lists the values
            // on a line of their own.
            let values = match e.get(ContextKind::ValidValue) {
                Some(ContextValue::Strings(values)) => format!("possible values: {}; ", values.join(", ")),
                _ => String::new(),
            };
            eprintln!("skelcap: error: {} ({values}see skelcap --help)", first.trim_start_matches("error: ").trim());
            return ExitCode::from(2);
        }
        Err(e) => {
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
    };
    let result = match cli.command {
        None => skelcap::gui::run(None),
        Some(Command::Open { take_dir }) => skelcap::gui::run(Some(take_dir)),
        Some(Command::Calibrate(args)) => commands::calibrate::run(&args),
        Some(Command::Capture(args)) => commands::capture::run(&args),
        Some(Command::Track(args)) => commands::track::run(&args),
        Some(Command::Simulate(args)) => commands::simulate::run(&args),
        Some(Command::Evaluate(args)) => commands::evaluate::run(&args),
        Some(Command::Batch(args)) => commands::batch::run(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("skelcap: error: {}", commands::one_line(&e));
            ExitCode::from(2)
        }
    }
}
