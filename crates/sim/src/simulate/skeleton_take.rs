//! A synthetic take driven by a skeleton: markers rigidly attached to a subject skeleton that
//! performs a routine, with the joints' true positions kept as ground truth (the test bench of the
//! calibration, Herda et al. 2000, §3.1.2-§3.1.4, which must recover exactly these joints).
//!
//! In: a subject [`Skeleton`] (e.g. [`crate::asf::subject_from_asf`]), rigid markers on
//! its segments ([`RigidMarker`]s: the template's `assets/skeleton/vicon41_offsets.toml` moved onto
//! the subject by [`subject_markers`]) and a [`RoutineMotion`]. Out: a [`SkeletonTake`]: every
//! marker's world position per frame (`JointFrames::point` of its carrying joint), as
//! [`C3dPoints`] for [`crate::simulate::simulate`] to film, and every joint's world
//! position per frame; and the [`SkeletonTruth`] the simulator writes beside its other truth files:
//!
//! - `joints.csv`: `frame,joint,x,y,z`, one row per template joint per take frame, the joint
//!   centre in the take's unit (to 1 µm), joints in skeleton order;
//! - `skeleton.json`: `{"source", "routine", "units": "mm", "stature_mm", "joints": [{"name",
//!   "parent", "offset_mm", "bone_length_mm"}], "markers": [{"marker", "joint", "offset_mm"}]}`:
//!   each joint's offset from its parent and bone length (0 for the root, whose `offset_mm` is its
//!   rest position) in mm whatever the take's unit (the joint records of the calibration's subject
//!   file), and each marker's carrying joint and position in that joint's frame;
//! - `motion.bvh`: the true animation ([`skelcap_engine::export::bvh`]).
//!
//! Markers are moved onto the subject segment by segment: on a joint with one child the marker's
//! component along the bone is stretched with the bone (a knee marker stays at the knee) and its
//! distance from the bone's axis is kept (skin and marker base do not scale with bone length); on a
//! joint with several children (pelvis, thorax) the offset scales with the stature; on a joint with
//! none (head, hand, toes) with the joint's own bone.

use std::fmt::Write as _;

use glam::DVec3;

use crate::simulate::routines::{Routine, RoutineMotion};
use skelcap_engine::calibration::marker_pairs::{MarkerPair, MarkerPairConfig};
use skelcap_engine::export::bvh::{self, BvhConfig, BvhError};
use skelcap_engine::io::c3d::{C3dPoints, C3dUnit};
use skelcap_engine::io::take::{FrameRange, Units};
use skelcap_engine::skeleton::kinematics::{forward_kinematics_into, JointFrames, KinematicsError};
use skelcap_engine::skeleton::{Pose, RigidMarker, Skeleton};

/// Errors of building a skeleton take.
#[derive(Debug, thiserror::Error)]
pub enum SkeletonTakeError {
    #[error("skeleton take: frame {frame}: {source}")]
    Kinematics { frame: usize, source: KinematicsError },
    #[error("skeleton take: marker `{marker}` is carried by joint {joint}, the skeleton has {joints}")]
    MarkerJoint { marker: String, joint: usize, joints: usize },
    #[error("skeleton take: the motion has no frames")]
    NoFrames,
}

pub use skelcap_engine::skeleton::subject_markers;

/// A skeleton performing a routine, with markers on it.
#[derive(Debug, Clone)]
pub struct SkeletonTake {
    pub skeleton: Skeleton,
    pub markers: Vec<RigidMarker>,
    pub motion: RoutineMotion,
    /// `joint_positions[frame * joints + joint]`, world, mm.
    pub joint_positions: Vec<DVec3>,
    /// `marker_positions[frame * markers + marker]`, world, mm.
    pub marker_positions: Vec<DVec3>,
    /// Where the skeleton came from (the ASF path), for truth.json.
    pub source: String,
}

impl SkeletonTake {
    /// Pose the skeleton in every frame of `motion` and place the markers.
    pub fn new(skeleton: Skeleton, markers: Vec<RigidMarker>, motion: RoutineMotion, source: String) -> Result<Self, SkeletonTakeError> {
        if motion.poses.is_empty() {
            return Err(SkeletonTakeError::NoFrames);
        }
        if let Some(m) = markers.iter().find(|m| m.joint >= skeleton.len()) {
            return Err(SkeletonTakeError::MarkerJoint { marker: m.name.clone(), joint: m.joint, joints: skeleton.len() });
        }
        let frame_count = motion.poses.len();
        let mut joint_positions = Vec::with_capacity(frame_count * skeleton.len());
        let mut marker_positions = Vec::with_capacity(frame_count * markers.len());
        let mut frames = JointFrames::default();
        for (frame, pose) in motion.poses.iter().enumerate() {
            forward_kinematics_into(&skeleton, pose, &mut frames).map_err(|source| SkeletonTakeError::Kinematics { frame, source })?;
            joint_positions.extend_from_slice(&frames.positions);
            marker_positions.extend(markers.iter().map(|m| frames.point(m.joint, m.offset_in_segment)));
        }
        Ok(Self { skeleton, markers, motion, joint_positions, marker_positions, source })
    }

