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
//! through a staging folder.

use std::path::PathBuf;

use anyhow::Context;
use glam::DVec3;

use skelcap_engine::calibration::subject::Subject;
use skelcap_engine::capture::auto_label::{auto_label, mark_first_frame_auto, triangulate_frame, AutoLabelConfig, AutoLabels, FramePoints};
use skelcap_engine::capture::{capture_frames, capture_points, CaptureConfig, CaptureRun};
use skelcap_engine::export::bvh::{to_bvh, BvhConfig, BvhUnits};
use skelcap_engine::export::gltf::subject_glb;
use skelcap_engine::export::report::{Report, ReportHeader};
use skelcap_engine::io::c3d::C3dPoints;
use skelcap_engine::io::labels::{self, Label};
use skelcap_engine::io::output_dir::StagedOutput;
use skelcap_engine::io::take::{FrameRange, PointFrames, Take, Units};
use skelcap_engine::io::trc::{self, UpAxis};
use skelcap_engine::tracking::{track_frames, TrackingConfig};

use super::output_limits::PlannedOutputs;
use super::points::{read_points, PointsFormat, UpArg};
use super::progress::Progress;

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
    /// First-frame labels (labels.csv form) instead of the take's labels.csv or the C3D or TRC
    /// file's own labels (a take folder's in its units).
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
    let (run, name, units, warnings, baseline, auto) = match PointsFormat::of(&args.take) {
        Some(format) => capture_points_file(args, format, &subject, &config)?,
        None if args.up.is_some() => anyhow::bail!("--up applies to a TRC file only; {} is a take folder", args.take.display()),
        None => capture_take(args, prepared.map_or_else(|| prepare_take(args), Ok)?, &subject, &config)?,
    };

    let mm = units.mm_per_unit();
    let inventory_totals = run.inventory.iter().fold([0usize; 5], |mut t, c| {
        for (k, v) in [c.binocular, c.tracked, c.joint, c.bound, c.predicted].into_iter().enumerate() {
            t[k] += v;
        }
        t
    });
    let mut report = Report::new(
        ReportHeader {
            command: "capture",
            take: &name,
            first_frame: run.trajectories.first_frame,
            frame_rate: run.trajectories.frame_rate,
            marker_names: run.trajectories.marker_names.clone(),
            seconds: run.seconds,
        },
        run.stats.clone(),
        run.decisions.clone(),
        warnings,
        serde_json::to_value(&config).unwrap_or_default(),
    );
    report.inventory = Some(run.inventory.clone());
    let mut value = serde_json::to_value(&report)?;
    let marker_frames = (run.trajectories.marker_count() * run.poses.len()).max(1) as f64;
    value["inventory_percent"] = serde_json::json!({
        "binocular": 100.0 * inventory_totals[0] as f64 / marker_frames,
        "tracked": 100.0 * inventory_totals[1] as f64 / marker_frames,
        "joint": 100.0 * inventory_totals[2] as f64 / marker_frames,
        "bound": 100.0 * inventory_totals[3] as f64 / marker_frames,
        "predicted": 100.0 * inventory_totals[4] as f64 / marker_frames,
    });
    value["fit_rms_mm"] = serde_json::to_value(run.fit_rms_mm.iter().map(|v| if v.is_finite() { *v } else { -1.0 }).collect::<Vec<_>>())?;
    value["latency_ms"] = serde_json::json!({
        "p50": 1e3 * run.latency_quantile(0.5),
        "p99": 1e3 * run.latency_quantile(0.99),
        "max": 1e3 * run.latency_quantile(1.0),
    });
    value["subject"] = serde_json::json!(subject.name);
    if let Some(auto) = &auto {
        value["auto_label"] = serde_json::json!({
            "frame": auto.frame,
            "labelled": auto.labelled,
            "markers": auto.markers,
            "normalised_rms": auto.normalised_rms,
            "residual_rms_mm": auto.residual_rms_mm,
            "point_sigma_mm": auto.point_sigma_mm,
            "seconds": auto.seconds,
        });
    }
    if let Some(baseline) = &baseline {
        value["baseline"] = serde_json::json!({
            "command": "track",
            "identified_percent": baseline.identified_percent,
            "identified_percent_overall": baseline.identified_percent_overall,
        });
    }

    let bvh = to_bvh(&subject.skeleton, &run.poses, run.trajectories.frame_rate, args.bvh_units, &BvhConfig::default())?;
    let glb = subject_glb(&subject, run.poses.iter().map(Some), run.trajectories.frame_rate)?;
    let points = C3dPoints::from_trajectories(&run.trajectories, units);
    let c3d = points.to_bytes().context("markers.c3d")?;
    let trc = trc::to_text(&points, "markers.trc", UpAxis::Y).context("markers.trc")?;
    let mut out = StagedOutput::new(&args.out_dir)?;
    out.write("markers.csv", run.trajectories.to_csv(mm).as_bytes())?;
    out.write(
        "joints.csv",
        skelcap_engine::export::joints_csv::to_csv(&subject.skeleton, run.poses.iter().map(Some), run.trajectories.first_frame, mm)
            .as_bytes(),
    )?;
    out.write("motion.bvh", bvh.as_bytes())?;
    out.write("motion.glb", &glb)?;
    out.write("markers.c3d", &c3d)?;
    out.write("markers.trc", trc.as_bytes())?;
    out.write("report.json", serde_json::to_string_pretty(&value)?.as_bytes())?;
    out.commit()?;
    let observed = report.identified_percent_overall;
    say!(
        "captured {} markers over {} frames in {:.2} s ({:.0} frames/s, latency p99 {:.2} ms): every marker placed in every frame, {:.2}% from observations{}",
        report.markers,
        report.frames,
        report.seconds,
        report.frames_per_second,
        1e3 * run.latency_quantile(0.99),
        observed,
        baseline.map(|b| format!("; the skeleton-free baseline keeps {:.1}%", b.identified_percent_overall)).unwrap_or_default()
    );
    Ok(())
}

