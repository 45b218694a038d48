//! The test bench: `skelcap simulate` turns the bundled CMU clip into a take whose noise, ghosts,
//! dropouts, occlusion and labels match the configuration, and `skelcap evaluate` scores outputs
//! derived from the truth with exact figures. Bad input to either command: exit status 2, one line
//! on stderr, no output left behind.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;

#[path = "common/shared_data.rs"]
mod shared_data;

use glam::{DVec2, DVec3};
use skelcap_engine::geometry::camera::CameraForm;
use skelcap_engine::io::c3d::{C3dPoints, C3dUnit};
use skelcap_engine::io::calibration_file;
use skelcap_engine::io::take::{FrameRange, Take, Units};
use skelcap_engine::io::trajectories::{Ident, MarkerSample, Source, Trajectories};
use skelcap_engine::skeleton::markerset::MarkerSet;
use skelcap_sim::evaluate::{self, EvaluateConfig, Truth};
use skelcap_sim::simulate::{self, Rig, Simulation, SimulationConfig, SimulationSetup, TakeInfo};

fn clip_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/clips/135_02_clip.c3d")
}

fn clip() -> C3dPoints {
    C3dPoints::read(&clip_path()).expect("the bundled clip reads")
}

#[test]
fn the_bundled_clip_is_the_first_600_frames_of_cmu_135_02() {
    let clip = clip();
    assert_eq!((clip.frame_count, clip.frame_rate, clip.units), (600, 120.0, Some(C3dUnit::Millimetres)));
    assert_eq!(clip.labels.first().map(String::as_str), Some("LFHD"), "the reader strips the `male:` prefix");
    // EXPECTED_VALUES.md: point[0] frame[0] of 135_02.c3d is (-1195.177, -285.319, 1745.941).
    assert!(clip.positions[0].distance(DVec3::new(-1195.177, -285.319, 1745.941)) < 1e-3);
    let Some(source) = shared_data::shared_data("c3d/cmu/135_02.c3d") else { return };
    let full = C3dPoints::read(&source).unwrap();
    assert_eq!(full.labels, clip.labels);
    assert_eq!(&full.positions[..600 * 41], &clip.positions[..]);
}

fn run_simulation(points: &C3dPoints, rig: Rig, frames: std::ops::Range<usize>, seed: u64, config: &SimulationConfig) -> Simulation {
    let setup = SimulationSetup { rig, frames: FrameRange { start: frames.start, end: frames.end }, seed, projection_form: false };
    simulate::simulate(points, &MarkerSet::cmu41().unwrap(), &setup, config).unwrap()
}

fn write(sim: &Simulation, dir: &Path, units: Units) -> (PathBuf, PathBuf) {
    let (take, truth) = (dir.join("take"), dir.join("truth"));
    let info = TakeInfo { name: "clip".into(), units, source: "135_02_clip.c3d".into() };
    sim.write(&take, &truth, &info).unwrap();
    (take, truth)
}

/// One row of truth/centroids.csv.
struct TruthRow {
    frame: usize,
    camera: usize,
    pixel: DVec2,
    marker: String,
}

fn read_truth_centroids(truth: &Path) -> (Vec<TruthRow>, Vec<String>) {
    let text = std::fs::read_to_string(truth.join("centroids.csv")).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("frame,camera,x,y,marker"));
    let mut rows = Vec::new();
    let mut raw = Vec::new();
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        rows.push(TruthRow {
            frame: f[0].parse().unwrap(),
            camera: f[1].parse().unwrap(),
            pixel: DVec2::new(f[2].parse().unwrap(), f[3].parse().unwrap()),
            marker: f[4].to_string(),
        });
        raw.push(f[..4].join(","));
    }
    (rows, raw)
}

