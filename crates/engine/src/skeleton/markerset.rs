//! Marker sets (`assets/markersets/*.toml`): which joint each marker is attached to, which body
//! segment carries it, and the solids each segment is approximated by.
//!
//! In: the TOML text of a marker set (`[markers]` with `segment` and `joint` per marker, and
//! optionally its anatomical `landmark` role, its `side` where the joint does not say it, and
//! `static_only`; `[segments.NAME]` with `kind`, `from`, `to`). Out: a validated [`MarkerSet`].
//! The landmark roles feed the static-trial calibration
//! ([`crate::calibration::static_trial`]), which locates joint centres from them. The joint column
//! is the first-frame labels' (§3.1.1: "the user is asked to associate each marker to a joint"),
//! restricted to the 20 H-Anim names of take-format.md; the segments feed the simulator's occlusion
//! solids (§3.2.1 "Occlusion check": cylinders for limbs, a sphere for the head).
//! The sets of `assets/markersets/` are built in ([`MarkerSet::cmu41`], [`MarkerSet::builtin`]),
//! and a take's set is recognised from its marker names ([`MarkerSet::recognise`]).

use std::path::{Path, PathBuf};

use crate::io::labels::LABEL_JOINT_NAMES;

/// The CMU / Vicon 41-marker set, compiled into the binary so a fresh install can simulate.
const CMU41_TOML: &str = include_str!("../../../../assets/markersets/cmu41.toml");

/// Every set of `assets/markersets/`, compiled in (name, text), so that a take of any of them is
/// recognised without a file on the command line.
const BUILTIN_TOML: [(&str, &str); 5] = [
    ("cmu41", CMU41_TOML),
    ("plug_in_gait", include_str!("../../../../assets/markersets/plug_in_gait.toml")),
    ("delaware", include_str!("../../../../assets/markersets/delaware.toml")),
    ("rajagopal", include_str!("../../../../assets/markersets/rajagopal.toml")),
    ("qualisys_fullbody", include_str!("../../../../assets/markersets/qualisys_fullbody.toml")),
];

/// The keys a `[markers]` entry may have.
const MARKER_KEYS: [&str; 5] = ["segment", "joint", "landmark", "side", "static_only"];

/// Errors in a marker-set file.
#[derive(Debug, thiserror::Error)]
pub enum MarkerSetError {
    #[error("{}: cannot read: {cause}", path.display())]
    Io { path: PathBuf, cause: std::io::Error },
    #[error("{}{}: {message}", path.display(), line.map(|l| format!(":{l}")).unwrap_or_default())]
    Syntax { path: PathBuf, line: Option<usize>, message: String },
    #[error("{}: field `{field}`: {problem}", path.display())]
    Field { path: PathBuf, field: String, problem: String },
}

/// The shape class of a segment's solid; it selects the radius in
/// `skelcap_sim::simulate::occlusion::BodyRadii` (not a link: the engine does not depend on the simulator).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SolidKind {
    /// A sphere at the mean of the `from` markers.
    Head,
    Torso,
    Pelvis,
    Shoulder,
    UpperArm,
    Forearm,
    Hand,
    Thigh,
    Shank,
    Foot,
}

