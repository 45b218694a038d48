//! Take I/O (`../shared/spec/take-format.md`): the take folder and its manifest, the cameras'
//! calibration file, the unlabelled 2-D centroids, the first-frame labels, labelled trajectories
//! (`markers.csv`), C3D and TRC files of 3-D points, and outputs staged and committed atomically.
//!
//! Every reader returns a [`error::TakeError`] (or its own error) naming the file, the line or
//! field, and what is wrong.

pub mod c3d;
pub mod calibration_file;
pub mod centroid_stream;
pub mod centroids;
pub mod confine;
pub mod error;
pub mod labels;
pub mod output_dir;
pub mod take;
pub mod trajectories;
pub mod trc;
