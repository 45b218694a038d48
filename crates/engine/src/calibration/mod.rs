//! Subject calibration from a gym take: skeleton initialisation and global fitting (§3.1.3-3.1.4,
//! with the rigid marker offsets of §4.3.5).
//!
//! In: labeled gym trajectories (mm), each marker's label joint, the generic skeleton template and
//! its anthropometric table. Out: a [`Calibration`]: the skeleton scaled to the performer, the
//! marker model (per marker: its joint sphere radius, and its rigid offset in the segment that
//! carries it, with their spreads), and the fitted posture of every frame.
//!
//! Steps, as in the paper:
//! 1. **Joint localisation** (§3.1.2, [`locate_joints_in_body_parts`]): the 13 key joints per frame.
//! 2. **Skeleton initialisation** (§3.1.3): median distances between located joints give the limb
//!    lengths; beyond the paper, the feet past the ankles and the neck, which no located joint
//!    bounds, are sized by their markers where these sit as the template places them
//!    ([`placement_measurements`]); the anthropometric table gives the rest ([`Skeleton::scaled`]). The ten active
//!    joints are fitted to the located centres frame by frame, each frame warm-started from the
//!    previous one.
//! 3. **Global fitting** (§3.1.4): initial marker-to-joint distances are the medians over those
//!    postures; every frame is refitted to the markers (spheres) and the located centres, with all
//!    joints active, the spine regulariser and joint limits; the final marker model is the median of
//!    the fitted distances. Beyond the paper, each marker's offset in the segment carrying it (its
//!    joint's segment or the parent's, whichever holds it more rigidly) is the median of its
//!    positions in that segment's frame.
//!
//! [`calibrate_take`] is the whole of §3.1 on a gym take, as `skelcap calibrate` and the
//! application's calibrate job run it: segmented gym tracking, these steps, and the refinement of
//! the rigid offsets ([`crate::calibration::rigid_offsets`]).

pub mod gym_tracking;
pub mod hinge_pair;
pub mod joint_localisation;
pub mod marker_model;
pub mod marker_pairs;
pub mod rigid_offsets;
pub mod static_trial;
pub mod statistics;
pub mod subject;

use glam::DVec3;

use crate::calibration::joint_localisation::{locate_joints_in_body_parts, JointFit, Localisation, LocalisationConfig, KEY_JOINTS, PELVIS};
use crate::calibration::marker_model::MarkerModel;
use crate::calibration::marker_pairs::{rigid_marker_pairs, MarkerPair, MarkerPairConfig};
use crate::calibration::rigid_offsets::median_offset;
use crate::calibration::statistics::{median, quantile};
use crate::io::trajectories::Trajectories;
use crate::skeleton::fitting::{FitConfig, FitError, Fitter, Target};
use crate::skeleton::kinematics::{forward_kinematics_into, JointFrames};
use crate::skeleton::{subject_markers, Anthropometry, Pose, RigidMarker, SegmentLength, Skeleton, SkeletonError};

/// Errors of a calibration.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    #[error("marker `{marker}` is labeled with joint `{joint}`, which the skeleton template lacks")]
    UnknownJoint { marker: String, joint: String },
    #[error("too few key joints located to scale the skeleton ({located} of 13; need the hips or shoulders and one limb): {detail}")]
    TooFewJoints { located: usize, detail: String },
    #[error("no frame has {needed} located key joints to start the fit: {detail}")]
    NoStartFrame { needed: usize, detail: String },
    #[error(transparent)]
    Skeleton(#[from] SkeletonError),
    #[error(transparent)]
    Fit(#[from] FitError),
}

/// Settings of the calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationConfig {
    pub localisation: LocalisationConfig,
    pub fit: FitConfig,
    /// Weight of a located joint centre in the global fit, relative to a marker (1): the centres
    /// hold the bones where spheres alone leave a marker free to slide.
    pub centre_weight: f64,
    /// Key joints a frame needs before the initial fit uses it.
    pub min_joints_per_frame: usize,
    /// A warm-started frame whose RMS residual exceeds this (mm) is fitted again from scratch
    /// and the better fit kept: a fast turn or kick (karate) can leave the previous frame's
    /// posture in another basin, and warm starts would then stay lost.
    pub restart_rms_mm: f64,
    /// Stiffness of the global fit's pull towards the previous frame's posture
    /// ([`FitConfig::posture_prior_mm_per_rad`]). Spheres leave a thigh's or forearm's turn about
    /// its bone free whenever the limb is straight, and the fit then spun it by tens of degrees
    /// in one frame where the truth barely turns (§4.3.4's spurious twisting). At 20 mm/rad those
    /// jumps are gone while the key joints move by a small fraction of a millimetre, and the fit
    /// converges in fewer iterations. Chosen on the skeleton-driven gym (see
    /// docs/experiments.md).
    pub posture_prior_mm_per_rad: f64,
    /// Most linear solves of a frame's global fit. On real soft tissue the sphere model leaves
    /// flat directions where the fit creeps on without changing the model, so frames run to
    /// whatever cap is set and the fit dominates the calibration's time. A cap of 30 stops them
    /// where further solves no longer change the key joints, bones or the capture the subject
    /// gives, while a looser convergence tolerance instead costs accuracy. Chosen on the CMU
    /// karate take's calibration frames and the skeleton-driven gym (see docs/experiments.md).
    pub global_fit_max_iterations: usize,
    /// The global fit's soft joint limits ([`FitConfig::limit_margin_rad`],
    /// [`FitConfig::soft_limit_mm_per_rad`]), as in capture. Real kicks go past the template's hip
    /// limits: with hard limits the fit leaves the pelvis and thigh markers behind; with a 30°
    /// zone at 30 mm/rad it follows them (see docs/experiments.md).
    pub global_fit_limit_margin_rad: f64,
    pub global_fit_soft_limit_mm_per_rad: f64,
    /// Which marker pairs the subject keeps as rigid (for capture's identification by partners).
    pub marker_pairs: MarkerPairConfig,
    /// Weight, relative to a marker's sphere (1), of the template's generic marker placement in
    /// the global fit, for the markers on segments the spheres leave free to turn
    /// (`generic_placements`: the foot beyond the ankle). A sphere about the ankle does not
    /// change as the foot turns, so the foot kept whatever heading the first frame gave it, and
    /// the rigid offsets were measured in that frame: the foot could point off to one side. A
    /// weak pull towards the generic placement sets the foot's heading while moving the rest of
    /// the body by well under a millimetre, and capture with the subjects it gives is as good.
    /// 0.1 was chosen on the skeleton-driven gym, the CMU karate take and the fast routine (see
    /// docs/experiments.md).
    pub generic_placement_weight: f64,
}

