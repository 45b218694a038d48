//! `skelcap track TAKE_DIR --out-dir DIR [--frames A..B]`: the skeleton-free baseline (§3.1.1).
//! Writes `markers.csv`, `markers.c3d` and `report.json` (with the survival curve of the paper's
//! Figures 4-5) through a staging folder, so a failure leaves nothing behind.

use std::path::PathBuf;

use anyhow::Context;

use skelcap_engine::export::report::{Report, ReportHeader};
use skelcap_engine::io::c3d::C3dPoints;
use skelcap_engine::io::output_dir::StagedOutput;
use skelcap_engine::io::take::{FrameRange, Take};
use skelcap_engine::tracking::{track_frames, TrackingConfig};

use super::output_limits::PlannedOutputs;
use super::progress::Progress;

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
    let take = Take::load(&args.take)?;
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
    let progress = Progress::on_stderr();
    let run = track_frames(take.frames(&take.labels, range), config, &mut progress.stage("tracking"));
    drop(progress);
    let mm = take.manifest.units.mm_per_unit();
    let report = Report::new(
        ReportHeader {
            command: "track",
            take: &take.manifest.name,
            first_frame: range.start,
            frame_rate: take.manifest.frame_rate,
            marker_names: run.trajectories.marker_names.clone(),
            seconds: run.seconds,
        },
        run.stats,
        run.decisions,
        take.warnings.clone(),
        serde_json::to_value(config).unwrap_or_default(),
    );
    let c3d = C3dPoints::from_trajectories(&run.trajectories, take.manifest.units).to_bytes().context("markers.c3d")?;
    let mut out = StagedOutput::new(&args.out_dir)?;
    out.write("markers.csv", run.trajectories.to_csv(mm).as_bytes())?;
    out.write("markers.c3d", &c3d)?;
    out.write("report.json", report.to_json().as_bytes())?;
    out.commit()?;
    say!(
        "tracked {} markers over {} frames in {:.2} s ({:.0} frames/s); {:.1}% of marker-frames identified, {:.1}% still identified at the last frame",
        report.markers,
        report.frames,
        report.seconds,
        report.frames_per_second,
        report.identified_percent_overall,
        report.identified_percent.last().copied().unwrap_or(0.0)
    );
    Ok(())
}
