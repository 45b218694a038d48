//! Every malformed input to `skelcap track` gives exit status 2, one line on stderr naming the file
//! and the line or field, and no output files.

use std::path::Path;
use std::process::Command;

const CALIBRATION: &str = r#"[cam_0]
name = "a"
size = [2048, 2048]
matrix = [[1600.0, 0.0, 1024.0], [0.0, 1600.0, 1024.0], [0.0, 0.0, 1.0]]
distortions = [0.0, 0.0, 0.0, 0.0, 0.0]
rotation = [1.2091995761561452, 1.2091995761561452, -1.2091995761561452]
translation = [0.0, 0.0, 4000.0]

[cam_1]
name = "b"
size = [2048, 2048]
projection = [[1600.0, 0.0, 1024.0, 100.0], [0.0, 1600.0, 1024.0, 200.0], [0.0, 0.0, 1.0, 4000.0]]
"#;

const MANIFEST: &str = "name = \"t\"\nframe_rate = 120.0\nunits = \"mm\"\nmarker_count = 1\nlabels = \"labels.csv\"\n";
const CENTROIDS: &str = "frame,camera,x,y\n0,0,1000.0,1000.0\n0,1,1010.5,990.25\n1,0,1001.0,1000.0\n";
const LABELS: &str = "marker,joint,x,y,z\nLELB,l_elbow,0.0,0.0,1000.0\n";

fn write_take(dir: &Path, edit: &dyn Fn(&str, String) -> String) {
    std::fs::create_dir_all(dir).unwrap();
    for (name, text) in [("take.toml", MANIFEST), ("calibration.toml", CALIBRATION), ("centroids.csv", CENTROIDS), ("labels.csv", LABELS)] {
        std::fs::write(dir.join(name), edit(name, text.to_string())).unwrap();
    }
}

fn run_track(take: &Path, out: &Path) -> (i32, String) {
    let output = Command::new(env!("CARGO_BIN_EXE_skelcap")).arg("track").arg(take).arg("--out-dir").arg(out).output().unwrap();
    (output.status.code().unwrap_or(-1), String::from_utf8_lossy(&output.stderr).into_owned())
}

#[test]
fn a_valid_tiny_take_runs() {
    let dir = tempfile::tempdir().unwrap();
    write_take(&dir.path().join("take"), &|_, t| t);
    let (code, stderr) = run_track(&dir.path().join("take"), &dir.path().join("out"));
    assert_eq!(code, 0, "{stderr}");
    for f in ["markers.csv", "markers.c3d", "report.json"] {
        assert!(dir.path().join("out").join(f).exists(), "{f} missing");
    }
}

