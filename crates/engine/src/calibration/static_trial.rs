//! Subject calibration from a static trial with anatomical landmarks, for labs without a gym
//! (beyond the paper, whose §3.1 locates joints from a gym's motion).
//!
//! In: a labelled static trial (3-D markers, the performer standing still) and its marker set,
//! whose markers carry optional landmark roles ([`Landmark`]: ASIS, epicondyles, malleoli, ...) and
//! a `static_only` flag. Out: a [`StaticCalibration`], the same [`Calibration`] a gym gives (the
//! scaled skeleton, the marker model with rigid offsets), so `skelcap capture` uses it unchanged.
//!
//! Algorithm:
//! 1. **Joint centres from landmarks**, per frame, with published rules ([`LandmarkRegression`]):
//!    - hip: Harrington et al. 2007 from the pelvis's width and depth (default), or Davis et al.
//!      1991 from the leg length ([`HipRegression`]);
//!    - knee, ankle, elbow, wrist: the midpoint of the two landmarks straddling the joint's axis
//!      (femoral epicondyles, malleoli, humeral epicondyles, styloids);
//!    - shoulder: Rab et al. 2002, below the acromion marker by 17% of the upper arm's length.
//!
//!    A joint whose landmarks the marker set lacks (no medial markers, one wrist marker) is not
//!    located by the static: the skeleton the others scale places it from the anthropometric
//!    table. A landmark the set has but the trial lacks is an error naming the missing markers
//!    ([`StaticTrialError::MissingLandmarks`]), since the subject would silently be worse.
//! 2. **The gym path from there on** ([`calibrate_located`]): limb lengths and the scaled template
//!    (§3.1.3), the fits to centres and markers and the marker model (§3.1.4), and the rigid
//!    offsets' refinement ([`refine_rigid_offsets`], §4.3.5), each marker's offset measured in its
//!    segment's frame over the static's frames.
//! 3. The `static_only` markers (taken off before the motion) leave the marker model, and the rigid
//!    marker pairs are the pairs on one segment of the set: a static shows every distance constant,
//!    so it cannot tell a rigid pair from one across a joint.
//!
//! A static's centres are where the regressions put them, no better: Harrington's hip is within
//! about 15 mm of MRI in its own cohort and can be further off where the pelvis markers sit on
//! thick soft tissue; Rab's shoulder offset is a population average along the trunk's vertical.

use glam::DVec3;

use crate::calibration::joint_localisation::{JointFit, LandmarkRegression, Localisation, LocationMethod, KEY_JOINTS};
use crate::calibration::marker_pairs::MarkerPair;
use crate::calibration::rigid_offsets::refine_rigid_offsets;
use crate::calibration::statistics::median;
use crate::calibration::{calibrate_located, Calibration, CalibrationConfig, CalibrationError};
use crate::io::c3d::C3dPoints;
use crate::io::trajectories::{Ident, MarkerSample, Source, Trajectories};
use crate::skeleton::fitting::{FitConfig, FitError};
use crate::skeleton::markerset::{Landmark, MarkerSet, Side};
use crate::skeleton::{Anthropometry, Skeleton, SkeletonError};

/// The hip joint centre's regression.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum HipRegression {
    /// Harrington, Zavatsky, Lawson, Yuan and Theologis, "Prediction of the hip joint centre in
    /// adults, children, and patients with cerebral palsy based on magnetic resonance imaging",
    /// J Biomech 40(3):595-602, 2007: in the pelvis's frame (origin the ASIS midpoint; x anterior,
    /// y superior, z lateral), x = -0.24 PD - 9.9, y = -0.30 PW - 10.9, z = 0.33 PW + 7.3 (mm), with
    /// PW the inter-ASIS distance and PD the distance from the ASIS midpoint to the PSIS midpoint
    /// (a sacrum marker stands for the PSIS midpoint).
    Harrington2007,
    /// Davis, Õunpuu, Tyburski and Gage, "A gait analysis data collection and reduction
    /// technique", Hum Mov Sci 10:575-587, 1991, as Vicon's Plug-in Gait applies it: with leg
    /// length L (ASIS to medial malleolus), C = 0.115 L - 15.3, the ASIS-to-trochanter distance
    /// X = 0.1288 L - 48.56, θ = 28.4° and β = 18°: anterior C cos θ sin β - (X + r) cos β,
    /// superior -C cos θ cos β - (X + r) sin β, lateral ½ PW - C sin θ (r the marker radius).
    /// `leg_length_mm` None measures each side's leg from the static (ASIS to medial malleolus).
    Davis1991 { leg_length_mm: Option<f64> },
}

