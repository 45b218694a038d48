//! Skeleton-free 2-D and 3-D tracking (§3.1.1): the baseline the skeleton-based capture improves on.
//!
//! In: cameras, the take's undistorted centroids, first-frame labels. Out: per frame, for every
//! labeled marker still tracked, its 3-D position, source and support ([`FrameResult`]), plus the
//! decisions and losses a user would want to review.
//!
//! Per frame f, with each marker's own past positions:
//! 1. **Predict** its position from f-1 (constant acceleration from f-3..f-1, or constant velocity
//!    when younger) and a search radius that grows with its recent acceleration (the dynamic
//!    neighbourhoods of §4.3.1).
//! 2. **2-D tracking seeds reconstruction**: in every camera the centroid nearest the predicted
//!    image position is linked to the marker (when two are alike, the one whose motion continues
//!    into f+1 wins, else none); the linked centroids are triangulated and reprojected into the
//!    remaining views to collect their support. Competing seeds are accepted best first.
//! 3. The centroids left over go through full stereo matching ([`reconstruct_free`]): anonymous
//!    trinocular and binocular points.
//! 4. **3-D tracking with the four-frame window** (Malik et al. 1993, the paper's reference 8): f-1 → f
//!    predicts f+1; a candidate point is taken only when it is clearly the best for its marker and
//!    the marker clearly the best for the point; when alternatives are alike, each is extrapolated to
//!    f+1 and the one the f+1 centroids confirm wins. When nothing decides, the marker is **lost**:
//!    the baseline never guesses, and a lost marker never comes back (take-format "track").
//!
//! Binocular points are used only when they came from the marker's own 2-D links.
//!
//! A step keeps its working lists in the tracker between frames, and the step-4 decisions look
//! at each pair's alternatives through per-marker and per-point groups of the candidate pairs
//! (instead of scanning all pairs for each), so a frame costs about linear time in its markers.

pub mod assignment;
pub mod review;

use glam::{DVec2, DVec3};

use crate::geometry::camera::{epipolar_distance, Camera};
use crate::io::centroids::Centroids;
use crate::io::labels::Label;
use crate::io::take::{FrameRange, PushedFrames, TakeFrames};
use crate::io::trajectories::{Ident, MarkerSample, Source};
use crate::stereo::triangulation::{
    accept_best_first, collect_support_with, reconstruct_free, solve_robust_from, sort_small_by, FrameIndex, Point3, StereoRig,
    TriangulationConfig, ViewList,
};
use crate::tracking::assignment::assign;

/// Tracking tolerances. Distances in mm, accelerations in mm per frame².
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrackingConfig {
    pub triangulation: TriangulationConfig,
    /// Search radius around the prediction for a marker moving smoothly (mm). Prediction errors of
    /// constant-acceleration extrapolation at 100-120 Hz are a few mm for human motion.
    pub search_radius_mm: f64,
    /// Added radius per mm/frame² of the marker's last measured acceleration (§4.3.1 dynamic
    /// neighbourhoods: the faster the motion changes, the wider the search).
    pub radius_per_acceleration: f64,
    /// Upper bound of the dynamic radius (mm); about the spacing of neighbouring markers.
    pub max_search_radius_mm: f64,
    /// Radius while a marker has no velocity yet (the frame after the labels), mm.
    pub initial_search_radius_mm: f64,
    /// A candidate is unambiguous when its distance (plus `distance_floor_mm`) is at most this
    /// fraction of the next alternative's. 0.5: the alternative must be twice as far.
    pub ambiguity_ratio: f64,
    /// Added to distances in ambiguity tests so that sub-millimetre noise never decides (mm).
    pub distance_floor_mm: f64,
    /// Pixels added to the projected 3-D radius when gating 2-D links.
    pub link_margin_px: f64,
    /// Largest distance between a first-frame label and the marker it names (mm); take-format says
    /// a click is within about 30 mm.
    pub label_gate_mm: f64,
    /// A binocular point is taken for the marker whose links built it only this close to the
    /// prediction (mm): two views cannot outvote a wrong correspondence, and along a narrow stereo
    /// baseline a merged blob moves the point by centimetres.
    pub binocular_gate_mm: f64,
    /// A lost marker keeps competing for points near where it was lost during this many frames, so
    /// that a neighbour passing by cannot inherit its trajectory (a lost marker is still on the body).
    pub lost_rival_frames: usize,
    /// How fast the region a lost marker may have moved to grows, mm per frame since it was lost.
    pub lost_rival_growth_mm: f64,
}

impl Default for TrackingConfig {
    fn default() -> Self {
        Self {
            triangulation: TriangulationConfig::default(),
            search_radius_mm: 12.0,
            radius_per_acceleration: 2.0,
            max_search_radius_mm: 60.0,
            initial_search_radius_mm: 40.0,
            ambiguity_ratio: 0.5,
            distance_floor_mm: 2.0,
            link_margin_px: 2.0,
            label_gate_mm: 45.0,
            binocular_gate_mm: 10.0,
            lost_rival_frames: 240,
            lost_rival_growth_mm: 1.0,
        }
    }
}

/// A choice the program made that a user could have been asked about.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Decision {
    pub frame: usize,
    pub marker: String,
    pub kind: DecisionKind,
    pub reason: String,
    /// 0 (sure) .. 1 (a coin toss): how much a human should look.
    pub doubt: f64,
}

/// What a [`Decision`] was about. Saved by its snake_case name (`binocular_label`, ...) in
/// report.json and in the GUI's project files, so a variant's name is part of the file formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DecisionKind {
    /// First frame: no trinocular point lay near a label, so the nearest binocular (two-view)
    /// point was taken for it; the user is asked to confirm it.
    BinocularLabel,
    /// First frame: a label was given to its nearest point although another point is nearly as
    /// close.
    AmbiguousLabel,
    /// The marker is no longer tracked: no reconstructed point near its label (first frame) or
    /// its prediction, or it was seen in fewer than two views.
    Lost,
    /// Capture: a binocular (two-view) point was taken for a missing marker, on the word of its
    /// track across the gap, of the skeleton, or as the only point left; the user is asked to
    /// confirm it.
    BinocularMatch,
    /// Capture, first frame: no reconstructed point near a label; the skeleton places the marker.
    LabelNotFound,
    /// Capture, tracking: the tracks of two markers were exchanged, since their rigid partners'
    /// distances fit the exchanged points far better.
    SwappedByPartners,
    /// Capture, tracking: a tracked marker was moved to a free point that its rigid partners'
    /// distances fit far better.
    MovedByPartners,
    /// Capture, tracking: the marker's tracked point breaks its rigid partners' distances and was
    /// withdrawn, and the marker is left without a point.
    TrackContestedByPartners,
    /// Capture, identification: a point identified from the skeleton breaks most distances to
    /// the marker's rigid partners, so its identity was withdrawn.
    RejectedByPartners,
    /// Capture, identification: another point or another missing marker explains the match
    /// almost as well, so the marker is left to the skeleton.
    ContestedIdentity,
    /// Capture, identification: the point's views fail the visibility or occlusion check for the
    /// marker, so it was not identified.
    RejectedViews,
    /// Capture: the only (trinocular) point left near where the marker should be, with no other
    /// missing marker near it, was identified as the marker.
    IdentifiedByElimination,
    /// Capture, marker inventory: the point lies too far off its joint's sphere to be bound to
    /// it, so its identity was withdrawn.
    RejectedBySphere,
    /// Capture, marker inventory: the marker lies too far from where the fitted skeleton carries
    /// it, so its identity was withdrawn.
    RejectedBySkeleton,
    /// Capture, marker inventory: an unexplained point that the refitted skeleton carries a
    /// missing marker to was identified as that marker.
    Recovered,
    /// Capture, marker inventory: a missing marker was followed to the only unexplained point
    /// near where it was last seen, away from where the skeleton carries it.
    FollowedOffSkeleton,
}

