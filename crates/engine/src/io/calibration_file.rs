//! `calibration.toml` (the anipose / Pose2Sim convention): one `[cam_N]` table per camera, either
//! in OpenCV form (`matrix`, `distortions`, `rotation`, `translation`) or as the paper's raw 3x4
//! `projection` matrix. Other tables are ignored.
//!
//! In: the file and the take's millimetres-per-unit. Out: cameras indexed by N (lengths in mm).
//! Camera indices must be 0..n with none missing, since `centroids.csv` refers to them.

use std::path::Path;

use glam::{DMat3, DVec3};

use crate::geometry::camera::{Camera, CameraForm};
use crate::io::error::{read_text, toml_line, TakeError};

/// Read `calibration.toml`; translations are multiplied by `mm_per_unit`.
pub fn read(path: &Path, mm_per_unit: f64) -> Result<(Vec<Camera>, Vec<String>), TakeError> {
    let text = read_text(path)?;
    parse(path, &text, mm_per_unit)
}

/// Parse the text of a `calibration.toml`.
pub fn parse(path: &Path, text: &str, mm_per_unit: f64) -> Result<(Vec<Camera>, Vec<String>), TakeError> {
    let table: toml::Table =
        text.parse().map_err(|e: toml::de::Error| TakeError::syntax(path, toml_line(text, &e), e.message().to_string()))?;
    let mut warnings = Vec::new();
    let mut indexed: Vec<(usize, Camera)> = Vec::new();
    for (key, value) in &table {
        let Some(index) = key.strip_prefix("cam_").and_then(|n| n.parse::<usize>().ok()) else {
            if key.starts_with("cam") {
                warnings.push(format!("{}: table `{key}` is not named cam_N; ignored", path.display()));
            }
            continue;
        };
        let toml::Value::Table(cam) = value else {
            return Err(TakeError::field(path, None, key.as_str(), "must be a table"));
        };
        indexed.push((index, parse_camera(path, key, cam, mm_per_unit)?));
    }
    if indexed.is_empty() {
        return Err(TakeError::syntax(path, None, "no [cam_N] tables"));
    }
    indexed.sort_by_key(|(i, _)| *i);
    for (expected, (index, _)) in indexed.iter().enumerate() {
        if *index != expected {
            return Err(TakeError::field(
                path,
                None,
                format!("cam_{expected}"),
                "missing (cameras must be numbered 0, 1, 2, ... without gaps)",
            ));
        }
    }
    Ok((indexed.into_iter().map(|(_, c)| c).collect(), warnings))
}

fn parse_camera(path: &Path, key: &str, cam: &toml::Table, mm_per_unit: f64) -> Result<Camera, TakeError> {
    let field = |name: &str| format!("{key}.{name}");
    let err = |name: &str, problem: String| TakeError::field(path, None, field(name), problem);
    let name = match cam.get("name") {
        Some(toml::Value::String(s)) => s.clone(),
        Some(_) => return Err(err("name", "must be a string".into())),
        None => key.to_string(),
    };
    let size = numbers(cam.get("size"), 2).map_err(|p| err("size", p.to_string()))?;
    if size.iter().any(|&v| !(v >= 1.0 && v.fract() == 0.0 && v < 1e6)) {
        return Err(err("size", format!("must be two positive whole pixel counts, got {size:?}")));
    }
    let size = [size[0] as u32, size[1] as u32];
    let camera = if let Some(projection) = cam.get("projection") {
        let rows = matrix(Some(projection), 3, 4).map_err(|p| err("projection", p.to_string()))?;
        let p = [0, 1, 2].map(|r| [0, 1, 2, 3].map(|c| rows[r * 4 + c]));
        Camera::from_projection(name, size, p).map_err(|e| err("projection", e.to_string()))?
    } else {
        let m = matrix(cam.get("matrix"), 3, 3).map_err(|p| err("matrix", p.to_string()))?;
        let k = DMat3::from_cols(DVec3::new(m[0], m[3], m[6]), DVec3::new(m[1], m[4], m[7]), DVec3::new(m[2], m[5], m[8]));
        if m[3] != 0.0 || m[6] != 0.0 || m[7] != 0.0 || m[8] != 1.0 {
            return Err(err("matrix", "must be upper triangular with a 1 in the corner".into()));
        }
        let distortion = match cam.get("distortions") {
            None => vec![0.0; 5],
            Some(v) => {
                let d = numbers(Some(v), usize::MAX).map_err(|p| err("distortions", p.to_string()))?;
                if d.len() > 5 || d.is_empty() {
                    return Err(err("distortions", format!("expected 1 to 5 coefficients (k1 k2 p1 p2 k3), got {}", d.len())));
                }
                d
            }
        };
        let mut dist = [0.0; 5];
        dist[..distortion.len()].copy_from_slice(&distortion);
        let r = numbers(cam.get("rotation"), 3).map_err(|p| err("rotation", p.to_string()))?;
        let t = numbers(cam.get("translation"), 3).map_err(|p| err("translation", p.to_string()))?;
        Camera::from_opencv(name, size, k, dist, DVec3::new(r[0], r[1], r[2]), DVec3::new(t[0], t[1], t[2]))
            .map_err(|e| err("camera", e.to_string()))?
    };
    Ok(if mm_per_unit != 1.0 { camera.scaled_lengths(mm_per_unit) } else { camera })
}

