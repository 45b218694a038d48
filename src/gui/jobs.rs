//! Engine jobs in a background thread: progress, cancel, results back to the UI, errors as text.
//!
//! A [`Job`] is one engine command run on the take and the user's decisions: [`TrackJob`]
//! (`skelcap track`), [`CaptureJob`] (`skelcap capture`) and [`CalibrateJob`] (`skelcap
//! calibrate`), each the command's own engine call. The two skeleton jobs end alike
//! ([`skeleton_run`]: the report, the fitted skeleton posed in every frame). The UI polls
//! [`RunningJob::poll`] each frame; a panic inside a job becomes a readable error, never a crash
//! of the application.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{mpsc, Arc, Mutex};

use crate::gui::body::{BodyPose, Capsule};
use crate::gui::session::{frame_statuses, FittedSkeleton, FramePoints, RunResult};
use skelcap_engine::calibration::subject::{Subject, SubjectFile};
use skelcap_engine::calibration::{calibrate_take, TakeCalibrationConfig, TakeCalibrationError};
use skelcap_engine::capture::body_solids::{BodyConfig, BodyShape, PosedBody};
use skelcap_engine::capture::{capture_frames, CaptureConfig, InventoryCounts, MarkerViews};
use skelcap_engine::export::report::{Report, ReportHeader};
use skelcap_engine::io::centroids::Centroids;
use skelcap_engine::io::labels::Label;
use skelcap_engine::io::take::FrameRange;
use skelcap_engine::io::take::Take;
use skelcap_engine::io::trajectories::Trajectories;
use skelcap_engine::skeleton::kinematics::forward_kinematics;
use skelcap_engine::skeleton::Pose;
use skelcap_engine::tracking::{FrameStats, Tracker, TrackingConfig};

/// Shared between the UI and a job's thread.
#[derive(Debug, Default)]
pub struct Progress {
    done: AtomicUsize,
    total: AtomicUsize,
    cancel: AtomicBool,
    /// What the job is doing now ("fitting the skeleton to the markers"), for the progress bar.
    stage: Mutex<String>,
}

impl Progress {
    pub fn set(&self, done: usize, total: usize) {
        self.total.store(total, Ordering::Relaxed);
        self.done.store(done, Ordering::Relaxed);
    }
    /// 0..1.
    pub fn fraction(&self) -> f32 {
        let total = self.total.load(Ordering::Relaxed);
        if total == 0 {
            0.0
        } else {
            self.done.load(Ordering::Relaxed) as f32 / total as f32
        }
    }
    pub fn cancel(&self) {
        self.cancel.store(true, Ordering::Relaxed);
    }
    pub fn cancelled(&self) -> bool {
        self.cancel.load(Ordering::Relaxed)
    }
    pub fn set_stage(&self, stage: &str) {
        if let Ok(mut s) = self.stage.lock() {
            if *s != stage {
                stage.clone_into(&mut s);
            }
        }
    }
    /// The current stage ("" when the job has none).
    pub fn stage(&self) -> String {
        self.stage.lock().map(|s| s.clone()).unwrap_or_default()
    }
}

/// How a job ended.
#[derive(Debug)]
pub enum JobOutcome {
    Done(Box<RunResult>),
    Cancelled,
    Failed(String),
}

/// An engine command the application can run in the background.
pub trait Job: Send + 'static {
    /// What the progress bar says ("Tracking").
    fn name(&self) -> String;
    fn run(self: Box<Self>, progress: &Progress) -> JobOutcome;
}

/// A job in flight.
pub struct RunningJob {
    pub name: String,
    pub progress: Arc<Progress>,
    receiver: mpsc::Receiver<JobOutcome>,
}

