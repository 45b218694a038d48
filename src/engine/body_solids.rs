//! The body as solids, for the visibility and occlusion checks of skeleton-based tracking (§3.2.1).
//!
//! In: a [`Subject`] (skeleton and marker model) and a posture's [`JointFrames`]. Out: per frame the
//! limb cylinders (capsules whose axis is the bone, radius the mean distance of the segment's
//! markers from it in the neutral pose) and the head sphere (centre the mean of the head markers,
//! radius their mean distance from it); and two questions about a marker and a camera:
//! - *visibility*: is the marker seen face on — does its outward surface normal (from its
//!   segment's axis to the marker) make less than [`BodyConfig::visibility_limit_deg`] with the line
//!   of sight? (The paper asks for an acute angle; a marker ball is still seen a little past 90°.)
//! - *occlusion*: does the line from the marker to the camera pass through another body part (a
//!   limb's cylinder between its ends, or the head)? Limbs that share a joint with the marker's
//!   segment never hide it: a marker at a joint sits on the ends of both.

use glam::DVec3;

use crate::engine::kinematics::JointFrames;
use crate::engine::subject::Subject;

/// Tolerances of the checks.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BodyConfig {
    /// Largest angle between a marker's outward normal and the direction to a camera for the
    /// camera to see it, degrees.
    pub visibility_limit_deg: f64,
    /// A marker nearer than this to its segment's axis has no defined normal and always passes
    /// the visibility check, mm.
    pub min_normal_offset_mm: f64,
    /// Occluders are shrunk by this factor: the cylinders are a mean over markers, and a marker
    /// grazing a limb is still seen.
    pub occluder_radius_scale: f64,
    /// The first part of the line of sight (from the marker outwards) is not tested, mm: a marker
    /// sits on the surface of the solids next to its own.
    pub occlusion_start_mm: f64,
}

impl Default for BodyConfig {
    fn default() -> Self {
        Self { visibility_limit_deg: 90.0, min_normal_offset_mm: 15.0, occluder_radius_scale: 0.85, occlusion_start_mm: 25.0 }
    }
}

/// A limb cylinder: from joint `proximal` to joint `distal`, carried by `proximal`'s segment.
#[derive(Debug, Clone, PartialEq)]
pub struct Limb {
    pub name: &'static str,
    pub proximal: usize,
    pub distal: usize,
    pub radius_mm: f64,
}

/// The limbs of the paper's body model and the radius each gets when no marker measures it, mm
/// (adult anthropometry).
const LIMBS: [(&str, &str, &str, f64); 9] = [
    ("trunk", "sacroiliac", "vc7", 120.0),
    ("l_upper_arm", "l_shoulder", "l_elbow", 45.0),
    ("l_forearm", "l_elbow", "l_radiocarpal", 35.0),
    ("r_upper_arm", "r_shoulder", "r_elbow", 45.0),
    ("r_forearm", "r_elbow", "r_radiocarpal", 35.0),
    ("l_thigh", "l_hip", "l_knee", 75.0),
    ("l_shank", "l_knee", "l_talocrural", 50.0),
    ("r_thigh", "r_hip", "r_knee", 75.0),
    ("r_shank", "r_knee", "r_talocrural", 50.0),
];

/// The subject's solids, in segment coordinates; posed per frame by [`BodyShape::pose`].
#[derive(Debug, Clone)]
pub struct BodyShape {
    pub limbs: Vec<Limb>,
    /// The head: its markers (segment joint, offset), whose mean is the sphere's centre, and the
    /// radius, mm.
    pub head: Option<(Vec<(usize, DVec3)>, f64)>,
    /// Per marker: bit k set when limb k cannot hide it (its own limb and those sharing a joint
    /// with its segment: a marker at a joint sits on both limbs' ends).
    not_occluders: Vec<u64>,
    /// Per marker: whether it lies on the head.
    on_head: Vec<bool>,
    /// Per marker: the joint at the far end of its segment's axis (None: the normal runs from the
    /// segment's joint).
    axis_end: Vec<Option<usize>>,
    config: BodyConfig,
    cos_visibility: f64,
}

/// The solids at one posture.
#[derive(Debug, Clone, Default)]
pub struct PosedBody {
    /// (a, b, radius) per limb, mm, radius already scaled for occlusion.
    pub capsules: Vec<(DVec3, DVec3, f64)>,
    /// Unscaled radii, for drawing.
    pub radii: Vec<f64>,
    pub head: Option<(DVec3, f64)>,
}

