//! Acclaim ASF skeleton files, and a subject skeleton scaled from one (the synthetic subjects of
//! the calibration test bench; Herda et al. 2000, §3.1: the generic skeleton "scaled to conform
//! the performer's anatomy", Figure 3(b)).
//!
//! In: the text of an `.asf` file (e.g. the CMU database's `135.asf`): `:units` (`length L` means
//! one file unit is 1/L inch, so lengths in mm are `value * 25.4 / L`), `:root`, `:bonedata` (per
//! bone: `name`, unit `direction` in the file's global frame, `length`, `axis`, `dof`, `limits`)
//! and `:hierarchy` (`parent child child ...` lines). Out: an [`AsfSkeleton`], and
//! [`subject_from_asf`]: the H-Anim template with every bone rescaled to the ASF subject.
//!
//! Scaling keeps the template's bone directions and rescales each template bone (the offset of a
//! joint from its parent) by one factor, chosen so that the template segment has the ASF
//! subject's size. ASF files from Vicon BodyBuilder / the CMU database are Y up with +X to the
//! subject's left; "lateral" below is a bone vector's |x| and "height" its y, in mm:
//!
//! | template bones (child joints) | ASF bones | what is matched |
//! |---|---|---|
//! | `l_hip` (`r_hip`) | `lhipjoint` (`rhipjoint`) | lateral offset of the hip joint from the pelvis centre |
//! | `sacroiliac` | — | mean of the two hip factors |
//! | `l_knee` | `lfemur` | thigh length |
//! | `l_talocrural` | `ltibia` | shank length |
//! | `l_subtalar`, `l_midtarsal`, `l_metatarsal` | `lfoot` | ankle to toe-joint distance |
//! | `vl5` … `vt1` (root to the clavicles' base) | `lowerback`, `upperback`, `thorax` | height of vt1 (the thorax's end, where the clavicles start) above the hip joints |
//! | `vc7` … `skullbase`, and the head above it | `lowerneck`, `upperneck`, `head` | height from vt1 to the top of the head |
//! | `l_sternoclavicular`, `l_acromioclavicular`, `l_shoulder` | `lclavicle` | lateral offset of the shoulder joint from vt1 |
//! | `l_elbow` | `lhumerus` | upper-arm length |
//! | `l_radiocarpal` | `lradius` + `lwrist` | forearm length |
//!
//! Right-side bones likewise. Why these: the two models put the pelvis, neck and head joints at
//! different levels (the CMU root is 89 mm above its hip joints, our pelvis centre 52.5 mm), so
//! the trunk is matched by the heights of levels both share (hip joints, the clavicles' base, the
//! top of the head) rather than bone by bone; widths by the lateral components, which is what a
//! calibration measures (hip and shoulder width); the limbs bone for bone. The forearm is `lradius`
//! plus `lwrist`: in these files `lwrist` is the distal forearm carrying its twist (`dof ry`), the
//! hand starts at `lhand`; on CMU take 135_02 the elbow marker is about 300 mm from the wrist-bar
//! centre, which the radius alone (178 mm) cannot reach. Template joints in none of these groups
//! scale with the mean factor of the others. The stature is the subject's height from the floor
//! (the template's floor clearance of its lowest joint, scaled with that joint's bone) to the top of
//! the head; the root's rest position scales with the stature (as [`Skeleton::scaled`] does), so in
//! [`skelcap_engine::skeleton::Pose::rest`] the feet need not touch the floor exactly.

use std::fmt;
use std::path::{Path, PathBuf};

use glam::DVec3;

use skelcap_engine::skeleton::{Anthropometry, SegmentLength, Skeleton, SkeletonError};

/// Millimetres per inch.
const MM_PER_INCH: f64 = 25.4;

/// Errors of ASF files and of scaling a template to one.
#[derive(Debug, thiserror::Error)]
pub enum AsfError {
    #[error("{}: cannot read: {cause}", path.display())]
    Io { path: PathBuf, cause: std::io::Error },
    #[error("{}{}: {message}", path.display(), LineSuffix(*line))]
    Syntax { path: PathBuf, line: Option<usize>, message: String },
    #[error("{}: bone `{bone}` ({needed}): {problem}", path.display())]
    Mapping { path: PathBuf, bone: String, needed: &'static str, problem: String },
    #[error("{}: scaling the template: {source}", path.display())]
    Template { path: PathBuf, source: Box<SkeletonError> },
}

/// Formats an optional 1-based line number as `:N`.
struct LineSuffix(Option<usize>);
impl fmt::Display for LineSuffix {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0 {
            Some(n) => write!(f, ":{n}"),
            None => Ok(()),
        }
    }
}

