//! Which cameras see which marker: the simulator's body model.
//!
//! In: the true marker positions of one frame, the marker set's segment solids, the cameras.
//! Out: for every marker and camera a [`Visibility`].
//! Algorithm, per frame: rebuild each segment's solid from the markers (a capsule between the
//! means of two marker groups, a sphere for the head); then for a marker and a camera
//! (1) the marker must be in front of the camera and project inside the image;
//! (2) *facing*: the marker's outward normal (from its own segment's axis to the marker) must not
//!     point away from the camera by more than [`OcclusionConfig::facing_limit_deg`];
//! (3) *occlusion*: the line of sight from the marker to the camera centre must not pass through
//!     any solid, except the solids the marker sits on (its own segment's, and any whose surface
//!     is within [`OcclusionConfig::contact_margin_mm`] of the marker).
//! These are the paper's visibility and occlusion checks (§3.2.1), run forwards on the true pose
//! to decide what the cameras record.

use glam::{DVec2, DVec3};

use skelcap_engine::geometry::camera::Camera;
use skelcap_engine::geometry::segment_geometry::{closest_on_segment, segment_distance_squared};
use skelcap_engine::skeleton::markerset::{MarkerSet, SolidKind};

/// Radii of the segment solids, mm. Defaults: adult anthropometry (half the typical limb
/// thickness at the middle of the segment, for a performer of about 1.75 m), rounded.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BodyRadii {
    /// Head sphere, mm. Default 100 (the headband markers sit about that far from the centre).
    pub head_mm: f64,
    /// Torso capsule from the pelvis centre to the base of the neck, mm. Default 130.
    pub torso_mm: f64,
    /// Pelvis capsule between the left and right hip marker pairs, mm. Default 90.
    pub pelvis_mm: f64,
    /// Shoulder girdle capsule from the base of the neck to the acromion, mm. Default 50.
    pub shoulder_mm: f64,
    /// Upper arm, mm. Default 45.
    pub upper_arm_mm: f64,
    /// Forearm, mm. Default 38.
    pub forearm_mm: f64,
    /// Hand, mm. Default 35.
    pub hand_mm: f64,
    /// Thigh, mm. Default 75.
    pub thigh_mm: f64,
    /// Shank, mm. Default 50.
    pub shank_mm: f64,
    /// Foot, mm. Default 40.
    pub foot_mm: f64,
}

impl Default for BodyRadii {
    fn default() -> Self {
        Self {
            head_mm: 100.0,
            torso_mm: 130.0,
            pelvis_mm: 90.0,
            shoulder_mm: 50.0,
            upper_arm_mm: 45.0,
            forearm_mm: 38.0,
            hand_mm: 35.0,
            thigh_mm: 75.0,
            shank_mm: 50.0,
            foot_mm: 40.0,
        }
    }
}

impl BodyRadii {
    pub fn radius(&self, kind: SolidKind) -> f64 {
        match kind {
            SolidKind::Head => self.head_mm,
            SolidKind::Torso => self.torso_mm,
            SolidKind::Pelvis => self.pelvis_mm,
            SolidKind::Shoulder => self.shoulder_mm,
            SolidKind::UpperArm => self.upper_arm_mm,
            SolidKind::Forearm => self.forearm_mm,
            SolidKind::Hand => self.hand_mm,
            SolidKind::Thigh => self.thigh_mm,
            SolidKind::Shank => self.shank_mm,
            SolidKind::Foot => self.foot_mm,
        }
    }
}

