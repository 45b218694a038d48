//! Skeleton template, kinematics and per-frame fitting on synthetic data generated from the
//! default template (Herda et al. 2000, §3.1.3 initial fit, §3.1.4 global fit, §4.3.3 gimbal lock,
//! §4.3.4 spine over-determination).

use glam::{DQuat, DVec3, EulerRot};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use skelcap_engine::skeleton::fitting::{target_error_mm, FitConfig, Fitter, Target};
use skelcap_engine::skeleton::kinematics::{forward_kinematics, JointFrames};
use skelcap_engine::skeleton::{rotation_between, Dofs, Pose, RigidMarker, Skeleton};

const KEY_JOINTS: [&str; 13] = [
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

fn template() -> Skeleton {
    Skeleton::default_template().expect("the embedded template is valid")
}

fn index(s: &Skeleton, name: &str) -> usize {
    s.joint_index(name).unwrap_or_else(|| panic!("no joint {name}"))
}

fn rigid_targets(markers: &[RigidMarker], frames: &JointFrames) -> Vec<Target> {
    markers.iter().map(|m| Target::rigid(m.joint, m.offset_in_segment, frames.point(m.joint, m.offset_in_segment))).collect()
}

/// Which spine chain a joint belongs to (position in `spine().chains`), if any.
fn chain_of(s: &Skeleton, j: usize) -> Option<usize> {
    s.spine().chains.iter().position(|c| c.contains(&j))
}

/// A random posture: every moving joint's coordinates drawn uniformly from the given fraction of
/// its range on either side of the neutral pose, the root anywhere near the origin, turned up to
/// ±86° about the vertical and tilted up to ±17°. Spine chains bend
/// uniformly (each joint the same rotation, the chain's total within its first joint's range) and
/// anchored joints stay neutral: the postures the spine regulariser prefers, so exact targets have
/// an exact, unique optimum.
fn random_pose(s: &Skeleton, rng: &mut ChaCha8Rng, moving: &[bool], fraction: f64) -> Pose {
    let mut coordinates = vec![[0.0; 3]; s.len()];
    let mut chain_coordinates: Vec<Option<[f64; 3]>> = vec![None; s.spine().chains.len()];
    for (j, joint) in s.joints().iter().enumerate().skip(1) {
        if !moving[j] || s.spine().anchored.contains(&j) {
            continue;
        }
        let limits = joint.dofs.limits_rad();
        let chain = chain_of(s, j);
        let members = chain.map_or(1, |c| s.spine().chains[c].iter().filter(|&&m| moving[m]).count()) as f64;
        if let Some(Some(c)) = chain.map(|c| chain_coordinates[c]) {
            coordinates[j] = c;
            continue;
        }
        let neutral = joint.dofs.coordinates(DQuat::IDENTITY);
        let mut c = [0.0; 3];
        for (k, [lo, hi]) in limits.iter().enumerate() {
            let (lo, hi) = (neutral[k] + fraction * (lo - neutral[k]), neutral[k] + fraction * (hi - neutral[k]));
            c[k] = if chain.is_some() { rng.random_range(lo..=hi) / members } else { rng.random_range(lo..=hi) };
        }
        if let Some(chain) = chain {
            chain_coordinates[chain] = Some(c);
        }
        coordinates[j] = c;
    }
    let root_rotation = DQuat::from_rotation_z(rng.random_range(-1.5..1.5))
        * DQuat::from_scaled_axis(DVec3::new(rng.random_range(-0.3..0.3), rng.random_range(-0.3..0.3), 0.0));
    let root = DVec3::new(rng.random_range(-800.0..800.0), rng.random_range(-800.0..800.0), rng.random_range(850.0..1050.0));
    Pose::from_coordinates(s, root, root_rotation, &coordinates)
}

fn max_joint_error_mm(a: &JointFrames, b: &JointFrames, joints: impl Iterator<Item = usize>) -> f64 {
    joints.map(|j| (a.positions[j] - b.positions[j]).length()).fold(0.0, f64::max)
}

#[test]
fn template_has_69_rotational_dof_plus_6_for_the_root() {
    let s = template();
    assert_eq!(s.rotational_dof_count(), 69);
    assert_eq!(s.parameter_count(), 69 + 6);
    assert_eq!(s.len() - 1, 33, "articulated joints");
    assert!(matches!(s.joints()[0].dofs, Dofs::Root));
    assert_eq!(s.initial_fit_mask().iter().filter(|a| **a).count(), 1 + 10, "root + the 10 active joints of §3.1.3");
}

#[test]
fn rest_pose_forward_kinematics_reproduces_the_template_offsets() {
    let s = template();
    let frames = forward_kinematics(&s, &Pose::rest(&s)).unwrap();
    for (j, joint) in s.joints().iter().enumerate().skip(1) {
        let p = joint.parent.unwrap();
        assert!((frames.positions[j] - frames.positions[p] - joint.offset).length() < 1e-12, "{}", joint.name);
    }
    // Winter's proportions for the 1.75 m template: shoulder 0.818 H, wrist 0.486 H.
    assert!((frames.positions[index(&s, "l_shoulder")].z - 1431.5).abs() < 1e-9);
    assert!((frames.positions[index(&s, "r_radiocarpal")].z - 850.5).abs() < 1e-9);
}

/// Cold fits (from the neutral pose) of random postures; returns the number recovered to 0.01 mm
/// on the targets, and the worst target and joint errors (mm) among those recovered.
fn cold_fits(
    s: &Skeleton,
    active: &[bool],
    seed: u64,
    trials: usize,
    fraction: f64,
    targets_of: impl Fn(&JointFrames) -> Vec<Target>,
) -> (usize, f64, f64, usize) {
    let mut fitter = Fitter::new(s, active).unwrap();
    let config = FitConfig::default();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut recovered, mut worst_target, mut worst_joint, mut most_iterations) = (0, 0.0f64, 0.0f64, 0);
    for _ in 0..trials {
        let truth = random_pose(s, &mut rng, active, fraction);
        let truth_frames = forward_kinematics(s, &truth).unwrap();
        let targets = targets_of(&truth_frames);
        let mut pose = Pose::rest(s);
        let report = fitter.fit_cold(&targets, &mut pose, &config).unwrap();
        let frames = forward_kinematics(s, &pose).unwrap();
        let target_error = targets.iter().map(|t| target_error_mm(&frames, t)).fold(0.0, f64::max);
        assert!(pose.max_limit_violation_rad(s) < 1e-9);
        // Frozen joints did not move.
        for (j, a) in active.iter().enumerate() {
            assert!(*a || pose.rotations[j] == DQuat::IDENTITY, "{} moved", s.joints()[j].name);
        }
        if target_error < 0.01 {
            recovered += 1;
            worst_target = worst_target.max(target_error);
            worst_joint = worst_joint.max(max_joint_error_mm(&frames, &truth_frames, 0..s.len()));
            most_iterations = most_iterations.max(report.iterations);
        }
    }
    (recovered, worst_target, worst_joint, most_iterations)
}

