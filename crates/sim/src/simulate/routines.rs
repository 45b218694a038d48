//! Procedural motion routines for a skeleton: the paper's calibration "gym motion" and a fast
//! karate-like routine, as [`Pose`] sequences (Herda et al. 2000, §3.1: "a sequence of simple
//! movements that involve all the major body joints"; §4: a karate motion).
//!
//! In: a [`Skeleton`] with the template's H-Anim joints, a [`Routine`], a frame count and a
//! [`RoutineConfig`]. Out: one [`Pose`] per frame ([`RoutineMotion`]), deterministic (no random
//! draw), every joint inside its limits.
//!
//! A routine is a list of key postures, each reached from the previous one in a given time with a
//! cosine ease (zero velocity at every key: a gym exercise pauses at the end of each range, a punch
//! stops at full extension). Postures are written in clinical terms ([`Arm`], [`Leg`], trunk and
//! neck angles in degrees, for the left side and mirrored for the right), converted to joint
//! rotations per frame: an arm's direction is its abduction in the frontal plane followed by its
//! flexion about the lateral axis, turned into the shoulder's swing by the shortest arc from its
//! rest direction, then its humeral rotation as the twist; the spine's bend, side bend and twist are
//! shared equally by `vl5` … `vt1`, the neck's by `vc7` … `skullbase`. Each frame the body is then
//! lowered or raised so that its lowest joint (a toe joint in practice) stands
//! [`RoutineConfig::floor_clearance_mm`] above the floor (z = 0): the supporting foot stays on the
//! ground while the other leg kicks.
//!
//! - **gym** (80.5 s, 9660 frames at 120 Hz, at its natural speed): from a neutral stance with
//!   the arms 35° out (every marker well apart, for the first-frame labels), each limb in turn
//!   through its range: left arm (shoulder flexion, extension, abduction, rotation, elbow flexion,
//!   pronation and supination, wrist flexion, extension and deviation, shoulder shrug), right arm,
//!   left leg (hip flexion, extension, abduction, rotation, knee flexion, ankle and subtalar), right
//!   leg, spine (bend, side bend, twist), neck (nod, tilt, turn). Wrists stay under 2 m/s (1.6 m/s
//!   peak on a 1.65 m subject).
//! - **fast** (6.2 s, 748 frames): stances, reverse punches, a front kick, a roundhouse kick, a
//!   high block and two 180° turns at karate speed: wrists peak at about 13 m/s with accelerations
//!   of about 500 m/s², toes at about 17 m/s in the kicks (CMU's karate take 135_02: wrists 6-7 m/s
//!   at the 99th percentile, peaks above 15 m/s).
//!
//! With `frames` given, the routine is stretched or compressed in time to fill exactly that many
//! frames at [`RoutineConfig::frame_rate_hz`], so speeds scale by natural length / frames.

use glam::{DQuat, DVec3};

use skelcap_engine::skeleton::kinematics::forward_kinematics;
use skelcap_engine::skeleton::{Dofs, Pose, Skeleton, SkeletonError};

/// The routines.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Routine {
    /// The slow calibration sequence, each limb in turn through its range.
    Gym,
    /// Karate-speed kicks, punches and turns.
    Fast,
}

impl Routine {
    pub const ALL: [Routine; 2] = [Routine::Gym, Routine::Fast];

    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|r| r.as_str() == name)
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Routine::Gym => "gym",
            Routine::Fast => "fast",
        }
    }

    /// Length at the routine's natural speed, seconds.
    pub fn natural_seconds(self) -> f64 {
        keys(self).iter().map(|(seconds, _)| seconds).sum()
    }

    /// Frames at the routine's natural speed.
    pub fn natural_frames(self, config: &RoutineConfig) -> usize {
        (self.natural_seconds() * config.frame_rate_hz).round().max(1.0) as usize
    }
}