    pub fn frame_count(&self) -> usize {
        self.motion.poses.len()
    }

    /// World position of joint `joint` in frame `frame`, mm.
    pub fn joint_position(&self, frame: usize, joint: usize) -> DVec3 {
        self.joint_positions[frame * self.skeleton.len() + joint]
    }

    /// World position of marker `marker` in frame `frame`, mm.
    pub fn marker_position(&self, frame: usize, marker: usize) -> DVec3 {
        self.marker_positions[frame * self.markers.len() + marker]
    }

    /// The markers' trajectories as labeled points (mm), for the simulator.
    pub fn marker_points(&self) -> C3dPoints {
        C3dPoints {
            labels: self.markers.iter().map(|m| m.name.clone()).collect(),
            frame_rate: self.motion.frame_rate,
            first_frame: 0,
            frame_count: self.frame_count(),
            units: Some(C3dUnit::Millimetres),
            positions: self.marker_positions.clone(),
        }
    }

    /// The skeleton truth of frames `frames` (renumbered from 0).
    pub fn truth(&self, frames: FrameRange) -> SkeletonTruth {
        let end = frames.end.min(self.frame_count());
        let start = frames.start.min(end);
        let n = self.skeleton.len();
        SkeletonTruth {
            skeleton: self.skeleton.clone(),
            markers: self.markers.clone(),
            poses: self.motion.poses[start..end].to_vec(),
            joint_positions: self.joint_positions[start * n..end * n].to_vec(),
            routine: self.motion.routine,
            source: self.source.clone(),
        }
    }
}

/// The ground truth of a skeleton-driven take.
#[derive(Debug, Clone, PartialEq)]
pub struct SkeletonTruth {
    pub skeleton: Skeleton,
    pub markers: Vec<RigidMarker>,
    /// One pose per take frame.
    pub poses: Vec<Pose>,
    /// `joint_positions[frame * joints + joint]`, world, mm.
    pub joint_positions: Vec<DVec3>,
    pub routine: Routine,
    pub source: String,
}

impl SkeletonTruth {
    /// `joints.csv`: `frame,joint,x,y,z` in the take's unit.
    pub fn joints_csv(&self, units: Units) -> String {
        let mm = units.mm_per_unit();
        let decimals = if units == Units::Metres { 6 } else { 3 };
        let joints = self.skeleton.joints();
        let n = joints.len();
        let mut s = String::with_capacity(self.joint_positions.len() * 40 + 32);
        s.push_str("frame,joint,x,y,z\n");
        for (i, p) in self.joint_positions.iter().enumerate() {
            let p = *p / mm;
            let _ = writeln!(s, "{},{},{:.*},{:.*},{:.*}", i / n, joints[i % n].name, decimals, p.x, decimals, p.y, decimals, p.z);
        }
        s
    }

    /// `skeleton.json` (see the module doc).
    pub fn skeleton_json(&self) -> String {
        let joints = self.skeleton.joints();
        let json = serde_json::json!({
            "source": self.source,
            "routine": self.routine,
            "units": "mm",
            "stature_mm": self.skeleton.stature_mm(),
            "joints": joints.iter().enumerate().map(|(j, joint)| serde_json::json!({
                "name": joint.name,
                "parent": joint.parent.map(|p| joints[p].name.clone()),
                "offset_mm": joint.offset.to_array(),
                "bone_length_mm": self.skeleton.bone_length(j),
            })).collect::<Vec<_>>(),
            "markers": self.markers.iter().map(|m| serde_json::json!({
                "marker": m.name,
                "joint": joints.get(m.joint).map(|j| j.name.clone()),
                "offset_mm": m.offset_in_segment.to_array(),
            })).collect::<Vec<_>>(),
        });
        serde_json::to_string_pretty(&json).unwrap_or_default() + "\n"
    }

    /// The pairs of markers that ride one segment (their distance is exact, spread 0), as far
    /// apart as `config` keeps.
    fn true_marker_pairs(&self, config: &MarkerPairConfig) -> Vec<MarkerPair> {
        let mut pairs = Vec::new();
        for (i, a) in self.markers.iter().enumerate() {
            for b in &self.markers[i + 1..] {
                let distance_mm = (a.offset_in_segment - b.offset_in_segment).length();
                if a.joint == b.joint && distance_mm <= config.max_distance_mm {
                    pairs.push(MarkerPair { a: a.name.clone(), b: b.name.clone(), distance_mm, spread_mm: 0.0, frames: self.poses.len() });
                }
            }
        }
        pairs
    }

