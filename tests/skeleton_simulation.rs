//! Skeleton-driven synthetic takes: a subject skeleton from an ASF file performs the gym or the
//! fast routine with rigidly attached markers; the truth folder holds the joints' true positions
//! and bone lengths, and `skelcap evaluate` scores joints against them.

use std::path::Path;
use std::process::Command;

use glam::DVec3;
use skelcap_engine::io::take::{FrameRange, Take, Units};
use skelcap_engine::skeleton::kinematics::forward_kinematics;
use skelcap_engine::skeleton::markerset::MarkerSet;
use skelcap_engine::skeleton::Skeleton;
use skelcap_sim::asf::{subject_from_asf, AsfSkeleton};
use skelcap_sim::evaluate::{self, EvaluateConfig, JointTrack, JointTruth, Truth, KEY_JOINTS};
use skelcap_sim::simulate::{
    self, routines, subject_markers, Rig, Routine, RoutineConfig, SimulationConfig, SimulationSetup, SkeletonTake, TakeInfo,
};

#[path = "common/shared_data.rs"]
mod shared_data;

/// A CMU-style ASF with the bones the mapping needs (lengths in inches, `length 1.0`), for tests
/// that must run without the shared data: a subject with 400 mm thighs and 300 mm upper arms.
fn synthetic_asf() -> String {
    let inch = |mm: f64| mm / 25.4;
    // name, direction (Y up, +X left), length mm
    let bones: [(&str, [f64; 3], f64); 26] = [
        ("lhipjoint", [0.7, -0.62, 0.35], 150.0),
        ("lfemur", [0.34, -0.94, 0.0], 400.0),
        ("ltibia", [0.34, -0.94, 0.0], 410.0),
        ("lfoot", [0.07, -0.18, 0.98], 125.0),
        ("ltoes", [0.0, 0.0, 1.0], 60.0),
        ("rhipjoint", [-0.7, -0.62, 0.35], 150.0),
        ("rfemur", [-0.34, -0.94, 0.0], 400.0),
        ("rtibia", [-0.34, -0.94, 0.0], 410.0),
        ("rfoot", [-0.07, -0.18, 0.98], 125.0),
        ("rtoes", [0.0, 0.0, 1.0], 60.0),
        ("lowerback", [0.0, 1.0, 0.0], 120.0),
        ("upperback", [0.0, 1.0, 0.0], 120.0),
        ("thorax", [0.0, 1.0, 0.0], 120.0),
        ("lowerneck", [0.0, 1.0, 0.0], 100.0),
        ("upperneck", [0.0, 1.0, 0.0], 100.0),
        ("head", [0.0, 1.0, 0.0], 110.0),
        ("lclavicle", [0.92, 0.39, 0.0], 200.0),
        ("lhumerus", [1.0, 0.0, 0.0], 300.0),
        ("lradius", [1.0, 0.0, 0.0], 180.0),
        ("lwrist", [1.0, 0.0, 0.0], 90.0),
        ("rclavicle", [-0.92, 0.39, 0.0], 200.0),
        ("rhumerus", [-1.0, 0.0, 0.0], 300.0),
        ("rradius", [-1.0, 0.0, 0.0], 180.0),
        ("rwrist", [-1.0, 0.0, 0.0], 90.0),
        ("lhand", [1.0, 0.0, 0.0], 40.0),
        ("rhand", [-1.0, 0.0, 0.0], 40.0),
    ];
    let mut s = String::from(":version 1.10\n:name SYNTH\n:units\n  mass 1.0\n  length 1.0\n  angle deg\n:root\n  order TX TY TZ RX RY RZ\n  axis XYZ\n  position 0 0 0\n  orientation 0 0 0\n:bonedata\n");
    for (i, (name, d, mm)) in bones.iter().enumerate() {
        s += &format!(
            "  begin\n    id {}\n    name {name}\n    direction {} {} {}\n    length {}\n    axis 0 0 0 XYZ\n    dof rx\n    limits (-10 170)\n  end\n",
            i + 1,
            d[0],
            d[1],
            d[2],
            inch(*mm)
        );
    }
    s += ":hierarchy\n  begin\n    root lhipjoint rhipjoint lowerback\n    lhipjoint lfemur\n    lfemur ltibia\n    ltibia lfoot\n    lfoot ltoes\n";
    s += "    rhipjoint rfemur\n    rfemur rtibia\n    rtibia rfoot\n    rfoot rtoes\n    lowerback upperback\n    upperback thorax\n";
    s += "    thorax lowerneck lclavicle rclavicle\n    lowerneck upperneck\n    upperneck head\n    lclavicle lhumerus\n";
    s += "    lhumerus lradius\n    lradius lwrist\n    lwrist lhand\n    rclavicle rhumerus\n    rhumerus rradius\n    rradius rwrist\n    rwrist rhand\n  end\n";
    s
}

