//! The timeline's transport beyond the shown frame: the visible window (zoom), the in/out range
//! playback keeps to, loop, playback speed, and the selected frame range.
//!
//! In: commands (zoom, mark in/out, loop, speed) and the graphs' drag. Out: the window the timeline
//! strip, its slider and the trajectory graphs show ([`Transport::visible`]), the range playback
//! runs over ([`Transport::play_range`]) with its rate factor, and [`FrameRange`]s the range edits
//! act on (the app's `selected_range`). Frames are stored-frame indices (0 = the run's first
//! frame), inclusive at both ends. Zooming divides or multiplies the window's length by
//! [`TransportConfig::zoom_step`] about a centre frame, never below
//! [`TransportConfig::min_view_frames`].

/// A range of stored frames, `start..=end` (`start <= end`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct FrameRange {
    /// First frame of the range.
    pub start: usize,
    /// Last frame of the range (inclusive).
    pub end: usize,
}

impl FrameRange {
    /// The range between two frames given in either order.
    pub fn new(a: usize, b: usize) -> Self {
        Self { start: a.min(b), end: a.max(b) }
    }

    /// Every frame of a take of `frame_count` frames (an empty take: frame 0 alone).
    pub fn whole(frame_count: usize) -> Self {
        Self { start: 0, end: frame_count.saturating_sub(1) }
    }

    /// Frames in the range.
    pub fn len(&self) -> usize {
        self.end - self.start + 1
    }

    /// Never true: a range holds at least its start frame.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Whether `frame` is in the range.
    pub fn contains(&self, frame: usize) -> bool {
        (self.start..=self.end).contains(&frame)
    }

    /// The range cut to a take of `frame_count` frames.
    pub fn clamped(&self, frame_count: usize) -> Self {
        let last = frame_count.saturating_sub(1);
        Self::new(self.start.min(last), self.end.min(last))
    }
}

/// The transport's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TransportConfig {
    /// Factor one zoom step divides (zoom in) or multiplies (zoom out) the visible window's length
    /// by. 2: eight steps take a 5,202-frame take to a 20-frame window, where single frames are
    /// tens of pixels wide.
    pub zoom_step: f64,
    /// The shortest visible window, frames: 20 frames (1/6 s at 120 Hz) still show a marker's
    /// motion as a curve rather than a few dots.
    pub min_view_frames: usize,
}

impl Default for TransportConfig {
    fn default() -> Self {
        Self { zoom_step: 2.0, min_view_frames: 20 }
    }
}

/// Playback speeds offered, as factors of the take's frame rate (the usual review speeds of a
/// mocap package: slow motion to fast forward).
pub const SPEEDS: [f64; 7] = [0.1, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0];
/// Index of 1x in [`SPEEDS`].
const NORMAL_SPEED: usize = 3;

/// The transport state the app keeps beside the playing frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Transport {
    /// The visible window (None: the whole take).
    pub view: Option<FrameRange>,
    /// The in/out range playback keeps to (None: the whole take).
    pub in_out: Option<FrameRange>,
    /// Playback wraps from the out frame to the in frame instead of stopping.
    pub looping: bool,
    /// Index into [`SPEEDS`].
    speed_index: usize,
    /// Zoom step and shortest window.
    pub config: TransportConfig,
}

impl Default for Transport {
    fn default() -> Self {
        Self { view: None, in_out: None, looping: false, speed_index: NORMAL_SPEED, config: TransportConfig::default() }
    }
}

impl Transport {
    /// The playback speed, a factor of the take's frame rate.
    pub fn speed(&self) -> f64 {
        SPEEDS[self.speed_index]
    }

    /// One speed up (`faster`) or down the [`SPEEDS`] ladder, stopping at its ends.
    pub fn change_speed(&mut self, faster: bool) {
        self.speed_index = if faster { (self.speed_index + 1).min(SPEEDS.len() - 1) } else { self.speed_index.saturating_sub(1) };
    }

    /// Set the speed to the [`SPEEDS`] entry nearest `factor`.
    pub fn set_speed(&mut self, factor: f64) {
        self.speed_index =
            (0..SPEEDS.len()).min_by(|&a, &b| (SPEEDS[a] - factor).abs().total_cmp(&(SPEEDS[b] - factor).abs())).unwrap_or(NORMAL_SPEED);
    }

    /// The visible window in a take of `frame_count` frames.
    pub fn visible(&self, frame_count: usize) -> FrameRange {
        self.view.map_or(FrameRange::whole(frame_count), |v| v.clamped(frame_count))
    }

