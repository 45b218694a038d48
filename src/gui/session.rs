//! A take opened in the application and everything derived from it.
//!
//! In: a loaded [`Take`]. Out: the data the views read every frame, computed once: undistorted
//! centroids, camera glyphs, the free reconstruction of the first frame (what the labelling dialog
//! shows), and — once a job has run — the run's trajectories, per-frame statistics and status,
//! decisions, and every reconstructed point of every frame. Scrubbing only indexes these arrays;
//! nothing is reconstructed again until the user runs a job.

use std::sync::Arc;

use glam::{DVec3, Vec3};

use crate::gui::body::{BodyModel, BodyPose, SegmentSpec};
use crate::gui::project::{Decisions, Verdict};
use crate::gui::viewport::scene::{camera_glyphs, CameraGlyph};
use skelcap_engine::calibration::subject::Subject;
use skelcap_engine::capture::{InventoryCounts, MarkerViews};
use skelcap_engine::edit::{apply_edits, EditContext, EditError, EditOutcome, SkeletonMotion};
use skelcap_engine::export::report::{Report, ReportHeader};
use skelcap_engine::io::centroids::Centroids;
use skelcap_engine::io::labels::Label;
use skelcap_engine::io::take::Take;
use skelcap_engine::io::trajectories::{Ident, Source, Trajectories};
use skelcap_engine::skeleton::Pose;
use skelcap_engine::stereo::triangulation::{reconstruct_free, undistort_all, FrameIndex, Point3, StereoRig};
use skelcap_engine::tracking::{Decision, FrameStats, TrackingConfig};

/// Depth of the drawn camera frusta, mm.
const FRUSTUM_DEPTH_MM: f64 = 350.0;

/// A reconstructed point kept for display: position, residual and the centroids it came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StoredPoint {
    pub position: Vec3,
    pub rms_px: f32,
    /// Range into [`FramePoints::views`].
    views: (u32, u32),
}

/// Every reconstructed point of every frame of a run, in flat arrays.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FramePoints {
    /// `points[frame_start[f]..frame_start[f + 1]]` are frame f's.
    frame_start: Vec<u32>,
    points: Vec<StoredPoint>,
    /// (camera, centroid index into the take's centroids).
    views: Vec<(u16, u32)>,
}

impl FramePoints {
    pub fn push_frame(&mut self, points: &[Point3]) {
        if self.frame_start.is_empty() {
            self.frame_start.push(0);
        }
        for p in points {
            let start = self.views.len() as u32;
            self.views.extend_from_slice(p.views.as_slice());
            self.points.push(StoredPoint {
                position: p.position.as_vec3(),
                rms_px: p.rms_px as f32,
                views: (start, self.views.len() as u32),
            });
        }
        self.frame_start.push(self.points.len() as u32);
    }

    pub fn frame_count(&self) -> usize {
        self.frame_start.len().saturating_sub(1)
    }

    /// The points of stored frame `f` (empty past the end).
    pub fn frame(&self, f: usize) -> &[StoredPoint] {
        match (self.frame_start.get(f), self.frame_start.get(f + 1)) {
            (Some(&a), Some(&b)) => &self.points[a as usize..b as usize],
            _ => &[],
        }
    }

    /// Push a frame of points that rest on no camera view (a file of 3-D points).
    pub fn push_positions(&mut self, positions: impl IntoIterator<Item = Vec3>) {
        if self.frame_start.is_empty() {
            self.frame_start.push(0);
        }
        let start = self.views.len() as u32;
        self.points.extend(positions.into_iter().map(|position| StoredPoint { position, rms_px: 0.0, views: (start, start) }));
        self.frame_start.push(self.points.len() as u32);
    }