fn template() -> Skeleton {
    Skeleton::default_template().unwrap()
}

fn synthetic_subject() -> Skeleton {
    let asf = AsfSkeleton::parse(Path::new("synthetic.asf"), &synthetic_asf()).unwrap();
    subject_from_asf(&template(), &asf).unwrap()
}

fn distance(s: &Skeleton, a: &str, b: &str) -> f64 {
    let rest = s.rest_positions();
    (rest[s.joint_index(a).unwrap()] - rest[s.joint_index(b).unwrap()]).length()
}

#[test]
fn cmu_135_asf_gives_a_plausible_subject() {
    let Some(path) = shared_data::shared_data("c3d/cmu/135.asf") else { return };
    let asf = AsfSkeleton::read(&path).unwrap();
    assert_eq!(asf.bones.len(), 30);
    let mm = 25.4 / 0.45;
    assert!((asf.mm_per_unit - mm).abs() < 1e-12);
    let length = |name: &str| asf.length_mm(asf.bone(name).unwrap());
    assert!((length("lfemur") - 7.12796 * mm).abs() < 1e-9);
    assert!((length("lfemur") - 402.334).abs() < 1e-3, "{}", length("lfemur"));
    assert!((length("rtibia") - 431.758).abs() < 1e-3, "{}", length("rtibia"));
    assert!((length("lhumerus") - 306.663).abs() < 1e-3, "{}", length("lhumerus"));
    assert_eq!(asf.bone("lradius").unwrap().parent, asf.bones.iter().position(|b| b.name == "lhumerus"));

    let s = subject_from_asf(&template(), &asf).unwrap();
    let stature = s.stature_mm();
    eprintln!("stature {stature:.1} mm");
    assert!((1600.0..1900.0).contains(&stature), "stature {stature} mm");
    assert!((distance(&s, "l_hip", "l_knee") - length("lfemur")).abs() < 1e-9);
    assert!((distance(&s, "r_knee", "r_talocrural") - length("rtibia")).abs() < 1e-9);
    assert!((distance(&s, "l_shoulder", "l_elbow") - length("lhumerus")).abs() < 1e-9);
    assert!((distance(&s, "l_elbow", "l_radiocarpal") - (length("lradius") + length("lwrist"))).abs() < 1e-9);
    // Hip width: the lateral components of the two hip bones.
    let hip_width = (asf.vector_mm(asf.bone("lhipjoint").unwrap()).x - asf.vector_mm(asf.bone("rhipjoint").unwrap()).x).abs();
    let rest = s.rest_positions();
    let hip_dx = (rest[s.joint_index("l_hip").unwrap()] - rest[s.joint_index("r_hip").unwrap()]).x.abs();
    assert!((hip_dx - hip_width).abs() < 1e-9, "{hip_dx} vs {hip_width}");
}

