//! `skelcap batch` end to end on a small simulated shoot (tests/batch_shoot: a 1,000-frame gym and
//! three 240-frame fast takes, plus a broken take): the outputs are byte for byte those of
//! `skelcap calibrate` and `skelcap capture` run by hand; the summary's figures are the reports';
//! a failed take is reported without stopping the others and makes the exit status 2; a run
//! killed mid-way, or with a take's result removed or its input changed, finishes by running
//! only what is not done; `--take` jobs run at once calibrate the subject once, and `--merge`
//! gathers them.

mod batch_shoot;
mod cli;

use std::path::Path;
use std::process::{Command, Output};
use std::time::{Duration, Instant, SystemTime};

use batch_shoot::{small_shoot, CAPTURE_TAKES};
use cli::{output_digest, read_json, skelcap};

fn batch(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_skelcap")).arg("batch").args(args).output().expect("run skelcap batch")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// The summary's rows by take: (status, skipped, the row).
fn rows(out_dir: &Path) -> Vec<(String, String, bool, serde_json::Value)> {
    let summary = read_json(&out_dir.join("summary.json"));
    summary["takes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            (r["take"].as_str().unwrap().to_string(), r["status"].as_str().unwrap().to_string(), r["skipped"].as_bool().unwrap(), r.clone())
        })
        .collect()
}

fn modified(path: &Path) -> SystemTime {
    std::fs::metadata(path).unwrap().modified().unwrap()
}

