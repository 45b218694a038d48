//! Skeleton-based capture end to end (reconstruction, tracking, identification, fit), per frame:
//! the template skeleton performs the fast routine (karate-speed kicks and punches) with the
//! Vicon 41 markers rigidly attached, filmed by the ring of 8 with default realism; the subject is
//! the simulator's own, so the figure measures capture, not calibration.
//!
//! A second run is the karate line: CMU 135_02 (real markers) filmed by the same ring,
//! the subject calibrated on frames 0..1200 with only the first-frame labels, frames 1200..5202
//! captured as a take of their own (as `tests/capture_real_karate.rs` does through the CLI); and
//! the calibration itself on those 1,200 frames (the calibration issue's 5 s line, the engine call
//! `skelcap calibrate` makes). These need `../shared/data` and are skipped with a message when it
//! is absent.
//!
//! A third figure is the export of that capture's `motion.glb` (`export/`). A fourth run is
//! another lab's marker set: the Qualisys full-body set of ezc3d's `Qualisys.c3d` (55 markers,
//! the performer rolling on the floor), filmed by the ring, calibrated on frames 0..170 and
//! frames 170..340 captured (issue 20's speed line for a large marker set).
//!
//! `cargo bench --bench capture`; the README quotes the figures. The latency distribution of the
//! streaming API (one frame in, one out) is printed before each run.

use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use skelcap_engine::calibration::subject::{Subject, SubjectFile};
use skelcap_engine::calibration::{calibrate_take, calibrate_take_with_marker_set, TakeCalibration, TakeCalibrationConfig};
use skelcap_engine::capture::{capture_frames, CaptureConfig, CaptureRun};
use skelcap_engine::export::gltf::subject_glb;
use skelcap_engine::io::c3d::C3dPoints;
use skelcap_engine::io::take::{FrameRange, Take, TakeFrames, Units};
use skelcap_engine::skeleton::markerset::MarkerSet;
use skelcap_engine::skeleton::Skeleton;
use skelcap_sim::simulate::{
    self, routines, subject_markers, Rig, Routine, RoutineConfig, SimulationConfig, SimulationSetup, SkeletonTake, TakeInfo,
};

fn fast_take(dir: &Path) -> (Take, Subject) {
    let template = Skeleton::default_template().unwrap();
    let markers = subject_markers(&template, &template, &template.default_rigid_markers().unwrap());
    let motion = routines::generate(&template, Routine::Fast, None, &RoutineConfig::default()).unwrap();
    let take = SkeletonTake::new(template, markers, motion, "template".into()).unwrap();
    let setup =
        SimulationSetup { rig: Rig::Ring8, frames: FrameRange { start: 0, end: take.frame_count() }, seed: 2, projection_form: false };
    let sim = simulate::simulate_skeleton(&take, &MarkerSet::cmu41().unwrap(), &setup, &SimulationConfig::default()).unwrap();
    let info = TakeInfo { name: "bench_fast".into(), units: Units::Millimetres, source: "template".into() };
    sim.write(&dir.join("take"), &dir.join("truth"), &info).unwrap();
    (Take::load(&dir.join("take")).unwrap(), Subject::load(&dir.join("truth/subject.json")).unwrap())
}

/// The karate calibration take (frames 0..1200 of CMU 135_02), the capture take (frames
/// 1200..5202) and the subject calibrated on the first; None when `../shared/data` is absent.
fn karate_takes(dir: &Path) -> Option<(Take, Take, Subject)> {
    let c3d = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/c3d/cmu/135_02.c3d");
    if !c3d.exists() {
        eprintln!("skipping the karate capture bench: {} not found (../shared/data is absent)", c3d.display());
        return None;
    }
    let points = C3dPoints::read(&c3d).unwrap();
    let set = MarkerSet::cmu41().unwrap();
    for (name, start, end) in [("calm", 0, 1200), ("rest", 1200, points.frame_count)] {
        let setup = SimulationSetup { rig: Rig::Ring8, frames: FrameRange { start, end }, seed: 1, projection_form: false };
        let sim = simulate::simulate(&points, &set, &setup, &SimulationConfig::default()).unwrap();
        let info = TakeInfo { name: "135_02_ring8".into(), units: Units::Millimetres, source: c3d.display().to_string() };
        sim.write(&dir.join(name), &dir.join(format!("{name}_truth")), &info).unwrap();
    }
    let calm = Take::load(&dir.join("calm")).unwrap();
    let calibrated = calibrate(&calm);
    let range = [0, calm.frame_count()];
    let file =
        SubjectFile::from_calibration("135_02_ring8", &dir.join("calm"), range, &calibrated.calibration, calibrated.marker_residual_rms_mm);
    let subject = Subject::from_file(&dir.join("subject.json"), file).unwrap();
    Some((calm, Take::load(&dir.join("rest")).unwrap(), subject))
}

