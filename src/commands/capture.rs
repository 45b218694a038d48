//! `skelcap capture TAKE --subject SUBJECT.json --out-dir DIR [--frames A..B]` (§3.2): skeleton-based
//! capture of a take with a calibrated subject. TAKE is a take folder (2-D centroids) or a C3D or
//! TRC file of already reconstructed, unlabeled or partly labeled 3-D points (then `--labels FILE`
//! gives the first frame's labels, else the file's own labels that name subject markers are used;
//! a TRC file is Y-up unless `--up z` says otherwise). With no first-frame labels at all, the
//! subject is labelled automatically (`capture::auto_label`; the capture then starts at the frame
//! it labelled, and a subject not found is refused).
//!
//! Writes `markers.csv`, `joints.csv`, `motion.bvh` (Y-up), `motion.glb`, `markers.c3d`, `markers.trc` (Y-up, as OpenSim
//! reads it) and `report.json` (per-frame inventory counts — the paper's Figure 6 — and, for a take
//! folder, the `track` baseline's survival curve beside the skeleton-based one, Figures 4-5)
//! through a staging folder. A take folder's centroids are read, captured and written a frame at
//! a time ([`super::streamed_outputs`]), so memory does not grow with the take's length.

use std::path::PathBuf;

use anyhow::Context;
use glam::DVec3;

use skelcap_engine::calibration::subject::Subject;
use skelcap_engine::capture::auto_label::{auto_label, mark_first_frame_auto, triangulate_frame, AutoLabelConfig, AutoLabels, FramePoints};
use skelcap_engine::capture::{capture_points, capture_stream, CaptureConfig, CaptureError};
use skelcap_engine::export::bvh::BvhUnits;
use skelcap_engine::export::report::Report;
use skelcap_engine::io::c3d::C3dPoints;
use skelcap_engine::io::labels::{self, Label};
use skelcap_engine::io::output_dir::StagedOutput;
use skelcap_engine::io::take::{FrameRange, PointFrames, PushedFrames, StreamedTake, Units};
use skelcap_engine::tracking::{track_stream, TrackingConfig};

use super::output_limits::PlannedOutputs;
use super::points::{read_points, PointsFormat, UpArg};
use super::progress::Progress;
use super::streamed_outputs::{capture_solids, Baseline, CaptureOutputs, CaptureSummary, CapturedFrame};

#[derive(Debug, clap::Args)]
pub struct CaptureArgs {
    /// The take folder (take.toml, calibration.toml, centroids.csv, labels.csv), or a C3D or TRC
    /// file of 3-D points.
    pub take: PathBuf,
    /// The subject file written by `skelcap calibrate`.
    #[arg(long)]
    pub subject: PathBuf,
    /// Where to write markers.csv, joints.csv, motion.bvh, motion.glb, markers.c3d, markers.trc and report.json.
    #[arg(long)]
    pub out_dir: PathBuf,
    /// Frames A..B (A inclusive, B exclusive); the labels then refer to frame A.
    #[arg(long, value_parser = FrameRange::parse)]
    pub frames: Option<(usize, Option<usize>)>,
    /// With a C3D or TRC input: first-frame labels (labels.csv form) instead of the file's own
    /// labels.
    #[arg(long)]
    pub labels: Option<PathBuf>,
    /// With a TRC input: the axis that points up in the file (default y, as OpenSim and Pose2Sim
    /// write it; skelcap's world is Z-up).
    #[arg(long, value_name = "y|z")]
    pub up: Option<UpArg>,
    /// With a take folder: skip the skeleton-free baseline run that report.json compares with.
    #[arg(long)]
    pub no_baseline: bool,
    /// Length unit of motion.bvh, which is Y up: m, cm (the default, as CMU's BVH) or mm.
    #[arg(long, value_name = "m|cm|mm", default_value = "cm", value_parser = BvhUnits::parse)]
    pub bvh_units: BvhUnits,
}

pub fn run(args: &CaptureArgs) -> anyhow::Result<()> {
    run_prepared(args, None)
}

