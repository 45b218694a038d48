//! Calibrated capture cameras: the OpenCV pinhole model with k1 k2 p1 p2 k3 lens distortion.
//!
//! In: either the OpenCV parameters (intrinsic matrix, distortion, Rodrigues rotation and translation,
//! world -> camera) or the paper's raw 3x4 projection matrix (§3: "a projection matrix for each
//! camera"), which is decomposed into K, R, t by an RQ factorisation.
//! Out: projection of world points to pixels (with and without distortion), iterative undistortion of
//! pixels, camera centres, rays through pixels and the fundamental matrix of a camera pair.
//!
//! All matching in the engine is done on *undistorted* pixel coordinates (the pinhole image that
//! `K [R | t]` produces), so that epipolar geometry and residuals are exact and in pixel units.

use glam::{DMat3, DQuat, DVec2, DVec3};

use super::not_above;

/// How a camera was given in `calibration.toml`; kept so that a calibration is written back in the
/// form it was read.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CameraForm {
    /// `matrix`, `distortions`, `rotation`, `translation`.
    OpenCv,
    /// `projection` (a raw 3x4 matrix, no distortion).
    Projection,
}

/// Errors in a camera's parameters.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CameraError {
    #[error("{field} is not finite")]
    NotFinite { field: &'static str },
    #[error("focal lengths must be positive (fx = {fx}, fy = {fy})")]
    NonPositiveFocal { fx: f64, fy: f64 },
    #[error("the projection matrix is degenerate (its left 3x3 block is singular)")]
    DegenerateProjection,
    #[error("image size must be positive (got {width} x {height})")]
    BadSize { width: u32, height: u32 },
}

/// A calibrated capture camera (the viewer's virtual camera is called the *eye*, never "camera").
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    pub name: String,
    /// Width and height in pixels.
    pub size: [u32; 2],
    /// Intrinsic matrix K (upper triangular, `K[2][2] = 1`). glam matrices are column-major:
    /// `intrinsics.col(2)` is (cx, cy, 1).
    pub intrinsics: DMat3,
    /// OpenCV distortion coefficients k1, k2, p1, p2, k3.
    pub distortion: [f64; 5],
    /// Rotation world -> camera.
    pub camera_from_world_rotation: DMat3,
    /// Translation world -> camera, in millimetres.
    pub camera_from_world_translation: DVec3,
    pub form: CameraForm,
    // Cached derived quantities.
    inverse_intrinsics: DMat3,
    centre_in_world: DVec3,
    /// Undistorted projection matrix rows P = K [R | t] (row-major).
    projection_rows: [[f64; 4]; 3],
    /// Whether K's bottom row is exactly (0, 0, 1): then the projection's homogeneous w is the
    /// point's depth, bit for bit (see [`Self::project_undistorted_with_depth`]).
    depth_is_w: bool,
}

/// Iterations of the fixed-point undistortion; OpenCV uses 5 by default, which is not enough for
/// the strong barrel distortion of wide lenses. We stop earlier once the step is below 1e-12.
const UNDISTORT_MAX_ITERATIONS: usize = 30;

impl Camera {
    /// A 2048×2048 pinhole camera at `centre` looking at `target` with world Z up in its image,
    /// focal length `focal_px`: the cameras of synthetic rigs and of tests. `centre` and `target`
    /// must differ, and the line between them must not be vertical.
    pub fn look_at(name: &str, centre: DVec3, target: DVec3, focal_px: f64, distortion: [f64; 5]) -> Camera {
        let forward = (target - centre).normalize();
        let right = forward.cross(DVec3::Z).normalize();
        let down = forward.cross(right);
        let rotation = DMat3::from_cols(right, down, forward).transpose();
        let k = DMat3::from_cols(DVec3::new(focal_px, 0.0, 0.0), DVec3::new(0.0, focal_px, 0.0), DVec3::new(1024.0, 1024.0, 1.0));
        let rodrigues = DQuat::from_mat3(&rotation).to_scaled_axis();
        Camera::from_opencv(name, [2048, 2048], k, distortion, rodrigues, -(rotation * centre))
            .expect("a look-at rotation is a proper rotation")
    }

