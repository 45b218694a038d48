//! `skelcap simulate`: film real labeled motion (a C3D or TRC file) or a subject skeleton performing a
//! routine (`--skeleton FILE.asf --routine gym|fast`) with a virtual camera rig and write a take
//! folder plus, separately, its ground truth (see [`skelcap_sim::simulate`]; a skeleton's truth
//! adds joints.csv, skeleton.json and motion.bvh).

use std::path::PathBuf;

use anyhow::Context;

use skelcap_engine::io::take::{FrameRange, Units};
use skelcap_engine::skeleton::markerset::MarkerSet;
use skelcap_engine::skeleton::Skeleton;
use skelcap_sim::asf::{subject_from_asf, AsfSkeleton};
use skelcap_sim::simulate::{
    self, routines, subject_markers, Rig, Routine, RoutineConfig, SimulationConfig, SimulationSetup, SkeletonTake, TakeInfo,
};

use super::points::{read_points, PointsFormat, UpArg};

#[derive(Debug, clap::Args)]
pub struct SimulateArgs {
    /// Labeled motion to film: a C3D file whose marker names the marker set knows (CMU / Vicon 41).
    #[arg(long, value_name = "FILE", required_unless_present_any = ["skeleton", "trc"], conflicts_with_all = ["skeleton", "trc"])]
    pub c3d: Option<PathBuf>,
    /// Instead of a C3D: labeled motion in a TRC file (OpenSim, Pose2Sim, Cortex), read as `--up`
    /// says; its markers must be in the marker set (`--markerset` for other sets than CMU's).
    #[arg(long, value_name = "FILE", conflicts_with = "skeleton")]
    pub trc: Option<PathBuf>,
    /// With --trc: the axis that points up in the file (default y, as OpenSim and Pose2Sim write
    /// it; skelcap's world is Z-up).
    #[arg(long, value_name = "y|z", requires = "trc")]
    pub up: Option<UpArg>,
    /// Instead of a C3D: an Acclaim ASF skeleton (e.g. CMU's 135.asf); the built-in H-Anim
    /// template scaled to it performs `--routine` with the Vicon 41 markers rigidly attached.
    #[arg(long, value_name = "ASF_FILE", requires = "routine")]
    pub skeleton: Option<PathBuf>,
    /// With --skeleton: gym (the slow calibration sequence, 80.5 s) or fast (karate-speed
    /// kicks, punches and turns, 6.2 s).
    #[arg(long, value_name = "gym|fast", requires = "skeleton")]
    pub routine: Option<RoutineArg>,
    /// Take folder to write (take.toml, calibration.toml, centroids.csv, labels.csv).
    #[arg(long, value_name = "TAKE_DIR")]
    pub out: PathBuf,
    /// Folder for the ground truth (markers.csv, centroids.csv, truth.json; with --skeleton also
    /// joints.csv, skeleton.json and motion.bvh); not inside the take.
    #[arg(long, value_name = "TRUTH_DIR")]
    pub truth: PathBuf,
    /// With --c3d or --trc: frames of the file to film, A..B (A inclusive, B exclusive), counting the file's
    /// stored frames from 0 (whatever its first frame number); the take numbers them from 0 again.
    /// With --skeleton: a frame count N, the routine stretched or compressed in time to N frames
    /// at 120 Hz (default: its natural length).
    #[arg(long, value_name = "A..B|N")]
    pub frames: Option<String>,
    /// Camera rig: ring8, ring12 or uneven6.
    #[arg(long, value_name = "RIG", default_value = "ring8")]
    pub rig: RigArg,
    /// Gaussian centroid noise, px per image axis (default 0.25).
    #[arg(long, value_name = "F")]
    pub noise_px: Option<f64>,
    /// Mean number of random ghost centroids per view per frame (Poisson; default 0.5).
    #[arg(long, value_name = "F")]
    pub ghosts: Option<f64>,
    /// Probability that a visible marker is missing from a view (default 0.01).
    #[arg(long, value_name = "F")]
    pub dropout: Option<f64>,
    /// Flickering reflection spots per camera (default 3; 0 for none).
    #[arg(long, value_name = "N")]
    pub reflections: Option<usize>,
    /// Seed of every random draw; the same seed gives the same take.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub seed: u64,
    /// Take name (default: the C3D, TRC or ASF file's stem, the routine and the rig).
    #[arg(long, value_name = "S")]
    pub name: Option<String>,
    /// Unit of the take's lengths: mm or m.
    #[arg(long, value_name = "mm|m", default_value = "mm")]
    pub units: UnitsArg,
    /// Write every camera as a raw 3x4 projection matrix (rigs without lens distortion only).
    #[arg(long)]
    pub projection_form: bool,
    /// Hide markers only when they leave the image (no facing or body occlusion).
    #[arg(long)]
    pub no_occlusion: bool,
    /// RMS 3-D error of the first-frame labels, mm (default 15).
    #[arg(long, value_name = "F")]
    pub label_jitter_mm: Option<f64>,
    /// Marker set file (default: the built-in CMU / Vicon 41-marker set).
    #[arg(long, value_name = "FILE")]
    pub markerset: Option<PathBuf>,
}

