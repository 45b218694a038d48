//! Initial joint localisation from tracked gym markers (§3.1.2, after Silaghi et al. 1998, the paper's reference 11).
//!
//! In: labeled marker trajectories of a gym take (mm, gaps allowed) and each marker's label joint
//! (the joint whose sphere it lives on). Out: the 13 key joints (`sacroiliac` and left/right
//! shoulder, elbow, radiocarpal, hip, knee, talocrural) per frame, with per-joint statistics
//! (method, frames used, fit residual, range of motion seen) so an animator can judge the gym take.
//!
//! Algorithm:
//! 1. **Rigid groups.** When the markers' body parts are known (§3.1.1: the user associates each
//!    marker with "a body part and corresponding joint"; [`locate_joints_in_body_parts`]), each body
//!    part is a group. Otherwise markers are clustered by distance constancy (complete linkage:
//!    every pair in a group keeps its distance within `rigid_std_mm`), as the paper partitions "the
//!    markers into sets that appear to move rigidly". Clustering cannot tell a marker near a joint's
//!    axis (a malleolus, the sternal end of a clavicle) from the next segment, nor see a joint that
//!    moves in a small part of the take, so body parts are preferred.
//! 2. **Segments on each side of a key joint** come from the labels: e.g. the elbow separates a
//!    group labeled {l_shoulder, l_elbow} (upper arm) from one labeled {l_elbow, l_radiocarpal}
//!    (forearm). A group with three or more markers (joint centres already found count as virtual
//!    markers rigid with both neighbours) defines a segment frame per frame by least-squares rigid
//!    registration (Kabsch / Arun et al. 1987) to its reference shape.
//! 3. **Centre of rotation.** In that frame, the markers of the other side and those labeled with
//!    the joint move on spheres about one fixed point: a linear least-squares sphere fit with a
//!    shared centre (one radius per marker, eliminated analytically). For a hinge (markers on circles
//!    about one axis: the fit is singular along it), the centre is the point of the axis nearest to
//!    the neighbouring key joint (the bone meets its hinge at right angles), or to the frame's
//!    centroid. The ankle is a hinge whose foot also turns at the subtalar joint below it: seen
//!    from the shank, the foot's markers then leave the hinge plane a little, the fit is no longer
//!    singular along the axis, yet what fixes the centre there is the subtalar turn, not the
//!    ankle's, and the centre slides along the axis. Its centre is put by the hinge rule while
//!    the axis stays the clearly weakest direction, unless the rule would move it further along
//!    the axis than a subtalar offset explains (with little ankle motion and a tibia not square
//!    to the axis found, the rule can ask for several times that).
//!    Across the axis, a single centre fitted to a foot that turns about two axes falls between
//!    them, a few mm off the ankle and enough to shorten the shank, so the ankle's axis is fitted
//!    as the first of two hinges in series ([`crate::calibration::hinge_pair`]) and each frame's
//!    centre moved onto it (the figures on the skeleton-driven gym: docs/experiments.md).
//!
//! Joints are located in rounds until no more can be, so that centres found early (hips, elbows)
//! give the thigh or upper arm the third point its frame needs.

use glam::{DMat3, DQuat, DVec3};
use nalgebra::{Matrix3, SymmetricEigen};

use crate::calibration::hinge_pair::fit_hinge_pair;
use crate::geometry::not_above;
use crate::io::trajectories::Trajectories;

/// The 13 key joints of the paper's initial localisation, in the order they are reported.
pub const KEY_JOINTS: [&str; 13] = [
    "sacroiliac",
    "l_shoulder",
    "l_elbow",
    "l_radiocarpal",
    "r_shoulder",
    "r_elbow",
    "r_radiocarpal",
    "l_hip",
    "l_knee",
    "l_talocrural",
    "r_hip",
    "r_knee",
    "r_talocrural",
];

/// The label joints on either side of a key joint (H-Anim names), and the key joint whose
/// bone meets this one (for the hinge rule).
struct JointSides {
    joint: &'static str,
    side_a: &'static [&'static str],
    side_b: &'static [&'static str],
    neighbour: Option<&'static str>,
    /// A hinge in the body although the fit may not look like one (the ankle, over the subtalar
    /// joint): the anatomical hinge rule applies, seen from side a.
    anatomical_hinge: bool,
}

const TRUNK: &[&str] = &["vl5", "vl3", "vl1", "vt10", "vt6", "vt1"];
/// The label joints of the pelvis.
pub(crate) const PELVIS: &[&str] = &["humanoid_root", "sacroiliac"];

/// Which label groups meet at each key joint (domain knowledge of the H-Anim body, §3.1.2).
const SIDES: [JointSides; 13] = [
    JointSides { joint: "sacroiliac", side_a: PELVIS, side_b: TRUNK, neighbour: None, anatomical_hinge: false },
    JointSides {
        joint: "l_shoulder",
        side_a: &["vt10", "vt6", "vt1", "vc7", "l_sternoclavicular"],
        side_b: &["l_shoulder", "l_elbow"],
        neighbour: Some("l_elbow"),
        anatomical_hinge: false,
    },
    JointSides {
        joint: "l_elbow",
        side_a: &["l_shoulder", "l_elbow"],
        side_b: &["l_elbow", "l_radiocarpal"],
        neighbour: Some("l_shoulder"),
        anatomical_hinge: false,
    },
    JointSides {
        joint: "l_radiocarpal",
        side_a: &["l_elbow", "l_radiocarpal"],
        side_b: &["l_radiocarpal"],
        neighbour: Some("l_elbow"),
        anatomical_hinge: false,
    },
    JointSides {
        joint: "r_shoulder",
        side_a: &["vt10", "vt6", "vt1", "vc7", "r_sternoclavicular"],
        side_b: &["r_shoulder", "r_elbow"],
        neighbour: Some("r_elbow"),
        anatomical_hinge: false,
    },
    JointSides {
        joint: "r_elbow",
        side_a: &["r_shoulder", "r_elbow"],
        side_b: &["r_elbow", "r_radiocarpal"],
        neighbour: Some("r_shoulder"),
        anatomical_hinge: false,
    },
    JointSides {
        joint: "r_radiocarpal",
        side_a: &["r_elbow", "r_radiocarpal"],
        side_b: &["r_radiocarpal"],
        neighbour: Some("r_elbow"),
        anatomical_hinge: false,
    },
    JointSides { joint: "l_hip", side_a: PELVIS, side_b: &["l_hip", "l_knee"], neighbour: Some("l_knee"), anatomical_hinge: false },
    JointSides {
        joint: "l_knee",
        side_a: &["l_hip", "l_knee"],
        side_b: &["l_knee", "l_talocrural"],
        neighbour: Some("l_hip"),
        anatomical_hinge: false,
    },
    JointSides {
        joint: "l_talocrural",
        side_a: &["l_knee", "l_talocrural"],
        side_b: &["l_talocrural"],
        neighbour: Some("l_knee"),
        anatomical_hinge: true,
    },
    JointSides { joint: "r_hip", side_a: PELVIS, side_b: &["r_hip", "r_knee"], neighbour: Some("r_knee"), anatomical_hinge: false },
    JointSides {
        joint: "r_knee",
        side_a: &["r_hip", "r_knee"],
        side_b: &["r_knee", "r_talocrural"],
        neighbour: Some("r_hip"),
        anatomical_hinge: false,
    },
    JointSides {
        joint: "r_talocrural",
        side_a: &["r_knee", "r_talocrural"],
        side_b: &["r_talocrural"],
        neighbour: Some("r_knee"),
        anatomical_hinge: true,
    },
];

