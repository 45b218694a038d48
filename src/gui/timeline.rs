//! The timeline: scrub, play/pause at the take's rate, step, the per-frame status strip, and the
//! review queue of decisions that need a look.
//!
//! Playback advances by wall time (frames = elapsed seconds x frame rate), so it plays at the
//! take's rate however fast the screen repaints. The strip colours each frame by its worst
//! identification outcome ([`FrameStatus`]); clicking it scrubs. The strip and the slider show the
//! [`Transport`]'s visible window (zoom), with its in/out range; playback keeps to in/out, loops
//! and plays at its speed ([`Playback::tick_within`]).

use egui::{Color32, Sense};

use crate::gui::commands::Command;
use crate::gui::session::FrameStatus;
use crate::gui::transport::{FrameRange, Transport, SPEEDS};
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
        self.tick_within(dt_secs, frame_rate, FrameRange::whole(frame_count), false, frame_count);
    }

    /// Advance by `dt_secs` of wall time at `frame_rate` inside `range` (the in/out range): a
    /// frame before it jumps to its start; at its end playback stops, or wraps to its start when
    /// `looping`.
    pub fn tick_within(&mut self, dt_secs: f64, frame_rate: f64, range: FrameRange, looping: bool, frame_count: usize) {
        if !self.playing || frame_count == 0 {
            self.carry = 0.0;
            return;
        }
        let range = range.clamped(frame_count);
        self.carry += dt_secs.max(0.0) * frame_rate;
        let whole = self.carry.floor() as usize;
        self.carry -= whole as f64;
        let frame = self.frame.max(range.start) + if self.frame < range.start { 0 } else { whole };
        if frame <= range.end {
            self.frame = frame;
        } else if looping {
            self.frame = range.start + (frame - range.end - 1) % range.len();
        } else {
            self.frame = range.end;
        }
        if !looping && self.frame >= range.end {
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

/// The transport row (step, play, zoom, in/out, loop, speed), the frame slider and the status
/// strip over the visible window (in/out range shaded, the frame as a white line). Emits commands;
/// scrubbing sets the frame, scrolling over the strip zooms about the frame under the pointer.
pub fn timeline_ui(
    ui: &mut egui::Ui,
    playback: &mut Playback,
    transport: &mut Transport,
    frame_count: usize,
    status: &[FrameStatus],
    commands: &mut Vec<Command>,
) {
    let visible = transport.visible(frame_count);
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
        ui.separator();
        for command in [Command::ZoomIn, Command::ZoomOut, Command::MarkIn, Command::MarkOut, Command::ClearInOut] {
            if ui.button(command.label()).on_hover_text(shortcut_hint(ui, command)).clicked() {
                commands.push(command);
            }
        }
        if ui
            .selectable_label(transport.looping, Command::ToggleLoop.label())
            .on_hover_text(shortcut_hint(ui, Command::ToggleLoop))
            .clicked()
        {
            commands.push(Command::ToggleLoop);
        }
        let mut speed = transport.speed();
        egui::ComboBox::from_label("Speed").width(64.0).selected_text(format!("{speed}x")).show_ui(ui, |ui| {
            for s in SPEEDS {
                ui.selectable_value(&mut speed, s, format!("{s}x"));
            }
        });
        if speed != transport.speed() {
            transport.set_speed(speed);
        }
    });
    ui.horizontal(|ui| {
        let mut frame = playback.frame.clamp(visible.start, visible.end);
        // The slider takes the row's remaining width (its default 100 points gave a 600-frame
        // take six frames a pixel) and spans the visible window.
        ui.spacing_mut().slider_width = (ui.available_width() - 260.0).max(100.0);
        let slider = egui::Slider::new(&mut frame, visible.start..=visible.end).text("Frame").integer();
        if ui.add_enabled(frame_count > 0, slider).changed() {
            playback.set_frame(frame, frame_count);
        }
        let mut text = format!("view {}–{}", visible.start, visible.end);
        if let Some(range) = transport.in_out {
            text += &format!(" · in/out {}–{}", range.start, range.end);
        }
        ui.weak(text);
    });
    // Status strip: one column per frame of the window (binned when frames outnumber pixels).
    let (rect, response) = ui.allocate_exact_size(egui::vec2(ui.available_width(), 14.0), Sense::click_and_drag());
    let painter = ui.painter_at(rect);
    painter.rect_filled(rect, 2.0, Color32::from_gray(40));
    let shown = if status.is_empty() { &[][..] } else { &status[visible.start.min(status.len())..(visible.end + 1).min(status.len())] };
    if !shown.is_empty() {
        // One rectangle per run of columns of one colour (a take mostly trinocular is a few
        // rectangles, not one per pixel column).
        let columns = (rect.width().floor() as usize).max(1);
        let mut run: Option<(usize, FrameStatus)> = None;
        let fill = |from: usize, to: usize, status: FrameStatus| {
            let (a, b) = (rect.left() + from as f32, rect.left() + to as f32);
            painter.rect_filled(egui::Rect::from_x_y_ranges(a..=b, rect.y_range()), 0.0, status_colour(status));
        };
        for c in 0..columns {
            let a = c * shown.len() / columns;
            let b = ((c + 1) * shown.len() / columns).max(a + 1).min(shown.len());
            let Some(&worst) = shown.get(a..b).and_then(|s| s.iter().max()) else { continue };
            match run {
                Some((_, status)) if status == worst => {}
                Some((start, status)) => {
                    fill(start, c, status);
                    run = Some((c, worst));
                }
                None => run = Some((c, worst)),
            }
        }
        if let Some((start, status)) = run {
            fill(start, columns, status);
        }
    }
    if frame_count > 0 {
        let x_of = |f: f32| rect.left() + rect.width() * (f - visible.start as f32) / visible.len() as f32;
        if let Some(range) = transport.in_out {
            let (a, b) = (x_of(range.start as f32).max(rect.left()), x_of(range.end as f32 + 1.0).min(rect.right()));
            if a < b {
                let band = egui::Rect::from_x_y_ranges(a..=b, rect.y_range());
                painter.rect_stroke(band, 0.0, egui::Stroke::new(2.0, IN_OUT_COLOUR), egui::StrokeKind::Inside);
            }
        }
        if visible.contains(playback.frame) {
            painter.vline(x_of(playback.frame as f32 + 0.5), rect.y_range(), egui::Stroke::new(2.0, Color32::WHITE));
        }
        if let Some(pos) = response.interact_pointer_pos() {
            if response.clicked() || response.dragged() {
                let t = ((pos.x - rect.left()) / rect.width()).clamp(0.0, 1.0);
                playback.set_frame(visible.start + (t * visible.len() as f32) as usize, frame_count);
            }
        }
        if let Some(pos) = response.hover_pos() {
            let scroll = ui.input(|i| i.smooth_scroll_delta.y);
            if scroll != 0.0 {
                let t = ((pos.x - rect.left()) / rect.width()).clamp(0.0, 1.0);
                let centre = visible.start + (t * visible.len() as f32) as usize;
                transport.zoom((scroll as f64 / SCROLL_POINTS_PER_ZOOM_STEP).exp2(), centre, frame_count);
            }
        }
    }
}

