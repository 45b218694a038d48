//! What `skelcap batch` keeps of each take: its result file (`OUT/TAKE/batch.json`, the take's
//! done-marker, written last) and the shoot's summary (`OUT/summary.json`, `OUT/summary.csv`).
//!
//! In: a take's report.json after its command ran, the digest of its inputs. Out: a
//! [`TakeResult`] per take, and the summary rows of every take. A take is done when its result
//! says `ok` for the same inputs and skelcap version and every output it listed is still there;
//! anything else (no result, a failure, changed inputs, a newer skelcap, an output deleted) runs
//! it again. The input digest is FNV-1a (64 bits) over every file of the take folder (name, size,
//! bytes, in name order; hidden files left out), the command, its `--frames` and, for a capture,
//! the subject file, so a recalibrated subject captures its takes again.

use std::io::Read;
use std::path::{Path, PathBuf};

use anyhow::Context;

use skelcap_engine::io::output_dir::write_atomically;

use super::shoot::Role;

/// The name of a take's result file in its output folder.
pub const RESULT_FILE: &str = "batch.json";

/// How a take's last run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    Ok,
    Failed,
}

/// A take's result: what its command produced, or why it failed.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TakeResult {
    /// The take folder's name.
    pub take: String,
    pub subject: String,
    pub command: Role,
    pub status: Status,
    /// The failure, on one line.
    pub error: Option<String>,
    /// Frames processed (report.json `frames`).
    pub frames: usize,
    /// Labelled markers (report.json `markers`).
    pub markers: usize,
    /// Marker-frames placed from observations rather than predicted, percent (report.json
    /// `identified_percent_overall`).
    pub observed_percent: f64,
    /// Decisions listed for review (report.json `decisions`).
    pub decisions: usize,
    /// Wall time of the take's run, reading and writing included, seconds.
    pub seconds: f64,
    /// [`inputs_digest`] of the run.
    pub inputs_digest: String,
    pub skelcap_version: String,
    /// The files the run left in the take's output folder.
    pub outputs: Vec<String>,
}

impl TakeResult {
    /// A failed run of `take`.
    pub fn failed(take: &str, subject: &str, command: Role, error: String, inputs_digest: String, seconds: f64) -> Self {
        Self {
            take: take.to_string(),
            subject: subject.to_string(),
            command,
            status: Status::Failed,
            error: Some(error),
            frames: 0,
            markers: 0,
            observed_percent: 0.0,
            decisions: 0,
            seconds,
            inputs_digest,
            skelcap_version: version().to_string(),
            outputs: Vec::new(),
        }
    }

    /// Read the result file in `out_dir`, if there is one that parses.
    pub fn read(out_dir: &Path) -> Option<Self> {
        let text = std::fs::read_to_string(out_dir.join(RESULT_FILE)).ok()?;
        serde_json::from_str(&text).ok()
    }

    /// Whether this result is of a run on the inputs `digest` by this skelcap.
    pub fn is_current(&self, digest: &str) -> bool {
        self.inputs_digest == digest && self.skelcap_version == version()
    }

    /// Whether the take is done: a current, successful run whose outputs are all still in
    /// `out_dir`.
    pub fn is_done(&self, digest: &str, out_dir: &Path) -> bool {
        self.status == Status::Ok && self.is_current(digest) && self.outputs.iter().all(|f| out_dir.join(f).is_file())
    }

    /// Write the result file into `out_dir`, atomically.
    pub fn write(&self, out_dir: &Path) -> anyhow::Result<()> {
        write_atomically(&out_dir.join(RESULT_FILE), serde_json::to_string_pretty(self)?.as_bytes())?;
        Ok(())
    }
}

/// The skelcap version that results are compared with.
pub fn version() -> &'static str {
    env!("CARGO_PKG_VERSION")
}

/// What a result takes from the take's report.json.
#[derive(serde::Deserialize)]
struct ReportFigures {
    frames: usize,
    markers: usize,
    identified_percent_overall: f64,
    decisions: Vec<serde::de::IgnoredAny>,
}

