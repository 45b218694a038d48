//! `joints.csv` (take-format "Outputs"): `frame,joint,x,y,z`, every joint of the skeleton in every
//! frame that has a posture, in the take's units. Written by `calibrate` and `capture`; the
//! simulator's truth has the same form.

use std::fmt::Write as _;

use crate::skeleton::kinematics::{forward_kinematics_into, JointFrames};
use crate::skeleton::{Pose, Skeleton};

/// The header line of `joints.csv`.
pub const HEADER: &str = "frame,joint,x,y,z\n";

/// The file's text; `poses[k]` is frame `first_frame + k` (None: no row for that frame).
pub fn to_csv<'p>(skeleton: &Skeleton, poses: impl IntoIterator<Item = Option<&'p Pose>>, first_frame: usize, mm_per_unit: f64) -> String {
    let mut s = String::from(HEADER);
    let mut frames = JointFrames::default();
    for (k, pose) in poses.into_iter().enumerate() {
        if let Some(pose) = pose {
            push_frame(&mut s, skeleton, pose, first_frame + k, mm_per_unit, &mut frames);
        }
    }
    s
}

/// Append the rows of take frame `frame` posed `pose` to `s` (none when the pose has no joint
/// positions); `frames` is working memory kept between calls. What [`to_csv`] writes for each
/// frame; a streamed run writes them as it goes.
pub fn push_frame(s: &mut String, skeleton: &Skeleton, pose: &Pose, frame: usize, mm_per_unit: f64, frames: &mut JointFrames) {
    let decimals = if mm_per_unit > 1.0 { 6 } else { 3 };
    if forward_kinematics_into(skeleton, pose, frames).is_err() {
        return;
    }
    for (j, joint) in skeleton.joints().iter().enumerate() {
        let p = frames.positions[j] / mm_per_unit;
        let _ = writeln!(s, "{},{},{:.*},{:.*},{:.*}", frame, joint.name, decimals, p.x, decimals, p.y, decimals, p.z);
    }
}