impl Default for CalibrationConfig {
    fn default() -> Self {
        Self {
            localisation: LocalisationConfig::default(),
            fit: FitConfig::default(),
            centre_weight: 1.0,
            min_joints_per_frame: 6,
            restart_rms_mm: 15.0,
            posture_prior_mm_per_rad: 20.0,
            global_fit_max_iterations: 30,
            global_fit_limit_margin_rad: crate::skeleton::fitting::SOFT_LIMIT_MARGIN_RAD,
            global_fit_soft_limit_mm_per_rad: crate::skeleton::fitting::SOFT_LIMIT_MM_PER_RAD,
            marker_pairs: MarkerPairConfig::default(),
            generic_placement_weight: 0.1,
        }
    }
}

/// A measured limb.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LimbLength {
    pub from: String,
    pub to: String,
    /// Median over frames, mm.
    pub length_mm: f64,
    /// Interquartile range over frames, mm: how well the take determined it.
    pub spread_mm: f64,
    pub frames: usize,
}

/// The result of a calibration.
#[derive(Debug, Clone)]
pub struct Calibration {
    pub skeleton: Skeleton,
    pub markers: Vec<MarkerModel>,
    pub limbs: Vec<LimbLength>,
    pub joint_fits: Vec<JointFit>,
    /// Fitted posture per frame (None where a frame could not be fitted).
    pub poses: Vec<Option<Pose>>,
    /// Per frame, RMS marker residual of the global fit against the final sphere model, mm.
    pub marker_rms_mm: Vec<Option<f64>>,
    pub localisation: Localisation,
    /// The marker pairs whose distance kept constant over the take.
    pub marker_pairs: Vec<MarkerPair>,
    /// The chains no located joint bounds that their markers sized ([`placement_measurements`]);
    /// the table sized the others.
    pub placed_segments: Vec<PlacedSegment>,
}

/// Index of `sacroiliac` in [`KEY_JOINTS`]. Its located "centre" (where pelvis and trunk turn
/// about each other) is reported, but the fit does not pull the skeleton's sacroiliac onto it: the
/// lumbar spine bends over several joints, so no single point is fixed in both segments; the
/// pelvis markers and the hips place the pelvis instead.
const SPINE_BASE: usize = 0;

/// Limbs measured between located key joints (§3.1.3: "the median distances between them").
const LIMBS: [(&str, &str); 12] = [
    ("l_hip", "l_knee"),
    ("l_knee", "l_talocrural"),
    ("r_hip", "r_knee"),
    ("r_knee", "r_talocrural"),
    ("l_shoulder", "l_elbow"),
    ("l_elbow", "l_radiocarpal"),
    ("r_shoulder", "r_elbow"),
    ("r_elbow", "r_radiocarpal"),
    ("l_hip", "r_hip"),
    ("l_shoulder", "r_shoulder"),
    ("l_hip", "l_shoulder"),
    ("r_hip", "r_shoulder"),
];

/// The segments the scaled skeleton is built from (§3.1.3), in the order they fix its bones:
/// 1. each hip's and each shoulder's distance from the body's midplane ([`side_widths`]), which
///    scales that side's hip bone and shoulder girdle (the widths then find nothing left to scale,
///    and scale them evenly where the midplane is unknown);
/// 2. the limbs and the widths, as measured;
/// 3. the pelvis (humanoid_root to sacroiliac, which no located joint spans) in proportion to the
///    hip width;
/// 4. the trunk: the mean of the two sides' hip–shoulder distances, which, the girdles and the
///    pelvis already fixed, scales the spine from vl5 to vt1. A gym's median frame stands up
///    straight (its spine bends in few frames), so the median is the upright spine's.
fn skeleton_measurements(template: &Skeleton, limbs: &[LimbLength], sides: &SideWidths) -> Vec<SegmentLength> {
    let segment = |from: &str, to: &str, length_mm: f64| SegmentLength { from: from.into(), to: to.into(), length_mm };
    let is_trunk = |l: &LimbLength| l.from.ends_with("_hip") && l.to.ends_with("_shoulder");
    let rest = template.rest_positions();
    let joint = |name: &str| template.joint_index(name);
    let mut measured = Vec::new();
    for (widths, from, to) in [(sides.hips_mm, "sacroiliac", "hip"), (sides.shoulders_mm, "vt1", "shoulder")] {
        let Some(widths) = widths else { continue };
        for (w, side) in widths.iter().zip(["l", "r"]) {
            let end = format!("{side}_{to}");
            let (Some(a), Some(b)) = (joint(from), joint(&end)) else { continue };
            let template_vector = rest[b] - rest[a];
            if template_vector.x.abs() > 1e-9 && *w > 0.0 {
                measured.push(segment(from, &end, template_vector.length() * w / template_vector.x.abs()));
            }
        }
    }
    measured.extend(limbs.iter().filter(|l| !is_trunk(l)).map(|l| segment(&l.from, &l.to, l.length_mm)));
    if let (Some(hip_width), Some(l), Some(r), Some(sacroiliac)) =
        (limbs.iter().find(|l| l.from == "l_hip" && l.to == "r_hip"), joint("l_hip"), joint("r_hip"), joint("sacroiliac"))
    {
        let factor = hip_width.length_mm / (rest[l] - rest[r]).length();
        measured.push(segment("humanoid_root", "sacroiliac", template.bone_length(sacroiliac) * factor));
    }
    let trunk: Vec<f64> = limbs.iter().filter(|l| is_trunk(l)).map(|l| l.length_mm).collect();
    if !trunk.is_empty() {
        measured.push(segment("l_hip", "l_shoulder", trunk.iter().sum::<f64>() / trunk.len() as f64));
    }
    measured
}

