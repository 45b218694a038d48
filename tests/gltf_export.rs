//! `motion.glb` read back by two independent tools: the Khronos glTF validator (npm
//! `gltf-validator`, run with node) finds no error, and `pygltflib` (PyPI) with the test's own
//! accessor decoding and node composition, in Python, reproduces `joints.csv` mapped to glTF's Y-up
//! metres, the take's frame count and duration, and the body solids on their bones.
//!
//! The take is the bundled CMU clip (`assets/clips/135_02_clip.c3d`, 600 frames of labelled 3-D
//! points at 120 Hz) captured with the demo subject, so the test needs nothing from
//! `../shared/data`. Each tool is skipped with a message when it is missing, unless
//! `SKELCAP_REQUIRE_PYTHON_READERS=1` (CI's switch for every third-party reader), when that is a
//! failure. CI installs the validator with `.ci/run` (`npm install --prefix target/gltf-validator
//! gltf-validator@2.0.0-dev.3.10`; the test looks there and in `NODE_PATH`) and pygltflib from
//! `.ci/requirements.txt`.

mod cli;
use cli::skelcap;

use std::path::{Path, PathBuf};
use std::process::Command;

use glam::DVec3;
use skelcap_engine::calibration::subject::Subject;
use skelcap_engine::capture::body_solids::{BodyConfig, BodyShape};
use skelcap_engine::export::gltf::gltf_from_world_point;

const VALIDATOR_VERSION: &str = "2.0.0-dev.3.10";

/// Validates the file named by argv[1] and prints the validator's issue counts and messages.
const VALIDATE_JS: &str = r#"
const validator = require('gltf-validator');
const bytes = new Uint8Array(require('fs').readFileSync(process.argv[1]));
validator.validateBytes(bytes, { maxIssues: 100 })
  .then((report) => console.log(JSON.stringify(report.issues)))
  .catch((e) => { console.error(String(e)); process.exit(1); });
"#;

/// Reads the GLB named by argv[1] with pygltflib, decodes the accessors itself and, at the frames
/// listed in argv[2], composes every node's TRS (the animation's key for that frame, else the
/// node's own) down the hierarchy; skins every primitive's vertices with its joints' world matrices
/// and the inverse bind matrices. Prints JSON.
const READ_PY: &str = r#"
import sys, json
import numpy as np
from pygltflib import GLTF2

gltf = GLTF2().load(sys.argv[1])
frames = [int(f) for f in sys.argv[2].split(",")]
blob = gltf.binary_blob()
WIDTH = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}
DTYPE = {5126: "<f4", 5123: "<u2", 5125: "<u4", 5121: "u1"}

def accessor(i):
    a = gltf.accessors[i]
    view = gltf.bufferViews[a.bufferView]
    start = (view.byteOffset or 0) + (a.byteOffset or 0)
    width = WIDTH[a.type]
    data = np.frombuffer(blob, dtype=DTYPE[a.componentType], count=a.count * width, offset=start)
    return data.reshape(a.count, width) if width > 1 else data

def matrix(t, q, s):
    x, y, z, w = q
    r = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
    m = np.eye(4)
    m[:3, :3] = r * np.array(s)
    m[:3, 3] = t
    return m

animation = gltf.animations[0]
keys = {}
times = None
for channel in animation.channels:
    sampler = animation.samplers[channel.sampler]
    times = accessor(sampler.input).astype(float)
    keys[(channel.target.node, channel.target.path)] = accessor(sampler.output).astype(float)
parent = {}
for i, node in enumerate(gltf.nodes):
    for c in node.children or []:
        parent[c] = i

def world(frame):
    out = {}
    def at(i):
        if i in out:
            return out[i]
        node = gltf.nodes[i]
        t = keys.get((i, "translation"), [node.translation or [0, 0, 0]] * (frame + 1))[frame]
        q = keys.get((i, "rotation"), [node.rotation or [0, 0, 0, 1]] * (frame + 1))[frame]
        m = matrix(t, q, node.scale or [1, 1, 1])
        out[i] = at(parent[i]) @ m if i in parent else m
        return out[i]
    for i in range(len(gltf.nodes)):
        at(i)
    return out

skin = gltf.skins[0]
inverse_bind = accessor(skin.inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)
result = {"frames": int(len(times)), "first_time": float(times[0]), "last_time": float(times[-1]),
          "accessor_max_time": gltf.accessors[animation.samplers[0].input].max[0],
          "joints": {}, "solids": {}}
