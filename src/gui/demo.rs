//! The bundled demo take: the CMU clip in `assets/clips/` filmed by the simulator's ring of 8
//! cameras, written once into the temporary folder and reused, with the CMU 41-marker set's body.
//! `skelcap` with no arguments opens it, tracks it, and shows markers, skeleton and body moving.

use std::path::{Path, PathBuf};

use anyhow::Context;

use crate::gui::body::SegmentSpec;
use skelcap_engine::io::c3d::C3dPoints;
use skelcap_engine::io::take::{FrameRange, Units};
use skelcap_engine::skeleton::markerset::MarkerSet;
use skelcap_sim::simulate::{simulate, BodyRadii, Rig, SimulationConfig, SimulationSetup, TakeInfo};

/// The clip, compiled in so the demo works wherever the binary is.
const CLIP: &[u8] = include_bytes!("../../assets/clips/135_02_clip.c3d");
const CLIP_NAME: &str = "assets/clips/135_02_clip.c3d";
/// The simulation's seed (any fixed value: the demo is the same take on every machine).
const DEMO_SEED: u64 = 1;

/// The body segments of a marker set, with the simulator's default radii.
pub fn segments_of(set: &MarkerSet) -> Vec<SegmentSpec> {
    let radii = BodyRadii::default();
    set.solids
        .iter()
        .map(|s| SegmentSpec { name: s.segment.clone(), from: s.from.clone(), to: s.to.clone(), radius_mm: radii.radius(s.kind) as f32 })
        .collect()
}

/// The demo take folder (simulated on first use into `root`) and its body segments.
pub fn demo_take(root: &Path) -> anyhow::Result<(PathBuf, Vec<SegmentSpec>)> {
    let set = MarkerSet::cmu41().context("built-in CMU 41-marker set")?;
    let take_dir = root.join("take");
    if !take_dir.join("take.toml").exists() {
        let (points, _) = C3dPoints::from_bytes(CLIP, Path::new(CLIP_NAME))?;
        let frames = FrameRange::resolve(None, points.frame_count).map_err(|e| anyhow::anyhow!("{CLIP_NAME}: {e}"))?;
        let setup = SimulationSetup { rig: Rig::Ring8, frames, seed: DEMO_SEED, projection_form: false };
        let simulation = simulate(&points, &set, &setup, &SimulationConfig::default()).context(CLIP_NAME)?;
        let info = TakeInfo { name: "demo_135_02_ring8".into(), units: Units::Millimetres, source: CLIP_NAME.into() };
        simulation.write(&take_dir, &root.join("truth"), &info).context("writing the demo take")?;
    }
    Ok((take_dir, segments_of(&set)))
}

/// The demo take's subject (`assets/subjects/demo_subject.json`, see its README), compiled in.
const SUBJECT: &str = include_str!("../../assets/subjects/demo_subject.json");

/// The demo subject file, written once into `root` (so the app loads it like any subject file).
pub fn demo_subject(root: &Path) -> anyhow::Result<PathBuf> {
    let path = root.join("demo_subject.json");
    if std::fs::read_to_string(&path).ok().as_deref() != Some(SUBJECT) {
        std::fs::create_dir_all(root).with_context(|| root.display().to_string())?;
        skelcap_engine::io::output_dir::write_atomically(&path, SUBJECT.as_bytes()).with_context(|| path.display().to_string())?;
    }
    Ok(path)
}

/// Where the demo lives: one folder per skelcap version in the temporary folder.
pub fn default_demo_root() -> PathBuf {
    std::env::temp_dir().join(format!("skelcap-demo-{}", env!("CARGO_PKG_VERSION")))
}
