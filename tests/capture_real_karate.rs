//! Skeleton-based capture of real karate: CMU 135_02 (captured markers, soft tissue and all)
//! filmed by the simulator's ring of 8, the subject calibrated on its first 1,200 frames with only
//! the first-frame labels, then those frames captured with it.
//!
//! This is the karate line on the frames the subject was calibrated on (the issue asks for
//! 99.9% on frames 1200..5202, where capture is still lost; the closing notes quote that figure).
//! A regression guard, not the target: measured when written (2026-12-13, seed 1) 83.3% of
//! marker-frames correct, 103 swaps (the skeleton-free baseline identifies 78.8%). The figure
//! depends on the noise draw through the calibration: seeds 2 and 3 give 48% and 59%, and the same
//! frames cut from a 5,202-frame simulation 95.0%; their calibrated limbs differ by up to 47 mm
//! (a forearm located from 144 frames in one draw, 556 in another).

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
    assert!(swaps <= 120, "{swaps} swaps");
}
