//! Automatic labelling (the paper's §4.3 "automatic initialisation", issue 21): find a calibrated
//! [`Subject`] among the anonymous 3-D points of a take's first frames, with no labels, in any
//! posture, and refuse a subject that is not there.
//!
//! In: the subject (skeleton, marker model with each marker's rigid offset in its segment and its
//! spread, the rigid marker pairs the calibration measured), and frame after frame the anonymous
//! points (triangulated from a 2-D take's centroids by the same free reconstruction capture
//! uses, or a 3-D input's points) with their triangulation noise. Out: [`AutoLabels`], first-frame
//! [`Label`]s for the first frame where the subject is found, or an [`AutoLabelError`] saying
//! how far the best hypothesis was from fitting.
//!
//! Algorithm, per frame:
//! 1. *Units.* The subject's markers are joined into rigid units: two markers are linked when
//!    the calibration measured their distance constant (a rigid pair, with its spread) or when
//!    one segment carries both (their offsets' distance, the offsets' spreads). Each connected
//!    group of three or more is a unit (a head with its neck markers, a forearm with its hand, a
//!    shank with its foot); the rest are labelled in step 4. A gym that left a joint still
//!    measures pairs across it rigid that a bent joint breaks, so the search runs twice: once
//!    with every measured pair, once with only those the skeleton keeps rigid within its joint
//!    limits, and the better labelling (lower score) is kept.
//! 2. *Unit hypotheses (interpretation tree).* A unit's markers are taken in order, each next
//!    marker linked to as many placed ones as possible; a marker takes a point only when every
//!    link to a placed marker keeps its distance within `gate_sigmas` standard deviations
//!    (the pair's spread and both points' triangulation noise), or is left missing at the cost
//!    of a marker at the gate. Every segment of the unit with three or more placed markers is
//!    then registered with a proper rigid motion (signed, [`register`]) from its markers' offsets
//!    onto their points, and each must lie within its gate: four non-coplanar markers and their
//!    mirror image keep every distance but not one proper motion, so a mirrored segment is
//!    refused. The best `keep_per_unit` hypotheses (sum of squared normalised errors) are kept.
//! 3. *Assembly (beam search).* Units are combined, largest first, keeping the
//!    `beam_width` best partial assemblies: a point serves one marker, and two markers of different
//!    units lie no farther apart than the skeleton can reach (their offsets plus the bones between
//!    their segments, [`Skeleton::path`]). A unit may stay unplaced, at the cost of all its
//!    markers at the gate.
//! 4. *Skeleton check.* The best `fitted_assemblies` assemblies are each fitted by the skeleton
//!    (the automatic initial posture of [`initial_pose`], then the limited Levenberg-Marquardt fit:
//!    bone lengths and joint limits hold); then, for `fit_rounds` rounds, step 5 grows the
//!    labelling, every marker takes the point nearest where the fitted skeleton carries it
//!    (Hungarian on the normalised distance within the gate and capture's joint-model gates; a
//!    marker keeps its own point unless the exchange lowers the total) and the skeleton is fitted
//!    again. Any marker the fit misses by more than its gate loses its label. The best round of
//!    the assembly with the least total normalised error wins.
//! 5. *Growth.* In each round of step 4, a segment with markers still unlabelled is looked
//!    for from its joint centre, where the fitted skeleton puts it from its parent's markers:
//!    each marker lies at its offset's length from it, and the proper rigid motion of the
//!    centre and the markers must fit (an arm whose segments carry two markers each is found
//!    segment by segment down the chain).
//!
//! Acceptance: the winner is taken when it labels at least `min_labelled_fraction` of the
//! subject's markers and the RMS of their normalised errors is at most `max_normalised_rms`.
//! Each error is normalised by the marker's own spread as calibrated (and the noise), so for
//! the right subject the RMS is about 1 whatever the marker set; another performer's subject
//! (other offsets and bone lengths) or another marker set finds too few markers within its
//! gates, or leaves a larger RMS. A frame that fails is followed by the next, up to `frames` frames (the start
//! of a take may hide part of the body), and the whole is refused when none passes.

use glam::DVec3;

use crate::calibration::subject::Subject;
use crate::capture::config::CaptureConfig;
use crate::capture::initial_pose::initial_pose;
use crate::capture::model::{carrying_mask, is_rigid, marker_target, model_cost, placements};
use crate::geometry::camera::Camera;
use crate::geometry::rigid_registration::register;
use crate::io::centroids::Centroids;
use crate::io::labels::Label;
use crate::io::trajectories::{Ident, Source, Trajectories};
use crate::skeleton::fitting::{target_error_mm, FitConfig, FitError, Fitter, Target};
use crate::skeleton::kinematics::{forward_kinematics, forward_kinematics_into, JointFrames};
use crate::skeleton::{Pose, Skeleton};
use crate::stereo::triangulation::{reconstruct_free, FrameIndex, StereoRig};
use crate::tracking::assignment::assign;

