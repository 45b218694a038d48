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

/// The truth's markers.csv (`frame,marker,x,y,z`) as frames × markers (markers in order of first
/// appearance).
pub fn truth_markers(path: &Path) -> Vec<Vec<Option<glam::DVec3>>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut names: Vec<String> = Vec::new();
    let mut rows: Vec<(usize, usize, glam::DVec3)> = Vec::new();
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let m = names.iter().position(|n| n == f[1]).unwrap_or_else(|| {
            names.push(f[1].to_string());
            names.len() - 1
        });
        let v = |k: usize| f[k].parse::<f64>().unwrap();
        rows.push((f[0].parse().unwrap(), m, glam::DVec3::new(v(2), v(3), v(4))));
    }
    let frames = rows.iter().map(|r| r.0).max().unwrap() + 1;
    let mut out = vec![vec![None; names.len()]; frames];
    for (f, m, p) in rows {
        out[f][m] = Some(p);
    }
    out
}

/// Write the truth's markers (`truth_csv`) as what Vicon, QTM or Motive export when labels are
/// lost: a C3D of 3-D points with labels stripped (`U0`, `U1`, …), shuffled in every frame, and
/// `gap_share` of them after frame 0 punched out as gaps (random stream `seed`). Returns (gaps,
/// present points).
pub fn write_unlabeled_c3d(truth_csv: &Path, out: &Path, gap_share: f64, seed: u64) -> (usize, usize) {
    use rand::seq::SliceRandom;
    use rand::{Rng, SeedableRng};
    let truth = truth_markers(truth_csv);
    let (frames, markers) = (truth.len(), truth[0].len());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut positions = Vec::with_capacity(frames * markers);
    let (mut gaps, mut present) = (0usize, 0usize);
    for f in 0..frames {
        let mut row: Vec<glam::DVec3> = (0..markers)
            .map(|m| match truth[f][m] {
                Some(p) if f == 0 || rng.random::<f64>() >= gap_share => {
                    present += 1;
                    p
                }
                _ => {
                    gaps += 1;
                    glam::DVec3::NAN
                }
            })
            .collect();
        row.shuffle(&mut rng);
        positions.extend(row);
    }
    let unlabeled = skelcap::engine::c3d::C3dPoints {
        labels: (0..markers).map(|k| format!("U{k}")).collect(),
        frame_rate: 120.0,
        first_frame: 0,
        frame_count: frames,
        units: "mm".into(),
        positions,
    };
    unlabeled.write(out).unwrap();
    (gaps, present)
}
