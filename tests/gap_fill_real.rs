//! Gap fill measured on real marker data: gaps of 10, 30 and 60 frames cut into real labelled
//! trajectories, filled by each method, and the RMS distance of the fill from the samples cut out.
//!
//! - CMU 135_02 (karate, 120 Hz, 5,202 frames, every sample present): the head's LFHD (its
//!   headband's other three markers are a rigid cluster; pattern donor RFHD) and the left wrist's
//!   LWRA (the fastest markers of a kata; pattern donor LWRB across the wrist bar), each gap cut
//!   at 20 places spread over the take.
//! - Rajagopal's walk.trc (100 Hz, 238 frames): R.SH1 of the right shank's plate of four markers
//!   (rigid cluster R.SH2-4, pattern donor R.SH2), each gap at 2 places.
//! - The skeleton fill on the demo clip (the take's first 600 frames, `assets/clips`) with the
//!   demo subject: the clip's points, the marker cut out, captured as 3-D input, so the pose of
//!   each gap frame is fitted without the marker; the fill is that pose's point of the marker.
//!
//! Measured 2026-12-22 (mm RMS; the tables below hold every figure): on the karate, the headband
//! carries LFHD within 0.9 mm for gaps of 10, 30 and 60 frames, where the spline is 1.4, 12.5 and
//! 33.8 mm and the pattern of RFHD 3.7, 15.5, 34.5; the thorax's four other markers carry STRN
//! within 2.6, 6.6, 9.5 mm (it breathes, and RBAC rides the scapula); the wrist, which no rigid
//! cluster of three carries, is best by spline over 10 frames (6.0 mm) and by the pattern of
//! LWRB over 30 and 60 (36.4, 62.7). The walking shank's plate carries R.SH1 within 1.4, 2.3,
//! 2.3 mm (spline 2.7, 7.6, 36.0; the pattern of one plate marker 10.8, 29.7, 42.3: the shank
//! turns in swing). The skeleton fill on the clip: LFHD 1.2-1.5 mm, STRN 4.8-5.3,
//! LWRA 17-19 (the fitted wrist without its marker), at any gap length.

mod cli;

use glam::DVec3;
use skelcap_engine::edit::{apply_edit, Edit, EditContext, FillMethod, FrameSpan, SkeletonMotion};
use skelcap_engine::io::c3d::C3dPoints;
use skelcap_engine::io::trajectories::{Ident, MarkerSample, Source, Trajectories};

const GAPS: [usize; 3] = [10, 30, 60];
const PLACES: usize = 20;

fn trajectories_of(points: &C3dPoints) -> Trajectories {
    let mut t = Trajectories::new(points.labels.clone(), 0, points.frame_count, points.frame_rate);
    for f in 0..points.frame_count {
        for m in 0..points.labels.len() {
            if let Some(p) = points.position(f, m) {
                t.set(f, m, Some(MarkerSample { position: p, source: Source::Trinocular, ident: Ident::Tracked, views: 3 }));
            }
        }
    }
    t
}

/// Gaps of `len` frames at `places` places spread over `frames` frames (`margin` frames kept clear
/// at each end, and at least one frame between two gaps): their start frames.
fn gap_starts(frames: usize, len: usize, places: usize, margin: usize) -> Vec<usize> {
    let stride = (frames - 2 * margin) / places;
    assert!(stride > len, "gaps of {len} frames at {places} places do not fit in {frames} frames");
    (0..places).map(|k| margin + k * stride).collect()
}

/// RMS (mm) of `method`'s fill of `marker` in `cut` (the trajectories with the gaps `starts` of
/// `len` frames cut out) against the samples of `truth`; every cut frame must be filled.
fn fill_rms(
    truth: &Trajectories,
    cut: &Trajectories,
    marker: &str,
    starts: &[usize],
    len: usize,
    method: &FillMethod,
    context: &EditContext,
) -> f64 {
    let mut filled = cut.clone();
    let (m, tm) = (filled.marker_index(marker).unwrap(), truth.marker_index(marker).unwrap());
    let (mut sq, mut n) = (0.0, 0usize);
    for &start in starts {
        let edit = Edit::Fill { marker: marker.into(), frames: FrameSpan::new(start, start + len), method: method.clone() };
        let out = apply_edit(&mut filled, &edit, context).unwrap();
        assert_eq!((out.filled, out.unfilled), (len, 0), "{marker} at {start}, {}", method.describe());
        for f in start..start + len {
            sq += filled.get(f, m).unwrap().position.distance_squared(truth.get(f, tm).unwrap().position);
            n += 1;
        }
    }
    (sq / n as f64).sqrt()
}

