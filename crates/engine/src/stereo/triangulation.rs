//! Stereo triangulation of unlabeled centroids (§3.1.1, "3-D marker reconstruction").
//!
//! In: the cameras, one frame's *undistorted* centroids (see [`undistort_frames`]) and which of them
//! are already claimed. Out: anonymous 3-D points, each with the centroids (one per camera at most)
//! that support it; a centroid supports at most one point per frame.
//!
//! Algorithm, as in the paper: pairwise stereo matching under the epipolar constraint; each pair
//! is triangulated, reprojected into the remaining views to collect their supporting centroids, and
//! re-triangulated over all of them (linear DLT, then Gauss-Newton on the reprojection error, with
//! the worst view dropped while any residual exceeds the tolerance). A point supported by ≥ 3 views
//! is *trinocular* and trusted; one with exactly 2 is *binocular* and needs confirmation. Competing
//! hypotheses are accepted best first — more views, then lower residual — never by input order;
//! a hypothesis that loses a centroid to a better one is re-solved without it and re-queued.
//!
//! Cost (tracking runs this every frame): neighbour look-ups go through a per-frame strip index
//! ([`FrameIndex`]); views are kept in camera order, so a set of views has exactly one solution
//! and the k(k-1)/2 pairs that propose the same marker are solved once; sums of outer products
//! are accumulated as symmetric matrices with the same roundings as the full ones.

use std::borrow::Cow;
use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashSet};
use std::ops::Range;

use glam::{DMat3, DVec2, DVec3};

use crate::geometry::camera::{pair_fundamentals, Camera};
use crate::geometry::not_above;
use crate::io::centroids::Centroids;

/// Tolerances of stereo matching. Defaults suit 0.25-0.6 px centroid noise on 2-megapixel sensors.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TriangulationConfig {
    /// Largest distance (px) of a centroid from the epipolar line of its partner for a stereo pair.
    /// 1.5 px is six times the 0.25 px noise of a good optical system, still narrow enough that a
    /// random other centroid rarely falls inside.
    pub epipolar_tolerance_px: f64,
    /// Largest distance (px) between a point's reprojection and a centroid for that centroid to
    /// support the point in another view.
    pub support_tolerance_px: f64,
    /// Largest reprojection residual (px) any supporting view may keep after refinement; worse views
    /// are dropped one at a time.
    pub max_residual_px: f64,
    /// Points closer than this to a camera centre (mm) are rejected as degenerate.
    pub min_depth_mm: f64,
}

impl Default for TriangulationConfig {
    fn default() -> Self {
        Self { epipolar_tolerance_px: 1.5, support_tolerance_px: 2.5, max_residual_px: 2.0, min_depth_mm: 200.0 }
    }
}

/// Gauss-Newton iterations after the linear solution in [`solve_robust`].
const REFINE_ITERATIONS: usize = 2;

/// Gauss-Newton iterations from a given start in [`solve_robust_from`] (a prediction is a few
/// millimetres off, farther than the linear solution, so it may take a step more).
const WARM_ITERATIONS: usize = 3;

/// [`solve_robust`] stops refining after a step shorter than this (mm). Gauss-Newton converges
/// quadratically here (the next step is at most a fraction of the square of the last, measured
/// on a simulated ring of 8 at default realism: see docs/experiments.md), so after a step under
/// 50 µm the next would move the point by less than a micrometre, far below the 0.25 px noise
/// (~0.5 mm).
const SETTLED_STEP_MM: f64 = 0.05;

/// Most views recorded per point; more cameras than this keep the best-fitting ones.
pub const MAX_VIEWS: usize = 16;

/// The centroids supporting one 3-D point: (camera, global centroid index) pairs. Two lists are
/// equal when they hold the same views in the same order.
#[derive(Debug, Clone, Copy)]
pub struct ViewList {
    views: [(u16, u32); MAX_VIEWS],
    len: u8,
}

impl Default for ViewList {
    fn default() -> Self {
        Self { views: [(0, 0); MAX_VIEWS], len: 0 }
    }
}

impl ViewList {
    pub fn len(&self) -> usize {
        self.len as usize
    }
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    pub fn as_slice(&self) -> &[(u16, u32)] {
        &self.views[..self.len as usize]
    }
    /// Add a view; false when full.
    pub fn push(&mut self, camera: usize, centroid: usize) -> bool {
        if (self.len as usize) < MAX_VIEWS {
            self.views[self.len as usize] = (camera as u16, centroid as u32);
            self.len += 1;
            true
        } else {
            false
        }
    }
    /// Add a view when `keep`, without a branch on `keep` (for choices the predictor cannot
    /// learn, such as whether a marker is visible in a camera); false when not kept or full.
    #[inline]
    pub fn push_if(&mut self, keep: bool, camera: usize, centroid: usize) -> bool {
        let n = self.len as usize;
        if n >= MAX_VIEWS {
            return false;
        }
        self.views[n] = (camera as u16, centroid as u32);
        self.len += keep as u8;
        keep
    }
    pub fn remove(&mut self, i: usize) {
        let n = self.len as usize;
        self.views.copy_within(i + 1..n, i);
        self.len -= 1;
    }
    pub fn has_camera(&self, camera: usize) -> bool {
        self.as_slice().iter().any(|&(c, _)| c as usize == camera)
    }
    pub fn retain(&mut self, mut keep: impl FnMut(usize, usize) -> bool) {
        let mut w = 0;
        for r in 0..self.len as usize {
            let (c, i) = self.views[r];
            if keep(c as usize, i as usize) {
                self.views[w] = (c, i);
                w += 1;
            }
        }
        self.len = w as u8;
    }
    /// Order the views by camera (stable).
    pub fn sort_by_camera(&mut self) {
        let n = self.len as usize;
        sort_small_by(&mut self.views[..n], |a, b| a.0 < b.0);
    }
}

impl PartialEq for ViewList {
    fn eq(&self, other: &Self) -> bool {
        self.as_slice() == other.as_slice()
    }
}
impl Eq for ViewList {}
impl std::hash::Hash for ViewList {
    fn hash<H: std::hash::Hasher>(&self, state: &mut H) {
        state.write_u8(self.len);
        for &(c, i) in self.as_slice() {
            state.write_u64((c as u64) << 32 | i as u64);
        }
    }
}

/// A multiply-rotate hasher for the small integer keys of one frame (view lists): several times
/// cheaper than the default SipHash, and nothing here comes from an adversary.
#[derive(Debug, Default, Clone, Copy)]
struct SmallKeyHasher(u64);

impl std::hash::Hasher for SmallKeyHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(b as u64);
        }
    }
    fn write_u8(&mut self, v: u8) {
        self.write_u64(v as u64);
    }
    fn write_u64(&mut self, v: u64) {
        self.0 = (self.0.rotate_left(5) ^ v).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }
}

type SmallKeyBuild = std::hash::BuildHasherDefault<SmallKeyHasher>;

/// A reconstructed 3-D point and its support.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point3 {
    /// Millimetres.
    pub position: DVec3,
    pub views: ViewList,
    /// RMS reprojection residual over the supporting views, px.
    pub rms_px: f64,
    /// The tracked marker whose 2-D links proposed this point, if any (see `tracking`).
    pub seed: Option<u16>,
}

impl Point3 {
    pub fn is_trinocular(&self) -> bool {
        self.views.len() >= 3
    }
}

/// Every centroid of a take undistorted (cell layout unchanged): matching works on these.
pub fn undistort_all(cameras: &[Camera], centroids: &Centroids) -> Centroids {
    if cameras.iter().all(|c| !c.has_distortion()) {
        return centroids.clone();
    }
    centroids.map_points(|camera, p| cameras[camera].undistort_pixel(p))
}

/// The centroids of `frames` undistorted, same frame numbering (cells of other frames empty);
/// without lens distortion the centroids themselves, not a copy.
pub fn undistort_frames<'c>(cameras: &[Camera], centroids: &'c Centroids, frames: Range<usize>) -> Cow<'c, Centroids> {
    if cameras.iter().all(|c| !c.has_distortion()) {
        return Cow::Borrowed(centroids);
    }
    Cow::Owned(centroids.map_frames(frames, |camera, p| cameras[camera].undistort_pixel(p)))
}

