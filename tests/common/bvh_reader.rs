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
