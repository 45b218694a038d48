//! `skelcap batch SHOOT_DIR --out-dir DIR [--jobs N] [--list] [--take NAME|INDEX] [--merge]`
//! (take-format.md, "Additions"; `docs/batch.md`): a whole shoot.
//!
//! In: a shoot folder ([`shoot`]: its take folders and optional `shoot.toml`). Out: in `DIR`, one
//! folder per take with the outputs of `skelcap calibrate` (plus the subject file,
//! `subject.json`) or `skelcap capture`, each take's result file `batch.json` ([`record`], written
//! last), and `summary.json` and `summary.csv` for the whole shoot.
//!
//! Algorithm: `--jobs` worker threads take the next take from one queue, the subjects'
//! calibration takes first, then the captures, each capture once its subject is calibrated; a
//! worker that would wait for a calibration prepares the next captures' subject-free part
//! instead (the take read and its skeleton-free baseline). A take runs the very command
//! functions of `skelcap calibrate` and `skelcap capture` ([`calibrate::run`],
//! [`capture::run_prepared`]) with their command line. A take whose result says it is done for
//! the same inputs is skipped, so a run that was killed goes on where it stopped; a failed take is
//! recorded and the others go on; the exit status is 2 when any take failed. `--take` runs one
//! take (its subject's calibration first if that is not done): one job of a scheduler's job
//! array, which `--merge` then gathers into the summary. Each take is processed under an advisory
//! lock of its own (`DIR/.locks/TAKE.lock`), so two jobs that need the same subject calibrate it
//! once: the second waits and finds it done.

pub mod record;
pub mod shoot;

use std::ffi::OsString;
use std::num::NonZeroUsize;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Condvar, Mutex, PoisonError};
use std::time::Instant;

use anyhow::Context;

use super::{calibrate, capture, one_line, silence_summaries};
use record::{inputs_digest, RESULT_FILE};
use record::{Status, Summary, SummaryRow, TakeResult};
use shoot::{Role, Shoot};

#[derive(Debug, clap::Args)]
pub struct BatchArgs {
    /// The shoot folder: one folder per take (take.toml, calibration.toml, centroids.csv,
    /// labels.csv) and optionally shoot.toml naming each subject's gym take.
    pub shoot: PathBuf,
    /// Where to write each take's outputs (DIR/TAKE/), summary.json and summary.csv (required
    /// but with --list).
    #[arg(long)]
    pub out_dir: Option<PathBuf>,
    /// Takes processed at once (default: the cores available).
    #[arg(long, value_name = "N")]
    pub jobs: Option<NonZeroUsize>,
    /// Print the takes, one per line, in the order --take numbers them (calibrations first).
    #[arg(long, conflicts_with_all = ["take", "merge"])]
    pub list: bool,
    /// Process one take, by folder name or by its index in --list (a job array's task id),
    /// calibrating its subject first when that is not done.
    #[arg(long, value_name = "NAME|INDEX", conflicts_with = "merge")]
    pub take: Option<String>,
    /// Run nothing: gather the takes' results (of --take jobs) into summary.json and summary.csv.
    #[arg(long)]
    pub merge: bool,
}

/// Folder of the takes' lock files, inside the output folder.
const LOCKS: &str = ".locks";

/// Captures a worker may hold prepared (their take opened to be streamed, with the baseline's
/// per-frame figures in a temporary file) while their subject is being calibrated. On the karate
/// shoot of docs/batch.md the calibration takes 3.4 s of CPU and a 4,000-frame take's preparation
/// about 1 s, so with 2 workers the second one prepares 3 captures meanwhile; the bound keeps a
/// shoot of many short takes from holding open files and temporary files for all of them.
const PREPARED_PER_JOB: usize = 2;

/// The work queue of [`Batch::run_all`].
struct Queue {
    /// The next take to start, in `--list` order.
    next: usize,
    /// The finished takes' rows, by take.
    rows: Vec<Option<SummaryRow>>,
    /// Captures taken from the queue before their subject was calibrated, with their
    /// subject-free part (None: the take looked done).
    prepared: Vec<(usize, Prepared)>,
    /// Captures being prepared.
    preparing: usize,
}