impl SolidKind {
    const NAMES: [(&'static str, SolidKind); 10] = [
        ("head", SolidKind::Head),
        ("torso", SolidKind::Torso),
        ("pelvis", SolidKind::Pelvis),
        ("shoulder", SolidKind::Shoulder),
        ("upper_arm", SolidKind::UpperArm),
        ("forearm", SolidKind::Forearm),
        ("hand", SolidKind::Hand),
        ("thigh", SolidKind::Thigh),
        ("shank", SolidKind::Shank),
        ("foot", SolidKind::Foot),
    ];

    fn parse(name: &str) -> Option<Self> {
        Self::NAMES.iter().find(|(n, _)| *n == name).map(|(_, k)| *k)
    }
}

/// The anatomical landmark a marker is placed on (a marker set's optional `landmark = "..."`,
/// the snake_case of the variant). The static-trial calibration locates joint centres from
/// these with published regressions ([`crate::calibration::static_trial`]); a marker on no such
/// landmark (a cluster marker, a head band) has none.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Landmark {
    /// Anterior superior iliac spine (needs a `side`).
    Asis,
    /// Posterior superior iliac spine (needs a `side`).
    Psis,
    /// A marker on the sacrum between the PSIS (Plug-in Gait's SACR, Delaware's V.Sacral):
    /// stands for the PSIS midpoint where the PSIS are not marked.
    Sacrum,
    /// Lateral epicondyle of the femur.
    LateralFemoralEpicondyle,
    /// Medial epicondyle of the femur.
    MedialFemoralEpicondyle,
    /// Lateral malleolus (fibula).
    LateralMalleolus,
    /// Medial malleolus (tibia).
    MedialMalleolus,
    /// Acromion (the top of the shoulder).
    Acromion,
    /// Lateral epicondyle of the humerus.
    LateralHumeralEpicondyle,
    /// Medial epicondyle of the humerus.
    MedialHumeralEpicondyle,
    /// Radial styloid process (the wrist's thumb side).
    RadialStyloid,
    /// Ulnar styloid process (the wrist's little-finger side).
    UlnarStyloid,
}

impl Landmark {
    /// Every landmark with its name in a marker-set file.
    pub const NAMES: [(&'static str, Landmark); 12] = [
        ("asis", Landmark::Asis),
        ("psis", Landmark::Psis),
        ("sacrum", Landmark::Sacrum),
        ("lateral_femoral_epicondyle", Landmark::LateralFemoralEpicondyle),
        ("medial_femoral_epicondyle", Landmark::MedialFemoralEpicondyle),
        ("lateral_malleolus", Landmark::LateralMalleolus),
        ("medial_malleolus", Landmark::MedialMalleolus),
        ("acromion", Landmark::Acromion),
        ("lateral_humeral_epicondyle", Landmark::LateralHumeralEpicondyle),
        ("medial_humeral_epicondyle", Landmark::MedialHumeralEpicondyle),
        ("radial_styloid", Landmark::RadialStyloid),
        ("ulnar_styloid", Landmark::UlnarStyloid),
    ];

    /// The landmark a marker-set file names `name`.
    pub fn parse(name: &str) -> Option<Self> {
        Self::NAMES.iter().find(|(n, _)| *n == name).map(|(_, l)| *l)
    }

    /// Its name in a marker-set file.
    pub fn as_str(self) -> &'static str {
        Self::NAMES.iter().find(|(_, l)| *l == self).map_or("", |(n, _)| n)
    }

    /// Whether the body has one on each side (all but the sacrum).
    pub fn is_sided(self) -> bool {
        self != Landmark::Sacrum
    }
}

impl std::fmt::Display for Landmark {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.as_str())
    }
}

/// A side of the body.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    Left,
    Right,
}

impl Side {
    /// The side an H-Anim joint name says (`l_…`, `r_…`), if any.
    pub fn of_joint(joint: &str) -> Option<Self> {
        if joint.starts_with("l_") {
            Some(Side::Left)
        } else if joint.starts_with("r_") {
            Some(Side::Right)
        } else {
            None
        }
    }

    /// `left` or `right`, as a marker-set file names it.
    pub fn as_str(self) -> &'static str {
        match self {
            Side::Left => "left",
            Side::Right => "right",
        }
    }

    /// The H-Anim joint-name prefix of the side (`l_`, `r_`).
    pub fn prefix(self) -> &'static str {
        match self {
            Side::Left => "l_",
            Side::Right => "r_",
        }
    }
}

/// A marker's landmark role: which landmark, on which side (None for a midline landmark).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LandmarkRole {
    pub landmark: Landmark,
    pub side: Option<Side>,
}