for frame in frames:
    w = world(frame)
    for j in skin.joints:
        result["joints"].setdefault(gltf.nodes[j].name, []).append(w[j][:3, 3].tolist())
    for primitive in gltf.meshes[0].primitives:
        name = gltf.materials[primitive.material].name
        positions = accessor(primitive.attributes.POSITION).astype(float)
        joints = accessor(primitive.attributes.JOINTS_0)
        weights = accessor(primitive.attributes.WEIGHTS_0).astype(float)
        skinned = []
        for p, js, ws in zip(positions, joints, weights):
            m = sum(wk * (w[skin.joints[jk]] @ inverse_bind[jk]) for jk, wk in zip(js, ws) if wk > 0)
            skinned.append((m @ np.append(p, 1.0))[:3].tolist())
        result["solids"].setdefault(name, []).append(skinned)
print(json.dumps(result))
"#;

fn require_readers() -> bool {
    std::env::var("SKELCAP_REQUIRE_PYTHON_READERS").as_deref() == Ok("1")
}

fn skip(message: &str) {
    if require_readers() {
        panic!("SKELCAP_REQUIRE_PYTHON_READERS=1 but {message}");
    }
    eprintln!("skipping: {message}");
}

/// `NODE_PATH` with the folder `.ci/run` installs the validator into in front.
fn node_path() -> String {
    let ours = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/gltf-validator/node_modules");
    match std::env::var("NODE_PATH") {
        Ok(theirs) if !theirs.is_empty() => format!("{}:{theirs}", ours.display()),
        _ => ours.display().to_string(),
    }
}

/// The clip captured with the demo subject: (out dir, subject, its temp dir).
fn capture_clip() -> (PathBuf, Subject, tempfile::TempDir) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let subject = root.join("assets/subjects/demo_subject.json");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let clip = root.join("assets/clips/135_02_clip.c3d");
    skelcap(&["capture", clip.to_str().unwrap(), "--subject", subject.to_str().unwrap(), "--out-dir", out.to_str().unwrap()]);
    (out, Subject::load(&subject).unwrap(), dir)
}

/// joints.csv: per frame, joint name → position (mm).
fn read_joints_csv(path: &Path) -> Vec<Vec<(String, DVec3)>> {
    let mut frames: Vec<Vec<(String, DVec3)>> = Vec::new();
    for line in std::fs::read_to_string(path).unwrap().lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let frame: usize = f[0].parse().unwrap();
        if frames.len() <= frame {
            frames.resize(frame + 1, Vec::new());
        }
        let p = DVec3::new(f[2].parse().unwrap(), f[3].parse().unwrap(), f[4].parse().unwrap());
        frames[frame].push((f[1].to_string(), p));
    }
    frames
}

fn vec3(v: &serde_json::Value) -> DVec3 {
    let a = v.as_array().unwrap();
    DVec3::new(a[0].as_f64().unwrap(), a[1].as_f64().unwrap(), a[2].as_f64().unwrap())
}

#[test]
fn the_khronos_validator_finds_no_error_in_motion_glb() {
    let probe = Command::new("node").args(["-e", "require('gltf-validator')"]).env("NODE_PATH", node_path()).output();
    if !probe.map(|o| o.status.success()).unwrap_or(false) {
        return skip(&format!(
            "node cannot load `gltf-validator` (npm install --prefix target/gltf-validator gltf-validator@{VALIDATOR_VERSION})"
        ));
    }
    let (out, _, _dir) = capture_clip();
    let glb = out.join("motion.glb");
    let output = Command::new("node").arg("-e").arg(VALIDATE_JS).arg(&glb).env("NODE_PATH", node_path()).output().unwrap();
    assert!(output.status.success(), "validator failed: {}", String::from_utf8_lossy(&output.stderr));
    let issues: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    eprintln!(
        "gltf-validator {VALIDATOR_VERSION} on motion.glb ({} bytes): {} errors, {} warnings, {} infos, {} hints",
        std::fs::metadata(&glb).unwrap().len(),
        issues["numErrors"],
        issues["numWarnings"],
        issues["numInfos"],
        issues["numHints"]
    );
    assert_eq!(issues["numErrors"], 0, "{issues}");
    // Measured 2026-12-22: none of any severity.
    assert_eq!(issues["numWarnings"], 0, "{issues}");
    assert_eq!(issues["numInfos"], 0, "{issues}");
}