/// Tolerances and limits of the automatic labelling.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct AutoLabelConfig {
    /// Every gate, in standard deviations of the quantity gated (a pair's distance, a marker's
    /// offset, a fit's residual). 4: a right marker falls outside with a probability under 1e-3
    /// for a Gaussian error, and the spreads come from the subject's own calibration.
    pub gate_sigmas: f64,
    /// Smallest standard deviation of any gated quantity, mm: a spread measured as 0.3 mm on a
    /// still gym (a head marker pair) is not kept to in a fast motion; 1 mm is about the centroid
    /// jitter of a 14 mm marker seen from 3-4 m.
    pub min_sigma_mm: f64,
    /// Hypotheses kept per unit.
    pub keep_per_unit: usize,
    /// Partial assemblies kept while the units are combined.
    pub beam_width: usize,
    /// Complete assemblies checked by the skeleton fit.
    pub fitted_assemblies: usize,
    /// A unit hypothesis may leave at most this fraction of the unit's markers missing (occluded).
    pub max_missing_fraction: f64,
    /// The labelling is accepted when it labels at least this fraction of the subject's markers
    /// (capture identifies the others by the skeleton in the next frames, as it does markers
    /// hidden in a labelled first frame). Measured on the matrix's karate, HDM05 bd, Delaware
    /// running and Qualisys takes (ring8, seed 1): the right subject labels 93-98% in frame 0,
    /// another performer's (with the same or another marker set) at most 70%, a loosely calibrated
    /// subject (Delaware's, 20 mm offset spreads) fitting a quarter of another set's points
    /// within its wide gates; 0.85 lies between …
    pub min_labelled_fraction: f64,
    /// … and the RMS of their normalised fit errors is at most this. For the right subject each
    /// normalised error has an RMS of about 1 (the spreads were measured on the subject; 0.3-1.4
    /// measured on the matrix takes); 2 allows a motion twice as loose as the calibration's.
    pub max_normalised_rms: f64,
    /// Frames tried from the start before the subject is refused.
    pub frames: usize,
    /// Rounds of relabelling every marker by the fitted skeleton and fitting again.
    pub fit_rounds: usize,
    /// Nodes of one unit's interpretation tree visited at most (a bound on the time the search
    /// can take on a frame full of ghosts).
    pub max_tree_nodes: usize,
}

impl Default for AutoLabelConfig {
    fn default() -> Self {
        Self {
            gate_sigmas: 4.0,
            min_sigma_mm: 1.0,
            keep_per_unit: 8,
            beam_width: 64,
            fitted_assemblies: 24,
            max_missing_fraction: 0.34,
            min_labelled_fraction: 0.85,
            max_normalised_rms: 2.0,
            frames: 10,
            fit_rounds: 3,
            max_tree_nodes: 200_000,
        }
    }
}

/// The first-frame labels found.
#[derive(Debug, Clone, PartialEq)]
pub struct AutoLabels {
    /// The frame they label (the first frame tried that passed).
    pub frame: usize,
    pub labels: Vec<Label>,
    /// Subject markers labelled, of `markers`.
    pub labelled: usize,
    pub markers: usize,
    /// RMS of the labelled markers' normalised fit errors.
    pub normalised_rms: f64,
    /// RMS of their fit errors, mm.
    pub residual_rms_mm: f64,
    /// Triangulation noise assumed for the frame's points, mm.
    pub point_sigma_mm: f64,
    /// Wall time of the search, seconds.
    pub seconds: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum AutoLabelError {
    #[error(
        "subject `{subject}` was not found in frames {first}..{end}: at best {labelled} of {markers} markers fit it (at least {needed} needed) with normalised residual {rms:.1} (at most {max_rms:.1}); is this the performer's subject, with this marker set? (give --labels FILE to label by hand)"
    )]
    NotFound { subject: String, first: usize, end: usize, labelled: usize, markers: usize, needed: usize, rms: f64, max_rms: f64 },
    #[error(transparent)]
    Fit(#[from] FitError),
}

/// A frame's anonymous points and their triangulation noise.
#[derive(Debug, Clone, Default)]
pub struct FramePoints {
    pub points: Vec<DVec3>,
    /// Standard deviation of a point's position, mm (0 for 3-D input, whose noise the subject's
    /// spreads, calibrated on the same kind of data, already hold).
    pub sigma_mm: f64,
}

/// The anonymous points of frame `frame` of a 2-D take: the free reconstruction capture starts
/// from, and their noise from the view geometry (the median over trinocular points of their RMS
/// reprojection residual times their depth over the focal length).
pub fn triangulate_frame(cameras: &[Camera], centroids: &Centroids, frame: usize, config: &CaptureConfig) -> FramePoints {
    let mut store = Centroids::with_capacity(cameras.len(), centroids.frame_range(frame).len());
    for (c, camera) in cameras.iter().enumerate() {
        store.push_cell(centroids.points(frame, c).map(|p| camera.undistort_pixel(p)));
    }
    let mut index = FrameIndex::default();
    index.build(cameras, &store, 0);
    let points = reconstruct_free(cameras, &StereoRig::new(cameras), &store, &mut index, &config.triangulation);
    let mut noise: Vec<f64> = points
        .iter()
        .filter(|p| p.is_trinocular() && p.rms_px.is_finite())
        .filter_map(|p| {
            let (camera, _) = p.views.as_slice().first().copied()?;
            let camera = cameras.get(camera as usize)?;
            let depth = camera.camera_from_world(p.position).z;
            Some(p.rms_px * depth / camera.intrinsics.x_axis.x)
        })
        .collect();
    noise.sort_by(f64::total_cmp);
    let sigma_mm = noise.get(noise.len() / 2).copied().unwrap_or(0.0);
    FramePoints { points: points.iter().map(|p| p.position).collect(), sigma_mm }
}