#[test]
fn initial_fit_recovers_random_postures_from_the_13_key_joints() {
    // §3.1.3: 10 active joints + the root, targets on the 13 located key joints. From the neutral
    // pose; the postures take each joint up to 40 % of its range from neutral. A few postures with
    // a nearly straight elbow fail: the humerus's twist is then invisible in the joint centres and
    // the fit can reach the mirror solution (twist + 180°, flexion reversed) clipped by the limits.
    let s = template();
    let key: Vec<usize> = KEY_JOINTS.iter().map(|n| index(&s, n)).collect();
    let (recovered, worst_target, worst_joint, iterations) =
        cold_fits(&s, &s.initial_fit_mask(), 2000, 50, 0.4, |frames| key.iter().map(|&j| Target::joint(j, frames.positions[j])).collect());
    eprintln!(
        "13 key joints: {recovered}/50 recovered; worst key-joint error {worst_target:.2e} mm, any joint {worst_joint:.2e} mm, \
         at most {iterations} iterations"
    );
    // Measured: 49 of 50. The margin absorbs last-bit differences between maths libraries.
    assert!(recovered >= 47, "{recovered}/50");
    assert!(worst_joint < 0.01, "{worst_joint} mm");
}

#[test]
fn global_fit_recovers_random_postures_from_41_rigid_markers() {
    // §3.1.4 / §4.3.5: all 33 joints + the root, 41 markers rigidly offset in their segments, up to
    // 50 % of each range from neutral, from the neutral pose.
    let s = template();
    let markers = s.default_rigid_markers().unwrap();
    assert_eq!(markers.len(), 41);
    let (recovered, worst_target, worst_joint, iterations) =
        cold_fits(&s, &s.full_mask(), 41, 50, 0.5, |frames| rigid_targets(&markers, frames));
    eprintln!(
        "41 markers: {recovered}/50 recovered; worst marker error {worst_target:.2e} mm, joint {worst_joint:.2e} mm, \
         at most {iterations} iterations"
    );
    // Measured: 49 of 50 (the other stops in a local minimum 142 mm off).
    assert!(recovered >= 47, "{recovered}/50");
    assert!(worst_joint < 0.01, "{worst_joint} mm");
}

