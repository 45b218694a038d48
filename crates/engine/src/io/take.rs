//! Take folders (`../shared/spec/take-format.md`): the manifest `take.toml` and loading a whole take.
//!
//! In: a take folder (`take.toml`, `calibration.toml`, `centroids.csv`, optional `labels.csv`).
//! Out: a [`Take`] whose lengths are all in millimetres (a take in metres is scaled on load and
//! scaled back on output, so every tolerance in the engine has one unit), plus warnings for unknown
//! manifest keys. Every malformed input is a [`TakeError`] naming the file, the line or field, and
//! the problem.

use std::path::{Path, PathBuf};

use crate::geometry::camera::Camera;
use crate::io::calibration_file;
use crate::io::centroid_stream::{CentroidFile, CentroidFrames};
use crate::io::centroids::Centroids;
use crate::io::confine;
use crate::io::error::{read_text, toml_line, TakeError};
use crate::io::labels::Label;

/// The unit of a take's lengths (calibration translations, labels and outputs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Units {
    #[serde(rename = "mm")]
    Millimetres,
    #[serde(rename = "m")]
    Metres,
}

impl Units {
    /// Millimetres per unit.
    pub fn mm_per_unit(self) -> f64 {
        match self {
            Units::Millimetres => 1.0,
            Units::Metres => 1000.0,
        }
    }
    pub fn as_str(self) -> &'static str {
        match self {
            Units::Millimetres => "mm",
            Units::Metres => "m",
        }
    }
}

/// The contents of `take.toml`.
#[derive(Debug, Clone, PartialEq)]
pub struct TakeManifest {
    pub name: String,
    /// Frames per second.
    pub frame_rate: f64,
    pub units: Units,
    /// Markers worn by the performer (the marker inventory needs it).
    pub marker_count: usize,
    pub calibration: String,
    pub centroids: String,
    pub labels: Option<String>,
}

const MANIFEST_KEYS: [&str; 7] = ["name", "frame_rate", "units", "marker_count", "calibration", "centroids", "labels"];

impl TakeManifest {
    /// Parse `take.toml`. Returns the manifest and one warning per unknown key.
    pub fn parse(path: &Path, text: &str) -> Result<(Self, Vec<String>), TakeError> {
        let table: toml::Table =
            text.parse().map_err(|e: toml::de::Error| TakeError::syntax(path, toml_line(text, &e), e.message().to_string()))?;
        let mut warnings = Vec::new();
        for key in table.keys() {
            if !MANIFEST_KEYS.contains(&key.as_str()) {
                warnings.push(format!("{}: unknown key `{key}` ignored", path.display()));
            }
        }
        let get_str = |key: &str, default: Option<&str>| -> Result<String, TakeError> {
            match table.get(key) {
                Some(toml::Value::String(s)) if !s.is_empty() => Ok(s.clone()),
                Some(_) => Err(TakeError::field(path, None, key, "must be a non-empty string")),
                None => default.map(str::to_string).ok_or_else(|| TakeError::field(path, None, key, "missing")),
            }
        };
        let name = get_str("name", None)?;
        let frame_rate = match table.get("frame_rate") {
            Some(toml::Value::Float(v)) => *v,
            Some(toml::Value::Integer(v)) => *v as f64,
            Some(_) => return Err(TakeError::field(path, None, "frame_rate", "must be a number")),
            None => return Err(TakeError::field(path, None, "frame_rate", "missing")),
        };
        if !(frame_rate.is_finite() && frame_rate > 0.0) {
            return Err(TakeError::field(path, None, "frame_rate", format!("must be a positive number of Hz, got {frame_rate}")));
        }
        let units = match get_str("units", Some("mm"))?.as_str() {
            "mm" => Units::Millimetres,
            "m" => Units::Metres,
            other => return Err(TakeError::field(path, None, "units", format!("must be \"mm\" or \"m\", got \"{other}\""))),
        };
        let marker_count = match table.get("marker_count") {
            Some(toml::Value::Integer(v)) if *v > 0 => *v as usize,
            Some(_) => return Err(TakeError::field(path, None, "marker_count", "must be a positive integer")),
            None => return Err(TakeError::field(path, None, "marker_count", "missing")),
        };
        // A take's files stay inside its folder: what the text shows is refused here, a symlink
        // on load ([`take_file`]).
        let get_file = |key: &str, default: Option<&str>| -> Result<String, TakeError> {
            let name = get_str(key, default)?;
            confine::check_name(Path::new(&name)).map_err(|e| TakeError::field(path, None, key, e.to_string()))?;
            Ok(name)
        };
        let labels = match table.get("labels") {
            None => None,
            Some(_) => Some(get_file("labels", None)?),
        };
        Ok((
            Self {
                name,
                frame_rate,
                units,
                marker_count,
                calibration: get_file("calibration", Some("calibration.toml"))?,
                centroids: get_file("centroids", Some("centroids.csv"))?,
                labels,
            },
            warnings,
        ))
    }

