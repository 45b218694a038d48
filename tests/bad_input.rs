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

/// What the outside file holds: an error that read it could quote it.
const OUTSIDE: &str = "SECRET_OUTSIDE_CONTENTS\n";

/// A take in `root/take` whose take.toml names `name` for `field` (the other files by their
/// defaults), beside `root/outside.csv`; with `link`, `take/link.csv` is a symlink to it.
fn write_escaping_take(root: &Path, field: &str, name: &str, link: bool) -> std::path::PathBuf {
    let take = root.join("take");
    write_take(&take, &|_, t| t);
    std::fs::write(root.join("outside.csv"), OUTSIDE).unwrap();
    if link {
        #[cfg(unix)]
        std::os::unix::fs::symlink(root.join("outside.csv"), take.join("link.csv")).unwrap();
    }
    let mut manifest = MANIFEST.replace("labels = \"labels.csv\"\n", "");
    manifest += &format!("{field} = '{name}'\n");
    if field != "labels" {
        manifest += "labels = \"labels.csv\"\n";
    }
    std::fs::write(take.join("take.toml"), manifest).unwrap();
    take
}

/// Exit status and stderr of `skelcap` with `args`.
fn run_skelcap(args: &[&std::ffi::OsStr]) -> (i32, String) {
    let output = Command::new(env!("CARGO_BIN_EXE_skelcap")).args(args).output().unwrap();
    (output.status.code().unwrap_or(-1), String::from_utf8_lossy(&output.stderr).into_owned())
}

#[test]
fn take_files_outside_the_take_are_refused_and_never_read() {
    let mut ways =
        vec![("absolute", "is an absolute path; a take's files stay inside its folder"), ("parent", "leaves the take folder (`..`)")];
    if cfg!(unix) {
        ways.push(("symlink", "outside the take folder (a symlink)"));
    }
    for field in ["calibration", "centroids", "labels"] {
        for &(way, problem) in &ways {
            let dir = tempfile::tempdir().unwrap();
            let outside = dir.path().join("outside.csv");
            let name = match way {
                "absolute" => outside.to_str().unwrap().to_string(),
                "parent" => "../outside.csv".to_string(),
                _ => "link.csv".to_string(),
            };
            let take = write_escaping_take(dir.path(), field, &name, way == "symlink");
            let out = dir.path().join("out");
            let (code, stderr) = run_track(&take, &out);
            let what = format!("{field} {way}");
            assert_eq!(code, 2, "{what}: exit {code}, stderr {stderr}");
            assert_eq!(stderr.trim_end().lines().count(), 1, "{what}: not one line: {stderr}");
            let expected = format!("{}: field `{field}`: ", take.join("take.toml").display());
            assert!(stderr.contains(&expected) && stderr.contains(problem), "{what}: `{stderr}` lacks `{expected}…{problem}`");
            assert!(!stderr.contains("SECRET"), "{what}: the outside file was read: {stderr}");
            assert!(!out.exists(), "{what}: output written");
            assert_eq!(std::fs::read_to_string(&outside).unwrap(), OUTSIDE, "{what}: the outside file changed");
        }
    }
}

#[cfg(unix)]
#[test]
fn calibrate_and_capture_refuse_an_escaping_take_too() {
    let subject = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/subjects/demo_subject.json");
    for (field, command) in [("centroids", "calibrate"), ("calibration", "capture")] {
        let dir = tempfile::tempdir().unwrap();
        let take = write_escaping_take(dir.path(), field, "link.csv", true);
        let (out, subject_out) = (dir.path().join("out"), dir.path().join("subject.json"));
        let (code, stderr) = match command {
            "calibrate" => {
                run_skelcap(&[command.as_ref(), take.as_ref(), "-o".as_ref(), subject_out.as_ref(), "--out-dir".as_ref(), out.as_ref()])
            }
            _ => {
                run_skelcap(&[command.as_ref(), take.as_ref(), "--subject".as_ref(), subject.as_ref(), "--out-dir".as_ref(), out.as_ref()])
            }
        };
        assert_eq!(code, 2, "{command}: exit {code}, stderr {stderr}");
        assert_eq!(stderr.trim_end().lines().count(), 1, "{command}: not one line: {stderr}");
        assert!(stderr.contains(&format!("take.toml: field `{field}`: \"link.csv\" resolves to ")), "{command}: {stderr}");
        assert!(!stderr.contains("SECRET"), "{command}: {stderr}");
        assert!(!out.exists() && !subject_out.exists(), "{command}: output written");
    }
}

#[test]
fn files_in_a_subfolder_and_links_that_stay_inside_still_load() {
    let dir = tempfile::tempdir().unwrap();
    let take = dir.path().join("take");
    write_take(&take, &|_, t| t);
    std::fs::create_dir(take.join("data")).unwrap();
    for file in ["centroids.csv", "labels.csv"] {
        std::fs::rename(take.join(file), take.join("data").join(file)).unwrap();
    }
    let mut manifest = MANIFEST.replace("labels = \"labels.csv\"\n", "labels = \"data/labels.csv\"\n");
    manifest += "centroids = \"data/centroids.csv\"\n";
    #[cfg(unix)]
    {
        std::fs::rename(take.join("calibration.toml"), take.join("data/calibration.toml")).unwrap();
        std::os::unix::fs::symlink("data/calibration.toml", take.join("cameras.toml")).unwrap();
        manifest += "calibration = \"cameras.toml\"\n";
    }
    std::fs::write(take.join("take.toml"), manifest).unwrap();
    let (code, stderr) = run_track(&take, &dir.path().join("out"));
    assert_eq!(code, 0, "{stderr}");
    // The centroids' two frames and the labels' one marker were read.
    let report = std::fs::read_to_string(dir.path().join("out/report.json")).unwrap();
    assert!(report.contains("\"frames\": 2,") && report.contains("\"marker_names\": [\n    \"LELB\"\n  ]"), "{report}");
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

/// A command without its required arguments names every missing one on the one line (clap spreads
/// them over lines of their own).
#[test]
fn missing_required_arguments_are_named_on_one_line() {
    let output = Command::new(env!("CARGO_BIN_EXE_skelcap")).arg("capture").output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert_eq!(
        stderr.trim_end(),
        "skelcap: error: the following required arguments were not provided: --subject <SUBJECT> --out-dir <OUT_DIR> <TAKE> (see skelcap --help)"
    );
}
