//! `skelcap calibrate STATIC.trc|STATIC.c3d --static --markerset FILE -o SUBJECT.json [--out-dir DIR]`:
//! a subject from a static trial with anatomical landmarks
//! ([`skelcap_engine::calibration::static_trial`]) instead of a gym. Reads the trial's labelled
//! markers (a TRC file is Y-up unless `--up z`), keeps those the marker set knows, locates the
//! joints from the set's landmark roles, and writes the subject file atomically; into DIR
//! `joints.csv`, `motion.bvh`, `markers.csv`, `markers.c3d`, `markers.trc` (Y-up) and
//! `report.json` (per joint the source that located it) through a staging folder. The summary on stdout says the same per joint.

use std::path::Path;

use anyhow::Context;

use skelcap_engine::calibration::joint_localisation::LocationMethod;
use skelcap_engine::calibration::static_trial::{calibrate_static, trial_trajectories, HipRegression, StaticTrialConfig};
use skelcap_engine::calibration::subject::SubjectFile;
use skelcap_engine::export::bvh::{to_bvh, BvhConfig, BvhUnits};
use skelcap_engine::export::report::{Report, ReportHeader};
use skelcap_engine::io::c3d::C3dPoints;
use skelcap_engine::io::output_dir::{write_atomically, StagedOutput};
use skelcap_engine::io::take::{FrameRange, Units};
use skelcap_engine::io::trc::{self, UpAxis};
use skelcap_engine::skeleton::markerset::MarkerSet;

use super::points::{read_points, PointsFormat, UpArg};

/// The options of `skelcap calibrate` for a static trial.
#[derive(Debug, clap::Args)]
pub struct StaticArgs {
    /// The input is a static trial: joints from the marker set's anatomical landmarks
    /// (implied by a .trc or .c3d input).
    #[arg(long = "static")]
    pub is_static: bool,
    /// With a TRC static trial: the axis that points up in the file (default y).
    #[arg(long, value_name = "y|z")]
    pub up: Option<UpArg>,
    /// With a static trial: the hip centre's regression, harrington (Harrington et al. 2007,
    /// default) or davis (Davis et al. 1991, with --leg-length-mm or the legs measured ASIS to
    /// medial malleolus).
    #[arg(long, value_name = "harrington|davis", default_value = "harrington")]
    pub hip: HipArg,
    /// With --hip davis: the leg length, mm.
    #[arg(long, value_name = "MM")]
    pub leg_length_mm: Option<f64>,
}

/// `--hip`: the static trial's hip regression.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum HipArg {
    Harrington,
    Davis,
}

