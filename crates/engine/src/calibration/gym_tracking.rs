//! Tracking a gym take for calibration: the skeleton-free tracker (§3.1.1), with lost markers
//! reattached frame by frame instead of being lost for the rest of the take.
//!
//! In: cameras, centroids, the first-frame labels, a frame range. Out: one [`TrackRun`] over the
//! range. The paper tracks the gym "in independent sequences, each one involving only the motion
//! of one limb" and lets the user "reattach some markers ... if they become lost"; here the
//! reattaching is automatic, from the distances each pair of markers kept while both were tracked
//! (near markers whose distance stayed constant are *rigid neighbours*). After each tracker step:
//! 1. a marker reattached in the last `probation_frames` whose point breaks most of its rigid
//!    neighbours' distances is taken back (it stepped onto a lost neighbour's point);
//! 2. a lost marker is **carried** from where it was last seen by the rigid motion of three or
//!    more rigid neighbours seen then and now, and takes the point found there when no other is
//!    near;
//! 3. the lost markers no carry reaches (a forearm whose markers were all lost) are looked for
//!    **together by their distances** to the tracked rigid neighbours and to each other, and
//!    taken when exactly one assignment explains the most of them.
//!
//! A reattached marker is tracked by the tracker again from its new point.
//!
//! When the take's marker set is known, two markers on the same segment are rigid neighbours
//! from the first frame on (their first-frame distance counts as `carrier_min_frames`
//! observations), so a marker lost in the first frames is reattached like any other instead of
//! being lost for good for want of distances seen together; and
//! 4. a segment of four or more markers that were all lost (a running foot, gone in one frame,
//!    with no rigid neighbour left to carry or anchor it) is looked for **by its pattern**: the first frame's
//!    configuration of its markers, registered with a proper rigid motion onto the free points
//!    within reach of where it was last seen
//!    ([`crate::geometry::rigid_registration::match_pattern`]), and taken when one placement
//!    matches more of its markers than any other. Four markers at least: three fit their mirror
//!    image, the other foot, as well.

use glam::DVec3;

use crate::calibration::joint_localisation::{body_part_groups, register};
use crate::geometry::rigid_registration::match_pattern;
use crate::io::take::TakeFrames;
use crate::io::trajectories::{Ident, MarkerSample, Trajectories};
use crate::tracking::{sample_of, track_frames_with, FrameResult, TrackRun, Tracker, TrackingConfig};

/// Reattaching in a gym take.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct GymTrackingConfig {
    pub tracking: TrackingConfig,
    /// Largest standard deviation (mm) of a marker's distance to a neighbour for that neighbour to
    /// carry it (or check it). A thigh marker has one segment-mate (the knee marker) and needs
    /// three carriers: too tight a limit leaves it without them for long stretches, and the knee
    /// and ankle below are then located from fewer frames; at 8 mm the pelvis markers nearest the
    /// hip also carry it, still with no wrong label. Real forearm markers keep 5-11 mm to each
    /// other (pronation, skin). Chosen on the skeleton-driven gym (see docs/experiments.md).
    pub carrier_std_mm: f64,
    /// Frames a marker and a neighbour must have been seen together.
    pub carrier_min_frames: usize,
    /// Largest mean distance (mm) of a neighbour that carries, or checks, a marker: about a
    /// forearm's length. In the gym, one limb moves while the rest of the body waits, and the
    /// markers of a resting arm keep their distance to every marker of the body.
    pub neighbour_reach_mm: f64,
    /// A lost marker is reattached to the reconstructed point nearest where its carriers put it,
    /// only this close (mm): the carry is rigid, the skin is not.
    pub reattach_gate_mm: f64,
    /// ... and only when every other point is at least this many times farther (with the
    /// tracker's distance floor), so that a neighbour's point is never taken for it.
    pub reattach_ambiguity_ratio: f64,
    /// Frames after a reattachment during which the marker's neighbours may take it back.
    pub probation_frames: usize,
    /// ... when its distance to most of them is off by more than 3 standard deviations plus
    /// this (mm).
    pub drop_margin_mm: f64,
    /// Added to 3 standard deviations of a neighbour's distance when a lost marker is looked for
    /// at the distances its neighbours keep (mm).
    pub shell_margin_mm: f64,
    /// ... and only when no other unclaimed point, and no other missing marker, fits within this
    /// much more (mm): a neighbour's distances never cover the motion to come.
    pub shell_doubt_mm: f64,
    /// The fastest a marker moves (mm/s), which bounds where a segment lost for some frames can
    /// be now: 15 m/s, above a karate wrist (about 100 mm a frame at 120 Hz, 12 m/s) and a
    /// running foot (Delaware running: 5.4 m/s at the 99th percentile).
    pub max_marker_speed_mm_per_s: f64,
}

