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

use crate::calibration::joint_localisation::register;
use crate::calibration::marker_model::MarkerModel;
use crate::calibration::statistics::median;
use crate::io::trajectories::Trajectories;
use crate::skeleton::fitting::{FitConfig, FitError, Fitter, Target};
use crate::skeleton::kinematics::{forward_kinematics_into, JointFrames};
use crate::skeleton::{Pose, Skeleton};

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
    // Markers start on their label joint's segment when three or more are labelled to it. The
    // sphere postures of the global fit leave such a segment's own turn free (a sphere around a
    // joint says nothing of how the joint turns), so the offsets measured there spread and the
    // global fit's model puts its markers on the parent (the feet on the shank, the hands on the
    // forearm); the rigid fits below turn it by its markers, and each round then keeps the
    // steadier of the two frames again.
    for m in 0..markers.len() {
        let Some(j) = label_joint[m] else { continue };
        if label_joint.iter().filter(|&&l| l == Some(j)).count() >= 3 {
            segment[m] = Some(j);
        }
    }
    let mut offsets: Vec<DVec3> = markers.iter().map(|m| DVec3::from_array(m.offset_in_segment_mm)).collect();
    // Start from the offsets each segment's own rigid shape gives.
    for (m, shaped) in shape_offsets(skeleton, trajectories, &segment, poses).into_iter().enumerate() {
        if let Some(offset) = shaped {
            offsets[m] = offset;
        }
    }
    // Each frame's fit starts from its own posture, so frames are fitted independently: in
    // blocks (for progress and cancelling), each block shared among the cores.
    let workers = std::thread::available_parallelism().map_or(1, |n| n.get()).clamp(1, MAX_WORKERS);
    let mut fitters: Vec<Fitter> = (0..workers).map(|_| Fitter::new(skeleton, &skeleton.full_mask())).collect::<Result<_, _>>()?;
    let mut frames = JointFrames::default();
    let frame_count = poses.len();
    let total = rounds * frame_count;
    for round in 0..rounds {
        for (block, block_poses) in poses.chunks_mut(PROGRESS_BLOCK_FRAMES).enumerate() {
            let first = block * PROGRESS_BLOCK_FRAMES;
            if !progress(round * frame_count + first, total) {
                return Ok(());
            }
            let per_worker = block_poses.len().div_ceil(workers);
            let (segment, offsets) = (&segment, &offsets);
            std::thread::scope(|scope| {
                let jobs: Vec<_> = block_poses
                    .chunks_mut(per_worker)
                    .zip(fitters.iter_mut())
                    .enumerate()
                    .map(|(w, (chunk, fitter))| {
                        scope.spawn(move || -> Result<(), FitError> {
                            let mut targets = Vec::new();
                            for (i, pose) in chunk.iter_mut().enumerate() {
                                let Some(pose) = pose else { continue };
                                let f = first + w * per_worker + i;
                                targets.clear();
                                for m in 0..segment.len() {
                                    if let (Some(s), Some(j)) = (trajectories.get(f, m), segment[m]) {
                                        targets.push(Target::rigid(j, offsets[m], s.position));
                                    }
                                }
                                if targets.len() >= 6 {
                                    fitter.fit(&targets, pose, fit)?;
                                }
                            }
                            Ok(())
                        })
                    })
                    .collect();
                jobs.into_iter().try_for_each(|job| job.join().expect("a refinement worker panicked"))
            })?;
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
                own[m].push(frames.offset_in_segment(j, s.position));
                distances[m].push((s.position - frames.positions[j]).length());
                if let Some(p) = skeleton.joints()[j].parent {
                    parent[m].push(frames.offset_in_segment(p, s.position));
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

/// Frames between two progress reports (and chances to cancel) of the refinement.
const PROGRESS_BLOCK_FRAMES: usize = 512;

/// Most threads the refinement's per-frame fits use.
const MAX_WORKERS: usize = 8;

/// Rounds of [`shape_offsets`]' alternation between the segments' turns and their markers' shape.
const SHAPE_ROUNDS: usize = 3;

/// Each marker's offset in its segment's frame from the segment's own rigid shape, for the
/// refinement to start from: the sphere postures leave a segment's turn free wherever its
/// markers do not pin it (a head's 4 markers, all on spheres around the skull base, say nothing
/// of how the head is turned), so offsets measured in those frames spread as the real segment
/// turns. Per segment, its markers and the centres of its children that carry markers (the
/// elbow for the upper arm) are a rigid body: each frame's turn is the least-squares rotation
/// (Arun et al. 1987) of the body's local shape onto those points about the segment's joint
/// (the child centres' local positions are the skeleton's bones; the markers' start as seen in
/// the first frame where all are, in that frame's posture), and each marker's offset is then the
/// median of its local positions; three rounds. `None` for markers whose segment is turned in
/// fewer than a tenth of the frames (under three points).
fn shape_offsets(
    skeleton: &Skeleton,
    trajectories: &Trajectories,
    segment: &[Option<usize>],
    poses: &[Option<Pose>],
) -> Vec<Option<DVec3>> {
    let joints = skeleton.joints();
    let markers = segment.len();
    let frames: Vec<Option<JointFrames>> = poses
        .iter()
        .map(|pose| {
            let mut frames = JointFrames::default();
            pose.as_ref().and_then(|pose| forward_kinematics_into(skeleton, pose, &mut frames).ok()).map(|_| frames)
        })
        .collect();
    // Joints whose subtree carries a marker: their centres are where the data put them.
    let mut carries = vec![false; joints.len()];
    for &j in segment.iter().flatten() {
        let mut at = Some(j);
        while let Some(k) = at {
            carries[k] = true;
            at = joints[k].parent;
        }
    }
    let mut out = vec![None; markers];
    let mut segments: Vec<usize> = segment.iter().flatten().copied().collect();
    segments.sort_unstable();
    segments.dedup();
    for s in segments {
        let members: Vec<usize> = (0..markers).filter(|&m| segment[m] == Some(s)).collect();
        let children: Vec<usize> =
            (0..joints.len()).filter(|&c| joints[c].parent == Some(s) && carries[c] && joints[c].offset.length() > 1.0).collect();
        // The members' local shape, first as seen where all (else most) are.
        let seen = |f: usize| members.iter().filter(|&&m| trajectories.get(f, m).is_some()).count();
        let Some(first) = (0..frames.len()).filter(|&f| frames[f].is_some()).max_by_key(|&f| (seen(f), std::cmp::Reverse(f))) else {
            continue;
        };
        let at_first = frames[first].as_ref().expect("posed");
        let mut local: Vec<Option<DVec3>> =
            members.iter().map(|&m| trajectories.get(first, m).map(|x| at_first.offset_in_segment(s, x.position))).collect();
        let mut reference = Vec::new();
        let mut current = Vec::new();
        for _ in 0..SHAPE_ROUNDS {
            let mut samples: Vec<Vec<DVec3>> = vec![Vec::new(); members.len()];
            for (f, posed) in frames.iter().enumerate() {
                let Some(posed) = posed else { continue };
                let origin = posed.positions[s];
                reference.clear();
                current.clear();
                reference.push(DVec3::ZERO);
                current.push(origin);
                for &c in &children {
                    reference.push(joints[c].offset);
                    current.push(posed.positions[c]);
                }
                for (k, &m) in members.iter().enumerate() {
                    if let (Some(x), Some(l)) = (trajectories.get(f, m), local[k]) {
                        reference.push(l);
                        current.push(x.position);
                    }
                }
                let Some((turn, _)) = register(&reference, &current) else { continue };
                for (k, &m) in members.iter().enumerate() {
                    if let Some(x) = trajectories.get(f, m) {
                        samples[k].push(turn.inverse() * (x.position - origin));
                    }
                }
            }
            for (k, samples) in samples.iter().enumerate() {
                if samples.len() * 10 >= frames.len() {
                    local[k] = Some(median_offset(samples).0);
                }
            }
        }
        for (k, &m) in members.iter().enumerate() {
            out[m] = local[k];
        }
    }
    out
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