/// A smooth synthetic motion at 120 Hz: every joint oscillates inside its range (spine chains
/// uniformly), the root walks and turns a full circle; the left shoulder abducts to 90° and then
/// turns about the horizontal arm and swings through it: the XYZ Euler singularity.
fn gimbal_motion(s: &Skeleton, frames: usize) -> Vec<Pose> {
    let mut rng = ChaCha8Rng::seed_from_u64(90);
    let l_shoulder = index(s, "l_shoulder");
    let waves: Vec<[(f64, f64); 3]> =
        (0..s.len()).map(|_| [0; 3].map(|_| (rng.random_range(0.3..1.0), rng.random_range(0.0..std::f64::consts::TAU)))).collect();
    (0..frames)
        .map(|f| {
            let t = f as f64 / 120.0;
            let mut coordinates = vec![[0.0; 3]; s.len()];
            for (j, joint) in s.joints().iter().enumerate().skip(1) {
                if s.spine().anchored.contains(&j) {
                    continue;
                }
                let chain = chain_of(s, j);
                // Spine chains share the first member's wave so they bend uniformly.
                let wave_joint = chain.map_or(j, |c| s.spine().chains[c][0]);
                let members = chain.map_or(1.0, |c| s.spine().chains[c].len() as f64);
                for (k, [lo, hi]) in joint.dofs.limits_rad().iter().enumerate() {
                    let (frequency, phase) = waves[wave_joint][k];
                    let wave = (std::f64::consts::TAU * frequency * t + phase).sin();
                    coordinates[j][k] = if chain.is_some() {
                        0.35 * wave * lo.abs().min(*hi) / members
                    } else {
                        0.5 * (lo + hi) + 0.35 * 0.5 * (hi - lo) * wave
                    };
                }
            }
            // Left shoulder (coordinates relative to the arm abducted 90°): from hanging (s2 = -90°)
            // to abducted (s2 = 0) in 0.6 s, then twist ±60° about the arm while swinging ±25°
            // horizontally through the abducted position.
            let ramp = (t / 0.6).min(1.0);
            let smooth = ramp * ramp * (3.0 - 2.0 * ramp);
            let after = (t - 0.6).max(0.0);
            coordinates[l_shoulder] = [
                25f64.to_radians() * (std::f64::consts::TAU * 0.7 * after).sin(),
                (-90.0 + 90.0 * smooth).to_radians(),
                60f64.to_radians() * (std::f64::consts::TAU * 0.9 * after).sin(),
            ];
            let root_rotation = DQuat::from_rotation_z(std::f64::consts::PI * t) * DQuat::from_rotation_x(0.1 * (3.0 * t).sin());
            let root = DVec3::new(1000.0 * t, 200.0 * (2.0 * t).sin(), 980.0 + 20.0 * (6.0 * t).sin());
            Pose::from_coordinates(s, root, root_rotation, &coordinates)
        })
        .collect()
}

