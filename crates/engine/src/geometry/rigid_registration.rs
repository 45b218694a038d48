//! Rigid registration: the proper rigid motion between two sets of corresponding points, and the
//! search for a segment's marker pattern among anonymous points.
//!
//! In: a *pattern* (where each marker of one rigid segment sits, in any one frame; a marker not
//! known is `None`) and anonymous points. Out: [`PatternMatch`]es, each an assignment of points to
//! the pattern's markers with the rigid motion that carries the pattern onto them.
//!
//! The motion is the least-squares rotation and translation of Arun, Huang and Blostein (1987),
//! restricted to proper rotations (determinant +1): a marker pattern and its mirror image keep
//! every pairwise distance, so identification by distances alone cannot tell a left marker from a
//! right one, or a foot's toe from its fifth metatarsal when they sit at the same distances from
//! the heel. A proper rigid fit of four or more non-coplanar markers can: the mirrored assignment
//! leaves a residual as large as the pattern itself (issue 20's "registering the segment's marker
//! pattern with handedness").
//!
//! The search (used to find a segment whose markers were all lost at once): every pair of
//! points at one of the pattern's pair distances, within `tolerance_mm`, seeds a hypothesis; a third
//! point at the distances of a third marker to both fixes the motion; every other marker then
//! takes the nearest point within `tolerance_mm` of where the motion carries it. Hypotheses are
//! ranked by markers matched, then by RMS residual.

use glam::{DMat3, DQuat, DVec3};
use nalgebra::Matrix3;

/// The rigid motion (rotation, translation) taking `reference` points onto `current`, least
/// squares (Arun, Huang and Blostein 1987), a proper rotation; None with fewer than 3 points or
/// a degenerate (collinear) shape.
pub fn register(reference: &[DVec3], current: &[DVec3]) -> Option<(DQuat, DVec3)> {
    if reference.len() < 3 || reference.len() != current.len() {
        return None;
    }
    let n = reference.len() as f64;
    let rc = reference.iter().copied().sum::<DVec3>() / n;
    let cc = current.iter().copied().sum::<DVec3>() / n;
    let mut h = Matrix3::<f64>::zeros();
    for (r, c) in reference.iter().zip(current) {
        let (r, c) = (*r - rc, *c - cc);
        h += nalgebra::Vector3::new(r.x, r.y, r.z) * nalgebra::RowVector3::new(c.x, c.y, c.z);
    }
    let svd = h.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    if svd.singular_values[1] < 1e-6 * svd.singular_values[0].max(1e-12) {
        return None; // collinear: rotation about the line undetermined
    }
    let mut v = v_t.transpose();
    let mut r = v * u.transpose();
    if r.determinant() < 0.0 {
        v.column_mut(2).neg_mut();
        r = v * u.transpose();
    }
    let rotation = DMat3::from_cols(
        DVec3::new(r[(0, 0)], r[(1, 0)], r[(2, 0)]),
        DVec3::new(r[(0, 1)], r[(1, 1)], r[(2, 1)]),
        DVec3::new(r[(0, 2)], r[(1, 2)], r[(2, 2)]),
    );
    let q = DQuat::from_mat3(&rotation).normalize();
    Some((q, cc - q * rc))
}

/// One placement of a pattern on anonymous points.
#[derive(Debug, Clone, PartialEq)]
pub struct PatternMatch {
    /// Per pattern marker, the index of the point it takes (`None`: not matched).
    pub assignment: Vec<Option<usize>>,
    /// Markers matched.
    pub matched: usize,
    /// RMS distance of the matched points from where the motion carries their markers, mm.
    pub rms_mm: f64,
}

impl PatternMatch {
    /// Better: more markers matched, then a smaller residual.
    fn beats(&self, other: &PatternMatch) -> bool {
        self.matched > other.matched || (self.matched == other.matched && self.rms_mm < other.rms_mm)
    }
}