fn number(v: &toml::Value) -> Option<f64> {
    match v {
        toml::Value::Float(f) => Some(*f),
        toml::Value::Integer(i) => Some(*i as f64),
        _ => None,
    }
}

/// What is wrong with a field that should hold numbers (the problem of a [`TakeError::Field`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
enum NumbersProblem {
    #[error("missing")]
    Missing,
    #[error("must be an array of numbers")]
    NotAnArray,
    #[error("expected {expected} numbers, got {found}")]
    LengthMismatch { expected: usize, found: usize },
    #[error("must contain only numbers")]
    NotANumber,
    #[error("contains a non-finite number")]
    NonFinite,
    #[error("must be a {rows}x{cols} array of arrays")]
    NotAMatrix { rows: usize, cols: usize },
    #[error("expected {expected} rows, got {found}")]
    RowCountMismatch { expected: usize, found: usize },
    #[error("row {row}: {problem}")]
    Row { row: usize, problem: Box<NumbersProblem> },
}

/// A flat array of `len` numbers (`usize::MAX`: any length).
fn numbers(v: Option<&toml::Value>, len: usize) -> Result<Vec<f64>, NumbersProblem> {
    let Some(v) = v else { return Err(NumbersProblem::Missing) };
    let toml::Value::Array(items) = v else { return Err(NumbersProblem::NotAnArray) };
    if len != usize::MAX && items.len() != len {
        return Err(NumbersProblem::LengthMismatch { expected: len, found: items.len() });
    }
    let values: Option<Vec<f64>> = items.iter().map(number).collect();
    let values = values.ok_or(NumbersProblem::NotANumber)?;
    if values.iter().any(|x| !x.is_finite()) {
        return Err(NumbersProblem::NonFinite);
    }
    Ok(values)
}

/// A `rows` x `cols` nested array, row-major.
fn matrix(v: Option<&toml::Value>, rows: usize, cols: usize) -> Result<Vec<f64>, NumbersProblem> {
    let Some(v) = v else { return Err(NumbersProblem::Missing) };
    let toml::Value::Array(items) = v else { return Err(NumbersProblem::NotAMatrix { rows, cols }) };
    if items.len() != rows {
        return Err(NumbersProblem::RowCountMismatch { expected: rows, found: items.len() });
    }
    let mut out = Vec::with_capacity(rows * cols);
    for (r, row) in items.iter().enumerate() {
        out.extend(numbers(Some(row), cols).map_err(|p| NumbersProblem::Row { row: r, problem: Box::new(p) })?);
    }
    Ok(out)
}

