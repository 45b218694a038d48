//! BVH (Biovision Hierarchy) export of a skeleton animation: `motion.bvh` of take-format.md's
//! outputs (Herda et al. 2000, Figure 1(b): the skeleton's motion is the method's end product).
//!
//! In: a [`Skeleton`] and one [`Pose`] per frame in skelcap's world (Z up, mm), the frame rate
//! and the file's unit ([`BvhUnits`]: m, cm or mm; cm by default, as CMU's BVH). Out: the text of
//! a BVH file, Y up.
//!
//! What is written:
//! - `HIERARCHY`: the joints depth first from the root, each `JOINT` named by its H-Anim name with
//!   `OFFSET` = its rest offset from its parent, in the file's unit and axes. The root
//!   (`humanoid_root`) has `OFFSET 0 0 0` and 6 channels `Xposition Yposition Zposition Zrotation
//!   Xrotation Yrotation`, its position channels being its world position (absolute, not added to
//!   the offset: its `Yposition` is its height above the floor); every other joint has the 3 channels `Zrotation Xrotation Yrotation`, whatever
//!   its number of degrees of freedom (the unused ones stay 0 up to rounding). A joint without
//!   children ends in an `End Site` along its own bone, [`BvhConfig::end_site_fraction_of_stature`]
//!   of the stature long (a nominal head top, hand or toe tip, for display only).
//! - `MOTION`: `Frames`, `Frame Time` (1 / frame rate, s) and one line per frame with the channels
//!   in hierarchy order; angles in degrees.
//!
//! Rotation convention (the usual BVH reading): channels `Zrotation Xrotation Yrotation` with
//! values (a, b, c) mean the local rotation `Rz(a) Rx(b) Ry(c)` (intrinsic, applied in the listed
//! order), mapping the joint's frame into its parent's, the same `parent_from_joint` rotation a
//! [`Pose`] stores; a joint's world position is its parent's plus the parent's world rotation
//! applied to its `OFFSET`. Our rest pose has every frame aligned with the world, so these are
//! exactly [`crate::skeleton::kinematics::forward_kinematics`]'s positions. Quaternions are
//! converted exactly ([`euler_zxy_deg`]); at the order's singularity (`Xrotation` = ±90°) the
//! split between the two other angles is arbitrary and `Yrotation` is set to 0.
//!
//! Axes: **Y up**, as BVH readers assume. The whole animation is turned by [`bvh_from_world`],
//! −90° about X: world (x, y, z) is written (x, z, −y), so up (Z) becomes Y, the take's forward
//! (+Y) becomes −Z and its right (+X) stays +X (Blender's BVH import default: up Y, forward −Z).
//! Offsets and root positions are turned by it; every local rotation q becomes `C q C⁻¹`
//! ([`rotation_in_bvh`]), so the rest frames stay aligned with the (new) world and the file's
//! forward kinematics are skelcap's turned by C and scaled to the unit.

use std::fmt::Write as _;
use std::path::Path;

use glam::{DMat3, DQuat, DVec3};

use crate::io::output_dir::{write_atomically, OutputError};
use crate::io::take::Units;
use crate::skeleton::{Pose, Skeleton};

/// The length unit of a BVH file (`--bvh-units m|cm|mm`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum BvhUnits {
    #[serde(rename = "m")]
    Metres,
    /// The default: CMU's motion capture library writes its BVH files in centimetres.
    #[default]
    #[serde(rename = "cm")]
    Centimetres,
    #[serde(rename = "mm")]
    Millimetres,
}

/// A `--bvh-units` value that is not `m`, `cm` or `mm`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("`{0}` is not a BVH unit (m, cm or mm)")]
pub struct UnknownBvhUnits(pub String);

impl BvhUnits {
    /// The unit named `m`, `cm` or `mm`.
    pub fn parse(text: &str) -> Result<Self, UnknownBvhUnits> {
        match text {
            "m" => Ok(Self::Metres),
            "cm" => Ok(Self::Centimetres),
            "mm" => Ok(Self::Millimetres),
            _ => Err(UnknownBvhUnits(text.to_string())),
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Self::Metres => "m",
            Self::Centimetres => "cm",
            Self::Millimetres => "mm",
        }
    }