/// One marker of the set.
#[derive(Debug, Clone, PartialEq)]
pub struct MarkerAttachment {
    pub marker: String,
    /// The body segment carrying the marker (H-Anim segment name).
    pub segment: String,
    /// The H-Anim joint the marker is attached to (one of [`LABEL_JOINT_NAMES`]).
    pub joint: String,
    /// The anatomical landmark the marker sits on, if the set says (`landmark = "..."`, with
    /// `side = "left"|"right"` where the joint has no side, as on the pelvis).
    pub landmark: Option<LandmarkRole>,
    /// Worn in the static trial only and taken off before the motion (`static_only = true`: the
    /// medial knee and ankle markers of most protocols): it locates joints but stays out of the
    /// subject's marker model, since no capture take carries it.
    pub static_only: bool,
}

/// The solid approximating one segment: a capsule between the means of two marker groups, or a
/// sphere at the mean of one group.
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentSolid {
    pub segment: String,
    pub kind: SolidKind,
    /// Markers whose mean is the capsule's first end (or the sphere's centre).
    pub from: Vec<String>,
    /// Markers whose mean is the capsule's second end; empty for a sphere.
    pub to: Vec<String>,
}

/// A marker set.
#[derive(Debug, Clone, PartialEq)]
pub struct MarkerSet {
    pub markers: Vec<MarkerAttachment>,
    pub solids: Vec<SegmentSolid>,
}

impl MarkerSet {
    /// The built-in CMU / Vicon 41-marker set (`assets/markersets/cmu41.toml`).
    pub fn cmu41() -> Result<Self, MarkerSetError> {
        Self::parse(Path::new("assets/markersets/cmu41.toml"), CMU41_TOML)
    }

    /// The built-in sets (`assets/markersets/NAME.toml`), by name.
    pub fn builtin() -> Result<Vec<(&'static str, Self)>, MarkerSetError> {
        BUILTIN_TOML
            .iter()
            .map(|(name, text)| Ok((*name, Self::parse(Path::new(&format!("assets/markersets/{name}.toml")), text)?)))
            .collect()
    }

    /// The built-in set that holds every one of `names` (a take's labeled markers), the one with
    /// the fewest markers beyond them when several do; `None` when no built-in set holds them all.
    pub fn recognise<S: AsRef<str>>(names: &[S]) -> Option<(&'static str, Self)> {
        let sets = Self::builtin().ok()?;
        sets.into_iter()
            .filter(|(_, set)| !names.is_empty() && names.iter().all(|n| set.marker(n.as_ref()).is_some()))
            .min_by_key(|(_, set)| set.markers.len())
    }

    /// Read a marker-set file.
    pub fn read(path: &Path) -> Result<Self, MarkerSetError> {
        let text = std::fs::read_to_string(path).map_err(|cause| MarkerSetError::Io { path: path.to_path_buf(), cause })?;
        Self::parse(path, &text)
    }

