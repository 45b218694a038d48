//! Step 5 in 2-D input (beyond the paper): a missing marker that one camera alone still sees. Its
//! view adds a line of sight to the fit, and a predicted marker is placed on it, at the depth its
//! rigid partners' distances choose.
//!
//! In: the frame's samples, the fitted and predicted joint frames, the centroids no point used,
//! the image tracks. Out: the lone view chosen for each marker (`lone_views`) and the predicted
//! samples moved onto their lines of sight.

use glam::{DVec2, DVec3};

use crate::capture::memory::Memory;
use crate::capture::model::CaptureModel;
use crate::capture::scene::Scene;
use crate::io::trajectories::{Ident, MarkerSample, Source};

/// The lone-view step's inputs: the model, the markers' image tracks, and this frame's centroids
/// (it claims the views it places markers on, and records them in `scene.lone_views`).
pub(super) struct LoneViews<'s, 'a> {
    pub(super) model: &'s CaptureModel<'a>,
    pub(super) memory: &'s Memory,
    pub(super) scene: &'s mut Scene,
}

impl LoneViews<'_, '_> {
    /// Step 5, 2-D input: a predicted marker that one camera still sees (a centroid no point
    /// used lies where the marker's image track in that camera leads, within
    /// `image_track_gate_px`; else within `single_view_reach_mm` of where the predicted skeleton
    /// put it before the fit, or the fitted one after; and no identified marker's image is
    /// nearly as near) is moved onto that centroid's line of sight: the view fixes two of its
    /// three coordinates; the depth is where its placed rigid partners' distances hold best,
    /// against the fitted skeleton's depth
    /// ([`Partners::depth_on_ray`](crate::calibration::marker_pairs::Partners::depth_on_ray)), else
    /// the skeleton's. The nearest such view of each marker is used, each centroid for one
    /// marker at most. Not gated by the visibility check: its prediction is a hidden marker's,
    /// and many lone views of wrongly predicted markers fail it. The partners' depth places
    /// more predicted markers right than the skeleton's alone. The image tracks (the paper's
    /// 2-D tracking, kept up while one camera alone sees the marker) find the views of markers
    /// the skeleton carries further off. Measured on the CMU karate take (see
    /// docs/experiments.md).
    pub(super) fn place_on_single_views(&mut self, samples: &mut [Option<MarkerSample>], before_fit: &[Option<(f64, u16, u32)>]) {
        self.scene.lone_views.iter_mut().for_each(|v| *v = None);
        if self.model.cameras.is_empty() {
            return;
        }
        let predicted = |m: usize| samples[m].is_some_and(|s| s.ident == Ident::Predicted);
        let mut chosen: Vec<Option<(f64, u16, u32)>> =
            (0..samples.len()).map(|m| before_fit.get(m).copied().flatten().filter(|_| predicted(m))).collect();
        let taken: Vec<u32> = chosen.iter().flatten().map(|&(_, _, i)| i).collect();
        let found = self.find_lone_views(
            samples,
            |m| (predicted(m) && chosen[m].is_none()).then(|| samples[m].map(|s| s.position)).flatten(),
            &taken,
            self.model.config.single_view_reach_mm,
            None,
        );
        for (m, choice) in found.into_iter().enumerate() {
            if chosen[m].is_none() {
                chosen[m] = choice;
            }
        }
        let placed: Vec<Option<DVec3>> =
            samples.iter().map(|s| s.filter(|s| s.ident != Ident::Predicted && s.source != Source::Bound).map(|s| s.position)).collect();
        for (m, choice) in chosen.into_iter().enumerate() {
            let (Some((_, c, i)), Some(s)) = (choice, samples[m].as_mut()) else { continue };
            let (origin, direction) = self.model.cameras[c as usize].ray_undistorted(self.scene.undistorted.point(i as usize));
            let t_skeleton = (s.position - origin).dot(direction);
            let sigma = self.model.config.single_view_depth_sigma_mm;
            let t = self.model.subject.partners.depth_on_ray(m, (origin, direction), t_skeleton, sigma, 3.0 * sigma, |k| placed[k]);
            s.position = origin + direction * t.unwrap_or(t_skeleton);
            self.scene.lone_views[m] = Some((c, i));
        }
        // Then, wider, the lone views of markers the skeleton carries too far off for them (a
        // wrist marker the hand's fit swings 60 mm about its other two markers), where the
        // marker's placed partners find a depth on the line of sight that keeps all of their
        // distances. `partner_view_reach_mm` and `partner_view_clear_px` were chosen by a sweep
        // on the CMU karate take (see docs/experiments.md).
        let wide = self.model.config.partner_view_reach_mm;
        let margin = self.model.config.partner_margin_mm;
        let anchored = |m: usize| self.model.subject.partners.of(m).iter().filter(|p| placed[p.marker].is_some()).count() >= 2;
        let taken: Vec<u32> = self.scene.lone_views.iter().flatten().map(|&(_, i)| i).collect();
        let wanted: Vec<Option<DVec3>> = samples
            .iter()
            .enumerate()
            .map(|(m, s)| {
                s.filter(|s| s.ident == Ident::Predicted && self.scene.lone_views[m].is_none() && anchored(m)).map(|s| s.position)
            })
            .collect();
        let found = self.find_lone_views(samples, |m| wanted[m], &taken, wide, Some(self.model.config.partner_view_clear_px));
        for (m, choice) in found.into_iter().enumerate() {
            let (Some((_, c, i)), Some(s)) = (choice, samples[m].as_mut()) else { continue };
            let (origin, direction) = self.model.cameras[c as usize].ray_undistorted(self.scene.undistorted.point(i as usize));
            let t_skeleton = (s.position - origin).dot(direction);
            let Some(t) = self.model.subject.partners.depth_on_ray(m, (origin, direction), t_skeleton, wide, 2.0 * wide, |k| placed[k])
            else {
                continue;
            };
            let p = origin + direction * t;
            let verdict = self.model.subject.partners.verdict(m, p, |k| placed[k], margin);
            if verdict.anchors >= 2 && verdict.misfits == 0 {
                s.position = p;
                self.scene.lone_views[m] = Some((c, i));
            }
        }
    }