    /// The manifest as TOML text.
    pub fn to_toml(&self) -> String {
        let mut s = String::new();
        s += &format!("name = {}\n", toml::Value::String(self.name.clone()));
        s += &format!("frame_rate = {:?}\n", self.frame_rate);
        s += &format!("units = \"{}\"\n", self.units.as_str());
        s += &format!("marker_count = {}\n", self.marker_count);
        s += &format!("calibration = {}\n", toml::Value::String(self.calibration.clone()));
        s += &format!("centroids = {}\n", toml::Value::String(self.centroids.clone()));
        if let Some(labels) = &self.labels {
            s += &format!("labels = {}\n", toml::Value::String(labels.clone()));
        }
        s
    }
}

/// The path of the file that `take.toml`'s `field` names `name`, refused unless it stays inside the
/// take folder `dir` ([`confine::resolve`]: relative, no `..` out, no symlink out). The error names
/// `take.toml`, the field and the problem, on one line. Whatever the application writes into a
/// take under a name from `take.toml` goes through here too.
pub fn take_file(dir: &Path, field: &str, name: &str) -> Result<PathBuf, TakeError> {
    confine::resolve(dir, Path::new(name)).map_err(|e| TakeError::field(&dir.join("take.toml"), None, field, e.to_string()))
}

/// A loaded take. All lengths in millimetres.
#[derive(Debug, Clone)]
pub struct Take {
    pub dir: PathBuf,
    pub manifest: TakeManifest,
    pub cameras: Vec<Camera>,
    pub centroids: Centroids,
    /// First-frame labels (positions in mm), empty when the take has none.
    pub labels: Vec<Label>,
    /// Non-fatal remarks (unknown keys and the like), to be shown to the user.
    pub warnings: Vec<String>,
}

/// What a take folder holds, with its centroids in the form `C` (all in memory for a [`Take`], a
/// checked file to be read frame by frame for a [`StreamedTake`]).
struct TakeParts<C> {
    manifest: TakeManifest,
    cameras: Vec<Camera>,
    centroids: C,
    labels: Vec<Label>,
    warnings: Vec<String>,
}

/// Load and validate a take folder, its centroids by `read_centroids(path, camera_count)`.
fn load_parts<C>(dir: &Path, read_centroids: impl FnOnce(&Path, usize) -> Result<C, TakeError>) -> Result<TakeParts<C>, TakeError> {
    let manifest_path = dir.join("take.toml");
    let text = read_text(&manifest_path)?;
    let (manifest, mut warnings) = TakeManifest::parse(&manifest_path, &text)?;
    let mm = manifest.units.mm_per_unit();
    // Every named file is resolved before anything is read, so a take that escapes its folder
    // is refused without opening a file outside it.
    let calibration_path = take_file(dir, "calibration", &manifest.calibration)?;
    let centroids_path = take_file(dir, "centroids", &manifest.centroids)?;
    let labels_path = manifest.labels.as_deref().map(|name| take_file(dir, "labels", name)).transpose()?;
    let (cameras, calibration_warnings) = calibration_file::read(&calibration_path, mm)?;
    warnings.extend(calibration_warnings);
    let centroids = read_centroids(&centroids_path, cameras.len())?;
    let labels = match labels_path {
        Some(path) => {
            if path.exists() {
                crate::io::labels::read_csv(&path, mm)?
            } else {
                warnings.push(format!("{}: labels file named in take.toml does not exist; take is unlabeled", path.display()));
                Vec::new()
            }
        }
        None => Vec::new(),
    };
    Ok(TakeParts { manifest, cameras, centroids, labels, warnings })
}

