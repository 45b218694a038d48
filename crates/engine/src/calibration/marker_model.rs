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
    /// RMS distance of the marker from that offset over the take, mm.
    pub offset_spread_mm: f64,
    /// Frames in which the marker was seen and fitted.
    pub frames: usize,
}
