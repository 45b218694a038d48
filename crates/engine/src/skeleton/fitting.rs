//! Per-frame skeleton fitting by Levenberg–Marquardt (Herda et al. 2000, §3.1.3 initial fit on the
//! key joints, §3.1.4 global fitting on the markers, §3.2 capture; §4.3.4 spine regulariser).
//!
//! In: a [`Skeleton`], the joints to move (the paper's initial fit moves only 10, §3.1.3), targets
//! for one frame — world points bound to a joint either exactly, on a sphere of radius r around it
//! (the paper's marker model: residual `|joint - p| - r`), at a rigid offset in its segment
//! (§4.3.5), or at a rigid offset on a camera's line of sight (a marker one camera alone sees:
//! residual its offset from the line) — and the previous frame's pose as the start. Out: the
//! pose minimising `Σ weight |residual|²` plus the spine regulariser, within the joint limits.
//!
//! Algorithm: Levenberg–Marquardt on the local increments of [`kinematics`](crate::skeleton::kinematics)
//! (never singular, §4.3.3). The normal matrix JᵀWJ is built without any Jacobian: a target on
//! joint j depends on the parameters of j's chain only, and its contribution to the entry of
//! parameters a, b (both on the chain) is `s_aᵀ Gᵀ W G s_b` with `s` the parameters' twists and
//! `G = [-[p]x | I]`, so the 6x6 matrices `GᵀWG` summed over each subtree (like composite inertias)
//! give every entry in 6 multiply-adds. That matrix is zero outside the tree pattern of
//! [`Parametrisation::parent_param`], and factorising it leaves first (`LᵀL`, Featherstone's
//! factorisation of joint-space inertia matrices) creates no fill-in. Joint limits: every trial
//! pose is projected into the limit box, and a limit coordinate sitting on a bound that the
//! descent direction pushes against gets a stiff spring in the linear system (a row
//! `k · dc/dδ`), so the step slides along the bound instead of being cut by the projection
//! (the binding set of projected Newton methods). Spine regulariser: consecutive active
//! joints of each spine chain are pulled towards the same local rotation, anchored joints towards
//! none (residual = stiffness · rotation-vector difference), so the spine shares the torso's
//! rotation smoothly instead of twisting where the torso markers cannot see it.
//!
//! [`Fitter::fit`] is the per-frame warm-started fit; [`Fitter::fit_cold`] starts a take (root
//! first, then the joints without and with limits).

use glam::{DMat3, DQuat, DVec3};

use crate::skeleton::kinematics::{apply_increment, forward_kinematics_into, JointFrames, KinematicsError, Parametrisation, PoseTwists};
use crate::skeleton::{log_rotation, Dofs, Pose, Skeleton};

/// Errors of a fit's inputs.
#[derive(Debug, thiserror::Error)]
pub enum FitError {
    #[error(transparent)]
    Kinematics(#[from] KinematicsError),
    #[error("target {target}: joint index {joint} is outside the skeleton's {joints} joints")]
    UnknownJoint { target: usize, joint: usize, joints: usize },
    #[error("target {target}: {field} must be finite{}", if *non_negative { " and not negative" } else { "" })]
    BadTarget { target: usize, field: &'static str, non_negative: bool },
}

/// How a target point is bound to its joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Attachment {
    /// The target is the joint centre itself (the located key joints of §3.1.3).
    Joint,
    /// The target lies on a sphere of this radius (mm) around the joint centre (§3.1.4).
    Sphere { radius: f64 },
    /// The target is fixed in the segment the joint turns, at this offset in the joint's frame
    /// (mm; the translation of `segment_from_marker`, §4.3.5).
    Rigid { offset_in_segment: DVec3 },
    /// A point fixed in the segment as for `Rigid` lies on the line through the target's
    /// `position` along the unit `direction`: a camera's line of sight to a marker only that
    /// camera sees. The residual is the point's offset from the line (two components).
    Ray { offset_in_segment: DVec3, direction: DVec3 },
}

/// One observation for a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Target {
    pub joint: usize,
    pub attachment: Attachment,
    /// The observed world position, mm.
    pub position: DVec3,
    /// Weight of the squared residual (1 for an ordinary observation).
    pub weight: f64,
}

impl Target {
    pub fn joint(joint: usize, position: DVec3) -> Self {
        Self { joint, attachment: Attachment::Joint, position, weight: 1.0 }
    }
    pub fn sphere(joint: usize, radius: f64, position: DVec3) -> Self {
        Self { joint, attachment: Attachment::Sphere { radius }, position, weight: 1.0 }
    }
    pub fn rigid(joint: usize, offset_in_segment: DVec3, position: DVec3) -> Self {
        Self { joint, attachment: Attachment::Rigid { offset_in_segment }, position, weight: 1.0 }
    }
    /// The segment point at `offset_in_segment` on the line through `origin` along `direction`
    /// (normalised here).
    pub fn ray(joint: usize, offset_in_segment: DVec3, origin: DVec3, direction: DVec3) -> Self {
        Self { joint, attachment: Attachment::Ray { offset_in_segment, direction: direction.normalize() }, position: origin, weight: 1.0 }
    }
}

/// Two unit vectors perpendicular to the unit `direction` and to each other.
fn perpendiculars(direction: DVec3) -> (DVec3, DVec3) {
    let e1 = direction.any_orthonormal_vector();
    (e1, direction.cross(e1))
}

/// The unweighted error (mm) of a target at a pose: the distance from the model point for
/// [`Attachment::Joint`] and [`Attachment::Rigid`], `|distance to joint - radius|` for a sphere.
pub fn target_error_mm(frames: &JointFrames, target: &Target) -> f64 {
    match target.attachment {
        Attachment::Joint => (frames.positions[target.joint] - target.position).length(),
        Attachment::Rigid { offset_in_segment } => (frames.point(target.joint, offset_in_segment) - target.position).length(),
        Attachment::Sphere { radius } => ((frames.positions[target.joint] - target.position).length() - radius).abs(),
        Attachment::Ray { offset_in_segment, direction } => {
            let d = frames.point(target.joint, offset_in_segment) - target.position;
            (d - direction * d.dot(direction)).length()
        }
    }
}

