//! The generic skeleton template, its scaling to a subject, and poses (Herda et al. 2000, §3.1 and
//! Figure 3(a); §3.1.3 skeleton initialisation; §4.3.3 gimbal lock).
//!
//! In: a template TOML (`assets/skeleton/hanim_human.toml`, embedded as the default): H-Anim joints in
//! topological order, each with its parent, rest offset in mm (neutral standing pose, Z up, +Y
//! forward, +X to the subject's right), rotation axes (1, 2 or 3 DOF), joint limits in degrees and
//! whether the paper's initial fit moves it; the spine chains of the regulariser. An anthropometric
//! table (`assets/skeleton/anthropometry.toml`, segment lengths as fractions of stature).
//! Out: a [`Skeleton`], [`Pose`]s, and a skeleton scaled to measured limb lengths
//! ([`Skeleton::scaled`]).
//!
//! Rotations are unit quaternions, never Euler angles, so no parametrisation singularity can make
//! a fitted skeleton jump (§4.3.3). A pose changes by local increments: a ball joint by
//! `q * exp(delta)` with `delta` in its own frame; a hinge by `q * exp(delta * axis)`; a universal
//! joint (two axes, the second turning with the first) by adding `delta` to its two angles, which
//! is `q * exp(delta1 * u1 + delta2 * u2)` to first order with `u` its current axes. (Composing
//! increments restricted to a fixed 2-D span of axes would not stay on the 2-DOF joint: two
//! rotations about perpendicular axes make a third, so twist would creep in.)
//!
//! Joint limits are boxes on coordinates that are well defined over each joint's range: the angle
//! of a hinge; the two angles of a universal joint (never singular for perpendicular axes); for a
//! ball joint, the swing-twist decomposition `reference⁻¹ q = exp(s1 a1 + s2 a2) * exp(twist a3)`
//! about the segment's long axis `a3`, which is singular only for a 180° swing; the template's
//! `limit_reference_deg` puts that direction where the limb cannot go (into the chest for the
//! shoulders). Limits are enforced by projecting the coordinates into their box ([`Dofs::clamp`]).

pub mod fitting;
pub mod kinematics;
pub mod markerset;

use std::fmt;
use std::path::{Path, PathBuf};

use glam::{DQuat, DVec3};
use serde::Deserialize;
use toml::Spanned;

/// The default template (`assets/skeleton/hanim_human.toml`).
pub const DEFAULT_TEMPLATE_TOML: &str = include_str!("../../../../assets/skeleton/hanim_human.toml");
/// The default anthropometric table (`assets/skeleton/anthropometry.toml`).
pub const DEFAULT_ANTHROPOMETRY_TOML: &str = include_str!("../../../../assets/skeleton/anthropometry.toml");
/// Rigid offsets of the Vicon 41-marker set on the default template
/// (`assets/skeleton/vicon41_offsets.toml`), for synthetic data.
pub const DEFAULT_RIGID_MARKERS_TOML: &str = include_str!("../../../../assets/skeleton/vicon41_offsets.toml");

const DEFAULT_TEMPLATE_PATH: &str = "assets/skeleton/hanim_human.toml";
const DEFAULT_ANTHROPOMETRY_PATH: &str = "assets/skeleton/anthropometry.toml";
const DEFAULT_RIGID_MARKERS_PATH: &str = "assets/skeleton/vicon41_offsets.toml";

/// Number of degrees of freedom of the root (3 translations + 3 rotations).
pub const ROOT_DOF: usize = 6;

/// Errors of skeleton templates, anthropometric tables, marker files and scaling.
#[derive(Debug, thiserror::Error)]
pub enum SkeletonError {
    #[error("{}: cannot read: {cause}", path.display())]
    Io { path: PathBuf, cause: std::io::Error },
    #[error("{}{}: {message}", path.display(), LineSuffix(*line))]
    Syntax { path: PathBuf, line: Option<usize>, message: String },
    #[error("{}{}: {item}: field `{field}`: {problem}", path.display(), LineSuffix(*line))]
    Field { path: PathBuf, line: Option<usize>, item: String, field: String, problem: String },
    #[error("no joint named `{name}` in the skeleton")]
    UnknownJoint { name: String },
    #[error("segment {from}-{to}: {problem}")]
    Segment { from: String, to: String, problem: String },
    #[error("stature must be a positive length, got {stature_mm} mm")]
    BadStature { stature_mm: f64 },
}

/// Formats an optional 1-based line number as `:N`.
struct LineSuffix(Option<usize>);
impl fmt::Display for LineSuffix {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0 {
            Some(n) => write!(f, ":{n}"),
            None => Ok(()),
        }
    }
}

/// Where in a file an item was found, for error messages.
struct Location<'a> {
    path: &'a Path,
    line: Option<usize>,
    item: String,
}

impl Location<'_> {
    fn error(&self, field: &str, problem: impl Into<String>) -> SkeletonError {
        SkeletonError::Field {
            path: self.path.to_path_buf(),
            line: self.line,
            item: self.item.clone(),
            field: field.to_string(),
            problem: problem.into(),
        }
    }
}

fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].matches('\n').count() + 1
}

fn parse_toml<T: serde::de::DeserializeOwned>(path: &Path, text: &str) -> Result<T, SkeletonError> {
    toml::from_str(text).map_err(|e: toml::de::Error| SkeletonError::Syntax {
        path: path.to_path_buf(),
        line: e.span().map(|s| line_of(text, s.start)),
        message: e.message().to_string(),
    })
}

fn read_text(path: &Path) -> Result<String, SkeletonError> {
    std::fs::read_to_string(path).map_err(|cause| SkeletonError::Io { path: path.to_path_buf(), cause })
}

// ---------------------------------------------------------------------------------------------
// Rotations

/// `exp` of a rotation vector (axis * angle in radians) as a unit quaternion.
pub fn exp_rotation(v: DVec3) -> DQuat {
    DQuat::from_scaled_axis(v)
}

/// `log` of a unit quaternion: its rotation vector, of length at most π.
pub fn log_rotation(q: DQuat) -> DVec3 {
    let q = canonical(q);
    let v = DVec3::new(q.x, q.y, q.z);
    let s = v.length();
    if s < 1e-12 {
        // angle = 2 atan2(s, w) ≈ 2 s / w; w ≈ 1 here.
        return v * (2.0 / q.w);
    }
    v * (2.0 * s.atan2(q.w) / s)
}

/// The representative with a non-negative scalar part (q and -q are the same rotation).
fn canonical(q: DQuat) -> DQuat {
    if q.w < 0.0 {
        -q
    } else {
        q
    }
}

/// The rotation angle (radians, in [0, π]) of a unit quaternion.
pub fn rotation_angle(q: DQuat) -> f64 {
    log_rotation(q).length()
}

/// The angle (radians, in [0, π]) of the rotation taking `a` to `b`.
pub fn rotation_between(a: DQuat, b: DQuat) -> f64 {
    rotation_angle(a.conjugate() * b)
}

