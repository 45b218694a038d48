//! Subject calibration (§3.1.2-3.1.4) on a synthetic gym with exact truth: a subject skeleton
//! (the template rescaled to other limb lengths) moves every limb through a wide range; its 41
//! Vicon markers ride rigidly on their segments, observed with 0.3 mm noise. The calibration,
//! given only the markers and their label joints, must recover the limb lengths, the key joints
//! and the marker-to-joint distances.

use glam::{DQuat, DVec3};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use skelcap_engine::calibration::joint_localisation::KEY_JOINTS;
use skelcap_engine::calibration::{calibrate, CalibrationConfig};
use skelcap_engine::io::trajectories::{Ident, MarkerSample, Source, Trajectories};
use skelcap_engine::skeleton::kinematics::forward_kinematics;
use skelcap_engine::skeleton::markerset::MarkerSet;
use skelcap_engine::skeleton::{Anthropometry, Pose, SegmentLength, Skeleton};

fn subject(template: &Skeleton) -> Skeleton {
    let table = Anthropometry::default_table(template).unwrap();
    let limb = |from: &str, to: &str, length_mm: f64| SegmentLength { from: from.into(), to: to.into(), length_mm };
    let measured = [
        limb("l_hip", "l_knee", 452.0),
        limb("r_hip", "r_knee", 452.0),
        limb("l_knee", "l_talocrural", 431.0),
        limb("r_knee", "r_talocrural", 431.0),
        limb("l_shoulder", "l_elbow", 318.0),
        limb("r_shoulder", "r_elbow", 318.0),
        limb("l_elbow", "l_radiocarpal", 262.0),
        limb("r_elbow", "r_radiocarpal", 262.0),
    ];
    template.scaled(&table, &measured, None).unwrap()
}

/// A gym: each limb in turn (with a little of everything else) through a wide, limit-respecting
/// range, 100 frames per exercise at 120 Hz.
fn gym_pose(skeleton: &Skeleton, f: usize) -> Pose {
    let t = f as f64 / 120.0;
    let mut c = vec![[0.0f64; 3]; skeleton.len()];
    let set = |c: &mut Vec<[f64; 3]>, name: &str, v: [f64; 3]| c[skeleton.joint_index(name).unwrap()] = v;
    let phase = (f / 150) % 8;
    let w = |k: f64| (t * k).sin();
    let deg = |d: f64| d.to_radians();
    for side in ["l_", "r_"] {
        let sign = if side == "l_" { 1.0 } else { -1.0 };
        let arm = phase == 0 || phase == 4 || (phase == 1 && side == "r_");
        let leg = phase == 2 || phase == 5 || (phase == 3 && side == "r_");
        let a = if arm { 1.0 } else { 0.25 };
        let l = if leg { 1.0 } else { 0.2 };
        set(&mut c, &format!("{side}shoulder"), [deg(40.0 + 50.0 * a * w(1.3)), sign * deg(30.0 * a * w(0.9)), deg(35.0 * a * w(1.7))]);
        set(&mut c, &format!("{side}elbow"), [deg(70.0 + 60.0 * a * w(2.1)), deg(50.0 * a * w(1.1)), 0.0]);
        set(&mut c, &format!("{side}radiocarpal"), [deg(-5.0 + 50.0 * a * w(2.6)), deg(-5.0 + 15.0 * a * w(1.9)), 0.0]);
        set(&mut c, &format!("{side}hip"), [deg(40.0 + 45.0 * l * w(1.2)), sign * deg(5.0 + 20.0 * l * w(0.8)), deg(30.0 * l * w(1.5))]);
        set(&mut c, &format!("{side}knee"), [deg(-60.0 - 50.0 * l * w(1.9)), 0.0, 0.0]);
        set(&mut c, &format!("{side}talocrural"), [deg(-15.0 + 25.0 * l * w(2.3)), 0.0, 0.0]);
    }
    let s = if phase == 6 { 1.0 } else { 0.2 };
    set(&mut c, "vl5", [deg(15.0 * s * w(1.1)), deg(10.0 * s * w(0.7)), deg(15.0 * s * w(0.9))]);
    set(&mut c, "vt10", [deg(10.0 * s * w(1.3)), deg(5.0 * s * w(0.6)), deg(10.0 * s * w(1.0))]);
    set(&mut c, "sacroiliac", [deg(8.0 * s * w(1.4)), deg(4.0 * s * w(0.5)), deg(6.0 * s * w(1.2))]);
    let rest = skeleton.joints()[0].offset;
    let root_rotation = DQuat::from_rotation_z(0.3 * (t * 0.4).sin());
    Pose::from_coordinates(skeleton, rest + DVec3::new(50.0 * (t * 0.5).sin(), 30.0 * (t * 0.3).cos(), 0.0), root_rotation, &c)
}

