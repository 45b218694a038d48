//! TRC files through the commands (take-format.md, "Additions"): `simulate --trc` films the
//! Delaware running trial (OpenSim's example data, Y-up) with a marker set for its cluster
//! markers.

mod cli;
use cli::{read_json, shared_data};

use std::process::Command;

use glam::DVec3;
use skelcap_engine::io::trc::{self, UpAxis};

/// The Delaware lab's 41 running markers (opensim-models' subject02_running.trc): each marker's
/// body segment and the joint it moves about — pelvis markers about the sacroiliac, thigh clusters
/// about the hip, shank clusters about the knee, foot markers about the ankle, the acromion and the
/// biceps about the shoulder, the elbow marker about the elbow, the wrist pair about the wrist and
/// the head markers about skullbase, as the CMU set attaches the same places.
const DELAWARE_MARKERS: &str = r#"[markers]
"R.ASIS" = { segment = "pelvis", joint = "sacroiliac" }
"L.ASIS" = { segment = "pelvis", joint = "sacroiliac" }
"V.Sacral" = { segment = "pelvis", joint = "sacroiliac" }
"R.Thigh.Upper" = { segment = "r_thigh", joint = "r_hip" }
"R.Thigh.Front" = { segment = "r_thigh", joint = "r_hip" }
"R.Thigh.Rear" = { segment = "r_thigh", joint = "r_hip" }
"L.Thigh.Upper" = { segment = "l_thigh", joint = "l_hip" }
"L.Thigh.Front" = { segment = "l_thigh", joint = "l_hip" }
"L.Thigh.Rear" = { segment = "l_thigh", joint = "l_hip" }
"R.Shank.Upper" = { segment = "r_calf", joint = "r_knee" }
"R.Shank.Front" = { segment = "r_calf", joint = "r_knee" }
"R.Shank.Rear" = { segment = "r_calf", joint = "r_knee" }
"L.Shank.Upper" = { segment = "l_calf", joint = "l_knee" }
"L.Shank.Front" = { segment = "l_calf", joint = "l_knee" }
"L.Shank.Rear" = { segment = "l_calf", joint = "l_knee" }
"R.Heel" = { segment = "r_hindfoot", joint = "r_talocrural" }
"R.Midfoot.Sup" = { segment = "r_hindfoot", joint = "r_talocrural" }
"R.Midfoot.Lat" = { segment = "r_hindfoot", joint = "r_talocrural" }
"R.Toe.Tip" = { segment = "r_hindfoot", joint = "r_talocrural" }
"R.Toe.Lat" = { segment = "r_hindfoot", joint = "r_talocrural" }
"R.Toe.Med" = { segment = "r_hindfoot", joint = "r_talocrural" }
"L.Heel" = { segment = "l_hindfoot", joint = "l_talocrural" }
"L.Midfoot.Sup" = { segment = "l_hindfoot", joint = "l_talocrural" }
"L.Midfoot.Lat" = { segment = "l_hindfoot", joint = "l_talocrural" }
"L.Toe.Tip" = { segment = "l_hindfoot", joint = "l_talocrural" }
"L.Toe.Lat" = { segment = "l_hindfoot", joint = "l_talocrural" }
"L.Toe.Med" = { segment = "l_hindfoot", joint = "l_talocrural" }
"Sternum" = { segment = "t10", joint = "vt10" }
"R.Acromium" = { segment = "r_clavicle", joint = "r_shoulder" }
"L.Acromium" = { segment = "l_clavicle", joint = "l_shoulder" }
"R.Bicep" = { segment = "r_upperarm", joint = "r_shoulder" }
"L.Bicep" = { segment = "l_upperarm", joint = "l_shoulder" }
"R.Elbow" = { segment = "r_upperarm", joint = "r_elbow" }
"L.Elbow" = { segment = "l_upperarm", joint = "l_elbow" }
"R.Wrist.Med" = { segment = "r_forearm", joint = "r_radiocarpal" }
"R.Wrist.Lat" = { segment = "r_forearm", joint = "r_radiocarpal" }
"L.Wrist.Med" = { segment = "l_forearm", joint = "l_radiocarpal" }
"L.Wrist.Lat" = { segment = "l_forearm", joint = "l_radiocarpal" }
"R.Temple" = { segment = "skull", joint = "skullbase" }
"L.Temple" = { segment = "skull", joint = "skullbase" }
"Top.Head" = { segment = "skull", joint = "skullbase" }
"#;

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
    std::fs::write(p("delaware.toml"), DELAWARE_MARKERS).unwrap();
    let trc_arg = trc_path.to_str().unwrap();
    let args = ["simulate", "--trc", trc_arg, "--frames", "0..120", "--markerset", &p("delaware.toml")];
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
