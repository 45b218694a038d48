//! `skelcap evaluate OUT_DIR --truth TRUTH_DIR`: score a command's `markers.csv` against the
//! ground truth `skelcap simulate` wrote (see [`skelcap_sim::evaluate`]); for a skeleton's take
//! also OUT_DIR's `joints.csv` (RMS per joint, key joints) and bone lengths (`subject.json`, else
//! joints.csv medians) against the true skeleton; prints a summary and writes
//! `OUT_DIR/evaluation.json`.

use std::path::PathBuf;

use skelcap_engine::io::take::FrameRange;
use skelcap_sim::evaluate::{self, EvaluateConfig};

#[derive(Debug, clap::Args)]
pub struct EvaluateArgs {
    /// Output folder of a command (holding markers.csv, and optionally joints.csv and
    /// subject.json); evaluation.json is written there.
    #[arg(value_name = "OUT_DIR")]
    pub out_dir: PathBuf,
    /// Truth folder written by `skelcap simulate --truth`.
    #[arg(long, value_name = "TRUTH_DIR")]
    pub truth: PathBuf,
    /// Score only frames A (inclusive) to B (exclusive) of the take.
    #[arg(long, value_name = "A..B")]
    pub frames: Option<String>,
    /// Subject file whose bone lengths are scored against the truth's skeleton (default:
    /// OUT_DIR/subject.json when it exists; else the median joint distances of OUT_DIR/joints.csv).
    #[arg(long, value_name = "SUBJECT.json")]
    pub subject: Option<PathBuf>,
    /// Distance within which a row counts as correct, mm (default 20).
    #[arg(long, value_name = "F")]
    pub tolerance_mm: Option<f64>,
}

pub fn run(args: &EvaluateArgs) -> anyhow::Result<()> {
    let frames = args.frames.as_deref().map(FrameRange::parse).transpose().map_err(anyhow::Error::msg)?;
    let mut config = EvaluateConfig::default();
    if let Some(tolerance) = args.tolerance_mm {
        config.tolerance_mm = tolerance;
    }
    let evaluation = evaluate::evaluate_with_subject(&args.out_dir, &args.truth, args.subject.as_deref(), frames, &config)?;
    let path = evaluation.write_json(&args.out_dir)?;
    print!("{}", evaluation.summary());
    say!("wrote {}", path.display());
    Ok(())
}
