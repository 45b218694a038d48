//! Background jobs: tracking and capture jobs on the demo take give the same trajectories as the batch
//! tracker, a cancelled job stops, and a failing or panicking job becomes a message, not a crash.

use std::sync::Arc;

use skelcap::engine::take::Take;
use skelcap::engine::tracking::{track_frames, TrackingConfig};
use skelcap::engine::triangulation::undistort_all;
use skelcap::gui::jobs::{CaptureJob, Job, JobOutcome, Progress, RunningJob, TrackJob};

fn demo_job() -> (TrackJob, Take, tempfile::TempDir) {
    let root = tempfile::tempdir().unwrap();
    let (dir, _) = skelcap::gui::demo::demo_take(root.path()).unwrap();
    let take = Take::load(&dir).unwrap();
    let job = TrackJob {
        take: Arc::new(take.clone()),
        undistorted: Arc::new(undistort_all(&take.cameras, &take.centroids)),
        labels: take.labels.clone(),
        config: TrackingConfig::default(),
    };
    (job, take, root)
}

#[test]
fn tracking_job_matches_the_batch_tracker_and_reports_progress() {
    let (job, take, _root) = demo_job();
    let running = RunningJob::start(Box::new(job));
    let progress = Arc::clone(&running.progress);
    let JobOutcome::Done(run) = running.wait() else { panic!("the job did not finish") };
    assert_eq!(progress.fraction(), 1.0);
    let batch = track_frames(
        &take.cameras,
        &take.centroids,
        &take.labels,
        0,
        take.frame_count(),
        take.manifest.frame_rate,
        TrackingConfig::default(),
        &mut |_, _| true,
    );
    assert_eq!(run.trajectories, batch.trajectories, "the GUI's job must be the batch command's computation");
    assert_eq!(run.points.frame_count(), take.frame_count());
    assert_eq!(run.status.len(), take.frame_count());
}

struct Panics;
impl Job for Panics {
    fn name(&self) -> String {
        "Panicking".into()
    }
    fn run(self: Box<Self>, _progress: &Progress) -> JobOutcome {
        let v: Vec<u8> = Vec::new();
        JobOutcome::Done(Box::new(unreachable_with(&v)))
    }
}

fn unreachable_with(v: &[u8]) -> skelcap::gui::session::RunResult {
    panic!("index {} out of range", v.len() + 3)
}

#[test]
fn cancel_failure_and_panic_are_outcomes() {
    let (job, _, _root) = demo_job();
    let progress = Progress::default();
    progress.cancel();
    assert!(matches!(Box::new(job).run(&progress), JobOutcome::Cancelled));

    let (mut job, _, _root2) = demo_job();
    job.labels.clear();
    match RunningJob::start(Box::new(job)).wait() {
        JobOutcome::Failed(m) => assert!(m.starts_with("no first-frame labels"), "{m}"),
        other => panic!("{other:?}"),
    }
    match RunningJob::start(Box::new(Panics)).wait() {
        JobOutcome::Failed(m) => assert_eq!(m, "internal error: index 3 out of range"),
        other => panic!("{other:?}"),
    }
}

fn demo_capture_job() -> (CaptureJob, Take, tempfile::TempDir) {
    let root = tempfile::tempdir().unwrap();
    let (dir, _) = skelcap::gui::demo::demo_take(root.path()).unwrap();
    let subject = skelcap::gui::demo::demo_subject(root.path()).unwrap();
    let take = Take::load(&dir).unwrap();
    let job = CaptureJob {
        take: Arc::new(take.clone()),
        subject: Arc::new(skelcap::engine::subject::Subject::load(&subject).unwrap()),
        labels: take.labels.clone(),
        config: skelcap::engine::capture::CaptureConfig::default(),
    };
    (job, take, root)
}

#[test]
fn capture_job_can_be_cancelled_and_unknown_markers_are_a_message() {
    let (job, _, _root) = demo_capture_job();
    let running = RunningJob::start(Box::new(job));
    running.progress.cancel();
    assert!(matches!(running.wait(), JobOutcome::Cancelled));

    let (mut job, _, _root2) = demo_capture_job();
    job.labels[0].marker = "NOPE".into();
    match RunningJob::start(Box::new(job)).wait() {
        JobOutcome::Failed(m) => assert!(m.contains("marker `NOPE` is not in the subject's marker model"), "{m}"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn capture_job_matches_the_batch_capture_and_poses_every_frame() {
    let (job, take, _root) = demo_capture_job();
    let subject = Arc::clone(&job.subject);
    let running = RunningJob::start(Box::new(job));
    let progress = Arc::clone(&running.progress);
    let JobOutcome::Done(run) = running.wait() else { panic!("the capture job did not finish") };
    assert_eq!(progress.fraction(), 1.0);
    let batch = skelcap::engine::capture::capture_frames(
        &subject,
        &take.cameras,
        &take.centroids,
        &take.labels,
        0,
        take.frame_count(),
        take.manifest.frame_rate,
        skelcap::engine::capture::CaptureConfig::default(),
        &mut |_, _| true,
    )
    .unwrap();
    assert_eq!(run.trajectories, batch.trajectories, "the GUI's job must be the capture command's computation");
    let skeleton = run.skeleton.as_ref().unwrap();
    assert_eq!(skeleton.frames.len(), take.frame_count());
    let fk = skelcap::engine::kinematics::forward_kinematics(&subject.skeleton, &batch.poses[100]).unwrap();
    assert_eq!(skeleton.frames[100].joints[5], Some(fk.positions[5].as_vec3()));
}
