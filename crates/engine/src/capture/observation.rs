//! What the capture steps pass between them: an observation of a marker candidate (a
//! reconstructed point, or a point of 3-D input) with the views it rests on, and the small
//! helpers on lists of them.

use glam::DVec3;

use crate::io::trajectories::{MarkerSample, Source};
use crate::stereo::triangulation::{Point3, ViewList};

/// An observation of a marker candidate in one frame.
#[derive(Debug, Clone, Copy)]
pub(super) struct Observation {
    pub(super) position: DVec3,
    /// Camera views (empty for 3-D input).
    pub(super) views: ViewList,
    /// Supporting views (3 for a 3-D input point: it counts as reliably reconstructed).
    pub(super) view_count: u8,
    /// RMS reprojection residual over `views`, px (NaN for 3-D input).
    pub(super) rms_px: f64,
}

impl Observation {
    pub(super) fn of(point: &Point3) -> Self {
        Self { position: point.position, views: point.views, view_count: point.views.len() as u8, rms_px: point.rms_px }
    }

    pub(super) fn source(&self) -> Source {
        if self.view_count >= 3 {
            Source::Trinocular
        } else {
            Source::Binocular
        }
    }
}

/// A point a tracked marker takes ([`crate::capture::step2_tracking::Tracking::track_choices`]).
pub(super) struct TrackChoice {
    pub(super) marker: usize,
    pub(super) point: usize,
    /// From where the track leads, and that neighbourhood's radius.
    pub(super) distance_mm: f64,
    pub(super) radius_mm: f64,
}

pub(super) fn point_observation(p: DVec3) -> Observation {
    Observation { position: p, views: ViewList::default(), view_count: 3, rms_px: f64::NAN }
}

/// Drop the observations flagged in `used`.
pub(super) fn remove_used(observations: &mut Vec<Observation>, used: &[bool]) {
    let mut k = 0;
    observations.retain(|_| {
        k += 1;
        !used[k - 1]
    });
}

/// Keep the two smallest values seen.
pub(super) fn keep_two(best: &mut [f64; 2], d: f64) {
    if d < best[0] {
        best[1] = best[0];
        best[0] = d;
    } else if d < best[1] {
        best[1] = d;
    }
}

/// Per marker, its sample's position unless step 4 bound it onto its sphere (a bound position is
/// the model's, not the marker's): what rigid partners are checked against.
pub(super) fn positions_at_their_points(samples: &[Option<MarkerSample>]) -> Vec<Option<DVec3>> {
    samples.iter().map(|s| s.filter(|s| s.source != Source::Bound).map(|s| s.position)).collect()
}