impl Default for GymTrackingConfig {
    fn default() -> Self {
        Self {
            tracking: TrackingConfig::default(),
            carrier_std_mm: 8.0,
            carrier_min_frames: 30,
            reattach_gate_mm: 20.0,
            reattach_ambiguity_ratio: 0.5,
            neighbour_reach_mm: 350.0,
            probation_frames: 30,
            drop_margin_mm: 10.0,
            shell_margin_mm: 3.0,
            shell_doubt_mm: 8.0,
            max_marker_speed_mm_per_s: 15_000.0,
        }
    }
}

/// Running statistics of one marker pair's distance over the frames both were tracked.
#[derive(Debug, Clone, Copy, Default)]
struct DistanceStats {
    count: usize,
    mean: f64,
    m2: f64,
}

impl DistanceStats {
    /// `count` observations of distance `d`: what the marker set says of two markers on one
    /// segment, before the take has shown them together for long.
    fn prior(d: f64, count: usize) -> Self {
        Self { count, mean: d, m2: 0.0 }
    }

    fn push(&mut self, d: f64) {
        self.count += 1;
        let delta = d - self.mean;
        self.mean += delta / self.count as f64;
        self.m2 += delta * (d - self.mean);
    }

    fn std(&self) -> f64 {
        (self.m2 / self.count.max(1) as f64).sqrt()
    }

    /// Whether the pair's markers are rigid neighbours: near each other, at a distance that kept
    /// constant. (Far markers look rigid to each other while the limb between them rests.)
    fn rigid(&self, config: &GymTrackingConfig) -> bool {
        self.count >= config.carrier_min_frames && self.std() <= config.carrier_std_mm && self.mean <= config.neighbour_reach_mm
    }
}

/// The [`DistanceStats`] of every marker pair.
struct PairStats {
    markers: usize,
    /// Pair (a, b), a < b, at `a * markers + b`.
    stats: Vec<DistanceStats>,
}

impl PairStats {
    fn new(markers: usize) -> Self {
        Self { markers, stats: vec![DistanceStats::default(); markers * markers] }
    }

    fn of(&self, a: usize, b: usize) -> DistanceStats {
        self.stats[a.min(b) * self.markers + a.max(b)]
    }

    /// The statistics of `a` and `b` when they are rigid neighbours.
    fn rigid(&self, a: usize, b: usize, config: &GymTrackingConfig) -> Option<DistanceStats> {
        Some(self.of(a, b)).filter(|stats| stats.rigid(config))
    }

    /// Seed every pair of markers on the same segment (`segments[m]`, empty for unknown) tracked
    /// in `samples` with their distance there, as `count` observations.
    fn seed_segments(&mut self, samples: &[Option<MarkerSample>], segments: &[String], count: usize) {
        for a in 0..self.markers {
            let (Some(pa), Some(segment)) = (samples[a], segments.get(a).filter(|s| !s.is_empty())) else { continue };
            for b in a + 1..self.markers {
                if let (Some(pb), true) = (samples[b], segments.get(b) == Some(segment)) {
                    self.stats[a * self.markers + b] = DistanceStats::prior((pa.position - pb.position).length(), count);
                }
            }
        }
    }