impl BodyShape {
    pub fn new(subject: &Subject, config: &BodyConfig) -> Self {
        let skeleton = &subject.skeleton;
        let rest = skeleton.rest_positions();
        // Neutral-pose marker positions: every frame is aligned with the world there.
        let marker_rest: Vec<DVec3> = subject.markers.iter().map(|m| rest[m.segment_joint] + m.offset_in_segment).collect();
        let mut limbs = Vec::new();
        for (name, a, b, default_radius) in LIMBS {
            let (Some(proximal), Some(distal)) = (skeleton.joint_index(a), skeleton.joint_index(b)) else { continue };
            // The trunk carries every marker of the spine between its ends; a limb those of its segment.
            let carried = |j: usize| {
                if name == "trunk" {
                    skeleton.is_ancestor_or_self(proximal, j) && skeleton.is_ancestor_or_self(j, distal) && j != distal
                } else {
                    j == proximal
                }
            };
            let distances: Vec<f64> = subject
                .markers
                .iter()
                .zip(&marker_rest)
                .filter(|(m, _)| carried(m.segment_joint))
                .map(|(_, p)| distance_to_segment(*p, rest[proximal], rest[distal]))
                .collect();
            let radius_mm = if distances.is_empty() { default_radius } else { distances.iter().sum::<f64>() / distances.len() as f64 };
            limbs.push(Limb { name, proximal, distal, radius_mm });
        }
        // The head: the markers labelled to the skull base, wherever calibration found them
        // carried (the skull or the upper neck).
        let head_joint = skeleton.joint_index("skullbase");
        let head_markers: Vec<usize> = (0..subject.markers.len()).filter(|&m| Some(subject.markers[m].joint) == head_joint).collect();
        let head = (head_markers.len() >= 2).then(|| {
            let centre = head_markers.iter().map(|&m| marker_rest[m]).sum::<DVec3>() / head_markers.len() as f64;
            let radius = head_markers.iter().map(|&m| (marker_rest[m] - centre).length()).sum::<f64>() / head_markers.len() as f64;
            (head_markers.iter().map(|&m| (subject.markers[m].segment_joint, subject.markers[m].offset_in_segment)).collect(), radius)
        });
        let mut marker_limb = Vec::with_capacity(subject.markers.len());
        let mut axis_end = Vec::with_capacity(subject.markers.len());
        for m in &subject.markers {
            let j = m.segment_joint;
            let limb = limbs.iter().position(|l| l.proximal == j).or_else(|| {
                limbs.iter().position(|l| l.name == "trunk" && skeleton.is_ancestor_or_self(l.proximal, j) && skeleton.is_ancestor_or_self(j, l.distal))
            });
            marker_limb.push(limb);
            // The segment's axis: towards its limb's far end, else its first child.
            let end = limb.map(|l| limbs[l].distal).or_else(|| skeleton.joints().iter().position(|c| c.parent == Some(j)));
            axis_end.push(end);
        }
        let not_occluders = subject
            .markers
            .iter()
            .zip(&marker_limb)
            .map(|(m, own)| {
                let near = [m.segment_joint, m.joint];
                limbs.iter().enumerate().fold(0u64, |mask, (k, l)| {
                    let adjacent = Some(k) == *own || near.contains(&l.proximal) || near.contains(&l.distal);
                    if adjacent && k < 64 { mask | (1 << k) } else { mask }
                })
            })
            .collect();
        let on_head = subject.markers.iter().map(|m| head.is_some() && Some(m.joint) == head_joint).collect();
        Self { limbs, head, not_occluders, on_head, axis_end, config: config.clone(), cos_visibility: config.visibility_limit_deg.to_radians().cos() }
    }

    /// The solids at a posture.
    pub fn pose(&self, frames: &JointFrames, out: &mut PosedBody) {
        out.capsules.clear();
        out.radii.clear();
        for limb in &self.limbs {
            out.capsules.push((frames.positions[limb.proximal], frames.positions[limb.distal], limb.radius_mm * self.config.occluder_radius_scale));
            out.radii.push(limb.radius_mm);
        }
        out.head = self.head.as_ref().map(|(markers, r)| {
            (markers.iter().map(|&(j, offset)| frames.point(j, offset)).sum::<DVec3>() / markers.len() as f64, *r)
        });
    }

    /// Marker `m` at `position` (posture `frames`), seen from `eye`: visible (facing) and not
    /// hidden by another body part.
    pub fn sees(&self, m: usize, position: DVec3, segment_joint: usize, frames: &JointFrames, body: &PosedBody, eye: DVec3) -> bool {
        self.is_facing(m, position, segment_joint, frames, body, eye) && !self.is_occluded(m, position, body, eye)
    }