impl RunningJob {
    pub fn start(job: Box<dyn Job>) -> Self {
        let name = job.name();
        let progress = Arc::new(Progress::default());
        let (sender, receiver) = mpsc::channel();
        let shared = Arc::clone(&progress);
        let spawned = std::thread::Builder::new().name(format!("skelcap job: {name}")).spawn(move || {
            let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| job.run(&shared))).unwrap_or_else(|panic| {
                let message = panic
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_else(|| "unknown panic".into());
                JobOutcome::Failed(format!("internal error: {message}"))
            });
            let _ = sender.send(outcome);
        });
        if let Err(e) = spawned {
            let (sender, failed) = mpsc::channel();
            let _ = sender.send(JobOutcome::Failed(format!("cannot start a thread: {e}")));
            return Self { name, progress, receiver: failed };
        }
        Self { name, progress, receiver }
    }

    /// The outcome once the job has finished.
    pub fn poll(&self) -> Option<JobOutcome> {
        match self.receiver.try_recv() {
            Ok(outcome) => Some(outcome),
            Err(mpsc::TryRecvError::Empty) => None,
            Err(mpsc::TryRecvError::Disconnected) => Some(JobOutcome::Failed("the job stopped without a result".into())),
        }
    }

    /// Block until the job ends (tests and headless use).
    pub fn wait(self) -> JobOutcome {
        self.receiver.recv().unwrap_or_else(|_| JobOutcome::Failed("the job stopped without a result".into()))
    }
}

/// Skeleton-free tracking (`skelcap track`) of the whole take from the first-frame labels. Its
/// result is raw: the user's verdicts are applied by the session ([`crate::gui::session::apply_verdicts`]), so changing
/// one never needs a re-run.
pub struct TrackJob {
    pub take: Arc<Take>,
    pub undistorted: Arc<Centroids>,
    pub labels: Vec<Label>,
    pub config: TrackingConfig,
}

impl Job for TrackJob {
    fn name(&self) -> String {
        "Tracking".into()
    }

    fn run(self: Box<Self>, progress: &Progress) -> JobOutcome {
        let take = &self.take;
        let (start, end) = (0, take.frame_count());
        if self.labels.is_empty() {
            return JobOutcome::Failed("no first-frame labels: label the first frame (Label markers) before tracking".into());
        }
        if end == 0 {
            return JobOutcome::Failed(format!("{}: the take has no frames", take.dir.display()));
        }
        let clock = std::time::Instant::now();
        // The engine's Tracker directly (rather than track_frames) because the viewer keeps every
        // frame's reconstructed points, anonymous ones included, for display.
        let (mut tracker, first) = Tracker::start(&take.cameras, &self.undistorted, &self.labels, start, end, self.config);
        let names = tracker.marker_names().to_vec();
        let mut trajectories = Trajectories::new(names.clone(), start, end - start, take.manifest.frame_rate);
        let mut stats = Vec::with_capacity(end - start);
        let mut decisions = Vec::new();
        let mut points = FramePoints::default();
        let mut record = |offset: usize, result: skelcap_engine::tracking::FrameResult, t: &mut Trajectories| {
            for (m, s) in result.samples.into_iter().enumerate() {
                t.set(offset, m, s);
            }
            stats.push(result.stats);
            decisions.extend(result.decisions);
            points.push_frame(&result.points);
        };
        record(0, first, &mut trajectories);
        for frame in start + 1..end {
            if (frame - start) % 16 == 0 {
                progress.set(frame - start, end - start);
                if progress.cancelled() {
                    return JobOutcome::Cancelled;
                }
            }
            let result = tracker.step(frame);
            record(frame - start, result, &mut trajectories);
        }
        progress.set(end - start, end - start);
        let seconds = clock.elapsed().as_secs_f64();
        let config = serde_json::to_value(self.config).unwrap_or_default();
        let report = Report::new(
            ReportHeader {
                command: "track",
                take: &take.manifest.name,
                first_frame: start,
                frame_rate: take.manifest.frame_rate,
                marker_names: names,
                seconds,
            },
            stats.clone(),
            decisions.clone(),
            take.warnings.clone(),
            config,
        );
        let status = frame_statuses(&trajectories);
        JobOutcome::Done(Box::new(RunResult {
            trajectories,
            stats,
            decisions: report.decisions.clone(),
            points,
            report,
            status,
            imported: false,
            skeleton: None,
            marker_views: None,
            calibrated: false,
        }))
    }
}

/// Skeleton-based capture (`skelcap capture`) of the whole take with a calibrated subject, from the
/// first-frame labels: the same `capture_frames` call as the command, cancelled through its
/// progress callback. Besides the markers it returns the fitted skeleton and the subject's body
/// cylinders posed in every frame, for the viewport.
pub struct CaptureJob {
    pub take: Arc<Take>,
    pub subject: Arc<Subject>,
    pub labels: Vec<Label>,
    pub config: CaptureConfig,
}

