//! Scoring a command's labeled markers against a simulated take's ground truth.
//!
//! In: an output folder's `markers.csv` (any command's, take-format.md "Outputs") and a truth
//! folder written by the simulator (`markers.csv` with the true positions, `truth.json` with the
//! take's unit and frame count). Out: an [`Evaluation`]: how many truth marker-frames were labeled
//! correctly, wrong labels, identity swaps, missing markers, RMS errors by `source`, the per-frame
//! curve, per-marker statistics and the worst frames; printed as a short summary and written as
//! `evaluation.json`.
//!
//! Definitions (all distances in mm; tolerance [`EvaluateConfig::tolerance_mm`]):
//! - a row is **correct** when it lies within the tolerance of its own marker's true position in
//!   that frame; otherwise it is a **wrong** row;
//! - a wrong row within the tolerance of *another* marker's true position is a **confusion** with
//!   that marker (the label sits on the other marker's trajectory);
//! - a **swap** is an event: a marker's rows become confusions with one other marker for a run of
//!   frames (missing frames do not end a run; a correct or other wrong row does). Runs are counted
//!   once per unordered pair of markers and first frame, so two markers exchanging identities in
//!   frame 50 is one swap;
//! - **missing**: a truth marker-frame with no row for that marker.
//!
//! Joints (when the truth folder has a skeleton's `joints.csv` and `skeleton.json`, written by
//! `skelcap simulate --skeleton`): when OUT_DIR has `joints.csv` (`frame,joint,x,y,z`, take
//! units, take frames), the RMS distance of each output joint from the true one over the frames
//! both have, over all joints and over the 13 key joints ([`KEY_JOINTS`]); and the bone lengths:
//! from a subject file (given, or OUT_DIR's `subject.json` when it exists: the joint records
//! `{"name", "bone_length_mm"}` of `skeleton.joints`, as `skelcap calibrate` writes them, or of
//! `joints` as in skeleton.json), else the median distance between each output joint and its
//! parent over the scored frames; each against skeleton.json's true length, in % of it.
//!
//! Not part of the paper's method; this measures what the paper reports qualitatively (§4: the
//! share of markers identified, and the errors that remain).

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use glam::DVec3;

use skelcap_engine::io::error::{read_text, TakeError};
use skelcap_engine::io::output_dir::{write_atomically, OutputError};
use skelcap_engine::io::take::{FrameRange, FrameRangeError, Units};
use skelcap_engine::io::trajectories::{Source, Trajectories};

/// The 13 key joints located during calibration (take-format.md, "Joint names").
pub const KEY_JOINTS: [&str; 13] = [
    "sacroiliac",
    "l_shoulder",
    "r_shoulder",
    "l_elbow",
    "r_elbow",
    "l_radiocarpal",
    "r_radiocarpal",
    "l_hip",
    "r_hip",
    "l_knee",
    "r_knee",
    "l_talocrural",
    "r_talocrural",
];

/// Scoring thresholds.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct EvaluateConfig {
    /// A row within this distance of its marker's true position is correct, mm. Default 20: a
    /// marker's diameter plus noise, well under the spacing of markers on one segment (50+ mm).
    pub tolerance_mm: f64,
    /// How many of the worst frames the report lists. Default 10.
    pub worst_frame_count: usize,
}

impl Default for EvaluateConfig {
    fn default() -> Self {
        Self { tolerance_mm: 20.0, worst_frame_count: 10 }
    }
}

