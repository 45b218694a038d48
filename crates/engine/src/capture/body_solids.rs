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

use crate::calibration::subject::Subject;
use crate::geometry::segment_geometry::{closest_on_segment, distance_to_segment, segment_closest_points};
use crate::skeleton::kinematics::JointFrames;

/// Tolerances of the checks.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BodyConfig {
    /// Largest angle between a marker's outward normal and the direction to a camera for the
    /// camera to see it, degrees. Default 100: a marker ball stands off the skin and is seen a
    /// little past 90°, and the normal comes from the predicted skeleton, not the body's surface.
    /// Wider, a marker behind its own limb is looked for in cameras that cannot see it. Chosen
    /// by a sweep on the CMU karate take and the fast routine (see docs/experiments.md).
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
        Self { visibility_limit_deg: 100.0, min_normal_offset_mm: 15.0, occluder_radius_scale: 0.85, occlusion_start_mm: 25.0 }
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
                limbs.iter().position(|l| {
                    l.name == "trunk" && skeleton.is_ancestor_or_self(l.proximal, j) && skeleton.is_ancestor_or_self(j, l.distal)
                })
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
                    if adjacent && k < 64 {
                        mask | (1 << k)
                    } else {
                        mask
                    }
                })
            })
            .collect();
        let on_head = subject.markers.iter().map(|m| head.is_some() && Some(m.joint) == head_joint).collect();
        Self {
            limbs,
            head,
            not_occluders,
            on_head,
            axis_end,
            config: config.clone(),
            cos_visibility: config.visibility_limit_deg.to_radians().cos(),
        }
    }

    /// The solids at a posture.
    pub fn pose(&self, frames: &JointFrames, out: &mut PosedBody) {
        out.capsules.clear();
        out.radii.clear();
        for limb in &self.limbs {
            out.capsules.push((
                frames.positions[limb.proximal],
                frames.positions[limb.distal],
                limb.radius_mm * self.config.occluder_radius_scale,
            ));
            out.radii.push(limb.radius_mm);
        }
        out.head = self
            .head
            .as_ref()
            .map(|(markers, r)| (markers.iter().map(|&(j, offset)| frames.point(j, offset)).sum::<DVec3>() / markers.len() as f64, *r));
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
            let (d2, t) = segment_closest_points(start, eye, a, b);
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
