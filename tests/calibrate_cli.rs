//! `skelcap calibrate` end to end on a skeleton-driven gym (CMU subject 135's proportions, the
//! procedural gym routine, ring of 8, default realism): the files of the contract, and the figures
//! measured today, with small margins, as regression guards. Still short of the calibration
//! issue's 1% bones for the bones only the anthropometric table sizes (feet +3.9/+5.4%, neck
//! +3.9%), and of its 3 mm marker-to-joint distances for the two markers at the back of the head
//! (3.3-3.4 mm, the neck's length). The subject it makes then captures the skeleton-driven fast
//! routine.

mod cli;
use cli::{shared_c3d, skelcap, worst_extra_rotation_jump};

#[test]
fn calibrate_a_skeleton_driven_gym() {
    let Some(asf) = shared_c3d("cmu/135.asf") else { return };
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    skelcap(&["simulate", "--skeleton", asf.to_str().unwrap(), "--routine", "gym", "--out", &p("take"), "--truth", &p("truth")]);
    let summary = skelcap(&["calibrate", &p("take"), "-o", &p("subject.json"), "--out-dir", &p("cal")]);
    eprintln!("{summary}");
    for file in ["joints.csv", "motion.bvh", "motion.glb", "markers.csv", "markers.c3d", "markers.trc", "report.json"] {
        assert!(dir.path().join("cal").join(file).exists(), "{file} missing");
    }
    // markers.trc (Y-up, for OpenSim) holds what markers.c3d holds, gaps included, to within the
    // C3D's float and the TRC's 3 decimals.
    let trc = skelcap_engine::io::trc::read(&dir.path().join("cal/markers.trc"), skelcap_engine::io::trc::UpAxis::Y).unwrap();
    let c3d = skelcap_engine::io::c3d::C3dPoints::read(&dir.path().join("cal/markers.c3d")).unwrap();
    assert_eq!(
        (&trc.labels, trc.first_frame, trc.frame_count, trc.frame_rate),
        (&c3d.labels, c3d.first_frame, c3d.frame_count, c3d.frame_rate)
    );
    assert_eq!(trc.positions.len(), c3d.positions.len());
    for (a, b) in trc.positions.iter().zip(&c3d.positions) {
        assert!(a.is_nan() == b.is_nan() && (a.is_nan() || a.distance(*b) < 2e-3), "markers.trc {a} vs markers.c3d {b}");
    }
    let subject: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(p("subject.json")).unwrap()).unwrap();
    assert_eq!(subject["format"], "skelcap-subject");
    assert_eq!(subject["version"], 1);
    assert_eq!(subject["markers"].as_array().unwrap().len(), 41);
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.path().join("cal/report.json")).unwrap()).unwrap();
    let located = report["joint_fits"].as_array().unwrap().iter().filter(|f| f["method"] != "not_located").count();
    // Measured 13 of 13, with the markers' body parts as rigid groups.
    assert_eq!(located, 13, "only {located} of 13 key joints located");
    assert_eq!(report["rigid_groups"], "segments of the cmu41 marker set, merged within a key body where the motion keeps them rigid");
    // The gym tracking reattaches lost markers without mislabeling any (measured 99.98% of
    // marker-frames, 0 wrong).
    skelcap(&["evaluate", &p("cal"), "--truth", &p("truth")]);
    let e: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.path().join("cal/evaluation.json")).unwrap()).unwrap();
    assert_eq!(e["wrong_rows"], 0, "wrong labels in the gym tracking");
    assert_eq!(e["swaps"], 0);
    assert!(e["percent_correct"].as_f64().unwrap() >= 99.5, "gym tracking {:.2}% correct", e["percent_correct"]);
    // Joints against the truth: measured 2.15 mm RMS over the 13 key joints; arms, hips, knees and
    // ankles 0.5-4.4 mm (the ankles 6.6-6.9 mm before their axis was fitted as a hinge pair over
    // the subtalar; 20-27.5 mm before the ankle's hinge rule).
    let joints = &e["joint_positions"];
    let key_rms = joints["key_joint_rms_mm"].as_f64().unwrap();
    assert!(key_rms < 3.0, "key joints {key_rms:.2} mm RMS");
    // All 34 joints: measured 2.15 mm RMS, the worst a shoulder (4.4 mm); 2.93 mm with the toe
    // joints at 5.8-8.2 mm while the feet had the table's length, 86-89 mm while the foot kept the
    // heading of the first frame, and 23.9 mm over all joints before the generic placement
    // oriented the foot and the trunk was measured.
    let all_rms = joints["rms_mm"].as_f64().unwrap();
    assert!(all_rms < 3.0, "all joints {all_rms:.2} mm RMS");
    for j in joints["per_joint"].as_array().unwrap() {
        let (name, rms) = (j["joint"].as_str().unwrap(), j["rms_mm"].as_f64().unwrap());
        assert!(rms < 6.0, "{name}: {rms:.2} mm RMS (limit 6)");
    }
    for j in joints["key_joints"].as_array().unwrap() {
        let name = j["joint"].as_str().unwrap();
        let rms = j["rms_mm"].as_f64().unwrap();
        assert!(rms < 8.5, "{name}: {rms:.2} mm RMS (limit 8.5)");
    }
    // No frame-to-frame turn the truth lacks: measured at most 5.5° more than the truth's turn
    // (a midtarsal and a hip; 77° at the hips before the global fit's posture prior).
    let bvh = std::fs::read_to_string(dir.path().join("cal/motion.bvh")).unwrap();
    let true_bvh = std::fs::read_to_string(dir.path().join("truth/motion.bvh")).unwrap();
    let (jump, joint, frame) = worst_extra_rotation_jump(&bvh, &true_bvh);
    eprintln!("largest extra rotation jump {jump:.1}° ({joint}, frame {frame})");
    assert!(jump <= 10.0, "{joint} turns {jump:.1}° more than the truth at frame {frame}");
    // Bones, all 33 within the 1%: measured thighs 0.00%, shanks -0.10 / -0.03% (-1.45%
    // before the ankle's hinge pair), upper arms and forearms <= 0.3%; hips -0.14 / +0.08% and
    // shoulder girdles -0.44 / -0.36% (from each side's distance to the midplane; +-1.4% and +-3%
    // when the widths were split evenly), the spine -0.41% and the pelvis -0.03% (from the
    // hip-shoulder distances and the hip width; +3.2% and +69% from the table); the feet +0.35 /
    // +0.42% and the neck -0.01% (sized by their markers' placement; +5.4 / +3.9% and +3.9% from
    // the table).
    let bones = e["bone_lengths"]["per_bone"].as_array().unwrap();
    assert_eq!(bones.len(), 33);
    for b in bones {
        let (name, error) = (b["joint"].as_str().unwrap(), b["error_percent"].as_f64().unwrap().abs());
        assert!(error < 1.0, "bone {name}: {error:.2}% off (limit 1%)");
    }
    let placed: Vec<&str> = report["placed_segments"].as_array().unwrap().iter().map(|p| p["to"].as_str().unwrap()).collect();
    assert_eq!(placed, ["l_metatarsal", "r_metatarsal", "skullbase"], "segments sized by their markers");
    // The marker model's marker-to-joint distances (sphere radii) against the truth's (the median
    // over the take of each marker's distance to its label joint; the truth's markers are rigid,
    // so these spread under 1 mm). Measured 41 of 41 within the 3 mm; 39 of 41 (the back
    // of the head -3.3 / -3.4 mm) while the table sized the neck, 37 of 41 (the heels +5.2 mm)
    // before the ankle's hinge pair, 34 of 41 and 6.0 mm before the trunk was measured.
    let within = marker_to_joint_errors(&dir.path().join("take/labels.csv"), &dir.path().join("truth"), &subject);
    let close = within.iter().filter(|(_, e)| e.abs() <= 3.0).count();
    let worst = within.iter().map(|(_, e)| e.abs()).fold(0.0, f64::max);
    eprintln!("marker-to-joint distances: {close} of {} within 3 mm, worst {worst:.1} mm", within.len());
    assert_eq!(within.len(), 41);
    assert_eq!(close, 41, "only {close} of 41 marker-to-joint distances within 3 mm: {within:?}");

    // The subject keeps the marker pairs whose distances held (measured 98), and captures the
    // fast routine with them: measured 100.000% of marker-frames correct, 0 swaps, key joints
    // 1.6 mm RMS (99.94%, 1 swap and 10.5 mm before the foot's generic placement and the trunk's
    // measurement; 98.33% before identification by rigid partners).
    let pairs = subject["marker_pairs"].as_array().unwrap();
    assert!(pairs.len() >= 80, "only {} rigid marker pairs", pairs.len());
    for pair in pairs {
        assert!(pair["spread_mm"].as_f64().unwrap() <= 8.0 && pair["distance_mm"].as_f64().unwrap() <= 350.0, "{pair}");
    }
    skelcap(&[
        "simulate",
        "--skeleton",
        asf.to_str().unwrap(),
        "--routine",
        "fast",
        "--seed",
        "2",
        "--out",
        &p("fast"),
        "--truth",
        &p("fast_truth"),
    ]);
    skelcap(&["capture", &p("fast"), "--subject", &p("subject.json"), "--out-dir", &p("fast_out")]);
    skelcap(&["evaluate", &p("fast_out"), "--truth", &p("fast_truth")]);
    let e: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("fast_out/evaluation.json")).unwrap()).unwrap();
    let correct = e["percent_correct"].as_f64().unwrap();
    let key_rms = e["joint_positions"]["key_joint_rms_mm"].as_f64().unwrap();
    let all_rms = e["joint_positions"]["rms_mm"].as_f64().unwrap();
    eprintln!(
        "fast take with the gym's subject: {correct:.3}% correct, {} swaps, key joints {key_rms:.1} mm RMS, all {all_rms:.1}",
        e["swaps"]
    );
    assert_eq!(e["missing"], 0);
    assert!(correct >= 99.9, "fast take with the gym's subject: {correct:.3}% correct");
    assert!(e["swaps"].as_u64().unwrap() <= 1, "fast take with the gym's subject: {} swaps", e["swaps"]);
    assert!(key_rms <= 3.0, "fast take with the gym's subject: key joints {key_rms:.1} mm RMS");
    // All joints: measured 1.67 mm RMS (5.53 mm, the toe joints 20-23 mm, while capture left the
    // foot's joints below the talus free: they turned 20° off in a fast turn and stayed there).
    assert!(all_rms <= 3.0, "fast take with the gym's subject: all joints {all_rms:.1} mm RMS");
}