    /// These points with `extra` (stored frame, position) added at the end of their frames, on no
    /// camera view; an extra point already stored in its frame is not added twice.
    pub fn with_extra(&self, extra: &[(usize, Vec3)]) -> FramePoints {
        let mut out =
            FramePoints { frame_start: vec![0], points: Vec::with_capacity(self.points.len() + extra.len()), views: self.views.clone() };
        let end = self.views.len() as u32;
        for f in 0..self.frame_count().max(extra.iter().map(|e| e.0 + 1).max().unwrap_or(0)) {
            let own = self.frame(f);
            out.points.extend_from_slice(own);
            for &(_, position) in extra.iter().filter(|e| e.0 == f) {
                if own.iter().all(|q| (q.position - position).length_squared() > 1e-4) {
                    out.points.push(StoredPoint { position, rms_px: 0.0, views: (end, end) });
                }
            }
            out.frame_start.push(out.points.len() as u32);
        }
        out
    }

    pub fn views(&self, point: &StoredPoint) -> &[(u16, u32)] {
        &self.views[point.views.0 as usize..point.views.1 as usize]
    }
}

/// The worst identification outcome of a frame, for the timeline's status strip.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum FrameStatus {
    /// Every labeled marker trinocular.
    Trinocular,
    /// Some marker rests on only two views.
    Binocular,
    /// Some marker identified by its joint or bound to it (§3.2.2 steps 3-4).
    Joint,
    /// Some marker only predicted (§3.2.2 step 5).
    Predicted,
    /// Some labeled marker has no position.
    Missing,
}

impl FrameStatus {
    pub fn as_str(self) -> &'static str {
        match self {
            FrameStatus::Trinocular => "all trinocular",
            FrameStatus::Binocular => "binocular",
            FrameStatus::Joint => "joint",
            FrameStatus::Predicted => "predicted",
            FrameStatus::Missing => "markers missing",
        }
    }
}

/// The status of each stored frame of `trajectories`.
pub fn frame_statuses(trajectories: &Trajectories) -> Vec<FrameStatus> {
    (0..trajectories.frame_count())
        .map(|f| {
            trajectories.frame(f).iter().fold(FrameStatus::Trinocular, |worst, s| {
                let this = match s {
                    None => FrameStatus::Missing,
                    Some(s) if s.source == Source::Predicted || s.ident == Ident::Predicted => FrameStatus::Predicted,
                    Some(s) if s.source == Source::Bound || s.ident == Ident::Joint => FrameStatus::Joint,
                    Some(s) if s.source == Source::Binocular => FrameStatus::Binocular,
                    Some(_) => FrameStatus::Trinocular,
                };
                worst.max(this)
            })
        })
        .collect()
}

/// What a job produced: a reconstruction of the take.
#[derive(Debug, Clone)]
pub struct RunResult {
    pub trajectories: Trajectories,
    pub stats: Vec<FrameStats>,
    pub decisions: Vec<Decision>,
    pub points: FramePoints,
    pub report: Report,
    pub status: Vec<FrameStatus>,
    /// Read from a C3D file: positions only, no source, identification or views.
    pub imported: bool,
    /// The subject's fitted skeleton and body per frame (a capture or calibrate run); None for
    /// tracking or an import, whose body is drawn from marker groups.
    pub skeleton: Option<Arc<FittedSkeleton>>,
    /// Per frame and marker, the camera views each observed marker rests on (a capture run,
    /// which keeps no reconstructed points); None: look the marker's point up in `points`.
    pub marker_views: Option<MarkerViews>,
    /// The run calibrated its skeleton's subject (a calibrate run): the app makes it the
    /// subject capture runs with.
    pub calibrated: bool,
}

/// A capture's (or calibration's) fitted skeleton, posed once per frame when the job ends
/// (scrubbing only indexes).
#[derive(Debug, Clone)]
pub struct FittedSkeleton {
    /// The subject fitted, and its joints' names in skeleton order.
    pub subject: Arc<Subject>,
    pub joint_names: Vec<String>,
    /// The fitted pose of each stored frame (what the BVH export writes).
    pub poses: Vec<Pose>,
    /// Joints, bones, body cylinders (unscaled radii) and head of each stored frame, mm.
    pub frames: Vec<BodyPose>,
}

