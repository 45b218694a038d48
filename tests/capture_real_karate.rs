//! Skeleton-based capture of real karate: CMU 135_02 (captured markers, soft tissue and all)
//! filmed by the simulator's ring of 8. The subject is calibrated on frames 0..1200 with only the
//! first-frame labels; it then captures those frames, and frames 1200..5202 as a take of their
//! own (the karate line: the simulator films them as a new take whose first frame is
//! 1200, with its own first-frame labels there).
//!
//! A regression guard, not the target (the issue asks for 99.9% and 0 swaps). Measured
//! (2026-12-21, seed 1, the subject calibrated with the trunk and both sides measured, with
//! identification by the subject's rigid marker pairs, tracks continued across short gaps onto
//! leftover points, leftover points given after the fit to the missing marker the fitted
//! skeleton carries near them, predicted markers placed on the line of sight of a camera that
//! still sees them (found by their image tracks there, or near where the skeleton puts them,
//! their lines of sight also fitted), no binding of a point where its marker last sat in its
//! segment, and none farther than 20 mm: such a point loses its identity; a rigid marker
//! missing for one frame extrapolated from its track; no recovery of a point step 3 left
//! contested): frames 0..1200 99.79% of marker-frames correct, 2 swaps, the calm first 600
//! frames 99.99%; frames 1200..5202 99.64%, 5 swaps, the last 1,002 frames 99.36% (11 swaps
//! while the recovery tried contested points; 99.62% / 10 carried by the skeleton; 99.58% / 9 binding any distance;
//! 99.63% / 7 with the subject of the table's trunk; 2026-12-14, before the marker pairs: 98.01%
//! / 3 swaps and 95.69% / 40 swaps). Most errors left are rows of the wrist markers (the left
//! wrist's WRB: within 20 mm of its finger marker, their images merged), and of the toe
//! markers: the right one moves on the foot in frames ~2180-4800 of the take (its distance to
//! the heel goes from 248 to 185-200 mm within 20 frames, to the ankle from 189 to 131), the
//! left one leaves the foot in frames 3284-3290 and the data put it 35 mm under the floor, 180
//! mm from the fifth metatarsal, for 160 frames (160 rows: 0.1% of the take).
//! The two harder lines on frames 1200..5202 (it asks 99.5% / 0 swaps and 99.9%): with
//! 2 ghosts per view, 0.6 px noise and 3% dropouts 99.57% correct, 5 swaps — the 99.5% met, not
//! the 0 swaps (99.56% / 8 while the recovery tried contested points, 99.49% / 8 while capture
//! left the foot's joints below the talus free, 99.46% / 8
//! carried by the skeleton, 99.36% / 8 binding any distance; 98.73% / 11 before the last steps of
//! 2026-12-21's morning, 95.22% / 50 before the pairs); as unlabeled 3-D points with 10% gaps 99.98% of present points relabeled
//! correctly, 8 swaps (7 while the recovery tried contested points), the 16,480 filled rows
//! 4.5 mm RMS from the truth (8.7 mm and 6 swaps
//! without the one-frame extrapolation; another draw of the gaps: 99.97%, 5 swaps) — the 99.9% met (97.39% / 121 swaps when tracks neither
//! spanned gaps nor were exchanged by partners and nothing was identified by elimination;
//! 93.28% / 145 before the pairs).

mod cli;

// Regression limits of the harder lines, a little under today's measurements (see the module
// doc); the 3-D line's is the issue's own.
const HARD_MIN_CORRECT: f64 = 99.45;
const HARD_MAX_SWAPS: u64 = 8;
const THREE_D_MIN_RELABELED: f64 = 99.9;
const THREE_D_MAX_SWAPS: u64 = 12;
use cli::{read_json, shared_c3d, skelcap, write_unlabeled_c3d};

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
    assert!(correct >= 99.65, "frames 0..1200: {correct:.2}% of marker-frames correct");
    assert!(swaps <= 8, "frames 0..1200: {swaps} swaps");
    assert!(calm >= 99.5, "the calm first 600 frames: {calm:.2}% correct");

    let (correct, swaps, per_frame, baseline) = capture_and_score(&p("rest"), &p("subject.json"), &p("rest_truth"), &p("out_rest"));
    let last_thousand = per_frame[3000..].iter().sum::<f64>() / (per_frame.len() - 3000) as f64;
    eprintln!("real karate 1200..5202: {correct:.2}% correct, {swaps} swaps, last 1,002 frames {last_thousand:.2}%; track baseline {baseline:.1}% identified");
    assert!(correct >= 99.5, "frames 1200..5202: {correct:.2}% of marker-frames correct");
    assert!(swaps <= 8, "frames 1200..5202: {swaps} swaps");
    // The subject is not lost for good: the last thousand frames are still mostly right.
    assert!(last_thousand >= 99.1, "frames 4200..5202: {last_thousand:.2}% correct");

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
    skelcap(&["capture", &p("unlabeled.c3d"), "--subject", &p("subject.json"), "--labels", &p("rest/labels.csv"), "--out-dir", &p("out3d")]);
    skelcap(&["evaluate", &p("out3d"), "--truth", &p("rest_truth")]);
    let e = read_json(&dir.path().join("out3d/evaluation.json"));
    let relabeled_rows: f64 = e["by_source"].as_array().unwrap().iter().filter(|b| b["source"] == "trinocular").map(|b| b["correct"].as_f64().unwrap()).sum();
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
