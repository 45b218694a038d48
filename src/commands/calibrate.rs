//! `skelcap calibrate GYM_TAKE_DIR -o SUBJECT.json [--out-dir DIR] [--frames A..B]` (§3.1):
//! track the gym take skeleton-free, locate the key joints (rigid groups: the Vicon 41 body parts
//! when the markers carry its names), scale and fit the skeleton, derive the
//! marker model. Writes the subject file atomically, and into DIR `joints.csv`, `motion.bvh`,
//! `markers.csv`, `markers.c3d` and `report.json` through a staging folder.

use std::path::PathBuf;

use anyhow::Context;

use crate::engine::bvh::{to_bvh, BvhConfig};
use crate::engine::c3d::C3dPoints;
use crate::engine::calibration::{calibrate_with_body_parts, Calibration, CalibrationConfig};
use crate::engine::simulate::MarkerSet;
use crate::engine::output_dir::{write_atomically, StagedOutput};
use crate::engine::report::Report;
use crate::engine::skeleton::{Anthropometry, Skeleton};
use crate::engine::take::{FrameRange, Take};
use crate::engine::gym_tracking::{track_gym, GymTrackingConfig};

#[derive(Debug, clap::Args)]
pub struct CalibrateArgs {
    /// The gym take folder (take.toml, calibration.toml, centroids.csv, labels.csv).
    pub take: PathBuf,
    /// The subject file to write (skeleton and marker model).
    #[arg(short = 'o', long = "output")]
    pub subject: PathBuf,
    /// Where to write joints.csv, motion.bvh, markers.csv, markers.c3d and report.json.
    #[arg(long)]
    pub out_dir: Option<PathBuf>,
    /// Frames A..B (A inclusive, B exclusive); the labels then refer to frame A.
    #[arg(long, value_parser = FrameRange::parse)]
    pub frames: Option<(usize, Option<usize>)>,
}

use crate::engine::rigid_offsets::refine_rigid_offsets;
pub use crate::engine::subject::{JointRecord, SkeletonRecord, SubjectFile, SUBJECT_FORMAT, SUBJECT_VERSION};

/// Rounds of the rigid-offset refinement after the global fit (each lowers the rigid residual;
/// the third changes offsets by well under a millimetre on the skeleton-driven gym).
const RIGID_OFFSET_ROUNDS: usize = 3;