/// What supports a marker's sample in one frame: its position and the camera views (camera,
/// centroid index into the take's centroids) it was reconstructed from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Support<'a> {
    pub position: Vec3,
    pub views: &'a [(u16, u32)],
    /// Reprojection residual over those views, px.
    pub rms_px: Option<f32>,
}

impl RunResult {
    /// The reconstructed point a marker's sample came from, in stored frame `f`.
    pub fn point_of(&self, f: usize, marker: usize) -> Option<&StoredPoint> {
        let sample = self.trajectories.get(f, marker)?;
        let p = sample.position.as_vec3();
        self.points.frame(f).iter().find(|q| (q.position - p).length_squared() < 1e-4)
    }

    /// The views marker `marker`'s sample rests on in stored frame `f`: from the capture's
    /// per-marker record, else from the stored point it came from (a tracking run). None when
    /// the marker has no sample or no reconstructed point there.
    pub fn support(&self, f: usize, marker: usize) -> Option<Support<'_>> {
        let sample = self.trajectories.get(f, marker)?;
        match &self.marker_views {
            Some(record) => {
                let views = record.views(f, marker);
                (!views.is_empty()).then(|| Support { position: sample.position.as_vec3(), views, rms_px: record.rms_px(f, marker) })
            }
            None => {
                let point = self.point_of(f, marker)?;
                Some(Support { position: point.position, views: self.points.views(point), rms_px: Some(point.rms_px) })
            }
        }
    }
}

/// An opened take.
pub struct Session {
    pub take: Arc<Take>,
    pub undistorted: Arc<Centroids>,
    pub glyphs: Vec<CameraGlyph>,
    /// Free reconstruction of the take's first frame.
    pub first_frame_points: FramePoints,
    /// Segments the body is drawn from (a marker set's), resolved per run into `body`.
    pub body_segments: Vec<SegmentSpec>,
    pub body: Option<BodyModel>,
    /// The last job's result as it came (before the user's verdicts).
    pub raw_run: Option<RunResult>,
    /// What the views show: `raw_run` with the verdicts, then the edits, applied.
    pub run: Option<RunResult>,
    /// What each of the user's edits did to the shown run (in their order), or why it did not
    /// apply to it.
    pub edit_outcomes: Vec<Result<EditOutcome, EditError>>,
    /// The identified-percentage curve of the latest run of each command (`track` is the
    /// baseline; `capture` adds the skeleton-based one), for the comparison plot.
    pub curves: Vec<(String, Vec<f64>)>,
    pub tracking: TrackingConfig,
    /// The file of 3-D points this session is (a C3D opened alone; None: a take of cameras and
    /// centroids). Capture runs on it as `skelcap capture FILE.c3d` does.
    pub points_input: Option<Arc<skelcap_engine::io::c3d::C3dPoints>>,
    /// Changes whenever `run` does (a new session, a job's result, a verdict, an undo): views
    /// that derive tables from the run once (the marker list) recompute when it differs from
    /// the one they derived them at. Unique across sessions.
    pub revision: u64,
}

/// A revision number no session has had yet.
fn next_revision() -> u64 {
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);
    NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
}

impl Session {
    pub fn new(take: Take, body_segments: Vec<SegmentSpec>) -> Self {
        let tracking = TrackingConfig::default();
        let undistorted = undistort_all(&take.cameras, &take.centroids);
        let mut first_frame_points = FramePoints::default();
        if take.frame_count() > 0 {
            let rig = StereoRig::new(&take.cameras);
            let mut index = FrameIndex::default();
            index.build(&take.cameras, &undistorted, 0);
            let points = reconstruct_free(&take.cameras, &rig, &undistorted, &mut index, &tracking.triangulation);
            first_frame_points.push_frame(&points);
        }
        Self {
            glyphs: camera_glyphs(&take.cameras, FRUSTUM_DEPTH_MM),
            take: Arc::new(take),
            undistorted: Arc::new(undistorted),
            first_frame_points,
            body_segments,
            body: None,
            raw_run: None,
            run: None,
            edit_outcomes: Vec::new(),
            curves: Vec::new(),
            tracking,
            points_input: None,
            revision: next_revision(),
        }
    }