/// Per side (left, right), the median distance of a pair of located joints from the body's
/// midplane: the hips from the pelvis's, the shoulders from the thorax's (§3.1.3 measures widths;
/// a width split in two halves hides a subject whose joints sit unevenly, as CMU subject 135's
/// clavicles do by 6%).
///
/// The pelvis's midplane bisects its mirror pairs (markers labeled with the pelvis whose names
/// differ only in a leading `L`/`R`, over the iliac spines); the thorax's is the plane through its
/// midline markers (labeled with the spine above the pelvis, names without a side: the spinous
/// processes, the sternum), fitted per frame. `None` for a pair when a body lacks such markers or
/// its joints were not located in `min_frames` frames.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct SideWidths {
    hips_mm: Option<[f64; 2]>,
    shoulders_mm: Option<[f64; 2]>,
}

fn side_widths(trajectories: &Trajectories, marker_joints: &[String], localisation: &Localisation, min_frames: usize) -> SideWidths {
    let names = &trajectories.marker_names;
    let key = |name: &str| Localisation::key_index(name).expect("key joint");
    let side_of = |name: &str| match name.as_bytes() {
        [b'L', c, ..] if c.is_ascii_uppercase() => Some(0),
        [b'R', c, ..] if c.is_ascii_uppercase() => Some(1),
        _ => None,
    };
    let pelvis = |m: usize| PELVIS.contains(&marker_joints[m].as_str());
    let mirror_pairs: Vec<(usize, usize)> = (0..names.len())
        .filter(|&l| pelvis(l) && side_of(&names[l]) == Some(0))
        .filter_map(|l| {
            (0..names.len()).find(|&r| pelvis(r) && side_of(&names[r]) == Some(1) && names[r][1..] == names[l][1..]).map(|r| (l, r))
        })
        .collect();
    let midline: Vec<usize> =
        (0..names.len()).filter(|&m| THORAX_JOINTS.contains(&marker_joints[m].as_str()) && side_of(&names[m]).is_none()).collect();
    let (hips, shoulders) = ([key("l_hip"), key("r_hip")], [key("l_shoulder"), key("r_shoulder")]);
    let mut hip_widths: [Vec<f64>; 2] = Default::default();
    let mut shoulder_widths: [Vec<f64>; 2] = Default::default();
    let position = |f: usize, m: usize| trajectories.get(f, m).map(|s| s.position);
    for (f, centres) in localisation.centres.iter().enumerate() {
        if let (Some(l), Some(r)) = (centres[hips[0]], centres[hips[1]]) {
            let present: Vec<(DVec3, DVec3)> = mirror_pairs.iter().filter_map(|&(a, b)| Some((position(f, a)?, position(f, b)?))).collect();
            if present.len() >= 2 {
                let normal = present.iter().map(|(a, b)| *a - *b).sum::<DVec3>().normalize_or_zero();
                let point = present.iter().map(|(a, b)| 0.5 * (*a + *b)).sum::<DVec3>() / present.len() as f64;
                hip_widths[0].push((l - point).dot(normal));
                hip_widths[1].push((point - r).dot(normal));
            }
        }
        if let (Some(l), Some(r)) = (centres[shoulders[0]], centres[shoulders[1]]) {
            let points: Vec<DVec3> = midline.iter().filter_map(|&m| position(f, m)).collect();
            if let Some((point, normal)) = (points.len() >= 3).then(|| plane_normal(&points)).flatten() {
                let normal = if normal.dot(l - r) < 0.0 { -normal } else { normal };
                shoulder_widths[0].push((l - point).dot(normal));
                shoulder_widths[1].push((point - r).dot(normal));
            }
        }
    }
    let medians = |widths: &mut [Vec<f64>; 2]| {
        (widths[0].len() >= min_frames && widths[1].len() >= min_frames).then(|| [median(&mut widths[0]), median(&mut widths[1])])
    };
    SideWidths { hips_mm: medians(&mut hip_widths), shoulders_mm: medians(&mut shoulder_widths) }
}

/// Label joints of the spine above the pelvis (the thorax's midline markers).
const THORAX_JOINTS: [&str; 7] = ["vl5", "vl3", "vl1", "vt10", "vt6", "vt1", "vc7"];

/// The least-squares plane through `points`: their centroid and the unit normal (the direction
/// of least scatter). `None` when the points are (nearly) collinear.
fn plane_normal(points: &[DVec3]) -> Option<(DVec3, DVec3)> {
    let centroid = points.iter().copied().sum::<DVec3>() / points.len() as f64;
    let scatter = nalgebra::Matrix3::from_fn(|r, c| points.iter().map(|p| (p[r] - centroid[r]) * (p[c] - centroid[c])).sum::<f64>());
    let eigen = nalgebra::SymmetricEigen::new(scatter);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eigen.eigenvalues[a].total_cmp(&eigen.eigenvalues[b]));
    if eigen.eigenvalues[order[1]] < 1e-6 * eigen.eigenvalues[order[2]].max(1e-12) {
        return None;
    }
    let v = eigen.eigenvectors.column(order[0]);
    Some((centroid, DVec3::new(v[0], v[1], v[2]).normalize()))
}

/// Chains of bones no located joint bounds, each with the located joints its markers are measured
/// from: the feet beyond the ankles, the neck from the thorax to the skull (its markers are the
/// head's, seen from the shoulders).
const PLACEMENT_CHAINS: [(&str, &str, &[&str]); 3] = [
    ("l_talocrural", "l_metatarsal", &["l_talocrural"]),
    ("r_talocrural", "r_metatarsal", &["r_talocrural"]),
    ("vt1", "skullbase", &["l_shoulder", "r_shoulder"]),
];

/// A chain sized by [`placement_measurements`].
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PlacedSegment {
    pub from: String,
    pub to: String,
    pub length_mm: f64,
    /// Its length over the one the anthropometric table gave.
    pub scale: f64,
    /// RMS difference (mm) between the measured median marker distances and the placement's.
    pub rms_mm: f64,
    /// Marker–joint distances used.
    pub distances: usize,
}

/// Scales a chain may take from its table length; beyond, the markers sit too far from the
/// template's placement to size it (a headband worn high, a toe marker on the shoe tip).
const PLACEMENT_SCALE_RANGE: [f64; 2] = [0.8, 1.25];