/// Tolerances of the localisation.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LocalisationConfig {
    /// Largest standard deviation (mm) of a pair's distance for the two markers to count as one
    /// rigid body. Reconstruction noise is under 1 mm; skin over bone moves a few mm.
    pub rigid_std_mm: f64,
    /// Frames both markers of a pair must share before their rigidity is judged.
    pub min_shared_frames: usize,
    /// Frames a centre-of-rotation fit needs.
    pub min_fit_frames: usize,
    /// A fit whose smallest scatter eigenvalue is below this fraction of the largest is a hinge:
    /// its centre is fixed along the axis by the hinge rule. A true hinge (a knee) with
    /// sub-millimetre noise gives well under a thousandth, an elbow that also pronates about a
    /// hundredth (synthetic gyms; see docs/experiments.md).
    pub hinge_eigen_ratio: f64,
    /// For an anatomical hinge (the ankle): the fit is treated as a hinge while its weakest scatter
    /// eigenvalue is below this fraction of the largest (an ankle with the subtalar joint turning
    /// below gives a few hundredths) …
    pub anatomical_hinge_eigen_ratio: f64,
    /// … and the hinge rule moves the centre along the axis by no more than this (mm) from the
    /// sphere fit's: about a subtalar offset (a few centimetres).
    pub anatomical_hinge_max_shift_mm: f64,
    /// A frame whose moving markers' RMS distance error from their spheres exceeds this multiple of
    /// the take's median is left out of the second solve of a centre …
    pub outlier_factor: f64,
    /// … unless under this (mm): noise alone (0.3 mm noise gives frames up to about 1.2 mm).
    pub outlier_floor_mm: f64,
}

impl Default for LocalisationConfig {
    fn default() -> Self {
        Self {
            rigid_std_mm: 5.0,
            min_shared_frames: 30,
            min_fit_frames: 30,
            hinge_eigen_ratio: 0.004,
            anatomical_hinge_eigen_ratio: 0.1,
            anatomical_hinge_max_shift_mm: 40.0,
            outlier_factor: 3.0,
            outlier_floor_mm: 2.0,
        }
    }
}

/// How a key joint's centre was found: the source that located it (its name in report.json and
/// subject.json is the snake_case of the variant). A joint not located is placed by the skeleton
/// the located ones scale, from the template's anthropometric table (§3.1.3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LocationMethod {
    /// From a gym's motion: the centre of the sphere the moving markers stay on (a ball joint).
    Sphere,
    /// From a gym's motion: a point on the axis the moving markers turn about, placed by the
    /// hinge rule.
    Hinge,
    /// From a static trial's anatomical landmarks by the published rule
    /// [`JointFit::regression`] names ([`crate::calibration::static_trial`]).
    StaticLandmarks,
    /// Not located: [`JointFit::problem`] says why.
    NotLocated,
}

impl LocationMethod {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Sphere => "sphere",
            Self::Hinge => "hinge",
            Self::StaticLandmarks => "static_landmarks",
            Self::NotLocated => "not_located",
        }
    }

    pub fn is_located(self) -> bool {
        self != Self::NotLocated
    }
}

impl std::fmt::Display for LocationMethod {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.as_str())
    }
}

/// How a key joint was located.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct JointFit {
    pub joint: String,
    pub method: LocationMethod,
    /// Markers whose frame carried the centre (names; `*joint` for a virtual marker).
    pub frame_markers: Vec<String>,
    /// Markers that moved about the centre.
    pub moving_markers: Vec<String>,
    pub frames_used: usize,
    /// RMS of the moving markers' distance to the centre about their mean, mm.
    pub residual_rms_mm: f64,
    /// Largest angle between two directions from the centre to a moving marker, degrees: how much
    /// of the joint's range the take exercised.
    pub range_of_motion_deg: f64,
    /// Why it could not be located, when it was not.
    pub problem: Option<String>,
    /// With [`LocationMethod::StaticLandmarks`], the published rule that placed the centre
    /// (absent from the gym's fits, so their files are as before).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub regression: Option<LandmarkRegression>,
}