/// The `:root` section.
#[derive(Debug, Clone, PartialEq)]
pub struct AsfRoot {
    /// Channel order of the root's motion, e.g. `TX TY TZ RX RY RZ`.
    pub order: Vec<String>,
    /// Euler order of `orientation`, e.g. `XYZ`.
    pub axis: String,
    /// Root position, file units.
    pub position: DVec3,
    /// Root orientation, file angle units.
    pub orientation: DVec3,
}

/// One `begin … end` block of `:bonedata`.
#[derive(Debug, Clone, PartialEq)]
pub struct AsfBone {
    pub id: Option<u32>,
    pub name: String,
    /// Unit direction from the bone's start to its end in the file's global frame.
    pub direction: DVec3,
    /// Length in file units.
    pub length: f64,
    /// Orientation of the bone's local frame (file angle units), and its Euler order.
    pub axis: DVec3,
    pub axis_order: String,
    /// Degrees of freedom (`rx`, `ry`, `rz`, `tx`, … `l`), in file order.
    pub dofs: Vec<String>,
    /// `[min, max]` per DOF (file angle units); empty when the file gives none.
    pub limits: Vec<[f64; 2]>,
    /// Index of the parent bone; `None` when the bone hangs from the root.
    pub parent: Option<usize>,
    /// Line of the bone's `begin`, for messages.
    pub line: usize,
}

/// A parsed ASF skeleton.
#[derive(Debug, Clone, PartialEq)]
pub struct AsfSkeleton {
    /// The file it came from (for messages).
    pub path: PathBuf,
    /// `:name`.
    pub name: String,
    /// Millimetres per file length unit (`25.4 / L` for `:units length L`).
    pub mm_per_unit: f64,
    /// `:units angle deg` (true, the default) or `rad`.
    pub angles_in_degrees: bool,
    pub root: AsfRoot,
    /// Bones in file order.
    pub bones: Vec<AsfBone>,
}

impl AsfSkeleton {
    /// Read an ASF file.
    pub fn read(path: &Path) -> Result<Self, AsfError> {
        let text = std::fs::read_to_string(path).map_err(|cause| AsfError::Io { path: path.to_path_buf(), cause })?;
        Self::parse(path, &text)
    }

    /// Parse the text of an ASF file; `path` names it in errors.
    pub fn parse(path: &Path, text: &str) -> Result<Self, AsfError> {
        Parser::new(path, text).parse()
    }

    /// The bone of this name.
    pub fn bone(&self, name: &str) -> Option<&AsfBone> {
        self.bones.iter().find(|b| b.name == name)
    }

    /// A bone's length in mm.
    pub fn length_mm(&self, bone: &AsfBone) -> f64 {
        bone.length * self.mm_per_unit
    }

    /// A bone's vector (start to end) in the file's global frame, mm.
    pub fn vector_mm(&self, bone: &AsfBone) -> DVec3 {
        bone.direction * self.length_mm(bone)
    }
}

/// Line-by-line ASF reader.
struct Parser<'a> {
    path: &'a Path,
    /// (1-based line number, tokens) of every non-empty, non-comment line.
    lines: Vec<(usize, Vec<&'a str>)>,
    at: usize,
}

impl<'a> Parser<'a> {
    fn new(path: &'a Path, text: &'a str) -> Self {
        let lines = text
            .lines()
            .enumerate()
            .filter_map(|(i, line)| {
                let line = line.split('#').next().unwrap_or("");
                let tokens: Vec<&str> = line.split_whitespace().collect();
                (!tokens.is_empty()).then_some((i + 1, tokens))
            })
            .collect();
        Self { path, lines, at: 0 }
    }

    fn error(&self, line: usize, message: impl Into<String>) -> AsfError {
        AsfError::Syntax { path: self.path.to_path_buf(), line: Some(line), message: message.into() }
    }

