//! Engine benchmarks: reading a take, and triangulation + 3-D tracking per frame for 41 markers
//! seen by 8 cameras with ghosts, reflections, merges and dropouts (the simulator's default
//! realism on the bundled CMU karate clip).
//!
//! `cargo bench --bench engine`; the README quotes the figures.

use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use skelcap_engine::io::c3d::C3dPoints;
use skelcap_engine::io::centroids::Centroids;
use skelcap_engine::io::take::{FrameRange, Take, TakeFrames, Units};
use skelcap_engine::skeleton::markerset::MarkerSet;
use skelcap_engine::tracking::{track_frames, TrackingConfig};
use skelcap_sim::simulate::{self, Rig, SimulationConfig, SimulationSetup, TakeInfo};

/// Simulate the bundled clip through a ring of 8 into a temporary take folder.
fn demo_take(dir: &Path) -> Take {
    let clip = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/clips/135_02_clip.c3d");
    let points = C3dPoints::read(&clip).expect("bundled clip");
    let set = MarkerSet::cmu41().expect("marker set");
    let frames = FrameRange { start: 0, end: points.frame_count };
    let setup = SimulationSetup { rig: Rig::Ring8, frames, seed: 1, projection_form: false };
    let sim = simulate::simulate(&points, &set, &setup, &SimulationConfig::default()).expect("simulate");
    let info = TakeInfo { name: "bench".into(), units: Units::Millimetres, source: clip.display().to_string() };
    sim.write(&dir.join("take"), &dir.join("truth"), &info).expect("write take");
    Take::load(&dir.join("take")).expect("load take")
}

fn benches(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let take = demo_take(dir.path());
    let csv_path = take.dir.join("centroids.csv");
    let bytes = std::fs::read(&csv_path).unwrap();

    let mut group = c.benchmark_group("read");
    group.throughput(Throughput::Bytes(bytes.len() as u64));
    group.bench_function("centroids_csv", |b| {
        b.iter(|| Centroids::parse_csv(&csv_path, &bytes, take.cameras.len()).unwrap());
    });
    group.finish();

    // The first 120 frames, where all 41 markers are still tracked (the baseline loses markers
    // later, which would flatter the figure); then the whole clip.
    let all_tracked = 120.min(take.frame_count());
    let check = track_frames(
        TakeFrames {
            cameras: &take.cameras,
            centroids: &take.centroids,
            labels: &take.labels,
            range: FrameRange { start: 0, end: all_tracked },
            frame_rate: 120.0,
        },
        TrackingConfig::default(),
        &mut |_, _| true,
    );
    let identified: usize = check.stats.iter().map(|s| s.identified).sum();
    eprintln!(
        "bench take: {} centroids; {:.1}% of marker-frames tracked in frames 0..{all_tracked}",
        take.centroids.len(),
        100.0 * identified as f64 / (41 * all_tracked) as f64
    );
    let mut group = c.benchmark_group("track");
    group.sample_size(30);
    for frames in [all_tracked, take.frame_count()] {
        group.throughput(Throughput::Elements(frames as u64));
        group.bench_function(format!("triangulate_and_track_41_markers_8_cameras_{frames}_frames"), |b| {
            b.iter(|| {
                track_frames(
                    TakeFrames {
                        cameras: &take.cameras,
                        centroids: &take.centroids,
                        labels: &take.labels,
                        range: FrameRange { start: 0, end: frames },
                        frame_rate: 120.0,
                    },
                    TrackingConfig::default(),
                    &mut |_, _| true,
                )
            });
        });
    }
    group.finish();
}

criterion_group!(engine, benches);
criterion_main!(engine);
