//! Skeleton-based capture (§3.2): with a calibrated [`Subject`], reconstruct and identify every
//! marker in every frame, then fit the skeleton.
//!
//! In: the take's cameras, the first frame's labels (names of the subject's markers), and frame
//! after frame either the raw 2-D centroids ([`Capture::push_frame`]) or anonymous 3-D points
//! ([`Capture::push_points`], e.g. an unlabeled C3D). Out: per frame a [`CaptureFrame`] — a sample
//! for every marker (with how its position and identity were obtained), the fitted posture, the
//! per-step inventory counts (the paper's Figure 6) and the decisions a user could have been asked
//! about (a decision repeated over consecutive frames is recorded once, where it starts). It is a streaming API: one frame in, one frame out, no look-ahead.
//!
//! Per frame f, with the posture predicted from f−1 and f−2 (constant joint velocities):
//! 1. *Skeleton-based tracking (§3.2.1, step 2 of §3.2.2)*: each marker tracked in f−1 and f−2 is
//!    looked for around its own extrapolated position, within a neighbourhood that grows with its
//!    acceleration (§4.3.1); in 3-D input also across a gap of up to
//!    [`CaptureConfig::track_gap_frames`]. In every camera, the visibility check (its surface
//!    normal against the line of sight) and the occlusion check (the line of sight against the
//!    limb cylinders and the head sphere) decide first whether the camera can see it at all; only
//!    then is the nearest centroid to its projection taken, unless another marker's projection
//!    claims it as closely. The marker's point is triangulated from those views, dropping views
//!    that disagree, and then takes every other view it reprojects onto, as a free reconstruction
//!    would (left out, those views make a duplicate point). A point on the marker's own trajectory is its word against the predicted
//!    skeleton's: it is not gated by the model here (an extrapolated posture that overshoots
//!    would cost a whole arm's tracks at once), only by the fit of step 5, which is looser for
//!    tracked markers. Its rigid partners check it instead: two tracks whose points they say
//!    crossed are exchanged; a tracked point that breaks most of their distances is offered to
//!    the other markers first (and given back when none takes it); a track whose partners keep
//!    their distances far better at a free point nearby moves to that point.
//! 2. *Reconstruction of the rest (§3.1.1, step 1)*: the unclaimed centroids are matched in
//!    stereo; trinocular points first, binocular ones kept for markers still missing.
//! 3. *Identification (step 3)*: first by the subject's rigid marker pairs (a point that keeps its
//!    distances to a marker's placed partners, and no other point does; three lost partners
//!    together); then by the joint: missing markers and anonymous points are assigned
//!    (Hungarian) by their distance to where the predicted skeleton carries the marker (its
//!    offset, §4.3.5, even for a marker fitted by its sphere), gated by the marker model's
//!    distance to its joint. An assignment that a rival explains almost as well is not made
//!    (recorded as contested; the recovery of lost markers after it does not try that point
//!    either). The chosen point's views then undergo the visibility and
//!    occlusion checks; views that fail are dropped and the point is re-solved from the rest.
//!    Then partners again (and a joint-identified point that breaks most of its partners is
//!    withdrawn). Last, in 2-D input, a marker in a short gap takes the leftover point its track
//!    leads to; in 3-D input, a leftover point with one missing marker near it is that marker.
//! 4. *Binding (step 4)*: an identified binocular or joint-identified point that lies off its
//!    joint sphere is moved onto it, unless its partners vouch for it; trinocular tracked points
//!    and 3-D input are left untouched.
//! 5. The skeleton is fitted to the identified markers (rigid offsets where the calibration found
//!    the marker rigid, spheres otherwise) and, in 2-D input, to the lines of sight of missing
//!    markers one camera alone sees, with a weak posture prior towards f−1
//!    ([`FitConfig::posture_prior_mm_per_rad`]) that keeps what the markers leave free from
//!    jumping between frames; a fit that still misses the markers by more than
//!    [`CaptureConfig::restart_rms_mm`] is tried again from the automatic initial posture (§4.3)
//!    and kept if it explains them better; a marker the fit cannot explain loses its identity
//!    unless its partners vouch for it. In 2-D input a marker still missing then takes a leftover
//!    point (binocular ones too) near where the fitted skeleton carries it, when nothing else
//!    claims it; one observed in f−1 or f−2 takes the one point nothing explained near where it
//!    was, when no other marker is near that point, even off its segment (a marker knocked off
//!    onto the floor): its track then goes on, unfitted, while its partners disown it.
//!    *Prediction (step 5)*: markers still missing are placed where the fitted skeleton carries
//!    them (at the offset where the marker last sat in its segment, when recent), or, for markers
//!    without a rigid model observed in each of f−3..f−1, extrapolated from those and bound to
//!    their joint sphere. In 2-D input, a predicted marker one camera still sees (where its image
//!    track in that camera leads, or near where the skeleton puts it) is moved onto that view's
//!    line of sight, at the depth where its rigid partners' distances hold (still
//!    `predicted`, 0 views: no point was reconstructed).
//!
//! Layout. A [`Capture`] owns four parts: `model` (what stays fixed: subject, cameras, body
//! solids, [`CaptureConfig`], and the marker-model questions), `memory` (what it remembers
//! between frames: histories, tracks, postures, detached markers), `scene` (the frame being
//! captured: its centroids and their index, the predicted skeleton) and the fit's state. Each step
//! is a unit in its own file that borrows only the parts it reads or changes and takes the
//! frame's working lists (`found`, `anonymous`, `decisions`) explicitly: `step2_tracking`
//! (`Tracking`), `step3_identification` (`Identification`), `inventory` (`Inventory`: steps 4-5
//! and the fit) and `lone_views` (`LoneViews`). None of them imports this module, so a test can
//! build the parts and drive a step alone. This module holds the frame's driver
//! ([`Capture::push_frame`], [`Capture::push_points`]), the prediction and the per-frame
//! bookkeeping.

pub mod auto_label;
pub mod body_solids;
pub mod initial_pose;