/// A capture's subject-free part done ahead ([`capture::prepare_take`]), or None.
type Prepared = Option<Box<Ahead>>;

/// A capture's subject-free part, done ahead.
struct Ahead {
    take: anyhow::Result<capture::PreparedTake>,
    /// Wall time it took (counted in the take's time).
    seconds: f64,
}

/// What a worker does next.
enum Step {
    /// Process a take (a capture maybe prepared already).
    Run(usize, Prepared),
    /// Prepare a capture whose subject is not calibrated yet.
    Prepare(usize),
    /// Nothing is left.
    Stop,
}

pub fn run(args: &BatchArgs) -> anyhow::Result<()> {
    let shoot = Shoot::load(&args.shoot)?;
    for warning in &shoot.warnings {
        eprintln!("skelcap: warning: {warning}");
    }
    if args.list {
        for take in &shoot.takes {
            say!("{}", take.name);
        }
        return Ok(());
    }
    let out = args.out_dir.clone().context("--out-dir DIR is required (where the takes' outputs and the summary go)")?;
    let jobs = args.jobs.map_or_else(|| std::thread::available_parallelism().map_or(1, NonZeroUsize::get), NonZeroUsize::get);
    let batch = Batch { shoot: &shoot, out: &out, finished: AtomicUsize::new(0) };
    let start = Instant::now();
    if let Some(name) = &args.take {
        let i = shoot.find(name)?;
        silence_summaries();
        let row = batch.process_with_subject(i);
        batch.tell(&row, None);
        return match row.result.status {
            Status::Ok => Ok(()),
            Status::Failed => anyhow::bail!("take {}: {}", row.result.take, row.result.error.as_deref().unwrap_or("failed")),
        };
    }
    let rows = if args.merge { batch.gather() } else { batch.run_all(jobs) };
    let summary = Summary::new(&args.shoot, rows, start.elapsed().as_secs_f64());
    summary.write(&out)?;
    say!(
        "{} takes: {} ok ({} done before), {} failed; summary in {}",
        summary.takes.len(),
        summary.ok,
        summary.skipped,
        summary.failed,
        out.join("summary.csv").display()
    );
    match summary.takes.iter().find(|r| r.result.status == Status::Failed) {
        None => Ok(()),
        Some(first) => anyhow::bail!(
            "{} of {} takes failed (first: {}: {}); see {}",
            summary.failed,
            summary.takes.len(),
            first.result.take,
            first.result.error.as_deref().unwrap_or("failed"),
            out.join("summary.csv").display()
        ),
    }
}

/// A shoot being processed into an output folder.
struct Batch<'a> {
    shoot: &'a Shoot,
    out: &'a Path,
    /// Takes finished so far in this run (for the progress lines).
    finished: AtomicUsize,
}

/// What to do with a take whose last run failed on the same inputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum OnFailure {
    /// Run it again (the take itself was asked for).
    Retry,
    /// Report the failure again (a capture needs the subject this calibration failed to make).
    Keep,
}

