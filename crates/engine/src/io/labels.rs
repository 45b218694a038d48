//! `labels.csv`: the first-frame labels the labelling dialog produces (§3.1.1: "the user is asked
//! to associate each marker to a joint"; §3.2: in capture takes, to a marker of the subject model).
//!
//! In: `marker,joint,x,y,z` rows; each says the marker reconstructed nearest to (x, y, z) in the
//! first processed frame is `marker`, attached to H-Anim joint `joint`. Out: [`Label`]s in mm.

use std::path::Path;

use glam::DVec3;

use crate::io::error::{read_text, TakeError};

/// The H-Anim (ISO/IEC 19774) joints a labels file may name (take-format.md, "Joint names").
pub const LABEL_JOINT_NAMES: [&str; 20] = [
    "humanoid_root",
    "sacroiliac",
    "vl5",
    "vt10",
    "vc7",
    "skullbase",
    "l_hip",
    "l_knee",
    "l_talocrural",
    "r_hip",
    "r_knee",
    "r_talocrural",
    "l_sternoclavicular",
    "l_shoulder",
    "l_elbow",
    "l_radiocarpal",
    "r_sternoclavicular",
    "r_shoulder",
    "r_elbow",
    "r_radiocarpal",
];

/// One first-frame label.
#[derive(Debug, Clone, PartialEq)]
pub struct Label {
    pub marker: String,
    pub joint: String,
    /// Approximate position in mm (a user's click).
    pub position: DVec3,
}

/// Read `labels.csv`; positions are multiplied by `mm_per_unit`.
pub fn read_csv(path: &Path, mm_per_unit: f64) -> Result<Vec<Label>, TakeError> {
    parse_csv(path, &read_text(path)?, mm_per_unit)
}

/// Parse the text of a `labels.csv`.
pub fn parse_csv(path: &Path, text: &str, mm_per_unit: f64) -> Result<Vec<Label>, TakeError> {
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let Some((_, header)) = lines.next() else {
        return Err(TakeError::syntax(path, None, "empty file (expected a header marker,joint,x,y,z)"));
    };
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let mut columns = [0usize; 5];
    for (slot, name) in columns.iter_mut().zip(["marker", "joint", "x", "y", "z"]) {
        *slot = names
            .iter()
            .position(|n| *n == name)
            .ok_or_else(|| TakeError::field(path, Some(1), name, format!("column missing from header `{header}`")))?;
    }
    let mut labels: Vec<Label> = Vec::new();
    for (index, line) in lines {
        let line_no = Some(index + 1);
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if fields.len() < names.len() {
            return Err(TakeError::syntax(path, line_no, format!("expected {} fields, found {}", names.len(), fields.len())));
        }
        let marker = fields[columns[0]].to_string();
        if marker.is_empty() {
            return Err(TakeError::field(path, line_no, "marker", "empty marker name"));
        }
        if labels.iter().any(|l| l.marker == marker) {
            return Err(TakeError::field(path, line_no, "marker", format!("marker `{marker}` is labelled twice")));
        }
        let joint = fields[columns[1]].to_string();
        if !LABEL_JOINT_NAMES.contains(&joint.as_str()) {
            return Err(TakeError::field(
                path,
                line_no,
                "joint",
                format!("unknown joint `{joint}` (expected an H-Anim name such as l_elbow; see take-format.md)"),
            ));
        }
        let mut xyz = [0.0; 3];
        for (k, axis) in ["x", "y", "z"].into_iter().enumerate() {
            let field = fields[columns[2 + k]];
            xyz[k] = field
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| TakeError::field(path, line_no, axis, format!("`{field}` is not a finite coordinate")))?;
        }
        labels.push(Label { marker, joint, position: DVec3::from_array(xyz) * mm_per_unit });
    }
    Ok(labels)
}

/// Labels as `labels.csv` text in the take's unit.
pub fn to_csv(labels: &[Label], mm_per_unit: f64) -> String {
    let mut s = String::from("marker,joint,x,y,z\n");
    // A micrometre in either unit.
    let decimals = if mm_per_unit > 1.0 { 6 } else { 3 };
    for l in labels {
        let p = l.position / mm_per_unit;
        s += &format!("{},{},{:.*},{:.*},{:.*}\n", l.marker, l.joint, decimals, p.x, decimals, p.y, decimals, p.z);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_parse_and_round_trip() {
        let text = "marker,joint,x,y,z\nLFHD,skullbase,-1195.2,-285.3,1745.9\nC7,vc7,-1230.8,-140.2,1490.0\n";
        let labels = parse_csv(Path::new("labels.csv"), text, 1.0).unwrap();
        assert_eq!(labels.len(), 2);
        assert_eq!(labels[1].joint, "vc7");
        assert_eq!(parse_csv(Path::new("l"), &to_csv(&labels, 1.0), 1.0).unwrap(), labels);
    }

    #[test]
    fn unknown_joint_and_bad_numbers_are_rejected_with_line() {
        let e = parse_csv(Path::new("labels.csv"), "marker,joint,x,y,z\nA,l_elbow,1,2,3\nB,elbow_left,1,2,3\n", 1.0).unwrap_err();
        assert!(e.to_string().starts_with("labels.csv:3: field `joint`: unknown joint `elbow_left`"), "{e}");
        let e = parse_csv(Path::new("labels.csv"), "marker,joint,x,y,z\nA,l_elbow,1,inf,3\n", 1.0).unwrap_err();
        assert_eq!(e.to_string(), "labels.csv:2: field `y`: `inf` is not a finite coordinate");
        let e = parse_csv(Path::new("labels.csv"), "marker,joint,x,y,z\nA,l_elbow,1,2,3\nA,l_knee,1,2,3\n", 1.0).unwrap_err();
        assert!(e.to_string().contains("labelled twice"), "{e}");
    }
}
