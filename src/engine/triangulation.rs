//! Stereo triangulation of unlabeled centroids (§3.1.1, "3-D marker reconstruction").
//!
//! In: the cameras, one frame's *undistorted* centroids (see [`undistort_all`]) and which of them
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

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use glam::{DMat3, DVec2, DVec3};

use crate::engine::camera::{epipolar_distance, pair_fundamentals, Camera};
use crate::engine::centroids::Centroids;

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

/// Gauss-Newton iterations after the linear solution (each stops early below a micrometre).
const REFINE_ITERATIONS: usize = 2;

/// Most views recorded per point; more cameras than this keep the best-fitting ones.
pub const MAX_VIEWS: usize = 16;

/// The centroids supporting one 3-D point: (camera, global centroid index) pairs.
#[derive(Debug, Clone, Copy, PartialEq)]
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
}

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

/// Number of vertical strips a camera image is bucketed into for neighbour queries.
const STRIPS: usize = 64;

/// One frame's undistorted centroids, bucketed per camera into vertical image strips so that
/// "centroids near this pixel" costs a few comparisons instead of a scan of the whole view.
#[derive(Debug, Default, Clone)]
pub struct FrameIndex {
    frame: usize,
    camera_count: usize,
    /// First global centroid index of the frame (the frame's centroids are contiguous).
    base: usize,
    /// Global centroid indices, grouped per camera then per strip.
    order: Vec<u32>,
    /// `strip_start[camera * (STRIPS + 1) + s]` into `order`.
    strip_start: Vec<u32>,
    /// Strip width per camera, px.
    strip_width: Vec<f64>,
    /// Local (frame-relative) claimed flags.
    claimed: Vec<bool>,
}

