//! The body the viewport draws: a stick skeleton and body cylinders derived from labeled markers.
//!
//! In: marker names of a run and segment descriptions (each segment runs from the mean of one
//! group of markers to the mean of another, with a radius; a head is a sphere at the mean of its
//! group) — the shape of the marker sets in `assets/markersets/`. Out: per frame a [`BodyPose`]:
//! joints (group means), bones (segments) and capsules. Until the engine's skeleton fitting
//! exists this is the skeleton the GUI can show; a fitted skeleton will produce the same
//! [`BodyPose`], so the renderer does not change.

use glam::Vec3;

use skelcap_engine::io::labels::Label;
use skelcap_engine::io::trajectories::MarkerSample;

/// The H-Anim bones between the label joints (parent, child) and the drawn radius of the body
/// around each, mm (adult anthropometry, as the simulator's body radii).
const LABEL_BONES: [(&str, &str, f32); 19] = [
    ("humanoid_root", "sacroiliac", 90.0),
    ("sacroiliac", "vl5", 120.0),
    ("vl5", "vt10", 125.0),
    ("sacroiliac", "vt10", 125.0),
    ("vt10", "vc7", 130.0),
    ("vc7", "l_sternoclavicular", 50.0),
    ("vc7", "r_sternoclavicular", 50.0),
    ("l_sternoclavicular", "l_shoulder", 50.0),
    ("r_sternoclavicular", "r_shoulder", 50.0),
    ("vc7", "l_shoulder", 50.0),
    ("vc7", "r_shoulder", 50.0),
    ("l_shoulder", "l_elbow", 45.0),
    ("l_elbow", "l_radiocarpal", 38.0),
    ("r_shoulder", "r_elbow", 45.0),
    ("r_elbow", "r_radiocarpal", 38.0),
    ("l_hip", "l_knee", 75.0),
    ("l_knee", "l_talocrural", 50.0),
    ("r_hip", "r_knee", 75.0),
    ("r_knee", "r_talocrural", 50.0),
];

/// Segments from first-frame labels alone: each label joint is the mean of the markers labelled
/// with it, joined along the H-Anim tree (a bone whose parent has no markers is skipped; the hips
/// hang from the sacrum and a missing intermediate vertebra is bridged); `skullbase` markers give
/// the head sphere. Every labelled take can draw a body this way, before any skeleton is fitted.
pub fn segments_from_labels(labels: &[Label]) -> Vec<SegmentSpec> {
    let markers_of = |joint: &str| -> Vec<String> { labels.iter().filter(|l| l.joint == joint).map(|l| l.marker.clone()).collect() };
    let has = |joint: &str| labels.iter().any(|l| l.joint == joint);
    let mut segments = Vec::new();
    for (parent, child, radius_mm) in LABEL_BONES {
        // Skip the bridging bones when the intermediate joint exists.
        let bridged = (parent, child) == ("sacroiliac", "vt10") && has("vl5")
            || (parent == "vc7" && child.ends_with("_shoulder") && has(&child.replace("shoulder", "sternoclavicular")));
        if bridged || !has(parent) || !has(child) {
            continue;
        }
        segments.push(SegmentSpec { name: format!("{parent}-{child}"), from: markers_of(parent), to: markers_of(child), radius_mm });
    }
    for side in ["l", "r"] {
        let hip = format!("{side}_hip");
        if has("sacroiliac") && has(&hip) {
            segments.push(SegmentSpec {
                name: format!("pelvis-{hip}"),
                from: markers_of("sacroiliac"),
                to: markers_of(&hip),
                radius_mm: 90.0,
            });
        }
    }
    if has("skullbase") {
        segments.push(SegmentSpec { name: "head".into(), from: markers_of("skullbase"), to: Vec::new(), radius_mm: 100.0 });
    }
    segments
}

/// One segment, by marker names.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SegmentSpec {
    pub name: String,
    pub from: Vec<String>,
    /// Empty for a head (a sphere at the mean of `from`).
    pub to: Vec<String>,
    pub radius_mm: f32,
}

/// A cylinder of the body.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Capsule {
    pub start: Vec3,
    pub end: Vec3,
    pub radius_mm: f32,
}

/// The body in one frame.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BodyPose {
    /// Joint positions (None where none of its markers is present).
    pub joints: Vec<Option<Vec3>>,
    /// Pairs of joint indices.
    pub bones: Vec<[usize; 2]>,
    pub segments: Vec<Capsule>,
    /// Centre and radius, mm.
    pub head: Option<(Vec3, f32)>,
}

/// Segments resolved against one run's marker indices.
#[derive(Debug, Clone, PartialEq)]
pub struct BodyModel {
    /// Joint names (`from`/`to` groups joined by `+`) and their marker indices.
    pub joints: Vec<(String, Vec<usize>)>,
    /// Bones: joint indices and radius.
    pub bones: Vec<([usize; 2], f32)>,
    /// Head joint index and radius.
    pub head: Option<(usize, f32)>,
}

