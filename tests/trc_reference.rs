//! Our TRC reader on every TRC file in `../shared/data/trc` (OpenSim's example trials, see
//! SOURCES.md), and against an independent reader: trc-data-reader 0.4.1 from PyPI (module `trc`,
//! pure Python), which must report the same frames, markers, rate, units and coordinates for each
//! file, and read our writer's files back.
//!
//! trc-data-reader splits rows on any whitespace, so an empty cell shifts the cells after it: it
//! cannot read a gap written as empty cells in mid-row (OpenSim's reader and ours can). The files
//! here store their one gappy marker as 0, 0, 0, and the writer is checked on gap-free points.

#[path = "common/shared_data.rs"]
mod shared_data;

use std::path::{Path, PathBuf};
use std::process::Command;

use glam::DVec3;
use skelcap_engine::io::c3d::{C3dPoints, C3dUnit};
use skelcap_engine::io::trc::{self, UpAxis};

/// What each file holds, read from its text (and by trc-data-reader): file, frames, markers,
/// DataRate, the first marker's name and its first sample, the last marker's name and its last
/// sample (file axes, mm), samples missing.
type Expected = (&'static str, usize, usize, f64, &'static str, [f64; 3], &'static str, [f64; 3], usize);
const FILES: [Expected; 6] = [
    (
        "delaware/subject01_static.trc",
        300,
        49,
        60.0,
        "R.ASIS",
        [608.66431, 1072.71313, 157.44215],
        "Top.Head",
        [573.06628, 1818.21582, 38.06445],
        0,
    ),
    (
        "delaware/subject01_walk1.trc",
        151,
        41,
        60.0,
        "R.ASIS",
        [617.24762, 1055.27502, 170.78198],
        "Top.Head",
        [614.13971, 1776.27051, 23.29867],
        0,
    ),
    (
        "delaware/subject02_running.trc",
        600,
        41,
        60.0,
        "R.ASIS",
        [809.0094, 1034.51831, -64.61081],
        "Top.Head",
        [1074.01208, 1661.71704, -203.48386],
        600,
    ),
    (
        "delaware/subject02_static.trc",
        300,
        49,
        60.0,
        "R.ASIS",
        [623.99579, 1069.76331, 164.4093],
        "Top.Head",
        [611.40564, 1805.26208, 27.28801],
        0,
    ),
    (
        "rajagopal/static_walk_1.trc",
        287,
        64,
        100.0,
        "R.Shoulder",
        [463.565, 1572.12, -254.468],
        "MidClavicle",
        [592.572, 1496.142, -170.538],
        0,
    ),
    ("rajagopal/walk.trc", 238, 41, 100.0, "R.Shoulder", [-652.63, 1529.542, -94.52], "L.Toe", [2461.683, 52.199, -296.859], 0),
];

fn trc_file(name: &str) -> Option<PathBuf> {
    shared_data::shared_data(&format!("trc/{name}"))
}

/// Present samples and the sum of their x + y + z.
fn present_sum(points: &C3dPoints) -> (usize, f64) {
    let present = points.positions.iter().filter(|p| p.is_finite());
    (present.clone().count(), present.map(|p| p.x + p.y + p.z).sum())
}

#[test]
fn every_real_trc_reads_with_its_frames_markers_rate_units_and_values() {
    for (name, frames, markers, rate, first_label, first, last_label, last, missing) in FILES {
        let Some(path) = trc_file(name) else { return };
        let points = trc::read(&path, UpAxis::Y).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!((points.frame_count, points.labels.len(), points.frame_rate), (frames, markers, rate), "{name}");
        assert_eq!((points.first_frame, points.units), (0, Some(C3dUnit::Millimetres)), "{name}");
        assert_eq!((points.labels[0].as_str(), points.labels[markers - 1].as_str()), (first_label, last_label), "{name}");
        // Read Y-up: the file's (x, y, z) is (x, -z, y) in the world, exactly.
        let world = |p: [f64; 3]| DVec3::new(p[0], -p[2], p[1]);
        assert_eq!(points.position(0, 0), Some(world(first)), "{name}");
        assert_eq!(points.position(frames - 1, markers - 1), Some(world(last)), "{name}");
        let gaps = points.positions.iter().filter(|p| p.is_nan()).count();
        assert_eq!(gaps, missing, "{name}");
        // Upright once turned Z-up, lying along the world's Y when read as Z-up.
        assert_eq!(trc::check_up_axis(&points, UpAxis::Y), None, "{name}");
        let as_z_up = trc::read(&path, UpAxis::Z).unwrap();
        assert_eq!(trc::check_up_axis(&as_z_up, UpAxis::Z).and_then(|w| w.suggested()), Some(UpAxis::Y), "{name}");
        // Written and read back: equal to the 3 decimals printed.
        let text = trc::to_text(&points, "markers.trc", UpAxis::Y).unwrap();
        let back = trc::parse(&text, Path::new("markers.trc"), UpAxis::Y).unwrap();
        assert_eq!((&back.labels, back.frame_count, back.frame_rate, back.first_frame), (&points.labels, frames, rate, 0));
        for (a, b) in points.positions.iter().zip(&back.positions) {
            assert!(a.is_nan() == b.is_nan() && (a.is_nan() || (*a - *b).abs().max_element() <= 5e-4 + 1e-9), "{name}: {a} vs {b}");
        }
    }
}

/// SOURCES.md: "2.4% missing (one marker with gaps, stored as 0,0,0)" — L.Bicep, in every frame.
#[test]
fn the_delaware_running_trial_misses_2_4_percent_all_on_one_marker() {
    let Some(path) = trc_file("delaware/subject02_running.trc") else { return };
    let points = trc::read(&path, UpAxis::Y).unwrap();
    let samples = points.frame_count * points.labels.len();
    let gaps: Vec<usize> = (0..points.labels.len()).filter(|&m| (0..points.frame_count).any(|f| points.position(f, m).is_none())).collect();
    let missing = points.positions.iter().filter(|p| p.is_nan()).count();
    eprintln!("subject02_running: {missing} of {samples} samples missing ({:.2}%)", 100.0 * missing as f64 / samples as f64);
    assert_eq!((missing, samples), (600, 24_600));
    assert!((100.0 * missing as f64 / samples as f64 - 2.44).abs() < 0.01);
    assert_eq!(gaps.iter().map(|&m| points.labels[m].as_str()).collect::<Vec<_>>(), ["L.Bicep"]);
    assert!((0..points.frame_count).all(|f| points.position(f, gaps[0]).is_none()));
}

/// What trc-data-reader reports for a file: its counts, header values, every sample (marker by
/// marker, frame by frame; NaN as null), and the sum of x + y + z over the samples that are neither
/// NaN nor (0, 0, 0), in the file's axes and units.
const TRC_DATA_READER_SCRIPT: &str = r#"
import sys, json, math
from trc import TRCData
d = TRCData()
d.load(sys.argv[1])
markers = d["Markers"]
total, present, zeros, nans, values = 0.0, 0, 0, 0, []
for m in markers:
    for p in d[m]:
        values.append([None if math.isnan(v) else v for v in p])
        if any(math.isnan(v) for v in p):
            nans += 1
        elif all(v == 0 for v in p):
            zeros += 1
        else:
            present += 1
            total += sum(p)
print(json.dumps({
    "rows": len(d["Frame#"]), "num_frames": int(d["NumFrames"]), "num_markers": int(d["NumMarkers"]),
    "markers": markers, "rate": float(d["DataRate"]), "units": d["Units"],
    "first_frame_number": int(d["Frame#"][0]) if d["Frame#"] else 0,
    "first": d[markers[0]][0] if markers and d[markers[0]] else [],
    "present": present, "zeros": zeros, "nans": nans, "sum": total, "values": values}))
"#;

/// Whether trc-data-reader imports; if not, print why the test skips, or panic when
/// `SKELCAP_REQUIRE_PYTHON_READERS=1` (CI installs it from .ci/requirements.txt).
fn trc_data_reader_available() -> bool {
    let import = Command::new("python3").args(["-c", "from trc import TRCData"]).output();
    let problem = match &import {
        Ok(out) if out.status.success() => return true,
        Ok(out) => String::from_utf8_lossy(&out.stderr).lines().last().unwrap_or("").to_string(),
        Err(e) => format!("cannot run python3: {e}"),
    };
    if std::env::var("SKELCAP_REQUIRE_PYTHON_READERS").as_deref() == Ok("1") {
        panic!("SKELCAP_REQUIRE_PYTHON_READERS=1 but `from trc import TRCData` fails ({problem}); pip install trc-data-reader");
    }
    eprintln!("skipping: Python module `trc` (trc-data-reader) not available ({problem}); pip install trc-data-reader");
    false
}

/// The samples of a [`TRC_DATA_READER_SCRIPT`] report in our order (frame by frame), `None` for a
/// NaN one.
fn their_samples(report: &serde_json::Value, frames: usize) -> Vec<Option<DVec3>> {
    let values = report["values"].as_array().unwrap();
    let markers = values.len() / frames.max(1);
    let sample = |v: &serde_json::Value| -> Option<DVec3> {
        let xyz: Vec<f64> = v.as_array()?.iter().map(|c| c.as_f64()).collect::<Option<_>>()?;
        Some(DVec3::new(xyz[0], xyz[1], xyz[2]))
    };
    (0..frames * markers).map(|k| sample(&values[(k % markers) * frames + k / markers])).collect()
}

fn read_with_trc_data_reader(path: &Path) -> serde_json::Value {
    let out = Command::new("python3").args(["-c", TRC_DATA_READER_SCRIPT]).arg(path).output().expect("python3 ran a moment ago");
    assert!(out.status.success(), "trc-data-reader rejects {}: {}", path.display(), String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("the script prints JSON")
}

#[test]
fn trc_data_reader_reads_every_real_file_as_we_do() {
    if trc_file(FILES[0].0).is_none() || !trc_data_reader_available() {
        return;
    }
    for (name, ..) in FILES {
        let Some(path) = trc_file(name) else { return };
        // Z-up keeps the file's axes, as the other reader does.
        let ours = trc::read(&path, UpAxis::Z).unwrap();
        let theirs = read_with_trc_data_reader(&path);
        let labels: Vec<&str> = theirs["markers"].as_array().unwrap().iter().map(|m| m.as_str().unwrap()).collect();
        assert_eq!(labels, ours.labels, "{name}");
        assert_eq!(
            (theirs["rows"].as_u64(), theirs["num_frames"].as_u64()),
            (Some(ours.frame_count as u64), Some(ours.frame_count as u64))
        );
        assert_eq!(theirs["num_markers"].as_u64(), Some(ours.labels.len() as u64), "{name}");
        assert_eq!(theirs["rate"].as_f64(), Some(ours.frame_rate), "{name}");
        assert_eq!(theirs["units"].as_str(), ours.units.map(C3dUnit::as_str), "{name}");
        assert_eq!(theirs["first_frame_number"].as_u64(), Some(ours.first_frame as u64 + 1), "{name}");
        let first: Vec<f64> = theirs["first"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        assert_eq!(ours.position(0, 0).map(|p| p.to_array().to_vec()), Some(first), "{name}");
        // Every sample, exactly: theirs at (0, 0, 0) is our gap.
        let samples = their_samples(&theirs, ours.frame_count);
        assert_eq!(samples.len(), ours.positions.len(), "{name}");
        for (k, (theirs, ours)) in samples.iter().zip(&ours.positions).enumerate() {
            let theirs = theirs.filter(|p| *p != DVec3::ZERO);
            assert_eq!(theirs, Some(*ours).filter(|p| p.is_finite()), "{name}: sample {k}");
        }
        let (present, sum) = present_sum(&ours);
        assert_eq!(theirs["present"].as_u64(), Some(present as u64), "{name}");
        let their_gaps = theirs["zeros"].as_u64().unwrap() + theirs["nans"].as_u64().unwrap();
        assert_eq!(their_gaps as usize, ours.positions.len() - present, "{name}");
        let their_sum = theirs["sum"].as_f64().unwrap();
        // Both sum the same doubles, in different orders.
        assert!((their_sum - sum).abs() <= 1e-9 * sum.abs().max(1.0), "{name}: sum {their_sum} vs ours {sum}");
        eprintln!(
            "{name}: trc-data-reader agrees: {} frames, {} markers, {present} present samples, sum {sum:.3}",
            ours.frame_count,
            ours.labels.len()
        );
    }
}

/// Our writer's files open in trc-data-reader with the values written: the Delaware running trial
/// without its all-missing L.Bicep (gap-free, see the module doc), from frame 30, in mm and in m.
#[test]
fn trc_data_reader_reads_our_markers_trc() {
    let Some(path) = trc_file("delaware/subject02_running.trc") else { return };
    if !trc_data_reader_available() {
        return;
    }
    let points = trc::read(&path, UpAxis::Y).unwrap();
    let keep: Vec<usize> = (0..points.labels.len()).filter(|&m| points.labels[m] != "L.Bicep").collect();
    let points = points.select_points(&keep).unwrap().slice_frames(30..600);
    let dir = tempfile::tempdir().unwrap();
    for units in [C3dUnit::Millimetres, C3dUnit::Metres] {
        let points = C3dPoints { units: Some(units), ..points.clone() };
        let written = dir.path().join(format!("markers-{}.trc", units.as_str()));
        std::fs::write(&written, trc::to_text(&points, "markers.trc", UpAxis::Y).unwrap()).unwrap();
        let theirs = read_with_trc_data_reader(&written);
        let labels: Vec<&str> = theirs["markers"].as_array().unwrap().iter().map(|m| m.as_str().unwrap()).collect();
        assert_eq!(labels, points.labels);
        assert_eq!((theirs["rows"].as_u64(), theirs["num_markers"].as_u64()), (Some(570), Some(40)));
        assert_eq!((theirs["rate"].as_f64(), theirs["units"].as_str()), (Some(60.0), Some(units.as_str())));
        assert_eq!(theirs["first_frame_number"].as_u64(), Some(31));
        assert_eq!((theirs["present"].as_u64(), theirs["zeros"].as_u64(), theirs["nans"].as_u64()), (Some(570 * 40), Some(0), Some(0)));
        // What they read is the file's Y-up values, in the file's unit: the world turned back.
        let mm = units.mm_per_unit();
        let in_file =
            C3dPoints { positions: points.positions.iter().map(|p| UpAxis::Y.file_from_world(*p) / mm).collect(), ..points.clone() };
        let (present, sum) = present_sum(&in_file);
        let difference = (theirs["sum"].as_f64().unwrap() - sum).abs();
        // Each of the 3 printed coordinates per sample is within half a micrometre.
        let bound = present as f64 * 3.0 * 5e-4 / mm;
        eprintln!("trc-data-reader reads markers.trc in {}: sum within {difference:.2e} (bound {bound:.2e})", units.as_str());
        assert!(difference <= bound, "sum {difference} off (bound {bound})");
        // Every coordinate is within half a micrometre: the decimals printed.
        let samples = their_samples(&theirs, in_file.frame_count);
        assert_eq!(samples.len(), in_file.positions.len());
        let worst = samples.iter().zip(&in_file.positions).map(|(a, b)| (a.unwrap() - *b).abs().max_element()).fold(0.0, f64::max);
        assert!(worst * mm <= 5e-4 + 1e-9, "a coordinate {:.2e} mm off", worst * mm);
    }
}
