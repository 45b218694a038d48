//! Skeleton-based capture of real karate: CMU 135_02 (captured markers, soft tissue and all)
//! filmed by the simulator's ring of 8. The subject is calibrated on frames 0..1200 with only the
//! first-frame labels; it then captures those frames, and frames 1200..5202 as a take of their
//! own (the karate line: the simulator films them as a new take whose first frame is
//! 1200, with its own first-frame labels there).
//!
//! A regression guard a little under today's figures. Measured 2026-12-21 (seed 1; the subject
//! calibrated with the trunk, both sides and the feet's placement; identification by rigid
//! marker pairs, tracked points taking every view they reproject onto, a 100° visibility limit,
//! lost markers following their own track off the skeleton onto points nothing explains, and
//! tracked points their partners contradict offered to the other markers or moved to a free
//! point that keeps the partners' distances):
//! - frames 0..1200: 99.83% of marker-frames correct, 3 swaps, the calm first 600 frames 100.00%;
//! - frames 1200..5202 (the karate line, 99.9% / 0 swaps): **99.91%, 0 swaps**, the last
//!   1,002 frames 99.93% (99.91% / 2 swaps before the partners' check of tracked points; 99.64%
//!   / 5 before the follow; 2026-12-14, before the marker pairs, 95.69% / 40). The left toe
//!   marker leaves the shoe in frames 3284-3290 and lies on the floor, 180 mm from the fifth
//!   metatarsal, for 160 frames: its own track follows it there. Other noise seeds of the same
//!   take: 99.90% / 1 swap, 99.91% / 3. Most errors left are rows of the wrist markers (the
//!   left wrist's WRB within 20-30 mm of its finger marker, where the data break their
//!   calibrated 62 mm, their images merged in fists, and the same hand brushing the waist);
//!   the other seeds' swaps are there;
//! - the same frames with 2 ghosts per view, 0.6 px noise and 3% dropouts (the issue asks 99.5% /
//!   0 swaps): 99.86%, **0 swaps** (noise seeds 2 and 3: 99.85% / 2 swaps, 99.85% / 4; seed 1
//!   99.85% / 1 before the partners' check of tracked points;
//!   99.57% / 5 before the follow);
//! - as unlabeled 3-D points with 10% gaps (the issue asks 99.9%): 99.98% of present points
//!   relabeled correctly, 8 swaps, the 16,478 filled rows 4.5 mm RMS from the truth (another draw
//!   of the gaps: 99.97%, 5 swaps; 93.28% / 145 before the pairs).

mod cli;

// Regression limits of the harder lines, a little under today's measurements (see the module
// doc); the 3-D line's is the issue's own.
const HARD_MIN_CORRECT: f64 = 99.8;
const HARD_MAX_SWAPS: u64 = 1;
const THREE_D_MIN_RELABELED: f64 = 99.9;
const THREE_D_MAX_SWAPS: u64 = 12;
use cli::{check_output_digest, read_json, shared_c3d, skelcap, write_unlabeled_c3d};