/// Settings of the per-frame fit.
#[derive(Debug, Clone, PartialEq)]
pub struct FitConfig {
    /// Most linear solves per frame. A warm-started frame needs 2-4; a fit from the neutral pose
    /// to an arbitrary posture a few dozen.
    pub max_iterations: usize,
    /// Starting Marquardt damping λ (the system solved is `(H + λ D) δ = -g`, D the diagonal of
    /// H). Small because a warm start is close to the solution, where Gauss-Newton steps are best.
    /// λ then follows Nielsen's rule (H. B. Nielsen, "Damping parameter in Marquardt's method",
    /// IMM-REP-1999-05, DTU): after a step with gain ratio ρ (actual / predicted decrease) > 0,
    /// λ *= max(1/3, 1 - (2ρ - 1)³); after a failed step λ *= ν, ν doubling from 2 with each
    /// successive failure.
    pub initial_lambda: f64,
    /// Lower bound of λ.
    pub min_lambda: f64,
    /// When λ exceeds this, no step lowers the cost any more: the fit stops, converged.
    pub max_lambda: f64,
    /// Floor of the damping diagonal D as a fraction of H's largest diagonal entry. Marquardt's
    /// D alone barely damps directions the targets hardly see (the sphere model of §3.1.4 leaves
    /// many: a forearm's pronation, a head turning about the line to its marker), whose
    /// Gauss-Newton steps then overshoot. 1e-4 keeps those steps short; at 1e-3 warm-started
    /// frames already need a quarter more iterations.
    pub damping_floor_relative: f64,
    /// Longest rotation increment of one step (radians). Far from the solution a Gauss-Newton step
    /// can ask for turns of many radians, which wrap around and throw limbs against their limits;
    /// such a step is shortened to this, keeping its direction (still a descent direction).
    /// 0.5 rad (29°) is several frames of the fastest limb motion at 120 Hz.
    pub max_step_rad: f64,
    /// Converged when an accepted step turns no joint by more than this (radians; 1e-7 rad moves a
    /// point 1 m away by 0.1 µm) …
    pub step_tolerance_rad: f64,
    /// … and moves the root by no more than this (mm).
    pub step_tolerance_mm: f64,
    /// Converged when an accepted step lowers the cost by less than this fraction of it …
    pub cost_tolerance_relative: f64,
    /// … or by less than this (mm²): what is left to gain is then far below any marker's noise,
    /// and the parameters still moving are those the targets do not determine (the sphere model
    /// leaves many such, e.g. a forearm's pronation) drifting on rounding errors.
    pub cost_tolerance_mm2: f64,
    /// Converged when the cost (mm²) falls below this: exact data fitted to 1e-5 mm rms.
    pub cost_floor_mm2: f64,
    /// Stiffness of the spring that holds a limit coordinate on its bound for one solve, as a
    /// multiple of H's largest diagonal entry: large enough to keep the step on the bound, small
    /// enough (1e6 of 1e16) to leave the factorisation accurate.
    pub limit_stiffness_relative: f64,
    /// Spine regulariser stiffness (mm of marker error per radian of difference between
    /// consecutive spinal rotations, §4.3.4); 0 turns it off. 100 mm/rad makes 1° of uneven
    /// bending cost as much as a 1.7 mm marker miss: small next to what the torso markers see, big
    /// next to the nothing they see of twist between vertebrae.
    pub spine_stiffness_mm_per_rad: f64,
    /// Posture prior stiffness (mm of marker error per radian): every active joint's world
    /// orientation is pulled towards the reference set by [`Fitter::set_posture_prior`] (the
    /// previous frame's posture), residual = stiffness · rotation vector of `R Rᵣₑ𝒻ᵀ`. It holds what
    /// the markers do not determine (a forearm's roll under the sphere model, how a shrug shares
    /// itself between clavicle and shoulder) where it was, instead of letting it jump tens of
    /// degrees between frames and the next frame's extrapolation run away with the jump. 0 (the
    /// default) or no reference turns it off. At 10 mm/rad, a segment followed 0.2 rad (a fast
    /// elbow's turn in one frame at 120 Hz) costs 4 mm², against ~400 mm² for a marker 100 mm
    /// out left 20 mm behind.
    pub posture_prior_mm_per_rad: f64,
    /// Keep active joints inside their limits …
    pub enforce_limits: bool,
    /// … widened by this on each side (radians). The template's limits are a generic adult's
    /// range from a table; a real performer's fitted joints pass them (a karateka's wrist, a
    /// calibrated hand frame a few tens of degrees off the template's), and a fit held on a bound
    /// it should cross stalls against it frame after frame.
    pub limit_margin_rad: f64,
    /// Stiffness of the soft zone between a limit and its widened bound (mm of marker error per
    /// radian past the limit): a coordinate the markers carry past its table limit costs this
    /// much, so only marker evidence moves it there, and a turn the markers leave free stays
    /// inside. 0 turns it off.
    pub soft_limit_mm_per_rad: f64,
}

/// The soft limit zone capture and calibration fit with ([`FitConfig::limit_margin_rad`],
/// [`FitConfig::soft_limit_mm_per_rad`]): 30° past a table limit, at 30 mm per radian.
pub const SOFT_LIMIT_MARGIN_RAD: f64 = 30f64.to_radians();
pub const SOFT_LIMIT_MM_PER_RAD: f64 = 30.0;

impl Default for FitConfig {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            initial_lambda: 1e-6,
            min_lambda: 1e-7,
            max_lambda: 1e8,
            damping_floor_relative: 1e-4,
            step_tolerance_rad: 1e-7,
            step_tolerance_mm: 1e-4,
            cost_tolerance_relative: 1e-6,
            cost_tolerance_mm2: 1e-8,
            cost_floor_mm2: 1e-10,
            limit_stiffness_relative: 1e6,
            max_step_rad: 0.5,
            spine_stiffness_mm_per_rad: 100.0,
            posture_prior_mm_per_rad: 0.0,
            enforce_limits: true,
            limit_margin_rad: 0.0,
            soft_limit_mm_per_rad: 0.0,
        }
    }
}

/// The posture prior's turns at `frames`, `(joint, log(R Rᵣₑ𝒻ᵀ))` (its residual divided by the
/// stiffness), for every active joint of the reference `prior_rotations`; none when the prior is
/// off or has no reference.
fn prior_turns<'a>(
    prior_rotations: &'a [DQuat],
    params: &'a Parametrisation,
    frames: &'a JointFrames,
    config: &FitConfig,
) -> impl Iterator<Item = (usize, DVec3)> + 'a {
    let on = config.posture_prior_mm_per_rad > 0.0;
    prior_rotations
        .iter()
        .enumerate()
        .filter(move |&(j, _)| on && params.is_active(j))
        .map(move |(j, &reference)| (j, log_rotation(frames.rotations[j] * reference.inverse())))
}

/// What a fit did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitReport {
    /// Linear solves performed.
    pub iterations: usize,
    /// Cost (Σ weight |residual|² + regulariser, mm²) of the start, after projection into limits.
    pub initial_cost: f64,
    /// Cost of the result.
    pub cost: f64,
    /// Whether a convergence test (not the iteration limit) stopped the fit.
    pub converged: bool,
}

impl FitReport {
    /// The result's cost as an RMS residual over `targets` (the fit's targets), weighted by their
    /// weights (a total weight under 1 counts as 1), mm: what a restart threshold compares.
    pub fn weighted_rms_mm(&self, targets: &[Target]) -> f64 {
        (self.cost / targets.iter().map(|t| t.weight).sum::<f64>().max(1.0)).sqrt()
    }
}

/// `GᵀWG` and `GᵀW r` summed over the targets of a subtree: `aa`, `ab`, `bb` are the angular-angular,
/// angular-linear and linear-linear blocks.
#[derive(Debug, Clone, Copy)]
struct Composite {
    aa: DMat3,
    ab: DMat3,
    bb: DMat3,
    f_angular: DVec3,
    f_linear: DVec3,
}

impl Composite {
    const ZERO: Self = Self { aa: DMat3::ZERO, ab: DMat3::ZERO, bb: DMat3::ZERO, f_angular: DVec3::ZERO, f_linear: DVec3::ZERO };

    fn add(&mut self, other: &Composite) {
        self.aa += other.aa;
        self.ab += other.ab;
        self.bb += other.bb;
        self.f_angular += other.f_angular;
        self.f_linear += other.f_linear;
    }
}

fn skew(p: DVec3) -> DMat3 {
    DMat3::from_cols(DVec3::new(0.0, p.z, -p.y), DVec3::new(-p.z, 0.0, p.x), DVec3::new(p.y, -p.x, 0.0))
}