#[test]
fn warm_started_tracking_through_euler_gimbal_lock_has_no_jumps() {
    let s = template();
    let markers = s.default_rigid_markers().unwrap();
    let truth = gimbal_motion(&s, 240);
    let l_shoulder = index(&s, "l_shoulder");

    // The truth does pass through the XYZ Euler singularity (middle angle ±90°), where Euler
    // angles of the same smooth motion jump.
    let euler: Vec<(f64, f64, f64)> = truth.iter().map(|p| p.rotations[l_shoulder].to_euler(EulerRot::XYZ)).collect();
    let closest_to_lock = euler.iter().map(|e| (90.0 - e.1.to_degrees().abs()).abs()).fold(f64::MAX, f64::min);
    let euler_jump = euler
        .windows(2)
        .map(|w| (w[1].0 - w[0].0).abs().max((w[1].2 - w[0].2).abs()).to_degrees())
        .map(|d| d.min(360.0 - d))
        .fold(0.0, f64::max);
    eprintln!("truth: {closest_to_lock:.3} deg from Euler lock; Euler angles jump by {euler_jump:.1} deg between frames");
    assert!(closest_to_lock < 1.0);
    assert!(euler_jump > 10.0, "Euler angles would have jumped by {euler_jump} deg");

    let mut fitter = Fitter::new(&s, &s.full_mask()).unwrap();
    let config = FitConfig::default();
    let mut pose = Pose::rest(&s);
    let mut fitted: Vec<Pose> = Vec::with_capacity(truth.len());
    let mut iterations = Vec::with_capacity(truth.len());
    for (f, frame) in truth.iter().enumerate() {
        let frames = forward_kinematics(&s, frame).unwrap();
        let targets = rigid_targets(&markers, &frames);
        // The first frame from the neutral pose, every other one warm-started from the previous.
        let report = if f == 0 { fitter.fit_cold(&targets, &mut pose, &config) } else { fitter.fit(&targets, &mut pose, &config) };
        let report = report.unwrap();
        iterations.push(report.iterations);
        fitted.push(pose.clone());
    }
    let (mut worst_error, mut worst_extra_jump, mut worst_jump) = (0.0f64, f64::MIN, 0.0f64);
    for f in 0..truth.len() {
        for j in 0..s.len() {
            worst_error = worst_error.max(rotation_between(fitted[f].rotations[j], truth[f].rotations[j]).to_degrees());
            if f > 0 {
                let fit_jump = rotation_between(fitted[f - 1].rotations[j], fitted[f].rotations[j]).to_degrees();
                let truth_jump = rotation_between(truth[f - 1].rotations[j], truth[f].rotations[j]).to_degrees();
                worst_extra_jump = worst_extra_jump.max(fit_jump - truth_jump);
                worst_jump = worst_jump.max(fit_jump);
            }
        }
    }
    iterations.sort_unstable();
    eprintln!(
        "tracking: worst rotation error {worst_error:.2e} deg, largest frame-to-frame turn {worst_jump:.2} deg \
         ({worst_extra_jump:.2e} deg more than the truth's), median {} iterations/frame (first frame {})",
        iterations[iterations.len() / 2],
        iterations[iterations.len() - 1]
    );
    assert!(worst_extra_jump < 10.0, "{worst_extra_jump} deg");
    assert!(worst_error < 0.01, "fitted rotations follow the truth: {worst_error} deg");
}

