//! Helpers the command-line tests share: running the real binary, reading its JSON outputs, and
//! finding the third-party data in `../shared/data` (skipping, with a message, when it is absent).

#![allow(dead_code)] // each test crate uses its own subset

use std::path::{Path, PathBuf};
use std::process::Command;

#[path = "../common/bvh_reader.rs"]
pub mod bvh_reader;
#[path = "../common/shared_data.rs"]
mod shared_data;
pub use shared_data::shared_data;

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
    shared_data(&format!("c3d/{name}"))
}

/// The fast routine (CMU 135's skeleton, noise seed 2) filmed into `dir/take`, its truth in
/// `dir/truth`; None (the test skips, saying why) without ../shared/data.
pub fn simulate_fast_take(dir: &Path) -> Option<()> {
    let asf = shared_c3d("cmu/135.asf")?;
    let p = |name: &str| dir.join(name).to_str().unwrap().to_string();
    let (take, truth) = (p("take"), p("truth"));
    skelcap(&["simulate", "--skeleton", asf.to_str().unwrap(), "--routine", "fast", "--seed", "2", "--out", &take, "--truth", &truth]);
    Some(())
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
    let (unlabeled, gaps, present) = unlabeled_points(truth_csv, gap_share, seed);
    unlabeled.write(out).unwrap();
    (gaps, present)
}

/// [`write_unlabeled_c3d`] as a TRC file (Y-up, as OpenSim and Pose2Sim write it; gaps as empty
/// cells), the same points for the same seed.
pub fn write_unlabeled_trc(truth_csv: &Path, out: &Path, gap_share: f64, seed: u64) -> (usize, usize) {
    use skelcap_engine::io::trc::{to_text, UpAxis};
    let (unlabeled, gaps, present) = unlabeled_points(truth_csv, gap_share, seed);
    let name = out.file_name().and_then(|n| n.to_str()).unwrap_or("unlabeled.trc");
    std::fs::write(out, to_text(&unlabeled, name, UpAxis::Y).unwrap()).unwrap();
    (gaps, present)
}

/// The points of [`write_unlabeled_c3d`], with (gaps, present points).
fn unlabeled_points(truth_csv: &Path, gap_share: f64, seed: u64) -> (skelcap_engine::io::c3d::C3dPoints, usize, usize) {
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
    let unlabeled = skelcap_engine::io::c3d::C3dPoints {
        labels: (0..markers).map(|k| format!("U{k}")).collect(),
        frame_rate: 120.0,
        first_frame: 0,
        frame_count: frames,
        units: Some(skelcap_engine::io::c3d::C3dUnit::Millimetres),
        positions,
    };
    (unlabeled, gaps, present)
}

/// A digest of a command's outputs in `out_dir`: FNV-1a (64-bit) over `markers.csv`, `joints.csv`,
/// `motion.bvh`, `motion.glb`, `markers.c3d`, `subject.json` (those present) and `report.json` with its timings
/// removed and the checkout folder in its paths replaced by `<repo>`. Two runs
/// of the same code on the same inputs give the same digest; a refactor that claims to leave the
/// outputs unchanged is checked by it.
pub fn output_digest(out_dir: &Path) -> String {
    fn fnv1a(hash: &mut u64, bytes: &[u8]) {
        for b in bytes {
            *hash ^= u64::from(*b);
            *hash = hash.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    fn strip_timings(v: &mut serde_json::Value) {
        match v {
            serde_json::Value::Object(map) => {
                map.retain(|k, _| !(k.contains("seconds") || k.contains("per_second") || k.contains("latency") || k == "skelcap_version"));
                map.values_mut().for_each(strip_timings);
            }
            serde_json::Value::Array(items) => items.iter_mut().for_each(strip_timings),
            // Paths the test passed in (a subject named after its .asf) name the checkout folder.
            serde_json::Value::String(text) => *text = text.replace(env!("CARGO_MANIFEST_DIR"), "<repo>"),
            _ => {}
        }
    }
    let mut hash = 0xcbf2_9ce4_8422_2325u64;
    for name in ["markers.csv", "joints.csv", "motion.bvh", "motion.glb", "markers.c3d"] {
        if let Ok(bytes) = std::fs::read(out_dir.join(name)) {
            fnv1a(&mut hash, name.as_bytes());
            fnv1a(&mut hash, &bytes);
        }
    }
    // JSON without what varies from run to run: timings, the version, the (temporary) gym path.
    for name in ["report.json", "subject.json"] {
        if out_dir.join(name).exists() {
            let mut value = read_json(&out_dir.join(name));
            strip_timings(&mut value);
            if let Some(map) = value.as_object_mut() {
                map.remove("source_take");
            }
            fnv1a(&mut hash, name.as_bytes());
            fnv1a(&mut hash, value.to_string().as_bytes());
        }
    }
    format!("{hash:016x}")
}

/// Checks the digest of `out_dir` ([`output_digest`]) against the one recorded under `key` in
/// `tests/output_digests.txt`. The file records the outputs of the code as it was when the digests
/// were last taken: change it (with `SKELCAP_UPDATE_DIGESTS=1`, which rewrites the line) only in a
/// commit that changes the outputs on purpose and says so; a pure refactor must leave it alone.
pub fn check_output_digest(key: &str, out_dir: &Path) {
    let digest = output_digest(out_dir);
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/output_digests.txt");
    let text = std::fs::read_to_string(&file).unwrap_or_default();
    let recorded = text.lines().find_map(|l| l.strip_prefix(key).and_then(|rest| rest.strip_prefix(' ')).map(str::to_string));
    if std::env::var_os("SKELCAP_UPDATE_DIGESTS").is_some() {
        let mut lines: Vec<String> = text.lines().filter(|l| l.split(' ').next() != Some(key)).map(str::to_string).collect();
        lines.push(format!("{key} {digest}"));
        lines.sort();
        std::fs::write(&file, lines.join("\n") + "\n").unwrap();
        eprintln!("recorded output digest {key} {digest}");
        return;
    }
    assert_eq!(
        recorded.as_deref(),
        Some(digest.as_str()),
        "the outputs of `{key}` changed (tests/output_digests.txt); if on purpose, rerun with SKELCAP_UPDATE_DIGESTS=1 and say why in the commit"
    );
}