pub fn run(args: &CalibrateArgs) -> anyhow::Result<()> {
    let take = Take::load(&args.take)?;
    for warning in &take.warnings {
        eprintln!("skelcap: warning: {warning}");
    }
    let range = FrameRange::resolve(args.frames, take.frame_count()).map_err(anyhow::Error::msg)?;
    if take.labels.is_empty() {
        anyhow::bail!(
            "{}: the gym take has no first-frame labels (labels.csv); label frame {} in the GUI or write labels.csv",
            args.take.join("take.toml").display(),
            range.start
        );
    }
    let template = Skeleton::default_template()?;
    let table = Anthropometry::default_table(&template)?;
    let clock = std::time::Instant::now();
    let tracking = GymTrackingConfig::default();
    let run = track_gym(&take.cameras, &take.centroids, &take.labels, range.start, range.end, take.manifest.frame_rate, &tracking, &mut |_, _| true);
    let marker_joints: Vec<String> = run
        .trajectories
        .marker_names
        .iter()
        .map(|name| take.labels.iter().find(|l| &l.marker == name).map(|l| l.joint.clone()).unwrap_or_default())
        .collect();
    // The body parts of the Vicon 41 set when every marker is one of its (§3.1.1's labels name a
    // body part and a joint); else the localisation clusters rigid groups from the motion.
    let marker_set = MarkerSet::cmu41()?;
    let body_parts: Option<Vec<String>> =
        run.trajectories.marker_names.iter().map(|name| marker_set.marker(name).map(|m| m.segment.clone())).collect();
    let mut result = calibrate_with_body_parts(
        &run.trajectories,
        &marker_joints,
        body_parts.as_deref(),
        &template,
        &table,
        &CalibrationConfig::default(),
        &mut |_, _, _| true,
    )
        .with_context(|| format!("{}: calibration", args.take.display()))?;
    // The sphere model leaves segments free to turn about their bones; capture needs rigid offsets.
    let refine_fit = crate::engine::fitting::FitConfig { max_iterations: 20, ..Default::default() };
    // The refit postures only serve the offsets: the joints.csv and BVH keep the global fit's
    // postures, whose joints are nearer the truth (key joints 10.1 vs 12.4 mm RMS on the gym).
    let mut rigid_poses = result.poses.clone();
    refine_rigid_offsets(&result.skeleton, &run.trajectories, &mut result.markers, &mut rigid_poses, RIGID_OFFSET_ROUNDS, &refine_fit, &mut |_, _| true)
        .with_context(|| format!("{}: rigid marker offsets", args.take.display()))?;
    let seconds = clock.elapsed().as_secs_f64();

    let mm = take.manifest.units.mm_per_unit();
    let residuals: Vec<f64> = result.marker_rms_mm.iter().flatten().copied().collect();
    let marker_residual_rms_mm = (residuals.iter().map(|r| r * r).sum::<f64>() / residuals.len().max(1) as f64).sqrt();
    let subject = subject_file(&take.manifest.name, &args.take, range, &result, marker_residual_rms_mm);
    let subject_json = serde_json::to_string_pretty(&subject)?;

    let report = Report::new(
        "calibrate",
        &take.manifest.name,
        range.start,
        take.manifest.frame_rate,
        run.trajectories.marker_names.clone(),
        seconds,
        run.stats,
        run.decisions,
        take.warnings.clone(),
        serde_json::json!({ "tracking": tracking.tracking, "segment_frames": tracking.segment_frames }),
    );
    let mut report_value = serde_json::to_value(&report)?;
    report_value["joint_fits"] = serde_json::to_value(&result.joint_fits)?;
    report_value["limbs"] = serde_json::to_value(&result.limbs)?;
    report_value["markers_model"] = serde_json::to_value(&result.markers)?;
    report_value["marker_residual_rms_mm"] = serde_json::json!(marker_residual_rms_mm);
    report_value["rigid_groups"] =
        serde_json::json!(if body_parts.is_some() { "body parts of the cmu41 marker set" } else { "clustered from the motion" });
    report_value["fitted_frames"] = serde_json::json!(result.poses.iter().filter(|p| p.is_some()).count());

    if let Some(out_dir) = &args.out_dir {
        let mut out = StagedOutput::new(out_dir)?;
        out.write("joints.csv", crate::engine::joints_csv::to_csv(&result.skeleton, result.poses.iter().map(|p| p.as_ref()), range.start, mm).as_bytes())?;
        let poses = filled_poses(&result);
        if !poses.is_empty() {
            let bvh = to_bvh(&result.skeleton, &poses, take.manifest.frame_rate, take.manifest.units, &BvhConfig::default())?;
            out.write("motion.bvh", bvh.as_bytes())?;
        }
        out.write("markers.csv", run.trajectories.to_csv(mm).as_bytes())?;
        let c3d = C3dPoints::from_trajectories(&run.trajectories, take.manifest.units).to_bytes().context("markers.c3d")?;
        out.write("markers.c3d", &c3d)?;
        out.write("report.json", serde_json::to_string_pretty(&report_value)?.as_bytes())?;
        write_atomically(&args.subject, subject_json.as_bytes())?;
        out.commit()?;
    } else {
        write_atomically(&args.subject, subject_json.as_bytes())?;
    }
    let located = result.joint_fits.iter().filter(|f| f.method != "not_located").count();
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
    Ok(())
}

fn subject_file(name: &str, take: &std::path::Path, range: FrameRange, result: &Calibration, marker_residual_rms_mm: f64) -> SubjectFile {
    SubjectFile {
        format: SUBJECT_FORMAT.into(),
        version: SUBJECT_VERSION,
        name: name.to_string(),
        source_take: take.display().to_string(),
        frames: [range.start, range.end],
        skeleton: SkeletonRecord::from_skeleton(&result.skeleton),
        limbs: result.limbs.clone(),
        markers: result.markers.clone(),
        joint_fits: result.joint_fits.clone(),
        marker_residual_rms_mm,
    }
}

/// Every frame's pose, a frame without a fit repeating the nearest earlier one (the first fitted
/// pose before it), so the animation has one pose per frame.
fn filled_poses(result: &Calibration) -> Vec<crate::engine::skeleton::Pose> {
    let Some(first) = result.poses.iter().flatten().next().cloned() else { return Vec::new() };
    let mut last = first;
    result
        .poses
        .iter()
        .map(|p| {
            if let Some(p) = p {
                last = p.clone();
            }
            last.clone()
        })
        .collect()
}