    /// Add the distances of every pair tracked in a frame.
    fn push_frame(&mut self, samples: &[Option<MarkerSample>]) {
        for a in 0..self.markers {
            let Some(pa) = samples[a] else { continue };
            for b in a + 1..self.markers {
                if let Some(pb) = samples[b] {
                    self.stats[a * self.markers + b].push((pa.position - pb.position).length());
                }
            }
        }
    }
}

/// Track `input`'s frames, reattaching lost markers frame by frame. `segments` gives each
/// labeled marker's segment (in `input.labels` order; empty when the marker set is unknown).
pub fn track_gym(
    input: TakeFrames,
    segments: &[String],
    config: &GymTrackingConfig,
    progress: &mut dyn FnMut(usize, usize) -> bool,
) -> TrackRun {
    let (n, start, frame_rate) = (input.labels.len(), input.range.start, input.frame_rate);
    let groups = segment_groups(segments, n);
    let mut pattern: Vec<Option<DVec3>> = vec![None; n];
    let mut pair = PairStats::new(n);
    let mut last_seen: Vec<Option<usize>> = vec![None; n];
    let mut revived_at: Vec<Option<usize>> = vec![None; n];
    let mut was_missing = vec![false; n];
    let mut claimed = Vec::new();
    let mut after_step = |tracker: &mut Tracker, result: &mut FrameResult, so_far: &Trajectories| {
        let frame = result.stats.frame;
        drop_nonrigid(tracker, result, &pair, &revived_at, config);
        for (m, sample) in result.samples.iter().enumerate() {
            was_missing[m] = sample.is_none();
        }
        reattach(tracker, result, so_far, &pair, &last_seen, config, &mut claimed);
        if frame == start {
            pattern = result.samples.iter().map(|s| s.map(|s| s.position)).collect();
        } else {
            let lost = LostSegments { groups: &groups, pattern: &pattern, last_seen: &last_seen, frame_rate };
            lost.find(tracker, result, so_far, frame - start, config, &mut claimed);
        }
        for m in (0..n).filter(|&m| result.samples[m].is_some()) {
            if was_missing[m] {
                revived_at[m] = Some(frame);
            }
            last_seen[m] = Some(frame - start);
        }
        pair.push_frame(&result.samples);
        if frame == start {
            pair.seed_segments(&result.samples, segments, config.carrier_min_frames);
        }
    };
    track_frames_with(input, config.tracking, progress, &mut after_step)
}

/// The markers of each segment with four or more (`segments[m]`, empty for unknown).
fn segment_groups(segments: &[String], markers: usize) -> Vec<Vec<usize>> {
    body_part_groups(segments, markers).into_iter().filter(|g| g.len() >= 4).collect()
}

/// `claimed[k]`: whether point `k` of the frame is some tracked marker's.
fn mark_claimed(result: &FrameResult, claimed: &mut Vec<bool>) {
    claimed.clear();
    claimed.extend(result.points.iter().map(|p| result.samples.iter().flatten().any(|s| s.position == p.position)));
}

/// Step 4: segments whose markers were all lost, found again by their first-frame pattern.
struct LostSegments<'s> {
    /// The markers of each segment (four or more).
    groups: &'s [Vec<usize>],
    /// Each marker's first-frame position.
    pattern: &'s [Option<DVec3>],
    /// Each marker's last frame tracked (counted from the range's start).
    last_seen: &'s [Option<usize>],
    frame_rate: f64,
}