/// The visibility model.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct OcclusionConfig {
    /// Whether facing and body occlusion hide markers at all (`--no-occlusion` turns both off;
    /// markers are then hidden only by leaving the image). Default true.
    pub enabled: bool,
    pub radii: BodyRadii,
    /// A marker "sits on" a solid whose surface is closer than this, and that solid does not hide
    /// it, mm. Default 25: the solids' radii are averages, and a marker on a limb can sit a couple
    /// of centimetres outside its solid or inside it, or on a neighbouring solid near a joint.
    pub contact_margin_mm: f64,
    /// A marker whose outward normal makes more than this angle with the direction to the camera
    /// is hidden behind its own segment, degrees. Default 110: a marker sphere stands about 10 mm
    /// off the skin on its base, so it is still seen past edge-on (90°); the limb itself would
    /// only hide it beyond 180° - asin(r / (r + 10 mm)), about 125° on a forearm, and a detector
    /// loses the blob somewhat before that, when the skin covers part of it. (Nearer 90°, a marker
    /// on the underside of a raised forearm is hidden from most of a ring's cameras; see
    /// docs/experiments.md.)
    pub facing_limit_deg: f64,
    /// No facing test for a marker closer than this to its segment's axis (its normal is
    /// undefined there, e.g. a marker at a capsule end such as the elbow marker), mm. Default 15.
    pub min_normal_offset_mm: f64,
    /// Markers nearer to a camera's centre than this along its axis are not seen, mm. Default 300
    /// (nothing can be in focus closer than that).
    pub near_mm: f64,
}

impl Default for OcclusionConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            radii: BodyRadii::default(),
            contact_margin_mm: 25.0,
            facing_limit_deg: 110.0,
            min_normal_offset_mm: 15.0,
            near_mm: 300.0,
        }
    }
}

/// Why a camera does or does not record a marker.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Visibility {
    /// Recorded, at this (lens-distorted) pixel.
    Visible(DVec2),
    /// Behind the camera, too near, or projecting outside the image.
    OutOfView,
    /// On the far side of its own segment.
    FacingAway,
    /// Another body part is in the line of sight.
    Occluded,
}

/// A capsule: all points within `radius` of the segment `a`-`b` (a sphere when `a == b`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Capsule {
    pub a: DVec3,
    pub b: DVec3,
    pub radius: f64,
}

/// Most solids a body model can have (a marker's contact set is a 64-bit mask).
pub const MAX_SOLIDS: usize = 64;

/// Errors building a [`BodyModel`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum OcclusionError {
    #[error("the marker set has {found} solids; at most {max} are supported")]
    TooManySolids { found: usize, max: usize },
}

/// The static part of the body model: which markers make each solid, which solid each marker
/// is on.
#[derive(Debug, Clone)]
pub struct BodyModel {
    /// Per solid: the marker indices of its two ends (second empty for a sphere) and its radius.
    solids: Vec<(Vec<usize>, Vec<usize>, f64)>,
    /// Per marker: index of the solid of its segment.
    own_solid: Vec<Option<usize>>,
    config: OcclusionConfig,
    cos_facing_limit: f64,
}

/// The body in one frame.
#[derive(Debug, Clone, Default)]
pub struct BodyPose {
    solids: Vec<Option<Capsule>>,
    /// Per marker: bit s set when solid s cannot hide the marker (it sits on it).
    contact: Vec<u64>,
    /// Per marker: unit outward normal from its own segment's axis, when defined.
    normals: Vec<Option<DVec3>>,
}

impl BodyModel {
    /// The body model of `markers` (simulated markers, in the simulator's order) under `set`.
    /// Markers of a solid's groups that are not simulated are left out of that solid.
    pub fn new(set: &MarkerSet, markers: &[String], config: &OcclusionConfig) -> Result<Self, OcclusionError> {
        if set.solids.len() > MAX_SOLIDS {
            return Err(OcclusionError::TooManySolids { found: set.solids.len(), max: MAX_SOLIDS });
        }
        let indices = |names: &[String]| -> Vec<usize> { names.iter().filter_map(|n| markers.iter().position(|m| m == n)).collect() };
        let solids = set.solids.iter().map(|s| (indices(&s.from), indices(&s.to), config.radii.radius(s.kind))).collect();
        let own_solid = markers.iter().map(|m| set.marker(m).and_then(|a| set.solid_index(&a.segment))).collect();
        Ok(Self { solids, own_solid, config: config.clone(), cos_facing_limit: config.facing_limit_deg.to_radians().cos() })
    }

    pub fn config(&self) -> &OcclusionConfig {
        &self.config
    }