/// `truth` with `marker` cut out of the gaps `starts` of `len` frames.
fn cut(truth: &Trajectories, marker: &str, starts: &[usize], len: usize) -> Trajectories {
    let mut t = truth.clone();
    let m = t.marker_index(marker).unwrap();
    for &start in starts {
        for f in start..start + len {
            t.set(f, m, None);
        }
    }
    t
}

fn names(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| s.to_string()).collect()
}

/// (marker, pattern donor, rigid cluster of its segment's other markers or none).
const TARGETS: [(&str, &str, &[&str]); 3] =
    [("LFHD", "RFHD", &["RFHD", "LBHD", "RBHD"]), ("STRN", "CLAV", &["C7", "T10", "CLAV", "RBAC"]), ("LWRA", "LWRB", &[])];

/// Measured 2026-12-22, mm RMS over every cut frame: per target (`TARGETS`) and gap length
/// (`GAPS`), spline, pattern and rigid body (none for LWRA: its forearm has two other markers).
/// The tests allow 10% more (+0.1 mm).
const KARATE_MEASURED: [[&[f64]; 3]; 3] = [
    [&[1.40, 3.70, 0.89], &[12.53, 15.51, 0.91], &[33.82, 34.53, 0.91]],
    [&[2.65, 2.50, 2.55], &[13.47, 8.16, 6.61], &[23.31, 13.32, 9.51]],
    [&[6.03, 10.58], &[50.22, 36.36], &[123.09, 62.74]],
];
/// The same on the demo clip, with the skeleton fill first.
const CLIP_MEASURED: [[&[f64]; 3]; 3] = [
    [&[1.18, 0.86, 0.20, 0.37], &[1.35, 2.17, 0.48, 0.30], &[1.51, 4.25, 0.97, 0.32]],
    [&[5.34, 0.31, 0.25, 0.21], &[5.11, 1.74, 0.94, 0.72], &[4.83, 3.87, 1.63, 1.13]],
    [&[17.20, 1.04, 0.57], &[18.98, 3.59, 3.22], &[18.50, 5.63, 9.13]],
];

/// The walk's shank plate (R.SH1), per gap length: spline, pattern, rigid body.
const WALK_MEASURED: [&[f64]; 3] = [&[2.69, 10.81, 1.38], &[7.55, 29.70, 2.28], &[35.96, 42.28, 2.33]];

fn check(what: &str, rms: &[f64], measured: &[f64]) {
    assert_eq!(rms.len(), measured.len());
    for (k, (value, was)) in rms.iter().zip(measured).enumerate() {
        assert!(*value <= was * 1.1 + 0.1, "{what}, method {k}: {value:.2} mm RMS, {was:.2} measured");
    }
}

#[test]
fn gap_fill_of_real_karate_markers_against_the_samples_cut() {
    let Some(path) = cli::shared_c3d("cmu/135_02.c3d") else { return };
    let truth = trajectories_of(&C3dPoints::read(&path).unwrap());
    let context = EditContext::default();
    for (target, (marker, donor, cluster)) in TARGETS.iter().enumerate() {
        for (g, len) in GAPS.into_iter().enumerate() {
            let starts = gap_starts(truth.frame_count(), len, PLACES, 100);
            let t = cut(&truth, marker, &starts, len);
            let mut methods = vec![FillMethod::Spline, FillMethod::Pattern { donor: donor.to_string() }];
            if !cluster.is_empty() {
                methods.push(FillMethod::RigidBody { cluster: names(cluster) });
            }
            let rms: Vec<f64> = methods.iter().map(|method| fill_rms(&truth, &t, marker, &starts, len, method, &context)).collect();
            eprintln!("karate {marker} gap {len:2} x {PLACES}: spline / pattern / rigid body {rms:.2?} mm RMS");
            check(&format!("karate {marker} gap {len}"), &rms, KARATE_MEASURED[target][g]);
            if *marker == "LFHD" {
                assert!(rms[2] < 1.5, "the headband carries LFHD within {:.2} mm RMS over {len} frames", rms[2]);
            }
        }
    }
}