fn outer(a: DVec3, b: DVec3) -> DMat3 {
    DMat3::from_cols(a * b.x, a * b.y, a * b.z)
}

/// Inverse right Jacobian of SO(3): `log(exp(φ) exp(δ)) ≈ φ + Jr⁻¹(φ) δ`.
fn inverse_right_jacobian(phi: DVec3) -> DMat3 {
    let theta2 = phi.length_squared();
    let theta = theta2.sqrt();
    let c = if theta < 1e-4 { 1.0 / 12.0 + theta2 / 720.0 } else { 1.0 / theta2 - (1.0 + theta.cos()) / (2.0 * theta * theta.sin()) };
    let k = skew(phi);
    DMat3::IDENTITY + k * 0.5 + k * k * c
}

/// A reusable per-frame fitter for one skeleton and one choice of active joints.
pub struct Fitter<'s> {
    skeleton: &'s Skeleton,
    params: Parametrisation,
    /// Consecutive active joints of the spine chains (ancestor first).
    spine_pairs: Vec<(usize, usize)>,
    /// Active anchored spine joints.
    spine_anchors: Vec<usize>,
    /// World orientations of the posture prior's reference, per joint (empty: no prior).
    prior_rotations: Vec<DQuat>,
    frames: JointFrames,
    trial_frames: JointFrames,
    /// Per joint, its limit coordinates ([`Dofs::coordinates`]) in `pose` and in `trial`, kept
    /// from the clamping that computed them (zero for inactive joints).
    coordinates: Vec<[f64; 3]>,
    trial_coordinates: Vec<[f64; 3]>,
    trial: Pose,
    twists: PoseTwists,
    composites: Vec<Composite>,
    /// Undamped JᵀWJ.
    hessian: TreeMatrix,
    /// Its damped copy, factorised in place.
    factor: TreeMatrix,
    gradient: Vec<f64>,
    step: Vec<f64>,
}

impl<'s> Fitter<'s> {
    /// A fitter moving the joints flagged in `active` (one flag per joint; see
    /// [`Skeleton::initial_fit_mask`] and [`Skeleton::full_mask`]).
    pub fn new(skeleton: &'s Skeleton, active: &[bool]) -> Result<Self, FitError> {
        let params = Parametrisation::new(skeleton, active)?;
        let mut spine_pairs = Vec::new();
        for chain in &skeleton.spine().chains {
            let members: Vec<usize> = chain.iter().copied().filter(|&j| params.is_active(j)).collect();
            spine_pairs.extend(members.windows(2).map(|w| (w[0], w[1])));
        }
        let spine_anchors = skeleton.spine().anchored.iter().copied().filter(|&j| params.is_active(j)).collect();
        let n = params.len();
        Ok(Self {
            skeleton,
            spine_pairs,
            spine_anchors,
            prior_rotations: Vec::new(),
            frames: JointFrames::default(),
            trial_frames: JointFrames::default(),
            coordinates: vec![[0.0; 3]; skeleton.len()],
            trial_coordinates: vec![[0.0; 3]; skeleton.len()],
            trial: Pose::rest(skeleton),
            twists: PoseTwists::default(),
            composites: vec![Composite::ZERO; skeleton.len()],
            hessian: TreeMatrix::new(&params),
            factor: TreeMatrix::new(&params),
            gradient: vec![0.0; n],
            step: vec![0.0; n],
            params,
        })
    }

    /// The parametrisation the fitter moves.
    pub fn parametrisation(&self) -> &Parametrisation {
        &self.params
    }

    /// Set (or with `None` clear) the reference posture of the posture prior
    /// ([`FitConfig::posture_prior_mm_per_rad`]) for the fits that follow.
    pub fn set_posture_prior(&mut self, reference: Option<&Pose>) -> Result<(), FitError> {
        self.prior_rotations.clear();
        if let Some(reference) = reference {
            let mut frames = JointFrames::default();
            forward_kinematics_into(self.skeleton, reference, &mut frames)?;
            self.prior_rotations = frames.rotations;
        }
        Ok(())
    }

    /// Fit one frame: `pose` is the start (the previous frame's result) and receives the result.
    pub fn fit(&mut self, targets: &[Target], pose: &mut Pose, config: &FitConfig) -> Result<FitReport, FitError> {
        self.validate(targets)?;
        let skeleton = self.skeleton;
        // The start onto the joints' degrees of freedom (and into their limits): the steps are
        // taken in them, so a start off them would make every trial, however short, a jump (a
        // universal elbow extrapolated from two frames stalled the fit at its start, frame after
        // frame, the elbow ever further off; see docs/experiments.md).
        let margin = if config.enforce_limits { config.limit_margin_rad } else { f64::INFINITY };
        let excess2 = clamp_active(skeleton, &self.params, pose, margin, &mut self.coordinates);
        let excess2 = if config.enforce_limits { excess2 } else { 0.0 };
        forward_kinematics_into(skeleton, pose, &mut self.frames)?;
        let mut cost = self.cost(targets, pose, &self.frames, excess2, config);
        let initial_cost = cost;
        let mut lambda = config.initial_lambda;
        let mut nu = 2.0;
        let mut iterations = 0;
        let mut converged = self.params.is_empty() || cost <= config.cost_floor_mm2;
        let mut built = false;
        while !converged && iterations < config.max_iterations {
            if !built {
                self.build(targets, pose, config);
                built = true;
            }
            iterations += 1;
            let solved = self.solve_damped(lambda, config);
            let mut gain = -1.0;
            if solved {
                self.trial.clone_from(pose);
                apply_increment(skeleton, &self.params, &mut self.trial, &self.step)?;
                let mut trial_excess2 = 0.0;
                if config.enforce_limits {
                    trial_excess2 =
                        clamp_active(skeleton, &self.params, &mut self.trial, config.limit_margin_rad, &mut self.trial_coordinates);
                }
                forward_kinematics_into(skeleton, &self.trial, &mut self.trial_frames)?;
                let trial_cost = self.cost(targets, &self.trial, &self.trial_frames, trial_excess2, config);
                let predicted = self.predicted_decrease();
                if trial_cost < cost && predicted > 0.0 {
                    gain = (cost - trial_cost) / predicted;
                    let decrease = cost - trial_cost;
                    std::mem::swap(pose, &mut self.trial);
                    std::mem::swap(&mut self.frames, &mut self.trial_frames);
                    std::mem::swap(&mut self.coordinates, &mut self.trial_coordinates);
                    cost = trial_cost;
                    built = false;
                    converged = self.step_is_small(config)
                        || decrease <= config.cost_tolerance_mm2
                        || decrease <= config.cost_tolerance_relative * (cost + decrease)
                        || cost <= config.cost_floor_mm2;
                }
            }
            if gain > 0.0 {
                lambda = (lambda * (1.0 - (2.0 * gain - 1.0).powi(3)).max(1.0 / 3.0)).max(config.min_lambda);
                nu = 2.0;
            } else {
                lambda *= nu;
                nu *= 2.0;
                converged = lambda > config.max_lambda;
            }
        }
        Ok(FitReport { iterations, initial_cost, cost, converged })
    }

