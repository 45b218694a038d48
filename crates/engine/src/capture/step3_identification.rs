//! Step 3 of the marker inventory (§3.2.2): identifying anonymous points, by the subject's rigid
//! marker pairs (beyond the paper), by the distance to the predicted joint (the paper's step), and
//! in 3-D input by elimination.
//!
//! In: the points steps 1-2 left anonymous, the markers placed so far in `found`, the predicted
//! joint frames and body solids. Out: newly identified markers in `found` (their points leave
//! `anonymous`), contested points, recovery trials for the fit, and the decisions.

use glam::DVec3;

use crate::calibration::marker_pairs::Partner;
use crate::capture::memory::Memory;
use crate::capture::model::CaptureModel;
use crate::capture::observation::{remove_used, Observation};
use crate::capture::scene::Scene;
use crate::io::trajectories::Ident;
use crate::stereo::triangulation::solve_robust;
use crate::tracking::assignment::assign;
use crate::tracking::{Decision, DecisionKind};

/// Step 3's inputs: the model, each marker's history, and this frame's predicted skeleton and
/// centroids (read only). Its outputs are what each method returns and writes into the `found`,
/// `anonymous` and `decisions` it is given.
pub(super) struct Identification<'s, 'a> {
    pub(super) model: &'s CaptureModel<'a>,
    pub(super) memory: &'s Memory,
    pub(super) scene: &'s Scene,
}

