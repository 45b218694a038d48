//! Camera rigs for the simulator: where the capture cameras stand around the performer.
//!
//! In: the bounding box of the motion over the frames simulated, a [`Rig`] and a [`RigConfig`].
//! Out: calibrated [`Camera`]s (OpenCV form, Z up, looking at the volume centre).
//! Algorithm: every camera stands on a circle around the volume centre at a chosen height and
//! looks at the centre; its distance is the smallest that keeps (a) the whole padded bounding box
//! inside the image with a margin and (b) the downward tilt of its optical axis under
//! [`RigConfig::max_tilt_deg`], found by growing the radius in small steps. Ring rigs use one
//! radius for all cameras (the largest any of them needs), so they stay evenly spaced.
//! The paper uses eight cameras (§3.1.1); Ring8 is that set-up.

use glam::{DMat3, DQuat, DVec2, DVec3};

use skelcap_engine::geometry::camera::{Camera, CameraError};

/// A camera arrangement.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Rig {
    /// Eight evenly spaced cameras at one height, no lens distortion (the paper's set-up).
    Ring8,
    /// Twelve evenly spaced cameras on two alternating heights, no lens distortion.
    Ring12,
    /// Six cameras at irregular azimuths, heights and distances, with two focal lengths and real
    /// lens distortion: the awkward studio.
    Uneven6,
}

impl Rig {
    pub const ALL: [Rig; 3] = [Rig::Ring8, Rig::Ring12, Rig::Uneven6];

    pub fn as_str(self) -> &'static str {
        match self {
            Rig::Ring8 => "ring8",
            Rig::Ring12 => "ring12",
            Rig::Uneven6 => "uneven6",
        }
    }

    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|r| r.as_str() == name)
    }

    /// Whether the rig's cameras have lens distortion (when the configuration allows it).
    pub fn has_distortion(self) -> bool {
        self == Rig::Uneven6
    }
}

/// Where the cameras go. Defaults describe a mid-size optical studio with 4-megapixel cameras.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RigConfig {
    /// Sensor width and height, px. Default 2048 x 2048 (a 4 MP motion-capture camera).
    pub image_size_px: [u32; 2],
    /// Focal length of the ring cameras, px. Default 1600: about 65° across a 2048 px sensor.
    pub ring_focal_px: f64,
    /// Height of the ring cameras above the floor (the lowest marker sample), mm. Default 2600,
    /// the middle of the 2.2-3.2 m of wall- or truss-mounted studio cameras.
    pub ring_height_mm: f64,
    /// Ring12 alternates its cameras between `ring_height_mm` minus and plus this, mm. Default 300,
    /// so that neighbours differ in height and epipolar lines are not all horizontal.
    pub ring12_height_step_mm: f64,
    /// Margin kept between the projected volume and the image edge, px. Default 80.
    pub image_margin_px: f64,
    /// Padding added on every side of the markers' bounding box before it is fitted into the
    /// images, mm. Default 100 (a marker's own size plus a safety margin).
    pub volume_padding_mm: f64,
    /// Steepest downward tilt of a camera's optical axis, degrees. Default 28° ("looking down
    /// slightly"), which pushes cameras back to 3-4 m for a performer 1.8 m tall.
    pub max_tilt_deg: f64,
    /// Factor by which a camera's radius grows per step while it is being fitted. Default 1.02:
    /// the radius found is at most 2 % larger than the tightest fit.
    pub radius_step: f64,
}

impl Default for RigConfig {
    fn default() -> Self {
        Self {
            image_size_px: [2048, 2048],
            ring_focal_px: 1600.0,
            ring_height_mm: 2600.0,
            ring12_height_step_mm: 300.0,
            image_margin_px: 80.0,
            volume_padding_mm: 100.0,
            max_tilt_deg: 28.0,
            radius_step: 1.02,
        }
    }
}

/// Errors building a rig.
#[derive(Debug, thiserror::Error)]
pub enum RigError {
    #[error("the motion has no marker position in the frames simulated, so there is no volume to film")]
    EmptyVolume,
    #[error("rig configuration: {0}")]
    BadConfig(String),
    #[error("camera {index}: {source}")]
    Camera { index: usize, source: CameraError },
    #[error("camera {index}: the volume does not fit into the image at any distance up to {max_radius_mm:.0} mm")]
    DoesNotFit { index: usize, max_radius_mm: f64 },
}

/// The axis-aligned bounding box of the motion, mm.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Volume {
    pub min: DVec3,
    pub max: DVec3,
}