    /// Fit a frame far from the start pose (the first frame of a take, or a lost track): the root
    /// alone first, then all active joints without limits, then with them. A warm start follows
    /// its frame with small steps, but from far away the joint limits turn the way into a maze:
    /// early, long steps throw limbs against their limits where the descent direction keeps them
    /// (on random postures taking each joint up to half its range from the neutral pose, 41
    /// markers, limits from the start recovered 27 of 50 postures, this order 50 of 50). Each stage
    /// may take `config.max_iterations`. The report sums the iterations of the three stages and
    /// gives the first stage's initial cost.
    pub fn fit_cold(&mut self, targets: &[Target], pose: &mut Pose, config: &FitConfig) -> Result<FitReport, FitError> {
        self.validate(targets)?;
        let mut stages: Vec<FitReport> = Vec::with_capacity(3);
        if self.params.is_active(0) {
            let mut root_only = vec![false; self.skeleton.len()];
            root_only[0] = true;
            stages.push(Fitter::new(self.skeleton, &root_only)?.fit(targets, pose, config)?);
        }
        stages.push(self.fit(targets, pose, &FitConfig { enforce_limits: false, ..config.clone() })?);
        if config.enforce_limits {
            stages.push(self.fit(targets, pose, config)?);
        }
        let (first, last) = (stages[0], stages[stages.len() - 1]);
        Ok(FitReport {
            iterations: stages.iter().map(|r| r.iterations).sum(),
            initial_cost: first.initial_cost,
            cost: last.cost,
            converged: last.converged,
        })
    }

    fn validate(&self, targets: &[Target]) -> Result<(), FitError> {
        let joints = self.skeleton.len();
        for (i, t) in targets.iter().enumerate() {
            if t.joint >= joints {
                return Err(FitError::UnknownJoint { target: i, joint: t.joint, joints });
            }
            if !t.position.is_finite() {
                return Err(FitError::BadTarget { target: i, field: "position", non_negative: false });
            }
            if !(t.weight.is_finite() && t.weight >= 0.0) {
                return Err(FitError::BadTarget { target: i, field: "weight", non_negative: true });
            }
            match t.attachment {
                Attachment::Sphere { radius } if !(radius.is_finite() && radius >= 0.0) => {
                    return Err(FitError::BadTarget { target: i, field: "radius", non_negative: true });
                }
                Attachment::Rigid { offset_in_segment } if !offset_in_segment.is_finite() => {
                    return Err(FitError::BadTarget { target: i, field: "offset_in_segment", non_negative: false });
                }
                Attachment::Ray { offset_in_segment, direction } if !(offset_in_segment.is_finite() && direction.is_normalized()) => {
                    return Err(FitError::BadTarget { target: i, field: "ray", non_negative: false });
                }
                _ => {}
            }
        }
        Ok(())
    }

    fn step_is_small(&self, config: &FitConfig) -> bool {
        self.step
            .iter()
            .enumerate()
            .all(|(k, d)| d.abs() <= if self.is_translation(k) { config.step_tolerance_mm } else { config.step_tolerance_rad })
    }

    /// Σ weight |residual|² + the spine regulariser + the soft limit zones (`excess2`: Σ of the
    /// squared limit excesses, rad²), mm².
    fn cost(&self, targets: &[Target], pose: &Pose, frames: &JointFrames, excess2: f64, config: &FitConfig) -> f64 {
        let mut data: f64 = targets.iter().map(|t| t.weight * target_error_mm(frames, t).powi(2)).sum();
        if config.enforce_limits {
            data += config.soft_limit_mm_per_rad.powi(2) * excess2;
        }
        let prior_k2 = config.posture_prior_mm_per_rad.powi(2);
        for (_, turn) in prior_turns(&self.prior_rotations, &self.params, frames, config) {
            data += prior_k2 * turn.length_squared();
        }
        let k2 = config.spine_stiffness_mm_per_rad.powi(2);
        if k2 == 0.0 {
            return data;
        }
        let log = |j: usize| log_rotation(pose.rotations[j]);
        let pairs: f64 = self.spine_pairs.iter().map(|&(a, b)| (log(a) - log(b)).length_squared()).sum();
        let anchors: f64 = self.spine_anchors.iter().map(|&a| log(a).length_squared()).sum();
        data + k2 * (pairs + anchors)
    }