/// [`run`] on a take folder whose subject-free part ([`prepare_take`]) is already done, as
/// `skelcap batch` does while the subject is still being calibrated.
pub fn run_prepared(args: &CaptureArgs, prepared: Option<PreparedTake>) -> anyhow::Result<()> {
    let subject = Subject::load(&args.subject)?;
    let config = CaptureConfig::default();
    let (report, p99, baseline) = match PointsFormat::of(&args.take) {
        Some(format) => capture_points_file(args, format, &subject, &config)?,
        None if args.up.is_some() => anyhow::bail!("--up applies to a TRC file only; {} is a take folder", args.take.display()),
        None => capture_take(args, prepared.map_or_else(|| prepare_take(args), Ok)?, &subject, &config)?,
    };
    let observed = report.identified_percent_overall;
    say!(
        "captured {} markers over {} frames in {:.2} s ({:.0} frames/s, latency p99 {:.2} ms): every marker placed in every frame, {:.2}% from observations{}",
        report.markers,
        report.frames,
        report.seconds,
        report.frames_per_second,
        1e3 * p99,
        observed,
        baseline.map(|b| format!("; the skeleton-free baseline keeps {b:.1}%")).unwrap_or_default()
    );
    Ok(())
}

/// A capture's report (without its per-frame arrays), its latency p99 (s) and the baseline.
type Captured = (Report, f64, Option<f64>);

/// What capturing a take folder needs before the subject: the take opened (its centroids checked,
/// to be read a frame at a time), its frame range and labels checked, and the skeleton-free
/// baseline that report.json compares with.
pub struct PreparedTake {
    take: StreamedTake,
    range: FrameRange,
    baseline: Option<Baseline>,
}

/// The subject-free part of capturing the take folder `args.take`.
pub fn prepare_take(args: &CaptureArgs) -> anyhow::Result<PreparedTake> {
    let mut take = StreamedTake::open(&args.take)?;
    for warning in &take.warnings {
        eprintln!("skelcap: warning: {warning}");
    }
    let range = FrameRange::resolve(args.frames, take.frame_count()).map_err(anyhow::Error::msg)?;
    if let Some(path) = &args.labels {
        take.labels = labels::read_csv(path, take.manifest.units.mm_per_unit())?;
    }
    // Without labels the baseline waits for the automatic labelling, which needs the subject.
    let baseline = if args.no_baseline || take.labels.is_empty() { None } else { Some(baseline_run(&take, range)?) };
    Ok(PreparedTake { take, range, baseline })
}

/// The skeleton-free `track` run over `range` that report.json compares with, from the take's
/// labels.
fn baseline_run(take: &StreamedTake, range: FrameRange) -> anyhow::Result<Baseline> {
    let progress = Progress::on_stderr();
    let markers = take.labels.len().max(1);
    let mut baseline = Baseline::new()?;
    let frames = PushedFrames {
        cameras: &take.cameras,
        labels: &take.labels,
        frames: take.frames(range)?.map(|frame| frame.map_err(anyhow::Error::from)),
        frame_count: range.len(),
    };
    track_stream(frames, TrackingConfig::default(), &mut progress.stage("tracking (the baseline)"), &mut |_, result| {
        baseline.push(100.0 * result.stats.identified as f64 / markers as f64)
    })?;
    Ok(baseline)
}

/// Label `subject` automatically at the start of `range` (`points(f)`: frame f's points); the
/// error names `source`.
fn auto_label_start(
    subject: &Subject,
    range: FrameRange,
    points: &mut dyn FnMut(usize) -> FramePoints,
    config: &CaptureConfig,
    source: &std::path::Path,
) -> anyhow::Result<(AutoLabels, FrameRange)> {
    let found = auto_label(subject, range.start..range.end, points, config, &AutoLabelConfig::default())
        .with_context(|| format!("{}: no first-frame labels", source.display()))?;
    say!(
        "auto-labelled {} of {} markers at frame {} in {:.2} s (normalised residual {:.2}, {:.1} mm RMS)",
        found.labelled,
        found.markers,
        found.frame,
        found.seconds,
        found.normalised_rms,
        found.residual_rms_mm
    );
    let range = FrameRange { start: found.frame, end: range.end };
    Ok((found, range))
}