mod config;
mod inventory;
mod lone_views;
mod memory;
mod model;
mod observation;
mod scene;
mod step2_tracking;
mod step3_identification;

pub use config::CaptureConfig;

use glam::DVec3;

use crate::calibration::subject::Subject;
use crate::capture::body_solids::BodyShape;
use crate::capture::initial_pose::initial_pose;
use crate::geometry::camera::Camera;
use crate::io::centroids::Centroids;
use crate::io::labels::Label;
use crate::io::take::{PointFrames, PushedFrames, TakeFrames};
use crate::io::trajectories::{Ident, MarkerSample, Source};
use crate::skeleton::fitting::{FitConfig, FitError, Fitter, Target};
use crate::skeleton::kinematics::{forward_kinematics_into, JointFrames};
use crate::skeleton::Pose;
use crate::stereo::triangulation::{reconstruct_free, Point3, ViewList};
use crate::tracking::assignment::assign;
use crate::tracking::{Decision, DecisionKind, FrameStats, IdentCounts};

use crate::capture::inventory::{FitState, Inventory};
use crate::capture::memory::Memory;
use crate::capture::model::{carrying_mask, is_rigid, marker_target, model_cost, model_gate, placements, sphere_gate, CaptureModel};
use crate::capture::observation::{point_observation, remove_used, Observation};
use crate::capture::scene::Scene;
use crate::capture::step2_tracking::Tracking;
use crate::capture::step3_identification::Identification;

/// Markers each inventory step produced in a frame (the paper's Figure 6).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct InventoryCounts {
    /// Step 1: binocular points among the identified markers.
    pub binocular: usize,
    /// Step 2: identified by 3-D tracking from f−1.
    pub tracked: usize,
    /// Step 3: identified by their distance to their joint.
    pub joint: usize,
    /// Step 4: moved onto their joint sphere.
    pub bound: usize,
    /// Step 5: predicted (no observation).
    pub predicted: usize,
}

impl InventoryCounts {
    /// The counts of a frame's samples after the inventory (every marker placed).
    pub fn of<'s>(samples: impl IntoIterator<Item = &'s MarkerSample>) -> Self {
        let mut counts = Self::default();
        for s in samples {
            match s.ident {
                Ident::Tracked => counts.tracked += 1,
                Ident::Joint => counts.joint += 1,
                Ident::Predicted => counts.predicted += 1,
                Ident::Label | Ident::Auto => {}
            }
            match s.source {
                Source::Binocular => counts.binocular += 1,
                Source::Bound => counts.bound += 1,
                Source::Trinocular | Source::Predicted => {}
            }
        }
        counts
    }
}

/// What one frame produced.
#[derive(Debug, Clone)]
pub struct CaptureFrame {
    pub frame: usize,
    /// One sample per subject marker, in the subject's order.
    pub samples: Vec<MarkerSample>,
    pub pose: Pose,
    pub stats: FrameStats,
    pub inventory: InventoryCounts,
    pub decisions: Vec<Decision>,
    /// RMS distance of the identified markers from the fitted model, mm.
    pub fit_rms_mm: f64,
    /// Every reconstructed point of the frame (identified or not).
    pub points: Vec<Point3>,
    /// Per subject marker, the camera views whose centroids its observation rests on, with
    /// centroid indices into the store the frame was pushed from (empty when predicted, and for
    /// 3-D input) …
    pub views: Vec<ViewList>,
    /// … and their RMS reprojection residual, px (NaN without views).
    pub rms_px: Vec<f64>,
}

#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    #[error("labels: marker `{marker}` is not in the subject's marker model")]
    UnknownMarker { marker: String },
    #[error("labels: marker `{marker}` is labelled `{label_joint}`, but the subject model attaches it to `{model_joint}`")]
    JointMismatch { marker: String, label_joint: String, model_joint: String },
    #[error("frame {frame}: only {found} of {labels} first-frame labels found a reconstructed marker within {gate_mm} mm (at least {needed} are needed to place the skeleton)")]
    TooFewLabels { frame: usize, found: usize, labels: usize, gate_mm: f64, needed: usize },
    #[error("camera count: the take has {take} cameras but {data} are in the centroids")]
    CameraCount { take: usize, data: usize },
    #[error("only {found} observed markers to fit the skeleton to (at least {needed} are needed)")]
    TooFewObserved { found: usize, needed: usize },
    #[error(transparent)]
    Kinematics(#[from] crate::skeleton::kinematics::KinematicsError),
    #[error(transparent)]
    Fit(#[from] FitError),
}

/// Frame-at-a-time skeleton-based capture: the fixed model, what it remembers between frames,
/// the frame being captured and the fit's state, which each step of the inventory borrows as it
/// needs (the private step types `Tracking`, `Identification`, `Inventory` and `LoneViews`).
pub struct Capture<'a> {
    model: CaptureModel<'a>,
    memory: Memory,
    scene: Scene,
    fit: FitState<'a>,
}

impl<'a> Capture<'a> {
    fn new(subject: &'a Subject, cameras: &'a [Camera], config: CaptureConfig) -> Result<Self, CaptureError> {
        let skeleton = &subject.skeleton;
        let fitter = Fitter::new(skeleton, &carrying_mask(subject))?;
        let markers = subject.markers.len();
        Ok(Self {
            model: CaptureModel::new(subject, cameras, config),
            memory: Memory::new(markers, cameras.len(), Pose::rest(skeleton)),
            scene: Scene::new(markers, cameras.len()),
            fit: FitState { fitter, targets: Vec::new(), fitted_frames: JointFrames::default() },
        })
    }

    /// Step 2 on this capture's parts.
    fn tracking(&mut self) -> Tracking<'_, 'a> {
        Tracking { model: &self.model, memory: &self.memory, scene: &mut self.scene }
    }

    /// Step 3 on this capture's parts.
    fn identification(&self) -> Identification<'_, 'a> {
        Identification { model: &self.model, memory: &self.memory, scene: &self.scene }
    }