/// Swing-twist decomposition `q = exp(swing) * exp(twist * axis)` about a unit `axis`; returns the
/// swing rotation vector (perpendicular to `axis`) and the twist angle in [-π, π]. At a swing of
/// 180° the twist is undefined and taken as 0.
fn swing_twist(q: DQuat, axis: DVec3) -> (DVec3, f64) {
    let q = canonical(q);
    let p = DVec3::new(q.x, q.y, q.z).dot(axis);
    let norm = (q.w * q.w + p * p).sqrt();
    if norm < 1e-12 {
        return (log_rotation(q), 0.0);
    }
    let twist = DQuat::from_xyzw(axis.x * p / norm, axis.y * p / norm, axis.z * p / norm, q.w / norm);
    let swing = q * twist.conjugate();
    (log_rotation(swing), 2.0 * p.atan2(q.w))
}

// ---------------------------------------------------------------------------------------------
// Joints

/// A joint's degrees of freedom, their axes (unit vectors in the joint's own frame) and limits.
#[derive(Debug, Clone, PartialEq)]
pub enum Dofs {
    /// The root: free translation and rotation in the world (6 DOF, no limits).
    Root,
    /// One rotation `exp(angle * axis)`.
    Hinge { axis: DVec3, limits_rad: [f64; 2] },
    /// `exp(a1 * axes[0]) * exp(a2 * axes[1])`: the second axis turns with the first.
    Universal { axes: [DVec3; 2], limits_rad: [[f64; 2]; 2] },
    /// Any rotation. Limits are a box on `(s1, s2, twist)` where
    /// `reference⁻¹ q = exp(s1 axes[0] + s2 axes[1]) * exp(twist axes[2])`.
    Ball { axes: [DVec3; 3], limits_rad: [[f64; 2]; 3], reference: DQuat },
}

impl Dofs {
    /// Number of pose parameters of the joint (6 for the root).
    pub fn count(&self) -> usize {
        match self {
            Dofs::Root => ROOT_DOF,
            Dofs::Hinge { .. } => 1,
            Dofs::Universal { .. } => 2,
            Dofs::Ball { .. } => 3,
        }
    }

    /// The `[min, max]` limits (radians) of each limit coordinate; empty for the root.
    pub fn limits_rad(&self) -> &[[f64; 2]] {
        match self {
            Dofs::Root => &[],
            Dofs::Hinge { limits_rad, .. } => std::slice::from_ref(limits_rad),
            Dofs::Universal { limits_rad, .. } => limits_rad,
            Dofs::Ball { limits_rad, .. } => limits_rad,
        }
    }

    /// The limit coordinates (radians) of a local rotation: `[angle]`, `[a1, a2]` or
    /// `[s1, s2, twist]` (unused entries 0; all 0 for the root).
    pub fn coordinates(&self, q: DQuat) -> [f64; 3] {
        match self {
            Dofs::Root => [0.0; 3],
            Dofs::Hinge { axis, .. } => {
                let q = canonical(q);
                [2.0 * DVec3::new(q.x, q.y, q.z).dot(*axis).atan2(q.w), 0.0, 0.0]
            }
            Dofs::Universal { axes: [a1, a2], .. } => {
                // R a2 = a2 cos a1 + n sin a1 and R^T a1 = a1 cos a2 + n sin a2, n = a1 x a2.
                let n = a1.cross(*a2);
                let r_a2 = q * *a2;
                let rt_a1 = q.conjugate() * *a1;
                [n.dot(r_a2).atan2(a2.dot(r_a2)), n.dot(rt_a1).atan2(a1.dot(rt_a1)), 0.0]
            }
            Dofs::Ball { axes, reference, .. } => {
                let (swing, twist) = swing_twist(reference.conjugate() * q, axes[2]);
                [swing.dot(axes[0]), swing.dot(axes[1]), twist]
            }
        }
    }

    /// The local rotation with the given limit coordinates (the inverse of [`Dofs::coordinates`]).
    pub fn from_coordinates(&self, c: [f64; 3]) -> DQuat {
        match self {
            Dofs::Root => DQuat::IDENTITY,
            Dofs::Hinge { axis, .. } => exp_rotation(*axis * c[0]),
            Dofs::Universal { axes: [a1, a2], .. } => exp_rotation(*a1 * c[0]) * exp_rotation(*a2 * c[1]),
            Dofs::Ball { axes, reference, .. } => *reference * exp_rotation(axes[0] * c[0] + axes[1] * c[1]) * exp_rotation(axes[2] * c[2]),
        }
    }

    /// The rotation moved into the joint's limits (unchanged when already inside).
    pub fn clamp(&self, q: DQuat) -> DQuat {
        self.clamp_within(q, 0.0).0
    }

    /// The rotation moved into the joint's limits widened by `margin_rad` on each side, with the
    /// limit coordinates of the result. The result is one the joint can make: a hinge's or a
    /// universal joint's rotation about other axes (a posture extrapolated by composing
    /// rotations, which for two axes is not one of theirs) is projected onto its axes.
    pub fn clamp_within(&self, q: DQuat, margin_rad: f64) -> (DQuat, [f64; 3]) {
        let limits = self.limits_rad();
        if limits.is_empty() {
            return (q, [0.0; 3]);
        }
        let c = self.coordinates(q);
        let mut clamped = c;
        // Rebuilt from its coordinates when clamped, and always for fewer than three axes.
        let mut rebuild = matches!(self, Dofs::Hinge { .. } | Dofs::Universal { .. });
        for (k, [lo, hi]) in limits.iter().enumerate() {
            clamped[k] = c[k].clamp(lo - margin_rad, hi + margin_rad);
            rebuild |= clamped[k] != c[k];
        }
        if rebuild {
            (self.from_coordinates(clamped), clamped)
        } else {
            (q, c)
        }
    }

    /// How far (radians) the rotation's coordinates lie outside the limits; 0 when inside.
    pub fn limit_violation_rad(&self, q: DQuat) -> f64 {
        let c = self.coordinates(q);
        self.limits_rad().iter().enumerate().map(|(k, [lo, hi])| (lo - c[k]).max(c[k] - hi).max(0.0)).fold(0.0, f64::max)
    }

    /// The local rotation after an increment of the joint's rotation parameters (`delta` has
    /// [`Dofs::count`] entries; for the root, the 3 rotation parameters). Panics if `delta` is
    /// shorter.
    pub fn increment(&self, q: DQuat, delta: &[f64]) -> DQuat {
        match self {
            Dofs::Root | Dofs::Ball { .. } => {
                let d = DVec3::new(delta[0], delta[1], delta[2]);
                (q * exp_rotation(d)).normalize()
            }
            Dofs::Hinge { axis, .. } => (q * exp_rotation(*axis * delta[0])).normalize(),
            Dofs::Universal { .. } => {
                let c = self.coordinates(q);
                self.from_coordinates([c[0] + delta[0], c[1] + delta[1], 0.0])
            }
        }
    }