impl BodyModel {
    /// Resolve `segments` against `marker_names`; markers a run does not have are skipped, and a
    /// segment left with an empty end is dropped.
    pub fn new(segments: &[SegmentSpec], marker_names: &[String]) -> Self {
        let mut model = BodyModel { joints: Vec::new(), bones: Vec::new(), head: None };
        let joint_of = |group: &[String], model: &mut BodyModel| -> Option<usize> {
            let indices: Vec<usize> = group.iter().filter_map(|n| marker_names.iter().position(|m| m == n)).collect();
            if indices.is_empty() {
                return None;
            }
            if let Some(j) = model.joints.iter().position(|(_, ix)| *ix == indices) {
                return Some(j);
            }
            model.joints.push((group.join("+"), indices));
            Some(model.joints.len() - 1)
        };
        for segment in segments {
            let Some(a) = joint_of(&segment.from, &mut model) else { continue };
            if segment.to.is_empty() {
                model.head = Some((a, segment.radius_mm));
            } else if let Some(b) = joint_of(&segment.to, &mut model) {
                if a != b {
                    model.bones.push(([a, b], segment.radius_mm));
                }
            }
        }
        model
    }

    /// The pose in a frame whose samples are indexed by marker.
    pub fn pose(&self, frame: &[Option<MarkerSample>], out: &mut BodyPose) {
        out.joints.clear();
        out.bones.clear();
        out.segments.clear();
        for (_, markers) in &self.joints {
            let mut sum = Vec3::ZERO;
            let mut n = 0;
            for s in markers.iter().filter_map(|&m| frame.get(m).copied().flatten()) {
                sum += s.position.as_vec3();
                n += 1;
            }
            out.joints.push((n > 0).then(|| sum / n as f32));
        }
        for &([a, b], radius_mm) in &self.bones {
            out.bones.push([a, b]);
            if let (Some(start), Some(end)) = (out.joints[a], out.joints[b]) {
                out.segments.push(Capsule { start, end, radius_mm });
            }
        }
        out.head = self.head.and_then(|(j, r)| out.joints[j].map(|p| (p, r)));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn label_joints_give_the_h_anim_chain_and_a_head() {
        let label = |m: &str, j: &str| Label { marker: m.into(), joint: j.into(), position: glam::DVec3::ZERO };
        let labels = [
            label("LFHD", "skullbase"),
            label("RFHD", "skullbase"),
            label("C7", "vc7"),
            label("T10", "vt10"),
            label("LBWT", "sacroiliac"),
            label("RBWT", "sacroiliac"),
            label("LSHO", "l_shoulder"),
            label("LELB", "l_elbow"),
            label("LKNE", "l_knee"),
        ];
        let segments = segments_from_labels(&labels);
        let names: Vec<&str> = segments.iter().map(|s| s.name.as_str()).collect();
        // No hip labelled: the knee hangs from nothing; no vl5: sacrum joins vt10 directly.
        assert_eq!(names, ["sacroiliac-vt10", "vt10-vc7", "vc7-l_shoulder", "l_shoulder-l_elbow", "head"]);
        assert_eq!(segments[0].from, ["LBWT", "RBWT"]);
        assert_eq!(segments.last().unwrap().from, ["LFHD", "RFHD"]);
    }
    use glam::DVec3;
    use skelcap_engine::io::trajectories::{Ident, Source};

    #[test]
    fn joints_are_group_means_and_missing_markers_drop_only_their_segments() {
        let names: Vec<String> = ["LKNE", "LANK", "LHEE", "LFHD", "RFHD"].map(String::from).to_vec();
        let spec = |name: &str, from: &[&str], to: &[&str], r| SegmentSpec {
            name: name.into(),
            from: from.iter().map(|s| s.to_string()).collect(),
            to: to.iter().map(|s| s.to_string()).collect(),
            radius_mm: r,
        };
        let segments = [
            spec("shank", &["LKNE"], &["LANK", "LHEE"], 50.0),
            spec("head", &["LFHD", "RFHD"], &[], 100.0),
            spec("thigh", &["LHIP"], &["LKNE"], 75.0),
        ];
        let model = BodyModel::new(&segments, &names);
        assert_eq!(model.joints.len(), 3, "{:?}", model.joints);
        assert_eq!(model.bones.len(), 1);
        let at = |x: f64, z: f64| {
            Some(MarkerSample { position: DVec3::new(x, 0.0, z), source: Source::Trinocular, ident: Ident::Tracked, views: 3 })
        };
        let frame = [at(0.0, 500.0), at(10.0, 80.0), at(-10.0, 60.0), at(-80.0, 1700.0), None];
        let mut pose = BodyPose::default();
        model.pose(&frame, &mut pose);
        assert_eq!(pose.joints[1], Some(Vec3::new(0.0, 0.0, 70.0)));
        assert_eq!(pose.segments, vec![Capsule { start: Vec3::new(0.0, 0.0, 500.0), end: Vec3::new(0.0, 0.0, 70.0), radius_mm: 50.0 }]);
        assert_eq!(pose.head, Some((Vec3::new(-80.0, 0.0, 1700.0), 100.0)));
    }
}