impl LostSegments<'_> {
    fn find(
        &self,
        tracker: &mut Tracker,
        result: &mut FrameResult,
        so_far: &Trajectories,
        now: usize,
        config: &GymTrackingConfig,
        claimed: &mut Vec<bool>,
    ) {
        if self.groups.is_empty() || result.samples.iter().all(Option::is_some) {
            return;
        }
        mark_claimed(result, claimed);
        for group in self.groups {
            let known: Vec<usize> = group.iter().copied().filter(|&m| self.pattern[m].is_some()).collect();
            // Four markers or more: three fit their mirror image (the other foot) as well.
            if known.len() < 4 || known.iter().any(|&m| result.samples[m].is_some()) {
                continue;
            }
            // Where the segment was last seen, and how far it can have gone since.
            let Some(seen) = known.iter().filter_map(|&m| self.last_seen[m]).max() else { continue };
            let last: Vec<DVec3> = known.iter().filter_map(|&m| so_far.get(seen, m).map(|s| s.position)).collect();
            if last.is_empty() {
                continue;
            }
            let centre = last.iter().copied().sum::<DVec3>() / last.len() as f64;
            let pattern_centre = known.iter().map(|&m| self.pattern[m].expect("known")).sum::<DVec3>() / known.len() as f64;
            let extent = known.iter().map(|&m| self.pattern[m].expect("known").distance(pattern_centre)).fold(0.0, f64::max);
            let reach =
                extent + config.reattach_gate_mm + (now - seen) as f64 * config.max_marker_speed_mm_per_s / self.frame_rate.max(1.0);
            let free: Vec<usize> = (0..result.points.len())
                .filter(|&k| !claimed[k] && result.points[k].is_trinocular() && result.points[k].position.distance(centre) <= reach)
                .collect();
            let positions: Vec<DVec3> = free.iter().map(|&k| result.points[k].position).collect();
            let pattern: Vec<Option<DVec3>> = known.iter().map(|&m| self.pattern[m]).collect();
            // Four markers fix a handed placement.
            let min_matched = 4;
            let found = match_pattern(&pattern, &positions, config.reattach_gate_mm, min_matched, 2);
            let Some(best) = found.first() else { continue };
            if found.get(1).is_some_and(|second| second.matched == best.matched) {
                continue; // two placements explain as many markers: no answer
            }
            for (i, point) in best.assignment.iter().enumerate() {
                if let Some(j) = point {
                    take_point(tracker, result, claimed, known[i], free[*j]);
                }
            }
        }
    }
}

/// How many of marker `m`'s rigid neighbours tracked in `samples` there are, and how many of
/// them `p` is not at the distance of (beyond 3 standard deviations plus `shell_margin_mm`).
fn neighbour_misfits(
    p: DVec3,
    m: usize,
    samples: &[Option<MarkerSample>],
    pair: &PairStats,
    config: &GymTrackingConfig,
    margin_mm: f64,
) -> (usize, usize) {
    let (mut anchors, mut misfits) = (0, 0);
    for (k, sample) in samples.iter().enumerate() {
        let Some(sample) = sample else { continue };
        if k == m {
            continue;
        }
        let Some(stats) = pair.rigid(m, k, config) else { continue };
        anchors += 1;
        misfits += (((p - sample.position).length() - stats.mean).abs() > 3.0 * stats.std() + margin_mm) as usize;
    }
    (anchors, misfits)
}

/// Take back the points of the markers reattached lately that the tracker followed to where
/// most of their rigid neighbours say they are not (a marker tracked again from a carried
/// position has no velocity yet, and may step onto a lost neighbour's point). Markers tracked
/// all along are left alone: a limb that starts to move after a long rest breaks distances
/// that only looked rigid.
fn drop_nonrigid(
    tracker: &mut Tracker,
    result: &mut FrameResult,
    pair: &PairStats,
    revived_at: &[Option<usize>],
    config: &GymTrackingConfig,
) {
    let frame = result.stats.frame;
    let dropped: Vec<usize> = (0..result.samples.len())
        .filter(|&m| {
            let Some(sample) = result.samples[m] else { return false };
            if revived_at[m].is_none_or(|at| frame - at > config.probation_frames) {
                return false;
            }
            let (anchors, misfits) = neighbour_misfits(sample.position, m, &result.samples, pair, config, config.drop_margin_mm);
            anchors >= 2 && 2 * misfits > anchors
        })
        .collect();
    for m in dropped {
        result.samples[m] = None;
        result.stats.identified -= 1;
        result.stats.anonymous += 1;
        result.stats.lost += 1;
        tracker.lose(m, result.stats.frame);
    }
}