/// Settings of the routines.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RoutineConfig {
    /// Frame rate of the generated motion, Hz. Default 120 (the CMU takes' rate; the paper's
    /// system ran at 100).
    pub frame_rate_hz: f64,
    /// Height of the lowest joint above the floor in every frame, mm. Default 14: the template's
    /// toe (metatarsophalangeal) joints in the neutral standing pose.
    pub floor_clearance_mm: f64,
    /// World position of the pelvis centre (x, y) at the start; the subject faces +Y. Default the
    /// origin.
    pub start_xy_mm: [f64; 2],
}

impl Default for RoutineConfig {
    fn default() -> Self {
        Self { frame_rate_hz: 120.0, floor_clearance_mm: 14.0, start_xy_mm: [0.0, 0.0] }
    }
}

/// Errors of routine generation.
#[derive(Debug, thiserror::Error)]
pub enum RoutineError {
    #[error("routine: the skeleton lacks a joint the routines move: {0}")]
    Skeleton(#[from] SkeletonError),
    #[error("routine: joint `{joint}` must be a {expected}")]
    JointKind { joint: String, expected: &'static str },
    #[error("routine: {0} frames: need at least 2")]
    Frames(usize),
    #[error("routine: frame rate {0} is not a positive number of Hz")]
    FrameRate(f64),
}

/// One arm's posture, degrees (left-side conventions; the right side is mirrored).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Arm {
    /// Raise in the frontal plane, from hanging (0) to overhead (180).
    pub abduction: f64,
    /// Then rotate the arm forward about the lateral axis (negative: backward, extension).
    pub flexion: f64,
    /// Humeral rotation, external positive.
    pub rotation: f64,
    pub elbow: f64,
    /// Forearm rotation from the thumb-forward position.
    pub pronation: f64,
    /// Wrist flexion (palm towards the forearm), negative for extension.
    pub wrist_flexion: f64,
    /// Radial deviation, negative for ulnar.
    pub wrist_deviation: f64,
    /// Shoulder-girdle elevation (a shrug) at the sternoclavicular joint.
    pub shrug: f64,
}

/// One leg's posture, degrees (left-side conventions; the right side is mirrored).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Leg {
    pub hip_flexion: f64,
    pub hip_abduction: f64,
    /// Hip rotation about the thigh's axis.
    pub hip_rotation: f64,
    pub knee_flexion: f64,
    /// Dorsiflexion positive, plantarflexion negative.
    pub ankle: f64,
    /// Subtalar eversion positive, inversion negative.
    pub eversion: f64,
}

/// A whole-body key posture.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Body {
    /// Left, right.
    arms: [Arm; 2],
    legs: [Leg; 2],
    /// Spine forward bend, side bend, twist (totals over the lumbar and thoracic joints), degrees.
    spine: [f64; 3],
    /// Neck forward nod, side tilt, turn (totals over the cervical joints), degrees.
    neck: [f64; 3],
    /// Pelvis displacement in the world, mm (z is replaced by the floor contact).
    root: DVec3,
    /// Turn of the whole body about the vertical, degrees.
    yaw: f64,
}

fn mix(a: f64, b: f64, s: f64) -> f64 {
    a + (b - a) * s
}

impl Arm {
    fn mix(&self, o: &Arm, s: f64) -> Arm {
        Arm {
            abduction: mix(self.abduction, o.abduction, s),
            flexion: mix(self.flexion, o.flexion, s),
            rotation: mix(self.rotation, o.rotation, s),
            elbow: mix(self.elbow, o.elbow, s),
            pronation: mix(self.pronation, o.pronation, s),
            wrist_flexion: mix(self.wrist_flexion, o.wrist_flexion, s),
            wrist_deviation: mix(self.wrist_deviation, o.wrist_deviation, s),
            shrug: mix(self.shrug, o.shrug, s),
        }
    }
}

impl Leg {
    fn mix(&self, o: &Leg, s: f64) -> Leg {
        Leg {
            hip_flexion: mix(self.hip_flexion, o.hip_flexion, s),
            hip_abduction: mix(self.hip_abduction, o.hip_abduction, s),
            hip_rotation: mix(self.hip_rotation, o.hip_rotation, s),
            knee_flexion: mix(self.knee_flexion, o.knee_flexion, s),
            ankle: mix(self.ankle, o.ankle, s),
            eversion: mix(self.eversion, o.eversion, s),
        }
    }
}