/// Label the subject automatically in the first frames `frames` (see the module docs):
/// `points(f)` gives frame f's anonymous points.
pub fn auto_label(
    subject: &Subject,
    frames: std::ops::Range<usize>,
    points: &mut dyn FnMut(usize) -> FramePoints,
    capture: &CaptureConfig,
    config: &AutoLabelConfig,
) -> Result<AutoLabels, AutoLabelError> {
    let clock = std::time::Instant::now();
    let searchers = [Links::Measured, Links::SkeletonRigid].map(|links| Searcher::new(subject, capture, config, links));
    let end = frames.end.min(frames.start + config.frames.max(1));
    let n = subject.markers.len();
    let needed = ((config.min_labelled_fraction * n as f64).ceil() as usize).max(3);
    let mut best: Option<FrameLabelling> = None;
    for frame in frames.start..end {
        let frame_points = points(frame);
        let mut found: Option<FrameLabelling> = None;
        for searcher in &searchers {
            if let Some(f) = searcher.label_frame(&frame_points)? {
                if found.as_ref().is_none_or(|b| f.score < b.score) {
                    found = Some(f);
                }
            }
        }
        let Some(found) = found else { continue };
        if found.labelled() >= needed && found.normalised_rms <= config.max_normalised_rms {
            let labels = found
                .assignment
                .iter()
                .enumerate()
                .filter_map(|(m, k)| {
                    let k = (*k)?;
                    let marker = &subject.markers[m];
                    Some(Label {
                        marker: marker.name.clone(),
                        joint: subject.skeleton.joints()[marker.joint].name.clone(),
                        position: frame_points.points[k],
                    })
                })
                .collect();
            return Ok(AutoLabels {
                frame,
                labels,
                labelled: found.labelled(),
                markers: n,
                normalised_rms: found.normalised_rms,
                residual_rms_mm: found.residual_rms_mm,
                point_sigma_mm: frame_points.sigma_mm,
                seconds: clock.elapsed().as_secs_f64(),
            });
        }
        if best.as_ref().is_none_or(|b| found.score < b.score) {
            best = Some(found);
        }
    }
    Err(AutoLabelError::NotFound {
        subject: subject.name.clone(),
        first: frames.start,
        end,
        labelled: best.as_ref().map_or(0, FrameLabelling::labelled),
        markers: n,
        needed,
        rms: best.as_ref().map_or(f64::INFINITY, |b| b.normalised_rms),
        max_rms: config.max_normalised_rms,
    })
}

/// Mark the samples of a run's first frame that the labels placed as decided by the automatic
/// labelling (`ident` = `auto`, take-format.md).
pub fn mark_first_frame_auto(trajectories: &mut Trajectories) {
    if trajectories.frame_count() == 0 {
        return;
    }
    for m in 0..trajectories.marker_count() {
        if let Some(mut s) = trajectories.get(0, m).copied() {
            if s.ident == Ident::Label {
                s.ident = Ident::Auto;
                trajectories.set(0, m, Some(s));
            }
        }
    }
}

/// One frame's labelling: per subject marker the point it takes.
#[derive(Debug, Clone)]
struct FrameLabelling {
    assignment: Vec<Option<usize>>,
    /// Σ over the subject's markers of the squared normalised error (capped at the gate), a
    /// missing marker counting as one at the gate.
    score: f64,
    normalised_rms: f64,
    residual_rms_mm: f64,
}

impl FrameLabelling {
    fn labelled(&self) -> usize {
        self.assignment.iter().flatten().count()
    }
}

/// A link of a unit: an earlier marker (its index into the unit) whose distance to the later one holds.
#[derive(Debug, Clone, Copy)]
struct Link {
    a: usize,
    distance_mm: f64,
    spread_mm: f64,
}

/// A rigid unit of markers (module docs, step 1).
#[derive(Debug, Clone)]
struct Unit {
    /// Subject marker indices, in the order the interpretation tree places them.
    markers: Vec<usize>,
    /// Links, by the later marker's position in `markers`: `links[i]` are those to earlier ones.
    links: Vec<Vec<Link>>,
    /// Segments of the unit carrying three or more of its markers: (positions in `markers`).
    segments: Vec<Vec<usize>>,
}

/// A placement of one unit.
#[derive(Debug, Clone)]
struct UnitHypothesis {
    /// Per unit marker, its point.
    points: Vec<Option<usize>>,
    /// Σ squared normalised errors plus the missing markers' penalty.
    score: f64,
}

/// Which of the calibration's rigid pairs link a unit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Links {
    /// Every pair the gym measured rigid: large units (a whole leg, a trunk with its head) that
    /// place many markers at once, when the take bends no joint the gym left still.
    Measured,
    /// Only the pairs the skeleton keeps rigid within its joint limits ([`flex_mm`]): smaller
    /// units that hold in any posture.
    SkeletonRigid,
}

/// What the search derives from the subject once.
struct Searcher<'s> {
    subject: &'s Subject,
    capture: &'s CaptureConfig,
    config: &'s AutoLabelConfig,
    units: Vec<Unit>,
    /// Per pair of subject markers, the farthest apart the skeleton can carry them, mm.
    reach_mm: Vec<f64>,
}