impl Take {
    /// Load and validate a take folder.
    pub fn load(dir: &Path) -> Result<Self, TakeError> {
        let TakeParts { manifest, cameras, centroids, labels, warnings } = load_parts(dir, Centroids::read_csv)?;
        Ok(Self { dir: dir.to_path_buf(), manifest, cameras, centroids, labels, warnings })
    }

    /// Frame count of the take (from the centroids).
    pub fn frame_count(&self) -> usize {
        self.centroids.frame_count()
    }
}

/// A take opened to be read frame by frame: what [`Take::load`] reads, but the centroids checked
/// and counted ([`CentroidFile::scan`]: a bad row is refused here, before any work) and read a
/// frame at a time when a run asks for them ([`StreamedTake::frames`]). All lengths in
/// millimetres.
#[derive(Debug, Clone)]
pub struct StreamedTake {
    pub dir: PathBuf,
    pub manifest: TakeManifest,
    pub cameras: Vec<Camera>,
    pub centroids: CentroidFile,
    /// First-frame labels (positions in mm), empty when the take has none.
    pub labels: Vec<Label>,
    /// Non-fatal remarks (unknown keys and the like), to be shown to the user.
    pub warnings: Vec<String>,
}

impl StreamedTake {
    /// Open and validate a take folder (the same checks, in the same order, as [`Take::load`]).
    pub fn open(dir: &Path) -> Result<Self, TakeError> {
        let TakeParts { manifest, cameras, centroids, labels, warnings } = load_parts(dir, CentroidFile::scan)?;
        Ok(Self { dir: dir.to_path_buf(), manifest, cameras, centroids, labels, warnings })
    }

    /// Frame count of the take (from the centroids).
    pub fn frame_count(&self) -> usize {
        self.centroids.frame_count()
    }

    /// The take's raw (distorted) centroids of `range`, one frame at a time.
    pub fn frames(&self, range: FrameRange) -> Result<CentroidFrames, TakeError> {
        self.centroids.frames(range.start..range.end)
    }
}

/// Errors of a frame range `--frames A..B`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameRangeError {
    #[error("--frames: expected A..B, got `{text}`")]
    NotARange { text: String },
    #[error("--frames: `{text}` is not a frame number")]
    NotAFrameNumber { text: String },
    #[error("--frames: empty range {start}..{end}")]
    Empty { start: usize, end: usize },
    #[error("--frames: {start}..{end} is outside the take's {frame_count} frames")]
    OutsideTake { start: usize, end: usize, frame_count: usize },
}

/// A frame range `A..B` (A inclusive, B exclusive) from the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameRange {
    pub start: usize,
    pub end: usize,
}

impl FrameRange {
    /// Parse `A..B`; `B` may be omitted (to the end), checked later against the take.
    pub fn parse(text: &str) -> Result<(usize, Option<usize>), FrameRangeError> {
        let (a, b) = text.split_once("..").ok_or_else(|| FrameRangeError::NotARange { text: text.to_string() })?;
        let start = a.trim().parse::<usize>().map_err(|_| FrameRangeError::NotAFrameNumber { text: a.to_string() })?;
        let end = if b.trim().is_empty() {
            None
        } else {
            Some(b.trim().parse::<usize>().map_err(|_| FrameRangeError::NotAFrameNumber { text: b.to_string() })?)
        };
        if let Some(end) = end {
            if end <= start {
                return Err(FrameRangeError::Empty { start, end });
            }
        }
        Ok((start, end))
    }

