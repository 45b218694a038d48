//! Skeleton-based capture of real karate: CMU 135_02 (captured markers, soft tissue and all)
//! filmed by the simulator's ring of 8, the subject calibrated on its first 1,200 frames with only
//! the first-frame labels, then those frames captured with it.
//!
//! This is the karate line on the frames the subject was calibrated on (the issue asks for
//! 99.9% on frames 1200..5202, where capture is still lost; the closing notes quote that figure).
//! A regression guard, not the target: measured (2026-12-13, seed 1) 82.8% of marker-frames
//! correct, 73 swaps (the skeleton-free baseline identifies 78.8%); the calm first 600 frames
//! 97.9%, and the capture is lost in the fast part after frame 650 (an open issue). The figure
//! depends on the noise draw through the calibration: noise draws 2 and 3 give 50.6% and 57.8%
//! (first 600 frames 94.7% and 93.6%; with the calibration before the ankle rule, the reattached
//! thigh markers and the global fit's posture prior: 49.5% and 47.9%, first 600 frames 93.8% and
//! 79.2%).

mod cli;
use cli::{read_json, shared_c3d, skelcap};

#[test]
fn capture_real_karate_with_a_subject_calibrated_on_it() {
    let Some(c3d) = shared_c3d("cmu/135_02.c3d") else { return };
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    skelcap(&["simulate", "--c3d", c3d.to_str().unwrap(), "--frames", "0..1200", "--out", &p("take"), "--truth", &p("truth")]);
    eprintln!("{}", skelcap(&["calibrate", &p("take"), "-o", &p("subject.json"), "--out-dir", &p("cal")]));
    eprintln!("{}", skelcap(&["capture", &p("take"), "--subject", &p("subject.json"), "--out-dir", &p("out")]));
    skelcap(&["evaluate", &p("out"), "--truth", &p("truth")]);
    let e = read_json(&dir.path().join("out/evaluation.json"));
    let correct = e["percent_correct"].as_f64().unwrap();
    let swaps = e["swaps"].as_u64().unwrap();
    eprintln!("real karate 0..1200: {correct:.2}% correct, {swaps} swaps");
    assert_eq!(e["missing"], 0, "every truth marker-frame has a row");
    assert!(correct >= 78.0, "{correct:.2}% of marker-frames correct");
    assert!(swaps <= 100, "{swaps} swaps");
    let per_frame: Vec<f64> = e["per_frame_percent_correct"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    let calm = per_frame[..600].iter().sum::<f64>() / 600.0;
    eprintln!("first 600 frames: {calm:.2}% correct");
    assert!(calm >= 96.0, "the calm first 600 frames: {calm:.2}% correct");
}
