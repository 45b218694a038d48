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
//! This module holds the frame's driver ([`Capture::push_frame`], [`Capture::push_points`]),
//! the prediction and the marker models; the steps live in `step2_tracking`,
//! `step3_identification`, `inventory` (steps 4-5 and the fit) and `lone_views`.

pub mod body_solids;
pub mod initial_pose;

mod inventory;
mod lone_views;
mod step2_tracking;
mod step3_identification;

use glam::{DVec2, DVec3};

use crate::calibration::marker_pairs::Partner;
use crate::calibration::subject::{Subject, SubjectMarker};
use crate::capture::body_solids::{BodyConfig, BodyShape, PosedBody};
use crate::capture::initial_pose::{initial_pose, MarkerPlacement};
use crate::geometry::camera::Camera;
use crate::io::centroids::Centroids;
use crate::io::labels::Label;
use crate::io::take::{PointFrames, TakeFrames};
use crate::io::trajectories::{Ident, MarkerSample, Source};
use crate::skeleton::fitting::{FitConfig, FitError, Fitter, Target};
use crate::skeleton::kinematics::{forward_kinematics_into, JointFrames};
use crate::skeleton::Pose;
use crate::stereo::triangulation::{
    collect_support, reconstruct_free, solve_robust, FrameIndex, Point3, StereoRig, TriangulationConfig, ViewList,
};
use crate::tracking::assignment::assign;
use crate::tracking::{Decision, DecisionKind, FrameStats, IdentCounts};