/// A published rule placing a joint centre from anatomical landmarks
/// ([`crate::calibration::static_trial`] cites each).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LandmarkRegression {
    /// Hip: Harrington et al. 2007, from pelvis width and depth (ASIS, PSIS or sacrum).
    #[serde(rename = "harrington_2007")]
    Harrington2007,
    /// Hip: Davis et al. 1991 (Plug-in Gait's), from leg length and the inter-ASIS distance.
    #[serde(rename = "davis_1991")]
    Davis1991,
    /// Knee: midpoint of the femoral epicondyles.
    EpicondyleMidpoint,
    /// Ankle: midpoint of the malleoli.
    MalleolusMidpoint,
    /// Elbow: midpoint of the humeral epicondyles.
    HumeralEpicondyleMidpoint,
    /// Wrist: midpoint of the radial and ulnar styloids.
    StyloidMidpoint,
    /// Shoulder: Rab et al. 2002, below the acromion by a fraction of the upper arm's length.
    #[serde(rename = "rab_2002")]
    Rab2002,
}

impl LandmarkRegression {
    /// Its name in report.json and subject.json.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Harrington2007 => "harrington_2007",
            Self::Davis1991 => "davis_1991",
            Self::EpicondyleMidpoint => "epicondyle_midpoint",
            Self::MalleolusMidpoint => "malleolus_midpoint",
            Self::HumeralEpicondyleMidpoint => "humeral_epicondyle_midpoint",
            Self::StyloidMidpoint => "styloid_midpoint",
            Self::Rab2002 => "rab_2002",
        }
    }
}

impl std::fmt::Display for LandmarkRegression {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.as_str())
    }
}

/// Why a key joint's centre could not be located from one side (its [`JointFit::problem`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LocalisationError {
    #[error("the frame markers are never all present together")]
    FrameNeverComplete,
    /// Fewer than `needed` ([`LocalisationConfig::min_fit_frames`]) frames to fit.
    #[error("only {found} frames with the joint's markers and its frame together")]
    TooFewFrames { found: usize, needed: usize },
    #[error("the markers do not move about the joint")]
    NoMotion,
    #[error("the markers hardly move about the joint (less than a hinge's worth of motion)")]
    TooLittleMotion,
}

/// The result of §3.1.2.
#[derive(Debug, Clone)]
pub struct Localisation {
    /// Per frame, per key joint (in [`KEY_JOINTS`] order), the centre in mm.
    pub centres: Vec<[Option<DVec3>; 13]>,
    pub fits: Vec<JointFit>,
    /// Rigid groups, as marker indices.
    pub groups: Vec<Vec<usize>>,
}

impl Localisation {
    pub fn key_index(name: &str) -> Option<usize> {
        KEY_JOINTS.iter().position(|k| *k == name)
    }
}

/// A point's per-frame trajectory (a marker, or a located joint centre).
type Track = Vec<Option<DVec3>>;

/// Locate the key joints, the rigid groups clustered from the motion. `marker_joints[m]` is marker
/// m's label joint.
pub fn locate_joints(trajectories: &Trajectories, marker_joints: &[String], config: &LocalisationConfig) -> Localisation {
    locate_joints_in_body_parts(trajectories, marker_joints, None, config)
}

