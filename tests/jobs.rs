//! Background jobs: tracking, capture and calibrate jobs on the demo take give the same results as
//! the batch commands' engine calls, a cancelled job stops, and a failing or panicking job becomes a
//! message, not a crash.

use std::sync::Arc;

use skelcap::gui::jobs::{CalibrateJob, CaptureJob, Job, JobOutcome, Progress, RunningJob, TrackJob};
use skelcap_engine::io::take::{FrameRange, Take};
use skelcap_engine::stereo::triangulation::undistort_all;
use skelcap_engine::tracking::{track_frames, TrackingConfig};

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
        take.frames(&take.labels, FrameRange { start: 0, end: take.frame_count() }),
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
        subject: Arc::new(skelcap_engine::calibration::subject::Subject::load(&subject).unwrap()),
        labels: take.labels.clone(),
        config: skelcap_engine::capture::CaptureConfig::default(),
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
    let batch = skelcap_engine::capture::capture_frames(
        &subject,
        take.frames(&take.labels, FrameRange { start: 0, end: take.frame_count() }),
        skelcap_engine::capture::CaptureConfig::default(),
        &mut |_, _| true,
    )
    .unwrap();
    assert_eq!(run.trajectories, batch.trajectories, "the GUI's job must be the capture command's computation");
    let skeleton = run.skeleton.as_ref().unwrap();
    assert_eq!(skeleton.frames.len(), take.frame_count());
    let fk = skelcap_engine::skeleton::kinematics::forward_kinematics(&subject.skeleton, &batch.poses[100]).unwrap();
    assert_eq!(skeleton.frames[100].joints[5], Some(fk.positions[5].as_vec3()));
    assert_eq!(skeleton.poses, batch.poses, "the BVH export writes the capture's own poses");
    assert_eq!(run.report.inventory.as_ref(), Some(&batch.inventory), "the report's inventory is the command's");
    assert_eq!(run.marker_views.as_ref(), Some(&batch.views));

    // Each observed marker's recorded views are its own: as many as its sample says, and the
    // marker, projected into each view's camera, lands on that view's raw centroid.
    let (mut checked, mut worst_px, mut errors) = (0usize, 0.0f64, Vec::new());
    for f in 0..take.frame_count() {
        for (m, sample) in batch.trajectories.frame(f).iter().enumerate() {
            let s = sample.unwrap();
            let views = batch.views.views(f, m);
            if s.ident == skelcap_engine::io::trajectories::Ident::Predicted {
                assert!(views.is_empty(), "frame {f} marker {m}: a predicted marker has views");
                continue;
            }
            assert_eq!(views.len(), s.views as usize, "frame {f} marker {m}");
            if s.source == skelcap_engine::io::trajectories::Source::Bound {
                continue; // moved onto its joint sphere, off its rays
            }
            for &(c, i) in views {
                assert!(take.centroids.frame_range(f).contains(&(i as usize)), "frame {f}: centroid {i} is another frame's");
                let px = take.cameras[c as usize].project(s.position).unwrap();
                let e = (px - take.centroids.point(i as usize)).length();
                worst_px = worst_px.max(e);
                errors.push(e);
                checked += 1;
            }
        }
    }
    errors.sort_by(f64::total_cmp);
    let median = errors[errors.len() / 2];
    eprintln!("{checked} marker views checked: median {median:.3} px, worst {worst_px:.2} px");
    assert!(checked > 40_000, "only {checked} views");
    assert!(median < 0.5 && worst_px < 2.5, "median {median:.3} px, worst {worst_px:.2} px");
}

fn demo_calibrate_job(frames: Option<usize>) -> (CalibrateJob, Take, tempfile::TempDir) {
    let root = tempfile::tempdir().unwrap();
    let (dir, _) = skelcap::gui::demo::demo_take(root.path()).unwrap();
    let take = Take::load(&dir).unwrap();
    let job = CalibrateJob {
        take: Arc::new(take.clone()),
        labels: take.labels.clone(),
        frames,
        config: skelcap_engine::calibration::TakeCalibrationConfig::default(),
    };
    (job, take, root)
}

