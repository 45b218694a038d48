//! Rigid marker pairs: markers whose distance to each other stayed constant over the gym take
//! (beyond the paper; §4.3.5 asks for a rigid model of the markers on a segment).
//!
//! In: labeled gym trajectories (mm). Out: the [`MarkerPair`]s stored in `subject.json`, and
//! resolved against a subject's markers, the [`Partners`] capture asks "is this point at the
//! distances marker m keeps to the markers already identified?". The skeleton's model of a
//! segment is looser than the markers on it: a one-axis ankle carries the toe 20-40 mm off on a
//! real foot, a head fitted from four markers turns by a few degrees, while the four head
//! markers keep their distances to within a millimetre.

use glam::DVec3;

use crate::io::trajectories::{Source, Trajectories};

/// Two markers and the distance they kept while both were observed.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MarkerPair {
    pub a: String,
    pub b: String,
    /// Mean distance, mm.
    pub distance_mm: f64,
    /// Its standard deviation over the frames, mm.
    pub spread_mm: f64,
    /// Frames in which both were observed.
    pub frames: usize,
}

/// Which pairs count as rigid.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct MarkerPairConfig {
    /// Largest standard deviation of the distance, mm. Real forearm markers keep 3-6 mm to each
    /// other (pronation, skin), foot markers 1-8, head markers under 1.
    pub max_spread_mm: f64,
    /// Largest mean distance, mm: about a forearm. In a gym one limb moves while the rest of the
    /// body waits, and far markers look rigid to each other while the limb between them rests.
    pub max_distance_mm: f64,
    /// Fewest frames observed together.
    pub min_frames: usize,
}

impl Default for MarkerPairConfig {
    fn default() -> Self {
        Self { max_spread_mm: 8.0, max_distance_mm: 350.0, min_frames: 30 }
    }
}

/// The rigid pairs of a take's observed samples (predicted and bound ones are left out).
pub fn rigid_marker_pairs(trajectories: &Trajectories, config: &MarkerPairConfig) -> Vec<MarkerPair> {
    let n = trajectories.marker_count();
    // Per pair (a < b at a * n + b): count, sum, sum of squares.
    let mut sums = vec![(0usize, 0.0f64, 0.0f64); n * n];
    let mut seen: Vec<(usize, DVec3)> = Vec::with_capacity(n);
    for f in 0..trajectories.frame_count() {
        seen.clear();
        seen.extend((0..n).filter_map(|m| {
            let s = trajectories.get(f, m)?;
            matches!(s.source, Source::Trinocular | Source::Binocular).then_some((m, s.position))
        }));
        for (i, &(a, pa)) in seen.iter().enumerate() {
            for &(b, pb) in &seen[i + 1..] {
                let d = (pa - pb).length();
                let s = &mut sums[a * n + b];
                *s = (s.0 + 1, s.1 + d, s.2 + d * d);
            }
        }
    }
    let mut pairs = Vec::new();
    for a in 0..n {
        for b in a + 1..n {
            let (count, sum, sq) = sums[a * n + b];
            if count < config.min_frames.max(1) {
                continue;
            }
            let mean = sum / count as f64;
            let spread = (sq / count as f64 - mean * mean).max(0.0).sqrt();
            if spread <= config.max_spread_mm && mean <= config.max_distance_mm {
                pairs.push(MarkerPair {
                    a: trajectories.marker_names[a].clone(),
                    b: trajectories.marker_names[b].clone(),
                    distance_mm: mean,
                    spread_mm: spread,
                    frames: count,
                });
            }
        }
    }
    pairs
}

/// A rigid partner of a marker.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Partner {
    pub marker: usize,
    pub distance_mm: f64,
    pub spread_mm: f64,
}

impl Partner {
    /// How far (mm) `p` is from keeping this partner's distance to `at`, beyond 3 standard
    /// deviations plus `margin_mm` (0 when it keeps it).
    pub fn excess(&self, p: DVec3, at: DVec3, margin_mm: f64) -> f64 {
        (((p - at).length() - self.distance_mm).abs() - 3.0 * self.spread_mm - margin_mm).max(0.0)
    }
}

/// Every marker's rigid partners, by marker index.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Partners {
    of: Vec<Vec<Partner>>,
}