/// Locate the key joints. `marker_joints[m]` is marker m's label joint; `body_parts[m]`, when
/// given, the body part carrying it (markers with the same non-empty name form one rigid group; an
/// empty name is a group of its own), else the groups are clustered from the motion.
pub fn locate_joints_in_body_parts(
    trajectories: &Trajectories,
    marker_joints: &[String],
    body_parts: Option<&[String]>,
    config: &LocalisationConfig,
) -> Localisation {
    let frames = trajectories.frame_count();
    let markers = trajectories.marker_count();
    let tracks: Vec<Track> = (0..markers).map(|m| (0..frames).map(|f| trajectories.get(f, m).map(|s| s.position)).collect()).collect();
    // The marker set's segments, merged where the motion shows them rigid together (a trunk
    // whose sternum and acromion markers sit on three segments of one marker each); without a
    // marker set, single markers clustered the same way.
    let groups = match body_parts {
        Some(parts) => {
            // Only a group too small to be a joint's frame (fewer than three markers), and only
            // within one key body: merging across a key joint would leave it with no group on one
            // of its sides.
            let same_body = |a: &[usize], b: &[usize]| (a.len() < 3 || b.len() < 3) && key_body(&parts[a[0]]) == key_body(&parts[b[0]]);
            rigid_groups(&tracks, body_part_groups(parts, markers), &same_body, config)
        }
        None => rigid_groups(&tracks, (0..markers).map(|m| vec![m]).collect(), &|_, _| true, config),
    };
    // Members of each group: real markers first, then virtual ones (located centres).
    let mut members: Vec<Vec<Member>> = groups.iter().map(|g| g.iter().map(|&m| Member::Marker(m)).collect()).collect();
    let mut centres: Vec<[Option<DVec3>; 13]> = vec![[None; 13]; frames];
    let mut centre_tracks: Vec<Option<Track>> = vec![None; 13];
    let mut fits: Vec<Option<JointFit>> = vec![None; 13];
    let names = &trajectories.marker_names;

    loop {
        let mut progress = false;
        for (k, sides) in SIDES.iter().enumerate() {
            if fits[k].is_some() {
                continue;
            }
            let Some((a, b)) = side_groups(&groups, marker_joints, sides) else { continue };
            // The reference frame: a side with three or more members.
            let (reference, other) = if members[a].len() >= 3 {
                (a, b)
            } else if members[b].len() >= 3 {
                (b, a)
            } else {
                continue;
            };
            let point_of = |member: &Member| -> &Track {
                match member {
                    Member::Marker(m) => &tracks[*m],
                    Member::Centre(j) => centre_tracks[*j].as_ref().expect("virtual members are located centres"),
                }
            };
            // Moving markers seen from a side: the other side's group, and every marker labeled
            // with this joint that is not part of the frame's group.
            let moving_for = |frame_group: usize, other_group: usize| -> Vec<usize> {
                let mut moving: Vec<usize> = groups[other_group].clone();
                for (m, joint) in marker_joints.iter().enumerate() {
                    if joint == sides.joint && !groups[frame_group].contains(&m) && !moving.contains(&m) {
                        moving.push(m);
                    }
                }
                moving
            };
            let hinge_reference = sides.neighbour.and_then(Localisation::key_index).and_then(|j| centre_tracks[j].as_ref());
            let fit_from = |frame_group: usize, other_group: usize| {
                let frame_tracks: Vec<&Track> = members[frame_group].iter().map(point_of).collect();
                let moving = moving_for(frame_group, other_group);
                // The neighbour (the knee for the ankle) is fixed in side a's frame only.
                let rule = if sides.anatomical_hinge && frame_group == a {
                    HingeRule {
                        eigen_ratio: config.anatomical_hinge_eigen_ratio,
                        max_shift_mm: config.anatomical_hinge_max_shift_mm,
                        hinge_pair: true,
                    }
                } else {
                    HingeRule { eigen_ratio: config.hinge_eigen_ratio, max_shift_mm: f64::INFINITY, hinge_pair: false }
                };
                fit_centre(&frame_tracks, &moving.iter().map(|&m| &tracks[m]).collect::<Vec<_>>(), hinge_reference, rule, config)
            };
            let moving = moving_for(reference, other);
            let mut outcome = fit_from(reference, other);
            // Seen from both sides (SCoRE's symmetry, Ehrig et al. 2006): the two estimates' errors
            // from each frame's own noise differ, so their mean is closer than either.
            if members[other].len() >= 3 {
                if let (Ok(first), Ok(second)) = (&mut outcome, fit_from(other, reference)) {
                    for (a, b) in first.world.iter_mut().zip(&second.world) {
                        *a = match (*a, *b) {
                            (Some(p), Some(q)) => Some(0.5 * (p + q)),
                            (p, q) => p.or(q),
                        };
                    }
                    first.hinge &= second.hinge;
                    first.residual_rms_mm = 0.5 * (first.residual_rms_mm + second.residual_rms_mm);
                }
            }
            // A hinge pair's axis is where the joint lies across the axis; along it, the estimate
            // above stays. Each frame's centre moves onto the axis, unless that would move it by
            // more than a subtalar offset explains.
            if let Ok(fit) = &mut outcome {
                if let Some((point, direction)) = fit.axis_line {
                    let onto_axis = |(q, x): (DQuat, DVec3), p: DVec3| {
                        let local = q.inverse() * (p - x);
                        q * (point + direction * direction.dot(local - point)) + x
                    };
                    let mut shifts: Vec<f64> = fit
                        .world
                        .iter()
                        .zip(&fit.poses)
                        .filter_map(|(p, pose)| Some((onto_axis((*pose)?, (*p)?) - (*p)?).length()))
                        .collect();
                    shifts.sort_by(f64::total_cmp);
                    if shifts.get(shifts.len() / 2).is_some_and(|s| *s <= config.anatomical_hinge_max_shift_mm) {
                        for (p, pose) in fit.world.iter_mut().zip(&fit.poses) {
                            if let (Some(at), Some(pose)) = (p.as_mut(), pose) {
                                *at = onto_axis(*pose, *at);
                            }
                        }
                    }
                }
            }
            let describe = |list: &[Member]| -> Vec<String> {
                list.iter()
                    .map(|m| match m {
                        Member::Marker(i) => names[*i].clone(),
                        Member::Centre(j) => format!("*{}", KEY_JOINTS[*j]),
                    })
                    .collect()
            };
            let mut fit = JointFit {
                joint: sides.joint.to_string(),
                method: LocationMethod::NotLocated,
                frame_markers: describe(&members[reference]),
                moving_markers: moving.iter().map(|&m| names[m].clone()).collect(),
                frames_used: 0,
                residual_rms_mm: 0.0,
                range_of_motion_deg: 0.0,
                problem: None,
                regression: None,
            };
            match outcome {
                Ok(result) => {
                    fit.method = if result.hinge { LocationMethod::Hinge } else { LocationMethod::Sphere };
                    fit.frames_used = result.frames_used;
                    fit.residual_rms_mm = result.residual_rms_mm;
                    fit.range_of_motion_deg = result.range_of_motion_deg;
                    for (f, c) in result.world.iter().enumerate() {
                        centres[f][k] = *c;
                    }
                    centre_tracks[k] = Some(result.world);
                    // The spine's base turns through several vertebrae, so its "centre" is not a
                    // point fixed in the pelvis and the trunk: it must not shape their frames.
                    if sides.joint != "sacroiliac" {
                        members[a].push(Member::Centre(k));
                        members[b].push(Member::Centre(k));
                    }
                }
                Err(problem) => fit.problem = Some(problem.to_string()),
            }
            fits[k] = Some(fit);
            progress = true;
        }
        if !progress {
            break;
        }
    }
    let fits = fits
        .into_iter()
        .enumerate()
        .map(|(k, fit)| {
            fit.unwrap_or_else(|| JointFit {
                joint: KEY_JOINTS[k].to_string(),
                method: LocationMethod::NotLocated,
                frame_markers: Vec::new(),
                moving_markers: Vec::new(),
                frames_used: 0,
                residual_rms_mm: 0.0,
                range_of_motion_deg: 0.0,
                problem: Some("no rigid group with three points on either side of the joint".into()),
                regression: None,
            })
        })
        .collect();
    Localisation { centres, fits, groups }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Member {
    Marker(usize),
    /// A located key joint (index into KEY_JOINTS), rigid with both neighbouring segments.
    Centre(usize),
}

/// The groups on side A and side B of a key joint: per side a group whose labels all belong to
/// that side, preferring groups that do not also fit the other side, then groups holding a marker
/// labeled with the joint, then larger ones.
fn side_groups(groups: &[Vec<usize>], marker_joints: &[String], sides: &JointSides) -> Option<(usize, usize)> {
    let within = |g: &[usize], set: &[&str]| g.iter().all(|&m| set.contains(&marker_joints[m].as_str()));
    let touches =
        |g: &[usize], set: &[&str]| g.iter().any(|&m| set.contains(&marker_joints[m].as_str()) && marker_joints[m] != sides.joint);
    let pick = |own: &[&str], theirs: &[&str], exclude: Option<usize>| -> Option<usize> {
        // The group next to the joint: one holding a marker labeled with the joint itself (the
        // shank for the knee, not the foot), then the largest.
        let best = |list: Vec<(usize, &Vec<usize>)>| {
            list.into_iter()
                .max_by_key(|(i, g)| (g.iter().any(|&m| marker_joints[m] == sides.joint), g.len(), usize::MAX - i))
                .map(|(i, _)| i)
        };
        let candidates = groups.iter().enumerate().filter(|(i, g)| Some(*i) != exclude && within(g, own));
        let (exclusive, shared): (Vec<_>, Vec<_>) = candidates.partition(|(_, g)| !within(g, theirs));
        // A group of only this side's labels; else a larger rigid body that includes some of them
        // (e.g. the whole trunk with the head when the spine hardly bends).
        best(exclusive).or_else(|| best(shared)).or_else(|| {
            best(groups.iter().enumerate().filter(|(i, g)| Some(*i) != exclude && touches(g, own) && !touches(g, theirs)).collect())
        })
    };
    let a = pick(sides.side_a, sides.side_b, None)?;
    let b = pick(sides.side_b, sides.side_a, Some(a))?;
    Some((a, b))
}

/// The key body an H-Anim segment belongs to. The 13 key joints cut the body into 14 parts
/// that each move rigidly enough for a joint's frame: the pelvis, each thigh, calf, foot, upper
/// arm, forearm and hand, and the upper trunk (the vertebrae above the sacroiliac, the skull, the
/// clavicles and scapulae), whose segments the key joints do not separate. A name this does not
/// know is a body of its own.
fn key_body(segment: &str) -> &str {
    let limb = segment.strip_prefix("l_").or_else(|| segment.strip_prefix("r_"));
    match limb {
        Some("clavicle" | "scapula") => "upper_trunk",
        // The foot's segments beyond the ankle move with it.
        Some("hindfoot" | "middistal" | "forefoot" | "toes") => {
            if segment.starts_with("l_") {
                "l_foot"
            } else {
                "r_foot"
            }
        }
        Some(_) => segment,
        None if segment == "pelvis" => segment,
        // The spine's segments (c1..c7, t1..t12, l1..l5) and the skull.
        None if segment == "skull" || (2..=3).contains(&segment.len()) && segment[1..].chars().all(|c| c.is_ascii_digit()) => "upper_trunk",
        None => segment,
    }
}

/// One group per named body part (markers in index order), one per marker without a name.
pub(crate) fn body_part_groups(parts: &[String], markers: usize) -> Vec<Vec<usize>> {
    let mut groups: Vec<(Option<&str>, Vec<usize>)> = Vec::new();
    for m in 0..markers {
        let part = parts.get(m).map(String::as_str).filter(|p| !p.is_empty());
        match groups.iter_mut().find(|(p, _)| part.is_some() && *p == part) {
            Some((_, g)) => g.push(m),
            None => groups.push((part, vec![m])),
        }
    }
    groups.into_iter().map(|(_, g)| g).collect()
}

/// Complete-linkage clustering of marker groups by the constancy of their pairwise distances,
/// starting from `groups` (single markers, or a marker set's segments, which are rigid by
/// definition): two groups merge when every distance between their markers kept constant.
fn rigid_groups(
    tracks: &[Track],
    mut groups: Vec<Vec<usize>>,
    mergeable: &dyn Fn(&[usize], &[usize]) -> bool,
    config: &LocalisationConfig,
) -> Vec<Vec<usize>> {
    let n = tracks.len();
    let mut spread = vec![f64::INFINITY; n * n];
    for i in 0..n {
        spread[i * n + i] = 0.0;
        for j in i + 1..n {
            let (mut count, mut mean, mut m2) = (0usize, 0.0, 0.0);
            for (a, b) in tracks[i].iter().zip(&tracks[j]) {
                if let (Some(a), Some(b)) = (a, b) {
                    count += 1;
                    let d = (*a - *b).length();
                    let delta = d - mean;
                    mean += delta / count as f64;
                    m2 += delta * (d - mean);
                }
            }
            if count >= config.min_shared_frames {
                let std = (m2 / count as f64).sqrt();
                spread[i * n + j] = std;
                spread[j * n + i] = std;
            }
        }
    }
    loop {
        // Merge the two groups whose worst pair is the most rigid, while it is rigid enough.
        let mut best: Option<(f64, usize, usize)> = None;
        for a in 0..groups.len() {
            for b in a + 1..groups.len() {
                let worst = groups[a]
                    .iter()
                    .flat_map(|&i| groups[b].iter().map(move |&j| (i, j)))
                    .map(|(i, j)| spread[i * n + j])
                    .fold(0.0, f64::max);
                if !mergeable(&groups[a], &groups[b]) {
                    continue;
                }
                if worst <= config.rigid_std_mm && best.is_none_or(|(w, _, _)| worst < w) {
                    best = Some((worst, a, b));
                }
            }
        }
        let Some((_, a, b)) = best else { break };
        let merged = groups.remove(b);
        groups[a].extend(merged);
        groups[a].sort_unstable();
    }
    groups
}

struct CentreFit {
    world: Track,
    /// For a hinge pair ([`HingeRule::hinge_pair`]): the joint's axis as a line (a point and a
    /// direction) in the frame's segment, and the segment's pose per frame.
    axis_line: Option<(DVec3, DVec3)>,
    poses: Vec<Option<(DQuat, DVec3)>>,
    hinge: bool,
    frames_used: usize,
    residual_rms_mm: f64,
    range_of_motion_deg: f64,
}

pub(crate) use crate::geometry::rigid_registration::register;

/// Locate the fixed point about which `moving` tracks turn, in the frame defined by `frame` tracks.
fn fit_centre(
    frame: &[&Track],
    moving: &[&Track],
    hinge_reference: Option<&Track>,
    rule: HingeRule,
    config: &LocalisationConfig,
) -> Result<CentreFit, LocalisationError> {
    let frames = frame.first().map_or(0, |t| t.len());
    // Reference shape: the first frame where every frame point is present.
    let shape_frame = (0..frames).find(|&f| frame.iter().all(|t| t[f].is_some())).ok_or(LocalisationError::FrameNeverComplete)?;
    let shape: Vec<DVec3> = frame.iter().map(|t| t[shape_frame].unwrap_or_default()).collect();
    let mut poses: Vec<Option<(DQuat, DVec3)>> = vec![None; frames];
    let mut reference = Vec::with_capacity(shape.len());
    let mut current = Vec::with_capacity(shape.len());
    for (f, pose) in poses.iter_mut().enumerate() {
        reference.clear();
        current.clear();
        for (t, s) in frame.iter().zip(&shape) {
            if let Some(p) = t[f] {
                reference.push(*s);
                current.push(p);
            }
        }
        *pose = register(&reference, &current);
    }
    // Moving markers in the segment frame, with their frames.
    let tagged: Vec<Vec<(usize, DVec3)>> = moving
        .iter()
        .map(|t| {
            (0..frames)
                .filter_map(|f| match (poses[f], t[f]) {
                    (Some((q, x)), Some(p)) => Some((f, q.inverse() * (p - x))),
                    _ => None,
                })
                .collect()
        })
        .collect();
    let frames_used = tagged.iter().map(Vec::len).max().unwrap_or(0);
    if frames_used < config.min_fit_frames {
        return Err(LocalisationError::TooFewFrames { found: frames_used, needed: config.min_fit_frames });
    }
    let hinge_target = hinge_reference
        .and_then(|track| {
            let local: Vec<DVec3> = (0..frames)
                .filter_map(|f| match (poses[f], track[f]) {
                    (Some((q, x)), Some(p)) => Some(q.inverse() * (p - x)),
                    _ => None,
                })
                .collect();
            (!local.is_empty()).then(|| local.iter().copied().sum::<DVec3>() / local.len() as f64)
        })
        .unwrap_or_else(|| shape.iter().copied().sum::<DVec3>() / shape.len() as f64);
    let local: Vec<Vec<DVec3>> = tagged.iter().map(|s| s.iter().map(|(_, y)| *y).collect()).collect();
    let (centre, hinge, axis) = solve_centre(&local, hinge_target, rule, config)?;
    // Frames where the moving markers leave their spheres (another joint of the chain moving: a
    // shrug under the shoulder, the foot under the knee; the frame's markers bending with the
    // spine) are dropped and the centre solved again from the rest: a marker's distance from the
    // centre varies there by far more than the take's median.
    let mut frame_error = vec![(0.0f64, 0usize); frames];
    for samples in &tagged {
        let mean = samples.iter().map(|(_, y)| (*y - centre).length()).sum::<f64>() / samples.len().max(1) as f64;
        for (f, y) in samples {
            let e = (*y - centre).length() - mean;
            frame_error[*f].0 += e * e;
            frame_error[*f].1 += 1;
        }
    }
    let mut errors: Vec<f64> = frame_error.iter().filter(|(_, n)| *n > 0).map(|(s, n)| (s / *n as f64).sqrt()).collect();
    errors.sort_by(f64::total_cmp);
    let limit = (config.outlier_factor * errors.get(errors.len() / 2).copied().unwrap_or(0.0)).max(config.outlier_floor_mm);
    let kept = |f: usize| frame_error[f].1 > 0 && (frame_error[f].0 / frame_error[f].1 as f64).sqrt() <= limit;
    let trimmed: Vec<Vec<DVec3>> = tagged.iter().map(|s| s.iter().filter(|(f, _)| kept(*f)).map(|(_, y)| *y).collect()).collect();
    let frames_used = trimmed.iter().map(Vec::len).max().unwrap_or(0);
    let (centre, hinge, axis, local) =
        match (frames_used >= config.min_fit_frames).then(|| solve_centre(&trimmed, hinge_target, rule, config)) {
            Some(Ok((c, h, a))) => (c, h, a, trimmed),
            _ => (centre, hinge, axis, local),
        };
    // An ankle over a subtalar joint: its axis as the proximal one of two hinges in series.
    let axis_line = (rule.hinge_pair && hinge)
        .then(|| {
            let mut by_frame: Vec<Vec<DVec3>> = vec![Vec::new(); frames];
            for samples in &tagged {
                for (f, y) in samples {
                    by_frame[*f].push(*y);
                }
            }
            let complete: Vec<Vec<DVec3>> = by_frame.into_iter().filter(|ys| ys.len() == tagged.len()).collect();
            fit_hinge_pair(&complete, centre, axis, config.min_fit_frames)
        })
        .flatten()
        .map(|fit| (fit.point, fit.direction));
    let frames_used = local.iter().map(Vec::len).max().unwrap_or(0);
    // Residual and range of motion.
    let (mut sq, mut count) = (0.0, 0usize);
    let mut directions: Vec<DVec3> = Vec::new();
    for samples in &local {
        if samples.is_empty() {
            continue;
        }
        let radii: Vec<f64> = samples.iter().map(|y| (*y - centre).length()).collect();
        let mean = radii.iter().sum::<f64>() / radii.len() as f64;
        sq += radii.iter().map(|r| (r - mean) * (r - mean)).sum::<f64>();
        count += radii.len();
        let step = (samples.len() / 64).max(1);
        directions.extend(samples.iter().step_by(step).map(|y| (*y - centre).normalize_or_zero()));
    }
    let mut widest: f64 = 0.0;
    for i in 0..directions.len() {
        for j in i + 1..directions.len() {
            widest = widest.max(directions[i].dot(directions[j]).clamp(-1.0, 1.0).acos());
        }
    }
    let world = poses.iter().map(|pose| pose.map(|(q, x)| q * centre + x)).collect();
    Ok(CentreFit {
        world,
        axis_line,
        poses,
        hinge,
        frames_used,
        residual_rms_mm: if count > 0 { (sq / count as f64).sqrt() } else { 0.0 },
        range_of_motion_deg: widest.to_degrees(),
    })
}

/// When [`solve_centre`] treats a fit as a hinge.
#[derive(Debug, Clone, Copy)]
struct HingeRule {
    /// The weakest scatter eigenvalue is below this fraction of the largest …
    eigen_ratio: f64,
    /// … and the hinge rule moves the centre along the axis by no more than this from the sphere
    /// solution (mm).
    max_shift_mm: f64,
    /// The moving body also turns about a second axis below the joint (the foot at the
    /// subtalar): fit the joint's axis as the first of two hinges in series ([`fit_hinge_pair`]).
    hinge_pair: bool,
}

/// The shared-centre sphere fit of marker samples in a segment frame: 2 (y - ȳ_m)·c = |y|² -
/// mean_m |y|², per marker m. A hinge (one scatter eigenvalue far below the largest, `rule`)
/// leaves the centre free along its axis: there it is put at the point nearest `hinge_target`.
/// Returns the centre and whether the fit was a hinge.
fn solve_centre(
    local: &[Vec<DVec3>],
    hinge_target: DVec3,
    rule: HingeRule,
    config: &LocalisationConfig,
) -> Result<(DVec3, bool, DVec3), LocalisationError> {
    let mut scatter = DMat3::ZERO;
    let mut rhs = DVec3::ZERO;
    for samples in local.iter().filter(|s| s.len() >= 2) {
        let n = samples.len() as f64;
        let mean = samples.iter().copied().sum::<DVec3>() / n;
        let mean_sq = samples.iter().map(|y| y.length_squared()).sum::<f64>() / n;
        for y in samples {
            let a = 2.0 * (*y - mean);
            scatter += DMat3::from_cols(a * a.x, a * a.y, a * a.z);
            rhs += a * (y.length_squared() - mean_sq);
        }
    }
    let m = Matrix3::from_fn(|r, c| scatter.col(c)[r]);
    let eigen = SymmetricEigen::new(m);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eigen.eigenvalues[b].total_cmp(&eigen.eigenvalues[a]));
    let lambda_max = eigen.eigenvalues[order[0]];
    if not_above(lambda_max, 0.0) {
        return Err(LocalisationError::NoMotion);
    }
    let vec_of = |i: usize| DVec3::new(eigen.eigenvectors[(0, i)], eigen.eigenvectors[(1, i)], eigen.eigenvectors[(2, i)]);
    if eigen.eigenvalues[order[1]] < config.hinge_eigen_ratio * lambda_max {
        return Err(LocalisationError::TooLittleMotion);
    }
    let mut centre = DVec3::ZERO;
    for &i in &order[..2] {
        let v = vec_of(i);
        centre += v * (v.dot(rhs) / eigen.eigenvalues[i]);
    }
    let axis = vec_of(order[2]);
    let weakest = eigen.eigenvalues[order[2]];
    // Along the axis: the sphere fit's position, or the hinge rule's.
    let by_sphere = (weakest > 0.0).then(|| axis.dot(rhs) / weakest);
    let by_rule = axis.dot(hinge_target - centre);
    let hinge = weakest < config.hinge_eigen_ratio * lambda_max
        || (weakest < rule.eigen_ratio * lambda_max && by_sphere.is_some_and(|s| (by_rule - s).abs() <= rule.max_shift_mm));
    centre += axis * if hinge { by_rule } else { by_sphere.unwrap_or(by_rule) };
    Ok((centre, hinge, axis))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_key_joints_cut_the_marker_sets_segments_into_fourteen_bodies() {
        let segments = [
            "pelvis",
            "l_thigh",
            "l_calf",
            "l_hindfoot",
            "l_forefoot",
            "t10",
            "skull",
            "c7",
            "l5",
            "l_clavicle",
            "r_scapula",
            "l_upperarm",
            "l_forearm",
            "l_hand",
            "r_thigh",
        ];
        let bodies: Vec<&str> = segments.iter().map(|s| key_body(s)).collect();
        assert_eq!(
            bodies,
            [
                "pelvis",
                "l_thigh",
                "l_calf",
                "l_foot",
                "l_foot",
                "upper_trunk",
                "upper_trunk",
                "upper_trunk",
                "upper_trunk",
                "upper_trunk",
                "upper_trunk",
                "l_upperarm",
                "l_forearm",
                "l_hand",
                "r_thigh"
            ]
        );
        assert_eq!(key_body(""), "");
        assert_eq!(key_body("prop"), "prop");
    }
    use crate::io::trajectories::{Ident, MarkerSample, Source};

    fn sample(p: DVec3) -> Option<MarkerSample> {
        Some(MarkerSample { position: p, source: Source::Trinocular, ident: Ident::Tracked, views: 3 })
    }

    /// An ankle over a subtalar joint: the foot's markers turn about the ankle's lateral axis and,
    /// 25 mm lower, about the subtalar's forward axis. The subtalar turn fixes the sphere fit's
    /// centre along the ankle's axis, far off; the anatomical hinge rule puts it where the shank
    /// (the knee above) meets the axis.
    #[test]
    fn the_ankle_hinge_rule_holds_the_centre_under_a_turning_subtalar() {
        let frames = 600;
        let knee = DVec3::new(0.0, 0.0, 430.0);
        let shank_markers = [DVec3::new(0.0, 60.0, 250.0), DVec3::new(45.0, 0.0, 0.0)];
        let subtalar = DVec3::new(0.0, -8.0, -25.0);
        let foot_markers = [DVec3::new(0.0, -60.0, -20.0), DVec3::new(0.0, 150.0, -40.0), DVec3::new(40.0, 90.0, -35.0)];
        let mut frame_tracks: Vec<Track> = vec![Vec::new(); 3];
        let mut moving: Vec<Track> = vec![Vec::new(); 3];
        let mut truth = Vec::new();
        for f in 0..frames {
            let t = f as f64;
            // The shank swings slowly in the world; the ankle and the subtalar turn at their own paces.
            let shank = DQuat::from_axis_angle(DVec3::new(1.0, 0.3, 0.0).normalize(), 0.4 * (t / 90.0).sin());
            let origin = DVec3::new(100.0 + 0.2 * t, 50.0, 90.0);
            let ankle = DQuat::from_rotation_x((35.0 * (t / 32.0).sin() - 15.0).to_radians());
            let eversion = DQuat::from_rotation_y((20.0 * (t / 21.0).sin()).to_radians());
            for (k, p) in shank_markers.iter().chain([&knee]).enumerate() {
                frame_tracks[k].push(Some(origin + shank * *p));
            }
            for (k, p) in foot_markers.iter().enumerate() {
                moving[k].push(Some(origin + shank * (ankle * (subtalar + eversion * *p))));
            }
            truth.push(origin);
        }
        let frame: Vec<&Track> = frame_tracks.iter().collect();
        let foot: Vec<&Track> = moving.iter().collect();
        let config = LocalisationConfig::default();
        let error = |rule: HingeRule| {
            let fit = fit_centre(&frame, &foot, Some(&frame_tracks[2]), rule, &config).unwrap();
            let sq: f64 = fit.world.iter().zip(&truth).map(|(c, t)| (c.unwrap() - *t).length_squared()).sum();
            ((sq / frames as f64).sqrt(), fit.hinge)
        };
        let (sphere_error, sphere_hinge) =
            error(HingeRule { eigen_ratio: config.hinge_eigen_ratio, max_shift_mm: f64::INFINITY, hinge_pair: false });
        let (rule_error, rule_hinge) = error(HingeRule {
            eigen_ratio: config.anatomical_hinge_eigen_ratio,
            max_shift_mm: config.anatomical_hinge_max_shift_mm,
            hinge_pair: false,
        });
        eprintln!("sphere fit {sphere_error:.2} mm (hinge {sphere_hinge}), ankle rule {rule_error:.2} mm (hinge {rule_hinge})");
        assert!(!sphere_hinge && rule_hinge);
        // Measured: 10.55 mm by the sphere fit, 3.81 mm by the rule (what is left is the subtalar
        // turn's pull across the axis).
        assert!(sphere_error > 8.0, "the sphere fit alone is off by {sphere_error:.2} mm");
        assert!(rule_error < 5.0, "the ankle rule leaves {rule_error:.2} mm");
        // A rule that would move the centre further than a subtalar offset is not applied.
        let (_, strict_hinge) = error(HingeRule { eigen_ratio: config.anatomical_hinge_eigen_ratio, max_shift_mm: 1.0, hinge_pair: false });
        assert!(!strict_hinge);
    }

    /// A two-segment arm: an upper arm (3 markers) turning in a ball joint at the origin of a
    /// moving "thorax", and a forearm (3 markers) on a hinge at the elbow.
    #[test]
    fn ball_and_hinge_centres_are_recovered_exactly_from_rigid_markers() {
        let frames = 400;
        let shoulder_local = DVec3::new(-180.0, 0.0, 1400.0);
        let elbow_in_upper = DVec3::new(0.0, 0.0, -300.0);
        let names: Vec<String> =
            ["T10", "STRN", "C7", "LUPA", "LELB", "LSHX", "LFRM", "LWRA", "LWRB"].iter().map(|s| s.to_string()).collect();
        let joints: Vec<String> =
            ["vt10", "vt10", "vc7", "l_shoulder", "l_elbow", "l_shoulder", "l_elbow", "l_radiocarpal", "l_radiocarpal"]
                .iter()
                .map(|s| s.to_string())
                .collect();
        let thorax_pts = [DVec3::new(0.0, -100.0, 1300.0), DVec3::new(0.0, 120.0, 1250.0), DVec3::new(0.0, -80.0, 1500.0)];
        let upper_pts = [DVec3::new(-50.0, 0.0, -150.0), DVec3::new(-40.0, 0.0, -300.0), DVec3::new(0.0, 45.0, -120.0)];
        let fore_pts = [DVec3::new(0.0, 40.0, -120.0), DVec3::new(-25.0, 0.0, -250.0), DVec3::new(25.0, 0.0, -255.0)];
        let mut t = Trajectories::new(names, 0, frames, 120.0);
        let mut truth_shoulder = Vec::new();
        let mut truth_elbow = Vec::new();
        for f in 0..frames {
            let s = f as f64 / frames as f64 * std::f64::consts::TAU;
            let thorax = DQuat::from_rotation_z(0.3 * s.sin()) * DQuat::from_rotation_x(0.1 * (2.0 * s).sin());
            let thorax_x = DVec3::new(10.0 * s.cos(), 0.0, 0.0);
            let arm = DQuat::from_rotation_y(1.2 * s.sin())
                * DQuat::from_rotation_x(0.8 * (1.7 * s).sin())
                * DQuat::from_rotation_z(0.5 * (0.7 * s).cos());
            let elbow = DQuat::from_rotation_x(1.0 + 0.9 * (2.3 * s).sin());
            let shoulder_w = thorax * shoulder_local + thorax_x;
            let upper = thorax * arm;
            let elbow_w = shoulder_w + upper * elbow_in_upper;
            let fore = upper * elbow;
            for (i, p) in thorax_pts.iter().enumerate() {
                t.set(f, i, sample(thorax * *p + thorax_x));
            }
            for (i, p) in upper_pts.iter().enumerate() {
                t.set(f, 3 + i, sample(shoulder_w + upper * *p));
            }
            for (i, p) in fore_pts.iter().enumerate() {
                t.set(f, 6 + i, sample(elbow_w + fore * *p));
            }
            truth_shoulder.push(shoulder_w);
            truth_elbow.push(elbow_w);
        }
        let result = locate_joints(&t, &joints, &LocalisationConfig::default());
        assert_eq!(result.groups.len(), 3, "groups {:?}", result.groups);
        let s = Localisation::key_index("l_shoulder").unwrap();
        let e = Localisation::key_index("l_elbow").unwrap();
        assert_eq!(result.fits[s].method, LocationMethod::Sphere);
        assert_eq!(result.fits[e].method, LocationMethod::Hinge);
        for f in 0..frames {
            let ds = (result.centres[f][s].unwrap() - truth_shoulder[f]).length();
            let de = (result.centres[f][e].unwrap() - truth_elbow[f]).length();
            assert!(ds < 1e-6, "frame {f}: shoulder off by {ds}");
            // The hinge rule puts the elbow where the humerus meets the axis: exact here.
            assert!(de < 1e-6, "frame {f}: elbow off by {de}");
        }
        assert!(result.fits[s].range_of_motion_deg > 60.0);
        assert!(result.fits[s].residual_rms_mm < 1e-6);
    }
}