/// Largest RMS difference (mm) between measured and placed marker distances for a chain to be
/// sized by its markers.
const PLACEMENT_MAX_RMS_MM: f64 = 6.0;

/// The chains of `PLACEMENT_CHAINS` (the feet past the ankles, the neck), sized by the markers
/// they carry (beyond the paper, whose table sizes them; Plug-in Gait likewise measures the foot
/// from the ankle centre to the toe marker). A marker of the template's set placed on a bone of
/// the chain ([`subject_markers`] moves the placement with the bone's length) lies, in the
/// neutral pose, at a distance from each anchor joint that grows with the chain's scale; the
/// scale is the one (golden-section search in `PLACEMENT_SCALE_RANGE`, 0.8-1.25) whose placement
/// best matches the markers' median distances from the anchors' located centres over the take (a
/// gym stands neutral in most frames). A chain is left to the table when fewer than two
/// distances were measured, when the best match is worse than `PLACEMENT_MAX_RMS_MM` (6 mm) or
/// the scale hits the range's ends.
pub fn placement_measurements(
    template: &Skeleton,
    skeleton: &Skeleton,
    trajectories: &Trajectories,
    localisation: &Localisation,
    min_frames: usize,
) -> Vec<PlacedSegment> {
    let rigid = template.default_rigid_markers().unwrap_or_default();
    let mut placed = Vec::new();
    for (from, to, anchors) in PLACEMENT_CHAINS {
        let (Some(a), Some(b)) = (skeleton.joint_index(from), skeleton.joint_index(to)) else { continue };
        let (up, chain) = skeleton.path(a, b);
        if !up.is_empty() || chain.is_empty() {
            continue;
        }
        // (marker in the template set, marker in the take, anchor joint, measured median distance)
        let mut measured: Vec<(usize, usize, usize, f64)> = Vec::new();
        for (r, marker) in rigid.iter().enumerate() {
            let Some(m) = trajectories.marker_names.iter().position(|n| *n == marker.name) else { continue };
            if !chain.contains(&marker.joint) {
                continue;
            }
            for anchor in anchors {
                let (Some(k), Some(joint)) = (Localisation::key_index(anchor), skeleton.joint_index(anchor)) else { continue };
                let mut d: Vec<f64> = (0..trajectories.frame_count())
                    .filter_map(|f| Some((trajectories.get(f, m)?.position - localisation.centres[f][k]?).length()))
                    .collect();
                if d.len() >= min_frames {
                    measured.push((r, m, joint, median(&mut d)));
                }
            }
        }
        if measured.len() < 2 {
            continue;
        }
        let base: Vec<DVec3> = skeleton.joints().iter().map(|j| j.offset).collect();
        let misfit = |scale: f64| -> f64 {
            let mut offsets = base.clone();
            chain.iter().for_each(|&j| offsets[j] *= scale);
            let Some(scaled) = skeleton.with_offsets(&offsets) else { return f64::INFINITY };
            let markers = subject_markers(template, &scaled, &rigid);
            let rest = scaled.rest_positions();
            let sq: f64 = measured
                .iter()
                .map(|&(r, _, anchor, d)| {
                    let at = rest[markers[r].joint] + markers[r].offset_in_segment;
                    ((at - rest[anchor]).length() - d).powi(2)
                })
                .sum();
            (sq / measured.len() as f64).sqrt()
        };
        let [mut lo, mut hi] = PLACEMENT_SCALE_RANGE;
        let golden = (5f64.sqrt() - 1.0) / 2.0;
        let (mut x1, mut x2) = (hi - golden * (hi - lo), lo + golden * (hi - lo));
        let (mut f1, mut f2) = (misfit(x1), misfit(x2));
        while hi - lo > 1e-5 {
            if f1 < f2 {
                (hi, x2, f2) = (x2, x1, f1);
                x1 = hi - golden * (hi - lo);
                f1 = misfit(x1);
            } else {
                (lo, x1, f1) = (x1, x2, f2);
                x2 = lo + golden * (hi - lo);
                f2 = misfit(x2);
            }
        }
        let scale = 0.5 * (lo + hi);
        let rms_mm = misfit(scale);
        let [min, max] = PLACEMENT_SCALE_RANGE;
        if rms_mm > PLACEMENT_MAX_RMS_MM || scale < min + 1e-3 || scale > max - 1e-3 {
            continue;
        }
        let rest = skeleton.rest_positions();
        placed.push(PlacedSegment {
            from: from.into(),
            to: to.into(),
            length_mm: scale * (rest[b] - rest[a]).length(),
            scale,
            rms_mm,
            distances: measured.len(),
        });
    }
    placed
}

/// Per marker, the template's generic placement of a marker of that name, moved onto the scaled
/// `skeleton` ([`subject_markers`]), where the sphere model leaves the segment carrying it free to
/// turn: the placement is on a joint below the marker's label joint (a heel, fifth-metatarsal or
/// toe marker labeled with the ankle rides the foot's joints) and no located key joint lies below
/// that joint. Elsewhere `None`: the located joints and the spheres orient the segment.
fn generic_placements(
    template: &Skeleton,
    skeleton: &Skeleton,
    names: &[String],
    label_joints: &[usize],
    located: &[usize],
) -> Vec<Option<RigidMarker>> {
    let generic = subject_markers(template, skeleton, &template.default_rigid_markers().unwrap_or_default());
    let below = |ancestor: usize, j: usize| j != ancestor && skeleton.is_ancestor_or_self(ancestor, j);
    names
        .iter()
        .zip(label_joints)
        .map(|(name, &label)| {
            generic.iter().find(|g| &g.name == name && below(label, g.joint) && !located.iter().any(|&k| below(g.joint, k))).cloned()
        })
        .collect()
}