    /// The lone views (distance / gate, camera, centroid) of the markers `around` gives a position
    /// for: free centroids not in `taken`, where the marker's image track leads in a camera, else
    /// within `reach` mm of that position, unless an identified marker of `samples` (one not
    /// predicted) has its image nearly as near (that marker's, seen in a view its point left
    /// out), or with `others_px`, within that many pixels of the centroid.
    pub(super) fn find_lone_views(
        &self,
        samples: &[Option<MarkerSample>],
        around: impl Fn(usize) -> Option<DVec3>,
        taken: &[u32],
        reach: f64,
        others_px: Option<f64>,
    ) -> Vec<Option<(f64, u16, u32)>> {
        let n_cam = self.model.cameras.len();
        let ratio = self.model.config.ambiguity_ratio;
        let someone_elses = |m: usize, c: usize, at: DVec2, d: f64| {
            let near = others_px.unwrap_or(d * ratio);
            samples.iter().enumerate().any(|(k, t)| {
                k != m
                    && t.is_some_and(|t| {
                        t.ident != Ident::Predicted
                            && self.model.cameras[c].project_undistorted(t.position).is_some_and(|q| (q - at).length() <= near)
                    })
            })
        };
        let free = |i: usize| !self.scene.index.is_claimed(i) && !taken.contains(&(i as u32));
        let wanted: Vec<(usize, DVec3)> = (0..samples.len()).filter_map(|m| around(m).map(|p| (m, p))).collect();
        // First the image tracks: the free centroid nearest where the marker's image in a camera
        // is carried by its last two positions there.
        let mut track_claims: Vec<(f64, u32, u16, u32)> = Vec::new();
        for &(m, _) in &wanted {
            for c in 0..n_cam {
                let [Some(p1), p2] = self.memory.image_tracks[m * n_cam + c] else { continue };
                let step = p2.map_or(DVec2::ZERO, |p2| p1 - p2);
                let gate = self.model.config.image_track_gate_px + 0.5 * step.length();
                self.scene.index.for_each_near(c, p1 + step, gate * ratio, |i, d| {
                    if free(i) && !someone_elses(m, c, self.scene.undistorted.point(i), d) {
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
            for (c, camera) in self.model.cameras.iter().enumerate() {
                let Some((px, depth)) = camera.project_undistorted_with_depth(position) else { continue };
                if depth <= 0.0 {
                    continue;
                }
                let gate = (reach * camera.intrinsics.x_axis.x / depth).max(self.model.config.min_gate_px);
                self.scene.index.for_each_near(c, px, gate * ratio, |i, d| {
                    if free(i) && !tracked.contains(&(i as u32)) && !someone_elses(m, c, self.scene.undistorted.point(i), d) {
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
    /// ([`CaptureModel::mutual_choices`]).
    pub(super) fn lone_view_choices(&self, claims: &[(f64, u32, u16, u32)], markers: usize) -> Vec<Option<(f64, u16, u32)>> {
        let mut chosen: Vec<Option<(f64, u16, u32)>> = vec![None; markers];
        if claims.is_empty() {
            return chosen;
        }
        let n_cam = self.model.cameras.len();
        let candidates: Vec<(f64, usize, usize)> =
            claims.iter().map(|&(d, m, c, i)| (d, m as usize * n_cam + c as usize, i as usize)).collect();
        for (d, view, i) in self.model.mutual_choices(&candidates, markers * n_cam, self.scene.undistorted.len()) {
            let slot = &mut chosen[view / n_cam];
            if slot.is_none_or(|(best, _, _)| d < best) {
                *slot = Some((d, (view % n_cam) as u16, i as u32));
            }
        }
        chosen
    }
}