/// Errors of the evaluator.
#[derive(Debug, thiserror::Error)]
pub enum EvaluateError {
    #[error(transparent)]
    File(#[from] TakeError),
    #[error("{}: {message}", path.display())]
    Truth { path: PathBuf, message: String },
    #[error("{0}")]
    Frames(String),
    #[error(transparent)]
    FrameRange(#[from] FrameRangeError),
    #[error("evaluation configuration: {0}")]
    Config(String),
    #[error(transparent)]
    Output(#[from] OutputError),
}

/// The ground truth of a simulated take, positions in mm.
#[derive(Debug, Clone, PartialEq)]
pub struct Truth {
    pub marker_names: Vec<String>,
    pub frame_count: usize,
    /// The take's unit (of both the truth files and the outputs to score).
    pub units: Units,
    pub frame_rate: f64,
    /// `positions[frame * marker_count + marker]`, NaN where the marker is absent.
    positions: Vec<DVec3>,
}

impl Truth {
    /// A truth from positions (mm, frame-major, NaN where absent).
    pub fn new(marker_names: Vec<String>, frame_count: usize, units: Units, frame_rate: f64, positions: Vec<DVec3>) -> Option<Self> {
        (positions.len() == marker_names.len() * frame_count).then_some(Self { marker_names, frame_count, units, frame_rate, positions })
    }

    /// True position of `marker` in `frame`, when the marker is present.
    pub fn position(&self, frame: usize, marker: usize) -> Option<DVec3> {
        let n = self.marker_names.len();
        (frame < self.frame_count && marker < n).then(|| self.positions[frame * n + marker]).filter(|p| p.is_finite())
    }

    /// Read a truth folder: `truth.json` (units, frame rate, frame count) and `markers.csv`.
    pub fn read(dir: &Path) -> Result<Self, EvaluateError> {
        let json_path = dir.join("truth.json");
        let text = read_text(&json_path)?;
        let bad = |path: &Path, message: String| EvaluateError::Truth { path: path.to_path_buf(), message };
        let json: serde_json::Value = serde_json::from_str(&text).map_err(|e| bad(&json_path, format!("line {}: {e}", e.line())))?;
        let units = match json.get("units").and_then(|u| u.as_str()) {
            Some("mm") | None => Units::Millimetres,
            Some("m") => Units::Metres,
            Some(other) => return Err(bad(&json_path, format!("field `units`: expected \"mm\" or \"m\", got \"{other}\""))),
        };
        let frame_rate = json.get("frame_rate").and_then(|r| r.as_f64()).filter(|r| *r > 0.0).unwrap_or(120.0);
        let declared_frames = json.pointer("/frames/count").and_then(|c| c.as_u64()).map(|c| c as usize);

        let path = dir.join("markers.csv");
        let text = read_text(&path)?;
        let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
        let Some((_, header)) = lines.next() else {
            return Err(TakeError::syntax(&path, None, "empty file (expected a header frame,marker,x,y,z)").into());
        };
        let names: Vec<&str> = header.split(',').map(str::trim).collect();
        let mut columns = [0usize; 5];
        for (slot, name) in columns.iter_mut().zip(["frame", "marker", "x", "y", "z"]) {
            *slot = names.iter().position(|n| *n == name).ok_or_else(|| TakeError::field(&path, Some(1), name, "column missing"))?;
        }
        let mm = units.mm_per_unit();
        let mut marker_names: Vec<String> = Vec::new();
        let mut rows: Vec<(usize, usize, DVec3)> = Vec::new();
        for (index, line) in lines {
            let line_no = Some(index + 1);
            let fields: Vec<&str> = line.split(',').map(str::trim).collect();
            if fields.len() < names.len() {
                return Err(TakeError::syntax(&path, line_no, format!("expected {} fields, found {}", names.len(), fields.len())).into());
            }
            let frame: usize = fields[columns[0]]
                .parse()
                .map_err(|_| TakeError::field(&path, line_no, "frame", format!("`{}` is not a frame number", fields[columns[0]])))?;
            let mut xyz = [0.0; 3];
            for (k, axis) in ["x", "y", "z"].into_iter().enumerate() {
                let field = fields[columns[2 + k]];
                xyz[k] = field
                    .parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| TakeError::field(&path, line_no, axis, format!("`{field}` is not a finite coordinate")))?;
            }
            let name = fields[columns[1]];
            let marker = match marker_names.iter().position(|n| n == name) {
                Some(i) => i,
                None => {
                    marker_names.push(name.to_string());
                    marker_names.len() - 1
                }
            };
            rows.push((frame, marker, DVec3::from_array(xyz) * mm));
        }
        let frame_count = declared_frames.unwrap_or_else(|| rows.iter().map(|r| r.0 + 1).max().unwrap_or(0));
        if let Some(row) = rows.iter().find(|r| r.0 >= frame_count) {
            return Err(bad(&path, format!("frame {} is past the {frame_count} frames truth.json declares", row.0)));
        }
        let n = marker_names.len();
        let mut positions = vec![DVec3::NAN; n * frame_count];
        for (frame, marker, p) in rows {
            positions[frame * n + marker] = p;
        }
        Ok(Self { marker_names, frame_count, units, frame_rate, positions })
    }
}

/// Rows and errors of one `source`.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SourceScore {
    pub source: Source,
    pub rows: usize,
    pub correct: usize,
    /// RMS distance of the correct rows from the truth, mm (0 when none).
    pub rms_mm: f64,
}

/// One marker's score.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct MarkerScore {
    pub marker: String,
    pub truth_frames: usize,
    pub correct: usize,
    pub wrong: usize,
    pub missing: usize,
    /// Swap events this marker takes part in.
    pub swaps: usize,
    pub rms_mm: f64,
}

/// One frame's score.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FrameScore {
    pub frame: usize,
    pub truth_markers: usize,
    pub correct: usize,
    pub wrong: usize,
    pub missing: usize,
    pub percent_correct: f64,
}

/// A marker's label moving onto another marker's trajectory.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, serde::Serialize)]
pub struct SwapEvent {
    pub first_frame: usize,
    /// The two markers involved, in truth order.
    pub markers: [String; 2],
}