impl Job for CaptureJob {
    fn name(&self) -> String {
        "Capture".into()
    }

    fn run(self: Box<Self>, progress: &Progress) -> JobOutcome {
        let take = &self.take;
        let subject = &self.subject;
        let (start, end) = (0, take.frame_count());
        if self.labels.is_empty() {
            return JobOutcome::Failed("no first-frame labels: label the first frame (Label markers) before capturing".into());
        }
        if end == 0 {
            return JobOutcome::Failed(format!("{}: the take has no frames", take.dir.display()));
        }
        let mut report_progress = |done: usize, total: usize| {
            progress.set(done, total);
            !progress.cancelled()
        };
        let run = match capture_frames(
            subject,
            take.frames(&self.labels, FrameRange { start, end }),
            self.config.clone(),
            &mut report_progress,
        ) {
            Ok(run) => run,
            Err(e) => return JobOutcome::Failed(format!("subject `{}`: {e}", subject.name)),
        };
        // capture_frames stops early (and still returns the frames done) when cancelled.
        if progress.cancelled() {
            return JobOutcome::Cancelled;
        }
        let run = SkeletonRun::of_capture(subject, run, &self.config);
        match skeleton_run(take, run) {
            Ok(result) => JobOutcome::Done(Box::new(result)),
            Err(e) => JobOutcome::Failed(e.to_string()),
        }
    }
}

/// Skeleton-based capture of a file of 3-D points (`skelcap capture FILE.c3d`): the command's
/// `capture_points` call on the file's finite points of each frame, from the first-frame labels
/// (the user's, else the file's own that name subject markers, as the command takes them).
pub struct CapturePointsJob {
    pub points: Arc<skelcap_engine::io::c3d::C3dPoints>,
    /// The file's name, for the report.
    pub name: String,
    pub subject: Arc<Subject>,
    /// The user's labels (empty: the file's own, [`crate::commands::capture::labels_from_c3d`]).
    pub labels: Vec<Label>,
    pub config: CaptureConfig,
}

impl Job for CapturePointsJob {
    fn name(&self) -> String {
        "Capture".into()
    }

    fn run(self: Box<Self>, progress: &Progress) -> JobOutcome {
        let (points, subject) = (&self.points, &self.subject);
        let labels =
            if self.labels.is_empty() { crate::commands::capture::labels_from_c3d(points, subject, 0) } else { self.labels.clone() };
        if labels.is_empty() {
            return JobOutcome::Failed(format!(
                "{}: no first-frame labels: none of the file's point labels names a marker of subject `{}`; label frame 0 (Label markers…)",
                self.name, subject.name
            ));
        }
        let range = FrameRange { start: 0, end: points.frame_count };
        let frame_points = |f: usize| -> Vec<glam::DVec3> { points.frame(f).iter().copied().filter(|p| p.is_finite()).collect() };
        let mut report_progress = |done: usize, total: usize| {
            progress.set(done, total);
            !progress.cancelled()
        };
        let input = skelcap_engine::io::take::PointFrames { points: &frame_points, labels: &labels, range, frame_rate: points.frame_rate };
        let run = match skelcap_engine::capture::capture_points(subject, input, self.config.clone(), &mut report_progress) {
            Ok(run) => run,
            Err(e) => return JobOutcome::Failed(format!("{}: subject `{}`: {e}", self.name, subject.name)),
        };
        if progress.cancelled() {
            return JobOutcome::Cancelled;
        }
        let run = SkeletonRun::of_capture(subject, run, &self.config);
        let take = Take {
            dir: std::path::PathBuf::new(),
            manifest: skelcap_engine::io::take::TakeManifest {
                name: self.name.clone(),
                frame_rate: points.frame_rate,
                units: skelcap_engine::io::take::Units::Millimetres,
                marker_count: points.labels.len(),
                calibration: String::new(),
                centroids: String::new(),
                labels: None,
            },
            cameras: Vec::new(),
            centroids: Centroids::with_capacity(0, 0),
            labels: Vec::new(),
            warnings: Vec::new(),
        };
        match skeleton_run(&take, run) {
            Ok(result) => JobOutcome::Done(Box::new(result)),
            Err(e) => JobOutcome::Failed(e.to_string()),
        }
    }
}