    fn number(&self, line: usize, what: &str, token: Option<&&str>) -> Result<f64, AsfError> {
        let token = token.ok_or_else(|| self.error(line, format!("`{what}`: a number is missing")))?;
        token.parse::<f64>().map_err(|_| self.error(line, format!("`{what}`: `{token}` is not a number")))
    }

    fn vector(&self, line: usize, what: &str, tokens: &[&str]) -> Result<DVec3, AsfError> {
        let v = [0, 1, 2].map(|k| self.number(line, what, tokens.get(k)));
        let [x, y, z] = v;
        let v = DVec3::new(x?, y?, z?);
        if !v.is_finite() {
            return Err(self.error(line, format!("`{what}`: must be 3 finite numbers")));
        }
        Ok(v)
    }

    /// Lines up to the next `:keyword` line.
    fn section_body(&mut self) -> Vec<(usize, Vec<&'a str>)> {
        let start = self.at;
        while self.at < self.lines.len() && !self.lines[self.at].1[0].starts_with(':') {
            self.at += 1;
        }
        self.lines[start..self.at].to_vec()
    }

    fn parse(mut self) -> Result<AsfSkeleton, AsfError> {
        let mut name = String::new();
        let mut mm_per_unit = MM_PER_INCH; // `length 1.0`, the Acclaim default
        let mut angles_in_degrees = true;
        let mut root = AsfRoot { order: Vec::new(), axis: "XYZ".into(), position: DVec3::ZERO, orientation: DVec3::ZERO };
        let mut bones: Vec<AsfBone> = Vec::new();
        let mut hierarchy: Vec<(usize, Vec<&str>)> = Vec::new();
        let (mut saw_bonedata, mut saw_hierarchy) = (false, false);
        while self.at < self.lines.len() {
            let (line, tokens) = self.lines[self.at].clone();
            self.at += 1;
            let keyword = tokens[0];
            if !keyword.starts_with(':') {
                return Err(self.error(line, format!("`{keyword}` outside any section (expected a `:keyword`)")));
            }
            match keyword {
                ":name" => name = tokens[1..].join(" "),
                ":units" => {
                    let mut inline = tokens[1..].to_vec();
                    let body = self.section_body();
                    let mut entries: Vec<(usize, Vec<&str>)> = Vec::new();
                    if !inline.is_empty() {
                        entries.push((line, std::mem::take(&mut inline)));
                    }
                    entries.extend(body);
                    for (l, t) in entries {
                        match t[0] {
                            "length" => {
                                let value = self.number(l, "length", t.get(1))?;
                                if !(value.is_finite() && value > 0.0) {
                                    return Err(self.error(l, format!("`length`: must be a positive scale, got {value}")));
                                }
                                mm_per_unit = MM_PER_INCH / value;
                            }
                            "angle" => {
                                angles_in_degrees = match t.get(1).map(|s| s.to_ascii_lowercase()).as_deref() {
                                    Some("deg") | Some("degree") | Some("degrees") => true,
                                    Some("rad") | Some("radian") | Some("radians") => false,
                                    other => return Err(self.error(l, format!("`angle`: expected deg or rad, got {other:?}"))),
                                }
                            }
                            _ => {} // mass and vendor entries do not affect the geometry
                        }
                    }
                }
                ":root" => {
                    for (l, t) in self.section_body() {
                        match t[0] {
                            "order" => root.order = t[1..].iter().map(|s| s.to_string()).collect(),
                            "axis" => root.axis = t.get(1).map(|s| s.to_string()).unwrap_or_default(),
                            "position" => root.position = self.vector(l, "position", &t[1..])?,
                            "orientation" => root.orientation = self.vector(l, "orientation", &t[1..])?,
                            other => return Err(self.error(l, format!("unknown `:root` entry `{other}`"))),
                        }
                    }
                }
                ":bonedata" => {
                    saw_bonedata = true;
                    let body = self.section_body();
                    let mut i = 0;
                    while i < body.len() {
                        let (l, t) = &body[i];
                        if t[0] != "begin" {
                            return Err(self.error(*l, format!("expected `begin` of a bone, got `{}`", t[0])));
                        }
                        let end = body[i + 1..]
                            .iter()
                            .position(|(_, t)| t[0] == "end")
                            .map(|p| i + 1 + p)
                            .ok_or_else(|| self.error(*l, "bone block without `end`"))?;
                        let bone = self.bone(*l, &body[i + 1..end])?;
                        if bones.iter().any(|b| b.name == bone.name) {
                            return Err(self.error(*l, format!("bone `{}` is defined twice", bone.name)));
                        }
                        bones.push(bone);
                        i = end + 1;
                    }
                }
                ":hierarchy" => {
                    saw_hierarchy = true;
                    for (l, t) in self.section_body() {
                        if t[0] != "begin" && t[0] != "end" {
                            hierarchy.push((l, t));
                        }
                    }
                }
                // :version, :documentation, vendor sections: nothing for the geometry.
                _ => {
                    self.section_body();
                }
            }
        }
        let last = self.lines.last().map(|(l, _)| *l).unwrap_or(1);
        if !saw_bonedata || bones.is_empty() {
            return Err(self.error(last, "no `:bonedata` bones"));
        }
        if !saw_hierarchy {
            return Err(self.error(last, "no `:hierarchy` section"));
        }
        let mut has_parent = vec![false; bones.len()];
        for (l, t) in &hierarchy {
            let parent = match t[0] {
                "root" => None,
                name => Some(bones.iter().position(|b| b.name == name).ok_or_else(|| self.error(*l, format!("unknown bone `{name}`")))?),
            };
            for child in &t[1..] {
                let c = bones.iter().position(|b| b.name == *child).ok_or_else(|| self.error(*l, format!("unknown bone `{child}`")))?;
                if has_parent[c] {
                    return Err(self.error(*l, format!("bone `{child}` is given a second parent")));
                }
                if parent == Some(c) {
                    return Err(self.error(*l, format!("bone `{child}` is its own parent")));
                }
                has_parent[c] = true;
                bones[c].parent = parent;
            }
        }
        if let Some(b) = bones.iter().zip(&has_parent).find(|(_, has)| !**has).map(|(b, _)| b) {
            return Err(self.error(b.line, format!("bone `{}` is not in `:hierarchy`", b.name)));
        }
        // Every chain of parents must reach the root.
        for (i, bone) in bones.iter().enumerate() {
            let (mut j, mut steps) = (Some(i), 0);
            while let Some(k) = j {
                steps += 1;
                if steps > bones.len() {
                    return Err(self.error(bone.line, format!("bone `{}` is on a cycle of parents that never reaches the root", bone.name)));
                }
                j = bones[k].parent;
            }
        }
        Ok(AsfSkeleton { path: self.path.to_path_buf(), name, mm_per_unit, angles_in_degrees, root, bones })
    }

