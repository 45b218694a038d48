//! `skelcap calibrate` end to end on a skeleton-driven gym (CMU subject 135's proportions, the
//! procedural gym routine, ring of 8, default realism): the files of the contract, and the figures
//! measured today, with small margins, as regression guards. Still short of the calibration
//! issue's 1% bones: the shanks (-1.3%: the ankle is located ~5 mm high, the subtalar turn below
//! it biasing the fit) and the bones that come from the anthropometric table (spine, clavicles,
//! feet: 2-5%).

mod cli;
use cli::{skelcap, shared_c3d, worst_extra_rotation_jump};

#[test]
fn calibrate_a_skeleton_driven_gym() {
    let Some(asf) = shared_c3d("cmu/135.asf") else { return };
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    skelcap(&["simulate", "--skeleton", asf.to_str().unwrap(), "--routine", "gym", "--out", &p("take"), "--truth", &p("truth")]);
    let summary = skelcap(&["calibrate", &p("take"), "-o", &p("subject.json"), "--out-dir", &p("cal")]);
    eprintln!("{summary}");
    for file in ["joints.csv", "motion.bvh", "markers.csv", "markers.c3d", "report.json"] {
        assert!(dir.path().join("cal").join(file).exists(), "{file} missing");
    }
    let subject: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(p("subject.json")).unwrap()).unwrap();
    assert_eq!(subject["format"], "skelcap-subject");
    assert_eq!(subject["version"], 1);
    assert_eq!(subject["markers"].as_array().unwrap().len(), 41);
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.path().join("cal/report.json")).unwrap()).unwrap();
    let located = report["joint_fits"].as_array().unwrap().iter().filter(|f| f["method"] != "not_located").count();
    // Measured 13 of 13, with the markers' body parts as rigid groups.
    assert_eq!(located, 13, "only {located} of 13 key joints located");
    assert_eq!(report["rigid_groups"], "body parts of the cmu41 marker set");
    // The segmented gym tracking reattaches lost markers without mislabeling any.
    skelcap(&["evaluate", &p("cal"), "--truth", &p("truth")]);
    let e: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.path().join("cal/evaluation.json")).unwrap()).unwrap();
    assert_eq!(e["wrong_rows"], 0, "wrong labels in the gym tracking");
    assert_eq!(e["swaps"], 0);
    assert!(e["percent_correct"].as_f64().unwrap() >= 90.0, "gym tracking {:.2}% correct", e["percent_correct"]);
    // Joints against the truth: measured 3.77 mm RMS over the 13 key joints; arms, hips and knees
    // 1.1-4.4 mm, ankles 6.2-6.3 mm, spine base 6.6 mm (10.1 mm, ankles 20-27.5 mm, before the
    // ankle's hinge rule and the thigh markers' reattachment).
    let joints = &e["joint_positions"];
    let key_rms = joints["key_joint_rms_mm"].as_f64().unwrap();
    assert!(key_rms < 5.0, "key joints {key_rms:.2} mm RMS");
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
    // Limb bones: measured thighs 0.00%, shanks -1.28% and -1.29%, upper arms and forearms <= 0.3%.
    for b in e["bone_lengths"]["per_bone"].as_array().unwrap() {
        let name = b["joint"].as_str().unwrap();
        let limit = match name.split_once('_').map(|(_, j)| j) {
            Some("knee" | "elbow" | "radiocarpal") => 1.0,
            Some("talocrural") => 1.6,
            _ => continue,
        };
        let error = b["error_percent"].as_f64().unwrap().abs();
        assert!(error < limit, "bone {name}: {error:.2}% off (limit {limit}%)");
    }
}

/// A real gym-like take (HDM05 `bd` 05-01, 5920 frames of captured markers) filmed through the
/// ring of 8: calibrates from the first-frame labels alone, and report.json carries per-joint
/// coverage and residuals and the marker-fit residual. Measured: 13 of 13 key joints, tracking
/// 86.9% correct with no wrong label, marker residual 23.0 mm RMS (the single hand markers LFIN and
/// RFIN spread 29-41 mm about their spheres: real hands move on more than one joint).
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
    assert!(residual.is_finite() && residual < 26.0, "marker residual {residual:.2} mm RMS");
    let bvh = std::fs::read_to_string(dir.path().join("cal/motion.bvh")).unwrap();
    assert!(bvh.starts_with("HIERARCHY") && bvh.contains("MOTION\nFrames: 5920"), "motion.bvh");
    skelcap(&["evaluate", &p("cal"), "--truth", &p("truth")]);
    let e: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.path().join("cal/evaluation.json")).unwrap()).unwrap();
    assert_eq!(e["wrong_rows"], 0, "wrong labels in the gym tracking");
    assert!(e["percent_correct"].as_f64().unwrap() >= 84.0, "gym tracking {:.2}% correct", e["percent_correct"]);
}