/// Give each marker `result` lacks the reconstructed point of the frame nearest where its rigid
/// neighbours carry it from where it was last seen, when that point is unclaimed, within the
/// gate and clearly nearer than any other; the tracker then tracks it again from there.
fn reattach(
    tracker: &mut Tracker,
    result: &mut FrameResult,
    whole: &Trajectories,
    pair: &PairStats,
    last_seen: &[Option<usize>],
    config: &GymTrackingConfig,
    claimed: &mut Vec<bool>,
) {
    if result.samples.iter().all(Option::is_some) {
        return;
    }
    let n = result.samples.len();
    mark_claimed(result, claimed);
    let floor = config.tracking.distance_floor_mm;
    for m in 0..n {
        if result.samples[m].is_some() {
            continue;
        }
        let Some(seen) = last_seen[m] else { continue };
        let Some(carried) = carry(whole, &result.samples, pair, m, seen, config) else { continue };
        let mut nearest = (f64::INFINITY, usize::MAX);
        let mut second = f64::INFINITY;
        for (k, p) in result.points.iter().enumerate() {
            let d = (p.position - carried).length();
            if d < nearest.0 {
                second = nearest.0;
                nearest = (d, k);
            } else if d < second {
                second = d;
            }
        }
        let (d, k) = nearest;
        if d > config.reattach_gate_mm || claimed[k] || (d + floor) > config.reattach_ambiguity_ratio * (second + floor) {
            continue;
        }
        let (anchors, misfits) = neighbour_misfits(result.points[k].position, m, &result.samples, pair, config, config.shell_margin_mm);
        if 2 * misfits > anchors {
            continue;
        }
        take_point(tracker, result, claimed, m, k);
    }
    reacquire(tracker, result, pair, last_seen, config, claimed);
}

/// Markers no carry finds (their whole limb was lost, e.g. a forearm with all its markers) are
/// looked for together, by distances alone: each missing marker that a tracked rigid neighbour
/// still anchors may take an unclaimed trinocular point that fits every such anchor (within 3
/// standard deviations plus `shell_margin_mm`), and the missing markers' choices must fit each
/// other's distances too. The assignment naming the most markers wins when it is the only one
/// that does, also with every tolerance `shell_doubt_mm` wider; a marker in it is taken when at
/// least two distances (anchors or fellow finds) vouch for it. Two wrist markers on either side
/// of the forearm are alike to the elbow; the hand marker tells them apart.
fn reacquire(
    tracker: &mut Tracker,
    result: &mut FrameResult,
    pair: &PairStats,
    last_seen: &[Option<usize>],
    config: &GymTrackingConfig,
    claimed: &mut [bool],
) {
    let n = result.samples.len();
    let rigid = |a: usize, b: usize| pair.rigid(a, b, config);
    let missing: Vec<usize> = (0..n).filter(|&m| result.samples[m].is_none() && last_seen[m].is_some()).collect();
    if missing.is_empty() {
        return;
    }
    let free: Vec<usize> = (0..result.points.len()).filter(|&k| !claimed[k] && result.points[k].is_trinocular()).collect();
    if free.is_empty() {
        return;
    }
    let fits = |stats: &DistanceStats, d: f64, slack: f64| (d - stats.mean).abs() <= 3.0 * stats.std() + config.shell_margin_mm + slack;
    let search = |slack: f64| {
        let mut group = GroupSearch::default();
        for &m in &missing {
            let anchors: Vec<(DVec3, DistanceStats)> =
                (0..n).filter(|&k| k != m).filter_map(|k| Some((result.samples[k]?.position, rigid(m, k)?))).collect();
            if anchors.is_empty() {
                continue;
            }
            let candidates: Vec<usize> = free
                .iter()
                .copied()
                .filter(|&k| anchors.iter().all(|(a, stats)| fits(stats, (result.points[k].position - *a).length(), slack)))
                .collect();
            if !candidates.is_empty() {
                group.markers.push((m, anchors.len(), candidates));
            }
        }
        // Fewest candidates first: the search settles the sure ones before the doubtful ones.
        group.markers.sort_by_key(|(_, _, candidates)| candidates.len());
        let compatible = |m1: usize, k1: usize, m2: usize, k2: usize| {
            k1 != k2
                && rigid(m1, m2).is_none_or(|stats| fits(&stats, (result.points[k1].position - result.points[k2].position).length(), slack))
        };
        group.run(&compatible);
        group
    };
    let tight = search(0.0);
    let Some(best) = tight.unique_best() else { return };
    let doubt = search(config.shell_doubt_mm);
    if doubt.best_score != tight.best_score || doubt.unique_best().map(|b| b.to_vec()) != Some(best.to_vec()) {
        return;
    }
    for (i, &(m, anchors, _)) in tight.markers.iter().enumerate() {
        let Some(k) = best[i] else { continue };
        let partners = (0..tight.markers.len()).filter(|&j| j != i && best[j].is_some() && rigid(m, tight.markers[j].0).is_some()).count();
        if anchors + partners < 2 {
            continue;
        }
        take_point(tracker, result, claimed, m, k);
    }
}

