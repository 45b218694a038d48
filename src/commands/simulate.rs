//! `skelcap simulate`: film real labeled motion (a C3D file) with a virtual camera rig and write a
//! take folder plus, separately, its ground truth (see [`crate::engine::simulate`]).

use std::path::PathBuf;

use anyhow::Context;

use crate::engine::c3d::C3dPoints;
use crate::engine::simulate::{self, MarkerSet, Rig, SimulationConfig, SimulationSetup, TakeInfo};
use crate::engine::take::{FrameRange, Units};

#[derive(Debug, clap::Args)]
pub struct SimulateArgs {
    /// Labeled motion to film: a C3D file whose marker names the marker set knows (CMU / Vicon 41).
    #[arg(long, value_name = "FILE")]
    pub c3d: PathBuf,
    /// Take folder to write (take.toml, calibration.toml, centroids.csv, labels.csv).
    #[arg(long, value_name = "TAKE_DIR")]
    pub out: PathBuf,
    /// Folder for the ground truth (markers.csv, centroids.csv, truth.json); not inside the take.
    #[arg(long, value_name = "TRUTH_DIR")]
    pub truth: PathBuf,
    /// Frames of the C3D to film, A (inclusive) to B (exclusive), counting the file's stored frames
    /// from 0 (whatever its first frame number); the take numbers them from 0 again.
    #[arg(long, value_name = "A..B")]
    pub frames: Option<String>,
    /// Camera rig: ring8, ring12 or uneven6.
    #[arg(long, value_name = "RIG", default_value = "ring8")]
    pub rig: String,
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
    /// Take name (default: the C3D file's stem and the rig).
    #[arg(long, value_name = "S")]
    pub name: Option<String>,
    /// Unit of the take's lengths: mm or m.
    #[arg(long, value_name = "mm|m", default_value = "mm")]
    pub units: String,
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

pub fn run(args: &SimulateArgs) -> anyhow::Result<()> {
    // Everything the command line can get wrong is checked before any file is read or written.
    let rig = Rig::parse(&args.rig).with_context(|| format!("--rig: unknown rig `{}` (expected ring8, ring12 or uneven6)", args.rig))?;
    let units = match args.units.as_str() {
        "mm" => Units::Millimetres,
        "m" => Units::Metres,
        other => anyhow::bail!("--units: expected mm or m, got `{other}`"),
    };
    let frames = args.frames.as_deref().map(FrameRange::parse).transpose().map_err(anyhow::Error::msg)?;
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

    let points = C3dPoints::read(&args.c3d)?;
    let frames = FrameRange::resolve(frames, points.frame_count).map_err(|e| anyhow::anyhow!("{}: {e}", args.c3d.display()))?;
    let setup = SimulationSetup { rig, frames, seed: args.seed, projection_form: args.projection_form };
    let started = std::time::Instant::now();
    let simulation = simulate::simulate(&points, &set, &setup, &config).with_context(|| args.c3d.display().to_string())?;
    let seconds = started.elapsed().as_secs_f64();
    let stem = args.c3d.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "take".into());
    let info = TakeInfo {
        name: args.name.clone().unwrap_or_else(|| format!("{stem}_{}", rig.as_str())),
        units,
        source: args.c3d.display().to_string(),
    };
    simulation.write(&args.out, &args.truth, &info)?;

    for warning in &simulation.warnings {
        eprintln!("skelcap: warning: {}: {warning}", args.c3d.display());
    }
    let total = simulation.total_stats();
    let seen = |n: usize| 100.0 * n as f64 / total.marker_views.max(1) as f64;
    println!(
        "simulated {} frames x {} markers with {} ({} cameras) in {seconds:.3} s: {} centroid rows",
        simulation.frame_count(),
        simulation.marker_count(),
        rig.as_str(),
        simulation.cameras.len(),
        simulation.rows.len()
    );
    println!(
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
    println!("take: {}  truth: {}", args.out.display(), args.truth.display());
    Ok(())
}