impl Batch<'_> {
    /// Every take on `jobs` workers: the calibrations first, then the captures, each once its
    /// subject is calibrated. A worker that would wait for a calibration prepares the next
    /// captures' subject-free part instead ([`capture::prepare_take`]: the take read and the
    /// skeleton-free baseline), at most [`PREPARED_PER_JOB`] per worker held at once.
    fn run_all(&self, jobs: usize) -> Vec<SummaryRow> {
        let total = self.shoot.takes.len();
        let queue = Mutex::new(Queue { next: 0, rows: vec![None; total], prepared: Vec::new(), preparing: 0 });
        let changed = Condvar::new();
        let lock = || queue.lock().unwrap_or_else(PoisonError::into_inner);
        let calibrated = |q: &Queue, i: usize| q.rows[self.shoot.gym_of(i)].is_some();
        std::thread::scope(|scope| {
            for _ in 0..jobs.clamp(1, total.max(1)) {
                scope.spawn(|| {
                    silence_summaries();
                    loop {
                        let step = {
                            let mut q = lock();
                            loop {
                                if let Some(k) = q.prepared.iter().position(|(i, _)| calibrated(&q, *i)) {
                                    let (i, prepared) = q.prepared.remove(k);
                                    break Step::Run(i, prepared);
                                }
                                if q.next < total {
                                    let i = q.next;
                                    if self.shoot.takes[i].role == Role::Calibrate || calibrated(&q, i) {
                                        q.next += 1;
                                        break Step::Run(i, None);
                                    }
                                    let held = q.preparing + q.prepared.iter().filter(|(_, p)| p.is_some()).count();
                                    if held < PREPARED_PER_JOB * jobs {
                                        q.next += 1;
                                        q.preparing += 1;
                                        break Step::Prepare(i);
                                    }
                                } else if q.prepared.is_empty() && q.preparing == 0 {
                                    break Step::Stop;
                                }
                                q = changed.wait(q).unwrap_or_else(PoisonError::into_inner);
                            }
                        };
                        match step {
                            Step::Stop => break,
                            Step::Prepare(i) => {
                                let prepared = self.prepare(i);
                                let mut q = lock();
                                q.preparing -= 1;
                                q.prepared.push((i, prepared));
                                changed.notify_all();
                            }
                            Step::Run(i, prepared) => {
                                let blocked = match self.shoot.takes[i].role {
                                    Role::Calibrate => None,
                                    Role::Capture => lock().rows[self.shoot.gym_of(i)]
                                        .as_ref()
                                        .filter(|gym| gym.result.status == Status::Failed)
                                        .map(|gym| self.not_calibrated(i, &gym.result)),
                                };
                                let row = self.process(i, OnFailure::Retry, blocked, prepared);
                                self.tell(&row, Some(total));
                                lock().rows[i] = Some(row);
                                changed.notify_all();
                            }
                        }
                    }
                });
            }
        });
        queue.into_inner().unwrap_or_else(PoisonError::into_inner).rows.into_iter().flatten().collect()
    }

    /// The subject-free part of capture `i`, unless the take looks done (then nothing: it will
    /// most likely be skipped).
    fn prepare(&self, i: usize) -> Prepared {
        let out_dir = self.out.join(&self.shoot.takes[i].name);
        let done = TakeResult::read(&out_dir).is_some_and(|r| self.digest(i).is_ok_and(|d| r.is_done(&d, &out_dir)));
        if done {
            return None;
        }
        let start = Instant::now();
        let prepare = || capture::prepare_take(&parse_args("capture", self.capture_argv(i))?);
        let take = match std::panic::catch_unwind(std::panic::AssertUnwindSafe(prepare)) {
            Ok(prepared) => prepared,
            Err(panic) => Err(anyhow::anyhow!("internal error (panic): {}", panic_message(&*panic))),
        };
        Some(Box::new(Ahead { take, seconds: start.elapsed().as_secs_f64() }))
    }

    /// One take, its subject's calibration first when the take is a capture (`--take`).
    fn process_with_subject(&self, i: usize) -> SummaryRow {
        let blocked = match self.shoot.takes[i].role {
            Role::Calibrate => None,
            Role::Capture => {
                let gym = self.process(self.shoot.gym_of(i), OnFailure::Keep, None, None);
                if !gym.skipped {
                    self.tell(&gym, None);
                }
                (gym.result.status == Status::Failed).then(|| self.not_calibrated(i, &gym.result))
            }
        };
        self.process(i, OnFailure::Retry, blocked, None)
    }

    /// The takes' results as they stand (`--merge`): a take without a result for its present
    /// inputs is reported failed.
    fn gather(&self) -> Vec<SummaryRow> {
        (0..self.shoot.takes.len())
            .map(|i| {
                let take = &self.shoot.takes[i];
                let out_dir = self.out.join(&take.name);
                let subject = &self.shoot.subjects[take.subject].name;
                let result = match (self.digest(i), TakeResult::read(&out_dir)) {
                    (Ok(digest), Some(result)) if result.status == Status::Failed || result.is_done(&digest, &out_dir) => result,
                    (Ok(digest), Some(_)) => TakeResult::failed(
                        &take.name,
                        subject,
                        take.role,
                        format!(
                            "{}: of other inputs, another skelcap, or outputs were removed since; run the take again",
                            out_dir.join(RESULT_FILE).display()
                        ),
                        digest,
                        0.0,
                    ),
                    (Ok(digest), None) => TakeResult::failed(
                        &take.name,
                        subject,
                        take.role,
                        format!("{}: no result: the take has not run, or its run was stopped", out_dir.display()),
                        digest,
                        0.0,
                    ),
                    (Err(e), _) => TakeResult::failed(&take.name, subject, take.role, one_line(&e), String::new(), 0.0),
                };
                SummaryRow { result, skipped: true }
            })
            .collect()
    }

    /// Run take `i` unless it is done; record its result. `blocked` fails it at once (its
    /// subject is not calibrated); `prepared` is its subject-free part when done ahead.
    fn process(&self, i: usize, on_failure: OnFailure, blocked: Option<String>, prepared: Prepared) -> SummaryRow {
        let take = &self.shoot.takes[i];
        let subject = &self.shoot.subjects[take.subject].name;
        let out_dir = self.out.join(&take.name);
        let start = Instant::now();
        let ahead_seconds = prepared.as_ref().map_or(0.0, |p| p.seconds);
        let attempt = || -> anyhow::Result<SummaryRow> {
            let _lock = TakeLock::acquire(&self.out.join(LOCKS).join(format!("{}.lock", take.name)))?;
            let digest = self.digest(i)?;
            if blocked.is_none() {
                if let Some(previous) = TakeResult::read(&out_dir) {
                    let keep_failure = on_failure == OnFailure::Keep && previous.status == Status::Failed && previous.is_current(&digest);
                    if keep_failure || previous.is_done(&digest, &out_dir) {
                        return Ok(SummaryRow { result: previous, skipped: true });
                    }
                }
            }
            clear_for_run(&out_dir)?;
            let outcome = match blocked {
                Some(reason) => Err(reason),
                None => match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| self.run_command(i, prepared))) {
                    Ok(Ok(())) => Ok(()),
                    Ok(Err(e)) => Err(one_line(&e)),
                    Err(panic) => Err(format!("internal error (panic): {}", panic_message(&*panic))),
                },
            };
            let seconds = ahead_seconds + start.elapsed().as_secs_f64();
            let result = match outcome {
                Ok(()) => record::succeeded(&take.name, subject, take.role, &out_dir, digest.clone(), seconds)
                    .unwrap_or_else(|e| TakeResult::failed(&take.name, subject, take.role, one_line(&e), digest, seconds)),
                Err(error) => TakeResult::failed(&take.name, subject, take.role, error, digest, seconds),
            };
            result.write(&out_dir)?;
            Ok(SummaryRow { result, skipped: false })
        };
        attempt().unwrap_or_else(|e| SummaryRow {
            result: TakeResult::failed(&take.name, subject, take.role, one_line(&e), String::new(), start.elapsed().as_secs_f64()),
            skipped: false,
        })
    }

    /// The command of take `i`, through the same argument parsing and function as on the
    /// command line (a capture's subject-free part maybe `prepared` already).
    fn run_command(&self, i: usize, prepared: Prepared) -> anyhow::Result<()> {
        let take = &self.shoot.takes[i];
        match take.role {
            Role::Calibrate => {
                let mut argv = vec![
                    self.shoot.take_dir(i).into(),
                    "-o".into(),
                    self.subject_file(i).into(),
                    "--out-dir".into(),
                    self.out.join(&take.name).into(),
                ];
                if let Some(frames) = &self.shoot.subjects[take.subject].gym_frames {
                    argv.extend(["--frames".into(), frames.into()]);
                }
                calibrate::run(&parse_args("calibrate", argv)?)
            }
            Role::Capture => capture::run_prepared(&parse_args("capture", self.capture_argv(i))?, prepared.map(|p| p.take).transpose()?),
        }
    }

    /// The command line of capture `i`.
    fn capture_argv(&self, i: usize) -> Vec<OsString> {
        let out_dir = self.out.join(&self.shoot.takes[i].name);
        vec![self.shoot.take_dir(i).into(), "--subject".into(), self.subject_file(i).into(), "--out-dir".into(), out_dir.into()]
    }

    /// The subject file take `i` writes (a calibration) or reads (a capture).
    fn subject_file(&self, i: usize) -> PathBuf {
        self.out.join(&self.shoot.takes[self.shoot.gym_of(i)].name).join("subject.json")
    }

    /// The digest of what take `i`'s run depends on ([`inputs_digest`]).
    fn digest(&self, i: usize) -> anyhow::Result<String> {
        let take = &self.shoot.takes[i];
        let (frames, subject) = match take.role {
            Role::Calibrate => (self.shoot.subjects[take.subject].gym_frames.as_deref(), None),
            Role::Capture => (None, Some(self.subject_file(i)).filter(|s| s.is_file())),
        };
        inputs_digest(&self.shoot.take_dir(i), take.role, frames, subject.as_deref())
    }

    /// Why capture `i` cannot run: its subject's calibration `gym` failed.
    fn not_calibrated(&self, i: usize, gym: &TakeResult) -> String {
        format!(
            "subject `{}` is not calibrated: its gym take `{}` failed: {}",
            self.shoot.subjects[self.shoot.takes[i].subject].name,
            gym.take,
            gym.error.as_deref().unwrap_or("failed")
        )
    }

    /// One line on stderr for a finished take (`total`: count it among them).
    fn tell(&self, row: &SummaryRow, total: Option<usize>) {
        let r = &row.result;
        let count = total.map(|t| format!("[{}/{t}] ", self.finished.fetch_add(1, Ordering::Relaxed) + 1)).unwrap_or_default();
        let command = match r.command {
            Role::Calibrate => "calibrate",
            Role::Capture => "capture",
        };
        let what = match (r.status, row.skipped) {
            (Status::Failed, _) => format!("FAILED: {}", r.error.as_deref().unwrap_or("")),
            (Status::Ok, skipped) => format!(
                "{}{} frames, {:.2}% observed, {} decisions to review, {:.1} s",
                if skipped { "done before, skipped: " } else { "" },
                r.frames,
                r.observed_percent,
                r.decisions,
                r.seconds
            ),
        };
        eprintln!("skelcap batch: {count}{} ({command}, subject {}): {what}", r.take, r.subject);
    }
}