impl<'s> Searcher<'s> {
    fn new(subject: &'s Subject, capture: &'s CaptureConfig, config: &'s AutoLabelConfig, links: Links) -> Self {
        let n = subject.markers.len();
        let markers = &subject.markers;
        // Links: measured rigid pairs, and segment-mates by their offsets.
        let mut pair: Vec<Option<(f64, f64)>> = vec![None; n * n];
        for a in 0..n {
            for p in subject.partners.of(a) {
                let sigma = p.spread_mm.max(config.min_sigma_mm);
                let keep = match links {
                    Links::Measured => true,
                    Links::SkeletonRigid => flex_mm(&subject.skeleton, &markers[a], &markers[p.marker]) <= config.gate_sigmas * sigma,
                };
                if keep {
                    pair[a * n + p.marker] = Some((p.distance_mm, p.spread_mm));
                }
            }
        }
        for a in 0..n {
            for b in 0..n {
                if a != b && pair[a * n + b].is_none() && markers[a].segment_joint == markers[b].segment_joint {
                    let (ma, mb) = (&markers[a], &markers[b]);
                    let spread = (ma.offset_spread_mm.powi(2) + mb.offset_spread_mm.powi(2)).sqrt();
                    if is_rigid(ma, capture) && is_rigid(mb, capture) {
                        pair[a * n + b] = Some((ma.offset_in_segment.distance(mb.offset_in_segment), spread));
                    }
                }
            }
        }
        // Connected groups.
        let mut group: Vec<usize> = (0..n).collect();
        fn root(group: &mut [usize], mut i: usize) -> usize {
            while group[i] != i {
                group[i] = group[group[i]];
                i = group[i];
            }
            i
        }
        for a in 0..n {
            for b in 0..n {
                if pair[a * n + b].is_some() {
                    let (ra, rb) = (root(&mut group, a), root(&mut group, b));
                    group[ra] = rb;
                }
            }
        }
        let mut units = Vec::new();
        for r in 0..n {
            let members: Vec<usize> = (0..n).filter(|&m| root(&mut group, m) == r).collect();
            if members.len() < 3 {
                continue;
            }
            // Order: the best-linked marker first, then always the one with most links to those
            // placed (ties: the tighter links).
            let links_to = |m: usize, placed: &[usize]| placed.iter().filter(|&&p| pair[m * n + p].is_some()).count();
            let mut order: Vec<usize> = Vec::with_capacity(members.len());
            let mut left = members.clone();
            while !left.is_empty() {
                let pick = (0..left.len())
                    .max_by_key(|&i| {
                        let m = left[i];
                        let count = if order.is_empty() { links_to(m, &members) } else { links_to(m, &order) };
                        (count, std::cmp::Reverse(i))
                    })
                    .expect("non-empty");
                order.push(left.remove(pick));
            }
            let links: Vec<Vec<Link>> = (0..order.len())
                .map(|i| {
                    (0..i)
                        .filter_map(|j| pair[order[i] * n + order[j]].map(|(distance_mm, spread_mm)| Link { a: j, distance_mm, spread_mm }))
                        .collect()
                })
                .collect();
            let mut segments: Vec<Vec<usize>> = Vec::new();
            let mut joints: Vec<usize> = order.iter().map(|&m| markers[m].segment_joint).collect();
            joints.sort_unstable();
            joints.dedup();
            for joint in joints {
                let on: Vec<usize> = (0..order.len())
                    .filter(|&i| markers[order[i]].segment_joint == joint && is_rigid(&markers[order[i]], capture))
                    .collect();
                if on.len() >= 3 {
                    segments.push(on);
                }
            }
            units.push(Unit { markers: order, links, segments });
        }
        units.sort_by_key(|u| std::cmp::Reverse(u.markers.len()));
        // Reach: offsets plus the bones between the segments.
        let skeleton = &subject.skeleton;
        let mut reach_mm = vec![0.0; n * n];
        for a in 0..n {
            for b in 0..n {
                let (up, down) = skeleton.path(markers[a].segment_joint, markers[b].segment_joint);
                let bones: f64 = up.iter().chain(&down).map(|&j| skeleton.bone_length(j)).sum();
                reach_mm[a * n + b] = markers[a].offset_in_segment.length() + markers[b].offset_in_segment.length() + bones;
            }
        }
        Self { subject, capture, config, units, reach_mm }
    }

    fn sigma(&self, spread_mm: f64) -> f64 {
        spread_mm.max(self.config.min_sigma_mm)
    }

    /// The best labelling of one frame, None when no unit could be placed.
    fn label_frame(&self, frame: &FramePoints) -> Result<Option<FrameLabelling>, FitError> {
        let hypotheses: Vec<Vec<UnitHypothesis>> = self.units.iter().map(|u| self.unit_hypotheses(u, frame)).collect();
        let assemblies = self.assemble(&hypotheses, frame);
        let mut best: Option<FrameLabelling> = None;
        for assembly in assemblies.iter().take(self.config.fitted_assemblies) {
            let mut assignment = vec![None; self.subject.markers.len()];
            for (u, choice) in assembly.choices.iter().enumerate() {
                if let Some(h) = choice {
                    for (i, k) in hypotheses[u][*h].points.iter().enumerate() {
                        assignment[self.units[u].markers[i]] = *k;
                    }
                }
            }
            if let Some(found) = self.fit_check(assignment, frame)? {
                if best.as_ref().is_none_or(|b| found.score < b.score) {
                    best = Some(found);
                }
            }
        }
        Ok(best)
    }