impl DecisionKind {
    /// Every kind, in the order above.
    pub const ALL: [DecisionKind; 16] = [
        DecisionKind::BinocularLabel,
        DecisionKind::AmbiguousLabel,
        DecisionKind::Lost,
        DecisionKind::BinocularMatch,
        DecisionKind::LabelNotFound,
        DecisionKind::SwappedByPartners,
        DecisionKind::MovedByPartners,
        DecisionKind::TrackContestedByPartners,
        DecisionKind::RejectedByPartners,
        DecisionKind::ContestedIdentity,
        DecisionKind::RejectedViews,
        DecisionKind::IdentifiedByElimination,
        DecisionKind::RejectedBySphere,
        DecisionKind::RejectedBySkeleton,
        DecisionKind::Recovered,
        DecisionKind::FollowedOffSkeleton,
    ];

    /// The name saved in report.json and project files.
    pub fn as_str(self) -> &'static str {
        match self {
            DecisionKind::BinocularLabel => "binocular_label",
            DecisionKind::AmbiguousLabel => "ambiguous_label",
            DecisionKind::Lost => "lost",
            DecisionKind::BinocularMatch => "binocular_match",
            DecisionKind::LabelNotFound => "label_not_found",
            DecisionKind::SwappedByPartners => "swapped_by_partners",
            DecisionKind::MovedByPartners => "moved_by_partners",
            DecisionKind::TrackContestedByPartners => "track_contested_by_partners",
            DecisionKind::RejectedByPartners => "rejected_by_partners",
            DecisionKind::ContestedIdentity => "contested_identity",
            DecisionKind::RejectedViews => "rejected_views",
            DecisionKind::IdentifiedByElimination => "identified_by_elimination",
            DecisionKind::RejectedBySphere => "rejected_by_sphere",
            DecisionKind::RejectedBySkeleton => "rejected_by_skeleton",
            DecisionKind::Recovered => "recovered",
            DecisionKind::FollowedOffSkeleton => "followed_off_skeleton",
        }
    }

    /// Whether the decision accepted a binocular (two-view) point, which the user is asked to
    /// confirm or reject.
    pub fn is_binocular(self) -> bool {
        matches!(self, DecisionKind::BinocularLabel | DecisionKind::BinocularMatch)
    }
}

impl std::fmt::Display for DecisionKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// How many markers each identification step identified in a frame (the paper's Figure 6).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct IdentCounts {
    pub label: usize,
    pub tracked: usize,
    pub joint: usize,
    pub predicted: usize,
}

/// Per-frame counts (the data of the paper's Figures 4-5).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FrameStats {
    pub frame: usize,
    pub identified: usize,
    pub trinocular: usize,
    pub binocular: usize,
    /// Reconstructed points no marker claimed (ghosts, lost markers).
    pub anonymous: usize,
    /// Markers lost in this frame.
    pub lost: usize,
    /// Identified markers by identification step.
    pub by_ident: IdentCounts,
}

/// The outcome of one frame.
#[derive(Debug, Clone, Default)]
pub struct FrameResult {
    /// Indexed by marker.
    pub samples: Vec<Option<MarkerSample>>,
    pub stats: FrameStats,
    pub decisions: Vec<Decision>,
    /// Every reconstructed point of the frame (identified and anonymous).
    pub points: Vec<Point3>,
}

#[derive(Debug, Clone, Copy)]
struct MarkerState {
    /// `history[0]` = f-1, `[1]` = f-2, `[2]` = f-3.
    history: [DVec3; 3],
    known: u8,
    alive: bool,
    /// Frame at which the marker was lost, and its search radius then.
    lost: Option<(usize, f64)>,
}

impl MarkerState {
    fn new(p: DVec3) -> Self {
        Self { history: [p, p, p], known: 1, alive: true, lost: None }
    }

    fn push(&mut self, p: DVec3) {
        self.history = [p, self.history[0], self.history[1]];
        self.known = (self.known + 1).min(3);
    }

    /// Predicted position at f and search radius.
    fn predict(&self, config: &TrackingConfig) -> (DVec3, f64) {
        let [x1, x2, x3] = self.history;
        match self.known {
            0 | 1 => (x1, config.initial_search_radius_mm),
            2 => (2.0 * x1 - x2, config.initial_search_radius_mm.min(config.search_radius_mm + (x1 - x2).length())),
            _ => {
                let acceleration = x1 - 2.0 * x2 + x3;
                let radius =
                    (config.search_radius_mm + config.radius_per_acceleration * acceleration.length()).min(config.max_search_radius_mm);
                (x1 + (x1 - x2) + acceleration, radius)
            }
        }
    }
}

/// Frame-at-a-time tracker. Call [`Tracker::start`] on the labeled frame, then [`Tracker::step`] on
/// each following frame in order.
pub struct Tracker<'a> {
    cameras: &'a [Camera],
    undistorted: FrameStore<'a>,
    rig: StereoRig,
    config: TrackingConfig,
    names: Vec<String>,
    markers: Vec<MarkerState>,
    /// One past the last frame that may be looked at (for the f+1 confirmation).
    end_frame: usize,
    now: FrameIndex,
    next: FrameIndex,
    next_built: bool,
    /// Markers that have a `lost` frame and may still compete as lost rivals, ascending.
    recently_lost: Vec<usize>,
    scratch: Scratch,
}

/// Where a [`Tracker`] finds the undistorted centroids of the frame it is on.
#[derive(Debug, Clone)]
enum FrameStore<'a> {
    /// Every frame of the take (frame f is the store's frame f): [`Tracker::start`], [`Tracker::step`].
    Take(&'a Centroids),
    /// The frame being tracked alone, as its store's frame 0, the frames pushed one at a time
    /// ([`Tracker::start_pushed`], [`Tracker::step_pushed`]); shared with the driver, which holds
    /// it and the next frame (the look-ahead), nothing more.
    Pushed(std::rc::Rc<Centroids>),
}

impl FrameStore<'_> {
    fn centroids(&self) -> &Centroids {
        match self {
            FrameStore::Take(all) => all,
            FrameStore::Pushed(one) => one,
        }
    }

    /// The store's frame number of take frame `frame`.
    fn frame_in_store(&self, frame: usize) -> usize {
        match self {
            FrameStore::Take(_) => frame,
            FrameStore::Pushed(_) => 0,
        }
    }
}