    /// Derivatives of the limit coordinates with respect to the joint's increments at `q`:
    /// `result[k][i]` = d coordinate k / d increment i (rows and columns beyond [`Dofs::count`]
    /// are 0). Exact for hinges and universal joints, whose increments are their coordinates; by
    /// central differences (step 1e-6 rad, error about 1e-12) for ball joints.
    pub fn coordinate_jacobian(&self, q: DQuat) -> [[f64; 3]; 3] {
        let mut jacobian = [[0.0; 3]; 3];
        match self {
            Dofs::Root => {}
            Dofs::Hinge { .. } => jacobian[0][0] = 1.0,
            Dofs::Universal { .. } => {
                jacobian[0][0] = 1.0;
                jacobian[1][1] = 1.0;
            }
            Dofs::Ball { .. } => {
                let h = 1e-6;
                for i in 0..3 {
                    let mut d = DVec3::ZERO;
                    d[i] = h;
                    let plus = self.coordinates(q * exp_rotation(d));
                    let minus = self.coordinates(q * exp_rotation(-d));
                    for (k, row) in jacobian.iter_mut().enumerate() {
                        row[i] = (plus[k] - minus[k]) / (2.0 * h);
                    }
                }
            }
        }
        jacobian
    }

    /// The joint-frame rotation axis of each rotation parameter at `q`: a unit increment of
    /// parameter k turns the child frame about `axes[k]` (in the child frame). For the root these
    /// are the 3 rotation parameters.
    pub fn body_axes(&self, q: DQuat) -> [DVec3; 3] {
        match self {
            Dofs::Root | Dofs::Ball { .. } => [DVec3::X, DVec3::Y, DVec3::Z],
            Dofs::Hinge { axis, .. } => [*axis, DVec3::ZERO, DVec3::ZERO],
            // d/da1 of exp(a1 u1) exp(a2 u2) = R [R2^T u1]x, and R2^T u1 = R^T u1 since R1 u1 = u1.
            Dofs::Universal { axes: [a1, a2], .. } => [q.conjugate() * *a1, *a2, DVec3::ZERO],
        }
    }
}

/// One joint of the template.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    /// H-Anim name (ISO/IEC 19774), e.g. `l_elbow`.
    pub name: String,
    /// Index of the parent joint (always smaller); `None` for the root.
    pub parent: Option<usize>,
    /// Position of the joint in its parent's frame, mm (for the root: its rest position in the
    /// world). In the neutral pose every frame is aligned with the world.
    pub offset: DVec3,
    pub dofs: Dofs,
    /// Active in the paper's initial fit on the 13 key joints (§3.1.3).
    pub initial_fit: bool,
}

/// Joints of the spine regulariser (§4.3.4), by index.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SpinePrior {
    /// Chains of ball joints, each joint an ancestor of the next; consecutive active joints are
    /// pulled towards the same local rotation.
    pub chains: Vec<Vec<usize>>,
    /// Ball joints pulled towards no rotation.
    pub anchored: Vec<usize>,
}

/// An articulated skeleton: joints in topological order (parents first), joint 0 the root.
#[derive(Debug, Clone, PartialEq)]
pub struct Skeleton {
    joints: Vec<Joint>,
    stature_mm: f64,
    spine: SpinePrior,
}

/// A skeleton posture: the root's position and one local rotation per joint.
#[derive(Debug, Clone, PartialEq)]
pub struct Pose {
    /// World position of the root joint, mm.
    pub root_translation: DVec3,
    /// `rotations[j]` turns joint j's frame relative to its parent's frame (`parent_from_joint`);
    /// for the root (index 0) relative to the world, so `rotations[0]` is the root rotation.
    pub rotations: Vec<DQuat>,
}

impl Pose {
    /// The neutral standing pose: root at its template position, no rotation anywhere.
    pub fn rest(skeleton: &Skeleton) -> Self {
        Self { root_translation: skeleton.joints[0].offset, rotations: vec![DQuat::IDENTITY; skeleton.len()] }
    }

    /// The root rotation (`world_from_root`).
    pub fn root_rotation(&self) -> DQuat {
        self.rotations.first().copied().unwrap_or(DQuat::IDENTITY)
    }

    /// A pose from the root's position and rotation and every other joint's limit coordinates
    /// (radians; see [`Dofs::coordinates`]); `coordinates[0]` (the root's) is ignored.
    pub fn from_coordinates(skeleton: &Skeleton, root_translation: DVec3, root_rotation: DQuat, coordinates: &[[f64; 3]]) -> Self {
        let mut rotations: Vec<DQuat> = skeleton
            .joints
            .iter()
            .zip(coordinates.iter().chain(std::iter::repeat(&[0.0; 3])))
            .map(|(joint, c)| joint.dofs.from_coordinates(*c))
            .collect();
        rotations[0] = root_rotation;
        Self { root_translation, rotations }
    }

    /// Every joint's limit coordinates (radians).
    pub fn coordinates(&self, skeleton: &Skeleton) -> Vec<[f64; 3]> {
        skeleton.joints.iter().zip(&self.rotations).map(|(j, q)| j.dofs.coordinates(*q)).collect()
    }

    /// Move every joint into its limits.
    pub fn clamp_to_limits(&mut self, skeleton: &Skeleton) {
        for (joint, q) in skeleton.joints.iter().zip(self.rotations.iter_mut()) {
            *q = joint.dofs.clamp(*q);
        }
    }

    /// The largest amount (radians) by which a joint lies outside its limits.
    pub fn max_limit_violation_rad(&self, skeleton: &Skeleton) -> f64 {
        skeleton.joints.iter().zip(&self.rotations).map(|(j, q)| j.dofs.limit_violation_rad(*q)).fold(0.0, f64::max)
    }
}

