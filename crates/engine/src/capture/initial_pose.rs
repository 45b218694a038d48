//! Automatic initialisation of a posture from identified marker positions (Herda et al. 2000,
//! §4.3: "automatic initialisation"), segment by segment from the root outwards.
//!
//! In: a [`Skeleton`], each marker's placement (the joint whose segment carries it and its offset
//! in that joint's frame, as a calibrated subject's rigid marker model gives) and its observed
//! world position where known. Out: a [`Pose`] inside the joint limits, close enough to the truth
//! that a Levenberg-Marquardt fit started from it does not fall into the local minima a neutral
//! start falls into when the performer is far from the neutral stance (a kick, a crouch, a guard).
//!
//! Method: joints are visited parents first, so each joint's centre is known from its parent's
//! frame and bone. The root's frame is the least-squares rigid registration (Arun et al. 1987) of
//! its own markers' offsets onto their observed positions. Every other joint's world rotation is
//! the rotation about its (known) centre that best maps the offsets of the markers it carries onto
//! their observed directions (Wahba's problem, solved by SVD). A joint carrying fewer than two
//! usable markers borrows those of its children's segments, then grandchildren's and so on, at
//! their neutral-pose positions relative to it, through hinge and universal joints only (a foot's
//! markers beyond its small joints turn the ankle; an arm's, below a ball joint, do not turn the
//! clavicle). With a single marker the
//! rotation is the shortest arc taking its neutral direction onto the observed one; with none the
//! joint keeps its neutral rotation. Each local rotation is projected onto the joint's degrees of
//! freedom and clamped to its limits before its children are placed.

use glam::{DMat3, DQuat, DVec3};
use nalgebra::Matrix3;

use crate::calibration::joint_localisation::register;
use crate::skeleton::{Pose, Skeleton};

/// Where a marker sits on the skeleton: rigid with joint `joint`'s segment at `offset` (mm, in
/// that joint's frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkerPlacement {
    pub joint: usize,
    pub offset: DVec3,
}

/// Shortest distance (mm) from a joint centre at which a marker still tells the joint's rotation;
/// closer markers (a malleolus on the ankle axis) are left to the joints below.
const MIN_LEVER_MM: f64 = 15.0;

/// The posture whose markers best match `observed` (`observed[m]` for `placements[m]`; `None`
/// when marker m was not seen), built segment by segment (see the module docs). Returns `None`
/// when fewer than three seen markers fix the root's frame, even after borrowing its children's.
pub fn initial_pose(skeleton: &Skeleton, placements: &[MarkerPlacement], observed: &[Option<DVec3>]) -> Option<Pose> {
    let joints = skeleton.joints();
    let n = joints.len();
    let rest = skeleton.rest_positions();
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (j, joint) in joints.iter().enumerate() {
        if let Some(p) = joint.parent {
            children[p].push(j);
        }
    }
    let mut carried: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (m, placement) in placements.iter().enumerate() {
        if placement.joint < n && observed.get(m).copied().flatten().is_some_and(|p| p.is_finite()) {
            carried[placement.joint].push(m);
        }
    }
    // The seen markers a joint's rotation is found from: its own, else the nearest generation of
    // its descendants that brings the count to `min_count`. Local positions are neutral-pose offsets from
    // the joint (the world frame at rest is every joint's frame).
    let markers_for = |j: usize, min_lever: f64, min_count: usize| -> Vec<(DVec3, usize)> {
        let mut chosen: Vec<(DVec3, usize)> = Vec::new();
        let mut generation = vec![j];
        while !generation.is_empty() {
            for &g in &generation {
                for &m in &carried[g] {
                    let local = rest[g] - rest[j] + placements[m].offset;
                    if local.length() >= min_lever {
                        chosen.push((local, m));
                    }
                }
            }
            if chosen.len() >= min_count {
                break;
            }
            // A ball joint below turns its segment independently (an arm below a clavicle): its
            // markers say nothing of this joint's rotation. The root borrows from any child.
            generation =
                generation.iter().flat_map(|&g| children[g].iter().copied()).filter(|&c| j == 0 || joints[c].dofs.count() < 3).collect();
        }
        chosen
    };

    let mut pose = Pose::rest(skeleton);
    let mut world_rotation = vec![DQuat::IDENTITY; n];
    let mut world_position = vec![DVec3::ZERO; n];
    for j in 0..n {
        match joints[j].parent {
            None => {
                let chosen = markers_for(j, 0.0, 3);
                let (reference, current): (Vec<DVec3>, Vec<DVec3>) =
                    chosen.iter().map(|&(local, m)| (local, observed[m].expect("seen"))).unzip();
                let (rotation, translation) = register(&reference, &current)?;
                world_rotation[j] = rotation;
                world_position[j] = translation;
                pose.rotations[j] = rotation;
                pose.root_translation = translation;
            }
            Some(p) => {
                world_position[j] = world_position[p] + world_rotation[p] * joints[j].offset;
                let chosen = markers_for(j, MIN_LEVER_MM, 2);
                let directions: Vec<(DVec3, DVec3)> =
                    chosen.iter().map(|&(local, m)| (world_rotation[p] * local, observed[m].expect("seen") - world_position[j])).collect();
                // The rotation (in world axes, about the joint) taking the markers' directions with
                // the joint at neutral onto the observed ones.
                let turn = match directions.len() {
                    0 => DQuat::IDENTITY,
                    1 => DQuat::from_rotation_arc(directions[0].0.normalize(), directions[0].1.normalize_or_zero()),
                    _ => best_rotation(&directions)
                        .unwrap_or_else(|| DQuat::from_rotation_arc(directions[0].0.normalize(), directions[0].1.normalize_or_zero())),
                };
                let wanted_local = world_rotation[p].conjugate() * turn * world_rotation[p];
                let dofs = &joints[j].dofs;
                let local = dofs.clamp(dofs.from_coordinates(dofs.coordinates(wanted_local))).normalize();
                pose.rotations[j] = local;
                world_rotation[j] = (world_rotation[p] * local).normalize();
            }
        }
    }
    pose.rotations.iter().all(|q| q.is_finite()).then_some(pose)
}