/// Tolerances of skeleton-based capture. Distances in mm.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CaptureConfig {
    #[serde(skip)]
    pub triangulation: TriangulationConfig,
    pub body: BodyConfig,
    #[serde(skip)]
    pub fit: FitConfig,
    /// Neighbourhood of a tracked marker's extrapolated position at zero acceleration.
    pub search_radius_mm: f64,
    /// Growth of the neighbourhood per mm/frame² of the marker's last acceleration (§4.3.1).
    pub radius_per_acceleration: f64,
    pub max_search_radius_mm: f64,
    /// Neighbourhood of a labelled marker in the frame after the labels (no velocity yet), around
    /// its labelled position: a karate wrist moves up to about 100 mm a frame at 120 Hz, most markers under 20.
    pub start_radius_mm: f64,
    /// Smallest pixel gate around a projected prediction (noise), px.
    pub min_gate_px: f64,
    /// A centroid (or point) is given to the nearer of two claimants only when the other is at
    /// least this many times as far; otherwise to neither.
    pub ambiguity_ratio: f64,
    /// How far from where the fitted skeleton carries a missing marker a point nothing explained
    /// is given to it, mm (2-D input, after the fit).
    pub leftover_reach_mm: f64,
    /// How far such a point must lie from every identified marker, mm (nearer, it is a duplicate).
    pub leftover_clearance_mm: f64,
    /// How far from every other marker (its point, and where the fitted skeleton carries it) a
    /// point must lie for a lost marker's own track to take it off the skeleton, mm
    /// ([`Capture`]'s step 5), at most: `follow_clearance_ratio` times the point's distance from
    /// where the marker was, but at least `leftover_clearance_mm`. The cap keeps a wrist marker's
    /// track from following a point into its fist, among the hand's other markers. 40 mm was
    /// chosen by a sweep on the CMU karate take (see docs/experiments.md).
    pub follow_clearance_mm: f64,
    /// A point near where the lost marker was may lie nearer other markers: a finger marker
    /// that moves off its calibrated place 30 mm from its wrist marker. So the clearance grows
    /// with the step the track asks for: a point a short step from where the marker was is
    /// likely its own even with other markers near. The ratio 2 was chosen by a sweep on the
    /// CMU karate take, against a fixed clearance and a ratio of 3 (see docs/experiments.md).
    pub follow_clearance_ratio: f64,
    /// Frames a lost marker may have gone unobserved for its track to follow a point off the
    /// skeleton, the search radius growing with each. One frame bridges a marker that was bound
    /// onto its sphere for a frame (a toe marker leaving the shoe); over longer gaps the grown
    /// radius reaches other markers' points (see docs/experiments.md).
    pub follow_gap_frames: usize,
    /// How far from where the fitted skeleton puts a predicted marker a lone view of it is looked
    /// for, mm (step 5: the marker is moved onto that view's line of sight).
    pub single_view_reach_mm: f64,
    /// How far from there a lone view is looked for when the marker's placed rigid partners (two
    /// at least) are to confirm the depth on its line of sight, mm.
    pub partner_view_reach_mm: f64,
    /// In that wider search, a centroid is another marker's when an identified marker projects
    /// within this of it, px (the nearer search asks for its projection to be clearly farther
    /// than the predicted marker's).
    pub partner_view_clear_px: f64,
    /// How far the fitted skeleton's depth of a marker placed on a lone view is trusted, mm: its
    /// rigid partners' distances weigh against it, searched within three of these. The fit
    /// takes the lone views' lines of sight, so its depth is trusted more than it would be
    /// without them; 15 mm was chosen by a sweep on the CMU karate take (see
    /// docs/experiments.md).
    pub single_view_depth_sigma_mm: f64,
    /// Gate around where a marker's image track in a camera leads, px, plus half its last step.
    pub image_track_gate_px: f64,
    /// Weight in the fit of a lone view's line of sight (0: lone views are used after the fit only).
    pub lone_view_weight: f64,
    /// Gate around where the predicted skeleton carries a marker, for any identification: this
    /// plus `model_gate_spreads` times the marker's rigid-offset spread.
    pub model_gate_mm: f64,
    pub model_gate_spreads: f64,
    /// A point may be off its marker's joint sphere by this plus `sphere_gate_spreads` times the
    /// sphere's spread before it can no longer be that marker (identification), …
    pub sphere_gate_mm: f64,
    pub sphere_gate_spreads: f64,
    /// … and by this before it is bound onto the sphere (step 4).
    pub bind_tolerance_mm: f64,
    /// A point within this of where its marker last sat in its segment is not bound, mm.
    pub bind_live_offset_mm: f64,
    /// Farthest a point is moved onto its joint sphere (step 4's "acceptable distance"), mm; a
    /// point farther off is not that marker: its identity is withdrawn and step 5 predicts the
    /// marker. With no limit, most of the rows bound lay more than 20 mm from the true marker:
    /// a point that far off its sphere is rarely the marker's. 20 mm was chosen by a sweep on
    /// the CMU karate take, against other limits, withdrawing every point off its sphere, and
    /// keeping such points unbound (see docs/experiments.md).
    pub bind_max_mm: f64,
    /// A rigid marker missing for one frame is put where its track's acceleration takes it when
    /// that is within this of where the skeleton carries it, mm (else where the skeleton carries
    /// it). A toe at karate speed moves 40 mm a frame, and the fitted foot can put a one-frame
    /// gap tens of mm off, where the track's own acceleration is nearer. 100 mm was chosen by a
    /// sweep on the CMU karate take (see docs/experiments.md).
    pub extrapolate_reach_mm: f64,
    /// Markers whose rigid offset varied less than this over the gym take are modelled rigidly
    /// (§4.3.5); others by their joint sphere.
    pub rigid_max_spread_mm: f64,
    /// A first-frame label finds its marker within this distance.
    pub label_gate_mm: f64,
    /// Fit weights by source.
    pub weight_trinocular: f64,
    pub weight_binocular: f64,
    pub weight_bound: f64,
    /// An identified marker farther than this (plus `model_gate_spreads` spreads) from the fitted
    /// skeleton's position loses its identity.
    pub fit_outlier_mm: f64,
    /// … times this for a marker tracked from the previous frame.
    pub tracked_outlier_factor: f64,
    /// Fewest identified markers for a frame's fit.
    pub min_fit_markers: usize,
    /// Recovery of markers the skeleton lost track of: a trinocular point no marker explains is
    /// tried for a missing marker within this distance of its model position …
    pub recovery_gate_mm: f64,
    /// … with this weight in a trial fit, and kept when the fitted skeleton then carries the
    /// marker within `recovery_accept_mm` (plus `model_gate_spreads` spreads) of it.
    pub recovery_weight: f64,
    pub recovery_accept_mm: f64,
    /// A frame's fit whose weighted RMS residual exceeds this is tried again from the automatic
    /// initial posture (`Capture::restart`), mm.
    pub restart_rms_mm: f64,
    /// The next frame's posture is extrapolated from the last two only when the last fit's
    /// weighted RMS residual is under this, mm; otherwise it starts from the last posture. A
    /// frame fitted badly (a restart, a limb in the wrong basin) gives a false velocity that the
    /// extrapolation would repeat every frame, until the whole body runs off and takes every
    /// marker's identity with it.
    pub velocity_trust_rms_mm: f64,
    /// Identification by rigid partners ([`Subject::partners`]): a point keeps a partner's
    /// distance within 3 standard deviations plus this, mm, …
    pub partner_margin_mm: f64,
    /// … and is taken only when no other free point, and no other missing marker, does so with
    /// this much more, mm; …
    pub partner_doubt_mm: f64,
    /// … and only this near where the predicted skeleton carries the marker, mm.
    pub partner_gate_mm: f64,
    /// Fewest placed partners that must vouch for a point.
    pub partner_min_anchors: usize,
    /// A gap is filled from where the marker last sat in its segment when it was seen at most
    /// this many frames ago (else from the calibrated offset).
    pub live_offset_frames: usize,
    /// In 3-D input, a point still unexplained after step 3 is the one missing marker within
    /// this distance of it (`Capture::identify_by_elimination`), mm.
    pub elimination_reach_mm: f64,
    /// Two tracked markers exchange points (`Capture::swap_tracked_by_partners`) when the
    /// points are this near each other, mm, …
    pub swap_radius_mm: f64,
    /// … the points break their partner distances by this much in all, mm, …
    pub swap_min_excess_mm: f64,
    /// … and exchanged by this many times less.
    pub swap_gain: f64,
    /// A tracked point that breaks most distances to at least `contest_min_anchors` placed
    /// partners by more than this (beyond 3 standard deviations), mm, is offered to the other
    /// markers first (`Capture::contest_tracks_by_partners`), …
    pub contest_excess_mm: f64,
    /// … counting this many partners at least.
    pub contest_min_anchors: usize,
    /// A marker's track spans gaps of up to this many frames (see
    /// `MarkerHistory::tracked_prediction`): in 3-D input in step 2; in 2-D input only for
    /// points steps 1-3 left over (`Capture::continue_tracks`). In 3-D input the track keeps a
    /// slipping toe marker the model no longer places. In 2-D step 2 a marker missed was often
    /// hidden behind, or merged with, a neighbour whose centroids its extrapolation would take.
    /// What spanning gaps does in each input was measured on the CMU karate take (see
    /// docs/experiments.md).
    pub track_gap_frames: usize,
}

