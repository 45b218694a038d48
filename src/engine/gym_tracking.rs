//! Tracking a long gym take for calibration: the skeleton-free tracker (§3.1.1) run in segments,
//! each restarted with labels carried over from the previous one, so that a marker lost for a
//! while is found again instead of being lost for the rest of the take.
//!
//! In: cameras, centroids, the first-frame labels, a frame range. Out: one [`TrackRun`] over the
//! range. The paper tracks the gym "in independent sequences, each one involving only the motion
//! of one limb" and lets the user "reattach some markers ... if they become lost"; here the
//! reattaching is automatic: at each restart, a lost marker's position is carried from where it
//! was last seen by the rigid motion of the markers that kept a constant distance to it (its
//! segment-mates), and the tracker's label assignment (one marker per point, within the label
//! gate) picks it up if a reconstructed point is there.

use glam::DVec3;

use crate::engine::camera::Camera;
use crate::engine::centroids::Centroids;
use crate::engine::joint_localisation::register;
use crate::engine::labels::Label;
use crate::engine::tracking::{track_frames, TrackRun, TrackingConfig};

/// Segmenting of a gym take.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GymTrackingConfig {
    pub tracking: TrackingConfig,
    /// Frames per tracking segment: short enough that a lost marker comes back soon, long enough
    /// that the rigidity statistics are reliable. 120 frames is one second at 120 Hz.
    pub segment_frames: usize,
    /// Largest standard deviation (mm) of a marker's distance to a neighbour for that neighbour to
    /// carry it. A thigh marker has one segment-mate (the knee marker) and needs three carriers:
    /// at 3 mm the skeleton-driven gym lost RTHI for its last 2,876 frames, so the right knee and
    /// ankle were located from 6,784 frames (and the ankle 27.6 mm off); at 8 mm the pelvis
    /// markers nearest the hip also carry it and it is back within a segment (9,604 frames),
    /// still with no wrong label.
    pub carrier_std_mm: f64,
    /// Frames a marker and a neighbour must have been seen together.
    pub carrier_min_frames: usize,
}

impl Default for GymTrackingConfig {
    fn default() -> Self {
        Self { tracking: TrackingConfig::default(), segment_frames: 120, carrier_std_mm: 8.0, carrier_min_frames: 30 }
    }
}

/// Track frames `start..end` in segments, reattaching lost markers at each restart.
#[allow(clippy::too_many_arguments)]
pub fn track_gym(
    cameras: &[Camera],
    centroids: &Centroids,
    labels: &[Label],
    start: usize,
    end: usize,
    frame_rate: f64,
    config: &GymTrackingConfig,
    progress: &mut dyn FnMut(usize, usize) -> bool,
) -> TrackRun {
    let n = labels.len();
    let mut whole = crate::engine::trajectories::Trajectories::new(labels.iter().map(|l| l.marker.clone()).collect(), start, end - start, frame_rate);
    let mut stats = Vec::with_capacity(end - start);
    let mut decisions = Vec::new();
    let mut seconds = 0.0;
    // Pairwise distance statistics (count, mean, M2) over frames both markers were tracked.
    let mut pair = vec![(0usize, 0.0f64, 0.0f64); n * n];
    let mut last_seen: Vec<Option<usize>> = vec![None; n];
    let mut segment_labels = labels.to_vec();
    let mut s = start;
    while s < end {
        let e = (s + config.segment_frames).min(end);
        let run = track_frames(cameras, centroids, &segment_labels, s, e, frame_rate, config.tracking, &mut |_, _| true);
        seconds += run.seconds;
        for f in 0..run.trajectories.frame_count() {
            let frame = run.trajectories.frame(f);
            for (m, sample) in frame.iter().enumerate() {
                whole.set(s - start + f, m, *sample);
                if sample.is_some() {
                    last_seen[m] = Some(s - start + f);
                }
            }
            for a in 0..n {
                let Some(pa) = frame[a] else { continue };
                for b in a + 1..n {
                    let Some(pb) = frame[b] else { continue };
                    let d = (pa.position - pb.position).length();
                    let (count, mean, m2) = &mut pair[a * n + b];
                    *count += 1;
                    let delta = d - *mean;
                    *mean += delta / *count as f64;
                    *m2 += delta * (d - *mean);
                }
            }
        }
        // Restarting frame 0 of a segment again would double it; the next segment starts at e.
        stats.extend(run.stats);
        decisions.extend(run.decisions);
        if !progress(e - start, end - start) || e >= end {
            break;
        }
        // Labels for the next segment: every marker where it is at the segment's last frame, or,
        // when lost, carried there from where it was last seen by its rigid neighbours.
        let here = e - 1 - start;
        segment_labels = (0..n)
            .filter_map(|m| {
                let position = match whole.get(here, m) {
                    Some(sample) => Some(sample.position),
                    None => carry(&whole, &pair, n, m, last_seen[m]?, here, config),
                }?;
                Some(Label { marker: labels[m].marker.clone(), joint: labels[m].joint.clone(), position })
            })
            .collect();
        // Markers that are neither seen nor carried keep their name out of this segment; the
        // tracker needs the label list in the original order, so absent ones are re-added lost.
        let mut ordered = Vec::with_capacity(n);
        for label in labels {
            match segment_labels.iter().find(|l| l.marker == label.marker) {
                Some(l) => ordered.push(l.clone()),
                None => ordered.push(Label { position: DVec3::splat(f64::MAX / 4.0), ..label.clone() }),
            }
        }
        segment_labels = ordered;
        s = e;
    }
    TrackRun { trajectories: whole, stats, decisions, seconds }
}

/// Where marker `m`, last seen at frame `seen`, is at frame `now`: its position moved by the
/// rigid motion of the neighbours whose distance to it stayed constant and that are seen at both
/// frames (at least three of them).
fn carry(
    t: &crate::engine::trajectories::Trajectories,
    pair: &[(usize, f64, f64)],
    n: usize,
    m: usize,
    seen: usize,
    now: usize,
    config: &GymTrackingConfig,
) -> Option<DVec3> {
    let was = t.get(seen, m)?.position;
    let mut carriers: Vec<(f64, usize)> = (0..n)
        .filter(|&k| k != m)
        .filter_map(|k| {
            let (count, _, m2) = pair[m.min(k) * n + m.max(k)];
            if count < config.carrier_min_frames {
                return None;
            }
            let std = (m2 / count as f64).sqrt();
            (std <= config.carrier_std_mm && t.get(seen, k).is_some() && t.get(now, k).is_some()).then_some((std, k))
        })
        .collect();
    carriers.sort_by(|a, b| a.0.total_cmp(&b.0));
    carriers.truncate(4);
    if carriers.len() < 3 {
        return None;
    }
    let before: Vec<DVec3> = carriers.iter().map(|&(_, k)| t.get(seen, k).map(|s| s.position).unwrap_or_default()).collect();
    let after: Vec<DVec3> = carriers.iter().map(|&(_, k)| t.get(now, k).map(|s| s.position).unwrap_or_default()).collect();
    let (q, x) = register(&before, &after)?;
    Some(q * was + x)
}