/// One centroid of an indexed frame: its undistorted pixel (copied, so that a query scans
/// contiguous memory) and its global index into the take's [`Centroids`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct IndexedCentroid {
    pub x: f64,
    pub y: f64,
    pub index: u32,
}

impl IndexedCentroid {
    #[inline]
    pub fn pixel(&self) -> DVec2 {
        DVec2::new(self.x, self.y)
    }
}

/// Number of vertical strips each camera's centroids are bucketed into.
const STRIPS: usize = 64;

/// One camera's centroids in one frame, bucketed into vertical strips that span that camera's own
/// x range (a person fills a narrow band of each image, so strips over the whole sensor would put
/// most centroids into a handful of strips).
#[derive(Debug, Clone, Copy)]
struct CameraStrips {
    /// Smallest x of the camera's centroids.
    x0: f64,
    /// Strips per pixel (the x range spans `STRIPS - 1`); 0 puts everything in strip 0.
    per_px: f64,
    /// Strip s is `entries[start[s]..start[s + 1]]` of the frame index.
    start: [u32; STRIPS + 1],
}

impl CameraStrips {
    /// The strip of x: non-decreasing in x (NaN goes to strip 0), so the strips of `lo..=hi`
    /// hold every centroid whose x lies in `lo..=hi`.
    #[inline]
    fn of(&self, x: f64) -> usize {
        // The scaled position clamped to the strips (a NaN fails the first test and becomes 0),
        // then rounded to the nearest integer by adding 2^52, where the spacing of doubles is 1,
        // and read off the bits: monotonic, and several instructions cheaper than `as`, which
        // must saturate.
        const TWO_52: f64 = 4_503_599_627_370_496.0;
        let t = (x - self.x0) * self.per_px;
        let t = if t > 0.0 { t } else { 0.0 };
        let t = if t < (STRIPS - 1) as f64 { t } else { (STRIPS - 1) as f64 };
        ((t + TWO_52).to_bits() - TWO_52.to_bits()) as usize
    }
}

/// One frame's undistorted centroids, bucketed per camera into vertical image strips so that
/// "centroids near this pixel" scans only the one to three strips the radius touches.
#[derive(Debug, Default, Clone)]
pub struct FrameIndex {
    frame: usize,
    /// First global centroid index of the frame (the frame's centroids are contiguous).
    base: usize,
    /// Per camera then per strip (ascending global index within a strip).
    entries: Vec<IndexedCentroid>,
    cameras: Vec<CameraStrips>,
    /// Local (frame-relative) claimed flags.
    claimed: Vec<bool>,
    /// Build scratch: the strip of each centroid of the cell being indexed.
    strip_of: Vec<u8>,
    /// Working memory of [`reconstruct_free`] and [`accept_best_first`], kept between frames.
    scratch: MatchScratch,
}

/// The lists stereo matching and acceptance fill every frame, kept so that their allocations are
/// reused.
#[derive(Debug, Default, Clone)]
struct MatchScratch {
    free: Vec<IndexedCentroid>,
    free_start: Vec<usize>,
    hypotheses: Vec<Point3>,
    solved: HashSet<ViewList, SmallKeyBuild>,
    ranks: Vec<Rank>,
    order: Vec<(u64, u32)>,
}

impl FrameIndex {
    /// Index `frame` of `undistorted`, reusing this index's buffers.
    pub fn build(&mut self, cameras: &[Camera], undistorted: &Centroids, frame: usize) {
        self.frame = frame;
        let range = undistorted.frame_range(frame);
        self.base = range.start;
        self.claimed.clear();
        self.claimed.resize(range.len(), false);
        self.entries.clear();
        self.entries.resize(range.len(), IndexedCentroid::default());
        self.cameras.clear();
        let (xs, ys) = (undistorted.xs(), undistorted.ys());
        for c in 0..cameras.len() {
            let cell = undistorted.cell(frame, c);
            let (cell_xs, cell_ys) = (&xs[cell.clone()], &ys[cell.clone()]);
            // (As minimum and maximum instructions; a NaN is never taken.)
            let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
            for &x in cell_xs {
                lo = if x < lo { x } else { lo };
                hi = if x > hi { x } else { hi };
            }
            // Strip s holds the scaled positions that round to s: the first and the last are
            // half as wide as the others.
            let per_px = (STRIPS - 1) as f64 / (hi - lo);
            let mut strips =
                CameraStrips { x0: lo, per_px: if per_px.is_finite() && per_px > 0.0 { per_px } else { 0.0 }, start: [0; STRIPS + 1] };
            // Counting sort of the cell by strip.
            reset_u8(&mut self.strip_of, cell_xs.len());
            let mut counts = [0u32; STRIPS + 1];
            for (strip, &x) in self.strip_of.iter_mut().zip(cell_xs) {
                *strip = strips.of(x) as u8;
                counts[*strip as usize + 1] += 1;
            }
            let mut sum = (cell.start - self.base) as u32;
            for (start, count) in strips.start.iter_mut().zip(counts.iter_mut()) {
                sum += *count;
                *start = sum;
                *count = sum;
            }
            let entries = &mut self.entries[..];
            for (k, ((&strip, &x), &y)) in self.strip_of.iter().zip(cell_xs).zip(cell_ys).enumerate() {
                let at = &mut counts[strip as usize];
                entries[*at as usize] = IndexedCentroid { x, y, index: (cell.start + k) as u32 };
                *at += 1;
            }
            self.cameras.push(strips);
        }
    }

    pub fn frame(&self) -> usize {
        self.frame
    }

    /// Whether global centroid `i` (of this frame) is claimed by a point.
    #[inline]
    pub fn is_claimed(&self, i: usize) -> bool {
        self.claimed[i - self.base]
    }

    #[inline]
    pub fn claim(&mut self, i: usize) {
        self.claimed[i - self.base] = true;
    }

    pub fn claim_views(&mut self, views: &ViewList) {
        for &(_, i) in views.as_slice() {
            self.claim(i as usize);
        }
    }

    /// Camera `camera`'s centroids in this frame (strip by strip).
    #[inline]
    pub fn camera_entries(&self, camera: usize) -> &[IndexedCentroid] {
        match self.cameras.get(camera) {
            Some(strips) => &self.entries[strips.start[0] as usize..strips.start[STRIPS] as usize],
            None => &[],
        }
    }

    /// The centroids of `camera` in the strips a disc of `radius_px` around `p` touches (a
    /// superset of those within the radius), and the squared radius to test them against.
    #[inline]
    fn candidates(&self, camera: usize, p: DVec2, radius_px: f64) -> (&[IndexedCentroid], f64) {
        let Some(strips) = self.cameras.get(camera) else { return (&[], 0.0) };
        // The strips of a hair more than the radius, so that rounding never hides a centroid
        // the distance test would accept.
        let reach = radius_px * (1.0 + 1e-9) + 1e-9;
        let (first, last) = (strips.of(p.x - reach), strips.of(p.x + reach));
        (&self.entries[strips.start[first] as usize..strips.start[last + 1] as usize], radius_px * radius_px)
    }

    /// Call `visit(global_index, distance_px)` for every centroid of `camera` within `radius_px` of
    /// `p` (claimed ones included; the caller decides).
    #[inline]
    pub fn for_each_near(&self, camera: usize, p: DVec2, radius_px: f64, mut visit: impl FnMut(usize, f64)) {
        let (candidates, r2) = self.candidates(camera, p, radius_px);
        for e in candidates {
            let (dx, dy) = (e.x - p.x, e.y - p.y);
            let d2 = dx * dx + dy * dy;
            if d2 <= r2 {
                visit(e.index as usize, d2.sqrt());
            }
        }
    }

    // The queries below give what `for_each_near` with the obvious visitor gives (comparing
    // squared distances; only the winners take a square root), but select with conditional moves
    // instead of branches: which of a handful of candidates is inside the radius, or nearer, is a
    // coin toss for the branch predictor.