/// Write cameras (lengths in mm) as `calibration.toml` text in the take's unit, each in the form it
/// was given.
pub fn to_toml(cameras: &[Camera], mm_per_unit: f64) -> String {
    let mut s = String::new();
    let arr = |v: &[f64]| format!("[{}]", v.iter().map(|x| format!("{x:?}")).collect::<Vec<_>>().join(", "));
    for (i, cam) in cameras.iter().enumerate() {
        let cam = if mm_per_unit != 1.0 { cam.scaled_lengths(1.0 / mm_per_unit) } else { cam.clone() };
        s += &format!("[cam_{i}]\nname = {}\nsize = [{}, {}]\n", toml::Value::String(cam.name.clone()), cam.size[0], cam.size[1]);
        match cam.form {
            CameraForm::Projection => {
                let p = cam.projection_rows();
                s += &format!("projection = [{}, {}, {}]\n", arr(&p[0]), arr(&p[1]), arr(&p[2]));
            }
            CameraForm::OpenCv => {
                let k = cam.intrinsics.transpose().to_cols_array(); // row-major
                s += &format!("matrix = [{}, {}, {}]\n", arr(&k[0..3]), arr(&k[3..6]), arr(&k[6..9]));
                s += &format!("distortions = {}\n", arr(&cam.distortion));
                s += &format!("rotation = {}\n", arr(&cam.rodrigues().to_array()));
                s += &format!("translation = {}\n", arr(&cam.camera_from_world_translation.to_array()));
            }
        }
        s += "\n";
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    const TWO: &str = r#"
[cam_0]
name = "cam0"
size = [2048, 2048]
matrix = [[1600.0, 0.0, 1024.0], [0.0, 1600.0, 1024.0], [0.0, 0.0, 1.0]]
distortions = [-0.1, 0.01, 0.0, 0.0, 0.0]
rotation = [0.1, -2.0, 0.3]
translation = [120.0, 900.0, 4500.0]

[cam_1]
name = "cam1"
size = [2048, 2048]
projection = [[1600.0, 0.0, 1024.0, 100.0], [0.0, 1600.0, 1024.0, 200.0], [0.0, 0.0, 1.0, 4000.0]]

[metadata]
note = "ignored"
"#;

    #[test]
    fn both_forms_parse_and_round_trip() {
        let (cams, warnings) = parse(Path::new("calibration.toml"), TWO, 1.0).unwrap();
        assert!(warnings.is_empty());
        assert_eq!(cams.len(), 2);
        assert_eq!(cams[1].form, CameraForm::Projection);
        let x = DVec3::new(30.0, -20.0, 700.0);
        let direct = glam::DVec2::new(
            (1600.0 * x.x + 1024.0 * x.z + 100.0) / (x.z + 4000.0),
            (1600.0 * x.y + 1024.0 * x.z + 200.0) / (x.z + 4000.0),
        );
        assert!((cams[1].project(x).unwrap() - direct).length() < 1e-9);
        let text = to_toml(&cams, 1.0);
        let (back, _) = parse(Path::new("c.toml"), &text, 1.0).unwrap();
        for (a, b) in cams.iter().zip(&back) {
            let p = DVec3::new(100.0, -300.0, 900.0);
            assert!((a.project(p).unwrap() - b.project(p).unwrap()).length() < 1e-9);
            assert_eq!(a.form, b.form);
        }
    }

    #[test]
    fn metres_are_scaled_to_mm() {
        let (mm, _) = parse(Path::new("c.toml"), TWO, 1.0).unwrap();
        let (m, _) = parse(Path::new("c.toml"), TWO, 1000.0).unwrap();
        assert!((m[0].centre() - mm[0].centre() * 1000.0).length() < 1e-6);
        let text = to_toml(&m, 1000.0);
        assert!(text.contains("translation = [120.0, 900.0, 4500.0]") || text.contains("translation = [120.00000000000001"), "{text}");
    }

    #[test]
    fn errors_name_the_camera_and_field() {
        let bad = TWO.replace("rotation = [0.1, -2.0, 0.3]", "rotation = [0.1, nan, 0.3]");
        let e = parse(Path::new("c.toml"), &bad, 1.0).unwrap_err().to_string();
        assert_eq!(e, "c.toml: field `cam_0.rotation`: contains a non-finite number");
        let bad = TWO.replace("[0.0, 0.0, 1.0, 4000.0]", "[0.0, 0.0, 0.0, 4000.0]");
        let e = parse(Path::new("c.toml"), &bad, 1.0).unwrap_err().to_string();
        assert!(e.contains("cam_1.projection") && e.contains("degenerate"), "{e}");
        let bad = TWO.replace("[cam_1]", "[cam_2]");
        let e = parse(Path::new("c.toml"), &bad, 1.0).unwrap_err().to_string();
        assert!(e.contains("cam_1") && e.contains("missing"), "{e}");
        let e = parse(Path::new("c.toml"), "", 1.0).unwrap_err().to_string();
        assert!(e.contains("no [cam_N]"), "{e}");
    }
}