    /// Parse and validate the text of a marker-set file.
    pub fn parse(path: &Path, text: &str) -> Result<Self, MarkerSetError> {
        let table: toml::Table = text.parse().map_err(|e: toml::de::Error| MarkerSetError::Syntax {
            path: path.to_path_buf(),
            line: e.span().map(|s| text[..s.start.min(text.len())].matches('\n').count() + 1),
            message: e.message().to_string(),
        })?;
        let field = |field: String, problem: String| MarkerSetError::Field { path: path.to_path_buf(), field, problem };
        let Some(toml::Value::Table(marker_table)) = table.get("markers") else {
            return Err(field("markers".into(), "missing (expected a [markers] table)".into()));
        };
        let mut markers = Vec::with_capacity(marker_table.len());
        for (name, value) in marker_table {
            let toml::Value::Table(entry) = value else {
                return Err(field(format!("markers.{name}"), "must be a table { segment = ..., joint = ... }".into()));
            };
            let text_of = |key: &str| match entry.get(key) {
                Some(toml::Value::String(s)) if !s.is_empty() => Ok(s.clone()),
                _ => Err(field(format!("markers.{name}.{key}"), "missing or not a non-empty string".into())),
            };
            let (segment, joint) = (text_of("segment")?, text_of("joint")?);
            if !LABEL_JOINT_NAMES.contains(&joint.as_str()) {
                return Err(field(
                    format!("markers.{name}.joint"),
                    format!("`{joint}` is not one of the 20 H-Anim joint names of take-format.md"),
                ));
            }
            let landmark = match entry.get("landmark") {
                None => None,
                Some(toml::Value::String(s)) => {
                    let landmark = Landmark::parse(s).ok_or_else(|| {
                        let names: Vec<&str> = Landmark::NAMES.iter().map(|(n, _)| *n).collect();
                        field(format!("markers.{name}.landmark"), format!("unknown landmark `{s}` (expected one of {})", names.join(", ")))
                    })?;
                    let side = match entry.get("side") {
                        Some(toml::Value::String(s)) if s == "left" => Some(Side::Left),
                        Some(toml::Value::String(s)) if s == "right" => Some(Side::Right),
                        Some(_) => return Err(field(format!("markers.{name}.side"), "must be \"left\" or \"right\"".into())),
                        None => Side::of_joint(&joint),
                    };
                    if landmark.is_sided() && side.is_none() {
                        return Err(field(
                            format!("markers.{name}.side"),
                            format!("landmark `{landmark}` needs a side (the joint `{joint}` has none): add side = \"left\" or \"right\""),
                        ));
                    }
                    if let (Some(given), Some(of_joint)) = (side, Side::of_joint(&joint)) {
                        if given != of_joint {
                            return Err(field(
                                format!("markers.{name}.side"),
                                format!("`{}` contradicts the joint `{joint}`", given.as_str()),
                            ));
                        }
                    }
                    Some(LandmarkRole { landmark, side: if landmark.is_sided() { side } else { None } })
                }
                Some(_) => return Err(field(format!("markers.{name}.landmark"), "must be a string".into())),
            };
            if landmark.is_none() && entry.contains_key("side") {
                return Err(field(format!("markers.{name}.side"), "only a marker with a `landmark` has a side".into()));
            }
            let static_only = match entry.get("static_only") {
                None => false,
                Some(toml::Value::Boolean(b)) => *b,
                Some(_) => return Err(field(format!("markers.{name}.static_only"), "must be true or false".into())),
            };
            if let Some(key) = entry.keys().find(|k| !MARKER_KEYS.contains(&k.as_str())) {
                return Err(field(format!("markers.{name}.{key}"), format!("unknown key (expected {})", MARKER_KEYS.join(", "))));
            }
            markers.push(MarkerAttachment { marker: name.clone(), segment, joint, landmark, static_only });
        }
        let mut solids = Vec::new();
        if let Some(value) = table.get("segments") {
            let toml::Value::Table(segments) = value else {
                return Err(field("segments".into(), "must be a table of [segments.NAME] tables".into()));
            };
            for (name, value) in segments {
                let toml::Value::Table(entry) = value else {
                    return Err(field(format!("segments.{name}"), "must be a table".into()));
                };
                let kind = match entry.get("kind") {
                    Some(toml::Value::String(s)) => SolidKind::parse(s).ok_or_else(|| {
                        let names: Vec<&str> = SolidKind::NAMES.iter().map(|(n, _)| *n).collect();
                        field(format!("segments.{name}.kind"), format!("unknown kind `{s}` (expected one of {})", names.join(", ")))
                    })?,
                    _ => return Err(field(format!("segments.{name}.kind"), "missing or not a string".into())),
                };
                let group = |key: &str| -> Result<Vec<String>, MarkerSetError> {
                    let at = format!("segments.{name}.{key}");
                    let Some(value) = entry.get(key) else { return Ok(Vec::new()) };
                    let toml::Value::Array(items) = value else {
                        return Err(field(at, "must be an array of marker names".into()));
                    };
                    items
                        .iter()
                        .map(|item| match item {
                            toml::Value::String(s) if markers.iter().any(|m| &m.marker == s) => Ok(s.clone()),
                            toml::Value::String(s) => Err(field(at.clone(), format!("`{s}` is not a marker of [markers]"))),
                            _ => Err(field(at.clone(), "must contain only marker names".into())),
                        })
                        .collect()
                };
                let (from, to) = (group("from")?, group("to")?);
                if from.is_empty() {
                    return Err(field(format!("segments.{name}.from"), "missing or empty".into()));
                }
                if (kind == SolidKind::Head) != to.is_empty() {
                    let problem =
                        if kind == SolidKind::Head { "a head sphere has no `to`" } else { "missing or empty (a capsule needs two ends)" };
                    return Err(field(format!("segments.{name}.to"), problem.into()));
                }
                solids.push(SegmentSolid { segment: name.clone(), kind, from, to });
            }
        }
        Ok(Self { markers, solids })
    }