/// The neutral pose moved and turned onto the targets' joints (least squares, Arun et al.; a
/// marker stands in for its joint, which is near enough to find the body's place and heading),
/// for a fit from scratch.
fn registered_rest(skeleton: &Skeleton, targets: &[Target]) -> Pose {
    let rest = skeleton.rest_positions();
    let mut pose = Pose::rest(skeleton);
    let (reference, current): (Vec<DVec3>, Vec<DVec3>) = targets.iter().map(|t| (rest[t.joint], t.position)).unzip();
    if let Some((rotation, translation)) = crate::calibration::joint_localisation::register(&reference, &current) {
        pose.rotations[0] = rotation;
        pose.root_translation = rotation * rest[0] + translation;
    }
    pose
}

/// Calibrate a subject from labeled gym trajectories. `marker_joints[m]` is marker m's label joint;
/// the rigid groups of the joint localisation are clustered from the motion.
pub fn calibrate(
    trajectories: &Trajectories,
    marker_joints: &[String],
    template: &Skeleton,
    table: &Anthropometry,
    config: &CalibrationConfig,
    progress: &mut dyn FnMut(&str, usize, usize) -> bool,
) -> Result<Calibration, CalibrationError> {
    calibrate_with_body_parts(trajectories, marker_joints, None, template, table, config, progress)
}

/// [`calibrate`], with each marker's body part when known (`body_parts[m]`, the rigid groups of
/// [`locate_joints_in_body_parts`]; §3.1.1's labels name "a body part and corresponding joint").
pub fn calibrate_with_body_parts(
    trajectories: &Trajectories,
    marker_joints: &[String],
    body_parts: Option<&[String]>,
    template: &Skeleton,
    table: &Anthropometry,
    config: &CalibrationConfig,
    progress: &mut dyn FnMut(&str, usize, usize) -> bool,
) -> Result<Calibration, CalibrationError> {
    label_joint_indices(trajectories, marker_joints, template)?;
    // §3.1.2
    progress("locating joints", 0, trajectories.frame_count());
    let localisation = locate_joints_in_body_parts(trajectories, marker_joints, body_parts, &config.localisation);
    calibrate_located(trajectories, marker_joints, localisation, template, table, config, progress)
}

/// Each marker's label joint in `template`, or the error naming the first a template lacks.
fn label_joint_indices(trajectories: &Trajectories, marker_joints: &[String], template: &Skeleton) -> Result<Vec<usize>, CalibrationError> {
    marker_joints
        .iter()
        .enumerate()
        .map(|(m, j)| {
            template
                .joint_index(j)
                .ok_or_else(|| CalibrationError::UnknownJoint { marker: trajectories.marker_names[m].clone(), joint: j.clone() })
        })
        .collect()
}

