//! The subject file (`subject.json`, format `skelcap-subject` version 1): what calibration (§3.1)
//! learns about a performer and capture (§3.2) needs — the scaled skeleton and the marker model.
//!
//! In: the JSON written by `skelcap calibrate`. Out: a [`Subject`], the default H-Anim template with
//! the subject's neutral-pose offsets, and per marker its joint sphere (§3.1.4) and rigid offset in
//! its segment (§4.3.5), with their spreads over the gym take. Every inconsistency (another format,
//! a newer version, a joint the template lacks, a parent that disagrees, a non-finite number) is an
//! error naming the file and the field.

use std::path::{Path, PathBuf};

use glam::DVec3;

use crate::calibration::joint_localisation::JointFit;
use crate::calibration::marker_model::MarkerModel;
use crate::calibration::marker_pairs::{MarkerPair, Partners};
use crate::calibration::{Calibration, LimbLength};
use crate::skeleton::{Skeleton, SkeletonError};

pub const SUBJECT_FORMAT: &str = "skelcap-subject";
pub const SUBJECT_VERSION: u32 = 1;

/// The subject file as stored.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct SubjectFile {
    pub format: String,
    pub version: u32,
    pub name: String,
    pub source_take: String,
    pub frames: [usize; 2],
    pub skeleton: SkeletonRecord,
    pub limbs: Vec<LimbLength>,
    pub markers: Vec<MarkerModel>,
    pub joint_fits: Vec<JointFit>,
    /// RMS marker residual of the global fit over the take, mm (soft tissue and noise).
    pub marker_residual_rms_mm: f64,
    /// Marker pairs whose distance kept constant over the take (absent from files written before
    /// they were measured: capture then identifies by the skeleton alone).
    #[serde(default)]
    pub marker_pairs: Vec<MarkerPair>,
}

impl SubjectFile {
    /// The subject file of a calibration of frames `frames` (start, end) of take `name` (read
    /// from `source_take`).
    pub fn from_calibration(
        name: &str,
        source_take: &Path,
        frames: [usize; 2],
        calibration: &Calibration,
        marker_residual_rms_mm: f64,
    ) -> Self {
        Self {
            format: SUBJECT_FORMAT.into(),
            version: SUBJECT_VERSION,
            name: name.to_string(),
            source_take: source_take.display().to_string(),
            frames,
            skeleton: SkeletonRecord::from_skeleton(&calibration.skeleton),
            limbs: calibration.limbs.clone(),
            markers: calibration.markers.clone(),
            joint_fits: calibration.joint_fits.clone(),
            marker_residual_rms_mm,
            marker_pairs: calibration.marker_pairs.clone(),
        }
    }
}

/// The scaled skeleton: the template's joints with the subject's offsets.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct SkeletonRecord {
    pub template: String,
    pub joints: Vec<JointRecord>,
}

impl SkeletonRecord {
    /// The record of a skeleton built on the default template.
    pub fn from_skeleton(skeleton: &Skeleton) -> Self {
        let joints = skeleton.joints();
        Self {
            template: "hanim_human".into(),
            joints: joints
                .iter()
                .enumerate()
                .map(|(j, joint)| JointRecord {
                    name: joint.name.clone(),
                    parent: joint.parent.map(|p| joints[p].name.clone()),
                    offset_mm: joint.offset.to_array(),
                    bone_length_mm: skeleton.bone_length(j),
                })
                .collect(),
        }
    }
}