/// Depth-first search for the assignments of missing markers to points (each marker to one of
/// its candidates or to none, no point twice, every pair compatible) that name the most markers.
#[derive(Default)]
struct GroupSearch {
    /// (marker, its tracked anchors, its candidate points).
    markers: Vec<(usize, usize, Vec<usize>)>,
    best_score: usize,
    /// The assignment naming the most markers, and how many do (2 means: not unique).
    best: Vec<Option<usize>>,
    best_count: usize,
    nodes: usize,
}

impl GroupSearch {
    /// Nodes visited at most; a frame that needs more has no unique answer worth the time.
    const BUDGET: usize = 20_000;

    fn run(&mut self, compatible: &dyn Fn(usize, usize, usize, usize) -> bool) {
        let mut current = vec![None; self.markers.len()];
        self.visit(0, 0, &mut current, compatible);
    }

    fn visit(&mut self, i: usize, score: usize, current: &mut Vec<Option<usize>>, compatible: &dyn Fn(usize, usize, usize, usize) -> bool) {
        self.nodes += 1;
        if self.nodes > Self::BUDGET || score + (self.markers.len() - i) < self.best_score {
            return;
        }
        if i == self.markers.len() {
            if score > self.best_score {
                (self.best_score, self.best, self.best_count) = (score, current.clone(), 1);
            } else if score == self.best_score && score > 0 && *current != self.best {
                self.best_count = 2;
            }
            return;
        }
        let m = self.markers[i].0;
        for c in 0..self.markers[i].2.len() {
            let k = self.markers[i].2[c];
            let fits_all = (0..i).all(|j| current[j].is_none_or(|kj| compatible(m, k, self.markers[j].0, kj)));
            if fits_all {
                current[i] = Some(k);
                self.visit(i + 1, score + 1, current, compatible);
                current[i] = None;
            }
        }
        self.visit(i + 1, score, current, compatible);
    }

    /// The best assignment when it is the only one naming that many markers (and the search
    /// finished).
    fn unique_best(&self) -> Option<&[Option<usize>]> {
        (self.best_score > 0 && self.best_count == 1 && self.nodes <= Self::BUDGET).then_some(&self.best[..])
    }
}

/// Give point `k` of the frame to marker `m`, and track the marker again from it.
fn take_point(tracker: &mut Tracker, result: &mut FrameResult, claimed: &mut [bool], m: usize, k: usize) {
    let sample = sample_of(&result.points[k], Ident::Tracked);
    claimed[k] = true;
    result.samples[m] = Some(sample);
    result.stats.identified += 1;
    result.stats.anonymous = result.stats.anonymous.saturating_sub(1);
    tracker.revive(m, sample.position);
}