// ---------------------------------------------------------------------------------------------
// Template file

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTemplate {
    stature_mm: f64,
    #[serde(default)]
    spine: RawSpine,
    joint: Vec<Spanned<RawJoint>>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawSpine {
    #[serde(default)]
    chains: Vec<Vec<String>>,
    #[serde(default)]
    anchored: Vec<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawJoint {
    name: String,
    parent: Option<String>,
    offset: [f64; 3],
    #[serde(default)]
    axes: Vec<String>,
    #[serde(default)]
    limits_deg: Vec<[f64; 2]>,
    limit_reference_deg: Option<[f64; 3]>,
    #[serde(default)]
    initial_fit: bool,
}

fn parse_axis(name: &str) -> Option<DVec3> {
    match name {
        "x" => Some(DVec3::X),
        "y" => Some(DVec3::Y),
        "z" => Some(DVec3::Z),
        _ => None,
    }
}

impl Skeleton {
    /// The embedded default template (`assets/skeleton/hanim_human.toml`).
    pub fn default_template() -> Result<Self, SkeletonError> {
        Self::parse(Path::new(DEFAULT_TEMPLATE_PATH), DEFAULT_TEMPLATE_TOML)
    }

    /// Load a template file.
    pub fn load(path: &Path) -> Result<Self, SkeletonError> {
        Self::parse(path, &read_text(path)?)
    }

    /// Parse and validate the text of a template; `path` names it in errors.
    pub fn parse(path: &Path, text: &str) -> Result<Self, SkeletonError> {
        let raw: RawTemplate = parse_toml(path, text)?;
        let top = Location { path, line: None, item: "template".into() };
        if !(raw.stature_mm.is_finite() && raw.stature_mm > 0.0) {
            return Err(top.error("stature_mm", format!("must be a positive length in mm, got {}", raw.stature_mm)));
        }
        let mut joints: Vec<Joint> = Vec::with_capacity(raw.joint.len());
        for (index, spanned) in raw.joint.iter().enumerate() {
            let line = Some(line_of(text, spanned.span().start));
            let rj = spanned.get_ref();
            let at = Location { path, line, item: format!("joint {} `{}`", index + 1, rj.name) };
            if rj.name.trim().is_empty() {
                return Err(at.error("name", "empty joint name"));
            }
            if joints.iter().any(|j| j.name == rj.name) {
                return Err(at.error("name", "a joint of this name is defined twice"));
            }
            if rj.offset.iter().any(|v| !v.is_finite()) {
                return Err(at.error("offset", "must be 3 finite numbers (mm)"));
            }
            let parent = match &rj.parent {
                None if index == 0 => None,
                None => return Err(at.error("parent", "missing (only the first joint, the root, has no parent)")),
                Some(_) if index == 0 => return Err(at.error("parent", "the first joint is the root and must not have a parent")),
                Some(p) => match joints.iter().position(|j| &j.name == p) {
                    Some(i) => Some(i),
                    None => {
                        return Err(at.error("parent", format!("`{p}` is not a joint defined before this one")));
                    }
                },
            };
            let dofs = if parent.is_none() {
                if !rj.axes.is_empty() || !rj.limits_deg.is_empty() || rj.limit_reference_deg.is_some() {
                    return Err(at.error("axes", "the root has the 6 free root DOF: give no axes or limits"));
                }
                Dofs::Root
            } else {
                parse_dofs(rj, &at)?
            };
            joints.push(Joint { name: rj.name.clone(), parent, offset: DVec3::from_array(rj.offset), dofs, initial_fit: rj.initial_fit });
        }
        if joints.is_empty() {
            return Err(top.error("joint", "the template has no joints"));
        }
        let mut skeleton = Self { joints, stature_mm: raw.stature_mm, spine: SpinePrior::default() };
        let spine_at = Location { path, line: None, item: "[spine]".into() };
        for (c, chain) in raw.spine.chains.iter().enumerate() {
            let mut indices = Vec::with_capacity(chain.len());
            for name in chain {
                let j = skeleton.spine_joint(name, &spine_at, "chains")?;
                if let Some(&previous) = indices.last() {
                    if !skeleton.is_ancestor_or_self(previous, j) || previous == j {
                        return Err(spine_at.error(
                            "chains",
                            format!("chain {}: `{name}` does not descend from `{}`", c + 1, skeleton.joints[previous].name),
                        ));
                    }
                }
                indices.push(j);
            }
            skeleton.spine.chains.push(indices);
        }
        for name in &raw.spine.anchored {
            let j = skeleton.spine_joint(name, &spine_at, "anchored")?;
            skeleton.spine.anchored.push(j);
        }
        Ok(skeleton)
    }

    fn spine_joint(&self, name: &str, at: &Location, field: &str) -> Result<usize, SkeletonError> {
        let j = self.joint_index(name).ok_or_else(|| at.error(field, format!("unknown joint `{name}`")))?;
        if !matches!(self.joints[j].dofs, Dofs::Ball { .. }) {
            return Err(at.error(field, format!("`{name}` must be a 3-axis joint")));
        }
        Ok(j)
    }

    /// The joints, parents before children; joint 0 is the root.
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }

    /// Number of joints (including the root).
    pub fn len(&self) -> usize {
        self.joints.len()
    }

    pub fn is_empty(&self) -> bool {
        self.joints.is_empty()
    }

    /// Index of the joint with this name.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// Index of the joint with this name, or an error naming it.
    pub fn require_joint(&self, name: &str) -> Result<usize, SkeletonError> {
        self.joint_index(name).ok_or_else(|| SkeletonError::UnknownJoint { name: name.to_string() })
    }

    /// The stature (mm) the skeleton's proportions correspond to.
    pub fn stature_mm(&self) -> f64 {
        self.stature_mm
    }

    /// The spine regulariser's joints.
    pub fn spine(&self) -> &SpinePrior {
        &self.spine
    }

    /// Rotational degrees of freedom of the articulated joints (the root's 6 not included).
    pub fn rotational_dof_count(&self) -> usize {
        self.joints.iter().filter(|j| j.parent.is_some()).map(|j| j.dofs.count()).sum()
    }

    /// All pose parameters: [`ROOT_DOF`] + [`Skeleton::rotational_dof_count`].
    pub fn parameter_count(&self) -> usize {
        self.joints.iter().map(|j| j.dofs.count()).sum()
    }

    /// Whether `a` is `b` or one of its ancestors.
    pub fn is_ancestor_or_self(&self, a: usize, b: usize) -> bool {
        let mut j = Some(b);
        while let Some(i) = j {
            if i == a {
                return true;
            }
            if i < a {
                return false; // parents have smaller indices
            }
            j = self.joints[i].parent;
        }
        false
    }

    /// Rest (neutral pose) world positions of all joints, mm.
    pub fn rest_positions(&self) -> Vec<DVec3> {
        let mut positions: Vec<DVec3> = Vec::with_capacity(self.joints.len());
        for joint in &self.joints {
            let base = joint.parent.map_or(DVec3::ZERO, |p| positions[p]);
            positions.push(base + joint.offset);
        }
        positions
    }

    /// Length of the bone from joint j's parent to j, mm (0 for the root).
    pub fn bone_length(&self, j: usize) -> f64 {
        if self.joints[j].parent.is_some() {
            self.joints[j].offset.length()
        } else {
            0.0
        }
    }

    /// The bones between two joints: those walked up from `a` to the common ancestor and those
    /// walked down from it to `b`, each named by its child joint.
    pub fn path(&self, a: usize, b: usize) -> (Vec<usize>, Vec<usize>) {
        let (mut up, mut down) = (Vec::new(), Vec::new());
        let (mut i, mut k) = (a, b);
        while i != k {
            // The deeper index cannot be an ancestor of the other: step it up.
            if i > k {
                up.push(i);
                i = self.joints[i].parent.unwrap_or(0);
            } else {
                down.push(k);
                k = self.joints[k].parent.unwrap_or(0);
            }
        }
        down.reverse();
        (up, down)
    }

    /// The same skeleton (joints, degrees of freedom, limits, spine prior) with new neutral-pose
    /// offsets, e.g. a subject's calibrated proportions; `offsets[j]` replaces joint j's offset.
    /// `None` when the count differs or an offset is not finite.
    pub fn with_offsets(&self, offsets: &[DVec3]) -> Option<Skeleton> {
        if offsets.len() != self.joints.len() || offsets.iter().any(|o| !o.is_finite()) {
            return None;
        }
        let mut skeleton = self.clone();
        for (joint, offset) in skeleton.joints.iter_mut().zip(offsets) {
            joint.offset = *offset;
        }
        Some(skeleton)
    }

    /// Active mask for the paper's initial fit (§3.1.3): the root and the joints marked
    /// `initial_fit`.
    pub fn initial_fit_mask(&self) -> Vec<bool> {
        self.joints.iter().map(|j| j.parent.is_none() || j.initial_fit).collect()
    }

    /// Active mask with every joint active.
    pub fn full_mask(&self) -> Vec<bool> {
        vec![true; self.joints.len()]
    }

    /// Active mask of the joints that move one of `carriers` (the root, and each joint that is a
    /// carrier or one of its ancestors): the joints below every carrier turn nothing a fit sees,
    /// and keep the rotation they start with.
    pub fn carrying_mask(&self, carriers: &[usize]) -> Vec<bool> {
        (0..self.joints.len())
            .map(|j| self.joints[j].parent.is_none() || carriers.iter().any(|&c| self.is_ancestor_or_self(j, c)))
            .collect()
    }

    /// The skeleton scaled to a subject (§3.1.3): each measured segment gets its measured length;
    /// the stature is `stature_mm` if given, else the median of measured length / fraction over the
    /// table's `distance` segments that were measured, else the template's; every table segment not
    /// measured gets fraction * stature; every remaining bone scales with the stature.
    ///
    /// A segment scales the bones on its path (uniformly) that no earlier measurement or table
    /// entry has fixed, so that the straight distance (or height) between its joints in the neutral
    /// pose is the wanted length; measurements come first, in the order given.
    pub fn scaled(&self, table: &Anthropometry, measured: &[SegmentLength], stature_mm: Option<f64>) -> Result<Skeleton, SkeletonError> {
        let mut resolved = Vec::with_capacity(measured.len());
        for m in measured {
            let bad = |problem: String| SkeletonError::Segment { from: m.from.clone(), to: m.to.clone(), problem };
            let a = self.require_joint(&m.from)?;
            let b = self.require_joint(&m.to)?;
            if a == b {
                return Err(bad("both ends are the same joint".into()));
            }
            if !(m.length_mm.is_finite() && m.length_mm > 0.0) {
                return Err(bad(format!("measured length must be positive, got {} mm", m.length_mm)));
            }
            resolved.push((a, b, m.length_mm));
        }
        let stature = match stature_mm {
            Some(s) if s.is_finite() && s > 0.0 => s,
            Some(s) => return Err(SkeletonError::BadStature { stature_mm: s }),
            None => {
                let mut estimates: Vec<f64> = resolved
                    .iter()
                    .filter_map(|&(a, b, length)| {
                        table
                            .segments
                            .iter()
                            .find(|s| s.measure == Measure::Distance && (s.joints == [a, b] || s.joints == [b, a]))
                            .map(|s| length / s.fraction)
                    })
                    .collect();
                estimates.sort_by(f64::total_cmp);
                match estimates.len() {
                    0 => self.stature_mm,
                    n if n % 2 == 1 => estimates[n / 2],
                    n => 0.5 * (estimates[n / 2 - 1] + estimates[n / 2]),
                }
            }
        };
        let ratio = stature / self.stature_mm;
        let mut scaled = self.clone();
        let mut fixed = vec![false; self.joints.len()];
        fixed[0] = true;
        scaled.joints[0].offset *= ratio;
        for &(a, b, length) in &resolved {
            scaled.fit_segment(self, &mut fixed, a, b, Measure::Distance, length)?;
        }
        for segment in &table.segments {
            let [a, b] = segment.joints;
            scaled.fit_segment(self, &mut fixed, a, b, segment.measure, segment.fraction * stature)?;
        }
        for (joint, is_fixed) in scaled.joints.iter_mut().zip(&fixed) {
            if !is_fixed {
                joint.offset *= ratio;
            }
        }
        scaled.stature_mm = stature;
        Ok(scaled)
    }

    /// Scale the free bones between `a` and `b` so the segment has `length`; mark them fixed.
    fn fit_segment(
        &mut self,
        template: &Skeleton,
        fixed: &mut [bool],
        a: usize,
        b: usize,
        measure: Measure,
        length: f64,
    ) -> Result<(), SkeletonError> {
        let (up, down) = self.path(a, b);
        let (mut fixed_part, mut free_part) = (DVec3::ZERO, DVec3::ZERO);
        let bones = up.iter().map(|&j| (j, -1.0)).chain(down.iter().map(|&j| (j, 1.0)));
        for (j, sign) in bones.clone() {
            if fixed[j] {
                fixed_part += sign * self.joints[j].offset;
            } else {
                free_part += sign * template.joints[j].offset;
            }
        }
        let free: Vec<usize> = bones.map(|(j, _)| j).filter(|&j| !fixed[j]).collect();
        if free.is_empty() || free_part.length() < 1e-9 {
            return Ok(()); // nothing left to scale: earlier segments fixed this one
        }
        let unreachable = |detail: String| SkeletonError::Segment {
            from: self.joints[a].name.clone(),
            to: self.joints[b].name.clone(),
            problem: format!("cannot be made {length:.1} mm long: {detail}"),
        };
        let scale = match measure {
            Measure::Distance => {
                // |A + s B| = L  =>  |B|² s² + 2 A·B s + |A|² - L² = 0; take the larger root.
                let (bb, ab, aa) = (free_part.length_squared(), fixed_part.dot(free_part), fixed_part.length_squared());
                let disc = ab * ab - bb * (aa - length * length);
                if disc < 0.0 {
                    return Err(unreachable(format!("the bones fixed by earlier segments span {:.1} mm", aa.sqrt())));
                }
                (-ab + disc.sqrt()) / bb
            }
            Measure::Height => {
                let total_z = fixed_part.z + free_part.z;
                if free_part.z.abs() < 1e-9 {
                    return Err(unreachable("its free bones are horizontal".into()));
                }
                (length * total_z.signum() - fixed_part.z) / free_part.z
            }
        };
        if !(scale.is_finite() && scale > 0.0) {
            return Err(unreachable(format!("it would need a scale factor of {scale:.3}")));
        }
        for j in free {
            self.joints[j].offset = template.joints[j].offset * scale;
            fixed[j] = true;
        }
        Ok(())
    }

    /// Parse a rigid marker placement file (see `assets/skeleton/vicon41_offsets.toml`).
    pub fn parse_rigid_markers(&self, path: &Path, text: &str) -> Result<Vec<RigidMarker>, SkeletonError> {
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct RawFile {
            markers: Vec<Spanned<RawMarker>>,
        }
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct RawMarker {
            name: String,
            joint: String,
            offset: [f64; 3],
        }
        let raw: RawFile = parse_toml(path, text)?;
        let mut markers: Vec<RigidMarker> = Vec::with_capacity(raw.markers.len());
        for (index, spanned) in raw.markers.iter().enumerate() {
            let rm = spanned.get_ref();
            let at =
                Location { path, line: Some(line_of(text, spanned.span().start)), item: format!("marker {} `{}`", index + 1, rm.name) };
            if rm.name.trim().is_empty() {
                return Err(at.error("name", "empty marker name"));
            }
            if markers.iter().any(|m| m.name == rm.name) {
                return Err(at.error("name", "a marker of this name is defined twice"));
            }
            let joint = self.joint_index(&rm.joint).ok_or_else(|| at.error("joint", format!("unknown joint `{}`", rm.joint)))?;
            if rm.offset.iter().any(|v| !v.is_finite()) {
                return Err(at.error("offset", "must be 3 finite numbers (mm)"));
            }
            markers.push(RigidMarker { name: rm.name.clone(), joint, offset_in_segment: DVec3::from_array(rm.offset) });
        }
        Ok(markers)
    }

    /// The embedded Vicon 41-marker placement on this skeleton's joints.
    pub fn default_rigid_markers(&self) -> Result<Vec<RigidMarker>, SkeletonError> {
        self.parse_rigid_markers(Path::new(DEFAULT_RIGID_MARKERS_PATH), DEFAULT_RIGID_MARKERS_TOML)
    }
}

/// The template's rigid markers moved onto `subject` (same joints). Segment by segment: on a joint
/// with one child the marker's component along the bone is stretched with the bone (a knee marker
/// stays at the knee) and its distance from the bone's axis is kept (skin and marker base do not
/// scale with bone length); on a joint with several children (pelvis, thorax) the offset scales
/// with the stature; on a joint with none (head, hand, toes) with the joint's own bone.
/// `template` and `subject` must have the same joints in the same order.
pub fn subject_markers(template: &Skeleton, subject: &Skeleton, markers: &[RigidMarker]) -> Vec<RigidMarker> {
    let joints = template.joints();
    let stature_ratio = subject.stature_mm() / template.stature_mm();
    let bone_ratio = |j: usize| {
        let t = template.bone_length(j);
        if t > 1e-9 && j < subject.len() {
            subject.bone_length(j) / t
        } else {
            stature_ratio
        }
    };
    markers
        .iter()
        .map(|m| {
            let children: Vec<usize> = (0..joints.len()).filter(|&c| joints[c].parent == Some(m.joint)).collect();
            let o = m.offset_in_segment;
            let offset = match children.as_slice() {
                [c] if joints[*c].offset.length() > 1e-9 => {
                    let along = joints[*c].offset.normalize();
                    o + along * (o.dot(along) * (bone_ratio(*c) - 1.0))
                }
                [] => o * bone_ratio(m.joint),
                _ => o * stature_ratio,
            };
            RigidMarker { name: m.name.clone(), joint: m.joint, offset_in_segment: offset }
        })
        .collect()
}

fn parse_dofs(rj: &RawJoint, at: &Location) -> Result<Dofs, SkeletonError> {
    let n = rj.axes.len();
    if !(1..=3).contains(&n) {
        return Err(at.error("axes", format!("must list 1, 2 or 3 of \"x\", \"y\", \"z\", got {n}")));
    }
    let mut axes = [DVec3::ZERO; 3];
    for (k, name) in rj.axes.iter().enumerate() {
        axes[k] = parse_axis(name).ok_or_else(|| at.error("axes", format!("`{name}` is not one of \"x\", \"y\", \"z\"")))?;
        if axes[..k].contains(&axes[k]) {
            return Err(at.error("axes", format!("axis `{name}` is listed twice")));
        }
    }
    if rj.limits_deg.len() != n {
        return Err(at.error("limits_deg", format!("needs one [min, max] per axis: {n}, got {}", rj.limits_deg.len())));
    }
    let mut limits = [[0.0; 2]; 3];
    for (k, [lo, hi]) in rj.limits_deg.iter().enumerate() {
        if !(lo.is_finite() && hi.is_finite() && lo <= hi && *lo >= -180.0 && *hi <= 180.0) {
            return Err(at.error("limits_deg", format!("axis {}: [{lo}, {hi}] is not a range within [-180, 180]", k + 1)));
        }
        limits[k] = [lo.to_radians(), hi.to_radians()];
    }
    if rj.limit_reference_deg.is_some() && n != 3 {
        return Err(at.error("limit_reference_deg", "only 3-axis joints have a limit reference"));
    }
    let reference = match rj.limit_reference_deg {
        Some(v) if v.iter().all(|x| x.is_finite()) => exp_rotation(DVec3::from_array(v) * (std::f64::consts::PI / 180.0)),
        Some(_) => return Err(at.error("limit_reference_deg", "must be 3 finite numbers (a rotation vector in degrees)")),
        None => DQuat::IDENTITY,
    };
    let dofs = match n {
        1 => Dofs::Hinge { axis: axes[0], limits_rad: limits[0] },
        2 => Dofs::Universal { axes: [axes[0], axes[1]], limits_rad: [limits[0], limits[1]] },
        _ => Dofs::Ball { axes, limits_rad: limits, reference },
    };
    // The neutral pose must be feasible: the limits are checked where the template starts.
    if dofs.limit_violation_rad(DQuat::IDENTITY) > 1e-9 {
        let c = dofs.coordinates(DQuat::IDENTITY).map(f64::to_degrees);
        return Err(at.error("limits_deg", format!("the neutral pose (coordinates {:.1?} deg) is outside the limits", &c[..n])));
    }
    Ok(dofs)
}

// ---------------------------------------------------------------------------------------------
// Anthropometry

/// How an anthropometric segment is measured in the neutral pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Measure {
    /// Straight-line distance between the two joints.
    Distance,
    /// Vertical separation of the two joints.
    Height,
}