/// report.json's `auto_label` entry: where and how well the subject was found.
fn auto_label_json(auto: &AutoLabels) -> serde_json::Value {
    serde_json::json!({
        "frame": auto.frame,
        "labelled": auto.labelled,
        "markers": auto.markers,
        "normalised_rms": auto.normalised_rms,
        "residual_rms_mm": auto.residual_rms_mm,
        "point_sigma_mm": auto.point_sigma_mm,
        "seconds": auto.seconds,
    })
}

/// Capture a take folder frame by frame, each frame's outputs written as it is captured.
fn capture_take(args: &CaptureArgs, prepared: PreparedTake, subject: &Subject, config: &CaptureConfig) -> anyhow::Result<Captured> {
    let PreparedTake { mut take, mut range, mut baseline } = prepared;
    let labels_path = args.labels.clone().unwrap_or_else(|| args.take.join("labels.csv"));
    let (frame_rate, units) = (take.manifest.frame_rate, take.manifest.units);
    PlannedOutputs { out_dir: &args.out_dir, marker_names: &subject.marker_names(), range, frame_rate, units, trc: true }.check()?;
    let mut auto = None;
    if take.labels.is_empty() {
        // The search asks for the first frames in order: read them as they come.
        let mut frames = take.frames(range)?;
        let cameras = &take.cameras;
        let mut points = |f: usize| loop {
            match frames.next() {
                Some(Ok((g, store))) if g == f => break triangulate_frame(cameras, &store, 0, config),
                Some(Ok((g, _))) if g < f => continue,
                // A frame the file cannot give: no points (the capture reports the error).
                _ => break FramePoints::default(),
            }
        };
        let (found, from) = auto_label_start(subject, range, &mut points, config, &labels_path)?;
        take.labels = found.labels.clone();
        range = from;
        auto = Some(found);
        if !args.no_baseline {
            baseline = Some(baseline_run(&take, range)?);
        }
    }
    let baseline_overall = baseline.as_ref().map(Baseline::identified_percent_overall);
    let mut out = StagedOutput::new(&args.out_dir)?;
    let solids = capture_solids(subject);
    let mut outputs = CaptureOutputs::new(&mut out, subject, &solids, (range.start, range.len()), frame_rate, (units, args.bvh_units))?;
    let progress = Progress::on_stderr();
    let frames = PushedFrames {
        cameras: &take.cameras,
        labels: &take.labels,
        frames: take.frames(range)?.map(|frame| frame.map_err(anyhow::Error::from)),
        frame_count: range.len(),
    };
    let mut samples = Vec::new();
    let first_frame = range.start;
    let end = capture_stream(subject, frames, config.clone(), &mut progress.stage("capturing"), &mut |frame, seconds| {
        samples.clear();
        samples.extend(frame.samples.iter().copied().map(Some));
        if auto.is_some() && frame.frame == first_frame {
            mark_auto(&mut samples);
        }
        let captured = CapturedFrame {
            samples: &samples,
            pose: &frame.pose,
            stats: &frame.stats,
            inventory: frame.inventory,
            fit_rms_mm: frame.fit_rms_mm,
            seconds,
        };
        outputs.push(captured, frame.decisions)
    })
    .map_err(|e| match e.downcast::<CaptureError>() {
        Ok(e) => anyhow::Error::new(e).context(labels_path.display().to_string()),
        Err(e) => e,
    })?;
    drop(progress);
    let summary = CaptureSummary {
        take: &take.manifest.name,
        seconds: end.seconds,
        warnings: take.warnings.clone(),
        config: serde_json::to_value(config).unwrap_or_default(),
        baseline,
        auto_label: auto.as_ref().map(auto_label_json),
    };
    let (report, p99) = outputs.finish(&mut out, summary)?;
    out.commit()?;
    Ok((report, p99, baseline_overall))
}