    /// A unit's best placements on the frame's points (module docs, step 2).
    fn unit_hypotheses(&self, unit: &Unit, frame: &FramePoints) -> Vec<UnitHypothesis> {
        let gate = self.config.gate_sigmas;
        let noise2 = 2.0 * frame.sigma_mm * frame.sigma_mm;
        let size = unit.markers.len();
        let max_missing = ((self.config.max_missing_fraction * size as f64).floor() as usize).min(size - 3);
        let mut search = TreeSearch {
            unit,
            points: &frame.points,
            gate,
            noise2,
            min_sigma: self.config.min_sigma_mm,
            max_missing,
            keep: self.config.keep_per_unit.max(1),
            nodes_left: self.config.max_tree_nodes,
            chosen: vec![None; size],
            used: vec![false; frame.points.len()],
            found: Vec::new(),
        };
        search.descend(0, 0.0, 0);
        let mut found = search.found;
        // Handedness: each segment of three or more placed markers under one proper motion.
        found.retain_mut(|h| match self.segment_residuals(unit, h, frame) {
            Some(extra) => {
                h.score += extra;
                true
            }
            None => false,
        });
        found.sort_by(|a, b| a.score.total_cmp(&b.score));
        found
    }

    /// Σ squared normalised residuals of the unit's segments registered from their offsets, or
    /// None when a marker of one lies beyond its gate.
    fn segment_residuals(&self, unit: &Unit, h: &UnitHypothesis, frame: &FramePoints) -> Option<f64> {
        let mut total = 0.0;
        for segment in &unit.segments {
            let placed: Vec<usize> = segment.iter().copied().filter(|&i| h.points[i].is_some()).collect();
            if placed.len() < 3 {
                continue;
            }
            let marker = |i: usize| &self.subject.markers[unit.markers[i]];
            let from: Vec<DVec3> = placed.iter().map(|&i| marker(i).offset_in_segment).collect();
            let to: Vec<DVec3> = placed.iter().map(|&i| frame.points[h.points[i].expect("placed")]).collect();
            let Some((q, t)) = register(&from, &to) else { continue };
            for (k, &i) in placed.iter().enumerate() {
                let sigma = self.sigma((marker(i).offset_spread_mm.powi(2) + frame.sigma_mm.powi(2)).sqrt());
                let e = (q * from[k] + t).distance(to[k]) / sigma;
                if e > self.config.gate_sigmas {
                    return None;
                }
                total += e * e;
            }
        }
        Some(total)
    }

    /// Combine the units' hypotheses (module docs, step 3), best first.
    fn assemble(&self, hypotheses: &[Vec<UnitHypothesis>], frame: &FramePoints) -> Vec<Assembly> {
        let g2 = self.config.gate_sigmas * self.config.gate_sigmas;
        let n = self.subject.markers.len();
        let mut beam = vec![Assembly { choices: Vec::new(), used: vec![false; frame.points.len()], placed: Vec::new(), score: 0.0 }];
        for (u, unit) in self.units.iter().enumerate() {
            let mut next: Vec<Assembly> = Vec::new();
            for state in &beam {
                let mut skip = state.clone();
                skip.choices.push(None);
                skip.score += g2 * unit.markers.len() as f64;
                next.push(skip);
                for (h, hypothesis) in hypotheses[u].iter().enumerate() {
                    let ours: Vec<(usize, usize)> =
                        hypothesis.points.iter().enumerate().filter_map(|(i, k)| k.map(|k| (unit.markers[i], k))).collect();
                    if ours.iter().any(|&(_, k)| state.used[k]) {
                        continue;
                    }
                    let reachable = ours.iter().all(|&(a, ka)| {
                        state.placed.iter().all(|&(b, kb)| {
                            let slack = self.config.gate_sigmas * self.sigma(frame.sigma_mm) * 2.0;
                            frame.points[ka].distance(frame.points[kb]) <= self.reach_mm[a * n + b] + slack
                        })
                    });
                    if !reachable {
                        continue;
                    }
                    let mut grown = state.clone();
                    grown.choices.push(Some(h));
                    for &(m, k) in &ours {
                        grown.used[k] = true;
                        grown.placed.push((m, k));
                    }
                    grown.score += hypothesis.score;
                    next.push(grown);
                }
            }
            next.sort_by(|a, b| a.score.total_cmp(&b.score));
            next.truncate(self.config.beam_width.max(1));
            beam = next;
        }
        beam
    }