impl Body {
    fn mix(&self, o: &Body, s: f64) -> Body {
        let m3 = |a: [f64; 3], b: [f64; 3]| [0, 1, 2].map(|k| mix(a[k], b[k], s));
        Body {
            arms: [self.arms[0].mix(&o.arms[0], s), self.arms[1].mix(&o.arms[1], s)],
            legs: [self.legs[0].mix(&o.legs[0], s), self.legs[1].mix(&o.legs[1], s)],
            spine: m3(self.spine, o.spine),
            neck: m3(self.neck, o.neck),
            root: self.root.lerp(o.root, s),
            yaw: mix(self.yaw, o.yaw, s),
        }
    }
}

const LEFT: usize = 0;
const RIGHT: usize = 1;

/// The labelling-friendly start of both routines: standing, arms 35° out with the elbows a
/// little bent, feet a little apart.
fn neutral() -> Body {
    let arm = Arm { abduction: 35.0, elbow: 15.0, ..Arm::default() };
    let leg = Leg { hip_abduction: 5.0, ..Leg::default() };
    Body { arms: [arm; 2], legs: [leg; 2], ..Body::default() }
}

/// Builds a key list: each `to` is reached from the previous key in `seconds`.
struct Keys {
    keys: Vec<(f64, Body)>,
}

impl Keys {
    fn new(start: Body, hold_seconds: f64) -> Self {
        Self { keys: vec![(0.0, start), (hold_seconds, start)] }
    }

    fn last(&self) -> Body {
        self.keys.last().map(|k| k.1).unwrap_or_default()
    }

    fn to(&mut self, seconds: f64, body: Body) -> &mut Self {
        self.keys.push((seconds, body));
        self
    }

    /// From the last key, change one arm.
    fn arm(&mut self, seconds: f64, side: usize, change: impl Fn(&mut Arm)) -> &mut Self {
        let mut body = self.last();
        change(&mut body.arms[side]);
        self.to(seconds, body)
    }

    fn leg(&mut self, seconds: f64, side: usize, change: impl Fn(&mut Leg)) -> &mut Self {
        let mut body = self.last();
        change(&mut body.legs[side]);
        self.to(seconds, body)
    }

    fn body(&mut self, seconds: f64, change: impl Fn(&mut Body)) -> &mut Self {
        let mut body = self.last();
        change(&mut body);
        self.to(seconds, body)
    }
}

/// The key postures of a routine: `(seconds from the previous key, posture)`, the first at 0.
fn keys(routine: Routine) -> Vec<(f64, Body)> {
    match routine {
        Routine::Gym => gym(),
        Routine::Fast => fast(),
    }
}