#[test]
fn a_simulated_ring8_take_has_the_configured_noise_ghosts_dropouts_occlusion_and_labels() {
    let points = clip();
    assert_eq!((points.frame_count, points.labels.len()), (600, 41));
    let config = SimulationConfig::default();
    let sim = run_simulation(&points, Rig::Ring8, 0..600, 11, &config);
    let dir = tempfile::tempdir().unwrap();
    let (take_dir, truth_dir) = write(&sim, dir.path(), Units::Millimetres);

    let take = Take::load(&take_dir).unwrap();
    assert!(take.warnings.is_empty(), "{:?}", take.warnings);
    assert_eq!(take.cameras.len(), 8);
    assert_eq!(take.frame_count(), 600);
    assert_eq!(take.manifest.marker_count, 41);
    assert_eq!(take.labels.len(), 41);
    let truth = Truth::read(&truth_dir).unwrap();
    assert_eq!((truth.frame_count, truth.marker_names.len()), (600, 41));

    // truth/centroids.csv is the take's centroids.csv, row for row, plus the identity column.
    let (rows, raw) = read_truth_centroids(&truth_dir);
    let take_text = std::fs::read_to_string(take_dir.join("centroids.csv")).unwrap();
    let take_rows: Vec<&str> = take_text.lines().skip(1).collect();
    assert_eq!(take_rows, raw);
    assert_eq!(take.centroids.len(), rows.len());
    // Rows are shuffled within a frame: cameras are not in order.
    let ordered = rows.windows(2).filter(|w| w[0].frame == w[1].frame && w[0].camera <= w[1].camera).count();
    assert!((ordered as f64) < 0.7 * rows.len() as f64, "rows look sorted by camera");

    // Noise: marker rows against the true projection through the loaded calibration.
    let index: HashMap<&str, usize> = truth.marker_names.iter().enumerate().map(|(i, n)| (n.as_str(), i)).collect();
    let (mut sum2, mut count, mut beyond3, mut worst) = (0.0, 0usize, 0usize, 0.0f64);
    let mut views: HashMap<(usize, usize), usize> = HashMap::new();
    let (mut ghosts, mut reflections, mut merged_members) = (0usize, 0usize, 0usize);
    for row in &rows {
        match row.marker.as_str() {
            "ghost" => ghosts += 1,
            "reflection" => reflections += 1,
            name if name.starts_with("merged:") => {
                let members: Vec<usize> = name["merged:".len()..].split('+').map(|m| index[m]).collect();
                merged_members += members.len();
                let mean = members
                    .iter()
                    .map(|&m| take.cameras[row.camera].project(truth.position(row.frame, m).unwrap()).unwrap())
                    .sum::<DVec2>()
                    / members.len() as f64;
                assert!((row.pixel - mean).length() < 6.0 * 0.25, "merged blob far from its members' mean");
                for m in members {
                    *views.entry((row.frame, m)).or_default() += 1;
                }
            }
            name => {
                let m = index[name];
                let ideal = take.cameras[row.camera].project(truth.position(row.frame, m).unwrap()).unwrap();
                let d = row.pixel - ideal;
                sum2 += d.length_squared();
                count += 2;
                beyond3 += (d.x.abs() > 0.75) as usize + (d.y.abs() > 0.75) as usize;
                worst = worst.max(d.abs().max_element());
                *views.entry((row.frame, m)).or_default() += 1;
            }
        }
    }
    let rms_px = (sum2 / count as f64).sqrt();
    eprintln!("noise: RMS {rms_px:.4} px per axis over {count} coordinates, worst {worst:.3} px, {beyond3} beyond 3 sigma");
    assert!((rms_px - 0.25).abs() < 0.025, "RMS noise {rms_px} px, configured 0.25");
    assert!(worst < 6.0 * 0.25, "a centroid {worst} px from its true projection");
    let share3 = beyond3 as f64 / count as f64;
    assert!(share3 > 0.001 && share3 < 0.005, "{share3} of coordinates beyond 3 sigma (Gaussian: 0.0027)");

    // Ghosts: Poisson mean 0.5 per view per frame over 4800 views (sd of the mean 0.01).
    let per_view = |n: usize| n as f64 / (600.0 * 8.0);
    eprintln!("ghosts {:.3}, reflections {:.3} per view per frame", per_view(ghosts), per_view(reflections));
    assert!((per_view(ghosts) - 0.5).abs() < 0.05);
    // Reflections: 3 spots lit 30 of every 180 frames on average (correlated, so a wide band).
    assert!(per_view(reflections) > 0.2 && per_view(reflections) < 0.9);

    // truth.json counts agree with the files; dropout and hiding rates.
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(truth_dir.join("truth.json")).unwrap()).unwrap();
    let totals = &json["totals"];
    let n = |k: &str| totals[k].as_u64().unwrap() as usize;
    assert_eq!(n("marker_views"), 600 * 41 * 8);
    assert_eq!(n("ghosts"), ghosts);
    assert_eq!(n("reflections"), reflections);
    assert_eq!(n("recorded"), rows.len() - ghosts - reflections - n("merged_centroids") + merged_members);
    let dropout = n("dropped") as f64 / (n("dropped") + n("recorded")) as f64;
    let hidden = (n("facing_away") + n("occluded")) as f64 / n("marker_views") as f64;
    eprintln!("dropout {dropout:.4}, hidden by the body {hidden:.3}, merged blobs {}", n("merged_centroids"));
    assert!((dropout - 0.01).abs() < 0.0015, "dropout {dropout}");
    assert!(hidden > 0.05 && hidden < 0.5, "hidden share {hidden}");
    assert!(n("occluded") > 0 && n("facing_away") > 0);
    assert_eq!(json["rig"], "ring8");
    assert_eq!(json["seed"], 11);

    // Ring8: in most frames every marker is recorded by at least 3 cameras.
    let mut three_plus = vec![0usize; 41];
    for ((_, m), v) in &views {
        if *v >= 3 {
            three_plus[*m] += 1;
        }
    }
    let least = three_plus.iter().enumerate().min_by_key(|(_, c)| **c).unwrap();
    let all: usize = three_plus.iter().sum();
    eprintln!(
        "marker-frames seen by 3+ cameras: {:.3}; least: {} in {} of 600 frames",
        all as f64 / 24600.0,
        truth.marker_names[least.0],
        least.1
    );
    assert!(all as f64 > 0.9 * 24600.0);
    assert!(*least.1 > 300, "{} seen by 3+ cameras in only {} frames", truth.marker_names[least.0], least.1);

    // First-frame labels: jittered by 15 mm RMS in 3-D, never far off, with the marker set's joints.
    let set = MarkerSet::cmu41().unwrap();
    let (mut label2, mut label_worst) = (0.0, 0.0f64);
    for label in &take.labels {
        let d = label.position.distance(truth.position(0, index[label.marker.as_str()]).unwrap());
        label2 += d * d;
        label_worst = label_worst.max(d);
        assert_eq!(label.joint, set.marker(&label.marker).unwrap().joint);
    }
    let label_rms = (label2 / take.labels.len() as f64).sqrt();
    eprintln!("labels: RMS {label_rms:.1} mm, worst {label_worst:.1} mm");
    assert!(label_rms > 10.0 && label_rms < 20.0 && label_worst < 45.0);
}

