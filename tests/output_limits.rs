//! An output that cannot hold the take is refused before the work starts: one line naming the
//! output file and the limit, exit status 2, nothing written (take-format.md, "Takes of any
//! length"). The proof that the check comes first: `calibrate` on a two-frame take, whose
//! calibration fails ("too few key joints located"), reports the output's limit instead, and
//! writes no subject file.

use std::path::Path;
use std::process::Command;
use std::time::Instant;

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

const CENTROIDS: &str = "frame,camera,x,y\n0,0,1000.0,1000.0\n0,1,1010.5,990.25\n1,0,1001.0,1000.0\n";

/// A two-frame take whose first-frame labels name `markers`.
fn write_take(dir: &Path, markers: &[String]) {
    std::fs::create_dir_all(dir).unwrap();
    let manifest = format!("name = \"t\"\nframe_rate = 120.0\nunits = \"mm\"\nmarker_count = {}\nlabels = \"labels.csv\"\n", markers.len());
    let mut labels = String::from("marker,joint,x,y,z\n");
    for (i, m) in markers.iter().enumerate() {
        labels += &format!("{m},l_elbow,{}.0,0.0,1000.0\n", 10 * i);
    }
    for (name, text) in
        [("take.toml", manifest.as_str()), ("calibration.toml", CALIBRATION), ("centroids.csv", CENTROIDS), ("labels.csv", &labels)]
    {
        std::fs::write(dir.join(name), text).unwrap();
    }
}

/// Exit status and stderr of `skelcap track TAKE --out-dir OUT`, and its wall time.
fn track(take: &Path, out: &Path) -> (i32, String, f64) {
    let clock = Instant::now();
    let output = Command::new(env!("CARGO_BIN_EXE_skelcap")).arg("track").arg(take).arg("--out-dir").arg(out).output().unwrap();
    (output.status.code().unwrap_or(-1), String::from_utf8_lossy(&output.stderr).into_owned(), clock.elapsed().as_secs_f64())
}

#[test]
fn a_take_c3d_cannot_hold_is_refused_before_tracking_with_nothing_written() {
    let dir = tempfile::tempdir().unwrap();
    let too_many: Vec<String> = (0..32_768).map(|i| format!("M{i}")).collect();
    let accented = vec!["LELB".to_string(), "Épaule".to_string()];
    let cases: [(&str, &[String], &str); 2] = [
        ("too-many", &too_many, "cannot write C3D: 32768 points, more than C3D's 32767"),
        ("accented", &accented, "cannot write C3D: label \"Épaule\" is not ASCII of at most 255 characters"),
    ];
    for (name, markers, why) in cases {
        let take = dir.path().join(name);
        write_take(&take, markers);
        let out = dir.path().join(format!("{name}-out"));
        let (code, stderr, seconds) = track(&take, &out);
        assert_eq!(code, 2, "{name}: {stderr}");
        assert_eq!(stderr.lines().count(), 1, "{name}: {stderr}");
        let expected = format!("skelcap: error: {}: refused before the work starts: {why}", out.join("markers.c3d").display());
        assert_eq!(stderr.trim_end(), expected, "{name}");
        assert!(!out.exists(), "{name}: the output folder must not be created");
        eprintln!("{name}: refused in {seconds:.2} s: {}", stderr.trim_end());
    }
}

#[test]
fn calibrate_refuses_the_output_before_calibrating() {
    let dir = tempfile::tempdir().unwrap();
    let take = dir.path().join("take");
    write_take(&take, &["Épaule".to_string()]);
    let (out, subject) = (dir.path().join("out"), dir.path().join("subject.json"));
    let run = |take: &Path| {
        let output = Command::new(env!("CARGO_BIN_EXE_skelcap"))
            .arg("calibrate")
            .arg(take)
            .arg("-o")
            .arg(&subject)
            .arg("--out-dir")
            .arg(&out)
            .output()
            .unwrap();
        (output.status.code(), String::from_utf8_lossy(&output.stderr).trim_end().to_string())
    };
    let (code, stderr) = run(&take);
    assert_eq!(code, Some(2), "{stderr}");
    let why = "cannot write C3D: label \"Épaule\" is not ASCII of at most 255 characters";
    assert_eq!(stderr, format!("skelcap: error: {}: refused before the work starts: {why}", out.join("markers.c3d").display()));
    assert!(!out.exists() && !subject.exists());
    // The same take with a label C3D holds gets as far as the calibration, which fails on two frames.
    write_take(&take, &["LELB".to_string()]);
    let (code, stderr) = run(&take);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("too few key joints located"), "{stderr}");
}
