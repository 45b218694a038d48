//! Gap fill: a marker's missing frames placed from its own neighbouring samples, from another
//! marker's motion, from the rigid motion of its segment's other markers, or from the fitted
//! skeleton.
//!
//! In: the trajectories, the marker, the stored frames to fill, a [`FillMethod`]. Out: a sample
//! in every missing frame of the range the method can place (`source`/`ident` `predicted`,
//! 0 views), and the count of frames filled and left unfilled.
//!
//! A gap is a maximal run of frames where the marker is not observed: no sample, or a
//! `predicted` one (a capture places every marker in every frame, extrapolating the ones no view
//! sees; a fill replaces that guess, and a later fill its own). Its *edges* are the observed
//! samples just before and just after it, wherever they are (the range only says which frames to
//! fill). A donor or cluster marker may be used wherever it has a sample. Every
//! method but the spline is a model of the marker's motion corrected to meet both edges: the
//! marker's position in the model's own frame is measured at each edge and interpolated linearly
//! across the gap, so the fill joins the real samples without a jump, and a gap with one edge
//! (the take's start or end) keeps that edge's offset.
//!
//! - [`FillMethod::Spline`]: the cubic Hermite curve between the two edges, each edge's velocity
//!   the second-order one-sided difference of its last three samples (exact on a parabola);
//!   needs both edges.
//! - [`FillMethod::Pattern`]: Vicon's pattern fill. The donor's trajectory, offset by the
//!   marker-to-donor vector interpolated between the edges: the marker copies the donor's motion
//!   shape. Frames where the donor is missing stay unfilled.
//! - [`FillMethod::RigidBody`]: the segment's other markers (at least three) carry the marker.
//!   Each frame's cluster pose relative to a reference edge is the least-squares proper rigid
//!   motion of the cluster markers seen in both (Arun, Huang and Blostein 1987, in
//!   [`crate::geometry::rigid_registration`]); the marker's position in the cluster's frame is
//!   interpolated between the edges. Frames with fewer than three cluster markers in common with
//!   the reference stay unfilled.
//! - [`FillMethod::Skeleton`]: the fitted pose of each frame carries the marker's point in its
//!   segment's joint frame (forward kinematics, [`crate::skeleton::kinematics`]), measured at the
//!   edges; without an edge, the subject's calibrated offset (§4.3.5).

use glam::{DQuat, DVec3};
use serde::{Deserialize, Serialize};

use crate::calibration::subject::Subject;
use crate::geometry::rigid_registration::register;
use crate::io::trajectories::{Ident, MarkerSample, Source, Trajectories};
use crate::skeleton::kinematics::forward_kinematics;
use crate::skeleton::Pose;

/// Markers a rigid motion needs: three non-collinear points fix a rotation and a translation
/// (Arun, Huang and Blostein 1987).
pub const MIN_CLUSTER_MARKERS: usize = 3;

/// What a skeleton fill reads: the subject (its skeleton and each marker's offset in its
/// segment) and the fitted pose of each stored frame of the trajectories.
#[derive(Debug, Clone, Copy)]
pub struct SkeletonMotion<'a> {
    pub subject: &'a Subject,
    /// `poses[f]` is stored frame f's fitted pose.
    pub poses: &'a [Pose],
}

/// Why a fill does not apply.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FillError {
    #[error("no marker `{marker}` in these trajectories")]
    UnknownMarker { marker: String },
    #[error("`{marker}` cannot be its own donor")]
    OwnDonor { marker: String },
    #[error("a skeleton fill needs a fitted skeleton: run capture or calibration first")]
    NoSkeleton,
    #[error("the subject has no marker `{marker}` to take its offset from")]
    NotInSubject { marker: String },
    #[error("the skeleton has {poses} poses for {frames} frames")]
    PoseCount { poses: usize, frames: usize },
    #[error("a rigid-body fill needs at least {needed} other markers of the segment, {found} given")]
    ClusterTooSmall { found: usize, needed: usize },
}