impl Volume {
    /// The bounding box of the finite points; `None` when there is none.
    pub fn of_points<'a>(points: impl IntoIterator<Item = &'a DVec3>) -> Option<Self> {
        let mut min = DVec3::splat(f64::INFINITY);
        let mut max = DVec3::splat(f64::NEG_INFINITY);
        for p in points.into_iter().filter(|p| p.is_finite()) {
            min = min.min(*p);
            max = max.max(*p);
        }
        (min.x <= max.x).then_some(Self { min, max })
    }

    pub fn centre(&self) -> DVec3 {
        (self.min + self.max) * 0.5
    }

    fn padded_corners(&self, padding: f64) -> [DVec3; 8] {
        let (a, b) = (self.min - DVec3::splat(padding), self.max + DVec3::splat(padding));
        [0, 1, 2, 3, 4, 5, 6, 7]
            .map(|i| DVec3::new(if i & 1 == 0 { a.x } else { b.x }, if i & 2 == 0 { a.y } else { b.y }, if i & 4 == 0 { a.z } else { b.z }))
    }
}

/// One camera of a rig before its distance is known.
#[derive(Debug, Clone, Copy)]
struct Placement {
    azimuth_deg: f64,
    /// Above the floor, mm.
    height_mm: f64,
    /// Multiplies the fitted radius (1 = as close as the fit allows).
    distance_factor: f64,
    focal_px: f64,
    /// Principal point offset from the image centre, px.
    principal_offset_px: [f64; 2],
    /// Offset of the aim point from the volume centre, mm.
    aim_offset_mm: [f64; 3],
    distortion: [f64; 5],
}

/// The six cameras of [`Rig::Uneven6`]: irregular gaps of 49-71° in azimuth, heights from 2.25 to
/// 3.2 m, some pushed back beyond the tightest fit, focal lengths 1450-2000 px and distortion of
/// the size calibrated on real wide-angle mocap lenses (k1 -0.2..-0.3, k2 ~0.1; all coefficient
/// sets keep the radial map monotonic, so no point outside the field of view folds back in).
const UNEVEN6: [Placement; 6] = [
    Placement {
        azimuth_deg: 12.0,
        height_mm: 2250.0,
        distance_factor: 1.0,
        focal_px: 1450.0,
        principal_offset_px: [3.1, -4.2],
        aim_offset_mm: [40.0, 0.0, -60.0],
        distortion: [-0.26, 0.09, 0.0008, -0.0005, 0.012],
    },
    Placement {
        azimuth_deg: 71.0,
        height_mm: 3100.0,
        distance_factor: 1.15,
        focal_px: 1800.0,
        principal_offset_px: [-5.6, 2.3],
        aim_offset_mm: [0.0, -50.0, 80.0],
        distortion: [-0.22, 0.11, -0.0006, 0.0009, 0.008],
    },
    Placement {
        azimuth_deg: 139.0,
        height_mm: 2600.0,
        distance_factor: 1.05,
        focal_px: 1450.0,
        principal_offset_px: [1.7, 6.0],
        aim_offset_mm: [-30.0, 30.0, 0.0],
        distortion: [-0.29, 0.12, 0.0004, 0.0003, 0.015],
    },
    Placement {
        azimuth_deg: 188.0,
        height_mm: 2900.0,
        distance_factor: 1.3,
        focal_px: 2000.0,
        principal_offset_px: [-2.4, -1.1],
        aim_offset_mm: [0.0, 0.0, 120.0],
        distortion: [-0.20, 0.08, -0.0010, -0.0004, 0.005],
    },
    Placement {
        azimuth_deg: 247.0,
        height_mm: 2400.0,
        distance_factor: 1.0,
        focal_px: 1600.0,
        principal_offset_px: [4.4, 3.3],
        aim_offset_mm: [60.0, 20.0, -40.0],
        distortion: [-0.25, 0.10, 0.0007, 0.0006, 0.010],
    },
    Placement {
        azimuth_deg: 301.0,
        height_mm: 3200.0,
        distance_factor: 1.2,
        focal_px: 1800.0,
        principal_offset_px: [-3.8, 5.1],
        aim_offset_mm: [-50.0, -40.0, 30.0],
        distortion: [-0.23, 0.09, -0.0003, -0.0008, 0.006],
    },
];

/// Fitting gives up past this many times the tilt-limited radius.
const MAX_RADIUS_FACTOR: f64 = 50.0;