    /// Steps 4-5 and the fit on this capture's parts.
    fn inventory(&mut self) -> Inventory<'_, 'a> {
        Inventory { model: &self.model, memory: &mut self.memory, scene: &mut self.scene, fit: &mut self.fit }
    }

    /// Start on 2-D `raw` centroids at `frame`, where `labels` name the subject's markers.
    pub fn start(
        subject: &'a Subject,
        cameras: &'a [Camera],
        labels: &[Label],
        raw: &Centroids,
        frame: usize,
        config: CaptureConfig,
    ) -> Result<(Self, CaptureFrame), CaptureError> {
        Self::start_stored(subject, cameras, labels, raw, frame, frame, config)
    }

    /// [`Capture::start`] on frame `stored` of `raw` as take frame `frame` (a stream of frames
    /// pushes each one as the only frame, 0, of its store).
    pub fn start_stored(
        subject: &'a Subject,
        cameras: &'a [Camera],
        labels: &[Label],
        raw: &Centroids,
        stored: usize,
        frame: usize,
        config: CaptureConfig,
    ) -> Result<(Self, CaptureFrame), CaptureError> {
        if raw.camera_count() != cameras.len() {
            return Err(CaptureError::CameraCount { take: cameras.len(), data: raw.camera_count() });
        }
        let mut capture = Self::new(subject, cameras, config)?;
        capture.scene.load_frame(cameras, raw, stored);
        let points = reconstruct_free(
            cameras,
            &capture.model.rig,
            &capture.scene.undistorted,
            &mut capture.scene.index,
            &capture.model.config.triangulation,
        );
        let observations: Vec<Observation> = points.iter().map(Observation::of).collect();
        let mut first = capture.start_from(labels, &observations, frame)?;
        first.points = points;
        Ok((capture, first))
    }

    /// Start on anonymous 3-D points (mm) at `frame`.
    pub fn start_points(
        subject: &'a Subject,
        labels: &[Label],
        points: &[DVec3],
        frame: usize,
        config: CaptureConfig,
    ) -> Result<(Self, CaptureFrame), CaptureError> {
        let mut capture = Self::new(subject, &[], config)?;
        let observations: Vec<Observation> = points.iter().map(|&p| point_observation(p)).collect();
        let first = capture.start_from(labels, &observations, frame)?;
        Ok((capture, first))
    }

    pub fn subject(&self) -> &Subject {
        self.model.subject
    }

    /// The body solids of the last fitted posture (for drawing).
    pub fn body_shape(&self) -> &BodyShape {
        &self.model.shape
    }

    fn start_from(&mut self, labels: &[Label], observations: &[Observation], frame: usize) -> Result<CaptureFrame, CaptureError> {
        let subject = self.model.subject;
        let skeleton = &subject.skeleton;
        let n = subject.markers.len();
        let mut label_of_marker: Vec<Option<DVec3>> = vec![None; n];
        for label in labels {
            let m = subject.marker_index(&label.marker).ok_or_else(|| CaptureError::UnknownMarker { marker: label.marker.clone() })?;
            let model_joint = &skeleton.joints()[subject.markers[m].joint].name;
            if &label.joint != model_joint {
                return Err(CaptureError::JointMismatch {
                    marker: label.marker.clone(),
                    label_joint: label.joint.clone(),
                    model_joint: model_joint.clone(),
                });
            }
            label_of_marker[m] = Some(label.position);
        }
        // Labels → nearest points (one point per label), binocular points a little worse.
        let labelled: Vec<usize> = (0..n).filter(|&m| label_of_marker[m].is_some()).collect();
        let gate = self.model.config.label_gate_mm;
        let cost: Vec<f64> = labelled
            .iter()
            .flat_map(|&m| {
                let at = label_of_marker[m].expect("labelled");
                observations.iter().map(move |o| {
                    let d = (o.position - at).length();
                    if d <= gate {
                        d + if o.view_count < 3 { 10.0 } else { 0.0 }
                    } else {
                        f64::INFINITY
                    }
                })
            })
            .collect();
        let chosen = assign(labelled.len(), observations.len(), &cost);
        let mut found: Vec<Option<Observation>> = vec![None; n];
        for (k, c) in chosen.into_iter().enumerate() {
            if let Some(c) = c {
                found[labelled[k]] = Some(observations[c]);
            }
        }
        let found_count = found.iter().flatten().count();
        if found_count < self.model.config.min_fit_markers.max(3) {
            return Err(CaptureError::TooFewLabels {
                frame,
                found: found_count,
                labels: labels.len(),
                gate_mm: self.model.config.label_gate_mm,
                needed: self.model.config.min_fit_markers.max(3),
            });
        }
        // Place the skeleton segment by segment on the labelled markers, then fit.
        let seen: Vec<Option<DVec3>> = found.iter().map(|o| o.map(|o| o.position)).collect();
        let mut pose = initial_pose(skeleton, &self.model.placements, &seen).unwrap_or_else(|| Pose::rest(skeleton));
        self.fit.targets.clear();
        for m in 0..n {
            if let Some(o) = found[m] {
                let t = self.model.target(m, o.position, o.source());
                self.fit.targets.push(t);
            }
        }
        let fit_config = FitConfig { max_iterations: 100, posture_prior_mm_per_rad: 0.0, ..self.model.config.fit.clone() };
        self.fit.fitter.fit_cold(&self.fit.targets, &mut pose, &fit_config)?;
        let samples: Vec<Option<MarkerSample>> = found
            .iter()
            .map(|o| o.map(|o| MarkerSample { position: o.position, source: o.source(), ident: Ident::Label, views: o.view_count }))
            .collect();
        let mut decisions = Vec::new();
        for m in 0..n {
            if label_of_marker[m].is_some() && found[m].is_none() {
                decisions.push(Decision {
                    frame,
                    marker: subject.markers[m].name.clone(),
                    kind: DecisionKind::LabelNotFound,
                    reason: format!(
                        "no reconstructed marker within {} mm of the label; placed by the skeleton",
                        self.model.config.label_gate_mm
                    ),
                    doubt: 0.5,
                });
            }
        }
        self.memory.poses = [pose.clone(), pose];
        Ok(self.finish_frame(frame, samples, found, decisions, observations.len() - found_count))
    }

