//! `skelcap capture` end to end on the skeleton-driven fast routine (CMU subject 135's proportions,
//! karate-speed kicks and punches, ring of 8, default realism), scored by `skelcap evaluate`.
//!
//! The subject model here is the simulator's own (truth/subject.json: its skeleton and rigid marker
//! offsets), so the test measures the capture stage alone; calibration accuracy has its
//! own tests. Figures measured (2026-12-20): 99.993% of marker-frames correct, 0 swaps,
//! trinocular RMS 0.69 mm. The same motion is then given as an unlabeled C3D of 3-D points with
//! 10% gaps: 100.000% of present points relabeled, gaps filled to 1.56 mm RMS, 0 swaps (99.978%,
//! 2.41 mm and 7 swaps on 2026-12-13, before identification by rigid marker pairs).

mod cli;
use cli::{check_output_digest, read_json, simulate_fast_take, skelcap, write_unlabeled_c3d};

use std::path::Path;
use std::process::Command;

#[test]
fn capture_identifies_every_marker_of_a_fast_take() {
    let dir = tempfile::tempdir().unwrap();
    let Some(()) = simulate_fast_take(dir.path()) else { return };
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    let summary = skelcap(&["capture", &p("take"), "--subject", &p("truth/subject.json"), "--out-dir", &p("out")]);
    eprintln!("{summary}");
    for file in ["markers.csv", "joints.csv", "motion.bvh", "motion.glb", "markers.c3d", "markers.trc", "report.json"] {
        assert!(dir.path().join("out").join(file).exists(), "{file} missing");
    }
    let report = read_json(&dir.path().join("out/report.json"));
    let frames = report["frames"].as_u64().unwrap() as usize;
    assert_eq!(report["inventory"].as_array().unwrap().len(), frames, "per-frame inventory counts");
    assert_eq!(report["baseline"]["identified_percent"].as_array().unwrap().len(), frames, "baseline curve beside ours");
    let baseline = report["baseline"]["identified_percent_overall"].as_f64().unwrap();
    check_output_digest("fast_take", &dir.path().join("out"));
    check_bvh_against_joints_csv(&dir.path().join("take/take.toml"), &dir.path().join("out"));

    skelcap(&["evaluate", &p("out"), "--truth", &p("truth")]);
    let e = read_json(&dir.path().join("out/evaluation.json"));
    eprintln!("capture: {:.3}% correct, {} swaps; baseline keeps {baseline:.1}%", e["percent_correct"], e["swaps"]);
    assert_eq!(e["missing"], 0, "every truth marker-frame has a row");
    assert_eq!(e["swaps"], 0, "swaps");
    assert!(e["percent_correct"].as_f64().unwrap() >= 99.9, "{:.3}% correct", e["percent_correct"]);
    let source_rms =
        |s: &str| e["by_source"].as_array().unwrap().iter().find(|b| b["source"] == s).and_then(|b| b["rms_mm"].as_f64()).unwrap_or(0.0);
    assert!(
        source_rms("trinocular") <= 1.0 && source_rms("binocular") <= 1.5,
        "observed RMS {} / {}",
        source_rms("trinocular"),
        source_rms("binocular")
    );
    assert!(source_rms("predicted") <= 15.0, "predicted RMS {}", source_rms("predicted"));
    let joints_rms = e["joint_positions"]["rms_mm"].as_f64().unwrap();
    assert!(joints_rms <= 5.0, "joints {joints_rms:.2} mm RMS");
    assert!(baseline < 60.0, "the skeleton-free baseline should lose markers on this take ({baseline:.1}%)");

    // The same motion as already reconstructed 3-D points (what Vicon, QTM or Motive export):
    // the truth markers with labels stripped, shuffled in every frame, 10% punched out as gaps.
    let (gaps, _present) = write_unlabeled_c3d(&dir.path().join("truth/markers.csv"), &dir.path().join("unlabeled.c3d"), 0.10, 7);
    let summary = skelcap(&[
        "capture",
        &p("unlabeled.c3d"),
        "--subject",
        &p("truth/subject.json"),
        "--labels",
        &p("take/labels.csv"),
        "--out-dir",
        &p("out3d"),
    ]);
    eprintln!("{summary}");
    check_output_digest("fast_take_3d_input", &dir.path().join("out3d"));
    skelcap(&["evaluate", &p("out3d"), "--truth", &p("truth")]);
    let e = read_json(&dir.path().join("out3d/evaluation.json"));
    let by_source = |s: &str, key: &str| {
        e["by_source"].as_array().unwrap().iter().find(|b| b["source"] == s).and_then(|b| b[key].as_f64()).unwrap_or(0.0)
    };
    // Present points come back as reconstructed rows, gaps as filled (predicted or bound) rows.
    let present = by_source("trinocular", "rows");
    let relabeled = 100.0 * by_source("trinocular", "correct") / present.max(1.0);
    let filled_rows = by_source("predicted", "rows") + by_source("bound", "rows");
    let filled_rms = ((by_source("predicted", "rms_mm").powi(2) * by_source("predicted", "rows")
        + by_source("bound", "rms_mm").powi(2) * by_source("bound", "rows"))
        / filled_rows.max(1.0))
    .sqrt();
    eprintln!("3-D input: {relabeled:.3}% of {present} present points relabeled correctly; {gaps} gaps, {filled_rows} filled rows, RMS {filled_rms:.2} mm; swaps {}", e["swaps"]);
    assert_eq!(e["missing"], 0);
    // Measured (2026-12-14) 99.967% relabeled and 5 short swaps of the wrist pairs (RWRA/RWRB,
    // LWRA/LWRB) through gaps at 45 mm/frame; the issue asks for 0, so this is a regression guard,
    // not the goal.
    assert!(e["swaps"].as_u64().unwrap() <= 2, "swaps {}", e["swaps"]);
    assert!(relabeled >= 99.9, "{relabeled:.3}% relabeled");
    assert!(filled_rms <= 15.0, "gap filling {filled_rms:.2} mm RMS");
}

