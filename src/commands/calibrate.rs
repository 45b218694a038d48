//! `skelcap calibrate GYM_TAKE_DIR -o SUBJECT.json [--out-dir DIR] [--frames A..B]` (§3.1):
//! track the gym take skeleton-free, locate the key joints (rigid groups: the Vicon 41 body parts
//! when the markers carry its names), scale and fit the skeleton, derive the
//! marker model. Writes the subject file atomically, and into DIR `joints.csv`, `motion.bvh`,
//! `markers.csv`, `markers.c3d`, `markers.trc` (Y-up, as OpenSim reads it) and `report.json`
//! through a staging folder.

use std::path::PathBuf;

use anyhow::Context;

use skelcap_engine::calibration::subject::Subject;
use skelcap_engine::calibration::{calibrate_take, TakeCalibrationConfig};
use skelcap_engine::export::bvh::{to_bvh, BvhConfig};
use skelcap_engine::export::gltf::subject_glb;
use skelcap_engine::export::report::{Report, ReportHeader};
use skelcap_engine::io::c3d::C3dPoints;
use skelcap_engine::io::output_dir::{write_atomically, StagedOutput};
use skelcap_engine::io::take::{FrameRange, Take};
use skelcap_engine::io::trc::{self, UpAxis};

#[derive(Debug, clap::Args)]
pub struct CalibrateArgs {
    /// The gym take folder (take.toml, calibration.toml, centroids.csv, labels.csv).
    pub take: PathBuf,
    /// The subject file to write (skeleton and marker model).
    #[arg(short = 'o', long = "output")]
    pub subject: PathBuf,
    /// Where to write joints.csv, motion.bvh, markers.csv, markers.c3d, markers.trc and report.json.
    #[arg(long)]
    pub out_dir: Option<PathBuf>,
    /// Frames A..B (A inclusive, B exclusive); the labels then refer to frame A.
    #[arg(long, value_parser = FrameRange::parse)]
    pub frames: Option<(usize, Option<usize>)>,
}

pub use skelcap_engine::calibration::subject::{JointRecord, SkeletonRecord, SubjectFile, SUBJECT_FORMAT, SUBJECT_VERSION};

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
    let config = TakeCalibrationConfig::default();
    let calibrated =
        calibrate_take(&take, &take.labels, range, &config, &mut |_, _, _| true).with_context(|| args.take.display().to_string())?;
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
    report_value["rigid_groups"] =
        serde_json::json!(if calibrated.body_parts_known { "body parts of the cmu41 marker set" } else { "clustered from the motion" });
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
            let bvh = to_bvh(&result.skeleton, &poses, take.manifest.frame_rate, take.manifest.units, &BvhConfig::default())?;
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