/// Settings of the static-trial calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct StaticTrialConfig {
    /// The fits and the marker model, as for a gym.
    pub calibration: CalibrationConfig,
    pub hip: HipRegression,
    /// Rab, Petuskey and Bagley, "A method for determination of upper extremity kinematics",
    /// Gait Posture 15(2):113-119, 2002: the glenohumeral centre lies below the acromion marker
    /// by this fraction (0.17) of the acromion-elbow distance, along the thorax's vertical (here
    /// the trunk's axis from the hips' midpoint to the acromia's, else the world's up).
    pub shoulder_fraction_of_upper_arm: f64,
    /// Marker radius, mm, for Davis's rule (which measures from the marker's centre to the
    /// skin): 7 mm, half the 14 mm markers of Plug-in Gait.
    pub marker_radius_mm: f64,
    /// Rounds of the rigid-offset refinement ([`crate::calibration::RIGID_OFFSET_ROUNDS`]).
    pub rigid_offset_rounds: usize,
    /// The refinement's per-frame fit (as the gym's).
    pub refine_fit: FitConfig,
}

impl Default for StaticTrialConfig {
    fn default() -> Self {
        Self {
            calibration: CalibrationConfig::default(),
            hip: HipRegression::Harrington2007,
            shoulder_fraction_of_upper_arm: 0.17,
            marker_radius_mm: 7.0,
            rigid_offset_rounds: crate::calibration::RIGID_OFFSET_ROUNDS,
            refine_fit: FitConfig { max_iterations: 20, ..Default::default() },
        }
    }
}