    /// Exchange the tracks of markers `a` and `b` (subject indices): their last positions and
    /// velocities, their image tracks and whether they are followed off the skeleton. Capture
    /// goes on from the exchanged identities, as after a frame where a tracker let the two tracks
    /// cross. What the skeleton learnt of each marker (where it sits in its segment) stays: the
    /// fit of a crossed frame rejects both points, so nothing is learnt from them. Whether and
    /// when the exchange is repaired is then the capture's own doing (`tests/forced_exchange.rs`).
    pub fn exchange_tracks(&mut self, a: usize, b: usize) {
        let memory = &mut self.memory;
        let (offset_a, offset_b) = (memory.history[a].live_offset, memory.history[b].live_offset);
        memory.history.swap(a, b);
        memory.history[a].live_offset = offset_a;
        memory.history[b].live_offset = offset_b;
        memory.detached.swap(a, b);
        let cameras = self.model.cameras.len();
        for c in 0..cameras {
            memory.image_tracks.swap(a * cameras + c, b * cameras + c);
        }
    }

    /// Capture frame `frame` of the 2-D centroid store `raw` (a live source may push a one-frame
    /// store each time, always `frame` 0 of it).
    pub fn push_frame(&mut self, raw: &Centroids, frame: usize) -> CaptureFrame {
        self.push_stored(raw, frame, frame)
    }

    /// Capture frame `stored` of the store `raw` as take frame `frame` (a stream of frames
    /// pushes each one as the only frame, 0, of its store).
    pub fn push_stored(&mut self, raw: &Centroids, stored: usize, frame: usize) -> CaptureFrame {
        self.scene.load_frame(self.model.cameras, raw, stored);
        let mut predicted = self.predict();
        let n = self.model.subject.markers.len();
        let mut decisions = Vec::new();
        let mut found: Vec<Option<(Observation, Ident)>> = vec![None; n];

        // Step 2 first: tracked markers, through the cameras that can see them.
        let tracked = self.tracking().track_in_views(&mut found);
        self.tracking().swap_tracked_by_partners(frame, &mut found, &mut decisions);
        let contested_tracks = self.tracking().contest_tracks_by_partners(&mut found);
        self.repredict(&mut predicted, &found);
        // Steps 1 and 3 on what is left.
        let rest = reconstruct_free(
            self.model.cameras,
            &self.model.rig,
            &self.scene.undistorted,
            &mut self.scene.index,
            &self.model.config.triangulation,
        );
        let mut anonymous: Vec<Observation> = rest.iter().map(Observation::of).collect();
        anonymous.extend(contested_tracks.iter().map(|&(_, o)| o));
        self.tracking().move_tracks_to_free_points(frame, &mut anonymous, &mut found, &mut decisions);
        // Rigid partners first, the joint's model after, then partners again for what that
        // placed: a limb whose markers all lost their tracks at once (a foot landing) is found
        // by its markers' distances to each other before the loose model hands one of them a
        // neighbour's point.
        self.identification().identify_by_partners(frame, &mut anonymous, &mut found, &mut decisions, true);
        let mut contested = Vec::new();
        self.identification().identify_by_joint(frame, &mut anonymous, &mut found, &mut decisions, &mut contested, true);
        self.identification().identify_by_partners(frame, &mut anonymous, &mut found, &mut decisions, true);
        self.tracking().continue_tracks(frame, &mut anonymous, &mut found, &mut decisions);
        self.tracking().return_uncontested_tracks(frame, contested_tracks, &mut anonymous, &mut found, &mut decisions);
        let trials = self.identification().recovery_trials(&anonymous, &found, &contested);
        let mut points = tracked;
        points.extend(rest);
        let unclaimed = anonymous.len();
        let (samples, support) = self.inventory().inventory_and_fit(frame, &predicted, found, trials, &anonymous, &mut decisions);
        let mut out = self.finish_frame(frame, samples, support, decisions, unclaimed);
        out.points = points;
        out
    }

    /// Capture a frame of anonymous 3-D points (mm): no triangulation, the same inventory.
    pub fn push_points(&mut self, points: &[DVec3], frame: usize) -> CaptureFrame {
        let mut predicted = self.predict();
        let n = self.model.subject.markers.len();
        let mut decisions = Vec::new();
        let mut found: Vec<Option<(Observation, Ident)>> = vec![None; n];
        let mut anonymous: Vec<Observation> = points.iter().map(|&p| point_observation(p)).collect();
        // Step 2: tracked markers take the nearest point in their neighbourhood, unless contested.
        let mut used = vec![false; anonymous.len()];
        let (just_started, gap_frames) = (self.memory.frames_seen == 1, self.model.step2_gap_frames());
        for choice in self.tracking().track_choices(&anonymous, just_started, gap_frames, |_| true) {
            found[choice.marker] = Some((anonymous[choice.point], Ident::Tracked));
            used[choice.point] = true;
        }
        remove_used(&mut anonymous, &used);
        self.tracking().swap_tracked_by_partners(frame, &mut found, &mut decisions);
        self.repredict(&mut predicted, &found);
        // Partners, joint, partners, as in `push_frame`.
        self.identification().identify_by_partners(frame, &mut anonymous, &mut found, &mut decisions, false);
        let mut contested = Vec::new();
        self.identification().identify_by_joint(frame, &mut anonymous, &mut found, &mut decisions, &mut contested, false);
        self.identification().identify_by_partners(frame, &mut anonymous, &mut found, &mut decisions, false);
        self.identification().identify_by_elimination(frame, &mut anonymous, &mut found, &mut decisions);
        let trials = self.identification().recovery_trials(&anonymous, &found, &contested);
        let unclaimed = anonymous.len();
        let (samples, support) = self.inventory().inventory_and_fit(frame, &predicted, found, trials, &anonymous, &mut decisions);
        self.finish_frame(frame, samples, support, decisions, unclaimed)
    }

