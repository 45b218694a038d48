//! Forced exchanges (issue 20): real karate (CMU 135_02) filmed through the ring of 8, the
//! subject calibrated on frames 0..1200 and frames 1200..2400 captured; at several frames of the
//! capture, the identities of two markers are exchanged in the capture's memory
//! ([`Capture::exchange_tracks`]), as a tracker whose tracks crossed would leave them. The
//! capture must repair the exchange on its own: the test counts the frames from the exchange until
//! each marker is again on its own true trajectory (nearer its own truth than the other's) and
//! stays there for the rest of the window.
//!
//! Pairs: the left foot's toe and fifth metatarsal (LTOE, LMT5: the pair that exchanged for
//! hundreds of frames on other motions), and the front and back head markers of each side
//! exchanged left for right (LFHD with RFHD, LBHD with RBHD: the mirror every pairwise distance
//! keeps).

mod cli;
use cli::{shared_c3d, skelcap};

use skelcap_engine::calibration::subject::Subject;
use skelcap_engine::capture::{Capture, CaptureConfig};
use skelcap_engine::io::take::Take;
use skelcap_sim::evaluate::Truth;

/// Frames after an exchange within which a marker pair must be repaired, and that it must then
/// stay right for: one second at the take's 120 Hz.
const WINDOW_FRAMES: usize = 120;

/// For each exchange frame (index into the take), how many frames from it on still carried the
/// exchange, the last of them within the first half of the window (`None`: still exchanged after
/// that). A repair within the exchange's own frame is 0. The capture must also have noticed the
/// exchange in that frame (a decision about one of the two markers): an exchange it never
/// noticed would be no test.
fn repair_frames(take: &Take, subject: &Subject, truth: &Truth, a: &str, b: &str, at: &[usize]) -> Vec<Option<usize>> {
    let index = |name: &str| subject.marker_index(name).unwrap_or_else(|| panic!("{name} not in the subject"));
    let truth_index = |name: &str| truth.marker_names.iter().position(|n| n == name).unwrap();
    let (ma, mb, ta, tb) = (index(a), index(b), truth_index(a), truth_index(b));
    at.iter()
        .map(|&exchange_at| {
            let (mut capture, _) =
                Capture::start(subject, &take.cameras, &take.labels, &take.centroids, 0, CaptureConfig::default()).unwrap();
            // Frames after the exchange where either marker is off its own trajectory.
            let mut last_wrong: Option<usize> = None;
            let mut wrong_before = 0;
            let mut noticed = Vec::new();
            for frame in 1..(exchange_at + WINDOW_FRAMES).min(truth.frame_count) {
                if frame == exchange_at {
                    capture.exchange_tracks(ma, mb);
                }
                let out = capture.push_frame(&take.centroids, frame);
                if frame == exchange_at {
                    noticed = out.decisions.iter().filter(|d| d.marker == a || d.marker == b).map(|d| d.kind).collect();
                }
                let (Some(true_a), Some(true_b)) = (truth.position(frame, ta), truth.position(frame, tb)) else { continue };
                let right = |m: usize, own: glam::DVec3, other: glam::DVec3| {
                    let p = out.samples[m].position;
                    p.distance(own) < p.distance(other)
                };
                let wrong = !(right(ma, true_a, true_b) && right(mb, true_b, true_a));
                if wrong && frame < exchange_at {
                    wrong_before += 1;
                }
                if wrong && frame >= exchange_at {
                    last_wrong = Some(frame - exchange_at);
                }
            }
            assert_eq!(wrong_before, 0, "{a}/{b} were already exchanged before frame {exchange_at}");
            assert!(!noticed.is_empty(), "{a}/{b}: the capture did not notice the exchange at frame {exchange_at}");
            eprintln!("{a}/{b} at frame {exchange_at}: {noticed:?}");
            match last_wrong {
                None => Some(0),
                Some(f) if f + 1 < WINDOW_FRAMES / 2 => Some(f + 1),
                Some(_) => None,
            }
        })
        .collect()
}

/// Film `gym` and `take` frames of `file` through the ring of 8, calibrate on the first, and force
/// each pair's exchange at frames `at` of the second; the pairs that were not repaired.
fn forced_exchanges(file: &str, gym: &str, take_frames: &str, at: &[usize]) -> Option<Vec<String>> {
    let c3d = shared_c3d(file)?;
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).display().to_string();
    let c3d = c3d.display().to_string();
    for (take, truth, frames) in [("gym", "gym_truth", gym), ("take", "take_truth", take_frames)] {
        skelcap(&["simulate", "--c3d", &c3d, "--out", &p(take), "--truth", &p(truth), "--rig", "ring8", "--seed", "1", "--frames", frames]);
    }
    skelcap(&["calibrate", &p("gym"), "-o", &p("subject.json"), "--out-dir", &p("cal")]);
    let take = Take::load(&dir.path().join("take")).unwrap();
    let subject = Subject::load(&dir.path().join("subject.json")).unwrap();
    let truth = Truth::read(&dir.path().join("take_truth")).unwrap();
    let mut failures = Vec::new();
    for (a, b) in [("LTOE", "LMT5"), ("RTOE", "RMT5"), ("LFHD", "RFHD"), ("LBHD", "RBHD")] {
        let frames = repair_frames(&take, &subject, &truth, a, b, at);
        eprintln!("{file}: {a}/{b} exchanged at frames {at:?}: still exchanged for {frames:?} frames");
        if frames.iter().any(|f| f.is_none()) {
            failures.push(format!("{a}/{b}: {frames:?}"));
        }
    }
    Some(failures)
}

/// Karate (CMU 135_02): calibrated on frames 0..1200, exchanges in 1200..2400 at stances, kicks
/// and turns. Measured: 15 of 16 exchanges repaired within their own frame, the right foot's at
/// frame 900 one frame later.
#[test]
fn exchanged_karate_toe_and_mirrored_head_markers_are_repaired() {
    let Some(failures) = forced_exchanges("cmu/135_02.c3d", "0..1200", "1200..2400", &[150, 400, 650, 900]) else { return };
    assert!(failures.is_empty(), "exchanges not repaired within {} frames: {failures:?}", WINDOW_FRAMES / 2);
}

/// The HDM05 breakdance, where the feet's markers exchanged for hundreds of frames before the
/// marker set's segments reached calibration: calibrated on frames 0..2960, exchanges in
/// 2960..3560 (floor work, feet in the air). Measured: every exchange repaired within its own
/// frame (0 frames).
#[test]
fn exchanged_breakdance_toe_and_mirrored_head_markers_are_repaired() {
    let Some(failures) = forced_exchanges("hdm05/HDM_bd_05-01_01_120.c3d", "0..2960", "2960..3560", &[100, 250, 400]) else { return };
    assert!(failures.is_empty(), "exchanges not repaired within {} frames: {failures:?}", WINDOW_FRAMES / 2);
}