/// The score of one output against the truth.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Evaluation {
    pub config: EvaluateConfig,
    /// Frames scored (take numbering), `start..end`.
    pub frame_start: usize,
    pub frame_end: usize,
    /// Truth marker-frames in the frames scored: the denominator of `percent_correct`.
    pub truth_marker_frames: usize,
    /// Output rows scored (in the frames scored).
    pub rows: usize,
    pub correct: usize,
    pub wrong_rows: usize,
    /// Wrong rows within the tolerance of another marker's truth.
    pub confused_rows: usize,
    /// Wrong rows naming a marker the truth does not have.
    pub unknown_marker_rows: usize,
    pub swaps: usize,
    pub missing: usize,
    pub percent_correct: f64,
    /// RMS error of all correct rows, mm.
    pub rms_mm: f64,
    pub by_source: Vec<SourceScore>,
    pub swap_events: Vec<SwapEvent>,
    pub per_marker: Vec<MarkerScore>,
    pub worst_frames: Vec<FrameScore>,
    /// Per frame scored: % of its truth markers labeled correctly (100 for a frame with none).
    pub per_frame_percent_correct: Vec<f64>,
    /// OUT_DIR's joints.csv against the true joints (when both exist).
    pub joint_positions: Option<JointPositionScore>,
    /// Bone lengths against the true skeleton (when the truth has one and OUT_DIR has
    /// subject.json or joints.csv).
    pub bone_lengths: Option<BoneLengthScore>,
    /// What could not be scored, and why.
    pub warnings: Vec<String>,
}

/// A row's verdict, for the swap runs.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Verdict {
    Missing,
    Correct,
    Wrong,
    /// On truth marker `.0`'s trajectory.
    Confused(usize),
}

/// Read `out_dir/markers.csv` (and joints.csv, subject.json when there) and the truth folder, and
/// score frames `frames` (all truth frames when `None`; the same `A..B` syntax as `--frames`).
pub fn evaluate(
    out_dir: &Path,
    truth_dir: &Path,
    frames: Option<(usize, Option<usize>)>,
    config: &EvaluateConfig,
) -> Result<Evaluation, EvaluateError> {
    evaluate_with_subject(out_dir, truth_dir, None, frames, config)
}

/// [`evaluate`] with the bone lengths of the subject file `subject` (default: OUT_DIR's
/// `subject.json` when it exists).
pub fn evaluate_with_subject(
    out_dir: &Path,
    truth_dir: &Path,
    subject: Option<&Path>,
    frames: Option<(usize, Option<usize>)>,
    config: &EvaluateConfig,
) -> Result<Evaluation, EvaluateError> {
    let truth = Truth::read(truth_dir)?;
    let output = Trajectories::read_csv(&out_dir.join("markers.csv"), truth.units.mm_per_unit(), truth.frame_rate)?;
    let frames = FrameRange::resolve(frames, truth.frame_count)?;
    let mut evaluation = score(&output, &truth, frames, config)?;

    let joints_path = out_dir.join("joints.csv");
    let default_subject = out_dir.join("subject.json");
    let subject_path = subject.map(Path::to_path_buf).or_else(|| default_subject.exists().then_some(default_subject));
    let output_joints = if joints_path.exists() { Some(JointTrack::read_csv(&joints_path, truth.units.mm_per_unit())?) } else { None };
    let subject_bones = subject_path.as_deref().map(read_bone_lengths).transpose()?;
    let subject_name = subject_path.as_deref().map(|p| p.display().to_string()).unwrap_or_default();
    match JointTruth::read(truth_dir, truth.units)? {
        Some(joint_truth) => {
            if let Some(output) = &output_joints {
                evaluation.joint_positions = Some(score_joint_positions(output, &joint_truth, frames));
            }
            evaluation.bone_lengths = match (subject_bones, &output_joints) {
                (Some(bones), _) => Some(score_bone_lengths(&subject_name, &bones, &joint_truth)),
                (None, Some(output)) => {
                    Some(score_bone_lengths("joints.csv", &median_bone_lengths(output, &joint_truth, frames), &joint_truth))
                }
                (None, None) => None,
            };
        }
        None if output_joints.is_some() || subject_bones.is_some() => evaluation
            .warnings
            .push(format!("{} has no joints.csv (not a skeleton's take): joints and bones not scored", truth_dir.display())),
        None => {}
    }
    Ok(evaluation)
}

/// Joint centres per frame (an output's or the truth's), mm.
#[derive(Debug, Clone, PartialEq)]
pub struct JointTrack {
    pub joint_names: Vec<String>,
    pub frame_count: usize,
    /// `positions[frame * joints + joint]`, NaN where the joint has no row.
    positions: Vec<DVec3>,
}

