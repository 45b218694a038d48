//! What capture remembers from frame to frame ([`Memory`]): each marker's last positions and
//! track, where it last sat in its segment, its image tracks in the cameras, the last two fitted
//! postures, and which markers are followed off the skeleton.

use glam::{DVec2, DVec3};

use crate::capture::config::CaptureConfig;
use crate::capture::model::CaptureModel;
use crate::skeleton::kinematics::JointFrames;
use crate::skeleton::Pose;

/// The state a capture carries from one frame to the next.
pub(super) struct Memory {
    pub(super) history: Vec<MarkerHistory>,
    /// The fitted postures of f−1 and f−2.
    pub(super) poses: [Pose; 2],
    /// Frames captured so far.
    pub(super) frames_seen: usize,
    /// Markers followed by their own track off where the skeleton carries them
    /// ([`crate::capture::inventory::Inventory::follow_unexplained_tracks`]): not fitted, and
    /// their offsets not learnt.
    pub(super) detached: Vec<bool>,
    /// Per marker and camera (`m * cameras + c`), where its image was in the last two frames
    /// (undistorted pixels; `[f-1, f-2]`), while it was seen there frame after frame: the lone
    /// views of step 5 follow these image tracks.
    pub(super) image_tracks: Vec<[Option<DVec2>; 2]>,
    /// Scratch of `image_tracks`' update: where each marker was seen in each camera this frame.
    pub(super) image_now: Vec<Option<DVec2>>,
    /// Whether the last frame's fit explained its markers well enough
    /// ([`CaptureConfig::velocity_trust_rms_mm`]) for the next prediction to extrapolate from it.
    pub(super) velocity_trusted: bool,
    /// The last frame each (marker, decision kind) was recorded in: a decision that repeats
    /// frame after frame is one episode for the review queue, recorded where it starts.
    pub(super) last_decided: std::collections::HashMap<(String, crate::tracking::DecisionKind), usize>,
}

impl Memory {
    /// Nothing remembered yet, for `markers` markers seen by `cameras` cameras; both postures
    /// `rest`.
    pub(super) fn new(markers: usize, cameras: usize, rest: Pose) -> Self {
        Self {
            history: vec![MarkerHistory::default(); markers],
            poses: [rest.clone(), rest],
            frames_seen: 0,
            detached: vec![false; markers],
            image_tracks: vec![[None; 2]; markers * cameras],
            image_now: vec![None; markers * cameras],
            velocity_trusted: true,
            last_decided: std::collections::HashMap::new(),
        }
    }

    /// Where marker m sat in its segment when last observed, if that is recent.
    pub(super) fn live_offset(&self, model: &CaptureModel, m: usize) -> Option<DVec3> {
        let (offset, seen) = self.history[m].live_offset?;
        (self.frames_seen.saturating_sub(seen) <= model.config.live_offset_frames).then_some(offset)
    }

    /// Marker m's offset in its segment where it last sat when that is recent, else its
    /// calibrated one: where a missing marker is looked for and filled.
    pub(super) fn carried_offset(&self, model: &CaptureModel, m: usize) -> DVec3 {
        self.live_offset(model, m).unwrap_or(model.subject.markers[m].offset_in_segment)
    }

    /// Where `frames` carry marker m at its [`Self::carried_offset`].
    pub(super) fn carried_position(&self, model: &CaptureModel, m: usize, frames: &JointFrames) -> DVec3 {
        frames.point(model.subject.markers[m].segment_joint, self.carried_offset(model, m))
    }
}

/// Per-marker memory.
#[derive(Debug, Clone, Default)]
pub(super) struct MarkerHistory {
    /// Positions at f−1, f−2, f−3 (any source).
    pub(super) positions: [DVec3; 3],
    /// Whether each was observed (reconstructed and identified, not bound or predicted).
    pub(super) observed: [bool; 3],
    /// Where the marker sat in its segment's fitted frame when last observed, and that frame's
    /// number: a gap is filled from there rather than from the calibrated offset. Real markers
    /// slip and skin slides (a real toe marker drifts 20-60 mm over a karate take, a wrist's
    /// offset follows the forearm's pronation), and the segment's fit errs alike before and
    /// in the gap. The frame is counted from the capture's first frame.
    pub(super) live_offset: Option<(DVec3, usize)>,
    pub(super) last_track: Option<LastTrack>,
}

impl MarkerHistory {
    /// Records this frame's position; `gap_frames` as in [`Self::tracked_prediction`].
    pub(super) fn push(&mut self, position: DVec3, observed: bool, frame_index: usize, gap_frames: usize) {
        self.positions = [position, self.positions[0], self.positions[1]];
        self.observed = [observed, self.observed[0], self.observed[1]];
        self.last_track = match self.observed {
            [true, true, third] => {
                let [x1, x2, x3] = self.positions;
                let acceleration = if third { (x1 - 2.0 * x2 + x3).length() } else { 0.0 };
                Some(LastTrack { position: x1, velocity: x1 - x2, acceleration, frame_index })
            }
            // Back after a gap its track spans: the velocity across it.
            [true, false, _] => self.last_track.filter(|last| last.reaches(frame_index, gap_frames)).map(|last| {
                let frames = frame_index.saturating_sub(last.frame_index).max(1) as f64;
                LastTrack { position, velocity: (position - last.position) / frames, acceleration: 0.0, frame_index }
            }),
            _ => self.last_track,
        };
    }

    /// Where to look for the marker this frame and how far around (mm): its position
    /// extrapolated from its last two observations, in a neighbourhood growing with its last
    /// acceleration (§4.3.1), when they were f−1 and f−2; across a gap of up to
    /// `gap_frames` frames since (0 in 2-D input), at constant velocity in a neighbourhood as
    /// many times wider as frames have passed. Its f−1 position in the wide `start_radius_mm`
    /// when only f−1 was observed and f−1 is the labelled first frame (`just_started`). A
    /// marker that comes back after one observation and no track waits a frame for its
    /// velocity: a zero-velocity guess there grabs neighbours.
    pub(super) fn tracked_prediction(
        &self,
        config: &CaptureConfig,
        frame_index: usize,
        just_started: bool,
        gap_frames: usize,
    ) -> Option<(DVec3, f64)> {
        if just_started && self.observed[..2] == [true, false] {
            return Some((self.positions[0], config.start_radius_mm));
        }
        let track = self.last_track?;
        let frames = frame_index.checked_sub(track.frame_index)?;
        if frames == 0 || !track.reaches(frame_index, gap_frames) {
            return None;
        }
        let k = frames as f64;
        let radius = ((config.search_radius_mm + config.radius_per_acceleration * track.acceleration) * k).min(config.max_search_radius_mm);
        Some((track.position + k * track.velocity, radius))
    }
}

/// A marker's last observation and its velocity: from the observation before it, in the frame
/// before or across a gap the track spans.
#[derive(Debug, Clone, Copy)]
pub(super) struct LastTrack {
    pub(super) position: DVec3,
    /// Per frame.
    pub(super) velocity: DVec3,
    /// |x1 − 2x2 + x3| when the frame before was observed too, else 0, mm/frame².
    pub(super) acceleration: f64,
    /// Counted from the capture's first frame.
    pub(super) frame_index: usize,
}

impl LastTrack {
    /// Whether a track that spans gaps of up to `gap_frames` frames reaches frame `frame_index`.
    pub(super) fn reaches(&self, frame_index: usize, gap_frames: usize) -> bool {
        frame_index <= self.frame_index + 1 + gap_frames
    }
}