    /// Build JᵀWJ (`hessian`) and JᵀW r (`gradient`) at `pose` (whose frames are `self.frames`).
    fn build(&mut self, targets: &[Target], pose: &Pose, config: &FitConfig) {
        let skeleton = self.skeleton;
        let n = self.params.len();
        self.twists.compute(skeleton, &self.params, pose, &self.frames);
        let origin = self.twists.origin;

        // Each target's GᵀWG and GᵀW r on its joint, then summed up the tree.
        self.composites.fill(Composite::ZERO);
        for t in targets {
            if t.weight == 0.0 {
                continue;
            }
            let c = &mut self.composites[t.joint];
            let (p, weighted_residual) = match t.attachment {
                Attachment::Joint | Attachment::Rigid { .. } => {
                    let p = match t.attachment {
                        Attachment::Rigid { offset_in_segment } => self.frames.point(t.joint, offset_in_segment),
                        _ => self.frames.positions[t.joint],
                    };
                    let rel = p - origin;
                    // W = w I: GᵀWG = w [[|p|² I - p pᵀ, [p]x], [-[p]x, I]].
                    c.aa += (DMat3::from_diagonal(DVec3::splat(rel.length_squared())) - outer(rel, rel)) * t.weight;
                    c.ab += skew(rel) * t.weight;
                    c.bb += DMat3::from_diagonal(DVec3::splat(t.weight));
                    (rel, (p - t.position) * t.weight)
                }
                Attachment::Sphere { radius } => {
                    let p = self.frames.positions[t.joint];
                    let d = p - t.position;
                    let distance = d.length();
                    if distance < 1e-9 {
                        continue; // direction undefined; the residual's gradient is zero here anyway
                    }
                    let normal = d / distance;
                    let rel = p - origin;
                    // W = w n nᵀ: rank one, with m = p x n.
                    let m = rel.cross(normal);
                    c.aa += outer(m, m) * t.weight;
                    c.ab += outer(m, normal) * t.weight;
                    c.bb += outer(normal, normal) * t.weight;
                    (rel, normal * ((distance - radius) * t.weight))
                }
                Attachment::Ray { offset_in_segment, direction } => {
                    let p = self.frames.point(t.joint, offset_in_segment);
                    let rel = p - origin;
                    // W = w (e1 e1ᵀ + e2 e2ᵀ): the sphere's rank-one term once per perpendicular.
                    let (e1, e2) = perpendiculars(direction);
                    for e in [e1, e2] {
                        let m = rel.cross(e);
                        c.aa += outer(m, m) * t.weight;
                        c.ab += outer(m, e) * t.weight;
                        c.bb += outer(e, e) * t.weight;
                    }
                    let d = p - t.position;
                    (rel, (d - direction * d.dot(direction)) * t.weight)
                }
            };
            c.f_angular += p.cross(weighted_residual);
            c.f_linear += weighted_residual;
        }
        // Posture prior: r = k log(R Rᵣₑ𝒻ᵀ) turns with the joint's frame (dr/dδ ≈ the twist's
        // angular part), so it adds k² I to the angular block and k² r to the angular force.
        let prior_k2 = config.posture_prior_mm_per_rad.powi(2);
        for (j, turn) in prior_turns(&self.prior_rotations, &self.params, &self.frames, config) {
            let c = &mut self.composites[j];
            c.aa += DMat3::from_diagonal(DVec3::splat(prior_k2));
            c.f_angular += turn * prior_k2;
        }
        for j in (1..skeleton.len()).rev() {
            if let Some(parent) = skeleton.joints()[j].parent {
                let child = self.composites[j];
                self.composites[parent].add(&child);
            }
        }

        // H[y][x] = s_xᵀ M s_y with M the composite of y's joint (the deeper of the two).
        for y in 0..n {
            let c = &self.composites[self.params.joint_of(y)];
            let s = self.twists.twists[y];
            let t_angular = c.aa * s.angular + c.ab * s.linear;
            let t_linear = c.ab.transpose() * s.angular + c.bb * s.linear;
            self.gradient[y] = s.angular.dot(c.f_angular) + s.linear.dot(c.f_linear);
            self.hessian.diagonal[y] = s.angular.dot(t_angular) + s.linear.dot(t_linear);
            let (chain, row) = self.hessian.row_mut(y);
            for (value, &x) in row.iter_mut().zip(chain) {
                let sx = self.twists.twists[x];
                *value = sx.angular.dot(t_angular) + sx.linear.dot(t_linear);
            }
        }

        // Spine regulariser: r = k (φ_a - φ_b) for pairs, r = k φ_a for anchors.
        let k = config.spine_stiffness_mm_per_rad;
        if k != 0.0 {
            for pair in 0..self.spine_pairs.len() {
                let (a, b) = self.spine_pairs[pair];
                let (phi_a, phi_b) = (log_rotation(pose.rotations[a]), log_rotation(pose.rotations[b]));
                let r = (phi_a - phi_b) * k;
                let ja = inverse_right_jacobian(phi_a) * k;
                let jb = inverse_right_jacobian(phi_b) * -k;
                self.add_block(a, a, &(ja.transpose() * ja));
                self.add_block(b, b, &(jb.transpose() * jb));
                self.add_block(b, a, &(jb.transpose() * ja));
                self.add_gradient(a, ja.transpose() * r);
                self.add_gradient(b, jb.transpose() * r);
            }
            for anchor in 0..self.spine_anchors.len() {
                let a = self.spine_anchors[anchor];
                let phi = log_rotation(pose.rotations[a]);
                let ja = inverse_right_jacobian(phi) * k;
                self.add_block(a, a, &(ja.transpose() * ja));
                self.add_gradient(a, ja.transpose() * (phi * k));
            }
        }

        // Soft limit zones: r = k (c - bound) for a coordinate c past its table bound.
        if config.enforce_limits && config.soft_limit_mm_per_rad > 0.0 {
            let k2 = config.soft_limit_mm_per_rad.powi(2);
            for (j, joint) in skeleton.joints().iter().enumerate() {
                let params = self.params.joint_params(j);
                if params.is_empty() {
                    continue;
                }
                // Zero for joints without limits.
                let excess = limit_excess(&joint.dofs, self.coordinates[j]);
                if excess.iter().all(|e| *e == 0.0) {
                    continue;
                }
                let jacobian = joint.dofs.coordinate_jacobian(pose.rotations[j]);
                for (k, &e) in excess.iter().enumerate() {
                    if e == 0.0 {
                        continue;
                    }
                    let row = jacobian[k];
                    for (a, pa) in params.clone().enumerate() {
                        self.gradient[pa] += k2 * e * row[a];
                    }
                    self.add_coordinate_curvature(params.clone(), row, k2);
                }
            }
        }

        // Limit coordinates on a bound that the descent direction (-g) pushes against get a
        // stiff spring along their gradient, so the step slides along the bound.
        if config.enforce_limits {
            let max_diagonal = self.hessian.diagonal.iter().copied().fold(0.0, f64::max);
            let stiffness = config.limit_stiffness_relative * max_diagonal;
            for (j, joint) in skeleton.joints().iter().enumerate() {
                let params = self.params.joint_params(j);
                let limits = joint.dofs.limits_rad();
                if params.is_empty() || limits.is_empty() {
                    continue;
                }
                let c = self.coordinates[j];
                let mut jacobian: Option<[[f64; 3]; 3]> = None;
                let margin = config.limit_margin_rad;
                for (k, [lo, hi]) in limits.iter().enumerate() {
                    let (at_lower, at_upper) = (c[k] <= lo - margin + 1e-9, c[k] >= hi + margin - 1e-9);
                    if !(at_lower || at_upper) {
                        continue;
                    }
                    let row = jacobian.get_or_insert_with(|| joint.dofs.coordinate_jacobian(pose.rotations[j]))[k];
                    let rate: f64 = params.clone().enumerate().map(|(i, p)| -row[i] * self.gradient[p]).sum();
                    if (at_upper && rate > 0.0) || (at_lower && rate < 0.0) {
                        self.add_coordinate_curvature(params.clone(), row, stiffness);
                    }
                }
            }
        }
    }

    /// Add `weight · row rowᵀ` to H over one joint's parameters `params` (`row`: a limit
    /// coordinate's derivative by them, [`Dofs::coordinate_jacobian`]); lower triangle only.
    fn add_coordinate_curvature(&mut self, params: std::ops::Range<usize>, row: [f64; 3], weight: f64) {
        for (a, pa) in params.clone().enumerate() {
            for (b, pb) in params.clone().enumerate().take(a + 1) {
                *self.hessian.entry_mut(pa, pb) += weight * row[a] * row[b];
            }
        }
    }

    /// Add a 3x3 block to H at rows of joint `row` (a descendant-or-self of `col`), columns of `col`.
    fn add_block(&mut self, row: usize, col: usize, block: &DMat3) {
        let (r0, c0) = (self.params.joint_params(row).start, self.params.joint_params(col).start);
        for i in 0..3 {
            for j in 0..3 {
                // Within one joint only the lower triangle is stored.
                if row != col || j <= i {
                    *self.hessian.entry_mut(r0 + i, c0 + j) += block.col(j)[i];
                }
            }
        }
    }

    fn add_gradient(&mut self, joint: usize, g: DVec3) {
        let start = self.params.joint_params(joint).start;
        for i in 0..3 {
            self.gradient[start + i] += g[i];
        }
    }

    /// Solve `(H + λ D) δ = -g` into `step`; false when the damped matrix is not positive definite.
    fn solve_damped(&mut self, lambda: f64, config: &FitConfig) -> bool {
        let n = self.params.len();
        let max_diagonal = self.hessian.diagonal.iter().copied().fold(0.0, f64::max);
        let floor = config.damping_floor_relative * max_diagonal.max(1e-12);
        self.factor.values.copy_from_slice(&self.hessian.values);
        for (damped, &d) in self.factor.diagonal.iter_mut().zip(&self.hessian.diagonal) {
            *damped = d + lambda * d.max(floor);
        }
        for (step, g) in self.step.iter_mut().zip(&self.gradient) {
            *step = -g;
        }
        if !self.factor.factorise() {
            return false;
        }
        self.factor.solve(&mut self.step);
        let longest_turn = (0..n).filter(|&k| !self.is_translation(k)).map(|k| self.step[k].abs()).fold(0.0, f64::max);
        if longest_turn > config.max_step_rad {
            let shrink = config.max_step_rad / longest_turn;
            self.step.iter_mut().for_each(|v| *v *= shrink);
        }
        self.step.iter().all(|v| v.is_finite())
    }

    /// Decrease of the cost predicted by the undamped quadratic model for `step`:
    /// `-(2 gᵀδ + δᵀHδ)`.
    fn predicted_decrease(&self) -> f64 {
        let mut quadratic = 0.0;
        let mut linear = 0.0;
        for y in 0..self.params.len() {
            let dy = self.step[y];
            linear += self.gradient[y] * dy;
            let (chain, row) = self.hessian.row(y);
            let off_diagonal: f64 = row.iter().zip(chain).map(|(h, &x)| h * self.step[x]).sum();
            quadratic += dy * (self.hessian.diagonal[y] * dy + 2.0 * off_diagonal);
        }
        -(2.0 * linear + quadratic)
    }