#[test]
fn malformed_takes_exit_2_with_one_line_and_no_outputs() {
    type Edit = Box<dyn Fn(&str, String) -> String>;
    let on = |file: &'static str, f: fn(String) -> String| -> Edit {
        Box::new(move |name: &str, t: String| if name == file { f(t) } else { t })
    };
    let cases: Vec<(&str, Edit, &str)> = vec![
        ("missing column", on("centroids.csv", |t| t.replace("frame,camera,x,y", "frame,camera,x")), "centroids.csv:1: field `y`"),
        ("NaN", on("centroids.csv", |t| t.replace("1010.5", "NaN")), "centroids.csv:3: field `x`"),
        ("negative frame", on("centroids.csv", |t| t.replace("1,0,1001.0", "-1,0,1001.0")), "centroids.csv:4: field `frame`"),
        ("unknown camera", on("centroids.csv", |t| t.replace("1,0,1001.0", "1,7,1001.0")), "centroids.csv:4: field `camera`"),
        ("empty centroids", on("centroids.csv", |_| String::new()), "centroids.csv: empty file"),
        (
            "degenerate camera",
            on("calibration.toml", |t| t.replace("[0.0, 0.0, 1.0, 4000.0]", "[0.0, 0.0, 0.0, 4000.0]")),
            "field `cam_1.projection`",
        ),
        (
            "non-finite camera",
            on("calibration.toml", |t| t.replace("translation = [0.0, 0.0, 4000.0]", "translation = [0.0, inf, 4000.0]")),
            "field `cam_0.translation`",
        ),
        ("empty calibration", on("calibration.toml", |_| String::new()), "calibration.toml: no [cam_N] tables"),
        ("unknown joint", on("labels.csv", |t| t.replace("l_elbow", "left_elbow")), "labels.csv:2: field `joint`"),
        ("empty labels", on("labels.csv", |_| String::new()), "labels.csv: empty file"),
        ("bad manifest", on("take.toml", |t| t.replace("120.0", "\"fast\"")), "take.toml: field `frame_rate`"),
        ("empty manifest", on("take.toml", |_| String::new()), "take.toml: field `name`: missing"),
    ];
    for (what, edit, expected) in cases {
        let dir = tempfile::tempdir().unwrap();
        let take = dir.path().join("take");
        let out = dir.path().join("out");
        write_take(&take, edit.as_ref());
        let (code, stderr) = run_track(&take, &out);
        assert_eq!(code, 2, "{what}: exit {code}, stderr {stderr}");
        assert_eq!(stderr.trim_end().lines().count(), 1, "{what}: not one line: {stderr}");
        assert!(stderr.contains(expected), "{what}: `{stderr}` lacks `{expected}`");
        assert!(!stderr.contains("panicked"), "{what}: {stderr}");
        let leftovers = std::fs::read_dir(&out).map(|d| d.count()).unwrap_or(0);
        assert_eq!(leftovers, 0, "{what}: output files left behind");
    }
}

#[test]
fn a_missing_take_and_bad_frames_are_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    let (code, stderr) = run_track(&dir.path().join("nope"), &dir.path().join("out"));
    assert_eq!(code, 2);
    assert!(stderr.contains("take.toml: cannot read"), "{stderr}");
    write_take(&dir.path().join("take"), &|_, t| t);
    let output = Command::new(env!("CARGO_BIN_EXE_skelcap"))
        .args(["track", dir.path().join("take").to_str().unwrap(), "--out-dir", dir.path().join("o").to_str().unwrap(), "--frames", "5..9"])
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&output.stderr).contains("outside the take's 2 frames"));
}

/// A value outside a closed set of the command line (a rig, a unit, a routine) is refused before
/// anything is read or written: one line naming the option and the values it takes, exit 2.
#[test]
fn a_bad_rig_units_or_routine_is_a_one_line_error_listing_the_values() {
    let dir = tempfile::tempdir().unwrap();
    let (take, truth) = (dir.path().join("take"), dir.path().join("truth"));
    let (take, truth) = (take.to_str().unwrap(), truth.to_str().unwrap());
    let cases: [(&[&str], &str); 3] = [
        (
            &["--c3d", "x.c3d", "--rig", "ring9"],
            "skelcap: error: invalid value 'ring9' for '--rig <RIG>' (possible values: ring8, ring12, uneven6;",
        ),
        (&["--c3d", "x.c3d", "--units", "cm"], "skelcap: error: invalid value 'cm' for '--units <mm|m>' (possible values: mm, m;"),
        (
            &["--skeleton", "x.asf", "--routine", "dance"],
            "skelcap: error: invalid value 'dance' for '--routine <gym|fast>' (possible values: gym, fast;",
        ),
    ];
    for (extra, expected) in cases {
        let output = Command::new(env!("CARGO_BIN_EXE_skelcap"))
            .arg("simulate")
            .args(extra)
            .args(["--out", take, "--truth", truth])
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(2), "{extra:?}: {stderr}");
        assert_eq!(stderr.trim_end().lines().count(), 1, "{extra:?}: not one line: {stderr}");
        assert!(stderr.starts_with(expected), "{extra:?}: `{stderr}` does not start with `{expected}`");
        assert!(!dir.path().join("take").exists() && !dir.path().join("truth").exists(), "{extra:?}: output written");
    }
}