/// A successful run's result, from the report.json and the files in `out_dir`.
pub fn succeeded(
    take: &str,
    subject: &str,
    command: Role,
    out_dir: &Path,
    inputs_digest: String,
    seconds: f64,
) -> anyhow::Result<TakeResult> {
    let path = out_dir.join("report.json");
    let text = std::fs::read_to_string(&path).with_context(|| format!("{}: cannot read", path.display()))?;
    let figures: ReportFigures = serde_json::from_str(&text).with_context(|| path.display().to_string())?;
    let mut outputs = Vec::new();
    for entry in std::fs::read_dir(out_dir).with_context(|| format!("{}: cannot read", out_dir.display()))? {
        let entry = entry.with_context(|| format!("{}: cannot read", out_dir.display()))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if entry.path().is_file() && !name.starts_with('.') && name != RESULT_FILE {
            outputs.push(name);
        }
    }
    outputs.sort();
    Ok(TakeResult {
        take: take.to_string(),
        subject: subject.to_string(),
        command,
        status: Status::Ok,
        error: None,
        frames: figures.frames,
        markers: figures.markers,
        observed_percent: figures.identified_percent_overall,
        decisions: figures.decisions.len(),
        seconds,
        inputs_digest,
        skelcap_version: version().to_string(),
        outputs,
    })
}

/// FNV-1a, 64 bits: a stable digest (the same on every platform and Rust release).
struct Fnv1a(u64);

impl Fnv1a {
    fn new() -> Self {
        Self(0xcbf2_9ce4_8422_2325)
    }
    fn update(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    /// A length-prefixed field, so that the boundaries between fields count.
    fn field(&mut self, bytes: &[u8]) {
        self.update(&(bytes.len() as u64).to_le_bytes());
        self.update(bytes);
    }
}

/// The digest of what a take's run depends on: every file of the take folder `take_dir` (not
/// hidden, recursively, in name order), the command, its `--frames`, and the subject file.
pub fn inputs_digest(take_dir: &Path, command: Role, frames: Option<&str>, subject: Option<&Path>) -> anyhow::Result<String> {
    let mut files = Vec::new();
    list_files(take_dir, take_dir, &mut files)?;
    files.sort();
    let mut hash = Fnv1a::new();
    hash.field(format!("{command:?}").as_bytes());
    hash.field(frames.unwrap_or("").as_bytes());
    let mut buffer = vec![0u8; 1 << 16];
    let mut add_file = |hash: &mut Fnv1a, name: &str, path: &Path| -> anyhow::Result<()> {
        let mut file = std::fs::File::open(path).with_context(|| format!("{}: cannot read", path.display()))?;
        hash.field(name.as_bytes());
        let length = file.metadata().with_context(|| format!("{}: cannot read", path.display()))?.len();
        hash.update(&length.to_le_bytes());
        loop {
            let n = file.read(&mut buffer).with_context(|| format!("{}: cannot read", path.display()))?;
            if n == 0 {
                return Ok(());
            }
            hash.update(&buffer[..n]);
        }
    };
    for (name, path) in &files {
        add_file(&mut hash, name, path)?;
    }
    if let Some(subject) = subject {
        add_file(&mut hash, "<subject>", subject)?;
    }
    Ok(format!("{:016x}", hash.0))
}

/// The files under `dir` as (path relative to `root` with `/`, path); hidden entries and
/// symlinked folders left out.
fn list_files(root: &Path, dir: &Path, out: &mut Vec<(String, PathBuf)>) -> anyhow::Result<()> {
    for entry in std::fs::read_dir(dir).with_context(|| format!("{}: cannot read", dir.display()))? {
        let entry = entry.with_context(|| format!("{}: cannot read", dir.display()))?;
        let path = entry.path();
        if entry.file_name().to_string_lossy().starts_with('.') {
            continue;
        }
        let kind = entry.file_type().with_context(|| format!("{}: cannot read", path.display()))?;
        if kind.is_dir() {
            list_files(root, &path, out)?;
        } else if kind.is_file() || (kind.is_symlink() && path.is_file()) {
            let relative = path.strip_prefix(root).unwrap_or(&path);
            let name = relative.iter().map(|c| c.to_string_lossy()).collect::<Vec<_>>().join("/");
            out.push((name, path));
        }
    }
    Ok(())
}

/// One row of the summary: a take's result, and whether this run found it done and left it.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SummaryRow {
    #[serde(flatten)]
    pub result: TakeResult,
    /// The take was done before this run and was not run again.
    pub skipped: bool,
}