    /// `subject.json`: the true subject in the contract's format (its skeleton, and each marker's
    /// rigid offset and the sphere about its label joint that follows from it), so that capture
    /// can be measured apart from calibration. `label_joints[k]` is the label joint of
    /// `marker_names[k]`.
    pub fn subject_json(&self, marker_names: &[String], label_joints: &[String]) -> String {
        use skelcap_engine::calibration::marker_model::MarkerModel;
        use skelcap_engine::calibration::subject::{SkeletonRecord, SubjectFile, SUBJECT_FORMAT, SUBJECT_VERSION};
        let joints = self.skeleton.joints();
        let rest = self.skeleton.rest_positions();
        let markers = self
            .markers
            .iter()
            .filter_map(|m| {
                let k = marker_names.iter().position(|n| n == &m.name)?;
                let label = self.skeleton.joint_index(&label_joints[k])?;
                Some(MarkerModel {
                    name: m.name.clone(),
                    joint: label_joints[k].clone(),
                    sphere_radius_mm: (rest[m.joint] + m.offset_in_segment - rest[label]).length(),
                    sphere_spread_mm: 0.0,
                    segment_joint: joints[m.joint].name.clone(),
                    offset_in_segment_mm: m.offset_in_segment.to_array(),
                    offset_spread_mm: 0.0,
                    frames: self.poses.len(),
                })
            })
            .collect();
        let file = SubjectFile {
            format: SUBJECT_FORMAT.into(),
            version: SUBJECT_VERSION,
            name: format!("{} (true subject)", self.source),
            source_take: self.source.clone(),
            frames: [0, self.poses.len()],
            skeleton: SkeletonRecord::from_skeleton(&self.skeleton),
            limbs: Vec::new(),
            markers,
            joint_fits: Vec::new(),
            marker_residual_rms_mm: 0.0,
            marker_pairs: self.true_marker_pairs(&MarkerPairConfig::default()),
        };
        serde_json::to_string_pretty(&file).unwrap_or_default() + "\n"
    }

    /// `motion.bvh`: the true animation.
    pub fn motion_bvh(&self, frame_rate: f64, units: Units) -> Result<String, BvhError> {
        bvh::to_bvh(&self.skeleton, &self.poses, frame_rate, units.into(), &BvhConfig::default())
    }

    /// The `skeleton` section of truth.json: what the three files are.
    pub fn truth_json_section(&self) -> serde_json::Value {
        serde_json::json!({
            "source": self.source,
            "routine": self.routine,
            "joints": self.skeleton.len(),
            "stature_mm": self.skeleton.stature_mm(),
            "files": {
                "joints.csv": "frame,joint,x,y,z: every skeleton joint's true centre per take frame, take units",
                "skeleton.json": "true bone length (mm) and offset of every joint from its parent; markers' carrying joints and offsets (mm)",
                "motion.bvh": "the true skeleton animation (Y up as BVH readers expect, take units, channels Zrotation Xrotation Yrotation)",
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn markers_follow_a_stretched_bone_and_keep_their_distance_from_it() {
        let template = Skeleton::default_template().unwrap();
        let markers = template.default_rigid_markers().unwrap();
        let hip = template.joint_index("l_hip").unwrap();
        let knee = template.joint_index("l_knee").unwrap();
        let measured = [skelcap_engine::skeleton::SegmentLength { from: "l_hip".into(), to: "l_knee".into(), length_mm: 500.0 }];
        let table = skelcap_engine::skeleton::Anthropometry { source: "test".into(), segments: Vec::new() };
        let subject = template.scaled(&table, &measured, Some(1750.0)).unwrap();
        let moved = subject_markers(&template, &subject, &markers);
        let lkne = markers.iter().position(|m| m.name == "LKNE").unwrap();
        assert_eq!(moved[lkne].joint, hip);
        // LKNE (0, 0, -422.5) along the thigh, 54.875 mm lateral: the thigh is 500 / 428.75 longer.
        let o = moved[lkne].offset_in_segment;
        assert!((o.z - (-422.5 * 500.0 / 428.75)).abs() < 1e-9 && (o.x + 54.875).abs() < 1e-9, "{o}");
        // Same stature, so the pelvis markers stay; the shank's did not change either.
        let lfwt = markers.iter().position(|m| m.name == "LFWT").unwrap();
        assert_eq!(moved[lfwt].offset_in_segment, markers[lfwt].offset_in_segment);
        let lshn = markers.iter().position(|m| m.name == "LSHN").unwrap();
        assert_eq!(moved[lshn].joint, knee);
        assert!((moved[lshn].offset_in_segment - markers[lshn].offset_in_segment).length() < 1e-12);
    }
}