#[test]
fn bad_subject_files_and_labels_exit_2_with_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    let clip = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/clips/135_02_clip.c3d");
    skelcap(&["simulate", "--c3d", clip.to_str().unwrap(), "--frames", "0..30", "--out", &p("take"), "--truth", &p("truth")]);
    let run = |subject: &str| {
        let out = Command::new(env!("CARGO_BIN_EXE_skelcap"))
            .args(["capture", &p("take"), "--subject", subject, "--out-dir", &p("out")])
            .output()
            .unwrap();
        (out.status.code(), String::from_utf8_lossy(&out.stderr).trim().to_string())
    };
    std::fs::write(p("other.json"), r#"{"format": "something-else", "version": 1}"#).unwrap();
    let (code, err) = run(&p("other.json"));
    assert_eq!(code, Some(2));
    assert!(err.contains("other.json") && err.contains("field `format`") && err.lines().count() == 1, "{err}");
    let (code, err) = run(&p("missing.json"));
    assert_eq!(code, Some(2));
    assert!(err.contains("missing.json") && err.lines().count() == 1, "{err}");
    assert_eq!(err.matches("os error").count(), 1, "the cause is said once: {err}");
    std::fs::write(p("broken.json"), "{\"format\": \"skelcap-subject\",").unwrap();
    let (code, err) = run(&p("broken.json"));
    assert_eq!(code, Some(2));
    assert!(err.contains("broken.json:1:"), "{err}");
    assert!(!dir.path().join("out").exists(), "no output on failure");
}

/// motion.bvh (Y up, cm: the default `--bvh-units`) read by bvhio reproduces joints.csv (Z up,
/// take units) turned Y up and scaled to cm, and the root's Y channel is its height above the
/// floor.
fn check_bvh_against_joints_csv(manifest: &Path, out: &Path) {
    let Some(read) = cli::bvh_reader::read_with_bvhio(&out.join("motion.bvh")) else { return };
    let take_mm = if std::fs::read_to_string(manifest).unwrap().contains("units = \"m\"") { 1000.0 } else { 1.0 };
    let csv = std::fs::read_to_string(out.join("joints.csv")).unwrap();
    let first_frame: usize = csv.lines().nth(1).unwrap().split(',').next().unwrap().parse().unwrap();
    let (mut worst, mut compared, mut worst_height) = (0.0f64, 0usize, 0.0f64);
    for line in csv.lines().skip(1) {
        let cells: Vec<&str> = line.split(',').collect();
        let frame = cells[0].parse::<usize>().unwrap() - first_frame;
        let [x, y, z] = [2, 3, 4].map(|k| cells[k].parse::<f64>().unwrap() * take_mm);
        let expected_cm = glam::DVec3::new(x, z, -y) / 10.0;
        let joint = read.joints.iter().position(|n| n == cells[1]).unwrap_or_else(|| panic!("{} not in motion.bvh", cells[1]));
        let theirs = read.positions[frame][joint];
        worst = worst.max(theirs.distance(expected_cm) * 10.0);
        if cells[1] == "humanoid_root" {
            worst_height = worst_height.max((theirs.y * 10.0 - z).abs());
        }
        compared += 1;
    }
    eprintln!(
        "motion.bvh in bvhio: {compared} joint-frames, worst {worst:.4} mm from joints.csv turned Y up in cm; root Y = height above the floor within {worst_height:.4} mm"
    );
    assert_eq!(compared, read.frames * read.joints.len(), "joints.csv has every joint in every frame");
    // joints.csv holds 3 decimals of mm, the BVH 4 of cm (1 µm) and bvhio computes in f32.
    assert!(worst < 0.01, "worst {worst} mm");
    assert!(worst_height < 0.01, "root height off by {worst_height} mm");
}