impl Default for CaptureConfig {
    fn default() -> Self {
        Self {
            triangulation: TriangulationConfig::default(),
            body: BodyConfig::default(),
            // Fast limbs move the warm start far from the answer: a kick needs many more
            // iterations than a calm frame to converge, so the cap is high (most frames still
            // take 3-5).
            // The template's joint limits soft for 30° past them. Held to the table's ranges, a
            // real performer's fits stall on their bounds (wrists, elbows and ankles go well past a
            // generic adult's range) and lose the subject; with no limits at all, turns the markers
            // leave free wander into postures that mislabel gaps. Chosen on the CMU karate take
            // and the fast routine (see docs/experiments.md).
            fit: FitConfig {
                max_iterations: 60,
                posture_prior_mm_per_rad: 10.0,
                limit_margin_rad: crate::skeleton::fitting::SOFT_LIMIT_MARGIN_RAD,
                soft_limit_mm_per_rad: crate::skeleton::fitting::SOFT_LIMIT_MM_PER_RAD,
                // Real markers on soft tissue leave residuals of 10-30 mm, where Gauss-Newton
                // converges only linearly, and a tight relative tolerance spends many iterations
                // (often up to the cap) on the last of the cost. A last 0.1% of cost is a few
                // hundredths of a millimetre, far below the soft tissue's error (see
                // docs/experiments.md).
                cost_tolerance_relative: 1e-3,
                ..FitConfig::default()
            },
            search_radius_mm: 12.0,
            radius_per_acceleration: 2.0,
            max_search_radius_mm: 45.0,
            start_radius_mm: 40.0,
            min_gate_px: 2.0,
            ambiguity_ratio: 1.5,
            leftover_reach_mm: 60.0,
            leftover_clearance_mm: 20.0,
            follow_clearance_mm: 40.0,
            follow_clearance_ratio: 2.0,
            follow_gap_frames: 1,
            single_view_reach_mm: 40.0,
            partner_view_reach_mm: 90.0,
            partner_view_clear_px: 4.0,
            single_view_depth_sigma_mm: 15.0,
            image_track_gate_px: 4.0,
            lone_view_weight: 1.0,
            model_gate_mm: 35.0,
            model_gate_spreads: 4.0,
            sphere_gate_mm: 25.0,
            sphere_gate_spreads: 4.0,
            bind_tolerance_mm: 12.0,
            bind_max_mm: 20.0,
            extrapolate_reach_mm: 100.0,
            bind_live_offset_mm: 8.0,
            rigid_max_spread_mm: 15.0,
            label_gate_mm: 45.0,
            weight_trinocular: 1.0,
            weight_binocular: 0.5,
            weight_bound: 0.25,
            fit_outlier_mm: 30.0,
            tracked_outlier_factor: 1.5,
            min_fit_markers: 6,
            recovery_gate_mm: 300.0,
            recovery_weight: 0.05,
            recovery_accept_mm: 6.0,
            restart_rms_mm: 40.0,
            velocity_trust_rms_mm: 30.0,
            partner_margin_mm: 3.0,
            partner_doubt_mm: 8.0,
            partner_gate_mm: 150.0,
            partner_min_anchors: 2,
            live_offset_frames: 240,
            track_gap_frames: 3,
            elimination_reach_mm: 100.0,
            swap_radius_mm: 120.0,
            swap_min_excess_mm: 10.0,
            swap_gain: 4.0,
            contest_excess_mm: 20.0,
            contest_min_anchors: 3,
        }
    }
}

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
                Ident::Label => {}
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

/// An observation of a marker candidate in one frame.
#[derive(Debug, Clone, Copy)]
struct Observation {
    position: DVec3,
    /// Camera views (empty for 3-D input).
    views: ViewList,
    /// Supporting views (3 for a 3-D input point: it counts as reliably reconstructed).
    view_count: u8,
    /// RMS reprojection residual over `views`, px (NaN for 3-D input).
    rms_px: f64,
}

impl Observation {
    fn of(point: &Point3) -> Self {
        Self { position: point.position, views: point.views, view_count: point.views.len() as u8, rms_px: point.rms_px }
    }

    fn source(&self) -> Source {
        if self.view_count >= 3 {
            Source::Trinocular
        } else {
            Source::Binocular
        }
    }
}

/// Per-marker memory.
#[derive(Debug, Clone, Default)]
struct MarkerHistory {
    /// Positions at f−1, f−2, f−3 (any source).
    positions: [DVec3; 3],
    /// Whether each was observed (reconstructed and identified, not bound or predicted).
    observed: [bool; 3],
    /// Where the marker sat in its segment's fitted frame when last observed, and that frame's
    /// number: a gap is filled from there rather than from the calibrated offset. Real markers
    /// slip and skin slides (a real toe marker drifts 20-60 mm over a karate take, a wrist's
    /// offset follows the forearm's pronation), and the segment's fit errs alike before and
    /// in the gap. The frame is counted from the capture's first frame.
    live_offset: Option<(DVec3, usize)>,
    last_track: Option<LastTrack>,
}

impl MarkerHistory {
    /// Records this frame's position; `gap_frames` as in [`Self::tracked_prediction`].
    fn push(&mut self, position: DVec3, observed: bool, frame_index: usize, gap_frames: usize) {
        self.positions = [position, self.positions[0], self.positions[1]];
        self.observed = [observed, self.observed[0], self.observed[1]];
        self.last_track = match self.observed {
            [true, true, third] => {
                let [x1, x2, x3] = self.positions;
                let acceleration = if third { (x1 - 2.0 * x2 + x3).length() } else { 0.0 };
                Some(LastTrack { position: x1, velocity: x1 - x2, acceleration, frame_index })
            }
            // Back after a gap its track spans: the velocity across it.
            [true, false, _] => self.last_track.filter(|last| last.reaches(frame_index, gap_frames)).map(|last| {
                let frames = frame_index.saturating_sub(last.frame_index).max(1) as f64;
                LastTrack { position, velocity: (position - last.position) / frames, acceleration: 0.0, frame_index }
            }),
            _ => self.last_track,
        };
    }

    /// Where to look for the marker this frame and how far around (mm): its position
    /// extrapolated from its last two observations, in a neighbourhood growing with its last
    /// acceleration (§4.3.1), when they were f−1 and f−2; across a gap of up to
    /// `gap_frames` frames since (0 in 2-D input), at constant velocity in a neighbourhood as
    /// many times wider as frames have passed. Its f−1 position in the wide `start_radius_mm`
    /// when only f−1 was observed and f−1 is the labelled first frame (`just_started`). A
    /// marker that comes back after one observation and no track waits a frame for its
    /// velocity: a zero-velocity guess there grabs neighbours.
    fn tracked_prediction(
        &self,
        config: &CaptureConfig,
        frame_index: usize,
        just_started: bool,
        gap_frames: usize,
    ) -> Option<(DVec3, f64)> {
        if just_started && self.observed[..2] == [true, false] {
            return Some((self.positions[0], config.start_radius_mm));
        }
        let track = self.last_track?;
        let frames = frame_index.checked_sub(track.frame_index)?;
        if frames == 0 || !track.reaches(frame_index, gap_frames) {
            return None;
        }
        let k = frames as f64;
        let radius = ((config.search_radius_mm + config.radius_per_acceleration * track.acceleration) * k).min(config.max_search_radius_mm);
        Some((track.position + k * track.velocity, radius))
    }
}