/// Where marker `m`, last seen at frame `seen`, is now: its position then moved by the rigid
/// motion of the neighbours whose distance to it stayed constant and that are seen at both
/// frames (at least three of them; `now` holds this frame's samples).
fn carry(
    t: &Trajectories,
    now: &[Option<MarkerSample>],
    pair: &PairStats,
    m: usize,
    seen: usize,
    config: &GymTrackingConfig,
) -> Option<DVec3> {
    let was = t.get(seen, m)?.position;
    let mut carriers: Vec<(f64, usize)> = (0..now.len())
        .filter(|&k| k != m && t.get(seen, k).is_some() && now[k].is_some())
        .filter_map(|k| Some((pair.rigid(m, k, config)?.std(), k)))
        .collect();
    carriers.sort_by(|a, b| a.0.total_cmp(&b.0));
    carriers.truncate(4);
    if carriers.len() < 3 {
        return None;
    }
    let before: Vec<DVec3> = carriers.iter().map(|&(_, k)| t.get(seen, k).map(|s| s.position).unwrap_or_default()).collect();
    let after: Vec<DVec3> = carriers.iter().map(|&(_, k)| now[k].map(|s| s.position).unwrap_or_default()).collect();
    let (q, x) = register(&before, &after)?;
    Some(q * was + x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::camera::Camera;
    use crate::io::centroids::Centroids;
    use crate::io::labels::Label;
    use crate::io::take::FrameRange;
    use glam::{DQuat, DVec2};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    /// A torso of 6 markers swaying slowly and two 4-marker limbs swinging about pivots on it at
    /// up to 2.5 rad/s; `hidden(frame, marker)` removes a marker from every view.
    fn take(frames: usize, hidden: impl Fn(usize, usize) -> bool) -> (Vec<Camera>, Centroids, Vec<Vec<DVec3>>) {
        let cameras: Vec<Camera> = (0..8)
            .map(|i| {
                let a = i as f64 / 8.0 * std::f64::consts::TAU;
                Camera::look_at(
                    &format!("c{i}"),
                    DVec3::new(4000.0 * a.cos(), 4000.0 * a.sin(), 2500.0),
                    DVec3::new(0.0, 0.0, 1000.0),
                    1600.0,
                    [0.0; 5],
                )
            })
            .collect();
        let torso = [
            (-150.0, 0.0, 1400.0),
            (150.0, 0.0, 1400.0),
            (0.0, 80.0, 1250.0),
            (-120.0, -60.0, 1000.0),
            (120.0, -60.0, 1000.0),
            (0.0, 90.0, 900.0),
        ];
        // Each limb: pivot (a torso point), swing axis, marker offsets from the pivot (distinct
        // distances, so that no two are alike to the pivot).
        let limbs = [
            (
                DVec3::new(-230.0, 0.0, 1350.0),
                DVec3::X,
                [(-20.0, 40.0, -110.0), (30.0, -30.0, -190.0), (-40.0, -20.0, -260.0), (35.0, 45.0, -320.0)],
            ),
            (
                DVec3::new(230.0, 0.0, 1350.0),
                DVec3::Y,
                [(25.0, 35.0, -120.0), (-35.0, 25.0, -200.0), (40.0, -30.0, -270.0), (-30.0, -45.0, -330.0)],
            ),
        ];
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let noise = Normal::new(0.0, 0.2).unwrap();
        let mut truth = Vec::with_capacity(frames);
        let mut centroids = Centroids::with_capacity(8, frames * 8 * 14);
        for f in 0..frames {
            let t = f as f64 / 120.0;
            let sway = DVec3::new(150.0 * (0.6 * t).sin(), 100.0 * (0.4 * t).cos(), 0.0);
            let mut positions: Vec<DVec3> = torso.iter().map(|&(x, y, z)| DVec3::new(x, y, z) + sway).collect();
            for (k, (pivot, axis, offsets)) in limbs.iter().enumerate() {
                let swing = DQuat::from_axis_angle(*axis, 0.9 * (2.8 * t + k as f64).sin());
                positions.extend(offsets.iter().map(|&(x, y, z)| *pivot + sway + swing * DVec3::new(x, y, z)));
            }
            for camera in &cameras {
                let mut points: Vec<DVec2> = Vec::new();
                for (m, p) in positions.iter().enumerate() {
                    if let (false, Some(px)) = (hidden(f, m), camera.project(*p)) {
                        points.push(px + DVec2::new(noise.sample(&mut rng), noise.sample(&mut rng)));
                    }
                }
                for i in (1..points.len()).rev() {
                    points.swap(i, rng.random_range(0..=i));
                }
                centroids.push_cell(points);
            }
            truth.push(positions);
        }
        (cameras, centroids, truth)
    }

    fn labels(truth: &[DVec3]) -> Vec<Label> {
        truth.iter().enumerate().map(|(i, p)| Label { marker: format!("M{i}"), joint: "sacroiliac".into(), position: *p }).collect()
    }

    /// (marker-frames present, wrong ones) of a run against the truth.
    fn score(run: &TrackRun, truth: &[Vec<DVec3>], markers: std::ops::Range<usize>) -> (usize, usize) {
        let (mut present, mut wrong) = (0, 0);
        for (f, positions) in truth.iter().enumerate() {
            for m in markers.clone() {
                if let Some(sample) = run.trajectories.get(f, m) {
                    present += 1;
                    wrong += ((sample.position - positions[m]).length() > 10.0) as usize;
                }
            }
        }
        (present, wrong)
    }

    #[test]
    fn a_hidden_marker_is_carried_back_and_a_hidden_limb_is_found_by_its_distances() {
        let frames = 480;
        // Limb 1 (markers 6..10) vanishes whole for frames 200..230; marker 11 of limb 2 alone
        // for frames 300..330.
        let hidden = |f: usize, m: usize| ((200..230).contains(&f) && (6..10).contains(&m)) || ((300..330).contains(&f) && m == 11);
        let (cameras, centroids, truth) = take(frames, hidden);
        let labels = labels(&truth[0]);
        let plain = crate::tracking::track_frames(
            TakeFrames {
                cameras: &cameras,
                centroids: &centroids,
                labels: &labels,
                range: FrameRange { start: 0, end: frames },
                frame_rate: 120.0,
            },
            TrackingConfig::default(),
            &mut |_, _| true,
        );
        let gym = track_gym(
            TakeFrames {
                cameras: &cameras,
                centroids: &centroids,
                labels: &labels,
                range: FrameRange { start: 0, end: frames },
                frame_rate: 120.0,
            },
            &[],
            &GymTrackingConfig::default(),
            &mut |_, _| true,
        );
        let visible =
            |markers: std::ops::Range<usize>| (0..frames).map(|f| markers.clone().filter(|&m| !hidden(f, m)).count()).sum::<usize>();
        let (plain_limb, _) = score(&plain, &truth, 6..10);
        let (gym_limb, gym_limb_wrong) = score(&gym, &truth, 6..10);
        let (plain_carried, _) = score(&plain, &truth, 11..12);
        let (gym_carried, gym_carried_wrong) = score(&gym, &truth, 11..12);
        let (_, gym_wrong) = score(&gym, &truth, 0..14);
        // The plain tracker never gets them back; the gym tracker does within a few frames.
        assert_eq!(plain_limb, 4 * 200, "the plain tracker keeps the limb until it vanishes");
        assert_eq!(plain_carried, 300);
        assert!(gym_limb + 4 * 3 >= visible(6..10), "limb found again: {gym_limb} of {} visible marker-frames", visible(6..10));
        assert!(gym_carried + 3 >= visible(11..12), "marker carried back: {gym_carried} of {} visible frames", visible(11..12));
        assert_eq!((gym_limb_wrong, gym_carried_wrong, gym_wrong), (0, 0, 0), "wrong labels");
    }
}
