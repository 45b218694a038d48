//! The generalization matrix of issue 20: real motions from `../shared/data` (several marker sets)
//! filmed by the simulator through several rigs and noise seeds, each calibrated on its own first
//! part (or its gym) and captured on the rest, then scored against the simulator's truth.
//!
//! ```text
//! cargo run --release --example generalization_matrix -- [--motions a,b] [--rigs ring8,uneven6]
//!     [--seeds 1,2,3] [--stress] [--autolabel] [--jobs N] [--out DIR]
//! ```
//!
//! Per cell it runs `skelcap simulate` twice (the calibration part and the capture part),
//! `skelcap calibrate` and `skelcap capture`, then scores the capture: % of marker-frames
//! correct, swaps (runs of frames where a marker sits on another's trajectory) and rows present
//! against the truth's marker-frames. `--stress` films with the stress realism (2 ghosts per view,
//! 0.6 px, 3% dropouts). `--autolabel` captures each take a second time without its labels file
//! (issue 21's automatic labelling) and scores that run too, with the share of the automatic
//! first-frame labels that sit on their own marker's true position (within 10 mm, nearer it than
//! any other marker). Writes `DIR/matrix.md` (the README table) and `DIR/matrix.json`.
//! A cell whose step fails is a row with the step's one-line error.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

use clap::Parser;
use skelcap::commands::{self, calibrate::CalibrateArgs, capture::CaptureArgs, simulate::SimulateArgs};
use skelcap_sim::evaluate::{self, EvaluateConfig};

/// One motion of the matrix: the file, its marker set and how it splits into a calibration part
/// and a capture part.
struct Motion {
    name: &'static str,
    /// Under `../shared/data`.
    file: &'static str,
    /// Under `assets/markersets/`; `None` for the built-in CMU / Vicon 41 set.
    markerset: Option<&'static str>,
    /// Frames of the file the subject is calibrated on, and frames captured.
    calibrate: (usize, usize),
    capture: (usize, usize),
}

const MOTIONS: &[Motion] = &[
    Motion { name: "karate", file: "c3d/cmu/135_02.c3d", markerset: None, calibrate: (0, 1200), capture: (1200, 5202) },
    Motion { name: "hdm05_bd", file: "c3d/hdm05/HDM_bd_05-01_01_120.c3d", markerset: None, calibrate: (0, 2960), capture: (2960, 5920) },
    Motion { name: "pagoda_cooper", file: "c3d/pagoda/cooper-motion.c3d", markerset: None, calibrate: (0, 172), capture: (172, 343) },
    Motion {
        name: "delaware_run",
        file: "trc/delaware/subject02_running.trc",
        markerset: Some("delaware.toml"),
        calibrate: (0, 300),
        capture: (300, 600),
    },
    Motion {
        name: "delaware_walk",
        file: "trc/delaware/subject01_walk1.trc",
        markerset: Some("delaware.toml"),
        calibrate: (0, 76),
        capture: (76, 151),
    },
    Motion {
        name: "rajagopal_walk",
        file: "trc/rajagopal/walk.trc",
        markerset: Some("rajagopal.toml"),
        calibrate: (0, 119),
        capture: (119, 238),
    },
    Motion {
        name: "qualisys",
        file: "c3d/ezc3d_testfiles/Qualisys.c3d",
        markerset: Some("qualisys_fullbody.toml"),
        calibrate: (0, 170),
        capture: (170, 340),
    },
];

#[derive(Parser)]
#[command(about = "Run issue 20's generalization matrix")]
struct Args {
    /// Motions to run (default: all): karate, hdm05_bd, pagoda_cooper, delaware_run,
    /// delaware_walk, rajagopal_walk, qualisys.
    #[arg(long, value_delimiter = ',')]
    motions: Vec<String>,
    #[arg(long, value_delimiter = ',', default_value = "ring8,uneven6")]
    rigs: Vec<String>,
    #[arg(long, value_delimiter = ',', default_value = "1,2,3")]
    seeds: Vec<u64>,
    /// The stress realism: 2 ghosts per view, 0.6 px noise, 3% dropouts.
    #[arg(long)]
    stress: bool,
    /// Also capture each take without its labels (automatic labelling) and score that run.
    #[arg(long)]
    autolabel: bool,
    /// With `--autolabel`: also label each take automatically from this many random starting
    /// frames (the take cut to start there) and score each labelling.
    #[arg(long, default_value_t = 0)]
    random_starts: usize,
    /// Cells run at once (default: the machine's cores).
    #[arg(long)]
    jobs: Option<usize>,
    /// Output folder (default target/matrix).
    #[arg(long, default_value = "target/matrix")]
    out: PathBuf,
}