    /// The lines between a bone's `begin` (on line `begin`) and `end`.
    fn bone(&self, begin: usize, lines: &[(usize, Vec<&str>)]) -> Result<AsfBone, AsfError> {
        let mut bone = AsfBone {
            id: None,
            name: String::new(),
            direction: DVec3::ZERO,
            length: f64::NAN,
            axis: DVec3::ZERO,
            axis_order: "XYZ".into(),
            dofs: Vec::new(),
            limits: Vec::new(),
            parent: None,
            line: begin,
        };
        let mut in_limits = false;
        for (l, t) in lines {
            let l = *l;
            if in_limits && t[0].starts_with('(') {
                bone.limits.push(self.limit(l, t)?);
                continue;
            }
            in_limits = false;
            match t[0] {
                "id" => {
                    let id = t.get(1).and_then(|s| s.parse::<u32>().ok());
                    bone.id = Some(id.ok_or_else(|| self.error(l, "`id`: expected a whole number"))?);
                }
                "name" => bone.name = t.get(1).map(|s| s.to_string()).ok_or_else(|| self.error(l, "`name`: missing"))?,
                "direction" => bone.direction = self.vector(l, "direction", &t[1..])?,
                "length" => {
                    bone.length = self.number(l, "length", t.get(1))?;
                    if !(bone.length.is_finite() && bone.length >= 0.0) {
                        return Err(self.error(l, format!("`length`: must be a finite length >= 0, got {}", bone.length)));
                    }
                }
                "axis" => {
                    bone.axis = self.vector(l, "axis", &t[1..])?;
                    bone.axis_order = t.get(4).map(|s| s.to_string()).unwrap_or_else(|| "XYZ".into());
                }
                "dof" => bone.dofs = t[1..].iter().map(|s| s.to_string()).collect(),
                "limits" => {
                    in_limits = true;
                    bone.limits.push(self.limit(l, &t[1..])?);
                }
                _ => {} // bodymass, cofmass and vendor entries
            }
        }
        if bone.name.is_empty() {
            return Err(self.error(begin, "bone without a `name`"));
        }
        let named = |problem: &str| self.error(begin, format!("bone `{}`: {problem}", bone.name));
        if bone.length.is_nan() {
            return Err(named("`length` missing"));
        }
        let norm = bone.direction.length();
        if norm < 1e-9 && bone.length > 0.0 {
            return Err(named("`direction` missing or zero"));
        }
        if norm >= 1e-9 {
            bone.direction /= norm;
        }
        if !bone.limits.is_empty() && bone.limits.len() != bone.dofs.len() {
            return Err(named(&format!("{} `limits` for {} `dof`", bone.limits.len(), bone.dofs.len())));
        }
        Ok(bone)
    }