/// What the partners placed in a frame say of a point for a marker.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PartnerVerdict {
    /// Partners placed.
    pub anchors: usize,
    /// Of those, the ones whose distance the point breaks.
    pub misfits: usize,
    /// The most the point breaks a placed partner's distance by beyond its 3 standard
    /// deviations, mm (0 when it breaks none): it breaks none at a margin of at least this.
    pub worst_mm: f64,
}

impl Partners {
    /// Resolve `pairs` against the marker names; Err names the pair (its index) and the marker
    /// that is not one of `names`.
    pub fn resolve(names: &[String], pairs: &[MarkerPair]) -> Result<Self, (usize, String)> {
        let mut of = vec![Vec::new(); names.len()];
        for (i, pair) in pairs.iter().enumerate() {
            let index = |name: &String| names.iter().position(|n| n == name).ok_or_else(|| (i, name.clone()));
            let (a, b) = (index(&pair.a)?, index(&pair.b)?);
            of[a].push(Partner { marker: b, distance_mm: pair.distance_mm, spread_mm: pair.spread_mm });
            of[b].push(Partner { marker: a, distance_mm: pair.distance_mm, spread_mm: pair.spread_mm });
        }
        Ok(Self { of })
    }

    /// Marker m's partners (none for a marker the pairs do not name).
    pub fn of(&self, m: usize) -> &[Partner] {
        self.of.get(m).map_or(&[], Vec::as_slice)
    }

    /// Whether point `p` keeps marker m's distances to the partners `placed` gives a position for
    /// (within 3 standard deviations plus `margin_mm`).
    pub fn verdict(&self, m: usize, p: DVec3, placed: impl Fn(usize) -> Option<DVec3>, margin_mm: f64) -> PartnerVerdict {
        let mut verdict = PartnerVerdict::default();
        for partner in self.of(m) {
            let Some(at) = placed(partner.marker) else { continue };
            verdict.anchors += 1;
            let beyond = partner.excess(p, at, 0.0);
            verdict.misfits += (beyond > margin_mm) as usize;
            verdict.worst_mm = verdict.worst_mm.max(beyond);
        }
        verdict
    }