/// The cameras of `rig` around `volume`. `lens_distortion = false` builds Uneven6 without
/// distortion (same poses and focal lengths).
pub fn build_cameras(rig: Rig, volume: &Volume, config: &RigConfig, lens_distortion: bool) -> Result<Vec<Camera>, RigError> {
    check_config(config)?;
    let placements: Vec<Placement> = match rig {
        Rig::Ring8 | Rig::Ring12 => {
            let count = if rig == Rig::Ring8 { 8 } else { 12 };
            (0..count)
                .map(|i| {
                    let step = if rig == Rig::Ring12 {
                        if i % 2 == 0 {
                            -config.ring12_height_step_mm
                        } else {
                            config.ring12_height_step_mm
                        }
                    } else {
                        0.0
                    };
                    Placement {
                        // Half a step off the axes, so no camera looks straight along x or y.
                        azimuth_deg: (i as f64 + 0.5) * 360.0 / count as f64,
                        height_mm: config.ring_height_mm + step,
                        distance_factor: 1.0,
                        focal_px: config.ring_focal_px,
                        principal_offset_px: [0.0, 0.0],
                        aim_offset_mm: [0.0; 3],
                        distortion: [0.0; 5],
                    }
                })
                .collect()
        }
        Rig::Uneven6 => {
            UNEVEN6.iter().map(|p| Placement { distortion: if lens_distortion { p.distortion } else { [0.0; 5] }, ..*p }).collect()
        }
    };
    let mut radii = Vec::with_capacity(placements.len());
    for (index, placement) in placements.iter().enumerate() {
        radii.push(fit_radius(index, placement, volume, config)? * placement.distance_factor);
    }
    if rig != Rig::Uneven6 {
        let widest = radii.iter().copied().fold(0.0, f64::max);
        radii.iter_mut().for_each(|r| *r = widest);
    }
    placements.iter().zip(&radii).enumerate().map(|(index, (placement, &radius))| place(index, placement, radius, volume, config)).collect()
}

fn check_config(config: &RigConfig) -> Result<(), RigError> {
    let positive =
        [("ring_focal_px", config.ring_focal_px), ("ring_height_mm", config.ring_height_mm), ("max_tilt_deg", config.max_tilt_deg)];
    for (name, value) in positive {
        if !(value.is_finite() && value > 0.0) {
            return Err(RigError::BadConfig(format!("{name} must be positive, got {value}")));
        }
    }
    if config.max_tilt_deg >= 89.0 {
        return Err(RigError::BadConfig(format!("max_tilt_deg must be below 89, got {}", config.max_tilt_deg)));
    }
    if !(config.radius_step > 1.0 && config.radius_step < 2.0) {
        return Err(RigError::BadConfig(format!("radius_step must be in (1, 2), got {}", config.radius_step)));
    }
    let [w, h] = config.image_size_px;
    if !(config.image_margin_px >= 0.0 && 2.0 * config.image_margin_px < w.min(h) as f64) {
        return Err(RigError::BadConfig(format!("image_margin_px {} does not fit a {w} x {h} image", config.image_margin_px)));
    }
    if !(config.volume_padding_mm >= 0.0 && config.volume_padding_mm.is_finite()) {
        return Err(RigError::BadConfig(format!("volume_padding_mm must be >= 0, got {}", config.volume_padding_mm)));
    }
    Ok(())
}

/// The smallest horizontal distance from the volume centre at which the camera sees the padded
/// volume with the margin and tilts down by no more than the limit.
fn fit_radius(index: usize, placement: &Placement, volume: &Volume, config: &RigConfig) -> Result<f64, RigError> {
    let target = aim_point(placement, volume);
    let drop = (volume.min.z + placement.height_mm - target.z).max(0.0);
    let tilt_radius = (drop / config.max_tilt_deg.to_radians().tan()).max(500.0);
    let corners = volume.padded_corners(config.volume_padding_mm);
    let max_radius = tilt_radius * MAX_RADIUS_FACTOR;
    let mut radius = tilt_radius;
    while radius <= max_radius {
        let camera = place(index, placement, radius, volume, config)?;
        let [w, h] = config.image_size_px;
        let m = config.image_margin_px;
        let inside = corners.iter().all(|&corner| {
            let in_front = camera.camera_from_world(corner).z > 0.0;
            in_front
                && camera
                    .project(corner)
                    .is_some_and(|px| px.x >= m && px.y >= m && px.x <= w as f64 - 1.0 - m && px.y <= h as f64 - 1.0 - m)
        });
        if inside {
            return Ok(radius);
        }
        radius *= config.radius_step;
    }
    Err(RigError::DoesNotFit { index, max_radius_mm: max_radius })
}

fn aim_point(placement: &Placement, volume: &Volume) -> DVec3 {
    volume.centre() + DVec3::from_array(placement.aim_offset_mm)
}