#[test]
fn the_same_seed_writes_the_same_files_and_a_metres_take_is_the_mm_take_scaled() {
    let points = clip();
    let config = SimulationConfig::default();
    let dir = tempfile::tempdir().unwrap();
    let a = run_simulation(&points, Rig::Ring12, 100..220, 3, &config);
    let b = run_simulation(&points, Rig::Ring12, 100..220, 3, &config);
    let (take_a, truth_a) = write(&a, &dir.path().join("a"), Units::Millimetres);
    let (take_b, truth_b) = write(&b, &dir.path().join("b"), Units::Millimetres);
    for (x, y) in [(&take_a, &take_b), (&truth_a, &truth_b)] {
        for file in ["take.toml", "calibration.toml", "centroids.csv", "labels.csv", "markers.csv", "truth.json"] {
            if x.join(file).exists() {
                assert_eq!(std::fs::read(x.join(file)).unwrap(), std::fs::read(y.join(file)).unwrap(), "{file} differs");
            }
        }
    }
    let other = run_simulation(&points, Rig::Ring12, 100..220, 4, &config);
    assert_ne!(a.rows, other.rows);

    let (take_m, truth_m) = write(&a, &dir.path().join("m"), Units::Metres);
    let (mm, m) = (Take::load(&take_a).unwrap(), Take::load(&take_m).unwrap());
    assert_eq!(m.manifest.units, Units::Metres);
    assert_eq!(mm.cameras.len(), 12);
    for (cm, cmm) in m.cameras.iter().zip(&mm.cameras) {
        assert!((cm.centre() - cmm.centre()).length() < 1e-6);
    }
    // The file itself holds metres.
    let (as_written, _) = calibration_file::read(&take_m.join("calibration.toml"), 1.0).unwrap();
    for (cm, cmm) in as_written.iter().zip(&mm.cameras) {
        assert!((cm.camera_from_world_translation * 1000.0 - cmm.camera_from_world_translation).length() < 1e-6);
    }
    // labels.csv keeps 3 decimals of the unit, so metres labels are rounded to the millimetre.
    for (lm, lmm) in m.labels.iter().zip(&mm.labels) {
        assert!(lm.position.distance(lmm.position) < 0.87, "labels scale by 1000");
    }
    assert_eq!(std::fs::read(take_m.join("centroids.csv")).unwrap(), std::fs::read(take_a.join("centroids.csv")).unwrap());
    let (truth_in_m, truth_in_mm) = (Truth::read(&truth_m).unwrap(), Truth::read(&truth_a).unwrap());
    assert_eq!(truth_in_m.units, Units::Metres);
    let p_m = truth_in_m.position(0, 0).unwrap();
    assert!(p_m.distance(truth_in_mm.position(0, 0).unwrap()) < 2e-3);
    let line = std::fs::read_to_string(truth_m.join("markers.csv")).unwrap().lines().nth(1).unwrap().to_string();
    let x_m: f64 = line.split(',').nth(2).unwrap().parse().unwrap();
    assert!((x_m * 1000.0 - p_m.x).abs() < 1e-3 && x_m.abs() < 10.0, "{line}");
}