#[test]
fn the_synthetic_asf_maps_bone_for_bone() {
    let s = synthetic_subject();
    assert!((distance(&s, "l_hip", "l_knee") - 400.0).abs() < 1e-9);
    assert!((distance(&s, "r_knee", "r_talocrural") - 410.0).abs() < 1e-9);
    assert!((distance(&s, "l_shoulder", "l_elbow") - 300.0).abs() < 1e-9);
    assert!((distance(&s, "r_elbow", "r_radiocarpal") - 270.0).abs() < 1e-9);
    // vt1 stands 360 + 150 * 0.62 mm above the hip joints; neck and head rise 310 mm above vt1.
    let rest = s.rest_positions();
    let z = |n: &str| rest[s.joint_index(n).unwrap()].z;
    assert!((z("vt1") - z("l_hip") - (360.0 + 150.0 * 0.62 / (0.7f64.powi(2) + 0.62f64.powi(2) + 0.35f64.powi(2)).sqrt())).abs() < 1e-6);
    assert!((s.stature_mm() - 1650.0).abs() < 80.0, "stature {}", s.stature_mm());
}

/// A subject with markers performing `routine` (natural length unless `frames`).
fn take_of(subject: &Skeleton, routine: Routine, frames: Option<usize>) -> SkeletonTake {
    let template = template();
    let markers = subject_markers(&template, subject, &template.default_rigid_markers().unwrap());
    let motion = routines::generate(subject, routine, frames, &RoutineConfig::default()).unwrap();
    SkeletonTake::new(subject.clone(), markers, motion, "synthetic.asf".into()).unwrap()
}

/// Peak speed (m/s) and acceleration (m/s²) of the named markers, central differences.
fn peaks(take: &SkeletonTake, names: &[&str]) -> (f64, f64) {
    let dt = 1.0 / take.motion.frame_rate;
    let (mut speed, mut accel) = (0.0f64, 0.0f64);
    for name in names {
        let m = take.markers.iter().position(|k| k.name == *name).unwrap();
        for f in 1..take.frame_count() - 1 {
            let (a, b, c) = (take.marker_position(f - 1, m), take.marker_position(f, m), take.marker_position(f + 1, m));
            speed = speed.max((c - a).length() / (2.0 * dt) / 1000.0);
            accel = accel.max((c - 2.0 * b + a).length() / (dt * dt) / 1000.0);
        }
    }
    (speed, accel)
}

const WRISTS: [&str; 4] = ["LWRA", "LWRB", "RWRA", "RWRB"];

#[test]
fn routines_stay_inside_the_joint_limits_and_on_the_floor() {
    for subject in [template(), synthetic_subject()] {
        for routine in Routine::ALL {
            let motion = routines::generate(&subject, routine, None, &RoutineConfig::default()).unwrap();
            assert_eq!(motion.clamped_joint_frames, 0, "{}: designed angles outside the limits", routine.as_str());
            let worst = motion.poses.iter().map(|p| p.max_limit_violation_rad(&subject)).fold(0.0, f64::max);
            assert!(worst < 1e-9, "{}: {worst} rad outside", routine.as_str());
            // The lowest joint is 14 mm above the floor in every frame.
            for pose in &motion.poses {
                let lowest = forward_kinematics(&subject, pose).unwrap().positions.iter().map(|p| p.z).fold(f64::INFINITY, f64::min);
                assert!((lowest - 14.0).abs() < 1e-9);
            }
        }
    }
}

#[test]
fn the_gym_is_slow_and_the_fast_routine_reaches_karate_speeds() {
    let subject = synthetic_subject();
    let gym = take_of(&subject, Routine::Gym, None);
    let (gym_speed, gym_accel) = peaks(&gym, &WRISTS);
    let fast = take_of(&subject, Routine::Fast, None);
    let (fast_speed, fast_accel) = peaks(&fast, &WRISTS);
    let (kick_speed, _) = peaks(&fast, &["LTOE", "RTOE"]);
    eprintln!(
        "gym {} frames: wrists {gym_speed:.2} m/s {gym_accel:.1} m/s²; fast {} frames: wrists {fast_speed:.2} m/s {fast_accel:.0} m/s², toes {kick_speed:.1} m/s",
        gym.frame_count(),
        fast.frame_count()
    );
    assert!(gym.frame_count() >= 1200 * 4, "{} frames", gym.frame_count());
    assert!(gym_speed < 2.5, "gym wrists {gym_speed} m/s");
    assert!(fast_speed > 6.0, "fast wrists {fast_speed} m/s");
    assert!(fast_accel > 100.0, "fast wrists {fast_accel} m/s²");
    assert!(kick_speed > 8.0, "kicks {kick_speed} m/s");
}