/// §3.1.3-3.1.4 from key joints already located (`localisation`, by the gym's sphere and hinge
/// fits or a static trial's landmarks): limb lengths and the scaled skeleton, the initial fit to
/// the centres, the global fit to markers and centres, and the marker model.
pub fn calibrate_located(
    trajectories: &Trajectories,
    marker_joints: &[String],
    localisation: Localisation,
    template: &Skeleton,
    table: &Anthropometry,
    config: &CalibrationConfig,
    progress: &mut dyn FnMut(&str, usize, usize) -> bool,
) -> Result<Calibration, CalibrationError> {
    let frames = trajectories.frame_count();
    let marker_joint_index = label_joint_indices(trajectories, marker_joints, template)?;
    let key_index = |name: &str| Localisation::key_index(name).expect("key joint");

    // §3.1.3: limb lengths and the scaled skeleton.
    let mut limbs = Vec::new();
    for (from, to) in LIMBS {
        let (a, b) = (key_index(from), key_index(to));
        let mut lengths: Vec<f64> = localisation
            .centres
            .iter()
            .filter_map(|c| match (c[a], c[b]) {
                (Some(p), Some(q)) => Some((p - q).length()),
                _ => None,
            })
            .collect();
        if lengths.len() < config.localisation.min_fit_frames {
            continue;
        }
        let length_mm = median(&mut lengths);
        let spread_mm = quantile(&lengths, 0.75) - quantile(&lengths, 0.25);
        limbs.push(LimbLength { from: from.into(), to: to.into(), length_mm, spread_mm, frames: lengths.len() });
    }
    let located = localisation.fits.iter().filter(|f| f.method.is_located()).count();
    if limbs.is_empty() {
        return Err(CalibrationError::TooFewJoints { located, detail: localisation_summary(&localisation.fits) });
    }
    let sides = side_widths(trajectories, marker_joints, &localisation, config.localisation.min_fit_frames);
    let mut measured = skeleton_measurements(template, &limbs, &sides);
    let from_limbs = template.scaled(table, &measured, None)?;
    let placed = placement_measurements(template, &from_limbs, trajectories, &localisation, config.localisation.min_fit_frames);
    measured.extend(placed.iter().map(|p| SegmentLength { from: p.from.clone(), to: p.to.clone(), length_mm: p.length_mm }));
    let skeleton = template.scaled(table, &measured, Some(from_limbs.stature_mm()))?;
    let key_joint_in_skeleton: Vec<usize> = KEY_JOINTS.iter().map(|k| skeleton.require_joint(k)).collect::<Result<_, _>>()?;

    // Initial fit: the ten active joints to the located centres, warm-started frame to frame.
    let mut initial_fitter = Fitter::new(&skeleton, &skeleton.initial_fit_mask())?;
    let mut initial: Vec<Option<Pose>> = vec![None; frames];
    let mut pose = Pose::rest(&skeleton);
    let mut started = false;
    let mut targets: Vec<Target> = Vec::new();
    for f in 0..frames {
        if f % 64 == 0 && !progress("fitting the skeleton to the joints", f, frames) {
            break;
        }
        targets.clear();
        for (k, centre) in localisation.centres[f].iter().enumerate() {
            if let (Some(c), true) = (centre, k != SPINE_BASE) {
                targets.push(Target::joint(key_joint_in_skeleton[k], *c));
            }
        }
        if targets.len() < config.min_joints_per_frame {
            continue;
        }
        if !started {
            pose.root_translation = targets.iter().map(|t| t.position).sum::<DVec3>() / targets.len() as f64;
            initial_fitter.fit_cold(&targets, &mut pose, &config.fit)?;
            started = true;
        } else {
            initial_fitter.fit(&targets, &mut pose, &config.fit)?;
        }
        initial[f] = Some(pose.clone());
    }
    if !started {
        return Err(CalibrationError::NoStartFrame {
            needed: config.min_joints_per_frame,
            detail: localisation_summary(&localisation.fits),
        });
    }

    // §3.1.4: initial marker model (median distances to the label joints), then the global fit.
    let mut frames_fk = JointFrames::default();
    let sphere_radius = |poses: &[Option<Pose>], frames_fk: &mut JointFrames| -> Vec<(f64, f64, usize)> {
        let mut distances: Vec<Vec<f64>> = vec![Vec::new(); marker_joint_index.len()];
        for (f, pose) in poses.iter().enumerate() {
            let Some(pose) = pose else { continue };
            if forward_kinematics_into(&skeleton, pose, frames_fk).is_err() {
                continue;
            }
            for (m, &j) in marker_joint_index.iter().enumerate() {
                if let Some(s) = trajectories.get(f, m) {
                    distances[m].push((s.position - frames_fk.positions[j]).length());
                }
            }
        }
        distances
            .into_iter()
            .map(|mut d| {
                let n = d.len();
                let med = median(&mut d);
                let mut dev: Vec<f64> = d.iter().map(|x| (x - med).abs()).collect();
                (med, median(&mut dev), n)
            })
            .collect()
    };
    let initial_radii = sphere_radius(&initial, &mut frames_fk);
    let located: Vec<usize> =
        localisation.fits.iter().zip(&key_joint_in_skeleton).filter(|(fit, _)| fit.method.is_located()).map(|(_, &j)| j).collect();
    let generic = if config.generic_placement_weight > 0.0 {
        generic_placements(template, &skeleton, &trajectories.marker_names, &marker_joint_index, &located)
    } else {
        vec![None; marker_joint_index.len()]
    };
    let mut global_fitter = Fitter::new(&skeleton, &skeleton.full_mask())?;
    let global_fit = FitConfig {
        posture_prior_mm_per_rad: config.posture_prior_mm_per_rad,
        max_iterations: config.global_fit_max_iterations,
        limit_margin_rad: config.global_fit_limit_margin_rad,
        soft_limit_mm_per_rad: config.global_fit_soft_limit_mm_per_rad,
        ..config.fit.clone()
    };
    let mut poses: Vec<Option<Pose>> = vec![None; frames];
    let mut last: Option<Pose> = None;
    for f in 0..frames {
        if f % 64 == 0 && !progress("fitting the skeleton to the markers", f, frames) {
            break;
        }
        let start = match (&initial[f], &last) {
            (_, Some(previous)) => previous.clone(),
            (Some(initial_pose), None) => initial_pose.clone(),
            (None, None) => continue,
        };
        targets.clear();
        for (m, &j) in marker_joint_index.iter().enumerate() {
            let (radius, _, count) = initial_radii[m];
            if let (Some(s), true) = (trajectories.get(f, m), count > 0 && radius.is_finite()) {
                targets.push(Target::sphere(j, radius, s.position));
            }
        }
        for (m, placement) in generic.iter().enumerate() {
            if let (Some(placement), Some(s)) = (placement, trajectories.get(f, m)) {
                let mut t = Target::rigid(placement.joint, placement.offset_in_segment, s.position);
                t.weight = config.generic_placement_weight;
                targets.push(t);
            }
        }
        for (k, centre) in localisation.centres[f].iter().enumerate() {
            if let (Some(c), true) = (centre, k != SPINE_BASE) {
                let mut t = Target::joint(key_joint_in_skeleton[k], *c);
                t.weight = config.centre_weight;
                targets.push(t);
            }
        }
        if targets.len() < config.min_joints_per_frame {
            continue;
        }
        let mut pose = start;
        if let Some(previous) = &last {
            global_fitter.set_posture_prior(Some(previous))?;
        }
        let warm = global_fitter.fit(&targets, &mut pose, &global_fit)?;
        if warm.weighted_rms_mm(&targets) > config.restart_rms_mm {
            // From scratch: the neutral pose registered onto the targets' joints, then a cold fit.
            let mut fresh = registered_rest(&skeleton, &targets);
            if global_fitter.fit_cold(&targets, &mut fresh, &global_fit)?.cost < warm.cost {
                pose = fresh;
            }
        }
        poses[f] = Some(pose.clone());
        last = Some(pose);
    }
    progress("building the marker model", frames, frames);

    // Final marker model: medians of the fitted distances, and rigid offsets.
    let final_radii = sphere_radius(&poses, &mut frames_fk);
    let mut offsets_own: Vec<Vec<DVec3>> = vec![Vec::new(); marker_joint_index.len()];
    let mut offsets_parent: Vec<Vec<DVec3>> = vec![Vec::new(); marker_joint_index.len()];
    let mut marker_rms_mm = vec![None; frames];
    for (f, pose) in poses.iter().enumerate() {
        let Some(pose) = pose else { continue };
        if forward_kinematics_into(&skeleton, pose, &mut frames_fk).is_err() {
            continue;
        }
        let (mut sq, mut n) = (0.0, 0usize);
        for (m, &j) in marker_joint_index.iter().enumerate() {
            let Some(s) = trajectories.get(f, m) else { continue };
            let to_joint = s.position - frames_fk.positions[j];
            let e = to_joint.length() - final_radii[m].0;
            sq += e * e;
            n += 1;
            offsets_own[m].push(frames_fk.rotations[j].inverse() * to_joint);
            if let Some(p) = skeleton.joints()[j].parent {
                offsets_parent[m].push(frames_fk.offset_in_segment(p, s.position));
            }
        }
        if n > 0 {
            marker_rms_mm[f] = Some((sq / n as f64).sqrt());
        }
    }
    // A marker never seen in a fitted frame (hidden throughout, or lost from the first frame on)
    // has no measured model. It takes the median radius of the markers measured on its joint (of
    // all measured markers when none is), with a spread as large as that radius, and an unknown
    // offset (infinite spread): capture then looks for it loosely by its joint and never fits
    // the skeleton to where it would sit.
    let measured = |m: usize| final_radii[m].2 > 0 && final_radii[m].0.is_finite();
    let unmeasured_radius = |j: usize| {
        let mut on_joint: Vec<f64> =
            (0..marker_joint_index.len()).filter(|&k| measured(k) && marker_joint_index[k] == j).map(|k| final_radii[k].0).collect();
        if on_joint.is_empty() {
            on_joint = (0..marker_joint_index.len()).filter(|&k| measured(k)).map(|k| final_radii[k].0).collect();
        }
        if on_joint.is_empty() {
            0.0
        } else {
            median(&mut on_joint)
        }
    };
    let markers = marker_joint_index
        .iter()
        .enumerate()
        .map(|(m, &j)| {
            if !measured(m) {
                let radius = unmeasured_radius(j);
                return MarkerModel {
                    name: trajectories.marker_names[m].clone(),
                    joint: marker_joints[m].clone(),
                    sphere_radius_mm: radius,
                    sphere_spread_mm: radius,
                    segment_joint: skeleton.joints()[j].name.clone(),
                    offset_in_segment_mm: [0.0; 3],
                    offset_spread_mm: f64::INFINITY,
                    frames: 0,
                };
            }
            let (own, own_spread) = median_offset(&offsets_own[m]);
            let (parent, parent_spread) = median_offset(&offsets_parent[m]);
            let parent_joint = skeleton.joints()[j].parent;
            let (segment_joint, offset, spread) = match parent_joint {
                Some(p) if parent_spread < own_spread => (p, parent, parent_spread),
                _ => (j, own, own_spread),
            };
            MarkerModel {
                name: trajectories.marker_names[m].clone(),
                joint: marker_joints[m].clone(),
                sphere_radius_mm: final_radii[m].0,
                sphere_spread_mm: final_radii[m].1,
                segment_joint: skeleton.joints()[segment_joint].name.clone(),
                offset_in_segment_mm: offset.to_array(),
                offset_spread_mm: spread,
                frames: final_radii[m].2,
            }
        })
        .collect();
    let marker_pairs = rigid_marker_pairs(trajectories, &config.marker_pairs);
    Ok(Calibration {
        skeleton,
        markers,
        limbs,
        joint_fits: localisation.fits.clone(),
        poses,
        marker_rms_mm,
        localisation,
        marker_pairs,
        placed_segments: placed,
    })
}