impl JointTrack {
    /// A track from positions (mm, frame-major, NaN where absent).
    pub fn new(joint_names: Vec<String>, frame_count: usize, positions: Vec<DVec3>) -> Option<Self> {
        (positions.len() == joint_names.len() * frame_count).then_some(Self { joint_names, frame_count, positions })
    }

    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joint_names.iter().position(|n| n == name)
    }

    /// Position of joint `joint` in frame `frame`, when it has one.
    pub fn position(&self, frame: usize, joint: usize) -> Option<DVec3> {
        let n = self.joint_names.len();
        (frame < self.frame_count && joint < n).then(|| self.positions[frame * n + joint]).filter(|p| p.is_finite())
    }

    /// Read a `frame,joint,x,y,z` file (extra columns ignored), converting to mm.
    pub fn read_csv(path: &Path, mm_per_unit: f64) -> Result<Self, EvaluateError> {
        let text = read_text(path)?;
        let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
        let Some((_, header)) = lines.next() else {
            return Err(TakeError::syntax(path, None, "empty file (expected a header frame,joint,x,y,z)").into());
        };
        let names: Vec<&str> = header.split(',').map(str::trim).collect();
        let mut columns = [0usize; 5];
        for (slot, name) in columns.iter_mut().zip(["frame", "joint", "x", "y", "z"]) {
            *slot = names.iter().position(|n| *n == name).ok_or_else(|| TakeError::field(path, Some(1), name, "column missing"))?;
        }
        let mut joint_names: Vec<String> = Vec::new();
        let mut rows: Vec<(usize, usize, DVec3)> = Vec::new();
        for (index, line) in lines {
            let line_no = Some(index + 1);
            let fields: Vec<&str> = line.split(',').map(str::trim).collect();
            if fields.len() < names.len() {
                return Err(TakeError::syntax(path, line_no, format!("expected {} fields, found {}", names.len(), fields.len())).into());
            }
            let frame: usize = fields[columns[0]]
                .parse()
                .map_err(|_| TakeError::field(path, line_no, "frame", format!("`{}` is not a frame number", fields[columns[0]])))?;
            let mut xyz = [0.0; 3];
            for (k, axis) in ["x", "y", "z"].into_iter().enumerate() {
                let field = fields[columns[2 + k]];
                xyz[k] = field
                    .parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| TakeError::field(path, line_no, axis, format!("`{field}` is not a finite coordinate")))?;
            }
            let name = fields[columns[1]];
            let joint = match joint_names.iter().position(|n| n == name) {
                Some(i) => i,
                None => {
                    joint_names.push(name.to_string());
                    joint_names.len() - 1
                }
            };
            rows.push((frame, joint, DVec3::from_array(xyz) * mm_per_unit));
        }
        let frame_count = rows.iter().map(|r| r.0 + 1).max().unwrap_or(0);
        let n = joint_names.len();
        let mut positions = vec![DVec3::NAN; n * frame_count];
        for (frame, joint, p) in rows {
            positions[frame * n + joint] = p;
        }
        Ok(Self { joint_names, frame_count, positions })
    }
}

/// One true bone: a joint, its parent and the distance between them, mm.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Bone {
    pub joint: String,
    pub parent: String,
    pub length_mm: f64,
}

/// A skeleton take's joint truth: `joints.csv` and `skeleton.json`'s bones.
#[derive(Debug, Clone, PartialEq)]
pub struct JointTruth {
    pub joints: JointTrack,
    pub bones: Vec<Bone>,
}

impl JointTruth {
    /// Read `truth_dir/joints.csv` (in `units`) and `truth_dir/skeleton.json`; `None` when the
    /// truth has no joints.csv (a take filmed from a C3D file).
    pub fn read(truth_dir: &Path, units: Units) -> Result<Option<Self>, EvaluateError> {
        let joints_path = truth_dir.join("joints.csv");
        if !joints_path.exists() {
            return Ok(None);
        }
        let joints = JointTrack::read_csv(&joints_path, units.mm_per_unit())?;
        let skeleton_path = truth_dir.join("skeleton.json");
        let text = read_text(&skeleton_path)?;
        let bad = |message: String| EvaluateError::Truth { path: skeleton_path.clone(), message };
        let json: serde_json::Value = serde_json::from_str(&text).map_err(|e| bad(format!("line {}: {e}", e.line())))?;
        let list = json.get("joints").and_then(|j| j.as_array()).ok_or_else(|| bad("field `joints`: missing or not a list".into()))?;
        let mut bones = Vec::new();
        for (i, entry) in list.iter().enumerate() {
            let joint = entry.get("name").and_then(|v| v.as_str());
            let length = entry.get("bone_length_mm").and_then(|v| v.as_f64()).filter(|l| l.is_finite() && *l >= 0.0);
            let (Some(joint), Some(length_mm)) = (joint, length) else {
                return Err(bad(format!("field `joints[{i}]`: needs `name` and a length `bone_length_mm` >= 0")));
            };
            if let Some(parent) = entry.get("parent").and_then(|v| v.as_str()) {
                bones.push(Bone { joint: joint.to_string(), parent: parent.to_string(), length_mm });
            }
        }
        Ok(Some(Self { joints, bones }))
    }
}

