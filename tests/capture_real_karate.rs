//! Skeleton-based capture of real karate: CMU 135_02 (captured markers, soft tissue and all)
//! filmed by the simulator's ring of 8. The subject is calibrated on frames 0..1200 with only the
//! first-frame labels; it then captures those frames, and frames 1200..5202 as a take of their
//! own (the karate line: the simulator films them as a new take whose first frame is
//! 1200, with its own first-frame labels there).
//!
//! A regression guard, not the target (the issue asks for 99.9% and 0 swaps). Measured
//! (2026-12-14, seed 1): frames 0..1200 94.07% of marker-frames correct, 55 swaps, the calm first
//! 600 frames 97.45%; frames 1200..5202 88.46%, 165 swaps, the last 1,002 frames 86.8%. Nine
//! errors in ten are forearm and hand markers: this performer's wrist markers sit 150 mm apart,
//! and the calibration take tracks them in under half its frames. Noise draws 2 and 3 give
//! 88.7% and 90.1% on frames 0..1200.

mod cli;
use cli::{read_json, shared_c3d, skelcap};

/// (% of marker-frames correct, swaps, per-frame % correct, the `track` baseline's % identified).
fn capture_and_score(take: &str, subject: &str, truth: &str, out: &str) -> (f64, u64, Vec<f64>, f64) {
    eprintln!("{}", skelcap(&["capture", take, "--subject", subject, "--out-dir", out]));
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

    let (correct, swaps, per_frame, baseline) = capture_and_score(&p("calm"), &p("subject.json"), &p("calm_truth"), &p("out_calm"));
    let calm = per_frame[..600].iter().sum::<f64>() / 600.0;
    eprintln!("real karate 0..1200: {correct:.2}% correct, {swaps} swaps, first 600 frames {calm:.2}%; track baseline {baseline:.1}% identified");
    assert!(correct >= 90.0, "frames 0..1200: {correct:.2}% of marker-frames correct");
    assert!(swaps <= 80, "frames 0..1200: {swaps} swaps");
    assert!(calm >= 96.5, "the calm first 600 frames: {calm:.2}% correct");

    let (correct, swaps, per_frame, baseline) = capture_and_score(&p("rest"), &p("subject.json"), &p("rest_truth"), &p("out_rest"));
    let last_thousand = per_frame[3000..].iter().sum::<f64>() / (per_frame.len() - 3000) as f64;
    eprintln!("real karate 1200..5202: {correct:.2}% correct, {swaps} swaps, last 1,002 frames {last_thousand:.2}%; track baseline {baseline:.1}% identified");
    assert!(correct >= 86.0, "frames 1200..5202: {correct:.2}% of marker-frames correct");
    assert!(swaps <= 250, "frames 1200..5202: {swaps} swaps");
    // The subject is not lost for good: the last thousand frames are still mostly right.
    assert!(last_thousand >= 80.0, "frames 4200..5202: {last_thousand:.2}% correct");
}