/// Subject calibration (`skelcap calibrate`) on frames `0..frames` of the take (all of them when
/// None) from its first-frame labels: [`calibrate_take`], the command's own computation. The
/// result is a run of the gym tracking with the calibrated skeleton fitted in every frame, and
/// the calibrated subject ([`RunResult::calibrated`]), which capture then uses.
pub struct CalibrateJob {
    pub take: Arc<Take>,
    pub labels: Vec<Label>,
    pub frames: Option<usize>,
    pub config: TakeCalibrationConfig,
}

impl Job for CalibrateJob {
    fn name(&self) -> String {
        "Calibrate".into()
    }

    fn run(self: Box<Self>, progress: &Progress) -> JobOutcome {
        let take = &self.take;
        if self.labels.is_empty() {
            return JobOutcome::Failed("no first-frame labels: label the first frame (Label markers) before calibrating".into());
        }
        let range = match FrameRange::resolve(self.frames.map(|n| (0, Some(n.max(1)))), take.frame_count()) {
            Ok(range) => range,
            Err(e) => return JobOutcome::Failed(format!("{}: {}", take.dir.display(), e.to_string().replace("--frames: ", "frames "))),
        };
        let mut report_progress = |stage: &str, done: usize, total: usize| {
            progress.set_stage(stage);
            progress.set(done, total);
            !progress.cancelled()
        };
        let calibrated = match calibrate_take(take, &self.labels, range, &self.config, &mut report_progress) {
            Ok(c) => c,
            Err(TakeCalibrationError::Cancelled) => return JobOutcome::Cancelled,
            Err(e) => return JobOutcome::Failed(format!("{}: {e}", take.dir.display())),
        };
        let file = SubjectFile::from_calibration(
            &take.manifest.name,
            &take.dir,
            [range.start, range.end],
            &calibrated.calibration,
            calibrated.marker_residual_rms_mm,
        );
        // The subject as `skelcap calibrate` would write it and "Subject…" would read it back.
        let subject = match Subject::from_file(&take.dir, file) {
            Ok(s) => Arc::new(s),
            Err(e) => return JobOutcome::Failed(format!("the calibrated subject: {e}")),
        };
        let poses = calibrated.calibration.filled_poses();
        if poses.is_empty() {
            return JobOutcome::Failed(format!("{}: calibration fitted no frame", take.dir.display()));
        }
        let tracking = &self.config.tracking;
        let run = SkeletonRun {
            command: "calibrate",
            subject,
            trajectories: calibrated.run.trajectories,
            poses,
            stats: calibrated.run.stats,
            decisions: calibrated.run.decisions,
            seconds: calibrated.seconds,
            config: serde_json::to_value(tracking).unwrap_or_default(),
            inventory: None,
            views: None,
            calibrated: true,
        };
        match skeleton_run(take, run) {
            Ok(result) => JobOutcome::Done(Box::new(result)),
            Err(e) => JobOutcome::Failed(e.to_string()),
        }
    }
}

/// What a skeleton job (capture, calibrate) computed, before it becomes a [`RunResult`].
pub struct SkeletonRun {
    /// The command's name, as in its report.
    pub command: &'static str,
    pub subject: Arc<Subject>,
    pub trajectories: Trajectories,
    /// One fitted pose per frame of `trajectories`.
    pub poses: Vec<Pose>,
    pub stats: Vec<FrameStats>,
    pub decisions: Vec<skelcap_engine::tracking::Decision>,
    pub seconds: f64,
    pub config: serde_json::Value,
    pub inventory: Option<Vec<InventoryCounts>>,
    pub views: Option<MarkerViews>,
    /// The run calibrated `subject`.
    pub calibrated: bool,
}

impl SkeletonRun {
    /// What a capture of `subject` with `config` computed (2-D centroids or 3-D points alike).
    fn of_capture(subject: &Arc<Subject>, run: skelcap_engine::capture::CaptureRun, config: &CaptureConfig) -> Self {
        Self {
            command: "capture",
            subject: Arc::clone(subject),
            trajectories: run.trajectories,
            poses: run.poses,
            stats: run.stats,
            decisions: run.decisions,
            seconds: run.seconds,
            config: serde_json::to_value(config).unwrap_or_default(),
            inventory: Some(run.inventory),
            views: Some(run.views),
            calibrated: false,
        }
    }
}