/// One entry of the anthropometric table.
#[derive(Debug, Clone, PartialEq)]
pub struct AnthropometricSegment {
    pub name: String,
    /// The two template joints whose path of bones forms the segment.
    pub joints: [usize; 2],
    /// Length as a fraction of stature.
    pub fraction: f64,
    pub measure: Measure,
}

/// Segment lengths as fractions of stature, bound to a skeleton's joints.
#[derive(Debug, Clone, PartialEq)]
pub struct Anthropometry {
    /// The published source of the fractions.
    pub source: String,
    pub segments: Vec<AnthropometricSegment>,
}

impl Anthropometry {
    /// The embedded default table (`assets/skeleton/anthropometry.toml`) bound to `skeleton`.
    pub fn default_table(skeleton: &Skeleton) -> Result<Self, SkeletonError> {
        Self::parse(Path::new(DEFAULT_ANTHROPOMETRY_PATH), DEFAULT_ANTHROPOMETRY_TOML, skeleton)
    }

    /// Load a table file bound to `skeleton`.
    pub fn load(path: &Path, skeleton: &Skeleton) -> Result<Self, SkeletonError> {
        Self::parse(path, &read_text(path)?, skeleton)
    }

    /// Parse and validate a table; its joint names must exist in `skeleton`.
    pub fn parse(path: &Path, text: &str, skeleton: &Skeleton) -> Result<Self, SkeletonError> {
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct RawTable {
            source: String,
            segment: Vec<Spanned<RawSegment>>,
        }
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct RawSegment {
            name: String,
            joints: [String; 2],
            fraction: f64,
            #[serde(default = "default_measure")]
            measure: Measure,
        }
        fn default_measure() -> Measure {
            Measure::Distance
        }
        let raw: RawTable = parse_toml(path, text)?;
        if raw.source.trim().is_empty() {
            return Err(Location { path, line: None, item: "table".into() }.error("source", "must cite the published source"));
        }
        let mut segments = Vec::with_capacity(raw.segment.len());
        for (index, spanned) in raw.segment.iter().enumerate() {
            let rs = spanned.get_ref();
            let at =
                Location { path, line: Some(line_of(text, spanned.span().start)), item: format!("segment {} `{}`", index + 1, rs.name) };
            let mut joints = [0usize; 2];
            for (slot, name) in joints.iter_mut().zip(&rs.joints) {
                *slot = skeleton.joint_index(name).ok_or_else(|| at.error("joints", format!("unknown joint `{name}`")))?;
            }
            if joints[0] == joints[1] {
                return Err(at.error("joints", "the two joints must differ"));
            }
            if !(rs.fraction.is_finite() && rs.fraction > 0.0 && rs.fraction < 1.0) {
                return Err(at.error("fraction", format!("must be a fraction of stature in (0, 1), got {}", rs.fraction)));
            }
            segments.push(AnthropometricSegment { name: rs.name.clone(), joints, fraction: rs.fraction, measure: rs.measure });
        }
        Ok(Self { source: raw.source, segments })
    }
}