    /// `(min max)`, possibly split over tokens like `(-160.0` `20.0)`.
    fn limit(&self, line: usize, tokens: &[&str]) -> Result<[f64; 2], AsfError> {
        let joined = tokens.join(" ");
        let inner = joined.trim().trim_start_matches('(').trim_end_matches(')');
        let values: Vec<&str> = inner.split_whitespace().collect();
        if values.len() != 2 {
            return Err(self.error(line, format!("`limits`: expected (min max), got `{joined}`")));
        }
        let lo = self.number(line, "limits", values.first())?;
        let hi = self.number(line, "limits", values.get(1))?;
        if lo.is_nan() || hi.is_nan() || lo > hi {
            return Err(self.error(line, format!("`limits`: ({lo} {hi}) is not a range")));
        }
        Ok([lo, hi])
    }
}

/// The template `template` scaled to the subject of `asf` (see the module doc for the mapping).
pub fn subject_from_asf(template: &Skeleton, asf: &AsfSkeleton) -> Result<Skeleton, AsfError> {
    let path = asf.path.as_path();
    let template_error = |source: SkeletonError| AsfError::Template { path: path.to_path_buf(), source: Box::new(source) };
    let joint = |name: &str| template.require_joint(name).map_err(template_error);
    let bone = |name: &str, needed: &'static str| {
        asf.bone(name).ok_or_else(|| AsfError::Mapping {
            path: path.to_path_buf(),
            bone: name.to_string(),
            needed,
            problem: "not in the file".into(),
        })
    };
    let unusable = |name: &str, needed: &'static str, problem: String| AsfError::Mapping {
        path: path.to_path_buf(),
        bone: name.to_string(),
        needed,
        problem,
    };
    // The factor must be a usable scale: the ASF length over a template length.
    let ratio = |asf_mm: f64, template_mm: f64, name: &str, needed: &'static str| {
        let f = asf_mm / template_mm;
        if f.is_finite() && f > 0.0 {
            Ok(f)
        } else {
            Err(unusable(name, needed, format!("gives {asf_mm:.1} mm for a template segment of {template_mm:.1} mm")))
        }
    };
    let joints = template.joints();
    let mut factor: Vec<Option<f64>> = vec![None; joints.len()];
    // The bones from `a` down to its descendant `b`.
    let chain = |a: usize, b: usize| template.path(a, b).1;
    let sum_offsets = |bones: &[usize]| bones.iter().map(|&j| joints[j].offset).sum::<DVec3>();

    let root = 0;
    let sacroiliac = joint("sacroiliac")?;
    let vt1 = joint("vt1")?;
    let skullbase = joint("skullbase")?;
    let mut hip_drops = Vec::new();
    for side in ["l", "r"] {
        let hip = joint(&format!("{side}_hip"))?;
        let hip_bone = bone(&format!("{side}hipjoint"), "hip width")?;
        let lateral = asf.vector_mm(hip_bone).x.abs();
        factor[hip] = Some(ratio(lateral, joints[hip].offset.x.abs(), &hip_bone.name, "hip width")?);
        hip_drops.push(-asf.vector_mm(hip_bone).y);

        let knee = joint(&format!("{side}_knee"))?;
        let femur = bone(&format!("{side}femur"), "thigh")?;
        factor[knee] = Some(ratio(asf.length_mm(femur), template.bone_length(knee), &femur.name, "thigh")?);
        let ankle = joint(&format!("{side}_talocrural"))?;
        let tibia = bone(&format!("{side}tibia"), "shank")?;
        factor[ankle] = Some(ratio(asf.length_mm(tibia), template.bone_length(ankle), &tibia.name, "shank")?);
        let toe = joint(&format!("{side}_metatarsal"))?;
        let foot = bone(&format!("{side}foot"), "foot")?;
        let foot_bones = chain(ankle, toe);
        let f = ratio(asf.length_mm(foot), sum_offsets(&foot_bones).length(), &foot.name, "foot")?;
        foot_bones.iter().for_each(|&j| factor[j] = Some(f));

        let shoulder = joint(&format!("{side}_shoulder"))?;
        let clavicle = bone(&format!("{side}clavicle"), "shoulder width")?;
        let girdle = chain(vt1, shoulder);
        let f = ratio(asf.vector_mm(clavicle).x.abs(), sum_offsets(&girdle).x.abs(), &clavicle.name, "shoulder width")?;
        girdle.iter().for_each(|&j| factor[j] = Some(f));
        let elbow = joint(&format!("{side}_elbow"))?;
        let humerus = bone(&format!("{side}humerus"), "upper arm")?;
        factor[elbow] = Some(ratio(asf.length_mm(humerus), template.bone_length(elbow), &humerus.name, "upper arm")?);
        let wrist = joint(&format!("{side}_radiocarpal"))?;
        let radius = bone(&format!("{side}radius"), "forearm")?;
        let distal = bone(&format!("{side}wrist"), "forearm")?;
        let forearm = asf.length_mm(radius) + asf.length_mm(distal);
        factor[wrist] = Some(ratio(forearm, template.bone_length(wrist), &radius.name, "forearm")?);
    }
    let hips = [joint("l_hip")?, joint("r_hip")?];
    let pelvis = hips.iter().filter_map(|&h| factor[h]).sum::<f64>() / 2.0;
    factor[sacroiliac] = Some(pelvis);

    // Trunk: vt1's height above the hip joints (mean of the two sides).
    let trunk = chain(root, vt1);
    let mut trunk_height = 0.0;
    for name in ["lowerback", "upperback", "thorax"] {
        trunk_height += asf.vector_mm(bone(name, "trunk height")?).y;
    }
    trunk_height += hip_drops.iter().sum::<f64>() / 2.0;
    let subject_hip_drop =
        hips.iter().map(|&h| -(joints[sacroiliac].offset.z * pelvis + joints[h].offset.z * factor[h].unwrap_or(1.0))).sum::<f64>() / 2.0;
    let f = ratio(trunk_height - subject_hip_drop, sum_offsets(&trunk).z, "thorax", "trunk height")?;
    trunk.iter().for_each(|&j| factor[j] = Some(f));

    // Neck and head: vt1 to the top of the head.
    let neck = chain(vt1, skullbase);
    let template_head_mm = template.stature_mm() - template.rest_positions()[skullbase].z;
    if template_head_mm <= 0.0 {
        return Err(unusable("head", "head height", format!("the template's skullbase is above its stature ({template_head_mm:.1} mm)")));
    }
    let mut head_height = 0.0;
    for name in ["lowerneck", "upperneck", "head"] {
        head_height += asf.vector_mm(bone(name, "neck and head height")?).y;
    }
    let head_factor = ratio(head_height, sum_offsets(&neck).z + template_head_mm, "head", "neck and head height")?;
    neck.iter().for_each(|&j| factor[j] = Some(head_factor));

    // Joints outside the table scale with the mean of the others.
    let mapped: Vec<f64> = factor.iter().skip(1).flatten().copied().collect();
    let mean = mapped.iter().sum::<f64>() / mapped.len().max(1) as f64;
    let factor: Vec<f64> = factor.iter().map(|f| f.unwrap_or(mean)).collect();

    // Stature: floor (the template's clearance of its lowest joint, scaled with that joint's
    // bone) to the top of the head, in the rest pose.
    let mut rest = Vec::with_capacity(joints.len());
    for (j, joint) in joints.iter().enumerate() {
        let p = joint.parent.map_or(DVec3::ZERO, |p: usize| rest[p] + joint.offset * factor[j]);
        rest.push(p);
    }
    let template_rest = template.rest_positions();
    let (lowest, _) = template_rest
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.z.total_cmp(&b.1.z))
        .ok_or_else(|| unusable("root", "stature", "the template has no joints".into()))?;
    let clearance = template_rest[lowest].z.max(0.0) * factor[lowest];
    let floor = rest.iter().map(|p| p.z).fold(f64::INFINITY, f64::min) - clearance;
    let stature = rest[skullbase].z + template_head_mm * head_factor - floor;

    let measured: Vec<SegmentLength> = joints
        .iter()
        .enumerate()
        .filter_map(|(j, joint)| {
            let parent = joint.parent?;
            let length_mm = template.bone_length(j) * factor[j];
            (length_mm > 0.0).then(|| SegmentLength { from: joints[parent].name.clone(), to: joint.name.clone(), length_mm })
        })
        .collect();
    // Every bone is measured, so no table entry is left to apply.
    let table = Anthropometry { source: format!("ASF {}", path.display()), segments: Vec::new() };
    template.scaled(&table, &measured, Some(stature)).map_err(template_error)
}