    /// The nearest and second-nearest centroid of `camera` within `radius_px` of `p`, as
    /// (global index, distance px); `(usize::MAX, ∞)` where there is none. Of ones at the same
    /// squared distance the first visited is nearer.
    #[inline]
    pub fn nearest_two(&self, camera: usize, p: DVec2, radius_px: f64) -> [(usize, f64); 2] {
        let (best, best_d2, two) = self.nearest_and_whether_two(camera, p, radius_px);
        // The second is the nearest of the others (the one an insertion into a top two would
        // keep); it exists only when two or more are inside, which is rare enough for a branch.
        let (second, second_d2) = if two { self.nearest_except(camera, p, radius_px, best) } else { (usize::MAX, f64::INFINITY) };
        [(best, best_d2.sqrt()), (second, second_d2.sqrt())]
    }

    // The scans below select among all the candidates the strips give and test the radius once,
    // at the end: the nearest of all is inside exactly when one is (and the second nearest of
    // all exactly when two are). Selections use strict comparisons, so of ones at the same
    // squared distance the first visited wins, and a NaN never does.

    /// The nearest centroid of `camera` within `radius_px` of `p` as (global index, *squared*
    /// distance), `(usize::MAX, ∞)` when there is none, and whether a second one is inside.
    #[inline]
    pub fn nearest_and_whether_two(&self, camera: usize, p: DVec2, radius_px: f64) -> (usize, f64, bool) {
        let (candidates, r2) = self.candidates(camera, p, radius_px);
        let (mut best, mut best_d2, mut second_d2) = (usize::MAX, f64::INFINITY, f64::INFINITY);
        for e in candidates {
            let (dx, dy) = (e.x - p.x, e.y - p.y);
            let d2 = dx * dx + dy * dy;
            // The second nearest is the least of the ones that lose to the nearest.
            let loser = if d2 > best_d2 { d2 } else { best_d2 };
            second_d2 = if loser < second_d2 { loser } else { second_d2 };
            best = select_index(d2 < best_d2, e.index as usize, best);
            best_d2 = if d2 < best_d2 { d2 } else { best_d2 };
        }
        // Without a branch: whether a marker is seen in a camera is a coin toss.
        let inside = best_d2 <= r2;
        (select_index(inside, best, usize::MAX), if inside { best_d2 } else { f64::INFINITY }, second_d2 <= r2)
    }

    /// [`Self::nearest_and_whether_two`]'s nearest among the centroids other than global index
    /// `except`.
    #[inline]
    pub fn nearest_except(&self, camera: usize, p: DVec2, radius_px: f64, except: usize) -> (usize, f64) {
        let (candidates, r2) = self.candidates(camera, p, radius_px);
        let (mut best, mut best_d2) = (usize::MAX, f64::INFINITY);
        for e in candidates {
            let (dx, dy) = (e.x - p.x, e.y - p.y);
            let d2 = dx * dx + dy * dy;
            let take = (d2 < best_d2) & (e.index as usize != except);
            best = select_index(take, e.index as usize, best);
            best_d2 = if take { d2 } else { best_d2 };
        }
        if best_d2 <= r2 {
            (best, best_d2)
        } else {
            (usize::MAX, f64::INFINITY)
        }
    }

    /// The nearest unclaimed centroid of `camera` within `radius_px` of `p`, and its distance.
    #[inline]
    pub fn nearest_free(&self, camera: usize, p: DVec2, radius_px: f64) -> Option<(usize, f64)> {
        let (candidates, r2) = self.candidates(camera, p, radius_px);
        let (mut best, mut best_d2) = (usize::MAX, f64::INFINITY);
        for e in candidates {
            let (dx, dy) = (e.x - p.x, e.y - p.y);
            let d2 = dx * dx + dy * dy;
            let take = (d2 < best_d2) & !self.claimed[e.index as usize - self.base];
            best = select_index(take, e.index as usize, best);
            best_d2 = if take { d2 } else { best_d2 };
        }
        (best_d2 <= r2).then(|| (best, best_d2.sqrt()))
    }

    /// Distance (px) from `p` to the nearest centroid of `camera` within `cap_px`, else `cap_px`.
    #[inline]
    pub fn nearest_distance(&self, camera: usize, p: DVec2, cap_px: f64) -> f64 {
        let (candidates, _) = self.candidates(camera, p, cap_px);
        let mut best = f64::INFINITY;
        for e in candidates {
            let (dx, dy) = (e.x - p.x, e.y - p.y);
            let d2 = dx * dx + dy * dy;
            best = if d2 < best { d2 } else { best };
        }
        // The root of the least square is the least root (the square root is monotonic), and one
        // outside the cap has a root of at least the cap (the root of the rounded square of the
        // cap is the cap).
        min_of(cap_px, best.sqrt())
    }

    /// Global indices of `camera`'s centroids in this frame.
    pub fn camera_centroids(&self, camera: usize) -> impl ExactSizeIterator<Item = usize> + '_ {
        self.camera_entries(camera).iter().map(|e| e.index as usize)
    }
}

/// `values = [0; len]`, reusing the allocation.
fn reset_u8(values: &mut Vec<u8>, len: usize) {
    values.clear();
    values.resize(len, 0);
}

/// `if take { a } else { b }` by masking, so that the compiler keeps it a data dependency (it
/// turns a select in a short loop into a branch otherwise, mispredicted as often as `take` is a
/// coin toss).
#[inline(always)]
fn select_index(take: bool, a: usize, b: usize) -> usize {
    b ^ ((a ^ b) & (take as usize).wrapping_neg())
}

/// The smaller of two numbers that are not NaN, as one `minsd` (`f64::min` adds NaN handling).
#[inline]
fn min_of(a: f64, b: f64) -> f64 {
    if a < b {
        a
    } else {
        b
    }
}

/// Stable sort of `v` by the strict weak order `before`. Insertion sort for the short lists of
/// one frame (a few dozen hypotheses or candidate pairs, where it is several times cheaper than
/// the general sort), the standard stable sort beyond.
pub(crate) fn sort_small_by<T: Copy>(v: &mut [T], before: impl Fn(&T, &T) -> bool) {
    if v.len() > 64 {
        v.sort_by(|a, b| {
            if before(a, b) {
                Ordering::Less
            } else if before(b, a) {
                Ordering::Greater
            } else {
                Ordering::Equal
            }
        });
        return;
    }
    for i in 1..v.len() {
        let e = v[i];
        let mut j = i;
        while j > 0 && before(&e, &v[j - 1]) {
            v[j] = v[j - 1];
            j -= 1;
        }
        v[j] = e;
    }
}

/// The epipolar line of a pixel in a partner view, with its normaliser computed once: testing
/// many partner centroids then costs a dot product and a division each. Same arithmetic, in the
/// same order, as [`epipolar_distance`](crate::geometry::camera::epipolar_distance).
#[derive(Debug, Clone, Copy)]
struct EpipolarLine {
    line: DVec3,
    norm: f64,
}

impl EpipolarLine {
    #[inline]
    fn new(f: &DMat3, xa: DVec2) -> Self {
        let line = *f * DVec3::new(xa.x, xa.y, 1.0);
        Self { line, norm: (line.x * line.x + line.y * line.y).sqrt() }
    }

    /// The distance (px) of `xb` from the line (what [`Self::within`] compares, as a quotient).
    #[cfg(test)]
    fn distance(&self, xb: DVec2) -> f64 {
        (self.line.x * xb.x + self.line.y * xb.y + self.line.z).abs() / self.norm
    }

    /// Whether `xb` lies within `tolerance_px` of the line, as a product (no division per test).
    #[inline]
    fn within(&self, xb: DVec2, tolerance_px: f64) -> bool {
        (self.line.x * xb.x + self.line.y * xb.y + self.line.z).abs() <= tolerance_px * self.norm
    }
}

/// Linear (inhomogeneous DLT) triangulation of undistorted pixels seen by the given cameras:
/// least squares on `u P3 - P1 = 0`, `v P3 - P2 = 0`, each view's rows scaled by the inverse of the
/// previous estimate's depth when one is given so that distant cameras are not over-weighted.
pub fn triangulate_linear(cameras: &[Camera], observations: &[(usize, DVec2)]) -> Option<DVec3> {
    linear_solve(cameras, observations.len(), |k| observations[k])
}