    /// Resolve a parsed range against a take's frame count.
    pub fn resolve(parsed: Option<(usize, Option<usize>)>, frame_count: usize) -> Result<Self, FrameRangeError> {
        let (start, end) = parsed.unwrap_or((0, None));
        let end = end.unwrap_or(frame_count);
        if start >= frame_count || end > frame_count {
            return Err(FrameRangeError::OutsideTake { start, end, frame_count });
        }
        Ok(Self { start, end })
    }

    pub fn len(&self) -> usize {
        self.end - self.start
    }
    pub fn is_empty(&self) -> bool {
        self.end == self.start
    }
}

/// A take's 2-D input over a range of frames: what skeleton-free tracking, gym tracking and
/// skeleton-based capture run on. Lengths are in millimetres, as in a loaded [`Take`].
#[derive(Debug, Clone, Copy)]
pub struct TakeFrames<'a> {
    pub cameras: &'a [Camera],
    pub centroids: &'a Centroids,
    /// The first-frame labels: they name the markers at `range.start`.
    pub labels: &'a [Label],
    /// The frames to process.
    pub range: FrameRange,
    /// Frames per second.
    pub frame_rate: f64,
}

/// A take's 2-D input arriving one frame at a time: what the streamed runs
/// ([`crate::tracking::track_stream`], [`crate::capture::capture_stream`]) take. Lengths in
/// millimetres.
pub struct PushedFrames<'a, I> {
    pub cameras: &'a [Camera],
    /// The first-frame labels: they name the markers at the first frame `frames` yields.
    pub labels: &'a [Label],
    /// (take frame, that frame's raw centroids as the only frame, 0, of a store), in order, from
    /// the labeled frame on.
    pub frames: I,
    /// How many frames `frames` yields (for progress).
    pub frame_count: usize,
}

/// 3-D input over a range of frames: the anonymous points of each frame (a C3D of reconstructed
/// markers, gaps simply absent), in millimetres.
#[derive(Clone, Copy)]
pub struct PointFrames<'a> {
    /// `points(frame)`: that frame's points.
    pub points: &'a dyn Fn(usize) -> Vec<glam::DVec3>,
    /// The first-frame labels: they name the points at `range.start`.
    pub labels: &'a [Label],
    pub range: FrameRange,
    /// Frames per second.
    pub frame_rate: f64,
}