/// The `skelcap` steps a cell runs, parsed from their command lines as `skelcap` parses them.
#[derive(Parser)]
enum Step {
    Simulate(Box<SimulateArgs>),
    Calibrate(CalibrateArgs),
    Capture(CaptureArgs),
}

fn skelcap(args: &[String]) -> anyhow::Result<()> {
    let step = Step::try_parse_from(std::iter::once("skelcap".to_string()).chain(args.iter().cloned()))?;
    match step {
        Step::Simulate(a) => commands::simulate::run(&a),
        Step::Calibrate(a) => commands::calibrate::run(&a),
        Step::Capture(a) => commands::capture::run(&a),
    }
}

#[derive(serde::Serialize)]
struct Cell {
    motion: String,
    rig: String,
    seed: u64,
    stress: bool,
    /// The step that failed and its one-line error.
    failure: Option<String>,
    percent_correct: f64,
    swaps: usize,
    /// Output rows / truth marker-frames, %.
    percent_rows: f64,
    truth_marker_frames: usize,
    capture_seconds: f64,
    /// With `--autolabel`: the run without labels.
    auto: Option<AutoCell>,
    /// With `--random-starts`: the labellings from random starting frames.
    starts: Vec<StartCell>,
}

/// A cell's capture without labels.
#[derive(serde::Serialize)]
struct AutoCell {
    /// The step that failed (the labelling refused) and its one-line error.
    failure: Option<String>,
    /// The frame labelled (from the take's start), the labels found and the right ones.
    frame: usize,
    labels: usize,
    labels_right: usize,
    percent_correct: f64,
    swaps: usize,
    seconds: f64,
}

/// Frame-0 labels of an automatic run: (frame, labels, right ones), from its `markers.csv` (the
/// `auto` rows of its first frame) against the truth at that frame.
fn auto_labels_right(out: &Path, truth_dir: &Path) -> anyhow::Result<(usize, usize, usize)> {
    let truth = evaluate::Truth::read(truth_dir)?;
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("report.json"))?)?;
    let frame = report.pointer("/auto_label/frame").and_then(|f| f.as_u64()).unwrap_or(0) as usize;
    let text = std::fs::read_to_string(out.join("markers.csv"))?;
    let (mut labels, mut right) = (0, 0);
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() < 7 || f[6] != "auto" || f[0].parse::<usize>().ok() != Some(frame) {
            continue;
        }
        let p = glam::DVec3::new(f[2].parse()?, f[3].parse()?, f[4].parse()?) * truth.units.mm_per_unit();
        labels += 1;
        let nearest = (0..truth.marker_names.len())
            .filter_map(|m| truth.position(frame, m).map(|t| (m, (t * truth.units.mm_per_unit()).distance(p))))
            .min_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((m, d)) = nearest {
            right += (truth.marker_names[m] == f[1] && d <= 10.0) as usize;
        }
    }
    Ok((frame, labels, right))
}

/// A step of a cell: a `skelcap` command run in-process.
type CellStep<'a> = dyn Fn() -> anyhow::Result<()> + 'a;

/// What every cell of a run does besides the labelled capture.
#[derive(Clone, Copy)]
struct CellOptions {
    /// Film with the stress realism.
    stress: bool,
    /// Also capture without labels.
    autolabel: bool,
    /// Random starting frames to label from.
    random_starts: usize,
}