/// [`triangulate_linear`] of the `n` observations `view(0..n)`, each (camera, undistorted pixel):
/// the solvers read their views through this, so that no list of observations is copied.
#[inline(always)]
fn linear_solve(cameras: &[Camera], n: usize, view: impl Fn(usize) -> (usize, DVec2)) -> Option<DVec3> {
    let mut ata = Symmetric3::default();
    let mut atb = DVec3::ZERO;
    // One equation: `a x = b` with a = coord P3 - row, b = row[3] - coord P3[3].
    let mut add_row = |row: &[f64; 4], p3: DVec3, p34: f64, coord: f64| {
        let a = coord * p3 - DVec3::new(row[0], row[1], row[2]);
        let b = row[3] - coord * p34;
        // Normalise the row so each equation counts as one pixel-scale constraint.
        let norm = a.length_squared();
        if norm != 0.0 {
            let w = 1.0 / norm;
            ata.add_outer_scaled(a, w);
            atb += a * (b * w);
        }
    };
    for k in 0..n {
        let (c, uv) = view(k);
        let p = cameras[c].projection_rows();
        let p3 = DVec3::new(p[2][0], p[2][1], p[2][2]);
        add_row(&p[0], p3, p[2][3], uv.x);
        add_row(&p[1], p3, p[2][3], uv.y);
    }
    ata.solve(atb)
}

/// The six distinct entries of a symmetric 3x3 sum of outer products. Entry (i, j) accumulates
/// exactly what the full `outer(a, a)` would put at (i, j) and at (j, i) (a_i a_j = a_j a_i in
/// floating point too), at half the arithmetic.
#[derive(Debug, Clone, Copy, Default)]
struct Symmetric3 {
    xx: f64,
    xy: f64,
    xz: f64,
    yy: f64,
    yz: f64,
    zz: f64,
}

impl Symmetric3 {
    /// `+= (a a^T) * w`, each product rounded before the scaling as `outer(a, a) * w` does.
    #[inline]
    fn add_outer_scaled(&mut self, a: DVec3, w: f64) {
        self.xx += (a.x * a.x) * w;
        self.xy += (a.x * a.y) * w;
        self.xz += (a.x * a.z) * w;
        self.yy += (a.y * a.y) * w;
        self.yz += (a.y * a.z) * w;
        self.zz += (a.z * a.z) * w;
    }

    /// `+= a a^T + b b^T`, each entry summed as `outer(a, a) + outer(b, b)` does.
    #[inline]
    fn add_two_outers(&mut self, a: DVec3, b: DVec3) {
        self.xx += a.x * a.x + b.x * b.x;
        self.xy += a.x * a.y + b.x * b.y;
        self.xz += a.x * a.z + b.x * b.z;
        self.yy += a.y * a.y + b.y * b.y;
        self.yz += a.y * a.z + b.y * b.z;
        self.zz += a.z * a.z + b.z * b.z;
    }

    /// `x` with `self x = b`, None when the matrix is (nearly) singular or the solution not finite.
    /// The same arithmetic as glam's `determinant` and `inverse() * b` on the full matrix: its
    /// cofactors are symmetric too (each pair is the same two products), so six are computed
    /// instead of nine.
    #[inline]
    fn solve(self, b: DVec3) -> Option<DVec3> {
        let x = self.inverse()?.mul(b);
        x.is_finite().then_some(x)
    }

    /// The inverse (symmetric too), None when the matrix is (nearly) singular; [`Self::solve`]
    /// is `inverse().mul(b)`.
    #[inline]
    fn inverse(self) -> Option<Self> {
        let Self { xx, xy, xz, yy, yz, zz } = self;
        // glam: tmp0 = col1 x col2, tmp1 = col2 x col0, tmp2 = col0 x col1 (columns (xx, xy, xz),
        // (xy, yy, yz), (xz, yz, zz)); tmp1.x = tmp0.y, tmp2.x = tmp0.z, tmp2.y = tmp1.z.
        let c00 = yy * zz - yz * yz;
        let c01 = yz * xz - zz * xy;
        let c02 = xy * yz - xz * yy;
        let c11 = zz * xx - xz * xz;
        let c12 = xz * xy - xx * yz;
        let c22 = xx * yy - xy * xy;
        let det = xx * c00 + xy * c01 + xz * c02;
        let length = |a: f64, b: f64, c: f64| (a * a + b * b + c * c).sqrt();
        let scale = length(xx, xy, xz) * length(xy, yy, yz) * length(xz, yz, zz);
        if not_above(det.abs(), 1e-14 * scale) || !det.is_finite() {
            return None;
        }
        let inv_det = 1.0 / det;
        Some(Self { xx: c00 * inv_det, xy: c01 * inv_det, xz: c02 * inv_det, yy: c11 * inv_det, yz: c12 * inv_det, zz: c22 * inv_det })
    }

    /// `self b`.
    #[inline]
    fn mul(&self, b: DVec3) -> DVec3 {
        let row = |c0: f64, c1: f64, c2: f64| c0 * b.x + c1 * b.y + c2 * b.z;
        DVec3::new(row(self.xx, self.xy, self.xz), row(self.xy, self.yy, self.yz), row(self.xz, self.yz, self.zz))
    }
}

/// Gauss-Newton refinement of `x` minimising the squared reprojection error (px) over the views;
/// returns the refined point and the per-view residuals are left to [`residual_px`].
pub fn refine(cameras: &[Camera], observations: &[(usize, DVec2)], x: DVec3, iterations: usize) -> Option<DVec3> {
    // A micrometre: far below the noise; the linear start is usually within 0.1 mm.
    refine_until(cameras, observations, x, iterations, 1e-3)
}

/// The undistorted pixel (u, v) where projection rows `p` put `x`, and 1/w; None behind the
/// camera. One division per view instead of eight (to a rounding of the point's position).
#[inline]
fn project_rows(p: &[[f64; 4]; 3], x: DVec3) -> Option<(f64, f64, f64)> {
    let w = p[2][0] * x.x + p[2][1] * x.y + p[2][2] * x.z + p[2][3];
    if not_above(w, 0.0) {
        return None;
    }
    let inv_w = 1.0 / w;
    let u = (p[0][0] * x.x + p[0][1] * x.y + p[0][2] * x.z + p[0][3]) * inv_w;
    let v = (p[1][0] * x.x + p[1][1] * x.y + p[1][2] * x.z + p[1][3]) * inv_w;
    Some((u, v, inv_w))
}

/// d(u, v)/dx at a point [`project_rows`] put at (u, v) with 1/w.
#[inline]
fn projection_jacobian(p: &[[f64; 4]; 3], u: f64, v: f64, inv_w: f64) -> (DVec3, DVec3) {
    let p3 = DVec3::new(p[2][0], p[2][1], p[2][2]);
    ((DVec3::new(p[0][0], p[0][1], p[0][2]) - u * p3) * inv_w, (DVec3::new(p[1][0], p[1][1], p[1][2]) - v * p3) * inv_w)
}

/// [`refine`], stopping after a step shorter than `settled_mm`.
fn refine_until(cameras: &[Camera], observations: &[(usize, DVec2)], x: DVec3, iterations: usize, settled_mm: f64) -> Option<DVec3> {
    refine_views(cameras, observations.len(), |k| observations[k], x, iterations, settled_mm)
}

/// [`refine_until`] of the `n` observations `view(0..n)` (see [`linear_solve`]).
#[inline(always)]
fn refine_views(
    cameras: &[Camera],
    n: usize,
    view: impl Fn(usize) -> (usize, DVec2),
    mut x: DVec3,
    iterations: usize,
    settled_mm: f64,
) -> Option<DVec3> {
    for _ in 0..iterations {
        let mut jtj = Symmetric3::default();
        let mut jtr = DVec3::ZERO;
        for k in 0..n {
            let (c, uv) = view(k);
            let p = cameras[c].projection_rows();
            let (u, v, inv_w) = project_rows(p, x)?;
            let (ju, jv) = projection_jacobian(p, u, v, inv_w);
            let (ru, rv) = (u - uv.x, v - uv.y);
            jtj.add_two_outers(ju, jv);
            jtr += ju * ru + jv * rv;
        }
        let step = jtj.solve(jtr)?;
        x -= step;
        if step.length_squared() < settled_mm * settled_mm {
            break;
        }
    }
    Some(x)
}