/// A measured distance between two joints (e.g. the median distance between located key joints,
/// §3.1.3).
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentLength {
    pub from: String,
    pub to: String,
    pub length_mm: f64,
}

/// A marker rigidly attached to the segment a joint turns (§4.3.5).
#[derive(Debug, Clone, PartialEq)]
pub struct RigidMarker {
    pub name: String,
    /// The joint whose segment carries the marker.
    pub joint: usize,
    /// The marker's position in that joint's frame (the translation of `segment_from_marker`), mm.
    pub offset_in_segment: DVec3,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::labels::LABEL_JOINT_NAMES;

    fn template() -> Skeleton {
        Skeleton::default_template().expect("embedded template parses")
    }

    #[test]
    fn template_has_the_papers_dof_count_and_the_contract_joints() {
        let s = template();
        assert_eq!(s.len(), 34, "humanoid_root + 33 articulated joints");
        assert_eq!(s.rotational_dof_count(), 69);
        assert_eq!(s.parameter_count(), 69 + 6);
        for name in LABEL_JOINT_NAMES {
            assert!(s.joint_index(name).is_some(), "template lacks `{name}`");
        }
        let active: Vec<&str> = s.joints().iter().filter(|j| j.initial_fit).map(|j| j.name.as_str()).collect();
        assert_eq!(active.len(), 10, "{active:?}");
        let counts = |n: usize| s.joints().iter().filter(|j| j.parent.is_some() && j.dofs.count() == n).count();
        assert_eq!((counts(1), counts(2), counts(3)), (12, 6, 15));
    }

