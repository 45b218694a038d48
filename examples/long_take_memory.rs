//! Peak memory and wall time of `skelcap track` and `skelcap capture` on long takes (issue 23,
//! "Takes of any length": peak memory flat in take length, time linear).
//!
//! In: a take folder TAKE (e.g. the karate take `skelcap simulate --c3d 135_02.c3d --frames
//! 1200..5202` writes), a subject file SUBJECT calibrated for it, a work folder WORK, and frame
//! counts N (default 10000 and 100000). Out: for each N, a take `WORK/loop_N` whose centroids are
//! TAKE's frames played forwards, backwards, forwards, … (a "ping-pong" loop, so that the motion
//! has no jump where the loop turns) up to N frames, with TAKE's calibration and first-frame
//! labels; then `skelcap track` and `skelcap capture` on it, each under `/usr/bin/time -v`, and
//! one table row per run: frames, peak resident set size (MiB) and wall time (s).
//!
//! `cargo build --release --offline && cargo run --release --offline --example long_take_memory --
//! TAKE SUBJECT WORK [N ...]` (or the same without `--release`); the `skelcap` binary is the one
//! beside the example's folder (`target/release/skelcap`), or `$SKELCAP_BIN` (to measure another build). Not a test: it takes minutes and its figures are the machine's.

use std::io::Write as _;
use std::path::Path;
use std::process::Command;

use skelcap_engine::io::centroids::Centroids;
use skelcap_engine::io::take::Take;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 3 {
        eprintln!("usage: long_take_memory TAKE SUBJECT WORK [N ...]");
        std::process::exit(2);
    }
    let (take_dir, subject, work) = (Path::new(&args[0]), Path::new(&args[1]), Path::new(&args[2]));
    let counts: Vec<usize> =
        if args.len() > 3 { args[3..].iter().map(|a| a.parse().expect("N: a frame count")).collect() } else { vec![10_000, 100_000] };
    let take = Take::load(take_dir).expect("the take");
    let skelcap =
        std::env::current_exe().expect("this example's path").parent().and_then(Path::parent).expect("target/release").join("skelcap");
    println!("| command | frames | peak RSS (MiB) | wall time (s) |");
    println!("|---|---|---|---|");
    for &frames in &counts {
        let looped = work.join(format!("loop_{frames}"));
        write_looped_take(take_dir, &take, &looped, frames);
        for command in ["track", "capture"] {
            let out = work.join(format!("out_{command}_{frames}"));
            let mut run = Command::new("/usr/bin/time");
            run.arg("-v").arg(&skelcap).arg(command).arg(&looped).arg("--out-dir").arg(&out);
            if command == "capture" {
                run.arg("--subject").arg(subject);
            }
            let output = run.output().expect("/usr/bin/time (Debian package `time`)");
            let stderr = String::from_utf8_lossy(&output.stderr);
            assert!(output.status.success(), "{command} on {frames} frames failed:\n{stderr}");
            let field = |name: &str| stderr.lines().find_map(|l| l.trim().strip_prefix(name).map(|v| v.trim().to_string()));
            let rss_kib: f64 = field("Maximum resident set size (kbytes):").and_then(|v| v.parse().ok()).expect("peak RSS");
            let wall = field("Elapsed (wall clock) time (h:mm:ss or m:ss):").map(|v| seconds(&v)).expect("wall time");
            println!("| {command} | {frames} | {:.1} | {wall:.2} |", rss_kib / 1024.0);
        }
    }
}

/// `m:ss.cc` or `h:mm:ss` as seconds.
fn seconds(text: &str) -> f64 {
    text.split(':').fold(0.0, |total, part| total * 60.0 + part.parse::<f64>().expect("a time"))
}

/// Write `take` (read from `source`) looped to `frames` frames into `dir`.
fn write_looped_take(source: &Path, take: &Take, dir: &Path, frames: usize) {
    std::fs::create_dir_all(dir).expect("the looped take's folder");
    for name in [take.manifest.calibration.as_str(), take.manifest.labels.as_deref().unwrap_or("labels.csv")] {
        std::fs::copy(source.join(name), dir.join(name)).expect("a file of the take");
    }
    let mut manifest = take.manifest.clone();
    manifest.name = format!("{}_loop_{frames}", manifest.name);
    manifest.centroids = "centroids.csv".into();
    std::fs::write(dir.join("take.toml"), manifest.to_toml()).expect("take.toml");
    // The centroids as read (undistorted by nothing: the file's own pixels), in the file's unit.
    let raw = Centroids::read_csv(&source.join(&take.manifest.centroids), take.cameras.len()).expect("centroids.csv");
    let file = std::fs::File::create(dir.join("centroids.csv")).expect("centroids.csv");
    let mut out = std::io::BufWriter::new(file);
    writeln!(out, "frame,camera,x,y").expect("write");
    for frame in 0..frames {
        let source_frame = ping_pong(frame, raw.frame_count());
        for camera in 0..raw.camera_count() {
            for p in raw.points(source_frame, camera) {
                writeln!(out, "{frame},{camera},{:.4},{:.4}", p.x, p.y).expect("write");
            }
        }
    }
    out.flush().expect("write");
}

/// Frame `k` of a loop that plays `count` frames forwards, then backwards, and so on.
fn ping_pong(k: usize, count: usize) -> usize {
    if count < 2 {
        return 0;
    }
    let period = 2 * (count - 1);
    let p = k % period;
    if p < count {
        p
    } else {
        period - p
    }
}