/// Reprojection residual (px) of `x` in camera `c` against undistorted pixel `uv`; infinite when
/// the point is behind the camera.
#[inline]
pub fn residual_px(camera: &Camera, x: DVec3, uv: DVec2) -> f64 {
    camera.project_undistorted(x).map_or(f64::INFINITY, |p| (p - uv).length())
}

/// Triangulate from a view list, dropping the worst view while any residual exceeds
/// `max_residual_px`. Returns None when fewer than two consistent views remain.
pub fn solve_robust(cameras: &[Camera], undistorted: &Centroids, views: &mut ViewList, config: &TriangulationConfig) -> Option<Point3> {
    solve_robust_from(cameras, undistorted, views, config, None)
}

/// [`solve_robust`] refining from `start` (a prediction, or the solution of a similar view list)
/// instead of from the linear solution, when one is given; from the linear solution if that
/// fails. After a view is dropped the refinement continues from the point it had reached.
pub fn solve_robust_from(
    cameras: &[Camera],
    undistorted: &Centroids,
    views: &mut ViewList,
    config: &TriangulationConfig,
    mut start: Option<DVec3>,
) -> Option<Point3> {
    let max_r2 = config.max_residual_px * config.max_residual_px;
    let min_depth2 = config.min_depth_mm * config.min_depth_mm;
    loop {
        if views.len() < 2 {
            return None;
        }
        let n = views.len();
        let list = views.as_slice();
        let view = |k: usize| {
            let (c, i) = list[k];
            (c as usize, undistorted.point(i as usize))
        };
        let solved = match start {
            Some(x) => refine_measured(cameras, n, view, x, WARM_ITERATIONS, min_depth2),
            None => linear_solve(cameras, n, view).and_then(|x| refine_measured(cameras, n, view, x, REFINE_ITERATIONS, min_depth2)),
        };
        let Some((x, fit)) = solved else {
            if start.take().is_some() {
                continue; // from the linear solution instead
            }
            if n == 2 {
                return None;
            }
            // Degenerate with all views (should not happen with ≥ 3 distinct cameras): drop the last.
            views.remove(n - 1);
            continue;
        };
        if fit.too_close {
            return None;
        }
        if fit.worst_r2 <= max_r2 {
            return Some(Point3 { position: x, views: *views, rms_px: (fit.sum2 / n as f64).sqrt(), seed: None });
        }
        if n == 2 {
            return None;
        }
        views.remove(fit.worst);
        start = Some(x);
    }
}

/// How well a point fits its views: squared reprojection residuals (px²).
#[derive(Debug, Clone, Copy)]
struct Fit {
    /// The view with the largest residual, and that residual squared.
    worst: usize,
    worst_r2: f64,
    /// Sum of the squared residuals.
    sum2: f64,
    /// Whether the point is closer than the minimum depth to one of the cameras.
    too_close: bool,
}

/// Gauss-Newton refinement of `x` over the `n` views `view(0..n)`, at most `iterations` steps,
/// stopping after one shorter than [`SETTLED_STEP_MM`]; with the fit of the point. Each pass
/// measures the residuals where it starts as it builds the normal equations, so the fit returned
/// is that of the point one settled step (under 50 µm, a few hundredths of a pixel) before the
/// one returned, at no extra pass; when the iterations run out, one more pass measures it.
///
/// The second pass reuses the first one's Jacobian and inverted normal matrix (a chord step):
/// the first step moves the point by millimetres at metres from the cameras, which changes the
/// Jacobian by about a part in a thousand, so the step it gives differs from the Gauss-Newton one
/// by micrometres, while the pass costs a projection and a product per view instead of the whole
/// linearisation. Later passes, rarely needed, linearise afresh.
/// None when the point goes behind a camera or the equations are singular.
#[inline(always)]
fn refine_measured(
    cameras: &[Camera],
    n: usize,
    view: impl Fn(usize) -> (usize, DVec2),
    mut x: DVec3,
    iterations: usize,
    min_depth2: f64,
) -> Option<(DVec3, Fit)> {
    let mut measured = None;
    // Per view, the Jacobian rows of the last full pass; and its inverted normal matrix.
    let mut jacobian = [(DVec3::ZERO, DVec3::ZERO); MAX_VIEWS];
    let mut inverse: Option<Symmetric3> = None;
    for pass in 0..iterations {
        let mut fit = Fit { worst: 0, worst_r2: -1.0, sum2: 0.0, too_close: false };
        let mut measure = |k: usize, r2: f64| {
            fit.sum2 += r2;
            if r2 > fit.worst_r2 {
                fit.worst = k;
                fit.worst_r2 = r2;
            }
        };
        let mut jtr = DVec3::ZERO;
        let chord = if pass == 1 { inverse } else { None };
        let step = match chord {
            Some(inverse) => {
                // Chord pass: residuals only, against the kept Jacobian.
                for (k, &(ju, jv)) in jacobian[..n].iter().enumerate() {
                    let (c, uv) = view(k);
                    let (u, v, _) = project_rows(cameras[c].projection_rows(), x)?;
                    let (ru, rv) = (u - uv.x, v - uv.y);
                    jtr += ju * ru + jv * rv;
                    measure(k, ru * ru + rv * rv);
                }
                inverse.mul(jtr)
            }
            None => {
                let mut jtj = Symmetric3::default();
                for (k, jacobian) in jacobian[..n].iter_mut().enumerate() {
                    let (c, uv) = view(k);
                    let p = cameras[c].projection_rows();
                    let (u, v, inv_w) = project_rows(p, x)?;
                    let (ju, jv) = projection_jacobian(p, u, v, inv_w);
                    let (ru, rv) = (u - uv.x, v - uv.y);
                    jtj.add_two_outers(ju, jv);
                    jtr += ju * ru + jv * rv;
                    *jacobian = (ju, jv);
                    measure(k, ru * ru + rv * rv);
                }
                let inverted = jtj.inverse()?;
                inverse = Some(inverted);
                inverted.mul(jtr)
            }
        };
        if !step.is_finite() {
            return None;
        }
        if step.length_squared() < SETTLED_STEP_MM * SETTLED_STEP_MM {
            measured = Some((x - step, fit));
            break;
        }
        x -= step;
    }
    let (x, mut fit) = match measured {
        Some(done) => done,
        None => {
            let mut fit = Fit { worst: 0, worst_r2: -1.0, sum2: 0.0, too_close: false };
            for k in 0..n {
                let (c, uv) = view(k);
                let r2 = cameras[c].project_undistorted(x).map_or(f64::INFINITY, |p| (p - uv).length_squared());
                fit.sum2 += r2;
                if r2 > fit.worst_r2 {
                    fit.worst = k;
                    fit.worst_r2 = r2;
                }
            }
            (x, fit)
        }
    };
    for k in 0..n {
        fit.too_close |= (x - cameras[view(k).0].centre()).length_squared() < min_depth2;
    }
    Some((x, fit))
}

/// Add to `views` the nearest unclaimed centroid of every other camera that the point reprojects
/// onto within the support tolerance. When support is added the views come out in camera order,
/// so that the solution of a point depends on its set of views, not on the order they were found.
pub fn collect_support(cameras: &[Camera], index: &FrameIndex, position: DVec3, views: &mut ViewList, config: &TriangulationConfig) {
    collect_support_with(cameras, index, position, views, config, u64::MAX, |_, _| false);
}

/// [`collect_support`], skipping the cameras not in the `searchable` mask (bit c for camera c,
/// with up to 64 cameras: those known to hold no unclaimed centroid need not be projected into)
/// and those where `known_empty(camera, pixel)` says that no centroid lies within the support
/// tolerance of the point's reprojection `pixel` (a caller that has already searched a wider disc
/// there knows).
pub(crate) fn collect_support_with(
    cameras: &[Camera],
    index: &FrameIndex,
    position: DVec3,
    views: &mut ViewList,
    config: &TriangulationConfig,
    searchable: u64,
    known_empty: impl Fn(usize, DVec2) -> bool,
) {
    let mut added = false;
    let mut try_camera = |c: usize, views: &mut ViewList| {
        let Some(p) = cameras[c].project_undistorted(position) else { return };
        if known_empty(c, p) {
            return;
        }
        if let Some((i, _)) = index.nearest_free(c, p, config.support_tolerance_px) {
            added |= views.push(c, i);
        }
    };
    if cameras.len() <= 64 {
        // Visit the cameras without a view through the bits of a mask: a test per camera would
        // be mispredicted for every marker occluded in a different set of views.
        let mut missing = if cameras.len() == 64 { u64::MAX } else { (1u64 << cameras.len()) - 1 } & searchable;
        for &(c, _) in views.as_slice() {
            missing &= !(1u64 << (c & 63));
        }
        while missing != 0 {
            let c = missing.trailing_zeros() as usize;
            missing &= missing - 1;
            try_camera(c, views);
        }
    } else {
        for c in 0..cameras.len() {
            // (Views added here are of earlier cameras, so the list still answers for camera c.)
            if !views.has_camera(c) {
                try_camera(c, views);
            }
        }
    }
    if added {
        views.sort_by_camera();
    }
}