/// `--rig`: a camera rig of the simulator ([`Rig`]), by its name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RigArg {
    #[value(name = "ring8")]
    Ring8,
    #[value(name = "ring12")]
    Ring12,
    #[value(name = "uneven6")]
    Uneven6,
}

impl From<RigArg> for Rig {
    fn from(rig: RigArg) -> Self {
        match rig {
            RigArg::Ring8 => Rig::Ring8,
            RigArg::Ring12 => Rig::Ring12,
            RigArg::Uneven6 => Rig::Uneven6,
        }
    }
}

/// `--routine`: a routine of the simulated skeleton ([`Routine`]), by its name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RoutineArg {
    #[value(name = "gym")]
    Gym,
    #[value(name = "fast")]
    Fast,
}

impl From<RoutineArg> for Routine {
    fn from(routine: RoutineArg) -> Self {
        match routine {
            RoutineArg::Gym => Routine::Gym,
            RoutineArg::Fast => Routine::Fast,
        }
    }
}

/// `--units`: the unit of the take's lengths ([`Units`]), by the name take.toml gives it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum UnitsArg {
    #[value(name = "mm")]
    Mm,
    #[value(name = "m")]
    M,
}

impl From<UnitsArg> for Units {
    fn from(units: UnitsArg) -> Self {
        match units {
            UnitsArg::Mm => Units::Millimetres,
            UnitsArg::M => Units::Metres,
        }
    }
}