#[test]
fn pygltflib_reads_back_the_joints_the_frames_and_the_solids_of_motion_glb() {
    let module = Command::new("python3").args(["-c", "import pygltflib, numpy"]).output();
    if !module.map(|o| o.status.success()).unwrap_or(false) {
        return skip("python3 cannot import pygltflib and numpy (pip install pygltflib==1.16.5 numpy)");
    }
    let (out, subject, _dir) = capture_clip();
    let joints_csv = read_joints_csv(&out.join("joints.csv"));
    let report = cli::read_json(&out.join("report.json"));
    let (frames, rate) = (report["frames"].as_u64().unwrap() as usize, report["frame_rate"].as_f64().unwrap());
    assert_eq!(frames, 600);
    let sampled = [0, 1, 299, frames - 1];
    let list = sampled.map(|f| f.to_string()).join(",");
    let output = Command::new("python3").arg("-c").arg(READ_PY).arg(out.join("motion.glb")).arg(&list).output().unwrap();
    assert!(output.status.success(), "pygltflib reader failed: {}", String::from_utf8_lossy(&output.stderr));
    let read: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();

    // One key per frame, frame k at k / rate: the last at (frames - 1) / rate.
    assert_eq!(read["frames"].as_u64(), Some(frames as u64));
    assert_eq!(read["first_time"].as_f64(), Some(0.0));
    let duration = (frames - 1) as f64 / rate;
    let last = read["last_time"].as_f64().unwrap();
    assert!((last - duration).abs() < 1e-6, "last key at {last} s, the take's last frame at {duration} s");
    assert_eq!(read["accessor_max_time"].as_f64(), Some(last));

    // Every joint's world position at the sampled frames is joints.csv's, in Y-up metres.
    let mut worst: f64 = 0.0;
    let names = read["joints"].as_object().unwrap();
    assert_eq!(names.len(), subject.skeleton.len());
    for (k, &frame) in sampled.iter().enumerate() {
        assert_eq!(joints_csv[frame].len(), subject.skeleton.len());
        for (name, p_mm) in &joints_csv[frame] {
            let theirs = vec3(&names[name.as_str()][k]);
            worst = worst.max((theirs - gltf_from_world_point(*p_mm)).length() * 1000.0);
        }
    }
    eprintln!("pygltflib: {frames} keys over {last:.4} s; worst joint {worst:.4} mm from joints.csv at frames {list}");
    // float32 keys: about 1e-4 mm at 2 m; joints.csv rounds to 1 µm.
    assert!(worst < 0.1, "worst joint {worst} mm from joints.csv");

    // The skinned solids sit on their bones: every vertex of the left forearm within its radius
    // of the elbow-to-wrist axis (the side at the radius, the caps inside), between the two.
    let body = BodyShape::new(&subject, &BodyConfig::default());
    let radius_m = body.limbs.iter().find(|l| l.name == "l_forearm").unwrap().radius_mm / 1000.0;
    let position =
        |frame: usize, joint: &str| gltf_from_world_point(joints_csv[frame].iter().find(|(n, _)| n == joint).map(|(_, p)| *p).unwrap());
    let mut worst_radius: f64 = 0.0;
    for (k, &frame) in sampled.iter().enumerate() {
        let (elbow, wrist) = (position(frame, "l_elbow"), position(frame, "l_radiocarpal"));
        let axis = (wrist - elbow).normalize();
        let vertices = read["solids"]["l_forearm"][k].as_array().unwrap();
        let mut outermost: f64 = 0.0;
        for v in vertices {
            let d = vec3(v) - elbow;
            let along = d.dot(axis);
            assert!(along > -1e-4 && along < (wrist - elbow).length() + 1e-4, "frame {frame}: a vertex {along} m along the forearm");
            outermost = outermost.max((d - axis * along).length());
        }
        worst_radius = worst_radius.max((outermost - radius_m).abs() * 1000.0);
    }
    eprintln!(
        "pygltflib: the left forearm's skinned vertices reach its radius ({:.1} mm) from its axis within {worst_radius:.4} mm",
        radius_m * 1000.0
    );
    assert!(worst_radius < 0.1, "{worst_radius} mm");
    assert_eq!(read["solids"].as_object().unwrap().len(), 17, "8 trunk cylinders, 8 limbs and the head");
}