    /// Fit the skeleton to an assembly, label the other markers by the fitted skeleton, fit
    /// again and score (module docs, step 4). None when too few markers place the skeleton.
    fn fit_check(&self, mut assignment: Vec<Option<usize>>, frame: &FramePoints) -> Result<Option<FrameLabelling>, FitError> {
        let subject = self.subject;
        let skeleton: &Skeleton = &subject.skeleton;
        let markers = &subject.markers;
        let n = markers.len();
        if assignment.iter().flatten().count() < self.capture.min_fit_markers.max(3) {
            return Ok(None);
        }
        let mut fitter = Fitter::new(skeleton, &carrying_mask(subject))?;
        let fit_config = FitConfig { max_iterations: 100, posture_prior_mm_per_rad: 0.0, ..self.capture.fit.clone() };
        let targets_of = |assignment: &[Option<usize>]| -> Vec<(usize, Target)> {
            (0..n)
                .filter_map(|m| {
                    let k = assignment[m]?;
                    Some((
                        m,
                        marker_target(&markers[m], is_rigid(&markers[m], self.capture), self.capture, frame.points[k], Source::Trinocular),
                    ))
                })
                .collect()
        };
        let seen: Vec<Option<DVec3>> = assignment.iter().map(|k| k.map(|k| frame.points[k])).collect();
        let Some(mut pose) = initial_pose(skeleton, &placements(subject), &seen) else { return Ok(None) };
        let targets: Vec<Target> = targets_of(&assignment).into_iter().map(|(_, t)| t).collect();
        fitter.fit_cold(&targets, &mut pose, &fit_config)?;
        let mut frames = JointFrames::default();
        forward_kinematics_into(skeleton, &pose, &mut frames).map_err(FitError::from)?;
        // Every marker then takes the point nearest where the fitted skeleton carries it
        // (Hungarian on the normalised distance, within the gate; a marker keeps its own point
        // at no more than the gate's cost, so it yields it only to a better assignment), and the
        // skeleton is fitted again: a limb the units left unplaced comes nearer its markers, and
        // two markers of one segment exchanged by their distances are told apart by where the
        // joints on either side hold the segment. The best-scoring round is kept.
        let g = self.config.gate_sigmas;
        let mut best = self.score(&assignment, &targets_of(&assignment), &frames, frame);
        for _ in 0..self.config.fit_rounds.max(1) {
            if self.grow(&mut assignment, &frames, frame) {
                let plain: Vec<Target> = targets_of(&assignment).into_iter().map(|(_, t)| t).collect();
                fitter.fit(&plain, &mut pose, &fit_config)?;
                forward_kinematics_into(skeleton, &pose, &mut frames).map_err(FitError::from)?;
            }
            let points = frame.points.len();
            let mut cost = vec![f64::INFINITY; n * points];
            for m in 0..n {
                let sigma = self.marker_sigma(m, frame);
                let carried = frames.point(markers[m].segment_joint, markers[m].offset_in_segment);
                for k in 0..points {
                    let e = frame.points[k].distance(carried) / sigma;
                    if assignment[m] == Some(k) {
                        cost[m * points + k] = e.min(g);
                    } else if e <= g && model_cost(&markers[m], self.capture, &frames, frame.points[k]).is_finite() {
                        cost[m * points + k] = e;
                    }
                }
            }
            let relabelled = assign(n, points, &cost);
            if relabelled == assignment {
                break;
            }
            assignment = relabelled;
            let plain: Vec<Target> = targets_of(&assignment).into_iter().map(|(_, t)| t).collect();
            if plain.len() < self.capture.min_fit_markers.max(3) {
                break;
            }
            fitter.fit(&plain, &mut pose, &fit_config)?;
            forward_kinematics_into(skeleton, &pose, &mut frames).map_err(FitError::from)?;
            let scored = self.score(&assignment, &targets_of(&assignment), &frames, frame);
            if scored.score < best.score {
                best = scored;
            }
        }
        Ok(Some(best))
    }