#[cfg(test)]
mod tests {
    use super::*;

    const SMALL: &str = "\
# test file
:version 1.10
:name VICON
:units
  mass 1.0
  length 0.45
  angle deg
:documentation
   free text : with a colon
:root
   order TX TY TZ RX RY RZ
   axis XYZ
   position 0 0 0
   orientation 0 0 0
:bonedata
  begin
     id 1
     name lfemur
     direction 0.34202 -0.939693 0
     length 7.12796
     axis 0 0 20  XYZ
    dof rx ry rz
    limits (-160.0 20.0)
           (-70.0 70.0)
           (-60.0 70.0)
  end
  begin
     id 2
     name ltibia
     direction 0 -1 0
     length 7.5
     axis 0 0 20 XYZ
    dof rx
    limits (-10.0 170.0)
  end
:hierarchy
  begin
    root lfemur
    lfemur ltibia
  end
";

    #[test]
    fn parses_units_bones_limits_and_hierarchy() {
        let asf = AsfSkeleton::parse(Path::new("s.asf"), SMALL).unwrap();
        assert_eq!(asf.name, "VICON");
        assert!((asf.mm_per_unit - 25.4 / 0.45).abs() < 1e-12);
        assert_eq!(asf.bones.len(), 2);
        let femur = asf.bone("lfemur").unwrap();
        assert_eq!((femur.id, femur.parent, femur.line), (Some(1), None, 16));
        assert!((asf.length_mm(femur) - 7.12796 * 25.4 / 0.45).abs() < 1e-9);
        assert_eq!(femur.limits, vec![[-160.0, 20.0], [-70.0, 70.0], [-60.0, 70.0]]);
        assert_eq!(femur.dofs, vec!["rx", "ry", "rz"]);
        assert!((femur.direction.length() - 1.0).abs() < 1e-12);
        assert_eq!(asf.bone("ltibia").unwrap().parent, Some(0));
        assert_eq!(asf.root.order.len(), 6);
    }

