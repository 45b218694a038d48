//! Automatic labelling (issue 21) through `skelcap capture` on a take folder with no labels file:
//! the CMU karate take filmed by the ring of 8 (calibrated on its first 1,200 frames), labelled
//! from the subject alone, against the truth and against the labelled run; and a subject of
//! another performer with another marker set (Qualisys.c3d's) refused, both ways round.

mod cli;

use std::path::Path;
use std::process::Command;

use cli::{read_json, shared_data, skelcap};

/// Film frames `frames` of `file` (under ../shared/data) into `dir/NAME` and `dir/NAME_truth`.
fn simulate(dir: &Path, file: &Path, markerset: Option<&str>, name: &str, frames: &str) {
    let p = |n: &str| dir.join(n).display().to_string();
    let input = if file.extension().is_some_and(|e| e == "trc") { "--trc" } else { "--c3d" };
    let file = file.display().to_string();
    let (take, truth) = (p(name), p(&format!("{name}_truth")));
    let mut args = vec!["simulate", input, &file, "--out", &take, "--truth", &truth, "--rig", "ring8", "--seed", "1", "--frames", frames];
    let set = markerset.map(|s| Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/markersets").join(s).display().to_string());
    if let Some(set) = &set {
        args.extend(["--markerset", set.as_str()]);
    }
    skelcap(&args);
}

/// The `auto` rows of an output's first frame: (labels, those on their own marker's true
/// position: nearest it of all markers, within 10 mm).
fn first_frame_labels_right(out: &Path, truth_csv: &Path) -> (usize, usize) {
    let truth: Vec<(String, glam::DVec3)> = std::fs::read_to_string(truth_csv)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|f| f[0] == "0")
        .map(|f| (f[1].to_string(), glam::DVec3::new(f[2].parse().unwrap(), f[3].parse().unwrap(), f[4].parse().unwrap())))
        .collect();
    let (mut labels, mut right) = (0, 0);
    for line in std::fs::read_to_string(out.join("markers.csv")).unwrap().lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        if f[0] != "0" || f[6] != "auto" {
            continue;
        }
        let p = glam::DVec3::new(f[2].parse().unwrap(), f[3].parse().unwrap(), f[4].parse().unwrap());
        let (name, d) = truth.iter().map(|(n, t)| (n, t.distance(p))).min_by(|a, b| a.1.total_cmp(&b.1)).unwrap();
        labels += 1;
        right += (name == f[1] && d <= 10.0) as usize;
    }
    (labels, right)
}

/// `skelcap capture` expected to refuse: its one-line message (exit status 2, no output folder).
fn refused(take: &Path, subject: &Path, out: &Path) -> String {
    let run = Command::new(env!("CARGO_BIN_EXE_skelcap"))
        .args(["capture", take.to_str().unwrap(), "--subject", subject.to_str().unwrap(), "--out-dir", out.to_str().unwrap()])
        .args(["--no-baseline"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr).into_owned();
    assert_eq!(run.status.code(), Some(2), "{stderr}");
    assert!(!out.exists(), "{} written by a refused capture", out.display());
    let errors: Vec<&str> = stderr.lines().filter(|l| l.starts_with("skelcap: error:")).collect();
    assert_eq!(errors.len(), 1, "{stderr}");
    errors[0].to_string()
}

#[test]
fn karate_is_labelled_from_its_subject_and_another_performer_is_refused() {
    let (Some(karate), Some(qualisys)) = (shared_data("c3d/cmu/135_02.c3d"), shared_data("c3d/ezc3d_testfiles/Qualisys.c3d")) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let p = |n: &str| d.join(n).display().to_string();
    simulate(d, &karate, None, "gym", "0..1200");
    simulate(d, &karate, None, "take", "1200..1600");
    skelcap(&["calibrate", &p("gym"), "-o", &p("subject.json"), "--out-dir", &p("cal")]);
    skelcap(&["capture", &p("take"), "--subject", &p("subject.json"), "--out-dir", &p("labelled"), "--no-baseline"]);
    std::fs::rename(d.join("take/labels.csv"), d.join("take_labels.csv")).unwrap();
    let said = skelcap(&["capture", &p("take"), "--subject", &p("subject.json"), "--out-dir", &p("auto"), "--no-baseline"]);
    assert!(said.contains("auto-labelled"), "{said}");
    let report = read_json(&d.join("auto/report.json"));
    assert_eq!(report["auto_label"]["frame"], 0, "{}", report["auto_label"]);
    // Measured: 38 of the 41 markers labelled in frame 0 (the other three are found by the
    // skeleton in the next frames), every one on its own marker.
    let (labels, right) = first_frame_labels_right(&d.join("auto"), &d.join("take_truth/markers.csv"));
    assert!(labels >= 38 && right == labels, "{right} of {labels} frame-0 labels right");
    let score = |out: &str| {
        skelcap(&["evaluate", &p(out), "--truth", &p("take_truth")]);
        let e = read_json(&d.join(out).join("evaluation.json"));
        (e["percent_correct"].as_f64().unwrap(), e["swaps"].as_u64().unwrap())
    };
    let ((labelled, labelled_swaps), (auto, auto_swaps)) = (score("labelled"), score("auto"));
    eprintln!("karate 1200..1600, ring8: labelled {labelled:.2}% / {labelled_swaps} swaps, automatic {auto:.2}% / {auto_swaps} swaps");
    assert!(
        auto >= labelled - 0.05 && auto_swaps <= labelled_swaps,
        "automatic {auto:.2}%/{auto_swaps}, labelled {labelled:.2}%/{labelled_swaps}"
    );

    // Another performer with another marker set, both ways round.
    simulate(d, &qualisys, Some("qualisys_fullbody.toml"), "q_gym", "0..170");
    simulate(d, &qualisys, Some("qualisys_fullbody.toml"), "q_take", "170..340");
    skelcap(&["calibrate", &p("q_gym"), "-o", &p("q_subject.json"), "--out-dir", &p("q_cal")]);
    std::fs::remove_file(d.join("q_take/labels.csv")).unwrap();
    for (take, subject) in [("take", "q_subject.json"), ("q_take", "subject.json")] {
        let message = refused(&d.join(take), &d.join(subject), &d.join(format!("refused_{take}")));
        assert!(message.contains("was not found in frames 0..10"), "{message}");
    }
}