/// Per-frame working memory of [`Tracker::step`], kept between frames so that a step allocates
/// little beyond what it returns.
#[derive(Debug, Default)]
struct Scratch {
    predictions: Vec<(DVec3, f64)>,
    links: Vec<usize>,
    seeded: Vec<Point3>,
    /// Candidate (distance mm, marker, point) pairs, nearest first.
    pairs: Vec<(f64, usize, usize)>,
    /// Indices into `pairs` grouped by marker: group m is `by_marker[by_marker_start[m]..by_marker_start[m + 1]]`.
    by_marker_start: Vec<u32>,
    by_marker: Vec<u32>,
    /// The same grouped by point.
    by_point_start: Vec<u32>,
    by_point: Vec<u32>,
    marker_done: Vec<bool>,
    point_taken: Vec<bool>,
    point_blocked: Vec<bool>,
    lost_reason: Vec<Option<String>>,
    /// (marker, point, distance mm) alternatives of the pair being decided.
    rivals: Vec<(usize, usize, f64)>,
    /// x of each point of the frame, the points by x slab (see [`Slabs`]), and the points near
    /// one marker's prediction.
    point_xs: Vec<f64>,
    slab_start: Vec<u32>,
    by_slab: Vec<u32>,
    near: Vec<u32>,
    /// Per camera, the disc (predicted pixel, radius px) that 2-D tracking searched for the marker
    /// being linked, and whether it held no centroid at all.
    empty_discs: Vec<(DVec2, f64, bool)>,
}

/// Points bucketed by x into slabs of equal width w (the first and the last half as wide): slab s
/// holds the points whose x lies within w / 2 of `x0 + s w` (the last one everything beyond),
/// listed in `by_slab[slab_start[s]..slab_start[s + 1]]` in point order.
#[derive(Debug, Clone, Copy)]
struct Slabs {
    x0: f64,
    /// Slabs per mm.
    per_mm: f64,
    count: usize,
}

/// Most slabs: points spread over more than this many widest radii share wider slabs.
const MAX_SLABS: usize = 256;

impl Slabs {
    /// Bucket `xs` into slabs at least `width` wide (a counting sort into `start` and `members`).
    fn of(xs: &[f64], width: f64, start: &mut Vec<u32>, members: &mut Vec<u32>) -> Self {
        let (lo, hi) = xs.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| (lo.min(x), hi.max(x)));
        let spread = hi - lo;
        let width = width.max(spread / (MAX_SLABS - 1) as f64);
        let per_mm = if width > 0.0 && width.is_finite() { 1.0 / width } else { 0.0 };
        let count = if spread.is_finite() && per_mm > 0.0 { ((spread * per_mm) as usize + 2).min(MAX_SLABS) } else { 1 };
        let slabs = Self { x0: if lo.is_finite() { lo } else { 0.0 }, per_mm, count };
        reset(start, count + 1, 0);
        for &x in xs {
            start[slabs.of_x(x) + 1] += 1;
        }
        for s in 0..count {
            start[s + 1] += start[s];
        }
        reset(members, xs.len(), 0);
        for (k, &x) in xs.iter().enumerate() {
            let s = slabs.of_x(x);
            members[start[s] as usize] = k as u32;
            start[s] += 1;
        }
        for s in (1..=count).rev() {
            start[s] = start[s - 1];
        }
        start[0] = 0;
        slabs
    }

    /// The slab of x: non-decreasing in x (NaN goes to slab 0). As the frame index's strips do:
    /// the scaled position clamped to the slabs, rounded to the nearest integer by adding 2^52
    /// and read off the bits (cheaper than the saturating `as`).
    #[inline]
    fn of_x(&self, x: f64) -> usize {
        const TWO_52: f64 = 4_503_599_627_370_496.0;
        let t = (x - self.x0) * self.per_mm;
        let t = if t > 0.0 { t } else { 0.0 };
        let last = (self.count - 1) as f64;
        let t = if t < last { t } else { last };
        ((t + TWO_52).to_bits() - TWO_52.to_bits()) as usize
    }

    /// The points of the slabs `x - reach ..= x + reach` touches: every point whose x lies in
    /// that range, and some others.
    #[inline]
    fn around<'m>(&self, x: f64, reach: f64, start: &[u32], members: &'m [u32]) -> &'m [u32] {
        &members[start[self.of_x(x - reach)] as usize..start[self.of_x(x + reach) + 1] as usize]
    }
}

/// `values = [value; len]`, reusing the allocation.
fn reset<T: Clone>(values: &mut Vec<T>, len: usize, value: T) {
    values.clear();
    values.resize(len, value);
}

/// Group the indices of `pairs` by `key` (< `groups`), keeping their order within a group:
/// group g is `members[start[g]..start[g + 1]]` (a counting sort).
fn group_pairs(
    pairs: &[(f64, usize, usize)],
    groups: usize,
    key: impl Fn(&(f64, usize, usize)) -> usize,
    start: &mut Vec<u32>,
    members: &mut Vec<u32>,
) {
    reset(start, groups + 1, 0);
    for p in pairs {
        start[key(p) + 1] += 1;
    }
    for g in 0..groups {
        start[g + 1] += start[g];
    }
    reset(members, pairs.len(), 0);
    // Fill using start[g] as group g's cursor; it then holds group g + 1's start, so shift back.
    for (j, p) in pairs.iter().enumerate() {
        let g = key(p);
        members[start[g] as usize] = j as u32;
        start[g] += 1;
    }
    for g in (1..=groups).rev() {
        start[g] = start[g - 1];
    }
    start[0] = 0;
}

impl<'a> Tracker<'a> {
    /// Reconstruct `frame` and identify each labeled marker (nearest reconstruction to its label,
    /// one marker per point, globally optimal assignment). `end_frame` bounds the look-ahead.
    pub fn start(
        cameras: &'a [Camera],
        undistorted: &'a Centroids,
        labels: &[Label],
        frame: usize,
        end_frame: usize,
        config: TrackingConfig,
    ) -> (Self, FrameResult) {
        Self::start_in(cameras, FrameStore::Take(undistorted), labels, frame, end_frame, config)
    }

    /// [`Tracker::start`] on frames pushed one at a time: `undistorted` holds the labeled frame
    /// `frame` alone (as its frame 0, undistorted); [`Tracker::step_pushed`] then takes each
    /// following frame with the one after it.
    pub fn start_pushed(
        cameras: &'a [Camera],
        undistorted: std::rc::Rc<Centroids>,
        labels: &[Label],
        frame: usize,
        config: TrackingConfig,
    ) -> (Self, FrameResult) {
        Self::start_in(cameras, FrameStore::Pushed(undistorted), labels, frame, usize::MAX, config)
    }

