//! `skelcap calibrate` end to end on a skeleton-driven gym (CMU subject 135's proportions, the
//! procedural gym routine, ring of 8, default realism): the files of the contract, and the figures
//! measured today as regression guards (see the closing notes for what is still short of the
//! calibration issue's targets).

use std::path::Path;
use std::process::Command;

fn skelcap(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_skelcap")).args(args).output().expect("run skelcap");
    assert!(out.status.success(), "skelcap {args:?} failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn calibrate_a_skeleton_driven_gym() {
    let asf = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/c3d/cmu/135.asf");
    if !asf.exists() {
        eprintln!("skipping: {} not found (../shared/data is absent)", asf.display());
        return;
    }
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
    // Measured 11 of 13 (wrists not yet); guard with a margin until the wrists are located.
    assert!(located >= 9, "only {located} of 13 key joints located");
    // The segmented gym tracking reattaches lost markers without mislabeling any.
    skelcap(&["evaluate", &p("cal"), "--truth", &p("truth")]);
    let e: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.path().join("cal/evaluation.json")).unwrap()).unwrap();
    assert_eq!(e["wrong_rows"], 0, "wrong labels in the gym tracking");
    assert_eq!(e["swaps"], 0);
    assert!(e["percent_correct"].as_f64().unwrap() >= 90.0, "gym tracking {:.2}% correct", e["percent_correct"]);
}