#[test]
fn truth_joints_and_markers_are_the_forward_kinematics_of_the_poses() {
    let subject = synthetic_subject();
    let take = take_of(&subject, Routine::Fast, Some(300));
    assert_eq!(take.frame_count(), 300);
    assert_eq!(take.markers.len(), 41);
    let mut worst_rigid: f64 = 0.0;
    let first = forward_kinematics(&subject, &take.motion.poses[0]).unwrap();
    for (f, pose) in take.motion.poses.iter().enumerate() {
        let frames = forward_kinematics(&subject, pose).unwrap();
        for j in 0..subject.len() {
            assert_eq!(take.joint_position(f, j), frames.positions[j]);
        }
        for (m, marker) in take.markers.iter().enumerate() {
            assert_eq!(take.marker_position(f, m), frames.point(marker.joint, marker.offset_in_segment));
            // Rigid: the marker keeps its distance to its carrying joint.
            let d = take.marker_position(f, m).distance(frames.positions[marker.joint]);
            let d0 = take.marker_position(0, m).distance(first.positions[marker.joint]);
            worst_rigid = worst_rigid.max((d - d0).abs());
        }
    }
    assert!(worst_rigid < 1e-9, "{worst_rigid}");
    // The truth of a frame range is renumbered from 0.
    let truth = take.truth(FrameRange { start: 100, end: 150 });
    assert_eq!(truth.poses.len(), 50);
    assert_eq!(truth.joint_positions[0], take.joint_position(100, 0));
}