#[test]
fn uneven6_has_distorted_centroids_and_ring8_can_be_written_in_projection_form() {
    let points = clip();
    let config = SimulationConfig::default();
    let dir = tempfile::tempdir().unwrap();
    let sim = run_simulation(&points, Rig::Uneven6, 0..150, 2, &config);
    let (take_dir, truth_dir) = write(&sim, &dir.path().join("uneven"), Units::Millimetres);
    let take = Take::load(&take_dir).unwrap();
    assert_eq!(take.cameras.len(), 6);
    assert!(take.cameras.iter().all(|c| c.has_distortion() && c.form == CameraForm::OpenCv));
    let truth = Truth::read(&truth_dir).unwrap();
    let index: HashMap<&str, usize> = truth.marker_names.iter().enumerate().map(|(i, n)| (n.as_str(), i)).collect();
    let (rows, _) = read_truth_centroids(&truth_dir);
    let (mut sum2, mut count, mut lens_shift) = (0.0, 0usize, 0.0f64);
    for row in rows.iter().filter(|r| index.contains_key(r.marker.as_str())) {
        let p = truth.position(row.frame, index[row.marker.as_str()]).unwrap();
        let camera = &take.cameras[row.camera];
        sum2 += (row.pixel - camera.project(p).unwrap()).length_squared();
        count += 2;
        lens_shift = lens_shift.max((camera.project(p).unwrap() - camera.project_undistorted(p).unwrap()).length());
    }
    let rms_px = (sum2 / count as f64).sqrt();
    eprintln!("uneven6: RMS {rms_px:.4} px about the distorted projection; lens moves points up to {lens_shift:.1} px");
    assert!((rms_px - 0.25).abs() < 0.025);
    assert!(lens_shift > 5.0, "the lens distortion should matter (20 times the noise)");

    let setup = SimulationSetup { rig: Rig::Ring8, frames: FrameRange { start: 0, end: 50 }, seed: 2, projection_form: true };
    let projected = simulate::simulate(&points, &MarkerSet::cmu41().unwrap(), &setup, &config).unwrap();
    let (take_p, _) = write(&projected, &dir.path().join("projection"), Units::Metres);
    let text = std::fs::read_to_string(take_p.join("calibration.toml")).unwrap();
    assert_eq!(text.matches("projection = ").count(), 8);
    let loaded = Take::load(&take_p).unwrap();
    let plain = run_simulation(&points, Rig::Ring8, 0..50, 2, &config);
    let p = points.positions[0];
    for (a, b) in loaded.cameras.iter().zip(&plain.cameras) {
        assert_eq!(a.form, CameraForm::Projection);
        assert!((a.project(p).unwrap() - b.project(p).unwrap()).length() < 1e-6);
    }
}

/// An output derived from the truth: every truth sample, moved by `offset` (mm).
fn output_from_truth(truth: &Truth, offset: DVec3) -> Trajectories {
    let mut out = Trajectories::new(truth.marker_names.clone(), 0, truth.frame_count, truth.frame_rate);
    for f in 0..truth.frame_count {
        for m in 0..truth.marker_names.len() {
            if let Some(p) = truth.position(f, m) {
                let source = if m % 4 == 0 { Source::Binocular } else { Source::Trinocular };
                out.set(f, m, Some(MarkerSample { position: p + offset, source, ident: Ident::Tracked, views: 3 }));
            }
        }
    }
    out
}

