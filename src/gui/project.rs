//! The user's decisions on a take, their undo history, and the project file.
//!
//! The reconstruction is a pure function of the take and these decisions (first-frame labels,
//! accepted or rejected binocular matches, and the edits on frame ranges of
//! [`skelcap_engine::edit`]: unlabel, relabel, swap, delete, gap fill), so a re-run keeps them and undo/redo works on them;
//! a run that replaces a result keeps the result it replaced as an undo step too. The project file is versioned JSON written atomically; an autosave goes to a recovery
//! file beside it.

use std::path::{Path, PathBuf};

use glam::DVec3;

use crate::gui::viewport::eye::Eye;
use skelcap_engine::edit::Edit;
use skelcap_engine::io::labels::Label;
use skelcap_engine::io::output_dir::write_atomically;
use skelcap_engine::tracking::DecisionKind;

/// Version of the project file format; bumped on incompatible changes.
pub const PROJECT_FORMAT_VERSION: u32 = 1;

/// One first-frame label the user gave.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LabelDecision {
    pub marker: String,
    pub joint: String,
    /// Position of the labelled point, mm.
    pub position: [f64; 3],
}

impl LabelDecision {
    pub fn to_label(&self) -> Label {
        Label { marker: self.marker.clone(), joint: self.joint.clone(), position: DVec3::from_array(self.position) }
    }
}

/// The user's answer to a binocular match the program asked about.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Verdict {
    pub frame: usize,
    pub marker: String,
    /// The decision's kind (saved by name: `binocular_label`, ...).
    pub kind: DecisionKind,
    pub accepted: bool,
}

/// Everything the user decided.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Decisions {
    pub labels: Vec<LabelDecision>,
    pub verdicts: Vec<Verdict>,
    /// The edits on the run's trajectories, in the order made; applied after the verdicts to
    /// every run (a re-run gets them again). Missing in files saved before them.
    #[serde(default)]
    pub edits: Vec<Edit>,
}

impl Decisions {
    pub fn labels(&self) -> Vec<Label> {
        self.labels.iter().map(LabelDecision::to_label).collect()
    }

    pub fn verdict(&self, frame: usize, marker: &str, kind: DecisionKind) -> Option<bool> {
        self.verdicts.iter().find(|v| v.frame == frame && v.marker == marker && v.kind == kind).map(|v| v.accepted)
    }

    /// Record (or replace) a verdict.
    pub fn set_verdict(&mut self, verdict: Verdict) {
        self.verdicts.retain(|v| !(v.frame == verdict.frame && v.marker == verdict.marker && v.kind == verdict.kind));
        self.verdicts.push(verdict);
    }
}

/// What an undo step restores: the decisions before an edit, or the result before a run
/// replaced it (`R`: the application's run state, the raw run and the subject it made).
#[derive(Debug, Clone)]
pub enum Snapshot<R> {
    Decisions(Decisions),
    Result(R),
}

/// Undo/redo over [`Decisions`] snapshots (they are small: tens of labels and verdicts) and over
/// replaced results: a run that replaces the shown one (tracking after a capture) keeps the one
/// it replaced as an undo step, so no action loses a result for good.
#[derive(Debug, Clone)]
pub struct History<R> {
    past: Vec<(String, Snapshot<R>)>,
    future: Vec<(String, Snapshot<R>)>,
}

impl<R> Default for History<R> {
    fn default() -> Self {
        Self { past: Vec::new(), future: Vec::new() }
    }
}

impl<R> History<R> {
    /// Apply `edit` to `current`, remembering the state before it under `what`.
    pub fn edit(&mut self, current: &mut Decisions, what: &str, edit: impl FnOnce(&mut Decisions)) {
        let before = current.clone();
        edit(current);
        if *current != before {
            self.past.push((what.to_string(), Snapshot::Decisions(before)));
            self.future.clear();
        }
    }

    /// Remember `previous`, the result a run (`what`) has just replaced, keeping at most
    /// `max_results` replaced results (the oldest goes first: results are large, decisions small).
    pub fn replaced(&mut self, what: &str, previous: R, max_results: usize) {
        self.past.push((what.to_string(), Snapshot::Result(previous)));
        self.future.clear();
        while self.past.iter().filter(|(_, s)| matches!(s, Snapshot::Result(_))).count() > max_results {
            let Some(oldest) = self.past.iter().position(|(_, s)| matches!(s, Snapshot::Result(_))) else { break };
            self.past.remove(oldest);
        }
    }

