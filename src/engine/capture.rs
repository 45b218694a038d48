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
//!    tracked markers. Two tracks whose points their rigid partners say crossed are exchanged.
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

use glam::{DVec2, DVec3};

use crate::engine::assignment::assign;
use crate::engine::body_solids::{BodyConfig, BodyShape, PosedBody};
use crate::engine::camera::Camera;
use crate::engine::centroids::Centroids;
use crate::engine::fitting::{FitConfig, FitError, Fitter, Target};
use crate::engine::initial_pose::{initial_pose, MarkerPlacement};
use crate::engine::kinematics::{forward_kinematics_into, JointFrames};
use crate::engine::labels::Label;
use crate::engine::marker_pairs::Partner;
use crate::engine::skeleton::Pose;
use crate::engine::subject::{Subject, SubjectMarker};
use crate::engine::tracking::{Decision, FrameStats, IdentCounts};
use crate::engine::trajectories::{Ident, MarkerSample, Source};
use crate::engine::triangulation::{collect_support, reconstruct_free, solve_robust, FrameIndex, Point3, StereoRig, TriangulationConfig, ViewList};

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
    /// where the marker was, but at least `leftover_clearance_mm`. A fixed 25 / 32 / 40 mm gave
    /// karate 1200..5202 99.912 / 99.903 / 99.903% correct; with 2 ghosts, 0.6 px and 3%
    /// dropouts 99.721 / 99.723 / 99.711%; frames 0..1200, seed 2: 99.766 / 99.766 / 99.799%
    /// (a wrist marker's track into its fist).
    pub follow_clearance_mm: f64,
    /// A point near where the lost marker was may lie nearer other markers: a finger marker
    /// that moves off its calibrated place 30 mm from its wrist marker. Against 40 mm fixed:
    /// karate 1200..5202, seeds 1/2/3, 99.909/99.882/99.854% -> 99.910/99.890/99.906% correct,
    /// 2/6/8 -> 2/2/4 swaps; with 2 ghosts, 0.6 px and 3% dropouts 99.838% -> 99.849%, 2 -> 1
    /// swaps; frames 0..1200 seed 1 unchanged, seed 2 99.801% -> 99.770% (a wrist and a waist
    /// marker at the hip); the fast take unchanged. A ratio of 3: seed 3 99.854% / 7 swaps.
    pub follow_clearance_ratio: f64,
    /// Frames a lost marker may have gone unobserved for its track to follow a point off the
    /// skeleton, the search radius growing with each (a toe marker bound onto its sphere for a
    /// frame, with 2 ghosts, 0.6 px and 3% dropouts: 99.740% -> 99.838% correct at 1 frame; at 3,
    /// frames 0..1200 seed 2 went from 4 to 7 swaps).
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
    /// rigid partners' distances weigh against it, searched within three of these. Since the
    /// fit takes the lines of sight, 15 rather than 30 (karate 1200..5202: 99.625% -> 99.631%;
    /// with 2 ghosts, 0.6 px and 3% dropouts 99.403% -> 99.420%; 60: 99.620%, 99.390%).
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
    /// marker. Binding every point, 70-75% of bound rows were more than 20 mm from the truth
    /// (karate 1200..5202: 117 of 166; with 2 ghosts, 0.6 px and 3% dropouts 309 of 410). At 20 mm:
    /// 99.581% -> 99.617% correct (9 -> 10 swaps), with ghosts 99.356% -> 99.465% (8 -> 8),
    /// frames 0..1200 seeds 1/2/3 99.772/99.569/99.705% -> 99.791/99.697/99.707% (2/9/4 ->
    /// 2/3/4 swaps), the fast take 99.993% -> 100.000%. At 16, 25, 30 mm, or withdrawing every
    /// point off its sphere (0 mm): 99.592/99.611/99.595/99.589% and 99.450/99.405/99.372/99.450%;
    /// keeping such points unbound: 99.655% and 99.604%, but 12 and 18 swaps, 99.671% on 0..1200.
    pub bind_max_mm: f64,
    /// A rigid marker missing for one frame is put where its track's acceleration takes it when
    /// that is within this of where the skeleton carries it, mm (else where the skeleton carries
    /// it). A toe at karate speed moves 40 mm a frame, and the fitted foot put single-frame gaps
    /// 20-67 mm off (karate 1200..5202 with 2 ghosts, 0.6 px and 3% dropouts: 99.465% -> 99.487%,
    /// 8 swaps; without the ghosts 99.617% -> 99.636%, 10 -> 11 swaps; frames 0..1200 seeds
    /// 1/2/3 99.791/99.697/99.707% -> 99.793/99.701/99.722%; 60 mm: 99.485% and 99.631%).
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
    /// extrapolation would repeat every frame: on the real karate take the whole body ran off at
    /// 4 m/s and took every marker's identity with it.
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
    /// points steps 1-3 left over (`Capture::continue_tracks`). In 3-D input, karate 1200..5202
    /// as unlabeled points with 10% gaps, two draws of the gaps, 98.27% -> 98.96% and 97.56% ->
    /// 99.80% of present points relabeled (a slipping toe marker the model no longer places is
    /// kept by its track). In 2-D step 2 a marker missed was often hidden behind, or merged
    /// with, a neighbour whose centroids its extrapolation would take (karate 0..1200, three
    /// noise seeds: 99.35/99.10/99.17% -> 98.06/97.77/99.06% correct).
    pub track_gap_frames: usize,
}

