//! BVH export: a generated routine written as BVH reads back, in an independent reader, as the
//! same joints in the same places, turned Y up and scaled to the file's unit. The third-party
//! reader is `bvhio` from PyPI (pip install bvhio==1.5.4), run through `python3`; it is skipped
//! with a message when the module is missing, unless `SKELCAP_REQUIRE_PYTHON_READERS=1`, when that
//! is a failure. A second check re-implements the BVH reading in the test itself, so the rotation
//! convention is checked even without Python. (`tests/capture_cli.rs` checks the motion.bvh of a
//! real capture against its joints.csv with bvhio too.)

#[path = "common/bvh_reader.rs"]
mod bvh_reader;

use glam::{DQuat, DVec3};
use skelcap_engine::export::bvh::{self, from_euler_zxy_deg, vector_in_bvh, BvhConfig, BvhUnits};
use skelcap_engine::skeleton::kinematics::forward_kinematics;
use skelcap_engine::skeleton::{Anthropometry, Pose, Skeleton};
use skelcap_sim::simulate::routines::{self, Routine, RoutineConfig};

/// A subject different from the template: the template scaled to 1.85 m.
fn tall_subject() -> Skeleton {
    let template = Skeleton::default_template().unwrap();
    let table = Anthropometry::default_table(&template).unwrap();
    template.scaled(&table, &[], Some(1850.0)).unwrap()
}

/// The fast routine at its natural length on the template, in m and in cm, and the gym
/// compressed to 1500 frames on a taller subject, in mm (hip flexion reaches 90°, the Euler
/// order's singular angle).
fn cases() -> Vec<(&'static str, Skeleton, Vec<Pose>, BvhUnits)> {
    let config = RoutineConfig::default();
    let template = Skeleton::default_template().unwrap();
    let fast = routines::generate(&template, Routine::Fast, None, &config).unwrap().poses;
    let tall = tall_subject();
    let gym = routines::generate(&tall, Routine::Gym, Some(1500), &config).unwrap().poses;
    vec![
        ("fast-m.bvh", template.clone(), fast.clone(), BvhUnits::Metres),
        ("fast-cm.bvh", template, fast, BvhUnits::Centimetres),
        ("gym-mm.bvh", tall, gym, BvhUnits::Millimetres),
    ]
}

/// Our forward kinematics (Z up, mm) as the BVH should hold it: Y up, in `units`.
fn expected_in_bvh(skeleton: &Skeleton, pose: &Pose, units: BvhUnits) -> Vec<DVec3> {
    let world = forward_kinematics(skeleton, pose).unwrap();
    world.positions.iter().map(|&p| vector_in_bvh(p) / units.mm_per_unit()).collect()
}

#[test]
fn bvhio_reads_our_joints_turned_y_up_in_the_files_unit() {
    let dir = tempfile::tempdir().unwrap();
    for (name, skeleton, poses, units) in cases() {
        let path = dir.path().join(name);
        bvh::write_bvh(&path, &skeleton, &poses, 120.0, units, &BvhConfig::default()).unwrap();
        let Some(read) = bvh_reader::read_with_bvhio(&path) else { return };
        assert_eq!(read.joints.len(), skeleton.len(), "{name}");
        assert_eq!(read.frames, poses.len(), "{name}");
        assert!((read.frame_time - 1.0 / 120.0).abs() < 1e-8);
        let index: Vec<usize> = read.joints.iter().map(|n| skeleton.joint_index(n).unwrap()).collect();
        assert_eq!(read.positions.len(), poses.len());
        let root = skeleton.joint_index("humanoid_root").unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let motion: Vec<&str> = text.lines().skip_while(|l| !l.starts_with("Frame Time")).skip(1).collect();
        let mm = units.mm_per_unit();
        let (mut worst, mut worst_height): (f64, f64) = (0.0, 0.0);
        for ((pose, frame), line) in poses.iter().zip(&read.positions).zip(&motion) {
            let expected = expected_in_bvh(&skeleton, pose, units);
            for (k, theirs) in frame.iter().enumerate() {
                worst = worst.max(theirs.distance(expected[index[k]]) * mm);
            }
            // The root's height above the floor (z = 0 in our world) is its Y channel, and
            // bvhio's world Y of the root.
            let height = pose.root_translation.z / mm;
            let y_channel: f64 = line.split_whitespace().nth(1).unwrap().parse().unwrap();
            let bvhio_root_y = frame[read.joints.iter().position(|n| n == "humanoid_root").unwrap()].y;
            worst_height = worst_height.max((y_channel - height).abs() * mm).max((bvhio_root_y - height).abs() * mm);
            assert_eq!(root, skeleton.joint_index(&read.joints[0]).unwrap(), "the root comes first");
        }
        eprintln!(
            "{name}: bvhio's forward kinematics of {} joints x {} frames, Y up in {}: worst joint {worst:.4} mm from ours; root height = Y channel within {worst_height:.4} mm",
            read.joints.len(),
            poses.len(),
            units.as_str()
        );
        // bvhio computes in single precision: about 1e-4 mm at 2 m, 1e-3 mm in metres.
        assert!(worst < 0.05, "{name}: worst {worst} mm (float32 rounding should be far smaller)");
        assert!(worst_height < 0.01, "{name}: root height off by {worst_height} mm");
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
            let expected = expected_in_bvh(&skeleton, pose, units);
            for (n, p) in names.iter().zip(world) {
                worst = worst.max(p.distance(expected[skeleton.joint_index(n).unwrap()]) * mm);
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