    #[test]
    fn template_matches_the_anthropometric_table_at_its_stature() {
        let s = template();
        let table = Anthropometry::default_table(&s).unwrap();
        assert_eq!(table.segments.len(), 12);
        let rest = s.rest_positions();
        for seg in &table.segments {
            let d = rest[seg.joints[1]] - rest[seg.joints[0]];
            let length = match seg.measure {
                Measure::Distance => d.length(),
                Measure::Height => d.z.abs(),
            };
            assert!((length - seg.fraction * 1750.0).abs() < 0.01, "{}: {length} mm", seg.name);
        }
        // Winter's heights: hip joints 0.530 H, shoulders 0.818 H, ankles 0.039 H.
        let z = |n: &str| rest[s.joint_index(n).unwrap()].z;
        assert!((z("l_hip") - 927.5).abs() < 1e-9 && (z("r_shoulder") - 1431.5).abs() < 1e-9);
        assert!((z("l_talocrural") - 68.25).abs() < 1e-9);
    }

    #[test]
    fn coordinates_round_trip_and_clamp_for_every_joint_kind() {
        let s = template();
        for joint in s.joints().iter().skip(1) {
            let limits = joint.dofs.limits_rad();
            let mut c = [0.0; 3];
            for (k, [lo, hi]) in limits.iter().enumerate() {
                c[k] = lo + (hi - lo) * (0.2 + 0.25 * k as f64);
            }
            let q = joint.dofs.from_coordinates(c);
            let back = joint.dofs.coordinates(q);
            for k in 0..limits.len() {
                assert!((back[k] - c[k]).abs() < 1e-12, "{}: {back:?} vs {c:?}", joint.name);
            }
            assert_eq!(joint.dofs.limit_violation_rad(q), 0.0);
            // 20° beyond the upper limit on the first axis is clamped back onto it.
            c[0] = limits[0][1] + 20f64.to_radians();
            let outside = joint.dofs.from_coordinates(c);
            assert!((joint.dofs.limit_violation_rad(outside) - 20f64.to_radians()).abs() < 1e-9, "{}", joint.name);
            let clamped = joint.dofs.clamp(outside);
            assert!(joint.dofs.limit_violation_rad(clamped) < 1e-12);
            assert!((joint.dofs.coordinates(clamped)[0] - limits[0][1]).abs() < 1e-12, "{}", joint.name);
        }
    }

    #[test]
    fn shoulder_limits_are_regular_where_euler_angles_lock() {
        // Arm abducted 90° then turned about its own axis: the XYZ Euler singularity. The swing-twist
        // coordinates relative to the abducted reference read the twist directly.
        let s = template();
        let dofs = &s.joints()[s.joint_index("l_shoulder").unwrap()].dofs;
        for twist_deg in [-60.0f64, -10.0, 0.0, 45.0, 80.0] {
            let q = DQuat::from_rotation_y(90f64.to_radians()) * DQuat::from_rotation_z(twist_deg.to_radians());
            let c = dofs.coordinates(q);
            assert!(c[0].abs() < 1e-12 && c[1].abs() < 1e-12, "{c:?}");
            assert!((c[2].to_degrees() - twist_deg).abs() < 1e-9);
        }
        // Hanging at the side is s2 = -90° for the left arm.
        let c = dofs.coordinates(DQuat::IDENTITY);
        assert!((c[1].to_degrees() + 90.0).abs() < 1e-9 && c[0].abs() < 1e-12 && c[2].abs() < 1e-12);
    }