impl Default for CaptureConfig {
    fn default() -> Self {
        Self {
            triangulation: TriangulationConfig::default(),
            body: BodyConfig::default(),
            // Fast limbs move the warm start far from the answer; 12 iterations left fits 5-10 mm short
            // in a karate kick, 60 converge (most frames still take 3-5).
            // The template's joint limits soft for 30° past them. Held to the table's ranges, the
            // real karate take's fits stall on their bounds (its wrists, elbows and ankles fitted up
            // to 100° past) and lose the subject (frames 0..1200, seed 1: 83% correct, 93% with
            // the soft zone); with no limits at all, turns the markers leave free wander into
            // postures that mislabel gaps (3-D input of the fast take: 99.80% against 99.97%).
            fit: FitConfig {
                max_iterations: 60,
                posture_prior_mm_per_rad: 10.0,
                limit_margin_rad: crate::engine::fitting::SOFT_LIMIT_MARGIN_RAD,
                soft_limit_mm_per_rad: crate::engine::fitting::SOFT_LIMIT_MM_PER_RAD,
                // Real markers on soft tissue leave residuals of 10-30 mm, where Gauss-Newton
                // converges only linearly: at the default 1e-6 a karate frame took 13 iterations
                // per fit and one fit in fifteen ran to the cap. A last 0.1% of cost is a few
                // hundredths of a millimetre; karate 1200..5202 runs 3x faster (and 87.7% -> 89.4%
                // correct).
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
    Kinematics(#[from] crate::engine::kinematics::KinematicsError),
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
        if self.view_count >= 3 { Source::Trinocular } else { Source::Binocular }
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
    fn tracked_prediction(&self, config: &CaptureConfig, frame_index: usize, just_started: bool, gap_frames: usize) -> Option<(DVec3, f64)> {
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
    last_decided: std::collections::HashMap<(String, String), usize>,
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
        let observations: Vec<Observation> =
            points.iter().map(Observation::of).collect();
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
                return Err(CaptureError::JointMismatch { marker: label.marker.clone(), label_joint: label.joint.clone(), model_joint: model_joint.clone() });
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
                    if d <= gate { d + if o.view_count < 3 { 10.0 } else { 0.0 } } else { f64::INFINITY }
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
                    kind: "label_not_found".into(),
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
        let mut anonymous: Vec<Observation> =
            rest.iter().map(Observation::of).collect();
        anonymous.extend(contested_tracks.iter().map(|&(_, o)| o));
        self.move_tracks_to_free_points(frame, &mut anonymous, &mut found, &mut decisions);
        // Rigid partners first, the joint's model after, then partners again for what that
        // placed: a limb whose markers all lost their tracks at once (a foot landing) is found
        // by its markers' distances to each other before the loose model hands one of them a
        // neighbour's point (karate 1200..5202: 98.42% -> 98.47% correct, 13 -> 11 swaps; the
        // gym subject on the fast take, seed 4: 99.40% / 2 swaps -> 99.62% / 0).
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
        // Partners, joint, partners, as in `push_frame` (karate 1200..5202 as 3-D points: 97.2%
        // -> 98.9% of present points relabeled, 247 -> 92 swaps).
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
            forward_kinematics_into(&self.subject.skeleton, predicted, &mut self.predicted_frames).expect("a pose of the subject's skeleton");
            self.shape.pose(&self.predicted_frames, &mut self.body);
        }
    }

    /// A warm-started fit that lands far from the markers has fallen into the wrong basin (a
    /// leg turned the wrong way about its bone, frame after frame): start again from the posture
    /// the observed markers give segment by segment (§4.3's automatic initialisation), fitted
    /// cold. Returns it when it explains the same targets better than `warm`.
    fn restart(&mut self, samples: &[Option<MarkerSample>], warm: &crate::engine::fitting::FitReport) -> Option<Pose> {
        let skeleton = &self.subject.skeleton;
        let seen: Vec<Option<DVec3>> =
            samples.iter().enumerate().map(|(m, s)| s.filter(|s| s.source != Source::Bound && !self.detached[m]).map(|s| s.position)).collect();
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
        if self.cameras.is_empty() { self.config.track_gap_frames } else { 0 }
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

    /// Step 2 in 2-D: each marker tracked in f−1 and f−2 is looked for in the cameras that pass
    /// the visibility and occlusion checks, and triangulated. Claims its centroids. Returns the points.
    fn track_in_views(&mut self, found: &mut [Option<(Observation, Ident)>]) -> Vec<Point3> {
        let n = self.subject.markers.len();
        // (pixel distance / gate, marker, camera, centroid) of every centroid near a projection.
        let mut claims: Vec<(f64, u32, u16, u32)> = Vec::new();
        let mut radii = vec![0.0; n];
        let mut centres = vec![DVec3::ZERO; n];
        for m in 0..n {
            let Some((at, radius)) = self.history[m].tracked_prediction(&self.config, self.frames_seen, self.frames_seen == 1, self.step2_gap_frames()) else { continue };
            radii[m] = radius;
            centres[m] = at;
            let segment = self.subject.markers[m].segment_joint;
            for (c, camera) in self.cameras.iter().enumerate() {
                let eye = camera.centre();
                if !self.shape.sees(m, at, segment, &self.predicted_frames, &self.body, eye) {
                    continue;
                }
                let depth = camera.camera_from_world(at).z;
                let Some(px) = camera.project_undistorted(at) else { continue };
                if depth <= 0.0 {
                    continue;
                }
                let gate = (radius * camera.intrinsics.x_axis.x / depth).max(self.config.min_gate_px);
                self.index.for_each_near(c, px, gate * self.config.ambiguity_ratio, |i, d| {
                    claims.push((d / gate, m as u32, c as u16, i as u32));
                });
            }
        }
        // Per (marker, camera) the nearest centroid, and per centroid the nearest marker, each
        // only when clearly nearer than the runner-up.
        let n_cam = self.cameras.len();
        let candidates: Vec<(f64, usize, usize)> =
            claims.iter().map(|&(d, m, c, i)| (d, m as usize * n_cam + c as usize, i as usize)).collect();
        let mut views: Vec<ViewList> = vec![ViewList::default(); n];
        for (_, row, i) in self.mutual_choices(&candidates, n * n_cam, self.undistorted.len()) {
            views[row / n_cam].push(row % n_cam, i);
        }
        let (mut points, mut point_markers) = (Vec::new(), Vec::new());
        for m in 0..n {
            if views[m].len() < 2 {
                continue;
            }
            views[m].sort_by_camera();
            let mut v = views[m];
            let Some(point) = solve_robust(self.cameras, &self.undistorted, &mut v, &self.config.triangulation) else { continue };
            if (point.position - centres[m]).length() > radii[m] {
                continue;
            }
            if point.views.as_slice().iter().any(|&(_, i)| self.index.is_claimed(i as usize)) {
                continue;
            }
            self.index.claim_views(&point.views);
            found[m] = Some((Observation::of(&point), Ident::Tracked));
            points.push(point);
            point_markers.push(m);
        }
        // A centroid where a tracked point reprojects is that marker's image whether or not the
        // check chose the camera: the point takes it, as a free reconstruction would (after every
        // tracked point has claimed its chosen views, so that none takes another's). Left
        // unclaimed, these views made a second, anonymous point at the marker's place that step 3
        // could hand to another marker (karate 1200..5202: 99.642% -> 99.734% correct, 5 -> 4
        // swaps; with 2 ghosts, 0.6 px and 3% dropouts 99.570% -> 99.657%, 5 -> 1 swaps; frames
        // 0..1200, seeds 1/2: 99.791/99.705% -> 99.807/99.774%, 2/2 -> 3/3 swaps).
        for (point, &m) in points.iter_mut().zip(&point_markers) {
            let mut views = point.views;
            collect_support(self.cameras, &self.index, point.position, &mut views, &self.config.triangulation);
            if views.len() == point.views.len() {
                continue;
            }
            let Some(extended) = solve_robust(self.cameras, &self.undistorted, &mut views, &self.config.triangulation) else { continue };
            if extended.views.len() <= point.views.len() || (extended.position - centres[m]).length() > radii[m] {
                continue;
            }
            self.index.claim_views(&extended.views);
            found[m] = Some((Observation::of(&extended), Ident::Tracked));
            *point = extended;
        }
        points
    }

    /// In 2-D input, after steps 1-3: a marker in a gap of up to `track_gap_frames` frames
    /// takes the point nothing else explained near where its track's constant velocity carries
    /// it (mutual choice as in tracking), unless another missing marker's model places that
    /// point better; a binocular one is recorded as a binocular match. Tracking itself does not
    /// span gaps in 2-D (the extrapolation takes a hidden marker's neighbour's centroids:
    /// karate 0..1200 99.35% -> 98.06% correct), but a point left over after identification is
    /// the marker whose track it continues: a toe marker that slid 60 mm on the foot is found by
    /// nothing else. Karate 1200..5202: 98.47% -> 99.04% correct, 11 -> 10 swaps (its right toe
    /// 745 -> 192 wrong rows); with 2 ghosts, 0.6 px and 3% dropouts 98.13% -> 98.73%, 13 -> 11
    /// swaps; frames 0..1200 99.35% -> 99.46% on seed 1, 99.10/99.16% -> 99.21/99.25% on seeds
    /// 2/3 (trinocular points only: 98.95%, 98.66%, 99.43%).
    fn continue_tracks(&self, frame: usize, anonymous: &mut Vec<Observation>, found: &mut [Option<(Observation, Ident)>], decisions: &mut Vec<Decision>) {
        let in_gap = |m: usize| found[m].is_none() && !self.history[m].observed[0];
        let choices = self.track_choices(anonymous, false, self.config.track_gap_frames, in_gap);
        let mut used = vec![false; anonymous.len()];
        for TrackChoice { marker: m, point: k, distance_mm, radius_mm } in choices {
            let o = anonymous[k];
            let own = self.model_cost(m, o.position);
            if (0..found.len()).any(|j| j != m && found[j].is_none() && self.model_cost(j, o.position) < own) {
                continue;
            }
            if o.view_count < 3 {
                decisions.push(Decision {
                    frame,
                    marker: self.subject.markers[m].name.clone(),
                    kind: "binocular_match".into(),
                    reason: format!("binocular point {distance_mm:.1} mm from where the marker's track leads across its gap: accepted by the track"),
                    doubt: (distance_mm / radius_mm * 0.8).clamp(0.0, 0.8),
                });
            }
            found[m] = Some((o, Ident::Tracked));
            used[k] = true;
        }
        remove_used(anonymous, &used);
    }

    /// Step 3 in 3-D input, last: every point of the input is some marker's, so a point still
    /// unexplained is the one missing marker within `elimination_reach_mm` of it, when that
    /// marker has no other such point (around where its track ended when that was at most
    /// `track_gap_frames` frames ago, else where the predicted skeleton carries it). This finds
    /// what neither the track nor any model can: a toe marker knocked off the foot onto the
    /// floor, a wrist marker that moved past its finger marker while hidden. Karate 1200..5202
    /// as 3-D points with 10% gaps, two draws: 99.75% -> 99.98% and 99.84% -> 99.97% of present
    /// points relabeled, 22 -> 5 and 12 -> 5 swaps. Not in 2-D input, where points left over
    /// include ghosts (there: karate 1200..5202 99.03% -> 99.01%, with 2 ghosts 98.73% -> 98.62%).
    fn identify_by_elimination(&self, frame: usize, anonymous: &mut Vec<Observation>, found: &mut [Option<(Observation, Ident)>], decisions: &mut Vec<Decision>) {
        let reach = self.config.elimination_reach_mm;
        let missing: Vec<usize> = (0..found.len()).filter(|&m| found[m].is_none()).collect();
        let centres: Vec<DVec3> = missing
            .iter()
            .map(|&m| match self.history[m].last_track {
                Some(t) if t.reaches(self.frames_seen, self.config.track_gap_frames) => t.position,
                _ => self.model_position(m, &self.predicted_frames),
            })
            .collect();
        let within = |i: usize, p: DVec3| (p - centres[i]).length() <= reach;
        let mut used = vec![false; anonymous.len()];
        for (i, &m) in missing.iter().enumerate() {
            let mut points = (0..anonymous.len()).filter(|&k| within(i, anonymous[k].position));
            let (Some(k), None) = (points.next(), points.next()) else { continue };
            if (0..missing.len()).any(|j| j != i && within(j, anonymous[k].position)) {
                continue;
            }
            found[m] = Some((anonymous[k], Ident::Joint));
            used[k] = true;
            decisions.push(Decision {
                frame,
                marker: self.subject.markers[m].name.clone(),
                kind: "identified_by_elimination".into(),
                reason: format!(
                    "the only point left within {reach:.0} mm of the marker ({:.0} mm away), and no other missing marker near it",
                    (anonymous[k].position - centres[i]).length()
                ),
                doubt: 0.3,
            });
        }
        remove_used(anonymous, &used);
    }

    /// The points of `anonymous` that markers with a track (those `include` admits, see
    /// [`MarkerHistory::tracked_prediction`] for `just_started` and `gap_frames`) take: each
    /// marker the nearest point in its neighbourhood and each point the nearest marker, when
    /// clearly so ([`Self::mutual_choices`]).
    fn track_choices(&self, anonymous: &[Observation], just_started: bool, gap_frames: usize, include: impl Fn(usize) -> bool) -> Vec<TrackChoice> {
        let mut candidates: Vec<(f64, usize, usize)> = Vec::new();
        let mut radii = vec![0.0; self.history.len()];
        for (m, h) in self.history.iter().enumerate() {
            if !include(m) {
                continue;
            }
            let Some((at, radius)) = h.tracked_prediction(&self.config, self.frames_seen, just_started, gap_frames) else { continue };
            radii[m] = radius;
            for (k, o) in anonymous.iter().enumerate() {
                let d = (o.position - at).length();
                if d <= radius * self.config.ambiguity_ratio {
                    candidates.push((d / radius, m, k));
                }
            }
        }
        self.mutual_choices(&candidates, self.history.len(), anonymous.len())
            .into_iter()
            .map(|(scaled, m, k)| TrackChoice { marker: m, point: k, distance_mm: scaled * radii[m], radius_mm: radii[m] })
            .collect()
    }

    /// From (cost, row, column) candidates, those whose row and column are each other's clear
    /// best (cost ≤ 1).
    fn mutual_choices(&self, candidates: &[(f64, usize, usize)], rows: usize, cols: usize) -> Vec<(f64, usize, usize)> {
        let mut best_row: Vec<[f64; 2]> = vec![[f64::INFINITY; 2]; rows];
        let mut best_col: Vec<[f64; 2]> = vec![[f64::INFINITY; 2]; cols];
        for &(d, r, c) in candidates {
            keep_two(&mut best_row[r], d);
            keep_two(&mut best_col[c], d);
        }
        let ratio = self.config.ambiguity_ratio;
        candidates
            .iter()
            .filter(|&&(d, r, c)| {
                d <= 1.0 && best_row[r][0] == d && best_col[c][0] == d && best_row[r][1] > d * ratio && best_col[c][1] > d * ratio
            })
            .copied()
            .collect()
    }

    /// Step 3: missing markers ↔ anonymous points by the skeleton (Hungarian on the distance to
    /// the model position). With `check_views`, a chosen 2-D point's views undergo the visibility
    /// and occlusion checks and the point is re-solved from those that pass. Identified points
    /// leave `anonymous`; the points of an assignment left contested are added to `contested`.
    fn identify_by_joint(
        &mut self,
        frame: usize,
        anonymous: &mut Vec<Observation>,
        found: &mut [Option<(Observation, Ident)>],
        decisions: &mut Vec<Decision>,
        contested: &mut Vec<DVec3>,
        check_views: bool,
    ) {
        let missing: Vec<usize> = (0..found.len()).filter(|&m| found[m].is_none()).collect();
        if missing.is_empty() || anonymous.is_empty() {
            return;
        }
        let cols = anonymous.len();
        let mut cost = vec![f64::INFINITY; missing.len() * cols];
        for (r, &m) in missing.iter().enumerate() {
            for (c, o) in anonymous.iter().enumerate() {
                let d = self.model_cost(m, o.position);
                // Binocular points only when nothing trinocular explains the marker (step 1).
                cost[r * cols + c] = d + if o.view_count < 3 { 5.0 } else { 0.0 };
            }
        }
        let chosen = assign(missing.len(), cols, &cost);
        let ratio = self.config.ambiguity_ratio;
        let mut used = vec![false; cols];
        for (r, c) in chosen.into_iter().enumerate() {
            let Some(c) = c else { continue };
            let m = missing[r];
            let d = cost[r * cols + c];
            // A rival: another point for this marker, or another missing marker for this point,
            // nearly as good.
            let margin = d * ratio + 3.0;
            let rival_point = (0..cols).any(|c2| c2 != c && cost[r * cols + c2] < margin);
            let rival_marker = (0..missing.len()).any(|r2| r2 != r && cost[r2 * cols + c] < margin);
            let name = &self.subject.markers[m].name;
            if rival_point || rival_marker {
                contested.push(anonymous[c].position);
                contested.extend((0..cols).filter(|&c2| c2 != c && cost[r * cols + c2] < margin).map(|c2| anonymous[c2].position));
                decisions.push(Decision {
                    frame,
                    marker: name.clone(),
                    kind: "contested_identity".into(),
                    reason: format!(
                        "{} explains it almost as well ({:.1} mm from the skeleton's position); left to the skeleton",
                        if rival_point { "another point" } else { "another marker" },
                        d
                    ),
                    doubt: 0.6,
                });
                continue;
            }
            let mut o = anonymous[c];
            if check_views {
                let Some(checked) = self.checked_views(m, &o) else {
                    decisions.push(Decision {
                        frame,
                        marker: name.clone(),
                        kind: "rejected_views".into(),
                        reason: "the point's views fail the visibility or occlusion check for this marker".into(),
                        doubt: 0.3,
                    });
                    continue;
                };
                o = checked;
                if !self.fits_model(m, o.position) {
                    continue;
                }
            }
            if o.view_count < 3 {
                let gate = self.model_gate(m);
                decisions.push(Decision {
                    frame,
                    marker: name.clone(),
                    kind: "binocular_match".into(),
                    reason: format!("binocular point {:.1} mm from where the skeleton carries the marker: accepted by the skeleton", d - 5.0),
                    doubt: ((d - 5.0) / gate).clamp(0.0, 1.0) * 0.8,
                });
            }
            used[c] = true;
            found[m] = Some((o, Ident::Joint));
        }
        remove_used(anonymous, &used);
    }

    /// Step 3, by rigid partners (beyond the paper): first, a point step 3 gave a marker is
    /// taken back when it breaks most of the distances to the marker's partners placed this
    /// frame ([`Subject::partners`]); then each marker still missing takes the point (binocular
    /// ones too) that keeps its distance to at least `partner_min_anchors` placed partners
    /// (within 3 standard deviations plus `partner_margin_mm`), within `partner_gate_mm` of
    /// where the predicted skeleton carries it, when that point is the only one that does with
    /// every tolerance `partner_doubt_mm` wider and no other missing marker claims it so.
    /// Repeated while markers are found (each found one anchors its partners); when none is,
    /// three missing markers that are partners of each other may be found together
    /// ([`Self::rigid_triangle`]). The skeleton's model of a segment is looser than the markers
    /// on it: a real toe sits 20-40 mm off a one-axis ankle's sphere, while its distances to the
    /// heel and the fifth metatarsal hold within a few mm. Binocular points: karate 1200..5202
    /// 97.91% -> 98.42% correct (trinocular only: 98.26% with 3 anchors asked of them).
    fn identify_by_partners(
        &self,
        frame: usize,
        anonymous: &mut Vec<Observation>,
        found: &mut [Option<(Observation, Ident)>],
        decisions: &mut Vec<Decision>,
        check_views: bool,
    ) {
        let subject = self.subject;
        let partners = &subject.partners;
        let (margin, doubt, min_anchors) = (self.config.partner_margin_mm, self.config.partner_doubt_mm, self.config.partner_min_anchors);
        for m in 0..found.len() {
            let Some((o, Ident::Joint)) = found[m] else { continue };
            let placed = |k: usize| found[k].filter(|_| k != m).map(|(o, _)| o.position);
            let verdict = partners.verdict(m, o.position, placed, margin + doubt);
            if verdict.anchors >= min_anchors && 2 * verdict.misfits > verdict.anchors {
                found[m] = None;
                anonymous.push(o);
                decisions.push(Decision {
                    frame,
                    marker: subject.markers[m].name.clone(),
                    kind: "rejected_by_partners".into(),
                    reason: format!("the point breaks {} of the {} distances to its rigid partners: identity withdrawn", verdict.misfits, verdict.anchors),
                    doubt: 0.5,
                });
            }
        }
        loop {
            let mut choices: Vec<(usize, usize)> = Vec::new();
            let mut loose_claims = vec![0usize; anonymous.len()];
            for m in 0..found.len() {
                if found[m].is_some() {
                    continue;
                }
                let placed = |k: usize| found[k].map(|(o, _)| o.position);
                if partners.of(m).iter().filter(|p| found[p.marker].is_some()).count() < min_anchors {
                    continue;
                }
                let at = self.model_position(m, &self.predicted_frames);
                let (mut tight, mut loose) = (Vec::new(), 0usize);
                for (c, o) in anonymous.iter().enumerate() {
                    if (o.position - at).length() > self.config.partner_gate_mm {
                        continue;
                    }
                    let verdict = partners.verdict(m, o.position, placed, margin);
                    if verdict.worst_mm <= margin + doubt {
                        loose += 1;
                        loose_claims[c] += 1;
                        if verdict.misfits == 0 {
                            tight.push(c);
                        }
                    }
                }
                if let (&[c], 1) = (&tight[..], loose) {
                    choices.push((m, c));
                }
            }
            let mut used = vec![false; anonymous.len()];
            for &(m, c) in &choices {
                if loose_claims[c] > 1 {
                    continue;
                }
                let o = self.partner_checked_views(m, anonymous[c], found, check_views);
                used[c] = true;
                found[m] = Some((o, Ident::Joint));
            }
            if !used.contains(&true) {
                let Some(triangle) = self.rigid_triangle(anonymous, found) else { break };
                for (m, c) in triangle {
                    let o = self.partner_checked_views(m, anonymous[c], found, check_views);
                    used[c] = true;
                    found[m] = Some((o, Ident::Joint));
                }
            }
            remove_used(anonymous, &used);
        }
    }

    /// Sum of the excesses of point p over marker m's partner distances, against the partners
    /// placed in `found` other than `skip`, and how many partners that was.
    fn partner_excess(&self, m: usize, p: DVec3, found: &[Option<(Observation, Ident)>], skip: [usize; 2]) -> (usize, f64) {
        let (mut anchors, mut total) = (0, 0.0);
        for partner in self.subject.partners.of(m) {
            if skip.contains(&partner.marker) {
                continue;
            }
            let Some((o, _)) = found[partner.marker] else { continue };
            anchors += 1;
            total += partner.excess(o.position, p, self.config.partner_margin_mm);
        }
        (anchors, total)
    }

    /// Step 2's check (beyond the paper): two tracked markers whose points lie within
    /// `swap_radius_mm` of each other exchange them when their partners placed this frame say
    /// so, the excesses over the partner distances summing over `swap_min_excess_mm` as tracked
    /// and under a `swap_gain`-th of that exchanged. Tracks of neighbouring markers that crossed
    /// while one was in a gap (a wrist and a finger marker within 20 mm of each other) otherwise
    /// keep the crossed identities for hundreds of frames (karate 1200..5202 as 3-D points:
    /// 98.96% -> 99.75% of present points relabeled, 92 -> 22 swaps; 2-D input unchanged).
    fn swap_tracked_by_partners(&self, frame: usize, found: &mut [Option<(Observation, Ident)>], decisions: &mut Vec<Decision>) {
        let n = found.len();
        for a in 0..n {
            for b in a + 1..n {
                let (Some((oa, Ident::Tracked)), Some((ob, Ident::Tracked))) = (found[a], found[b]) else { continue };
                if (oa.position - ob.position).length() > self.config.swap_radius_mm {
                    continue;
                }
                let skip = [a, b];
                let (na, ea) = self.partner_excess(a, oa.position, found, skip);
                let (nb, eb) = self.partner_excess(b, ob.position, found, skip);
                if na == 0 || nb == 0 {
                    continue;
                }
                let (_, sa) = self.partner_excess(a, ob.position, found, skip);
                let (_, sb) = self.partner_excess(b, oa.position, found, skip);
                let (current, swapped) = (ea + eb, sa + sb);
                if current > self.config.swap_min_excess_mm && swapped * self.config.swap_gain < current {
                    found[a] = Some((ob, Ident::Tracked));
                    found[b] = Some((oa, Ident::Tracked));
                    decisions.push(Decision {
                        frame,
                        marker: self.subject.markers[a].name.clone(),
                        kind: "swapped_by_partners".into(),
                        reason: format!("tracks of {} and {} exchanged: partner distances off by {current:.0} mm, {swapped:.0} mm exchanged", self.subject.markers[a].name, self.subject.markers[b].name),
                        doubt: 0.5,
                    });
                }
            }
        }
    }

    /// Step 2's third check (beyond the paper), once the untracked points are reconstructed: a
    /// tracked marker whose point breaks its placed partners' distances by over
    /// `swap_min_excess_mm` in all takes instead the free point within `max_search_radius_mm`
    /// of it that breaks them least, when that is under a `swap_gain`-th as much; its old point
    /// becomes free for step 3. A hand brushing the waist merges their images; as it leaves, the
    /// waist marker's track follows the hand for a few frames onto the wrist marker's point,
    /// 25 mm off its pelvis partners' distance, while its own point is free (often binocular
    /// in those frames). Karate 1200..5202, seeds 1/2/3: 99.911/99.894/99.907% ->
    /// 99.913/99.898/99.907% correct, 1/1/3 -> 0/1/3 swaps; with 2 ghosts, 0.6 px and 3%
    /// dropouts 99.850% -> 99.857%, 0 swaps both; frames 0..1200 and the fast take unchanged
    /// (each of the 18 moves on these karate takes lands on the marker's true point).
    fn move_tracks_to_free_points(&self, frame: usize, anonymous: &mut [Observation], found: &mut [Option<(Observation, Ident)>], decisions: &mut Vec<Decision>) {
        let reach = self.config.max_search_radius_mm;
        for a in 0..found.len() {
            let Some((oa, Ident::Tracked)) = found[a] else { continue };
            if self.detached[a] {
                continue;
            }
            let (na, ea) = self.partner_excess(a, oa.position, found, [a, a]);
            if na < 2 || ea <= self.config.swap_min_excess_mm {
                continue;
            }
            let mut best: Option<(f64, usize)> = None;
            for (k, q) in anonymous.iter().enumerate() {
                if (q.position - oa.position).length() > reach {
                    continue;
                }
                let (_, eq) = self.partner_excess(a, q.position, found, [a, a]);
                if eq * self.config.swap_gain < ea && best.is_none_or(|(b, _)| eq < b) {
                    best = Some((eq, k));
                }
            }
            let Some((eq, k)) = best else { continue };
            found[a] = Some((anonymous[k], Ident::Tracked));
            anonymous[k] = oa;
            decisions.push(Decision {
                frame,
                marker: self.subject.markers[a].name.clone(),
                kind: "moved_by_partners".into(),
                reason: format!("partner distances off by {ea:.0} mm at the tracked point, {eq:.0} mm at a free one"),
                doubt: 0.5,
            });
        }
    }

    /// Step 2's second check (beyond the paper): a tracked point that breaks most of its
    /// marker's distances to at least `contest_min_anchors` partners placed this frame, each by
    /// more than `contest_excess_mm`, is withdrawn and offered to step 3 with the untracked
    /// points. Returns the withdrawn (marker, point) pairs for
    /// [`Self::return_uncontested_tracks`]. Where a fast hand's track overshoots, its
    /// extrapolation lands on the neighbouring marker's point, which the tracking then takes:
    /// on the real karate take a wrist marker moving 35 mm a frame took its finger marker's
    /// point, 50 mm off its forearm partner's distance, while the finger marker lost its track
    /// and the wrist's own point went to nobody. There the data themselves break the wrist's
    /// distances by 21 mm a frame before (the CMU marker moves 20 mm towards the finger), so
    /// the wrist's track is withdrawn then and restarts instead of overshooting. Karate
    /// 1200..5202, seeds 1/2/3: 99.910/99.890/99.906% -> 99.911/99.894/99.907% correct,
    /// 2/2/4 -> 1/1/3 swaps; with 2 ghosts, 0.6 px and 3% dropouts 99.849% -> 99.850%, 1 -> 0
    /// swaps; frames 0..1200 and the fast take unchanged. At 15 mm instead of 20: 99.80% on
    /// seeds 1 and 2 (real wrist and foot markers that far off their partners lose good
    /// points); at 25 mm the wrist keeps its track and the swap.
    fn contest_tracks_by_partners(&self, found: &mut [Option<(Observation, Ident)>]) -> Vec<(usize, Observation)> {
        let mut contested = Vec::new();
        for m in 0..found.len() {
            let Some((o, Ident::Tracked)) = found[m] else { continue };
            if self.detached[m] {
                continue;
            }
            let placed = |k: usize| found[k].filter(|_| k != m).map(|(o, _)| o.position);
            let verdict = self.subject.partners.verdict(m, o.position, placed, self.config.contest_excess_mm);
            if verdict.anchors >= self.config.contest_min_anchors && 2 * verdict.misfits > verdict.anchors {
                contested.push((m, o));
            }
        }
        for &(m, _) in &contested {
            found[m] = None;
        }
        contested
    }

    /// After step 3: a point [`Self::contest_tracks_by_partners`] withdrew that no other marker
    /// took goes back to its track's marker when that marker is still missing: a real marker
    /// that slid off its partners' distances is still the only one there (a fifth metatarsal
    /// marker 20 mm off its foot in a kick; withdrawn for good, it was predicted 47 mm off, the
    /// foot's fit was lost the next frame and its heel took the ankle's point: with 2 ghosts,
    /// 0.6 px and 3% dropouts, 1 swap without the return, 0 with it). A marker left without a
    /// point while its old one went elsewhere is recorded as a decision.
    fn return_uncontested_tracks(
        &self,
        frame: usize,
        contested: Vec<(usize, Observation)>,
        anonymous: &mut Vec<Observation>,
        found: &mut [Option<(Observation, Ident)>],
        decisions: &mut Vec<Decision>,
    ) {
        for (m, o) in contested {
            if found[m].is_some() {
                continue;
            }
            if let Some(k) = anonymous.iter().position(|a| a.position == o.position) {
                anonymous.remove(k);
                found[m] = Some((o, Ident::Tracked));
                continue;
            }
            let taken_by = found.iter().position(|f| f.is_some_and(|(f, _)| f.position == o.position));
            decisions.push(Decision {
                frame,
                marker: self.subject.markers[m].name.clone(),
                kind: "track_contested_by_partners".into(),
                reason: match taken_by {
                    Some(k) => format!("its tracked point breaks its rigid partners' distances; {} explains it", self.subject.markers[k].name),
                    None => "its tracked point breaks its rigid partners' distances".into(),
                },
                doubt: 0.5,
            });
        }
    }

    /// The point partners chose for marker m, re-solved from the views the body lets see it
    /// when those still keep its partners' distances. When they leave too few, or move the
    /// point off its partners, the partners' word stands: the visibility check judges a normal
    /// the skeleton carries, which a wrist's pronation turns (karate 1200..5202: 97.03% ->
    /// 97.25% correct; frames 0..1200 98.29% -> 98.73%).
    fn partner_checked_views(&self, m: usize, o: Observation, found: &[Option<(Observation, Ident)>], check_views: bool) -> Observation {
        if !check_views {
            return o;
        }
        let placed = |k: usize| found[k].map(|(o, _)| o.position);
        match self.checked_views(m, &o) {
            Some(checked) if self.subject.partners.verdict(m, checked.position, placed, self.config.partner_margin_mm).misfits == 0 => checked,
            _ => o,
        }
    }

    /// Three missing markers, partners of each other, found together: the only three
    /// trinocular points, each within `partner_gate_mm` of where the predicted skeleton carries
    /// its marker, that keep all three distances (tightly, and no other three loosely). Starts
    /// a cluster the skeleton lost whole (a foot after a fast kick), whose markers have no placed
    /// partner to be found by.
    fn rigid_triangle(&self, anonymous: &[Observation], found: &[Option<(Observation, Ident)>]) -> Option<[(usize, usize); 3]> {
        let partners = &self.subject.partners;
        let (margin, doubt) = (self.config.partner_margin_mm, self.config.partner_doubt_mm);
        // Each marker's trinocular points within the partner gate, computed once when first asked.
        let near_cache: Vec<std::cell::OnceCell<Vec<usize>>> = (0..found.len()).map(|_| std::cell::OnceCell::new()).collect();
        let near = |m: usize| -> &[usize] {
            near_cache[m].get_or_init(|| {
                let at = self.model_position(m, &self.predicted_frames);
                (0..anonymous.len())
                    .filter(|&c| anonymous[c].view_count >= 3 && (anonymous[c].position - at).length() <= self.config.partner_gate_mm)
                    .collect()
            })
        };
        let between = |a: usize, b: usize| partners.of(a).iter().find(|p| p.marker == b).copied();
        for m in 0..found.len() {
            if found[m].is_some() {
                continue;
            }
            let missing: Vec<Partner> = partners.of(m).iter().filter(|p| p.marker > m && found[p.marker].is_none()).copied().collect();
            if missing.len() < 2 {
                continue;
            }
            let near_m = near(m);
            if near_m.is_empty() {
                continue;
            }
            for (i, pa) in missing.iter().enumerate() {
                for pb in &missing[i + 1..] {
                    let Some(ab) = between(pa.marker, pb.marker) else { continue };
                    let (near_a, near_b) = (near(pa.marker), near(pb.marker));
                    let (mut tight, mut loose) = (Vec::new(), 0usize);
                    for &c0 in near_m {
                        let p0 = anonymous[c0].position;
                        for &c1 in near_a.iter().filter(|&&c| c != c0) {
                            let p1 = anonymous[c1].position;
                            if pa.excess(p1, p0, margin + doubt) > 0.0 {
                                continue;
                            }
                            for &c2 in near_b.iter().filter(|&&c| c != c0 && c != c1) {
                                let p2 = anonymous[c2].position;
                                if pb.excess(p2, p0, margin + doubt) > 0.0 || ab.excess(p2, p1, margin + doubt) > 0.0 {
                                    continue;
                                }
                                loose += 1;
                                if pa.excess(p1, p0, margin) == 0.0 && pb.excess(p2, p0, margin) == 0.0 && ab.excess(p2, p1, margin) == 0.0 {
                                    tight.push([(m, c0), (pa.marker, c1), (pb.marker, c2)]);
                                }
                            }
                        }
                    }
                    if let (&[triangle], 1) = (&tight[..], loose) {
                        return Some(triangle);
                    }
                }
            }
        }
        None
    }

    /// Trial identifications for markers still missing: trinocular points nothing explained,
    /// assigned (Hungarian) by distance to the model positions within the wide recovery gate. The
    /// fit decides which to keep. Points step 3 left contested (`contested`: a rival explained
    /// them almost as well) are not tried: the recovery's wide gate handed them to a third marker
    /// (a wrist's point to the hip marker beside it), karate 1200..5202: 11 -> 5 swaps, 99.636%
    /// -> 99.642% correct; with 2 ghosts, 0.6 px and 3% dropouts 8 -> 5 swaps, 99.555% -> 99.570%.
    fn recovery_trials(&self, anonymous: &[Observation], found: &[Option<(Observation, Ident)>], contested: &[DVec3]) -> Vec<(usize, Observation)> {
        let missing: Vec<usize> = (0..found.len()).filter(|&m| found[m].is_none() && self.rigid[m]).collect();
        let candidates: Vec<&Observation> = anonymous.iter().filter(|o| o.view_count >= 3 && !contested.contains(&o.position)).collect();
        if missing.is_empty() || candidates.is_empty() {
            return Vec::new();
        }
        let cols = candidates.len();
        let mut cost = vec![f64::INFINITY; missing.len() * cols];
        for (r, &m) in missing.iter().enumerate() {
            let at = self.model_position(m, &self.predicted_frames);
            for (c, o) in candidates.iter().enumerate() {
                let d = (o.position - at).length();
                if d <= self.config.recovery_gate_mm {
                    cost[r * cols + c] = d;
                }
            }
        }
        assign(missing.len(), cols, &cost)
            .into_iter()
            .enumerate()
            .filter_map(|(r, c)| c.map(|c| (missing[r], *candidates[c])))
            .collect()
    }

    /// The observation with only the views the body lets see marker m, re-solved; None when
    /// fewer than two remain.
    fn checked_views(&self, m: usize, o: &Observation) -> Option<Observation> {
        let segment = self.subject.markers[m].segment_joint;
        let mut views = o.views;
        views.retain(|c, _| self.shape.sees(m, o.position, segment, &self.predicted_frames, &self.body, self.cameras[c].centre()));
        if views.len() == o.views.len() {
            return Some(*o);
        }
        let point = solve_robust(self.cameras, &self.undistorted, &mut views, &self.config.triangulation)?;
        Some(Observation::of(&point))
    }

    fn target(&self, m: usize, position: DVec3, source: Source) -> Target {
        marker_target(&self.subject.markers[m], self.rigid[m], &self.config, position, source)
    }

    /// Step 4 (binding), the fit, the skeleton's veto, and step 5 (prediction). Returns every
    /// marker's sample and, for the observed ones, the observation it rests on.
    fn inventory_and_fit(
        &mut self,
        frame: usize,
        predicted: &Pose,
        found: Vec<Option<(Observation, Ident)>>,
        mut trials: Vec<(usize, Observation)>,
        leftover: &[Observation],
        decisions: &mut Vec<Decision>,
    ) -> (Vec<Option<MarkerSample>>, Vec<Option<Observation>>) {
        let subject = self.subject;
        let n = subject.markers.len();
        let mut support: Vec<Option<Observation>> = found.iter().map(|f| f.map(|(o, _)| o)).collect();
        // Points whose identity steps 4 and 5 withdraw: unexplained again, for the tracks after the fit.
        let mut withdrawn: Vec<Observation> = Vec::new();
        let mut samples: Vec<Option<MarkerSample>> = found
            .iter()
            .map(|f| f.map(|(o, ident)| MarkerSample { position: o.position, source: o.source(), ident, views: o.view_count }))
            .collect();
        // Step 4: bind doubtful points lying off their joint sphere (by at most `bind_max_mm`;
        // farther off, a point is not the marker's), unless the marker's rigid
        // partners vouch for them: the sphere is the looser model (karate 1200..5202: 774 of
        // 1,053 bound rows were wrong, and 97.25% -> 97.91% correct, 28 -> 12 swaps, without
        // binding vouched points; the gym subject on the fast take 98.56% -> 99.23%).
        let observed: Vec<Option<DVec3>> = samples.iter().map(|s| s.map(|s| s.position)).collect();
        for (m, sample) in samples.iter_mut().enumerate() {
            let Some(s) = sample else { continue };
            if self.partners_vouch(m, s.position, |k| observed[k].filter(|_| k != m)) {
                continue;
            }
            // A tracked trinocular point is reliably reconstructed; so is every point of 3-D
            // input (no cameras), whose positions are the data: binding them there would only
            // move a right identity off its point (karate as 3-D points: 3,556 bound rows of
            // present points more than 20 mm from them, 95.1% relabeled against 93.0%).
            if s.source == Source::Trinocular && (s.ident == Ident::Tracked || self.cameras.is_empty()) {
                continue;
            }
            let marker = &subject.markers[m];
            // Nor is a point where the marker last sat in its segment: a toe marker that slid on
            // the shoe keeps its new place, and its sphere is the one that is wrong (karate
            // 1200..5202: 99.51% -> 99.59% correct, its right toe 159 -> 61 wrong rows; with 2
            // ghosts, 0.6 px and 3% dropouts 99.27% -> 99.34%; the gym subject on the fast take
            // 99.96% / 0 swaps -> 99.94% / 1 on seed 2, seeds 3 and 4 unchanged; within 15 mm
            // instead of 8: 99.61%, but 99.18% / 21 swaps with ghosts).
            if self.live_offset(m).is_some_and(|offset| (self.predicted_frames.point(marker.segment_joint, offset) - s.position).length() <= self.config.bind_live_offset_mm) {
                continue;
            }
            let joint = self.predicted_frames.positions[marker.joint];
            let to = s.position - joint;
            let d = to.length();
            if d > 0.0 && (d - marker.sphere_radius_mm).abs() > self.config.bind_tolerance_mm + 2.0 * marker.sphere_spread_mm {
                let off_by = (d - marker.sphere_radius_mm).abs();
                if off_by <= self.config.bind_max_mm {
                    s.position = joint + to * (marker.sphere_radius_mm / d);
                    s.source = Source::Bound;
                } else {
                    decisions.push(Decision {
                        frame,
                        marker: marker.name.clone(),
                        kind: "rejected_by_sphere".into(),
                        reason: format!("{off_by:.0} mm off its joint sphere (binds up to {:.0} mm): identity withdrawn", self.config.bind_max_mm),
                        doubt: 0.7,
                    });
                    *sample = None;
                    withdrawn.extend(support[m].take());
                }
            }
        }
        // Lone views of the markers still missing, near where the predicted skeleton carries them
        // (or where their image tracks lead): each adds its line of sight to the fit, which turns
        // the segment so that the marker's place lies on it (karate 1200..5202: 99.620% ->
        // 99.625% correct, 8 -> 7 swaps; with 2 ghosts, 0.6 px and 3% dropouts 99.386% ->
        // 99.403%, 14 -> 12 swaps; frames 0..1200, seeds 1/2/3: 99.76/99.68/99.69% ->
        // 99.77/99.69/99.71%; weighted 0.3 or 0.5 instead of 1: 16 and 15 swaps with ghosts).
        // "Carries" is at the carried offset, as for the rays and the placement after the fit
        // (at the calibrated offset instead: 99.584 and 99.362%, against 99.581 and 99.356%).
        let ray_weight = self.config.lone_view_weight;
        let before_fit: Vec<Option<(f64, u16, u32)>> = if ray_weight > 0.0 && !self.cameras.is_empty() {
            self.find_lone_views(&samples, |m| samples[m].is_none().then(|| self.carried_position(m, &self.predicted_frames)), &[], self.config.single_view_reach_mm, None)
        } else {
            Vec::new()
        };
        // The fit, warm-started at the prediction, with the recovery trials weighted lightly;
        // markers it cannot explain lose their identity, trials it carries close are kept.
        let mut pose = predicted.clone();
        for pass in 0..2 {
            self.targets.clear();
            for (m, s) in samples.iter().enumerate() {
                if let (Some(s), false) = (s, self.detached[m]) {
                    let t = self.target(m, s.position, s.source);
                    self.targets.push(t);
                }
            }
            let observed = self.targets.len();
            for (m, view) in before_fit.iter().enumerate() {
                let (Some((_, c, i)), None) = (view, samples[m]) else { continue };
                let (origin, direction) = self.cameras[*c as usize].ray_undistorted(self.undistorted.point(*i as usize));
                let ray = Target::ray(subject.markers[m].segment_joint, self.carried_offset(m), origin, direction);
                self.targets.push(Target { weight: ray_weight, ..ray });
            }
            for &(m, o) in &trials {
                let mut t = self.target(m, o.position, o.source());
                t.weight = self.config.recovery_weight;
                self.targets.push(t);
            }
            if observed < self.config.min_fit_markers {
                // Too little to fit: hold the last posture rather than extrapolate into nowhere.
                pose = self.poses[0].clone();
                break;
            }
            // The refit (pass 1) starts where pass 0 ended, not at the prediction again: the same
            // cost, found in fewer solves (real karate 1200..5202: 1,405-1,519 -> 1,767-1,940
            // frames/s, 95.69 -> 95.72% correct, 40 swaps both; with 2 ghosts, 0.6 px and 3%
            // dropouts 95.24 -> 95.22% but 33 -> 50 swaps; the fast take unchanged).
            let Ok(warm) = self.fitter.fit(&self.targets, &mut pose, &self.config.fit) else {
                pose = self.poses[0].clone();
                break;
            };
            let warm_rms_mm = warm.weighted_rms_mm(&self.targets);
            if pass == 0 {
                self.velocity_trusted = warm_rms_mm <= self.config.velocity_trust_rms_mm;
            }
            if pass == 0 && warm_rms_mm > self.config.restart_rms_mm {
                if let Some(fresh) = self.restart(&samples, &warm) {
                    pose = fresh;
                }
            }
            if pass == 1 {
                break;
            }
            forward_kinematics_into(&subject.skeleton, &pose, &mut self.fitted_frames).expect("fitted pose");
            let miss = |m: usize, p: DVec3, frames: &JointFrames| {
                let marker = &subject.markers[m];
                if self.rigid[m] {
                    (p - frames.point(marker.segment_joint, marker.offset_in_segment)).length()
                } else {
                    ((p - frames.positions[marker.joint]).length() - marker.sphere_radius_mm).abs()
                }
            };
            let mut changed = false;
            let before = samples.clone();
            for m in 0..n {
                let Some(s) = samples[m].filter(|_| !self.detached[m]) else { continue };
                let marker = &subject.markers[m];
                let e = miss(m, s.position, &self.fitted_frames);
                // Partners that keep their distances to it vouch for it against the fit (a
                // segment the fit turned wrong, or a joint the skeleton lacks, would take them all).
                let placed = |k: usize| before[k].filter(|t| k != m && t.source != Source::Bound).map(|t| t.position);
                let vouched = s.source != Source::Bound && self.partners_vouch(m, s.position, placed);
                // A marker tracked from the previous frame has its own trajectory's word for it;
                // where a limb has few markers left the fit is the doubtful party.
                let trust = if s.ident == Ident::Tracked { self.config.tracked_outlier_factor } else { 1.0 };
                let limit = trust * (self.config.fit_outlier_mm + self.config.model_gate_spreads * marker.offset_spread_mm.min(50.0));
                if e > limit && !vouched {
                    samples[m] = None;
                    withdrawn.extend(support[m].take());
                    changed = true;
                    decisions.push(Decision {
                        frame,
                        marker: marker.name.clone(),
                        kind: "rejected_by_skeleton".into(),
                        reason: format!("{e:.0} mm from the fitted skeleton's position (limit {limit:.0} mm): identity withdrawn"),
                        doubt: 0.7,
                    });
                }
            }
            for (m, o) in std::mem::take(&mut trials) {
                let marker = &subject.markers[m];
                let e = miss(m, o.position, &self.fitted_frames);
                if e <= self.config.recovery_accept_mm + self.config.model_gate_spreads * marker.offset_spread_mm.min(50.0) {
                    samples[m] = Some(MarkerSample { position: o.position, source: o.source(), ident: Ident::Joint, views: o.view_count });
                    support[m] = Some(o);
                    changed = true;
                    decisions.push(Decision {
                        frame,
                        marker: marker.name.clone(),
                        kind: "recovered".into(),
                        reason: format!("an unexplained point the refitted skeleton carries the marker to within {e:.1} mm"),
                        doubt: 0.4,
                    });
                }
            }
            if !changed {
                break;
            }
        }
        forward_kinematics_into(&subject.skeleton, &pose, &mut self.fitted_frames).expect("fitted pose");
        self.identify_leftover_points(frame, leftover, &mut samples, &mut support, decisions);
        withdrawn.extend_from_slice(leftover);
        self.follow_unexplained_tracks(frame, &withdrawn, &mut samples, &mut support, decisions);
        // Step 5: the rest are predicted.
        for m in 0..n {
            if samples[m].is_some() {
                continue;
            }
            let marker = &subject.markers[m];
            // Extrapolating a marker's own track (the paper's step 5: its acceleration over the
            // three frames before) is only sound one frame into a gap; beyond, the recurrence
            // feeds on its own guesses and swings (hundreds of mm on the real karate take), so
            // the skeleton carries it at its offset however loosely that fits. A rigid marker
            // takes the extrapolation where it stays within `extrapolate_reach_mm` of the
            // carried place; a sphere marker's is bound to its sphere.
            let track_observed = self.history[m].observed == [true; 3];
            let carried = self.carried_position(m, &self.fitted_frames);
            let [x1, x2, x3] = self.history[m].positions;
            let extrapolated = 3.0 * x1 - 3.0 * x2 + x3;
            let position = if !track_observed {
                carried
            } else if self.rigid[m] {
                if (extrapolated - carried).length() <= self.config.extrapolate_reach_mm { extrapolated } else { carried }
            } else {
                let joint = self.fitted_frames.positions[marker.joint];
                let to = extrapolated - joint;
                let d = to.length();
                if d > 0.0 && (d - marker.sphere_radius_mm).abs() > self.config.bind_tolerance_mm { joint + to * (marker.sphere_radius_mm / d) } else { extrapolated }
            };
            samples[m] = Some(MarkerSample { position, source: Source::Predicted, ident: Ident::Predicted, views: 0 });
        }
        self.place_on_single_views(&mut samples, &before_fit);
        self.poses = [pose, self.poses[0].clone()];
        (samples, support)
    }

    /// After the fit, 2-D input: a marker still missing takes a point (binocular ones too, recorded
    /// as binocular matches) that nothing explained within `leftover_reach_mm` of where the
    /// fitted skeleton carries it, when
    /// each is the other's only candidate, no other marker's fitted place is nearer the point, at
    /// most one of its placed partners breaks its distance to it, and no identified marker lies
    /// within `leftover_clearance_mm` of it. The fitted skeleton is surer than the predicted one
    /// the identification steps asked: a wrist marker the gates turned away is found here.
    /// Karate 1200..5202: 99.28% -> 99.51% correct, 10 -> 8 swaps (99.36% / 9 with points of
    /// three or more views only); with 2 ghosts, 0.6 px and 3% dropouts 99.03% -> 99.27%, 12 ->
    /// 14 swaps (a wrist marker within 20 mm of its finger marker and the waist); frames 0..1200,
    /// seeds 1/2/3: 99.69/99.50/99.52% -> 99.74/99.68/99.67%; the gym subject on the fast take,
    /// seeds 2/3/4: 99.76/99.80/99.75% -> 99.96/99.97/99.92%, 0/0/0 -> 0/1/1 swaps. With no
    /// partner in disagreement allowed instead of one (points of 3+ views): 99.29%, 99.06% / 12
    /// swaps, 99.82%.
    fn identify_leftover_points(
        &self,
        frame: usize,
        leftover: &[Observation],
        samples: &mut [Option<MarkerSample>],
        support: &mut [Option<Observation>],
        decisions: &mut Vec<Decision>,
    ) {
        if self.cameras.is_empty() {
            return;
        }
        // Clear of every identified marker (which also leaves out the recovery trials the fit kept).
        let clear = |o: &Observation| samples.iter().all(|s| s.is_none_or(|s| (s.position - o.position).length() > self.config.leftover_clearance_mm));
        let points: Vec<&Observation> = leftover.iter().filter(|o| clear(o)).collect();
        if points.is_empty() {
            return;
        }
        let reach = self.config.leftover_reach_mm;
        let fitted = |j: usize| self.carried_position(j, &self.fitted_frames);
        let mut candidates: Vec<(f64, usize, usize)> = Vec::new();
        for m in (0..samples.len()).filter(|&m| samples[m].is_none()) {
            let at = fitted(m);
            for (k, o) in points.iter().enumerate() {
                let d = (o.position - at).length();
                if d <= reach * self.config.ambiguity_ratio {
                    candidates.push((d / reach, m, k));
                }
            }
        }
        let placed = positions_at_their_points(samples);
        for (_, m, k) in self.mutual_choices(&candidates, samples.len(), points.len()) {
            let o = *points[k];
            let verdict = self.subject.partners.verdict(m, o.position, |j| placed[j], self.config.partner_margin_mm);
            let own = (fitted(m) - o.position).length();
            if verdict.misfits > 1 || (0..samples.len()).any(|j| j != m && (fitted(j) - o.position).length() < own) {
                continue;
            }
            samples[m] = Some(MarkerSample { position: o.position, source: o.source(), ident: Ident::Joint, views: o.view_count });
            support[m] = Some(o);
            let binocular = o.view_count < 3;
            decisions.push(Decision {
                frame,
                marker: self.subject.markers[m].name.clone(),
                kind: if binocular { "binocular_match" } else { "identified_by_elimination" }.into(),
                reason: format!(
                    "the only {}point left near where the fitted skeleton carries the marker ({own:.0} mm); {} of its {} placed partners keep their distances",
                    if binocular { "binocular " } else { "" },
                    verdict.anchors - verdict.misfits,
                    verdict.anchors
                ),
                doubt: if binocular { 0.5 } else { 0.3 },
            });
        }
    }

    /// A marker still missing that was observed in f−1 (or up to `follow_gap_frames` before,
    /// the radius growing as many times) takes the one point nothing explained within
    /// `max_search_radius_mm` of where it was then, when no other marker (its point or where the
    /// fitted skeleton carries it) lies within the follow clearance of that point (twice its
    /// distance from where the marker was, within 20-40 mm); it is then *detached*: its track
    /// goes on in the next frames while its rigid partners disown it, but it is neither fitted
    /// nor learnt as its segment's offset. The paper's step 2 keeps a
    /// marker on its own trajectory; the skeleton's checks throw such a point away when the
    /// marker has left its place in the segment, and nothing else can be it. On the real karate
    /// take the left toe marker comes off the shoe for 160 frames and lies on the floor, 100 mm
    /// from where the foot carries it, in 3-5 views; the right toe marker slides 30-90 mm in a
    /// kick. Karate 1200..5202: 99.781% -> 99.903% correct (the toes 194 -> 1 wrong rows); with 2
    /// ghosts, 0.6 px and 3% dropouts 99.688% -> 99.709%; frames 0..1200, seeds 1/2: 99.821/99.783%
    /// -> 99.825/99.797%; swaps unchanged (2, 2, 3, 4); the fast take unchanged. Fitting the
    /// followed toe pulled its foot 140 mm off (99.829%). The points looked at are those left
    /// over and those steps 4 and 5 took back (the toe's first point off the shoe is often
    /// bound, then rejected by its sphere): karate 1200..5202, seeds 1/2/3, 99.903/99.875/99.733%
    /// -> 99.906/99.881/99.842%; with ghosts 99.725%; frames 0..1200, seed 2, 99.803%.
    fn follow_unexplained_tracks(
        &mut self,
        frame: usize,
        points: &[Observation],
        samples: &mut [Option<MarkerSample>],
        support: &mut [Option<Observation>],
        decisions: &mut Vec<Decision>,
    ) {
        let clearance = self.config.follow_clearance_mm;
        let reach = self.config.max_search_radius_mm;
        let n = samples.len();
        let placed = positions_at_their_points(samples);
        for m in 0..n {
            if self.detached[m] {
                self.detached[m] = samples[m].is_some_and(|s| s.ident == Ident::Tracked && !self.partners_vouch(m, s.position, |k| placed[k].filter(|_| k != m)));
            }
        }
        let unexplained: Vec<Observation> =
            points.iter().filter(|o| samples.iter().all(|s| s.is_none_or(|s| (s.position - o.position).length() > 1e-6))).copied().collect();
        let gap = self.config.follow_gap_frames;
        for m in 0..n {
            if samples[m].is_some() {
                continue;
            }
            let (last, reach) = if self.history[m].observed[0] {
                (self.history[m].positions[0], reach)
            } else {
                let Some(track) = self.history[m].last_track else { continue };
                let frames = self.frames_seen.saturating_sub(track.frame_index);
                if frames == 0 || frames > 1 + gap {
                    continue;
                }
                (track.position, reach * frames as f64)
            };
            // A point an earlier marker took here stays in `unexplained`, but that marker's sample
            // now sits on it, inside every clearance: no second marker takes it.
            let mut near = unexplained.iter().filter(|o| (o.position - last).length() <= reach);
            let (Some(o), None) = (near.next(), near.next()) else { continue };
            let clearance = (self.config.follow_clearance_ratio * (o.position - last).length()).clamp(self.config.leftover_clearance_mm, clearance);
            let crowded = (0..n).filter(|&j| j != m).any(|j| {
                samples[j].is_some_and(|s| (s.position - o.position).length() < clearance)
                    || (self.carried_position(j, &self.fitted_frames) - o.position).length() < clearance
            });
            if crowded {
                continue;
            }
            let off = (self.carried_position(m, &self.fitted_frames) - o.position).length();
            samples[m] = Some(MarkerSample { position: o.position, source: o.source(), ident: Ident::Tracked, views: o.view_count });
            support[m] = Some(*o);
            self.detached[m] = true;
            decisions.push(Decision {
                frame,
                marker: self.subject.markers[m].name.clone(),
                kind: "followed_off_skeleton".into(),
                reason: format!("the only unexplained point near where it was last seen, {off:.0} mm from where the skeleton carries it"),
                doubt: 0.6,
            });
        }
    }

    /// Step 5, 2-D input: a predicted marker that one camera still sees (a centroid no point
    /// used lies where the marker's image track in that camera leads, within
    /// `image_track_gate_px`; else within `single_view_reach_mm` of where the predicted skeleton
    /// put it before the fit, or the fitted one after; and no identified marker's image is
    /// nearly as near) is moved onto that centroid's line of sight: the view fixes two of its
    /// three coordinates; the depth is where its placed rigid partners' distances hold best,
    /// against the fitted skeleton's depth
    /// ([`Partners::depth_on_ray`](crate::engine::marker_pairs::Partners::depth_on_ray)), else
    /// the skeleton's. The nearest such view of each marker is used, each centroid for one
    /// marker at most. Not gated by the visibility check: its prediction is a hidden marker's, and 161 of
    /// the 613 lone views of wrong predicted rows on karate 1200..5202 failed it. Karate
    /// 1200..5202: 99.03% -> 99.13% correct with the skeleton's depth, 99.28% with the
    /// partners' (the predicted rows 47% -> 63% correct); with 2 ghosts, 0.6 px and 3% dropouts
    /// 98.73% -> 98.84% -> 99.03% (11 -> 12 swaps); frames 0..1200 99.46% -> 99.69%. The image
    /// tracks (the paper's 2-D tracking, kept up while one camera alone sees the marker) find the
    /// views of markers the skeleton carries further off: later, 99.59% -> 99.62%, with ghosts
    /// 99.34% -> 99.39%, frames 0..1200 99.74% -> 99.76% (seeds 2/3: 99.68/99.68% ->
    /// 99.68/99.69%).
    fn place_on_single_views(&mut self, samples: &mut [Option<MarkerSample>], before_fit: &[Option<(f64, u16, u32)>]) {
        self.lone_views.iter_mut().for_each(|v| *v = None);
        if self.cameras.is_empty() {
            return;
        }
        let predicted = |m: usize| samples[m].is_some_and(|s| s.ident == Ident::Predicted);
        let mut chosen: Vec<Option<(f64, u16, u32)>> = (0..samples.len()).map(|m| before_fit.get(m).copied().flatten().filter(|_| predicted(m))).collect();
        let taken: Vec<u32> = chosen.iter().flatten().map(|&(_, _, i)| i).collect();
        let found = self.find_lone_views(samples, |m| (predicted(m) && chosen[m].is_none()).then(|| samples[m].map(|s| s.position)).flatten(), &taken, self.config.single_view_reach_mm, None);
        for (m, choice) in found.into_iter().enumerate() {
            if chosen[m].is_none() {
                chosen[m] = choice;
            }
        }
        let placed: Vec<Option<DVec3>> =
            samples.iter().map(|s| s.filter(|s| s.ident != Ident::Predicted && s.source != Source::Bound).map(|s| s.position)).collect();
        for (m, choice) in chosen.into_iter().enumerate() {
            let (Some((_, c, i)), Some(s)) = (choice, samples[m].as_mut()) else { continue };
            let (origin, direction) = self.cameras[c as usize].ray_undistorted(self.undistorted.point(i as usize));
            let t_skeleton = (s.position - origin).dot(direction);
            let sigma = self.config.single_view_depth_sigma_mm;
            let t = self.subject.partners.depth_on_ray(m, origin, direction, t_skeleton, sigma, 3.0 * sigma, |k| placed[k]);
            s.position = origin + direction * t.unwrap_or(t_skeleton);
            self.lone_views[m] = Some((c, i));
        }
        // Then, wider, the lone views of markers the skeleton carries too far off for them (a
        // wrist marker the hand's fit swings 60 mm about its other two markers), where the
        // marker's placed partners find a depth on the line of sight that keeps all of their
        // distances (karate 1200..5202, seeds 1/2/3: 99.906/99.881/99.842% -> 99.910/99.882/
        // 99.855%; with 2 ghosts, 0.6 px and 3% dropouts 99.725% -> 99.740%; swaps, frames
        // 0..1200 and the fast take unchanged; 120 mm instead of 90: the same; 8 px instead of
        // 4: 99.910/99.881/99.854%, 99.737%).
        let wide = self.config.partner_view_reach_mm;
        let margin = self.config.partner_margin_mm;
        let anchored = |m: usize| self.subject.partners.of(m).iter().filter(|p| placed[p.marker].is_some()).count() >= 2;
        let taken: Vec<u32> = self.lone_views.iter().flatten().map(|&(_, i)| i).collect();
        let wanted: Vec<Option<DVec3>> = samples
            .iter()
            .enumerate()
            .map(|(m, s)| s.filter(|s| s.ident == Ident::Predicted && self.lone_views[m].is_none() && anchored(m)).map(|s| s.position))
            .collect();
        let found = self.find_lone_views(samples, |m| wanted[m], &taken, wide, Some(self.config.partner_view_clear_px));
        for (m, choice) in found.into_iter().enumerate() {
            let (Some((_, c, i)), Some(s)) = (choice, samples[m].as_mut()) else { continue };
            let (origin, direction) = self.cameras[c as usize].ray_undistorted(self.undistorted.point(i as usize));
            let t_skeleton = (s.position - origin).dot(direction);
            let Some(t) = self.subject.partners.depth_on_ray(m, origin, direction, t_skeleton, wide, 2.0 * wide, |k| placed[k]) else { continue };
            let p = origin + direction * t;
            let verdict = self.subject.partners.verdict(m, p, |k| placed[k], margin);
            if verdict.anchors >= 2 && verdict.misfits == 0 {
                s.position = p;
                self.lone_views[m] = Some((c, i));
            }
        }
    }

    /// The lone views (distance / gate, camera, centroid) of the markers `around` gives a position
    /// for: free centroids not in `taken`, where the marker's image track leads in a camera, else
    /// within `reach` mm of that position, unless an identified marker of `samples` (one not
    /// predicted) has its image nearly as near (that marker's, seen in a view its point left
    /// out), or with `others_px`, within that many pixels of the centroid.
    fn find_lone_views(&self, samples: &[Option<MarkerSample>], around: impl Fn(usize) -> Option<DVec3>, taken: &[u32], reach: f64, others_px: Option<f64>) -> Vec<Option<(f64, u16, u32)>> {
        let n_cam = self.cameras.len();
        let ratio = self.config.ambiguity_ratio;
        let someone_elses = |m: usize, c: usize, at: DVec2, d: f64| {
            let near = others_px.unwrap_or(d * ratio);
            samples.iter().enumerate().any(|(k, t)| {
                k != m && t.is_some_and(|t| t.ident != Ident::Predicted && self.cameras[c].project_undistorted(t.position).is_some_and(|q| (q - at).length() <= near))
            })
        };
        let free = |i: usize| !self.index.is_claimed(i) && !taken.contains(&(i as u32));
        let wanted: Vec<(usize, DVec3)> = (0..samples.len()).filter_map(|m| around(m).map(|p| (m, p))).collect();
        // First the image tracks: the free centroid nearest where the marker's image in a camera
        // is carried by its last two positions there.
        let mut track_claims: Vec<(f64, u32, u16, u32)> = Vec::new();
        for &(m, _) in &wanted {
            for c in 0..n_cam {
                let [Some(p1), p2] = self.image_tracks[m * n_cam + c] else { continue };
                let step = p2.map_or(DVec2::ZERO, |p2| p1 - p2);
                let gate = self.config.image_track_gate_px + 0.5 * step.length();
                self.index.for_each_near(c, p1 + step, gate * ratio, |i, d| {
                    if free(i) && !someone_elses(m, c, self.undistorted.point(i), d) {
                        track_claims.push((d / gate, m as u32, c as u16, i as u32));
                    }
                });
            }
        }
        let mut chosen = self.lone_view_choices(&track_claims, samples.len());
        // Then near the given positions of the markers still without one.
        let tracked: Vec<u32> = chosen.iter().flatten().map(|&(_, _, i)| i).collect();
        let mut claims: Vec<(f64, u32, u16, u32)> = Vec::new();
        for &(m, position) in wanted.iter().filter(|(m, _)| chosen[*m].is_none()) {
            for (c, camera) in self.cameras.iter().enumerate() {
                let Some((px, depth)) = camera.project_undistorted_with_depth(position) else { continue };
                if depth <= 0.0 {
                    continue;
                }
                let gate = (reach * camera.intrinsics.x_axis.x / depth).max(self.config.min_gate_px);
                self.index.for_each_near(c, px, gate * ratio, |i, d| {
                    if free(i) && !tracked.contains(&(i as u32)) && !someone_elses(m, c, self.undistorted.point(i), d) {
                        claims.push((d / gate, m as u32, c as u16, i as u32));
                    }
                });
            }
        }
        for (m, choice) in self.lone_view_choices(&claims, samples.len()).into_iter().enumerate() {
            if chosen[m].is_none() {
                chosen[m] = choice;
            }
        }
        chosen
    }

    /// From (distance / gate, marker, camera, centroid) claims, each marker's nearest view among
    /// those that are clearly the nearest for both their (marker, camera) and their centroid
    /// ([`Self::mutual_choices`]).
    fn lone_view_choices(&self, claims: &[(f64, u32, u16, u32)], markers: usize) -> Vec<Option<(f64, u16, u32)>> {
        let mut chosen: Vec<Option<(f64, u16, u32)>> = vec![None; markers];
        if claims.is_empty() {
            return chosen;
        }
        let n_cam = self.cameras.len();
        let candidates: Vec<(f64, usize, usize)> = claims.iter().map(|&(d, m, c, i)| (d, m as usize * n_cam + c as usize, i as usize)).collect();
        for (d, view, i) in self.mutual_choices(&candidates, markers * n_cam, self.undistorted.len()) {
            let slot = &mut chosen[view / n_cam];
            if slot.is_none_or(|(best, _, _)| d < best) {
                *slot = Some((d, (view % n_cam) as u16, i as u32));
            }
        }
        chosen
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
            let previous = self.last_decided.insert((d.marker.clone(), d.kind.clone()), frame);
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
                    MarkerSample { position: self.fitted_frames.point(marker.segment_joint, marker.offset_in_segment), source: Source::Predicted, ident: Ident::Predicted, views: 0 }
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
    if d <= model_gate(marker, config) { d } else { f64::INFINITY }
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
/// (left free, they drifted 20° off in fast turns and held there: toe joints 23 mm RMS).
fn carrying_mask(subject: &Subject) -> Vec<bool> {
    let carriers: Vec<usize> = subject.markers.iter().flat_map(|m| [m.joint, m.segment_joint]).collect();
    subject.skeleton.carrying_mask(&carriers)
}

/// Per marker, its sample's position unless step 4 bound it onto its sphere (a bound position is
/// the model's, not the marker's): what rigid partners are checked against.
fn positions_at_their_points(samples: &[Option<MarkerSample>]) -> Vec<Option<DVec3>> {
    samples.iter().map(|s| s.filter(|s| s.source != Source::Bound).map(|s| s.position)).collect()
}

/// Where the subject's rigid marker model puts each marker, for [`initial_pose`].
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
        if self.markers == 0 { 0 } else { self.rms_px.len() / self.markers }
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
    pub trajectories: crate::engine::trajectories::Trajectories,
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
            trajectories: crate::engine::trajectories::Trajectories::new(subject.marker_names(), first_frame, frames, frame_rate),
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

/// Capture frames `start..end` of a 2-D take through the streaming API. `progress(done, total)`
/// may return false to cancel (the run then ends where it is).
#[allow(clippy::too_many_arguments)]
pub fn capture_frames(
    subject: &Subject,
    cameras: &[Camera],
    centroids: &Centroids,
    labels: &[Label],
    start: usize,
    end: usize,
    frame_rate: f64,
    config: CaptureConfig,
    progress: &mut dyn FnMut(usize, usize) -> bool,
) -> Result<CaptureRun, CaptureError> {
    drive(
        subject,
        start..end,
        frame_rate,
        || Capture::start(subject, cameras, labels, centroids, start, config),
        |capture, frame| capture.push_frame(centroids, frame),
        progress,
    )
}

/// Capture stored frames `start..end` of anonymous 3-D points (`points(frame)` gives a frame's
/// points in mm; gaps simply absent).
#[allow(clippy::too_many_arguments)]
pub fn capture_points(
    subject: &Subject,
    points: impl Fn(usize) -> Vec<DVec3>,
    labels: &[Label],
    start: usize,
    end: usize,
    frame_rate: f64,
    config: CaptureConfig,
    progress: &mut dyn FnMut(usize, usize) -> bool,
) -> Result<CaptureRun, CaptureError> {
    drive(
        subject,
        start..end,
        frame_rate,
        || Capture::start_points(subject, labels, &points(start), start, config),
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
        Subject::parse(path, include_str!("../../assets/subjects/demo_subject.json")).unwrap()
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
        let frames = crate::engine::kinematics::forward_kinematics(&subject.skeleton, &posture(&subject)).unwrap();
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
        assert_eq!((decisions.len(), decisions[0].kind.as_str(), decisions[0].frame), (1, "track_contested_by_partners", 7));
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
        assert_eq!((decisions.len(), decisions[0].kind.as_str()), (1, "moved_by_partners"));
    }

    #[test]
    fn the_skeleton_judges_a_candidate_from_the_other_markers_alone() {
        let subject = demo_subject();
        let config = CaptureConfig::default();
        let truth = posture(&subject);
        let frames = crate::engine::kinematics::forward_kinematics(&subject.skeleton, &truth).unwrap();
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