    /// Whether parameter k is one of the root's translations.
    fn is_translation(&self, k: usize) -> bool {
        let joint = self.params.joint_of(k);
        matches!(self.skeleton.joints()[joint].dofs, Dofs::Root) && k - self.params.joint_params(joint).start < 3
    }
}

/// How far (radians, signed) each of limit coordinates `c` lies past the joint's table limits;
/// 0 inside.
fn limit_excess(dofs: &Dofs, c: [f64; 3]) -> [f64; 3] {
    let mut excess = [0.0; 3];
    for (k, [lo, hi]) in dofs.limits_rad().iter().enumerate() {
        excess[k] = if c[k] > *hi {
            c[k] - hi
        } else if c[k] < *lo {
            c[k] - lo
        } else {
            0.0
        };
    }
    excess
}

/// Move the active joints of `pose` into their limits widened by `margin_rad`; `coordinates`
/// receives each joint's limit coordinates after the move (0 for inactive joints). Returns the
/// sum of the squared [`limit_excess`]es (rad²).
fn clamp_active(skeleton: &Skeleton, params: &Parametrisation, pose: &mut Pose, margin_rad: f64, coordinates: &mut [[f64; 3]]) -> f64 {
    let mut sum = 0.0;
    for ((j, joint), q) in skeleton.joints().iter().enumerate().zip(pose.rotations.iter_mut()) {
        coordinates[j] = [0.0; 3];
        if params.is_active(j) {
            let (clamped, c) = joint.dofs.clamp_within(*q, margin_rad);
            *q = clamped;
            coordinates[j] = c;
            sum += limit_excess(&joint.dofs, c).iter().map(|e| e * e).sum::<f64>();
        }
    }
    sum
}

/// A symmetric matrix over the pose parameters whose off-diagonal nonzeros follow the parameter
/// tree: entry (k, i), i < k, is nonzero only for i on k's chain of
/// [`Parametrisation::parent_param`]s (JᵀJ always is, a target moving only its chain). Row k is
/// stored densely over that chain, nearest ancestor first, so the chain of i, an ancestor of k,
/// is a tail of k's chain and the factorisation updates run over contiguous memory.
#[derive(Debug, Clone)]
struct TreeMatrix {
    diagonal: Vec<f64>,
    /// Row k's values and ancestor indices live at `offsets[k]..offsets[k + 1]`.
    offsets: Vec<usize>,
    chains: Vec<usize>,
    values: Vec<f64>,
}

impl TreeMatrix {
    fn new(params: &Parametrisation) -> Self {
        let n = params.len();
        let mut offsets = Vec::with_capacity(n + 1);
        let mut chains = Vec::new();
        offsets.push(0);
        for k in 0..n {
            let mut x = params.parent_param(k);
            while let Some(i) = x {
                chains.push(i);
                x = params.parent_param(i);
            }
            offsets.push(chains.len());
        }
        Self { diagonal: vec![0.0; n], offsets, values: vec![0.0; chains.len()], chains }
    }

    /// Row k's ancestor indices and values.
    fn row(&self, k: usize) -> (&[usize], &[f64]) {
        let range = self.offsets[k]..self.offsets[k + 1];
        (&self.chains[range.clone()], &self.values[range])
    }

    fn row_mut(&mut self, k: usize) -> (&[usize], &mut [f64]) {
        let range = self.offsets[k]..self.offsets[k + 1];
        (&self.chains[range.clone()], &mut self.values[range])
    }

    /// Entry (k, i) with i == k or i an ancestor of k.
    fn entry_mut(&mut self, k: usize, i: usize) -> &mut f64 {
        if k == i {
            return &mut self.diagonal[k];
        }
        let (start, end) = (self.offsets[k], self.offsets[k + 1]);
        // The ancestor at distance a has a chain one shorter than the one before it.
        let depth_i = self.offsets[i + 1] - self.offsets[i];
        let a = (end - start) - depth_i - 1;
        debug_assert_eq!(self.chains[start + a], i);
        &mut self.values[start + a]
    }

    /// In place `H = LᵀL` (L lower triangular, stored in the same pattern). Eliminating from the
    /// last parameter up creates no fill-in (R. Featherstone, "Efficient factorization of the
    /// joint-space inertia matrix for branched kinematic trees", IJRR 24(6), 2005). False if a
    /// pivot is not positive.
    fn factorise(&mut self) -> bool {
        for k in (0..self.diagonal.len()).rev() {
            let pivot = self.diagonal[k];
            if pivot.is_nan() || pivot <= 0.0 {
                return false;
            }
            let d = pivot.sqrt();
            self.diagonal[k] = d;
            let (start, end) = (self.offsets[k], self.offsets[k + 1]);
            // Ancestors have smaller indices, so their rows are stored before row k.
            let (before, rest) = self.values.split_at_mut(start);
            let row_k = &mut rest[..end - start];
            for v in row_k.iter_mut() {
                *v /= d;
            }
            // H[i][j] -= L[k][i] L[k][j] for i = chain[a], j = chain[b], b > a: row i's chain is
            // chain[a + 1..], so that entry is row_i[b - a - 1].
            for a in 0..row_k.len() {
                let i = self.chains[start + a];
                let lki = row_k[a];
                self.diagonal[i] -= lki * lki;
                let row_i = &mut before[self.offsets[i]..self.offsets[i + 1]];
                for (h, l) in row_i.iter_mut().zip(&row_k[a + 1..]) {
                    *h -= lki * l;
                }
            }
        }
        true
    }