    /// A camera from OpenCV parameters. `rotation` is a Rodrigues vector (world -> camera).
    pub fn from_opencv(
        name: impl Into<String>,
        size: [u32; 2],
        intrinsics: DMat3,
        distortion: [f64; 5],
        rotation: DVec3,
        translation: DVec3,
    ) -> Result<Self, CameraError> {
        if size[0] == 0 || size[1] == 0 {
            return Err(CameraError::BadSize { width: size[0], height: size[1] });
        }
        if !intrinsics.is_finite() {
            return Err(CameraError::NotFinite { field: "matrix" });
        }
        if distortion.iter().any(|d| !d.is_finite()) {
            return Err(CameraError::NotFinite { field: "distortions" });
        }
        if !rotation.is_finite() {
            return Err(CameraError::NotFinite { field: "rotation" });
        }
        if !translation.is_finite() {
            return Err(CameraError::NotFinite { field: "translation" });
        }
        let (fx, fy) = (intrinsics.col(0).x, intrinsics.col(1).y);
        if fx <= 0.0 || fy <= 0.0 {
            return Err(CameraError::NonPositiveFocal { fx, fy });
        }
        let rotation_matrix = rotation_from_rodrigues(rotation);
        Ok(Self::assemble(name.into(), size, intrinsics, distortion, rotation_matrix, translation, CameraForm::OpenCv))
    }

    /// A camera from a raw 3x4 projection matrix (`pixel ~ P [X Y Z 1]^T`, rows given). The left 3x3
    /// block is factored as K R (RQ decomposition by Gram-Schmidt from the last row up), with the
    /// sign of P chosen so that the camera looks down its +z axis with det R = +1.
    pub fn from_projection(name: impl Into<String>, size: [u32; 2], p: [[f64; 4]; 3]) -> Result<Self, CameraError> {
        if size[0] == 0 || size[1] == 0 {
            return Err(CameraError::BadSize { width: size[0], height: size[1] });
        }
        if p.iter().flatten().any(|v| !v.is_finite()) {
            return Err(CameraError::NotFinite { field: "projection" });
        }
        let row = |i: usize| DVec3::new(p[i][0], p[i][1], p[i][2]);
        let mut m = [row(0), row(1), row(2)];
        let mut p4 = DVec3::new(p[0][3], p[1][3], p[2][3]);
        let det = m[0].dot(m[1].cross(m[2]));
        let scale = m[0].length() * m[1].length() * m[2].length();
        if not_above(det.abs(), 1e-12 * scale) || scale == 0.0 {
            return Err(CameraError::DegenerateProjection);
        }
        if det < 0.0 {
            m = [-m[0], -m[1], -m[2]];
            p4 = -p4;
        }
        // RQ by Gram-Schmidt from the bottom row: m3 = k33 r3, m2 = k22 r2 + k23 r3, m1 = k11 r1 + k12 r2 + k13 r3.
        let k33 = m[2].length();
        let r3 = m[2] / k33;
        let k23 = m[1].dot(r3);
        let m2_rest = m[1] - k23 * r3;
        let k22 = m2_rest.length();
        let r2 = m2_rest / k22;
        let k13 = m[0].dot(r3);
        let k12 = m[0].dot(r2);
        let m1_rest = m[0] - k13 * r3 - k12 * r2;
        let k11 = m1_rest.length();
        let r1 = m1_rest / k11;
        if !(k11 > 0.0 && k22 > 0.0) {
            return Err(CameraError::DegenerateProjection);
        }
        // Rows -> glam's column-major: R = [r1; r2; r3] means R^T has columns r1 r2 r3.
        let rotation = DMat3::from_cols(r1, r2, r3).transpose();
        let k = DMat3::from_cols(DVec3::new(k11, 0.0, 0.0), DVec3::new(k12, k22, 0.0), DVec3::new(k13, k23, k33)) * (1.0 / k33);
        // P = k33 * Kn [R | t]  =>  t = Kn^-1 p4 / k33.
        let translation = k.inverse() * p4 / k33;
        Ok(Self::assemble(name.into(), size, k, [0.0; 5], rotation, translation, CameraForm::Projection))
    }