#[test]
fn joint_limits_are_respected_when_the_markers_ask_for_more() {
    let s = template();
    let markers = s.default_rigid_markers().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut truth = random_pose(&s, &mut rng, &s.full_mask(), 0.3);
    // Beyond the limits: knee hyperextended 40° (limit 10), elbow 40° past straight (limit -10),
    // hip abducted 80° (limit 45) and ankle dorsiflexed 45° (limit 20).
    let set = |pose: &mut Pose, name: &str, c: [f64; 3]| {
        let j = index(&s, name);
        pose.rotations[j] = s.joints()[j].dofs.from_coordinates(c.map(f64::to_radians));
    };
    set(&mut truth, "l_knee", [40.0, 0.0, 0.0]);
    set(&mut truth, "r_elbow", [-40.0, 10.0, 0.0]);
    set(&mut truth, "l_hip", [20.0, 80.0, 0.0]);
    set(&mut truth, "r_talocrural", [45.0, 0.0, 0.0]);
    assert!(truth.max_limit_violation_rad(&s).to_degrees() > 34.0);
    let truth_frames = forward_kinematics(&s, &truth).unwrap();
    let targets = rigid_targets(&markers, &truth_frames);

    let mut fitter = Fitter::new(&s, &s.full_mask()).unwrap();
    let mut pose = Pose::rest(&s);
    let report = fitter.fit_cold(&targets, &mut pose, &FitConfig::default()).unwrap();
    let violation = pose.max_limit_violation_rad(&s).to_degrees();
    let coordinate = |pose: &Pose, name: &str, k: usize| {
        let j = index(&s, name);
        s.joints()[j].dofs.coordinates(pose.rotations[j])[k].to_degrees()
    };
    let frames = forward_kinematics(&s, &pose).unwrap();
    let squared_error = |frames: &JointFrames| targets.iter().map(|t| target_error_mm(frames, t).powi(2)).sum::<f64>();
    // The obvious feasible answer, the truth clamped into the limits, fits worse than the fit.
    let mut clamped = truth.clone();
    clamped.clamp_to_limits(&s);
    let (fit_error, clamped_error) = (squared_error(&frames), squared_error(&forward_kinematics(&s, &clamped).unwrap()));
    eprintln!(
        "limits: violation {violation:.2e} deg, knee {:.3}, elbow {:.3}, hip abduction {:.3}, ankle {:.3} deg; \
         squared marker error {fit_error:.0} mm² (clamped truth {clamped_error:.0} mm²), {} iterations",
        coordinate(&pose, "l_knee", 0),
        coordinate(&pose, "r_elbow", 0),
        coordinate(&pose, "l_hip", 1),
        coordinate(&pose, "r_talocrural", 0),
        report.iterations,
    );
    assert!(violation < 1e-9, "{violation} deg outside the limits");
    assert!((coordinate(&pose, "l_knee", 0) - 10.0).abs() < 0.01);
    assert!((coordinate(&pose, "r_elbow", 0) + 10.0).abs() < 0.01);
    assert!((coordinate(&pose, "l_hip", 1) - 45.0).abs() < 0.01);
    assert!((coordinate(&pose, "r_talocrural", 0) - 20.0).abs() < 0.01);
    assert!(fit_error < 0.5 * clamped_error, "{fit_error} vs {clamped_error}");

    // Without limits the same fit reproduces the impossible posture.
    let mut free = Pose::rest(&s);
    let config = FitConfig { enforce_limits: false, ..FitConfig::default() };
    fitter.fit_cold(&targets, &mut free, &config).unwrap();
    let frames = forward_kinematics(&s, &free).unwrap();
    let worst = targets.iter().map(|t| target_error_mm(&frames, t)).fold(0.0, f64::max);
    assert!(worst < 0.01, "{worst} mm");
    assert!((coordinate(&free, "l_knee", 0) - 40.0).abs() < 0.01);
}

