//! Marker names and trails drawn over the 3-D view.
//!
//! In: the view's rectangle and eye, the names to write (position, text, colour) and the trails
//! (each a marker's positions over the frames around the shown one, None where it has none).
//! Out: text and polylines in egui's painter, over the composited 3-D image (they are not
//! depth-tested: a name stays readable behind the body). Each trail is broken where the marker
//! has no position and fades from the shown frame outwards.

use egui::{Align2, Color32, FontId, Stroke};
use glam::{Vec2, Vec3};

use crate::gui::viewport::eye::Eye;

/// Which markers draw their trails.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Trails {
    #[default]
    Off,
    Selected,
    All,
}

/// What the overlay shows (View menu).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct OverlayOptions {
    pub names: bool,
    pub trails: Trails,
}

/// Seconds of motion a trail shows on each side of the shown frame (half a second: a step, a
/// punch; longer trails of every marker cover the body).
pub const TRAIL_SECS: f64 = 0.5;

/// A marker's trail: its positions over consecutive frames and which of them is the shown frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Trail {
    pub positions: Vec<Option<Vec3>>,
    pub now: usize,
    pub colour: Color32,
}

/// Draw `names` and `trails` over the view `rect` seen through `eye`.
pub fn overlay_ui(painter: &egui::Painter, rect: egui::Rect, eye: &Eye, names: &[(Vec3, String, Color32)], trails: &[Trail]) {
    let size = Vec2::new(rect.width(), rect.height());
    let clip_from_world = eye.clip_from_world(size.x / size.y.max(1.0));
    let to_screen = |p: Vec3| eye.screen_position(&clip_from_world, p, size).map(|s| rect.min + egui::vec2(s.x, s.y));
    for trail in trails {
        let n = trail.positions.len().max(1) as f32;
        for (k, pair) in trail.positions.windows(2).enumerate() {
            let (Some(a), Some(b)) = (pair[0], pair[1]) else { continue };
            let (Some(a), Some(b)) = (to_screen(a), to_screen(b)) else { continue };
            let fade = 1.0 - (k as f32 - trail.now as f32).abs() / n;
            painter.line_segment([a, b], Stroke::new(1.5, trail.colour.gamma_multiply(fade.clamp(0.15, 1.0))));
        }
    }
    for (p, text, colour) in names {
        if let Some(at) = to_screen(*p).filter(|at| rect.contains(*at)) {
            painter.text(at + egui::vec2(7.0, -4.0), Align2::LEFT_BOTTOM, text, FontId::proportional(11.0), *colour);
        }
    }
}