    /// Where along the ray `(origin, direction)`, `origin + t * direction` (unit direction), marker m best keeps its
    /// distances to the partners `placed` gives a position for, each weighted by its spread,
    /// against a prior `t_prior` of standard deviation `prior_sigma_mm`: a 1 mm grid search within
    /// `search_mm` of the prior (a ray meets each partner's sphere twice; the prior and the other
    /// partners choose). None when no partner is placed.
    pub fn depth_on_ray(
        &self,
        m: usize,
        (origin, direction): (DVec3, DVec3),
        t_prior: f64,
        prior_sigma_mm: f64,
        search_mm: f64,
        placed: impl Fn(usize) -> Option<DVec3>,
    ) -> Option<f64> {
        let mut anchors: Vec<(DVec3, f64, f64)> = Vec::new();
        for partner in self.of(m) {
            if let Some(at) = placed(partner.marker) {
                anchors.push((at, partner.distance_mm, 1.0 / (partner.spread_mm * partner.spread_mm + 1.0)));
            }
        }
        if anchors.is_empty() {
            return None;
        }
        let prior_weight = 1.0 / (prior_sigma_mm * prior_sigma_mm);
        let cost = |t: f64| {
            let p = origin + direction * t;
            let fit: f64 = anchors.iter().map(|&(at, d, w)| w * ((p - at).length() - d).powi(2)).sum();
            fit + prior_weight * (t - t_prior).powi(2)
        };
        let steps = search_mm.max(0.0).round() as i64;
        (-steps..=steps).map(|k| t_prior + k as f64).min_by(|&a, &b| cost(a).total_cmp(&cost(b)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::trajectories::{Ident, MarkerSample};

    fn sample(position: DVec3) -> Option<MarkerSample> {
        Some(MarkerSample { position, source: Source::Trinocular, ident: Ident::Tracked, views: 3 })
    }

    #[test]
    fn a_ray_meets_its_partners_where_their_distances_hold() {
        // The marker sits at (0, 0, 1000) on a ray along z; partners A and B are 100 mm from it,
        // A's sphere meets the ray at 840 and 1000, B's at 1000 and 1160.
        let names: Vec<String> = ["M", "A", "B", "C"].iter().map(|s| s.to_string()).collect();
        let marker = DVec3::new(0.0, 0.0, 1000.0);
        let (a, b, c) = (marker + DVec3::new(60.0, 0.0, -80.0), marker + DVec3::new(0.0, 60.0, 80.0), marker + DVec3::new(100.0, 0.0, 0.0));
        let pair = |other: &str, at: DVec3| MarkerPair {
            a: "M".into(),
            b: other.into(),
            distance_mm: (at - marker).length(),
            spread_mm: 2.0,
            frames: 100,
        };
        let partners = Partners::resolve(&names, &[pair("A", a), pair("B", b), pair("C", c)]).unwrap();
        let only = |keep: &'static [usize]| move |k: usize| keep.contains(&k).then(|| [marker, a, b, c][k]);
        let depth =
            |prior: f64, placed: &'static [usize]| partners.depth_on_ray(0, (DVec3::ZERO, DVec3::Z), prior, 30.0, 90.0, only(placed));
        // The skeleton's depth 40 mm off: the partners bring it back to the 1 mm grid.
        assert_eq!(depth(1040.0, &[1, 2]), Some(1000.0));
        // One partner: the nearer of its two meetings with the ray.
        assert_eq!(depth(1040.0, &[1]), Some(1000.0));
        assert_eq!(depth(1150.0, &[2]), Some(1160.0));
        // C beside the ray's point: its distance barely changes along the ray, the skeleton keeps
        // most of its say.
        let grazing = depth(1040.0, &[3]).unwrap();
        assert!(grazing > 1000.0 && grazing < 1040.0, "depth {grazing}");
        // No partner placed: nothing said.
        assert_eq!(depth(1040.0, &[]), None);
    }

    #[test]
    fn pairs_that_keep_their_distance_are_rigid_and_judge_points() {
        // A and B ride one rigid bar; C slides along it, away from both.
        let names: Vec<String> = ["A", "B", "C"].iter().map(|s| s.to_string()).collect();
        let mut t = Trajectories::new(names.clone(), 0, 60, 100.0);
        for f in 0..60 {
            let a = DVec3::new(f as f64 * 5.0, 0.0, 0.0);
            t.set(f, 0, sample(a));
            t.set(f, 1, sample(a + DVec3::new(0.0, 120.0 + 0.5 * (f % 2) as f64, 0.0)));
            t.set(f, 2, sample(a + DVec3::new(100.0 + 3.0 * f as f64, 0.0, 0.0)));
        }
        let pairs = rigid_marker_pairs(&t, &MarkerPairConfig::default());
        assert_eq!(pairs.len(), 1, "{pairs:?}");
        assert_eq!((pairs[0].a.as_str(), pairs[0].b.as_str()), ("A", "B"));
        assert!((pairs[0].distance_mm - 120.25).abs() < 1e-9 && (pairs[0].spread_mm - 0.25).abs() < 1e-9, "{:?}", pairs[0]);

        let partners = Partners::resolve(&names, &pairs).unwrap();
        let placed = |k: usize| (k == 0).then_some(DVec3::ZERO);
        // 121 mm is 0.75 mm off the pair's 120.25, its 3 standard deviations; 125 mm breaks it by 4.
        let keeps = partners.verdict(1, DVec3::new(0.0, 121.0, 0.0), placed, 1.0);
        assert_eq!((keeps.anchors, keeps.misfits), (1, 0));
        assert!(keeps.worst_mm < 1e-6, "{keeps:?}");
        let breaks = partners.verdict(1, DVec3::new(0.0, 125.0, 0.0), placed, 1.0);
        assert_eq!((breaks.anchors, breaks.misfits), (1, 1));
        assert!((breaks.worst_mm - 4.0).abs() < 1e-6, "{breaks:?}");
        assert_eq!(partners.verdict(1, DVec3::new(0.0, 125.0, 0.0), placed, 4.5).misfits, 0, "a 4.5 mm margin covers it");
        assert_eq!(partners.verdict(2, DVec3::ZERO, placed, 1.0), PartnerVerdict::default());
        assert_eq!(Partners::resolve(&names[..2], &[MarkerPair { b: "C".into(), ..pairs[0].clone() }]), Err((0, "C".into())));
    }
}