#[test]
fn the_evaluator_counts_correct_rows_swaps_and_missing_markers_exactly() {
    let points = clip();
    let config = SimulationConfig::default();
    let sim = run_simulation(&points, Rig::Ring8, 0..300, 7, &config);
    let dir = tempfile::tempdir().unwrap();
    let (_, truth_dir) = write(&sim, dir.path(), Units::Millimetres);
    let truth = Truth::read(&truth_dir).unwrap();
    let total = 300 * 41;
    let out_dir = dir.path().join("out");
    std::fs::create_dir_all(&out_dir).unwrap();
    let score = |out: &Trajectories| {
        std::fs::write(out_dir.join("markers.csv"), out.to_csv(1.0)).unwrap();
        evaluate::evaluate(&out_dir, &truth_dir, None, &EvaluateConfig::default()).unwrap()
    };

    // Truth + 1 mm: all correct, RMS 1 mm (markers.csv keeps 0.001 mm).
    let exact = output_from_truth(&truth, DVec3::new(0.6, 0.0, 0.8));
    let e = score(&exact);
    assert_eq!((e.truth_marker_frames, e.correct, e.wrong_rows, e.swaps, e.missing), (total, total, 0, 0, 0));
    assert_eq!(e.percent_correct, 100.0);
    assert!((e.rms_mm - 1.0).abs() < 1e-3, "RMS {}", e.rms_mm);
    assert_eq!(e.by_source[1].source, Source::Binocular);
    assert_eq!(e.by_source[1].rows, 300 * 11);
    assert!((e.by_source[1].rms_mm - 1.0).abs() < 1e-3);
    assert!(e.per_frame_percent_correct.iter().all(|p| *p == 100.0));

    // LFHD and RTOE exchange identities in frames 50..=60: one swap, 22 wrong rows.
    let mut swapped = exact.clone();
    let (a, b) = (swapped.marker_index("LFHD").unwrap(), swapped.marker_index("RTOE").unwrap());
    for f in 50..=60 {
        let (pa, pb) = (swapped.get(f, a).copied(), swapped.get(f, b).copied());
        swapped.set(f, a, pb);
        swapped.set(f, b, pa);
    }
    let e = score(&swapped);
    assert_eq!((e.swaps, e.wrong_rows, e.confused_rows, e.correct, e.missing), (1, 22, 22, total - 22, 0));
    assert_eq!(e.swap_events[0].first_frame, 50);
    assert_eq!(e.swap_events[0].markers, ["LFHD".to_string(), "RTOE".to_string()]);
    assert_eq!(e.worst_frames[0].frame, 50);
    assert!((e.worst_frames[0].percent_correct - 100.0 * 39.0 / 41.0).abs() < 1e-9);
    let lfhd = e.per_marker.iter().find(|m| m.marker == "LFHD").unwrap();
    assert_eq!((lfhd.wrong, lfhd.swaps, lfhd.correct), (11, 1, 289));

    // Deleted rows are missing: LELB in frames 100..150 and the whole of frame 200.
    let mut gappy = exact.clone();
    let elbow = gappy.marker_index("LELB").unwrap();
    for f in 100..150 {
        gappy.set(f, elbow, None);
    }
    for m in 0..41 {
        gappy.set(200, m, None);
    }
    let e = score(&gappy);
    assert_eq!((e.missing, e.correct, e.wrong_rows, e.swaps), (50 + 41, total - 91, 0, 0));
    assert_eq!(e.per_frame_percent_correct[200], 0.0);
    assert_eq!(e.per_marker[elbow].missing, 51);
    // --frames restricts the denominator.
    let part = evaluate::evaluate(&out_dir, &truth_dir, Some((100, Some(110))), &EvaluateConfig::default()).unwrap();
    assert_eq!((part.truth_marker_frames, part.missing), (410, 10));

    // A row 30 mm off is wrong; a label that does not exist in the truth is wrong and unknown.
    let mut off = exact.clone();
    let mut sample = *off.get(10, 3).unwrap();
    sample.position.z += 30.0;
    off.set(10, 3, Some(sample));
    let e = score(&off);
    assert_eq!((e.wrong_rows, e.confused_rows, e.correct), (1, 0, total - 1));
    let mut renamed = exact.clone();
    renamed.marker_names[5] = "XXXX".into();
    let e = score(&renamed);
    assert_eq!((e.unknown_marker_rows, e.wrong_rows, e.missing), (300, 300, 300));
}