    /// Solve `LᵀL x = b` in place (`b` becomes `x`) with the factor of [`TreeMatrix::factorise`].
    fn solve(&self, b: &mut [f64]) {
        // Lᵀ y = b, from the last row up.
        for k in (0..b.len()).rev() {
            b[k] /= self.diagonal[k];
            let yk = b[k];
            let (chain, row) = self.row(k);
            for (&i, l) in chain.iter().zip(row) {
                b[i] -= l * yk;
            }
        }
        // L x = y, from the first row down.
        for k in 0..b.len() {
            let (chain, row) = self.row(k);
            let sum: f64 = chain.iter().zip(row).map(|(&i, l)| l * b[i]).sum();
            b[k] = (b[k] - sum) / self.diagonal[k];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::kinematics::{forward_kinematics, point_jacobian};
    use glam::DQuat;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn tree_factorisation_solves_like_a_dense_solver() {
        // A random matrix with the tree pattern of the full skeleton's parameters.
        let s = Skeleton::default_template().unwrap();
        let params = Parametrisation::all(&s);
        let n = params.len();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        // B with rows on the tree pattern; H = B Bᵀ-like via explicit J: use random chain Jacobians.
        let mut dense = nalgebra::DMatrix::<f64>::zeros(n, n);
        for leaf in 0..n {
            let mut row = nalgebra::DVector::<f64>::zeros(n);
            let mut x = Some(leaf);
            while let Some(i) = x {
                row[i] = rng.random_range(-1.0..1.0);
                x = params.parent_param(i);
            }
            dense += &row * row.transpose();
        }
        dense += nalgebra::DMatrix::<f64>::identity(n, n) * 0.1;
        let b = nalgebra::DVector::<f64>::from_fn(n, |_, _| rng.random_range(-1.0..1.0));
        let expected = dense.clone().cholesky().unwrap().solve(&b);
        let mut h = TreeMatrix::new(&params);
        for k in 0..n {
            h.diagonal[k] = dense[(k, k)];
            let (start, end) = (h.offsets[k], h.offsets[k + 1]);
            for slot in start..end {
                h.values[slot] = dense[(k, h.chains[slot])];
            }
        }
        assert!(h.factorise());
        let mut x: Vec<f64> = b.iter().copied().collect();
        h.solve(&mut x);
        let error = x.iter().zip(expected.iter()).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(error < 1e-9, "{error:e}");
    }

    /// The rest pose with every non-root joint's coordinates drawn uniformly within its limits,
    /// scaled by `fraction` towards neutral.
    fn posture_within_limits(s: &Skeleton, rng: &mut ChaCha8Rng, fraction: f64) -> Pose {
        let mut pose = Pose::rest(s);
        for (joint, q) in s.joints().iter().zip(pose.rotations.iter_mut()).skip(1) {
            let mut c = [0.0; 3];
            for (k, [lo, hi]) in joint.dofs.limits_rad().iter().enumerate() {
                c[k] = rng.random_range(*lo..*hi) * fraction;
            }
            *q = joint.dofs.from_coordinates(c);
        }
        pose
    }

    #[test]
    fn a_soft_limit_zone_lets_markers_carry_a_joint_past_its_limit_and_no_further_than_they_say() {
        // A knee hyperextended 20° past the table's 10° (a performer's, or a calibrated frame a
        // little off the template's): hard limits hold it on the bound and miss the shank and
        // foot markers; the soft zone follows the markers nearly all the way.
        let s = Skeleton::default_template().unwrap();
        let markers = s.default_rigid_markers().unwrap();
        let knee = s.joint_index("l_knee").unwrap();
        let [_, upper] = s.joints()[knee].dofs.limits_rad()[0];
        let mut truth = Pose::rest(&s);
        truth.rotations[knee] = s.joints()[knee].dofs.from_coordinates([upper + 20f64.to_radians(), 0.0, 0.0]);
        let true_frames = forward_kinematics(&s, &truth).unwrap();
        let targets: Vec<Target> =
            markers.iter().map(|m| Target::rigid(m.joint, m.offset_in_segment, true_frames.point(m.joint, m.offset_in_segment))).collect();
        let knee_deg = |pose: &Pose| s.joints()[knee].dofs.coordinates(pose.rotations[knee])[0].to_degrees();
        let mut fitter = Fitter::new(&s, &s.full_mask()).unwrap();
        let hard = FitConfig::default();
        let soft = FitConfig { limit_margin_rad: 30f64.to_radians(), soft_limit_mm_per_rad: 30.0, ..FitConfig::default() };
        let (mut held, mut followed) = (Pose::rest(&s), Pose::rest(&s));
        fitter.fit(&targets, &mut held, &hard).unwrap();
        fitter.fit(&targets, &mut followed, &soft).unwrap();
        let true_deg = knee_deg(&truth);
        assert!((knee_deg(&held) - upper.to_degrees()).abs() < 0.01, "hard limits hold the knee on its bound: {:.2}°", knee_deg(&held));
        assert!(
            (knee_deg(&followed) - true_deg).abs() < 1.0,
            "the soft zone follows the markers: {:.2}° of {true_deg:.2}°",
            knee_deg(&followed)
        );
        assert!(knee_deg(&followed) < true_deg, "but the zone's cost keeps it a little short: {:.3}°", knee_deg(&followed));
    }

    #[test]
    fn a_start_extrapolated_off_a_universal_joints_axes_does_not_stall_the_fit() {
        // Capture predicts a posture by composing each joint's last step onto its last rotation:
        // for a universal joint (the elbow: flexion, then pronation) that turns about a third axis
        // too. The fit's steps are taken in the joint's two coordinates, so every trial from such
        // a start lands back on the axes; where that costs more than the step gains, every step
        // was refused and the fit ended where it began, off the axes, and the next prediction
        // went further off, frame after frame (see docs/experiments.md). Here the markers sit
        // where such an extrapolation put them, and the start is 3° past it.
        let s = Skeleton::default_template().unwrap();
        let markers = s.default_rigid_markers().unwrap();
        let elbow = s.joint_index("l_elbow").unwrap();
        let dofs = &s.joints()[elbow].dofs;
        assert!(matches!(dofs, Dofs::Universal { .. }));
        let at = |flexion_deg: f64, pronation_deg: f64| dofs.from_coordinates([flexion_deg.to_radians(), pronation_deg.to_radians(), 0.0]);
        let (before, last) = (at(50.0, -40.0), at(64.0, -6.0));
        let extrapolated = (last * (before.inverse() * last)).normalize();
        let off_axes_deg = |q: DQuat| (q * dofs.from_coordinates(dofs.coordinates(q)).inverse()).to_axis_angle().1.to_degrees();
        assert!(off_axes_deg(extrapolated) > 1.0, "the extrapolation leaves the joint's axes: {:.2}°", off_axes_deg(extrapolated));
        let mut truth = Pose::rest(&s);
        truth.rotations[elbow] = extrapolated;
        let true_frames = forward_kinematics(&s, &truth).unwrap();
        let targets: Vec<Target> =
            markers.iter().map(|m| Target::rigid(m.joint, m.offset_in_segment, true_frames.point(m.joint, m.offset_in_segment))).collect();
        let mut start = truth.clone();
        start.rotations[elbow] = extrapolated * DQuat::from_axis_angle(DVec3::X, 3f64.to_radians());
        let mut fitter = Fitter::new(&s, &s.full_mask()).unwrap();
        let report = fitter.fit(&targets, &mut start, &FitConfig::default()).unwrap();
        let fitted = off_axes_deg(start.rotations[elbow]);
        assert!(fitted < 1e-6, "the result is a rotation the elbow can make: {fitted:.3}° off its axes");
        assert!(report.cost < report.initial_cost, "and the fit moved: cost {:.1} from {:.1} mm²", report.cost, report.initial_cost);
    }

    #[test]
    fn the_posture_prior_holds_what_sphere_targets_leave_free() {
        // Sphere targets say nothing of how a segment turns about its markers' joint (the head,
        // the hands): without the prior the fit leaves those turns where the start put them.
        let s = Skeleton::default_template().unwrap();
        let markers = s.default_rigid_markers().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let truth = posture_within_limits(&s, &mut rng, 0.3);
        let true_frames = forward_kinematics(&s, &truth).unwrap();
        let targets: Vec<Target> = markers
            .iter()
            .map(|m| Target::sphere(m.joint, m.offset_in_segment.length(), true_frames.point(m.joint, m.offset_in_segment)))
            .collect();
        let mut start = truth.clone();
        for (joint, q) in s.joints().iter().zip(start.rotations.iter_mut()).skip(1) {
            let axis = DVec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)).normalize();
            let turned = *q * DQuat::from_axis_angle(axis, 4f64.to_radians());
            let c = joint.dofs.coordinates(turned);
            *q = joint.dofs.from_coordinates(c);
        }
        let worst_turn_deg = |pose: &Pose| {
            let frames = forward_kinematics(&s, pose).unwrap();
            markers
                .iter()
                .map(|m| (frames.rotations[m.joint] * true_frames.rotations[m.joint].inverse()).to_axis_angle().1.to_degrees())
                .map(|a| a.min(360.0 - a))
                .fold(0.0, f64::max)
        };
        let marker_rms = |pose: &Pose| {
            let frames = forward_kinematics(&s, pose).unwrap();
            (targets.iter().map(|t| target_error_mm(&frames, t).powi(2)).sum::<f64>() / targets.len() as f64).sqrt()
        };
        let mut fitter = Fitter::new(&s, &s.full_mask()).unwrap();
        let free = FitConfig { spine_stiffness_mm_per_rad: 0.0, ..FitConfig::default() };
        let mut without = start.clone();
        fitter.fit(&targets, &mut without, &free).unwrap();
        fitter.set_posture_prior(Some(&truth)).unwrap();
        let mut with = start.clone();
        fitter.fit(&targets, &mut with, &FitConfig { posture_prior_mm_per_rad: 10.0, ..free.clone() }).unwrap();
        let (turn_without, turn_with) = (worst_turn_deg(&without), worst_turn_deg(&with));
        assert!(turn_without > 2.0, "without the prior a free turn stays where the start put it: {turn_without:.2}°");
        assert!(turn_with < 0.5, "the prior brings it back to the reference: {turn_with:.2}°");
        assert!(marker_rms(&with) < 0.05, "and costs the markers nothing: {:.3} mm", marker_rms(&with));
    }