    /// Frames of the take, or of the run when it is longer (a C3D opened alone has no centroids).
    pub fn frame_count(&self) -> usize {
        self.take.frame_count().max(self.run.as_ref().map_or(0, |r| r.trajectories.frame_count()))
    }

    /// Show a job's raw result with the user's verdicts and edits applied.
    /// When the marker-set segments name none of the run's markers the body comes from the
    /// labels' joints.
    pub fn set_run(&mut self, raw: RunResult, decisions: &Decisions) {
        let labels = &decisions.labels();
        let names = &raw.trajectories.marker_names;
        let from_set = BodyModel::new(&self.body_segments, names);
        self.body = if !from_set.bones.is_empty() {
            Some(from_set)
        } else {
            let segments = crate::gui::body::segments_from_labels(labels);
            (!segments.is_empty()).then(|| BodyModel::new(&segments, names))
        };
        self.raw_run = Some(raw);
        self.reapply(decisions);
    }

    /// Re-derive the shown run from the raw one (after a verdict, an edit, an undo or a redo):
    /// the verdicts, then the edits in their order ([`skelcap_engine::edit`]; a skeleton fill
    /// uses the run's fitted skeleton), then every count recounted. The fitted skeleton itself
    /// stays as the run fitted it.
    pub fn reapply(&mut self, decisions: &Decisions) {
        let Some(raw) = &self.raw_run else { return };
        let mut run = raw.clone();
        apply_verdicts(&decisions.verdicts, &mut run.trajectories, &mut run.stats, &mut run.decisions, run.report.inventory.as_mut());
        self.edit_outcomes.clear();
        if !decisions.edits.is_empty() {
            let skeleton = run.skeleton.as_deref().map(|k| SkeletonMotion { subject: &k.subject, poses: &k.poses });
            self.edit_outcomes = apply_edits(&mut run.trajectories, &decisions.edits, &EditContext { skeleton });
            // An unlabelled sample stays in view as an unlabelled point (a deleted one does not).
            let unlabelled: Vec<(usize, Vec3)> = self
                .edit_outcomes
                .iter()
                .flatten()
                .flat_map(|o| o.unlabelled.iter().map(|u| (u.frame, u.sample.position.as_vec3())))
                .collect();
            if !unlabelled.is_empty() {
                run.points = run.points.with_extra(&unlabelled);
            }
            recount(&run.trajectories, &mut run.stats);
            if let Some(inventory) = run.report.inventory.as_mut() {
                for (f, counts) in inventory.iter_mut().enumerate().take(run.trajectories.frame_count()) {
                    *counts = InventoryCounts::of(run.trajectories.frame(f).iter().flatten());
                }
            }
        }
        run.decisions.sort_by(|a, b| b.doubt.total_cmp(&a.doubt).then(a.frame.cmp(&b.frame)).then(a.marker.cmp(&b.marker)));
        run.status = frame_statuses(&run.trajectories);
        run.report.identified_percent =
            run.stats.iter().map(|s| 100.0 * s.identified as f64 / run.trajectories.marker_count().max(1) as f64).collect();
        let command = run.report.command.clone();
        let curve = run.report.identified_percent.clone();
        match self.curves.iter_mut().find(|(c, _)| *c == command) {
            Some(slot) => slot.1 = curve,
            None => self.curves.push((command, curve)),
        }
        self.run = Some(run);
        self.revision = next_revision();
    }