    /// The posture predicted for this frame from the last two, its joint frames in
    /// `self.scene.predicted_frames` and its solids in `self.scene.body`.
    fn predict(&mut self) -> Pose {
        let [p1, p2] = &self.memory.poses;
        let mut pose = p1.clone();
        // The fits of this frame are held near the last posture where the markers say nothing.
        self.fit.fitter.set_posture_prior(Some(p1)).expect("a pose of the subject's skeleton");
        if self.memory.frames_seen >= 2 && self.memory.velocity_trusted {
            pose.root_translation = 2.0 * p1.root_translation - p2.root_translation;
            for (j, q) in pose.rotations.iter_mut().enumerate() {
                let step = p2.rotations[j].inverse() * p1.rotations[j];
                *q = (p1.rotations[j] * step).normalize();
            }
        }
        forward_kinematics_into(&self.model.subject.skeleton, &pose, &mut self.scene.predicted_frames)
            .expect("a pose of the subject's skeleton");
        self.model.shape.pose(&self.scene.predicted_frames, &mut self.scene.body);
        pose
    }

    /// When markers are still missing after tracking, fit the prediction to the tracked ones:
    /// the posture extrapolated from f−1 and f−2 overshoots where a limb brakes (the end of a
    /// punch), and the markers the tracking found already say where most of the body is. Step 3
    /// then looks for the rest around this better posture.
    fn repredict(&mut self, predicted: &mut Pose, found: &[Option<(Observation, Ident)>]) {
        let found_count = found.iter().flatten().count();
        if found_count == found.len() || found_count < self.model.config.min_fit_markers {
            return;
        }
        self.fit.targets.clear();
        for (m, f) in found.iter().enumerate() {
            if let (Some((o, _)), false) = (f, self.memory.detached[m]) {
                let t = self.model.target(m, o.position, o.source());
                self.fit.targets.push(t);
            }
        }
        let mut pose = predicted.clone();
        if self.fit.fitter.fit(&self.fit.targets, &mut pose, &self.model.config.fit).is_ok() {
            *predicted = pose;
            forward_kinematics_into(&self.model.subject.skeleton, predicted, &mut self.scene.predicted_frames)
                .expect("a pose of the subject's skeleton");
            self.model.shape.pose(&self.scene.predicted_frames, &mut self.scene.body);
        }
    }

    fn finish_frame(
        &mut self,
        frame: usize,
        samples: Vec<Option<MarkerSample>>,
        support: Vec<Option<Observation>>,
        decisions: Vec<Decision>,
        anonymous: usize,
    ) -> CaptureFrame {
        let subject = self.model.subject;
        let mut decisions = decisions;
        decisions.retain(|d| {
            let previous = self.memory.last_decided.insert((d.marker.clone(), d.kind), frame);
            previous.is_none_or(|p| p + 1 != frame)
        });
        let pose = self.memory.poses[0].clone();
        forward_kinematics_into(&subject.skeleton, &pose, &mut self.fit.fitted_frames).expect("fitted pose");
        let mut samples: Vec<MarkerSample> = samples
            .into_iter()
            .enumerate()
            .map(|(m, s)| {
                s.unwrap_or_else(|| {
                    let marker = &subject.markers[m];
                    MarkerSample {
                        position: self.fit.fitted_frames.point(marker.segment_joint, marker.offset_in_segment),
                        source: Source::Predicted,
                        ident: Ident::Predicted,
                        views: 0,
                    }
                })
            })
            .collect();
        let (mut sq, mut count) = (0.0, 0usize);
        let mut stats = FrameStats { frame, anonymous, ..FrameStats::default() };
        let mut by_ident = IdentCounts::default();
        let gap_frames = self.model.config.track_gap_frames;
        for (m, s) in samples.iter_mut().enumerate() {
            let observed = s.ident != Ident::Predicted;
            let seen_at_its_point = observed && s.source != Source::Bound;
            self.memory.history[m].push(s.position, seen_at_its_point, self.memory.frames_seen, gap_frames);
            if seen_at_its_point && !self.memory.detached[m] {
                let local = self.fit.fitted_frames.offset_in_segment(subject.markers[m].segment_joint, s.position);
                self.memory.history[m].live_offset = Some((local, self.memory.frames_seen));
            }
            match s.ident {
                Ident::Label | Ident::Auto => by_ident.label += 1,
                Ident::Tracked => by_ident.tracked += 1,
                Ident::Joint => by_ident.joint += 1,
                Ident::Predicted => by_ident.predicted += 1,
            }
            match s.source {
                Source::Trinocular => stats.trinocular += 1,
                Source::Binocular => stats.binocular += 1,
                _ => {}
            }
            if observed {
                stats.identified += 1;
                let marker = &subject.markers[m];
                let e = (s.position - self.fit.fitted_frames.point(marker.segment_joint, marker.offset_in_segment)).length();
                sq += e * e;
                count += 1;
            } else {
                stats.lost += 1;
            }
        }
        stats.by_ident = by_ident;
        self.memory.frames_seen += 1;
        let inventory = InventoryCounts::of(&samples);
        let (mut views, mut rms_px) = (vec![ViewList::default(); samples.len()], vec![f64::NAN; samples.len()]);
        // Image tracks: where each marker was seen in each camera this frame (its point's views,
        // or its lone view), appended to the track there; a camera that did not see it ends it.
        let n_cam = self.model.cameras.len();
        self.memory.image_now.iter_mut().for_each(|p| *p = None);
        for (m, s) in samples.iter().enumerate() {
            if let Some((c, i)) = self.scene.lone_views[m] {
                self.memory.image_now[m * n_cam + c as usize] = Some(self.scene.undistorted.point(i as usize));
            }
            let Some(o) = support.get(m).copied().flatten().filter(|_| s.ident != Ident::Predicted) else { continue };
            for &(c, i) in o.views.as_slice() {
                views[m].push(c as usize, self.scene.frame_base + i as usize);
                self.memory.image_now[m * n_cam + c as usize] = Some(self.scene.undistorted.point(i as usize));
            }
            rms_px[m] = o.rms_px;
        }
        for (track, now) in self.memory.image_tracks.iter_mut().zip(&self.memory.image_now) {
            *track = match now {
                Some(p) => [Some(*p), track[0]],
                None => [None, None],
            };
        }
        CaptureFrame {
            frame,
            samples,
            pose,
            stats,
            inventory,
            decisions,
            fit_rms_mm: if count > 0 { (sq / count as f64).sqrt() } else { f64::NAN },
            points: Vec::new(),
            views,
            rms_px,
        }
    }
}

