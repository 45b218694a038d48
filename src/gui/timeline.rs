//! The timeline: scrub, play/pause at the take's rate, step, the per-frame status strip, and the
//! review queue of decisions that need a look.
//!
//! Playback advances by wall time (frames = elapsed seconds x frame rate), so it plays at the
//! take's rate however fast the screen repaints. The strip colours each frame by its worst
//! identification outcome ([`FrameStatus`]); clicking it scrubs.

use egui::{Color32, Sense};

use crate::gui::commands::Command;
use crate::gui::session::FrameStatus;
use skelcap_engine::tracking::Decision;

/// Where playback is.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Playback {
    pub frame: usize,
    pub playing: bool,
    /// Fractional frames carried between repaints.
    carry: f64,
}

impl Playback {
    /// Advance by `dt_secs` of wall time at `frame_rate`; stops at the last frame.
    pub fn tick(&mut self, dt_secs: f64, frame_rate: f64, frame_count: usize) {
        if !self.playing || frame_count == 0 {
            self.carry = 0.0;
            return;
        }
        self.carry += dt_secs.max(0.0) * frame_rate;
        let whole = self.carry.floor();
        self.carry -= whole;
        self.frame = (self.frame + whole as usize).min(frame_count - 1);
        if self.frame + 1 >= frame_count {
            self.playing = false;
        }
    }

    pub fn set_frame(&mut self, frame: usize, frame_count: usize) {
        self.frame = frame.min(frame_count.saturating_sub(1));
        self.carry = 0.0;
    }
}

pub fn status_colour(status: FrameStatus) -> Color32 {
    match status {
        FrameStatus::Trinocular => Color32::from_rgb(60, 170, 90),
        FrameStatus::Binocular => Color32::from_rgb(70, 160, 220),
        FrameStatus::Joint => Color32::from_rgb(220, 200, 60),
        FrameStatus::Predicted => Color32::from_rgb(235, 140, 40),
        FrameStatus::Missing => Color32::from_rgb(210, 60, 60),
    }
}

/// The transport row, frame slider and status strip. Emits commands; scrubbing sets the frame.
pub fn timeline_ui(ui: &mut egui::Ui, playback: &mut Playback, frame_count: usize, status: &[FrameStatus], commands: &mut Vec<Command>) {
    ui.horizontal(|ui| {
        for command in [Command::FirstFrame, Command::StepBackward, Command::PlayPause, Command::StepForward, Command::LastFrame] {
            let text = match command {
                Command::PlayPause if playback.playing => "Pause",
                Command::PlayPause => "Play",
                other => other.label(),
            };
            if ui.button(text).clicked() {
                commands.push(command);
            }
        }
        let last = frame_count.saturating_sub(1);
        let mut frame = playback.frame;
        // The slider takes the row's remaining width (its default 100 points gave a 600-frame
        // take six frames a pixel).
        ui.spacing_mut().slider_width = (ui.available_width() - 120.0).max(100.0);
        let slider = egui::Slider::new(&mut frame, 0..=last).text("Frame").integer();
        if ui.add_enabled(frame_count > 0, slider).changed() {
            playback.set_frame(frame, frame_count);
        }
    });
    // Status strip: one column per frame (binned when frames outnumber pixels).
    let (rect, response) = ui.allocate_exact_size(egui::vec2(ui.available_width(), 14.0), Sense::click_and_drag());
    let painter = ui.painter_at(rect);
    painter.rect_filled(rect, 2.0, Color32::from_gray(40));
    if !status.is_empty() {
        let columns = (rect.width().floor() as usize).max(1);
        for c in 0..columns {
            let a = c * status.len() / columns;
            let b = ((c + 1) * status.len() / columns).max(a + 1).min(status.len());
            if let Some(worst) = status[a..b].iter().max() {
                let x = rect.left() + c as f32;
                painter.rect_filled(egui::Rect::from_x_y_ranges(x..=x + 1.0, rect.y_range()), 0.0, status_colour(*worst));
            }
        }
    }
    if frame_count > 0 {
        let x = rect.left() + rect.width() * (playback.frame as f32 + 0.5) / frame_count as f32;
        painter.vline(x, rect.y_range(), egui::Stroke::new(2.0, Color32::WHITE));
        if let Some(pos) = response.interact_pointer_pos() {
            if response.clicked() || response.dragged() {
                let t = ((pos.x - rect.left()) / rect.width()).clamp(0.0, 1.0);
                playback.set_frame((t * frame_count as f32) as usize, frame_count);
            }
        }
    }
}

/// A decision waiting for the user, with its place in the ranked queue.
pub fn needs_review(decision: &Decision) -> bool {
    decision.doubt > 0.0
}

/// The first frame after `frame` (wrapping) with a decision that needs review.
pub fn next_review_frame(decisions: &[Decision], frame: usize, first_frame: usize) -> Option<usize> {
    let mut frames: Vec<usize> = decisions.iter().filter(|d| needs_review(d)).filter_map(|d| d.frame.checked_sub(first_frame)).collect();
    frames.sort_unstable();
    frames.dedup();
    frames.iter().copied().find(|&f| f > frame).or_else(|| frames.first().copied())
}

/// The review queue, most doubtful first; returns the stored frame to jump to when one is clicked.
pub fn review_queue_ui(ui: &mut egui::Ui, decisions: &[Decision], first_frame: usize) -> Option<usize> {
    let pending: Vec<&Decision> = decisions.iter().filter(|d| needs_review(d)).collect();
    ui.label(format!("Review queue: {} to look at", pending.len()));
    let mut jump = None;
    egui::ScrollArea::vertical().id_salt("review queue").max_height(220.0).show(ui, |ui| {
        for d in pending.iter().take(500) {
            let text = format!("frame {} · {} · {} ({:.0}%)", d.frame, d.marker, d.kind, 100.0 * d.doubt);
            if ui.selectable_label(false, text).on_hover_text(&d.reason).clicked() {
                jump = d.frame.checked_sub(first_frame);
            }
        }
    });
    jump
}

#[cfg(test)]
mod tests {
    use super::*;
    use skelcap_engine::tracking::DecisionKind;

    #[test]
    fn playback_follows_wall_time_and_stops_at_the_end() {
        let mut p = Playback { playing: true, ..Default::default() };
        // 60 repaints of 1/60 s at 120 Hz: two frames each, 120 in all.
        for _ in 0..60 {
            p.tick(1.0 / 60.0, 120.0, 1000);
        }
        assert_eq!(p.frame, 120);
        p.tick(100.0, 120.0, 1000);
        assert_eq!((p.frame, p.playing), (999, false));
    }

    #[test]
    fn next_review_skips_settled_decisions_and_wraps() {
        let d = |frame, doubt| Decision { frame, marker: "M".into(), kind: DecisionKind::Lost, reason: String::new(), doubt };
        let decisions = [d(10, 1.0), d(30, 0.0), d(50, 0.4)];
        assert_eq!(next_review_frame(&decisions, 10, 0), Some(50));
        assert_eq!(next_review_frame(&decisions, 60, 0), Some(10));
        assert_eq!(next_review_frame(&decisions, 0, 5), Some(5));
    }
}
