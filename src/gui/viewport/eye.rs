//! The eye: the viewer's virtual camera, orbiting a target point (Z up, millimetres).
//!
//! Orbit turns it around the target, pan slides the target in the eye's image plane, zoom changes
//! the distance; frame-all fits a bounding box. Picking casts the ray through a pixel.

use glam::{Mat4, Vec2, Vec3};

/// An orbiting virtual camera looking at `target`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Eye {
    pub target: Vec3,
    /// Distance from the target, mm.
    pub distance_mm: f32,
    /// Rotation about the world Z axis, radians (0 looks along +Y).
    pub yaw: f32,
    /// Elevation above the XY plane, radians.
    pub pitch: f32,
    /// Vertical field of view, radians.
    pub fov_y: f32,
}

impl Default for Eye {
    fn default() -> Self {
        Self { target: Vec3::new(0.0, 0.0, 900.0), distance_mm: 7000.0, yaw: -0.6, pitch: 0.35, fov_y: 45f32.to_radians() }
    }
}

/// Radians of orbit per point of drag.
const ORBIT_PER_POINT: f32 = 0.008;

impl Eye {
    /// Unit vector from the target towards the eye.
    fn backward(&self) -> Vec3 {
        let (sy, cy) = self.yaw.sin_cos();
        let (sp, cp) = self.pitch.sin_cos();
        Vec3::new(-sy * cp, -cy * cp, sp)
    }

    pub fn position(&self) -> Vec3 {
        self.target + self.backward() * self.distance_mm
    }

    pub fn eye_from_world(&self) -> Mat4 {
        glam::camera::rh::view::look_at_mat4(self.position(), self.target, Vec3::Z)
    }

    /// Near and far planes scaled to the distance so depth precision follows the zoom.
    fn clip_planes(&self) -> (f32, f32) {
        ((self.distance_mm * 0.01).max(1.0), self.distance_mm * 20.0 + 20_000.0)
    }

    /// Perspective projection with wgpu's 0..1 depth range.
    pub fn clip_from_world(&self, aspect: f32) -> Mat4 {
        let (near, far) = self.clip_planes();
        // wgpu's clip space is DirectX's: depth 0..1, Y up.
        glam::camera::rh::proj::directx::perspective(self.fov_y, aspect.max(1e-3), near, far) * self.eye_from_world()
    }

    /// Drag by `delta` points: turn about the target.
    pub fn orbit(&mut self, delta: Vec2) {
        self.yaw += delta.x * ORBIT_PER_POINT;
        self.pitch = (self.pitch + delta.y * ORBIT_PER_POINT).clamp(-1.55, 1.55);
    }

    /// Slide the target so the scene follows a drag of `delta` points in a view `height` points tall.
    pub fn pan(&mut self, delta: Vec2, height: f32) {
        let mm_per_point = 2.0 * self.distance_mm * (self.fov_y * 0.5).tan() / height.max(1.0);
        let right = Vec3::Z.cross(self.backward()).normalize_or_zero();
        let up = self.backward().cross(right);
        self.target += (-right * delta.x + up * delta.y) * mm_per_point;
    }

    /// Zoom by a scroll of `steps` (positive = closer).
    pub fn zoom(&mut self, steps: f32) {
        self.distance_mm = (self.distance_mm * (-steps * 0.0015).exp()).clamp(50.0, 200_000.0);
    }

    /// Look at the box `min..max` from the current direction so that all of it is in view.
    pub fn frame_all(&mut self, min: Vec3, max: Vec3) {
        if !(min.is_finite() && max.is_finite()) || min.cmpgt(max).any() {
            return;
        }
        self.target = 0.5 * (min + max);
        let radius = (0.5 * (max - min).length()).max(100.0);
        self.distance_mm = radius / (self.fov_y * 0.5).sin() * 1.05;
    }

    /// The ray through `pixel` of a view of `size` (both in points, origin top-left): origin and
    /// unit direction in the world.
    pub fn ray(&self, pixel: Vec2, size: Vec2) -> (Vec3, Vec3) {
        let ndc = Vec2::new(2.0 * pixel.x / size.x.max(1.0) - 1.0, 1.0 - 2.0 * pixel.y / size.y.max(1.0));
        let world_from_clip = self.clip_from_world(size.x / size.y.max(1.0)).inverse();
        let near = world_from_clip.project_point3(Vec3::new(ndc.x, ndc.y, 0.0));
        let far = world_from_clip.project_point3(Vec3::new(ndc.x, ndc.y, 1.0));
        (near, (far - near).normalize_or_zero())
    }

    /// Where a world point lands in a view of `size` points (None behind the eye).
    pub fn screen_position(&self, clip_from_world: &Mat4, p: Vec3, size: Vec2) -> Option<Vec2> {
        let clip = *clip_from_world * p.extend(1.0);
        if clip.w <= 1e-3 {
            return None;
        }
        let ndc = clip.truncate() / clip.w;
        Some(Vec2::new((ndc.x + 1.0) * 0.5 * size.x, (1.0 - ndc.y) * 0.5 * size.y))
    }
}

/// The nearest sphere hit by the ray `origin + t * direction` (t > 0); spheres as (centre, radius).
pub fn pick_sphere(origin: Vec3, direction: Vec3, spheres: impl IntoIterator<Item = (Vec3, f32)>) -> Option<usize> {
    let mut best: Option<(usize, f32)> = None;
    for (i, (centre, radius)) in spheres.into_iter().enumerate() {
        let to_centre = centre - origin;
        let along = to_centre.dot(direction);
        let miss_sq = to_centre.length_squared() - along * along;
        if miss_sq > radius * radius {
            continue;
        }
        let t = along - (radius * radius - miss_sq).sqrt();
        if t > 0.0 && best.is_none_or(|(_, bt)| t < bt) {
            best = Some((i, t));
        }
    }
    best.map(|(i, _)| i)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_centre_ray_hits_the_target_and_picks_the_nearer_sphere() {
        let eye = Eye::default();
        let size = Vec2::new(800.0, 600.0);
        let (origin, direction) = eye.ray(size * 0.5, size);
        let to_target = (eye.target - origin).normalize();
        assert!(direction.dot(to_target) > 0.99999, "{direction} vs {to_target}");
        // Two spheres on the line of sight: the one nearer the eye wins, a sphere off-axis is missed.
        let near = eye.target + (eye.position() - eye.target).normalize() * 500.0;
        let spheres = [(eye.target, 20.0), (near, 20.0), (eye.target + Vec3::X * 300.0, 20.0)];
        assert_eq!(pick_sphere(origin, direction, spheres), Some(1));
        assert_eq!(pick_sphere(origin, -direction, spheres), None);
    }

    #[test]
    fn projected_target_is_the_view_centre_and_frame_all_fits_the_box() {
        let mut eye = Eye::default();
        let size = Vec2::new(640.0, 480.0);
        eye.frame_all(Vec3::new(-1000.0, -1000.0, 0.0), Vec3::new(1000.0, 1000.0, 1800.0));
        let m = eye.clip_from_world(size.x / size.y);
        let centre = eye.screen_position(&m, eye.target, size).unwrap();
        assert!((centre - size * 0.5).length() < 1e-2, "{centre}");
        for corner in [Vec3::new(-1000.0, -1000.0, 0.0), Vec3::new(1000.0, 1000.0, 1800.0), Vec3::new(1000.0, -1000.0, 1800.0)] {
            let p = eye.screen_position(&m, corner, size).unwrap();
            assert!(p.x >= 0.0 && p.x <= size.x && p.y >= 0.0 && p.y <= size.y, "{corner} lands at {p}");
        }
    }
}
