//! The tolerances of skeleton-based capture ([`CaptureConfig`]): each field says its unit and what
//! it is for; why a value was chosen is in `docs/experiments.md`.

use crate::capture::body_solids::BodyConfig;
use crate::skeleton::fitting::FitConfig;
use crate::stereo::triangulation::TriangulationConfig;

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
    /// ([`crate::capture::Capture`]'s step 5), at most: `follow_clearance_ratio` times the point's distance from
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
    /// Identification by rigid partners ([`crate::calibration::subject::Subject::partners`]): a point keeps a partner's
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
