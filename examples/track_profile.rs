//! Profiling driver for the tracking benchmark's workload: simulate the bundled clip through the
//! ring of 8 (as `benches/engine.rs` does) into DIR once, then track its first FRAMES frames REPEAT
//! times and print the mean frames/s and a digest of the result (to check that a change does not
//! alter the output).
//!
//! `cargo run --release --example track_profile -- DIR [FRAMES] [REPEAT]`; for instruction counts,
//! `valgrind --tool=callgrind --toggle-collect='*track_frames*' target/release/examples/track_profile DIR 120 1`.

use std::path::Path;

use skelcap_engine::io::c3d::C3dPoints;
use skelcap_engine::io::take::{FrameRange, Take, TakeFrames, Units};
use skelcap_engine::skeleton::markerset::MarkerSet;
use skelcap_engine::tracking::{track_frames, TrackingConfig};
use skelcap_sim::simulate::{self, Rig, SimulationConfig, SimulationSetup, TakeInfo};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let dir = Path::new(args.get(1).expect("usage: track_profile DIR [FRAMES] [REPEAT]"));
    if !dir.join("take/take.toml").exists() {
        let clip = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/clips/135_02_clip.c3d");
        let points = C3dPoints::read(&clip).expect("bundled clip");
        let set = MarkerSet::cmu41().expect("marker set");
        let frames = FrameRange { start: 0, end: points.frame_count };
        let setup = SimulationSetup { rig: Rig::Ring8, frames, seed: 1, projection_form: false };
        let sim = simulate::simulate(&points, &set, &setup, &SimulationConfig::default()).expect("simulate");
        let info = TakeInfo { name: "bench".into(), units: Units::Millimetres, source: clip.display().to_string() };
        sim.write(&dir.join("take"), &dir.join("truth"), &info).expect("write take");
    }
    let take = Take::load(&dir.join("take")).expect("load take");
    let frames: usize = args.get(2).map_or(120, |a| a.parse().expect("FRAMES")).min(take.frame_count());
    let repeat: usize = args.get(3).map_or(1, |a| a.parse().expect("REPEAT"));
    let clock = std::time::Instant::now();
    let mut run = None;
    for _ in 0..repeat {
        run = Some(track_frames(
            TakeFrames {
                cameras: &take.cameras,
                centroids: &take.centroids,
                labels: &take.labels,
                range: FrameRange { start: 0, end: frames },
                frame_rate: 120.0,
            },
            TrackingConfig::default(),
            &mut |_, _| true,
        ));
    }
    let seconds = clock.elapsed().as_secs_f64();
    let run = run.unwrap();
    // Digest of every sample, so that optimisations can be checked for identical output.
    let mut digest: u64 = 0xcbf2_9ce4_8422_2325;
    let mut identified = 0;
    for f in 0..frames {
        for m in 0..take.labels.len() {
            if let Some(s) = run.trajectories.get(f, m) {
                identified += 1;
                for v in [s.position.x.to_bits(), s.position.y.to_bits(), s.position.z.to_bits(), s.views as u64, m as u64, f as u64] {
                    digest = (digest ^ v).wrapping_mul(0x100_0000_01b3);
                }
            }
        }
    }
    println!(
        "{frames} frames x {repeat}: {:.0} frames/s; {identified} marker-frames identified, {} decisions, digest {digest:016x}",
        (frames * repeat) as f64 / seconds,
        run.decisions.len()
    );
}