/// `joint -> bone length (mm)` from a subject file: the `{"name", "bone_length_mm"}` records of
/// `skeleton.joints` (calibrate's subject file) or of `joints` (skeleton.json).
fn read_bone_lengths(path: &Path) -> Result<Vec<(String, f64)>, EvaluateError> {
    let text = read_text(path)?;
    let bad = |message: String| EvaluateError::Truth { path: path.to_path_buf(), message };
    let json: serde_json::Value = serde_json::from_str(&text).map_err(|e| bad(format!("line {}: {e}", e.line())))?;
    let (field, list) = match json.pointer("/skeleton/joints").and_then(|j| j.as_array()) {
        Some(list) => ("skeleton.joints", list),
        None => match json.get("joints").and_then(|j| j.as_array()) {
            Some(list) => ("joints", list),
            None => return Err(bad("field `skeleton.joints`: missing or not a list of {\"name\", \"bone_length_mm\"}".into())),
        },
    };
    list.iter()
        .enumerate()
        .map(|(i, entry)| {
            let joint = entry.get("name").and_then(|v| v.as_str());
            let length = entry.get("bone_length_mm").and_then(|v| v.as_f64()).filter(|l| l.is_finite());
            match (joint, length) {
                (Some(joint), Some(length)) => Ok((joint.to_string(), length)),
                _ => Err(bad(format!("field `{field}[{i}]`: needs `name` and a number `bone_length_mm`"))),
            }
        })
        .collect()
}

/// One joint's position error.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct JointScore {
    pub joint: String,
    /// Frames where both the output and the truth have the joint.
    pub frames: usize,
    pub rms_mm: f64,
    pub max_mm: f64,
}

/// Output joints against the true joints.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct JointPositionScore {
    /// Joint-frames compared.
    pub joint_frames: usize,
    /// True joint-frames (of joints the output names) without an output row.
    pub missing_joint_frames: usize,
    /// Output joints the truth does not have (not scored).
    pub unknown_joints: Vec<String>,
    /// RMS over every joint-frame compared, mm.
    pub rms_mm: f64,
    /// RMS over the key joints' frames, mm (0 when the output has none of them).
    pub key_joint_rms_mm: f64,
    /// Every true joint the output names, in truth order.
    pub per_joint: Vec<JointScore>,
    /// The key joints' rows of `per_joint`, in [`KEY_JOINTS`] order.
    pub key_joints: Vec<JointScore>,
}

/// Score output joint positions against the truth over `frames` (take numbering).
pub fn score_joint_positions(output: &JointTrack, truth: &JointTruth, frames: FrameRange) -> JointPositionScore {
    let t = &truth.joints;
    let mut per_joint = Vec::new();
    let (mut sum2, mut count, mut key_sum2, mut key_count, mut missing) = (0.0, 0, 0.0, 0, 0);
    for (tj, name) in t.joint_names.iter().enumerate() {
        let Some(oj) = output.joint_index(name) else { continue };
        let (mut s2, mut n, mut max) = (0.0, 0, 0.0f64);
        for frame in frames.start..frames.end.min(t.frame_count) {
            let Some(p) = t.position(frame, tj) else { continue };
            match output.position(frame, oj) {
                Some(q) => {
                    let d2 = p.distance_squared(q);
                    s2 += d2;
                    n += 1;
                    max = max.max(d2.sqrt());
                }
                None => missing += 1,
            }
        }
        sum2 += s2;
        count += n;
        if KEY_JOINTS.contains(&name.as_str()) {
            key_sum2 += s2;
            key_count += n;
        }
        per_joint.push(JointScore { joint: name.clone(), frames: n, rms_mm: rms(s2, n), max_mm: max });
    }
    let key_joints = KEY_JOINTS.iter().filter_map(|k| per_joint.iter().find(|s| s.joint == *k).cloned()).collect();
    let unknown_joints = output.joint_names.iter().filter(|n| t.joint_index(n).is_none()).cloned().collect();
    JointPositionScore {
        joint_frames: count,
        missing_joint_frames: missing,
        unknown_joints,
        rms_mm: rms(sum2, count),
        key_joint_rms_mm: rms(key_sum2, key_count),
        per_joint,
        key_joints,
    }
}

/// The median distance between each output joint and its true parent over `frames`, per true
/// bone both ends of which the output has.
pub fn median_bone_lengths(output: &JointTrack, truth: &JointTruth, frames: FrameRange) -> Vec<(String, f64)> {
    let mut lengths = Vec::new();
    for bone in &truth.bones {
        let (Some(a), Some(b)) = (output.joint_index(&bone.parent), output.joint_index(&bone.joint)) else { continue };
        let mut d: Vec<f64> = (frames.start..frames.end.min(output.frame_count))
            .filter_map(|f| Some(output.position(f, a)?.distance(output.position(f, b)?)))
            .collect();
        if d.is_empty() {
            continue;
        }
        d.sort_by(f64::total_cmp);
        let median = if d.len() % 2 == 1 { d[d.len() / 2] } else { 0.5 * (d[d.len() / 2 - 1] + d[d.len() / 2]) };
        lengths.push((bone.joint.clone(), median));
    }
    lengths
}

/// One bone's length error.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BoneScore {
    /// The bone's child joint (the bone runs from `parent` to it).
    pub joint: String,
    pub parent: String,
    pub true_mm: f64,
    pub measured_mm: f64,
    /// `100 * (measured - true) / true`; 0 for a true length of 0.
    pub error_percent: f64,
}

