//! C3D files (in progress: helper fills in reading via c3dio and writing of markers.c3d).

use std::path::Path;

use glam::DVec3;

/// Errors reading or writing a C3D file.
#[derive(Debug, thiserror::Error)]
pub enum C3dError {
    #[error("{}: {message}", path.display())]
    Invalid { path: std::path::PathBuf, message: String },
}

/// The 3-D points of a C3D file, frame-major, in millimetres; a gap is a NaN position.
#[derive(Debug, Clone, PartialEq)]
pub struct C3dPoints {
    /// Point labels with any subject prefix (`Male:`) removed.
    pub labels: Vec<String>,
    /// POINT:RATE, frames per second.
    pub frame_rate: f64,
    /// The file's first frame number (0-based).
    pub first_frame: usize,
    pub frame_count: usize,
    /// The file's POINT:UNITS ("mm" or "m"); positions are converted to millimetres.
    pub units: String,
    /// `positions[frame * labels.len() + point]`, mm, NaN where the point is missing.
    pub positions: Vec<DVec3>,
}

impl C3dPoints {
    pub fn read(path: &Path) -> Result<Self, C3dError> {
        Err(C3dError::Invalid { path: path.to_path_buf(), message: "C3D reading not built yet".into() })
    }
}
