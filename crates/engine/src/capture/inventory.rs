//! Steps 4 and 5 of the marker inventory (§3.2.2) and the frame's skeleton fit (§3.1.3): binding
//! doubtful points to their joint sphere, the fit with outlier withdrawal, the leftover points and
//! lost tracks after it, and the prediction of the markers still missing.
//!
//! In: the markers identified by steps 1-3, the predicted posture, recovery trials, the points
//! left over. Out: a sample for every marker, each identified sample's supporting observation,
//! the fitted posture (in `poses`), and the decisions.

use glam::DVec3;

use crate::capture::initial_pose::initial_pose;
use crate::capture::lone_views::LoneViews;
use crate::capture::memory::Memory;
use crate::capture::model::CaptureModel;
use crate::capture::observation::{positions_at_their_points, Observation};
use crate::capture::scene::Scene;
use crate::io::trajectories::{Ident, MarkerSample, Source};
use crate::skeleton::fitting::{Fitter, Target};
use crate::skeleton::kinematics::{forward_kinematics_into, JointFrames};
use crate::skeleton::Pose;
use crate::tracking::{Decision, DecisionKind};

/// What the frame's fit works with: the fitter (warm between frames), the targets of the current
/// fit, and the joint frames of the last fitted posture.
pub(super) struct FitState<'a> {
    pub(super) fitter: Fitter<'a>,
    pub(super) targets: Vec<Target>,
    pub(super) fitted_frames: JointFrames,
}

/// Steps 4-5's inputs: the model, this frame's scene, and what they update: the markers'
/// memory (the fitted posture, detached markers) and the fit's state. Their outputs are what each
/// method returns.
pub(super) struct Inventory<'s, 'a> {
    pub(super) model: &'s CaptureModel<'a>,
    pub(super) memory: &'s mut Memory,
    pub(super) scene: &'s mut Scene,
    pub(super) fit: &'s mut FitState<'a>,
}

