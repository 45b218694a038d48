//! Per-frame skeleton fitting speed (Herda et al. 2000, §3.1.4 / §3.2: one frame at a time,
//! warm-started from the previous frame): 41 rigid markers, all 33 joints + the root active
//! (75 parameters), spine regulariser and joint limits on, on a smooth synthetic 120 Hz motion of
//! the default template. Throughput is in frames (elements) per second; the target is 3,000/s on
//! one core. On a shared machine criterion's wall-clock figures drop with the load, so the bench
//! also prints frames per second of the thread's own CPU time (Linux `/proc/thread-self/stat`).
//!
//! Run: `cargo bench --bench fitting`.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use glam::{DQuat, DVec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use skelcap_engine::skeleton::fitting::{FitConfig, Fitter, Target};
use skelcap_engine::skeleton::kinematics::forward_kinematics;
use skelcap_engine::skeleton::{Pose, Skeleton};

const FRAMES: usize = 600;
const RATE_HZ: f64 = 120.0;

/// Every joint oscillates inside its range (spine chains bend uniformly, anchored joints stay
/// neutral) while the root walks at 1 m/s and turns 180°/s.
fn motion(s: &Skeleton) -> Vec<Pose> {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let waves: Vec<[(f64, f64); 3]> =
        (0..s.len()).map(|_| [0; 3].map(|_| (rng.random_range(0.3..1.2), rng.random_range(0.0..std::f64::consts::TAU)))).collect();
    let chain_of = |j: usize| s.spine().chains.iter().find(|c| c.contains(&j));
    (0..FRAMES)
        .map(|f| {
            let t = f as f64 / RATE_HZ;
            let mut coordinates = vec![[0.0; 3]; s.len()];
            for (j, joint) in s.joints().iter().enumerate().skip(1) {
                if s.spine().anchored.contains(&j) {
                    continue;
                }
                let chain = chain_of(j);
                let wave_joint = chain.map_or(j, |c| c[0]);
                for (k, [lo, hi]) in joint.dofs.limits_rad().iter().enumerate() {
                    let (frequency, phase) = waves[wave_joint][k];
                    let wave = (std::f64::consts::TAU * frequency * t + phase).sin();
                    coordinates[j][k] = match chain {
                        Some(c) => 0.35 * wave * lo.abs().min(*hi) / c.len() as f64,
                        None => 0.5 * (lo + hi) + 0.35 * 0.5 * (hi - lo) * wave,
                    };
                }
            }
            let root_rotation = DQuat::from_rotation_z(std::f64::consts::PI * t);
            let root = DVec3::new(1000.0 * t, 200.0 * (2.0 * t).sin(), 980.0 + 20.0 * (6.0 * t).sin());
            Pose::from_coordinates(s, root, root_rotation, &coordinates)
        })
        .collect()
}

/// The markers of every frame, with Gaussian noise of `noise_mm` per coordinate.
fn frames_of_targets(s: &Skeleton, noise_mm: f64) -> Vec<Vec<Target>> {
    let markers = s.default_rigid_markers().expect("embedded marker set");
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let noise = Normal::new(0.0, noise_mm.max(1e-300)).expect("valid deviation");
    motion(s)
        .iter()
        .map(|pose| {
            let frames = forward_kinematics(s, pose).expect("pose matches skeleton");
            markers
                .iter()
                .map(|m| {
                    let mut p = frames.point(m.joint, m.offset_in_segment);
                    if noise_mm > 0.0 {
                        p += DVec3::new(noise.sample(&mut rng), noise.sample(&mut rng), noise.sample(&mut rng));
                    }
                    Target::rigid(m.joint, m.offset_in_segment, p)
                })
                .collect()
        })
        .collect()
}

fn bench_fitting(c: &mut Criterion) {
    let s = Skeleton::default_template().expect("embedded template");
    let config = FitConfig::default();
    let mut group = c.benchmark_group("fit_41_markers_warm_started");
    group.throughput(Throughput::Elements(FRAMES as u64 - 1));
    for noise_mm in [0.0, 1.0] {
        let targets = frames_of_targets(&s, noise_mm);
        let mut fitter = Fitter::new(&s, &s.full_mask()).expect("mask matches skeleton");
        let mut first = Pose::rest(&s);
        fitter.fit_cold(&targets[0], &mut first, &config).expect("valid targets");
        // Iterations per frame, for the report.
        let mut pose = first.clone();
        let mut iterations: Vec<usize> =
            targets[1..].iter().map(|t| fitter.fit(t, &mut pose, &config).expect("valid targets").iterations).collect();
        iterations.sort_unstable();
        let passes = 10;
        let cpu_before = thread_cpu_seconds();
        for _ in 0..passes {
            let mut pose = first.clone();
            for frame in &targets[1..] {
                fitter.fit(frame, &mut pose, &config).expect("valid targets");
            }
        }
        let per_cpu_second = match (cpu_before, thread_cpu_seconds()) {
            (Some(a), Some(b)) if b > a => format!("{:.0}", (passes * (FRAMES - 1)) as f64 / (b - a)),
            _ => "(no CPU clock)".to_string(),
        };
        eprintln!(
            "noise {noise_mm} mm: iterations per frame median {}, max {}; {per_cpu_second} frames per CPU second",
            iterations[iterations.len() / 2],
            iterations[iterations.len() - 1]
        );
        group.bench_function(format!("noise_{noise_mm}mm"), |b| {
            b.iter(|| {
                let mut pose = first.clone();
                for frame in &targets[1..] {
                    fitter.fit(frame, &mut pose, &config).expect("valid targets");
                }
                pose
            })
        });
    }
    group.finish();
}

/// User + system CPU time of the calling thread, seconds (Linux; clock ticks of 1/100 s, the
/// USER_HZ of every mainstream Linux build).
fn thread_cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/thread-self/stat").ok()?;
    // Fields after the command name (which is in parentheses and may contain spaces).
    let fields: Vec<&str> = stat.rsplit_once(')')?.1.split_whitespace().collect();
    let ticks = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

criterion_group!(benches, bench_fitting);
criterion_main!(benches);