#[test]
fn the_evaluator_reads_a_take_in_metres() {
    let points = clip();
    let sim = run_simulation(&points, Rig::Ring8, 0..60, 7, &SimulationConfig::default());
    let dir = tempfile::tempdir().unwrap();
    let (_, truth_dir) = write(&sim, dir.path(), Units::Metres);
    let truth = Truth::read(&truth_dir).unwrap();
    assert_eq!(truth.units, Units::Metres);
    // markers.csv in metres with 6 decimals, every position 1 mm off along y.
    let mut csv = String::from("frame,marker,x,y,z,source,ident,views\n");
    for f in 0..60 {
        for (m, name) in truth.marker_names.iter().enumerate() {
            let p = (truth.position(f, m).unwrap() + DVec3::new(0.0, 1.0, 0.0)) / 1000.0;
            csv += &format!("{f},{name},{:.6},{:.6},{:.6},trinocular,tracked,4\n", p.x, p.y, p.z);
        }
    }
    let out_dir = dir.path().join("out");
    std::fs::create_dir_all(&out_dir).unwrap();
    std::fs::write(out_dir.join("markers.csv"), csv).unwrap();
    let e = evaluate::evaluate(&out_dir, &truth_dir, None, &EvaluateConfig::default()).unwrap();
    assert_eq!((e.correct, e.truth_marker_frames), (60 * 41, 60 * 41));
    assert!((e.rms_mm - 1.0).abs() < 2e-3, "RMS {} mm", e.rms_mm);
}

fn skelcap(args: &[&std::ffi::OsStr]) -> (i32, String, String) {
    let output = Command::new(env!("CARGO_BIN_EXE_skelcap")).args(args).output().unwrap();
    (
        output.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&output.stdout).into_owned(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

fn os(s: &str) -> &std::ffi::OsStr {
    std::ffi::OsStr::new(s)
}

#[test]
fn the_commands_simulate_and_evaluate_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let (take, truth) = (dir.path().join("take"), dir.path().join("truth"));
    let clip = clip_path();
    let (code, stdout, stderr) = skelcap(&[
        os("simulate"),
        os("--c3d"),
        clip.as_os_str(),
        os("--out"),
        take.as_os_str(),
        os("--truth"),
        truth.as_os_str(),
        os("--frames"),
        os("10..130"),
        os("--rig"),
        os("uneven6"),
        os("--ghosts"),
        os("2"),
        os("--noise-px"),
        os("0.1"),
        os("--seed"),
        os("9"),
        os("--name"),
        os("demo"),
    ]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("120 frames x 41 markers"), "{stdout}");
    let loaded = Take::load(&take).unwrap();
    assert_eq!((loaded.manifest.name.as_str(), loaded.frame_count(), loaded.cameras.len()), ("demo", 120, 6));
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(truth.join("truth.json")).unwrap()).unwrap();
    assert_eq!(json["config"]["ghosts_per_view"], 2.0);
    assert_eq!(json["frames"]["source_start"], 10);
    let ghosts = json["totals"]["ghosts"].as_u64().unwrap() as f64 / (120.0 * 6.0);
    assert!((ghosts - 2.0).abs() < 0.2, "{ghosts} ghosts per view per frame");
    // The truth's frame 0 is the clip's frame 10.
    let t = Truth::read(&truth).unwrap();
    let points = C3dPoints::read(&clip).unwrap();
    assert!(t.position(0, 0).unwrap().distance(points.positions[10 * 41]) < 1e-3);

    let out = dir.path().join("out");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("markers.csv"), output_from_truth(&t, DVec3::ZERO).to_csv(1.0)).unwrap();
    let (code, stdout, stderr) = skelcap(&[os("evaluate"), out.as_os_str(), os("--truth"), truth.as_os_str()]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("100.00% of 4920 truth marker-frames"), "{stdout}");
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("evaluation.json")).unwrap()).unwrap();
    assert_eq!(report["correct"], 4920);
    assert_eq!(report["per_frame_percent_correct"].as_array().unwrap().len(), 120);
}

