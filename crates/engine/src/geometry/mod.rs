//! Geometry the stages share: the capture cameras' models (OpenCV pinhole with distortion, or the
//! paper's raw 3×4 projection, §3), the closest points of segments behind the body solids, and
//! rigid registration (a segment's marker pattern found among anonymous points, with handedness).

pub mod camera;
pub mod rigid_registration;
pub mod segment_geometry;

/// Whether `value > bound` fails, a NaN on either side included: the guards on determinants,
/// depths and eigenvalues refuse a NaN as they refuse a value too small (`value <= bound` would let
/// it through). The same as `!(value > bound)`, written so that the NaN case is not lost.
#[inline]
pub fn not_above(value: f64, bound: f64) -> bool {
    value.partial_cmp(&bound) != Some(std::cmp::Ordering::Greater)
}

#[cfg(test)]
mod tests {
    use super::not_above;

    #[test]
    fn nan_is_not_above_anything() {
        assert!(!not_above(1.0, 0.0));
        assert!(not_above(0.0, 0.0));
        assert!(not_above(-1.0, 0.0));
        assert!(not_above(f64::NAN, 0.0));
        assert!(not_above(1.0, f64::NAN));
        assert!(!not_above(f64::INFINITY, 1e300));
    }
}