/// A marker's last observation and its velocity: from the observation before it, in the frame
/// before or across a gap the track spans.
#[derive(Debug, Clone, Copy)]
struct LastTrack {
    position: DVec3,
    /// Per frame.
    velocity: DVec3,
    /// |x1 − 2x2 + x3| when the frame before was observed too, else 0, mm/frame².
    acceleration: f64,
    /// Counted from the capture's first frame.
    frame_index: usize,
}

impl LastTrack {
    /// Whether a track that spans gaps of up to `gap_frames` frames reaches frame `frame_index`.
    fn reaches(&self, frame_index: usize, gap_frames: usize) -> bool {
        frame_index <= self.frame_index + 1 + gap_frames
    }
}

/// A point a tracked marker takes ([`Capture::track_choices`]).
struct TrackChoice {
    marker: usize,
    point: usize,
    /// From where the track leads, and that neighbourhood's radius.
    distance_mm: f64,
    radius_mm: f64,
}

/// Frame-at-a-time skeleton-based capture.
pub struct Capture<'a> {
    subject: &'a Subject,
    cameras: &'a [Camera],
    rig: StereoRig,
    shape: BodyShape,
    config: CaptureConfig,
    fitter: Fitter<'a>,
    rigid: Vec<bool>,
    /// Each marker's segment and offset, for the automatic initial posture.
    placements: Vec<MarkerPlacement>,
    history: Vec<MarkerHistory>,
    poses: [Pose; 2],
    frames_seen: usize,
    // Working memory, kept between frames.
    undistorted: Centroids,
    /// Index in the pushed store of the loaded frame's first centroid (`undistorted` holds that
    /// frame alone, numbered from 0).
    frame_base: usize,
    index: FrameIndex,
    predicted_frames: JointFrames,
    fitted_frames: JointFrames,
    body: PosedBody,
    targets: Vec<Target>,
    /// The last frame each (marker, decision kind) was recorded in: a decision that repeats
    /// frame after frame is one episode for the review queue, recorded where it starts.
    last_decided: std::collections::HashMap<(String, DecisionKind), usize>,
    /// Per marker and camera (`m * cameras + c`), where its image was in the last two frames
    /// (undistorted pixels; `[f-1, f-2]`), while it was seen there frame after frame: the lone
    /// views of step 5 follow these image tracks.
    image_tracks: Vec<[Option<DVec2>; 2]>,
    /// Per marker, the lone view step 5 placed it on in this frame (camera, centroid).
    lone_views: Vec<Option<(u16, u32)>>,
    /// Markers followed by their own track off where the skeleton carries them
    /// ([`Self::follow_unexplained_tracks`]): not fitted, and their offsets not learnt.
    detached: Vec<bool>,
    /// Scratch of `image_tracks`' update: where each marker was seen in each camera this frame.
    image_now: Vec<Option<DVec2>>,
    /// Whether the last frame's fit explained its markers well enough
    /// ([`CaptureConfig::velocity_trust_rms_mm`]) for the next prediction to extrapolate from it.
    velocity_trusted: bool,
}