    /// The attachment of marker `name`, if the set has it.
    pub fn marker(&self, name: &str) -> Option<&MarkerAttachment> {
        self.markers.iter().find(|m| m.marker == name)
    }

    /// The markers of the set on `landmark` (on `side`, for a sided landmark), in file order.
    pub fn landmark_markers(&self, landmark: Landmark, side: Option<Side>) -> Vec<&MarkerAttachment> {
        self.markers.iter().filter(|m| m.landmark == Some(LandmarkRole { landmark, side })).collect()
    }

    /// Index into [`Self::solids`] of the solid of `segment`.
    pub fn solid_index(&self, segment: &str) -> Option<usize> {
        self.solids.iter().position(|s| s.segment == segment)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_built_in_set_parses_and_a_take_s_names_pick_their_own_set() {
        let sets = MarkerSet::builtin().unwrap();
        assert_eq!(sets.len(), 5);
        for (name, set) in &sets {
            // A take with all of a set's markers is recognised as that set (Plug-in Gait and
            // CMU share most Vicon names, but neither holds all of the other's).
            let all: Vec<&str> = set.markers.iter().map(|m| m.marker.as_str()).collect();
            assert_eq!(MarkerSet::recognise(&all).map(|(n, _)| n), Some(*name));
        }
        assert!(MarkerSet::recognise(&["LFHD", "R.ASIS"]).is_none());
        assert!(MarkerSet::recognise::<&str>(&[]).is_none());
    }

    #[test]
    fn the_cmu_set_has_41_markers_on_13_key_joints_and_a_solid_for_every_segment() {
        let set = MarkerSet::cmu41().unwrap();
        assert_eq!(set.markers.len(), 41);
        assert_eq!(set.solids.len(), 17);
        let joint = |m: &str| set.marker(m).unwrap().joint.as_str();
        assert_eq!(joint("LFHD"), "skullbase");
        assert_eq!(joint("C7"), "vc7");
        assert_eq!(joint("LFRM"), "l_elbow");
        assert_eq!(joint("RFIN"), "r_radiocarpal");
        assert_eq!(joint("RSHN"), "r_knee");
        assert_eq!(joint("LMT5"), "l_talocrural");
        // Every one of the 13 key joints of the calibration has at least one marker.
        for key in ["sacroiliac", "l_shoulder", "l_elbow", "l_radiocarpal", "l_hip", "l_knee", "l_talocrural"] {
            for side in [key.to_string(), key.replacen("l_", "r_", 1)] {
                assert!(set.markers.iter().any(|m| m.joint == side), "no marker on {side}");
            }
        }
        for m in &set.markers {
            assert!(set.solid_index(&m.segment).is_some(), "{} sits on {} which has no solid", m.marker, m.segment);
        }
        // Left and right mirror each other.
        for m in set.markers.iter().filter(|m| m.marker.starts_with('L')) {
            let right = set.marker(&m.marker.replacen('L', "R", 1)).unwrap();
            assert_eq!(right.joint, m.joint.replacen("l_", "r_", 1));
            assert_eq!(right.segment, m.segment.replacen("l_", "r_", 1));
        }
    }

    #[test]
    fn landmark_roles_take_their_side_from_the_joint_or_the_side_key() {
        let text = "[markers]\n\
            RASI = { segment = \"pelvis\", joint = \"sacroiliac\", landmark = \"asis\", side = \"right\" }\n\
            SACR = { segment = \"pelvis\", joint = \"sacroiliac\", landmark = \"sacrum\" }\n\
            LMKN = { segment = \"l_thigh\", joint = \"l_knee\", landmark = \"medial_femoral_epicondyle\", static_only = true }\n\
            LTHI = { segment = \"l_thigh\", joint = \"l_hip\" }\n";
        let set = MarkerSet::parse(Path::new("m.toml"), text).unwrap();
        let role = |m: &str| set.marker(m).unwrap().landmark;
        assert_eq!(role("RASI"), Some(LandmarkRole { landmark: Landmark::Asis, side: Some(Side::Right) }));
        assert_eq!(role("SACR"), Some(LandmarkRole { landmark: Landmark::Sacrum, side: None }));
        assert_eq!(role("LMKN"), Some(LandmarkRole { landmark: Landmark::MedialFemoralEpicondyle, side: Some(Side::Left) }));
        assert_eq!(role("LTHI"), None);
        assert!(set.marker("LMKN").unwrap().static_only && !set.marker("LTHI").unwrap().static_only);
        assert_eq!(set.landmark_markers(Landmark::Asis, Some(Side::Right)).len(), 1);
        let bad = |entry: &str| MarkerSet::parse(Path::new("m.toml"), &format!("[markers]\nA = {{ {entry} }}\n")).unwrap_err().to_string();
        assert!(bad("segment = \"pelvis\", joint = \"sacroiliac\", landmark = \"asis\"")
            .contains("field `markers.A.side`: landmark `asis` needs a side"));
        assert!(bad("segment = \"l_thigh\", joint = \"l_knee\", landmark = \"knee\"")
            .contains("field `markers.A.landmark`: unknown landmark `knee`"));
        assert!(bad("segment = \"l_thigh\", joint = \"l_knee\", landmark = \"lateral_malleolus\", side = \"right\"")
            .contains("contradicts the joint `l_knee`"));
        assert!(bad("segment = \"l_thigh\", joint = \"l_knee\", static_only = 1").contains("field `markers.A.static_only`"));
        assert!(bad("segment = \"l_thigh\", joint = \"l_knee\", landmrk = \"asis\"").contains("field `markers.A.landmrk`: unknown key"));
        for (name, landmark) in Landmark::NAMES {
            assert_eq!(Landmark::parse(name), Some(landmark));
            assert_eq!(serde_json::to_value(landmark).unwrap(), name);
        }
    }

    #[test]
    fn bad_marker_sets_name_the_field() {
        let e = MarkerSet::parse(Path::new("m.toml"), "[markers]\nA = { segment = \"s\", joint = \"elbow\" }\n").unwrap_err();
        assert_eq!(e.to_string(), "m.toml: field `markers.A.joint`: `elbow` is not one of the 20 H-Anim joint names of take-format.md");
        let text =
            "[markers]\nA = { segment = \"s\", joint = \"l_elbow\" }\n[segments.s]\nkind = \"forearm\"\nfrom = [\"A\"]\nto = [\"B\"]\n";
        let e = MarkerSet::parse(Path::new("m.toml"), text).unwrap_err();
        assert_eq!(e.to_string(), "m.toml: field `segments.s.to`: `B` is not a marker of [markers]");
        let e = MarkerSet::parse(Path::new("m.toml"), "[markers\n").unwrap_err();
        assert!(e.to_string().starts_with("m.toml:1:"), "{e}");
        let e = MarkerSet::parse(Path::new("m.toml"), &text.replace("forearm", "tail")).unwrap_err();
        assert!(e.to_string().contains("unknown kind `tail`"), "{e}");
    }
}