/// A truth folder's joints.csv as a track, and the synthetic subject's bones.
fn skelcap(args: &[&std::ffi::OsStr]) -> (i32, String, String) {
    let output = Command::new(env!("CARGO_BIN_EXE_skelcap")).args(args).output().unwrap();
    (
        output.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&output.stdout).into_owned(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

fn os(s: &str) -> &std::ffi::OsStr {
    std::ffi::OsStr::new(s)
}

/// joints.csv text (metres, 6 decimals) of `track` with every joint moved by `offset_mm`.
fn joints_csv_m(track: &JointTrack, offset_mm: DVec3) -> String {
    let mut csv = String::from("frame,joint,x,y,z\n");
    for f in 0..track.frame_count {
        for (j, name) in track.joint_names.iter().enumerate() {
            let p = (track.position(f, j).unwrap() + offset_mm) / 1000.0;
            csv += &format!("{f},{name},{:.6},{:.6},{:.6}\n", p.x, p.y, p.z);
        }
    }
    csv
}

#[test]
fn simulate_with_a_skeleton_writes_true_joints_and_evaluate_scores_them() {
    let dir = tempfile::tempdir().unwrap();
    let asf = dir.path().join("synthetic.asf");
    std::fs::write(&asf, synthetic_asf()).unwrap();
    let (take_dir, truth_dir) = (dir.path().join("take"), dir.path().join("truth"));
    let (code, stdout, stderr) = skelcap(&[
        os("simulate"),
        os("--skeleton"),
        asf.as_os_str(),
        os("--routine"),
        os("fast"),
        os("--frames"),
        os("240"),
        os("--units"),
        os("m"),
        os("--rig"),
        os("ring12"),
        os("--seed"),
        os("4"),
        os("--out"),
        take_dir.as_os_str(),
        os("--truth"),
        truth_dir.as_os_str(),
    ]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("240 frames x 41 markers with ring12"), "{stdout}");
    let take = Take::load(&take_dir).unwrap();
    assert_eq!((take.frame_count(), take.cameras.len(), take.manifest.name.as_str()), (240, 12, "synthetic_fast_ring12"));
    // Labels keep the marker set's joints (the joint whose sphere the marker is on).
    let joint_of = |m: &str| take.labels.iter().find(|l| l.marker == m).map(|l| l.joint.clone());
    assert_eq!(joint_of("LELB").as_deref(), Some("l_elbow"));
    assert_eq!(joint_of("LKNE").as_deref(), Some("l_knee"));
    assert_eq!(joint_of("C7").as_deref(), Some("vc7"));

    // joints.csv: every template joint in every frame, in metres, the forward kinematics of the
    // same deterministic routine.
    let subject = synthetic_subject();
    let expected = take_of(&subject, Routine::Fast, Some(240));
    let joint_truth = JointTruth::read(&truth_dir, Units::Metres).unwrap().expect("the truth has joints");
    let track = &joint_truth.joints;
    assert_eq!((track.frame_count, track.joint_names.len()), (240, 34));
    let mut worst: f64 = 0.0;
    for f in 0..240 {
        for (j, name) in track.joint_names.iter().enumerate() {
            let k = subject.joint_index(name).unwrap();
            worst = worst.max(track.position(f, j).unwrap().distance(expected.joint_position(f, k)));
        }
    }
    assert!(worst < 1e-3, "joints.csv {worst} mm from the forward kinematics");
    // skeleton.json: the subject's bones, mm.
    assert_eq!(joint_truth.bones.len(), 33);
    let femur = joint_truth.bones.iter().find(|b| b.joint == "l_knee").unwrap();
    assert_eq!(femur.parent, "l_hip");
    assert!((femur.length_mm - 400.0).abs() < 1e-9);
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(truth_dir.join("truth.json")).unwrap()).unwrap();
    assert_eq!(json["skeleton"]["routine"], "fast");
    assert_eq!(json["skeleton"]["joints"], 34);
    assert!(json["skeleton"]["files"]["joints.csv"].as_str().unwrap().starts_with("frame,joint,x,y,z"));
    let bvh = std::fs::read_to_string(truth_dir.join("motion.bvh")).unwrap();
    assert!(bvh.contains("Frames: 240\n"));
    let skeleton_json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(truth_dir.join("skeleton.json")).unwrap()).unwrap();
    assert_eq!(skeleton_json["markers"].as_array().unwrap().len(), 41);

    // An output 3 mm off in x and 4 mm in y at every joint: RMS exactly 5 mm, bones exact.
    let out = dir.path().join("out");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::copy(truth_dir.join("markers.csv"), out.join("markers.csv")).unwrap();
    let mut markers = std::fs::read_to_string(out.join("markers.csv"))
        .unwrap()
        .replace("frame,marker,x,y,z\n", "frame,marker,x,y,z,source,ident,views\n");
    markers = markers
        .lines()
        .map(|l| if l.starts_with("frame") { l.to_string() } else { format!("{l},trinocular,tracked,3") })
        .collect::<Vec<_>>()
        .join("\n");
    std::fs::write(out.join("markers.csv"), markers + "\n").unwrap();
    std::fs::write(out.join("joints.csv"), joints_csv_m(track, DVec3::new(3.0, 4.0, 0.0))).unwrap();
    let (code, stdout, stderr) = skelcap(&[os("evaluate"), out.as_os_str(), os("--truth"), truth_dir.as_os_str()]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("joints: RMS 5.00 mm over 8160 joint-frames (key joints 5.00 mm), 0 missing"), "{stdout}");
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("evaluation.json")).unwrap()).unwrap();
    let rms = report["joint_positions"]["rms_mm"].as_f64().unwrap();
    assert!((rms - 5.0).abs() < 2e-3, "{rms}");
    assert_eq!(report["joint_positions"]["key_joints"].as_array().unwrap().len(), 13);
    assert_eq!(report["bone_lengths"]["from"], "joints.csv");
    assert!(report["bone_lengths"]["max_abs_error_percent"].as_f64().unwrap() < 0.01);
    assert_eq!(report["percent_correct"], 100.0);

    // A subject file (calibrate's layout) 2 % long on every bone: its lengths are scored instead
    // of the medians.
    let subject_json = serde_json::json!({ "skeleton": {
        "joints": joint_truth.bones.iter().map(|b| serde_json::json!({"name": b.joint, "bone_length_mm": b.length_mm * 1.02})).collect::<Vec<_>>()
    }});
    let subject_path = out.join("subject.json");
    std::fs::write(&subject_path, subject_json.to_string()).unwrap();
    let truth = Truth::read(&truth_dir).unwrap();
    let e = evaluate::evaluate(&out, &truth_dir, None, &EvaluateConfig::default()).unwrap();
    assert_eq!(truth.frame_count, 240);
    let bones = e.bone_lengths.unwrap();
    assert_eq!((bones.from.as_str(), bones.per_bone.len()), (subject_path.display().to_string().as_str(), 33));
    assert!(bones.per_bone.iter().filter(|b| b.true_mm > 0.0).all(|b| (b.error_percent - 2.0).abs() < 1e-9));
    let positions = e.joint_positions.unwrap();
    // The truth's own skeleton.json given as the subject: every bone exact.
    let exact = evaluate::evaluate_with_subject(&out, &truth_dir, Some(&truth_dir.join("skeleton.json")), None, &EvaluateConfig::default())
        .unwrap();
    assert!(exact.bone_lengths.unwrap().max_abs_error_percent < 1e-12);
    for key in KEY_JOINTS {
        let score = positions.key_joints.iter().find(|s| s.joint == key).unwrap();
        assert_eq!(score.frames, 240);
        assert!((score.rms_mm - 5.0).abs() < 2e-3 && (score.max_mm - 5.0).abs() < 2e-3, "{key}: {score:?}");
    }
}