/// The rotation R minimising Σ |R a − b|² over unit-weighted direction pairs (a, b) (Wahba's
/// problem, Markley's SVD solution); `None` when the pairs do not fix it (all on one line).
fn best_rotation(pairs: &[(DVec3, DVec3)]) -> Option<DQuat> {
    let mut b = Matrix3::<f64>::zeros();
    for (from, to) in pairs {
        b += nalgebra::Vector3::new(to.x, to.y, to.z) * nalgebra::RowVector3::new(from.x, from.y, from.z);
    }
    let svd = b.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    if svd.singular_values[1] < 1e-6 * svd.singular_values[0].max(1e-12) {
        return None;
    }
    let mut u = u;
    if (u * v_t).determinant() < 0.0 {
        u.column_mut(2).neg_mut();
    }
    let r = u * v_t;
    let rotation = DMat3::from_cols(
        DVec3::new(r[(0, 0)], r[(1, 0)], r[(2, 0)]),
        DVec3::new(r[(0, 1)], r[(1, 1)], r[(2, 1)]),
        DVec3::new(r[(0, 2)], r[(1, 2)], r[(2, 2)]),
    );
    Some(DQuat::from_mat3(&rotation).normalize())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::kinematics::forward_kinematics;

    /// A far-from-neutral posture (kick, bent arms, twisted trunk), its markers from the template's
    /// rigid marker set: the initial posture puts every joint near the truth.
    #[test]
    fn a_kick_posture_is_recovered_from_its_markers_without_a_fit() {
        let skeleton = Skeleton::default_template().unwrap();
        let markers = skeleton.default_rigid_markers().unwrap();
        let placements: Vec<MarkerPlacement> =
            markers.iter().map(|m| MarkerPlacement { joint: m.joint, offset: m.offset_in_segment }).collect();
        let mut coordinates = vec![[0.0; 3]; skeleton.len()];
        let set = |c: &mut Vec<[f64; 3]>, name: &str, v: [f64; 3]| c[skeleton.joint_index(name).unwrap()] = v;
        let deg = std::f64::consts::PI / 180.0;
        set(&mut coordinates, "l_hip", [-90.0 * deg, 20.0 * deg, 10.0 * deg]);
        set(&mut coordinates, "l_knee", [100.0 * deg, 0.0, 0.0]);
        set(&mut coordinates, "r_shoulder", [60.0 * deg, -40.0 * deg, 30.0 * deg]);
        set(&mut coordinates, "r_elbow", [110.0 * deg, 0.0, 0.0]);
        set(&mut coordinates, "l_elbow", [90.0 * deg, 0.0, 0.0]);
        set(&mut coordinates, "vt6", [0.0, 0.0, 15.0 * deg]);
        let mut truth = Pose::from_coordinates(
            &skeleton,
            DVec3::new(300.0, -200.0, 900.0),
            DQuat::from_rotation_z(2.5) * DQuat::from_rotation_x(0.2),
            &coordinates,
        );
        truth.clamp_to_limits(&skeleton);
        let frames = forward_kinematics(&skeleton, &truth).unwrap();
        let observed: Vec<Option<DVec3>> = placements.iter().map(|p| Some(frames.point(p.joint, p.offset))).collect();
        let pose = initial_pose(&skeleton, &placements, &observed).expect("enough markers");
        let found = forward_kinematics(&skeleton, &pose).unwrap();
        let worst = (0..skeleton.len()).map(|j| (found.positions[j] - frames.positions[j]).length()).fold(0.0, f64::max);
        let marker_rms =
            (placements.iter().zip(&observed).map(|(p, o)| (found.point(p.joint, p.offset) - o.unwrap()).length_squared()).sum::<f64>()
                / placements.len() as f64)
                .sqrt();
        // Vertebrae and hands without two markers of their own share their chain's rotation, so
        // the start is not exact (measured: worst joint 21.7 mm, a wrist; markers 6.1 mm RMS); a
        // neutral start is more than a metre off here.
        assert!(worst < 30.0, "worst joint {worst:.1} mm from the truth");
        assert!(marker_rms < 10.0, "marker RMS {marker_rms:.1} mm");
        let neutral = crate::skeleton::kinematics::forward_kinematics(&skeleton, &Pose::rest(&skeleton)).unwrap();
        let neutral_worst = (0..skeleton.len()).map(|j| (neutral.positions[j] - frames.positions[j]).length()).fold(0.0, f64::max);
        assert!(neutral_worst > 500.0, "neutral start {neutral_worst:.0} mm off");
        eprintln!("initial pose: worst joint {worst:.1} mm, marker RMS {marker_rms:.1} mm; neutral start {neutral_worst:.0} mm");
    }

    #[test]
    fn too_few_markers_for_the_root_give_none() {
        let skeleton = Skeleton::default_template().unwrap();
        let placements = [MarkerPlacement { joint: 0, offset: DVec3::X * 100.0 }];
        assert!(initial_pose(&skeleton, &placements, &[Some(DVec3::ZERO)]).is_none());
    }
}
