//! `skelcap calibrate GYM_TAKE_DIR -o SUBJECT.json [--out-dir DIR] [--frames A..B] [--markerset FILE]`
//! (§3.1): track the gym take skeleton-free, locate the key joints (rigid groups: the segments of
//! the take's marker set, given or recognised from the marker names, else clustered from the
//! motion), scale and fit the skeleton, derive the marker model. Writes the subject file
//! atomically, and into DIR `joints.csv`, `motion.bvh` (Y-up), `motion.glb`, `markers.csv`,
//! `markers.c3d`, `markers.trc` (Y-up, as OpenSim reads it) and `report.json` through a staging
//! folder.
//!
//! With `--static` (or a `.trc`/`.c3d` input), the input is a static trial with anatomical
//! landmarks instead ([`super::calibrate_static`]). With `--subject PRIOR` (a re-calibration) a
//! take without labels.csv is labelled automatically from the prior subject, starting at the
//! frame it labels.

use std::path::PathBuf;

use anyhow::Context;

use skelcap_engine::calibration::subject::Subject;
use skelcap_engine::calibration::{calibrate_take_with_marker_set, TakeCalibrationConfig};
use skelcap_engine::capture::auto_label::{auto_label, triangulate_frame, AutoLabelConfig};
use skelcap_engine::capture::CaptureConfig;
use skelcap_engine::export::bvh::{to_bvh, BvhConfig, BvhUnits};
use skelcap_engine::export::gltf::subject_glb;
use skelcap_engine::export::report::{Report, ReportHeader};
use skelcap_engine::io::c3d::C3dPoints;
use skelcap_engine::io::output_dir::{write_atomically, StagedOutput};
use skelcap_engine::io::take::{FrameRange, Take};
use skelcap_engine::io::trc::{self, UpAxis};
use skelcap_engine::skeleton::markerset::MarkerSet;

use super::output_limits::PlannedOutputs;
use super::progress::Progress;

#[derive(Debug, clap::Args)]
pub struct CalibrateArgs {
    /// The gym take folder (take.toml, calibration.toml, centroids.csv, labels.csv), or with
    /// --static a static trial (a TRC or C3D file of labelled markers).
    pub take: PathBuf,
    /// With a static trial (--static, or a .trc/.c3d input): its settings.
    #[command(flatten)]
    pub static_trial: super::calibrate_static::StaticArgs,
    /// The subject file to write (skeleton and marker model).
    #[arg(short = 'o', long = "output")]
    pub subject: PathBuf,
    /// Where to write joints.csv, motion.bvh, motion.glb, markers.csv, markers.c3d, markers.trc and report.json.
    #[arg(long)]
    pub out_dir: Option<PathBuf>,
    /// Frames A..B (A inclusive, B exclusive); the labels then refer to frame A.
    #[arg(long, value_parser = FrameRange::parse)]
    pub frames: Option<(usize, Option<usize>)>,
    /// The take's marker set (each marker's segment, `assets/markersets/*.toml` form); default:
    /// the built-in set that holds every labeled marker, else rigid groups found in the motion.
    #[arg(long, value_name = "FILE")]
    pub markerset: Option<PathBuf>,
    /// Length unit of motion.bvh, which is Y up: m, cm (the default, as CMU's BVH) or mm.
    #[arg(long, value_name = "m|cm|mm", default_value = "cm", value_parser = BvhUnits::parse)]
    pub bvh_units: BvhUnits,
    /// A re-calibration: a subject file of the same performer (and marker set) that labels a
    /// take without labels.csv automatically (`capture::auto_label`).
    #[arg(long = "subject", value_name = "PRIOR")]
    pub prior: Option<PathBuf>,
}

pub use skelcap_engine::calibration::subject::{JointRecord, SkeletonRecord, SubjectFile, SUBJECT_FORMAT, SUBJECT_VERSION};