/// Precomputed per-take matching data: every camera pair's fundamental matrix.
pub struct StereoRig {
    pub fundamentals: Vec<Vec<DMat3>>,
}

impl StereoRig {
    pub fn new(cameras: &[Camera]) -> Self {
        Self { fundamentals: pair_fundamentals(cameras) }
    }
}

/// Ordering key of a hypothesis, best first: more views, then lower RMS residual, then (only to
/// be deterministic, never by input order) the position.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Rank {
    /// Views and RMS residual packed so that one integer comparison nearly always decides: views
    /// in the top bits, then the residual's bits (a non-negative float orders like its bits)
    /// complemented, less its four lowest bits. Equal keys fall back to the full comparison.
    coarse: u64,
    views: usize,
    rms_px: f64,
    x: f64,
    y: f64,
    index: usize,
}

impl Rank {
    fn of(point: &Point3, index: usize) -> Self {
        let views = point.views.len();
        // total_cmp orders a non-negative rms (it is a root of a sum of squares) by its bits.
        let rms_bits = point.rms_px.to_bits() & (u64::MAX >> 1);
        let coarse = (views as u64) << 59 | ((u64::MAX >> 1) - rms_bits) >> 4;
        Self { coarse, views, rms_px: point.rms_px, x: point.position.x, y: point.position.y, index }
    }
}
impl Eq for Rank {}
impl PartialOrd for Rank {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Rank {
    fn cmp(&self, other: &Self) -> Ordering {
        self.coarse.cmp(&other.coarse).then_with(|| self.exact_cmp(other))
    }
}

impl Rank {
    fn exact_cmp(&self, other: &Self) -> Ordering {
        self.views
            .cmp(&other.views)
            .then(other.rms_px.total_cmp(&self.rms_px))
            .then(self.x.total_cmp(&other.x))
            .then(self.y.total_cmp(&other.y))
            .then(other.index.cmp(&self.index))
    }
}

/// Reconstruct every 3-D point the unclaimed centroids of the indexed frame support (§3.1.1
/// pairwise stereo matching). Accepted points claim their centroids in `index`. Returns the
/// trinocular points first (best first), then the binocular ones.
pub fn reconstruct_free(
    cameras: &[Camera],
    rig: &StereoRig,
    undistorted: &Centroids,
    index: &mut FrameIndex,
    config: &TriangulationConfig,
) -> Vec<Point3> {
    let mut hypotheses = std::mem::take(&mut index.scratch.hypotheses);
    let mut solved = std::mem::take(&mut index.scratch.solved);
    let (mut free, mut free_start) = (std::mem::take(&mut index.scratch.free), std::mem::take(&mut index.scratch.free_start));
    hypotheses.clear();
    solved.clear();
    free.clear();
    free_start.clear();
    let n_cam = cameras.len();
    let index_view: &FrameIndex = index;
    // Only unclaimed centroids take part, and nothing is claimed before the end: list them once
    // per camera, in index order (the order the loops below would meet them in anyway).
    free_start.push(0);
    for c in 0..n_cam {
        free.extend(index_view.camera_entries(c).iter().filter(|e| !index_view.is_claimed(e.index as usize)));
        free_start.push(free.len());
    }
    let free_of = |c: usize| &free[free_start[c]..free_start[c + 1]];
    // Cameras left without unclaimed centroids cannot support anything.
    let searchable = (0..n_cam.min(64)).filter(|&c| !free_of(c).is_empty()).fold(0u64, |mask, c| mask | 1 << c);
    for a in 0..n_cam {
        for ea in free_of(a) {
            let (ia, xa) = (ea.index as usize, ea.pixel());
            for b in a + 1..n_cam {
                // The line is the same for every partner in b: compute it once.
                let line = EpipolarLine::new(&rig.fundamentals[a][b], xa);
                for eb in free_of(b) {
                    let (ib, xb) = (eb.index as usize, eb.pixel());
                    if !line.within(xb, config.epipolar_tolerance_px) {
                        continue;
                    }
                    // The linear solution is close enough to look for support; the full solve
                    // comes once all views are known.
                    let Some(pair) = triangulate_linear(cameras, &[(a, xa), (b, xb)]) else { continue };
                    if residual_px(&cameras[a], pair, xa) > config.max_residual_px
                        || residual_px(&cameras[b], pair, xb) > config.max_residual_px
                    {
                        continue;
                    }
                    let mut views = ViewList::default();
                    views.push(a, ia);
                    views.push(b, ib);
                    collect_support_with(cameras, index_view, pair, &mut views, config, searchable, |_, _| false);
                    // A marker seen in k views is proposed by up to k(k-1)/2 pairs, which nearly
                    // always gather the same views; their solutions would be identical (views are
                    // in camera order), so each set of views is solved once.
                    if !solved.insert(views) {
                        continue;
                    }
                    // Refined from the pair's point (a linear solution of its own) rather than
                    // from another linear solution over all the views.
                    if let Some(point) = solve_robust_from(cameras, undistorted, &mut views, config, Some(pair)) {
                        hypotheses.push(point);
                    }
                }
            }
        }
    }
    let accepted = accept_best_first(cameras, undistorted, index, &mut hypotheses, config);
    index.scratch.hypotheses = hypotheses;
    index.scratch.solved = solved;
    index.scratch.free = free;
    index.scratch.free_start = free_start;
    accepted
}

/// `order` = `(coarse key, index)` of the ranks, best first: a counting sort by number of views (the key's
/// top bits), then an insertion sort of each group (a handful of points each, where sorting all
/// at once would shift each point past most of the others).
fn best_first_order(ranks: &[Rank], order: &mut Vec<(u64, u32)>) {
    let mut start = [0u32; MAX_VIEWS + 2];
    for r in ranks {
        start[MAX_VIEWS - r.views.min(MAX_VIEWS) + 1] += 1;
    }
    for g in 0..=MAX_VIEWS {
        start[g + 1] += start[g];
    }
    order.clear();
    order.resize(ranks.len(), (0, 0));
    let mut at = start;
    for r in ranks {
        let g = MAX_VIEWS - r.views.min(MAX_VIEWS);
        order[at[g] as usize] = (r.coarse, r.index as u32);
        at[g] += 1;
    }
    for g in 0..=MAX_VIEWS {
        let group = &mut order[start[g] as usize..start[g + 1] as usize];
        sort_small_by(group, |a, b| a.0 > b.0 || (a.0 == b.0 && ranks[a.1 as usize] > ranks[b.1 as usize]));
    }
}

/// Accept competing hypotheses best first (more views, then lower residual): each accepted point
/// claims its centroids; one that lost a centroid to a better point is re-solved with the rest and
/// competes again. Trinocular points come out before binocular ones. `candidates` is left empty
/// (its allocation is the caller's to reuse).
pub fn accept_best_first(
    cameras: &[Camera],
    undistorted: &Centroids,
    index: &mut FrameIndex,
    candidates: &mut Vec<Point3>,
    config: &TriangulationConfig,
) -> Vec<Point3> {
    // The queue holds small keys; the points stay in place. Ranks are distinct (the index breaks
    // ties), so one sort plus a heap for the few re-queued points pops exactly the sequence a
    // single heap of everything would, at a fraction of the comparisons. The sort moves
    // (coarse key, index) pairs and looks at the full rank only when the coarse keys tie.
    let points = candidates;
    let (mut ranks, mut order) = (std::mem::take(&mut index.scratch.ranks), std::mem::take(&mut index.scratch.order));
    ranks.clear();
    ranks.extend(points.iter().enumerate().map(|(i, p)| Rank::of(p, i)));
    best_first_order(&ranks, &mut order);
    let mut queue = order.iter().map(|&(_, i)| ranks[i as usize]).peekable();
    let mut requeued: BinaryHeap<Rank> = BinaryHeap::new();
    let mut accepted = Vec::with_capacity(points.len());
    loop {
        let rank = match (queue.peek(), requeued.peek()) {
            (Some(q), Some(r)) if r > q => requeued.pop(),
            (Some(_), _) => queue.next(),
            (None, _) => requeued.pop(),
        };
        let Some(rank) = rank else { break };
        let point = &points[rank.index];
        if point.views.as_slice().iter().all(|&(_, i)| !index.is_claimed(i as usize)) {
            index.claim_views(&point.views);
            accepted.push(*point);
            continue;
        }
        let mut point = *point;
        point.views.retain(|_, i| !index.is_claimed(i));
        if point.views.len() >= 2 {
            // Lost a centroid to a better point: re-solve with what is left and compete again.
            let seed = point.seed;
            if let Some(mut resolved) = solve_robust_from(cameras, undistorted, &mut point.views, config, Some(point.position)) {
                resolved.seed = seed;
                points[rank.index] = resolved;
                requeued.push(Rank::of(&resolved, rank.index));
            }
        }
    }
    points.clear();
    drop(queue);
    index.scratch.ranks = ranks;
    index.scratch.order = order;
    accepted
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::camera::epipolar_distance;
    use crate::geometry::camera::tests::random_camera;
    use crate::geometry::camera::Camera;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    fn ring(n: usize, distortion: [f64; 5]) -> Vec<Camera> {
        (0..n)
            .map(|i| {
                let a = i as f64 / n as f64 * std::f64::consts::TAU;
                let centre = DVec3::new(4000.0 * a.cos(), 4000.0 * a.sin(), 2500.0);
                Camera::look_at(&format!("c{i}"), centre, DVec3::new(0.0, 0.0, 1000.0), 1600.0, distortion)
            })
            .collect()
    }

    /// Centroids of `points` seen by every camera (distorted pixels), one frame.
    fn observe(cameras: &[Camera], points: &[DVec3], noise_px: f64, rng: &mut ChaCha8Rng) -> Centroids {
        let noise = Normal::new(0.0, noise_px.max(1e-12)).unwrap();
        let mut c = Centroids::with_capacity(cameras.len(), points.len() * cameras.len());
        for cam in cameras {
            let pts: Vec<DVec2> =
                points.iter().filter_map(|p| cam.project(*p)).map(|p| p + DVec2::new(noise.sample(rng), noise.sample(rng))).collect();
            c.push_cell(pts);
        }
        c
    }

    #[test]
    fn exact_recovery_from_random_cameras() {
        let mut rng = ChaCha8Rng::seed_from_u64(10);
        for _ in 0..200 {
            let cams: Vec<Camera> = (0..4).map(|_| random_camera(&mut rng, [0.0; 5])).collect();
            let x = DVec3::new(rng.random_range(-500.0..500.0), rng.random_range(-500.0..500.0), rng.random_range(500.0..1500.0));
            let obs: Vec<(usize, DVec2)> = (0..4).map(|c| (c, cams[c].project_undistorted(x).unwrap())).collect();
            let lin = triangulate_linear(&cams, &obs).unwrap();
            assert!((lin - x).length() < 1e-6, "linear off by {}", (lin - x).length());
            let refined = refine(&cams, &obs, lin + DVec3::splat(5.0), 10).unwrap();
            assert!((refined - x).length() < 1e-6);
        }
    }

    #[test]
    fn parallel_rays_are_degenerate() {
        // Two cameras at the same centre looking the same way: rays through one point coincide.
        let a = Camera::look_at("a", DVec3::new(0.0, -4000.0, 1000.0), DVec3::new(0.0, 0.0, 1000.0), 1500.0, [0.0; 5]);
        let cams = vec![a.clone(), a];
        let x = DVec3::new(10.0, 0.0, 1000.0);
        let uv = cams[0].project_undistorted(x).unwrap();
        assert!(triangulate_linear(&cams, &[(0, uv), (1, uv)]).is_none());
    }

    #[test]
    fn reconstructs_every_marker_of_a_noisy_frame_and_shares_no_centroid() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for distortion in [[0.0; 5], [-0.25, 0.08, 0.001, -0.001, -0.01]] {
            let cams = ring(8, distortion);
            let points: Vec<DVec3> = (0..41)
                .map(|_| DVec3::new(rng.random_range(-400.0..400.0), rng.random_range(-300.0..300.0), rng.random_range(100.0..1800.0)))
                .collect();
            let raw = observe(&cams, &points, 0.25, &mut rng);
            let und = undistort_all(&cams, &raw);
            let rig = StereoRig::new(&cams);
            let mut index = FrameIndex::default();
            index.build(&cams, &und, 0);
            let found = reconstruct_free(&cams, &rig, &und, &mut index, &TriangulationConfig::default());
            let trinocular: Vec<&Point3> = found.iter().filter(|p| p.is_trinocular()).collect();
            // Every true point found once, within 1 mm.
            let mut errors = Vec::new();
            for p in &points {
                let nearest = trinocular.iter().map(|q| (q.position - *p).length()).fold(f64::INFINITY, f64::min);
                errors.push(nearest);
            }
            let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
            assert!(errors.iter().all(|&e| e < 2.0), "max error {:?}", errors.iter().cloned().fold(0.0, f64::max));
            assert!(rms < 0.8, "rms {rms}"); // 0.25 px at 4 m with f = 1600 px is 0.6 mm per view
            assert_eq!(trinocular.len(), 41, "spurious trinocular points");
            let mut used = std::collections::HashSet::new();
            for p in &found {
                for &(_, i) in p.views.as_slice() {
                    assert!(used.insert(i), "centroid {i} supports two points");
                }
            }
        }
    }