/// The best placements of `pattern` on `points` (at most `keep`, best first, distinct
/// assignments), matching at least `min_matched` markers, each within `tolerance_mm` of where the
/// proper rigid motion fitted to all matched markers carries it.
pub fn match_pattern(pattern: &[Option<DVec3>], points: &[DVec3], tolerance_mm: f64, min_matched: usize, keep: usize) -> Vec<PatternMatch> {
    let known: Vec<usize> = (0..pattern.len()).filter(|&i| pattern[i].is_some()).collect();
    let mut found: Vec<PatternMatch> = Vec::new();
    if known.len() < 3 || points.len() < 3 || min_matched > known.len() {
        return found;
    }
    let at = |i: usize| pattern[i].expect("known pattern marker");
    // The seed markers: the pair farthest apart, and the marker farthest from their line (the
    // best-conditioned triangle the pattern has).
    let (mut a, mut b, mut best) = (known[0], known[1], -1.0);
    for (x, &i) in known.iter().enumerate() {
        for &j in &known[x + 1..] {
            let d = at(i).distance(at(j));
            if d > best {
                (a, b, best) = (i, j, d);
            }
        }
    }
    let line = (at(b) - at(a)).normalize_or_zero();
    let off_line = |i: usize| (at(i) - at(a)).reject_from_normalized(line).length();
    let Some(&c) = known.iter().filter(|&&i| i != a && i != b).max_by(|&&i, &&j| off_line(i).total_cmp(&off_line(j))) else {
        return found;
    };
    let (ab, ac, bc) = (at(a).distance(at(b)), at(a).distance(at(c)), at(b).distance(at(c)));
    let near = |d: f64, want: f64| (d - want).abs() <= tolerance_mm;
    for pa in 0..points.len() {
        for pb in 0..points.len() {
            if pa == pb || !near(points[pa].distance(points[pb]), ab) {
                continue;
            }
            for pc in 0..points.len() {
                if pc == pa || pc == pb || !near(points[pa].distance(points[pc]), ac) || !near(points[pb].distance(points[pc]), bc) {
                    continue;
                }
                let Some(candidate) = place(pattern, &known, points, [(a, pa), (b, pb), (c, pc)], tolerance_mm) else { continue };
                if candidate.matched < min_matched || found.iter().any(|f| f.assignment == candidate.assignment) {
                    continue;
                }
                let slot = found.iter().position(|f| candidate.beats(f)).unwrap_or(found.len());
                found.insert(slot, candidate);
                found.truncate(keep.max(1));
            }
        }
    }
    found
}