/// Exit status 2, one line naming the problem, and nothing left in `dirs`.
fn assert_refused(args: &[&std::ffi::OsStr], needle: &str, dirs: &[&Path]) {
    let (code, stdout, stderr) = skelcap(args);
    assert_eq!(code, 2, "stdout {stdout} stderr {stderr}");
    assert_eq!(stderr.trim_end().lines().count(), 1, "not one line: {stderr}");
    assert!(stderr.starts_with("skelcap: error: ") && stderr.contains(needle), "{stderr}");
    for dir in dirs {
        let left = std::fs::read_dir(dir).map(|d| d.count()).unwrap_or(0);
        assert_eq!(left, 0, "{} has files after a refused run", dir.display());
    }
}

#[test]
fn bad_input_to_simulate_and_evaluate_exits_2_with_one_line_and_no_output() {
    let dir = tempfile::tempdir().unwrap();
    let (take, truth) = (dir.path().join("take"), dir.path().join("truth"));
    let clip_file = clip_path();
    let missing = dir.path().join("nope.c3d");
    let base = |c3d: &Path| -> Vec<std::ffi::OsString> {
        ["simulate", "--c3d"]
            .iter()
            .map(|s| s.into())
            .chain([c3d.as_os_str().to_owned(), "--out".into(), take.clone().into(), "--truth".into(), truth.clone().into()])
            .collect()
    };
    let with = |c3d: &Path, extra: &[&str]| -> Vec<std::ffi::OsString> {
        let mut v = base(c3d);
        v.extend(extra.iter().map(|s| s.into()));
        v
    };
    let cases: Vec<(Vec<std::ffi::OsString>, &str)> = vec![
        (with(&missing, &[]), "nope.c3d"),
        (with(&clip_file, &["--frames", "50..20"]), "--frames"),
        (with(&clip_file, &["--frames", "0..601"]), "outside"),
        (with(&clip_file, &["--frames", "a..b"]), "--frames"),
        (with(&clip_file, &["--rig", "ring9"]), "invalid value 'ring9' for '--rig <RIG>' (possible values: ring8, ring12, uneven6;"),
        (with(&clip_file, &["--units", "cm"]), "invalid value 'cm' for '--units <mm|m>' (possible values: mm, m;"),
        (with(&clip_file, &["--dropout", "2"]), "dropout_probability"),
        (with(&clip_file, &["--rig", "uneven6", "--projection-form"]), "lens distortion"),
    ];
    for (args, needle) in &cases {
        let args: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_os_str()).collect();
        assert_refused(&args, needle, &[&take, &truth]);
    }
    let same = [os("simulate"), os("--c3d"), clip_file.as_os_str(), os("--out"), take.as_os_str(), os("--truth"), take.as_os_str()];
    assert_refused(&same, "different folders", &[&take]);

    // evaluate: no truth folder; a malformed markers.csv names its line.
    let out = dir.path().join("out");
    std::fs::create_dir_all(&out).unwrap();
    assert_refused(&[os("evaluate"), out.as_os_str(), os("--truth"), truth.as_os_str()], "truth.json", &[&out]);
    let sim = run_simulation(&clip(), Rig::Ring8, 0..20, 1, &SimulationConfig::default());
    let (_, truth_dir) = write(&sim, &dir.path().join("ok"), Units::Millimetres);
    std::fs::write(
        out.join("markers.csv"),
        "frame,marker,x,y,z,source,ident,views\n0,LFHD,1,2,3,trinocular,label,3\n1,LFHD,1,zz,3,trinocular,label,3\n",
    )
    .unwrap();
    let (code, _, stderr) = skelcap(&[os("evaluate"), out.as_os_str(), os("--truth"), truth_dir.as_os_str()]);
    assert_eq!(code, 2);
    assert!(stderr.contains("markers.csv:3: field `y`"), "{stderr}");
    assert!(!out.join("evaluation.json").exists());
    std::fs::write(out.join("markers.csv"), "frame,marker,x,y,z,source,ident,views\n0,LFHD,1,2,3,trinocular,label,3\n").unwrap();
    assert_refused(&[os("evaluate"), out.as_os_str(), os("--truth"), truth_dir.as_os_str(), os("--frames"), os("0..21")], "outside", &[]);
}