    #[test]
    fn coincident_centroids_support_one_point_only() {
        // Two markers that project onto the same pixel in one camera (a merged blob there).
        let cams = ring(4, [0.0; 5]);
        let rig = StereoRig::new(&cams);
        let c0 = cams[0].centre();
        let a = DVec3::new(0.0, 0.0, 1000.0);
        let b = a + (a - c0).normalize() * 60.0; // behind a on camera 0's line of sight
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let raw = observe(&cams, &[a, b], 0.0, &mut rng);
        let mut merged = Centroids::with_capacity(4, 8);
        for c in 0..4 {
            let mut pts: Vec<DVec2> = raw.points(0, c).collect();
            if c == 0 {
                pts.truncate(1);
            }
            merged.push_cell(pts);
        }
        let mut index = FrameIndex::default();
        index.build(&cams, &merged, 0);
        let found = reconstruct_free(&cams, &rig, &merged, &mut index, &TriangulationConfig::default());
        let mut uses_cam0 = 0;
        for p in &found {
            uses_cam0 += p.views.as_slice().iter().filter(|(c, _)| *c == 0).count();
            let near = (p.position - a).length().min((p.position - b).length());
            assert!(near < 1e-3, "point {} is neither marker", p.position);
        }
        assert_eq!(uses_cam0, 1);
        assert_eq!(found.iter().filter(|p| p.is_trinocular()).count(), 2);
    }

    #[test]
    fn point_behind_a_camera_is_not_supported_by_it() {
        let cams = ring(3, [0.0; 5]);
        let x = cams[0].centre() + (cams[0].centre() - DVec3::new(0.0, 0.0, 1000.0)).normalize() * 500.0;
        assert!(residual_px(&cams[0], x, DVec2::new(1024.0, 1024.0)).is_infinite());
    }