fn gym() -> Vec<(f64, Body)> {
    let rest = neutral();
    let mut k = Keys::new(rest, 1.0);
    for side in [LEFT, RIGHT] {
        let base = rest.arms[side];
        k.arm(1.2, side, |a| a.flexion = 150.0).arm(1.2, side, |a| *a = base);
        k.arm(0.7, side, |a| a.flexion = -25.0).arm(0.7, side, |a| *a = base);
        k.arm(1.2, side, |a| a.abduction = 160.0).arm(1.2, side, |a| *a = base);
        // Rotation with the arm out and the elbow bent, so the forearm shows the twist.
        k.arm(0.7, side, |a| {
            a.abduction = 80.0;
            a.elbow = 90.0;
        });
        k.arm(0.6, side, |a| a.rotation = 75.0).arm(0.9, side, |a| a.rotation = -55.0).arm(0.6, side, |a| a.rotation = 0.0);
        k.arm(0.7, side, |a| {
            a.abduction = base.abduction;
            a.flexion = 30.0;
        });
        k.arm(0.5, side, |a| a.pronation = 70.0).arm(0.7, side, |a| a.pronation = -70.0).arm(0.5, side, |a| a.pronation = 0.0);
        k.arm(0.5, side, |a| a.wrist_flexion = 65.0).arm(0.7, side, |a| a.wrist_flexion = -55.0).arm(0.5, side, |a| a.wrist_flexion = 0.0);
        k.arm(0.4, side, |a| a.wrist_deviation = 15.0)
            .arm(0.5, side, |a| a.wrist_deviation = -25.0)
            .arm(0.4, side, |a| a.wrist_deviation = 0.0);
        k.arm(0.6, side, |a| a.elbow = 140.0).arm(0.9, side, |a| *a = base);
        k.arm(0.6, side, |a| a.shrug = 30.0).arm(0.6, side, |a| a.shrug = 0.0);
    }
    for side in [LEFT, RIGHT] {
        let base = rest.legs[side];
        // Knee up (hip and knee flexion together), then the leg straight back.
        k.leg(1.1, side, |l| {
            l.hip_flexion = 90.0;
            l.knee_flexion = 90.0;
        })
        .leg(1.1, side, |l| *l = base);
        k.leg(0.7, side, |l| l.hip_flexion = -25.0).leg(0.7, side, |l| *l = base);
        k.leg(0.9, side, |l| l.hip_abduction = 35.0).leg(0.9, side, |l| *l = base);
        // Rotation with the hip and knee bent, so the shank sweeps sideways.
        k.leg(0.7, side, |l| {
            l.hip_flexion = 60.0;
            l.knee_flexion = 90.0;
        });
        k.leg(0.6, side, |l| l.hip_rotation = 35.0).leg(0.9, side, |l| l.hip_rotation = -35.0).leg(0.6, side, |l| l.hip_rotation = 0.0);
        k.leg(0.7, side, |l| *l = base);
        k.leg(0.9, side, |l| l.knee_flexion = 110.0).leg(0.9, side, |l| *l = base);
        // Foot off the floor for the ankle.
        k.leg(0.6, side, |l| {
            l.hip_flexion = 25.0;
            l.knee_flexion = 35.0;
        });
        k.leg(0.4, side, |l| l.ankle = 15.0).leg(0.6, side, |l| l.ankle = -40.0).leg(0.4, side, |l| l.ankle = 0.0);
        k.leg(0.4, side, |l| l.eversion = -25.0).leg(0.5, side, |l| l.eversion = 10.0).leg(0.4, side, |l| l.eversion = 0.0);
        k.leg(0.6, side, |l| *l = base);
    }
    k.body(1.2, |b| b.spine[0] = 50.0).body(1.4, |b| b.spine[0] = -15.0).body(0.8, |b| b.spine[0] = 0.0);
    k.body(0.8, |b| b.spine[1] = 25.0).body(1.2, |b| b.spine[1] = -25.0).body(0.8, |b| b.spine[1] = 0.0);
    k.body(0.8, |b| b.spine[2] = 35.0).body(1.2, |b| b.spine[2] = -35.0).body(0.8, |b| b.spine[2] = 0.0);
    k.body(0.6, |b| b.neck[0] = 35.0).body(1.0, |b| b.neck[0] = -35.0).body(0.6, |b| b.neck[0] = 0.0);
    k.body(0.6, |b| b.neck[1] = 30.0).body(1.0, |b| b.neck[1] = -30.0).body(0.6, |b| b.neck[1] = 0.0);
    k.body(0.6, |b| b.neck[2] = 50.0).body(1.0, |b| b.neck[2] = -50.0).body(0.6, |b| b.neck[2] = 0.0);
    k.to(0.5, rest);
    k.keys
}