    /// Millimetres per unit.
    pub fn mm_per_unit(self) -> f64 {
        match self {
            Self::Metres => 1000.0,
            Self::Centimetres => 10.0,
            Self::Millimetres => 1.0,
        }
    }

    /// Decimals of a length: a micrometre in every unit.
    fn decimals(self) -> usize {
        match self {
            Self::Metres => 6,
            Self::Centimetres => 4,
            Self::Millimetres => 3,
        }
    }
}

impl From<Units> for BvhUnits {
    fn from(units: Units) -> Self {
        match units {
            Units::Millimetres => Self::Millimetres,
            Units::Metres => Self::Metres,
        }
    }
}

impl std::str::FromStr for BvhUnits {
    type Err = UnknownBvhUnits;
    fn from_str(text: &str) -> Result<Self, Self::Err> {
        Self::parse(text)
    }
}

/// `bvh_from_world`: the rotation from skelcap's Z-up world to the BVH's Y-up axes, −90° about X.
pub fn bvh_from_world() -> DQuat {
    DQuat::from_rotation_x(-std::f64::consts::FRAC_PI_2)
}

/// A world vector in the BVH's axes: [`bvh_from_world`] applied exactly, (x, y, z) → (x, z, −y).
pub fn vector_in_bvh(v: DVec3) -> DVec3 {
    DVec3::new(v.x, v.z, -v.y)
}

/// A local rotation in the BVH's axes, `C q C⁻¹` with C = [`bvh_from_world`], computed exactly:
/// the rotation's axis turned by C, its angle kept.
pub fn rotation_in_bvh(q: DQuat) -> DQuat {
    let axis = vector_in_bvh(DVec3::new(q.x, q.y, q.z));
    DQuat::from_xyzw(axis.x, axis.y, axis.z, q.w)
}

/// Settings of the BVH writer.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BvhConfig {
    /// Length of the `End Site` of a joint without children, as a fraction of the stature.
    /// Default 0.05 (88 mm for 1.75 m: about half a hand, the top of the head above the chin is
    /// 0.13 in Winter's table); display only.
    pub end_site_fraction_of_stature: f64,
    /// Decimals of angles, degrees. Default 6 (1e-6° moves a point 2 m away by 0.03 µm).
    pub angle_decimals: usize,
}

impl Default for BvhConfig {
    fn default() -> Self {
        Self { end_site_fraction_of_stature: 0.05, angle_decimals: 6 }
    }
}