impl Take {
    /// The take's input over `range`, labelled by `labels` (the take's own, or a user's).
    pub fn frames<'a>(&'a self, labels: &'a [Label], range: FrameRange) -> TakeFrames<'a> {
        TakeFrames { cameras: &self.cameras, centroids: &self.centroids, labels, range, frame_rate: self.manifest.frame_rate }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn manifest_round_trip_and_unknown_keys_warn() {
        let text = "name = \"k\"\nframe_rate = 120.0\nunits = \"m\"\nmarker_count = 41\nlabels = \"labels.csv\"\ncolour = 3\n";
        let (m, warnings) = TakeManifest::parse(Path::new("take.toml"), text).unwrap();
        assert_eq!(m.units, Units::Metres);
        assert_eq!(m.calibration, "calibration.toml");
        assert_eq!(warnings.len(), 1);
        let (again, _) = TakeManifest::parse(Path::new("take.toml"), &m.to_toml()).unwrap();
        assert_eq!(again, m);
    }

    #[test]
    fn manifest_errors_name_the_field() {
        let e = TakeManifest::parse(Path::new("t/take.toml"), "name = \"k\"\nframe_rate = -1\nmarker_count = 4\n").unwrap_err();
        assert_eq!(e.to_string(), "t/take.toml: field `frame_rate`: must be a positive number of Hz, got -1");
        let e = TakeManifest::parse(Path::new("take.toml"), "name = \"k\"\nframe_rate = 1\n").unwrap_err();
        assert!(e.to_string().contains("marker_count"), "{e}");
        let e = TakeManifest::parse(Path::new("take.toml"), "name = \"k\"\nframe_rate = [1\n").unwrap_err();
        assert!(e.to_string().starts_with("take.toml:2:"), "{e}");
    }

    #[test]
    fn manifest_file_names_stay_inside_the_take() {
        let base = "name = \"k\"\nframe_rate = 120.0\nmarker_count = 4\n";
        let (m, _) = TakeManifest::parse(Path::new("t/take.toml"), &format!("{base}centroids = \"data/centroids.csv\"\n")).unwrap();
        assert_eq!(m.centroids, "data/centroids.csv");
        let e = TakeManifest::parse(Path::new("t/take.toml"), &format!("{base}calibration = \"/etc/hostname\"\n")).unwrap_err();
        assert_eq!(
            e.to_string(),
            "t/take.toml: field `calibration`: \"/etc/hostname\" is an absolute path; a take's files stay inside its folder"
        );
        let e = TakeManifest::parse(Path::new("t/take.toml"), &format!("{base}labels = \"../outside.csv\"\n")).unwrap_err();
        assert_eq!(e.to_string(), "t/take.toml: field `labels`: \"../outside.csv\" leaves the take folder (`..`)");
        let e = TakeManifest::parse(Path::new("t/take.toml"), &format!("{base}centroids = \"data/../../c.csv\"\n")).unwrap_err();
        assert!(e.to_string().starts_with("t/take.toml: field `centroids`: "), "{e}");
    }

    #[test]
    fn a_missing_labels_file_is_a_warning_only_when_its_name_stays_inside() {
        let root = tempfile::tempdir().unwrap();
        let take = root.path().join("take");
        std::fs::create_dir_all(&take).unwrap();
        let calibration =
            "[cam_0]\nsize = [100, 100]\nprojection = [[100.0, 0.0, 50.0, 0.0], [0.0, 100.0, 50.0, 0.0], [0.0, 0.0, 1.0, 1000.0]]\n";
        std::fs::write(take.join("calibration.toml"), calibration).unwrap();
        std::fs::write(take.join("centroids.csv"), "frame,camera,x,y\n0,0,50.0,50.0\n").unwrap();
        let load = |labels: &str| {
            std::fs::write(take.join("take.toml"), format!("name = \"k\"\nframe_rate = 100\nmarker_count = 1\nlabels = '{labels}'\n"))
                .unwrap();
            Take::load(&take)
        };
        let loaded = load("missing.csv").unwrap();
        assert!(loaded.labels.is_empty() && loaded.warnings.len() == 1, "{:?}", loaded.warnings);
        assert!(loaded.warnings[0].ends_with("missing.csv: labels file named in take.toml does not exist; take is unlabeled"));
        let e = load("../missing.csv").unwrap_err().to_string();
        assert!(e.ends_with("take.toml: field `labels`: \"../missing.csv\" leaves the take folder (`..`)"), "{e}");
        #[cfg(unix)]
        {
            std::os::unix::fs::symlink(root.path().join("missing.csv"), take.join("dangling.csv")).unwrap();
            let e = load("dangling.csv").unwrap_err().to_string();
            assert!(
                e.contains("take.toml: field `labels`: \"dangling.csv\" resolves to ")
                    && e.ends_with("outside the take folder (a symlink)"),
                "{e}"
            );
        }
    }

    #[test]
    fn frame_ranges() {
        assert_eq!(FrameRange::parse("10..20"), Ok((10, Some(20))));
        assert_eq!(FrameRange::parse("10.."), Ok((10, None)));
        assert_eq!(FrameRange::parse("20..10"), Err(FrameRangeError::Empty { start: 20, end: 10 }));
        assert_eq!(FrameRange::parse("x..10").unwrap_err().to_string(), "--frames: `x` is not a frame number");
        assert_eq!(FrameRange::parse("10").unwrap_err().to_string(), "--frames: expected A..B, got `10`");
        assert_eq!(FrameRange::resolve(Some((10, None)), 50), Ok(FrameRange { start: 10, end: 50 }));
        let outside = FrameRange::resolve(Some((10, Some(60))), 50).unwrap_err();
        assert_eq!(outside, FrameRangeError::OutsideTake { start: 10, end: 60, frame_count: 50 });
        assert_eq!(outside.to_string(), "--frames: 10..60 is outside the take's 50 frames");
    }
}