/// Bone lengths against the true skeleton.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BoneLengthScore {
    /// Where the measured lengths come from: the subject file's path, or `joints.csv` (medians).
    pub from: String,
    pub per_bone: Vec<BoneScore>,
    pub mean_abs_error_percent: f64,
    pub max_abs_error_percent: f64,
    /// True bones with no measured length.
    pub unmeasured: Vec<String>,
}

/// Score measured bone lengths (`joint -> mm`) against the truth's.
pub fn score_bone_lengths(from: &str, measured: &[(String, f64)], truth: &JointTruth) -> BoneLengthScore {
    let mut per_bone = Vec::new();
    let mut unmeasured = Vec::new();
    for bone in &truth.bones {
        match measured.iter().find(|(j, _)| *j == bone.joint) {
            Some((_, length)) => per_bone.push(BoneScore {
                joint: bone.joint.clone(),
                parent: bone.parent.clone(),
                true_mm: bone.length_mm,
                measured_mm: *length,
                error_percent: if bone.length_mm > 0.0 { 100.0 * (length - bone.length_mm) / bone.length_mm } else { 0.0 },
            }),
            None => unmeasured.push(bone.joint.clone()),
        }
    }
    let abs: Vec<f64> = per_bone.iter().map(|b| b.error_percent.abs()).collect();
    BoneLengthScore {
        from: from.to_string(),
        mean_abs_error_percent: if abs.is_empty() { 0.0 } else { abs.iter().sum::<f64>() / abs.len() as f64 },
        max_abs_error_percent: abs.iter().copied().fold(0.0, f64::max),
        per_bone,
        unmeasured,
    }
}