/// How a gap is filled (saved by its `kind` name).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum FillMethod {
    /// Cubic Hermite spline between the samples around the gap.
    Spline,
    /// The motion of a neighbouring marker, `donor`, offset to meet the gap's edges.
    Pattern { donor: String },
    /// The rigid motion of `cluster`, other markers of the marker's segment (three or more).
    RigidBody { cluster: Vec<String> },
    /// The fitted skeleton's pose and the subject's marker offset.
    Skeleton,
}

impl FillMethod {
    pub fn describe(&self) -> String {
        match self {
            FillMethod::Spline => "spline".into(),
            FillMethod::Pattern { donor } => format!("pattern of {donor}"),
            FillMethod::RigidBody { cluster } => format!("rigid body of {}", cluster.join(", ")),
            FillMethod::Skeleton => "skeleton".into(),
        }
    }
}

/// A filled sample: placed, not observed.
fn filled(position: DVec3) -> Option<MarkerSample> {
    Some(MarkerSample { position, source: Source::Predicted, ident: Ident::Predicted, views: 0 })
}

/// A gap of marker `m`: the missing stored frames `start..end`, and the edges around it.
#[derive(Debug, Clone, Copy)]
struct Gap {
    start: usize,
    end: usize,
    /// Stored frame of the last sample before the gap.
    before: Option<usize>,
    /// Stored frame of the first sample after it.
    after: Option<usize>,
}

impl Gap {
    /// Where frame `f` lies between the edges (0 at `before`, 1 at `after`); 0 or 1 with one edge.
    fn fraction(&self, f: usize) -> f64 {
        match (self.before, self.after) {
            (Some(a), Some(b)) => (f - a) as f64 / (b - a) as f64,
            (None, Some(_)) => 1.0,
            _ => 0.0,
        }
    }

    /// At frame `f`, the value measured at the edges (`at_before`, `at_after`) interpolated
    /// linearly, the one edge's value when only one was measured, None when neither was.
    fn between(&self, at_before: Option<DVec3>, at_after: Option<DVec3>, f: usize) -> Option<DVec3> {
        match (at_before, at_after) {
            (Some(a), Some(b)) => Some(a.lerp(b, self.fraction(f))),
            (Some(o), None) | (None, Some(o)) => Some(o),
            (None, None) => None,
        }
    }
}

/// Marker `m`'s observed position in stored frame `f` (None: no sample, or a predicted one).
fn observed(t: &Trajectories, f: usize, m: usize) -> Option<DVec3> {
    t.get(f, m).filter(|s| s.source != Source::Predicted).map(|s| s.position)
}

/// The gaps of marker `m` that meet `frames`, each clipped to them (edges stay where they are).
fn gaps(t: &Trajectories, m: usize, frames: std::ops::Range<usize>) -> Vec<Gap> {
    let mut out = Vec::new();
    let mut f = frames.start;
    while f < frames.end {
        if observed(t, f, m).is_some() {
            f += 1;
            continue;
        }
        let mut start = f;
        while start > 0 && observed(t, start - 1, m).is_none() {
            start -= 1;
        }
        let mut end = f;
        while end < t.frame_count() && observed(t, end, m).is_none() {
            end += 1;
        }
        let before = start.checked_sub(1);
        let after = (end < t.frame_count()).then_some(end);
        out.push(Gap { start: f, end: end.min(frames.end), before, after });
        f = end;
    }
    out
}

