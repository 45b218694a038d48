//! Rigid marker offsets (§4.3.5, beyond the paper's spheres), refined by alternation.
//!
//! The global fit of §3.1.4 binds each marker to a sphere around its joint. Spheres leave a
//! segment's turn about its own bone free (a forearm's pronation, a thigh's twist), so the postures
//! it gives turn segments about their bones from frame to frame, and a marker's offset measured in
//! its segment's frame spreads over tens of millimetres although the marker is fixed on the body.
//! Capture needs offsets it can trust: they predict where an unseen marker is.
//!
//! In: the calibrated skeleton, the gym trajectories, the marker model and the per-frame postures of
//! the global fit. Out: the same with each marker's rigid offset and spread re-estimated, and the
//! postures re-fitted to rigid targets. Each round (1) fits every frame to the markers as rigid
//! points at the current offsets, warm-started from the frame's posture, then (2) re-measures each
//! offset as the per-axis median over frames of the marker in its segment's frame, in both the
//! label joint's frame and its parent's, keeping the steadier. This is block-coordinate descent on
//! one cost (Σ |marker − model point|²), so each round can only lower it.

use glam::DVec3;

use crate::engine::calibration::{median, MarkerModel};
use crate::engine::fitting::{FitConfig, FitError, Fitter, Target};
use crate::engine::kinematics::{forward_kinematics_into, JointFrames};
use crate::engine::skeleton::{Pose, Skeleton};
use crate::engine::trajectories::Trajectories;

/// Refine `markers`' rigid offsets (and `poses`) in `rounds` rounds. `markers[m]` belongs to
/// trajectory marker m. `progress(done, total)` may return false to stop early.
pub fn refine_rigid_offsets(
    skeleton: &Skeleton,
    trajectories: &Trajectories,
    markers: &mut [MarkerModel],
    poses: &mut [Option<Pose>],
    rounds: usize,
    fit: &FitConfig,
    progress: &mut dyn FnMut(usize, usize) -> bool,
) -> Result<(), FitError> {
    let label_joint: Vec<Option<usize>> = markers.iter().map(|m| skeleton.joint_index(&m.joint)).collect();
    let mut segment: Vec<Option<usize>> = markers.iter().map(|m| skeleton.joint_index(&m.segment_joint)).collect();
    let mut offsets: Vec<DVec3> = markers.iter().map(|m| DVec3::from_array(m.offset_in_segment_mm)).collect();
    let mut fitter = Fitter::new(skeleton, &skeleton.full_mask())?;
    let mut frames = JointFrames::default();
    let mut targets = Vec::new();
    let frame_count = poses.len();
    let total = rounds * frame_count;
    for round in 0..rounds {
        for (f, pose) in poses.iter_mut().enumerate() {
            if f % 256 == 0 && !progress(round * frame_count + f, total) {
                return Ok(());
            }
            let Some(pose) = pose else { continue };
            targets.clear();
            for m in 0..markers.len() {
                if let (Some(s), Some(j)) = (trajectories.get(f, m), segment[m]) {
                    targets.push(Target::rigid(j, offsets[m], s.position));
                }
            }
            if targets.len() >= 6 {
                fitter.fit(&targets, pose, fit)?;
            }
        }
        // Offsets in the label joint's frame and in its parent's, and distances to the label joint.
        let mut own: Vec<Vec<DVec3>> = vec![Vec::new(); markers.len()];
        let mut distances: Vec<Vec<f64>> = vec![Vec::new(); markers.len()];
        let mut parent: Vec<Vec<DVec3>> = vec![Vec::new(); markers.len()];
        for (f, pose) in poses.iter().enumerate() {
            let Some(pose) = pose else { continue };
            if forward_kinematics_into(skeleton, pose, &mut frames).is_err() {
                continue;
            }
            for m in 0..markers.len() {
                let (Some(s), Some(j)) = (trajectories.get(f, m), label_joint[m]) else { continue };
                own[m].push(frames.rotations[j].inverse() * (s.position - frames.positions[j]));
                distances[m].push((s.position - frames.positions[j]).length());
                if let Some(p) = skeleton.joints()[j].parent {
                    parent[m].push(frames.rotations[p].inverse() * (s.position - frames.positions[p]));
                }
            }
        }
        for (m, model) in markers.iter_mut().enumerate() {
            let Some(j) = label_joint[m] else { continue };
            let (own_offset, own_spread) = median_offset(&own[m]);
            let (parent_offset, parent_spread) = median_offset(&parent[m]);
            let (joint, offset, spread) = match skeleton.joints()[j].parent {
                Some(p) if parent_spread < own_spread => (p, parent_offset, parent_spread),
                _ => (j, own_offset, own_spread),
            };
            if !spread.is_finite() {
                continue;
            }
            segment[m] = Some(joint);
            offsets[m] = offset;
            model.segment_joint = skeleton.joints()[joint].name.clone();
            model.offset_in_segment_mm = offset.to_array();
            model.offset_spread_mm = spread;
            // The sphere the refined postures put the marker on (§3.1.4's model, kept consistent).
            let d = std::mem::take(&mut distances[m]);
            let radius = median(&mut d.clone());
            model.sphere_radius_mm = radius;
            model.sphere_spread_mm = median(&mut d.iter().map(|x| (x - radius).abs()).collect::<Vec<_>>());
        }
    }
    progress(total, total);
    Ok(())
}

/// Per-axis median and the RMS distance from it; (0, ∞) for no samples.
pub(crate) fn median_offset(samples: &[DVec3]) -> (DVec3, f64) {
    if samples.is_empty() {
        return (DVec3::ZERO, f64::INFINITY);
    }
    let axis = |pick: fn(&DVec3) -> f64| median(&mut samples.iter().map(pick).collect::<Vec<_>>());
    let centre = DVec3::new(axis(|p| p.x), axis(|p| p.y), axis(|p| p.z));
    let rms = (samples.iter().map(|p| (*p - centre).length_squared()).sum::<f64>() / samples.len() as f64).sqrt();
    (centre, rms)
}