/// The whole calibration of `take` from its first-frame labels.
fn calibrate(take: &Take) -> TakeCalibration {
    let range = FrameRange { start: 0, end: take.frame_count() };
    calibrate_take(take, &take.labels, range, &TakeCalibrationConfig::default(), &mut |_, _, _| true).unwrap()
}

/// Capture `take` whole once for its latency distribution, then benchmark it as `name`; returns
/// the run.
fn bench_take(c: &mut Criterion, name: &str, take: &Take, subject: &Subject) -> CaptureRun {
    let frames = take.frame_count();
    let run = || {
        capture_frames(
            subject,
            TakeFrames {
                cameras: &take.cameras,
                centroids: &take.centroids,
                labels: &take.labels,
                range: FrameRange { start: 0, end: frames },
                frame_rate: 120.0,
            },
            CaptureConfig::default(),
            &mut |_, _| true,
        )
        .unwrap()
    };
    let once = run();
    eprintln!(
        "{name}: capture latency per frame p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms over {frames} frames",
        1e3 * once.latency_quantile(0.5),
        1e3 * once.latency_quantile(0.99),
        1e3 * once.latency_quantile(1.0)
    );
    let mut group = c.benchmark_group("capture");
    group.sample_size(10);
    group.throughput(Throughput::Elements(frames as u64));
    group.bench_function(name, |b| b.iter(run));
    group.finish();
    once
}

fn karate(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    if let Some((calm, take, subject)) = karate_takes(dir.path()) {
        let run = bench_take(c, "real_karate_135_02_frames_1200_5202_calibrated_on_0_1200", &take, &subject);
        // motion.glb of that capture, as `skelcap capture` builds it (the write itself is a rename).
        let glb = || subject_glb(&subject, run.poses.iter().map(Some), 120.0).unwrap();
        eprintln!("real karate motion.glb: {} frames, {} bytes", run.poses.len(), glb().len());
        let mut group = c.benchmark_group("export");
        group.sample_size(10);
        group.throughput(Throughput::Elements(run.poses.len() as u64));
        group.bench_function("motion_glb_real_karate_135_02_frames_1200_5202", |b| b.iter(glb));
        group.finish();
        let mut group = c.benchmark_group("calibrate");
        group.sample_size(10);
        group.throughput(Throughput::Elements(calm.frame_count() as u64));
        group.bench_function("real_karate_135_02_frames_0_1200", |b| b.iter(|| calibrate(&calm)));
        group.finish();
    }
}

/// Qualisys.c3d's full-body set, calibrated on frames 0..170 and captured on 170..340.
fn qualisys(c: &mut Criterion) {
    let c3d = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/c3d/ezc3d_testfiles/Qualisys.c3d");
    if !c3d.exists() {
        eprintln!("skipping the Qualisys capture bench: {} not found (../shared/data is absent)", c3d.display());
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let dir = dir.path();
    let points = C3dPoints::read(&c3d).unwrap();
    let set = MarkerSet::builtin().unwrap().into_iter().find(|(name, _)| *name == "qualisys_fullbody").unwrap().1;
    for (name, start, end) in [("first", 0, 170), ("second", 170, points.frame_count)] {
        let setup = SimulationSetup { rig: Rig::Ring8, frames: FrameRange { start, end }, seed: 1, projection_form: false };
        let sim = simulate::simulate(&points, &set, &setup, &SimulationConfig::default()).unwrap();
        let info = TakeInfo { name: "qualisys_ring8".into(), units: Units::Millimetres, source: c3d.display().to_string() };
        sim.write(&dir.join(name), &dir.join(format!("{name}_truth")), &info).unwrap();
    }
    let first = Take::load(&dir.join("first")).unwrap();
    let range = FrameRange { start: 0, end: first.frame_count() };
    let calibrated =
        calibrate_take_with_marker_set(&first, &first.labels, range, Some(&set), &TakeCalibrationConfig::default(), &mut |_, _, _| true)
            .unwrap();
    let file = SubjectFile::from_calibration(
        "qualisys_ring8",
        &dir.join("first"),
        [0, first.frame_count()],
        &calibrated.calibration,
        calibrated.marker_residual_rms_mm,
    );
    let subject = Subject::from_file(&dir.join("subject.json"), file).unwrap();
    let take = Take::load(&dir.join("second")).unwrap();
    let name = format!("qualisys_full_body_{}_markers_frames_170_340", subject.markers.len());
    bench_take(c, &name, &take, &subject);
}

fn benches(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let (take, subject) = fast_take(dir.path());
    let name = format!("fast_routine_41_markers_8_cameras_{}_frames", take.frame_count());
    bench_take(c, &name, &take, &subject);
}

criterion_group!(capture, benches, karate, qualisys);
criterion_main!(capture);
