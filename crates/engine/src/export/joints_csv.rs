//! `joints.csv` (take-format "Outputs"): `frame,joint,x,y,z`, every joint of the skeleton in every
//! frame that has a posture, in the take's units. Written by `calibrate` and `capture`; the
//! simulator's truth has the same form.

use std::fmt::Write as _;

use crate::skeleton::kinematics::{forward_kinematics_into, JointFrames};
use crate::skeleton::{Pose, Skeleton};

/// The file's text; `poses[k]` is frame `first_frame + k` (None: no row for that frame).
pub fn to_csv<'p>(skeleton: &Skeleton, poses: impl IntoIterator<Item = Option<&'p Pose>>, first_frame: usize, mm_per_unit: f64) -> String {
    let mut s = String::from("frame,joint,x,y,z\n");
    let decimals = if mm_per_unit > 1.0 { 6 } else { 3 };
    let mut frames = JointFrames::default();
    for (k, pose) in poses.into_iter().enumerate() {
        let Some(pose) = pose else { continue };
        if forward_kinematics_into(skeleton, pose, &mut frames).is_err() {
            continue;
        }
        for (j, joint) in skeleton.joints().iter().enumerate() {
            let p = frames.positions[j] / mm_per_unit;
            let _ = writeln!(s, "{},{},{:.*},{:.*},{:.*}", first_frame + k, joint.name, decimals, p.x, decimals, p.y, decimals, p.z);
        }
    }
    s
}