fn run_cell(data: &Path, assets: &Path, out: &Path, motion: &Motion, rig: &str, seed: u64, options: CellOptions) -> Cell {
    let CellOptions { stress, autolabel, random_starts } = options;
    let dir = out.join(format!("{}-{rig}-{seed}{}", motion.name, if stress { "-stress" } else { "" }));
    let mut cell = Cell {
        motion: motion.name.into(),
        rig: rig.into(),
        seed,
        stress,
        failure: None,
        percent_correct: 0.0,
        swaps: 0,
        percent_rows: 0.0,
        truth_marker_frames: 0,
        capture_seconds: 0.0,
        auto: None,
        starts: Vec::new(),
    };
    let _ = std::fs::remove_dir_all(&dir);
    let p = |name: &str| dir.join(name).display().to_string();
    let file = data.join(motion.file).display().to_string();
    let input = if motion.file.ends_with(".trc") { "--trc" } else { "--c3d" };
    let simulate = |take: &str, truth: &str, (a, b): (usize, usize)| {
        let mut args: Vec<String> = ["simulate", input, &file, "--out", &p(take), "--truth", &p(truth), "--rig", rig, "--seed"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        args.extend([seed.to_string(), "--frames".into(), format!("{a}..{b}")]);
        if let Some(set) = motion.markerset {
            args.extend(["--markerset".into(), assets.join("markersets").join(set).display().to_string()]);
        }
        if stress {
            args.extend(["--ghosts", "2", "--noise-px", "0.6", "--dropout", "0.03"].map(String::from));
        }
        skelcap(&args)
    };
    let strings = |a: &[&str]| a.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let steps: [(&str, Box<CellStep<'_>>); 4] = [
        ("simulate calibration part", Box::new(|| simulate("gym", "gym_truth", motion.calibrate))),
        ("simulate capture part", Box::new(|| simulate("take", "take_truth", motion.capture))),
        ("calibrate", Box::new(|| skelcap(&strings(&["calibrate", &p("gym"), "-o", &p("subject.json"), "--out-dir", &p("cal")])))),
        (
            "capture",
            Box::new(|| {
                let start = Instant::now();
                let result =
                    skelcap(&strings(&["capture", &p("take"), "--subject", &p("subject.json"), "--out-dir", &p("out"), "--no-baseline"]));
                std::fs::write(dir.join("capture_seconds"), start.elapsed().as_secs_f64().to_string())?;
                result
            }),
        ),
    ];
    for (name, step) in steps {
        if let Err(e) = step() {
            cell.failure = Some(format!("{name}: {}", commands::one_line(&e)));
            return cell;
        }
    }
    cell.capture_seconds = std::fs::read_to_string(dir.join("capture_seconds")).ok().and_then(|s| s.parse().ok()).unwrap_or(0.0);
    match evaluate::evaluate(&dir.join("out"), &dir.join("take_truth"), None, &EvaluateConfig::default()) {
        Ok(e) => {
            cell.percent_correct = e.percent_correct;
            cell.swaps = e.swaps;
            cell.truth_marker_frames = e.truth_marker_frames;
            cell.percent_rows = 100.0 * e.rows as f64 / e.truth_marker_frames.max(1) as f64;
        }
        Err(e) => cell.failure = Some(format!("evaluate: {e}")),
    }
    if autolabel {
        cell.auto = Some(run_auto(&dir));
        if random_starts > 0 {
            match label_random_starts(&dir, random_starts, seed) {
                Ok(starts) => cell.starts = starts,
                Err(e) => cell.failure = Some(format!("random starts: {}", commands::one_line(&e))),
            }
        }
    }
    cell
}

/// One automatic labelling from a random starting frame.
#[derive(serde::Serialize)]
struct StartCell {
    start: usize,
    /// Frames after the start where the subject was labelled (None: refused).
    frames_to_label: Option<usize>,
    labels: usize,
    labels_right: usize,
    seconds: f64,
}

/// Label the cell's take from `count` random starting frames (engine call, as `capture` makes it).
fn label_random_starts(dir: &Path, count: usize, seed: u64) -> anyhow::Result<Vec<StartCell>> {
    use rand::{Rng, SeedableRng};
    use skelcap_engine::capture::auto_label::{auto_label, triangulate_frame, AutoLabelConfig};
    use skelcap_engine::capture::CaptureConfig;
    let take = skelcap_engine::io::take::Take::load(&dir.join("take"))?;
    let subject = skelcap_engine::calibration::subject::Subject::load(&dir.join("subject.json"))?;
    let truth = evaluate::Truth::read(&dir.join("take_truth"))?;
    let mm = truth.units.mm_per_unit();
    let config = CaptureConfig::default();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let frames = take.frame_count();
    let mut out = Vec::new();
    for _ in 0..count {
        let start = rng.random_range(0..frames.saturating_sub(20).max(1));
        let clock = Instant::now();
        let found = auto_label(
            &subject,
            start..frames,
            &mut |f| triangulate_frame(&take.cameras, &take.centroids, f, &config),
            &config,
            &AutoLabelConfig::default(),
        );
        let seconds = clock.elapsed().as_secs_f64();
        let mut cell = StartCell { start, frames_to_label: None, labels: 0, labels_right: 0, seconds };
        if let Ok(found) = found {
            cell.frames_to_label = Some(found.frame - start);
            cell.labels = found.labels.len();
            for label in &found.labels {
                let nearest = (0..truth.marker_names.len())
                    .filter_map(|m| truth.position(found.frame, m).map(|t| (m, (t * mm).distance(label.position))))
                    .min_by(|a, b| a.1.total_cmp(&b.1));
                if let Some((m, d)) = nearest {
                    cell.labels_right += (truth.marker_names[m] == label.marker && d <= 10.0) as usize;
                }
            }
        }
        out.push(cell);
    }
    Ok(out)
}

/// Capture the cell's take again with its labels file hidden, and score it.
fn run_auto(dir: &Path) -> AutoCell {
    let mut auto = AutoCell { failure: None, frame: 0, labels: 0, labels_right: 0, percent_correct: 0.0, swaps: 0, seconds: 0.0 };
    let p = |name: &str| dir.join(name).display().to_string();
    if let Err(e) = std::fs::rename(dir.join("take/labels.csv"), dir.join("take/labels_hidden.csv")) {
        auto.failure = Some(format!("hide labels: {e}"));
        return auto;
    }
    let args: Vec<String> =
        ["capture", &p("take"), "--subject", &p("subject.json"), "--out-dir", &p("out_auto"), "--no-baseline"].map(String::from).to_vec();
    let result = skelcap(&args);
    let _ = std::fs::rename(dir.join("take/labels_hidden.csv"), dir.join("take/labels.csv"));
    if let Err(e) = result {
        auto.failure = Some(commands::one_line(&e));
        return auto;
    }
    let seconds = std::fs::read_to_string(dir.join("out_auto/report.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| v.pointer("/auto_label/seconds").and_then(|s| s.as_f64()));
    auto.seconds = seconds.unwrap_or(0.0);
    match auto_labels_right(&dir.join("out_auto"), &dir.join("take_truth")) {
        Ok((frame, labels, right)) => (auto.frame, auto.labels, auto.labels_right) = (frame, labels, right),
        Err(e) => auto.failure = Some(format!("labels: {e}")),
    }
    match evaluate::evaluate(&dir.join("out_auto"), &dir.join("take_truth"), None, &EvaluateConfig::default()) {
        Ok(e) => (auto.percent_correct, auto.swaps) = (e.percent_correct, e.swaps),
        Err(e) => auto.failure = Some(format!("evaluate: {e}")),
    }
    auto
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let data = root.join("../shared/data");
    anyhow::ensure!(data.is_dir(), "{} not found: the matrix films its real motions", data.display());
    let motions: Vec<&Motion> = MOTIONS.iter().filter(|m| args.motions.is_empty() || args.motions.iter().any(|n| n == m.name)).collect();
    anyhow::ensure!(!motions.is_empty(), "no motion named {:?}", args.motions);
    std::fs::create_dir_all(&args.out)?;
    let mut queue = Vec::new();
    for motion in &motions {
        for rig in &args.rigs {
            for &seed in &args.seeds {
                queue.push((*motion, rig.clone(), seed));
            }
        }
    }
    let total = queue.len();
    let queue = Mutex::new(queue.into_iter().enumerate().collect::<Vec<_>>());
    let cells = Mutex::new(Vec::new());
    let jobs = args.jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    std::thread::scope(|scope| {
        for _ in 0..jobs {
            scope.spawn(|| loop {
                let Some((index, (motion, rig, seed))) = queue.lock().unwrap().pop() else { break };
                let cell = run_cell(
                    &data,
                    &root.join("assets"),
                    &args.out,
                    motion,
                    &rig,
                    seed,
                    CellOptions { stress: args.stress, autolabel: args.autolabel, random_starts: args.random_starts },
                );
                eprintln!(
                    "matrix: {}/{total} {} {} seed {}: {}",
                    cells.lock().unwrap().len() + 1,
                    cell.motion,
                    cell.rig,
                    cell.seed,
                    cell.failure.clone().unwrap_or_else(|| format!(
                        "{:.2}% correct, {} swaps, {:.2}% rows",
                        cell.percent_correct, cell.swaps, cell.percent_rows
                    ))
                );
                cells.lock().unwrap().push((index, cell));
            });
        }
    });
    let mut cells = cells.into_inner().unwrap();
    cells.sort_by_key(|(i, _)| *i);
    let cells: Vec<Cell> = cells.into_iter().map(|(_, c)| c).collect();
    let mut table = String::from("| motion | rig | seed | correct | swaps | rows | capture s |\n|---|---|---|---|---|---|---|\n");
    for c in &cells {
        match &c.failure {
            Some(f) => table.push_str(&format!("| {} | {} | {} | failed: {} | | | |\n", c.motion, c.rig, c.seed, f.replace('|', "/"))),
            None => table.push_str(&format!(
                "| {} | {} | {} | {:.2}% | {} | {:.2}% | {:.2} |\n",
                c.motion, c.rig, c.seed, c.percent_correct, c.swaps, c.percent_rows, c.capture_seconds
            )),
        }
    }
    if args.autolabel {
        table.push_str("\n| motion | rig | seed | labelled: correct / swaps | no labels: correct / swaps | frame-0 labels right | labelling s |\n|---|---|---|---|---|---|---|\n");
        for c in &cells {
            let Some(a) = &c.auto else { continue };
            match &a.failure {
                Some(f) => table.push_str(&format!(
                    "| {} | {} | {} | {:.2}% / {} | failed: {} | | |\n",
                    c.motion,
                    c.rig,
                    c.seed,
                    c.percent_correct,
                    c.swaps,
                    f.replace('|', "/")
                )),
                None => table.push_str(&format!(
                    "| {} | {} | {} | {:.2}% / {} | {:.2}% / {} | {}/{} (frame {}) | {:.2} |\n",
                    c.motion,
                    c.rig,
                    c.seed,
                    c.percent_correct,
                    c.swaps,
                    a.percent_correct,
                    a.swaps,
                    a.labels_right,
                    a.labels,
                    a.frame,
                    a.seconds
                )),
            }
        }
    }
    if args.random_starts > 0 {
        table.push_str("\n| motion | rig | seed | starts labelled right within 10 frames | frames to label (max) | labelling s (median / max) |\n|---|---|---|---|---|---|\n");
        for c in cells.iter().filter(|c| !c.starts.is_empty()) {
            let right = c
                .starts
                .iter()
                .filter(|s| s.frames_to_label.is_some_and(|f| f <= 10) && s.labels > 0 && s.labels_right == s.labels)
                .count();
            let worst = c.starts.iter().filter_map(|s| s.frames_to_label).max().unwrap_or(0);
            let mut t: Vec<f64> = c.starts.iter().map(|s| s.seconds).collect();
            t.sort_by(f64::total_cmp);
            table.push_str(&format!(
                "| {} | {} | {} | {}/{} | {} | {:.3} / {:.3} |\n",
                c.motion,
                c.rig,
                c.seed,
                right,
                c.starts.len(),
                worst,
                t[t.len() / 2],
                t[t.len() - 1]
            ));
        }
    }
    std::fs::write(args.out.join("matrix.md"), &table)?;
    std::fs::write(args.out.join("matrix.json"), serde_json::to_string_pretty(&cells)?)?;
    println!("{table}");
    Ok(())
}