/// Fill marker `m`'s missing frames within stored `frames`; returns (frames filled, frames left
/// unfilled). Checks everything it needs before it changes anything.
pub fn fill(
    t: &mut Trajectories,
    m: usize,
    frames: std::ops::Range<usize>,
    method: &FillMethod,
    skeleton: Option<SkeletonMotion>,
) -> Result<(usize, usize), FillError> {
    let index = |name: &str| t.marker_index(name).ok_or_else(|| FillError::UnknownMarker { marker: name.to_string() });
    let gaps = gaps(t, m, frames);
    let mut placed: Vec<(usize, DVec3)> = Vec::new();
    let mut unfilled = 0;
    match method {
        FillMethod::Spline => {
            for gap in &gaps {
                match spline(t, m, gap) {
                    Some(points) => placed.extend(points),
                    None => unfilled += gap.end - gap.start,
                }
            }
        }
        FillMethod::Pattern { donor } => {
            let d = index(donor)?;
            if d == m {
                return Err(FillError::OwnDonor { marker: donor.clone() });
            }
            for gap in &gaps {
                let points = pattern(t, m, d, gap);
                unfilled += gap.end - gap.start - points.len();
                placed.extend(points);
            }
        }
        FillMethod::RigidBody { cluster } => {
            let mut members = Vec::new();
            for name in cluster {
                let c = index(name)?;
                if c != m && !members.contains(&c) {
                    members.push(c);
                }
            }
            if members.len() < MIN_CLUSTER_MARKERS {
                return Err(FillError::ClusterTooSmall { found: members.len(), needed: MIN_CLUSTER_MARKERS });
            }
            for gap in &gaps {
                let points = rigid_body(t, m, &members, gap);
                unfilled += gap.end - gap.start - points.len();
                placed.extend(points);
            }
        }
        FillMethod::Skeleton => {
            let motion = skeleton.ok_or(FillError::NoSkeleton)?;
            let name = &t.marker_names[m];
            let marker =
                motion.subject.markers.iter().find(|s| s.name == *name).ok_or_else(|| FillError::NotInSubject { marker: name.clone() })?;
            if motion.poses.len() < t.frame_count() {
                return Err(FillError::PoseCount { poses: motion.poses.len(), frames: t.frame_count() });
            }
            let skeleton = &motion.subject.skeleton;
            let joint_frames = |f: usize| forward_kinematics(skeleton, &motion.poses[f]).ok();
            let (joint, calibrated) = (marker.segment_joint, marker.offset_in_segment);
            for gap in &gaps {
                let local = |edge: Option<usize>| {
                    let f = edge?;
                    Some(joint_frames(f)?.offset_in_segment(joint, observed(t, f, m)?))
                };
                let (a, b) = (local(gap.before), local(gap.after));
                for f in gap.start..gap.end {
                    let offset = gap.between(a, b, f).unwrap_or(calibrated);
                    match joint_frames(f) {
                        Some(frames) => placed.push((f, frames.point(joint, offset))),
                        None => unfilled += 1,
                    }
                }
            }
        }
    }
    for &(f, p) in &placed {
        t.set(f, m, filled(p));
    }
    Ok((placed.len(), unfilled))
}

/// Velocity (mm per frame) at edge sample `f` of marker `m`, looking away from the gap
/// (`step` -1: the samples before `f`; +1: after it): the second-order one-sided difference
/// `(3 p0 - 4 p1 + p2) / 2` of the last three samples, the first-order one with two, None with one.
fn edge_velocity(t: &Trajectories, m: usize, f: usize, step: isize) -> Option<DVec3> {
    let at = |k: isize| {
        let g = f as isize + step * k;
        (g >= 0).then(|| observed(t, g as usize, m)).flatten()
    };
    let sign = -(step as f64);
    match (at(0), at(1), at(2)) {
        (Some(p0), Some(p1), Some(p2)) => Some((3.0 * p0 - 4.0 * p1 + p2) * 0.5 * sign),
        (Some(p0), Some(p1), None) => Some((p0 - p1) * sign),
        _ => None,
    }
}

/// The cubic Hermite fill of a gap with both edges; the secant slope stands in for an edge
/// velocity that cannot be measured (an edge sample alone).
fn spline(t: &Trajectories, m: usize, gap: &Gap) -> Option<Vec<(usize, DVec3)>> {
    let (a, b) = (gap.before?, gap.after?);
    let (pa, pb) = (observed(t, a, m)?, observed(t, b, m)?);
    let h = (b - a) as f64;
    let secant = (pb - pa) / h;
    let va = edge_velocity(t, m, a, -1).unwrap_or(secant);
    let vb = edge_velocity(t, m, b, 1).unwrap_or(secant);
    Some(
        (gap.start..gap.end)
            .map(|f| {
                let s = gap.fraction(f);
                let (s2, s3) = (s * s, s * s * s);
                let p = (2.0 * s3 - 3.0 * s2 + 1.0) * pa + (s3 - 2.0 * s2 + s) * h * va + (-2.0 * s3 + 3.0 * s2) * pb + (s3 - s2) * h * vb;
                (f, p)
            })
            .collect(),
    )
}