    fn start_in(
        cameras: &'a [Camera],
        undistorted: FrameStore<'a>,
        labels: &[Label],
        frame: usize,
        end_frame: usize,
        config: TrackingConfig,
    ) -> (Self, FrameResult) {
        let store = undistorted.clone();
        let (undistorted_now, store_frame) = (store.centroids(), store.frame_in_store(frame));
        let mut tracker = Self {
            cameras,
            undistorted,
            rig: StereoRig::new(cameras),
            config,
            names: labels.iter().map(|l| l.marker.clone()).collect(),
            markers: Vec::new(),
            end_frame,
            now: FrameIndex::default(),
            next: FrameIndex::default(),
            next_built: false,
            recently_lost: Vec::new(),
            scratch: Scratch::default(),
        };
        tracker.now.build(cameras, undistorted_now, store_frame);
        let points = reconstruct_free(cameras, &tracker.rig, undistorted_now, &mut tracker.now, &config.triangulation);
        let mut result = FrameResult { samples: vec![None; labels.len()], ..Default::default() };
        result.stats.frame = frame;
        let mut taken = vec![false; points.len()];
        // Trinocular first (the paper: binocular only when trinocular falls short).
        for pass_binocular in [false, true] {
            let pending: Vec<usize> = (0..labels.len()).filter(|&m| result.samples[m].is_none()).collect();
            let candidates: Vec<usize> = (0..points.len()).filter(|&k| !taken[k] && points[k].is_trinocular() != pass_binocular).collect();
            if pending.is_empty() || candidates.is_empty() {
                continue;
            }
            let mut cost = vec![f64::INFINITY; pending.len() * candidates.len()];
            for (r, &m) in pending.iter().enumerate() {
                for (c, &k) in candidates.iter().enumerate() {
                    let d = (points[k].position - labels[m].position).length();
                    if d <= config.label_gate_mm {
                        cost[r * candidates.len() + c] = d;
                    }
                }
            }
            for (r, choice) in assign(pending.len(), candidates.len(), &cost).into_iter().enumerate() {
                let Some(c) = choice else { continue };
                let (m, k) = (pending[r], candidates[c]);
                taken[k] = true;
                let d = cost[r * candidates.len() + c];
                // How alike is the next-nearest point? (A doubt for the review queue.)
                let second = points
                    .iter()
                    .enumerate()
                    .filter(|&(j, p)| j != k && (p.is_trinocular() || pass_binocular))
                    .map(|(_, p)| (p.position - labels[m].position).length())
                    .fold(f64::INFINITY, f64::min);
                let floor = config.distance_floor_mm;
                if pass_binocular {
                    result.decisions.push(Decision {
                        frame,
                        marker: labels[m].marker.clone(),
                        kind: DecisionKind::BinocularLabel,
                        reason: format!(
                            "no trinocular point within {:.0} mm of the label; accepted the binocular match {d:.1} mm from it (needs confirmation)",
                            config.label_gate_mm
                        ),
                        doubt: 0.5 + 0.5 * ((d + floor) / (second + floor)).min(1.0),
                    });
                } else if (d + floor) > config.ambiguity_ratio * (second + floor) {
                    result.decisions.push(Decision {
                        frame,
                        marker: labels[m].marker.clone(),
                        kind: DecisionKind::AmbiguousLabel,
                        reason: format!("label is {d:.1} mm from its marker but another point is {second:.1} mm away"),
                        doubt: ((d + floor) / (second + floor)).min(1.0),
                    });
                }
                result.samples[m] = Some(sample_of(&points[k], Ident::Label));
            }
        }
        tracker.markers = result
            .samples
            .iter()
            .map(|s| match s {
                Some(s) => MarkerState::new(s.position),
                None => MarkerState { history: [DVec3::ZERO; 3], known: 0, alive: false, lost: None },
            })
            .collect();
        for (m, s) in result.samples.iter().enumerate() {
            if s.is_none() {
                result.decisions.push(Decision {
                    frame,
                    marker: labels[m].marker.clone(),
                    kind: DecisionKind::Lost,
                    reason: format!("no reconstructed point within {:.0} mm of the label", config.label_gate_mm),
                    doubt: 1.0,
                });
                result.stats.lost += 1;
            }
        }
        result.stats.anonymous = taken.iter().filter(|t| !**t).count();
        finish_stats(&mut result);
        result.points = points;
        (tracker, result)
    }

    pub fn marker_names(&self) -> &[String] {
        &self.names
    }

    /// Take back marker `m`'s point of `frame` (the last step) and count it lost there, when
    /// something that is not this tracker (e.g. the distances to its rigid neighbours) says the
    /// point was not its.
    pub fn lose(&mut self, m: usize, frame: usize) {
        let state = &mut self.markers[m];
        state.history = [state.history[1], state.history[2], state.history[2]];
        state.known = state.known.saturating_sub(1);
        let radius = state.predict(&self.config).1;
        self.mark_lost(m, frame, radius);
    }

    /// Marker `m` is lost at `frame`, where it was searched for within `radius` mm.
    fn mark_lost(&mut self, m: usize, frame: usize, radius: f64) {
        self.markers[m].alive = false;
        self.markers[m].lost = Some((frame, radius));
        if let Err(at) = self.recently_lost.binary_search(&m) {
            self.recently_lost.insert(at, m);
        }
    }

    /// Track lost marker `m` again from `position` (where something that is not this tracker, e.g.
    /// the rigid motion of its neighbours, found it), as if it had just been labeled there.
    pub fn revive(&mut self, m: usize, position: DVec3) {
        self.markers[m] = MarkerState::new(position);
        if let Ok(at) = self.recently_lost.binary_search(&m) {
            self.recently_lost.remove(at);
        }
    }

    /// Track every live marker into `frame` (the frame after the previous call).
    pub fn step(&mut self, frame: usize) -> FrameResult {
        let FrameStore::Take(undistorted) = self.undistorted else {
            panic!("Tracker::step on a tracker of pushed frames: use step_pushed");
        };
        let cameras = self.cameras;
        if self.next_built && self.next.frame() == frame {
            std::mem::swap(&mut self.now, &mut self.next);
        } else {
            self.now.build(cameras, undistorted, frame);
        }
        self.next_built = frame + 1 < self.end_frame;
        if self.next_built {
            self.next.build(cameras, undistorted, frame + 1);
        }
        self.track_built(frame)
    }

    /// [`Tracker::step`] on pushed frames: `undistorted` holds frame `frame` alone (the `next`
    /// of the previous call when there was one: it is that call's `next`) and `next` frame
    /// `frame + 1` (None at the end of the take), each undistorted as its store's frame 0.
    pub fn step_pushed(&mut self, frame: usize, undistorted: std::rc::Rc<Centroids>, next: Option<std::rc::Rc<Centroids>>) -> FrameResult {
        let cameras = self.cameras;
        if self.next_built {
            std::mem::swap(&mut self.now, &mut self.next);
        } else {
            self.now.build(cameras, &undistorted, 0);
        }
        self.undistorted = FrameStore::Pushed(undistorted);
        self.next_built = next.is_some();
        if let Some(next) = &next {
            self.next.build(cameras, next, 0);
        }
        self.track_built(frame)
    }