    fn assemble(
        name: String,
        size: [u32; 2],
        intrinsics: DMat3,
        distortion: [f64; 5],
        rotation: DMat3,
        translation: DVec3,
        form: CameraForm,
    ) -> Self {
        let kr = intrinsics * rotation;
        let kt = intrinsics * translation;
        let projection_rows = [0, 1, 2].map(|i| [kr.col(0)[i], kr.col(1)[i], kr.col(2)[i], kt[i]]);
        Self {
            name,
            size,
            intrinsics,
            distortion,
            camera_from_world_rotation: rotation,
            camera_from_world_translation: translation,
            form,
            inverse_intrinsics: intrinsics.inverse(),
            centre_in_world: -(rotation.transpose() * translation),
            projection_rows,
            depth_is_w: intrinsics.row(2) == DVec3::Z,
        }
    }

    /// A copy with every length (translation) multiplied by `factor` (e.g. 1000 for metres -> mm).
    pub fn scaled_lengths(&self, factor: f64) -> Self {
        Self::assemble(
            self.name.clone(),
            self.size,
            self.intrinsics,
            self.distortion,
            self.camera_from_world_rotation,
            self.camera_from_world_translation * factor,
            self.form,
        )
    }

    /// Rodrigues vector of the world -> camera rotation.
    pub fn rodrigues(&self) -> DVec3 {
        DQuat::from_mat3(&self.camera_from_world_rotation).to_scaled_axis()
    }

    /// The undistorted projection matrix P = K [R | t], rows.
    pub fn projection_rows(&self) -> &[[f64; 4]; 3] {
        &self.projection_rows
    }

    /// Whether any distortion coefficient is non-zero.
    pub fn has_distortion(&self) -> bool {
        self.distortion.iter().any(|&d| d != 0.0)
    }

    /// The camera's optical centre in world coordinates.
    pub fn centre(&self) -> DVec3 {
        self.centre_in_world
    }

    /// A world point in camera coordinates.
    #[inline]
    pub fn camera_from_world(&self, p: DVec3) -> DVec3 {
        self.camera_from_world_rotation * p + self.camera_from_world_translation
    }

    /// The projection rows applied to a world point: (u·w, v·w, w), or None when the point is not
    /// in front of the camera.
    #[inline]
    fn project_homogeneous(&self, p: DVec3) -> Option<(f64, f64, f64)> {
        let r = &self.projection_rows;
        let w = r[2][0] * p.x + r[2][1] * p.y + r[2][2] * p.z + r[2][3];
        if not_above(w, 1e-9) {
            return None;
        }
        let u = r[0][0] * p.x + r[0][1] * p.y + r[0][2] * p.z + r[0][3];
        let v = r[1][0] * p.x + r[1][1] * p.y + r[1][2] * p.z + r[1][3];
        Some((u, v, w))
    }

    /// Undistorted pixel of a world point, or None when the point is not in front of the camera.
    #[inline]
    pub fn project_undistorted(&self, p: DVec3) -> Option<DVec2> {
        let (u, v, w) = self.project_homogeneous(p)?;
        Some(DVec2::new(u / w, v / w))
    }

    /// [`Self::project_undistorted`] and the point's depth (`camera_from_world(p).z`), in one
    /// pass when K's bottom row is (0, 0, 1): the projection's third row is then R's third row and
    /// its w is computed with the very operations of the depth, so it is the same number.
    #[inline]
    pub fn project_undistorted_with_depth(&self, p: DVec3) -> Option<(DVec2, f64)> {
        let (u, v, w) = self.project_homogeneous(p)?;
        let depth = if self.depth_is_w { w } else { self.camera_from_world(p).z };
        Some((DVec2::new(u / w, v / w), depth))
    }