/// (% of marker-frames correct, swaps, per-frame % correct, the `track` baseline's % identified).
fn capture_and_score(take: &str, subject: &str, truth: &str, out: &str) -> (f64, u64, Vec<f64>, f64) {
    eprintln!("{}", skelcap(&["capture", take, "--subject", subject, "--out-dir", out]));
    check_output_digest(&format!("karate_{}", std::path::Path::new(out).file_name().unwrap().to_string_lossy()), std::path::Path::new(out));
    skelcap(&["evaluate", out, "--truth", truth]);
    let e = read_json(&std::path::Path::new(out).join("evaluation.json"));
    let report = read_json(&std::path::Path::new(out).join("report.json"));
    assert_eq!(e["missing"], 0, "every truth marker-frame has a row");
    let per_frame = e["per_frame_percent_correct"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    (
        e["percent_correct"].as_f64().unwrap(),
        e["swaps"].as_u64().unwrap(),
        per_frame,
        report["baseline"]["identified_percent_overall"].as_f64().unwrap(),
    )
}

#[test]
fn capture_real_karate_with_a_subject_calibrated_on_its_first_1200_frames() {
    let Some(c3d) = shared_c3d("cmu/135_02.c3d") else { return };
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    let c3d = c3d.to_str().unwrap();
    skelcap(&["simulate", "--c3d", c3d, "--frames", "0..1200", "--out", &p("calm"), "--truth", &p("calm_truth")]);
    skelcap(&["simulate", "--c3d", c3d, "--frames", "1200..5202", "--out", &p("rest"), "--truth", &p("rest_truth")]);
    eprintln!("{}", skelcap(&["calibrate", &p("calm"), "-o", &p("subject.json"), "--out-dir", &p("cal")]));
    std::fs::copy(p("subject.json"), dir.path().join("cal/subject.json")).unwrap();
    check_output_digest("karate_calibration", &dir.path().join("cal"));

    let (correct, swaps, per_frame, baseline) = capture_and_score(&p("calm"), &p("subject.json"), &p("calm_truth"), &p("out_calm"));
    let calm = per_frame[..600].iter().sum::<f64>() / 600.0;
    eprintln!(
        "real karate 0..1200: {correct:.2}% correct, {swaps} swaps, first 600 frames {calm:.2}%; track baseline {baseline:.1}% identified"
    );
    assert!(correct >= 99.75, "frames 0..1200: {correct:.2}% of marker-frames correct");
    assert!(swaps <= 5, "frames 0..1200: {swaps} swaps");
    assert!(calm >= 99.9, "the calm first 600 frames: {calm:.2}% correct");

    let (correct, swaps, per_frame, baseline) = capture_and_score(&p("rest"), &p("subject.json"), &p("rest_truth"), &p("out_rest"));
    let last_thousand = per_frame[3000..].iter().sum::<f64>() / (per_frame.len() - 3000) as f64;
    eprintln!("real karate 1200..5202: {correct:.2}% correct, {swaps} swaps, last 1,002 frames {last_thousand:.2}%; track baseline {baseline:.1}% identified");
    assert!(correct >= 99.88, "frames 1200..5202: {correct:.2}% of marker-frames correct");
    assert!(swaps <= 1, "frames 1200..5202: {swaps} swaps");
    // The subject is not lost for good: the last thousand frames are still mostly right.
    assert!(last_thousand >= 99.8, "frames 4200..5202: {last_thousand:.2}% correct");

    // The harder realism on the same frames: 2 ghosts per view per frame, 0.6 px noise,
    // 3% dropouts.
    let rest = ["--frames", "1200..5202", "--ghosts", "2", "--noise-px", "0.6", "--dropout", "0.03"];
    skelcap(&[&["simulate", "--c3d", c3d, "--out", &p("hard"), "--truth", &p("hard_truth")][..], &rest[..]].concat());
    let (correct, swaps, _, _) = capture_and_score(&p("hard"), &p("subject.json"), &p("hard_truth"), &p("out_hard"));
    eprintln!("real karate 1200..5202, 2 ghosts, 0.6 px, 3% dropouts: {correct:.2}% correct, {swaps} swaps");
    assert!(correct >= HARD_MIN_CORRECT, "harder realism: {correct:.2}% of marker-frames correct");
    assert!(swaps <= HARD_MAX_SWAPS, "harder realism: {swaps} swaps");

    // The same frames as already reconstructed 3-D points with labels stripped and 10% gaps (the
    // issue's 3-D input line on 135_02), from the labels of their first frame.
    let (gaps, present) = write_unlabeled_c3d(&dir.path().join("rest_truth/markers.csv"), &dir.path().join("unlabeled.c3d"), 0.10, 7);
    skelcap(&[
        "capture",
        &p("unlabeled.c3d"),
        "--subject",
        &p("subject.json"),
        "--labels",
        &p("rest/labels.csv"),
        "--out-dir",
        &p("out3d"),
    ]);
    check_output_digest("karate_out3d", &dir.path().join("out3d"));
    skelcap(&["evaluate", &p("out3d"), "--truth", &p("rest_truth")]);
    let e = read_json(&dir.path().join("out3d/evaluation.json"));
    let relabeled_rows: f64 =
        e["by_source"].as_array().unwrap().iter().filter(|b| b["source"] == "trinocular").map(|b| b["correct"].as_f64().unwrap()).sum();
    let relabeled = 100.0 * relabeled_rows / present as f64;
    let swaps = e["swaps"].as_u64().unwrap();
    let filled = e["by_source"].as_array().unwrap().iter().find(|b| b["source"] == "predicted").unwrap();
    eprintln!(
        "3-D input, 1200..5202: {relabeled:.2}% of {present} present points relabeled correctly ({gaps} gaps), {swaps} swaps; {} filled rows, RMS {:.1} mm",
        filled["rows"], filled["rms_mm"].as_f64().unwrap()
    );
    assert_eq!(e["missing"], 0, "every truth marker-frame has a row");
    assert!(relabeled >= THREE_D_MIN_RELABELED, "3-D input: {relabeled:.2}% relabeled");
    assert!(swaps <= THREE_D_MAX_SWAPS, "3-D input: {swaps} swaps");
}