#[test]
fn bad_skeleton_arguments_exit_2_with_one_line_and_no_output() {
    let dir = tempfile::tempdir().unwrap();
    let asf = dir.path().join("synthetic.asf");
    std::fs::write(&asf, synthetic_asf()).unwrap();
    let broken = dir.path().join("broken.asf");
    std::fs::write(&broken, synthetic_asf().replace("    lfemur ltibia\n", "    lfemur ltibai\n")).unwrap();
    let (take, truth) = (dir.path().join("take"), dir.path().join("truth"));
    let run = |file: &Path, extra: &[&str]| {
        let mut args: Vec<&std::ffi::OsStr> =
            vec![os("simulate"), os("--skeleton"), file.as_os_str(), os("--out"), take.as_os_str(), os("--truth"), truth.as_os_str()];
        args.extend(extra.iter().map(|s| os(s)));
        skelcap(&args)
    };
    let cases: [(&Path, &[&str], &str); 4] = [
        (&asf, &["--routine", "dance"], "invalid value 'dance' for '--routine <gym|fast>' (possible values: gym, fast;"),
        (&asf, &["--routine", "gym", "--frames", "10..20"], "--frames: with --skeleton, expected a frame count"),
        (&broken, &["--routine", "gym"], "broken.asf:"),
        (&dir.path().join("none.asf"), &["--routine", "gym"], "none.asf: cannot read"),
    ];
    for (file, extra, needle) in cases {
        let (code, stdout, stderr) = run(file, extra);
        assert_eq!(code, 2, "{stdout} {stderr}");
        assert_eq!(stderr.trim_end().lines().count(), 1, "not one line: {stderr}");
        assert!(stderr.contains(needle), "{stderr}");
        assert!(!take.exists() && !truth.exists());
    }
    // --routine needs --skeleton; --skeleton and --c3d exclude each other (clap's usage errors).
    let (code, _, _) =
        skelcap(&[os("simulate"), os("--routine"), os("gym"), os("--out"), take.as_os_str(), os("--truth"), truth.as_os_str()]);
    assert_eq!(code, 2);
    let (code, _, _) = run(&asf, &["--routine", "gym", "--c3d", "x.c3d"]);
    assert_eq!(code, 2);
}

