//! The 3-D viewport: capture cameras as labelled frusta, markers, skeleton, body cylinders, floor
//! grid and axes, seen through the orbiting [`eye::Eye`].
//!
//! Drag with the primary button to orbit, with the secondary or middle button (or shift) to pan,
//! scroll to zoom; a click picks the marker nearest the ray under the pointer within a few points ([`pick`]).
//! [`scene`] builds the frame's instance arrays, [`renderer`] draws them with wgpu.

pub mod eye;
pub mod overlay;
pub mod pick;
pub mod renderer;
pub mod scene;

use eframe::egui_wgpu;
use egui::{Align2, Color32, FontId, Sense};
use glam::Vec2;

use eye::Eye;
use renderer::{ViewportCallback, ViewportFrame};
use scene::{build_scene, SceneInput, SceneInstances};

/// Background of the viewport (sRGB).
pub const BACKGROUND: Color32 = Color32::from_rgb(22, 24, 30);

/// What the user did in the viewport this frame.
#[derive(Debug, Default, Clone, Copy, PartialEq)]
pub struct ViewportResponse {
    /// `Some(Some(i))`: marker `i` was clicked; `Some(None)`: a click hit no marker.
    pub clicked: Option<Option<usize>>,
}

/// Draw the viewport filling the available space. `gpu` says whether a wgpu renderer is installed
/// (label-only tests run without one; the viewport then shows only its overlay).
pub fn viewport_ui(ui: &mut egui::Ui, eye: &mut Eye, input: &SceneInput, gpu: bool) -> ViewportResponse {
    let size = ui.available_size().max(egui::vec2(64.0, 64.0));
    let (rect, response) = ui.allocate_exact_size(size, Sense::click_and_drag());
    let view_size = Vec2::new(rect.width(), rect.height());
    let drag = response.drag_delta();
    let pan = response.dragged_by(egui::PointerButton::Secondary)
        || response.dragged_by(egui::PointerButton::Middle)
        || (response.dragged_by(egui::PointerButton::Primary) && ui.input(|i| i.modifiers.shift));
    if pan {
        eye.pan(Vec2::new(drag.x, drag.y), rect.height());
    } else if response.dragged_by(egui::PointerButton::Primary) {
        eye.orbit(Vec2::new(drag.x, drag.y));
    }
    if response.hovered() {
        let scroll = ui.input(|i| i.smooth_scroll_delta.y);
        if scroll != 0.0 {
            eye.zoom(scroll);
        }
    }
    let mut out = ViewportResponse::default();
    if response.clicked() {
        if let Some(pointer) = response.interact_pointer_pos() {
            let local = pointer - rect.min;
            let positions = input.markers.iter().map(|m| m.position);
            out.clicked = Some(pick::pick_point(eye, Vec2::new(local.x, local.y), view_size, positions, pick::PICK_RADIUS_PX));
        }
    }

    let clip_from_world = eye.clip_from_world(view_size.x / view_size.y);
    if gpu {
        let mut instances = SceneInstances::default();
        build_scene(input, &mut instances);
        let ppp = ui.ctx().pixels_per_point();
        let frame = ViewportFrame {
            instances,
            clip_from_world,
            eye_position: eye.position(),
            size_px: [(rect.width() * ppp).round() as u32, (rect.height() * ppp).round() as u32],
            background: egui::Rgba::from(BACKGROUND).to_array().map(f64::from),
        };
        ui.painter().add(egui_wgpu::Callback::new_paint_callback(rect, ViewportCallback(frame)));
    } else {
        ui.painter().rect_filled(rect, 0.0, BACKGROUND);
        ui.painter().text(rect.center(), Align2::CENTER_CENTER, "3-D view needs a wgpu adapter", FontId::proportional(14.0), Color32::GRAY);
    }
    // Camera names beside their frusta (text is egui's, over the composited image).
    let painter = ui.painter_at(rect);
    for glyph in input.cameras {
        if let Some(p) = eye.screen_position(&clip_from_world, glyph.centre, view_size) {
            let at = rect.min + egui::vec2(p.x, p.y) + egui::vec2(6.0, -6.0);
            painter.text(at, Align2::LEFT_BOTTOM, &glyph.name, FontId::proportional(12.0), Color32::from_rgb(150, 200, 255));
        }
    }
    if let Some(i) = input.selected {
        if let Some(m) = input.markers.get(i) {
            if let Some(p) = eye.screen_position(&clip_from_world, m.position, view_size) {
                let at = rect.min + egui::vec2(p.x, p.y);
                painter.circle_stroke(at, 10.0, egui::Stroke::new(1.5, scene::SELECTION_COLOUR));
            }
        }
    }
    out
}