    /// Label the unlabelled markers of each segment from its joint centre, where the fitted
    /// skeleton puts it (its parent's markers hold it; a segment's own markers are not needed):
    /// each marker lies at its offset's length from that centre, and at its offsets' distances
    /// from its labelled segment-mates. The combination of free points that the proper rigid
    /// motion of {centre, markers} fits best is taken when it fits within the gates and no other
    /// comes within one gate of it (a lone marker needs a lone candidate). Returns whether any
    /// marker was labelled.
    fn grow(&self, assignment: &mut [Option<usize>], frames: &JointFrames, frame: &FramePoints) -> bool {
        let markers = &self.subject.markers;
        let g = self.config.gate_sigmas;
        let mut used = vec![false; frame.points.len()];
        for k in assignment.iter().flatten() {
            used[*k] = true;
        }
        let mut segments: Vec<usize> = markers.iter().map(|m| m.segment_joint).collect();
        segments.sort_unstable();
        segments.dedup();
        let centre_sigma = self.sigma(self.subject.file.marker_residual_rms_mm);
        let mut changed = false;
        for segment in segments {
            let on: Vec<usize> = (0..markers.len()).filter(|&m| markers[m].segment_joint == segment).collect();
            let open: Vec<usize> = on.iter().copied().filter(|&m| assignment[m].is_none()).collect();
            if open.is_empty() {
                continue;
            }
            let placed: Vec<usize> = on.iter().copied().filter(|&m| assignment[m].is_some()).collect();
            let centre = frames.positions[segment];
            let sigma = |m: usize| self.marker_sigma(m, frame);
            let candidates: Vec<Vec<usize>> = open
                .iter()
                .map(|&m| {
                    let o = markers[m].offset_in_segment;
                    let mut c: Vec<(f64, usize)> = (0..frame.points.len())
                        .filter(|&k| !used[k])
                        .filter_map(|k| {
                            let p = frame.points[k];
                            let mut e2 = ((p.distance(centre) - o.length()) / (sigma(m).powi(2) + centre_sigma.powi(2)).sqrt()).powi(2);
                            for &l in &placed {
                                let pl = frame.points[assignment[l].expect("placed")];
                                let s = (sigma(m).powi(2) + sigma(l).powi(2)).sqrt();
                                e2 += ((p.distance(pl) - o.distance(markers[l].offset_in_segment)) / s).powi(2);
                            }
                            (e2 <= g * g * (1 + placed.len()) as f64).then_some((e2, k))
                        })
                        .collect();
                    c.sort_by(|a, b| a.0.total_cmp(&b.0));
                    c.truncate(6);
                    c.into_iter().map(|(_, k)| k).collect()
                })
                .collect();
            // Every combination (a marker may stay open), scored by the rigid fit.
            let mut best: Option<(f64, Vec<Option<usize>>)> = None;
            let mut second = f64::INFINITY;
            let mut choice: Vec<Option<usize>> = vec![None; open.len()];
            let mut count = 0usize;
            loop {
                // Next combination (odometer over candidates plus "open").
                let mut i = 0;
                loop {
                    if i == open.len() {
                        break;
                    }
                    let next = match choice[i] {
                        None => candidates[i].first().copied(),
                        Some(k) => candidates[i].iter().position(|&c| c == k).and_then(|x| candidates[i].get(x + 1).copied()),
                    };
                    choice[i] = next;
                    if next.is_some() {
                        break;
                    }
                    i += 1;
                }
                if i == open.len() || count > 4096 {
                    break;
                }
                count += 1;
                let new: Vec<(usize, usize)> = open.iter().zip(&choice).filter_map(|(&m, k)| k.map(|k| (m, k))).collect();
                let mut points: Vec<usize> = new.iter().map(|&(_, k)| k).collect();
                points.sort_unstable();
                points.dedup();
                if points.len() < new.len() {
                    continue;
                }
                let all: Vec<(usize, usize)> =
                    placed.iter().map(|&m| (m, assignment[m].expect("placed"))).chain(new.iter().copied()).collect();
                let score = if all.len() >= 2 {
                    let from: Vec<DVec3> =
                        std::iter::once(DVec3::ZERO).chain(all.iter().map(|&(m, _)| markers[m].offset_in_segment)).collect();
                    let to: Vec<DVec3> = std::iter::once(centre).chain(all.iter().map(|&(_, k)| frame.points[k])).collect();
                    let Some((q, t)) = register(&from, &to) else { continue };
                    let mut total = 0.0;
                    let mut within = true;
                    for (x, (f, p)) in from.iter().zip(&to).enumerate() {
                        let s = if x == 0 { centre_sigma } else { sigma(all[x - 1].0) };
                        let e = (q * *f + t).distance(*p) / s;
                        within &= e <= g;
                        total += e * e;
                    }
                    if !within {
                        continue;
                    }
                    total
                } else {
                    // A lone marker: only its distance from the centre says anything.
                    let x = choice.iter().position(Option::is_some).expect("one new marker");
                    if candidates[x].len() != 1 {
                        continue;
                    }
                    0.0
                } + g * g * (open.len() - new.len()) as f64;
                match &best {
                    Some((b, _)) if score >= *b => second = second.min(score),
                    _ => {
                        if let Some((b, _)) = &best {
                            second = second.min(*b);
                        }
                        best = Some((score, choice.clone()));
                    }
                }
            }
            if let Some((score, choice)) = best {
                if second - score < g {
                    continue;
                }
                for (&m, k) in open.iter().zip(&choice) {
                    if let Some(k) = *k {
                        assignment[m] = Some(k);
                        used[k] = true;
                        changed = true;
                    }
                }
            }
        }
        changed
    }

    /// Standard deviation of marker m's fit error, mm: its calibrated spread (offset or sphere,
    /// as capture models it), the point's noise and the calibration's own fit residual.
    fn marker_sigma(&self, m: usize, frame: &FramePoints) -> f64 {
        let marker = &self.subject.markers[m];
        let spread = if is_rigid(marker, self.capture) { marker.offset_spread_mm } else { marker.sphere_spread_mm };
        self.sigma((spread * spread + frame.sigma_mm * frame.sigma_mm + self.subject.file.marker_residual_rms_mm.powi(2)).sqrt())
    }

    /// Score an assignment under the skeleton posed in `frames`: a marker the fit misses by more
    /// than its gate loses its label.
    fn score(
        &self,
        assignment: &[Option<usize>],
        targets: &[(usize, Target)],
        frames: &JointFrames,
        frame: &FramePoints,
    ) -> FrameLabelling {
        let n = self.subject.markers.len();
        let g = self.config.gate_sigmas;
        let mut assignment = assignment.to_vec();
        let (mut score, mut sq_norm, mut sq_mm, mut count) = (0.0, 0.0, 0.0, 0usize);
        for (m, target) in targets {
            let e_mm = target_error_mm(frames, target);
            let e = e_mm / self.marker_sigma(*m, frame);
            if e > g {
                assignment[*m] = None;
                continue;
            }
            score += e * e;
            sq_norm += e * e;
            sq_mm += e_mm * e_mm;
            count += 1;
        }
        score += g * g * (n - count) as f64;
        let rms = |sq: f64| if count > 0 { (sq / count as f64).sqrt() } else { f64::INFINITY };
        FrameLabelling { assignment, score, normalised_rms: rms(sq_norm), residual_rms_mm: rms(sq_mm) }
    }
}