fn fast() -> Vec<(f64, Body)> {
    let rest = neutral();
    let mut k = Keys::new(rest, 0.5);
    // Ready stance: fists in front of the belt, knees soft.
    let ready_arm = Arm { abduction: 20.0, flexion: 20.0, elbow: 60.0, ..Arm::default() };
    let ready_leg = Leg { hip_abduction: 10.0, knee_flexion: 10.0, ..Leg::default() };
    k.body(0.5, |b| {
        b.arms = [ready_arm; 2];
        b.legs = [ready_leg; 2];
    });
    // Front stance, left foot forward, both fists chambered at the hips.
    let chamber = Arm { abduction: 20.0, flexion: -30.0, elbow: 130.0, pronation: 70.0, ..Arm::default() };
    let punch = Arm { abduction: 5.0, flexion: 90.0, elbow: 5.0, pronation: -70.0, ..Arm::default() };
    k.body(0.45, |b| {
        b.arms = [chamber; 2];
        b.legs[LEFT] = Leg { hip_flexion: 30.0, knee_flexion: 30.0, hip_abduction: 5.0, ..Leg::default() };
        b.legs[RIGHT] = Leg { hip_flexion: -20.0, hip_abduction: 5.0, ankle: 10.0, ..Leg::default() };
        b.root = DVec3::new(0.0, 250.0, 0.0);
    });
    let stance = k.last();
    // Reverse punch (right), the trunk turning into it; back; left punch; back.
    k.body(0.11, |b| {
        b.arms[RIGHT] = punch;
        b.spine[2] = 25.0;
    });
    k.to(0.25, stance);
    k.body(0.11, |b| {
        b.arms[LEFT] = punch;
        b.spine[2] = -20.0;
    });
    k.to(0.25, stance);
    // Front kick with the right leg: chamber, snap, re-chamber, down.
    let kick_chamber = Leg { hip_flexion: 95.0, knee_flexion: 120.0, ankle: -30.0, ..Leg::default() };
    k.leg(0.18, RIGHT, |l| *l = kick_chamber);
    k.leg(0.09, RIGHT, |l| l.knee_flexion = 15.0);
    k.leg(0.12, RIGHT, |l| l.knee_flexion = 120.0);
    k.to(0.25, stance);
    // Turn round on the spot.
    k.body(0.35, |b| b.yaw = 180.0);
    let turned = k.last();
    // Roundhouse kick with the left leg.
    let roundhouse = Leg { hip_flexion: 70.0, hip_abduction: 40.0, hip_rotation: -20.0, knee_flexion: 120.0, ankle: -35.0, eversion: 0.0 };
    k.leg(0.2, LEFT, |l| *l = roundhouse);
    k.leg(0.09, LEFT, |l| l.knee_flexion = 10.0);
    k.leg(0.12, LEFT, |l| l.knee_flexion = 120.0);
    k.to(0.25, turned);
    // Double punch.
    k.body(0.1, |b| {
        b.arms[RIGHT] = punch;
        b.spine[2] = 25.0;
    });
    k.to(0.18, turned);
    k.body(0.1, |b| {
        b.arms[LEFT] = punch;
        b.spine[2] = -20.0;
    });
    k.to(0.18, turned);
    // Turn back and a high block with the left arm.
    k.body(0.35, |b| b.yaw = 0.0);
    k.arm(0.15, LEFT, |a| *a = Arm { abduction: 20.0, flexion: 130.0, elbow: 80.0, pronation: 60.0, ..Arm::default() });
    k.to(0.25, stance);
    k.to(0.6, rest).to(0.5, rest);
    k.keys
}

/// A generated routine.
#[derive(Debug, Clone, PartialEq)]
pub struct RoutineMotion {
    pub routine: Routine,
    pub frame_rate: f64,
    pub poses: Vec<Pose>,
    /// Joint-frames where a designed angle fell outside the skeleton's limits and was clamped
    /// onto them (0 for the default template: the designs stay inside its limits).
    pub clamped_joint_frames: usize,
}

/// The joints a routine drives, by index.
struct Rig {
    spine: Vec<usize>,
    neck: Vec<usize>,
    /// Per side: sternoclavicular, shoulder, elbow, radiocarpal.
    arms: [[usize; 4]; 2],
    /// Per side: hip, knee, talocrural, subtalar.
    legs: [[usize; 4]; 2],
}