    /// Steps 1-4 on frame `frame`, whose index (and the next frame's) is built.
    fn track_built(&mut self, frame: usize) -> FrameResult {
        let store = self.undistorted.clone();
        let (cameras, undistorted, config) = (self.cameras, store.centroids(), self.config);
        // Markers lost longer ago than `lost_rival_frames` never compete again.
        let markers = &self.markers;
        self.recently_lost.retain(|&r| markers[r].lost.is_some_and(|(at, _)| frame.saturating_sub(at) <= config.lost_rival_frames));
        // The working memory is taken out of `self` for the frame so that `self`'s look-ups can
        // be called while it is filled.
        let mut scratch = std::mem::take(&mut self.scratch);
        let Scratch {
            predictions,
            links,
            seeded,
            pairs,
            by_marker_start,
            by_marker,
            by_point_start,
            by_point,
            marker_done,
            point_taken,
            point_blocked,
            lost_reason,
            rivals,
            point_xs,
            slab_start,
            by_slab,
            near,
            empty_discs,
        } = &mut scratch;
        let n = self.markers.len();
        predictions.clear();
        predictions.extend(self.markers.iter().map(|m| m.predict(&config)));

        // Stage 1: seeded reconstruction from each live marker's 2-D links.
        seeded.clear();
        links.clear();
        links.resize(n, 0);
        for m in 0..n {
            if !self.markers[m].alive {
                continue;
            }
            let (prediction, radius) = predictions[m];
            let mut views = self.link_views(&self.markers[m], prediction, radius, empty_discs);
            links[m] = views.len();
            if views.len() < 2 {
                continue;
            }
            let Some(first) = solve_robust_from(cameras, undistorted, &mut views, &config.triangulation, Some(prediction)) else {
                continue;
            };
            let linked = views.len();
            // A camera whose whole link disc was empty has no support to give while the point
            // reprojects deep enough inside that disc for the support disc to fit in it (with a
            // margin against rounding).
            let tolerance = config.triangulation.support_tolerance_px;
            let known_empty = |c: usize, p: DVec2| {
                let (centre, radius_px, empty) = empty_discs[c];
                empty && (p - centre).length() + tolerance <= radius_px * (1.0 - 1e-9) - 1e-9
            };
            collect_support_with(cameras, &self.now, first.position, &mut views, &config.triangulation, u64::MAX, known_empty);
            let mut point = if views.len() == linked {
                first
            } else {
                match solve_robust_from(cameras, undistorted, &mut views, &config.triangulation, Some(first.position)) {
                    Some(point) => point,
                    None => continue,
                }
            };
            point.seed = Some(m as u16);
            seeded.push(point);
        }
        let mut points = accept_best_first(cameras, undistorted, &mut self.now, seeded, &config.triangulation);
        // Stage 2: everything the links did not explain.
        points.extend(reconstruct_free(cameras, &self.rig, undistorted, &mut self.now, &config.triangulation));

        // Stage 3: 3-D tracking, marker <-> point, with ambiguity tests and the f+1 confirmation.
        let mut result = FrameResult { samples: vec![None; n], ..Default::default() };
        result.stats.frame = frame;
        pairs.clear();
        point_xs.clear();
        point_xs.extend(points.iter().map(|p| p.position.x));
        reset(near, points.len(), 0);
        // Every gate is at most the marker's radius, and |dx| <= d (to rounding): a point farther
        // than that along x alone cannot pair. The points are bucketed by x into slabs at least
        // as wide as the widest radius, so that each marker looks at the two or three slabs its
        // radius reaches instead of at every point.
        let widest = (0..n).filter(|&m| self.markers[m].alive).map(|m| predictions[m].1).fold(0.0, f64::max) * (1.0 + 1e-9);
        let slabs = Slabs::of(point_xs, widest, slab_start, by_slab);
        for m in 0..n {
            if !self.markers[m].alive {
                continue;
            }
            let (prediction, radius) = predictions[m];
            let reach = radius * (1.0 + 1e-9);
            // The points that can pair are listed without a branch (which would be mispredicted
            // about as often as a point is near).
            let mut count = 0;
            for &k in slabs.around(prediction.x, reach, slab_start, by_slab) {
                near[count] = k;
                count += ((point_xs[k as usize] - prediction.x).abs() <= reach) as usize;
            }
            for &k in &near[..count] {
                let (k, p) = (k as usize, &points[k as usize]);
                let d = (p.position - prediction).length();
                let gate = if p.is_trinocular() {
                    radius
                } else if p.seed == Some(m as u16) && self.binocular_is_unique(p, prediction, radius) {
                    radius.min(config.binocular_gate_mm)
                } else {
                    continue;
                };
                if d <= gate {
                    pairs.push((d, m, k));
                }
            }
        }
        // By distance, then marker, then point (a distance is not negative, so it orders like its
        // bits; the slabs list a marker's points out of order, so the key is total).
        sort_small_by(pairs, |a, b| (a.0.to_bits(), a.1, a.2) < (b.0.to_bits(), b.1, b.2));
        group_pairs(pairs, n, |&(_, m, _)| m, by_marker_start, by_marker);
        group_pairs(pairs, points.len(), |&(_, _, k)| k, by_point_start, by_point);
        reset(marker_done, n, false);
        reset(point_taken, points.len(), false);
        reset(point_blocked, points.len(), false);
        reset(lost_reason, n, None);
        let floor = config.distance_floor_mm;
        for &(d, m, k) in pairs.iter() {
            if marker_done[m] || point_taken[k] || point_blocked[k] {
                continue;
            }
            // A recently lost marker near this point may be what it is.
            let lost_rival = self.lost_rival_near(points[k].position, d, frame);
            if let Some((rival, gap)) = lost_rival {
                marker_done[m] = true;
                point_blocked[k] = true;
                lost_reason[m] = Some(format!(
                    "ambiguous: candidate {d:.1} mm from the prediction is {gap:.1} mm from where {} was lost",
                    self.names[rival]
                ));
                continue;
            }
            // Alternatives still open: other points for m, other markers for k (only their set
            // matters below, not their order).
            rivals.clear();
            let open = |&(d2, m2, k2): &(f64, usize, usize)| {
                !marker_done[m2] && !point_taken[k2] && !point_blocked[k2] && (d + floor) > config.ambiguity_ratio * (d2 + floor)
            };
            for &j in &by_marker[by_marker_start[m] as usize..by_marker_start[m + 1] as usize] {
                let other = pairs[j as usize];
                if other.2 != k && open(&other) {
                    rivals.push((other.1, other.2, other.0));
                }
            }
            for &j in &by_point[by_point_start[k] as usize..by_point_start[k + 1] as usize] {
                let other = pairs[j as usize];
                if other.1 != m && open(&other) {
                    rivals.push((other.1, other.2, other.0));
                }
            }
            if rivals.is_empty() {
                marker_done[m] = true;
                point_taken[k] = true;
                result.samples[m] = Some(sample_of(&points[k], Ident::Tracked));
                continue;
            }
            // Four-frame window: extrapolate each alternative into f+1 and let those centroids decide.
            let ours = d + self.confirmation_mm(&self.markers[m], points[k].position, predictions[m].1);
            let mut decided = true;
            let mut closest_rival = f64::INFINITY;
            for &(m2, k2, d2) in rivals.iter() {
                let theirs = d2 + self.confirmation_mm(&self.markers[m2], points[k2].position, predictions[m2].1);
                closest_rival = closest_rival.min(theirs);
                if (ours + floor) > config.ambiguity_ratio * (theirs + floor) {
                    decided = false;
                }
            }
            if decided {
                marker_done[m] = true;
                point_taken[k] = true;
                result.samples[m] = Some(sample_of(&points[k], Ident::Tracked));
            } else {
                marker_done[m] = true;
                point_blocked[k] = true;
                lost_reason[m] = Some(format!(
                    "ambiguous: candidate {d:.1} mm from the prediction, an alternative scores {closest_rival:.1} mm against {ours:.1} mm even with frame {} confirming",
                    frame + 1
                ));
            }
        }
        for m in 0..n {
            if !self.markers[m].alive {
                continue;
            }
            match result.samples[m] {
                Some(s) => self.markers[m].push(s.position),
                None => {
                    self.mark_lost(m, frame, predictions[m].1);
                    result.stats.lost += 1;
                    let reason = lost_reason[m].take().unwrap_or_else(|| {
                        if links[m] < 2 {
                            format!("seen in {} view{} only (occluded or dropped)", links[m], if links[m] == 1 { "" } else { "s" })
                        } else {
                            format!("no reconstructed point within {:.1} mm of the prediction", predictions[m].1)
                        }
                    });
                    result.decisions.push(Decision { frame, marker: self.names[m].clone(), kind: DecisionKind::Lost, reason, doubt: 1.0 });
                }
            }
        }
        result.stats.anonymous = point_taken.iter().filter(|t| !**t).count();
        finish_stats(&mut result);
        result.points = points;
        self.scratch = scratch;
        result
    }