#[test]
fn calibration_recovers_limbs_key_joints_and_marker_distances() {
    let template = Skeleton::default_template().unwrap();
    let truth = subject(&template);
    let rigid = truth.default_rigid_markers().unwrap();
    let set = MarkerSet::cmu41().unwrap();
    let names: Vec<String> = rigid.iter().map(|m| m.name.clone()).collect();
    let label_joints: Vec<String> = names.iter().map(|n| set.marker(n).expect("cmu41 marker").joint.clone()).collect();
    let frames = 1200;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let noise = Normal::new(0.0, 0.3).unwrap();
    let mut trajectories = Trajectories::new(names.clone(), 0, frames, 120.0);
    let mut truth_joints = Vec::new();
    for f in 0..frames {
        let fk = forward_kinematics(&truth, &gym_pose(&truth, f)).unwrap();
        for (m, marker) in rigid.iter().enumerate() {
            let p = fk.point(marker.joint, marker.offset_in_segment)
                + DVec3::new(noise.sample(&mut rng), noise.sample(&mut rng), noise.sample(&mut rng));
            trajectories.set(f, m, Some(MarkerSample { position: p, source: Source::Trinocular, ident: Ident::Tracked, views: 4 }));
        }
        truth_joints.push(fk);
    }
    let table = Anthropometry::default_table(&template).unwrap();
    let result = calibrate(&trajectories, &label_joints, &template, &table, &CalibrationConfig::default(), &mut |_, _, _| true).unwrap();
    eprintln!(
        "groups: {:?}",
        result.localisation.groups.iter().map(|g| g.iter().map(|&m| names[m].as_str()).collect::<Vec<_>>()).collect::<Vec<_>>()
    );
    for fit in &result.joint_fits {
        eprintln!(
            "{:14} {:11} frames {:5} residual {:6.2} mm  rom {:6.1}°  {:?}",
            fit.joint, fit.method, fit.frames_used, fit.residual_rms_mm, fit.range_of_motion_deg, fit.problem
        );
    }
    for (k, key) in KEY_JOINTS.iter().enumerate() {
        let j = truth.joint_index(key).unwrap();
        let errors: Vec<f64> =
            (0..frames).filter_map(|f| result.localisation.centres[f][k].map(|c| (c - truth_joints[f].positions[j]).length())).collect();
        let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len().max(1) as f64).sqrt();
        eprintln!("located {key:14} RMS {rms:6.2} mm over {} frames", errors.len());
    }
    // Limb lengths within 1%.
    for limb in &result.limbs {
        let (a, b) = (truth.joint_index(&limb.from).unwrap(), truth.joint_index(&limb.to).unwrap());
        let rest = truth.rest_positions();
        let true_length = (rest[a] - rest[b]).length();
        let fitted = {
            let r = result.skeleton.rest_positions();
            (r[result.skeleton.joint_index(&limb.from).unwrap()] - r[result.skeleton.joint_index(&limb.to).unwrap()]).length()
        };
        let error = (fitted - true_length).abs() / true_length * 100.0;
        eprintln!(
            "{}-{}: measured {:.1}, fitted {:.1}, truth {:.1} mm ({error:.2}%)",
            limb.from, limb.to, limb.length_mm, fitted, true_length
        );
        assert!(error < 1.0, "{}-{} off by {error:.2}%", limb.from, limb.to);
    }
    // The 13 key joints of the fitted skeleton within 10 mm RMS over the take.
    let mut worst = 0.0f64;
    for key in KEY_JOINTS {
        let (jt, jf) = (truth.joint_index(key).unwrap(), result.skeleton.joint_index(key).unwrap());
        let (mut sq, mut n) = (0.0, 0);
        for (f, pose) in result.poses.iter().enumerate() {
            let Some(pose) = pose else { continue };
            let fk = forward_kinematics(&result.skeleton, pose).unwrap();
            sq += (fk.positions[jf] - truth_joints[f].positions[jt]).length_squared();
            n += 1;
        }
        let rms = (sq / n as f64).sqrt();
        eprintln!("{key:14} RMS {rms:6.2} mm over {n} frames");
        worst = worst.max(rms);
    }
    assert!(worst <= 10.0, "worst key joint RMS {worst:.2} mm");
    // Marker-to-joint distances within 3 mm.
    for (m, model) in result.markers.iter().enumerate() {
        let j = truth.joint_index(&label_joints[m]).unwrap();
        let mut d: Vec<f64> =
            (0..frames).map(|f| (trajectories.get(f, m).unwrap().position - truth_joints[f].positions[j]).length()).collect();
        d.sort_by(|a, b| a.total_cmp(b));
        let truth_radius = d[d.len() / 2];
        assert!(
            (model.sphere_radius_mm - truth_radius).abs() < 3.0,
            "{}: radius {:.1} vs truth {:.1}",
            model.name,
            model.sphere_radius_mm,
            truth_radius
        );
    }
}