/// The key joints' localisation in a few words for an error message: the joints grouped by how
/// they were located, or by why they were not (`located by sphere: l_hip, r_hip; not located
/// (no rigid group with three points on either side of the joint): l_elbow, r_elbow`).
fn localisation_summary(fits: &[JointFit]) -> String {
    let mut groups: Vec<(String, Vec<&str>)> = Vec::new();
    for fit in fits {
        let key = match &fit.problem {
            Some(problem) => format!("{} ({problem})", fit.method),
            None => format!("{}", fit.method),
        };
        match groups.iter_mut().find(|(k, _)| *k == key) {
            Some((_, joints)) => joints.push(&fit.joint),
            None => groups.push((key, vec![&fit.joint])),
        }
    }
    groups.iter().map(|(key, joints)| format!("{key}: {}", joints.join(", "))).collect::<Vec<_>>().join("; ")
}

/// Rounds of the rigid-offset refinement after the global fit (each lowers the rigid residual;
/// by the third the offsets change by well under a millimetre: see docs/experiments.md).
pub const RIGID_OFFSET_ROUNDS: usize = 3;

/// Settings of [`calibrate_take`].
#[derive(Debug, Clone, PartialEq)]
pub struct TakeCalibrationConfig {
    pub tracking: crate::calibration::gym_tracking::GymTrackingConfig,
    pub calibration: CalibrationConfig,
    /// Rounds of the rigid-offset refinement ([`RIGID_OFFSET_ROUNDS`]).
    pub rigid_offset_rounds: usize,
    /// The refinement's per-frame fit: 20 iterations (its frames are warm-started from the
    /// global fit's postures, which are already close).
    pub refine_fit: FitConfig,
}

impl Default for TakeCalibrationConfig {
    fn default() -> Self {
        Self {
            tracking: crate::calibration::gym_tracking::GymTrackingConfig::default(),
            calibration: CalibrationConfig::default(),
            rigid_offset_rounds: RIGID_OFFSET_ROUNDS,
            refine_fit: FitConfig { max_iterations: 20, ..Default::default() },
        }
    }
}

/// A gym take calibrated by [`calibrate_take`].
#[derive(Debug, Clone)]
pub struct TakeCalibration {
    /// The segmented skeleton-free tracking of the gym the calibration was computed from.
    pub run: crate::tracking::TrackRun,
    /// The calibration, its markers' rigid offsets refined. Its postures are the global fit's
    /// (the refinement's only serve the offsets: the global fit's joints are held by the located
    /// centres, the refinement's by the markers alone, which hold them less well).
    pub calibration: Calibration,
    /// RMS marker residual of the global fit over the take, mm.
    pub marker_residual_rms_mm: f64,
    /// The marker set whose segments were the rigid groups (a built-in set's name, or `given`
    /// for `--markerset FILE`); `None`: the groups were clustered from the motion.
    pub marker_set: Option<String>,
    /// Tracking, localisation and fitting time, seconds.
    pub seconds: f64,
}