impl Identification<'_, '_> {
    /// Step 3, by rigid partners (beyond the paper): first, a point step 3 gave a marker is
    /// taken back when it breaks most of the distances to the marker's partners placed this
    /// frame ([`crate::calibration::subject::Subject::partners`]); then each marker still missing takes the point (binocular
    /// ones too) that keeps its distance to at least `partner_min_anchors` placed partners
    /// (within 3 standard deviations plus `partner_margin_mm`), within `partner_gate_mm` of
    /// where the predicted skeleton carries it, when that point is the only one that does with
    /// every tolerance `partner_doubt_mm` wider and no other missing marker claims it so.
    /// Repeated while markers are found (each found one anchors its partners); when none is,
    /// three missing markers that are partners of each other may be found together
    /// ([`Self::rigid_triangle`]). The skeleton's model of a segment is looser than the markers
    /// on it: a real toe sits 20-40 mm off a one-axis ankle's sphere, while its distances to the
    /// heel and the fifth metatarsal hold within a few mm. Binocular points are taken too: the
    /// partners' distances check what two views alone cannot (see docs/experiments.md).
    pub(super) fn identify_by_partners(
        &self,
        frame: usize,
        anonymous: &mut Vec<Observation>,
        found: &mut [Option<(Observation, Ident)>],
        decisions: &mut Vec<Decision>,
        check_views: bool,
    ) {
        let subject = self.model.subject;
        let partners = &subject.partners;
        let (margin, doubt, min_anchors) =
            (self.model.config.partner_margin_mm, self.model.config.partner_doubt_mm, self.model.config.partner_min_anchors);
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
                    kind: DecisionKind::RejectedByPartners,
                    reason: format!(
                        "the point breaks {} of the {} distances to its rigid partners: identity withdrawn",
                        verdict.misfits, verdict.anchors
                    ),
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
                let at = self.model.model_position(m, &self.scene.predicted_frames);
                let (mut tight, mut loose) = (Vec::new(), 0usize);
                for (c, o) in anonymous.iter().enumerate() {
                    if (o.position - at).length() > self.model.config.partner_gate_mm {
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

    /// Step 3: missing markers ↔ anonymous points by the skeleton (Hungarian on the distance to
    /// the model position). With `check_views`, a chosen 2-D point's views undergo the visibility
    /// and occlusion checks and the point is re-solved from those that pass. Identified points
    /// leave `anonymous`; the points of an assignment left contested are added to `contested`.
    pub(super) fn identify_by_joint(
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
                let d = self.model.model_cost(m, &self.scene.predicted_frames, o.position);
                // Binocular points only when nothing trinocular explains the marker (step 1).
                cost[r * cols + c] = d + if o.view_count < 3 { 5.0 } else { 0.0 };
            }
        }
        let chosen = assign(missing.len(), cols, &cost);
        let ratio = self.model.config.ambiguity_ratio;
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
            let name = &self.model.subject.markers[m].name;
            if rival_point || rival_marker {
                contested.push(anonymous[c].position);
                contested.extend((0..cols).filter(|&c2| c2 != c && cost[r * cols + c2] < margin).map(|c2| anonymous[c2].position));
                decisions.push(Decision {
                    frame,
                    marker: name.clone(),
                    kind: DecisionKind::ContestedIdentity,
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
                        kind: DecisionKind::RejectedViews,
                        reason: "the point's views fail the visibility or occlusion check for this marker".into(),
                        doubt: 0.3,
                    });
                    continue;
                };
                o = checked;
                if !self.model.fits_model(m, &self.scene.predicted_frames, o.position) {
                    continue;
                }
            }
            if o.view_count < 3 {
                let gate = self.model.model_gate(m);
                decisions.push(Decision {
                    frame,
                    marker: name.clone(),
                    kind: DecisionKind::BinocularMatch,
                    reason: format!(
                        "binocular point {:.1} mm from where the skeleton carries the marker: accepted by the skeleton",
                        d - 5.0
                    ),
                    doubt: ((d - 5.0) / gate).clamp(0.0, 1.0) * 0.8,
                });
            }
            used[c] = true;
            found[m] = Some((o, Ident::Joint));
        }
        remove_used(anonymous, &used);
    }

    /// The point partners chose for marker m, re-solved from the views the body lets see it
    /// when those still keep its partners' distances. When they leave too few, or move the
    /// point off its partners, the partners' word stands: the visibility check judges a normal
    /// the skeleton carries, which a wrist's pronation turns.
    pub(super) fn partner_checked_views(
        &self,
        m: usize,
        o: Observation,
        found: &[Option<(Observation, Ident)>],
        check_views: bool,
    ) -> Observation {
        if !check_views {
            return o;
        }
        let placed = |k: usize| found[k].map(|(o, _)| o.position);
        match self.checked_views(m, &o) {
            Some(checked)
                if self.model.subject.partners.verdict(m, checked.position, placed, self.model.config.partner_margin_mm).misfits == 0 =>
            {
                checked
            }
            _ => o,
        }
    }

    /// Three missing markers, partners of each other, found together: the only three
    /// trinocular points, each within `partner_gate_mm` of where the predicted skeleton carries
    /// its marker, that keep all three distances (tightly, and no other three loosely). Starts
    /// a cluster the skeleton lost whole (a foot after a fast kick), whose markers have no placed
    /// partner to be found by.
    pub(super) fn rigid_triangle(&self, anonymous: &[Observation], found: &[Option<(Observation, Ident)>]) -> Option<[(usize, usize); 3]> {
        let partners = &self.model.subject.partners;
        let (margin, doubt) = (self.model.config.partner_margin_mm, self.model.config.partner_doubt_mm);
        // Each marker's trinocular points within the partner gate, computed once when first asked.
        let near_cache: Vec<std::cell::OnceCell<Vec<usize>>> = (0..found.len()).map(|_| std::cell::OnceCell::new()).collect();
        let near = |m: usize| -> &[usize] {
            near_cache[m].get_or_init(|| {
                let at = self.model.model_position(m, &self.scene.predicted_frames);
                (0..anonymous.len())
                    .filter(|&c| anonymous[c].view_count >= 3 && (anonymous[c].position - at).length() <= self.model.config.partner_gate_mm)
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
                                if pa.excess(p1, p0, margin) == 0.0 && pb.excess(p2, p0, margin) == 0.0 && ab.excess(p2, p1, margin) == 0.0
                                {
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
    /// (a wrist's point to the hip marker beside it).
    pub(super) fn recovery_trials(
        &self,
        anonymous: &[Observation],
        found: &[Option<(Observation, Ident)>],
        contested: &[DVec3],
    ) -> Vec<(usize, Observation)> {
        let missing: Vec<usize> = (0..found.len()).filter(|&m| found[m].is_none() && self.model.rigid[m]).collect();
        let candidates: Vec<&Observation> = anonymous.iter().filter(|o| o.view_count >= 3 && !contested.contains(&o.position)).collect();
        if missing.is_empty() || candidates.is_empty() {
            return Vec::new();
        }
        let cols = candidates.len();
        let mut cost = vec![f64::INFINITY; missing.len() * cols];
        for (r, &m) in missing.iter().enumerate() {
            let at = self.model.model_position(m, &self.scene.predicted_frames);
            for (c, o) in candidates.iter().enumerate() {
                let d = (o.position - at).length();
                if d <= self.model.config.recovery_gate_mm {
                    cost[r * cols + c] = d;
                }
            }
        }
        assign(missing.len(), cols, &cost).into_iter().enumerate().filter_map(|(r, c)| c.map(|c| (missing[r], *candidates[c]))).collect()
    }

    /// The observation with only the views the body lets see marker m, re-solved; None when
    /// fewer than two remain.
    pub(super) fn checked_views(&self, m: usize, o: &Observation) -> Option<Observation> {
        let segment = self.model.subject.markers[m].segment_joint;
        let mut views = o.views;
        views.retain(|c, _| {
            self.model.shape.sees(m, o.position, segment, &self.scene.predicted_frames, &self.scene.body, self.model.cameras[c].centre())
        });
        if views.len() == o.views.len() {
            return Some(*o);
        }
        let point = solve_robust(self.model.cameras, &self.scene.undistorted, &mut views, &self.model.config.triangulation)?;
        Some(Observation::of(&point))
    }

    /// Step 3 in 3-D input, last: every point of the input is some marker's, so a point still
    /// unexplained is the one missing marker within `elimination_reach_mm` of it, when that
    /// marker has no other such point (around where its track ended when that was at most
    /// `track_gap_frames` frames ago, else where the predicted skeleton carries it). This finds
    /// what neither the track nor any model can: a toe marker knocked off the foot onto the
    /// floor, a wrist marker that moved past its finger marker while hidden. Not in 2-D input,
    /// where points left over include ghosts (see docs/experiments.md).
    pub(super) fn identify_by_elimination(
        &self,
        frame: usize,
        anonymous: &mut Vec<Observation>,
        found: &mut [Option<(Observation, Ident)>],
        decisions: &mut Vec<Decision>,
    ) {
        let reach = self.model.config.elimination_reach_mm;
        let missing: Vec<usize> = (0..found.len()).filter(|&m| found[m].is_none()).collect();
        let centres: Vec<DVec3> = missing
            .iter()
            .map(|&m| match self.memory.history[m].last_track {
                Some(t) if t.reaches(self.memory.frames_seen, self.model.config.track_gap_frames) => t.position,
                _ => self.model.model_position(m, &self.scene.predicted_frames),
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
                marker: self.model.subject.markers[m].name.clone(),
                kind: DecisionKind::IdentifiedByElimination,
                reason: format!(
                    "the only point left within {reach:.0} mm of the marker ({:.0} mm away), and no other missing marker near it",
                    (anonymous[k].position - centres[i]).length()
                ),
                doubt: 0.3,
            });
        }
        remove_used(anonymous, &used);
    }
}