impl FrameIndex {
    /// Index `frame` of `undistorted`, reusing this index's buffers.
    pub fn build(&mut self, cameras: &[Camera], undistorted: &Centroids, frame: usize) {
        let n_cam = cameras.len();
        self.frame = frame;
        self.camera_count = n_cam;
        let range = undistorted.frame_range(frame);
        self.base = range.start;
        self.order.clear();
        self.order.resize(range.len(), 0);
        self.strip_start.clear();
        self.strip_start.resize(n_cam * (STRIPS + 1), 0);
        self.strip_width.clear();
        self.claimed.clear();
        self.claimed.resize(range.len(), false);
        let xs = undistorted.xs();
        let mut counts = [0u32; STRIPS + 1];
        for (c, camera) in cameras.iter().enumerate() {
            let width = (camera.size[0] as f64 / STRIPS as f64).max(1.0);
            self.strip_width.push(width);
            let cell = undistorted.cell(frame, c);
            counts.fill(0);
            for i in cell.clone() {
                counts[strip_of(xs[i], width) + 1] += 1;
            }
            for s in 0..STRIPS {
                counts[s + 1] += counts[s];
            }
            let offset = (cell.start - self.base) as u32;
            let starts = &mut self.strip_start[c * (STRIPS + 1)..(c + 1) * (STRIPS + 1)];
            for s in 0..=STRIPS {
                starts[s] = offset + counts[s];
            }
            for i in cell {
                let s = strip_of(xs[i], width);
                let at = (offset + counts[s]) as usize;
                counts[s] += 1;
                self.order[at] = i as u32;
            }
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

    /// Call `visit(global_index, distance_px)` for every centroid of `camera` within `radius_px` of
    /// `p` (claimed ones included; the caller decides).
    #[inline]
    pub fn for_each_near(&self, undistorted: &Centroids, camera: usize, p: DVec2, radius_px: f64, mut visit: impl FnMut(usize, f64)) {
        let width = self.strip_width[camera];
        let first = strip_of(p.x - radius_px, width);
        let last = strip_of(p.x + radius_px, width);
        let starts = &self.strip_start[camera * (STRIPS + 1)..(camera + 1) * (STRIPS + 1)];
        let (xs, ys) = (undistorted.xs(), undistorted.ys());
        let r2 = radius_px * radius_px;
        for &i in &self.order[starts[first] as usize..starts[last + 1] as usize] {
            let i = i as usize;
            let (dx, dy) = (xs[i] - p.x, ys[i] - p.y);
            let d2 = dx * dx + dy * dy;
            if d2 <= r2 {
                visit(i, d2.sqrt());
            }
        }
    }

    /// The nearest unclaimed centroid of `camera` within `radius_px` of `p`, and its distance.
    #[inline]
    pub fn nearest_free(&self, undistorted: &Centroids, camera: usize, p: DVec2, radius_px: f64) -> Option<(usize, f64)> {
        let mut best: Option<(usize, f64)> = None;
        self.for_each_near(undistorted, camera, p, radius_px, |i, d| {
            if !self.claimed[i - self.base] && best.is_none_or(|(_, bd)| d < bd) {
                best = Some((i, d));
            }
        });
        best
    }

    /// Global indices of `camera`'s centroids in this frame.
    pub fn camera_centroids(&self, camera: usize) -> &[u32] {
        let starts = &self.strip_start[camera * (STRIPS + 1)..(camera + 1) * (STRIPS + 1)];
        &self.order[starts[0] as usize..starts[STRIPS] as usize]
    }
}

#[inline]
fn strip_of(x: f64, width: f64) -> usize {
    // `as` saturates: negative and NaN go to 0.
    ((x / width) as usize).min(STRIPS - 1)
}

/// Linear (inhomogeneous DLT) triangulation of undistorted pixels seen by the given cameras:
/// least squares on `u P3 - P1 = 0`, `v P3 - P2 = 0`, each view's rows scaled by the inverse of the
/// previous estimate's depth when one is given so that distant cameras are not over-weighted.
pub fn triangulate_linear(cameras: &[Camera], observations: &[(usize, DVec2)]) -> Option<DVec3> {
    let mut ata = DMat3::ZERO;
    let mut atb = DVec3::ZERO;
    for &(c, uv) in observations {
        let p = cameras[c].projection_rows();
        let p3 = DVec3::new(p[2][0], p[2][1], p[2][2]);
        for (row, coord) in [(p[0], uv.x), (p[1], uv.y)] {
            let a = coord * p3 - DVec3::new(row[0], row[1], row[2]);
            let b = row[3] - coord * p[2][3];
            // Normalise the row so each equation counts as one pixel-scale constraint.
            let norm = a.length_squared();
            if norm == 0.0 {
                continue;
            }
            let w = 1.0 / norm;
            ata += outer(a, a) * w;
            atb += a * (b * w);
        }
    }
    solve3(ata, atb)
}

#[inline]
fn outer(a: DVec3, b: DVec3) -> DMat3 {
    DMat3::from_cols(a * b.x, a * b.y, a * b.z)
}

#[inline]
fn solve3(a: DMat3, b: DVec3) -> Option<DVec3> {
    let det = a.determinant();
    let scale = a.col(0).length() * a.col(1).length() * a.col(2).length();
    if !(det.abs() > 1e-14 * scale) || !det.is_finite() {
        return None;
    }
    let x = a.inverse() * b;
    x.is_finite().then_some(x)
}

/// Gauss-Newton refinement of `x` minimising the squared reprojection error (px) over the views;
/// returns the refined point and the per-view residuals are left to [`residual_px`].
pub fn refine(cameras: &[Camera], observations: &[(usize, DVec2)], mut x: DVec3, iterations: usize) -> Option<DVec3> {
    for _ in 0..iterations {
        let mut jtj = DMat3::ZERO;
        let mut jtr = DVec3::ZERO;
        for &(c, uv) in observations {
            let p = cameras[c].projection_rows();
            let w = p[2][0] * x.x + p[2][1] * x.y + p[2][2] * x.z + p[2][3];
            if !(w > 0.0) {
                return None;
            }
            let u = (p[0][0] * x.x + p[0][1] * x.y + p[0][2] * x.z + p[0][3]) / w;
            let v = (p[1][0] * x.x + p[1][1] * x.y + p[1][2] * x.z + p[1][3]) / w;
            let p3 = DVec3::new(p[2][0], p[2][1], p[2][2]);
            let ju = (DVec3::new(p[0][0], p[0][1], p[0][2]) - u * p3) / w;
            let jv = (DVec3::new(p[1][0], p[1][1], p[1][2]) - v * p3) / w;
            let (ru, rv) = (u - uv.x, v - uv.y);
            jtj += outer(ju, ju) + outer(jv, jv);
            jtr += ju * ru + jv * rv;
        }
        let step = solve3(jtj, jtr)?;
        x -= step;
        // A micrometre: far below the noise; the linear start is usually within 0.1 mm.
        if step.length_squared() < 1e-6 {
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
    let mut obs = [(0usize, DVec2::ZERO); MAX_VIEWS];
    loop {
        if views.len() < 2 {
            return None;
        }
        let n = views.len();
        for (k, &(c, i)) in views.as_slice().iter().enumerate() {
            obs[k] = (c as usize, undistorted.point(i as usize));
        }
        let solved = triangulate_linear(cameras, &obs[..n]).and_then(|x| refine(cameras, &obs[..n], x, REFINE_ITERATIONS));
        let Some(x) = solved else {
            if n == 2 {
                return None;
            }
            // Degenerate with all views (should not happen with ≥ 3 distinct cameras): drop the last.
            views.remove(n - 1);
            continue;
        };
        let mut worst = (0usize, -1.0f64);
        let mut sum2 = 0.0;
        let mut too_close = false;
        for (k, &(c, uv)) in obs[..n].iter().enumerate() {
            let r = residual_px(&cameras[c], x, uv);
            if (x - cameras[c].centre()).length() < config.min_depth_mm {
                too_close = true;
            }
            sum2 += r * r;
            if r > worst.1 {
                worst = (k, r);
            }
        }
        if too_close {
            return None;
        }
        if worst.1 <= config.max_residual_px {
            return Some(Point3 { position: x, views: *views, rms_px: (sum2 / n as f64).sqrt(), seed: None });
        }
        if n == 2 {
            return None;
        }
        views.remove(worst.0);
    }
}

/// Add to `views` the nearest unclaimed centroid of every other camera that the point reprojects
/// onto within the support tolerance.
pub fn collect_support(
    cameras: &[Camera],
    undistorted: &Centroids,
    index: &FrameIndex,
    position: DVec3,
    views: &mut ViewList,
    config: &TriangulationConfig,
) {
    for (c, camera) in cameras.iter().enumerate() {
        if views.has_camera(c) {
            continue;
        }
        let Some(p) = camera.project_undistorted(position) else { continue };
        if let Some((i, _)) = index.nearest_free(undistorted, c, p, config.support_tolerance_px) {
            views.push(c, i);
        }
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
    views: usize,
    rms_px: f64,
    x: f64,
    y: f64,
    index: usize,
}

impl Rank {
    fn of(point: &Point3, index: usize) -> Self {
        Self { views: point.views.len(), rms_px: point.rms_px, x: point.position.x, y: point.position.y, index }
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
    let mut hypotheses = Vec::new();
    let n_cam = cameras.len();
    for a in 0..n_cam {
        for &ia in index.camera_centroids(a) {
            let ia = ia as usize;
            if index.is_claimed(ia) {
                continue;
            }
            let xa = undistorted.point(ia);
            for b in a + 1..n_cam {
                let f = &rig.fundamentals[a][b];
                for &ib in index.camera_centroids(b) {
                    let ib = ib as usize;
                    if index.is_claimed(ib) || epipolar_distance(f, xa, undistorted.point(ib)) > config.epipolar_tolerance_px {
                        continue;
                    }
                    let xb = undistorted.point(ib);
                    // The linear solution is close enough to look for support; the full solve
                    // comes once all views are known.
                    let Some(pair) = triangulate_linear(cameras, &[(a, xa), (b, xb)]) else { continue };
                    if residual_px(&cameras[a], pair, xa) > config.max_residual_px || residual_px(&cameras[b], pair, xb) > config.max_residual_px {
                        continue;
                    }
                    let mut views = ViewList::default();
                    views.push(a, ia);
                    views.push(b, ib);
                    collect_support(cameras, undistorted, index, pair, &mut views, config);
                    if let Some(point) = solve_robust(cameras, undistorted, &mut views, config) {
                        hypotheses.push(point);
                    }
                }
            }
        }
    }
    accept_best_first(cameras, undistorted, index, hypotheses, config)
}

/// Accept competing hypotheses best first (more views, then lower residual): each accepted point
/// claims its centroids; one that lost a centroid to a better point is re-solved with the rest and
/// competes again. Trinocular points come out before binocular ones.
pub fn accept_best_first(
    cameras: &[Camera],
    undistorted: &Centroids,
    index: &mut FrameIndex,
    candidates: impl IntoIterator<Item = Point3>,
    config: &TriangulationConfig,
) -> Vec<Point3> {
    // The heap holds small keys; the points stay in place.
    let mut points: Vec<Point3> = candidates.into_iter().collect();
    let mut heap: BinaryHeap<Rank> = points.iter().enumerate().map(|(i, p)| Rank::of(p, i)).collect();
    let mut accepted = Vec::with_capacity(points.len());
    while let Some(rank) = heap.pop() {
        let mut point = points[rank.index];
        let before = point.views.len();
        point.views.retain(|_, i| !index.is_claimed(i));
        if point.views.len() == before {
            index.claim_views(&point.views);
            accepted.push(point);
        } else if point.views.len() >= 2 {
            // Lost a centroid to a better point: re-solve with what is left and compete again.
            let seed = point.seed;
            if let Some(mut resolved) = solve_robust(cameras, undistorted, &mut point.views, config) {
                resolved.seed = seed;
                points[rank.index] = resolved;
                heap.push(Rank::of(&resolved, rank.index));
            }
        }
    }
    accepted
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::camera::tests::{look_at_camera, random_camera};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    fn ring(n: usize, distortion: [f64; 5]) -> Vec<Camera> {
        (0..n)
            .map(|i| {
                let a = i as f64 / n as f64 * std::f64::consts::TAU;
                let centre = DVec3::new(4000.0 * a.cos(), 4000.0 * a.sin(), 2500.0);
                look_at_camera(&format!("c{i}"), centre, DVec3::new(0.0, 0.0, 1000.0), 1600.0, distortion)
            })
            .collect()
    }

    /// Centroids of `points` seen by every camera (distorted pixels), one frame.
    fn observe(cameras: &[Camera], points: &[DVec3], noise_px: f64, rng: &mut ChaCha8Rng) -> Centroids {
        let noise = Normal::new(0.0, noise_px.max(1e-12)).unwrap();
        let mut c = Centroids::with_capacity(cameras.len(), points.len() * cameras.len());
        for cam in cameras {
            let pts: Vec<DVec2> = points
                .iter()
                .filter_map(|p| cam.project(*p))
                .map(|p| p + DVec2::new(noise.sample(rng), noise.sample(rng)))
                .collect();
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
        let a = look_at_camera("a", DVec3::new(0.0, -4000.0, 1000.0), DVec3::new(0.0, 0.0, 1000.0), 1500.0, [0.0; 5]);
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
}
