//! Opening C3D files with independent Python readers (py-c3d, ezc3d) from tests.
//!
//! Include with `#[path = "common/c3d_support.rs"] mod c3d_support;`. A reader that cannot be
//! imported makes [`read_with`] return `None` after a "skipping" message, unless
//! `SKELCAP_REQUIRE_PYTHON_READERS=1`, when it panics (CI sets it so that a missing install fails).

#![allow(dead_code)]

use std::path::Path;
use std::process::Command;

/// A third-party C3D reader from PyPI.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PythonReader {
    /// The `c3d` package (py-c3d).
    PyC3d,
    /// The `ezc3d` package.
    Ezc3d,
}

/// What a reader reports for a file. Coordinates are in the file's units.
#[derive(Debug, Clone, PartialEq)]
pub struct ReaderReport {
    pub points: usize,
    pub frames: usize,
    pub rate: f64,
    /// 0-based first frame.
    pub first_frame: usize,
    pub labels: Vec<String>,
    pub units: String,
    /// Samples the reader marks invalid.
    pub invalid: usize,
    /// Sum of x + y + z over the valid samples.
    pub sum: f64,
    /// The last frame's samples as the reader gives them (`None` for an invalid one).
    pub last_frame: Vec<Option<[f64; 3]>>,
}

const PY_C3D_SCRIPT: &str = r#"
import sys, json, warnings
warnings.simplefilter("ignore")
import c3d
with open(sys.argv[1], "rb") as f:
    r = c3d.Reader(f)
    units = r.get("POINT:UNITS")
    frames, invalid, total, last = 0, 0, 0.0, []
    for _, points, _ in r.read_frames():
        frames += 1
        valid = points[:, 3] >= 0
        invalid += int((~valid).sum())
        total += float(points[valid, :3].astype("float64").sum())
        last = [[float(c) for c in p[:3]] if ok else None for p, ok in zip(points, valid)]
    print(json.dumps({
        "points": int(r.point_used), "frames": frames, "rate": float(r.point_rate),
        "first_frame": int(r.first_frame) - 1,
        "labels": [l.strip() for l in r.point_labels],
        "units": units.string_value.strip() if units is not None else "",
        "invalid": invalid, "sum": total, "last_frame": last}))
"#;

const EZC3D_SCRIPT: &str = r#"
import sys, json
import numpy as np
import ezc3d
c = ezc3d.c3d(sys.argv[1])
point = c["parameters"]["POINT"]
xyz = c["data"]["points"][:3].astype("float64")
valid = ~np.any(np.isnan(xyz), axis=0)
units = point["UNITS"]["value"] if "UNITS" in point else []
print(json.dumps({
    "points": int(point["USED"]["value"][0]), "frames": int(xyz.shape[2]),
    "rate": float(point["RATE"]["value"][0]),
    "first_frame": int(c["header"]["points"]["first_frame"]),
    "labels": [l.strip() for l in point["LABELS"]["value"]],
    "units": units[0].strip() if len(units) else "",
    "invalid": int((~valid).sum()), "sum": float(xyz[:, valid].sum()),
    "last_frame": [None if np.any(np.isnan(p)) else [float(c) for c in p] for p in xyz[:, :, -1].T]
        if xyz.shape[2] else []}))
"#;

impl PythonReader {
    pub fn module(self) -> &'static str {
        match self {
            PythonReader::PyC3d => "c3d",
            PythonReader::Ezc3d => "ezc3d",
        }
    }

    fn script(self) -> &'static str {
        match self {
            PythonReader::PyC3d => PY_C3D_SCRIPT,
            PythonReader::Ezc3d => EZC3D_SCRIPT,
        }
    }

    /// Whether `import <module>` works; if not, either print why the caller skips or, when
    /// `SKELCAP_REQUIRE_PYTHON_READERS=1`, panic.
    pub fn available(self) -> bool {
        let import = Command::new("python3").args(["-c", &format!("import {}", self.module())]).output();
        let problem = match &import {
            Ok(out) if out.status.success() => return true,
            Ok(out) => String::from_utf8_lossy(&out.stderr).lines().last().unwrap_or("").to_string(),
            Err(e) => format!("cannot run python3: {e}"),
        };
        let pip = match self {
            PythonReader::PyC3d => "c3d",
            PythonReader::Ezc3d => "ezc3d",
        };
        if std::env::var("SKELCAP_REQUIRE_PYTHON_READERS").as_deref() == Ok("1") {
            panic!("SKELCAP_REQUIRE_PYTHON_READERS=1 but `import {}` fails ({problem}); pip install {pip}", self.module());
        }
        eprintln!("skipping: Python module `{}` not available ({problem}); pip install {pip}", self.module());
        false
    }
}

/// Open `path` with `reader`; `None` (after a skip message) when the reader is not installed.
/// Panics if the reader is installed but rejects the file.
pub fn read_with(reader: PythonReader, path: &Path) -> Option<ReaderReport> {
    if !reader.available() {
        return None;
    }
    let out = Command::new("python3").args(["-c", reader.script()]).arg(path).output().expect("python3 ran a moment ago");
    assert!(out.status.success(), "{} rejects {}: {}", reader.module(), path.display(), String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("reader script prints JSON");
    let count = |k: &str| v[k].as_u64().unwrap_or_else(|| panic!("{k} missing in {v}")) as usize;
    let number = |k: &str| v[k].as_f64().unwrap_or_else(|| panic!("{k} missing in {v}"));
    Some(ReaderReport {
        points: count("points"),
        frames: count("frames"),
        rate: number("rate"),
        first_frame: count("first_frame"),
        labels: v["labels"].as_array().into_iter().flatten().map(|l| l.as_str().unwrap_or("").to_string()).collect(),
        units: v["units"].as_str().unwrap_or("").to_string(),
        invalid: count("invalid"),
        sum: number("sum"),
        last_frame: v["last_frame"]
            .as_array()
            .into_iter()
            .flatten()
            .map(|p| p.as_array().map(|c| [0, 1, 2].map(|k| c[k].as_f64().expect("a coordinate"))))
            .collect(),
    })
}