/// Errors of the BVH writer.
#[derive(Debug, thiserror::Error)]
pub enum BvhError {
    #[error("BVH: frame {frame}: the pose has {found} joint rotations, the skeleton has {expected} joints")]
    PoseMismatch { frame: usize, expected: usize, found: usize },
    #[error("BVH: frame rate {0} is not a positive number of Hz")]
    FrameRate(f64),
    #[error("BVH: frame {frame}: joint `{joint}` has a non-finite rotation or position")]
    NonFinite { frame: usize, joint: String },
    #[error(transparent)]
    Output(#[from] OutputError),
}

/// Euler angles (degrees) `[z, x, y]` with `q = Rz(z) Rx(x) Ry(y)`: the values of the channels
/// `Zrotation Xrotation Yrotation`.
pub fn euler_zxy_deg(q: DQuat) -> [f64; 3] {
    let m = DMat3::from_quat(q.normalize());
    // Element (row r, column c) is m.col(c)[r]. With R = Rz(a) Rx(b) Ry(c):
    // R21 = sin b, R01 = -sin a cos b, R11 = cos a cos b, R20 = -cos b sin c, R22 = cos b cos c.
    let (r01, r11, r21) = (m.y_axis.x, m.y_axis.y, m.y_axis.z);
    let cos_b = (r01 * r01 + r11 * r11).sqrt();
    let b = r21.atan2(cos_b);
    let (a, c) = if cos_b > 1e-10 {
        ((-r01).atan2(r11), (-m.x_axis.z).atan2(m.z_axis.z))
    } else {
        // Gimbal lock: only a ± c is defined; R10 = sin(a ± c), R00 = cos(a ± c) with c = 0.
        (m.x_axis.y.atan2(m.x_axis.x), 0.0)
    };
    // `+ 0.0` turns -0 into 0, so a rest pose prints as zeros.
    [a.to_degrees() + 0.0, b.to_degrees() + 0.0, c.to_degrees() + 0.0]
}

/// The rotation `Rz(z) Rx(x) Ry(y)` of channel values `[z, x, y]` in degrees.
pub fn from_euler_zxy_deg(angles: [f64; 3]) -> DQuat {
    let [z, x, y] = angles.map(f64::to_radians);
    DQuat::from_rotation_z(z) * DQuat::from_rotation_x(x) * DQuat::from_rotation_y(y)
}

/// Joints depth first from the root, and each joint's children.
fn depth_first(skeleton: &Skeleton) -> (Vec<usize>, Vec<Vec<usize>>) {
    let n = skeleton.len();
    let mut children = vec![Vec::new(); n];
    for (j, joint) in skeleton.joints().iter().enumerate() {
        if let Some(p) = joint.parent {
            children[p].push(j);
        }
    }
    let mut order = Vec::with_capacity(n);
    let mut stack: Vec<usize> = (0..n).filter(|&j| skeleton.joints()[j].parent.is_none()).rev().collect();
    while let Some(j) = stack.pop() {
        order.push(j);
        stack.extend(children[j].iter().rev());
    }
    (order, children)
}

/// The BVH text of `poses` on `skeleton` (see the module doc).
pub fn to_bvh(skeleton: &Skeleton, poses: &[Pose], frame_rate: f64, units: BvhUnits, config: &BvhConfig) -> Result<String, BvhError> {
    let (mut s, motion) = bvh_header(skeleton, poses.len(), frame_rate, units, config)?;
    // Every pose is checked before any is written, so the first bad frame is the one named.
    for (frame, pose) in poses.iter().enumerate() {
        motion.check(frame, pose)?;
    }
    s.reserve(poses.len() * skeleton.len() * 3 * 12);
    for pose in poses {
        motion.push_frame_unchecked(&mut s, pose);
    }
    Ok(s)
}

/// How [`BvhMotion::push_frame`] writes a frame's line of the MOTION section.
#[derive(Debug, Clone)]
pub struct BvhMotion<'s> {
    skeleton: &'s Skeleton,
    /// The joints in the file's (depth-first) order.
    order: Vec<usize>,
    mm: f64,
    decimals: usize,
    angle_decimals: usize,
}