/// Calibrate from the static trial `path` (frames `frames` of it) and write the subject file
/// `subject_path` (and with `out_dir`, the outputs there).
pub fn run(
    path: &Path,
    subject_path: &Path,
    out_dir: Option<&Path>,
    frames: Option<(usize, Option<usize>)>,
    markerset: Option<&Path>,
    bvh_units: BvhUnits,
    args: &StaticArgs,
) -> anyhow::Result<()> {
    let Some(format) = PointsFormat::of(path) else {
        anyhow::bail!("{}: --static needs a static trial as a .trc or .c3d file", path.display());
    };
    let (points, warnings) = read_points(path, format, args.up)?;
    // The set given, else the built-in set that holds every marker of the trial it knows.
    let (set, set_name) = match markerset {
        Some(set_path) => (MarkerSet::read(set_path)?, set_path.display().to_string()),
        None => match MarkerSet::recognise(&points.labels) {
            Some((name, set)) => (set, format!("assets/markersets/{name}.toml (recognised from the marker names)")),
            None => anyhow::bail!(
                "{}: no built-in marker set holds all its markers; name the set with --markerset FILE (the set whose markers carry landmark roles)",
                path.display()
            ),
        },
    };
    for warning in &warnings {
        eprintln!("skelcap: warning: {warning}");
    }
    let range = FrameRange::resolve(frames, points.frame_count).map_err(anyhow::Error::msg)?;
    let points = points.slice_frames(range.start..range.end);
    let (trajectories, unknown) = trial_trajectories(&points, &set);
    if trajectories.marker_count() == 0 {
        anyhow::bail!("{}: none of its {} markers is in the marker set {}", path.display(), points.labels.len(), set_name);
    }
    if !unknown.is_empty() {
        eprintln!(
            "skelcap: warning: {}: {} point(s) not in the marker set, left out: {}",
            path.display(),
            unknown.len(),
            unknown.join(", ")
        );
    }
    let hip = match args.hip {
        HipArg::Harrington => HipRegression::Harrington2007,
        HipArg::Davis => HipRegression::Davis1991 { leg_length_mm: args.leg_length_mm },
    };
    let config = StaticTrialConfig { hip, ..Default::default() };
    let result = calibrate_static(&trajectories, &set, &config, &mut |_, _, _| true).with_context(|| path.display().to_string())?;
    let calibration = &result.calibration;
    let name = path.file_stem().map_or_else(|| "static".to_string(), |s| s.to_string_lossy().into_owned());
    let subject = SubjectFile::from_calibration(&name, path, [range.start, range.end], calibration, result.marker_residual_rms_mm);
    let subject_json = serde_json::to_string_pretty(&subject)?;

    if let Some(out_dir) = out_dir {
        let report = Report::new(
            ReportHeader {
                command: "calibrate",
                take: &name,
                first_frame: range.start,
                frame_rate: trajectories.frame_rate,
                marker_names: trajectories.marker_names.clone(),
                seconds: result.seconds,
            },
            Vec::new(),
            Vec::new(),
            warnings,
            serde_json::json!({ "hip_regression": format!("{hip:?}"), "shoulder_fraction_of_upper_arm": config.shoulder_fraction_of_upper_arm }),
        );
        let mut report_value = serde_json::to_value(&report)?;
        report_value["calibration_source"] = serde_json::json!("static_trial");
        report_value["marker_set"] = serde_json::json!(set_name);
        report_value["joint_fits"] = serde_json::to_value(&calibration.joint_fits)?;
        report_value["limbs"] = serde_json::to_value(&calibration.limbs)?;
        report_value["placed_segments"] = serde_json::to_value(&calibration.placed_segments)?;
        report_value["markers_model"] = serde_json::to_value(&calibration.markers)?;
        report_value["marker_residual_rms_mm"] = serde_json::json!(result.marker_residual_rms_mm);
        report_value["static_only_markers"] = serde_json::json!(result.static_only_markers);
        report_value["points_not_in_marker_set"] = serde_json::json!(unknown);
        report_value["fitted_frames"] = serde_json::json!(calibration.poses.iter().filter(|p| p.is_some()).count());

        let mut out = StagedOutput::new(out_dir)?;
        out.write(
            "joints.csv",
            skelcap_engine::export::joints_csv::to_csv(
                &calibration.skeleton,
                calibration.poses.iter().map(|p| p.as_ref()),
                range.start,
                1.0,
            )
            .as_bytes(),
        )?;
        let poses = calibration.filled_poses();
        if !poses.is_empty() {
            let bvh = to_bvh(&calibration.skeleton, &poses, trajectories.frame_rate, bvh_units, &BvhConfig::default())?;
            out.write("motion.bvh", bvh.as_bytes())?;
        }
        out.write("markers.csv", result.trajectories.to_csv(1.0).as_bytes())?;
        let points = C3dPoints::from_trajectories(&result.trajectories, Units::Millimetres);
        out.write("markers.c3d", &points.to_bytes().context("markers.c3d")?)?;
        out.write("markers.trc", trc::to_text(&points, "markers.trc", UpAxis::Y).context("markers.trc")?.as_bytes())?;
        out.write("report.json", serde_json::to_string_pretty(&report_value)?.as_bytes())?;
        write_atomically(subject_path, subject_json.as_bytes())?;
        out.commit()?;
    } else {
        write_atomically(subject_path, subject_json.as_bytes())?;
    }
    summary(path, &result, range.len());
    Ok(())
}

fn summary(path: &Path, result: &skelcap_engine::calibration::static_trial::StaticCalibration, frames: usize) {
    let calibration = &result.calibration;
    let located = calibration.joint_fits.iter().filter(|f| f.method.is_located()).count();
    say!(
        "calibrated {} from a static trial of {frames} frames in {:.2} s: {located} of 13 key joints located by landmarks, {} limbs measured, {} markers in the model ({} static-only left out), marker residual {:.2} mm RMS",
        path.display(),
        result.seconds,
        calibration.limbs.len(),
        calibration.markers.len(),
        result.static_only_markers.len(),
        result.marker_residual_rms_mm
    );
    for fit in &calibration.joint_fits {
        let source = match (fit.method, fit.regression) {
            (LocationMethod::StaticLandmarks, Some(r)) => format!("static_landmarks ({r}) from {}", fit.frame_markers.join(", ")),
            (method, _) => method.to_string(),
        };
        say!("  {:14} {source}{}", fit.joint, fit.problem.as_deref().map(|p| format!("  ({p})")).unwrap_or_default());
    }
}
