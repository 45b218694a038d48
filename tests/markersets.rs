//! The marker sets of `assets/markersets/` against the real data they were written for: each set
//! parses, names every marker its data files carry, and films its motion end to end through
//! `skelcap simulate`, the take's first-frame labels naming every marker present in frame 0.

mod cli;
// tests/common/shared_data.rs, through cli (loading it twice is clippy's duplicate_mod).
use cli::{shared_data, skelcap};

use std::path::{Path, PathBuf};

use skelcap_engine::io::c3d::C3dPoints;
use skelcap_engine::io::trc::{self, UpAxis};
use skelcap_engine::skeleton::markerset::MarkerSet;

fn set_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/markersets").join(name)
}

/// The set `name`, parsed, with every marker on a segment that has a solid or is named in `no_solid`.
fn parse_set(name: &str, no_solid: &[&str]) -> MarkerSet {
    let set = MarkerSet::read(&set_path(name)).unwrap_or_else(|e| panic!("{e}"));
    for m in &set.markers {
        assert!(
            set.solid_index(&m.segment).is_some() || no_solid.contains(&m.segment.as_str()),
            "{name}: {} sits on {} which has no solid",
            m.marker,
            m.segment
        );
    }
    // Every one of the 13 key joints of the calibration has at least one marker.
    for key in ["sacroiliac", "l_shoulder", "l_elbow", "l_radiocarpal", "l_hip", "l_knee", "l_talocrural"] {
        for side in [key.to_string(), key.replacen("l_", "r_", 1)] {
            assert!(set.markers.iter().any(|m| m.joint == side), "{name}: no marker on {side}");
        }
    }
    set
}

/// The point labels of a data file (TRC or C3D, by extension).
fn labels_of(path: &Path) -> Vec<String> {
    if path.extension().is_some_and(|e| e == "trc") {
        trc::read(path, UpAxis::Y).unwrap_or_else(|e| panic!("{e}")).labels
    } else {
        C3dPoints::read(path).unwrap_or_else(|e| panic!("{e}")).labels
    }
}

/// Every label of `path` is a marker of `set`, except those in `not_worn`.
fn assert_set_names_every_marker(set: &MarkerSet, path: &Path, not_worn: &[&str]) -> usize {
    let labels = labels_of(path);
    let missing: Vec<&String> = labels.iter().filter(|l| set.marker(l).is_none() && !not_worn.contains(&l.as_str())).collect();
    assert!(missing.is_empty(), "{}: not in the set: {missing:?}", path.display());
    labels.len()
}

/// `skelcap simulate --trc|--c3d FILE --markerset SET --frames 0..60`; then the take's labels.csv
/// names every marker the truth has in frame 0, with the set's joint. Returns the labels' count.
fn simulate_with(set: &MarkerSet, set_name: &str, flag: &str, data: &Path) -> usize {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    let set_arg = set_path(set_name);
    skelcap(&[
        "simulate",
        flag,
        data.to_str().unwrap(),
        "--markerset",
        set_arg.to_str().unwrap(),
        "--frames",
        "0..60",
        "--out",
        &p("take"),
        "--truth",
        &p("truth"),
    ]);
    let truth = std::fs::read_to_string(dir.path().join("truth/markers.csv")).unwrap();
    let present: Vec<&str> = truth.lines().skip(1).filter(|l| l.starts_with("0,")).map(|l| l.split(',').nth(1).unwrap()).collect();
    assert!(!present.is_empty());
    let labels = std::fs::read_to_string(dir.path().join("take/labels.csv")).unwrap();
    let labelled: Vec<(&str, &str)> = labels
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[0], f[1])
        })
        .collect();
    for name in &present {
        let joint = labelled.iter().find(|(m, _)| m == name).map(|(_, j)| *j);
        assert_eq!(joint, Some(set.marker(name).unwrap().joint.as_str()), "{set_name}: {name} in labels.csv");
    }
    labelled.len()
}

#[test]
fn the_delaware_set_names_all_49_markers_and_films_the_running_trial() {
    let set = parse_set("delaware.toml", &[]);
    assert_eq!(set.markers.len(), 49);
    for file in ["subject01_static", "subject01_walk1", "subject02_running", "subject02_static"] {
        let Some(path) = shared_data(&format!("trc/delaware/{file}.trc")) else { return };
        let count = assert_set_names_every_marker(&set, &path, &[]);
        assert_eq!(count, if file.ends_with("static") { 49 } else { 41 }, "{file}");
    }
    let Some(running) = shared_data("trc/delaware/subject02_running.trc") else { return };
    // L.Bicep is 0, 0, 0 in every frame of the file: 40 of the 41 are labelled.
    assert_eq!(simulate_with(&set, "delaware.toml", "--trc", &running), 40);
}