    /// Whether a two-view point is the *only* stereo match near the prediction (§3.1.1: "for each
    /// non-ambiguous stereo match, that is when there is only one possible candidate"): in each of
    /// its two views, exactly one centroid lies both inside the projected search region and on
    /// the epipolar line of its partner.
    fn binocular_is_unique(&self, point: &Point3, prediction: DVec3, radius: f64) -> bool {
        let [(a, ia), (b, ib)] = [point.views.as_slice()[0], point.views.as_slice()[1]];
        let tolerance = self.config.triangulation.epipolar_tolerance_px;
        [(a as usize, ia as usize, b as usize), (b as usize, ib as usize, a as usize)].into_iter().all(|(here, partner, there)| {
            let camera = &self.cameras[there];
            let Some(centre) = camera.project_undistorted(prediction) else { return false };
            let radius_px = radius * camera.intrinsics.col(0).x / camera.camera_from_world(prediction).z + self.config.link_margin_px;
            let f = &self.rig.fundamentals[here][there];
            let partner_uv = self.undistorted.centroids().point(partner);
            let mut on_line = 0;
            self.now.for_each_near(there, centre, radius_px, |j, _| {
                if epipolar_distance(f, partner_uv, self.undistorted.centroids().point(j)) <= tolerance {
                    on_line += 1;
                }
            });
            on_line == 1
        })
    }