    /// Rebuild the solids, contact sets and normals for one frame (`positions` per marker, NaN
    /// where missing). Reuses `pose`'s buffers.
    pub fn pose(&self, positions: &[DVec3], pose: &mut BodyPose) {
        pose.solids.clear();
        for (from, to, radius) in &self.solids {
            let a = mean(positions, from);
            let b = if to.is_empty() { a } else { mean(positions, to) };
            pose.solids.push(match (a, b) {
                (Some(a), Some(b)) => Some(Capsule { a, b, radius: *radius }),
                _ => None,
            });
        }
        pose.contact.clear();
        pose.normals.clear();
        let margin = self.config.contact_margin_mm;
        for (marker, p) in positions.iter().enumerate() {
            let own = self.own_solid.get(marker).copied().flatten();
            let mut contact = own.map_or(0, |s| 1u64 << s);
            let mut normal = None;
            if p.is_finite() {
                for (s, solid) in pose.solids.iter().enumerate() {
                    let Some(c) = solid else { continue };
                    let offset = *p - closest_on_segment(*p, c.a, c.b);
                    if offset.length_squared() <= (c.radius + margin) * (c.radius + margin) {
                        contact |= 1u64 << s;
                    }
                    if Some(s) == own {
                        let length = offset.length();
                        if length >= self.config.min_normal_offset_mm {
                            normal = Some(offset / length);
                        }
                    }
                }
            }
            pose.contact.push(contact);
            pose.normals.push(normal);
        }
    }

    /// Whether `camera` records marker `marker` at `p` in the frame described by `pose`.
    /// `valid_radius2` bounds the squared normalised radius of rays the lens images (see
    /// [`lens_valid_radius2`]).
    #[inline]
    pub fn visibility(&self, camera: &Camera, valid_radius2: f64, pose: &BodyPose, marker: usize, p: DVec3) -> Visibility {
        let in_camera = camera.camera_from_world(p);
        if in_camera.z <= self.config.near_mm {
            return Visibility::OutOfView;
        }
        let (nx, ny) = (in_camera.x / in_camera.z, in_camera.y / in_camera.z);
        if nx * nx + ny * ny > valid_radius2 {
            return Visibility::OutOfView;
        }
        let pixel = match camera.project(p) {
            Some(px) if camera.in_image(px) => px,
            _ => return Visibility::OutOfView,
        };
        if !self.config.enabled {
            return Visibility::Visible(pixel);
        }
        let eye = camera.centre();
        if let Some(Some(normal)) = pose.normals.get(marker) {
            let to_camera = (eye - p).normalize();
            if normal.dot(to_camera) < self.cos_facing_limit {
                return Visibility::FacingAway;
            }
        }
        let contact = pose.contact.get(marker).copied().unwrap_or(0);
        for (s, solid) in pose.solids.iter().enumerate() {
            let Some(c) = solid else { continue };
            if contact & (1u64 << s) != 0 {
                continue;
            }
            if segment_distance_squared(p, eye, c.a, c.b) < c.radius * c.radius {
                return Visibility::Occluded;
            }
        }
        Visibility::Visible(pixel)
    }

    /// The solids of a pose (for drawing or debugging).
    pub fn solids<'a>(&self, pose: &'a BodyPose) -> &'a [Option<Capsule>] {
        &pose.solids
    }
}

/// The squared normalised radius (undistorted) beyond which a camera's lens model is not used:
/// 5 % past the image corner furthest from the principal point. Rays further out cannot land in
/// the image with a radially monotonic lens, and this keeps a polynomial lens model from folding
/// points far outside the field of view back into it.
pub fn lens_valid_radius2(camera: &Camera) -> f64 {
    let [w, h] = camera.size;
    let corners = [(0.0, 0.0), (w as f64, 0.0), (0.0, h as f64), (w as f64, h as f64)];
    let widest = corners
        .iter()
        .map(|&(x, y)| camera.undistort_normalized(camera.normalized_from_pixel(DVec2::new(x, y))).length())
        .fold(0.0, f64::max);
    (widest * 1.05).powi(2)
}