/// How much the distance between two markers can change as the joints between their segments
/// turn within their limits, mm: the sum over those joints of the range of the distance with the
/// joint at each corner and the middle of its limits (the others neutral). A pair the
/// calibration measured rigid links a unit only when the skeleton keeps it so: a gym that left a
/// knee straight measures a thigh marker rigid to a shin marker, which no bent knee keeps.
fn flex_mm(skeleton: &Skeleton, a: &crate::calibration::subject::SubjectMarker, b: &crate::calibration::subject::SubjectMarker) -> f64 {
    let (up, down) = skeleton.path(a.segment_joint, b.segment_joint);
    let mut total = 0.0;
    for &j in up.iter().chain(&down) {
        let dofs = &skeleton.joints()[j].dofs;
        let limits = dofs.limits_rad();
        let count = dofs.count().min(limits.len());
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for corner in 0..3usize.pow(count as u32) {
            let mut c = [0.0; 3];
            for (d, value) in c.iter_mut().enumerate().take(count) {
                let [l, h] = limits[d];
                *value = [l, 0.5 * (l + h), h][(corner / 3usize.pow(d as u32)) % 3];
            }
            let mut pose = Pose::rest(skeleton);
            pose.rotations[j] = dofs.from_coordinates(c);
            let Ok(frames) = forward_kinematics(skeleton, &pose) else { return f64::INFINITY };
            let d = frames.point(a.segment_joint, a.offset_in_segment).distance(frames.point(b.segment_joint, b.offset_in_segment));
            (lo, hi) = (lo.min(d), hi.max(d));
        }
        if count == 0 && !up.is_empty() && j == 0 {
            return f64::INFINITY;
        }
        total += (hi - lo).max(0.0);
    }
    total
}

/// A partial combination of unit hypotheses.
#[derive(Debug, Clone)]
struct Assembly {
    /// Per unit so far, the hypothesis chosen (None: unplaced).
    choices: Vec<Option<usize>>,
    used: Vec<bool>,
    /// (subject marker, point) placed so far.
    placed: Vec<(usize, usize)>,
    score: f64,
}

/// One unit's interpretation tree (module docs, step 2).
struct TreeSearch<'u> {
    unit: &'u Unit,
    points: &'u [DVec3],
    gate: f64,
    /// Twice the variance of a point's position (a distance between two points), mm².
    noise2: f64,
    min_sigma: f64,
    max_missing: usize,
    keep: usize,
    nodes_left: usize,
    chosen: Vec<Option<usize>>,
    used: Vec<bool>,
    found: Vec<UnitHypothesis>,
}

impl TreeSearch<'_> {
    fn worst_kept(&self) -> f64 {
        if self.found.len() < self.keep {
            f64::INFINITY
        } else {
            self.found.iter().map(|h| h.score).fold(f64::NEG_INFINITY, f64::max)
        }
    }

    fn descend(&mut self, i: usize, score: f64, missing: usize) {
        if score >= self.worst_kept() || self.nodes_left == 0 {
            return;
        }
        self.nodes_left -= 1;
        let size = self.unit.markers.len();
        if i == size {
            if size - missing >= 3 {
                if self.found.len() >= self.keep {
                    let worst = (0..self.found.len()).max_by(|&a, &b| self.found[a].score.total_cmp(&self.found[b].score)).expect("kept");
                    self.found.swap_remove(worst);
                }
                self.found.push(UnitHypothesis { points: self.chosen.clone(), score });
            }
            return;
        }
        let g2 = self.gate * self.gate;
        let anchors: Vec<(Link, usize)> = self.unit.links[i].iter().filter_map(|l| self.chosen[l.a].map(|k| (*l, k))).collect();
        let any_placed = self.chosen.iter().any(Option::is_some);
        // A marker with no placed link takes any point only while nothing is placed; after
        // that it is left for the skeleton (it would match any point).
        if anchors.is_empty() && any_placed {
            self.descend(i + 1, score + g2, missing + 1);
            return;
        }
        let mut candidates: Vec<(f64, usize)> = Vec::new();
        for k in 0..self.points.len() {
            if self.used[k] {
                continue;
            }
            let mut cost = 0.0;
            let mut ok = true;
            for (link, at) in &anchors {
                let sigma = (link.spread_mm * link.spread_mm + self.noise2).sqrt().max(self.min_sigma);
                let e = (self.points[k].distance(self.points[*at]) - link.distance_mm) / sigma;
                if e.abs() > self.gate {
                    ok = false;
                    break;
                }
                cost += e * e;
            }
            if ok {
                candidates.push((cost, k));
            }
        }
        candidates.sort_by(|a, b| a.0.total_cmp(&b.0));
        for (cost, k) in candidates {
            self.chosen[i] = Some(k);
            self.used[k] = true;
            self.descend(i + 1, score + cost, missing);
            self.used[k] = false;
            self.chosen[i] = None;
        }
        if missing < self.max_missing {
            self.descend(i + 1, score + g2, missing + 1);
        }
    }
}