#[test]
fn the_first_frame_is_easy_to_label_and_the_simulator_films_the_skeleton_markers() {
    let subject = synthetic_subject();
    let take = take_of(&subject, Routine::Gym, Some(240));
    // Frame 0: every pair of markers at least 45 mm apart.
    let n = take.markers.len();
    let mut closest = (f64::INFINITY, "", "");
    for a in 0..n {
        for b in a + 1..n {
            let d = take.marker_position(0, a).distance(take.marker_position(0, b));
            if d < closest.0 {
                closest = (d, take.markers[a].name.as_str(), take.markers[b].name.as_str());
            }
        }
    }
    eprintln!("closest markers in frame 0: {} and {} at {:.1} mm", closest.1, closest.2, closest.0);
    assert!(closest.0 > 45.0, "{closest:?}");

    let setup = SimulationSetup { rig: Rig::Ring8, frames: FrameRange { start: 0, end: 240 }, seed: 2, projection_form: false };
    let config =
        SimulationConfig { ghosts_per_view: 0.0, reflections_per_camera: 0, dropout_probability: 0.0, ..SimulationConfig::default() };
    let sim = simulate::simulate_skeleton(&take, &MarkerSet::cmu41().unwrap(), &setup, &config).unwrap();
    assert!(sim.warnings.is_empty(), "{:?}", sim.warnings);
    assert_eq!(sim.marker_names.len(), 41);
    assert_eq!(sim.truth, take.marker_positions);
    assert_eq!(sim.skeleton.as_ref().map(|s| s.poses.len()), Some(240));
    // In frame 0 every marker is seen by at least 3 of the 8 cameras (trinocular).
    let mut views = vec![0usize; n];
    for row in sim.rows.iter().filter(|r| r.frame == 0) {
        if let simulate::CentroidTruth::Marker(m) = row.truth {
            views[m as usize] += 1;
        }
    }
    let fewest = views.iter().enumerate().min_by_key(|(_, v)| **v).map(|(m, v)| (sim.marker_names[m].clone(), *v)).unwrap();
    eprintln!("frame 0: fewest views {fewest:?}");
    assert!(fewest.1 >= 3, "{fewest:?} views in frame 0");
    let dir = tempfile::tempdir().unwrap();
    let info = TakeInfo { name: "gym".into(), units: Units::Millimetres, source: "synthetic.asf".into() };
    sim.write(&dir.path().join("take"), &dir.path().join("truth"), &info).unwrap();
    let joints = JointTruth::read(&dir.path().join("truth"), Units::Millimetres).unwrap().unwrap();
    let root = joints.joints.joint_index("humanoid_root").unwrap();
    assert!(joints.joints.position(0, root).unwrap().distance(take.joint_position(0, 0)) < 1e-3);
}

#[test]
fn joints_without_a_skeleton_truth_are_a_warning_and_a_bad_joints_csv_names_its_line() {
    let clip = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/clips/135_02_clip.c3d");
    let points = skelcap_engine::io::c3d::C3dPoints::read(&clip).unwrap();
    let setup = SimulationSetup { rig: Rig::Ring8, frames: FrameRange { start: 0, end: 10 }, seed: 1, projection_form: false };
    let sim = simulate::simulate(&points, &MarkerSet::cmu41().unwrap(), &setup, &SimulationConfig::default()).unwrap();
    assert!(sim.skeleton.is_none());
    let dir = tempfile::tempdir().unwrap();
    let (take_dir, truth_dir, out) = (dir.path().join("take"), dir.path().join("truth"), dir.path().join("out"));
    sim.write(&take_dir, &truth_dir, &TakeInfo { name: "clip".into(), units: Units::Millimetres, source: "clip".into() }).unwrap();
    assert!(!truth_dir.join("joints.csv").exists());
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("markers.csv"), "frame,marker,x,y,z,source,ident,views\n").unwrap();
    std::fs::write(out.join("joints.csv"), "frame,joint,x,y,z\n0,l_knee,1,2,3\n").unwrap();
    let e = evaluate::evaluate(&out, &truth_dir, None, &EvaluateConfig::default()).unwrap();
    assert!(e.joint_positions.is_none() && e.bone_lengths.is_none());
    assert_eq!(e.warnings.len(), 1);
    assert!(e.warnings[0].ends_with("has no joints.csv (not a skeleton's take): joints and bones not scored"), "{}", e.warnings[0]);
    std::fs::write(out.join("joints.csv"), "frame,joint,x,y,z\n0,l_knee,1,2,3\n1,l_knee,1,nan,3\n").unwrap();
    let error = evaluate::evaluate(&out, &truth_dir, None, &EvaluateConfig::default()).unwrap_err().to_string();
    assert!(error.contains("joints.csv:3: field `y`"), "{error}");
}