#[test]
fn calibrate_job_is_the_command_and_its_subject_captures() {
    use skelcap_engine::calibration::{calibrate_take, TakeCalibrationConfig};
    use skelcap_engine::io::take::FrameRange;
    let (job, take, _root) = demo_calibrate_job(Some(120));
    let running = RunningJob::start(Box::new(job));
    let progress = Arc::clone(&running.progress);
    let JobOutcome::Done(run) = running.wait() else { panic!("the calibrate job did not finish") };
    assert_eq!((progress.fraction(), progress.stage().as_str()), (1.0, "done"));
    assert!(run.calibrated);
    assert_eq!(run.report.command, "calibrate");
    assert_eq!(run.trajectories.frame_count(), 120);
    let fitted = run.skeleton.as_ref().unwrap();
    assert_eq!((fitted.frames.len(), fitted.poses.len()), (120, 120));
    let subject = &fitted.subject;
    assert_eq!(subject.file.frames, [0, 120]);
    // The command's computation, and its subject file, exactly.
    let batch =
        calibrate_take(&take, &take.labels, FrameRange { start: 0, end: 120 }, &TakeCalibrationConfig::default(), &mut |_, _, _| true)
            .unwrap();
    assert_eq!(subject.file.markers, batch.calibration.markers);
    assert_eq!(subject.file.marker_residual_rms_mm, batch.marker_residual_rms_mm);
    assert_eq!(run.trajectories, batch.run.trajectories);
    assert_eq!(fitted.poses, batch.calibration.filled_poses());
    let located = subject.file.joint_fits.iter().filter(|f| f.method.is_located()).count();
    assert_eq!(located, 13, "key joints located on 120 frames");

    // It feeds a capture job like a subject file does.
    let capture = CaptureJob {
        take: Arc::new(take.clone()),
        subject: Arc::clone(subject),
        labels: take.labels.clone(),
        config: skelcap_engine::capture::CaptureConfig::default(),
    };
    let JobOutcome::Done(captured) = RunningJob::start(Box::new(capture)).wait() else {
        panic!("capture with the calibrated subject failed")
    };
    assert_eq!(captured.trajectories.frame_count(), take.frame_count());
    assert!(Arc::ptr_eq(&captured.skeleton.as_ref().unwrap().subject, subject));
}

#[test]
fn calibrate_job_can_be_cancelled_and_errors_are_messages() {
    let (job, _, _root) = demo_calibrate_job(None);
    let running = RunningJob::start(Box::new(job));
    running.progress.cancel();
    assert!(matches!(running.wait(), JobOutcome::Cancelled));

    let (mut job, _, _root2) = demo_calibrate_job(None);
    job.labels.clear();
    match RunningJob::start(Box::new(job)).wait() {
        JobOutcome::Failed(m) => assert!(m.starts_with("no first-frame labels"), "{m}"),
        other => panic!("{other:?}"),
    }
    let (mut job, _, _root3) = demo_calibrate_job(Some(5000));
    job.labels[0].joint = "no_such_joint".into();
    match RunningJob::start(Box::new(job)).wait() {
        JobOutcome::Failed(m) => assert!(m.ends_with("frames 0..5000 is outside the take's 600 frames"), "{m}"),
        other => panic!("{other:?}"),
    }
    let (mut job, _, _root4) = demo_calibrate_job(Some(60));
    job.labels[0].joint = "no_such_joint".into();
    match RunningJob::start(Box::new(job)).wait() {
        JobOutcome::Failed(m) => assert!(
            m.contains("calibration: marker `LFHD` is labeled with joint `no_such_joint`, which the skeleton template lacks"),
            "{m}"
        ),
        other => panic!("{other:?}"),
    }
}
