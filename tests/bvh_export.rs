//! BVH export: a generated routine written as BVH reads back, in an independent reader, as the
//! same joints in the same places. The third-party reader is `bvhio` from PyPI (pip install
//! bvhio==1.5.4), run through `python3`; it is skipped with a message when the module is missing,
//! unless `SKELCAP_REQUIRE_PYTHON_READERS=1`, when that is a failure. A second check re-implements
//! the BVH reading in the test itself, so the rotation convention is checked even without Python.

use std::process::Command;

#[path = "common/bvh_reader.rs"]
mod bvh_reader;

use glam::{DQuat, DVec3};
use skelcap_engine::export::bvh::{self, from_euler_zxy_deg, BvhConfig};
use skelcap_engine::io::take::Units;
use skelcap_engine::skeleton::kinematics::forward_kinematics;
use skelcap_engine::skeleton::{Anthropometry, Pose, Skeleton};
use skelcap_sim::simulate::routines::{self, Routine, RoutineConfig};

/// Reads a BVH with bvhio and prints, as JSON, the joints in hierarchy order, the frame count,
/// the frame time and every joint's world position in every frame after bvhio's own forward
/// kinematics.
const BVHIO_SCRIPT: &str = r#"
import sys, json
import bvhio
root = bvhio.readAsHierarchy(sys.argv[1])
joints = [j for j, _, _ in root.layout()]
header = bvhio.readAsBvh(sys.argv[1], loadKeyFrames=False)
positions = []
for f in range(header.FrameCount):
    root.loadPose(f)
    positions.append([[float(c) for c in j.PositionWorld] for j in joints])
print(json.dumps({"joints": [j.Name for j in joints], "frames": header.FrameCount,
                  "frame_time": header.FrameTime, "positions": positions}))
"#;

fn python_module_available(module: &str) -> bool {
    let available = Command::new("python3").args(["-c", &format!("import {module}")]).output().map(|o| o.status.success()).unwrap_or(false);
    if !available {
        let message = format!("python3 module `{module}` not importable (pip install bvhio==1.5.4)");
        if std::env::var("SKELCAP_REQUIRE_PYTHON_READERS").as_deref() == Ok("1") {
            panic!("SKELCAP_REQUIRE_PYTHON_READERS=1 but {message}");
        }
        eprintln!("skipping: {message}");
    }
    available
}

/// A subject different from the template: the template scaled to 1.85 m.
fn tall_subject() -> Skeleton {
    let template = Skeleton::default_template().unwrap();
    let table = Anthropometry::default_table(&template).unwrap();
    template.scaled(&table, &[], Some(1850.0)).unwrap()
}

/// The fast routine at its natural length on the template, and the gym compressed to 1500 frames
/// on a taller subject (hip flexion reaches 90°, the Euler order's singular angle).
fn cases() -> Vec<(&'static str, Skeleton, Vec<Pose>, Units)> {
    let config = RoutineConfig::default();
    let template = Skeleton::default_template().unwrap();
    let fast = routines::generate(&template, Routine::Fast, None, &config).unwrap().poses;
    let tall = tall_subject();
    let gym = routines::generate(&tall, Routine::Gym, Some(1500), &config).unwrap().poses;
    vec![("fast.bvh", template, fast, Units::Metres), ("gym.bvh", tall, gym, Units::Millimetres)]
}

#[test]
fn bvhio_reads_our_joints_frames_and_positions() {
    if !python_module_available("bvhio") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    for (name, skeleton, poses, units) in cases() {
        let path = dir.path().join(name);
        bvh::write_bvh(&path, &skeleton, &poses, 120.0, units, &BvhConfig::default()).unwrap();
        let output = Command::new("python3").arg("-c").arg(BVHIO_SCRIPT).arg(&path).output().unwrap();
        assert!(output.status.success(), "bvhio failed on {name}: {}", String::from_utf8_lossy(&output.stderr));
        let json: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
        let names: Vec<&str> = json["joints"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
        assert_eq!(names.len(), skeleton.len(), "{name}");
        assert_eq!(json["frames"].as_u64(), Some(poses.len() as u64), "{name}");
        assert!((json["frame_time"].as_f64().unwrap() - 1.0 / 120.0).abs() < 1e-8);
        let index: Vec<usize> = names.iter().map(|n| skeleton.joint_index(n).unwrap()).collect();
        let mm = units.mm_per_unit();
        let frames = json["positions"].as_array().unwrap();
        assert_eq!(frames.len(), poses.len());
        let mut worst: f64 = 0.0;
        for (pose, frame) in poses.iter().zip(frames) {
            let ours = forward_kinematics(&skeleton, pose).unwrap();
            for (k, p) in frame.as_array().unwrap().iter().enumerate() {
                let p = p.as_array().unwrap();
                let theirs = DVec3::new(p[0].as_f64().unwrap(), p[1].as_f64().unwrap(), p[2].as_f64().unwrap()) * mm;
                worst = worst.max(theirs.distance(ours.positions[index[k]]));
            }
        }
        eprintln!("{name}: {} joints x {} frames, worst joint {worst:.4} mm from our forward kinematics", names.len(), poses.len());
        // bvhio computes in single precision: about 1e-4 mm at 2 m.
        assert!(worst < 1.0, "{name}: worst {worst} mm");
        assert!(worst < 0.05, "{name}: worst {worst} mm (float32 rounding should be far smaller)");
    }
}

#[test]
fn the_bvh_read_back_by_hand_matches_forward_kinematics_to_a_micrometre() {
    for (name, skeleton, poses, units) in cases() {
        let text = bvh::to_bvh(&skeleton, &poses, 120.0, units, &BvhConfig::default()).unwrap();
        let read = bvh_reader::read_bvh(&text);
        let (names, worlds) = (read.names.clone(), read.world_positions());
        assert_eq!(names.len(), skeleton.len());
        assert_eq!(worlds.len(), poses.len());
        let mm = units.mm_per_unit();
        let mut worst: f64 = 0.0;
        for (pose, world) in poses.iter().zip(&worlds) {
            let ours = forward_kinematics(&skeleton, pose).unwrap();
            for (n, p) in names.iter().zip(world) {
                worst = worst.max((*p * mm).distance(ours.positions[skeleton.joint_index(n).unwrap()]));
            }
        }
        eprintln!("{name}: worst {worst:.2e} mm");
        // Offsets and positions are written to 1 µm, angles to 1e-6°.
        assert!(worst < 1e-3, "{name}: worst {worst} mm");
    }
    // The channel convention on one joint: Zrotation Xrotation Yrotation = Rz Rx Ry.
    let q = from_euler_zxy_deg([10.0, 20.0, 30.0]);
    let expected = DQuat::from_rotation_z(10f64.to_radians())
        * DQuat::from_rotation_x(20f64.to_radians())
        * DQuat::from_rotation_y(30f64.to_radians());
    assert!((q - expected).length() < 1e-14);
}