    /// The first-frame point nearest `position` within `gate_mm`.
    pub fn first_frame_point_near(&self, position: DVec3, gate_mm: f64) -> Option<usize> {
        let p = position.as_vec3();
        self.first_frame_points
            .frame(0)
            .iter()
            .enumerate()
            .map(|(i, q)| (i, (q.position - p).length()))
            .filter(|&(_, d)| d as f64 <= gate_mm)
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, _)| i)
    }

    /// First-frame points no label names (within the tracking's label gate), in a stable order.
    pub fn unlabeled_first_frame_points(&self, labels: &[Label]) -> Vec<usize> {
        let gate = self.tracking.label_gate_mm;
        let mut claimed = vec![false; self.first_frame_points.frame(0).len()];
        for label in labels {
            if let Some(i) = self.first_frame_point_near(label.position, gate) {
                claimed[i] = true;
            }
        }
        (0..claimed.len()).filter(|&i| !claimed[i]).collect()
    }
}

/// A C3D file as a session: no cameras or centroids, its points as an imported run and as the
/// 3-D input capture runs on.
pub fn session_from_c3d(path: &std::path::Path, points: &skelcap_engine::io::c3d::C3dPoints, body_segments: Vec<SegmentSpec>) -> Session {
    use skelcap_engine::io::take::{TakeManifest, Units};
    use skelcap_engine::io::trajectories::MarkerSample;
    let name = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "c3d".into());
    let manifest = TakeManifest {
        name: name.clone(),
        frame_rate: points.frame_rate,
        units: Units::Millimetres,
        marker_count: points.labels.len(),
        calibration: String::new(),
        centroids: String::new(),
        labels: None,
    };
    let take = Take {
        dir: path.parent().map(|p| p.to_path_buf()).unwrap_or_default(),
        manifest,
        cameras: Vec::new(),
        centroids: Centroids::with_capacity(0, 0),
        labels: Vec::new(),
        warnings: Vec::new(),
    };
    let mut trajectories = Trajectories::new(points.labels.clone(), 0, points.frame_count, points.frame_rate);
    let mut stats = Vec::with_capacity(points.frame_count);
    for f in 0..points.frame_count {
        let mut s = FrameStats { frame: f, ..Default::default() };
        for m in 0..points.labels.len() {
            if let Some(p) = points.position(f, m) {
                // Source and identification are unknown for imported points; the views show
                // them as imported, and markers.csv export is refused.
                trajectories.set(f, m, Some(MarkerSample { position: p, source: Source::Trinocular, ident: Ident::Label, views: 0 }));
                s.identified += 1;
            }
        }
        stats.push(s);
    }
    let report = Report::new(
        ReportHeader {
            command: "import",
            take: &name,
            first_frame: 0,
            frame_rate: points.frame_rate,
            marker_names: points.labels.clone(),
            seconds: 0.0,
        },
        stats.clone(),
        Vec::new(),
        Vec::new(),
        serde_json::Value::Null,
    );
    let mut points_store = FramePoints::default();
    for _ in 0..points.frame_count {
        points_store.push_frame(&[]);
    }
    let status = (0..points.frame_count)
        .map(|f| if trajectories.frame(f).iter().all(Option::is_some) { FrameStatus::Trinocular } else { FrameStatus::Missing })
        .collect();
    let run = RunResult {
        trajectories,
        stats,
        decisions: Vec::new(),
        points: points_store,
        report,
        status,
        imported: true,
        skeleton: None,
        marker_views: None,
        calibrated: false,
    };
    let mut session = Session::new(take, body_segments);
    // Its first frame's points are what the labelling dialog offers, as a take's are.
    session.first_frame_points = FramePoints::default();
    session.first_frame_points.push_positions(points.frame(0).iter().filter(|p| p.is_finite()).map(|p| p.as_vec3()));
    session.points_input = Some(Arc::new(points.clone()));
    session.set_run(run, &Decisions::default());
    session
}

