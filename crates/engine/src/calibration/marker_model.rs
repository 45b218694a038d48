//! The marker model (§3.1.4, with §4.3.5's rigid offsets): for each marker, the sphere about its
//! joint on which it moves, and its offset in the segment that carries it, with their spreads
//! over the gym. Calibration derives it; the subject file stores it; capture identifies and
//! fits by it.

/// One marker of the subject's marker model.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MarkerModel {
    pub name: String,
    /// The joint whose sphere the marker lives on (the label joint).
    pub joint: String,
    /// Median marker-to-joint distance, mm (the paper's marker model).
    pub sphere_radius_mm: f64,
    /// Spread (median absolute deviation) of that distance over the take, mm.
    pub sphere_spread_mm: f64,
    /// The joint whose segment carries the marker rigidly (the label joint or its parent).
    pub segment_joint: String,
    /// Median position in that segment's frame, mm (§4.3.5's rigid offset).
    pub offset_in_segment_mm: [f64; 3],
    /// RMS distance of the marker from that offset over the take, mm; infinite (`null` in the
    /// file, as JSON has no infinity) for a marker the calibration never saw fitted.
    #[serde(deserialize_with = "null_as_infinity")]
    pub offset_spread_mm: f64,
    /// Frames in which the marker was seen and fitted.
    pub frames: usize,
}

/// A spread stored as `null` (serde_json writes a non-finite number so) reads back as infinite.
fn null_as_infinity<'de, D: serde::Deserializer<'de>>(deserializer: D) -> Result<f64, D::Error> {
    let value: Option<f64> = serde::Deserialize::deserialize(deserializer)?;
    Ok(value.unwrap_or(f64::INFINITY))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_never_fitted_marker_s_infinite_spread_survives_the_file() {
        let model = MarkerModel {
            name: "RTOE".into(),
            joint: "r_talocrural".into(),
            sphere_radius_mm: 120.0,
            sphere_spread_mm: 120.0,
            segment_joint: "r_talocrural".into(),
            offset_in_segment_mm: [0.0; 3],
            offset_spread_mm: f64::INFINITY,
            frames: 0,
        };
        let text = serde_json::to_string(&model).unwrap();
        assert!(text.contains("\"offset_spread_mm\":null"), "{text}");
        let back: MarkerModel = serde_json::from_str(&text).unwrap();
        assert_eq!(back.offset_spread_mm, f64::INFINITY);
        assert_eq!(back.sphere_radius_mm, 120.0);
    }
}