#[test]
fn spine_regulariser_removes_twist_the_torso_markers_cannot_see() {
    let s = template();
    let markers = s.default_rigid_markers().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(434);
    let truth = random_pose(&s, &mut rng, &s.full_mask(), 0.5);
    let truth_frames = forward_kinematics(&s, &truth).unwrap();
    let targets = rigid_targets(&markers, &truth_frames);
    // Twist the vl5 and vl1 segments about their own long axes and untwist the joints above them:
    // vl3 sits on vl5's axis (vt10 on vl1's) and no marker rides those two segments, so the
    // markers are exactly unchanged.
    let mut start = truth.clone();
    for (lower, upper, twist_deg) in [("vl5", "vl3", 20.0f64), ("vl1", "vt10", 10.0)] {
        let twist = DQuat::from_rotation_z(twist_deg.to_radians());
        let (l, u) = (index(&s, lower), index(&s, upper));
        start.rotations[l] *= twist;
        start.rotations[u] = twist.conjugate() * start.rotations[u];
    }
    let start_frames = forward_kinematics(&s, &start).unwrap();
    let unchanged = targets.iter().map(|t| target_error_mm(&start_frames, t)).fold(0.0, f64::max);
    assert!(unchanged < 1e-9, "the twists must be invisible to the markers: {unchanged} mm");
    let trunk = &s.spine().chains[0];
    let worst_twist_error = |pose: &Pose| {
        trunk
            .iter()
            .map(|&j| {
                let twist = |p: &Pose| s.joints()[j].dofs.coordinates(p.rotations[j])[2];
                (twist(pose) - twist(&truth)).abs().to_degrees()
            })
            .fold(0.0, f64::max)
    };
    let mut fitter = Fitter::new(&s, &s.full_mask()).unwrap();

    let mut with = start.clone();
    fitter.fit(&targets, &mut with, &FitConfig::default()).unwrap();
    let mut without = start.clone();
    fitter.fit(&targets, &mut without, &FitConfig { spine_stiffness_mm_per_rad: 0.0, ..FitConfig::default() }).unwrap();
    let (with_error, without_error) = (worst_twist_error(&with), worst_twist_error(&without));
    eprintln!("spine twist error: {with_error:.2e} deg with the regulariser, {without_error:.2} deg without");
    assert!(with_error < 0.01, "{with_error} deg");
    assert!(without_error > 9.0, "{without_error} deg: the twist was not invisible after all");
    let frames = forward_kinematics(&s, &with).unwrap();
    let worst = targets.iter().map(|t| target_error_mm(&frames, t)).fold(0.0, f64::max);
    assert!(worst < 0.01, "{worst} mm");
}

#[test]
fn sphere_marker_model_is_fitted_from_a_warm_start() {
    // §3.1.4's marker model: each marker on a sphere around its joint. From the truth perturbed by
    // up to 2° on every coordinate (about a frame of fast motion at 120 Hz) and 10 mm at the root,
    // the fit puts every marker back on its sphere (the spheres alone do not fix the pose, so only
    // the residuals are checked).
    let s = template();
    let markers = s.default_rigid_markers().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let truth = random_pose(&s, &mut rng, &s.full_mask(), 0.4);
    let truth_frames = forward_kinematics(&s, &truth).unwrap();
    let targets: Vec<Target> = markers
        .iter()
        .map(|m| Target::sphere(m.joint, m.offset_in_segment.length(), truth_frames.point(m.joint, m.offset_in_segment)))
        .collect();
    let mut coordinates = truth.coordinates(&s);
    for (joint, c) in s.joints().iter().zip(coordinates.iter_mut()) {
        for (k, [lo, hi]) in joint.dofs.limits_rad().iter().enumerate() {
            c[k] = (c[k] + rng.random_range(-2f64..2.0).to_radians()).clamp(*lo, *hi);
        }
    }
    let mut pose = Pose::from_coordinates(&s, truth.root_translation + DVec3::new(10.0, -5.0, 3.0), truth.root_rotation(), &coordinates);
    let before = forward_kinematics(&s, &pose).unwrap();
    let start_error = targets.iter().map(|t| target_error_mm(&before, t)).fold(0.0, f64::max);
    let report = Fitter::new(&s, &s.full_mask()).unwrap().fit(&targets, &mut pose, &FitConfig::default()).unwrap();
    let frames = forward_kinematics(&s, &pose).unwrap();
    let worst = targets.iter().map(|t| target_error_mm(&frames, t)).fold(0.0, f64::max);
    eprintln!("spheres: worst |distance - radius| {start_error:.1} mm at the start, {worst:.2e} mm after {} iterations", report.iterations);
    assert!(start_error > 10.0);
    assert!(worst < 0.01, "{worst} mm");
}