/// Score labeled trajectories (mm) against the truth over `frames`.
pub fn score(output: &Trajectories, truth: &Truth, frames: FrameRange, config: &EvaluateConfig) -> Result<Evaluation, EvaluateError> {
    if !(config.tolerance_mm.is_finite() && config.tolerance_mm > 0.0) {
        return Err(EvaluateError::Config(format!("tolerance_mm must be positive, got {}", config.tolerance_mm)));
    }
    if frames.end > truth.frame_count || frames.start > frames.end {
        return Err(EvaluateError::Frames(format!(
            "frames {}..{} are outside the truth's {} frames",
            frames.start, frames.end, truth.frame_count
        )));
    }
    let tolerance2 = config.tolerance_mm * config.tolerance_mm;
    let truth_count = truth.marker_names.len();
    // Output marker -> truth marker, and back.
    let to_truth: Vec<Option<usize>> = output.marker_names.iter().map(|n| truth.marker_names.iter().position(|t| t == n)).collect();
    let mut from_truth = vec![None; truth_count];
    for (o, t) in to_truth.iter().enumerate() {
        if let Some(t) = t {
            from_truth[*t] = Some(o);
        }
    }

    let mut per_marker: Vec<MarkerScore> = truth
        .marker_names
        .iter()
        .map(|m| MarkerScore { marker: m.clone(), truth_frames: 0, correct: 0, wrong: 0, missing: 0, swaps: 0, rms_mm: 0.0 })
        .collect();
    let mut marker_square_sum = vec![0.0; truth_count];
    let mut by_source: Vec<(usize, usize, f64)> = vec![(0, 0, 0.0); Source::ALL.len()];
    let mut verdicts = vec![Verdict::Missing; frames.len() * truth_count];
    let mut frame_scores = Vec::with_capacity(frames.len());
    let (mut rows, mut correct, mut wrong_rows, mut confused_rows, mut unknown_marker_rows, mut missing) = (0, 0, 0, 0, 0, 0);
    let mut truth_marker_frames = 0;
    let mut square_sum = 0.0;

    for frame in frames.start..frames.end {
        let mut score = FrameScore { frame, truth_markers: 0, correct: 0, wrong: 0, missing: 0, percent_correct: 100.0 };
        let stored = frame.checked_sub(output.first_frame).filter(|&f| f < output.frame_count());
        for t in 0..truth_count {
            if truth.position(frame, t).is_some() {
                score.truth_markers += 1;
                per_marker[t].truth_frames += 1;
                let has_row = match (stored, from_truth[t]) {
                    (Some(f), Some(o)) => output.get(f, o).is_some(),
                    _ => false,
                };
                if !has_row {
                    score.missing += 1;
                    per_marker[t].missing += 1;
                }
            }
        }
        if let Some(f) = stored {
            for (o, sample) in output.frame(f).iter().enumerate() {
                let Some(sample) = sample else { continue };
                rows += 1;
                let source = Source::ALL.iter().position(|s| *s == sample.source).unwrap_or(0);
                by_source[source].0 += 1;
                let own = to_truth[o];
                let own_error2 = own.and_then(|t| truth.position(frame, t)).map(|p| p.distance_squared(sample.position));
                if let (Some(t), Some(e2)) = (own, own_error2.filter(|e2| *e2 <= tolerance2)) {
                    correct += 1;
                    score.correct += 1;
                    per_marker[t].correct += 1;
                    marker_square_sum[t] += e2;
                    square_sum += e2;
                    by_source[source].1 += 1;
                    by_source[source].2 += e2;
                    verdicts[(frame - frames.start) * truth_count + t] = Verdict::Correct;
                    continue;
                }
                wrong_rows += 1;
                score.wrong += 1;
                // The nearest other marker within the tolerance, if any.
                let nearest = (0..truth_count)
                    .filter(|&k| Some(k) != own)
                    .filter_map(|k| truth.position(frame, k).map(|p| (k, p.distance_squared(sample.position))))
                    .filter(|(_, d2)| *d2 <= tolerance2)
                    .min_by(|a, b| a.1.total_cmp(&b.1));
                if nearest.is_some() {
                    confused_rows += 1;
                }
                match own {
                    Some(t) => {
                        per_marker[t].wrong += 1;
                        verdicts[(frame - frames.start) * truth_count + t] = match nearest {
                            Some((k, _)) => Verdict::Confused(k),
                            None => Verdict::Wrong,
                        };
                    }
                    None => unknown_marker_rows += 1,
                }
            }
        }
        truth_marker_frames += score.truth_markers;
        missing += score.missing;
        if score.truth_markers > 0 {
            score.percent_correct = 100.0 * score.correct as f64 / score.truth_markers as f64;
        }
        frame_scores.push(score);
    }

    // Swap runs: per marker, a run of confusions with one other marker, through missing frames.
    let mut events: BTreeSet<(usize, usize, usize)> = BTreeSet::new();
    for t in 0..truth_count {
        let mut run: Option<usize> = None;
        for i in 0..frames.len() {
            match verdicts[i * truth_count + t] {
                Verdict::Missing => {}
                Verdict::Correct | Verdict::Wrong => run = None,
                Verdict::Confused(k) => {
                    if run != Some(k) {
                        run = Some(k);
                        events.insert((frames.start + i, t.min(k), t.max(k)));
                    }
                }
            }
        }
    }
    let swap_events: Vec<SwapEvent> = events
        .iter()
        .map(|&(first_frame, a, b)| SwapEvent { first_frame, markers: [truth.marker_names[a].clone(), truth.marker_names[b].clone()] })
        .collect();
    for &(_, a, b) in &events {
        per_marker[a].swaps += 1;
        per_marker[b].swaps += 1;
    }
    for (m, sum) in per_marker.iter_mut().zip(&marker_square_sum) {
        m.rms_mm = rms(*sum, m.correct);
    }
    let rms_all = rms(square_sum, correct);
    let by_source = Source::ALL
        .iter()
        .zip(&by_source)
        .map(|(&source, &(rows, correct, sum))| SourceScore { source, rows, correct, rms_mm: rms(sum, correct) })
        .collect();
    let per_frame_percent_correct = frame_scores.iter().map(|f| f.percent_correct).collect();
    let mut worst = frame_scores;
    worst.sort_by(|a, b| a.percent_correct.total_cmp(&b.percent_correct).then(a.frame.cmp(&b.frame)));
    worst.truncate(config.worst_frame_count);
    Ok(Evaluation {
        config: config.clone(),
        frame_start: frames.start,
        frame_end: frames.end,
        truth_marker_frames,
        rows,
        correct,
        wrong_rows,
        confused_rows,
        unknown_marker_rows,
        swaps: swap_events.len(),
        missing,
        percent_correct: if truth_marker_frames > 0 { 100.0 * correct as f64 / truth_marker_frames as f64 } else { 100.0 },
        rms_mm: rms_all,
        by_source,
        swap_events,
        per_marker,
        worst_frames: worst,
        per_frame_percent_correct,
        joint_positions: None,
        bone_lengths: None,
        warnings: Vec::new(),
    })
}

fn rms(square_sum: f64, count: usize) -> f64 {
    if count == 0 {
        0.0
    } else {
        (square_sum / count as f64).sqrt()
    }
}

impl Evaluation {
    /// A few lines for a person.
    pub fn summary(&self) -> String {
        let mut s = format!(
            "frames {}..{}: {:.2}% of {} truth marker-frames labeled correctly (within {} mm), RMS {:.2} mm\n",
            self.frame_start, self.frame_end, self.percent_correct, self.truth_marker_frames, self.config.tolerance_mm, self.rms_mm
        );
        s += &format!(
            "wrong rows {} ({} on another marker, {} unknown names), swaps {}, missing {}\n",
            self.wrong_rows, self.confused_rows, self.unknown_marker_rows, self.swaps, self.missing
        );
        let sources: Vec<String> = self
            .by_source
            .iter()
            .filter(|s| s.rows > 0)
            .map(|s| format!("{} {} rows ({} correct, RMS {:.2} mm)", s.source.as_str(), s.rows, s.correct, s.rms_mm))
            .collect();
        if !sources.is_empty() {
            s += &format!("by source: {}\n", sources.join("; "));
        }
        if let Some(j) = &self.joint_positions {
            let worst = j.per_joint.iter().max_by(|a, b| a.rms_mm.total_cmp(&b.rms_mm));
            s += &format!(
                "joints: RMS {:.2} mm over {} joint-frames (key joints {:.2} mm), {} missing",
                j.rms_mm, j.joint_frames, j.key_joint_rms_mm, j.missing_joint_frames
            );
            if let Some(w) = worst {
                s += &format!("; worst {} {:.2} mm", w.joint, w.rms_mm);
            }
            s.push('\n');
        }
        if let Some(b) = &self.bone_lengths {
            s += &format!(
                "bone lengths ({}): mean |error| {:.2}%, max {:.2}% over {} bones\n",
                b.from,
                b.mean_abs_error_percent,
                b.max_abs_error_percent,
                b.per_bone.len()
            );
        }
        for warning in &self.warnings {
            s += &format!("warning: {warning}\n");
        }
        if let Some(worst) = self.worst_frames.first().filter(|w| w.percent_correct < 100.0) {
            s += &format!(
                "worst frame {}: {:.1}% correct ({} wrong, {} missing)\n",
                worst.frame, worst.percent_correct, worst.wrong, worst.missing
            );
        }
        s
    }

