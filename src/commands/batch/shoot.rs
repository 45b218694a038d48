//! A shoot folder: which takes it holds, which subject each belongs to, and which take calibrates
//! each subject (`docs/batch.md`).
//!
//! In: `SHOOT_DIR`, whose sub-folders holding a `take.toml` are its takes (hidden folders and
//! anything else are left alone), and an optional `SHOOT_DIR/shoot.toml`:
//! ```toml
//! [subjects.alice]
//! gym = "alice_gym"            # the take folder that calibrates her
//! gym_frames = "0..1200"       # optional: `calibrate --frames` of that take
//! takes = ["kata_01"]          # optional: her takes (default: every take no other subject lists)
//! ```
//! Without `shoot.toml` the shoot has one subject: the one take folder whose name starts with
//! `gym` (any case) calibrates it, and every other take is captured with it.
//!
//! Out: a [`Shoot`] whose takes are in the order a job array numbers them: the calibration takes
//! first (in subject order), then the captures by folder name. Every malformed `shoot.toml` is a
//! one-line error naming the file and the field; an unknown key is a warning, as in `take.toml`.

use std::path::{Path, PathBuf};

use anyhow::Context;

use skelcap_engine::io::error::TakeError;
use skelcap_engine::io::take::FrameRange;

/// The optional manifest of a shoot folder.
pub const SHOOT_MANIFEST: &str = "shoot.toml";

/// What a take is in the shoot: the command `skelcap batch` runs on it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// The subject's gym take: `skelcap calibrate`.
    Calibrate,
    /// A take of the subject: `skelcap capture` with the subject file its gym gave.
    Capture,
}

/// A performer of the shoot.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ShootSubject {
    pub name: String,
    /// Index (in [`Shoot::takes`]) of the take that calibrates the subject.
    pub gym: usize,
    /// `--frames A..B` for the calibration, as written in `shoot.toml` (already checked).
    pub gym_frames: Option<String>,
}

/// One take folder of the shoot.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ShootTake {
    /// The folder's name: the take's name in the summary and its output folder's name.
    pub name: String,
    /// Index in [`Shoot::subjects`].
    pub subject: usize,
    pub role: Role,
}

/// A loaded shoot folder.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Shoot {
    pub dir: PathBuf,
    pub subjects: Vec<ShootSubject>,
    /// Calibration takes first, then captures: the index order of `--list` and `--take N`.
    pub takes: Vec<ShootTake>,
    /// Unknown keys of `shoot.toml`, ignored.
    pub warnings: Vec<String>,
}

impl Shoot {
    /// Read the shoot folder `dir` and its `shoot.toml`, if any.
    pub fn load(dir: &Path) -> anyhow::Result<Self> {
        let folders = take_folders(dir)?;
        let manifest = dir.join(SHOOT_MANIFEST);
        let (plans, warnings) = if manifest.exists() {
            let text = std::fs::read_to_string(&manifest).with_context(|| format!("{}: cannot read", manifest.display()))?;
            parse_manifest(&manifest, &text, &folders)?
        } else {
            (default_plan(dir, &folders)?, Vec::new())
        };
        Ok(Self::from_plans(dir, plans, &folders, warnings))
    }

    /// The take named `name`, or else the take at index `name` (what a job array passes).
    pub fn find(&self, name: &str) -> anyhow::Result<usize> {
        if let Some(i) = self.takes.iter().position(|t| t.name == name) {
            return Ok(i);
        }
        match name.parse::<usize>() {
            Ok(i) if i < self.takes.len() => Ok(i),
            _ => anyhow::bail!(
                "--take: no take `{name}` in {} (it has {} takes, numbered from 0; see --list)",
                self.dir.display(),
                self.takes.len()
            ),
        }
    }

    /// The take folder of take `i`.
    pub fn take_dir(&self, i: usize) -> PathBuf {
        self.dir.join(&self.takes[i].name)
    }