    /// Distorted (as the sensor sees it) pixel of a world point, or None behind the camera.
    pub fn project(&self, p: DVec3) -> Option<DVec2> {
        let pc = self.camera_from_world(p);
        if not_above(pc.z, 1e-9) {
            return None;
        }
        let normalized = DVec2::new(pc.x / pc.z, pc.y / pc.z);
        Some(self.pixel_from_normalized(self.distort_normalized(normalized)))
    }

    /// Apply the OpenCV lens model to normalised image coordinates.
    pub fn distort_normalized(&self, n: DVec2) -> DVec2 {
        let [k1, k2, p1, p2, k3] = self.distortion;
        let r2 = n.length_squared();
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        let (x, y) = (n.x, n.y);
        DVec2::new(x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x), y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y)
    }

    /// Pixel from normalised image coordinates (applies K only).
    #[inline]
    pub fn pixel_from_normalized(&self, n: DVec2) -> DVec2 {
        let h = self.intrinsics * DVec3::new(n.x, n.y, 1.0);
        DVec2::new(h.x, h.y)
    }

    /// Normalised coordinates of an *undistorted* pixel (applies K^-1 only).
    #[inline]
    pub fn normalized_from_pixel(&self, px: DVec2) -> DVec2 {
        let h = self.inverse_intrinsics * DVec3::new(px.x, px.y, 1.0);
        DVec2::new(h.x / h.z, h.y / h.z)
    }

    /// Undistorted pixel of a distorted (sensor) pixel, by fixed-point iteration of the lens model.
    pub fn undistort_pixel(&self, distorted: DVec2) -> DVec2 {
        if !self.has_distortion() {
            return distorted;
        }
        self.pixel_from_normalized(self.undistort_normalized(self.normalized_from_pixel(distorted)))
    }

    /// Invert the lens model on normalised coordinates: Newton's method on the 2-D lens function
    /// (OpenCV's `undistortPoints` uses a plain fixed-point iteration, which stalls near the edge of
    /// wide lenses where the radial factor falls well below 1).
    pub fn undistort_normalized(&self, distorted: DVec2) -> DVec2 {
        let [k1, k2, p1, p2, k3] = self.distortion;
        let mut n = distorted;
        for _ in 0..UNDISTORT_MAX_ITERATIONS {
            let (x, y) = (n.x, n.y);
            let r2 = x * x + y * y;
            let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
            let radial_slope = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2); // d radial / d r^2
            let residual = self.distort_normalized(n) - distorted;
            let dxdx = radial + 2.0 * x * x * radial_slope + 2.0 * p1 * y + 6.0 * p2 * x;
            let dxdy = 2.0 * x * y * radial_slope + 2.0 * p1 * x + 2.0 * p2 * y;
            let dydx = 2.0 * x * y * radial_slope + 2.0 * p1 * x + 2.0 * p2 * y;
            let dydy = radial + 2.0 * y * y * radial_slope + 6.0 * p1 * y + 2.0 * p2 * x;
            let det = dxdx * dydy - dxdy * dydx;
            if not_above(det.abs(), 1e-12) {
                break;
            }
            let step = DVec2::new(dydy * residual.x - dxdy * residual.y, -dydx * residual.x + dxdx * residual.y) / det;
            n -= step;
            if step.length_squared() < 1e-26 {
                break;
            }
        }
        n
    }

    /// The ray through a distorted pixel: origin (camera centre) and unit direction, in world.
    pub fn ray(&self, distorted_pixel: DVec2) -> (DVec3, DVec3) {
        let undistorted = self.undistort_pixel(distorted_pixel);
        self.ray_undistorted(undistorted)
    }

    /// The ray through an undistorted pixel.
    pub fn ray_undistorted(&self, undistorted_pixel: DVec2) -> (DVec3, DVec3) {
        let n = self.normalized_from_pixel(undistorted_pixel);
        let dir_cam = DVec3::new(n.x, n.y, 1.0);
        let dir = (self.camera_from_world_rotation.transpose() * dir_cam).normalize();
        (self.centre_in_world, dir)
    }

    /// Whether a (distorted) pixel lies on the sensor.
    pub fn in_image(&self, px: DVec2) -> bool {
        px.x >= -0.5 && px.y >= -0.5 && px.x < self.size[0] as f64 - 0.5 && px.y < self.size[1] as f64 - 0.5
    }
}