/// Capture from a C3D or TRC file of 3-D points (read whole; the outputs written through the
/// same frame-by-frame writers as a take folder's).
fn capture_points_file(args: &CaptureArgs, format: PointsFormat, subject: &Subject, config: &CaptureConfig) -> anyhow::Result<Captured> {
    let (points, warnings) = read_points(&args.take, format, args.up)?;
    for warning in &warnings {
        eprintln!("skelcap: warning: {warning}");
    }
    let mut range = FrameRange::resolve(args.frames, points.frame_count).map_err(anyhow::Error::msg)?;
    let (mut labels, labels_source) = match &args.labels {
        Some(path) => (labels::read_csv(path, 1.0)?, path.display().to_string()),
        None => (labels_from_c3d(&points, subject, range.start), args.take.display().to_string()),
    };
    let frame_points = |f: usize| -> Vec<DVec3> { points.frame(f).iter().copied().filter(|p| p.is_finite()).collect() };
    let mut auto = None;
    if labels.is_empty() {
        // None of the file's point labels names a subject marker: label automatically.
        let (found, from) =
            auto_label_start(subject, range, &mut |f| FramePoints { points: frame_points(f), sigma_mm: 0.0 }, config, &args.take)?;
        labels = found.labels.clone();
        range = from;
        auto = Some(found);
    }
    let planned = PlannedOutputs {
        out_dir: &args.out_dir,
        marker_names: &subject.marker_names(),
        range,
        frame_rate: points.frame_rate,
        units: Units::Millimetres,
        trc: true,
    };
    planned.check()?;
    let progress = Progress::on_stderr();
    let mut run = capture_points(
        subject,
        PointFrames { points: &frame_points, labels: &labels, range, frame_rate: points.frame_rate },
        config.clone(),
        &mut progress.stage("capturing"),
    )
    .with_context(|| labels_source.clone())?;
    drop(progress);
    if auto.is_some() {
        mark_first_frame_auto(&mut run.trajectories);
    }
    let name = args.take.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let mut out = StagedOutput::new(&args.out_dir)?;
    let solids = capture_solids(subject);
    let span = (run.trajectories.first_frame, run.trajectories.frame_count());
    let mut outputs =
        CaptureOutputs::new(&mut out, subject, &solids, span, run.trajectories.frame_rate, (Units::Millimetres, args.bvh_units))?;
    let mut decisions = Some(run.decisions);
    for (k, pose) in run.poses.iter().enumerate() {
        let frame = CapturedFrame {
            samples: run.trajectories.frame(k),
            pose,
            stats: &run.stats[k],
            inventory: run.inventory[k],
            fit_rms_mm: run.fit_rms_mm[k],
            seconds: run.frame_seconds[k],
        };
        outputs.push(frame, decisions.take().unwrap_or_default())?;
    }
    let summary = CaptureSummary {
        take: &name,
        seconds: run.seconds,
        warnings,
        config: serde_json::to_value(config).unwrap_or_default(),
        baseline: None,
        auto_label: auto.as_ref().map(auto_label_json),
    };
    let (report, p99) = outputs.finish(&mut out, summary)?;
    out.commit()?;
    Ok((report, p99, None))
}

/// Mark a streamed first frame's samples that the labels placed as decided by the automatic
/// labelling (`ident` = `auto`), as [`mark_first_frame_auto`] does for a whole run.
fn mark_auto(samples: &mut [Option<skelcap_engine::io::trajectories::MarkerSample>]) {
    use skelcap_engine::io::trajectories::Ident;
    for sample in samples.iter_mut().flatten() {
        if sample.ident == Ident::Label {
            sample.ident = Ident::Auto;
        }
    }
}

/// First-frame labels from the file's own point labels that name subject markers (also the
/// GUI's, for a C3D opened there).
pub fn labels_from_c3d(points: &C3dPoints, subject: &Subject, frame: usize) -> Vec<Label> {
    points
        .labels
        .iter()
        .enumerate()
        .filter_map(|(p, name)| {
            let m = subject.marker_index(name)?;
            let position = points.position(frame, p)?;
            Some(Label { marker: name.clone(), joint: subject.skeleton.joints()[subject.markers[m].joint].name.clone(), position })
        })
        .collect()
}