    #[test]
    fn errors_name_the_file_line_and_problem() {
        let cases = [
            (SMALL.replace("length 7.5", "length x"), "s.asf:31: `length`: `x` is not a number"),
            (SMALL.replace("lfemur ltibia", "lfemur lknee"), "s.asf:39: unknown bone `lknee`"),
            (SMALL.replace("    lfemur ltibia\n", ""), "s.asf:27: bone `ltibia` is not in `:hierarchy`"),
            (SMALL.replace("           (-60.0 70.0)\n", ""), "s.asf:16: bone `lfemur`: 2 `limits` for 3 `dof`"),
            (SMALL.replace("length 0.45", "length -1"), "s.asf:6: `length`: must be a positive scale, got -1"),
            (SMALL.replace("root lfemur", "root lfemur ltibia"), "s.asf:39: bone `ltibia` is given a second parent"),
        ];
        for (text, expected) in cases {
            let e = AsfSkeleton::parse(Path::new("s.asf"), &text).unwrap_err().to_string();
            assert_eq!(e, expected);
        }
        let e = subject_from_asf(&Skeleton::default_template().unwrap(), &AsfSkeleton::parse(Path::new("s.asf"), SMALL).unwrap());
        assert_eq!(e.unwrap_err().to_string(), "s.asf: bone `lhipjoint` (hip width): not in the file");
    }
}