/// Per marker, the subject's sphere radius minus the truth's median distance from the marker to
/// its label joint (every 10th frame of the truth's markers.csv and joints.csv).
fn marker_to_joint_errors(labels_csv: &std::path::Path, truth: &std::path::Path, subject: &serde_json::Value) -> Vec<(String, f64)> {
    let rows = |path: std::path::PathBuf| -> Vec<Vec<String>> {
        std::fs::read_to_string(&path).unwrap().lines().skip(1).map(|l| l.split(',').map(str::to_string).collect()).collect()
    };
    let label_joint: std::collections::HashMap<String, String> =
        rows(labels_csv.to_path_buf()).into_iter().map(|r| (r[0].clone(), r[1].clone())).collect();
    let point = |r: &[String]| glam::DVec3::new(r[2].parse().unwrap(), r[3].parse().unwrap(), r[4].parse().unwrap());
    let mut joints: std::collections::HashMap<(usize, String), glam::DVec3> = std::collections::HashMap::new();
    for r in rows(truth.join("joints.csv")) {
        let frame: usize = r[0].parse().unwrap();
        if frame.is_multiple_of(10) {
            joints.insert((frame, r[1].clone()), point(&r));
        }
    }
    let mut distances: std::collections::BTreeMap<String, Vec<f64>> = std::collections::BTreeMap::new();
    for r in rows(truth.join("markers.csv")) {
        let frame: usize = r[0].parse().unwrap();
        if frame.is_multiple_of(10) {
            let joint = &joints[&(frame, label_joint[&r[1]].clone())];
            distances.entry(r[1].clone()).or_default().push((point(&r) - *joint).length());
        }
    }
    subject["markers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| {
            let name = m["name"].as_str().unwrap().to_string();
            let d = distances.get_mut(&name).unwrap_or_else(|| panic!("{name} not in the truth"));
            d.sort_by(f64::total_cmp);
            (name, m["sphere_radius_mm"].as_f64().unwrap() - d[d.len() / 2])
        })
        .collect()
}

