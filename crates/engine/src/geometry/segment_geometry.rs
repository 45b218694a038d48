//! Closest points of segments: the geometry of capsules and cylinders shared by the simulator's
//! occlusion model and the capture's body solids (§3.2.1).

use glam::DVec3;

/// The point of segment `a`-`b` closest to `p`.
#[inline]
pub fn closest_on_segment(p: DVec3, a: DVec3, b: DVec3) -> DVec3 {
    let ab = b - a;
    let length2 = ab.length_squared();
    if length2 < 1e-12 {
        return a;
    }
    a + ab * ((p - a).dot(ab) / length2).clamp(0.0, 1.0)
}

/// Squared distance between segments `p1`-`q1` and `p2`-`q2` (either may be a point), by the
/// closest-point method of Ericson, *Real-Time Collision Detection*, §5.1.9.
pub fn segment_distance_squared(p1: DVec3, q1: DVec3, p2: DVec3, q2: DVec3) -> f64 {
    segment_closest_points(p1, q1, p2, q2).0
}

/// [`segment_distance_squared`], and where on `p2`-`q2` (0..1) the closest point lies.
pub fn segment_closest_points(p1: DVec3, q1: DVec3, p2: DVec3, q2: DVec3) -> (f64, f64) {
    const EPS: f64 = 1e-12;
    let d1 = q1 - p1;
    let d2 = q2 - p2;
    let r = p1 - p2;
    let a = d1.length_squared();
    let e = d2.length_squared();
    let f = d2.dot(r);
    let (s, t);
    if a <= EPS && e <= EPS {
        return (r.length_squared(), 0.0);
    }
    if a <= EPS {
        s = 0.0;
        t = (f / e).clamp(0.0, 1.0);
    } else {
        let c = d1.dot(r);
        if e <= EPS {
            t = 0.0;
            s = (-c / a).clamp(0.0, 1.0);
        } else {
            let b = d1.dot(d2);
            let denom = a * e - b * b;
            let s0 = if denom > EPS * a * e { ((b * f - c * e) / denom).clamp(0.0, 1.0) } else { 0.0 };
            let t0 = (b * s0 + f) / e;
            if t0 < 0.0 {
                t = 0.0;
                s = (-c / a).clamp(0.0, 1.0);
            } else if t0 > 1.0 {
                t = 1.0;
                s = ((b - c) / a).clamp(0.0, 1.0);
            } else {
                t = t0;
                s = s0;
            }
        }
    }
    (((p1 + d1 * s) - (p2 + d2 * t)).length_squared(), t)
}

/// Distance from `p` to segment `a`-`b`.
pub fn distance_to_segment(p: DVec3, a: DVec3, b: DVec3) -> f64 {
    (p - closest_on_segment(p, a, b)).length()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn segment_distance_matches_brute_force() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut point = || DVec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
        for case in 0..500 {
            let (p1, q1, p2) = (point(), point(), point());
            // Every tenth second segment is a point (a sphere's axis).
            let q2 = if case % 10 == 0 { p2 } else { point() };
            let mut best = f64::INFINITY;
            for i in 0..=200 {
                for j in 0..=200 {
                    let x = p1.lerp(q1, i as f64 / 200.0);
                    let y = p2.lerp(q2, j as f64 / 200.0);
                    best = best.min(x.distance_squared(y));
                }
            }
            let exact = segment_distance_squared(p1, q1, p2, q2);
            assert!(exact <= best + 1e-12 && best.sqrt() - exact.sqrt() < 0.02, "case {case}: {exact} vs {best}");
        }
        // Parallel segments.
        let d = segment_distance_squared(DVec3::ZERO, DVec3::X, DVec3::new(0.5, 2.0, 0.0), DVec3::new(3.0, 2.0, 0.0));
        assert!((d - 4.0).abs() < 1e-12);
    }

    #[test]
    fn the_closest_point_parameter_is_on_the_second_segment() {
        // The closest point of the x axis segment to a segment crossing above its middle.
        let (d2, t) = segment_closest_points(DVec3::new(0.5, -1.0, 1.0), DVec3::new(0.5, 1.0, 1.0), DVec3::ZERO, DVec3::X);
        assert!((d2 - 1.0).abs() < 1e-12 && (t - 0.5).abs() < 1e-12);
        let (_, t) = segment_closest_points(DVec3::new(3.0, 0.0, 1.0), DVec3::new(3.0, 0.0, 2.0), DVec3::ZERO, DVec3::X);
        assert_eq!(t, 1.0);
    }
}