    #[test]
    fn universal_increment_stays_on_the_two_axes() {
        let s = template();
        let dofs = &s.joints()[s.joint_index("l_elbow").unwrap()].dofs;
        let mut q = DQuat::IDENTITY;
        for i in 0..200 {
            let t = i as f64 * 0.1;
            q = dofs.increment(q, &[0.03 * t.cos(), 0.04 * (1.3 * t).sin()]);
        }
        let c = dofs.coordinates(q);
        let rebuilt = dofs.from_coordinates(c);
        assert!(rotation_angle(rebuilt.conjugate() * q) < 1e-12, "a third rotation crept in");
    }

    #[test]
    fn scaling_to_measured_limbs_fills_the_rest_from_the_table() {
        let s = template();
        let table = Anthropometry::default_table(&s).unwrap();
        // A subject 10 % taller than the template, with a long left forearm.
        let measured = vec![
            SegmentLength { from: "l_hip".into(), to: "l_knee".into(), length_mm: 0.245 * 1925.0 },
            SegmentLength { from: "r_hip".into(), to: "r_knee".into(), length_mm: 0.245 * 1925.0 },
            SegmentLength { from: "l_knee".into(), to: "l_talocrural".into(), length_mm: 0.246 * 1925.0 },
            SegmentLength { from: "l_elbow".into(), to: "l_radiocarpal".into(), length_mm: 300.0 },
            SegmentLength { from: "l_hip".into(), to: "r_hip".into(), length_mm: 320.0 },
        ];
        let scaled = s.scaled(&table, &measured, None).unwrap();
        assert!((scaled.stature_mm() - 1925.0).abs() < 1e-9, "median of the limb estimates: {}", scaled.stature_mm());
        let rest = scaled.rest_positions();
        let dist = |a: &str, b: &str| (rest[s.joint_index(a).unwrap()] - rest[s.joint_index(b).unwrap()]).length();
        assert!((dist("l_elbow", "l_radiocarpal") - 300.0).abs() < 1e-9);
        assert!((dist("l_hip", "r_hip") - 320.0).abs() < 1e-9);
        // Not measured: from the table at the estimated stature.
        assert!((dist("r_elbow", "r_radiocarpal") - 0.146 * 1925.0).abs() < 1e-9);
        assert!((dist("l_shoulder", "r_shoulder") - 0.259 * 1925.0).abs() < 1e-9);
        let height = |a: &str, b: &str| (rest[s.joint_index(a).unwrap()] - rest[s.joint_index(b).unwrap()]).z.abs();
        assert!((height("l_hip", "l_shoulder") - 0.288 * 1925.0).abs() < 1e-9);
        // In no entry: scaled with the stature.
        let foot = s.joint_index("l_metatarsal").unwrap();
        assert!((scaled.bone_length(foot) - s.bone_length(foot) * 1.1).abs() < 1e-9);
        // An impossible measurement is an error naming the segment.
        let bad = [SegmentLength { from: "l_hip".into(), to: "l_hip".into(), length_mm: 3.0 }];
        assert!(s.scaled(&table, &bad, None).unwrap_err().to_string().starts_with("segment l_hip-l_hip:"));
    }

    #[test]
    fn template_errors_name_file_line_joint_and_field() {
        let good = "stature_mm = 1750\n[[joint]]\nname = \"root\"\noffset = [0, 0, 900]\n";
        assert_eq!(Skeleton::parse(Path::new("t.toml"), good).unwrap().len(), 1);
        let cases = [
            (
                "[[joint]]\nname = \"knee\"\nparent = \"root\"\noffset = [0, 0, -400]\naxes = [\"x\"]\nlimits_deg = [[10, 20]]\n",
                "t.toml:6: joint 2 `knee`: field `limits_deg`: the neutral pose",
            ),
            (
                "[[joint]]\nname = \"knee\"\nparent = \"hip\"\noffset = [0, 0, -400]\naxes = [\"x\"]\nlimits_deg = [[-10, 20]]\n",
                "t.toml:6: joint 2 `knee`: field `parent`: `hip` is not a joint defined before this one",
            ),
            (
                "[[joint]]\nname = \"knee\"\nparent = \"root\"\noffset = [0, 0, -400]\naxes = [\"w\"]\nlimits_deg = [[-10, 20]]\n",
                "t.toml:6: joint 2 `knee`: field `axes`: `w` is not one of",
            ),
            (
                "[[joint]]\nname = \"knee\"\nparent = \"root\"\noffset = [0, 0, -400]\naxes = [\"x\", \"y\"]\nlimits_deg = [[-10, 20]]\n",
                "t.toml:6: joint 2 `knee`: field `limits_deg`: needs one [min, max] per axis",
            ),
            ("[[joint]]\nname = \"knee\"\nparent = \"root\"\nofset = [0, 0, -400]\n", "t.toml:9: unknown field `ofset`"),
        ];
        for (extra, expected) in cases {
            let e = Skeleton::parse(Path::new("t.toml"), &format!("{good}\n{extra}")).unwrap_err().to_string();
            assert!(e.starts_with(expected), "{e}\nexpected: {expected}");
        }
        let e = Skeleton::parse(Path::new("t.toml"), &format!("{good}[spine]\nchains = [[\"root\"]]\n")).unwrap_err();
        assert_eq!(e.to_string(), "t.toml: [spine]: field `chains`: `root` must be a 3-axis joint");
    }

    #[test]
    fn rigid_markers_parse_and_report_unknown_joints() {
        let s = template();
        let markers = s.default_rigid_markers().unwrap();
        assert_eq!(markers.len(), 41);
        let e = s.parse_rigid_markers(Path::new("m.toml"), "markers = [\n{ name = \"A\", joint = \"tail\", offset = [0, 0, 0] },\n]\n");
        assert_eq!(e.unwrap_err().to_string(), "m.toml:2: marker 1 `A`: field `joint`: unknown joint `tail`");
    }

    #[test]
    fn carrying_mask_keeps_the_chains_to_the_carriers() {
        let s = template();
        let j = |n: &str| s.joint_index(n).unwrap();
        let mask = s.carrying_mask(&[j("l_talocrural"), j("skullbase")]);
        for on in ["humanoid_root", "l_hip", "l_knee", "l_talocrural", "vt1", "vc2", "skullbase"] {
            assert!(mask[j(on)], "{on} moves a carrier");
        }
        for off in ["l_subtalar", "l_metatarsal", "r_hip", "r_talocrural", "l_shoulder", "l_radiocarpal"] {
            assert!(!mask[j(off)], "{off} moves no carrier");
        }
    }
}