    /// The visibility check: the marker's outward normal against the line of sight.
    pub fn is_facing(&self, m: usize, position: DVec3, segment_joint: usize, frames: &JointFrames, body: &PosedBody, eye: DVec3) -> bool {
        let from = if self.on_head[m] {
            body.head.map_or(frames.positions[segment_joint], |(c, _)| c)
        } else {
            let a = frames.positions[segment_joint];
            match self.axis_end[m] {
                Some(e) => closest_on_segment(position, a, frames.positions[e]),
                None => a,
            }
        };
        let outward = position - from;
        let length = outward.length();
        if length < self.config.min_normal_offset_mm {
            return true;
        }
        let sight = eye - position;
        outward.dot(sight) >= self.cos_visibility * length * sight.length()
    }

    /// The occlusion check: the line from the marker to the camera against the other solids.
    pub fn is_occluded(&self, m: usize, position: DVec3, body: &PosedBody, eye: DVec3) -> bool {
        let sight = eye - position;
        let length = sight.length();
        if length <= self.config.occlusion_start_mm {
            return false;
        }
        let start = position + sight * (self.config.occlusion_start_mm / length);
        let skip = self.not_occluders[m];
        for (k, &(a, b, r)) in body.capsules.iter().enumerate() {
            if k < 64 && skip & (1 << k) != 0 {
                continue;
            }
            // A cylinder, not a capsule: the line must pass the bone between its ends.
            let (d2, t) = segment_distance_squared(start, eye, a, b);
            if d2 < r * r && t > 0.0 && t < 1.0 {
                return true;
            }
        }
        if let (Some((centre, r)), false) = (body.head, self.on_head[m]) {
            let r = r * self.config.occluder_radius_scale;
            if distance_to_segment(centre, start, eye) < r {
                return true;
            }
        }
        false
    }
}

fn closest_on_segment(p: DVec3, a: DVec3, b: DVec3) -> DVec3 {
    let ab = b - a;
    let l2 = ab.length_squared();
    if l2 <= 0.0 {
        return a;
    }
    a + ab * ((p - a).dot(ab) / l2).clamp(0.0, 1.0)
}

pub fn distance_to_segment(p: DVec3, a: DVec3, b: DVec3) -> f64 {
    (p - closest_on_segment(p, a, b)).length()
}

/// Squared distance between segments p1-q1 and p2-q2 (Ericson, Real-Time Collision Detection
/// §5.1.9), and where on p2-q2 (0..1) the closest point lies.
pub fn segment_distance_squared(p1: DVec3, q1: DVec3, p2: DVec3, q2: DVec3) -> (f64, f64) {
    let d1 = q1 - p1;
    let d2 = q2 - p2;
    let r = p1 - p2;
    let a = d1.length_squared();
    let e = d2.length_squared();
    let f = d2.dot(r);
    const EPS: f64 = 1e-12;
    let (s, t) = if a <= EPS && e <= EPS {
        (0.0, 0.0)
    } else if a <= EPS {
        (0.0, (f / e).clamp(0.0, 1.0))
    } else {
        let c = d1.dot(r);
        if e <= EPS {
            ((-c / a).clamp(0.0, 1.0), 0.0)
        } else {
            let b = d1.dot(d2);
            let denom = a * e - b * b;
            let mut s = if denom > EPS { ((b * f - c * e) / denom).clamp(0.0, 1.0) } else { 0.0 };
            let mut t = (b * s + f) / e;
            if t < 0.0 {
                t = 0.0;
                s = (-c / a).clamp(0.0, 1.0);
            } else if t > 1.0 {
                t = 1.0;
                s = ((b - c) / a).clamp(0.0, 1.0);
            }
            (s, t)
        }
    };
    (((p1 + d1 * s) - (p2 + d2 * t)).length_squared(), t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn segment_distance_agrees_with_dense_sampling() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut v = || DVec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
        for _ in 0..200 {
            let (p1, q1, p2, q2) = (v(), v(), v(), v());
            let exact = segment_distance_squared(p1, q1, p2, q2).0.sqrt();
            let mut sampled = f64::INFINITY;
            for i in 0..=200 {
                let a = p1.lerp(q1, i as f64 / 200.0);
                sampled = sampled.min(distance_to_segment(a, p2, q2));
            }
            assert!(exact <= sampled + 1e-9 && sampled - exact < 2e-2, "exact {exact} sampled {sampled}");
        }
        // Parallel and degenerate segments.
        let d = segment_distance_squared(DVec3::ZERO, DVec3::X, DVec3::Y, DVec3::Y + DVec3::X).0.sqrt();
        assert!((d - 1.0).abs() < 1e-12);
        assert!((segment_distance_squared(DVec3::ZERO, DVec3::ZERO, DVec3::Z, DVec3::Z).0.sqrt() - 1.0).abs() < 1e-12);
    }
}