    /// Undo the last step, swapping the state it kept with `decisions` or `result`; returns what
    /// it was.
    pub fn undo(&mut self, decisions: &mut Decisions, result: &mut R) -> Option<String> {
        let (what, before) = self.past.pop()?;
        let after = swap(before, decisions, result);
        self.future.push((what.clone(), after));
        Some(what)
    }

    pub fn redo(&mut self, decisions: &mut Decisions, result: &mut R) -> Option<String> {
        let (what, after) = self.future.pop()?;
        let before = swap(after, decisions, result);
        self.past.push((what.clone(), before));
        Some(what)
    }

    pub fn can_undo(&self) -> bool {
        !self.past.is_empty()
    }
    /// The next undo (`redo`: false) or redo (true) restores a result, not decisions.
    pub fn next_restores_result(&self, redo: bool) -> bool {
        let stack = if redo { &self.future } else { &self.past };
        matches!(stack.last(), Some((_, Snapshot::Result(_))))
    }
    pub fn can_redo(&self) -> bool {
        !self.future.is_empty()
    }
    pub fn undo_label(&self) -> Option<&str> {
        self.past.last().map(|(w, _)| w.as_str())
    }
}

/// Put `snapshot` in place and return what it replaced, of the same kind.
fn swap<R>(snapshot: Snapshot<R>, decisions: &mut Decisions, result: &mut R) -> Snapshot<R> {
    match snapshot {
        Snapshot::Decisions(d) => Snapshot::Decisions(std::mem::replace(decisions, d)),
        Snapshot::Result(r) => Snapshot::Result(std::mem::replace(result, r)),
    }
}

/// Errors reading a project file.
#[derive(Debug, thiserror::Error)]
pub enum ProjectError {
    #[error("{}: {cause}", path.display())]
    Io { path: PathBuf, cause: std::io::Error },
    #[error("{}: not a skelcap project: {message}", path.display())]
    Syntax { path: PathBuf, message: String },
    #[error("{}: field `format_version`: project format {found} is newer than this skelcap reads ({PROJECT_FORMAT_VERSION})", path.display())]
    TooNew { path: PathBuf, found: u32 },
    #[error("{}: {message}", path.display())]
    Write { path: PathBuf, message: String },
}

/// The project file.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ProjectFile {
    pub format_version: u32,
    /// The take folder.
    pub take_dir: PathBuf,
    pub decisions: Decisions,
    #[serde(default)]
    pub eye: Option<Eye>,
    #[serde(default)]
    pub frame: usize,
}

impl ProjectFile {
    pub fn save(&self, path: &Path) -> Result<(), ProjectError> {
        let json = serde_json::to_string_pretty(self).map_err(|e| ProjectError::Write { path: path.into(), message: e.to_string() })?;
        write_atomically(path, json.as_bytes()).map_err(|e| ProjectError::Write { path: path.into(), message: e.to_string() })
    }

    pub fn load(path: &Path) -> Result<Self, ProjectError> {
        let text = std::fs::read_to_string(path).map_err(|cause| ProjectError::Io { path: path.into(), cause })?;
        // Read the version first so a newer file gets a clear message, not a field error.
        #[derive(serde::Deserialize)]
        struct Version {
            format_version: u32,
        }
        let version: Version =
            serde_json::from_str(&text).map_err(|e| ProjectError::Syntax { path: path.into(), message: e.to_string() })?;
        if version.format_version > PROJECT_FORMAT_VERSION {
            return Err(ProjectError::TooNew { path: path.into(), found: version.format_version });
        }
        serde_json::from_str(&text).map_err(|e| ProjectError::Syntax { path: path.into(), message: e.to_string() })
    }
}

/// Where the autosave of a project at `path` goes.
pub fn recovery_path(project: &Path) -> PathBuf {
    let mut name = project.file_name().map(|n| n.to_os_string()).unwrap_or_else(|| "project.skelcap.json".into());
    name.push(".recovery");
    project.with_file_name(name)
}