/// The BVH text up to the MOTION section's `Frame Time` line for `frames` frames of `skeleton`,
/// and how to write each frame's line: [`to_bvh`] writes the header and then every pose; a
/// streamed run writes the header, then each pose as it comes.
pub fn bvh_header<'s>(
    skeleton: &'s Skeleton,
    frames: usize,
    frame_rate: f64,
    units: BvhUnits,
    config: &BvhConfig,
) -> Result<(String, BvhMotion<'s>), BvhError> {
    if !(frame_rate.is_finite() && frame_rate > 0.0) {
        return Err(BvhError::FrameRate(frame_rate));
    }
    let n = skeleton.len();
    let mm = units.mm_per_unit();
    let decimals = units.decimals();
    let (order, children) = depth_first(skeleton);
    let joints = skeleton.joints();
    let mut s = String::with_capacity(4096);
    s.push_str("HIERARCHY\n");
    // Depth of each joint, for the indentation and the closing braces.
    let mut depth = vec![0usize; n];
    for &j in &order {
        depth[j] = joints[j].parent.map_or(0, |p| depth[p] + 1);
    }
    let vector = |v: DVec3| bvh_vector(v, mm, decimals);
    for (i, &j) in order.iter().enumerate() {
        let joint = &joints[j];
        let indent = "  ".repeat(depth[j]);
        if joint.parent.is_none() {
            let _ = writeln!(s, "{indent}ROOT {}\n{indent}{{", joint.name);
            let _ = writeln!(s, "{indent}  OFFSET {}", vector(DVec3::ZERO));
            let _ = writeln!(s, "{indent}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation");
        } else {
            let _ = writeln!(s, "{indent}JOINT {}\n{indent}{{", joint.name);
            let _ = writeln!(s, "{indent}  OFFSET {}", vector(joint.offset));
            let _ = writeln!(s, "{indent}  CHANNELS 3 Zrotation Xrotation Yrotation");
        }
        if children[j].is_empty() {
            let along = if joint.parent.is_some() && joint.offset.length() > 1e-9 { joint.offset.normalize() } else { DVec3::Z };
            let end = along * config.end_site_fraction_of_stature * skeleton.stature_mm();
            let _ = writeln!(s, "{indent}  End Site\n{indent}  {{\n{indent}    OFFSET {}\n{indent}  }}", vector(end));
        }
        // Close this joint and every ancestor whose subtree ends here.
        let next_depth = order.get(i + 1).map_or(0, |&k| depth[k]);
        for d in (next_depth..=depth[j]).rev() {
            let _ = writeln!(s, "{}}}", "  ".repeat(d));
        }
    }
    let _ = writeln!(s, "MOTION\nFrames: {}\nFrame Time: {:.8}", frames, 1.0 / frame_rate);
    Ok((s, BvhMotion { skeleton, order, mm, decimals, angle_decimals: config.angle_decimals }))
}

/// A world vector (mm) in the file's axes and unit; `+ 0.0` turns -0 into 0.
fn bvh_vector(v: DVec3, mm: f64, decimals: usize) -> String {
    let v = vector_in_bvh(v) / mm + DVec3::ZERO;
    format!("{:.*} {:.*} {:.*}", decimals, v.x, decimals, v.y, decimals, v.z)
}

impl BvhMotion<'_> {
    /// `Ok` when `pose`, frame `frame` (0-based), can be written: one rotation per joint, all
    /// finite.
    pub fn check(&self, frame: usize, pose: &Pose) -> Result<(), BvhError> {
        let (skeleton, n) = (self.skeleton, self.skeleton.len());
        if pose.rotations.len() != n {
            return Err(BvhError::PoseMismatch { frame, expected: n, found: pose.rotations.len() });
        }
        if !pose.root_translation.is_finite() {
            return Err(BvhError::NonFinite { frame, joint: skeleton.joints()[0].name.clone() });
        }
        if let Some(j) = pose.rotations.iter().position(|q| !q.is_finite()) {
            return Err(BvhError::NonFinite { frame, joint: skeleton.joints()[j].name.clone() });
        }
        Ok(())
    }

    /// Check `pose`, frame `frame` (0-based), and append its line to `s`.
    pub fn push_frame(&self, s: &mut String, frame: usize, pose: &Pose) -> Result<(), BvhError> {
        self.check(frame, pose)?;
        self.push_frame_unchecked(s, pose);
        Ok(())
    }

    fn push_frame_unchecked(&self, s: &mut String, pose: &Pose) {
        let joints = self.skeleton.joints();
        let ad = self.angle_decimals;
        let mut first = true;
        for &j in &self.order {
            if joints[j].parent.is_none() {
                s.push_str(&bvh_vector(pose.root_translation, self.mm, self.decimals));
                first = false;
            }
            let [z, x, y] = euler_zxy_deg(rotation_in_bvh(pose.rotations[j]));
            if !first {
                s.push(' ');
            }
            let _ = write!(s, "{z:.ad$} {x:.ad$} {y:.ad$}");
            first = false;
        }
        s.push('\n');
    }
}