impl<'a> Inventory<'_, 'a> {
    /// Lone views, on this inventory's parts.
    fn lone_views(&mut self) -> LoneViews<'_, 'a> {
        LoneViews { model: self.model, memory: &*self.memory, scene: &mut *self.scene }
    }

    /// A warm-started fit that lands far from the markers has fallen into the wrong basin (a
    /// leg turned the wrong way about its bone, frame after frame): start again from the posture
    /// the observed markers give segment by segment (§4.3's automatic initialisation), fitted
    /// cold. Returns it when it explains the same targets better than `warm`.
    pub(super) fn restart(&mut self, samples: &[Option<MarkerSample>], warm: &crate::skeleton::fitting::FitReport) -> Option<Pose> {
        let skeleton = &self.model.subject.skeleton;
        let seen: Vec<Option<DVec3>> = samples
            .iter()
            .enumerate()
            .map(|(m, s)| s.filter(|s| s.source != Source::Bound && !self.memory.detached[m]).map(|s| s.position))
            .collect();
        let mut fresh = initial_pose(skeleton, &self.model.placements, &seen)?;
        self.fit.fitter.set_posture_prior(None).ok()?;
        let cold = self.fit.fitter.fit_cold(&self.fit.targets, &mut fresh, &self.model.config.fit);
        self.fit.fitter.set_posture_prior(Some(&self.memory.poses[0])).ok()?;
        (cold.ok()?.cost < warm.cost).then_some(fresh)
    }

    /// Step 4 (binding), the fit, the skeleton's veto, and step 5 (prediction). Returns every
    /// marker's sample and, for the observed ones, the observation it rests on.
    pub(super) fn inventory_and_fit(
        &mut self,
        frame: usize,
        predicted: &Pose,
        found: Vec<Option<(Observation, Ident)>>,
        mut trials: Vec<(usize, Observation)>,
        leftover: &[Observation],
        decisions: &mut Vec<Decision>,
    ) -> (Vec<Option<MarkerSample>>, Vec<Option<Observation>>) {
        let subject = self.model.subject;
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
        // partners vouch for them: the sphere is the looser model, and binding the points they
        // vouch for moved right identities off their points (see docs/experiments.md).
        let observed: Vec<Option<DVec3>> = samples.iter().map(|s| s.map(|s| s.position)).collect();
        for (m, sample) in samples.iter_mut().enumerate() {
            let Some(s) = sample else { continue };
            if self.model.partners_vouch(m, s.position, |k| observed[k].filter(|_| k != m)) {
                continue;
            }
            // A tracked trinocular point is reliably reconstructed; so is every point of 3-D
            // input (no cameras), whose positions are the data: binding them there would only
            // move a right identity off its point.
            if s.source == Source::Trinocular && (s.ident == Ident::Tracked || self.model.cameras.is_empty()) {
                continue;
            }
            let marker = &subject.markers[m];
            // Nor is a point where the marker last sat in its segment: a toe marker that slid on
            // the shoe keeps its new place, and its sphere is the one that is wrong. The radius
            // (`bind_live_offset_mm`) is tight: a wider one also spares wrong points under ghosts;
            // 8 mm was chosen on the CMU karate take (see docs/experiments.md).
            if self.memory.live_offset(self.model, m).is_some_and(|offset| {
                (self.scene.predicted_frames.point(marker.segment_joint, offset) - s.position).length()
                    <= self.model.config.bind_live_offset_mm
            }) {
                continue;
            }
            let joint = self.scene.predicted_frames.positions[marker.joint];
            let to = s.position - joint;
            let d = to.length();
            if d > 0.0 && (d - marker.sphere_radius_mm).abs() > self.model.config.bind_tolerance_mm + 2.0 * marker.sphere_spread_mm {
                let off_by = (d - marker.sphere_radius_mm).abs();
                if off_by <= self.model.config.bind_max_mm {
                    s.position = joint + to * (marker.sphere_radius_mm / d);
                    s.source = Source::Bound;
                } else {
                    decisions.push(Decision {
                        frame,
                        marker: marker.name.clone(),
                        kind: DecisionKind::RejectedBySphere,
                        reason: format!(
                            "{off_by:.0} mm off its joint sphere (binds up to {:.0} mm): identity withdrawn",
                            self.model.config.bind_max_mm
                        ),
                        doubt: 0.7,
                    });
                    *sample = None;
                    withdrawn.extend(support[m].take());
                }
            }
        }
        // Lone views of the markers still missing, near where the predicted skeleton carries them
        // (or where their image tracks lead): each adds its line of sight to the fit, which turns
        // the segment so that the marker's place lies on it, weighted as a marker
        // (`lone_view_weight`). "Carries" is at the carried offset, as for the rays and the
        // placement after the fit. Both were chosen on the CMU karate take (see
        // docs/experiments.md).
        let ray_weight = self.model.config.lone_view_weight;
        let before_fit: Vec<Option<(f64, u16, u32)>> = if ray_weight > 0.0 && !self.model.cameras.is_empty() {
            let carried: Vec<Option<DVec3>> = (0..n)
                .map(|m| samples[m].is_none().then(|| self.memory.carried_position(self.model, m, &self.scene.predicted_frames)))
                .collect();
            let reach = self.model.config.single_view_reach_mm;
            self.lone_views().find_lone_views(&samples, |m| carried[m], &[], reach, None)
        } else {
            Vec::new()
        };
        // The fit, warm-started at the prediction, with the recovery trials weighted lightly;
        // markers it cannot explain lose their identity, trials it carries close are kept.
        let mut pose = predicted.clone();
        for pass in 0..2 {
            self.fit.targets.clear();
            for (m, s) in samples.iter().enumerate() {
                if let (Some(s), false) = (s, self.memory.detached[m]) {
                    let t = self.model.target(m, s.position, s.source);
                    self.fit.targets.push(t);
                }
            }
            let observed = self.fit.targets.len();
            for (m, view) in before_fit.iter().enumerate() {
                let (Some((_, c, i)), None) = (view, samples[m]) else { continue };
                let (origin, direction) = self.model.cameras[*c as usize].ray_undistorted(self.scene.undistorted.point(*i as usize));
                let ray = Target::ray(subject.markers[m].segment_joint, self.memory.carried_offset(self.model, m), origin, direction);
                self.fit.targets.push(Target { weight: ray_weight, ..ray });
            }
            for &(m, o) in &trials {
                let mut t = self.model.target(m, o.position, o.source());
                t.weight = self.model.config.recovery_weight;
                self.fit.targets.push(t);
            }
            if observed < self.model.config.min_fit_markers {
                // Too little to fit: hold the last posture rather than extrapolate into nowhere.
                pose = self.memory.poses[0].clone();
                break;
            }
            // The refit (pass 1) starts where pass 0 ended, not at the prediction again: the same
            // cost, found in fewer solves.
            let Ok(warm) = self.fit.fitter.fit(&self.fit.targets, &mut pose, &self.model.config.fit) else {
                pose = self.memory.poses[0].clone();
                break;
            };
            let warm_rms_mm = warm.weighted_rms_mm(&self.fit.targets);
            if pass == 0 {
                self.memory.velocity_trusted = warm_rms_mm <= self.model.config.velocity_trust_rms_mm;
            }
            if pass == 0 && warm_rms_mm > self.model.config.restart_rms_mm {
                if let Some(fresh) = self.restart(&samples, &warm) {
                    pose = fresh;
                }
            }
            if pass == 1 {
                break;
            }
            forward_kinematics_into(&subject.skeleton, &pose, &mut self.fit.fitted_frames).expect("fitted pose");
            let miss = |m: usize, p: DVec3, frames: &JointFrames| {
                let marker = &subject.markers[m];
                if self.model.rigid[m] {
                    (p - frames.point(marker.segment_joint, marker.offset_in_segment)).length()
                } else {
                    ((p - frames.positions[marker.joint]).length() - marker.sphere_radius_mm).abs()
                }
            };
            let mut changed = false;
            let before = samples.clone();
            for m in 0..n {
                let Some(s) = samples[m].filter(|_| !self.memory.detached[m]) else { continue };
                let marker = &subject.markers[m];
                let e = miss(m, s.position, &self.fit.fitted_frames);
                // Partners that keep their distances to it vouch for it against the fit (a
                // segment the fit turned wrong, or a joint the skeleton lacks, would take them all).
                let placed = |k: usize| before[k].filter(|t| k != m && t.source != Source::Bound).map(|t| t.position);
                let vouched = s.source != Source::Bound && self.model.partners_vouch(m, s.position, placed);
                // A marker tracked from the previous frame has its own trajectory's word for it;
                // where a limb has few markers left the fit is the doubtful party.
                let trust = if s.ident == Ident::Tracked { self.model.config.tracked_outlier_factor } else { 1.0 };
                let limit =
                    trust * (self.model.config.fit_outlier_mm + self.model.config.model_gate_spreads * marker.offset_spread_mm.min(50.0));
                if e > limit && !vouched {
                    samples[m] = None;
                    withdrawn.extend(support[m].take());
                    changed = true;
                    decisions.push(Decision {
                        frame,
                        marker: marker.name.clone(),
                        kind: DecisionKind::RejectedBySkeleton,
                        reason: format!("{e:.0} mm from the fitted skeleton's position (limit {limit:.0} mm): identity withdrawn"),
                        doubt: 0.7,
                    });
                }
            }
            for (m, o) in std::mem::take(&mut trials) {
                let marker = &subject.markers[m];
                let e = miss(m, o.position, &self.fit.fitted_frames);
                if e <= self.model.config.recovery_accept_mm + self.model.config.model_gate_spreads * marker.offset_spread_mm.min(50.0) {
                    samples[m] = Some(MarkerSample { position: o.position, source: o.source(), ident: Ident::Joint, views: o.view_count });
                    support[m] = Some(o);
                    changed = true;
                    decisions.push(Decision {
                        frame,
                        marker: marker.name.clone(),
                        kind: DecisionKind::Recovered,
                        reason: format!("an unexplained point the refitted skeleton carries the marker to within {e:.1} mm"),
                        doubt: 0.4,
                    });
                }
            }
            if !changed {
                break;
            }
        }
        forward_kinematics_into(&subject.skeleton, &pose, &mut self.fit.fitted_frames).expect("fitted pose");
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
            // feeds on its own guesses and swings (by hundreds of mm on real data), so
            // the skeleton carries it at its offset however loosely that fits. A rigid marker
            // takes the extrapolation where it stays within `extrapolate_reach_mm` of the
            // carried place; a sphere marker's is bound to its sphere.
            let track_observed = self.memory.history[m].observed == [true; 3];
            let carried = self.memory.carried_position(self.model, m, &self.fit.fitted_frames);
            let [x1, x2, x3] = self.memory.history[m].positions;
            let extrapolated = 3.0 * x1 - 3.0 * x2 + x3;
            let position = if !track_observed {
                carried
            } else if self.model.rigid[m] {
                if (extrapolated - carried).length() <= self.model.config.extrapolate_reach_mm {
                    extrapolated
                } else {
                    carried
                }
            } else {
                let joint = self.fit.fitted_frames.positions[marker.joint];
                let to = extrapolated - joint;
                let d = to.length();
                if d > 0.0 && (d - marker.sphere_radius_mm).abs() > self.model.config.bind_tolerance_mm {
                    joint + to * (marker.sphere_radius_mm / d)
                } else {
                    extrapolated
                }
            };
            samples[m] = Some(MarkerSample { position, source: Source::Predicted, ident: Ident::Predicted, views: 0 });
        }
        self.lone_views().place_on_single_views(&mut samples, &before_fit);
        self.memory.poses = [pose, self.memory.poses[0].clone()];
        (samples, support)
    }

    /// After the fit, 2-D input: a marker still missing takes a point (binocular ones too, recorded
    /// as binocular matches) that nothing explained within `leftover_reach_mm` of where the
    /// fitted skeleton carries it, when
    /// each is the other's only candidate, no other marker's fitted place is nearer the point, at
    /// most one of its placed partners breaks its distance to it (and not the only one placed),
    /// and no identified marker lies
    /// within `leftover_clearance_mm` of it. The fitted skeleton is surer than the predicted one
    /// the identification steps asked: a wrist marker the gates turned away is found here.
    /// One partner in disagreement is allowed, since a real marker slides against its partners;
    /// a lone placed partner that breaks its distance refuses the point: otherwise a finger
    /// marker whose wrist marker is missing takes the wrist's point near where the fit carries
    /// the finger, while the real finger marker has slid off its calibrated place. Measured on
    /// the CMU karate take and the fast routine (see docs/experiments.md).
    pub(super) fn identify_leftover_points(
        &self,
        frame: usize,
        leftover: &[Observation],
        samples: &mut [Option<MarkerSample>],
        support: &mut [Option<Observation>],
        decisions: &mut Vec<Decision>,
    ) {
        if self.model.cameras.is_empty() {
            return;
        }
        // Clear of every identified marker (which also leaves out the recovery trials the fit kept).
        let clear = |o: &Observation| {
            samples.iter().all(|s| s.is_none_or(|s| (s.position - o.position).length() > self.model.config.leftover_clearance_mm))
        };
        let points: Vec<&Observation> = leftover.iter().filter(|o| clear(o)).collect();
        if points.is_empty() {
            return;
        }
        let reach = self.model.config.leftover_reach_mm;
        let fitted = |j: usize| self.memory.carried_position(self.model, j, &self.fit.fitted_frames);
        let mut candidates: Vec<(f64, usize, usize)> = Vec::new();
        for m in (0..samples.len()).filter(|&m| samples[m].is_none()) {
            let at = fitted(m);
            for (k, o) in points.iter().enumerate() {
                let d = (o.position - at).length();
                if d <= reach * self.model.config.ambiguity_ratio {
                    candidates.push((d / reach, m, k));
                }
            }
        }
        let placed = positions_at_their_points(samples);
        for (_, m, k) in self.model.mutual_choices(&candidates, samples.len(), points.len()) {
            let o = *points[k];
            let verdict = self.model.subject.partners.verdict(m, o.position, |j| placed[j], self.model.config.partner_margin_mm);
            let own = (fitted(m) - o.position).length();
            // At most one placed partner may break its distance, and not the only one placed.
            let partners_refuse = verdict.misfits > 1 || (verdict.misfits == 1 && verdict.anchors == 1);
            if partners_refuse || (0..samples.len()).any(|j| j != m && (fitted(j) - o.position).length() < own) {
                continue;
            }
            samples[m] = Some(MarkerSample { position: o.position, source: o.source(), ident: Ident::Joint, views: o.view_count });
            support[m] = Some(o);
            let binocular = o.view_count < 3;
            decisions.push(Decision {
                frame,
                marker: self.model.subject.markers[m].name.clone(),
                kind: if binocular { DecisionKind::BinocularMatch } else { DecisionKind::IdentifiedByElimination },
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
    /// marker has left its place in the segment, and nothing else can be it: a toe marker that
    /// comes off the shoe and lies on the floor, 100 mm from where the foot carries it, or
    /// slides tens of mm in a kick. The followed marker is not fitted: it would pull its segment
    /// off with it. The points looked at are those left over and those steps 4 and 5 took back
    /// (the toe's first point off the shoe is often bound, then rejected by its sphere).
    /// Measured on the CMU karate take (see docs/experiments.md).
    pub(super) fn follow_unexplained_tracks(
        &mut self,
        frame: usize,
        points: &[Observation],
        samples: &mut [Option<MarkerSample>],
        support: &mut [Option<Observation>],
        decisions: &mut Vec<Decision>,
    ) {
        let clearance = self.model.config.follow_clearance_mm;
        let reach = self.model.config.max_search_radius_mm;
        let n = samples.len();
        let placed = positions_at_their_points(samples);
        for m in 0..n {
            if self.memory.detached[m] {
                self.memory.detached[m] = samples[m].is_some_and(|s| {
                    s.ident == Ident::Tracked && !self.model.partners_vouch(m, s.position, |k| placed[k].filter(|_| k != m))
                });
            }
        }
        let unexplained: Vec<Observation> = points
            .iter()
            .filter(|o| samples.iter().all(|s| s.is_none_or(|s| (s.position - o.position).length() > 1e-6)))
            .copied()
            .collect();
        let gap = self.model.config.follow_gap_frames;
        for m in 0..n {
            if samples[m].is_some() {
                continue;
            }
            let (last, reach) = if self.memory.history[m].observed[0] {
                (self.memory.history[m].positions[0], reach)
            } else {
                let Some(track) = self.memory.history[m].last_track else { continue };
                let frames = self.memory.frames_seen.saturating_sub(track.frame_index);
                if frames == 0 || frames > 1 + gap {
                    continue;
                }
                (track.position, reach * frames as f64)
            };
            // A point an earlier marker took here stays in `unexplained`, but that marker's sample
            // now sits on it, inside every clearance: no second marker takes it.
            let mut near = unexplained.iter().filter(|o| (o.position - last).length() <= reach);
            let (Some(o), None) = (near.next(), near.next()) else { continue };
            let clearance = (self.model.config.follow_clearance_ratio * (o.position - last).length())
                .clamp(self.model.config.leftover_clearance_mm, clearance);
            let crowded = (0..n).filter(|&j| j != m).any(|j| {
                samples[j].is_some_and(|s| (s.position - o.position).length() < clearance)
                    || (self.memory.carried_position(self.model, j, &self.fit.fitted_frames) - o.position).length() < clearance
            });
            if crowded {
                continue;
            }
            let off = (self.memory.carried_position(self.model, m, &self.fit.fitted_frames) - o.position).length();
            samples[m] = Some(MarkerSample { position: o.position, source: o.source(), ident: Ident::Tracked, views: o.view_count });
            support[m] = Some(*o);
            self.memory.detached[m] = true;
            decisions.push(Decision {
                frame,
                marker: self.model.subject.markers[m].name.clone(),
                kind: DecisionKind::FollowedOffSkeleton,
                reason: format!("the only unexplained point near where it was last seen, {off:.0} mm from where the skeleton carries it"),
                doubt: 0.6,
            });
        }
    }
}
