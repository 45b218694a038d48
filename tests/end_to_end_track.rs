//! simulate → track → evaluate, through the real binary, on real motion (CMU 135_02 karate, the
//! issue's acceptance figures) and on the bundled clip (always available).

mod cli;
use cli::{shared_c3d, skelcap};

use std::path::Path;

/// The figures the acceptance lines speak of, read from evaluation.json.
struct Figures {
    wrong: u64,
    swaps: u64,
    trinocular_rms_mm: f64,
    trinocular_rows: u64,
    first_100_percent: f64,
    percent_correct: f64,
}

fn simulate_track_evaluate(c3d: &Path, frames: &str, rig: &str, extra: &[&str]) -> Figures {
    let dir = tempfile::tempdir().unwrap();
    let (take, truth, out) = (dir.path().join("take"), dir.path().join("truth"), dir.path().join("out"));
    let mut args = vec!["simulate", "--c3d", c3d.to_str().unwrap(), "--frames", frames, "--rig", rig];
    args.extend_from_slice(&["--out", take.to_str().unwrap(), "--truth", truth.to_str().unwrap()]);
    args.extend_from_slice(extra);
    skelcap(&args);
    skelcap(&["track", take.to_str().unwrap(), "--out-dir", out.to_str().unwrap()]);
    let summary = skelcap(&["evaluate", out.to_str().unwrap(), "--truth", truth.to_str().unwrap()]);
    eprintln!("{rig} {frames}: {summary}");
    let e: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("evaluation.json")).unwrap()).unwrap();
    let trinocular = e["by_source"].as_array().unwrap().iter().find(|s| s["source"] == "trinocular").unwrap().clone();
    let curve: Vec<f64> = e["per_frame_percent_correct"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["frames"].as_u64().unwrap() as usize, curve.len());
    Figures {
        wrong: e["wrong_rows"].as_u64().unwrap(),
        swaps: e["swaps"].as_u64().unwrap(),
        trinocular_rms_mm: trinocular["rms_mm"].as_f64().unwrap(),
        trinocular_rows: trinocular["rows"].as_u64().unwrap(),
        first_100_percent: curve.iter().take(100).sum::<f64>() / curve.len().min(100) as f64,
        percent_correct: e["percent_correct"].as_f64().unwrap(),
    }
}

#[test]
fn karate_ring8_default_realism_has_no_wrong_label_and_sub_millimetre_error() {
    let Some(c3d) = shared_c3d("cmu/135_02.c3d") else { return };
    let f = simulate_track_evaluate(&c3d, "0..1200", "ring8", &[]);
    assert_eq!(f.wrong, 0, "wrong labels");
    assert_eq!(f.swaps, 0, "swaps");
    assert!(f.trinocular_rms_mm <= 1.0, "trinocular RMS {:.3} mm", f.trinocular_rms_mm);
    assert!(f.first_100_percent >= 99.0, "first 100 frames {:.2}%", f.first_100_percent);
    assert!(f.trinocular_rows > 30_000, "only {} trinocular rows", f.trinocular_rows);
}

#[test]
fn karate_uneven6_with_lens_distortion_stays_accurate() {
    let Some(c3d) = shared_c3d("cmu/135_02.c3d") else { return };
    let f = simulate_track_evaluate(&c3d, "0..1200", "uneven6", &[]);
    assert_eq!(f.wrong, 0, "wrong labels");
    assert_eq!(f.swaps, 0, "swaps");
    assert!(f.trinocular_rms_mm <= 1.5, "trinocular RMS {:.3} mm", f.trinocular_rms_mm);
    // Six uneven cameras see many markers in fewer than two views, where the baseline must let
    // them go (measured 94.8% over the first 100 frames); guard against regressions.
    assert!(f.first_100_percent >= 90.0, "first 100 frames {:.2}%", f.first_100_percent);
}

#[test]
fn harsh_realism_on_a_ring_of_12_in_projection_form_and_metres_never_mislabels() {
    let Some(c3d) = shared_c3d("cmu/135_02.c3d") else { return };
    let extra = ["--noise-px", "0.6", "--ghosts", "2", "--dropout", "0.03", "--projection-form", "--units", "m", "--seed", "4"];
    let f = simulate_track_evaluate(&c3d, "1200..2400", "ring12", &extra);
    assert_eq!(f.wrong, 0, "wrong labels");
    assert_eq!(f.swaps, 0, "swaps");
    assert!(f.trinocular_rms_mm <= 1.5, "trinocular RMS {:.3} mm", f.trinocular_rms_mm);
}

#[test]
fn bundled_clip_tracks_without_shared_data() {
    let clip = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/clips/135_02_clip.c3d");
    let f = simulate_track_evaluate(&clip, "0..300", "ring8", &[]);
    assert_eq!(f.wrong, 0);
    assert_eq!(f.swaps, 0);
    assert!(f.trinocular_rms_mm <= 1.0, "trinocular RMS {:.3} mm", f.trinocular_rms_mm);
    assert!(f.first_100_percent >= 99.0, "first 100 frames {:.2}%", f.first_100_percent);
    assert!(f.percent_correct > 80.0, "{:.1}% correct", f.percent_correct);
}