#[test]
fn batch_matches_the_single_commands_reports_failures_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let Some(shoot) = small_shoot(dir.path()) else { return };
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    // A broken take: a copy of fast_2 whose centroids lose a field on line 3.
    let broken = shoot.join("broken");
    std::fs::create_dir(&broken).unwrap();
    for file in ["take.toml", "calibration.toml", "labels.csv"] {
        std::fs::copy(shoot.join("fast_2").join(file), broken.join(file)).unwrap();
    }
    let centroids = std::fs::read_to_string(shoot.join("fast_2/centroids.csv")).unwrap();
    let mut lines: Vec<&str> = centroids.lines().collect();
    lines[2] = "0,1,12.5";
    std::fs::write(broken.join("centroids.csv"), lines.join("\n") + "\n").unwrap();

    let shoot_s = shoot.to_str().unwrap();
    let listed = skelcap(&["batch", shoot_s, "--list"]);
    assert_eq!(listed.lines().collect::<Vec<_>>(), ["gym", "broken", "fast_2", "fast_3", "fast_4"], "calibrations first, then by name");

    let out = batch(&[shoot_s, "--out-dir", &p("out"), "--jobs", "2"]);
    let err = stderr(&out);
    eprintln!("{err}");
    assert_eq!(out.status.code(), Some(2), "a failed take makes the exit status 2");
    let last = err.lines().last().unwrap();
    assert!(last.starts_with("skelcap: error: 1 of 5 takes failed (first: broken: ") && last.contains("centroids.csv:3"), "{last}");
    assert_eq!(err.lines().filter(|l| l.starts_with("skelcap batch: [")).count(), 5, "one line per take");
    let first = rows(&dir.path().join("out"));
    let statuses: Vec<(&str, &str, bool)> = first.iter().map(|(t, s, k, _)| (t.as_str(), s.as_str(), *k)).collect();
    assert_eq!(
        statuses,
        [("gym", "ok", false), ("broken", "failed", false), ("fast_2", "ok", false), ("fast_3", "ok", false), ("fast_4", "ok", false)]
    );
    let summary = read_json(&dir.path().join("out/summary.json"));
    assert_eq!((summary["ok"].as_u64(), summary["failed"].as_u64(), summary["skipped"].as_u64()), (Some(4), Some(1), Some(0)));
    assert!(first[1].3["error"].as_str().unwrap().contains("centroids.csv:3"), "{}", first[1].3["error"]);

    // Each take's figures are its report's, and its outputs are those of the commands run alone.
    skelcap(&["calibrate", &format!("{shoot_s}/gym"), "-o", &p("alone/gym/subject.json"), "--out-dir", &p("alone/gym")]);
    assert_eq!(output_digest(&dir.path().join("out/gym")), output_digest(&dir.path().join("alone/gym")), "calibration");
    for (take, _, _, row) in first.iter().filter(|r| r.1 == "ok") {
        let report = read_json(&dir.path().join("out").join(take).join("report.json"));
        assert_eq!(row["frames"], report["frames"], "{take}");
        assert_eq!(row["frames"].as_u64(), Some(if take == "gym" { 1000 } else { 240 }), "{take}");
        assert_eq!(row["markers"].as_u64(), Some(41), "{take}");
        assert_eq!(row["observed_percent"], report["identified_percent_overall"], "{take}");
        assert_eq!(row["decisions"].as_u64(), Some(report["decisions"].as_array().unwrap().len() as u64), "{take}");
        if take != "gym" {
            // The shortened gym (1,000 frames) leaves the left wrist unlocated, and its markers'
            // radii are then measured from an unlocated joint: 88.6-91.4% observed on these takes
            // since calibration tracks more of the gym (96% before; see the closing note of
            // issue 20). This checks the batch's plumbing, not the calibration.
            assert!(row["observed_percent"].as_f64().unwrap() > 85.0, "{take}: {}", row["observed_percent"]);
            let alone = format!("alone/{take}");
            skelcap(&["capture", &format!("{shoot_s}/{take}"), "--subject", &p("alone/gym/subject.json"), "--out-dir", &p(&alone)]);
            assert_eq!(output_digest(&dir.path().join("out").join(take)), output_digest(&dir.path().join(alone)), "{take}");
        }
    }
    // summary.csv: the same rows, readable.
    let csv = std::fs::read_to_string(dir.path().join("out/summary.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    assert_eq!(header, "take,subject,command,status,skipped,frames,markers,observed_percent,decisions,seconds,error");
    let fast_3 = csv.lines().find(|l| l.starts_with("fast_3,")).unwrap();
    let observed = first[3].3["observed_percent"].as_f64().unwrap();
    assert!(fast_3.starts_with(&format!("fast_3,gym,capture,ok,false,240,41,{observed:.2},")), "{fast_3}");
    assert!(csv.lines().any(|l| l.starts_with("broken,gym,capture,failed,false,0,")), "{csv}");

    // Rerun after repairs: the broken take fixed, fast_2's result removed (as if killed before
    // writing it), fast_4's take.toml changed. Only those three run again.
    std::fs::copy(shoot.join("fast_2/centroids.csv"), broken.join("centroids.csv")).unwrap();
    std::fs::remove_file(dir.path().join("out/fast_2/batch.json")).unwrap();
    let toml = std::fs::read_to_string(shoot.join("fast_4/take.toml")).unwrap();
    std::fs::write(shoot.join("fast_4/take.toml"), toml + "\n").unwrap();
    let untouched = modified(&dir.path().join("out/fast_3/markers.csv"));
    let out = batch(&[shoot_s, "--out-dir", &p("out"), "--jobs", "2"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let second = rows(&dir.path().join("out"));
    let statuses: Vec<(&str, &str, bool)> = second.iter().map(|(t, s, k, _)| (t.as_str(), s.as_str(), *k)).collect();
    assert_eq!(
        statuses,
        [("gym", "ok", true), ("broken", "ok", false), ("fast_2", "ok", false), ("fast_3", "ok", true), ("fast_4", "ok", false)]
    );
    assert_eq!(modified(&dir.path().join("out/fast_3/markers.csv")), untouched, "a done take is not recomputed");
    assert_eq!(second[3].3["seconds"], first[3].3["seconds"], "a skipped take keeps its run's figures");
    assert_eq!(output_digest(&dir.path().join("out/broken")), output_digest(&dir.path().join("out/fast_2")), "the repaired copy");

    // Killed mid-way: the takes finished before the kill are skipped, the rest run.
    let mut child = Command::new(env!("CARGO_BIN_EXE_skelcap"))
        .args(["batch", shoot_s, "--out-dir", &p("killed"), "--jobs", "1"])
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while !dir.path().join("killed/broken/batch.json").exists() && start.elapsed() < Duration::from_secs(120) {
        std::thread::sleep(Duration::from_millis(10));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let done: Vec<bool> = ["gym", "broken", "fast_2", "fast_3", "fast_4"]
        .iter()
        .map(|t| dir.path().join("killed").join(t).join("batch.json").exists())
        .collect();
    eprintln!("done at the kill: {done:?}");
    assert!(done[0] && done[1], "the kill came after the first capture");
    let out = batch(&[shoot_s, "--out-dir", &p("killed"), "--jobs", "2"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let resumed = rows(&dir.path().join("killed"));
    assert_eq!(resumed.iter().map(|r| r.2).collect::<Vec<_>>(), done, "exactly the finished takes are skipped");
    assert!(resumed.iter().all(|r| r.1 == "ok"));
    for take in CAPTURE_TAKES {
        assert_eq!(output_digest(&dir.path().join("killed").join(take)), output_digest(&dir.path().join("out").join(take)), "{take}");
        let leftovers: Vec<_> = std::fs::read_dir(dir.path().join("killed").join(take))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with('.'))
            .collect();
        assert!(leftovers.is_empty(), "{take}: staging left behind: {leftovers:?}");
    }
}

#[test]
fn take_jobs_at_once_calibrate_the_subject_once_and_merge() {
    let dir = tempfile::tempdir().unwrap();
    let Some(shoot) = small_shoot(dir.path()) else { return };
    let (shoot_s, out) = (shoot.to_str().unwrap(), dir.path().join("out"));
    let out_s = out.to_str().unwrap();

    // Before any job: every take is reported as not run.
    let merged = batch(&[shoot_s, "--out-dir", out_s, "--merge"]);
    assert_eq!(merged.status.code(), Some(2));
    assert!(rows(&out).iter().all(|r| r.1 == "failed" && r.3["error"].as_str().unwrap().contains("no result")));

    // A job array's four tasks started together, by index: the three captures need the subject
    // that task 0 calibrates.
    let jobs: Vec<_> = (0..4)
        .map(|i| {
            Command::new(env!("CARGO_BIN_EXE_skelcap"))
                .args(["batch", shoot_s, "--out-dir", out_s, "--take", &i.to_string()])
                .stderr(std::process::Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    let mut calibrations = 0;
    for job in jobs {
        let result = job.wait_with_output().unwrap();
        let err = stderr(&result);
        assert!(result.status.success(), "{err}");
        calibrations += err.lines().filter(|l| l.contains("gym (calibrate") && !l.contains("skipped")).count();
    }
    assert_eq!(calibrations, 1, "the subject is calibrated by one job; the others wait for it and find it done");

    let merged = batch(&[shoot_s, "--out-dir", out_s, "--merge"]);
    assert!(merged.status.success(), "{}", stderr(&merged));
    let summary = read_json(&out.join("summary.json"));
    assert_eq!((summary["ok"].as_u64(), summary["failed"].as_u64()), (Some(4), Some(0)));
    // The jobs' outputs are what one batch run writes.
    let out = batch(&[shoot_s, "--out-dir", dir.path().join("whole").to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    for take in ["gym"].into_iter().chain(CAPTURE_TAKES) {
        assert_eq!(output_digest(&dir.path().join("out").join(take)), output_digest(&dir.path().join("whole").join(take)), "{take}");
    }
    // A take by name, already done: skipped.
    let again = batch(&[shoot_s, "--out-dir", out_s, "--take", "fast_3"]);
    assert!(again.status.success() && stderr(&again).contains("fast_3 (capture, subject gym): done before, skipped"), "{}", stderr(&again));
}

#[test]
fn a_failed_calibration_fails_its_subjects_takes_and_bad_shoots_exit_2_with_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let clip = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/clips/135_02_clip.c3d");
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    for (name, frames) in [("gym", "0..40"), ("kata", "40..80")] {
        skelcap(&[
            "simulate",
            "--c3d",
            clip.to_str().unwrap(),
            "--frames",
            frames,
            "--out",
            &p(&format!("shoot/{name}")),
            "--truth",
            &p(name),
        ]);
    }
    // The gym has no labels: its calibration fails at once, and so does the take that needs it.
    std::fs::remove_file(dir.path().join("shoot/gym/labels.csv")).unwrap();
    let out = batch(&[&p("shoot"), "--out-dir", &p("out")]);
    assert_eq!(out.status.code(), Some(2));
    let rows = rows(&dir.path().join("out"));
    assert_eq!(rows.iter().map(|r| (r.0.as_str(), r.1.as_str())).collect::<Vec<_>>(), [("gym", "failed"), ("kata", "failed")]);
    let error = rows[1].3["error"].as_str().unwrap();
    assert!(error.starts_with("subject `gym` is not calibrated: its gym take `gym` failed: ") && error.contains("labels.csv"), "{error}");
    assert!(!dir.path().join("out/kata/report.json").exists(), "the capture did not run");

    // Bad shoots and arguments: one line, exit 2, nothing written.
    std::fs::write(dir.path().join("shoot/shoot.toml"), "[subjects.ann]\ngym = \"gym\"\ntakes = [\"kata\", \"walk\"]\n").unwrap();
    let cases: [(&[&str], &str); 4] = [
        (&[&p("shoot"), "--out-dir", &p("bad")], "shoot.toml: field `subjects.ann.takes`: no take folder `walk`"),
        (&[&p("shoot"), "--out-dir", &p("bad"), "--take", "7"], "--take: no take `7`"),
        (&[&p("missing"), "--out-dir", &p("bad")], "missing: cannot read the shoot folder"),
        (&[&p("shoot")], "--out-dir DIR is required"),
    ];
    for (k, (args, expected)) in cases.into_iter().enumerate() {
        if k == 1 {
            std::fs::write(dir.path().join("shoot/shoot.toml"), "[subjects.ann]\ngym = \"gym\"\n").unwrap();
        }
        let out = batch(args);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(expected) && err.trim().lines().count() == 1, "{args:?}: {err}");
        assert!(!dir.path().join("bad").exists(), "{args:?}: nothing written");
    }
}
