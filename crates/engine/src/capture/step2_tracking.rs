//! Step 2 of the marker inventory (§3.2.1, §3.2.2): tracking from f−1, and the rigid partners'
//! checks of what it tracked.
//!
//! In: each marker's history (its last positions and track), the predicted posture's body
//! solids (visibility and occlusion), this frame's undistorted centroids. Out: the markers each
//! tracked point is given to in `found` (claiming its centroids), the free points the checks
//! withdraw for step 3, and the decisions. Also the track continuation across short gaps in 2-D
//! input, after step 3 ([`Tracking::continue_tracks`]).

use glam::DVec3;

use crate::capture::memory::Memory;
use crate::capture::model::CaptureModel;
use crate::capture::observation::{remove_used, Observation, TrackChoice};
use crate::capture::scene::Scene;
use crate::io::trajectories::Ident;
use crate::stereo::triangulation::{collect_support, solve_robust, Point3, ViewList};
use crate::tracking::{Decision, DecisionKind};

/// Step 2's inputs: the model, each marker's history, and this frame's centroids and predicted
/// skeleton; tracking claims the centroids it takes in `scene.index`. Its outputs are what each
/// method returns and writes into the `found`, `anonymous` and `decisions` it is given.
pub(super) struct Tracking<'s, 'a> {
    pub(super) model: &'s CaptureModel<'a>,
    pub(super) memory: &'s Memory,
    pub(super) scene: &'s mut Scene,
}

impl Tracking<'_, '_> {
    /// Step 2 in 2-D: each marker tracked in f−1 and f−2 is looked for in the cameras that pass
    /// the visibility and occlusion checks, and triangulated. Claims its centroids. Returns the points.
    pub(super) fn track_in_views(&mut self, found: &mut [Option<(Observation, Ident)>]) -> Vec<Point3> {
        let n = self.model.subject.markers.len();
        // (pixel distance / gate, marker, camera, centroid) of every centroid near a projection.
        let mut claims: Vec<(f64, u32, u16, u32)> = Vec::new();
        let mut radii = vec![0.0; n];
        let mut centres = vec![DVec3::ZERO; n];
        for m in 0..n {
            let Some((at, radius)) = self.memory.history[m].tracked_prediction(
                &self.model.config,
                self.memory.frames_seen,
                self.memory.frames_seen == 1,
                self.model.step2_gap_frames(),
            ) else {
                continue;
            };
            radii[m] = radius;
            centres[m] = at;
            let segment = self.model.subject.markers[m].segment_joint;
            for (c, camera) in self.model.cameras.iter().enumerate() {
                let eye = camera.centre();
                if !self.model.shape.sees(m, at, segment, &self.scene.predicted_frames, &self.scene.body, eye) {
                    continue;
                }
                let depth = camera.camera_from_world(at).z;
                let Some(px) = camera.project_undistorted(at) else { continue };
                if depth <= 0.0 {
                    continue;
                }
                let gate = (radius * camera.intrinsics.x_axis.x / depth).max(self.model.config.min_gate_px);
                self.scene.index.for_each_near(c, px, gate * self.model.config.ambiguity_ratio, |i, d| {
                    claims.push((d / gate, m as u32, c as u16, i as u32));
                });
            }
        }
        // Per (marker, camera) the nearest centroid, and per centroid the nearest marker, each
        // only when clearly nearer than the runner-up.
        let n_cam = self.model.cameras.len();
        let candidates: Vec<(f64, usize, usize)> =
            claims.iter().map(|&(d, m, c, i)| (d, m as usize * n_cam + c as usize, i as usize)).collect();
        let mut views: Vec<ViewList> = vec![ViewList::default(); n];
        for (_, row, i) in self.model.mutual_choices(&candidates, n * n_cam, self.scene.undistorted.len()) {
            views[row / n_cam].push(row % n_cam, i);
        }
        let (mut points, mut point_markers) = (Vec::new(), Vec::new());
        for m in 0..n {
            if views[m].len() < 2 {
                continue;
            }
            views[m].sort_by_camera();
            let mut v = views[m];
            let Some(point) = solve_robust(self.model.cameras, &self.scene.undistorted, &mut v, &self.model.config.triangulation) else {
                continue;
            };
            if (point.position - centres[m]).length() > radii[m] {
                continue;
            }
            if point.views.as_slice().iter().any(|&(_, i)| self.scene.index.is_claimed(i as usize)) {
                continue;
            }
            self.scene.index.claim_views(&point.views);
            found[m] = Some((Observation::of(&point), Ident::Tracked));
            points.push(point);
            point_markers.push(m);
        }
        // A centroid where a tracked point reprojects is that marker's image whether or not the
        // check chose the camera: the point takes it, as a free reconstruction would (after every
        // tracked point has claimed its chosen views, so that none takes another's). Left
        // unclaimed, these views made a second, anonymous point at the marker's place that step 3
        // could hand to another marker.
        for (point, &m) in points.iter_mut().zip(&point_markers) {
            let mut views = point.views;
            collect_support(self.model.cameras, &self.scene.index, point.position, &mut views, &self.model.config.triangulation);
            if views.len() == point.views.len() {
                continue;
            }
            let Some(extended) = solve_robust(self.model.cameras, &self.scene.undistorted, &mut views, &self.model.config.triangulation)
            else {
                continue;
            };
            if extended.views.len() <= point.views.len() || (extended.position - centres[m]).length() > radii[m] {
                continue;
            }
            self.scene.index.claim_views(&extended.views);
            found[m] = Some((Observation::of(&extended), Ident::Tracked));
            *point = extended;
        }
        points
    }