/// The project file a take folder gets by default.
pub fn default_project_path(take_dir: &Path) -> PathBuf {
    take_dir.join("project.skelcap.json")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn label(name: &str) -> LabelDecision {
        LabelDecision { marker: name.into(), joint: "vc7".into(), position: [1.0, 2.0, 3.0] }
    }

    #[test]
    fn undo_and_redo_walk_the_decisions_and_a_new_edit_drops_the_redo() {
        let mut d = Decisions::default();
        let mut run = "capture";
        let mut h = History::default();
        h.edit(&mut d, "label A", |d| d.labels.push(label("A")));
        h.edit(&mut d, "label B", |d| d.labels.push(label("B")));
        h.edit(&mut d, "nothing", |_| {});
        assert_eq!(h.undo_label(), Some("label B"));
        assert_eq!(h.undo(&mut d, &mut run).as_deref(), Some("label B"));
        assert_eq!(d.labels.len(), 1);
        assert_eq!(h.redo(&mut d, &mut run).as_deref(), Some("label B"));
        assert_eq!(d.labels.len(), 2);
        // A run replaced the capture: undo brings it back, redo the run, decisions untouched.
        h.replaced("tracking run", std::mem::replace(&mut run, "track"), 8);
        assert_eq!(h.undo(&mut d, &mut run).as_deref(), Some("tracking run"));
        assert_eq!((run, d.labels.len()), ("capture", 2));
        assert_eq!(h.redo(&mut d, &mut run).as_deref(), Some("tracking run"));
        assert_eq!(run, "track");
        h.undo(&mut d, &mut run);
        h.undo(&mut d, &mut run);
        h.edit(&mut d, "reject", |d| {
            d.set_verdict(Verdict { frame: 0, marker: "A".into(), kind: DecisionKind::BinocularLabel, accepted: false })
        });
        assert!(!h.can_redo());
        assert_eq!(d.verdict(0, "A", DecisionKind::BinocularLabel), Some(false));
        h.undo(&mut d, &mut run);
        h.undo(&mut d, &mut run);
        assert_eq!(d, Decisions::default());
        assert!(h.undo(&mut d, &mut run).is_none());
    }

    #[test]
    fn project_round_trips_and_a_newer_version_is_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p.skelcap.json");
        let project = ProjectFile {
            format_version: PROJECT_FORMAT_VERSION,
            take_dir: "take".into(),
            decisions: Decisions {
                labels: vec![label("A")],
                verdicts: vec![],
                edits: vec![Edit::Swap { a: "A".into(), b: "B".into(), frames: skelcap_engine::edit::FrameSpan::new(3, 9) }],
            },
            eye: Some(Eye::default()),
            frame: 17,
        };
        project.save(&path).unwrap();
        assert_eq!(ProjectFile::load(&path).unwrap(), project);
        std::fs::write(&path, r#"{"format_version": 9, "take_dir": "t", "decisions": {"labels": [], "verdicts": []}}"#).unwrap();
        let e = ProjectFile::load(&path).unwrap_err().to_string();
        assert!(e.ends_with("field `format_version`: project format 9 is newer than this skelcap reads (1)"), "{e}");
        assert_eq!(recovery_path(&path).file_name().unwrap(), "p.skelcap.json.recovery");
    }

    /// Past `max_results` replaced results the oldest is let go; decision steps stay.
    #[test]
    fn only_the_latest_replaced_results_are_kept() {
        let (mut d, mut run) = (Decisions::default(), 0);
        let mut h = History::default();
        for k in 1..=5 {
            h.replaced(&format!("run {k}"), std::mem::replace(&mut run, k), 3);
            h.edit(&mut d, &format!("label {k}"), |d| d.labels.push(label(&k.to_string())));
        }
        let mut undone = Vec::new();
        while let Some(what) = h.undo(&mut d, &mut run) {
            undone.push(what);
        }
        assert_eq!(undone, ["label 5", "run 5", "label 4", "run 4", "label 3", "run 3", "label 2", "label 1"]);
        assert_eq!((run, d.labels.len()), (2, 0), "run 2 is the oldest result kept");
    }

    /// Verdicts were saved with the kind as a string before it was an enum; those files load, and
    /// a verdict is saved with the same strings.
    #[test]
    fn a_project_saved_with_kind_strings_loads_its_verdicts() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("old.skelcap.json");
        let text = r#"{"format_version": 1, "take_dir": "take", "frame": 3,
            "decisions": {"labels": [], "verdicts": [
                {"frame": 0, "marker": "LELB", "kind": "binocular_label", "accepted": false},
                {"frame": 41, "marker": "RKNE", "kind": "binocular_match", "accepted": true}]}}"#;
        std::fs::write(&path, text).unwrap();
        let project = ProjectFile::load(&path).unwrap();
        let d = &project.decisions;
        assert_eq!(d.verdict(0, "LELB", DecisionKind::BinocularLabel), Some(false));
        assert_eq!(d.verdict(41, "RKNE", DecisionKind::BinocularMatch), Some(true));
        assert_eq!(d.verdict(41, "RKNE", DecisionKind::BinocularLabel), None);
        assert!(d.edits.is_empty(), "a file from before the edits has none");
        let saved = serde_json::to_string(&d.verdicts[0]).unwrap();
        assert_eq!(saved, r#"{"frame":0,"marker":"LELB","kind":"binocular_label","accepted":false}"#);
    }
}
