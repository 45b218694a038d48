//! Helpers the command-line tests share: running the real binary, reading its JSON outputs, and
//! finding the third-party data in `../shared/data` (skipping, with a message, when it is absent).

#![allow(dead_code)] // each test crate uses its own subset

use std::path::{Path, PathBuf};
use std::process::Command;

/// Run `skelcap` with `args`; panics with its stderr unless it succeeds. Returns its stdout.
pub fn skelcap(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_skelcap")).args(args).output().expect("run skelcap");
    assert!(out.status.success(), "skelcap {args:?} failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

pub fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))).unwrap()
}

/// `../shared/data/c3d/NAME` when present; else prints why the test skips and returns None.
pub fn shared_c3d(name: &str) -> Option<PathBuf> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/c3d").join(name);
    if path.exists() {
        Some(path)
    } else {
        eprintln!("skipping: {} not found (../shared/data is absent)", path.display());
        None
    }
}

/// Each joint's local rotation per frame in a BVH file written with Z-X-Y rotation channels (as
/// `skelcap` writes them): `(joint name, rotations)`, in the file's joint order.
pub fn bvh_local_rotations(text: &str) -> Vec<(String, Vec<glam::DQuat>)> {
    let mut lines = text.lines();
    // (name, index of its first rotation channel in a frame line)
    let mut joints: Vec<(String, usize)> = Vec::new();
    let mut name = String::new();
    let mut channels = 0usize;
    for line in lines.by_ref() {
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.as_slice() {
            ["ROOT" | "JOINT", joint] => name = joint.to_string(),
            ["CHANNELS", count, kinds @ ..] => {
                let count: usize = count.parse().expect("channel count");
                let first_rotation = kinds.iter().position(|k| *k == "Zrotation").expect("Z-X-Y rotation channels");
                assert_eq!(&kinds[first_rotation..first_rotation + 3], ["Zrotation", "Xrotation", "Yrotation"]);
                joints.push((name.clone(), channels + first_rotation));
                channels += count;
            }
            ["MOTION"] => break,
            _ => {}
        }
    }
    let mut out: Vec<(String, Vec<glam::DQuat>)> = joints.iter().map(|(n, _)| (n.clone(), Vec::new())).collect();
    for line in lines.skip(2) {
        let values: Vec<f64> = line.split_whitespace().map(|v| v.parse().expect("a number")).collect();
        assert_eq!(values.len(), channels, "values per frame");
        for ((_, at), (_, rotations)) in joints.iter().zip(out.iter_mut()) {
            rotations.push(skelcap::engine::bvh::from_euler_zxy_deg([values[*at], values[at + 1], values[at + 2]]));
        }
    }
    out
}

/// The largest frame-to-frame turn of any joint in `ours` beyond the truth's turn of the same
/// joint over the same frames (degrees), with the joint and frame: a gimbal flip or a spurious
/// twist shows here; turning as fast as the truth does not.
pub fn worst_extra_rotation_jump(ours: &str, truth: &str) -> (f64, String, usize) {
    let truth = bvh_local_rotations(truth);
    let mut worst = (f64::NEG_INFINITY, String::new(), 0);
    for (name, rotations) in bvh_local_rotations(ours) {
        let Some((_, true_rotations)) = truth.iter().find(|(n, _)| *n == name) else { continue };
        for f in 1..rotations.len().min(true_rotations.len()) {
            let turn = rotations[f - 1].angle_between(rotations[f]).to_degrees();
            let true_turn = true_rotations[f - 1].angle_between(true_rotations[f]).to_degrees();
            if turn - true_turn > worst.0 {
                worst = (turn - true_turn, name.clone(), f);
            }
        }
    }
    worst
}