/// What the skeleton says about a candidate point for a marker (a binocular match the user is
/// asked to confirm).
#[derive(Debug, Clone, PartialEq)]
pub struct SkeletonOpinion {
    /// The subject marker the fitted skeleton carries nearest the candidate, and how far, mm.
    pub nearest_marker: usize,
    pub nearest_distance_mm: f64,
    /// The marker the candidate is claimed to be: the candidate's distance from where the
    /// skeleton carries it, mm, and the search radius identification allows there, mm.
    pub claimed_distance_mm: f64,
    pub search_radius_mm: f64,
    /// The candidate's distance from the claimed marker's joint sphere, and the largest allowed, mm.
    pub off_sphere_mm: f64,
    pub sphere_gate_mm: f64,
    /// Whether the candidate passes the gates skeleton-based identification would apply to it
    /// for the claimed marker (§3.2.2 step 3: its search radius, when it is modelled rigidly,
    /// and its joint sphere).
    pub within_gate: bool,
    /// Markers the skeleton was fitted to.
    pub fitted_markers: usize,
}

impl SkeletonOpinion {
    /// Accept: the candidate passes the claimed marker's gates and no marker is nearer.
    pub fn recommends_accepting(&self, claimed: usize) -> bool {
        self.within_gate && self.nearest_marker == claimed
    }
}

/// The skeleton's opinion of `candidate` (mm) as subject marker `claimed` in a frame whose other
/// markers were observed at `observed` (subject marker index and sample; predicted samples are
/// ignored, and so is `claimed`'s own, so the skeleton is not pulled onto the point it judges).
/// The subject is fitted to those markers, warm-started from `start` (a capture's fitted
/// posture of the frame) or else from the neutral pose registered onto them, and the candidate
/// compared with where the fitted skeleton carries each marker.
pub fn skeleton_opinion(
    subject: &Subject,
    config: &CaptureConfig,
    observed: &[(usize, MarkerSample)],
    start: Option<&Pose>,
    claimed: usize,
    candidate: DVec3,
) -> Result<SkeletonOpinion, CaptureError> {
    let skeleton = &subject.skeleton;
    let markers = &subject.markers;
    let Some(claimed_marker) = markers.get(claimed) else {
        return Err(CaptureError::UnknownMarker { marker: format!("#{claimed}") });
    };
    let used: Vec<(usize, MarkerSample)> =
        observed.iter().copied().filter(|&(m, s)| m != claimed && m < markers.len() && s.ident != Ident::Predicted).collect();
    let needed = config.min_fit_markers.max(3);
    if used.len() < needed {
        return Err(CaptureError::TooFewObserved { found: used.len(), needed });
    }
    let targets: Vec<Target> =
        used.iter().map(|&(m, s)| marker_target(&markers[m], is_rigid(&markers[m], config), config, s.position, s.source)).collect();
    let mut fitter = Fitter::new(skeleton, &carrying_mask(subject))?;
    let pose = match start {
        Some(pose) => {
            let mut pose = pose.clone();
            fitter.fit(&targets, &mut pose, &config.fit)?;
            pose
        }
        None => {
            let mut seen: Vec<Option<DVec3>> = vec![None; markers.len()];
            for &(m, s) in &used {
                seen[m] = Some(s.position);
            }
            let mut pose = initial_pose(skeleton, &placements(subject), &seen).unwrap_or_else(|| Pose::rest(skeleton));
            fitter.fit_cold(&targets, &mut pose, &FitConfig { max_iterations: 100, ..config.fit.clone() })?;
            pose
        }
    };
    let mut frames = JointFrames::default();
    forward_kinematics_into(skeleton, &pose, &mut frames)?;
    let carried = |m: usize| frames.point(markers[m].segment_joint, markers[m].offset_in_segment);
    let (nearest_marker, nearest_distance_mm) = (0..markers.len())
        .map(|m| (m, (carried(m) - candidate).length()))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .expect("a subject has markers");
    let claimed_distance_mm = (carried(claimed) - candidate).length();
    let off_sphere_mm = ((candidate - frames.positions[claimed_marker.joint]).length() - claimed_marker.sphere_radius_mm).abs();
    let within_gate = model_cost(claimed_marker, config, &frames, candidate).is_finite();
    Ok(SkeletonOpinion {
        nearest_marker,
        nearest_distance_mm,
        claimed_distance_mm,
        search_radius_mm: model_gate(claimed_marker, config),
        off_sphere_mm,
        sphere_gate_mm: sphere_gate(claimed_marker, config),
        within_gate,
        fitted_markers: used.len(),
    })
}

/// Per frame and marker, the camera views whose centroids supported the marker's observation,
/// and their RMS reprojection residual: what a viewer needs to draw rays from the cameras to a
/// marker, and to show a binocular match in its two views. Columnar (a few bytes per view), as
/// a run keeps no reconstructed points.
#[derive(Debug, Clone, Default)]
pub struct MarkerViews {
    markers: usize,
    /// `views[start[k]..start[k + 1]]` are those of (frame, marker) `k = frame * markers + marker`.
    start: Vec<u32>,
    /// (camera, centroid index into the centroid store the frames were pushed from).
    views: Vec<(u16, u32)>,
    /// Per (frame, marker), px; NaN without views.
    rms_px: Vec<f32>,
}

