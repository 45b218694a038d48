//! Forward kinematics and analytic Jacobians of the skeleton (Herda et al. 2000, §3.1.3-§3.1.4:
//! the fits move the skeleton by its pose parameters; §4.3.5 rigid marker offsets).
//!
//! In: a [`Skeleton`] and a [`Pose`]. Out: the world position and orientation of every joint
//! ([`JointFrames`]), points rigidly attached to segments (`segment_from_marker` offsets), and the
//! derivative of any such point with respect to the pose parameters.
//!
//! Parameters ([`Parametrisation`]): for each active joint in topological order its increments:
//! the root's translation (3, mm, world axes) then its rotation (3, radians, `q * exp(delta)` in
//! the root frame); each other joint's [`Dofs::count`] rotation increments (see
//! [`Dofs::increment`]). Derivatives are taken at zero increment, so they never meet a singularity.
//!
//! Jacobian: every parameter moves the world as a rigid screw ([`Twist`]): rotating joint j about
//! its world axis `w` through its centre `o` moves a point `p` downstream of j at `w x (p - o)`;
//! the root translation moves it at the unit axis. A point attached to joint j depends only on the
//! parameters of j and its ancestors (its chain), which the fitter exploits.

use std::ops::Range;

use glam::{DQuat, DVec3};

use crate::skeleton::{Dofs, Pose, Skeleton, ROOT_DOF};

/// Errors from mismatched poses, masks and parameter vectors.
#[derive(Debug, thiserror::Error)]
pub enum KinematicsError {
    #[error("pose has {found} joint rotations, the skeleton has {expected} joints")]
    PoseMismatch { expected: usize, found: usize },
    #[error("active-joint mask has {found} entries, the skeleton has {expected} joints")]
    MaskMismatch { expected: usize, found: usize },
    #[error("parameter increment has {found} entries, the parametrisation has {expected}")]
    IncrementMismatch { expected: usize, found: usize },
}

/// World frames of all joints.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct JointFrames {
    /// Joint centres in the world, mm.
    pub positions: Vec<DVec3>,
    /// `world_from_joint` rotations.
    pub rotations: Vec<DQuat>,
}

impl JointFrames {
    /// World position of a point fixed in joint `joint`'s frame at `offset_in_segment` (mm).
    pub fn point(&self, joint: usize, offset_in_segment: DVec3) -> DVec3 {
        self.positions[joint] + self.rotations[joint] * offset_in_segment
    }

    /// Where world point `p` sits in joint `joint`'s frame (mm): the inverse of [`Self::point`].
    pub fn offset_in_segment(&self, joint: usize, p: DVec3) -> DVec3 {
        self.rotations[joint].inverse() * (p - self.positions[joint])
    }
}

/// World frames of all joints in a pose.
pub fn forward_kinematics(skeleton: &Skeleton, pose: &Pose) -> Result<JointFrames, KinematicsError> {
    let mut frames = JointFrames::default();
    forward_kinematics_into(skeleton, pose, &mut frames)?;
    Ok(frames)
}

/// [`forward_kinematics`] into reused storage.
pub fn forward_kinematics_into(skeleton: &Skeleton, pose: &Pose, frames: &mut JointFrames) -> Result<(), KinematicsError> {
    let n = skeleton.len();
    if pose.rotations.len() != n {
        return Err(KinematicsError::PoseMismatch { expected: n, found: pose.rotations.len() });
    }
    frames.positions.resize(n, DVec3::ZERO);
    frames.rotations.resize(n, DQuat::IDENTITY);
    for (j, joint) in skeleton.joints().iter().enumerate() {
        match joint.parent {
            None => {
                frames.positions[j] = pose.root_translation;
                frames.rotations[j] = pose.rotations[j];
            }
            Some(p) => {
                let parent_rotation = frames.rotations[p];
                frames.positions[j] = frames.positions[p] + parent_rotation * joint.offset;
                frames.rotations[j] = parent_rotation * pose.rotations[j];
            }
        }
    }
    Ok(())
}

/// Which pose parameters a fit moves, and where each lives in the parameter vector.
#[derive(Debug, Clone, PartialEq)]
pub struct Parametrisation {
    first: Vec<usize>,
    count: Vec<usize>,
    joint_of: Vec<usize>,
    parent_param: Vec<Option<usize>>,
}