impl Rig {
    fn new(skeleton: &Skeleton) -> Result<Self, RoutineError> {
        let j = |name: &str| skeleton.require_joint(name);
        let spine = ["vl5", "vl3", "vl1", "vt10", "vt6", "vt1"].iter().map(|n| j(n)).collect::<Result<Vec<_>, _>>()?;
        let neck = ["vc7", "vc4", "vc2", "skullbase"].iter().map(|n| j(n)).collect::<Result<Vec<_>, _>>()?;
        let mut arms = [[0; 4]; 2];
        let mut legs = [[0; 4]; 2];
        for (side, prefix) in ["l", "r"].iter().enumerate() {
            for (slot, name) in ["sternoclavicular", "shoulder", "elbow", "radiocarpal"].iter().enumerate() {
                arms[side][slot] = j(&format!("{prefix}_{name}"))?;
            }
            for (slot, name) in ["hip", "knee", "talocrural", "subtalar"].iter().enumerate() {
                legs[side][slot] = j(&format!("{prefix}_{name}"))?;
            }
        }
        let rig = Self { spine, neck, arms, legs };
        for &s in rig.spine.iter().chain(&rig.neck).chain(rig.arms.iter().map(|a| &a[1])).chain(rig.legs.iter().map(|l| &l[0])) {
            if !matches!(skeleton.joints()[s].dofs, Dofs::Ball { .. }) {
                return Err(RoutineError::JointKind { joint: skeleton.joints()[s].name.clone(), expected: "3-axis joint" });
            }
        }
        Ok(rig)
    }
}

/// The rotation of a joint from coordinates given by axis: each entry is `(axis, angle_deg)`;
/// coordinate k of the joint gets the angle of its axis k (0 for an axis not listed).
fn by_axis(dofs: &Dofs, angles: &[(DVec3, f64)]) -> DQuat {
    let axes: Vec<DVec3> = match dofs {
        Dofs::Root => return DQuat::IDENTITY,
        Dofs::Hinge { axis, .. } => vec![*axis],
        Dofs::Universal { axes, .. } => axes.to_vec(),
        Dofs::Ball { axes, .. } => axes.to_vec(),
    };
    let mut c = [0.0; 3];
    for (k, axis) in axes.iter().enumerate() {
        c[k] = angles.iter().filter(|(a, _)| a.dot(*axis) > 0.5).map(|(_, deg)| deg.to_radians()).sum();
    }
    dofs.from_coordinates(c)
}

/// A ball joint pointing its segment (rest direction `rest_axis` in its own frame) along
/// `direction` (in the parent's frame) with `twist_rad` about its long axis: the swing is the
/// shortest arc from the limit reference's direction, as the joint's swing-twist coordinates are.
fn point_segment(dofs: &Dofs, rest_axis: DVec3, direction: DVec3, twist_rad: f64) -> DQuat {
    let (reference, long_axis) = match dofs {
        Dofs::Ball { reference, axes, .. } => (*reference, axes[2]),
        _ => (DQuat::IDENTITY, DVec3::Z),
    };
    let local = reference.conjugate() * direction.normalize();
    let swing = DQuat::from_rotation_arc(rest_axis, local);
    (reference * swing * DQuat::from_axis_angle(long_axis, twist_rad)).normalize()
}