type Captured = (CaptureRun, String, Units, Vec<String>, Option<Report>, Option<AutoLabels>);

/// What capturing a take folder needs before the subject: the take read, its frame range and
/// labels checked, and the skeleton-free baseline that report.json compares with.
pub struct PreparedTake {
    take: Take,
    range: FrameRange,
    baseline: Option<Report>,
}

/// The subject-free part of capturing the take folder `args.take`.
pub fn prepare_take(args: &CaptureArgs) -> anyhow::Result<PreparedTake> {
    let take = Take::load(&args.take)?;
    for warning in &take.warnings {
        eprintln!("skelcap: warning: {warning}");
    }
    let mut take = take;
    let range = FrameRange::resolve(args.frames, take.frame_count()).map_err(anyhow::Error::msg)?;
    if let Some(path) = &args.labels {
        take.labels = labels::read_csv(path, take.manifest.units.mm_per_unit())?;
    }
    // Without labels the baseline waits for the automatic labelling, which needs the subject.
    let baseline = (!args.no_baseline && !take.labels.is_empty()).then(|| baseline_report(&take, &take.labels, range));
    Ok(PreparedTake { take, range, baseline })
}

/// The skeleton-free `track` run that report.json compares with.
fn baseline_report(take: &Take, labels: &[Label], range: FrameRange) -> Report {
    let progress = Progress::on_stderr();
    let t = track_frames(take.frames(labels, range), TrackingConfig::default(), &mut progress.stage("tracking (the baseline)"));
    Report::new(
        ReportHeader {
            command: "track",
            take: &take.manifest.name,
            first_frame: range.start,
            frame_rate: take.manifest.frame_rate,
            marker_names: t.trajectories.marker_names.clone(),
            seconds: t.seconds,
        },
        t.stats,
        Vec::new(),
        Vec::new(),
        serde_json::Value::Null,
    )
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

fn capture_take(args: &CaptureArgs, prepared: PreparedTake, subject: &Subject, config: &CaptureConfig) -> anyhow::Result<Captured> {
    let PreparedTake { mut take, mut range, mut baseline } = prepared;
    let labels_path = args.labels.clone().unwrap_or_else(|| args.take.join("labels.csv"));
    let (frame_rate, units) = (take.manifest.frame_rate, take.manifest.units);
    PlannedOutputs { out_dir: &args.out_dir, marker_names: &subject.marker_names(), range, frame_rate, units, trc: true }.check()?;
    let mut auto = None;
    if take.labels.is_empty() {
        let (cameras, centroids) = (&take.cameras, &take.centroids);
        let (found, from) =
            auto_label_start(subject, range, &mut |f| triangulate_frame(cameras, centroids, f, config), config, &labels_path)?;
        take.labels = found.labels.clone();
        range = from;
        auto = Some(found);
        if !args.no_baseline {
            baseline = Some(baseline_report(&take, &take.labels, range));
        }
    }
    let progress = Progress::on_stderr();
    let mut run = capture_frames(subject, take.frames(&take.labels, range), config.clone(), &mut progress.stage("capturing"))
        .with_context(|| labels_path.display().to_string())?;
    drop(progress);
    if auto.is_some() {
        mark_first_frame_auto(&mut run.trajectories);
    }
    Ok((run, take.manifest.name.clone(), take.manifest.units, take.warnings.clone(), baseline, auto))
}

/// Capture from a C3D or TRC file of 3-D points.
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
    Ok((run, name, Units::Millimetres, warnings, None, auto))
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