/// The camera at `radius` from the volume centre, looking at its aim point.
fn place(index: usize, placement: &Placement, radius: f64, volume: &Volume, config: &RigConfig) -> Result<Camera, RigError> {
    let centre = volume.centre();
    let azimuth = placement.azimuth_deg.to_radians();
    let position = DVec3::new(centre.x + radius * azimuth.cos(), centre.y + radius * azimuth.sin(), volume.min.z + placement.height_mm);
    let [w, h] = config.image_size_px;
    let principal = DVec2::new((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0) + DVec2::from_array(placement.principal_offset_px);
    look_at(format!("cam{index}"), [w, h], position, aim_point(placement, volume), placement.focal_px, principal, placement.distortion)
        .map_err(|source| RigError::Camera { index, source })
}

/// A camera at `position` looking at `target` with image x to the right and y down (Z up).
pub fn look_at(
    name: String,
    size: [u32; 2],
    position: DVec3,
    target: DVec3,
    focal_px: f64,
    principal: DVec2,
    distortion: [f64; 5],
) -> Result<Camera, CameraError> {
    let forward = (target - position).normalize();
    let right = forward.cross(DVec3::Z).normalize();
    let down = forward.cross(right);
    // Rows of camera_from_world are the camera axes in world coordinates.
    let camera_from_world = DMat3::from_cols(right, down, forward).transpose();
    let intrinsics =
        DMat3::from_cols(DVec3::new(focal_px, 0.0, 0.0), DVec3::new(0.0, focal_px, 0.0), DVec3::new(principal.x, principal.y, 1.0));
    let rodrigues = DQuat::from_mat3(&camera_from_world).to_scaled_axis();
    Camera::from_opencv(name, size, intrinsics, distortion, rodrigues, -(camera_from_world * position))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn performer_volume() -> Volume {
        Volume { min: DVec3::new(-1600.0, -950.0, 30.0), max: DVec3::new(-640.0, 470.0, 1750.0) }
    }

    #[test]
    fn ring_cameras_see_the_whole_volume_and_look_down_slightly() {
        let volume = performer_volume();
        let config = RigConfig::default();
        for rig in [Rig::Ring8, Rig::Ring12] {
            let cameras = build_cameras(rig, &volume, &config, true).unwrap();
            assert_eq!(cameras.len(), if rig == Rig::Ring8 { 8 } else { 12 });
            let centre = volume.centre();
            let radius = |c: &Camera| (c.centre() - centre).truncate().length();
            for c in &cameras {
                assert!(!c.has_distortion());
                assert!((radius(c) - radius(&cameras[0])).abs() < 1e-6, "a ring has one radius");
                let height = c.centre().z - volume.min.z;
                assert!((2200.0..=3200.0).contains(&height), "height {height}");
                // The optical axis goes through the volume centre and tilts down by at most 28°.
                let axis = c.camera_from_world_rotation.row(2);
                let tilt = (-axis.z).asin().to_degrees();
                assert!(tilt > 5.0 && tilt <= 28.0 + 1e-9, "tilt {tilt}");
                let px = c.project(centre).unwrap();
                assert!((px - DVec2::splat(1023.5)).length() < 1e-6);
                for corner in volume.padded_corners(100.0) {
                    let px = c.project(corner).unwrap();
                    assert!(px.min_element() >= 80.0 && px.max_element() <= 2047.0 - 80.0, "{px}");
                }
            }
            // The performer (1.7 m tall) spans a good part of the image height.
            let top = cameras[0].project(DVec3::new(centre.x, centre.y, 1750.0)).unwrap();
            let bottom = cameras[0].project(DVec3::new(centre.x, centre.y, 30.0)).unwrap();
            assert!((bottom.y - top.y) > 500.0, "performer spans {} px", bottom.y - top.y);
        }
    }

    #[test]
    fn uneven_rig_is_irregular_distorted_and_still_sees_everything() {
        let volume = performer_volume();
        let cameras = build_cameras(Rig::Uneven6, &volume, &RigConfig::default(), true).unwrap();
        assert_eq!(cameras.len(), 6);
        let centre = volume.centre();
        let mut distances: Vec<f64> = cameras.iter().map(|c| (c.centre() - centre).truncate().length()).collect();
        distances.sort_by(f64::total_cmp);
        assert!(distances[5] / distances[0] > 1.2, "{distances:?}");
        let focals: std::collections::BTreeSet<i64> = cameras.iter().map(|c| c.intrinsics.col(0).x as i64).collect();
        assert!(focals.len() >= 3);
        for c in &cameras {
            assert!(c.distortion[0] <= -0.2 && c.distortion[0] >= -0.3);
            for corner in volume.padded_corners(100.0) {
                assert!(c.in_image(c.project(corner).unwrap()));
            }
        }
        let plain = build_cameras(Rig::Uneven6, &volume, &RigConfig::default(), false).unwrap();
        assert!(plain.iter().all(|c| !c.has_distortion()));
    }
}