pub fn run(args: &CalibrateArgs) -> anyhow::Result<()> {
    if args.static_trial.is_static || super::points::PointsFormat::of(&args.take).is_some() {
        return super::calibrate_static::run(
            &args.take,
            &args.subject,
            args.out_dir.as_deref(),
            args.frames,
            args.markerset.as_deref(),
            args.bvh_units,
            &args.static_trial,
        );
    }
    let mut take = Take::load(&args.take)?;
    for warning in &take.warnings {
        eprintln!("skelcap: warning: {warning}");
    }
    let mut range = FrameRange::resolve(args.frames, take.frame_count()).map_err(anyhow::Error::msg)?;
    if let (true, Some(prior)) = (take.labels.is_empty(), &args.prior) {
        let prior_subject = Subject::load(prior)?;
        let capture = CaptureConfig::default();
        let (cameras, centroids) = (&take.cameras, &take.centroids);
        let found = auto_label(
            &prior_subject,
            range.start..range.end,
            &mut |f| triangulate_frame(cameras, centroids, f, &capture),
            &capture,
            &AutoLabelConfig::default(),
        )
        .with_context(|| format!("{}: no first-frame labels", args.take.join("labels.csv").display()))?;
        say!("auto-labelled {} of {} markers at frame {} with {}", found.labelled, found.markers, found.frame, prior.display());
        range.start = found.frame;
        take.labels = found.labels;
    }
    if take.labels.is_empty() {
        anyhow::bail!(
            "{}: the gym take has no first-frame labels (labels.csv); label frame {} in the GUI or write labels.csv",
            args.take.join("take.toml").display(),
            range.start
        );
    }
    if let Some(out_dir) = &args.out_dir {
        let marker_names: Vec<String> = take.labels.iter().map(|l| l.marker.clone()).collect();
        let (frame_rate, units) = (take.manifest.frame_rate, take.manifest.units);
        PlannedOutputs { out_dir, marker_names: &marker_names, range, frame_rate, units, trc: true }.check()?;
    }
    let marker_set = args.markerset.as_deref().map(MarkerSet::read).transpose()?;
    let config = TakeCalibrationConfig::default();
    let progress = Progress::on_stderr();
    let calibrated = calibrate_take_with_marker_set(&take, &take.labels, range, marker_set.as_ref(), &config, &mut progress.staged())
        .with_context(|| args.take.display().to_string())?;
    drop(progress);
    let (run, result, marker_residual_rms_mm, seconds) =
        (calibrated.run, calibrated.calibration, calibrated.marker_residual_rms_mm, calibrated.seconds);
    let tracking = config.tracking;

    let mm = take.manifest.units.mm_per_unit();
    let subject = SubjectFile::from_calibration(&take.manifest.name, &args.take, [range.start, range.end], &result, marker_residual_rms_mm);
    let subject_json = serde_json::to_string_pretty(&subject)?;

    let report = Report::new(
        ReportHeader {
            command: "calibrate",
            take: &take.manifest.name,
            first_frame: range.start,
            frame_rate: take.manifest.frame_rate,
            marker_names: run.trajectories.marker_names.clone(),
            seconds,
        },
        run.stats,
        run.decisions,
        take.warnings.clone(),
        serde_json::to_value(tracking).unwrap_or_default(),
    );
    let mut report_value = serde_json::to_value(&report)?;
    report_value["joint_fits"] = serde_json::to_value(&result.joint_fits)?;
    report_value["limbs"] = serde_json::to_value(&result.limbs)?;
    report_value["placed_segments"] = serde_json::to_value(&result.placed_segments)?;
    report_value["markers_model"] = serde_json::to_value(&result.markers)?;
    report_value["marker_residual_rms_mm"] = serde_json::json!(marker_residual_rms_mm);
    report_value["rigid_groups"] = serde_json::json!(match &calibrated.marker_set {
        Some(set) => format!("segments of the {set} marker set, merged within a key body where the motion keeps them rigid"),
        None => "clustered from the motion".to_string(),
    });
    report_value["fitted_frames"] = serde_json::json!(result.poses.iter().filter(|p| p.is_some()).count());

    if let Some(out_dir) = &args.out_dir {
        let mut out = StagedOutput::new(out_dir)?;
        out.write(
            "joints.csv",
            skelcap_engine::export::joints_csv::to_csv(&result.skeleton, result.poses.iter().map(|p| p.as_ref()), range.start, mm)
                .as_bytes(),
        )?;
        let poses = result.filled_poses();
        if !poses.is_empty() {
            let bvh = to_bvh(&result.skeleton, &poses, take.manifest.frame_rate, args.bvh_units, &BvhConfig::default())?;
            out.write("motion.bvh", bvh.as_bytes())?;
            let fitted = Subject::from_file(&args.subject, subject.clone())?;
            out.write("motion.glb", &subject_glb(&fitted, result.poses.iter().map(Option::as_ref), take.manifest.frame_rate)?)?;
        }
        out.write("markers.csv", run.trajectories.to_csv(mm).as_bytes())?;
        let points = C3dPoints::from_trajectories(&run.trajectories, take.manifest.units);
        out.write("markers.c3d", &points.to_bytes().context("markers.c3d")?)?;
        out.write("markers.trc", trc::to_text(&points, "markers.trc", UpAxis::Y).context("markers.trc")?.as_bytes())?;
        out.write("report.json", serde_json::to_string_pretty(&report_value)?.as_bytes())?;
        write_atomically(&args.subject, subject_json.as_bytes())?;
        out.commit()?;
    } else {
        write_atomically(&args.subject, subject_json.as_bytes())?;
    }
    let located = result.joint_fits.iter().filter(|f| f.method.is_located()).count();
    say!(
        "calibrated {} from {} frames in {:.2} s: {located} of 13 key joints located, {} limbs measured, marker residual {:.2} mm RMS",
        take.manifest.name,
        range.len(),
        seconds,
        result.limbs.len(),
        marker_residual_rms_mm
    );
    for fit in &result.joint_fits {
        say!(
            "  {:14} {:11} {:5} frames  residual {:5.2} mm  range of motion {:5.1}°{}",
            fit.joint,
            fit.method,
            fit.frames_used,
            fit.residual_rms_mm,
            fit.range_of_motion_deg,
            fit.problem.as_deref().map(|p| format!("  ({p})")).unwrap_or_default()
        );
    }
    for placed in &result.placed_segments {
        say!(
            "  {} to {}: {:.1} mm from its markers' placement ({:.3} of the table, {} distances matched to {:.2} mm RMS)",
            placed.from,
            placed.to,
            placed.length_mm,
            placed.scale,
            placed.distances,
            placed.rms_mm
        );
    }
    Ok(())
}