/// The placement seeded by three marker-to-point pairs: each other marker takes the nearest
/// unused point within `tolerance_mm` of where the seed's motion carries it, the motion is refitted
/// to all matched markers, and every match must hold under it.
fn place(
    pattern: &[Option<DVec3>],
    known: &[usize],
    points: &[DVec3],
    seed: [(usize, usize); 3],
    tolerance_mm: f64,
) -> Option<PatternMatch> {
    let at = |i: usize| pattern[i].expect("known pattern marker");
    let (q, t) = register(&seed.map(|(i, _)| at(i)), &seed.map(|(_, k)| points[k]))?;
    let mut assignment: Vec<Option<usize>> = vec![None; pattern.len()];
    let mut used = vec![false; points.len()];
    for (i, k) in seed {
        assignment[i] = Some(k);
        used[k] = true;
    }
    for &i in known {
        if assignment[i].is_some() {
            continue;
        }
        let expected = q * at(i) + t;
        let nearest = (0..points.len())
            .filter(|&k| !used[k])
            .map(|k| (points[k].distance(expected), k))
            .filter(|(d, _)| *d <= tolerance_mm)
            .min_by(|x, y| x.0.total_cmp(&y.0));
        if let Some((_, k)) = nearest {
            assignment[i] = Some(k);
            used[k] = true;
        }
    }
    // Refit to every matched marker: the seed alone is a triangle, which its mirror image fits too.
    let matched: Vec<usize> = known.iter().copied().filter(|&i| assignment[i].is_some()).collect();
    let from: Vec<DVec3> = matched.iter().map(|&i| at(i)).collect();
    let to: Vec<DVec3> = matched.iter().map(|&i| points[assignment[i].expect("matched")]).collect();
    let (q, t) = register(&from, &to)?;
    let mut sq = 0.0;
    for (f, p) in from.iter().zip(&to) {
        let e = (q * *f + t).distance(*p);
        if e > tolerance_mm {
            return None;
        }
        sq += e * e;
    }
    Some(PatternMatch { matched: matched.len(), rms_mm: (sq / matched.len() as f64).sqrt(), assignment })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A foot-like pattern: heel, two midfoot markers and three toe markers (mm).
    fn foot() -> Vec<DVec3> {
        vec![
            DVec3::new(0.0, 0.0, 40.0),
            DVec3::new(90.0, 0.0, 70.0),
            DVec3::new(100.0, -40.0, 30.0),
            DVec3::new(200.0, 0.0, 20.0),
            DVec3::new(170.0, -40.0, 15.0),
            DVec3::new(170.0, 35.0, 15.0),
        ]
    }

    #[test]
    fn a_moved_pattern_is_found_among_distractors_with_every_marker_right() {
        let pattern: Vec<Option<DVec3>> = foot().into_iter().map(Some).collect();
        let q = DQuat::from_euler(glam::EulerRot::XYZ, 0.4, -1.1, 2.0);
        let t = DVec3::new(500.0, -200.0, 300.0);
        // The points in another order, with noise, and distractors around them.
        let order = [3, 0, 5, 1, 4, 2];
        let mut points: Vec<DVec3> = order.iter().map(|&i| q * foot()[i] + t + DVec3::splat(0.7 * (i as f64 - 2.5))).collect();
        points.extend([t + DVec3::new(60.0, 10.0, 0.0), t + DVec3::new(-80.0, 30.0, 50.0), t + DVec3::new(150.0, 150.0, 0.0)]);
        let found = match_pattern(&pattern, &points, 10.0, 4, 2);
        assert_eq!(found[0].matched, 6);
        for (i, k) in found[0].assignment.iter().enumerate() {
            assert_eq!(order[k.unwrap()], i, "marker {i}");
        }
        assert!(found[0].rms_mm < 3.0, "{}", found[0].rms_mm);
    }

    #[test]
    fn an_exchange_of_two_markers_at_the_same_distances_costs_a_residual_and_a_mirror_foot_never_fits_whole() {
        // The toe's lateral and medial markers sit at nearly the same distances from the heel and
        // the midfoot: distances alone hardly tell them apart. A proper rigid fit does.
        let q = DQuat::from_rotation_z(1.3);
        let points: Vec<DVec3> = foot().iter().map(|p| q * *p + DVec3::new(40.0, 10.0, 0.0)).collect();
        let residual = |order: &[usize]| {
            let to: Vec<DVec3> = order.iter().map(|&k| points[k]).collect();
            let (r, t) = register(&foot(), &to).unwrap();
            (foot().iter().zip(&to).map(|(f, p)| (r * *f + t).distance_squared(*p)).sum::<f64>() / 6.0).sqrt()
        };
        assert!(residual(&[0, 1, 2, 3, 4, 5]) < 1e-9);
        let exchanged = residual(&[0, 1, 2, 3, 5, 4]);
        assert!(exchanged > 20.0, "the exchanged toe markers fit within {exchanged:.1} mm");
        let pattern: Vec<Option<DVec3>> = foot().into_iter().map(Some).collect();
        let found = match_pattern(&pattern, &points, 10.0, 4, 4);
        assert_eq!((found[0].matched, &found[0].assignment), (6, &(0..6).map(Some).collect::<Vec<_>>()));
        assert!(found[1..].iter().all(|f| f.matched < 6), "{found:?}");
        // A left foot for a right one keeps every distance, but not all six markers fit it.
        let mirrored: Vec<DVec3> = foot().iter().map(|p| DVec3::new(p.x, -p.y, p.z) + DVec3::new(0.0, 300.0, 0.0)).collect();
        assert!(match_pattern(&pattern, &mirrored, 10.0, 3, 4).iter().all(|f| f.matched < 6));
    }

    #[test]
    fn register_refuses_a_line_and_recovers_a_motion() {
        let line = [DVec3::ZERO, DVec3::X, DVec3::X * 2.0];
        assert!(register(&line, &line).is_none());
        let q = DQuat::from_rotation_z(0.7);
        let moved: Vec<DVec3> = foot().iter().map(|p| q * *p + DVec3::Y * 5.0).collect();
        let (r, t) = register(&foot(), &moved).unwrap();
        assert!(r.angle_between(q) < 1e-9 && (t - DVec3::Y * 5.0).length() < 1e-9);
    }
}