/// The static trial's points that the lab computed (joint centres, their floor projections,
/// midpoints): not markers a subject wears, so not in the set.
const RAJAGOPAL_COMPUTED: [&str; 17] = [
    "R_HJC",
    "L_HJC",
    "R.KneeJoint",
    "L.KneeJoint",
    "R.AnkleJoint",
    "L.AnkleJoint",
    "R.AnkleJointGround",
    "L.AnkleJointGround",
    "R.HeelGround",
    "L.HeelGround",
    "R.ToeGround",
    "L.ToeGround",
    "R.MT5Ground",
    "L.MT5Ground",
    "MidASIS",
    "MidPSIS",
    "MidClavicle",
];

#[test]
fn the_rajagopal_set_names_the_walk_and_static_markers_but_not_the_computed_points_and_films_the_walk() {
    let set = parse_set("rajagopal.toml", &[]);
    assert_eq!(set.markers.len(), 47);
    for computed in RAJAGOPAL_COMPUTED {
        assert!(set.marker(computed).is_none(), "{computed} is computed, not worn");
    }
    let Some(walk) = shared_data("trc/rajagopal/walk.trc") else { return };
    assert_eq!(assert_set_names_every_marker(&set, &walk, &[]), 41);
    let Some(static_trial) = shared_data("trc/rajagopal/static_walk_1.trc") else { return };
    assert_eq!(assert_set_names_every_marker(&set, &static_trial, &RAJAGOPAL_COMPUTED), 64);
    assert_eq!(simulate_with(&set, "rajagopal.toml", "--trc", &walk), 41);
}

#[test]
fn the_qualisys_set_names_all_55_markers_of_the_qtm_file_and_films_it() {
    let set = parse_set("qualisys_fullbody.toml", &[]);
    assert_eq!(set.markers.len(), 55);
    let Some(path) = shared_data("c3d/ezc3d_testfiles/Qualisys.c3d") else { return };
    assert_eq!(assert_set_names_every_marker(&set, &path, &[]), 55);
    assert_eq!(simulate_with(&set, "qualisys_fullbody.toml", "--c3d", &path), 55);
}

/// A point Nexus's Plug-in Gait model wrote into the trial: a segment's origin or axis point (a
/// three-letter segment code then O, A, L or P: PELO, LFEA, …), a joint angle (LKneeAngles), or
/// an unlabelled `*NNN`.
fn plug_in_gait_model_output(label: &str) -> bool {
    const SEGMENTS: [&str; 19] = [
        "HED", "TRX", "PEL", "LCL", "RCL", "LHU", "RHU", "LRA", "RRA", "LHN", "RHN", "LFE", "RFE", "LTI", "RTI", "LFO", "RFO", "LTO", "RTO",
    ];
    let axis_point = label.len() == 4 && SEGMENTS.contains(&&label[..3]) && label.ends_with(['O', 'A', 'L', 'P']);
    axis_point || label.starts_with('*') || label.ends_with("Angles") || label.ends_with("Angle")
}

#[test]
fn the_plug_in_gait_set_names_the_35_worn_markers_of_the_pycgm_static_and_films_it() {
    let set = parse_set("plug_in_gait.toml", &[]);
    assert_eq!(set.markers.len(), 35);
    for m in &set.markers {
        assert!(!plug_in_gait_model_output(&m.marker), "{} reads as a model output", m.marker);
    }
    let Some(path) = shared_data("c3d/pycgm/Sample_Static.c3d") else { return };
    let labels = labels_of(&path);
    let outputs: Vec<&str> = labels.iter().map(String::as_str).filter(|l| plug_in_gait_model_output(l)).collect();
    assert_eq!((labels.len(), outputs.len()), (141, 106));
    assert_set_names_every_marker(&set, &path, &outputs);
    for m in &set.markers {
        assert!(labels.contains(&m.marker), "{} is not in the trial", m.marker);
    }
    assert_eq!(simulate_with(&set, "plug_in_gait.toml", "--c3d", &path), 35);
}