    /// `evaluation.json` text.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_default() + "\n"
    }

    /// Write `evaluation.json` into `out_dir` atomically; returns its path.
    pub fn write_json(&self, out_dir: &Path) -> Result<PathBuf, EvaluateError> {
        let path = out_dir.join("evaluation.json");
        write_atomically(&path, self.to_json().as_bytes())?;
        Ok(path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use skelcap_engine::io::trajectories::{Ident, MarkerSample};

    /// Three markers on straight lines 100 mm apart, 20 frames.
    fn truth() -> Truth {
        let names: Vec<String> = ["A", "B", "C"].iter().map(|s| s.to_string()).collect();
        let mut positions = Vec::new();
        for f in 0..20 {
            for m in 0..3 {
                positions.push(DVec3::new(m as f64 * 100.0, f as f64, 1000.0));
            }
        }
        Truth::new(names, 20, Units::Millimetres, 120.0, positions).unwrap()
    }

    fn copy_of(truth: &Truth, offset: DVec3) -> Trajectories {
        let mut t = Trajectories::new(truth.marker_names.clone(), 0, truth.frame_count, 120.0);
        for f in 0..truth.frame_count {
            for m in 0..3 {
                let position = truth.position(f, m).unwrap() + offset;
                t.set(f, m, Some(MarkerSample { position, source: Source::Trinocular, ident: Ident::Tracked, views: 3 }));
            }
        }
        t
    }

    #[test]
    fn swaps_are_events_and_missing_frames_do_not_split_them() {
        let truth = truth();
        let mut out = copy_of(&truth, DVec3::ZERO);
        // A and C exchange identities in frames 5..=8; C is missing in frame 7.
        for f in 5..=8 {
            let (a, c) = (*out.get(f, 0).unwrap(), *out.get(f, 2).unwrap());
            out.set(f, 0, Some(c));
            out.set(f, 2, if f == 7 { None } else { Some(a) });
        }
        // B is 50 mm off in frame 12: wrong, but not on another marker.
        let mut b = *out.get(12, 1).unwrap();
        b.position.z += 50.0;
        out.set(12, 1, Some(b));
        let e = score(&out, &truth, FrameRange { start: 0, end: 20 }, &EvaluateConfig::default()).unwrap();
        assert_eq!(e.truth_marker_frames, 60);
        assert_eq!(e.swaps, 1);
        assert_eq!(e.swap_events, vec![SwapEvent { first_frame: 5, markers: ["A".into(), "C".into()] }]);
        assert_eq!(e.wrong_rows, 4 + 3 + 1);
        assert_eq!(e.confused_rows, 7);
        assert_eq!(e.missing, 1);
        assert_eq!(e.correct, 60 - 8 - 1);
        assert_eq!(e.per_marker[1].wrong, 1);
        assert_eq!(e.worst_frames[0].frame, 5);
        assert!((e.per_frame_percent_correct[7] - 100.0 / 3.0).abs() < 1e-9);
        // Scoring only frames 10..20 sees no swap.
        let late = score(&out, &truth, FrameRange { start: 10, end: 20 }, &EvaluateConfig::default()).unwrap();
        assert_eq!((late.swaps, late.wrong_rows, late.truth_marker_frames), (0, 1, 30));
    }

    #[test]
    fn a_marker_that_comes_back_onto_its_swap_partner_later_is_a_second_event() {
        let truth = truth();
        let mut out = copy_of(&truth, DVec3::new(0.0, 0.0, 3.0));
        for f in [2, 3, 10] {
            let c = *out.get(f, 2).unwrap();
            out.set(f, 0, Some(c));
        }
        let e = score(&out, &truth, FrameRange { start: 0, end: 20 }, &EvaluateConfig::default()).unwrap();
        assert_eq!(e.swaps, 2);
        assert_eq!(e.wrong_rows, 3);
        assert!((e.rms_mm - 3.0).abs() < 1e-12);
        assert_eq!(e.by_source[0].correct, 57);
    }
}