/// The outline of the in/out range on the strip.
pub const IN_OUT_COLOUR: Color32 = Color32::from_rgb(255, 255, 255);
/// Scroll distance (points) that zooms by a factor of 2: a mouse wheel's notch is about 50.
const SCROLL_POINTS_PER_ZOOM_STEP: f64 = 100.0;

fn shortcut_hint(ui: &egui::Ui, command: Command) -> String {
    command.shortcut().map_or_else(String::new, |s| ui.ctx().format_shortcut(&s))
}

/// A decision waiting for the user, with its place in the ranked queue.
pub fn needs_review(decision: &Decision) -> bool {
    decision.doubt > 0.0
}

#[cfg(test)]
mod tests {
    use super::*;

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
    fn playback_keeps_to_in_out_and_loops() {
        let range = FrameRange { start: 100, end: 109 };
        let mut p = Playback { frame: 5, playing: true, ..Default::default() };
        // A frame before the range starts at its in frame.
        p.tick_within(0.0, 120.0, range, true, 1000);
        assert_eq!(p.frame, 100);
        // 25 frames from 100 in a 10-frame loop: 100 + 25 mod 10.
        p.tick_within(25.0 / 120.0, 120.0, range, true, 1000);
        assert_eq!((p.frame, p.playing), (105, true));
        // Without loop it stops at the out frame.
        p.tick_within(1.0, 120.0, range, false, 1000);
        assert_eq!((p.frame, p.playing), (109, false));
        // Half speed: 120 Hz x 0.5 for 1 s is 60 frames.
        let mut p = Playback { frame: 0, playing: true, ..Default::default() };
        p.tick_within(1.0, 120.0 * 0.5, FrameRange::whole(1000), false, 1000);
        assert_eq!(p.frame, 60);
    }
}