impl<'a> Capture<'a> {
    /// Start on 2-D `raw` centroids at `frame`, where `labels` name the subject's markers.
    pub fn start(
        subject: &'a Subject,
        cameras: &'a [Camera],
        labels: &[Label],
        raw: &Centroids,
        frame: usize,
        config: CaptureConfig,
    ) -> Result<(Self, CaptureFrame), CaptureError> {
        if raw.camera_count() != cameras.len() {
            return Err(CaptureError::CameraCount { take: cameras.len(), data: raw.camera_count() });
        }
        let mut capture = Self::new(subject, cameras, config)?;
        capture.load_frame(raw, frame);
        let points = reconstruct_free(cameras, &capture.rig, &capture.undistorted, &mut capture.index, &capture.config.triangulation);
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

    fn new(subject: &'a Subject, cameras: &'a [Camera], config: CaptureConfig) -> Result<Self, CaptureError> {
        let skeleton = &subject.skeleton;
        let fitter = Fitter::new(skeleton, &carrying_mask(subject))?;
        let rigid = subject.markers.iter().map(|m| is_rigid(m, &config)).collect();
        Ok(Self {
            subject,
            cameras,
            rig: StereoRig::new(cameras),
            shape: BodyShape::new(subject, &config.body),
            config,
            fitter,
            rigid,
            placements: placements(subject),
            history: vec![MarkerHistory::default(); subject.markers.len()],
            poses: [Pose::rest(skeleton), Pose::rest(skeleton)],
            frames_seen: 0,
            undistorted: Centroids::with_capacity(cameras.len(), 0),
            frame_base: 0,
            index: FrameIndex::default(),
            predicted_frames: JointFrames::default(),
            fitted_frames: JointFrames::default(),
            body: PosedBody::default(),
            targets: Vec::new(),
            last_decided: std::collections::HashMap::new(),
            image_tracks: vec![[None; 2]; subject.markers.len() * cameras.len()],
            lone_views: vec![None; subject.markers.len()],
            detached: vec![false; subject.markers.len()],
            image_now: vec![None; subject.markers.len() * cameras.len()],
            velocity_trusted: true,
        })
    }

    pub fn subject(&self) -> &Subject {
        self.subject
    }

    /// The body solids of the last fitted posture (for drawing).
    pub fn body_shape(&self) -> &BodyShape {
        &self.shape
    }

    /// Undistort frame `frame` of `raw` into the one-frame working store and index it.
    fn load_frame(&mut self, raw: &Centroids, frame: usize) {
        let mut store = Centroids::with_capacity(self.cameras.len(), raw.frame_range(frame).len());
        for (c, camera) in self.cameras.iter().enumerate() {
            store.push_cell(raw.points(frame, c).map(|p| camera.undistort_pixel(p)));
        }
        self.undistorted = store;
        self.frame_base = raw.frame_range(frame).start;
        self.index.build(self.cameras, &self.undistorted, 0);
    }

    fn start_from(&mut self, labels: &[Label], observations: &[Observation], frame: usize) -> Result<CaptureFrame, CaptureError> {
        let subject = self.subject;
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
        let gate = self.config.label_gate_mm;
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
        if found_count < self.config.min_fit_markers.max(3) {
            return Err(CaptureError::TooFewLabels {
                frame,
                found: found_count,
                labels: labels.len(),
                gate_mm: self.config.label_gate_mm,
                needed: self.config.min_fit_markers.max(3),
            });
        }
        // Place the skeleton segment by segment on the labelled markers, then fit.
        let seen: Vec<Option<DVec3>> = found.iter().map(|o| o.map(|o| o.position)).collect();
        let mut pose = initial_pose(skeleton, &self.placements, &seen).unwrap_or_else(|| Pose::rest(skeleton));
        self.targets.clear();
        for m in 0..n {
            if let Some(o) = found[m] {
                let t = self.target(m, o.position, o.source());
                self.targets.push(t);
            }
        }
        let fit_config = FitConfig { max_iterations: 100, posture_prior_mm_per_rad: 0.0, ..self.config.fit.clone() };
        self.fitter.fit_cold(&self.targets, &mut pose, &fit_config)?;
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
                    reason: format!("no reconstructed marker within {} mm of the label; placed by the skeleton", self.config.label_gate_mm),
                    doubt: 0.5,
                });
            }
        }
        self.poses = [pose.clone(), pose];
        Ok(self.finish_frame(frame, samples, found, decisions, observations.len() - found_count))
    }

    /// Capture frame `frame` of the 2-D centroid store `raw` (a live source may push a one-frame
    /// store each time, always `frame` 0 of it).
    pub fn push_frame(&mut self, raw: &Centroids, frame: usize) -> CaptureFrame {
        self.load_frame(raw, frame);
        let mut predicted = self.predict();
        let n = self.subject.markers.len();
        let mut decisions = Vec::new();
        let mut found: Vec<Option<(Observation, Ident)>> = vec![None; n];

        // Step 2 first: tracked markers, through the cameras that can see them.
        let tracked = self.track_in_views(&mut found);
        self.swap_tracked_by_partners(frame, &mut found, &mut decisions);
        let contested_tracks = self.contest_tracks_by_partners(&mut found);
        self.repredict(&mut predicted, &found);
        // Steps 1 and 3 on what is left.
        let rest = reconstruct_free(self.cameras, &self.rig, &self.undistorted, &mut self.index, &self.config.triangulation);
        let mut anonymous: Vec<Observation> = rest.iter().map(Observation::of).collect();
        anonymous.extend(contested_tracks.iter().map(|&(_, o)| o));
        self.move_tracks_to_free_points(frame, &mut anonymous, &mut found, &mut decisions);
        // Rigid partners first, the joint's model after, then partners again for what that
        // placed: a limb whose markers all lost their tracks at once (a foot landing) is found
        // by its markers' distances to each other before the loose model hands one of them a
        // neighbour's point.
        self.identify_by_partners(frame, &mut anonymous, &mut found, &mut decisions, true);
        let mut contested = Vec::new();
        self.identify_by_joint(frame, &mut anonymous, &mut found, &mut decisions, &mut contested, true);
        self.identify_by_partners(frame, &mut anonymous, &mut found, &mut decisions, true);
        self.continue_tracks(frame, &mut anonymous, &mut found, &mut decisions);
        self.return_uncontested_tracks(frame, contested_tracks, &mut anonymous, &mut found, &mut decisions);
        let trials = self.recovery_trials(&anonymous, &found, &contested);
        let mut points = tracked;
        points.extend(rest);
        let unclaimed = anonymous.len();
        let (samples, support) = self.inventory_and_fit(frame, &predicted, found, trials, &anonymous, &mut decisions);
        let mut out = self.finish_frame(frame, samples, support, decisions, unclaimed);
        out.points = points;
        out
    }

    /// Capture a frame of anonymous 3-D points (mm): no triangulation, the same inventory.
    pub fn push_points(&mut self, points: &[DVec3], frame: usize) -> CaptureFrame {
        let mut predicted = self.predict();
        let n = self.subject.markers.len();
        let mut decisions = Vec::new();
        let mut found: Vec<Option<(Observation, Ident)>> = vec![None; n];
        let mut anonymous: Vec<Observation> = points.iter().map(|&p| point_observation(p)).collect();
        // Step 2: tracked markers take the nearest point in their neighbourhood, unless contested.
        let mut used = vec![false; anonymous.len()];
        for choice in self.track_choices(&anonymous, self.frames_seen == 1, self.step2_gap_frames(), |_| true) {
            found[choice.marker] = Some((anonymous[choice.point], Ident::Tracked));
            used[choice.point] = true;
        }
        remove_used(&mut anonymous, &used);
        self.swap_tracked_by_partners(frame, &mut found, &mut decisions);
        self.repredict(&mut predicted, &found);
        // Partners, joint, partners, as in `push_frame`.
        self.identify_by_partners(frame, &mut anonymous, &mut found, &mut decisions, false);
        let mut contested = Vec::new();
        self.identify_by_joint(frame, &mut anonymous, &mut found, &mut decisions, &mut contested, false);
        self.identify_by_partners(frame, &mut anonymous, &mut found, &mut decisions, false);
        self.identify_by_elimination(frame, &mut anonymous, &mut found, &mut decisions);
        let trials = self.recovery_trials(&anonymous, &found, &contested);
        let unclaimed = anonymous.len();
        let (samples, support) = self.inventory_and_fit(frame, &predicted, found, trials, &anonymous, &mut decisions);
        self.finish_frame(frame, samples, support, decisions, unclaimed)
    }

    /// The posture predicted for this frame from the last two, its joint frames in
    /// `self.predicted_frames` and its solids in `self.body`.
    fn predict(&mut self) -> Pose {
        let [p1, p2] = &self.poses;
        let mut pose = p1.clone();
        // The fits of this frame are held near the last posture where the markers say nothing.
        self.fitter.set_posture_prior(Some(p1)).expect("a pose of the subject's skeleton");
        if self.frames_seen >= 2 && self.velocity_trusted {
            pose.root_translation = 2.0 * p1.root_translation - p2.root_translation;
            for (j, q) in pose.rotations.iter_mut().enumerate() {
                let step = p2.rotations[j].inverse() * p1.rotations[j];
                *q = (p1.rotations[j] * step).normalize();
            }
        }
        forward_kinematics_into(&self.subject.skeleton, &pose, &mut self.predicted_frames).expect("a pose of the subject's skeleton");
        self.shape.pose(&self.predicted_frames, &mut self.body);
        pose
    }

    /// When markers are still missing after tracking, fit the prediction to the tracked ones:
    /// the posture extrapolated from f−1 and f−2 overshoots where a limb brakes (the end of a
    /// punch), and the markers the tracking found already say where most of the body is. Step 3
    /// then looks for the rest around this better posture.
    fn repredict(&mut self, predicted: &mut Pose, found: &[Option<(Observation, Ident)>]) {
        let found_count = found.iter().flatten().count();
        if found_count == found.len() || found_count < self.config.min_fit_markers {
            return;
        }
        self.targets.clear();
        for (m, f) in found.iter().enumerate() {
            if let (Some((o, _)), false) = (f, self.detached[m]) {
                let t = self.target(m, o.position, o.source());
                self.targets.push(t);
            }
        }
        let mut pose = predicted.clone();
        if self.fitter.fit(&self.targets, &mut pose, &self.config.fit).is_ok() {
            *predicted = pose;
            forward_kinematics_into(&self.subject.skeleton, predicted, &mut self.predicted_frames)
                .expect("a pose of the subject's skeleton");
            self.shape.pose(&self.predicted_frames, &mut self.body);
        }
    }

    /// A warm-started fit that lands far from the markers has fallen into the wrong basin (a
    /// leg turned the wrong way about its bone, frame after frame): start again from the posture
    /// the observed markers give segment by segment (§4.3's automatic initialisation), fitted
    /// cold. Returns it when it explains the same targets better than `warm`.
    fn restart(&mut self, samples: &[Option<MarkerSample>], warm: &crate::skeleton::fitting::FitReport) -> Option<Pose> {
        let skeleton = &self.subject.skeleton;
        let seen: Vec<Option<DVec3>> = samples
            .iter()
            .enumerate()
            .map(|(m, s)| s.filter(|s| s.source != Source::Bound && !self.detached[m]).map(|s| s.position))
            .collect();
        let mut fresh = initial_pose(skeleton, &self.placements, &seen)?;
        self.fitter.set_posture_prior(None).ok()?;
        let cold = self.fitter.fit_cold(&self.targets, &mut fresh, &self.config.fit);
        self.fitter.set_posture_prior(Some(&self.poses[0])).ok()?;
        (cold.ok()?.cost < warm.cost).then_some(fresh)
    }

    /// Where the predicted skeleton carries marker m.
    fn model_position(&self, m: usize, frames: &JointFrames) -> DVec3 {
        let marker = &self.subject.markers[m];
        frames.point(marker.segment_joint, marker.offset_in_segment)
    }

    fn model_gate(&self, m: usize) -> f64 {
        model_gate(&self.subject.markers[m], &self.config)
    }

    /// Whether a point can be marker m by the predicted skeleton: near its rigid position and on
    /// its joint sphere.
    fn fits_model(&self, m: usize, position: DVec3) -> bool {
        self.model_cost(m, position).is_finite()
    }

    /// Distance to the model position when within both gates, else ∞.
    fn model_cost(&self, m: usize, position: DVec3) -> f64 {
        model_cost(&self.subject.markers[m], &self.config, &self.predicted_frames, position)
    }

    /// Whether at least `partner_min_anchors` of marker m's rigid partners are placed (by
    /// `placed`) and every one of them keeps its distance to `position`.
    fn partners_vouch(&self, m: usize, position: DVec3, placed: impl Fn(usize) -> Option<DVec3>) -> bool {
        let verdict = self.subject.partners.verdict(m, position, placed, self.config.partner_margin_mm);
        verdict.anchors >= self.config.partner_min_anchors && verdict.misfits == 0
    }

    /// Frames of gap a marker's track spans in step 2: `track_gap_frames` in 3-D input, none in 2-D.
    fn step2_gap_frames(&self) -> usize {
        if self.cameras.is_empty() {
            self.config.track_gap_frames
        } else {
            0
        }
    }

    /// Where marker m sat in its segment when last observed, if that is recent.
    fn live_offset(&self, m: usize) -> Option<DVec3> {
        let (offset, seen) = self.history[m].live_offset?;
        (self.frames_seen.saturating_sub(seen) <= self.config.live_offset_frames).then_some(offset)
    }

    /// Marker m's offset in its segment where it last sat when that is recent, else its
    /// calibrated one: where a missing marker is looked for and filled.
    fn carried_offset(&self, m: usize) -> DVec3 {
        self.live_offset(m).unwrap_or(self.subject.markers[m].offset_in_segment)
    }

    /// Where `frames` carry marker m at its [`Self::carried_offset`].
    fn carried_position(&self, m: usize, frames: &JointFrames) -> DVec3 {
        frames.point(self.subject.markers[m].segment_joint, self.carried_offset(m))
    }

    fn finish_frame(
        &mut self,
        frame: usize,
        samples: Vec<Option<MarkerSample>>,
        support: Vec<Option<Observation>>,
        decisions: Vec<Decision>,
        anonymous: usize,
    ) -> CaptureFrame {
        let subject = self.subject;
        let mut decisions = decisions;
        decisions.retain(|d| {
            let previous = self.last_decided.insert((d.marker.clone(), d.kind), frame);
            previous.is_none_or(|p| p + 1 != frame)
        });
        let pose = self.poses[0].clone();
        forward_kinematics_into(&subject.skeleton, &pose, &mut self.fitted_frames).expect("fitted pose");
        let mut samples: Vec<MarkerSample> = samples
            .into_iter()
            .enumerate()
            .map(|(m, s)| {
                s.unwrap_or_else(|| {
                    let marker = &subject.markers[m];
                    MarkerSample {
                        position: self.fitted_frames.point(marker.segment_joint, marker.offset_in_segment),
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
        let gap_frames = self.config.track_gap_frames;
        for (m, s) in samples.iter_mut().enumerate() {
            let observed = s.ident != Ident::Predicted;
            let seen_at_its_point = observed && s.source != Source::Bound;
            self.history[m].push(s.position, seen_at_its_point, self.frames_seen, gap_frames);
            if seen_at_its_point && !self.detached[m] {
                let local = self.fitted_frames.offset_in_segment(subject.markers[m].segment_joint, s.position);
                self.history[m].live_offset = Some((local, self.frames_seen));
            }
            match s.ident {
                Ident::Label => by_ident.label += 1,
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
                let e = (s.position - self.fitted_frames.point(marker.segment_joint, marker.offset_in_segment)).length();
                sq += e * e;
                count += 1;
            } else {
                stats.lost += 1;
            }
        }
        stats.by_ident = by_ident;
        self.frames_seen += 1;
        let inventory = InventoryCounts::of(&samples);
        let (mut views, mut rms_px) = (vec![ViewList::default(); samples.len()], vec![f64::NAN; samples.len()]);
        // Image tracks: where each marker was seen in each camera this frame (its point's views,
        // or its lone view), appended to the track there; a camera that did not see it ends it.
        let n_cam = self.cameras.len();
        self.image_now.iter_mut().for_each(|p| *p = None);
        for (m, s) in samples.iter().enumerate() {
            if let Some((c, i)) = self.lone_views[m] {
                self.image_now[m * n_cam + c as usize] = Some(self.undistorted.point(i as usize));
            }
            let Some(o) = support.get(m).copied().flatten().filter(|_| s.ident != Ident::Predicted) else { continue };
            for &(c, i) in o.views.as_slice() {
                views[m].push(c as usize, self.frame_base + i as usize);
                self.image_now[m * n_cam + c as usize] = Some(self.undistorted.point(i as usize));
            }
            rms_px[m] = o.rms_px;
        }
        for (track, now) in self.image_tracks.iter_mut().zip(&self.image_now) {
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

/// Whether a marker is modelled by its rigid offset (§4.3.5) rather than its joint sphere.
fn is_rigid(marker: &SubjectMarker, config: &CaptureConfig) -> bool {
    marker.offset_spread_mm <= config.rigid_max_spread_mm
}

/// The search radius around where the skeleton carries a marker, mm.
fn model_gate(marker: &SubjectMarker, config: &CaptureConfig) -> f64 {
    config.model_gate_mm + config.model_gate_spreads * marker.offset_spread_mm.min(50.0)
}

/// The largest distance, mm, of a point from a marker's joint sphere for it to be that marker.
fn sphere_gate(marker: &SubjectMarker, config: &CaptureConfig) -> f64 {
    config.sphere_gate_mm + config.sphere_gate_spreads * marker.sphere_spread_mm
}

/// Distance of `position` from where the skeleton posed in `frames` carries `marker` (at its
/// offset, rigid model or not) when within both gates (the offset's and the joint sphere's),
/// else ∞.
fn model_cost(marker: &SubjectMarker, config: &CaptureConfig, frames: &JointFrames, position: DVec3) -> f64 {
    let off_sphere = ((position - frames.positions[marker.joint]).length() - marker.sphere_radius_mm).abs();
    if off_sphere > sphere_gate(marker, config) {
        return f64::INFINITY;
    }
    // Markers without a rigid model are still told apart by where their offset puts them: on the
    // sphere alone the marker pairs that share a joint and a radius (C7 and CLAV on the neck,
    // T10 and STRN on the thorax) are the same marker. Their wide gate holds them loosely.
    let d = (position - frames.point(marker.segment_joint, marker.offset_in_segment)).length();
    if d <= model_gate(marker, config) {
        d
    } else {
        f64::INFINITY
    }
}

/// The fit target of an observed marker, weighted by how it was observed.
fn marker_target(marker: &SubjectMarker, rigid: bool, config: &CaptureConfig, position: DVec3, source: Source) -> Target {
    let mut t = if rigid {
        Target::rigid(marker.segment_joint, marker.offset_in_segment, position)
    } else {
        Target::sphere(marker.joint, marker.sphere_radius_mm, position)
    };
    t.weight = match source {
        Source::Trinocular => config.weight_trinocular,
        Source::Binocular => config.weight_binocular,
        Source::Bound | Source::Predicted => config.weight_bound,
    };
    t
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

/// The joints capture fits: those that move a marker, on its sphere or its segment. The feet's
/// joints below the ankle stay neutral when calibration put the foot's markers on the talus
/// (left free, nothing holds them: they drift off in fast turns and stay there).
fn carrying_mask(subject: &Subject) -> Vec<bool> {
    let carriers: Vec<usize> = subject.markers.iter().flat_map(|m| [m.joint, m.segment_joint]).collect();
    subject.skeleton.carrying_mask(&carriers)
}

/// Per marker, its sample's position unless step 4 bound it onto its sphere (a bound position is
/// the model's, not the marker's): what rigid partners are checked against.
fn positions_at_their_points(samples: &[Option<MarkerSample>]) -> Vec<Option<DVec3>> {
    samples.iter().map(|s| s.filter(|s| s.source != Source::Bound).map(|s| s.position)).collect()
}

/// Where the subject's rigid marker model puts each marker, for [`initial_pose()`].
fn placements(subject: &Subject) -> Vec<MarkerPlacement> {
    subject.markers.iter().map(|m| MarkerPlacement { joint: m.segment_joint, offset: m.offset_in_segment }).collect()
}

/// Drop the observations flagged in `used`.
fn remove_used(observations: &mut Vec<Observation>, used: &[bool]) {
    let mut k = 0;
    observations.retain(|_| {
        k += 1;
        !used[k - 1]
    });
}

/// Keep the two smallest values seen.
fn keep_two(best: &mut [f64; 2], d: f64) {
    if d < best[0] {
        best[1] = best[0];
        best[0] = d;
    } else if d < best[1] {
        best[1] = d;
    }
}

fn point_observation(p: DVec3) -> Observation {
    Observation { position: p, views: ViewList::default(), view_count: 3, rms_px: f64::NAN }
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
        if (frame - frames.start) % 64 == 0 && !progress(frame - frames.start, total) {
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
mod tests {
    use super::*;
    use glam::DQuat;

    fn demo_subject() -> Subject {
        let path = std::path::Path::new("assets/subjects/demo_subject.json");
        Subject::parse(path, include_str!("../../../../assets/subjects/demo_subject.json")).unwrap()
    }

    /// A posture away from the neutral one: turned, moved, an elbow and a knee bent.
    fn posture(subject: &Subject) -> Pose {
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
    fn tracked_points_their_partners_contradict_are_contested_moved_and_returned() {
        let subject = demo_subject();
        let frames = crate::skeleton::kinematics::forward_kinematics(&subject.skeleton, &posture(&subject)).unwrap();
        let carried = |m: usize| frames.point(subject.markers[m].segment_joint, subject.markers[m].offset_in_segment);
        let capture = Capture::new(&subject, &[], CaptureConfig::default()).unwrap();
        let tracked_at = |p: DVec3| Some((point_observation(p), Ident::Tracked));
        let everyone: Vec<Option<(Observation, Ident)>> = (0..subject.markers.len()).map(|m| tracked_at(carried(m))).collect();
        let [wrist, finger, waist] = ["LWRB", "LFIN", "LFWT"].map(|name| subject.marker_index(name).unwrap());
        let mut decisions = Vec::new();

        // Every marker where the posture carries it: nothing to contest, nothing to move.
        let mut found = everyone.clone();
        assert!(capture.contest_tracks_by_partners(&mut found).is_empty());
        let mut free = vec![point_observation(carried(wrist) + DVec3::new(30.0, 0.0, 0.0))];
        capture.move_tracks_to_free_points(0, &mut free, &mut found, &mut decisions);
        let positions = |found: &[Option<(Observation, Ident)>]| found.iter().map(|f| f.map(|(o, _)| o.position)).collect::<Vec<_>>();
        assert_eq!(positions(&found), positions(&everyone));
        assert!(decisions.is_empty());

        // The wrist's track on the waist marker's point (the hand brushed it), the waist marker
        // untracked: the point breaks every distance to the wrist's arm partners and is withdrawn.
        let on_waist = carried(waist) + DVec3::new(2.0, 0.0, 0.0);
        found[wrist] = tracked_at(on_waist);
        found[waist] = None;
        let contested = capture.contest_tracks_by_partners(&mut found);
        assert_eq!(contested.iter().map(|&(m, _)| m).collect::<Vec<_>>(), vec![wrist]);
        assert!(found[wrist].is_none());
        // Step 3 gave it to the waist marker: the wrist is left missing, and that is recorded.
        found[waist] = Some((contested[0].1, Ident::Joint));
        let mut anonymous = Vec::new();
        capture.return_uncontested_tracks(7, contested.clone(), &mut anonymous, &mut found, &mut decisions);
        assert!(found[wrist].is_none());
        assert_eq!((decisions.len(), decisions[0].kind, decisions[0].frame), (1, DecisionKind::TrackContestedByPartners, 7));
        assert!(decisions[0].reason.contains("LFWT explains it"), "{}", decisions[0].reason);
        // Nobody took it: it goes back to the wrist.
        found[waist] = None;
        let mut anonymous = vec![point_observation(carried(finger) + DVec3::new(0.0, 0.0, 50.0)), contested[0].1];
        capture.return_uncontested_tracks(7, contested, &mut anonymous, &mut found, &mut decisions);
        assert_eq!(found[wrist].map(|(o, ident)| (o.position, ident)), Some((on_waist, Ident::Tracked)));
        assert_eq!(anonymous.len(), 1);
        // A track one partner alone contradicts stands (a real finger marker slides).
        let mut found = everyone.clone();
        found[finger] = tracked_at(carried(finger) + DVec3::new(0.0, 0.0, 30.0));
        assert!(capture.contest_tracks_by_partners(&mut found).is_empty());

        // The waist marker's track 30 mm off, away from the other front waist marker (a hand
        // passing took it along), its own point free beside a point that fits nothing: it
        // moves to its own, and the old point is free.
        let mut found = everyone.clone();
        let away = (carried(waist) - carried(subject.marker_index("RFWT").unwrap())).normalize();
        let off = carried(waist) + 30.0 * away;
        found[waist] = tracked_at(off);
        let mut free = vec![point_observation(carried(waist) - 35.0 * away), point_observation(carried(waist))];
        decisions.clear();
        capture.move_tracks_to_free_points(3, &mut free, &mut found, &mut decisions);
        assert_eq!(found[waist].map(|(o, ident)| (o.position, ident)), Some((carried(waist), Ident::Tracked)));
        assert_eq!(free[1].position, off);
        assert_eq!((decisions.len(), decisions[0].kind), (1, DecisionKind::MovedByPartners));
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