/// Errors of [`calibrate_take`].
#[derive(Debug, thiserror::Error)]
pub enum TakeCalibrationError {
    #[error("no first-frame labels: label frame {frame} (labels.csv) before calibrating")]
    NoLabels { frame: usize },
    // Not a `#[from]` source: the message already holds the cause, and a source would print it
    // twice in an error chain (`calibration: X: X`).
    #[error("calibration: {0}")]
    Calibration(CalibrationError),
    #[error("rigid marker offsets: {0}")]
    RigidOffsets(FitError),
    #[error(transparent)]
    Skeleton(#[from] SkeletonError),
    #[error("cancelled")]
    Cancelled,
}

impl From<CalibrationError> for TakeCalibrationError {
    fn from(error: CalibrationError) -> Self {
        Self::Calibration(error)
    }
}

/// Calibrate a subject from frames `range` of a gym take whose first frame `labels` label
/// (§3.1 whole: what `skelcap calibrate` and the application's calibrate job both run). The gym
/// is tracked in segments that reattach lost markers ([`crate::calibration::gym_tracking`]), the
/// skeleton template and its anthropometric table are calibrated on the trajectories
/// ([`calibrate_with_body_parts`], the CMU 41 set's body parts as rigid groups when every marker
/// is one of its), and the markers' rigid offsets are refined
/// ([`crate::calibration::rigid_offsets::refine_rigid_offsets`]).
///
/// `progress(stage, done, total)` counts over the whole calibration (four passes over the
/// frames: tracking, fitting to the joints, fitting to the markers, refining the offsets); it
/// may return false to cancel, and the result is then [`TakeCalibrationError::Cancelled`].
pub fn calibrate_take(
    take: &crate::io::take::Take,
    labels: &[crate::io::labels::Label],
    range: crate::io::take::FrameRange,
    config: &TakeCalibrationConfig,
    progress: &mut dyn FnMut(&str, usize, usize) -> bool,
) -> Result<TakeCalibration, TakeCalibrationError> {
    calibrate_take_with_marker_set(take, labels, range, None, config, progress)
}

/// [`calibrate_take`] with the take's marker set named (`calibrate --markerset FILE`); `None`
/// recognises it among the built-in sets ([`crate::skeleton::markerset::MarkerSet::recognise`]).
pub fn calibrate_take_with_marker_set(
    take: &crate::io::take::Take,
    labels: &[crate::io::labels::Label],
    range: crate::io::take::FrameRange,
    marker_set: Option<&crate::skeleton::markerset::MarkerSet>,
    config: &TakeCalibrationConfig,
    progress: &mut dyn FnMut(&str, usize, usize) -> bool,
) -> Result<TakeCalibration, TakeCalibrationError> {
    use crate::calibration::gym_tracking::track_gym;
    use crate::calibration::rigid_offsets::refine_rigid_offsets;
    use crate::skeleton::markerset::MarkerSet;

    if labels.is_empty() {
        return Err(TakeCalibrationError::NoLabels { frame: range.start });
    }
    let frames = range.end - range.start;
    let total = 4 * frames;
    if !progress("tracking the gym", 0, total) {
        return Err(TakeCalibrationError::Cancelled);
    }
    let template = Skeleton::default_template()?;
    let table = Anthropometry::default_table(&template)?;
    let mut cancelled = false;
    let clock = std::time::Instant::now();
    // The take's marker set: the set given, else the built-in set that holds every labeled
    // marker. Its segments make same-segment markers rigid neighbours from the first frame
    // (gym tracking) and are the rigid groups of the joint localisation.
    let recognised = match marker_set {
        Some(_) => None,
        None => MarkerSet::recognise(&labels.iter().map(|l| l.marker.as_str()).collect::<Vec<_>>()),
    };
    let marker_set_name = match (marker_set, &recognised) {
        (Some(_), _) => Some("given".to_string()),
        (None, Some((name, _))) => Some(name.to_string()),
        (None, None) => None,
    };
    let marker_set = marker_set.or(recognised.as_ref().map(|(_, set)| set));
    let label_segments: Vec<String> =
        labels.iter().map(|l| marker_set.and_then(|set| set.marker(&l.marker)).map(|m| m.segment.clone()).unwrap_or_default()).collect();
    let run = track_gym(take.frames(labels, range), &label_segments, &config.tracking, &mut |done, _| {
        cancelled = !progress("tracking the gym", done, total);
        !cancelled
    });
    if cancelled {
        return Err(TakeCalibrationError::Cancelled);
    }
    let marker_joints: Vec<String> = run
        .trajectories
        .marker_names
        .iter()
        .map(|name| labels.iter().find(|l| &l.marker == name).map(|l| l.joint.clone()).unwrap_or_default())
        .collect();
    // The body parts of the take's marker set (§3.1.1's labels name a body part and a joint);
    // without one the localisation clusters rigid groups from the motion.
    // (The run's markers are the labels', in their order.)
    let body_parts: Option<Vec<String>> = label_segments.iter().all(|s| !s.is_empty()).then_some(label_segments);
    let mut calibration = calibrate_with_body_parts(
        &run.trajectories,
        &marker_joints,
        body_parts.as_deref(),
        &template,
        &table,
        &config.calibration,
        &mut |stage, done, _| {
            // Its stages: locating the joints (at 0), fitting to the joints, to the markers.
            let pass = if stage.contains("markers") || stage.starts_with("building") { 2 } else { 1 };
            cancelled = !progress(stage, pass * frames + done.min(frames), total);
            !cancelled
        },
    )?;
    if cancelled {
        return Err(TakeCalibrationError::Cancelled);
    }
    // The sphere model leaves segments free to turn about their bones; capture needs rigid offsets.
    let mut rigid_poses = calibration.poses.clone();
    refine_rigid_offsets(
        &calibration.skeleton,
        &run.trajectories,
        &mut calibration.markers,
        &mut rigid_poses,
        config.rigid_offset_rounds,
        &config.refine_fit,
        &mut |done, all| {
            cancelled = !progress("refining the rigid marker offsets", 3 * frames + done * frames / all.max(1), total);
            !cancelled
        },
    )
    .map_err(TakeCalibrationError::RigidOffsets)?;
    if cancelled {
        return Err(TakeCalibrationError::Cancelled);
    }
    progress("done", total, total);
    let residuals: Vec<f64> = calibration.marker_rms_mm.iter().flatten().copied().collect();
    let marker_residual_rms_mm = (residuals.iter().map(|r| r * r).sum::<f64>() / residuals.len().max(1) as f64).sqrt();
    Ok(TakeCalibration {
        run,
        calibration,
        marker_residual_rms_mm,
        marker_set: marker_set_name.filter(|_| body_parts.is_some()),
        seconds: clock.elapsed().as_secs_f64(),
    })
}

impl Calibration {
    /// Every frame's pose, a frame without a fit repeating the nearest earlier one (the first
    /// fitted pose before it), so an animation has one pose per frame. Empty when no frame was
    /// fitted.
    pub fn filled_poses(&self) -> Vec<Pose> {
        let Some(first) = self.poses.iter().flatten().next().cloned() else { return Vec::new() };
        let mut last = first;
        self.poses
            .iter()
            .map(|p| {
                if let Some(p) = p {
                    last = p.clone();
                }
                last.clone()
            })
            .collect()
    }
}