/// The report, the skeleton posed in every frame and the frame statuses of a skeleton job.
pub fn skeleton_run(take: &Take, run: SkeletonRun) -> anyhow::Result<RunResult> {
    let skeleton = fitted_skeleton(&run.subject, run.poses, &run.trajectories)
        .map_err(|e| anyhow::anyhow!("subject `{}`: posing the fitted skeleton: {e}", run.subject.name))?;
    let mut report = Report::new(
        ReportHeader {
            command: run.command,
            take: &take.manifest.name,
            first_frame: run.trajectories.first_frame,
            frame_rate: take.manifest.frame_rate,
            marker_names: run.trajectories.marker_names.clone(),
            seconds: run.seconds,
        },
        run.stats.clone(),
        run.decisions,
        take.warnings.clone(),
        run.config,
    );
    report.inventory = run.inventory;
    // The engine's runs keep no reconstructed points (capture keeps each marker's views instead).
    let mut points = FramePoints::default();
    for _ in 0..run.trajectories.frame_count() {
        points.push_frame(&[]);
    }
    let status = frame_statuses(&run.trajectories);
    Ok(RunResult {
        trajectories: run.trajectories,
        stats: run.stats,
        decisions: report.decisions.clone(),
        points,
        report,
        status,
        imported: false,
        skeleton: Some(Arc::new(skeleton)),
        marker_views: run.views,
        calibrated: run.calibrated,
    })
}

/// The subject's skeleton and body solids at each pose: joint centres by forward kinematics, a
/// bone from each joint to its parent, the body cylinders and head of [`BodyShape`]. When the
/// subject's head markers ride on a neck segment (BodyShape then has no head solid) the head is
/// drawn at the mean of the frame's `skullbase` markers of `trajectories`, radius their mean
/// distance from it.
pub fn fitted_skeleton(
    subject: &Arc<Subject>,
    poses: Vec<Pose>,
    trajectories: &Trajectories,
) -> Result<FittedSkeleton, skelcap_engine::skeleton::kinematics::KinematicsError> {
    let joints = subject.skeleton.joints();
    let bones: Vec<[usize; 2]> = joints.iter().enumerate().filter_map(|(j, joint)| joint.parent.map(|p| [p, j])).collect();
    let shape = BodyShape::new(subject, &BodyConfig::default());
    let mut posed = PosedBody::default();
    let skullbase = subject.skeleton.joint_index("skullbase");
    let head_markers: Vec<usize> = (0..subject.markers.len()).filter(|&m| Some(subject.markers[m].joint) == skullbase).collect();
    let marker_head = |f: usize| -> Option<(glam::Vec3, f32)> {
        let frame = (f < trajectories.frame_count()).then(|| trajectories.frame(f))?;
        let points: Vec<glam::Vec3> =
            head_markers.iter().filter_map(|&m| frame.get(m).copied().flatten()).map(|s| s.position.as_vec3()).collect();
        if points.len() < 2 {
            return None;
        }
        let centre = points.iter().copied().sum::<glam::Vec3>() / points.len() as f32;
        Some((centre, points.iter().map(|p| (*p - centre).length()).sum::<f32>() / points.len() as f32))
    };
    let mut frames = Vec::with_capacity(poses.len());
    for (f, pose) in poses.iter().enumerate() {
        let joint_frames = forward_kinematics(&subject.skeleton, pose)?;
        shape.pose(&joint_frames, &mut posed);
        frames.push(BodyPose {
            joints: joint_frames.positions.iter().map(|p| Some(p.as_vec3())).collect(),
            bones: bones.clone(),
            segments: posed
                .capsules
                .iter()
                .zip(&posed.radii)
                .map(|(&(a, b, _), &r)| Capsule { start: a.as_vec3(), end: b.as_vec3(), radius_mm: r as f32 })
                .collect(),
            head: posed.head.map(|(c, r)| (c.as_vec3(), r as f32)).or_else(|| marker_head(f)),
        });
    }
    Ok(FittedSkeleton { subject: Arc::clone(subject), joint_names: joints.iter().map(|j| j.name.clone()).collect(), poses, frames })
}