impl Parametrisation {
    /// Parameters of the joints marked active (one flag per joint; an inactive joint is frozen).
    pub fn new(skeleton: &Skeleton, active: &[bool]) -> Result<Self, KinematicsError> {
        if active.len() != skeleton.len() {
            return Err(KinematicsError::MaskMismatch { expected: skeleton.len(), found: active.len() });
        }
        let n = skeleton.len();
        let (mut first, mut count) = (vec![0; n], vec![0; n]);
        let (mut joint_of, mut parent_param) = (Vec::new(), Vec::new());
        // The last parameter of each joint's nearest active ancestor-or-self.
        let mut last_param: Vec<Option<usize>> = vec![None; n];
        for (j, joint) in skeleton.joints().iter().enumerate() {
            let inherited = joint.parent.and_then(|p| last_param[p]);
            first[j] = joint_of.len();
            if active[j] {
                count[j] = joint.dofs.count();
                let mut previous = inherited;
                for _ in 0..count[j] {
                    parent_param.push(previous);
                    previous = Some(joint_of.len());
                    joint_of.push(j);
                }
                last_param[j] = previous;
            } else {
                last_param[j] = inherited;
            }
        }
        Ok(Self { first, count, joint_of, parent_param })
    }

    /// Every joint active.
    pub fn all(skeleton: &Skeleton) -> Self {
        Self::new(skeleton, &skeleton.full_mask()).unwrap_or_else(|_| unreachable!("full mask has one entry per joint"))
    }

    /// Number of parameters.
    pub fn len(&self) -> usize {
        self.joint_of.len()
    }

    pub fn is_empty(&self) -> bool {
        self.joint_of.is_empty()
    }

    /// The parameters of joint j (empty when it is inactive).
    pub fn joint_params(&self, j: usize) -> Range<usize> {
        self.first[j]..self.first[j] + self.count[j]
    }

    pub fn is_active(&self, j: usize) -> bool {
        self.count[j] > 0
    }

    /// The joint a parameter belongs to.
    pub fn joint_of(&self, param: usize) -> usize {
        self.joint_of[param]
    }

    /// The previous parameter on the parameter's chain: the one before it in its joint, else the
    /// last one of its nearest active ancestor. Parameters `k` and `l < k` both influence some
    /// point only if `l` is reached from `k` by following these links, so matrices of the form
    /// JᵀJ are zero outside that pattern.
    pub fn parent_param(&self, param: usize) -> Option<usize> {
        self.parent_param[param]
    }
}

/// Apply a parameter increment to a pose (see the module doc for the parameter order).
pub fn apply_increment(skeleton: &Skeleton, params: &Parametrisation, pose: &mut Pose, delta: &[f64]) -> Result<(), KinematicsError> {
    if delta.len() != params.len() {
        return Err(KinematicsError::IncrementMismatch { expected: params.len(), found: delta.len() });
    }
    if pose.rotations.len() != skeleton.len() {
        return Err(KinematicsError::PoseMismatch { expected: skeleton.len(), found: pose.rotations.len() });
    }
    for (j, joint) in skeleton.joints().iter().enumerate() {
        let range = params.joint_params(j);
        if range.is_empty() {
            continue;
        }
        let d = &delta[range];
        match joint.dofs {
            Dofs::Root => {
                pose.root_translation += DVec3::new(d[0], d[1], d[2]);
                pose.rotations[j] = joint.dofs.increment(pose.rotations[j], &d[3..ROOT_DOF]);
            }
            _ => pose.rotations[j] = joint.dofs.increment(pose.rotations[j], d),
        }
    }
    Ok(())
}

/// The rigid motion of the world downstream of a parameter, per unit of the parameter: a point
/// `p` (relative to [`PoseTwists::origin`]) moves at `angular x p + linear`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Twist {
    pub angular: DVec3,
    pub linear: DVec3,
}

/// The twists of all parameters at one pose, about a common origin (the root position, so the
/// lever arms stay body-sized and the products stay accurate).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PoseTwists {
    pub origin: DVec3,
    pub twists: Vec<Twist>,
}

impl PoseTwists {
    /// Compute the twists of every parameter at `pose` (`frames` must be its forward kinematics).
    pub fn compute(&mut self, skeleton: &Skeleton, params: &Parametrisation, pose: &Pose, frames: &JointFrames) {
        self.origin = frames.positions.first().copied().unwrap_or(DVec3::ZERO);
        self.twists.clear();
        self.twists.resize(params.len(), Twist::default());
        for (j, joint) in skeleton.joints().iter().enumerate() {
            let range = params.joint_params(j);
            if range.is_empty() {
                continue;
            }
            let centre = frames.positions[j] - self.origin;
            let rotation = frames.rotations[j];
            let axes = joint.dofs.body_axes(pose.rotations[j]);
            let mut slot = range.start;
            if matches!(joint.dofs, Dofs::Root) {
                for axis in [DVec3::X, DVec3::Y, DVec3::Z] {
                    self.twists[slot] = Twist { angular: DVec3::ZERO, linear: axis };
                    slot += 1;
                }
            }
            for axis in axes.iter().take(range.end - slot) {
                let w = rotation * *axis;
                self.twists[slot] = Twist { angular: w, linear: centre.cross(w) };
                slot += 1;
            }
        }
    }

    /// Velocity of world point `p` per unit of parameter `param`, assuming `p` moves with it.
    pub fn velocity(&self, param: usize, p: DVec3) -> DVec3 {
        let t = &self.twists[param];
        t.angular.cross(p - self.origin) + t.linear
    }
}

