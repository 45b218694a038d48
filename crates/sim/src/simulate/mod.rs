//! The simulator: a synthetic take, with its ground truth, from real labeled motion.
//!
//! In: labeled 3-D marker trajectories ([`C3dPoints`], e.g. a CMU take), a [`MarkerSet`] (the
//! joint and segment of each marker name), a [`SimulationSetup`] (rig, frames, seed) and a
//! [`SimulationConfig`] (noise and artefacts). Out: a [`Simulation`] that writes a take folder
//! exactly as take-format.md describes (take.toml, calibration.toml, centroids.csv, labels.csv) and,
//! into a separate folder, the truth (`markers.csv` true 3-D positions, `centroids.csv` with the
//! identity of every centroid row, `truth.json` with the rig, configuration and statistics).
//!
//! Algorithm: place the rig's cameras around the motion's bounding box ([`rig`]); in each frame
//! rebuild the body's solids from the markers and decide, per marker and camera, whether the marker
//! is recorded ([`occlusion`]: in the image, facing the camera, not hidden by another body part);
//! project the recorded markers through the lens, drop a few, merge blobs that overlap, add pixel
//! noise, ghosts and flickering reflections ([`realism`]); shuffle the rows of each frame. The first
//! frame's labels get click-like 3-D jitter. Every random draw comes from ChaCha8 streams seeded by
//! the setup's seed, one stream per effect, so a take is reproducible and changing one effect (say
//! the ghost rate) leaves the others' draws unchanged.
//!
//! A take can also be driven by a skeleton ([`simulate_skeleton`]): a subject skeleton performs a
//! procedural routine ([`routines`]: the calibration gym or a fast karate-like sequence) with
//! markers rigidly attached ([`skeleton_take`]); the truth folder then also holds `joints.csv`
//! (every joint's true centre per frame), `skeleton.json` (true bone lengths and marker offsets),
//! `subject.json` (the same as a subject file, for measuring capture apart from calibration)
//! and `motion.bvh` (the true animation), and truth.json a `skeleton` section naming them.
//!
//! This produces the input the paper's method starts from (§3: 2-D centroids from eight
//! calibrated cameras, "noisy, incomplete, with ghost markers"), with the answer kept aside for
//! `skelcap evaluate`.

pub mod occlusion;
pub mod realism;
pub mod rig;
pub mod routines;
pub mod skeleton_take;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use glam::{DVec2, DVec3};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Poisson, StandardNormal};

use skelcap_engine::export::bvh::BvhError;
use skelcap_engine::geometry::camera::Camera;
use skelcap_engine::io::c3d::C3dPoints;
use skelcap_engine::io::calibration_file;
use skelcap_engine::io::labels::{self, Label};
use skelcap_engine::io::output_dir::{OutputError, StagedOutput};
use skelcap_engine::io::take::{FrameRange, TakeManifest, Units};

pub use occlusion::{BodyModel, BodyPose, BodyRadii, OcclusionConfig, OcclusionError, Visibility};
pub use rig::{Rig, RigConfig, RigError, Volume};
pub use routines::{Routine, RoutineConfig, RoutineError, RoutineMotion};
use skelcap_engine::skeleton::markerset::MarkerSet;
pub use skeleton_take::{subject_markers, SkeletonTake, SkeletonTakeError, SkeletonTruth};

/// The artefacts of a simulated capture. Defaults are "default realism": what a well-set-up
/// optical system delivers on a fast take.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SimulationConfig {
    /// Standard deviation of the Gaussian noise added to each centroid, per image axis, px.
    /// Default 0.25 px (sub-pixel blob centroiding on a well-exposed marker).
    pub noise_px: f64,
    /// Probability that a visible marker is not reported in one view (a blob under threshold).
    /// Default 0.01.
    pub dropout_probability: f64,
    /// Mean number of random ghost centroids per view per frame (Poisson, uniform over the
    /// image). Default 0.5.
    pub ghosts_per_view: f64,
    /// Fixed reflection spots per camera (shiny surfaces, other cameras' strobes). Default 3.
    pub reflections_per_camera: usize,
    /// Mean length of a stretch during which a reflection is lit, frames. Default 30.
    pub reflection_on_frames: f64,
    /// Mean length of a stretch during which it is dark, frames. Default 150 (lit 1/6 of the time,
    /// so 0.5 reflections per view per frame with the default 3 spots).
    pub reflection_off_frames: f64,
    /// Jitter of a reflection's centroid around its spot, px. Default 0.1.
    pub reflection_jitter_px: f64,
    /// Two recorded markers whose ideal projections are closer than this overlap into one blob,
    /// reported as one centroid at their mean, px. Default 3 (the size of a marker blob 4-5 m away).
    pub merge_distance_px: f64,
    /// RMS 3-D distance of a first-frame label from its marker (a user's click), mm. Default 15;
    /// take-format.md promises labels within about 30 mm, which 99 % of these are.
    pub label_jitter_mm: f64,
    /// Whether a rig that has lens distortion (Uneven6) gets it. Centroids are always projected
    /// through the camera's lens model, as a sensor reports them. Default true.
    pub lens_distortion: bool,
    pub occlusion: OcclusionConfig,
    pub rig: RigConfig,
}

impl Default for SimulationConfig {
    fn default() -> Self {
        Self {
            noise_px: 0.25,
            dropout_probability: 0.01,
            ghosts_per_view: 0.5,
            reflections_per_camera: 3,
            reflection_on_frames: 30.0,
            reflection_off_frames: 150.0,
            reflection_jitter_px: 0.1,
            merge_distance_px: 3.0,
            label_jitter_mm: 15.0,
            lens_distortion: true,
            occlusion: OcclusionConfig::default(),
            rig: RigConfig::default(),
        }
    }
}

