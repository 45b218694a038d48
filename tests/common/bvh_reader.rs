//! A minimal BVH reader written from the file format, for checks without Python: the joints in
//! hierarchy order with their parents, and per frame each joint's local transform (its offset,
//! or its position channels, and `Rz Rx Ry`-style rotation composed in the listed channel order).
//!
//! Include with `#[path = "common/bvh_reader.rs"] mod bvh_reader;`.

#![allow(dead_code)]

use glam::{DQuat, DVec3};

pub struct Bvh {
    pub names: Vec<String>,
    pub parents: Vec<Option<usize>>,
    /// Per frame, per joint: local translation and local rotation.
    pub frames: Vec<Vec<(DVec3, DQuat)>>,
}

impl Bvh {
    /// Per frame the world position of every joint: `world = parent_world * translate(offset) * R`.
    pub fn world_positions(&self) -> Vec<Vec<DVec3>> {
        self.frames
            .iter()
            .map(|locals| {
                let mut position = vec![DVec3::ZERO; self.names.len()];
                let mut rotation = vec![DQuat::IDENTITY; self.names.len()];
                for (j, &(p, q)) in locals.iter().enumerate() {
                    match self.parents[j] {
                        None => (position[j], rotation[j]) = (p, q),
                        Some(k) => (position[j], rotation[j]) = (position[k] + rotation[k] * p, rotation[k] * q),
                    }
                }
                position
            })
            .collect()
    }

    /// Joint `j`'s local rotation in every frame.
    pub fn local_rotations(&self, j: usize) -> Vec<DQuat> {
        self.frames.iter().map(|locals| locals[j].1).collect()
    }
}

pub fn read_bvh(text: &str) -> Bvh {
    let mut names = Vec::new();
    let mut parents: Vec<Option<usize>> = Vec::new();
    let mut offsets = Vec::new();
    let mut channels: Vec<Vec<String>> = Vec::new();
    let mut stack: Vec<usize> = Vec::new();
    let mut lines = text.lines().map(str::trim);
    let mut in_end_site = false;
    for line in lines.by_ref() {
        let t: Vec<&str> = line.split_whitespace().collect();
        match t.first().copied() {
            Some("ROOT") | Some("JOINT") => {
                names.push(t[1].to_string());
                parents.push(stack.last().copied());
                offsets.push(DVec3::ZERO);
                channels.push(Vec::new());
            }
            Some("End") => in_end_site = true,
            Some("{") if !in_end_site => stack.push(names.len() - 1),
            Some("}") if in_end_site => in_end_site = false,
            Some("}") => {
                stack.pop();
            }
            Some("OFFSET") if !in_end_site => {
                let v: Vec<f64> = t[1..4].iter().map(|s| s.parse().unwrap()).collect();
                *offsets.last_mut().unwrap() = DVec3::new(v[0], v[1], v[2]);
            }
            Some("CHANNELS") => *channels.last_mut().unwrap() = t[2..].iter().map(|s| s.to_string()).collect(),
            Some("MOTION") => break,
            _ => {}
        }
    }
    let _frames = lines.next();
    let _time = lines.next();
    let mut frames = Vec::new();
    for line in lines {
        let values: Vec<f64> = line.split_whitespace().map(|s| s.parse().unwrap()).collect();
        let mut at = 0;
        let mut locals = Vec::with_capacity(names.len());
        for j in 0..names.len() {
            let (mut p, mut q) = (offsets[j], DQuat::IDENTITY);
            for c in &channels[j] {
                let v = values[at];
                at += 1;
                match c.as_str() {
                    "Xposition" => p.x = v,
                    "Yposition" => p.y = v,
                    "Zposition" => p.z = v,
                    "Xrotation" => q *= DQuat::from_rotation_x(v.to_radians()),
                    "Yrotation" => q *= DQuat::from_rotation_y(v.to_radians()),
                    "Zrotation" => q *= DQuat::from_rotation_z(v.to_radians()),
                    other => panic!("unknown channel {other}"),
                }
            }
            locals.push((p, q));
        }
        assert_eq!(at, values.len(), "values per frame");
        frames.push(locals);
    }
    Bvh { names, parents, frames }
}

/// Reads a BVH with bvhio and prints, as JSON, the joints in hierarchy order, the frame count,
/// the frame time and every joint's world position in every frame after bvhio's own forward
/// kinematics.
const BVHIO_SCRIPT: &str = r#"
import sys, json
import bvhio
root = bvhio.readAsHierarchy(sys.argv[1])
joints = [j for j, _, _ in root.layout()]
header = bvhio.readAsBvh(sys.argv[1], loadKeyFrames=False)
positions = []
for f in range(header.FrameCount):
    root.loadPose(f)
    positions.append([[float(c) for c in j.PositionWorld] for j in joints])
print(json.dumps({"joints": [j.Name for j in joints], "frames": header.FrameCount,
                  "frame_time": header.FrameTime, "positions": positions}))
"#;

/// A BVH as the third-party reader bvhio (PyPI `bvhio==1.5.4`) reads it.
pub struct BvhioRead {
    /// Joints in hierarchy order.
    pub joints: Vec<String>,
    pub frames: usize,
    /// Seconds.
    pub frame_time: f64,
    /// Per frame, per joint: the world position by bvhio's forward kinematics, in the file's unit.
    pub positions: Vec<Vec<DVec3>>,
}

/// Read `path` with bvhio; `None` after a "skipping" message when the module is missing, unless
/// `SKELCAP_REQUIRE_PYTHON_READERS=1`, when that panics. Panics when bvhio rejects the file.
pub fn read_with_bvhio(path: &std::path::Path) -> Option<BvhioRead> {
    use std::process::Command;
    let available = Command::new("python3").args(["-c", "import bvhio"]).output().map(|o| o.status.success()).unwrap_or(false);
    if !available {
        let message = "python3 module `bvhio` not importable (pip install bvhio==1.5.4)";
        if std::env::var("SKELCAP_REQUIRE_PYTHON_READERS").as_deref() == Ok("1") {
            panic!("SKELCAP_REQUIRE_PYTHON_READERS=1 but {message}");
        }
        eprintln!("skipping: {message}");
        return None;
    }
    let output = Command::new("python3").arg("-c").arg(BVHIO_SCRIPT).arg(path).output().unwrap();
    assert!(output.status.success(), "bvhio failed on {}: {}", path.display(), String::from_utf8_lossy(&output.stderr));
    let json: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let vector = |p: &serde_json::Value| DVec3::new(p[0].as_f64().unwrap(), p[1].as_f64().unwrap(), p[2].as_f64().unwrap());
    Some(BvhioRead {
        joints: json["joints"].as_array().unwrap().iter().map(|v| v.as_str().unwrap().to_string()).collect(),
        frames: json["frames"].as_u64().unwrap() as usize,
        frame_time: json["frame_time"].as_f64().unwrap(),
        positions: json["positions"].as_array().unwrap().iter().map(|f| f.as_array().unwrap().iter().map(vector).collect()).collect(),
    })
}