/// Errors of a static-trial calibration.
#[derive(Debug, thiserror::Error)]
pub enum StaticTrialError {
    #[error("the trial has no marker of the marker set")]
    NoMarkersOfTheSet,
    /// Landmarks the marker set places but the trial does not carry (per joint: the markers).
    #[error("the static trial lacks landmark markers of the marker set: {}", describe_missing(.missing))]
    MissingLandmarks { missing: Vec<(String, Vec<String>)> },
    #[error("calibration: {0}")]
    Calibration(#[from] CalibrationError),
    #[error("rigid marker offsets: {0}")]
    RigidOffsets(FitError),
    #[error(transparent)]
    Skeleton(#[from] SkeletonError),
}

fn describe_missing(missing: &[(String, Vec<String>)]) -> String {
    missing.iter().map(|(joint, markers)| format!("{joint} needs {}", markers.join(", "))).collect::<Vec<_>>().join("; ")
}

/// A static trial calibrated by [`calibrate_static`].
#[derive(Debug, Clone)]
pub struct StaticCalibration {
    /// The calibration; its marker model and pairs without the `static_only` markers.
    pub calibration: Calibration,
    /// The trial's markers of the set, as calibrated (static-only ones included).
    pub trajectories: Trajectories,
    /// RMS marker residual of the global fit over the trial, mm.
    pub marker_residual_rms_mm: f64,
    /// The `static_only` markers left out of the marker model.
    pub static_only_markers: Vec<String>,
    /// Seconds the calibration took.
    pub seconds: f64,
}

/// The trial's markers that `set` knows, as labelled trajectories (the rest are returned by
/// name). Frames keep the file's numbering from 0.
pub fn trial_trajectories(points: &C3dPoints, set: &MarkerSet) -> (Trajectories, Vec<String>) {
    let (known, unknown): (Vec<usize>, Vec<usize>) = (0..points.labels.len()).partition(|&p| set.marker(&points.labels[p]).is_some());
    let names: Vec<String> = known.iter().map(|&p| points.labels[p].clone()).collect();
    let mut trajectories = Trajectories::new(names, 0, points.frame_count, points.frame_rate);
    for f in 0..points.frame_count {
        for (m, &p) in known.iter().enumerate() {
            if let Some(position) = points.position(f, p) {
                trajectories.set(f, m, Some(MarkerSample { position, source: Source::Trinocular, ident: Ident::Label, views: 0 }));
            }
        }
    }
    (trajectories, unknown.into_iter().map(|p| points.labels[p].clone()).collect())
}

/// Calibrate a subject from a static trial's labelled `trajectories` with the landmark roles of
/// `set` (module docs). `progress(stage, done, total)` may return false to stop the fits early.
pub fn calibrate_static(
    trajectories: &Trajectories,
    set: &MarkerSet,
    config: &StaticTrialConfig,
    progress: &mut dyn FnMut(&str, usize, usize) -> bool,
) -> Result<StaticCalibration, StaticTrialError> {
    let clock = std::time::Instant::now();
    if trajectories.marker_count() == 0 {
        return Err(StaticTrialError::NoMarkersOfTheSet);
    }
    let localisation = locate_from_landmarks(trajectories, set, config)?;
    let marker_joints: Vec<String> =
        trajectories.marker_names.iter().map(|n| set.marker(n).map(|m| m.joint.clone()).unwrap_or_default()).collect();
    let template = Skeleton::default_template()?;
    let table = Anthropometry::default_table(&template)?;
    let mut calibration = calibrate_located(trajectories, &marker_joints, localisation, &template, &table, &config.calibration, progress)?;
    let mut rigid_poses = calibration.poses.clone();
    refine_rigid_offsets(
        &calibration.skeleton,
        trajectories,
        &mut calibration.markers,
        &mut rigid_poses,
        config.rigid_offset_rounds,
        &config.refine_fit,
        &mut |done, total| progress("refining the rigid marker offsets", done, total),
    )
    .map_err(StaticTrialError::RigidOffsets)?;
    let residuals: Vec<f64> = calibration.marker_rms_mm.iter().flatten().copied().collect();
    let marker_residual_rms_mm = (residuals.iter().map(|r| r * r).sum::<f64>() / residuals.len().max(1) as f64).sqrt();

    let static_only = |name: &str| set.marker(name).is_some_and(|m| m.static_only);
    let static_only_markers: Vec<String> = trajectories.marker_names.iter().filter(|n| static_only(n)).cloned().collect();
    calibration.markers.retain(|m| !static_only(&m.name));
    let segment = |name: &str| set.marker(name).map(|m| m.segment.as_str());
    calibration.marker_pairs = std::mem::take(&mut calibration.marker_pairs)
        .into_iter()
        .filter(|p: &MarkerPair| !static_only(&p.a) && !static_only(&p.b) && segment(&p.a).is_some() && segment(&p.a) == segment(&p.b))
        .collect();
    Ok(StaticCalibration {
        calibration,
        trajectories: trajectories.clone(),
        marker_residual_rms_mm,
        static_only_markers,
        seconds: clock.elapsed().as_secs_f64(),
    })
}

/// A landmark a rule needs, on a side (None for the sacrum).
type Need = (Landmark, Option<Side>);

/// Why the static did not locate a key joint (its [`JointFit::problem`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
enum Unlocated {
    /// The set has no marker on these landmarks (named with their side).
    #[error("not located by the static: the marker set has no {} marker (placed by the scaled skeleton's anthropometric table)", .0.join(", "))]
    NotInSet(Vec<String>),
    /// The set has them, the trial lacks them ([`StaticTrialError::MissingLandmarks`] then stops).
    #[error("the static lacks its landmark markers")]
    AbsentFromTrial,
    #[error("Davis's rule needs the leg length: give it, or mark the ASIS and medial malleolus in the static")]
    NoLegLength,
    #[error("no landmark rule for the lumbosacral joint (placed by the pelvis markers and the hips)")]
    NoRule,
    #[error("its landmark markers are never all seen in one frame")]
    NeverTogether,
}

/// Where a joint's rule finds a landmark: the trial's marker, or why not.
enum Found {
    Marker(usize),
    /// The set places a marker there, but the trial lacks it (its name).
    AbsentFromTrial(String),
    /// The set has no marker on that landmark.
    NotInSet,
}

/// The key joints located from `set`'s landmarks in each frame of `trajectories` (module docs,
/// step 1), as a [`Localisation`] the gym's later steps take.
pub fn locate_from_landmarks(
    trajectories: &Trajectories,
    set: &MarkerSet,
    config: &StaticTrialConfig,
) -> Result<Localisation, StaticTrialError> {
    let frames = trajectories.frame_count();
    let find = |landmark: Landmark, side: Option<Side>| -> Found {
        let candidates = set.landmark_markers(landmark, side);
        if candidates.is_empty() {
            return Found::NotInSet;
        }
        for c in &candidates {
            if let Some(m) = trajectories.marker_index(&c.marker) {
                if (0..frames).any(|f| trajectories.get(f, m).is_some()) {
                    return Found::Marker(m);
                }
            }
        }
        Found::AbsentFromTrial(candidates[0].marker.clone())
    };
    let at = |m: usize, f: usize| trajectories.get(f, m).map(|s| s.position);
    let key = |name: &str| KEY_JOINTS.iter().position(|k| *k == name).expect("a key joint");

    let mut located = Located { centres: vec![[None; 13]; frames], fits: vec![None; 13] };
    let mut missing: Vec<(String, Vec<String>)> = Vec::new();

    // Resolves a rule's landmarks: Ok(markers) when all are in the trial; Err(problem) else, with
    // the absent markers recorded.
    let resolve = |joint: &str, needs: &[Need], missing: &mut Vec<(String, Vec<String>)>| {
        let found: Vec<Found> = needs.iter().map(|&(l, s)| find(l, s)).collect();
        let absent: Vec<String> = found
            .iter()
            .zip(needs)
            .filter_map(|(f, (l, _))| match f {
                Found::AbsentFromTrial(name) => Some(format!("{name} ({l})")),
                _ => None,
            })
            .collect();
        if !absent.is_empty() {
            missing.push((joint.to_string(), absent));
        }
        let not_in_set: Vec<String> = found
            .iter()
            .zip(needs)
            .filter_map(|(f, (l, s))| match f {
                Found::NotInSet => Some(format!("{}{l}", s.map(|s| format!("{} ", s.as_str())).unwrap_or_default())),
                _ => None,
            })
            .collect();
        if !not_in_set.is_empty() {
            return Err(Unlocated::NotInSet(not_in_set));
        }
        found
            .into_iter()
            .map(|f| match f {
                Found::Marker(m) => Ok(m),
                _ => Err(Unlocated::AbsentFromTrial),
            })
            .collect::<Result<Vec<usize>, Unlocated>>()
    };

    // Pelvis: the ASIS, and the PSIS or else the sacrum marker.
    let pelvis_needs_psis = [
        (Landmark::Asis, Some(Side::Left)),
        (Landmark::Asis, Some(Side::Right)),
        (Landmark::Psis, Some(Side::Left)),
        (Landmark::Psis, Some(Side::Right)),
    ];
    let pelvis_needs_sacrum = [(Landmark::Asis, Some(Side::Left)), (Landmark::Asis, Some(Side::Right)), (Landmark::Sacrum, None)];
    let has_psis = matches!(find(Landmark::Psis, Some(Side::Left)), Found::Marker(_) | Found::AbsentFromTrial(_))
        && matches!(find(Landmark::Psis, Some(Side::Right)), Found::Marker(_) | Found::AbsentFromTrial(_));
    let pelvis_markers =
        if has_psis { resolve("hips", &pelvis_needs_psis, &mut missing) } else { resolve("hips", &pelvis_needs_sacrum, &mut missing) };
    let pelvis_at = |f: usize| -> Option<PelvisFrame> {
        let markers = pelvis_markers.as_ref().ok()?;
        let p: Vec<DVec3> = markers.iter().map(|&m| at(m, f)).collect::<Option<_>>()?;
        let back = if p.len() == 4 { 0.5 * (p[2] + p[3]) } else { p[2] };
        PelvisFrame::new(p[0], p[1], back)
    };
    let midpoint_rule = |lateral: Landmark, medial: Landmark| move |side: Side| [(lateral, Some(side)), (medial, Some(side))];
    let knee = midpoint_rule(Landmark::LateralFemoralEpicondyle, Landmark::MedialFemoralEpicondyle);
    let ankle = midpoint_rule(Landmark::LateralMalleolus, Landmark::MedialMalleolus);
    let elbow = midpoint_rule(Landmark::LateralHumeralEpicondyle, Landmark::MedialHumeralEpicondyle);
    let wrist = midpoint_rule(Landmark::RadialStyloid, Landmark::UlnarStyloid);

    let names = |markers: &[usize]| -> Vec<String> { markers.iter().map(|&m| trajectories.marker_names[m].clone()).collect() };
    let mut unlocated: Vec<(String, Unlocated)> = Vec::new();

    // Knees, ankles, elbows, wrists: midpoints.
    for side in [Side::Left, Side::Right] {
        let rules: [(&str, [Need; 2], LandmarkRegression); 4] = [
            ("knee", knee(side), LandmarkRegression::EpicondyleMidpoint),
            ("talocrural", ankle(side), LandmarkRegression::MalleolusMidpoint),
            ("elbow", elbow(side), LandmarkRegression::HumeralEpicondyleMidpoint),
            ("radiocarpal", wrist(side), LandmarkRegression::StyloidMidpoint),
        ];
        for (name, needs, regression) in rules {
            let joint = format!("{}{name}", side.prefix());
            match resolve(&joint, &needs, &mut missing) {
                Ok(m) => {
                    let track: Vec<Option<DVec3>> = (0..frames).map(|f| Some(0.5 * (at(m[0], f)? + at(m[1], f)?))).collect();
                    located.record(key(&joint), located_fit(&joint, regression, names(&m), &track), track);
                }
                Err(problem) => unlocated.push((joint, problem)),
            }
        }
    }

    // Hips.
    let leg_length = |side: Side| -> Option<f64> {
        if let HipRegression::Davis1991 { leg_length_mm: Some(l) } = config.hip {
            return Some(l);
        }
        let (Found::Marker(a), Found::Marker(m)) = (find(Landmark::Asis, Some(side)), find(Landmark::MedialMalleolus, Some(side))) else {
            return None;
        };
        let mut d: Vec<f64> = (0..frames).filter_map(|f| Some((at(a, f)? - at(m, f)?).length())).collect();
        (!d.is_empty()).then(|| median(&mut d))
    };
    for side in [Side::Left, Side::Right] {
        let joint = format!("{}hip", side.prefix());
        let markers = match &pelvis_markers {
            Ok(m) => m.clone(),
            Err(problem) => {
                unlocated.push((joint, problem.clone()));
                continue;
            }
        };
        let (regression, legs) = match config.hip {
            HipRegression::Harrington2007 => (LandmarkRegression::Harrington2007, None),
            HipRegression::Davis1991 { .. } => match leg_length(side) {
                Some(l) => (LandmarkRegression::Davis1991, Some(l)),
                None => {
                    unlocated.push((joint, Unlocated::NoLegLength));
                    continue;
                }
            },
        };
        let track: Vec<Option<DVec3>> = (0..frames)
            .map(|f| {
                let pelvis = pelvis_at(f)?;
                let offset = match legs {
                    None => pelvis.harrington(),
                    Some(l) => pelvis.davis(l, config.marker_radius_mm),
                };
                Some(pelvis.point(offset, side))
            })
            .collect();
        located.record(key(&joint), located_fit(&joint, regression, names(&markers), &track), track);
    }

    // Shoulders, once hips and elbows are known.
    for side in [Side::Left, Side::Right] {
        let joint = format!("{}shoulder", side.prefix());
        let elbow_centre = located.centres.iter().any(|c| c[key(&format!("{}elbow", side.prefix()))].is_some());
        let needs: Vec<Need> = if elbow_centre {
            vec![(Landmark::Acromion, Some(side))]
        } else {
            vec![(Landmark::Acromion, Some(side)), (Landmark::LateralHumeralEpicondyle, Some(side))]
        };
        let markers = match resolve(&joint, &needs, &mut missing) {
            Ok(m) => m,
            Err(problem) => {
                unlocated.push((joint, problem));
                continue;
            }
        };
        let other_acromion = match find(Landmark::Acromion, Some(if side == Side::Left { Side::Right } else { Side::Left })) {
            Found::Marker(m) => Some(m),
            _ => None,
        };
        let (elbow_k, hips) = (key(&format!("{}elbow", side.prefix())), [key("l_hip"), key("r_hip")]);
        let track: Vec<Option<DVec3>> = (0..frames)
            .map(|f| {
                let acromion = at(markers[0], f)?;
                let elbow = if elbow_centre { located.centres[f][elbow_k]? } else { at(markers[1], f)? };
                let up = match (other_acromion.and_then(|m| at(m, f)), located.centres[f][hips[0]], located.centres[f][hips[1]]) {
                    (Some(other), Some(l), Some(r)) => (0.5 * (acromion + other) - 0.5 * (l + r)).normalize_or_zero(),
                    _ => DVec3::Z,
                };
                let up = if up == DVec3::ZERO { DVec3::Z } else { up };
                Some(acromion - up * config.shoulder_fraction_of_upper_arm * (acromion - elbow).length())
            })
            .collect();
        located.record(key(&joint), located_fit(&joint, LandmarkRegression::Rab2002, names(&markers), &track), track);
    }

    if !missing.is_empty() {
        missing.sort();
        missing.dedup();
        return Err(StaticTrialError::MissingLandmarks { missing });
    }
    unlocated.push(("sacroiliac".into(), Unlocated::NoRule));
    for (joint, problem) in unlocated {
        let k = key(&joint);
        if located.fits[k].is_none() {
            located.fits[k] = Some(JointFit {
                joint,
                method: LocationMethod::NotLocated,
                frame_markers: Vec::new(),
                moving_markers: Vec::new(),
                frames_used: 0,
                residual_rms_mm: 0.0,
                range_of_motion_deg: 0.0,
                problem: Some(problem.to_string()),
                regression: None,
            });
        }
    }
    let fits = located.fits.into_iter().map(|f| f.expect("every key joint has a fit")).collect();
    Ok(Localisation { centres: located.centres, fits, groups: Vec::new() })
}

/// The key joints located so far: per frame the centres, per joint its fit.
struct Located {
    centres: Vec<[Option<DVec3>; 13]>,
    fits: Vec<Option<JointFit>>,
}

impl Located {
    /// Key joint `k` located as `fit` says, at `track`'s per-frame centres.
    fn record(&mut self, k: usize, fit: JointFit, track: Vec<Option<DVec3>>) {
        for (f, c) in track.into_iter().enumerate() {
            self.centres[f][k] = c;
        }
        self.fits[k] = Some(fit);
    }
}

/// The fit of a joint located by a landmark rule: its markers, the frames it was located in, and
/// as the residual, the RMS distance of the per-frame centres from their median (how still the
/// static was, and the markers' noise).
fn located_fit(joint: &str, regression: LandmarkRegression, markers: Vec<String>, track: &[Option<DVec3>]) -> JointFit {
    let points: Vec<DVec3> = track.iter().flatten().copied().collect();
    let (_, spread) = crate::calibration::rigid_offsets::median_offset(&points);
    JointFit {
        joint: joint.to_string(),
        method: if points.is_empty() { LocationMethod::NotLocated } else { LocationMethod::StaticLandmarks },
        frame_markers: markers,
        moving_markers: Vec::new(),
        frames_used: points.len(),
        residual_rms_mm: if spread.is_finite() { spread } else { 0.0 },
        range_of_motion_deg: 0.0,
        problem: points.is_empty().then(|| Unlocated::NeverTogether.to_string()),
        regression: Some(regression),
    }
}

/// The pelvis's anatomical frame in one frame of the static (Harrington's and the ISB's axes).
#[derive(Debug, Clone, Copy)]
struct PelvisFrame {
    /// The ASIS midpoint.
    origin: DVec3,
    anterior: DVec3,
    superior: DVec3,
    /// Towards the right ASIS.
    right: DVec3,
    /// Inter-ASIS distance, mm.
    width_mm: f64,
    /// ASIS midpoint to PSIS midpoint (or sacrum), mm.
    depth_mm: f64,
}

/// A hip centre's offset from the ASIS midpoint in the pelvis frame, mm.
#[derive(Debug, Clone, Copy)]
struct HipOffset {
    anterior: f64,
    superior: f64,
    lateral: f64,
}

impl PelvisFrame {
    /// From the left and right ASIS and the PSIS midpoint (or sacrum); None when degenerate.
    fn new(left_asis: DVec3, right_asis: DVec3, back: DVec3) -> Option<Self> {
        let origin = 0.5 * (left_asis + right_asis);
        let right = (right_asis - left_asis).normalize_or_zero();
        let forward = origin - back;
        let anterior = (forward - right * forward.dot(right)).normalize_or_zero();
        if right == DVec3::ZERO || anterior == DVec3::ZERO {
            return None;
        }
        // x anterior, y superior, z right: y = z × x.
        let superior = right.cross(anterior);
        Some(Self { origin, anterior, superior, right, width_mm: (right_asis - left_asis).length(), depth_mm: forward.length() })
    }

    /// Harrington et al. 2007's regression ([`HipRegression::Harrington2007`]).
    fn harrington(&self) -> HipOffset {
        HipOffset { anterior: -0.24 * self.depth_mm - 9.9, superior: -0.30 * self.width_mm - 10.9, lateral: 0.33 * self.width_mm + 7.3 }
    }

    /// Davis et al. 1991's rule ([`HipRegression::Davis1991`]) for leg length `leg_mm`.
    fn davis(&self, leg_mm: f64, marker_radius_mm: f64) -> HipOffset {
        let (theta, beta) = (28.4f64.to_radians(), 18.0f64.to_radians());
        let c = 0.115 * leg_mm - 15.3;
        let asis_trochanter = 0.1288 * leg_mm - 48.56 + marker_radius_mm;
        HipOffset {
            anterior: c * theta.cos() * beta.sin() - asis_trochanter * beta.cos(),
            superior: -c * theta.cos() * beta.cos() - asis_trochanter * beta.sin(),
            lateral: 0.5 * self.width_mm - c * theta.sin(),
        }
    }

    /// The point at `offset` on `side`.
    fn point(&self, offset: HipOffset, side: Side) -> DVec3 {
        let lateral = if side == Side::Right { self.right } else { -self.right };
        self.origin + self.anterior * offset.anterior + self.superior * offset.superior + lateral * offset.lateral
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The files name each rule as `as_str` does.
    #[test]
    fn the_regressions_are_saved_by_their_names() {
        for r in [
            LandmarkRegression::Harrington2007,
            LandmarkRegression::Davis1991,
            LandmarkRegression::Rab2002,
            LandmarkRegression::StyloidMidpoint,
        ] {
            assert_eq!(serde_json::to_value(r).unwrap(), r.as_str());
        }
    }

    /// A pelvis 250 mm wide and 150 mm deep, facing +x with z up: Harrington's hips sit 45.9 mm
    /// behind, 85.9 mm below and 89.8 mm either side of the ASIS midpoint.
    #[test]
    fn harrington_places_the_hips_in_the_pelvis_frame() {
        let (l, r, back) = (DVec3::new(0.0, 125.0, 1000.0), DVec3::new(0.0, -125.0, 1000.0), DVec3::new(-150.0, 0.0, 1000.0));
        let pelvis = PelvisFrame::new(l, r, back).unwrap();
        assert!((pelvis.superior - DVec3::Z).length() < 1e-12);
        let right = pelvis.point(pelvis.harrington(), Side::Right);
        let left = pelvis.point(pelvis.harrington(), Side::Left);
        let expect = |p: DVec3, y: f64| assert!((p - DVec3::new(-45.9, y, 1000.0 - 85.9)).length() < 1e-9, "{p}");
        expect(right, -(0.33 * 250.0 + 7.3));
        expect(left, 0.33 * 250.0 + 7.3);
    }

    /// Davis for a 900 mm leg and 7 mm markers: C = 88.2 mm, X + r = 67.36 + 7 mm.
    #[test]
    fn davis_follows_plug_in_gait() {
        let pelvis = PelvisFrame::new(DVec3::new(0.0, 125.0, 0.0), DVec3::new(0.0, -125.0, 0.0), DVec3::new(-150.0, 0.0, 0.0)).unwrap();
        let o = pelvis.davis(900.0, 7.0);
        let (c, x) = (0.115 * 900.0 - 15.3, 0.1288 * 900.0 - 48.56 + 7.0);
        let (t, b) = (28.4f64.to_radians(), 18f64.to_radians());
        assert!((o.anterior - (c * t.cos() * b.sin() - x * b.cos())).abs() < 1e-12);
        assert!((o.lateral - (125.0 - c * t.sin())).abs() < 1e-12);
        assert!((o.anterior + 46.74).abs() < 0.01 && (o.superior + 96.76).abs() < 0.01 && (o.lateral - 83.05).abs() < 0.01, "{o:?}");
    }
}