    /// The recently lost marker, if any, that could just as well be at `position` as the marker
    /// whose prediction is `distance` away from it; with the gap between them.
    fn lost_rival_near(&self, position: DVec3, distance: f64, frame: usize) -> Option<(usize, f64)> {
        let config = &self.config;
        let floor = config.distance_floor_mm;
        // `recently_lost` is in marker order, so ties go to the lower index as over all markers.
        self.recently_lost
            .iter()
            .filter_map(|&r| {
                let (lost_at, radius) = self.markers[r].lost?;
                let age = frame - lost_at;
                if age > config.lost_rival_frames {
                    return None;
                }
                let reach = (radius + config.lost_rival_growth_mm * age as f64).min(config.max_search_radius_mm);
                let gap = (position - self.markers[r].history[0]).length();
                (gap <= reach && distance + floor > config.ambiguity_ratio * (gap + floor)).then_some((r, gap))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
    }

    /// 2-D tracking: in each camera, the centroid nearest the marker's predicted image position,
    /// within the projected search radius; ties broken by the f+1 confirmation, else no link.
    /// `empty_discs[c]` is set to the disc searched in camera c and whether it held no centroid.
    fn link_views(&self, marker: &MarkerState, prediction: DVec3, radius: f64, empty_discs: &mut Vec<(DVec2, f64, bool)>) -> ViewList {
        let mut views = ViewList::default();
        let config = &self.config;
        empty_discs.resize(self.cameras.len(), (DVec2::ZERO, 0.0, false));
        for ((c, camera), empty) in self.cameras.iter().enumerate().zip(empty_discs.iter_mut()) {
            let Some((uv, depth)) = camera.project_undistorted_with_depth(prediction) else {
                empty.2 = false;
                continue;
            };
            let focal = camera.intrinsics.col(0).x;
            let radius_px = radius * focal / depth + config.link_margin_px;
            let (best, best_d2, two) = self.now.nearest_and_whether_two(c, uv, radius_px);
            // Whether the marker is seen in a camera is a coin toss for the branch predictor:
            // the common cases (no centroid or one) are decided without a branch on it.
            let found = best != usize::MAX;
            *empty = (uv, radius_px, !found);
            if two {
                let (second, second_d2) = self.now.nearest_except(c, uv, radius_px, best);
                let (best_d, second_d) = (best_d2.sqrt(), second_d2.sqrt());
                let floor_px = config.distance_floor_mm * focal / depth;
                if best_d + floor_px > config.ambiguity_ratio * (second_d + floor_px) {
                    if let Some(i) = self.confirm_link(marker, c, uv, radius_px, floor_px, [(best, best_d), (second, second_d)]) {
                        views.push(c, i);
                    }
                    continue;
                }
            }
            views.push_if(found, c, best);
        }
        views
    }

    /// Predict-and-confirm in 2-D for two alike candidates of camera `c`: each one's image motion
    /// is continued into f+1; the one the f+1 centroids clearly confirm, else none.
    #[cold]
    fn confirm_link(
        &self,
        marker: &MarkerState,
        c: usize,
        uv: DVec2,
        radius_px: f64,
        floor_px: f64,
        candidates: [(usize, f64); 2],
    ) -> Option<usize> {
        let config = &self.config;
        let previous_uv = self.cameras[c].project_undistorted(marker.history[0]).unwrap_or(uv);
        let cost = |(i, d): (usize, f64)| {
            let here = self.undistorted.centroids().point(i);
            let ahead = here + (here - previous_uv);
            d + self.nearest_next_px(c, ahead, radius_px)
        };
        let (a, b) = (cost(candidates[0]), cost(candidates[1]));
        if a + floor_px <= config.ambiguity_ratio * (b + floor_px) {
            Some(candidates[0].0)
        } else if b + floor_px <= config.ambiguity_ratio * (a + floor_px) {
            Some(candidates[1].0)
        } else {
            None
        }
    }

    /// Distance (px) from `p` to the nearest centroid of camera `c` in frame f+1, capped at `cap`.
    fn nearest_next_px(&self, c: usize, p: DVec2, cap: f64) -> f64 {
        if !self.next_built {
            return cap;
        }
        self.next.nearest_distance(c, p, cap)
    }

    /// How well frame f+1 confirms that `marker` is at `candidate` now: the candidate's motion is
    /// continued into f+1 and projected; the result is the mean image distance (converted to mm at
    /// the point's depth) to the nearest f+1 centroid over the two best-agreeing cameras. Without
    /// a next frame, or without agreement, it is `cap_mm`.
    fn confirmation_mm(&self, marker: &MarkerState, candidate: DVec3, cap_mm: f64) -> f64 {
        if !self.next_built {
            return cap_mm;
        }
        let ahead = candidate + (candidate - marker.history[0]);
        let mut best = [cap_mm; 2];
        for (c, camera) in self.cameras.iter().enumerate() {
            let Some(uv) = camera.project_undistorted(ahead) else { continue };
            let mm_per_px = camera.camera_from_world(ahead).z / camera.intrinsics.col(0).x;
            let d = self.nearest_next_px(c, uv, cap_mm / mm_per_px) * mm_per_px;
            if d < best[1] {
                best[1] = d;
                if best[1] < best[0] {
                    best.swap(0, 1);
                }
            }
        }
        0.5 * (best[0] + best[1])
    }
}

pub(crate) fn sample_of(point: &Point3, ident: Ident) -> MarkerSample {
    MarkerSample {
        position: point.position,
        source: if point.is_trinocular() { Source::Trinocular } else { Source::Binocular },
        ident,
        views: point.views.len() as u8,
    }
}

fn finish_stats(result: &mut FrameResult) {
    for s in result.samples.iter().flatten() {
        result.stats.identified += 1;
        match s.source {
            Source::Trinocular => result.stats.trinocular += 1,
            _ => result.stats.binocular += 1,
        }
        let counts = &mut result.stats.by_ident;
        match s.ident {
            Ident::Label | Ident::Auto => counts.label += 1,
            Ident::Tracked => counts.tracked += 1,
            Ident::Joint => counts.joint += 1,
            Ident::Predicted => counts.predicted += 1,
        }
    }
}

/// The whole skeleton-free run over a frame range.
#[derive(Debug, Clone)]
pub struct TrackRun {
    pub trajectories: crate::io::trajectories::Trajectories,
    pub stats: Vec<FrameStats>,
    pub decisions: Vec<Decision>,
    /// Processing time, seconds (undistortion, reconstruction and tracking).
    pub seconds: f64,
}

/// Track `input`'s frames; its labels name the markers at the range's first frame.
/// `progress(done, total)` is called every few frames and may return false to cancel (then the run
/// stops where it is).
pub fn track_frames(input: TakeFrames, config: TrackingConfig, progress: &mut dyn FnMut(usize, usize) -> bool) -> TrackRun {
    track_frames_with(input, config, progress, &mut |_, _, _| {})
}

/// [`track_frames`], with `after_step(tracker, result, so_far)` called on each frame's result
/// (the labeled frame's too) before it is recorded: it may change the result and the tracker
/// (e.g. reattach lost markers, [`crate::calibration::gym_tracking`]); `so_far` holds the frames
/// recorded before it.
pub fn track_frames_with(
    input: TakeFrames,
    config: TrackingConfig,
    progress: &mut dyn FnMut(usize, usize) -> bool,
    after_step: &mut dyn FnMut(&mut Tracker, &mut FrameResult, &crate::io::trajectories::Trajectories),
) -> TrackRun {
    let TakeFrames { cameras, centroids, labels, range: FrameRange { start, end }, frame_rate } = input;
    let clock = std::time::Instant::now();
    let undistorted = crate::stereo::triangulation::undistort_frames(cameras, centroids, start..end);
    let (mut tracker, mut first) = Tracker::start(cameras, &undistorted, labels, start, end, config);
    let mut trajectories = crate::io::trajectories::Trajectories::new(tracker.marker_names().to_vec(), start, end - start, frame_rate);
    let mut stats = Vec::with_capacity(end - start);
    let mut decisions = Vec::new();
    let mut record = |offset: usize, result: FrameResult, trajectories: &mut crate::io::trajectories::Trajectories| {
        for (m, s) in result.samples.into_iter().enumerate() {
            trajectories.set(offset, m, s);
        }
        stats.push(result.stats);
        decisions.extend(result.decisions);
    };
    after_step(&mut tracker, &mut first, &trajectories);
    record(0, first, &mut trajectories);
    for frame in start + 1..end {
        if (frame - start) % 64 == 0 && !progress(frame - start, end - start) {
            break;
        }
        let mut result = tracker.step(frame);
        after_step(&mut tracker, &mut result, &trajectories);
        record(frame - start, result, &mut trajectories);
    }
    progress(end - start, end - start);
    TrackRun { trajectories, stats, decisions, seconds: clock.elapsed().as_secs_f64() }
}

/// Track frames that arrive one at a time (`input.frames`, raw centroids, each the only frame of
/// its store, e.g. [`crate::io::take::StreamedTake::frames`]), handing each frame's result to
/// `sink` (with the frame's offset from the first) as soon as it is made. The tracker looks one
/// frame ahead (the f+1 confirmation), so this holds two frames' centroids, whatever the take's
/// length. The results are those of [`track_frames`] on the same frames. Returns the frames
/// tracked and the processing time, s (undistortion and tracking, as [`TrackRun::seconds`]; not
/// reading the frames or what `sink` does). `progress(done, total)` may return false
/// to cancel.
pub fn track_stream<E>(
    input: PushedFrames<'_, impl Iterator<Item = Result<(usize, Centroids), E>>>,
    config: TrackingConfig,
    progress: &mut dyn FnMut(usize, usize) -> bool,
    sink: &mut dyn FnMut(usize, FrameResult) -> Result<(), E>,
) -> Result<(usize, f64), E> {
    let PushedFrames { cameras, labels, frames, frame_count } = input;
    let plain = cameras.iter().all(|c| !c.has_distortion());
    // Processing time: undistortion and tracking, not reading the frames or what `sink` does.
    let mut busy = 0.0;
    let mut undistort = |raw: Centroids| {
        let clock = std::time::Instant::now();
        let undistorted = std::rc::Rc::new(if plain { raw } else { raw.map_points(|camera, p| cameras[camera].undistort_pixel(p)) });
        busy += clock.elapsed().as_secs_f64();
        undistorted
    };
    let mut frames = frames.map(|item| item.map(|(frame, raw)| (frame, undistort(raw))));
    let Some(first) = frames.next() else { return Ok((0, 0.0)) };
    let (start, undistorted) = first?;
    let clock = std::time::Instant::now();
    let (mut tracker, result) = Tracker::start_pushed(cameras, undistorted, labels, start, config);
    let mut tracking = clock.elapsed().as_secs_f64();
    sink(0, result)?;
    let mut done = 1;
    let mut current = frames.next().transpose()?;
    while let Some((frame, undistorted)) = current {
        if (frame - start) % 64 == 0 && !progress(frame - start, frame_count) {
            break;
        }
        let next = frames.next().transpose()?;
        let clock = std::time::Instant::now();
        let result = tracker.step_pushed(frame, undistorted, next.as_ref().map(|(_, n)| n.clone()));
        tracking += clock.elapsed().as_secs_f64();
        sink(frame - start, result)?;
        done += 1;
        current = next;
    }
    progress(frame_count, frame_count);
    drop(frames);
    Ok((done, busy + tracking))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::camera::Camera;
    use rand::{Rng, SeedableRng};

    /// The kinds are saved by name in report.json and project files: the names are the ones
    /// written before the kind was an enum, and `as_str` agrees with serde.
    #[test]
    fn decision_kinds_are_saved_by_their_old_names() {
        let names: Vec<String> = DecisionKind::ALL.iter().map(|k| serde_json::to_string(k).unwrap()).collect();
        let expected = [
            "binocular_label",
            "ambiguous_label",
            "lost",
            "binocular_match",
            "label_not_found",
            "swapped_by_partners",
            "moved_by_partners",
            "track_contested_by_partners",
            "rejected_by_partners",
            "contested_identity",
            "rejected_views",
            "identified_by_elimination",
            "rejected_by_sphere",
            "rejected_by_skeleton",
            "recovered",
            "followed_off_skeleton",
        ];
        assert_eq!(names, expected.map(|n| format!("\"{n}\"")));
        for kind in DecisionKind::ALL {
            assert_eq!(serde_json::to_string(&kind).unwrap(), format!("\"{kind}\""));
            assert_eq!(serde_json::from_str::<DecisionKind>(&format!("\"{}\"", kind.as_str())).unwrap(), kind);
        }
        let binocular: Vec<DecisionKind> = DecisionKind::ALL.into_iter().filter(|k| k.is_binocular()).collect();
        assert_eq!(binocular, [DecisionKind::BinocularLabel, DecisionKind::BinocularMatch]);
        let d = Decision { frame: 3, marker: "LELB".into(), kind: DecisionKind::BinocularLabel, reason: "r".into(), doubt: 0.5 };
        let json = serde_json::to_string(&d).unwrap();
        assert_eq!(json, r#"{"frame":3,"marker":"LELB","kind":"binocular_label","reason":"r","doubt":0.5}"#);
        assert_eq!(serde_json::from_str::<Decision>(&json).unwrap(), d);
    }
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal, Poisson};

    fn ring(n: usize) -> Vec<Camera> {
        (0..n)
            .map(|i| {
                let a = i as f64 / n as f64 * std::f64::consts::TAU;
                Camera::look_at(
                    &format!("c{i}"),
                    DVec3::new(4000.0 * a.cos(), 4000.0 * a.sin(), 2500.0),
                    DVec3::new(0.0, 0.0, 1000.0),
                    1600.0,
                    [0.0; 5],
                )
            })
            .collect()
    }

    /// 41 markers on a swaying cloud: smooth motion up to ~2.5 m/s at 120 Hz, no two closer than 40 mm.
    fn truth(frames: usize, rng: &mut ChaCha8Rng) -> Vec<Vec<DVec3>> {
        let mut base: Vec<DVec3> = Vec::new();
        while base.len() < 41 {
            let p = DVec3::new(rng.random_range(-300.0..300.0), rng.random_range(-200.0..200.0), rng.random_range(100.0..1800.0));
            if base.iter().all(|q| (*q - p).length() > 60.0) {
                base.push(p);
            }
        }
        let phases: Vec<(f64, f64)> =
            base.iter().map(|_| (rng.random_range(0.0..std::f64::consts::TAU), rng.random_range(0.5..1.5))).collect();
        (0..frames)
            .map(|f| {
                let t = f as f64 / 120.0;
                base.iter()
                    .zip(&phases)
                    .map(|(b, (phase, freq))| {
                        *b + DVec3::new(200.0 * (t * 1.3).sin(), 150.0 * (t * 0.7).cos(), 0.0)
                            + DVec3::new(0.0, 0.0, 20.0) * (t * freq * std::f64::consts::TAU + phase).sin()
                    })
                    .collect()
            })
            .collect()
    }

    #[test]
    fn pairs_are_grouped_by_marker_and_by_point_in_order() {
        let pairs = [(1.0, 2, 0), (2.0, 0, 1), (3.0, 2, 1), (4.0, 3, 0), (5.0, 2, 4)];
        let (mut start, mut members) = (Vec::new(), Vec::new());
        group_pairs(&pairs, 4, |&(_, m, _)| m, &mut start, &mut members);
        assert_eq!(start, vec![0, 1, 1, 4, 5]);
        assert_eq!(members, vec![1, 0, 2, 4, 3]);
        group_pairs(&pairs, 5, |&(_, _, k)| k, &mut start, &mut members);
        assert_eq!(start, vec![0, 2, 4, 4, 4, 5]);
        assert_eq!(members, vec![0, 3, 1, 2, 4]);
        group_pairs(&[], 3, |&(_, m, _)| m, &mut start, &mut members);
        assert_eq!((start, members), (vec![0; 4], vec![]));
    }

    #[test]
    fn tracks_noisy_frames_with_ghosts_without_a_single_wrong_label() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let cameras = ring(8);
        let frames = 240;
        let truth = truth(frames, &mut rng);
        let noise = Normal::new(0.0, 0.25).unwrap();
        let ghosts = Poisson::new(1.0).unwrap();
        let mut centroids = Centroids::with_capacity(8, frames * 8 * 45);
        for positions in &truth {
            for cam in &cameras {
                let mut pts: Vec<DVec2> = Vec::new();
                for p in positions {
                    if let (true, Some(px)) = (rng.random_bool(0.98), cam.project(*p)) {
                        pts.push(px + DVec2::new(noise.sample(&mut rng), noise.sample(&mut rng)));
                    }
                }
                for _ in 0..ghosts.sample(&mut rng) as usize {
                    pts.push(DVec2::new(rng.random_range(0.0..2048.0), rng.random_range(0.0..2048.0)));
                }
                // Input order must not matter.
                for i in (1..pts.len()).rev() {
                    pts.swap(i, rng.random_range(0..=i));
                }
                centroids.push_cell(pts);
            }
        }
        let jitter = Normal::new(0.0, 8.0).unwrap();
        let labels: Vec<Label> = truth[0]
            .iter()
            .enumerate()
            .map(|(i, p)| Label {
                marker: format!("M{i}"),
                joint: "sacroiliac".into(),
                position: *p + DVec3::new(jitter.sample(&mut rng), jitter.sample(&mut rng), jitter.sample(&mut rng)),
            })
            .collect();
        let run = track_frames(
            TakeFrames {
                cameras: &cameras,
                centroids: &centroids,
                labels: &labels,
                range: FrameRange { start: 0, end: frames },
                frame_rate: 120.0,
            },
            TrackingConfig::default(),
            &mut |_, _| true,
        );
        let mut wrong = 0;
        let mut present = 0;
        let mut sq = 0.0;
        for f in 0..frames {
            for m in 0..41 {
                if let Some(s) = run.trajectories.get(f, m) {
                    present += 1;
                    let e = (s.position - truth[f][m]).length();
                    if e > 20.0 {
                        wrong += 1;
                    } else {
                        sq += e * e;
                    }
                }
            }
        }
        let rms = (sq / present as f64).sqrt();
        let survival = present as f64 / (frames * 41) as f64;
        assert_eq!(wrong, 0, "wrong labels");
        assert!(rms < 1.0, "rms {rms}");
        assert!(survival > 0.97, "survival {survival}: {:?}", run.decisions.iter().take(5).collect::<Vec<_>>());

        // The same frames pushed one at a time give the same results, from frame 0 and from a
        // later labeled frame.
        for start in [0, 37] {
            let range = FrameRange { start, end: frames };
            let whole = track_frames(
                TakeFrames { cameras: &cameras, centroids: &centroids, labels: &labels, range, frame_rate: 120.0 },
                TrackingConfig::default(),
                &mut |_, _| true,
            );
            let one_at_a_time = (start..frames).map(|f| Ok::<_, ()>((f, centroids.slice_frames(f..f + 1))));
            let (mut samples, mut stats, mut decisions) = (Vec::new(), Vec::new(), Vec::new());
            let input = PushedFrames { cameras: &cameras, labels: &labels, frames: one_at_a_time, frame_count: range.len() };
            let (done, _) = track_stream(input, TrackingConfig::default(), &mut |_, _| true, &mut |offset, result| {
                assert_eq!(offset, stats.len());
                samples.extend(result.samples);
                stats.push(result.stats);
                decisions.extend(result.decisions);
                Ok(())
            })
            .unwrap();
            assert_eq!(done, range.len());
            assert_eq!(stats, whole.stats, "from frame {start}");
            assert_eq!(decisions, whole.decisions, "from frame {start}");
            let expected: Vec<Option<MarkerSample>> = (0..range.len()).flat_map(|f| whole.trajectories.frame(f).to_vec()).collect();
            assert_eq!(samples, expected, "from frame {start}");
        }
    }
}