    /// The calibration take of take `i`'s subject.
    pub fn gym_of(&self, i: usize) -> usize {
        self.subjects[self.takes[i].subject].gym
    }

    fn from_plans(dir: &Path, plans: Vec<SubjectPlan>, folders: &[String], warnings: Vec<String>) -> Self {
        let mut takes = Vec::new();
        let mut subjects = Vec::new();
        for (s, plan) in plans.iter().enumerate() {
            subjects.push(ShootSubject { name: plan.name.clone(), gym: takes.len(), gym_frames: plan.gym_frames.clone() });
            takes.push(ShootTake { name: plan.gym.clone(), subject: s, role: Role::Calibrate });
        }
        for folder in folders {
            if let Some(s) = plans.iter().position(|p| p.takes.contains(folder)) {
                takes.push(ShootTake { name: folder.clone(), subject: s, role: Role::Capture });
            }
        }
        Self { dir: dir.to_path_buf(), subjects, takes, warnings }
    }
}

/// One subject as the manifest (or the default) gives it: names only.
struct SubjectPlan {
    name: String,
    gym: String,
    gym_frames: Option<String>,
    takes: Vec<String>,
}

/// The names of the take folders in `dir` (sub-folders with a `take.toml`, not hidden), sorted.
fn take_folders(dir: &Path) -> anyhow::Result<Vec<String>> {
    let entries = std::fs::read_dir(dir).with_context(|| format!("{}: cannot read the shoot folder", dir.display()))?;
    let mut names = Vec::new();
    for entry in entries {
        let entry = entry.with_context(|| format!("{}: cannot read the shoot folder", dir.display()))?;
        let path = entry.path();
        if !path.join("take.toml").is_file() {
            continue;
        }
        let Some(name) = entry.file_name().to_str().map(str::to_string) else {
            anyhow::bail!("{}: a take folder's name is not UTF-8; rename it", path.display());
        };
        if !name.starts_with('.') {
            names.push(name);
        }
    }
    names.sort();
    Ok(names)
}

/// No `shoot.toml`: one subject, calibrated by the one take folder named `gym*`.
fn default_plan(dir: &Path, folders: &[String]) -> anyhow::Result<Vec<SubjectPlan>> {
    let gyms: Vec<&String> = folders.iter().filter(|f| f.to_ascii_lowercase().starts_with("gym")).collect();
    match gyms.as_slice() {
        [gym] => Ok(vec![SubjectPlan {
            name: gym.to_string(),
            gym: gym.to_string(),
            gym_frames: None,
            takes: folders.iter().filter(|f| f != gym).cloned().collect(),
        }]),
        [] if folders.is_empty() => anyhow::bail!("{}: no take folders (sub-folders with a take.toml)", dir.display()),
        _ => anyhow::bail!(
            "{}: without {SHOOT_MANIFEST}, exactly one take folder must be named gym* (found {}: {}); write {SHOOT_MANIFEST} naming each subject's gym take",
            dir.display(),
            gyms.len(),
            gyms.iter().map(|g| g.as_str()).collect::<Vec<_>>().join(", ")
        ),
    }
}