/// The skeleton fill against the others, on the demo clip, each gap length cut at 4 places.
#[test]
fn skeleton_fill_of_the_demo_clip_against_the_samples_cut() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let points = C3dPoints::read(&root.join("assets/clips/135_02_clip.c3d")).unwrap();
    let subject = skelcap_engine::calibration::subject::Subject::load(&root.join("assets/subjects/demo_subject.json")).unwrap();
    let truth = trajectories_of(&points);
    let labels = skelcap::commands::capture::labels_from_c3d(&points, &subject, 0);
    for (target, (marker, donor, cluster)) in TARGETS.into_iter().enumerate() {
        for (g, len) in GAPS.into_iter().enumerate() {
            let starts = gap_starts(points.frame_count, len, 4, 100);
            let p = points.point_index(marker).unwrap();
            let in_gap = |f: usize| starts.iter().any(|&s| (s..s + len).contains(&f));
            // The capture sees the clip's points without the marker in the gaps: each gap
            // frame's pose is fitted to the other markers.
            let frame_points = |f: usize| -> Vec<DVec3> {
                points.frame(f).iter().enumerate().filter(|&(i, q)| q.is_finite() && !(i == p && in_gap(f))).map(|(_, q)| *q).collect()
            };
            let input = skelcap_engine::io::take::PointFrames {
                points: &frame_points,
                labels: &labels,
                range: skelcap_engine::io::take::FrameRange { start: 0, end: points.frame_count },
                frame_rate: points.frame_rate,
            };
            let run =
                skelcap_engine::capture::capture_points(&subject, input, skelcap_engine::capture::CaptureConfig::default(), &mut |_, _| {
                    true
                })
                .unwrap();
            let captured = cut(&run.trajectories, marker, &starts, len);
            let context = EditContext { skeleton: Some(SkeletonMotion { subject: &subject, poses: &run.poses }) };
            let skeleton = fill_rms(&truth, &captured, marker, &starts, len, &FillMethod::Skeleton, &context);
            let t = cut(&truth, marker, &starts, len);
            let mut methods = vec![FillMethod::Spline, FillMethod::Pattern { donor: donor.to_string() }];
            if !cluster.is_empty() {
                methods.push(FillMethod::RigidBody { cluster: names(cluster) });
            }
            let rms: Vec<f64> =
                methods.iter().map(|method| fill_rms(&truth, &t, marker, &starts, len, method, &EditContext::default())).collect();
            eprintln!("clip {marker} gap {len:2} x 4: skeleton {skeleton:.2}, spline / pattern / rigid body {rms:.2?} mm RMS");
            let all: Vec<f64> = std::iter::once(skeleton).chain(rms).collect();
            check(&format!("clip {marker} gap {len}"), &all, CLIP_MEASURED[target][g]);
        }
    }
}

/// Walking (Rajagopal et al. 2016's walk.trc, 100 Hz, 238 frames): R.SH1 of the right shank's
/// plate of four, its three mates the rigid cluster, R.SH2 the pattern donor; each gap length at
/// 2 places.
#[test]
fn gap_fill_of_a_walking_shank_plate() {
    let Some(path) = cli::shared_data("trc/rajagopal/walk.trc") else { return };
    let truth = trajectories_of(&skelcap_engine::io::trc::read(&path, skelcap_engine::io::trc::UpAxis::Y).unwrap());
    let context = EditContext::default();
    let methods = [
        FillMethod::Spline,
        FillMethod::Pattern { donor: "R.SH2".into() },
        FillMethod::RigidBody { cluster: names(&["R.SH2", "R.SH3", "R.SH4"]) },
    ];
    for (g, len) in GAPS.into_iter().enumerate() {
        let starts = gap_starts(truth.frame_count(), len, 2, 20);
        let t = cut(&truth, "R.SH1", &starts, len);
        let rms: Vec<f64> = methods.iter().map(|method| fill_rms(&truth, &t, "R.SH1", &starts, len, method, &context)).collect();
        eprintln!("walk R.SH1 gap {len:2} x 2 at {starts:?}: spline / pattern / rigid body {rms:.2?} mm RMS");
        check(&format!("walk R.SH1 gap {len}"), &rms, WALK_MEASURED[g]);
    }
}
