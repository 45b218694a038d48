//! Cells of issue 20's generalization matrix short enough for a test (the whole matrix is
//! `cargo run --release --example generalization_matrix`): real motions of three labs' marker
//! sets filmed through the uneven 6-camera rig with distortion, each calibrated on its own first
//! half (no gym) and captured on its second, scored against the simulator's truth.
//!
//! Each of these failed before the marker set's segments reached calibration: the Qualisys and
//! Rajagopal subjects were written with a marker that had no fitted frame (a `null` radius the
//! subject file could not read back), and the pagoda take exchanged its waist markers.

mod cli;
use cli::{read_json, shared_data, skelcap};

use std::path::Path;

/// Film frames `a..b` and `b..c` of `file` (under ../shared/data) through the uneven rig with
/// noise seed `seed`, calibrate on the first part and capture the second; the capture's
/// (% correct, swaps, rows / truth marker-frames %).
fn calibrate_on_first_half_and_capture(file: &str, markerset: Option<&str>, [a, b, c]: [usize; 3], seed: &str) -> Option<(f64, u64, f64)> {
    let file = shared_data(file)?;
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).display().to_string();
    let input = if file.extension().is_some_and(|e| e == "trc") { "--trc" } else { "--c3d" };
    let file = file.display().to_string();
    let set = markerset.map(|s| Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/markersets").join(s).display().to_string());
    for (take, truth, frames) in [("gym", "gym_truth", format!("{a}..{b}")), ("take", "take_truth", format!("{b}..{c}"))] {
        let (take, truth) = (p(take), p(truth));
        let mut args = vec!["simulate", input, &file, "--out", &take, "--truth", &truth, "--rig", "uneven6", "--seed", seed];
        args.extend(["--frames", &frames]);
        if let Some(set) = &set {
            args.extend(["--markerset", set.as_str()]);
        }
        skelcap(&args);
    }
    eprintln!("{}", skelcap(&["calibrate", &p("gym"), "-o", &p("subject.json"), "--out-dir", &p("cal")]));
    skelcap(&["capture", &p("take"), "--subject", &p("subject.json"), "--out-dir", &p("out"), "--no-baseline"]);
    skelcap(&["evaluate", &p("out"), "--truth", &p("take_truth")]);
    let e = read_json(&dir.path().join("out/evaluation.json"));
    let rows = e["rows"].as_f64().unwrap() / e["truth_marker_frames"].as_f64().unwrap() * 100.0;
    Some((e["percent_correct"].as_f64().unwrap(), e["swaps"].as_u64().unwrap(), rows))
}

#[test]
fn qualisys_full_body_set_through_the_uneven_rig() {
    let Some((correct, swaps, rows)) =
        calibrate_on_first_half_and_capture("c3d/ezc3d_testfiles/Qualisys.c3d", Some("qualisys_fullbody.toml"), [0, 170, 340], "1")
    else {
        return;
    };
    eprintln!("Qualisys.c3d, uneven6, seed 1: {correct:.2}% correct, {swaps} swaps, {rows:.2}% rows");
    // Measured: 99.72%, 0 swaps (the calibration failed before).
    assert!(correct >= 99.5 && swaps == 0 && rows == 100.0, "{correct:.2}% correct, {swaps} swaps, {rows:.2}% rows");
}

#[test]
fn rajagopal_set_through_the_uneven_rig() {
    let Some((correct, swaps, rows)) =
        calibrate_on_first_half_and_capture("trc/rajagopal/walk.trc", Some("rajagopal.toml"), [0, 119, 238], "2")
    else {
        return;
    };
    eprintln!("Rajagopal walk, uneven6, seed 2: {correct:.2}% correct, {swaps} swaps, {rows:.2}% rows");
    // Measured: 100.00%, 0 swaps (the subject file could not be read back before).
    assert!(correct >= 99.9 && swaps == 0 && rows == 100.0, "{correct:.2}% correct, {swaps} swaps, {rows:.2}% rows");
}

#[test]
fn pagoda_walk_through_the_uneven_rig() {
    let Some((correct, swaps, rows)) = calibrate_on_first_half_and_capture("c3d/pagoda/cooper-motion.c3d", None, [0, 172, 343], "3") else {
        return;
    };
    eprintln!("pagoda cooper, uneven6, seed 3: {correct:.2}% correct, {swaps} swaps, {rows:.2}% rows");
    // Measured: 99.99%, 0 swaps (94.29% and 20 swaps of the waist markers before).
    assert!(correct >= 99.9 && swaps == 0 && rows == 100.0, "{correct:.2}% correct, {swaps} swaps, {rows:.2}% rows");
}