/// Parse `shoot.toml` against the take folders present.
fn parse_manifest(path: &Path, text: &str, folders: &[String]) -> Result<(Vec<SubjectPlan>, Vec<String>), TakeError> {
    let table: toml::Table = text.parse().map_err(|e: toml::de::Error| {
        let line = e.span().map(|span| text[..span.start.min(text.len())].matches('\n').count() + 1);
        TakeError::syntax(path, line, e.message().to_string())
    })?;
    let mut warnings = Vec::new();
    for key in table.keys().filter(|k| k.as_str() != "subjects") {
        warnings.push(format!("{}: unknown key `{key}` ignored", path.display()));
    }
    let subjects = match table.get("subjects") {
        Some(toml::Value::Table(subjects)) if !subjects.is_empty() => subjects,
        Some(_) => {
            return Err(TakeError::field(path, None, "subjects", "must be a table of subjects ([subjects.NAME] with gym = \"TAKE\")"))
        }
        None => return Err(TakeError::field(path, None, "subjects", "missing ([subjects.NAME] with gym = \"TAKE\")")),
    };
    let folder = |field: &str, name: &toml::Value| -> Result<String, TakeError> {
        match name {
            toml::Value::String(s) if folders.contains(s) => Ok(s.clone()),
            toml::Value::String(s) => {
                Err(TakeError::field(path, None, field, format!("no take folder `{s}` (with a take.toml) in the shoot")))
            }
            _ => Err(TakeError::field(path, None, field, "must be the name of a take folder")),
        }
    };
    let mut plans = Vec::new();
    for (name, subject) in subjects {
        let field = |key: &str| format!("subjects.{name}.{key}");
        let toml::Value::Table(subject) = subject else {
            return Err(TakeError::field(path, None, format!("subjects.{name}"), "must be a table with gym = \"TAKE\""));
        };
        for key in subject.keys().filter(|k| !["gym", "gym_frames", "takes"].contains(&k.as_str())) {
            warnings.push(format!("{}: unknown key `{}` ignored", path.display(), field(key)));
        }
        let gym = folder(&field("gym"), subject.get("gym").ok_or_else(|| TakeError::field(path, None, field("gym"), "missing"))?)?;
        let gym_frames = match subject.get("gym_frames") {
            None => None,
            Some(toml::Value::String(s)) => {
                FrameRange::parse(s).map_err(|e| TakeError::field(path, None, field("gym_frames"), e.to_string()))?;
                Some(s.clone())
            }
            Some(_) => return Err(TakeError::field(path, None, field("gym_frames"), "must be a frame range \"A..B\"")),
        };
        let takes = match subject.get("takes") {
            None => None,
            Some(toml::Value::Array(takes)) => Some(takes.iter().map(|t| folder(&field("takes"), t)).collect::<Result<Vec<_>, _>>()?),
            Some(_) => return Err(TakeError::field(path, None, field("takes"), "must be a list of take folder names")),
        };
        plans.push((SubjectPlan { name: name.clone(), gym, gym_frames, takes: takes.clone().unwrap_or_default() }, takes.is_none()));
    }
    // Each take folder has one role: no take is two subjects' gym, or a gym and a capture, or
    // listed under two subjects.
    let mut owner: Vec<(String, String)> = Vec::new();
    for (plan, _) in &plans {
        for take in std::iter::once(&plan.gym).chain(&plan.takes) {
            if let Some((_, other)) = owner.iter().find(|(t, _)| t == take) {
                return Err(TakeError::field(
                    path,
                    None,
                    format!("subjects.{}", plan.name),
                    format!("take `{take}` already belongs to subject `{other}`"),
                ));
            }
            owner.push((take.clone(), plan.name.clone()));
        }
    }
    // The takes nobody lists go to the one subject without a `takes` list.
    let unclaimed: Vec<String> = folders.iter().filter(|f| !owner.iter().any(|(t, _)| t == *f)).cloned().collect();
    let open: Vec<usize> = plans.iter().enumerate().filter(|(_, (_, open))| *open).map(|(i, _)| i).collect();
    match (unclaimed.is_empty(), open.as_slice()) {
        (true, _) => {}
        (false, [one]) => plans[*one].0.takes = unclaimed,
        (false, _) => {
            return Err(TakeError::field(
                path,
                None,
                "subjects",
                format!(
                    "take `{}` belongs to no subject: list it under one subject's `takes` (or leave exactly one subject without a `takes` list)",
                    unclaimed[0]
                ),
            ))
        }
    }
    Ok((plans.into_iter().map(|(plan, _)| plan).collect(), warnings))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shoot(folders: &[&str], manifest: Option<&str>) -> anyhow::Result<Shoot> {
        let dir = tempfile::tempdir().unwrap();
        for f in folders {
            std::fs::create_dir(dir.path().join(f)).unwrap();
            std::fs::write(dir.path().join(f).join("take.toml"), "").unwrap();
        }
        std::fs::create_dir(dir.path().join("notes")).unwrap();
        if let Some(text) = manifest {
            std::fs::write(dir.path().join(SHOOT_MANIFEST), text).unwrap();
        }
        Shoot::load(dir.path())
    }

    fn names(shoot: &Shoot) -> Vec<(String, Role, String)> {
        shoot.takes.iter().map(|t| (t.name.clone(), t.role, shoot.subjects[t.subject].name.clone())).collect()
    }

    #[test]
    fn without_a_manifest_the_gym_folder_calibrates_everything_else() {
        let s = shoot(&["kata_2", "Gym", "kata_1"], None).unwrap();
        assert_eq!(
            names(&s),
            [
                ("Gym".into(), Role::Calibrate, "Gym".into()),
                ("kata_1".into(), Role::Capture, "Gym".into()),
                ("kata_2".into(), Role::Capture, "Gym".into())
            ]
        );
        assert_eq!(s.find("kata_2").unwrap(), 2);
        assert_eq!(s.find("1").unwrap(), 1);
        assert!(s.find("3").unwrap_err().to_string().contains("3 takes"));
        let e = shoot(&["gym_a", "gym_b", "kata"], None).unwrap_err().to_string();
        assert!(e.contains("found 2: gym_a, gym_b") && e.contains("shoot.toml"), "{e}");
    }

    #[test]
    fn the_manifest_assigns_takes_and_gym_frames() {
        let s = shoot(
            &["a_gym", "b_gym", "a1", "b1", "b2"],
            Some("[subjects.bob]\ngym = \"b_gym\"\ngym_frames = \"0..1200\"\n\n[subjects.alice]\ngym = \"a_gym\"\ntakes = [\"a1\"]\ncolour = 1\n"),
        )
        .unwrap();
        // Subjects in name order, gyms first, then captures by folder name.
        assert_eq!(
            names(&s),
            [
                ("a_gym".into(), Role::Calibrate, "alice".into()),
                ("b_gym".into(), Role::Calibrate, "bob".into()),
                ("a1".into(), Role::Capture, "alice".into()),
                ("b1".into(), Role::Capture, "bob".into()),
                ("b2".into(), Role::Capture, "bob".into()),
            ]
        );
        assert_eq!(s.subjects[1].gym_frames.as_deref(), Some("0..1200"));
        assert_eq!(s.gym_of(4), 1);
        assert!(s.warnings[0].contains("subjects.alice.colour"), "{:?}", s.warnings);
    }

    #[test]
    fn a_bad_manifest_names_the_field() {
        let cases = [
            ("[subjects.a]\ngym = \"nope\"\n", "field `subjects.a.gym`: no take folder `nope`"),
            ("[subjects.a]\ngym = \"g\"\ngym_frames = \"9..3\"\n", "field `subjects.a.gym_frames`: --frames: empty range 9..3"),
            ("[subjects.a]\ngym = \"g\"\ntakes = [\"t\"]\n", "take `u` belongs to no subject"),
            ("[subjects.a]\ngym = \"g\"\n[subjects.b]\ngym = \"g\"\n", "field `subjects.b`: take `g` already belongs to subject `a`"),
            ("[subjects.a]\ntakes = 3\n", "field `subjects.a.gym`: missing"),
            ("[subjects.a\n", "shoot.toml:1:"),
            ("title = 1\n", "field `subjects`: missing"),
        ];
        for (text, expected) in cases {
            let e = format!("{:#}", shoot(&["g", "t", "u"], Some(text)).unwrap_err());
            assert!(e.contains(expected) && e.contains("shoot.toml") && !e.contains('\n'), "{text:?}: {e}");
        }
    }
}