fn mean(positions: &[DVec3], indices: &[usize]) -> Option<DVec3> {
    let mut sum = DVec3::ZERO;
    let mut count = 0;
    for &i in indices {
        if let Some(p) = positions.get(i).filter(|p| p.is_finite()) {
            sum += *p;
            count += 1;
        }
    }
    (count > 0).then(|| sum / count as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simulate::rig::look_at;
    use skelcap_engine::skeleton::markerset::{MarkerAttachment, SegmentSolid};

    /// Two markers on an upright "limb" capsule (x = 0, z from 0 to 1000, radius 50), the first
    /// on its +y side, the second on its -y side, and a third marker far out on +y.
    fn limb_scene() -> (MarkerSet, Vec<String>, Vec<DVec3>) {
        let names: Vec<String> = ["TOP", "BOT", "FRONT", "BACK", "FAR"].iter().map(|s| s.to_string()).collect();
        let set = MarkerSet {
            markers: names
                .iter()
                .map(|n| MarkerAttachment {
                    marker: n.clone(),
                    segment: if n == "FAR" { "other".into() } else { "limb".into() },
                    joint: "l_elbow".into(),
                    landmark: None,
                    static_only: false,
                })
                .collect(),
            solids: vec![SegmentSolid {
                segment: "limb".into(),
                kind: SolidKind::Forearm,
                from: vec!["BOT".into()],
                to: vec!["TOP".into()],
            }],
        };
        let positions = vec![
            DVec3::new(0.0, 0.0, 1000.0),
            DVec3::new(0.0, 0.0, 0.0),
            DVec3::new(0.0, 40.0, 500.0),
            DVec3::new(0.0, -40.0, 500.0),
            DVec3::new(0.0, 1000.0, 500.0),
        ];
        (set, names, positions)
    }

    #[test]
    fn facing_and_occlusion_hide_what_a_limb_would_hide() {
        let (set, names, positions) = limb_scene();
        let config = OcclusionConfig::default();
        let model = BodyModel::new(&set, &names, &config).unwrap();
        let mut pose = BodyPose::default();
        model.pose(&positions, &mut pose);
        let camera =
            |at: DVec3| look_at("c".into(), [2048, 2048], at, DVec3::new(0.0, 0.0, 500.0), 1000.0, DVec2::splat(1023.5), [0.0; 5]).unwrap();
        let front = camera(DVec3::new(0.0, 4000.0, 500.0));
        let back = camera(DVec3::new(0.0, -4000.0, 500.0));
        let side = camera(DVec3::new(4000.0, 0.0, 500.0));
        // Visible(pixel) compared by kind only.
        let vis = |c: &Camera, m: usize| match model.visibility(c, lens_valid_radius2(c), &pose, m, positions[m]) {
            Visibility::Visible(px) => {
                assert!((px - c.project(positions[m]).unwrap()).length() < 1e-9);
                Visibility::Visible(DVec2::ZERO)
            }
            other => other,
        };
        let visible = Visibility::Visible(DVec2::ZERO);
        assert_eq!(vis(&front, 2), visible);
        assert_eq!(vis(&back, 2), Visibility::FacingAway);
        assert_eq!(vis(&back, 3), visible);
        assert_eq!(vis(&front, 3), Visibility::FacingAway);
        // Seen from the side, 90° from its normal: inside the 110° limit.
        assert_eq!(vis(&side, 2), visible);
        // FAR is hidden from the back camera by the limb it does not sit on.
        assert_eq!(vis(&back, 4), Visibility::Occluded);
        assert_eq!(vis(&front, 4), visible);
        // The capsule-end markers have no normal and sit on the limb: always visible.
        assert_eq!(vis(&back, 0), visible);
        // A camera looking away sees nothing.
        let away = look_at(
            "a".into(),
            [2048, 2048],
            DVec3::new(0.0, 4000.0, 500.0),
            DVec3::new(0.0, 8000.0, 500.0),
            1000.0,
            DVec2::splat(1023.5),
            [0.0; 5],
        )
        .unwrap();
        assert_eq!(vis(&away, 2), Visibility::OutOfView);
        // With occlusion off, only the image matters.
        let off = BodyModel::new(&set, &names, &OcclusionConfig { enabled: false, ..config }).unwrap();
        assert!(matches!(off.visibility(&back, lens_valid_radius2(&back), &pose, 4, positions[4]), Visibility::Visible(_)));
    }
}