/// Rotation matrix of a Rodrigues (axis * angle) vector.
pub fn rotation_from_rodrigues(v: DVec3) -> DMat3 {
    let angle = v.length();
    if angle < 1e-15 {
        return DMat3::IDENTITY;
    }
    DMat3::from_axis_angle(v / angle, angle)
}

/// Fundamental matrix F_ba of the undistorted images of cameras a and b: `x_b^T F x_a = 0` for
/// corresponding homogeneous pixels. Built from the relative pose (`F = K_b^-T [t]x R K_a^-1`).
pub fn fundamental_matrix(a: &Camera, b: &Camera) -> DMat3 {
    let rotation = b.camera_from_world_rotation * a.camera_from_world_rotation.transpose();
    let translation = b.camera_from_world_translation - rotation * a.camera_from_world_translation;
    let tx = DMat3::from_cols(
        DVec3::new(0.0, translation.z, -translation.y),
        DVec3::new(-translation.z, 0.0, translation.x),
        DVec3::new(translation.y, -translation.x, 0.0),
    );
    let essential = tx * rotation;
    b.inverse_intrinsics.transpose() * essential * a.inverse_intrinsics
}

/// The fundamental matrices of every ordered pair: `pair_fundamentals[a][b]` maps a pixel in a to its
/// epipolar line in b.
pub fn pair_fundamentals(cameras: &[Camera]) -> Vec<Vec<DMat3>> {
    cameras.iter().map(|a| cameras.iter().map(|b| fundamental_matrix(a, b)).collect()).collect()
}

