//! The outputs' limits, checked before a command's work starts: a take that `markers.c3d` or
//! `markers.trc` cannot hold (too many markers, labels the format cannot store, a first frame past
//! C3D's 16-bit header, more frames than POINT:LONG_FRAMES counts, no positive frame rate) is
//! refused in one line, exit status 2, before minutes of tracking and with nothing written
//! (take-format.md, "Takes of any length").
//!
//! In: what the command will write — the marker names, the frame range, the rate and the unit.
//! Out: `Ok`, or the first limit broken, naming the output file. The check asks the writers
//! themselves ([`C3dShape::check_writable`], and [`trc::to_text`] on no frames), so it cannot
//! disagree with what they later write. The BVH and the CSV files have no limit the take's shape
//! can break (the BVH's frame rate is C3D's).

use std::path::Path;

use anyhow::Context;

use skelcap_engine::io::c3d::{C3dPoints, C3dShape, C3dUnit};
use skelcap_engine::io::take::{FrameRange, Units};
use skelcap_engine::io::trc::{self, UpAxis};

/// What a command will write: its markers over its frames.
#[derive(Debug, Clone, Copy)]
pub struct PlannedOutputs<'a> {
    /// The output folder, for the error message.
    pub out_dir: &'a Path,
    /// The markers of `markers.c3d` / `markers.trc`, in order.
    pub marker_names: &'a [String],
    pub range: FrameRange,
    /// Frames per second.
    pub frame_rate: f64,
    /// The unit the marker files are written in.
    pub units: Units,
    /// Whether `markers.trc` is among the outputs.
    pub trc: bool,
}

impl PlannedOutputs<'_> {
    /// `Ok` when every output can hold the take; else the limit, as "DIR/FILE: why".
    pub fn check(&self) -> anyhow::Result<()> {
        let units = Some(C3dUnit::from(self.units));
        let (first_frame, frame_count) = (self.range.start, self.range.len());
        let shape = C3dShape { labels: self.marker_names, first_frame, frame_count, frame_rate: self.frame_rate, units };
        let refused = |file: &str| format!("{}: refused before the work starts", self.out_dir.join(file).display());
        shape.check_writable().with_context(|| refused("markers.c3d"))?;
        if self.trc {
            let no_frames = C3dPoints {
                labels: self.marker_names.to_vec(),
                frame_rate: self.frame_rate,
                first_frame,
                frame_count: 0,
                units,
                positions: Vec::new(),
            };
            trc::to_text(&no_frames, "markers.trc", UpAxis::Y).with_context(|| refused("markers.trc"))?;
        }
        Ok(())
    }
}
