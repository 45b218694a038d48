//! Helpers the command-line tests share: running the real binary, reading its JSON outputs, and
//! finding the third-party data in `../shared/data` (skipping, with a message, when it is absent).

#![allow(dead_code)] // each test crate uses its own subset

use std::path::{Path, PathBuf};
use std::process::Command;

#[path = "../common/bvh_reader.rs"]
mod bvh_reader;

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

/// The largest frame-to-frame turn of any joint in `ours` beyond the truth's turn of the same
/// joint over the same frames (degrees), with the joint and frame: a gimbal flip or a spurious
/// twist shows here; turning as fast as the truth does not.
pub fn worst_extra_rotation_jump(ours: &str, truth: &str) -> (f64, String, usize) {
    let (ours, truth) = (bvh_reader::read_bvh(ours), bvh_reader::read_bvh(truth));
    let mut worst = (f64::NEG_INFINITY, String::new(), 0);
    for (j, name) in ours.names.iter().enumerate() {
        let Some(t) = truth.names.iter().position(|n| n == name) else { continue };
        let (rotations, true_rotations) = (ours.local_rotations(j), truth.local_rotations(t));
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
