//! `skelcap track TAKE_DIR --out-dir DIR [--frames A..B]`: the skeleton-free baseline (§3.1.1).
//! Writes `markers.csv`, `markers.c3d` and `report.json` (with the survival curve of the paper's
//! Figures 4-5) through a staging folder, so a failure leaves nothing behind. The centroids are
//! read, tracked and written a frame at a time, so memory does not grow with the take's length.

use std::path::PathBuf;

use skelcap_engine::export::report::{Report, ReportHeader};
use skelcap_engine::io::output_dir::StagedOutput;
use skelcap_engine::io::take::{FrameRange, PushedFrames, StreamedTake};
use skelcap_engine::tracking::{track_stream, TrackingConfig};

use super::output_limits::PlannedOutputs;
use super::progress::Progress;
use super::streamed_outputs::{write_track_report, DecisionQueue, MarkerFiles, SurvivalParts};

#[derive(Debug, clap::Args)]
pub struct TrackArgs {
    /// The take folder (take.toml, calibration.toml, centroids.csv, labels.csv).
    pub take: PathBuf,
    /// Where to write markers.csv, markers.c3d and report.json.
    #[arg(long)]
    pub out_dir: PathBuf,
    /// Frames A..B (A inclusive, B exclusive); the labels then refer to frame A.
    #[arg(long, value_parser = FrameRange::parse)]
    pub frames: Option<(usize, Option<usize>)>,
}

pub fn run(args: &TrackArgs) -> anyhow::Result<()> {
    let take = StreamedTake::open(&args.take)?;
    for warning in &take.warnings {
        eprintln!("skelcap: warning: {warning}");
    }
    let range = FrameRange::resolve(args.frames, take.frame_count()).map_err(anyhow::Error::msg)?;
    if take.labels.is_empty() {
        anyhow::bail!(
            "{}: the take has no first-frame labels (labels.csv); label frame {} in the GUI or write labels.csv",
            args.take.join("take.toml").display(),
            range.start
        );
    }
    let marker_names: Vec<String> = take.labels.iter().map(|l| l.marker.clone()).collect();
    let (frame_rate, units) = (take.manifest.frame_rate, take.manifest.units);
    PlannedOutputs { out_dir: &args.out_dir, marker_names: &marker_names, range, frame_rate, units, trc: false }.check()?;
    let config = TrackingConfig::default();
    // Every output is written as the frames are tracked (streamed_outputs), so memory does not
    // grow with the take's length.
    let mut out = StagedOutput::new(&args.out_dir)?;
    let mut markers = MarkerFiles::new(&mut out, marker_names.clone(), (range.start, range.len()), frame_rate, units, false)?;
    let mut survival = SurvivalParts::new(&out, marker_names.len(), false)?;
    let mut decisions = DecisionQueue::new(&out)?;
    let progress = Progress::on_stderr();
    let frames = PushedFrames {
        cameras: &take.cameras,
        labels: &take.labels,
        frames: take.frames(range)?.map(|frame| frame.map_err(anyhow::Error::from)),
        frame_count: range.len(),
    };
    let (_, seconds) = track_stream(frames, config, &mut progress.stage("tracking"), &mut |_, result| {
        markers.push(result.samples.iter().map(Option::as_ref))?;
        survival.push(&result.stats)?;
        for decision in &result.decisions {
            decisions.push(decision)?;
        }
        Ok(())
    })?;
    drop(progress);
    markers.finish()?;
    let report = Report::new(
        ReportHeader { command: "track", take: &take.manifest.name, first_frame: range.start, frame_rate, marker_names, seconds },
        Vec::new(),
        Vec::new(),
        take.warnings.clone(),
        serde_json::to_value(config).unwrap_or_default(),
    );
    let last = survival.last_percent().unwrap_or(0.0);
    let report = write_track_report(&mut out, report, survival, decisions)?;
    out.commit()?;
    say!(
        "tracked {} markers over {} frames in {:.2} s ({:.0} frames/s); {:.1}% of marker-frames identified, {:.1}% still identified at the last frame",
        report.markers,
        report.frames,
        report.seconds,
        report.frames_per_second,
        report.identified_percent_overall,
        last
    );
    Ok(())
}