/// Equal when every (frame, marker) has the same views and residual (a missing residual, NaN,
/// equals itself).
impl PartialEq for MarkerViews {
    fn eq(&self, other: &Self) -> bool {
        self.markers == other.markers
            && self.start == other.start
            && self.views == other.views
            && self.rms_px.iter().map(|r| r.to_bits()).eq(other.rms_px.iter().map(|r| r.to_bits()))
    }
}

impl MarkerViews {
    pub fn new(markers: usize) -> Self {
        Self { markers, start: vec![0], views: Vec::new(), rms_px: Vec::new() }
    }

    /// Append a frame: one view list and residual per marker.
    pub fn push_frame(&mut self, views: &[ViewList], rms_px: &[f64]) {
        for m in 0..self.markers {
            if let Some(v) = views.get(m) {
                self.views.extend_from_slice(v.as_slice());
            }
            self.start.push(self.views.len() as u32);
            self.rms_px.push(rms_px.get(m).copied().unwrap_or(f64::NAN) as f32);
        }
    }

    pub fn frame_count(&self) -> usize {
        self.rms_px.len().checked_div(self.markers).unwrap_or(0)
    }

    /// The views of `marker` in stored frame `frame` (empty when predicted or out of range).
    pub fn views(&self, frame: usize, marker: usize) -> &[(u16, u32)] {
        let k = frame * self.markers + marker;
        match (marker < self.markers, self.start.get(k), self.start.get(k + 1)) {
            (true, Some(&a), Some(&b)) => &self.views[a as usize..b as usize],
            _ => &[],
        }
    }

    /// Their RMS reprojection residual, px.
    pub fn rms_px(&self, frame: usize, marker: usize) -> Option<f32> {
        let r = *self.rms_px.get(frame * self.markers + marker).filter(|_| marker < self.markers)?;
        r.is_finite().then_some(r)
    }
}

/// A whole capture run over a frame range.
#[derive(Debug, Clone)]
pub struct CaptureRun {
    pub trajectories: crate::io::trajectories::Trajectories,
    pub poses: Vec<Pose>,
    pub stats: Vec<FrameStats>,
    pub inventory: Vec<InventoryCounts>,
    pub fit_rms_mm: Vec<f64>,
    pub decisions: Vec<Decision>,
    /// Processing time, seconds.
    pub seconds: f64,
    /// Per-frame processing time, seconds (the streaming latency).
    pub frame_seconds: Vec<f64>,
    /// Which camera views supported each observed marker in each frame.
    pub views: MarkerViews,
}

impl CaptureRun {
    fn new(subject: &Subject, first_frame: usize, frames: usize, frame_rate: f64) -> Self {
        Self {
            trajectories: crate::io::trajectories::Trajectories::new(subject.marker_names(), first_frame, frames, frame_rate),
            poses: Vec::with_capacity(frames),
            stats: Vec::with_capacity(frames),
            inventory: Vec::with_capacity(frames),
            fit_rms_mm: Vec::with_capacity(frames),
            decisions: Vec::new(),
            seconds: 0.0,
            frame_seconds: Vec::with_capacity(frames),
            views: MarkerViews::new(subject.markers.len()),
        }
    }

    fn record(&mut self, result: CaptureFrame, seconds: f64) {
        let offset = self.poses.len();
        for (m, s) in result.samples.into_iter().enumerate() {
            self.trajectories.set(offset, m, Some(s));
        }
        self.poses.push(result.pose);
        self.stats.push(result.stats);
        self.inventory.push(result.inventory);
        self.fit_rms_mm.push(result.fit_rms_mm);
        self.decisions.extend(result.decisions);
        self.frame_seconds.push(seconds);
        self.views.push_frame(&result.views, &result.rms_px);
    }

    /// The `q`-quantile (0..1) of the per-frame latency, seconds.
    pub fn latency_quantile(&self, q: f64) -> f64 {
        let mut t = self.frame_seconds.clone();
        if t.is_empty() {
            return 0.0;
        }
        t.sort_by(|a, b| a.total_cmp(b));
        t[((t.len() - 1) as f64 * q).round() as usize]
    }
}

/// Capture a 2-D take's frames through the streaming API. `progress(done, total)` may return false
/// to cancel (the run then ends where it is).
pub fn capture_frames(
    subject: &Subject,
    input: TakeFrames,
    config: CaptureConfig,
    progress: &mut dyn FnMut(usize, usize) -> bool,
) -> Result<CaptureRun, CaptureError> {
    let TakeFrames { cameras, centroids, labels, range, frame_rate } = input;
    drive(
        subject,
        range.start..range.end,
        frame_rate,
        || Capture::start(subject, cameras, labels, centroids, range.start, config),
        |capture, frame| capture.push_frame(centroids, frame),
        progress,
    )
}

/// Capture stored frames of anonymous 3-D points.
pub fn capture_points(
    subject: &Subject,
    input: PointFrames,
    config: CaptureConfig,
    progress: &mut dyn FnMut(usize, usize) -> bool,
) -> Result<CaptureRun, CaptureError> {
    let PointFrames { points, labels, range, frame_rate } = input;
    drive(
        subject,
        range.start..range.end,
        frame_rate,
        || Capture::start_points(subject, labels, &points(range.start), range.start, config),
        |capture, frame| capture.push_points(&points(frame), frame),
        progress,
    )
}

/// The end of a streamed capture ([`capture_stream`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StreamEnd {
    /// Frames captured (the range's, unless `progress` cancelled).
    pub frames: usize,
    /// Processing time, seconds: the frames' capture, without reading them or what `sink` does.
    pub seconds: f64,
}