/// A real gym-like take (HDM05 `bd` 05-01, 5920 frames of captured markers) filmed through the
/// ring of 8: calibrates from the first-frame labels alone, and report.json carries per-joint
/// coverage and residuals and the marker-fit residual. Measured: 13 of 13 key joints, tracking
/// 95.70% correct with no wrong label, marker residual 3.82 mm RMS (6.67 mm before the trunk and
/// the shoulder girdles were measured rather than taken from the table; 86.9% and 23.0 mm before
/// the frame-by-frame reattaching and the global fit's soft joint limits; the single hand markers
/// LFIN and RFIN had spread 29-41 mm about their spheres).
#[test]
fn calibrate_a_real_gym_take() {
    let Some(c3d) = shared_c3d("hdm05/HDM_bd_05-01_01_120.c3d") else { return };
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    skelcap(&["simulate", "--c3d", c3d.to_str().unwrap(), "--out", &p("take"), "--truth", &p("truth")]);
    eprintln!("{}", skelcap(&["calibrate", &p("take"), "-o", &p("subject.json"), "--out-dir", &p("cal")]));
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.path().join("cal/report.json")).unwrap()).unwrap();
    let fits = report["joint_fits"].as_array().unwrap();
    assert_eq!(fits.len(), 13);
    let located = fits.iter().filter(|f| f["method"] != "not_located").count();
    assert!(located >= 12, "only {located} of 13 key joints located");
    for f in fits.iter().filter(|f| f["method"] != "not_located") {
        assert!(f["frames_used"].as_u64().unwrap() >= 500, "{}: {} frames", f["joint"], f["frames_used"]);
        assert!(f["residual_rms_mm"].as_f64().unwrap() < 15.0, "{}: residual {}", f["joint"], f["residual_rms_mm"]);
    }
    let residual = report["marker_residual_rms_mm"].as_f64().unwrap();
    assert!(residual.is_finite() && residual < 5.0, "marker residual {residual:.2} mm RMS");
    let bvh = std::fs::read_to_string(dir.path().join("cal/motion.bvh")).unwrap();
    assert!(bvh.starts_with("HIERARCHY") && bvh.contains("MOTION\nFrames: 5920"), "motion.bvh");
    skelcap(&["evaluate", &p("cal"), "--truth", &p("truth")]);
    let e: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.path().join("cal/evaluation.json")).unwrap()).unwrap();
    assert_eq!(e["wrong_rows"], 0, "wrong labels in the gym tracking");
    eprintln!(
        "HDM05 gym: marker residual {residual:.2} mm RMS, tracking {:.2}% correct, {} wrong rows",
        e["percent_correct"], e["wrong_rows"]
    );
    // Its feet and head markers sit 19-37 mm RMS from the template's placement (a real subject's
    // own places), so the table sizes the feet and the neck.
    assert!(report["placed_segments"].is_array(), "report.json lists the segments sized by their markers");
    assert!(e["percent_correct"].as_f64().unwrap() >= 94.0, "gym tracking {:.2}% correct", e["percent_correct"]);
}