/// Distance in pixels of undistorted pixel `xb` from the epipolar line `F xa`.
#[inline]
pub fn epipolar_distance(f: &DMat3, xa: DVec2, xb: DVec2) -> f64 {
    let line = *f * DVec3::new(xa.x, xa.y, 1.0);
    (line.x * xb.x + line.y * xb.y + line.z).abs() / (line.x * line.x + line.y * line.y).sqrt()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A random camera 3-5 m from the origin looking at it, for tests.
    pub fn random_camera(rng: &mut ChaCha8Rng, distortion: [f64; 5]) -> Camera {
        let azimuth: f64 = rng.random_range(0.0..std::f64::consts::TAU);
        let elevation: f64 = rng.random_range(-0.3..0.8);
        let distance: f64 = rng.random_range(3000.0..5000.0);
        let centre = DVec3::new(
            distance * elevation.cos() * azimuth.cos(),
            distance * elevation.cos() * azimuth.sin(),
            distance * elevation.sin() + 1000.0,
        );
        Camera::look_at("rand", centre, DVec3::new(0.0, 0.0, 1000.0), rng.random_range(1000.0..2000.0), distortion)
    }

    #[test]
    fn projection_form_recovers_k_r_t_exactly() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..200 {
            let cam = random_camera(&mut rng, [0.0; 5]);
            let mut p = *cam.projection_rows();
            // An arbitrary (possibly negative) scale must not matter.
            let s: f64 = if rng.random_bool(0.5) { -rng.random_range(0.1..10.0) } else { rng.random_range(0.1..10.0) };
            p.iter_mut().flatten().for_each(|v| *v *= s);
            let back = Camera::from_projection("p", cam.size, p).unwrap();
            assert!((back.intrinsics - cam.intrinsics).abs().to_cols_array().iter().all(|d| *d < 1e-6));
            let dr = (back.camera_from_world_rotation - cam.camera_from_world_rotation).abs();
            assert!(dr.to_cols_array().iter().all(|d| *d < 1e-9), "rotation {dr:?}");
            assert!((back.camera_from_world_translation - cam.camera_from_world_translation).length() < 1e-6);
            assert!((back.centre() - cam.centre()).length() < 1e-6);
        }
    }

    #[test]
    fn undistortion_inverts_distortion() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for _ in 0..50 {
            let cam = random_camera(&mut rng, [-0.28, 0.09, 0.001, -0.0015, -0.01]);
            for _ in 0..100 {
                // An undistorted point inside the field of view, seen through the lens.
                let ideal = DVec2::new(rng.random_range(0.0..2048.0), rng.random_range(0.0..2048.0));
                let px = cam.pixel_from_normalized(cam.distort_normalized(cam.normalized_from_pixel(ideal)));
                let und = cam.undistort_pixel(px);
                assert!((und - ideal).length() < 1e-6, "{ideal} -> {px} -> {und}");
            }
        }
    }

    #[test]
    fn ray_passes_through_projected_point_and_epipolar_constraint_holds() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let a = random_camera(&mut rng, [-0.2, 0.05, 0.0, 0.0, 0.0]);
        let b = random_camera(&mut rng, [0.0; 5]);
        let f = fundamental_matrix(&a, &b);
        for _ in 0..100 {
            let p = DVec3::new(rng.random_range(-800.0..800.0), rng.random_range(-800.0..800.0), rng.random_range(0.0..2000.0));
            let px = a.project(p).unwrap();
            let (o, d) = a.ray(px);
            let off = (p - o) - d * (p - o).dot(d);
            assert!(off.length() < 1e-6, "ray misses by {}", off.length());
            let ua = a.project_undistorted(p).unwrap();
            let ub = b.project_undistorted(p).unwrap();
            assert!(epipolar_distance(&f, ua, ub) < 1e-6);
            // Undistorting the distorted pixel gives the undistorted projection.
            assert!((a.undistort_pixel(px) - ua).length() < 1e-6);
        }
    }

    #[test]
    fn point_behind_camera_does_not_project() {
        let cam = Camera::look_at("c", DVec3::new(0.0, -4000.0, 1000.0), DVec3::new(0.0, 0.0, 1000.0), 1500.0, [0.0; 5]);
        assert!(cam.project(DVec3::new(0.0, -6000.0, 1000.0)).is_none());
        assert!(cam.project_undistorted(DVec3::new(0.0, -6000.0, 1000.0)).is_none());
        assert!(cam.project(cam.centre()).is_none());
        assert!(cam.project(DVec3::new(0.0, 0.0, 1000.0)).is_some());
    }

    #[test]
    fn degenerate_and_non_finite_cameras_are_rejected() {
        let singular = [[1.0, 0.0, 0.0, 0.0], [2.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]];
        assert_eq!(Camera::from_projection("s", [10, 10], singular), Err(CameraError::DegenerateProjection));
        let nan = [[f64::NAN, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]];
        assert!(matches!(Camera::from_projection("n", [10, 10], nan), Err(CameraError::NotFinite { .. })));
        let k = DMat3::from_cols(DVec3::new(-5.0, 0.0, 0.0), DVec3::new(0.0, 5.0, 0.0), DVec3::new(1.0, 1.0, 1.0));
        assert!(matches!(
            Camera::from_opencv("k", [10, 10], k, [0.0; 5], DVec3::ZERO, DVec3::ZERO),
            Err(CameraError::NonPositiveFocal { .. })
        ));
    }

    #[test]
    fn rodrigues_round_trip() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        for _ in 0..100 {
            let cam = random_camera(&mut rng, [0.0; 5]);
            let r = rotation_from_rodrigues(cam.rodrigues());
            assert!((r - cam.camera_from_world_rotation).abs().to_cols_array().iter().all(|d| *d < 1e-9));
        }
    }
}