    /// Zoom in (`factor` > 1) or out (< 1) about `centre`: the window's length divided by
    /// `factor`, kept inside the take and at least `min_view_frames` long; a window as long as the
    /// take is the whole take again.
    pub fn zoom(&mut self, factor: f64, centre: usize, frame_count: usize) {
        if frame_count == 0 || factor <= 0.0 {
            return;
        }
        let current = self.visible(frame_count);
        let min = self.config.min_view_frames.min(frame_count).max(1);
        let length = ((current.len() as f64 / factor).round() as usize).clamp(min, frame_count);
        if length >= frame_count {
            self.view = None;
            return;
        }
        // Keep the centre frame at the same fraction of the window.
        let centre = centre.clamp(current.start, current.end);
        let fraction = (centre - current.start) as f64 / current.len() as f64;
        let start = (centre as f64 - fraction * length as f64).round().max(0.0) as usize;
        let start = start.min(frame_count - length);
        self.view = Some(FrameRange { start, end: start + length - 1 });
    }

    /// One zoom step in or out about `centre`.
    pub fn zoom_step(&mut self, zoom_in: bool, centre: usize, frame_count: usize) {
        let step = self.config.zoom_step;
        self.zoom(if zoom_in { step } else { 1.0 / step }, centre, frame_count);
    }

    /// Scroll the visible window so that it shows `frame` (playback and stepping follow the frame).
    pub fn follow(&mut self, frame: usize, frame_count: usize) {
        let Some(view) = self.view else { return };
        if view.contains(frame) || frame >= frame_count {
            return;
        }
        let length = view.len();
        let start = if frame < view.start { frame } else { frame + 1 - length };
        let start = start.min(frame_count.saturating_sub(length));
        self.view = Some(FrameRange { start, end: start + length - 1 });
    }

    /// The in frame at `frame` (the out frame stays when it is after it, else the take's last).
    pub fn mark_in(&mut self, frame: usize, frame_count: usize) {
        let out = self.in_out.map_or(frame_count.saturating_sub(1), |r| r.end);
        let end = if out >= frame { out } else { frame_count.saturating_sub(1) };
        self.in_out = Some(FrameRange::new(frame, end).clamped(frame_count));
    }

    /// The out frame at `frame` (the in frame stays when it is before it, else frame 0).
    pub fn mark_out(&mut self, frame: usize, frame_count: usize) {
        let start = self.in_out.map_or(0, |r| r.start);
        let start = if start <= frame { start } else { 0 };
        self.in_out = Some(FrameRange::new(start, frame).clamped(frame_count));
    }

    /// The range playback runs over: in/out, else the whole take.
    pub fn play_range(&self, frame_count: usize) -> FrameRange {
        self.in_out.map_or(FrameRange::whole(frame_count), |r| r.clamped(frame_count))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zoom_keeps_the_centre_and_the_take_and_returns_to_the_whole() {
        let mut t = Transport::default();
        t.zoom_step(true, 2600, 5202);
        assert_eq!(t.visible(5202), FrameRange { start: 1300, end: 3900 });
        for _ in 0..20 {
            t.zoom_step(true, 3900, 5202);
        }
        let v = t.visible(5202);
        assert_eq!(v.len(), 20, "20 frames at least");
        assert!(v.contains(3900), "{v:?} keeps its centre");
        // Zooming out at the take's end keeps the window inside the take.
        t.view = Some(FrameRange { start: 5182, end: 5201 });
        t.zoom_step(false, 5201, 5202);
        assert_eq!(t.visible(5202), FrameRange { start: 5162, end: 5201 });
        for _ in 0..20 {
            t.zoom_step(false, 0, 5202);
        }
        assert_eq!(t.view, None);
        assert_eq!(t.visible(5202), FrameRange::whole(5202));
    }

    #[test]
    fn follow_scrolls_the_window_to_the_frame() {
        let mut t = Transport { view: Some(FrameRange { start: 100, end: 199 }), ..Default::default() };
        t.follow(250, 1000);
        assert_eq!(t.view, Some(FrameRange { start: 151, end: 250 }));
        t.follow(20, 1000);
        assert_eq!(t.view, Some(FrameRange { start: 20, end: 119 }));
    }

    #[test]
    fn in_and_out_marks_order_themselves() {
        let mut t = Transport::default();
        t.mark_in(300, 1000);
        assert_eq!(t.play_range(1000), FrameRange { start: 300, end: 999 });
        t.mark_out(500, 1000);
        assert_eq!(t.play_range(1000), FrameRange { start: 300, end: 500 });
        // An out before the in starts the range at 0; an in after the out ends it at the last frame.
        t.mark_out(100, 1000);
        assert_eq!(t.play_range(1000), FrameRange { start: 0, end: 100 });
        t.mark_in(700, 1000);
        assert_eq!(t.play_range(1000), FrameRange { start: 700, end: 999 });
    }

    #[test]
    fn speed_ladder_stops_at_its_ends() {
        let mut t = Transport::default();
        assert_eq!(t.speed(), 1.0);
        t.change_speed(false);
        assert_eq!(t.speed(), 0.5);
        for _ in 0..10 {
            t.change_speed(true);
        }
        assert_eq!(t.speed(), 8.0);
        t.set_speed(0.3);
        assert_eq!(t.speed(), 0.25);
    }
}
