//! The fallback BVH export of a run without a fitted skeleton (tracking, an imported C3D); a
//! capture or calibration run exports its fitted skeleton with the engine's writer
//! ([`skelcap_engine::export::bvh`]) instead. The glTF export ([`glb`]) needs a fitted skeleton:
//! it is the engine's `motion.glb`, as `calibrate` and `capture` write it.
//!
//! This BVH carries the drawn body (joint = mean of its markers, see [`crate::gui::body`]) as one
//! translating joint per body joint under a fixed root: positions only, no rotations. Axes and
//! unit are the fitted export's ([`skelcap_engine::export::bvh`]): Y up, world (x, y, z) written
//! as (x, z, -y), in centimetres (the default `--bvh-units`). A frame where a joint has no markers
//! repeats its last known position (BVH has no gaps).

use std::fmt::Write;

use crate::gui::body::{BodyModel, BodyPose};
use crate::gui::session::FittedSkeleton;
use skelcap_engine::export::bvh::{vector_in_bvh, BvhUnits};
use skelcap_engine::export::gltf::{subject_glb, GltfError};
use skelcap_engine::io::trajectories::Trajectories;

/// `motion.glb` of a run's fitted skeleton: the same bytes `capture` writes for the same poses
/// ([`skelcap_engine::export::gltf::subject_glb`]).
pub fn glb(fitted: &FittedSkeleton, frame_rate: f64) -> Result<Vec<u8>, GltfError> {
    subject_glb(&fitted.subject, fitted.poses.iter().map(Some), frame_rate)
}

/// BVH text of the body joints over every frame of `trajectories`.
pub fn bvh(body: &BodyModel, trajectories: &Trajectories) -> String {
    let mut s = String::new();
    s.push_str("HIERARCHY\nROOT world\n{\n\tOFFSET 0.0 0.0 0.0\n");
    s.push_str("\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n");
    for (name, _) in &body.joints {
        let name: String = name.chars().map(|c| if c.is_ascii_alphanumeric() || c == '_' { c } else { '_' }).collect();
        let _ = writeln!(s, "\tJOINT {name}\n\t{{\n\t\tOFFSET 0.0 0.0 0.0\n\t\tCHANNELS 3 Xposition Yposition Zposition");
        s.push_str("\t\tEnd Site\n\t\t{\n\t\t\tOFFSET 0.0 1.0 0.0\n\t\t}\n\t}\n");
    }
    s.push_str("}\nMOTION\n");
    let _ = writeln!(s, "Frames: {}", trajectories.frame_count());
    let _ = writeln!(s, "Frame Time: {:.8}", 1.0 / trajectories.frame_rate.max(1e-9));
    let mut pose = BodyPose::default();
    let mut last = vec![glam::Vec3::ZERO; body.joints.len()];
    let mm = BvhUnits::default().mm_per_unit();
    for f in 0..trajectories.frame_count() {
        body.pose(trajectories.frame(f), &mut pose);
        s.push_str("0.0 0.0 0.0 0.0 0.0 0.0");
        for (j, p) in pose.joints.iter().enumerate() {
            if let Some(p) = p {
                last[j] = *p;
            }
            // A micrometre in cm; `+ 0.0` turns -0 into 0.
            let p = vector_in_bvh(last[j].as_dvec3()) / mm + glam::DVec3::ZERO;
            let _ = write!(s, " {:.4} {:.4} {:.4}", p.x, p.y, p.z);
        }
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gui::body::SegmentSpec;
    use glam::DVec3;
    use skelcap_engine::io::trajectories::{Ident, MarkerSample, Source};

    #[test]
    fn bvh_has_one_joint_per_body_joint_and_y_up_positions() {
        let names = vec!["A".to_string(), "B".to_string()];
        let mut t = Trajectories::new(names.clone(), 0, 2, 100.0);
        let s = |x, y, z| Some(MarkerSample { position: DVec3::new(x, y, z), source: Source::Trinocular, ident: Ident::Tracked, views: 3 });
        t.set(0, 0, s(1.0, 2.0, 3.0));
        t.set(0, 1, s(4.0, 5.0, 6.0));
        t.set(1, 1, s(7.0, 8.0, 9.0));
        let body =
            BodyModel::new(&[SegmentSpec { name: "x".into(), from: vec!["A".into()], to: vec!["B".into()], radius_mm: 10.0 }], &names);
        let text = bvh(&body, &t);
        assert_eq!(text.matches("JOINT").count(), 2);
        assert!(text.contains("Frames: 2\nFrame Time: 0.01000000\n"), "{text}");
        let lines: Vec<&str> = text.lines().collect();
        // Frame 1: A is missing and keeps its frame-0 position.
        assert_eq!(lines[lines.len() - 2], "0.0 0.0 0.0 0.0 0.0 0.0 0.1000 0.3000 -0.2000 0.4000 0.6000 -0.5000");
        assert_eq!(lines[lines.len() - 1], "0.0 0.0 0.0 0.0 0.0 0.0 0.1000 0.3000 -0.2000 0.7000 0.9000 -0.8000");
    }
}