/// The donor `d`'s motion offset by the marker-to-donor vector of the edges, interpolated.
fn pattern(t: &Trajectories, m: usize, d: usize, gap: &Gap) -> Vec<(usize, DVec3)> {
    let offset = |edge: Option<usize>| {
        let f = edge?;
        Some(observed(t, f, m)? - t.get(f, d)?.position)
    };
    let (a, b) = (offset(gap.before), offset(gap.after));
    (gap.start..gap.end).filter_map(|f| Some((f, t.get(f, d)?.position + gap.between(a, b, f)?))).collect()
}

/// The cluster's rigid motion from reference frame `r` to frame `f` (`position_f = q * position_r
/// + t`), fitted to the cluster markers present in both; None with fewer than three.
fn cluster_motion(t: &Trajectories, members: &[usize], r: usize, f: usize) -> Option<(DQuat, DVec3)> {
    let (mut from, mut to) = (Vec::new(), Vec::new());
    for &c in members {
        if let (Some(x), Some(y)) = (t.get(r, c), t.get(f, c)) {
            from.push(x.position);
            to.push(y.position);
        }
    }
    if from.len() < MIN_CLUSTER_MARKERS {
        return None;
    }
    register(&from, &to)
}

/// The marker carried by its cluster: its place in the reference edge's cluster frame, measured at
/// each edge and interpolated, moved by each frame's cluster motion.
fn rigid_body(t: &Trajectories, m: usize, members: &[usize], gap: &Gap) -> Vec<(usize, DVec3)> {
    let Some(reference) = gap.before.or(gap.after) else { return Vec::new() };
    // The marker in the reference frame's coordinates, as each edge's cluster motion puts it back.
    let local = |edge: Option<usize>| {
        let f = edge?;
        let p = observed(t, f, m)?;
        let (q, shift) = cluster_motion(t, members, reference, f)?;
        Some(q.inverse() * (p - shift))
    };
    let (a, b) = (local(gap.before), local(gap.after));
    (gap.start..gap.end)
        .filter_map(|f| {
            let o = gap.between(a, b, f)?;
            let (q, shift) = cluster_motion(t, members, reference, f)?;
            Some((f, q * o + shift))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::edit::{apply_edit, Edit, EditContext, EditError, FrameSpan};

    fn at(p: DVec3) -> Option<MarkerSample> {
        Some(MarkerSample { position: p, source: Source::Trinocular, ident: Ident::Tracked, views: 3 })
    }

    /// A rigid square of four markers turning about z and moving along x, 40 frames; X is the
    /// fourth marker, cut in frames 10..30.
    fn turning_square() -> (Trajectories, Vec<DVec3>) {
        let corners = [DVec3::new(50.0, 0.0, 0.0), DVec3::new(0.0, 60.0, 0.0), DVec3::new(-50.0, 0.0, 30.0), DVec3::new(0.0, -40.0, 10.0)];
        let mut t = Trajectories::new(vec!["A".into(), "B".into(), "C".into(), "X".into()], 0, 40, 100.0);
        let mut truth = Vec::new();
        for f in 0..40 {
            let q = DQuat::from_rotation_z(0.05 * f as f64);
            let shift = DVec3::new(3.0 * f as f64, 0.0, 1000.0);
            for (i, c) in corners.iter().enumerate() {
                t.set(f, i, at(q * *c + shift));
            }
            truth.push(q * corners[3] + shift);
        }
        for f in 10..30 {
            t.set(f, 3, None);
        }
        (t, truth)
    }

    fn worst_error(t: &Trajectories, truth: &[DVec3], frames: std::ops::Range<usize>) -> f64 {
        frames.map(|f| t.get(f, 3).map_or(f64::INFINITY, |s| s.position.distance(truth[f]))).fold(0.0, f64::max)
    }

    #[test]
    fn a_rigid_cluster_carries_its_marker_exactly_and_the_fill_is_marked_predicted() {
        let (mut t, truth) = turning_square();
        let method = FillMethod::RigidBody { cluster: vec!["A".into(), "B".into(), "C".into(), "X".into()] };
        let edit = Edit::Fill { marker: "X".into(), frames: FrameSpan::new(0, 40), method };
        let out = apply_edit(&mut t, &edit, &EditContext::default()).unwrap();
        assert_eq!((out.filled, out.unfilled), (20, 0));
        assert!(worst_error(&t, &truth, 10..30) < 1e-9, "{}", worst_error(&t, &truth, 10..30));
        let s = t.get(15, 3).unwrap();
        assert_eq!((s.source, s.ident, s.views), (Source::Predicted, Ident::Predicted, 0));
        // A capture's predicted samples are a gap too: a fill replaces them.
        let (mut guessed, _) = turning_square();
        for f in 10..30 {
            guessed.set(f, 3, Some(MarkerSample { position: DVec3::ZERO, source: Source::Predicted, ident: Ident::Predicted, views: 0 }));
        }
        assert_eq!(apply_edit(&mut guessed, &edit, &EditContext::default()).unwrap().filled, 20);
        assert_eq!(guessed, t, "the fill of the predicted frames is the fill of the empty ones");
        assert_eq!(t.get(9, 3).unwrap().source, Source::Trinocular, "the edges are untouched");
    }

    #[test]
    fn the_spline_is_exact_on_a_parabola_and_pattern_fill_copies_its_donor() {
        let mut t = Trajectories::new(vec!["P".into(), "D".into()], 0, 30, 100.0);
        let path = |f: f64| DVec3::new(2.0 * f, 0.3 * f * f, 5.0);
        for f in 0..30 {
            t.set(f, 0, at(path(f as f64)));
            t.set(f, 1, at(path(f as f64) + DVec3::new(0.0, 0.0, 80.0)));
        }
        for f in 8..20 {
            t.set(f, 0, None);
        }
        let mut spline = t.clone();
        let fill = |t: &mut Trajectories, method| {
            apply_edit(t, &Edit::Fill { marker: "P".into(), frames: FrameSpan::new(0, 30), method }, &EditContext::default()).unwrap()
        };
        assert_eq!(fill(&mut spline, FillMethod::Spline).filled, 12);
        let mut pattern = t.clone();
        assert_eq!(fill(&mut pattern, FillMethod::Pattern { donor: "D".into() }).filled, 12);
        for f in 8..20 {
            assert!(spline.get(f, 0).unwrap().position.distance(path(f as f64)) < 1e-9, "spline at {f}");
            assert!(pattern.get(f, 0).unwrap().position.distance(path(f as f64)) < 1e-9, "pattern at {f}");
        }
    }

    #[test]
    fn only_missing_frames_of_the_range_are_filled_and_a_gap_with_one_edge_is_not_splined() {
        let (t, _) = turning_square();
        let mut part = t.clone();
        let cluster = vec!["A".into(), "B".into(), "C".into()];
        let edit = Edit::Fill { marker: "X".into(), frames: FrameSpan::new(5, 15), method: FillMethod::RigidBody { cluster } };
        assert_eq!(apply_edit(&mut part, &edit, &EditContext::default()).unwrap().filled, 5);
        assert!(part.get(14, 3).is_some() && part.get(15, 3).is_none());
        // The take ends inside the gap: the spline has one edge and leaves it, the pattern keeps
        // the one offset.
        let mut open = t.clone();
        for f in 30..40 {
            open.set(f, 3, None);
        }
        let spline = Edit::Fill { marker: "X".into(), frames: FrameSpan::new(0, 40), method: FillMethod::Spline };
        let out = apply_edit(&mut open, &spline, &EditContext::default()).unwrap();
        assert_eq!((out.filled, out.unfilled), (0, 30));
        let pattern = Edit::Fill { marker: "X".into(), frames: FrameSpan::new(0, 40), method: FillMethod::Pattern { donor: "A".into() } };
        assert_eq!(apply_edit(&mut open, &pattern, &EditContext::default()).unwrap().filled, 30);
        let two = Edit::Fill {
            marker: "X".into(),
            frames: FrameSpan::new(0, 40),
            method: FillMethod::RigidBody { cluster: vec!["A".into(), "B".into()] },
        };
        assert_eq!(
            apply_edit(&mut t.clone(), &two, &EditContext::default()).unwrap_err(),
            EditError::Fill(FillError::ClusterTooSmall { found: 2, needed: 3 })
        );
    }
}