/// `summary.json`: every take of the shoot, in `--list` order, and the counts.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Summary {
    pub skelcap_version: String,
    pub shoot: PathBuf,
    pub ok: usize,
    pub failed: usize,
    pub skipped: usize,
    /// Wall time of this run, seconds.
    pub seconds: f64,
    pub takes: Vec<SummaryRow>,
}

impl Summary {
    pub fn new(shoot: &Path, takes: Vec<SummaryRow>, seconds: f64) -> Self {
        let count = |status| takes.iter().filter(|r| r.result.status == status).count();
        Self {
            skelcap_version: version().to_string(),
            shoot: shoot.to_path_buf(),
            ok: count(Status::Ok),
            failed: count(Status::Failed),
            skipped: takes.iter().filter(|r| r.skipped).count(),
            seconds,
            takes,
        }
    }

    /// The summary as CSV, one row per take (errors quoted).
    pub fn to_csv(&self) -> String {
        let mut csv = String::from("take,subject,command,status,skipped,frames,markers,observed_percent,decisions,seconds,error\n");
        for row in &self.takes {
            let r = &row.result;
            csv += &format!(
                "{},{},{},{},{},{},{},{:.2},{},{:.2},{}\n",
                quoted(&r.take),
                quoted(&r.subject),
                match r.command {
                    Role::Calibrate => "calibrate",
                    Role::Capture => "capture",
                },
                match r.status {
                    Status::Ok => "ok",
                    Status::Failed => "failed",
                },
                row.skipped,
                r.frames,
                r.markers,
                r.observed_percent,
                r.decisions,
                r.seconds,
                quoted(r.error.as_deref().unwrap_or(""))
            );
        }
        csv
    }

    /// Write `summary.json` and `summary.csv` into `out_dir`, each atomically.
    pub fn write(&self, out_dir: &Path) -> anyhow::Result<()> {
        write_atomically(&out_dir.join("summary.json"), serde_json::to_string_pretty(self)?.as_bytes())?;
        write_atomically(&out_dir.join("summary.csv"), self.to_csv().as_bytes())?;
        Ok(())
    }
}

/// A CSV field, quoted when it holds a comma, a quote or a line break.
fn quoted(field: &str) -> String {
    if field.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", field.replace('"', "\"\""))
    } else {
        field.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_digest_follows_every_input_and_nothing_else() {
        let dir = tempfile::tempdir().unwrap();
        let take = dir.path().join("take");
        std::fs::create_dir_all(take.join("sub")).unwrap();
        std::fs::write(take.join("take.toml"), "name = \"t\"\n").unwrap();
        std::fs::write(take.join("sub/centroids.csv"), "frame,camera,x,y\n").unwrap();
        std::fs::write(dir.path().join("subject.json"), "{}").unwrap();
        let digest = |frames: Option<&str>| inputs_digest(&take, Role::Capture, frames, Some(&dir.path().join("subject.json"))).unwrap();
        let first = digest(None);
        assert_eq!(first.len(), 16);
        assert_eq!(digest(None), first);
        // Hidden files (a GUI's lock, a staging folder) are not inputs.
        std::fs::write(take.join(".hidden"), "x").unwrap();
        assert_eq!(digest(None), first);
        assert_ne!(digest(Some("0..10")), first);
        assert_ne!(inputs_digest(&take, Role::Calibrate, None, Some(&dir.path().join("subject.json"))).unwrap(), first);
        std::fs::write(take.join("sub/centroids.csv"), "frame,camera,x,y\n0,0,1,2\n").unwrap();
        let changed = digest(None);
        assert_ne!(changed, first);
        std::fs::write(dir.path().join("subject.json"), "{ }").unwrap();
        assert_ne!(digest(None), changed);
    }

    #[test]
    fn the_csv_quotes_errors() {
        let row = SummaryRow {
            result: TakeResult::failed("t", "s", Role::Capture, "x.csv:3: field `x`: \"1,5\" is not a number".into(), "0".into(), 0.5),
            skipped: false,
        };
        let csv = Summary::new(Path::new("shoot"), vec![row], 1.0).to_csv();
        assert_eq!(
            csv.lines().nth(1).unwrap(),
            "t,s,capture,failed,false,0,0,0.00,0,0.50,\"x.csv:3: field `x`: \"\"1,5\"\" is not a number\""
        );
    }
}