/// The posture as joint rotations (root at `root`, before the floor contact).
fn pose_of(skeleton: &Skeleton, rig: &Rig, body: &Body, root: DVec3) -> Pose {
    let joints = skeleton.joints();
    let mut pose = Pose::rest(skeleton);
    pose.root_translation = root + DVec3::new(body.root.x, body.root.y, 0.0);
    pose.rotations[0] = DQuat::from_rotation_z(body.yaw.to_radians());
    let (x, y, z) = (DVec3::X, DVec3::Y, DVec3::Z);
    let share = |total: [f64; 3], n: usize| [-total[0] / n as f64, total[1] / n as f64, total[2] / n as f64];
    let spine = share(body.spine, rig.spine.len());
    for &j in &rig.spine {
        pose.rotations[j] = by_axis(&joints[j].dofs, &[(x, spine[0]), (y, spine[1]), (z, spine[2])]);
    }
    let neck = share(body.neck, rig.neck.len());
    for &j in &rig.neck {
        pose.rotations[j] = by_axis(&joints[j].dofs, &[(x, neck[0]), (y, neck[1]), (z, neck[2])]);
    }
    for side in [LEFT, RIGHT] {
        // Mirror: angles about y and z change sign on the right, positions change sign in x.
        let m = if side == LEFT { 1.0 } else { -1.0 };
        let arm = &body.arms[side];
        let [clavicle, shoulder, elbow, wrist] = rig.arms[side];
        pose.rotations[clavicle] = by_axis(&joints[clavicle].dofs, &[(y, m * arm.shrug)]);
        let (abduction, flexion) = (arm.abduction.to_radians(), arm.flexion.to_radians());
        let frontal = DVec3::new(-m * abduction.sin(), 0.0, -abduction.cos());
        let direction = DQuat::from_rotation_x(flexion) * frontal;
        pose.rotations[shoulder] = point_segment(&joints[shoulder].dofs, -DVec3::Z, direction, m * arm.rotation.to_radians());
        pose.rotations[elbow] = by_axis(&joints[elbow].dofs, &[(x, arm.elbow), (z, m * arm.pronation)]);
        pose.rotations[wrist] = by_axis(&joints[wrist].dofs, &[(y, -m * arm.wrist_flexion), (x, arm.wrist_deviation)]);

        let leg = &body.legs[side];
        let [hip, knee, ankle, subtalar] = rig.legs[side];
        pose.rotations[hip] = by_axis(&joints[hip].dofs, &[(x, leg.hip_flexion), (y, m * leg.hip_abduction), (z, m * leg.hip_rotation)]);
        pose.rotations[knee] = by_axis(&joints[knee].dofs, &[(x, -leg.knee_flexion)]);
        pose.rotations[ankle] = by_axis(&joints[ankle].dofs, &[(x, leg.ankle)]);
        pose.rotations[subtalar] = by_axis(&joints[subtalar].dofs, &[(y, m * leg.eversion)]);
    }
    pose
}

