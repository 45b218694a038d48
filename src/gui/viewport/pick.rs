//! Picking a point in the 3-D view: the ray from the eye through the clicked pixel, and the point
//! nearest that ray within a pixel radius.
//!
//! In: the eye, the clicked pixel and the view's size (points), the candidate positions (mm) and
//! the radius (points). Out: the index of the picked point. Algorithm: each point's distance from
//! the ray is converted to screen points at its own depth (the view is `2 depth tan(fov/2)` mm
//! tall at that depth); the nearest within the radius wins, the nearer to the eye on a tie of
//! a tenth of a point. A sphere test would need the cursor on a 14 mm marker, a pixel or two
//! wide from across the room; the radius is what a hand can hit.

use glam::{Vec2, Vec3};

use crate::gui::viewport::eye::Eye;

/// How far from a point a click still picks it, screen points (about a fingertip on a touchpad
/// and twice a drawn marker seen from the default distance).
pub const PICK_RADIUS_PX: f32 = 10.0;

/// The point of `points` nearest the ray through `pixel` of a view of `size` (points, origin
/// top-left), within `radius_px` screen points of it; None when none is.
pub fn pick_point(eye: &Eye, pixel: Vec2, size: Vec2, points: impl IntoIterator<Item = Vec3>, radius_px: f32) -> Option<usize> {
    let (origin, direction) = eye.ray(pixel, size);
    let mm_per_px_at_unit_depth = 2.0 * (eye.fov_y * 0.5).tan() / size.y.max(1.0);
    let mut best: Option<(usize, f32, f32)> = None;
    for (i, p) in points.into_iter().enumerate() {
        let to_point = p - origin;
        let depth = to_point.dot(direction);
        if depth <= 0.0 || !depth.is_finite() {
            continue;
        }
        let miss_mm = (to_point - direction * depth).length();
        let miss_px = miss_mm / (depth * mm_per_px_at_unit_depth);
        if miss_px > radius_px {
            continue;
        }
        let better = match best {
            None => true,
            Some((_, px, d)) => miss_px < px - 0.1 || (miss_px <= px + 0.1 && depth < d),
        };
        if better {
            best = Some((i, miss_px, depth));
        }
    }
    best.map(|(i, _, _)| i)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points projected to known pixels: a click 6 points off picks the point, 14 points off
    /// nothing; of two points on one line of sight the nearer wins; a point behind the eye never.
    #[test]
    fn a_click_picks_the_point_nearest_its_ray_within_the_radius() {
        let eye = Eye::default();
        let size = Vec2::new(800.0, 600.0);
        let m = eye.clip_from_world(size.x / size.y);
        let a = eye.target + Vec3::new(200.0, 0.0, 100.0);
        let b = eye.target + Vec3::new(-300.0, 50.0, -200.0);
        let behind = eye.position() + (eye.position() - eye.target);
        let points = [a, b, behind];
        let pa = eye.screen_position(&m, a, size).unwrap();
        let pb = eye.screen_position(&m, b, size).unwrap();
        assert_eq!(pick_point(&eye, pa, size, points, PICK_RADIUS_PX), Some(0));
        assert_eq!(pick_point(&eye, pb + Vec2::new(6.0, 0.0), size, points, PICK_RADIUS_PX), Some(1));
        assert_eq!(pick_point(&eye, pb + Vec2::new(0.0, 14.0), size, points, PICK_RADIUS_PX), None);
        // Nearer to the eye on the same line of sight.
        let (origin, direction) = eye.ray(pa, size);
        let nearer = origin + direction * ((a - origin).length() * 0.5);
        assert_eq!(pick_point(&eye, pa, size, [a, nearer], PICK_RADIUS_PX), Some(1));
        // Between two points the click goes to the closer one on screen.
        let mid = pa * 0.7 + pb * 0.3;
        let both = [a, b];
        let far_apart = (pa - pb).length();
        assert_eq!(pick_point(&eye, mid, size, both, far_apart), Some(0));
        // The eye's own position is behind the near plane of every ray: never picked.
        assert_eq!(pick_point(&eye, size * 0.5, size, [behind], 1e6), None);
    }
}