pub fn run(args: &SimulateArgs) -> anyhow::Result<()> {
    // Everything the command line can get wrong is checked before any file is read or written
    // (clap has checked the names of the rig, the routine and the units).
    let rig = Rig::from(args.rig);
    let units = Units::from(args.units);
    let mut config = SimulationConfig::default();
    if let Some(v) = args.noise_px {
        config.noise_px = v;
    }
    if let Some(v) = args.ghosts {
        config.ghosts_per_view = v;
    }
    if let Some(v) = args.dropout {
        config.dropout_probability = v;
    }
    if let Some(v) = args.reflections {
        config.reflections_per_camera = v;
    }
    if let Some(v) = args.label_jitter_mm {
        config.label_jitter_mm = v;
    }
    config.occlusion.enabled = !args.no_occlusion;
    config.validate()?;
    if std::path::absolute(&args.out).ok() == std::path::absolute(&args.truth).ok() {
        anyhow::bail!("--out and --truth must be different folders (both are {})", args.out.display());
    }
    let set = match &args.markerset {
        Some(path) => MarkerSet::read(path)?,
        None => MarkerSet::cmu41()?,
    };

    let motion = match (&args.c3d, &args.trc) {
        (Some(c3d), _) => Some((c3d, PointsFormat::C3d)),
        (None, Some(trc)) => Some((trc, PointsFormat::Trc)),
        (None, None) => None,
    };
    let (input, stem_suffix, started, simulation) = match (motion, &args.skeleton) {
        (Some((path, format)), _) => {
            let frames = args.frames.as_deref().map(FrameRange::parse).transpose().map_err(anyhow::Error::msg)?;
            let (points, warnings) = read_points(path, format, args.up)?;
            for warning in &warnings {
                eprintln!("skelcap: warning: {warning}");
            }
            let frames = FrameRange::resolve(frames, points.frame_count).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
            let setup = SimulationSetup { rig, frames, seed: args.seed, projection_form: args.projection_form };
            let started = std::time::Instant::now();
            let simulation = simulate::simulate(&points, &set, &setup, &config).with_context(|| path.display().to_string())?;
            (path, String::new(), started, simulation)
        }
        (None, Some(asf_path)) => {
            let routine = Routine::from(args.routine.context("--skeleton needs --routine gym or fast")?);
            let frames = match args.frames.as_deref() {
                None => None,
                Some(text) => Some(
                    text.parse::<usize>()
                        .ok()
                        .filter(|n| *n >= 2)
                        .with_context(|| format!("--frames: with --skeleton, expected a frame count of at least 2, got `{text}`"))?,
                ),
            };
            let asf = AsfSkeleton::read(asf_path)?;
            let template = Skeleton::default_template()?;
            let subject = subject_from_asf(&template, &asf)?;
            let markers = subject_markers(&template, &subject, &template.default_rigid_markers()?);
            let motion = routines::generate(&subject, routine, frames, &RoutineConfig::default())?;
            let take = SkeletonTake::new(subject, markers, motion, asf_path.display().to_string())?;
            let frames = FrameRange { start: 0, end: take.frame_count() };
            let setup = SimulationSetup { rig, frames, seed: args.seed, projection_form: args.projection_form };
            let started = std::time::Instant::now();
            let simulation = simulate::simulate_skeleton(&take, &set, &setup, &config).with_context(|| asf_path.display().to_string())?;
            (asf_path, format!("_{}", routine.as_str()), started, simulation)
        }
        (None, None) => anyhow::bail!("give --c3d FILE, --trc FILE or --skeleton ASF_FILE --routine gym|fast"),
    };
    let seconds = started.elapsed().as_secs_f64();
    let stem = input.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "take".into());
    let info = TakeInfo {
        name: args.name.clone().unwrap_or_else(|| format!("{stem}{stem_suffix}_{}", rig.as_str())),
        units,
        source: match &simulation.skeleton {
            Some(truth) => format!("{} ({} routine)", input.display(), truth.routine.as_str()),
            None => input.display().to_string(),
        },
    };
    simulation.write(&args.out, &args.truth, &info)?;

    for warning in &simulation.warnings {
        eprintln!("skelcap: warning: {}: {warning}", input.display());
    }
    let total = simulation.total_stats();
    let seen = |n: usize| 100.0 * n as f64 / total.marker_views.max(1) as f64;
    say!(
        "simulated {} frames x {} markers with {} ({} cameras) in {seconds:.3} s: {} centroid rows",
        simulation.frame_count(),
        simulation.marker_count(),
        rig.as_str(),
        simulation.cameras.len(),
        simulation.rows.len()
    );
    say!(
        "marker-views: {:.1}% recorded, {:.1}% out of view, {:.1}% facing away, {:.1}% occluded, {:.1}% dropped; {} merged blobs, {} ghosts, {} reflections",
        seen(total.recorded),
        seen(total.out_of_view),
        seen(total.facing_away),
        seen(total.occluded),
        seen(total.dropped),
        total.merged_centroids,
        total.ghosts,
        total.reflections
    );
    say!("take: {}  truth: {}", args.out.display(), args.truth.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::ValueEnum;

    /// The command line names every rig, routine and unit as the simulator and take.toml do.
    #[test]
    fn the_command_line_names_are_the_library_names() {
        let name = |v: Option<clap::builder::PossibleValue>| v.map(|v| v.get_name().to_string());
        for &rig in RigArg::value_variants() {
            assert_eq!(name(rig.to_possible_value()).as_deref(), Some(Rig::from(rig).as_str()));
        }
        for &routine in RoutineArg::value_variants() {
            assert_eq!(name(routine.to_possible_value()).as_deref(), Some(Routine::from(routine).as_str()));
        }
        for &units in UnitsArg::value_variants() {
            assert_eq!(name(units.to_possible_value()).as_deref(), Some(Units::from(units).as_str()));
        }
        assert_eq!((RigArg::value_variants().len(), RoutineArg::value_variants().len()), (Rig::ALL.len(), Routine::ALL.len()));
    }
}