/// The routine as `frames` poses (its natural length when `None`).
pub fn generate(
    skeleton: &Skeleton,
    routine: Routine,
    frames: Option<usize>,
    config: &RoutineConfig,
) -> Result<RoutineMotion, RoutineError> {
    if !(config.frame_rate_hz.is_finite() && config.frame_rate_hz > 0.0) {
        return Err(RoutineError::FrameRate(config.frame_rate_hz));
    }
    let frames = frames.unwrap_or_else(|| routine.natural_frames(config));
    if frames < 2 {
        return Err(RoutineError::Frames(frames));
    }
    let rig = Rig::new(skeleton)?;
    let keys = keys(routine);
    let total = routine.natural_seconds();
    // Key i is reached at times[i].
    let times: Vec<f64> = keys
        .iter()
        .scan(0.0, |t, (seconds, _)| {
            *t += seconds;
            Some(*t)
        })
        .collect();
    let [x0, y0] = config.start_xy_mm;
    let root = DVec3::new(x0, y0, skeleton.joints()[0].offset.z);
    let mut poses = Vec::with_capacity(frames);
    let mut clamped_joint_frames = 0;
    for frame in 0..frames {
        // The last frame is the last key, whatever the count.
        let t = total * frame as f64 / (frames - 1) as f64;
        let next = times.iter().position(|&ti| ti >= t).unwrap_or(times.len() - 1).max(1);
        let span = keys[next].0;
        let s = if span > 0.0 { ((t - times[next - 1]) / span).clamp(0.0, 1.0) } else { 1.0 };
        let eased = 0.5 - 0.5 * (std::f64::consts::PI * s).cos();
        let body = keys[next - 1].1.mix(&keys[next].1, eased);
        let mut pose = pose_of(skeleton, &rig, &body, root);
        for (joint, q) in skeleton.joints().iter().zip(pose.rotations.iter_mut()) {
            if joint.dofs.limit_violation_rad(*q) > 1e-9 {
                *q = joint.dofs.clamp(*q);
                clamped_joint_frames += 1;
            }
        }
        // Floor contact: the lowest joint at the clearance height.
        if let Ok(frames) = forward_kinematics(skeleton, &pose) {
            let lowest = frames.positions.iter().map(|p| p.z).fold(f64::INFINITY, f64::min);
            if lowest.is_finite() {
                pose.root_translation.z += config.floor_clearance_mm - lowest;
            }
        }
        poses.push(pose);
    }
    Ok(RoutineMotion { routine, frame_rate: config.frame_rate_hz, poses, clamped_joint_frames })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_neutral_pose_and_arm_directions_land_where_designed() {
        let s = Skeleton::default_template().unwrap();
        let rig = Rig::new(&s).unwrap();
        let shoulder = s.joint_index("l_shoulder").unwrap();
        let elbow = s.joint_index("l_elbow").unwrap();
        let r_shoulder = s.joint_index("r_shoulder").unwrap();
        let r_elbow = s.joint_index("r_elbow").unwrap();
        let arm_direction = |body: &Body, side: usize| {
            let f = forward_kinematics(&s, &pose_of(&s, &rig, body, DVec3::new(0.0, 0.0, 980.0))).unwrap();
            let (a, b) = if side == LEFT { (shoulder, elbow) } else { (r_shoulder, r_elbow) };
            (f.positions[b] - f.positions[a]).normalize()
        };
        // Arms 35° out in the frontal plane, left towards -x.
        let d = arm_direction(&neutral(), LEFT);
        assert!((d - DVec3::new(-35f64.to_radians().sin(), 0.0, -35f64.to_radians().cos())).length() < 1e-12, "{d}");
        let d = arm_direction(&neutral(), RIGHT);
        assert!((d.x - 35f64.to_radians().sin()).abs() < 1e-12);
        // Pure flexion 90 from hanging: straight forward.
        let mut body = Body::default();
        body.arms[LEFT].flexion = 90.0;
        assert!((arm_direction(&body, LEFT) - DVec3::Y).length() < 1e-12);
        // Abduction 160: above the shoulder, out to the left.
        body.arms[LEFT] = Arm { abduction: 160.0, ..Arm::default() };
        let d = arm_direction(&body, LEFT);
        assert!(d.z > 0.9 && d.x < -0.3, "{d}");
        // Humeral rotation reads back as the shoulder's twist coordinate.
        body.arms[LEFT] = Arm { abduction: 80.0, rotation: 75.0, ..Arm::default() };
        let pose = pose_of(&s, &rig, &body, DVec3::ZERO);
        let c = s.joints()[shoulder].dofs.coordinates(pose.rotations[shoulder]);
        assert!((c[2].to_degrees() - 75.0).abs() < 1e-9 && (c[1].to_degrees() + 10.0).abs() < 1e-9, "{c:?}");
    }

    #[test]
    fn frames_stretch_the_routine_and_end_on_the_last_key() {
        let s = Skeleton::default_template().unwrap();
        let config = RoutineConfig::default();
        assert_eq!(Routine::Fast.natural_frames(&config), (Routine::Fast.natural_seconds() * 120.0).round() as usize);
        let short = generate(&s, Routine::Fast, Some(50), &config).unwrap();
        assert_eq!(short.poses.len(), 50);
        let long = generate(&s, Routine::Fast, None, &config).unwrap();
        assert_eq!(short.poses[0], long.poses[0]);
        assert_eq!(short.poses[49], *long.poses.last().unwrap());
        assert!(matches!(generate(&s, Routine::Gym, Some(1), &config), Err(RoutineError::Frames(1))));
    }
}
