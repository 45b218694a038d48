//! Skeleton-based capture end to end (reconstruction, tracking, identification, fit), per frame:
//! the template skeleton performs the fast routine (karate-speed kicks and punches) with the
//! Vicon 41 markers rigidly attached, filmed by the ring of 8 with default realism; the subject is
//! the simulator's own, so the figure measures capture, not calibration.
//!
//! `cargo bench --bench capture`; the README quotes the figures. The latency distribution of the
//! streaming API (one frame in, one out) is printed before the run.

use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use skelcap::engine::capture::{capture_frames, CaptureConfig};
use skelcap::engine::simulate::{self, routines, subject_markers, MarkerSet, Rig, Routine, RoutineConfig, SimulationConfig, SimulationSetup, SkeletonTake, TakeInfo};
use skelcap::engine::skeleton::Skeleton;
use skelcap::engine::subject::Subject;
use skelcap::engine::take::{FrameRange, Take, Units};

fn fast_take(dir: &Path) -> (Take, Subject) {
    let template = Skeleton::default_template().unwrap();
    let markers = subject_markers(&template, &template, &template.default_rigid_markers().unwrap());
    let motion = routines::generate(&template, Routine::Fast, None, &RoutineConfig::default()).unwrap();
    let take = SkeletonTake::new(template, markers, motion, "template".into()).unwrap();
    let setup = SimulationSetup { rig: Rig::Ring8, frames: FrameRange { start: 0, end: take.frame_count() }, seed: 2, projection_form: false };
    let sim = simulate::simulate_skeleton(&take, &MarkerSet::cmu41().unwrap(), &setup, &SimulationConfig::default()).unwrap();
    let info = TakeInfo { name: "bench_fast".into(), units: Units::Millimetres, source: "template".into() };
    sim.write(&dir.join("take"), &dir.join("truth"), &info).unwrap();
    (Take::load(&dir.join("take")).unwrap(), Subject::load(&dir.join("truth/subject.json")).unwrap())
}

fn benches(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let (take, subject) = fast_take(dir.path());
    let frames = take.frame_count();
    let run = |_: ()| {
        capture_frames(&subject, &take.cameras, &take.centroids, &take.labels, 0, frames, 120.0, CaptureConfig::default(), &mut |_, _| true).unwrap()
    };
    let once = run(());
    eprintln!(
        "capture latency per frame: p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms over {frames} frames",
        1e3 * once.latency_quantile(0.5),
        1e3 * once.latency_quantile(0.99),
        1e3 * once.latency_quantile(1.0)
    );
    let mut group = c.benchmark_group("capture");
    group.sample_size(10);
    group.throughput(Throughput::Elements(frames as u64));
    group.bench_function(format!("fast_routine_41_markers_8_cameras_{frames}_frames"), |b| b.iter(|| run(())));
    group.finish();
}

criterion_group!(capture, benches);
criterion_main!(capture);