    /// In 2-D input, after steps 1-3: a marker in a gap of up to `track_gap_frames` frames
    /// takes the point nothing else explained near where its track's constant velocity carries
    /// it (mutual choice as in tracking), unless another missing marker's model places that
    /// point better; a binocular one is recorded as a binocular match. Tracking itself does not
    /// span gaps in 2-D (the extrapolation takes a hidden marker's neighbour's centroids), but a
    /// point left over after identification is the marker whose track it continues: a toe
    /// marker that slid 60 mm on the foot is found by nothing else. Measured on the CMU karate
    /// take (see docs/experiments.md).
    pub(super) fn continue_tracks(
        &self,
        frame: usize,
        anonymous: &mut Vec<Observation>,
        found: &mut [Option<(Observation, Ident)>],
        decisions: &mut Vec<Decision>,
    ) {
        let in_gap = |m: usize| found[m].is_none() && !self.memory.history[m].observed[0];
        let choices = self.track_choices(anonymous, false, self.model.config.track_gap_frames, in_gap);
        let mut used = vec![false; anonymous.len()];
        for TrackChoice { marker: m, point: k, distance_mm, radius_mm } in choices {
            let o = anonymous[k];
            let own = self.model.model_cost(m, &self.scene.predicted_frames, o.position);
            if (0..found.len())
                .any(|j| j != m && found[j].is_none() && self.model.model_cost(j, &self.scene.predicted_frames, o.position) < own)
            {
                continue;
            }
            if o.view_count < 3 {
                decisions.push(Decision {
                    frame,
                    marker: self.model.subject.markers[m].name.clone(),
                    kind: DecisionKind::BinocularMatch,
                    reason: format!(
                        "binocular point {distance_mm:.1} mm from where the marker's track leads across its gap: accepted by the track"
                    ),
                    doubt: (distance_mm / radius_mm * 0.8).clamp(0.0, 0.8),
                });
            }
            found[m] = Some((o, Ident::Tracked));
            used[k] = true;
        }
        remove_used(anonymous, &used);
    }

    /// The points of `anonymous` that markers with a track (those `include` admits, see
    /// [`crate::capture::memory::MarkerHistory::tracked_prediction`] for `just_started` and `gap_frames`) take: each
    /// marker the nearest point in its neighbourhood and each point the nearest marker, when
    /// clearly so ([`CaptureModel::mutual_choices`]).
    pub(super) fn track_choices(
        &self,
        anonymous: &[Observation],
        just_started: bool,
        gap_frames: usize,
        include: impl Fn(usize) -> bool,
    ) -> Vec<TrackChoice> {
        let mut candidates: Vec<(f64, usize, usize)> = Vec::new();
        let mut radii = vec![0.0; self.memory.history.len()];
        for (m, h) in self.memory.history.iter().enumerate() {
            if !include(m) {
                continue;
            }
            let Some((at, radius)) = h.tracked_prediction(&self.model.config, self.memory.frames_seen, just_started, gap_frames) else {
                continue;
            };
            radii[m] = radius;
            for (k, o) in anonymous.iter().enumerate() {
                let d = (o.position - at).length();
                if d <= radius * self.model.config.ambiguity_ratio {
                    candidates.push((d / radius, m, k));
                }
            }
        }
        self.model
            .mutual_choices(&candidates, self.memory.history.len(), anonymous.len())
            .into_iter()
            .map(|(scaled, m, k)| TrackChoice { marker: m, point: k, distance_mm: scaled * radii[m], radius_mm: radii[m] })
            .collect()
    }