/// Capture frames that arrive one at a time, each its own one-frame store of raw centroids
/// (`input.frames`, e.g. [`crate::io::take::StreamedTake::frames`]), and hand each result to
/// `sink` with its processing time (s) as soon as it is made: nothing of a frame is kept after
/// it, so a take of any length runs in the same memory. The results are those of
/// [`capture_frames`] on the same frames. `progress(done, total)` may return false to cancel.
pub fn capture_stream<E: From<CaptureError>>(
    subject: &Subject,
    input: PushedFrames<'_, impl Iterator<Item = Result<(usize, Centroids), E>>>,
    config: CaptureConfig,
    progress: &mut dyn FnMut(usize, usize) -> bool,
    sink: &mut dyn FnMut(CaptureFrame, f64) -> Result<(), E>,
) -> Result<StreamEnd, E> {
    let PushedFrames { cameras, labels, frames, frame_count } = input;
    let mut frames = frames;
    let Some(first) = frames.next() else { return Ok(StreamEnd { frames: 0, seconds: 0.0 }) };
    let (start, raw) = first?;
    let clock = std::time::Instant::now();
    let (mut capture, result) = Capture::start_stored(subject, cameras, labels, &raw, 0, start, config)?;
    let mut busy = clock.elapsed().as_secs_f64();
    sink(result, busy)?;
    let mut done = 1;
    for next in frames {
        let (frame, raw) = next?;
        if (frame - start) % 64 == 0 && !progress(frame - start, frame_count) {
            break;
        }
        let t = std::time::Instant::now();
        let result = capture.push_stored(&raw, 0, frame);
        let seconds = t.elapsed().as_secs_f64();
        busy += seconds;
        sink(result, seconds)?;
        done += 1;
    }
    progress(frame_count, frame_count);
    Ok(StreamEnd { frames: done, seconds: busy })
}

/// Start a capture and push frames `frames` through it one at a time, timing each.
fn drive<'a>(
    subject: &Subject,
    frames: std::ops::Range<usize>,
    frame_rate: f64,
    start: impl FnOnce() -> Result<(Capture<'a>, CaptureFrame), CaptureError>,
    mut push: impl FnMut(&mut Capture<'a>, usize) -> CaptureFrame,
    progress: &mut dyn FnMut(usize, usize) -> bool,
) -> Result<CaptureRun, CaptureError> {
    let clock = std::time::Instant::now();
    let total = frames.len();
    let mut run = CaptureRun::new(subject, frames.start, total, frame_rate);
    let (mut capture, first) = start()?;
    run.record(first, clock.elapsed().as_secs_f64());
    for frame in frames.start + 1..frames.end {
        if (frame - frames.start).is_multiple_of(64) && !progress(frame - frames.start, total) {
            break;
        }
        let t = std::time::Instant::now();
        let result = push(&mut capture, frame);
        run.record(result, t.elapsed().as_secs_f64());
    }
    progress(total, total);
    run.seconds = clock.elapsed().as_secs_f64();
    Ok(run)
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use glam::DQuat;

    pub(super) fn demo_subject() -> Subject {
        let path = std::path::Path::new("assets/subjects/demo_subject.json");
        Subject::parse(path, include_str!("../../../../assets/subjects/demo_subject.json")).unwrap()
    }

    /// A posture away from the neutral one: turned, moved, an elbow and a knee bent.
    pub(super) fn posture(subject: &Subject) -> Pose {
        let skeleton = &subject.skeleton;
        let mut pose = Pose::rest(skeleton);
        pose.root_translation += DVec3::new(400.0, -250.0, 30.0);
        pose.rotations[0] = DQuat::from_rotation_z(0.7);
        for (joint, angle) in [("l_elbow", 0.6), ("r_knee", -0.5)] {
            pose.rotations[skeleton.joint_index(joint).unwrap()] = DQuat::from_rotation_x(angle);
        }
        pose
    }

    #[test]
    fn the_skeleton_judges_a_candidate_from_the_other_markers_alone() {
        let subject = demo_subject();
        let config = CaptureConfig::default();
        let truth = posture(&subject);
        let frames = crate::skeleton::kinematics::forward_kinematics(&subject.skeleton, &truth).unwrap();
        let carried = |m: usize| frames.point(subject.markers[m].segment_joint, subject.markers[m].offset_in_segment);
        let sample = |m: usize| MarkerSample { position: carried(m), source: Source::Trinocular, ident: Ident::Tracked, views: 3 };
        let claimed = subject.marker_index("LWRA").unwrap();
        // Every marker where the posture carries it, the claimed one 40 mm off: were it fitted
        // too it would drag the skeleton towards itself.
        let mut observed: Vec<(usize, MarkerSample)> = (0..subject.markers.len()).map(|m| (m, sample(m))).collect();
        let off = carried(claimed) + DVec3::new(0.0, 0.0, 6.0);
        observed[claimed].1.position = carried(claimed) + DVec3::new(40.0, 0.0, 0.0);
        for start in [None, Some(&truth)] {
            let o = skeleton_opinion(&subject, &config, &observed, start, claimed, off).unwrap();
            assert_eq!(o.fitted_markers, subject.markers.len() - 1);
            assert_eq!(o.nearest_marker, claimed, "{o:?}");
            assert!((o.claimed_distance_mm - 6.0).abs() < 0.5, "{o:?}");
            assert_eq!(o.nearest_distance_mm, o.claimed_distance_mm);
            assert!(o.within_gate && o.recommends_accepting(claimed), "{o:?}");
            assert_eq!(o.search_radius_mm, model_gate(&subject.markers[claimed], &config));
        }
        // A point at another marker's place is that marker's, not the claimed one's.
        let other = subject.marker_index("LFHD").unwrap();
        let o = skeleton_opinion(&subject, &config, &observed, Some(&truth), claimed, carried(other)).unwrap();
        assert_eq!(o.nearest_marker, other);
        assert!(o.nearest_distance_mm < 0.5 && !o.within_gate && !o.recommends_accepting(claimed), "{o:?}");
        // Predicted samples are no evidence.
        let predicted: Vec<(usize, MarkerSample)> =
            observed.iter().map(|&(m, s)| (m, MarkerSample { ident: if m > 3 { Ident::Predicted } else { s.ident }, ..s })).collect();
        match skeleton_opinion(&subject, &config, &predicted, None, claimed, off) {
            Err(CaptureError::TooFewObserved { found: 4, needed: 6 }) => {}
            other => panic!("{other:?}"),
        }
    }
}