#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct JointRecord {
    pub name: String,
    pub parent: Option<String>,
    /// Position in the parent's frame in the neutral pose, mm.
    pub offset_mm: [f64; 3],
    /// Bone length (distance to the parent), mm.
    pub bone_length_mm: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum SubjectError {
    #[error("{}: cannot read: {cause}", path.display())]
    Io { path: PathBuf, cause: std::io::Error },
    #[error("{}:{line}:{column}: {message}", path.display())]
    Syntax { path: PathBuf, line: usize, column: usize, message: String },
    #[error("{}: field `{field}`: {problem}", path.display())]
    Field { path: PathBuf, field: String, problem: String },
    #[error(transparent)]
    Skeleton(#[from] SkeletonError),
}

/// One marker of the subject's model, resolved against the skeleton.
#[derive(Debug, Clone, PartialEq)]
pub struct SubjectMarker {
    pub name: String,
    /// The label joint, whose sphere the marker lives on (§3.1.4).
    pub joint: usize,
    /// Median marker-to-joint distance, mm.
    pub sphere_radius_mm: f64,
    /// Its spread over the gym take (median absolute deviation), mm.
    pub sphere_spread_mm: f64,
    /// The joint whose segment carries the marker rigidly (§4.3.5).
    pub segment_joint: usize,
    /// Position in that joint's frame, mm.
    pub offset_in_segment: DVec3,
    /// RMS distance from that offset over the gym take, mm.
    pub offset_spread_mm: f64,
}

/// A calibrated performer: skeleton and marker model.
#[derive(Debug, Clone)]
pub struct Subject {
    pub name: String,
    pub skeleton: Skeleton,
    pub markers: Vec<SubjectMarker>,
    /// Each marker's rigid partners (from the file's `marker_pairs`).
    pub partners: Partners,
    /// The file as read, for reports.
    pub file: SubjectFile,
}

impl Subject {
    /// Read and check a subject file.
    pub fn load(path: &Path) -> Result<Self, SubjectError> {
        let text = std::fs::read_to_string(path).map_err(|cause| SubjectError::Io { path: path.to_path_buf(), cause })?;
        Self::parse(path, &text)
    }

    /// Parse and check a subject file's text (`path` names it in errors).
    pub fn parse(path: &Path, text: &str) -> Result<Self, SubjectError> {
        let field = |field: String, problem: String| SubjectError::Field { path: path.to_path_buf(), field, problem };
        // The format and version first, so a file of another kind gets that message, not a
        // complaint about a missing field.
        let head: serde_json::Value = serde_json::from_str(text).map_err(|e| syntax(path, &e))?;
        match head.get("format").and_then(|f| f.as_str()) {
            Some(SUBJECT_FORMAT) => {}
            other => {
                return Err(field(
                    "format".into(),
                    format!("expected \"{SUBJECT_FORMAT}\", found {}", other.map_or("nothing".into(), |f| format!("\"{f}\""))),
                ));
            }
        }
        match head.get("version").and_then(|v| v.as_u64()) {
            Some(v) if v == u64::from(SUBJECT_VERSION) => {}
            Some(v) => {
                return Err(field("version".into(), format!("version {v} is not supported (this skelcap reads version {SUBJECT_VERSION})")))
            }
            None => return Err(field("version".into(), "missing or not a whole number".into())),
        }
        // From the text, not the parsed value: serde then says on which line and column a field
        // is missing or of the wrong type.
        let file: SubjectFile = serde_json::from_str(text).map_err(|e| syntax(path, &e))?;
        Self::from_file(path, file)
    }

    /// Resolve a subject file against the default template.
    pub fn from_file(path: &Path, file: SubjectFile) -> Result<Self, SubjectError> {
        let field = |field: String, problem: String| SubjectError::Field { path: path.to_path_buf(), field, problem };
        let template = Skeleton::default_template()?;
        let joints = template.joints();
        if file.skeleton.joints.len() != joints.len() {
            return Err(field(
                "skeleton.joints".into(),
                format!("{} joints, but the template `{}` has {}", file.skeleton.joints.len(), file.skeleton.template, joints.len()),
            ));
        }
        let mut offsets = Vec::with_capacity(joints.len());
        for (j, (record, joint)) in file.skeleton.joints.iter().zip(joints).enumerate() {
            if record.name != joint.name {
                return Err(field(
                    format!("skeleton.joints[{j}].name"),
                    format!("`{}`, but the template has `{}` there", record.name, joint.name),
                ));
            }
            let parent = joint.parent.map(|p| joints[p].name.as_str());
            if record.parent.as_deref() != parent {
                return Err(field(
                    format!("skeleton.joints[{j}].parent"),
                    format!("{:?} for `{}`, but the template says {:?}", record.parent, record.name, parent),
                ));
            }
            let offset = DVec3::from_array(record.offset_mm);
            if !offset.is_finite() {
                return Err(field(format!("skeleton.joints[{j}].offset_mm"), "not a finite position".into()));
            }
            offsets.push(offset);
        }
        let skeleton = template.with_offsets(&offsets).expect("counts and finiteness checked above");
        let mut markers = Vec::with_capacity(file.markers.len());
        for (m, model) in file.markers.iter().enumerate() {
            let joint_of = |name: &str, what: &str| {
                skeleton
                    .joint_index(name)
                    .ok_or_else(|| field(format!("markers[{m}].{what}"), format!("no joint named `{name}` in the skeleton")))
            };
            let joint = joint_of(&model.joint, "joint")?;
            let segment_joint = joint_of(&model.segment_joint, "segment_joint")?;
            if markers.iter().any(|k: &SubjectMarker| k.name == model.name) {
                return Err(field(format!("markers[{m}].name"), format!("marker `{}` appears twice", model.name)));
            }
            let offset = DVec3::from_array(model.offset_in_segment_mm);
            let finite = [model.sphere_radius_mm, model.sphere_spread_mm].iter().all(|v| v.is_finite()) && offset.is_finite();
            if !finite || model.sphere_radius_mm < 0.0 {
                return Err(field(
                    format!("markers[{m}]"),
                    format!("marker `{}` has a non-finite or negative sphere or offset", model.name),
                ));
            }
            markers.push(SubjectMarker {
                name: model.name.clone(),
                joint,
                sphere_radius_mm: model.sphere_radius_mm,
                sphere_spread_mm: model.sphere_spread_mm,
                segment_joint,
                offset_in_segment: offset,
                // A marker never fitted has an infinite spread; keep it finite and large.
                offset_spread_mm: if model.offset_spread_mm.is_finite() { model.offset_spread_mm } else { 1e3 },
            });
        }
        if markers.is_empty() {
            return Err(field("markers".into(), "the marker model is empty".into()));
        }
        let names: Vec<String> = markers.iter().map(|m| m.name.clone()).collect();
        let partners = Partners::resolve(&names, &file.marker_pairs)
            .map_err(|(i, name)| field(format!("marker_pairs[{i}]"), format!("no marker named `{name}` in the marker model")))?;
        if let Some(i) =
            file.marker_pairs.iter().position(|p| !(p.distance_mm.is_finite() && p.spread_mm.is_finite() && p.spread_mm >= 0.0))
        {
            return Err(field(format!("marker_pairs[{i}]"), "a non-finite distance or a negative spread".into()));
        }
        Ok(Self { name: file.name.clone(), skeleton, markers, partners, file })
    }

    pub fn marker_index(&self, name: &str) -> Option<usize> {
        self.markers.iter().position(|m| m.name == name)
    }

    pub fn marker_names(&self) -> Vec<String> {
        self.markers.iter().map(|m| m.name.clone()).collect()
    }
}

fn syntax(path: &Path, e: &serde_json::Error) -> SubjectError {
    let message = e.to_string();
    // serde_json appends " at line L column C"; the location goes in front instead.
    let message = message.split(" at line ").next().unwrap_or(&message).to_string();
    SubjectError::Syntax { path: path.to_path_buf(), line: e.line(), column: e.column(), message }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn minimal_file() -> SubjectFile {
        let template = Skeleton::default_template().unwrap();
        let joints = template.joints();
        SubjectFile {
            format: SUBJECT_FORMAT.into(),
            version: SUBJECT_VERSION,
            name: "t".into(),
            source_take: "gym".into(),
            frames: [0, 10],
            skeleton: SkeletonRecord {
                template: "hanim_human".into(),
                joints: joints
                    .iter()
                    .map(|j| JointRecord {
                        name: j.name.clone(),
                        parent: j.parent.map(|p| joints[p].name.clone()),
                        offset_mm: (j.offset * 1.1).to_array(),
                        bone_length_mm: j.offset.length() * 1.1,
                    })
                    .collect(),
            },
            limbs: Vec::new(),
            markers: vec![MarkerModel {
                name: "LELB".into(),
                joint: "l_elbow".into(),
                sphere_radius_mm: 40.0,
                sphere_spread_mm: 1.0,
                segment_joint: "l_shoulder".into(),
                offset_in_segment_mm: [10.0, -280.0, -30.0],
                offset_spread_mm: 2.0,
                frames: 10,
            }],
            joint_fits: Vec::new(),
            marker_residual_rms_mm: 1.0,
            marker_pairs: Vec::new(),
        }
    }

    #[test]
    fn a_written_subject_reads_back_with_its_offsets() {
        let file = minimal_file();
        let text = serde_json::to_string(&file).unwrap();
        let subject = Subject::parse(Path::new("s.json"), &text).unwrap();
        let template = Skeleton::default_template().unwrap();
        for (a, b) in subject.skeleton.joints().iter().zip(template.joints()) {
            assert!((a.offset - b.offset * 1.1).length() < 1e-9);
            assert_eq!(a.dofs, b.dofs);
        }
        assert_eq!(subject.markers[0].joint, subject.skeleton.joint_index("l_elbow").unwrap());
        assert_eq!(subject.markers[0].segment_joint, subject.skeleton.joint_index("l_shoulder").unwrap());
    }

    #[test]
    fn inconsistent_files_name_the_field() {
        let check = |edit: &dyn Fn(&mut serde_json::Value), expect: &str| {
            let mut v = serde_json::to_value(minimal_file()).unwrap();
            edit(&mut v);
            let e = Subject::parse(Path::new("s.json"), &v.to_string()).unwrap_err().to_string();
            assert!(e.starts_with("s.json") && e.contains(expect), "{e} lacks {expect}");
            assert!(!e.contains('\n'));
        };
        check(&|v| v["format"] = "other".into(), "field `format`");
        check(&|v| v["version"] = 9.into(), "version 9 is not supported");
        check(&|v| v["markers"][0]["joint"] = "elbow".into(), "field `markers[0].joint`: no joint named `elbow`");
        check(&|v| v["skeleton"]["joints"][3]["parent"] = "l_knee".into(), "field `skeleton.joints[3].parent`");
        check(&|v| v["skeleton"]["joints"].as_array_mut().unwrap().truncate(5), "field `skeleton.joints`: 5 joints");
        check(
            &|v| v["marker_pairs"] = serde_json::json!([{"a": "LELB", "b": "LWRA", "distance_mm": 250.0, "spread_mm": 3.0, "frames": 10}]),
            "field `marker_pairs[0]`: no marker named `LWRA`",
        );
        let e = Subject::parse(Path::new("s.json"), "{\"format\": ").unwrap_err().to_string();
        assert!(e.starts_with("s.json:1:"), "{e}");
        // A value of the wrong type is placed by line and column in the pretty-printed file.
        let mut v = serde_json::to_value(minimal_file()).unwrap();
        v["markers"][0]["sphere_radius_mm"] = "wide".into();
        let text = serde_json::to_string_pretty(&v).unwrap();
        let line = 1 + text.lines().position(|l| l.contains("\"wide\"")).unwrap();
        let e = Subject::parse(Path::new("s.json"), &text).unwrap_err().to_string();
        assert!(e.starts_with(&format!("s.json:{line}:")) && e.contains("invalid type: string \"wide\""), "{e}");
        assert!(!e.contains('\n'));
    }
}