/// Parse `argv` as the arguments of the command `name` (`A` is its clap argument struct), so a
/// batch take runs exactly what the command line would.
fn parse_args<A: clap::Args + clap::FromArgMatches>(name: &'static str, argv: Vec<OsString>) -> anyhow::Result<A> {
    let matches = A::augment_args(clap::Command::new(name).no_binary_name(true)).try_get_matches_from(argv)?;
    Ok(A::from_arg_matches(&matches)?)
}

/// Before a take runs: its old result goes (a run stopped half-way must not look done), and so do
/// the staging folders and temporary files of runs that were killed.
fn clear_for_run(out_dir: &Path) -> anyhow::Result<()> {
    let Ok(entries) = std::fs::read_dir(out_dir) else { return Ok(()) };
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        let path = entry.path();
        if name.starts_with(".skelcap-staging-") {
            std::fs::remove_dir_all(&path).with_context(|| format!("{}: cannot remove", path.display()))?;
        } else if name == RESULT_FILE || (name.starts_with('.') && name.contains(".tmp-")) {
            std::fs::remove_file(&path).with_context(|| format!("{}: cannot remove", path.display()))?;
        }
    }
    Ok(())
}

/// The text a panic was raised with.
fn panic_message(panic: &(dyn std::any::Any + Send)) -> String {
    panic.downcast_ref::<&str>().map(|s| s.to_string()).or_else(|| panic.downcast_ref::<String>().cloned()).unwrap_or_default()
}

/// An exclusive advisory lock on a file (released when dropped, or when the process dies, so a
/// killed job leaves no stale lock; std's `File::lock`: `flock` on Unix, `LockFileEx` on Windows).
struct TakeLock {
    _file: std::fs::File,
}

impl TakeLock {
    fn acquire(path: &Path) -> anyhow::Result<Self> {
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).with_context(|| format!("{}: cannot create", parent.display()))?;
        }
        let file = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(path)
            .with_context(|| format!("{}: cannot open the lock file", path.display()))?;
        file.lock().with_context(|| format!("{}: cannot lock", path.display()))?;
        Ok(Self { _file: file })
    }
}