    /// Every query of the index gives exactly what a scan of all the camera's centroids gives:
    /// clustered and spread cells, a single centroid, an empty camera, a NaN, radii at the edge.
    #[test]
    fn index_queries_equal_a_brute_force_scan() {
        let mut rng = ChaCha8Rng::seed_from_u64(13);
        let cams = ring(4, [0.0; 5]);
        for round in 0..200 {
            let mut c = Centroids::with_capacity(4, 200);
            for camera in 0..4 {
                let n = match camera {
                    0 => 0,
                    1 => 1,
                    _ => rng.random_range(2..70),
                };
                // Round 0 puts every centroid of a camera at one x (zero width).
                let spread = if round == 0 {
                    0.0
                } else if camera == 2 {
                    40.0
                } else {
                    2000.0
                };
                let mut pts: Vec<DVec2> =
                    (0..n).map(|_| DVec2::new(900.0 + rng.random_range(0.0..=spread), rng.random_range(0.0..2048.0))).collect();
                if camera == 3 && round % 3 == 0 {
                    pts.push(DVec2::new(f64::NAN, 5.0));
                }
                c.push_cell(pts);
            }
            let mut index = FrameIndex::default();
            index.build(&cams, &c, 0);
            for i in c.frame_range(0) {
                if rng.random_bool(0.3) {
                    index.claim(i);
                }
            }
            for _ in 0..50 {
                let camera = rng.random_range(0..4);
                let cell = c.cell(0, camera);
                let p = if !cell.is_empty() && rng.random_bool(0.5) {
                    // Exactly a centroid, or a radius away from one along x.
                    let q = c.point(rng.random_range(cell.clone()));
                    if rng.random_bool(0.5) {
                        q
                    } else {
                        q + DVec2::new(7.5, 0.0)
                    }
                } else {
                    DVec2::new(rng.random_range(800.0..3000.0), rng.random_range(0.0..2048.0))
                };
                let radius = if rng.random_bool(0.2) { 7.5 } else { rng.random_range(0.5..60.0) };
                let mut seen: Vec<(usize, f64)> = Vec::new();
                index.for_each_near(camera, p, radius, |i, d| seen.push((i, d)));
                let mut brute: Vec<(usize, f64)> = cell
                    .clone()
                    .filter_map(|i| {
                        let (dx, dy) = (c.xs()[i] - p.x, c.ys()[i] - p.y);
                        let d2 = dx * dx + dy * dy;
                        (d2 <= radius * radius).then(|| (i, d2.sqrt()))
                    })
                    .collect();
                let mut sorted = seen.clone();
                sorted.sort_by_key(|&(i, _)| i);
                brute.sort_by_key(|&(i, _)| i);
                assert_eq!(sorted, brute);
                // The selections (by squared distance), against the visiting order of `for_each_near`.
                let mut two = [(usize::MAX, f64::INFINITY, f64::INFINITY); 2];
                let mut free: Option<(usize, f64, f64)> = None;
                let mut nearest = radius;
                for &(i, d) in &seen {
                    let d2 = (c.xs()[i] - p.x).powi(2) + (c.ys()[i] - p.y).powi(2);
                    if d2 < two[0].2 {
                        two = [(i, d, d2), two[0]];
                    } else if d2 < two[1].2 {
                        two[1] = (i, d, d2);
                    }
                    if !index.is_claimed(i) && free.is_none_or(|(_, _, bd2)| d2 < bd2) {
                        free = Some((i, d, d2));
                    }
                    nearest = nearest.min(d);
                }
                let (two, free) = (two.map(|(i, d, _)| (i, d)), free.map(|(i, d, _)| (i, d)));
                assert_eq!(index.nearest_two(camera, p, radius), two);
                assert_eq!(index.nearest_free(camera, p, radius), free);
                assert_eq!(index.nearest_distance(camera, p, radius), nearest);
            }
            let listed: usize = (0..4).map(|camera| index.camera_centroids(camera).len()).sum();
            assert_eq!(listed, c.len());
        }
    }

    #[test]
    fn epipolar_line_gives_the_same_distance_as_the_camera_module() {
        let mut rng = ChaCha8Rng::seed_from_u64(14);
        let cams = ring(5, [0.0; 5]);
        let rig = StereoRig::new(&cams);
        for _ in 0..2000 {
            let (a, b) = (rng.random_range(0..5), rng.random_range(0..5));
            if a == b {
                continue;
            }
            let xa = DVec2::new(rng.random_range(0.0..2048.0), rng.random_range(0.0..2048.0));
            let xb = DVec2::new(rng.random_range(0.0..2048.0), rng.random_range(0.0..2048.0));
            let f = &rig.fundamentals[a][b];
            let line = EpipolarLine::new(f, xa);
            assert_eq!(line.distance(xb).to_bits(), epipolar_distance(f, xa, xb).to_bits());
            // The test by product agrees with the quotient (away from rounding at the boundary).
            let tolerance = rng.random_range(0.0..2.0 * line.distance(xb));
            assert_eq!(line.within(xb, tolerance), line.distance(xb) <= tolerance);
        }
    }

    #[test]
    fn small_sort_is_stable_and_agrees_with_the_standard_sort() {
        let mut rng = ChaCha8Rng::seed_from_u64(15);
        for n in [0, 1, 2, 5, 40, 64, 65, 200] {
            let v: Vec<(u8, usize)> = (0..n).map(|i| (rng.random_range(0..6), i)).collect();
            let (mut ours, mut std) = (v.clone(), v);
            sort_small_by(&mut ours, |a, b| a.0 < b.0);
            std.sort_by_key(|e| e.0);
            assert_eq!(ours, std, "n = {n}");
        }
    }

    #[test]
    fn coarse_rank_key_orders_like_the_full_comparison() {
        let mut rng = ChaCha8Rng::seed_from_u64(16);
        let rms_choices = [0.0, 1e-300, 0.25, 0.25 + 1e-15, 0.5, 1.999, 2.0];
        let ranks: Vec<Rank> = (0..300)
            .map(|index| {
                let mut views = ViewList::default();
                for c in 0..rng.random_range(2..=MAX_VIEWS) {
                    views.push(c, c);
                }
                let rms_px =
                    if rng.random_bool(0.5) { rms_choices[rng.random_range(0..rms_choices.len())] } else { rng.random_range(0.0..2.0) };
                let position = DVec3::new(rng.random_range(-2.0..2.0_f64).round(), rng.random_range(-2.0..2.0), 0.0);
                Rank::of(&Point3 { position, views, rms_px, seed: None }, index)
            })
            .collect();
        for a in &ranks {
            for b in &ranks {
                assert_eq!(a.cmp(b), a.exact_cmp(b), "{a:?} {b:?}");
            }
        }
    }

    #[test]
    fn view_lists_compare_and_hash_by_their_views_only() {
        use std::hash::BuildHasher;
        let mut a = ViewList::default();
        a.push(0, 10);
        a.push(1, 11);
        a.push(2, 12);
        a.remove(2); // leaves the old third view behind the length
        let mut b = ViewList::default();
        b.push(0, 10);
        b.push(1, 11);
        assert_eq!(a, b);
        let hash = |v: &ViewList| SmallKeyBuild::default().hash_one(v);
        assert_eq!(hash(&a), hash(&b));
        b.push(3, 9);
        b.push(2, 12);
        b.sort_by_camera();
        assert_eq!(b.as_slice(), &[(0, 10), (1, 11), (2, 12), (3, 9)]);
        assert_ne!(a, b);
    }

    #[test]
    fn undistort_frames_borrows_without_distortion_and_maps_only_the_range() {
        let mut rng = ChaCha8Rng::seed_from_u64(17);
        let points: Vec<DVec3> = (0..5).map(|_| DVec3::new(rng.random_range(-300.0..300.0), 0.0, 1000.0)).collect();
        let plain = ring(3, [0.0; 5]);
        let mut c = observe(&plain, &points, 0.0, &mut rng);
        for _ in 0..2 {
            let more = observe(&plain, &points, 0.3, &mut rng);
            for camera in 0..3 {
                c.push_cell(more.points(0, camera));
            }
        }
        assert!(matches!(undistort_frames(&plain, &c, 0..3), Cow::Borrowed(_)));
        let lens = ring(3, [-0.25, 0.08, 0.001, -0.001, -0.01]);
        let some = undistort_frames(&lens, &c, 1..2);
        let all = undistort_all(&lens, &c);
        assert_eq!(some.frame_count(), 3);
        assert_eq!(some.points(0, 1).count(), 0);
        for camera in 0..3 {
            assert_eq!(some.points(1, camera).collect::<Vec<_>>(), all.points(1, camera).collect::<Vec<_>>());
        }
    }
}