impl SimulationConfig {
    /// Check every value is usable; the error names the field.
    pub fn validate(&self) -> Result<(), SimulateError> {
        let bad = |field: &'static str, problem: String| Err(SimulateError::Config { field, problem });
        let non_negative = [
            ("noise_px", self.noise_px),
            ("ghosts_per_view", self.ghosts_per_view),
            ("reflection_jitter_px", self.reflection_jitter_px),
            ("merge_distance_px", self.merge_distance_px),
            ("label_jitter_mm", self.label_jitter_mm),
            ("occlusion.contact_margin_mm", self.occlusion.contact_margin_mm),
            ("occlusion.min_normal_offset_mm", self.occlusion.min_normal_offset_mm),
            ("occlusion.near_mm", self.occlusion.near_mm),
        ];
        for (field, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return bad(field, format!("must be a finite number >= 0, got {value}"));
            }
        }
        if !(0.0..=1.0).contains(&self.dropout_probability) {
            return bad("dropout_probability", format!("must be between 0 and 1, got {}", self.dropout_probability));
        }
        for (field, value) in [("reflection_on_frames", self.reflection_on_frames), ("reflection_off_frames", self.reflection_off_frames)] {
            if !(value.is_finite() && value >= 1.0) {
                return bad(field, format!("must be at least 1 frame, got {value}"));
            }
        }
        if !(self.occlusion.facing_limit_deg.is_finite() && (0.0..=180.0).contains(&self.occlusion.facing_limit_deg)) {
            return bad("occlusion.facing_limit_deg", format!("must be between 0 and 180, got {}", self.occlusion.facing_limit_deg));
        }
        let r = &self.occlusion.radii;
        for (field, value) in [
            ("occlusion.radii.head_mm", r.head_mm),
            ("occlusion.radii.torso_mm", r.torso_mm),
            ("occlusion.radii.pelvis_mm", r.pelvis_mm),
            ("occlusion.radii.shoulder_mm", r.shoulder_mm),
            ("occlusion.radii.upper_arm_mm", r.upper_arm_mm),
            ("occlusion.radii.forearm_mm", r.forearm_mm),
            ("occlusion.radii.hand_mm", r.hand_mm),
            ("occlusion.radii.thigh_mm", r.thigh_mm),
            ("occlusion.radii.shank_mm", r.shank_mm),
            ("occlusion.radii.foot_mm", r.foot_mm),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return bad(field, format!("must be a finite number >= 0, got {value}"));
            }
        }
        Ok(())
    }
}

/// What to film: the rig, the frames of the motion, the seed.
#[derive(Debug, Clone, PartialEq)]
pub struct SimulationSetup {
    pub rig: Rig,
    /// Frames of the motion (0-based stored frames of the C3D), renumbered from 0 in the take.
    pub frames: FrameRange,
    pub seed: u64,
    /// Write every camera as a raw 3x4 `projection` (the paper's calibration form); only for a
    /// rig without lens distortion, since that form has none.
    pub projection_form: bool,
}

