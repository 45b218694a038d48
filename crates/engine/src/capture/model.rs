//! What stays fixed through a capture ([`CaptureModel`]): the subject and its marker models, the
//! cameras and their stereo rig, the body solids, the tolerances; and the questions every step
//! asks of them: where the skeleton carries a marker, whether a point fits its model, whether its
//! rigid partners vouch for a point, which of two claimants a point goes to.

use glam::DVec3;

use crate::calibration::subject::{Subject, SubjectMarker};
use crate::capture::body_solids::BodyShape;
use crate::capture::config::CaptureConfig;
use crate::capture::initial_pose::MarkerPlacement;
use crate::capture::observation::keep_two;
use crate::geometry::camera::Camera;
use crate::io::trajectories::Source;
use crate::skeleton::fitting::Target;
use crate::skeleton::kinematics::JointFrames;
use crate::stereo::triangulation::StereoRig;

/// The subject, the cameras and the tolerances of one capture, with what is derived from them
/// once.
pub(super) struct CaptureModel<'a> {
    pub(super) subject: &'a Subject,
    /// Empty for 3-D input.
    pub(super) cameras: &'a [Camera],
    pub(super) rig: StereoRig,
    pub(super) shape: BodyShape,
    pub(super) config: CaptureConfig,
    /// Per marker, whether it is modelled by its rigid offset (§4.3.5) rather than its sphere.
    pub(super) rigid: Vec<bool>,
    /// Each marker's segment and offset, for the automatic initial posture.
    pub(super) placements: Vec<MarkerPlacement>,
}

impl<'a> CaptureModel<'a> {
    pub(super) fn new(subject: &'a Subject, cameras: &'a [Camera], config: CaptureConfig) -> Self {
        let rigid = subject.markers.iter().map(|m| is_rigid(m, &config)).collect();
        Self {
            subject,
            cameras,
            rig: StereoRig::new(cameras),
            shape: BodyShape::new(subject, &config.body),
            config,
            rigid,
            placements: placements(subject),
        }
    }

    /// The fit target of marker m observed at `position`.
    pub(super) fn target(&self, m: usize, position: DVec3, source: Source) -> Target {
        marker_target(&self.subject.markers[m], self.rigid[m], &self.config, position, source)
    }

    /// Where the predicted skeleton carries marker m.
    pub(super) fn model_position(&self, m: usize, frames: &JointFrames) -> DVec3 {
        let marker = &self.subject.markers[m];
        frames.point(marker.segment_joint, marker.offset_in_segment)
    }
    pub(super) fn model_gate(&self, m: usize) -> f64 {
        model_gate(&self.subject.markers[m], &self.config)
    }
    /// Whether a point can be marker m by the skeleton posed in `frames` (the predicted one): near its rigid position and on
    /// its joint sphere.
    pub(super) fn fits_model(&self, m: usize, frames: &JointFrames, position: DVec3) -> bool {
        self.model_cost(m, frames, position).is_finite()
    }
    /// Distance to the model position when within both gates, else ∞.
    pub(super) fn model_cost(&self, m: usize, frames: &JointFrames, position: DVec3) -> f64 {
        model_cost(&self.subject.markers[m], &self.config, frames, position)
    }
    /// Whether at least `partner_min_anchors` of marker m's rigid partners are placed (by
    /// `placed`) and every one of them keeps its distance to `position`.
    pub(super) fn partners_vouch(&self, m: usize, position: DVec3, placed: impl Fn(usize) -> Option<DVec3>) -> bool {
        let verdict = self.subject.partners.verdict(m, position, placed, self.config.partner_margin_mm);
        verdict.anchors >= self.config.partner_min_anchors && verdict.misfits == 0
    }
    /// Frames of gap a marker's track spans in step 2: `track_gap_frames` in 3-D input, none in 2-D.
    pub(super) fn step2_gap_frames(&self) -> usize {
        if self.cameras.is_empty() {
            self.config.track_gap_frames
        } else {
            0
        }
    }

    /// From (cost, row, column) candidates, those whose row and column are each other's clear
    /// best (cost ≤ 1).
    pub(super) fn mutual_choices(&self, candidates: &[(f64, usize, usize)], rows: usize, cols: usize) -> Vec<(f64, usize, usize)> {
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
}

/// Whether a marker is modelled by its rigid offset (§4.3.5) rather than its joint sphere.
pub(super) fn is_rigid(marker: &SubjectMarker, config: &CaptureConfig) -> bool {
    marker.offset_spread_mm <= config.rigid_max_spread_mm
}

/// The search radius around where the skeleton carries a marker, mm.
pub(super) fn model_gate(marker: &SubjectMarker, config: &CaptureConfig) -> f64 {
    config.model_gate_mm + config.model_gate_spreads * marker.offset_spread_mm.min(50.0)
}

/// The largest distance, mm, of a point from a marker's joint sphere for it to be that marker.
pub(super) fn sphere_gate(marker: &SubjectMarker, config: &CaptureConfig) -> f64 {
    config.sphere_gate_mm + config.sphere_gate_spreads * marker.sphere_spread_mm
}

/// Distance of `position` from where the skeleton posed in `frames` carries `marker` (at its
/// offset, rigid model or not) when within both gates (the offset's and the joint sphere's),
/// else ∞.
pub(super) fn model_cost(marker: &SubjectMarker, config: &CaptureConfig, frames: &JointFrames, position: DVec3) -> f64 {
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
pub(super) fn marker_target(marker: &SubjectMarker, rigid: bool, config: &CaptureConfig, position: DVec3, source: Source) -> Target {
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

/// The joints capture fits: those that move a marker, on its sphere or its segment. The feet's
/// joints below the ankle stay neutral when calibration put the foot's markers on the talus
/// (left free, nothing holds them: they drift off in fast turns and stay there).
pub(super) fn carrying_mask(subject: &Subject) -> Vec<bool> {
    let carriers: Vec<usize> = subject.markers.iter().flat_map(|m| [m.joint, m.segment_joint]).collect();
    subject.skeleton.carrying_mask(&carriers)
}

/// Where the subject's rigid marker model puts each marker, for [`crate::capture::initial_pose::initial_pose()`].
pub(super) fn placements(subject: &Subject) -> Vec<MarkerPlacement> {
    subject.markers.iter().map(|m| MarkerPlacement { joint: m.segment_joint, offset: m.offset_in_segment }).collect()
}
