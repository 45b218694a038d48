//! TRC files through the commands (take-format.md, "Additions"): `simulate --trc` films the
//! Delaware running trial (OpenSim's example data, Y-up) with a marker set for its cluster
//! markers, and `capture FILE.trc` captures the fast routine given as an unlabeled TRC of 3-D
//! points, writing `markers.trc` beside `markers.c3d`.

mod cli;
use cli::{read_json, shared_data, simulate_fast_take, skelcap, write_unlabeled_trc};

use std::path::Path;
use std::process::Command;

use glam::DVec3;
use skelcap_engine::io::c3d::C3dPoints;
use skelcap_engine::io::trc::{self, UpAxis};

/// Run `skelcap` with `args`: (exit status, stderr).
fn run(args: &[&str]) -> (Option<i32>, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_skelcap")).args(args).output().unwrap();
    (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn simulate_films_the_delaware_running_trc_upright() {
    let Some(trc_path) = shared_data("trc/delaware/subject02_running.trc") else { return };
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    // The Delaware lab's marker set (its 41 running markers plus the static trials' 8).
    let set = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/markersets/delaware.toml");
    let trc_arg = trc_path.to_str().unwrap();
    let args = ["simulate", "--trc", trc_arg, "--frames", "0..120", "--markerset", set.to_str().unwrap()];
    let (code, stderr) = run(&[&args[..], &["--out", &p("take"), "--truth", &p("truth")]].concat());
    assert_eq!(code, Some(0), "{stderr}");
    // L.Bicep is 0, 0, 0 in every frame of the file; the data agree with the default Y-up.
    assert!(stderr.contains("L.Bicep has no position"), "{stderr}");
    assert!(!stderr.contains("may be"), "{stderr}");

    let manifest: toml::Table = std::fs::read_to_string(p("take/take.toml")).unwrap().parse().unwrap();
    assert_eq!(manifest["marker_count"].as_integer(), Some(41));
    assert_eq!(manifest["frame_rate"].as_float(), Some(60.0));
    let truth = read_json(&dir.path().join("truth/truth.json"));
    let source = trc::read(&trc_path, UpAxis::Y).unwrap();
    let names: Vec<&str> = truth["markers"].as_array().unwrap().iter().map(|m| m.as_str().unwrap()).collect();
    assert_eq!(names, source.labels, "the take's markers are the TRC's 41, in its order");
    assert_eq!(truth["frames"]["count"], 120);
    // Upright in the Z-up world: file (x, y, z) = (809.0094, 1034.51831, -64.61081) for R.ASIS in
    // frame 0 is (x, -z, y), and the volume spans the body's height along Z.
    let markers = cli::truth_markers(&dir.path().join("truth/markers.csv"));
    assert_eq!(markers.len(), 120);
    let r_asis = markers[0][0].unwrap();
    assert!(r_asis.distance(DVec3::new(809.0094, 64.61081, 1034.51831)) < 1e-3, "{r_asis}");
    let (low, high) = (&truth["volume_mm"]["min"], &truth["volume_mm"]["max"]);
    let height = high[2].as_f64().unwrap() - low[2].as_f64().unwrap();
    assert!((1500.0..1900.0).contains(&height), "height {height:.0} mm");

    // Read as Z-up, the runner lies along the world's Y: the command warns and names --up y.
    let (code, stderr) = run(&[&args[..], &["--up", "z", "--out", &p("take_z"), "--truth", &p("truth_z")]].concat());
    assert_eq!(code, Some(0), "{stderr}");
    assert!(stderr.contains("the file may be Y-up; give --up y if it is"), "{stderr}");
    // --up belongs to --trc.
    let (code, stderr) = run(&["simulate", "--c3d", trc_arg, "--up", "y", "--out", &p("t2"), "--truth", &p("t3")]);
    assert_eq!((code, stderr.lines().count()), (Some(2), 1), "{stderr}");
}

/// The positions of `markers.csv` (`frame,marker,x,y,z,…`, mm) by (frame, marker).
fn markers_csv(path: &Path) -> Vec<(usize, String, DVec3)> {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .skip(1)
        .map(|line| {
            let f: Vec<&str> = line.split(',').collect();
            let v = |k: usize| f[k].parse::<f64>().unwrap();
            (f[0].parse().unwrap(), f[1].to_string(), DVec3::new(v(2), v(3), v(4)))
        })
        .collect()
}

#[test]
fn capture_reads_an_unlabeled_trc_and_writes_markers_trc() {
    let dir = tempfile::tempdir().unwrap();
    let Some(()) = simulate_fast_take(dir.path()) else { return };
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    // The truth's markers as a Y-up TRC: labels stripped, shuffled in every frame, 10% gaps.
    let (gaps, present) = write_unlabeled_trc(&dir.path().join("truth/markers.csv"), &dir.path().join("unlabeled.trc"), 0.10, 7);
    let subject = p("truth/subject.json");
    let summary =
        skelcap(&["capture", &p("unlabeled.trc"), "--subject", &subject, "--labels", &p("take/labels.csv"), "--out-dir", &p("out")]);
    eprintln!("{summary}");
    for file in ["markers.csv", "joints.csv", "motion.bvh", "markers.c3d", "markers.trc", "report.json"] {
        assert!(dir.path().join("out").join(file).exists(), "{file} missing");
    }
    skelcap(&["evaluate", &p("out"), "--truth", &p("truth")]);
    let e = read_json(&dir.path().join("out/evaluation.json"));
    let by_source = |s: &str, key: &str| {
        e["by_source"].as_array().unwrap().iter().find(|b| b["source"] == s).and_then(|b| b[key].as_f64()).unwrap_or(0.0)
    };
    let observed = by_source("trinocular", "rows");
    let relabeled = 100.0 * by_source("trinocular", "correct") / observed.max(1.0);
    eprintln!("TRC input: {relabeled:.3}% of {observed} present points relabeled ({present} present, {gaps} gaps); swaps {}", e["swaps"]);
    // The present points come back where the truth has them: the Y-up file was turned Z-up.
    let correct_of_present = 100.0 * by_source("trinocular", "correct") / present as f64;
    assert!(correct_of_present >= 99.9, "{correct_of_present:.3}% of the present points relabeled correctly");
    assert_eq!(e["missing"], 0);
    assert!(relabeled >= 99.9, "{relabeled:.3}% relabeled");
    assert!(e["swaps"].as_u64().unwrap() <= 2, "swaps {}", e["swaps"]);

    // markers.trc holds what markers.c3d and markers.csv hold, Y-up in the file.
    let written = trc::read(&dir.path().join("out/markers.trc"), UpAxis::Y).unwrap();
    let c3d = C3dPoints::read(&dir.path().join("out/markers.c3d")).unwrap();
    assert_eq!(
        (&written.labels, written.frame_count, written.first_frame, written.frame_rate),
        (&c3d.labels, c3d.frame_count, c3d.first_frame, c3d.frame_rate)
    );
    let rows = markers_csv(&dir.path().join("out/markers.csv"));
    assert!(!rows.is_empty());
    let mut worst = 0.0f64;
    for (frame, marker, position) in &rows {
        let m = written.point_index(marker).unwrap();
        let trc_position = written.position(frame - written.first_frame, m).unwrap();
        worst = worst.max(trc_position.distance(*position));
        assert!(c3d.position(frame - c3d.first_frame, m).unwrap().distance(trc_position) < 2e-3);
    }
    // Both print 3 decimals of a millimetre.
    assert!(worst <= 1e-3, "markers.trc is {worst:.1e} mm from markers.csv");
    let first_line = std::fs::read_to_string(dir.path().join("out/markers.trc")).unwrap();
    assert!(first_line.starts_with("PathFileType\t4\t(X/Y/Z)\tmarkers.trc\n"));

    // --up names a TRC file's axis; with a take folder it is refused before any work.
    let (code, stderr) = run(&["capture", &p("take"), "--subject", &subject, "--up", "z", "--out-dir", &p("out2")]);
    assert_eq!(code, Some(2));
    assert!(stderr.contains("--up applies to a TRC file only") && stderr.lines().count() == 1, "{stderr}");
    assert!(!dir.path().join("out2").exists());
}

/// A malformed TRC file stops `simulate --trc` and `capture FILE.trc` before any output: exit 2,
/// one line naming the file, the line and the field or column.
#[test]
fn a_malformed_trc_is_one_line_exit_2_and_no_output() {
    const GOOD: &str = "PathFileType\t4\t(X/Y/Z)\tbad.trc\n\
DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n\
120.0\t120.0\t2\t1\tmm\t120.0\t1\t2\n\
Frame#\tTime\tLFHD\t\t\t\n\
\t\tX1\tY1\tZ1\t\n\
\n\
1\t0\t1.0\t1700.0\t2.0\t\n\
2\t0.008333\t1.5\t1700.0\t2.0\t\n";
    let cases = [
        (
            GOOD.replace("\t1.5\t1700.0\t2.0\t", "\t1.5\t1700.0\t"),
            "bad.trc:8: column 5 (Z1 of `LFHD`): empty while other coordinates of `LFHD` are not",
        ),
        (GOOD.replace("\t2\t1\tmm", "\t3\t1\tmm"), "bad.trc:3: field `NumFrames`: 3, but the file has 2 data rows"),
        (GOOD.replace("\tmm\t", "\tinch\t"), "bad.trc:3: field `Units`: `inch` is not mm, cm or m"),
        (GOOD.replace("1.5", "1,5"), "bad.trc:8: column 3 (X1 of `LFHD`): `1,5` is not a number"),
    ];
    let subject = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/subjects/demo_subject.json");
    for (text, expected) in cases {
        let dir = tempfile::tempdir().unwrap();
        let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
        std::fs::write(p("bad.trc"), &text).unwrap();
        for args in [
            vec!["simulate", "--trc", &p("bad.trc"), "--out", &p("take"), "--truth", &p("truth")],
            vec!["capture", &p("bad.trc"), "--subject", subject.to_str().unwrap(), "--out-dir", &p("out")],
        ] {
            let (code, stderr) = run(&args);
            assert_eq!(code, Some(2), "{args:?}: {stderr}");
            let line = stderr.trim();
            assert!(line.lines().count() == 1 && line.ends_with(expected), "{args:?}: {line}");
            assert!(line.contains(&p("bad.trc")), "{line}");
        }
        for out in ["take", "truth", "out"] {
            assert!(!dir.path().join(out).exists(), "{out} written");
        }
    }
}