/// The 3 x n Jacobian (one column per parameter) of world point `p`, carried by joint `joint`'s
/// segment, with respect to the pose parameters; columns of parameters off its chain are zero.
pub fn point_jacobian(skeleton: &Skeleton, params: &Parametrisation, twists: &PoseTwists, joint: usize, p: DVec3) -> Vec<DVec3> {
    let mut columns = vec![DVec3::ZERO; params.len()];
    let mut j = Some(joint);
    while let Some(i) = j {
        for k in params.joint_params(i) {
            columns[k] = twists.velocity(k, p);
        }
        j = skeleton.joints()[i].parent;
    }
    columns
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_pose(skeleton: &Skeleton, rng: &mut ChaCha8Rng) -> Pose {
        let coordinates: Vec<[f64; 3]> = skeleton
            .joints()
            .iter()
            .map(|j| {
                let mut c = [0.0; 3];
                for (k, [lo, hi]) in j.dofs.limits_rad().iter().enumerate() {
                    c[k] = rng.random_range(*lo..=*hi);
                }
                c
            })
            .collect();
        let root_rotation = DQuat::from_scaled_axis(DVec3::new(rng.random_range(-1.0..1.0), 0.3, rng.random_range(-3.0..3.0)));
        Pose::from_coordinates(skeleton, DVec3::new(800.0, -400.0, 950.0), root_rotation, &coordinates)
    }

    #[test]
    fn rest_pose_places_joints_at_the_template_offsets() {
        let s = Skeleton::default_template().unwrap();
        let frames = forward_kinematics(&s, &Pose::rest(&s)).unwrap();
        for (j, joint) in s.joints().iter().enumerate() {
            let expected = match joint.parent {
                Some(p) => frames.positions[p] + joint.offset,
                None => joint.offset,
            };
            assert!((frames.positions[j] - expected).length() < 1e-12, "{}", joint.name);
            assert!(frames.rotations[j].angle_between(DQuat::IDENTITY) < 1e-12);
        }
        let i = s.joint_index("l_radiocarpal").unwrap();
        assert!((frames.positions[i] - DVec3::new(-226.625, 0.0, 850.5)).length() < 1e-9);
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let s = Skeleton::default_template().unwrap();
        let params = Parametrisation::all(&s);
        assert_eq!(params.len(), 75);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let h = 1e-6;
        let mut worst: f64 = 0.0;
        for _ in 0..5 {
            let pose = random_pose(&s, &mut rng);
            let frames = forward_kinematics(&s, &pose).unwrap();
            let mut twists = PoseTwists::default();
            twists.compute(&s, &params, &pose, &frames);
            for joint in 0..s.len() {
                // The joint centre itself and a point rigidly offset in its segment.
                for offset in [DVec3::ZERO, DVec3::new(40.0, -25.0, -90.0)] {
                    let p = frames.point(joint, offset);
                    let analytic = point_jacobian(&s, &params, &twists, joint, p);
                    let scale = analytic.iter().map(|c| c.length()).fold(1.0, f64::max);
                    for k in 0..params.len() {
                        let mut delta = vec![0.0; params.len()];
                        let mut at = |d: f64| {
                            delta[k] = d;
                            let mut moved = pose.clone();
                            apply_increment(&s, &params, &mut moved, &delta).unwrap();
                            forward_kinematics(&s, &moved).unwrap().point(joint, offset)
                        };
                        let numeric = (at(h) - at(-h)) / (2.0 * h);
                        let error = (numeric - analytic[k]).length() / analytic[k].length().max(1e-3 * scale);
                        worst = worst.max(error);
                    }
                }
            }
        }
        eprintln!("Jacobian vs central differences: max relative error {worst:.1e}");
        assert!(worst < 1e-5, "max relative error {worst:e}");
    }

    #[test]
    fn parameter_chains_follow_the_tree() {
        let s = Skeleton::default_template().unwrap();
        let params = Parametrisation::new(&s, &s.initial_fit_mask()).unwrap();
        assert_eq!(params.len(), 6 + 3 + 3 + 2 * (3 + 2 + 3 + 1));
        let knee = s.joint_index("l_knee").unwrap();
        let hip = s.joint_index("l_hip").unwrap();
        let k = params.joint_params(knee).start;
        assert_eq!(params.parent_param(k), Some(params.joint_params(hip).end - 1));
        // vl5 hangs from the root; the frozen sacroiliac is skipped by l_hip only when inactive.
        let vl5 = s.joint_index("vl5").unwrap();
        assert_eq!(params.parent_param(params.joint_params(vl5).start), Some(5));
        assert!(!params.is_active(s.joint_index("l_talocrural").unwrap()));
        assert!(Parametrisation::new(&s, &[true]).is_err());
    }
}