/// Write `poses` as a BVH file at `path` (atomically: a reader never sees half a file).
pub fn write_bvh(
    path: &Path,
    skeleton: &Skeleton,
    poses: &[Pose],
    frame_rate: f64,
    units: BvhUnits,
    config: &BvhConfig,
) -> Result<(), BvhError> {
    let text = to_bvh(skeleton, poses, frame_rate, units, config)?;
    write_atomically(path, text.as_bytes())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn euler_angles_rebuild_every_rotation_including_the_singular_ones() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut worst: f64 = 0.0;
        let mut cases: Vec<DQuat> = (0..2000)
            .map(|_| {
                let v = DVec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
                DQuat::from_scaled_axis(v * rng.random_range(0.0..std::f64::consts::PI))
            })
            .collect();
        // Xrotation at +-90 and just off it.
        for x in [90.0, -90.0, 90.0 - 1e-7, -90.0 + 1e-9] {
            cases.push(from_euler_zxy_deg([30.0, x, -50.0]));
        }
        for q in cases {
            let back = from_euler_zxy_deg(euler_zxy_deg(q));
            worst = worst.max(back.angle_between(q));
        }
        assert!(worst < 1e-7, "worst {worst:e} rad");
        let [z, x, y] = euler_zxy_deg(from_euler_zxy_deg([20.0, -35.0, 70.0]));
        assert!((z - 20.0).abs() < 1e-10 && (x + 35.0).abs() < 1e-10 && (y - 70.0).abs() < 1e-10);
    }

    /// The exact conjugation equals `C q C⁻¹` and turns vectors as [`vector_in_bvh`] does.
    #[test]
    fn rotations_and_vectors_turn_alike() {
        let c = bvh_from_world();
        assert!((c * DVec3::Z - DVec3::Y).length() < 1e-15 && (c * DVec3::Y + DVec3::Z).length() < 1e-15);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..100 {
            let v = DVec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
            let q = DQuat::from_scaled_axis(v * 3.0);
            let (ours, conjugated) = (rotation_in_bvh(q), c * q * c.inverse());
            assert!((ours - conjugated).length().min((ours + conjugated).length()) < 1e-12);
            assert!((rotation_in_bvh(q) * vector_in_bvh(v) - vector_in_bvh(q * v)).length() < 1e-12);
        }
        assert_eq!(BvhUnits::parse("cm"), Ok(BvhUnits::Centimetres));
        assert_eq!(BvhUnits::parse("in").unwrap_err().to_string(), "`in` is not a BVH unit (m, cm or mm)");
    }

    #[test]
    fn the_hierarchy_is_balanced_and_lists_every_joint_once() {
        let s = Skeleton::default_template().unwrap();
        let text = to_bvh(&s, &[Pose::rest(&s)], 120.0, BvhUnits::Millimetres, &BvhConfig::default()).unwrap();
        assert_eq!(text.matches('{').count(), text.matches('}').count());
        assert_eq!(text.matches("JOINT ").count() + text.matches("ROOT ").count(), s.len());
        assert_eq!(text.matches("End Site").count(), 5, "skullbase, two wrists, two toes");
        let motion = text.lines().last().unwrap();
        assert_eq!(motion.split_whitespace().count(), 6 + 3 * (s.len() - 1));
        // The root 980 mm above the floor: its Y channel.
        assert!(motion.starts_with("0.000 980.000 0.000 "), "{motion}");
        let cm = to_bvh(&s, &[Pose::rest(&s)], 120.0, BvhUnits::default(), &BvhConfig::default()).unwrap();
        assert!(cm.lines().last().unwrap().starts_with("0.0000 98.0000 0.0000 "), "cm by default");
        assert!(text.contains("Frame Time: 0.00833333\n"));
        let bad = Pose { root_translation: DVec3::ZERO, rotations: vec![DQuat::IDENTITY] };
        let e = to_bvh(&s, &[Pose::rest(&s), bad], 120.0, BvhUnits::Millimetres, &BvhConfig::default()).unwrap_err();
        assert_eq!(e.to_string(), "BVH: frame 1: the pose has 1 joint rotations, the skeleton has 34 joints");
    }
}