    /// Sum of the excesses of point p over marker m's partner distances, against the partners
    /// placed in `found` other than `skip`, and how many partners that was.
    pub(super) fn partner_excess(&self, m: usize, p: DVec3, found: &[Option<(Observation, Ident)>], skip: [usize; 2]) -> (usize, f64) {
        let (mut anchors, mut total) = (0, 0.0);
        for partner in self.model.subject.partners.of(m) {
            if skip.contains(&partner.marker) {
                continue;
            }
            let Some((o, _)) = found[partner.marker] else { continue };
            anchors += 1;
            total += partner.excess(o.position, p, self.model.config.partner_margin_mm);
        }
        (anchors, total)
    }

    /// Step 2's check (beyond the paper): two tracked markers whose points lie within
    /// `swap_radius_mm` of each other exchange them when their partners placed this frame say
    /// so, the excesses over the partner distances summing over `swap_min_excess_mm` as tracked
    /// and under a `swap_gain`-th of that exchanged. Tracks of neighbouring markers that crossed
    /// while one was in a gap (a wrist and a finger marker within 20 mm of each other) otherwise
    /// keep the crossed identities for hundreds of frames (seen in 3-D input; see
    /// docs/experiments.md). The predicted skeleton must not prefer the tracks as they are by
    /// more than the partners prefer them exchanged (`tests/forced_exchange.rs`).
    pub(super) fn swap_tracked_by_partners(&self, frame: usize, found: &mut [Option<(Observation, Ident)>], decisions: &mut Vec<Decision>) {
        let n = found.len();
        for a in 0..n {
            for b in a + 1..n {
                let (Some((oa, Ident::Tracked)), Some((ob, Ident::Tracked))) = (found[a], found[b]) else { continue };
                if (oa.position - ob.position).length() > self.model.config.swap_radius_mm {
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
                // The predicted skeleton has a say too: partner distances cannot tell a segment
                // from its mirror image (four head markers flipped left to right keep every
                // distance), where the skeleton carries each marker to its own side. The exchange
                // is refused when the skeleton prefers the tracks as they are by more than the
                // partners prefer them exchanged.
                // At the calibrated offsets: the offsets learnt while tracking follow a crossed
                // track's identities.
                let carried = |m: usize| {
                    let marker = &self.model.subject.markers[m];
                    self.scene.predicted_frames.point(marker.segment_joint, marker.offset_in_segment)
                };
                let (pa, pb) = (carried(a), carried(b));
                let skeleton_current = oa.position.distance(pa) + ob.position.distance(pb);
                let skeleton_swapped = ob.position.distance(pa) + oa.position.distance(pb);
                if skeleton_swapped - skeleton_current > current - swapped {
                    continue;
                }
                if current > self.model.config.swap_min_excess_mm && swapped * self.model.config.swap_gain < current {
                    found[a] = Some((ob, Ident::Tracked));
                    found[b] = Some((oa, Ident::Tracked));
                    decisions.push(Decision {
                        frame,
                        marker: self.model.subject.markers[a].name.clone(),
                        kind: DecisionKind::SwappedByPartners,
                        reason: format!(
                            "tracks of {} and {} exchanged: partner distances off by {current:.0} mm, {swapped:.0} mm exchanged",
                            self.model.subject.markers[a].name, self.model.subject.markers[b].name
                        ),
                        doubt: 0.5,
                    });
                }
            }
        }
    }

    /// Step 2's second check (beyond the paper): a tracked point that breaks most of its
    /// marker's distances to at least `contest_min_anchors` partners placed this frame, each by
    /// more than `contest_excess_mm`, is withdrawn and offered to step 3 with the untracked
    /// points. Returns the withdrawn (marker, point) pairs for
    /// [`Self::return_uncontested_tracks`]. Where a fast hand's track overshoots, its
    /// extrapolation lands on the neighbouring marker's point, which the tracking then takes: a
    /// fast wrist marker takes its finger marker's point, far off its forearm partner's
    /// distance, while the finger marker loses its track and the wrist's own point goes to
    /// nobody. In the case that prompted this check the data broke the wrist's distances a
    /// frame earlier (the marker moving towards the finger), so the wrist's track is withdrawn
    /// then and restarts instead of overshooting. `contest_excess_mm` sits between two
    /// failures: lower, real wrist and foot markers that far off their partners lose good
    /// points; higher, the overshooting track is kept. 20 mm was chosen by a sweep on the CMU
    /// karate take (see docs/experiments.md).
    pub(super) fn contest_tracks_by_partners(&self, found: &mut [Option<(Observation, Ident)>]) -> Vec<(usize, Observation)> {
        let mut contested = Vec::new();
        for m in 0..found.len() {
            let Some((o, Ident::Tracked)) = found[m] else { continue };
            if self.memory.detached[m] {
                continue;
            }
            let placed = |k: usize| found[k].filter(|_| k != m).map(|(o, _)| o.position);
            let verdict = self.model.subject.partners.verdict(m, o.position, placed, self.model.config.contest_excess_mm);
            if verdict.anchors >= self.model.config.contest_min_anchors && 2 * verdict.misfits > verdict.anchors {
                contested.push((m, o));
            }
        }
        for &(m, _) in &contested {
            found[m] = None;
        }
        contested
    }

    /// Step 2's third check (beyond the paper), once the untracked points are reconstructed: a
    /// tracked marker whose point breaks its placed partners' distances by over
    /// `swap_min_excess_mm` in all takes instead the free point within `max_search_radius_mm`
    /// of it that breaks them least, when that is under a `swap_gain`-th as much; its old point
    /// becomes free for step 3. A hand brushing the waist merges their images; as it leaves, the
    /// waist marker's track follows the hand for a few frames onto the wrist marker's point,
    /// 25 mm off its pelvis partners' distance, while its own point is free (often binocular
    /// in those frames). Measured on the CMU karate take (see docs/experiments.md).
    pub(super) fn move_tracks_to_free_points(
        &self,
        frame: usize,
        anonymous: &mut [Observation],
        found: &mut [Option<(Observation, Ident)>],
        decisions: &mut Vec<Decision>,
    ) {
        let reach = self.model.config.max_search_radius_mm;
        for a in 0..found.len() {
            let Some((oa, Ident::Tracked)) = found[a] else { continue };
            if self.memory.detached[a] {
                continue;
            }
            // Every placed partner counts (a marker is not its own partner).
            let no_skip = [a, a];
            let (na, ea) = self.partner_excess(a, oa.position, found, no_skip);
            if na < self.model.config.partner_min_anchors || ea <= self.model.config.swap_min_excess_mm {
                continue;
            }
            let mut best: Option<(f64, usize)> = None;
            for (k, q) in anonymous.iter().enumerate() {
                if (q.position - oa.position).length() > reach {
                    continue;
                }
                let (_, eq) = self.partner_excess(a, q.position, found, no_skip);
                if eq * self.model.config.swap_gain < ea && best.is_none_or(|(b, _)| eq < b) {
                    best = Some((eq, k));
                }
            }
            let Some((eq, k)) = best else { continue };
            found[a] = Some((anonymous[k], Ident::Tracked));
            anonymous[k] = oa;
            decisions.push(Decision {
                frame,
                marker: self.model.subject.markers[a].name.clone(),
                kind: DecisionKind::MovedByPartners,
                reason: format!("partner distances off by {ea:.0} mm at the tracked point, {eq:.0} mm at a free one"),
                doubt: 0.5,
            });
        }
    }

    /// After step 3: a point [`Self::contest_tracks_by_partners`] withdrew that no other marker
    /// took goes back to its track's marker when that marker is still missing: a real marker
    /// that slid off its partners' distances is still the only one there (a fifth metatarsal
    /// marker 20 mm off its foot in a kick: withdrawn for good, it is predicted off its point,
    /// the foot's fit is lost the next frame and its heel takes the ankle's point). A marker
    /// left without a point while its old one went elsewhere is recorded as a decision.
    pub(super) fn return_uncontested_tracks(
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
                marker: self.model.subject.markers[m].name.clone(),
                kind: DecisionKind::TrackContestedByPartners,
                reason: match taken_by {
                    Some(k) => {
                        format!(
                            "its tracked point breaks its rigid partners' distances; {} explains it",
                            self.model.subject.markers[k].name
                        )
                    }
                    None => "its tracked point breaks its rigid partners' distances".into(),
                },
                doubt: 0.5,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::capture::config::CaptureConfig;
    use crate::capture::observation::point_observation;
    use crate::capture::tests::{demo_subject, posture};
    use crate::skeleton::Pose;

    #[test]
    fn tracked_points_their_partners_contradict_are_contested_moved_and_returned() {
        let subject = demo_subject();
        let frames = crate::skeleton::kinematics::forward_kinematics(&subject.skeleton, &posture(&subject)).unwrap();
        let carried = |m: usize| frames.point(subject.markers[m].segment_joint, subject.markers[m].offset_in_segment);
        // Step 2 driven alone, on 3-D input: the model, an empty memory, an empty scene.
        let model = CaptureModel::new(&subject, &[], CaptureConfig::default());
        let memory = Memory::new(subject.markers.len(), 0, Pose::rest(&subject.skeleton));
        let mut scene = Scene::new(subject.markers.len(), 0);
        let capture = Tracking { model: &model, memory: &memory, scene: &mut scene };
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
}