/// Apply the user's binocular verdicts: an accepted match stays and leaves the review queue; a
/// rejected one un-identifies its marker in that frame and in the frames right after it while the
/// marker rests on two views only (the refused match carried on); from the first frame that sees
/// it in three views (or not at all) on, the marker is as the run found it. One reject refuses
/// one match, never the marker for the rest of the take. Per-frame counts are recounted:
/// `identified` counts observed markers (a capture's predicted ones are placed, not identified,
/// as the engine counts them), and a capture's inventory is recounted in the frames a
/// rejection changed.
pub fn apply_verdicts(
    verdicts: &[Verdict],
    trajectories: &mut Trajectories,
    stats: &mut [FrameStats],
    decisions: &mut [skelcap_engine::tracking::Decision],
    inventory: Option<&mut Vec<InventoryCounts>>,
) {
    let first = trajectories.first_frame;
    let mut changed_from: Option<usize> = None;
    for decision in decisions.iter_mut() {
        let Some(verdict) = verdicts.iter().find(|v| v.frame == decision.frame && v.marker == decision.marker && v.kind == decision.kind)
        else {
            continue;
        };
        decision.doubt = 0.0;
        if verdict.accepted {
            decision.reason = format!("accepted by the user; {}", decision.reason);
            continue;
        }
        decision.reason = format!("rejected by the user; {}", decision.reason);
        let (Some(m), Some(offset)) = (trajectories.marker_index(&decision.marker), decision.frame.checked_sub(first)) else {
            continue;
        };
        if offset < trajectories.frame_count() {
            if trajectories.get(offset, m).is_some() {
                if let Some(s) = stats.get_mut(offset) {
                    s.lost += 1;
                }
            }
            // The match refused is the frame's two-view point, and the frames right after it
            // while the marker still rests on two views only (the same match carried on). A
            // frame where three views see the marker again identifies it anew: it stays.
            for f in offset..trajectories.frame_count() {
                match trajectories.get(f, m) {
                    Some(s) if f == offset || s.source == Source::Binocular => trajectories.set(f, m, None),
                    _ => break,
                }
            }
            changed_from = Some(changed_from.map_or(offset, |c| c.min(offset)));
        }
    }
    if let (Some(inventory), Some(from)) = (inventory, changed_from) {
        for (f, counts) in inventory.iter_mut().enumerate().skip(from).take(trajectories.frame_count().saturating_sub(from)) {
            *counts = InventoryCounts::of(trajectories.frame(f).iter().flatten());
        }
    }
    recount(trajectories, stats);
}

/// Recount each frame's identified, trinocular, binocular and per-identification counts from
/// the trajectories (after verdicts or edits changed them).
fn recount(trajectories: &Trajectories, stats: &mut [FrameStats]) {
    for (f, s) in stats.iter_mut().enumerate().take(trajectories.frame_count()) {
        let (mut identified, mut trinocular, mut binocular) = (0, 0, 0);
        let mut by_ident = skelcap_engine::tracking::IdentCounts::default();
        for sample in trajectories.frame(f).iter().flatten() {
            if sample.ident != Ident::Predicted {
                identified += 1;
            }
            match sample.source {
                Source::Trinocular => trinocular += 1,
                Source::Binocular => binocular += 1,
                _ => {}
            }
            match sample.ident {
                Ident::Label | Ident::Auto => by_ident.label += 1,
                Ident::Tracked => by_ident.tracked += 1,
                Ident::Joint => by_ident.joint += 1,
                Ident::Predicted => by_ident.predicted += 1,
            }
        }
        (s.identified, s.trinocular, s.binocular, s.by_ident) = (identified, trinocular, binocular, by_ident);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extra_points_join_their_frames_once_after_the_stored_ones() {
        let mut points = FramePoints::default();
        points.push_positions([Vec3::X]);
        points.push_positions([]);
        let extra = [(0, Vec3::X), (0, Vec3::Y), (1, Vec3::Z), (2, Vec3::ONE)];
        let out = points.with_extra(&extra);
        let positions = |f: usize| out.frame(f).iter().map(|p| p.position).collect::<Vec<_>>();
        assert_eq!((positions(0), positions(1), positions(2)), (vec![Vec3::X, Vec3::Y], vec![Vec3::Z], vec![Vec3::ONE]));
        assert!(out.frame(1).iter().all(|p| out.views(p).is_empty()));
    }
}