    #[test]
    fn composite_normal_matrix_equals_dense_jacobian_product() {
        let s = Skeleton::default_template().unwrap();
        let markers = s.default_rigid_markers().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let pose = posture_within_limits(&s, &mut rng, 0.5);
        let frames = forward_kinematics(&s, &pose).unwrap();
        // Targets: markers 5 mm off, a sphere and a joint target, with weights.
        let mut targets: Vec<Target> = markers
            .iter()
            .map(|m| Target::rigid(m.joint, m.offset_in_segment, frames.point(m.joint, m.offset_in_segment) + DVec3::new(5.0, -3.0, 2.0)))
            .collect();
        targets.push(Target { weight: 2.0, ..Target::sphere(5, 80.0, frames.positions[5] + DVec3::new(60.0, 10.0, -70.0)) });
        targets.push(Target { weight: 0.5, ..Target::joint(17, frames.positions[17] + DVec3::new(1.0, 2.0, 3.0)) });
        targets.push(Target {
            weight: 0.7,
            ..Target::ray(9, DVec3::new(10.0, -20.0, 30.0), DVec3::new(3000.0, 500.0, 1500.0), DVec3::new(-1.0, -0.1, -0.3))
        });
        let config = FitConfig { spine_stiffness_mm_per_rad: 0.0, enforce_limits: false, ..FitConfig::default() };
        let mut fitter = Fitter::new(&s, &s.full_mask()).unwrap();
        fitter.frames = frames.clone();
        fitter.build(&targets, &pose, &config);
        let n = fitter.params.len();
        let mut twists = PoseTwists::default();
        twists.compute(&s, &fitter.params, &pose, &frames);
        let mut jtj = vec![0.0; n * n];
        let mut jtr = vec![0.0; n];
        for t in &targets {
            let (p, rows): (DVec3, Vec<DVec3>) = match t.attachment {
                Attachment::Rigid { offset_in_segment } => {
                    let p = frames.point(t.joint, offset_in_segment);
                    (p, vec![DVec3::X, DVec3::Y, DVec3::Z])
                }
                Attachment::Joint => (frames.positions[t.joint], vec![DVec3::X, DVec3::Y, DVec3::Z]),
                Attachment::Sphere { .. } => {
                    let p = frames.positions[t.joint];
                    (p, vec![(p - t.position).normalize()])
                }
                Attachment::Ray { offset_in_segment, direction } => {
                    let (e1, e2) = perpendiculars(direction);
                    (frames.point(t.joint, offset_in_segment), vec![e1, e2])
                }
            };
            let columns = point_jacobian(&s, &fitter.params, &twists, t.joint, p);
            let residual: Vec<f64> = match t.attachment {
                Attachment::Sphere { radius } => vec![(p - t.position).length() - radius],
                Attachment::Ray { direction, .. } => {
                    let (e1, e2) = perpendiculars(direction);
                    vec![e1.dot(p - t.position), e2.dot(p - t.position)]
                }
                _ => (p - t.position).to_array().to_vec(),
            };
            for (row, r) in rows.iter().zip(&residual) {
                let jrow: Vec<f64> = columns.iter().map(|c| c.dot(*row)).collect();
                for a in 0..n {
                    jtr[a] += t.weight * jrow[a] * r;
                    for b in 0..n {
                        jtj[a * n + b] += t.weight * jrow[a] * jrow[b];
                    }
                }
            }
        }
        let scale = jtj.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for y in 0..n {
            let mut x = Some(y);
            while let Some(i) = x {
                let h = *fitter.hessian.entry_mut(y, i);
                assert!((h - jtj[y * n + i]).abs() < 1e-9 * scale, "H[{y}][{i}]: {h} vs {}", jtj[y * n + i]);
                x = fitter.params.parent_param(i);
            }
            // Outside the pattern the dense product is zero.
            for i in 0..y {
                let mut on_chain = false;
                let mut x = fitter.params.parent_param(y);
                while let Some(k) = x {
                    on_chain |= k == i;
                    x = fitter.params.parent_param(k);
                }
                if !on_chain {
                    assert!(jtj[y * n + i].abs() < 1e-9 * scale);
                }
            }
            let g_scale = jtr.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            assert!((fitter.gradient[y] - jtr[y]).abs() < 1e-9 * g_scale, "g[{y}]: {} vs {}", fitter.gradient[y], jtr[y]);
        }
    }

    #[test]
    fn inverse_right_jacobian_matches_finite_differences() {
        let phi = DVec3::new(0.4, -0.9, 0.3);
        let j = inverse_right_jacobian(phi);
        let h = 1e-6;
        for k in 0..3 {
            let mut d = DVec3::ZERO;
            d[k] = h;
            let plus = log_rotation(DQuat::from_scaled_axis(phi) * DQuat::from_scaled_axis(d));
            let minus = log_rotation(DQuat::from_scaled_axis(phi) * DQuat::from_scaled_axis(-d));
            let numeric = (plus - minus) / (2.0 * h);
            assert!((numeric - j.col(k)).length() < 1e-8, "{numeric} vs {}", j.col(k));
        }
    }

    #[test]
    fn bad_targets_are_errors_naming_the_target() {
        let s = Skeleton::default_template().unwrap();
        let mut fitter = Fitter::new(&s, &s.full_mask()).unwrap();
        let mut pose = Pose::rest(&s);
        let config = FitConfig::default();
        let e = fitter.fit(&[Target::joint(99, DVec3::ZERO)], &mut pose, &config).unwrap_err();
        assert_eq!(e.to_string(), "target 0: joint index 99 is outside the skeleton's 34 joints");
        let e = fitter.fit(&[Target::joint(0, DVec3::ZERO), Target::sphere(3, -1.0, DVec3::ZERO)], &mut pose, &config).unwrap_err();
        assert_eq!(e.to_string(), "target 1: radius must be finite and not negative");
        let e = fitter.fit(&[Target::joint(0, DVec3::new(f64::NAN, 0.0, 0.0))], &mut pose, &config).unwrap_err();
        assert_eq!(e.to_string(), "target 0: position must be finite");
    }
}
