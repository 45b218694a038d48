//! Takes of any length (issue 23): `skelcap track` and `skelcap capture` read the centroids a
//! frame at a time and write their outputs as they go. On a take of 1,200 frames (the fast
//! routine, 748 frames, looped forwards and backwards) every output of the streamed commands is
//! byte for byte what the whole-take engine calls and writers produce in memory, and a file
//! whose frames are not in ascending order (read whole, the fallback) gives the same outputs.
//! The peak memory at 10k and 100k frames is measured by `examples/long_take_memory.rs`.

mod cli;
use cli::{read_json, simulate_fast_take, skelcap};

use std::io::Write as _;
use std::path::Path;

use skelcap_engine::calibration::subject::Subject;
use skelcap_engine::capture::{capture_frames, CaptureConfig};
use skelcap_engine::export::bvh::{to_bvh, BvhConfig, BvhUnits};
use skelcap_engine::export::gltf::subject_glb;
use skelcap_engine::export::joints_csv;
use skelcap_engine::io::c3d::C3dPoints;
use skelcap_engine::io::take::{FrameRange, Take};
use skelcap_engine::io::trc::{self, UpAxis};
use skelcap_engine::tracking::{track_frames, TrackingConfig};

/// Frames of the looped take.
const FRAMES: usize = 1200;

/// Write `source` looped forwards and backwards to `frames` frames into `dir`, the frames listed
/// in `order`.
fn write_looped(source: &Path, dir: &Path, frames: usize, order: &[usize]) {
    std::fs::create_dir_all(dir).unwrap();
    for name in ["take.toml", "calibration.toml", "labels.csv"] {
        std::fs::copy(source.join(name), dir.join(name)).unwrap();
    }
    let take = Take::load(source).unwrap();
    let count = take.frame_count();
    let period = 2 * (count - 1);
    let mut out = std::io::BufWriter::new(std::fs::File::create(dir.join("centroids.csv")).unwrap());
    writeln!(out, "frame,camera,x,y").unwrap();
    assert_eq!(order.len(), frames);
    for &frame in order {
        let p = frame % period;
        let source_frame = if p < count { p } else { period - p };
        for camera in 0..take.centroids.camera_count() {
            for q in take.centroids.points(source_frame, camera) {
                writeln!(out, "{frame},{camera},{:.4},{:.4}", q.x, q.y).unwrap();
            }
        }
    }
}

fn read(dir: &Path, name: &str) -> Vec<u8> {
    std::fs::read(dir.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

#[test]
fn streamed_track_and_capture_write_what_the_whole_take_writers_write() {
    let dir = tempfile::tempdir().unwrap();
    let Some(()) = simulate_fast_take(dir.path()) else { return };
    let p = |name: &str| dir.path().join(name);
    let s = |name: &str| p(name).to_str().unwrap().to_string();
    let ascending: Vec<usize> = (0..FRAMES).collect();
    write_looped(&p("take"), &p("long"), FRAMES, &ascending);
    skelcap(&["track", &s("long"), "--out-dir", &s("track")]);
    skelcap(&["capture", &s("long"), "--subject", &s("truth/subject.json"), "--out-dir", &s("capture")]);

    // The same take in memory, through the whole-run engine calls and writers.
    let take = Take::load(&p("long")).unwrap();
    assert_eq!(take.frame_count(), FRAMES);
    let range = FrameRange { start: 0, end: FRAMES };
    let mm = take.manifest.units.mm_per_unit();
    let tracked = track_frames(take.frames(&take.labels, range), TrackingConfig::default(), &mut |_, _| true);
    assert_eq!(read(&p("track"), "markers.csv"), tracked.trajectories.to_csv(mm).into_bytes(), "track: markers.csv");
    let c3d = C3dPoints::from_trajectories(&tracked.trajectories, take.manifest.units).to_bytes().unwrap();
    assert_eq!(read(&p("track"), "markers.c3d"), c3d, "track: markers.c3d");
    let report = read_json(&p("track/report.json"));
    assert_eq!(report["frames"], FRAMES);
    assert_eq!(report["per_frame"], serde_json::to_value(&tracked.stats).unwrap(), "track: report.json per_frame");
    assert_eq!(report["decisions"].as_array().unwrap().len(), tracked.decisions.len());

    let subject = Subject::load(&p("truth/subject.json")).unwrap();
    let run = capture_frames(&subject, take.frames(&take.labels, range), CaptureConfig::default(), &mut |_, _| true).unwrap();
    let out = p("capture");
    assert_eq!(read(&out, "markers.csv"), run.trajectories.to_csv(mm).into_bytes(), "capture: markers.csv");
    let joints = joints_csv::to_csv(&subject.skeleton, run.poses.iter().map(Some), 0, mm);
    assert_eq!(read(&out, "joints.csv"), joints.into_bytes(), "capture: joints.csv");
    let bvh = to_bvh(&subject.skeleton, &run.poses, take.manifest.frame_rate, BvhUnits::Centimetres, &BvhConfig::default()).unwrap();
    assert_eq!(read(&out, "motion.bvh"), bvh.into_bytes(), "capture: motion.bvh");
    assert_eq!(
        read(&out, "motion.glb"),
        subject_glb(&subject, run.poses.iter().map(Some), take.manifest.frame_rate).unwrap(),
        "motion.glb"
    );
    let points = C3dPoints::from_trajectories(&run.trajectories, take.manifest.units);
    assert_eq!(read(&out, "markers.c3d"), points.to_bytes().unwrap(), "capture: markers.c3d");
    assert_eq!(read(&out, "markers.trc"), trc::to_text(&points, "markers.trc", UpAxis::Y).unwrap().into_bytes(), "markers.trc");
    let report = read_json(&out.join("report.json"));
    assert_eq!(report["per_frame"], serde_json::to_value(&run.stats).unwrap(), "capture: report.json per_frame");
    assert_eq!(report["inventory"], serde_json::to_value(&run.inventory).unwrap(), "capture: report.json inventory");
    assert_eq!(report["baseline"]["identified_percent"].as_array().unwrap().len(), FRAMES);

    // Frames listed out of order (odd frames first): read whole, the same outputs.
    let shuffled: Vec<usize> = (1..FRAMES).step_by(2).chain((0..FRAMES).step_by(2)).collect();
    write_looped(&p("take"), &p("shuffled"), FRAMES, &shuffled);
    skelcap(&["track", &s("shuffled"), "--out-dir", &s("track_shuffled")]);
    for name in ["markers.csv", "markers.c3d"] {
        assert_eq!(read(&p("track_shuffled"), name), read(&p("track"), name), "rows out of order: {name}");
    }
}