/// Errors of the simulator.
#[derive(Debug, thiserror::Error)]
pub enum SimulateError {
    #[error("simulation configuration: `{field}` {problem}")]
    Config { field: &'static str, problem: String },
    #[error("--frames: {start}..{end} is not a non-empty range within the motion's {frame_count} frames")]
    Frames { start: usize, end: usize, frame_count: usize },
    #[error("the motion holds {found} positions, expected {expected} ({frame_count} frames x {point_count} points)")]
    Points { expected: usize, found: usize, frame_count: usize, point_count: usize },
    #[error("the motion's frame rate {0} is not a positive number of Hz")]
    FrameRate(f64),
    #[error("none of the motion's {count} point labels ({examples}) is a marker of the marker set")]
    NoKnownMarkers { count: usize, examples: String },
    #[error("--projection-form: rig {rig} has lens distortion, which the projection form cannot hold")]
    ProjectionFormWithDistortion { rig: &'static str },
    #[error("the take folder and the truth folder must be different folders (both are {})", .0.display())]
    SameFolder(PathBuf),
    #[error("{0}")]
    Body(String),
    #[error(transparent)]
    Occlusion(#[from] OcclusionError),
    #[error(transparent)]
    Rig(#[from] RigError),
    #[error(transparent)]
    Output(#[from] OutputError),
    #[error(transparent)]
    Bvh(#[from] BvhError),
}

/// The ground truth of one centroid row.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CentroidTruth {
    /// The projection of marker `.0` (index into [`Simulation::marker_names`]).
    Marker(u16),
    /// One blob from several markers: `members[start..start + len]` of [`Simulation::merged_members`].
    Merged { start: u32, len: u16 },
    /// A random ghost centroid.
    Ghost,
    /// A persistent reflection spot.
    Reflection,
}

/// One centroid row of the take, with its truth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CentroidRow {
    /// Take frame (0-based in the simulated range).
    pub frame: u32,
    pub camera: u16,
    /// Pixel (lens-distorted, as the sensor reports it).
    pub position: DVec2,
    pub truth: CentroidTruth,
}

/// What one camera recorded over the take, counted in marker-views (a marker present in the
/// motion in one frame is one marker-view for every camera).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct ViewStats {
    pub marker_views: usize,
    /// Behind the camera, too near, or projecting outside the image.
    pub out_of_view: usize,
    /// On the far side of its own segment.
    pub facing_away: usize,
    /// Hidden by another body part.
    pub occluded: usize,
    /// Visible but not reported (random dropout).
    pub dropped: usize,
    /// Visible and reported, alone or in a merged blob.
    pub recorded: usize,
    /// Recorded marker-views that went into a merged blob.
    pub merged_marker_views: usize,
    /// Centroid rows of single markers.
    pub marker_centroids: usize,
    /// Centroid rows of merged blobs.
    pub merged_centroids: usize,
    pub ghosts: usize,
    pub reflections: usize,
}

impl ViewStats {
    fn add(&mut self, other: &ViewStats) {
        self.marker_views += other.marker_views;
        self.out_of_view += other.out_of_view;
        self.facing_away += other.facing_away;
        self.occluded += other.occluded;
        self.dropped += other.dropped;
        self.recorded += other.recorded;
        self.merged_marker_views += other.merged_marker_views;
        self.marker_centroids += other.marker_centroids;
        self.merged_centroids += other.merged_centroids;
        self.ghosts += other.ghosts;
        self.reflections += other.reflections;
    }
}

/// A simulated take and its truth, in memory (lengths in mm).
#[derive(Debug, Clone)]
pub struct Simulation {
    pub setup: SimulationSetup,
    pub config: SimulationConfig,
    pub cameras: Vec<Camera>,
    /// The simulated markers, in the motion's order.
    pub marker_names: Vec<String>,
    /// Per marker, its joint from the marker set.
    pub joints: Vec<String>,
    pub frame_rate: f64,
    /// The motion file's frame number (0-based) of take frame 0.
    pub source_first_frame: usize,
    pub volume: Volume,
    /// True positions, `truth[frame * marker_count + marker]`, mm, NaN where the motion has none.
    pub truth: Vec<DVec3>,
    /// Every centroid row, in the order written (frame by frame, shuffled within a frame).
    pub rows: Vec<CentroidRow>,
    /// The markers of merged blobs (see [`CentroidTruth::Merged`]).
    pub merged_members: Vec<u16>,
    /// First-frame labels (jittered positions, mm).
    pub labels: Vec<Label>,
    pub camera_stats: Vec<ViewStats>,
    /// The same counts per marker, over all cameras (centroid and blob counts stay zero: a blob
    /// is not one marker's).
    pub marker_stats: Vec<ViewStats>,
    /// `recorded_views_histogram[k]`: marker-frames recorded by exactly k cameras.
    pub recorded_views_histogram: Vec<usize>,
    /// Remarks for the user (unknown point labels left out, ...).
    pub warnings: Vec<String>,
    /// The skeleton's truth when the motion was a skeleton's ([`simulate_skeleton`]).
    pub skeleton: Option<SkeletonTruth>,
}

/// How the take is written: its name, unit, and a description of the motion's source.
#[derive(Debug, Clone, PartialEq)]
pub struct TakeInfo {
    pub name: String,
    pub units: Units,
    /// Where the motion came from (the C3D path), recorded in truth.json.
    pub source: String,
}

// One random stream per effect (see the module doc).
const STREAM_DROPOUT: u64 = 1;
const STREAM_NOISE: u64 = 2;
const STREAM_GHOSTS: u64 = 3;
const STREAM_REFLECTIONS: u64 = 4;
const STREAM_SHUFFLE: u64 = 5;
const STREAM_LABELS: u64 = 6;

fn stream(seed: u64, id: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(id);
    rng
}

/// Film `points` with the rig of `setup`.
pub fn simulate(
    points: &C3dPoints,
    set: &MarkerSet,
    setup: &SimulationSetup,
    config: &SimulationConfig,
) -> Result<Simulation, SimulateError> {
    config.validate()?;
    if !(points.frame_rate.is_finite() && points.frame_rate > 0.0) {
        return Err(SimulateError::FrameRate(points.frame_rate));
    }
    let point_count = points.labels.len();
    if points.positions.len() != points.frame_count * point_count {
        return Err(SimulateError::Points {
            expected: points.frame_count * point_count,
            found: points.positions.len(),
            frame_count: points.frame_count,
            point_count,
        });
    }
    let frames = setup.frames;
    if frames.start >= frames.end || frames.end > points.frame_count {
        return Err(SimulateError::Frames { start: frames.start, end: frames.end, frame_count: points.frame_count });
    }
    let rig_distorted = setup.rig.has_distortion() && config.lens_distortion;
    if setup.projection_form && rig_distorted {
        return Err(SimulateError::ProjectionFormWithDistortion { rig: setup.rig.as_str() });
    }

    // The markers of the take: the motion's points the marker set knows, in the motion's order.
    let mut warnings = Vec::new();
    let (mut source_index, mut marker_names, mut joints, mut unknown, mut duplicate) = (vec![], vec![], vec![], vec![], vec![]);
    for (i, label) in points.labels.iter().enumerate() {
        match set.marker(label) {
            Some(_) if marker_names.contains(label) => duplicate.push(label.clone()),
            Some(attachment) => {
                source_index.push(i);
                marker_names.push(label.clone());
                joints.push(attachment.joint.clone());
            }
            None => unknown.push(label.clone()),
        }
    }
    if marker_names.is_empty() {
        let examples = points.labels.iter().take(5).cloned().collect::<Vec<_>>().join(", ");
        return Err(SimulateError::NoKnownMarkers { count: point_count, examples });
    }
    if marker_names.len() > u16::MAX as usize {
        return Err(SimulateError::Body(format!("{} markers are more than the simulator handles", marker_names.len())));
    }
    if !unknown.is_empty() {
        warnings.push(format!("{} point(s) not in the marker set left out of the take: {}", unknown.len(), unknown.join(", ")));
    }
    if !duplicate.is_empty() {
        warnings.push(format!("point label(s) given twice, second copy left out: {}", duplicate.join(", ")));
    }
    let missing: Vec<&str> = set.markers.iter().map(|m| m.marker.as_str()).filter(|m| !marker_names.iter().any(|n| n == m)).collect();
    if !missing.is_empty() {
        warnings.push(format!("marker(s) of the marker set absent from the motion: {}", missing.join(", ")));
    }

    let marker_count = marker_names.len();
    let frame_count = frames.len();
    let mut truth = Vec::with_capacity(frame_count * marker_count);
    for frame in frames.start..frames.end {
        let row = &points.positions[frame * point_count..(frame + 1) * point_count];
        truth.extend(source_index.iter().map(|&i| row[i]));
    }
    for (m, name) in marker_names.iter().enumerate() {
        if (0..frame_count).all(|f| !truth[f * marker_count + m].is_finite()) {
            warnings.push(format!("marker {name} has no position in the frames simulated"));
        }
    }
    let volume = Volume::of_points(&truth).ok_or(RigError::EmptyVolume)?;
    let mut cameras = rig::build_cameras(setup.rig, &volume, &config.rig, config.lens_distortion)?;
    if setup.projection_form {
        cameras = cameras
            .into_iter()
            .map(|c| Camera::from_projection(c.name.clone(), c.size, *c.projection_rows()))
            .collect::<Result<_, _>>()
            .map_err(|e| SimulateError::Body(format!("projection form: {e}")))?;
    }
    let model = BodyModel::new(set, &marker_names, &config.occlusion)?;

    let mut film = Film::new(setup.seed, config, &cameras, marker_count);
    let mut pose = BodyPose::default();
    for frame in 0..frame_count {
        let positions = &truth[frame * marker_count..(frame + 1) * marker_count];
        model.pose(positions, &mut pose);
        film.frame(frame as u32, positions, &model, &pose, &cameras);
    }

    let labels = first_frame_labels(&truth[..marker_count], &marker_names, &joints, setup.seed, config.label_jitter_mm);
    Ok(Simulation {
        setup: setup.clone(),
        config: config.clone(),
        cameras,
        marker_names,
        joints,
        frame_rate: points.frame_rate,
        source_first_frame: points.first_frame + frames.start,
        volume,
        truth,
        rows: film.rows,
        merged_members: film.merged_members,
        labels,
        camera_stats: film.stats,
        marker_stats: film.marker_stats,
        recorded_views_histogram: film.histogram,
        warnings,
        skeleton: None,
    })
}

/// Film a skeleton-driven take: its markers as [`simulate`] films any motion, plus the skeleton's
/// truth over the same frames.
pub fn simulate_skeleton(
    take: &SkeletonTake,
    set: &MarkerSet,
    setup: &SimulationSetup,
    config: &SimulationConfig,
) -> Result<Simulation, SimulateError> {
    let mut simulation = simulate(&take.marker_points(), set, setup, config)?;
    simulation.skeleton = Some(take.truth(setup.frames));
    Ok(simulation)
}

/// The cameras' recording state over the take: random streams, reflections, reused buffers.
struct Film<'a> {
    config: &'a SimulationConfig,
    dropout_rng: ChaCha8Rng,
    noise_rng: ChaCha8Rng,
    ghost_rng: ChaCha8Rng,
    reflection_rng: ChaCha8Rng,
    shuffle_rng: ChaCha8Rng,
    ghosts: Option<Poisson<f64>>,
    reflections: Vec<realism::Reflections>,
    valid_radius2: Vec<f64>,
    rows: Vec<CentroidRow>,
    merged_members: Vec<u16>,
    stats: Vec<ViewStats>,
    marker_stats: Vec<ViewStats>,
    histogram: Vec<usize>,
    // Per view: recorded markers and their ideal pixels; per frame: cameras recording each marker.
    seen_markers: Vec<u16>,
    seen_pixels: Vec<DVec2>,
    groups: Vec<usize>,
    views_per_marker: Vec<usize>,
}

impl<'a> Film<'a> {
    fn new(seed: u64, config: &'a SimulationConfig, cameras: &[Camera], marker_count: usize) -> Self {
        let mut reflection_rng = stream(seed, STREAM_REFLECTIONS);
        let reflections = cameras
            .iter()
            .map(|c| {
                realism::Reflections::new(
                    &mut reflection_rng,
                    config.reflections_per_camera,
                    c.size,
                    config.reflection_on_frames,
                    config.reflection_off_frames,
                )
            })
            .collect();
        Self {
            config,
            dropout_rng: stream(seed, STREAM_DROPOUT),
            noise_rng: stream(seed, STREAM_NOISE),
            ghost_rng: stream(seed, STREAM_GHOSTS),
            reflection_rng,
            shuffle_rng: stream(seed, STREAM_SHUFFLE),
            // Poisson needs a positive mean; a zero mean simply means no ghosts.
            ghosts: Poisson::new(config.ghosts_per_view).ok().filter(|_| config.ghosts_per_view > 0.0),
            reflections,
            valid_radius2: cameras.iter().map(occlusion::lens_valid_radius2).collect(),
            rows: Vec::new(),
            merged_members: Vec::new(),
            stats: vec![ViewStats::default(); cameras.len()],
            marker_stats: vec![ViewStats::default(); marker_count],
            histogram: vec![0; cameras.len() + 1],
            seen_markers: Vec::with_capacity(marker_count),
            seen_pixels: Vec::with_capacity(marker_count),
            groups: Vec::with_capacity(marker_count),
            views_per_marker: vec![0; marker_count],
        }
    }

    fn noise(&mut self, sigma: f64) -> DVec2 {
        let x: f64 = StandardNormal.sample(&mut self.noise_rng);
        let y: f64 = StandardNormal.sample(&mut self.noise_rng);
        DVec2::new(x, y) * sigma
    }

    /// Record one frame in every camera and append its rows, shuffled.
    fn frame(&mut self, frame: u32, positions: &[DVec3], model: &BodyModel, pose: &BodyPose, cameras: &[Camera]) {
        let first_row = self.rows.len();
        self.views_per_marker.iter_mut().for_each(|v| *v = 0);
        for (c, camera) in cameras.iter().enumerate() {
            let mut stats = self.stats[c];
            self.seen_markers.clear();
            self.seen_pixels.clear();
            for (m, &p) in positions.iter().enumerate() {
                if !p.is_finite() {
                    continue;
                }
                let marker_stats = &mut self.marker_stats[m];
                stats.marker_views += 1;
                marker_stats.marker_views += 1;
                match model.visibility(camera, self.valid_radius2[c], pose, m, p) {
                    Visibility::Visible(pixel) => {
                        if self.config.dropout_probability > 0.0 && self.dropout_rng.random_bool(self.config.dropout_probability) {
                            stats.dropped += 1;
                            marker_stats.dropped += 1;
                        } else {
                            stats.recorded += 1;
                            marker_stats.recorded += 1;
                            self.views_per_marker[m] += 1;
                            self.seen_markers.push(m as u16);
                            self.seen_pixels.push(pixel);
                        }
                    }
                    Visibility::OutOfView => {
                        stats.out_of_view += 1;
                        marker_stats.out_of_view += 1;
                    }
                    Visibility::FacingAway => {
                        stats.facing_away += 1;
                        marker_stats.facing_away += 1;
                    }
                    Visibility::Occluded => {
                        stats.occluded += 1;
                        marker_stats.occluded += 1;
                    }
                }
            }
            realism::merge_groups(&self.seen_pixels, self.config.merge_distance_px, &mut self.groups);
            for i in 0..self.seen_pixels.len() {
                if self.groups[i] != i {
                    continue; // Not the first member of its blob.
                }
                let members = (i..self.seen_pixels.len()).filter(|&j| self.groups[j] == i);
                let (truth, ideal) = if members.clone().count() == 1 {
                    stats.marker_centroids += 1;
                    (CentroidTruth::Marker(self.seen_markers[i]), self.seen_pixels[i])
                } else {
                    let start = self.merged_members.len();
                    let mut sum = DVec2::ZERO;
                    for j in members {
                        self.merged_members.push(self.seen_markers[j]);
                        sum += self.seen_pixels[j];
                    }
                    let len = self.merged_members.len() - start;
                    stats.merged_centroids += 1;
                    stats.merged_marker_views += len;
                    (CentroidTruth::Merged { start: start as u32, len: len as u16 }, sum / len as f64)
                };
                let position = ideal + self.noise(self.config.noise_px);
                self.rows.push(CentroidRow { frame, camera: c as u16, position, truth });
            }
            if let Some(poisson) = &self.ghosts {
                let count = poisson.sample(&mut self.ghost_rng) as usize;
                for _ in 0..count {
                    let position = realism::uniform_pixel(&mut self.ghost_rng, camera.size);
                    self.rows.push(CentroidRow { frame, camera: c as u16, position, truth: CentroidTruth::Ghost });
                }
                stats.ghosts += count;
            }
            let reflections = &mut self.reflections[c];
            reflections.step(&mut self.reflection_rng);
            for spot in reflections.lit_spots() {
                let x: f64 = StandardNormal.sample(&mut self.reflection_rng);
                let y: f64 = StandardNormal.sample(&mut self.reflection_rng);
                let position = spot + DVec2::new(x, y) * self.config.reflection_jitter_px;
                self.rows.push(CentroidRow { frame, camera: c as u16, position, truth: CentroidTruth::Reflection });
                stats.reflections += 1;
            }
            self.stats[c] = stats;
        }
        for (m, &views) in self.views_per_marker.iter().enumerate() {
            if positions[m].is_finite() {
                self.histogram[views] += 1;
            }
        }
        self.rows[first_row..].shuffle(&mut self.shuffle_rng);
    }
}

/// The first frame's labels: every marker present, at its true position plus Gaussian 3-D jitter
/// with an RMS distance of `jitter_mm` (per-axis sigma `jitter_mm / sqrt(3)`).
fn first_frame_labels(first: &[DVec3], names: &[String], joints: &[String], seed: u64, jitter_mm: f64) -> Vec<Label> {
    let mut rng = stream(seed, STREAM_LABELS);
    let sigma = jitter_mm / 3f64.sqrt();
    let mut labels = Vec::new();
    for ((p, name), joint) in first.iter().zip(names).zip(joints) {
        // Drawn for absent markers too, so one marker's gap does not change the others' jitter.
        let jitter: [f64; 3] = [0, 1, 2].map(|_| StandardNormal.sample(&mut rng));
        if p.is_finite() {
            labels.push(Label { marker: name.clone(), joint: joint.clone(), position: *p + DVec3::from_array(jitter) * sigma });
        }
    }
    labels
}

impl Simulation {
    pub fn marker_count(&self) -> usize {
        self.marker_names.len()
    }

    pub fn frame_count(&self) -> usize {
        self.setup.frames.len()
    }

    /// Truth name of a centroid row: the marker, `ghost`, `reflection` or `merged:A+B`.
    pub fn truth_name(&self, truth: CentroidTruth) -> String {
        match truth {
            CentroidTruth::Marker(m) => self.marker_names[m as usize].clone(),
            CentroidTruth::Ghost => "ghost".into(),
            CentroidTruth::Reflection => "reflection".into(),
            CentroidTruth::Merged { start, len } => {
                let members = &self.merged_members[start as usize..start as usize + len as usize];
                let names: Vec<&str> = members.iter().map(|&m| self.marker_names[m as usize].as_str()).collect();
                format!("merged:{}", names.join("+"))
            }
        }
    }

    /// Totals of every camera's statistics.
    pub fn total_stats(&self) -> ViewStats {
        let mut total = ViewStats::default();
        self.camera_stats.iter().for_each(|s| total.add(s));
        total
    }

    /// The take folder's files: take.toml, calibration.toml, centroids.csv, labels.csv.
    pub fn take_files(&self, info: &TakeInfo) -> Vec<(&'static str, Vec<u8>)> {
        let mm = info.units.mm_per_unit();
        let manifest = TakeManifest {
            name: info.name.clone(),
            frame_rate: self.frame_rate,
            units: info.units,
            marker_count: self.marker_count(),
            calibration: "calibration.toml".into(),
            centroids: "centroids.csv".into(),
            labels: Some("labels.csv".into()),
        };
        vec![
            ("take.toml", manifest.to_toml().into_bytes()),
            ("calibration.toml", calibration_file::to_toml(&self.cameras, mm).into_bytes()),
            ("centroids.csv", self.centroids_csv(false).into_bytes()),
            ("labels.csv", labels::to_csv(&self.labels, mm).into_bytes()),
        ]
    }

    /// The truth folder's files: markers.csv, centroids.csv, truth.json, and for a skeleton's
    /// take joints.csv, skeleton.json and motion.bvh.
    pub fn truth_files(&self, info: &TakeInfo) -> Result<Vec<(&'static str, Vec<u8>)>, SimulateError> {
        let mut files = vec![
            ("markers.csv", self.truth_markers_csv(info.units).into_bytes()),
            ("centroids.csv", self.centroids_csv(true).into_bytes()),
            ("truth.json", self.truth_json(info).into_bytes()),
        ];
        if let Some(skeleton) = &self.skeleton {
            files.push(("joints.csv", skeleton.joints_csv(info.units).into_bytes()));
            files.push(("skeleton.json", skeleton.skeleton_json().into_bytes()));
            files.push(("subject.json", skeleton.subject_json(&self.marker_names, &self.joints).into_bytes()));
            files.push(("motion.bvh", skeleton.motion_bvh(self.frame_rate, info.units)?.into_bytes()));
        }
        Ok(files)
    }

    /// Write the take into `take_dir` and the truth into `truth_dir` (different folders), each
    /// through a staging folder, so an error leaves neither half-written.
    pub fn write(&self, take_dir: &Path, truth_dir: &Path, info: &TakeInfo) -> Result<(), SimulateError> {
        let absolute = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
        if absolute(take_dir) == absolute(truth_dir) {
            return Err(SimulateError::SameFolder(take_dir.to_path_buf()));
        }
        let (take_files, truth_files) = (self.take_files(info), self.truth_files(info)?);
        let mut take = StagedOutput::new(take_dir)?;
        let mut truth = StagedOutput::new(truth_dir)?;
        for (name, bytes) in &take_files {
            take.write(name, bytes)?;
        }
        for (name, bytes) in &truth_files {
            truth.write(name, bytes)?;
        }
        take.commit()?;
        truth.commit()?;
        Ok(())
    }

    /// `frame,camera,x,y` rows (with a `marker` truth column for the truth folder), in row order.
    fn centroids_csv(&self, with_truth: bool) -> String {
        let mut s = String::with_capacity(self.rows.len() * if with_truth { 34 } else { 26 } + 32);
        s.push_str(if with_truth { "frame,camera,x,y,marker\n" } else { "frame,camera,x,y\n" });
        for row in &self.rows {
            let _ = write!(s, "{},{},{:.4},{:.4}", row.frame, row.camera, row.position.x, row.position.y);
            if with_truth {
                s.push(',');
                match row.truth {
                    CentroidTruth::Marker(m) => s.push_str(&self.marker_names[m as usize]),
                    other => s.push_str(&self.truth_name(other)),
                }
            }
            s.push('\n');
        }
        s
    }

    /// `frame,marker,x,y,z`: the true positions in the take's unit, to 1 µm.
    fn truth_markers_csv(&self, units: Units) -> String {
        let mm = units.mm_per_unit();
        let decimals = if units == Units::Metres { 6 } else { 3 };
        let n = self.marker_count();
        let mut s = String::with_capacity(self.truth.len() * 40 + 32);
        s.push_str("frame,marker,x,y,z\n");
        for (i, p) in self.truth.iter().enumerate() {
            if p.is_finite() {
                let p = *p / mm;
                let _ =
                    writeln!(s, "{},{},{:.*},{:.*},{:.*}", i / n, self.marker_names[i % n], decimals, p.x, decimals, p.y, decimals, p.z);
            }
        }
        s
    }

    fn truth_json(&self, info: &TakeInfo) -> String {
        let cameras: Vec<serde_json::Value> = self
            .cameras
            .iter()
            .zip(&self.camera_stats)
            .map(|(camera, stats)| {
                let mut value = serde_json::json!({
                    "name": camera.name,
                    "centre": (camera.centre() / info.units.mm_per_unit()).to_array(),
                    "focal_px": camera.intrinsics.col(0).x,
                    "distortion": camera.distortion,
                });
                if let (Some(object), Ok(serde_json::Value::Object(counts))) = (value.as_object_mut(), serde_json::to_value(stats)) {
                    object.extend(counts);
                }
                value
            })
            .collect();
        let mut json = serde_json::json!({
            "source": info.source,
            "take_name": info.name,
            "units": info.units.as_str(),
            "rig": self.setup.rig,
            "projection_form": self.setup.projection_form,
            "seed": self.setup.seed,
            "frames": {
                "source_start": self.setup.frames.start,
                "source_end": self.setup.frames.end,
                "count": self.frame_count(),
                "source_first_frame_number": self.source_first_frame,
            },
            "frame_rate": self.frame_rate,
            "markers": self.marker_names,
            "volume_mm": { "min": self.volume.min.to_array(), "max": self.volume.max.to_array() },
            "config": self.config,
            "cameras": cameras,
            "totals": self.total_stats(),
            "marker_views": self
                .marker_names
                .iter()
                .zip(&self.marker_stats)
                .map(|(name, s)| serde_json::json!({
                    "marker": name,
                    "marker_views": s.marker_views,
                    "recorded": s.recorded,
                    "out_of_view": s.out_of_view,
                    "facing_away": s.facing_away,
                    "occluded": s.occluded,
                    "dropped": s.dropped,
                }))
                .collect::<Vec<_>>(),
            "recorded_views_histogram": self.recorded_views_histogram,
            "labels": self.labels.len(),
            "warnings": self.warnings,
        });
        if let (Some(skeleton), Some(object)) = (&self.skeleton, json.as_object_mut()) {
            object.insert("skeleton".into(), skeleton.truth_json_section());
        }
        serde_json::to_string_pretty(&json).unwrap_or_default() + "\n"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A stick figure standing still with the 41 CMU marker names: good enough to check the
    /// bookkeeping (positions are rough, the rig and occlusion only need a plausible body).
    pub(crate) fn standing_figure(frames: usize) -> C3dPoints {
        let spots: [(&str, [f64; 3]); 41] = [
            ("LFHD", [60.0, 80.0, 1700.0]),
            ("RFHD", [60.0, -80.0, 1700.0]),
            ("LBHD", [-90.0, 70.0, 1690.0]),
            ("RBHD", [-90.0, -70.0, 1690.0]),
            ("C7", [-80.0, 0.0, 1480.0]),
            ("T10", [-110.0, 0.0, 1250.0]),
            ("CLAV", [60.0, 0.0, 1440.0]),
            ("STRN", [110.0, 0.0, 1250.0]),
            ("RBAC", [-120.0, -90.0, 1350.0]),
            ("LSHO", [0.0, 190.0, 1450.0]),
            ("LUPA", [-30.0, 230.0, 1300.0]),
            ("LELB", [-20.0, 240.0, 1130.0]),
            ("LFRM", [20.0, 250.0, 1000.0]),
            ("LWRA", [40.0, 270.0, 880.0]),
            ("LWRB", [-10.0, 230.0, 880.0]),
            ("LFIN", [30.0, 260.0, 780.0]),
            ("RSHO", [0.0, -190.0, 1450.0]),
            ("RUPA", [-30.0, -230.0, 1300.0]),
            ("RELB", [-20.0, -240.0, 1130.0]),
            ("RFRM", [20.0, -250.0, 1000.0]),
            ("RWRA", [40.0, -270.0, 880.0]),
            ("RWRB", [-10.0, -230.0, 880.0]),
            ("RFIN", [30.0, -260.0, 780.0]),
            ("LFWT", [100.0, 130.0, 1000.0]),
            ("RFWT", [100.0, -130.0, 1000.0]),
            ("LBWT", [-110.0, 90.0, 1020.0]),
            ("RBWT", [-110.0, -90.0, 1020.0]),
            ("LTHI", [20.0, 150.0, 750.0]),
            ("LKNE", [30.0, 140.0, 520.0]),
            ("LSHN", [50.0, 110.0, 330.0]),
            ("LANK", [-10.0, 130.0, 90.0]),
            ("LHEE", [-70.0, 100.0, 50.0]),
            ("LTOE", [170.0, 100.0, 40.0]),
            ("LMT5", [110.0, 140.0, 40.0]),
            ("RTHI", [20.0, -150.0, 750.0]),
            ("RKNE", [30.0, -140.0, 520.0]),
            ("RSHN", [50.0, -110.0, 330.0]),
            ("RANK", [-10.0, -130.0, 90.0]),
            ("RHEE", [-70.0, -100.0, 50.0]),
            ("RTOE", [170.0, -100.0, 40.0]),
            ("RMT5", [110.0, -140.0, 40.0]),
        ];
        let mut labels: Vec<String> = spots.iter().map(|(n, _)| n.to_string()).collect();
        labels.push("*0".into());
        let mut positions = Vec::new();
        for f in 0..frames {
            // Walk slowly along x so frames differ.
            let shift = DVec3::new(f as f64 * 2.0, 0.0, 0.0);
            positions.extend(spots.iter().map(|(_, p)| DVec3::from_array(*p) + shift));
            positions.push(DVec3::new(5000.0, 5000.0, 0.0));
        }
        C3dPoints {
            labels,
            frame_rate: 120.0,
            first_frame: 0,
            frame_count: frames,
            units: Some(skelcap_engine::io::c3d::C3dUnit::Millimetres),
            positions,
        }
    }

    fn setup(frames: usize) -> SimulationSetup {
        SimulationSetup { rig: Rig::Ring8, frames: FrameRange { start: 0, end: frames }, seed: 5, projection_form: false }
    }

    #[test]
    fn unknown_points_are_left_out_and_every_row_has_a_truth() {
        let points = standing_figure(20);
        let set = MarkerSet::cmu41().unwrap();
        let sim = simulate(&points, &set, &setup(20), &SimulationConfig::default()).unwrap();
        assert_eq!(sim.marker_count(), 41);
        assert!(sim.warnings.iter().any(|w| w.contains("*0")), "{:?}", sim.warnings);
        assert_eq!(sim.labels.len(), 41);
        assert_eq!(sim.cameras.len(), 8);
        let total = sim.total_stats();
        assert_eq!(total.marker_views, 20 * 41 * 8);
        assert_eq!(total.marker_views, total.out_of_view + total.facing_away + total.occluded + total.dropped + total.recorded);
        assert_eq!(total.recorded, total.marker_centroids + total.merged_marker_views);
        assert_eq!(sim.rows.len(), total.marker_centroids + total.merged_centroids + total.ghosts + total.reflections);
        assert_eq!(sim.recorded_views_histogram.iter().sum::<usize>(), 20 * 41);
        // Rows come frame by frame.
        assert!(sim.rows.windows(2).all(|w| w[0].frame <= w[1].frame));
        // A standing figure seen by 8 cameras: hidden views exist but most markers are seen by 3+.
        let hidden = (total.facing_away + total.occluded) as f64 / total.marker_views as f64;
        assert!(hidden > 0.05 && hidden < 0.6, "hidden share {hidden}");
        let three_plus: usize = sim.recorded_views_histogram[3..].iter().sum();
        assert!(three_plus as f64 > 0.8 * (20 * 41) as f64, "{:?}", sim.recorded_views_histogram);
    }

    #[test]
    fn the_same_seed_gives_the_same_take_and_effects_use_separate_streams() {
        let points = standing_figure(10);
        let set = MarkerSet::cmu41().unwrap();
        let config = SimulationConfig::default();
        let a = simulate(&points, &set, &setup(10), &config).unwrap();
        let b = simulate(&points, &set, &setup(10), &config).unwrap();
        assert_eq!(a.rows, b.rows);
        assert_eq!(a.labels, b.labels);
        let c = simulate(&points, &set, &SimulationSetup { seed: 6, ..setup(10) }, &config).unwrap();
        assert_ne!(a.rows, c.rows);
        // No ghosts: the marker rows' positions are the same draws as before.
        let quiet = simulate(&points, &set, &setup(10), &SimulationConfig { ghosts_per_view: 0.0, ..config }).unwrap();
        assert_eq!(quiet.total_stats().ghosts, 0);
        let marker_rows = |s: &Simulation| {
            let mut v: Vec<(u32, u16, u16, [u64; 2])> = s
                .rows
                .iter()
                .filter_map(|r| match r.truth {
                    CentroidTruth::Marker(m) => Some((r.frame, r.camera, m, [r.position.x.to_bits(), r.position.y.to_bits()])),
                    _ => None,
                })
                .collect();
            v.sort();
            v
        };
        assert_eq!(marker_rows(&a), marker_rows(&quiet));
    }

    #[test]
    fn bad_setups_are_refused() {
        let points = standing_figure(10);
        let set = MarkerSet::cmu41().unwrap();
        let config = SimulationConfig::default();
        let e = simulate(&points, &set, &SimulationSetup { frames: FrameRange { start: 5, end: 11 }, ..setup(10) }, &config).unwrap_err();
        assert_eq!(e.to_string(), "--frames: 5..11 is not a non-empty range within the motion's 10 frames");
        let e = simulate(&points, &set, &SimulationSetup { rig: Rig::Uneven6, projection_form: true, ..setup(10) }, &config).unwrap_err();
        assert!(e.to_string().contains("uneven6 has lens distortion"), "{e}");
        let e = simulate(&points, &set, &setup(10), &SimulationConfig { dropout_probability: 1.5, ..config.clone() }).unwrap_err();
        assert_eq!(e.to_string(), "simulation configuration: `dropout_probability` must be between 0 and 1, got 1.5");
        let mut renamed = points.clone();
        renamed.labels.iter_mut().for_each(|l| *l = format!("x{l}"));
        let e = simulate(&renamed, &set, &setup(10), &config).unwrap_err();
        assert!(e.to_string().starts_with("none of the motion's 42 point labels"), "{e}");
        // Projection form of a distortion-free rig is fine.
        let p = simulate(&points, &set, &SimulationSetup { projection_form: true, ..setup(10) }, &config).unwrap();
        assert!(p.cameras.iter().all(|c| c.form == skelcap_engine::geometry::camera::CameraForm::Projection));
    }
}
