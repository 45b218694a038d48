//! Per-camera 2-D views: the camera's raw centroids in this frame, the labeled markers reprojected
//! into it, the selection's own centroids, and the epipolar lines of the selection in the other
//! views.
//!
//! An epipolar "line" is drawn as the projection of the viewing ray through the selection's
//! centroid in another camera, sampled along its depth, so lens distortion bends it as it bends
//! the image (a straight line of the undistorted image would miss the raw centroids).

use egui::{Color32, Pos2, Rect, Stroke};
use glam::{DVec2, DVec3};

use skelcap_engine::geometry::camera::Camera;

/// Depths along a viewing ray sampled to draw its epipolar curve, mm.
const EPIPOLAR_DEPTHS_MM: (f64, f64, usize) = (300.0, 12_000.0, 48);

/// What one camera's view shows.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ViewOverlay {
    /// Raw (distorted) centroids of the frame, pixels.
    pub centroids: Vec<DVec2>,
    /// Labeled markers projected into the camera.
    pub reprojected: Vec<(DVec2, Color32)>,
    /// Centroids the selection was reconstructed from.
    pub highlighted: Vec<DVec2>,
    /// Epipolar curves of the selection's centroids seen in other cameras.
    pub epipolar: Vec<(Vec<DVec2>, Color32)>,
    /// The selection's 3-D position projected here.
    pub selection: Option<DVec2>,
}

/// Colours of the epipolar curves, by the camera they come from (cycled).
const EPIPOLAR_COLOURS: [Color32; 4] = [
    Color32::from_rgb(255, 140, 200),
    Color32::from_rgb(140, 255, 200),
    Color32::from_rgb(255, 210, 120),
    Color32::from_rgb(160, 170, 255),
];

/// The image curve in `camera` of the ray from `source` through its raw pixel `pixel`.
pub fn epipolar_curve(source: &Camera, pixel: DVec2, camera: &Camera) -> Vec<DVec2> {
    let (origin, direction) = source.ray(pixel);
    let (near, far, n) = EPIPOLAR_DEPTHS_MM;
    (0..n)
        .filter_map(|k| {
            // Geometric spacing: dense near the camera, where the curve bends most.
            let depth = near * (far / near).powf(k as f64 / (n - 1) as f64);
            camera.project(origin + direction * depth).filter(|px| px.x.abs() < 1e5 && px.y.abs() < 1e5)
        })
        .collect()
}

/// Add the selection's overlays: its views `(camera, raw pixel)` and its 3-D position.
pub fn add_selection(cameras: &[Camera], overlays: &mut [ViewOverlay], views: &[(usize, DVec2)], position: Option<DVec3>) {
    for &(c, px) in views {
        if let Some(o) = overlays.get_mut(c) {
            o.highlighted.push(px);
        }
    }
    // The first two supporting views (the stereo pair a match starts from) draw their lines.
    for (k, &(source, px)) in views.iter().take(2).enumerate() {
        let Some(source_camera) = cameras.get(source) else { continue };
        for (c, camera) in cameras.iter().enumerate() {
            if c != source {
                overlays[c].epipolar.push((epipolar_curve(source_camera, px, camera), EPIPOLAR_COLOURS[k % 4]));
            }
        }
    }
    if let Some(p) = position {
        for (c, camera) in cameras.iter().enumerate() {
            overlays[c].selection = camera.project(p);
        }
    }
}

/// One camera's panel, `width` points wide with the image's aspect.
pub fn camera_view_ui(ui: &mut egui::Ui, camera: &Camera, overlay: &ViewOverlay, width: f32) -> egui::Response {
    let [w, h] = camera.size.map(|s| s.max(1) as f32);
    let size = egui::vec2(width, width * h / w);
    let (rect, response) = ui.allocate_exact_size(size, egui::Sense::click());
    let painter = ui.painter_at(rect);
    painter.rect_filled(rect, 2.0, Color32::from_rgb(12, 12, 16));
    let scale = rect.width() / w;
    let to_screen = |p: DVec2| Pos2::new(rect.left() + p.x as f32 * scale, rect.top() + p.y as f32 * scale);
    for (curve, colour) in &overlay.epipolar {
        let points: Vec<Pos2> = curve.iter().map(|p| to_screen(*p)).collect();
        painter.add(egui::Shape::line(points, Stroke::new(1.0, *colour)));
    }
    for p in &overlay.centroids {
        painter.circle_filled(to_screen(*p), 1.8, Color32::from_gray(200));
    }
    for (p, colour) in &overlay.reprojected {
        painter.circle_stroke(to_screen(*p), 3.5, Stroke::new(1.0, *colour));
    }
    for p in &overlay.highlighted {
        painter.circle_stroke(to_screen(*p), 6.0, Stroke::new(1.5, crate::gui::viewport::scene::SELECTION_COLOUR));
    }
    if let Some(p) = overlay.selection {
        let c = to_screen(p);
        let s = Stroke::new(1.0, crate::gui::viewport::scene::SELECTION_COLOUR);
        painter.line_segment([c - egui::vec2(9.0, 0.0), c + egui::vec2(9.0, 0.0)], s);
        painter.line_segment([c - egui::vec2(0.0, 9.0), c + egui::vec2(0.0, 9.0)], s);
    }
    painter.text(
        rect.left_top() + egui::vec2(4.0, 2.0),
        egui::Align2::LEFT_TOP,
        &camera.name,
        egui::FontId::proportional(12.0),
        Color32::LIGHT_BLUE,
    );
    painter.rect_stroke(rect, 2.0, Stroke::new(1.0, Color32::from_gray(60)), egui::StrokeKind::Inside);
    response
}

/// All cameras in a wrapping grid.
pub fn camera_views_ui(ui: &mut egui::Ui, cameras: &[Camera], overlays: &[ViewOverlay]) {
    let columns = ((cameras.len() as f32).sqrt().ceil() as usize).max(1) * 2;
    let width = ((ui.available_width() - 8.0 * columns as f32) / columns as f32).clamp(80.0, 400.0);
    egui::ScrollArea::vertical().id_salt("camera views").show(ui, |ui| {
        ui.horizontal_wrapped(|ui| {
            for (camera, overlay) in cameras.iter().zip(overlays) {
                camera_view_ui(ui, camera, overlay, width);
            }
        });
    });
}

/// Fit `rect` to draw nothing when a take has no cameras (a C3D opened alone).
pub fn empty_views_ui(ui: &mut egui::Ui) -> Rect {
    ui.label("No camera views: this take has no cameras (a C3D file carries 3-D markers only).").rect
}

#[cfg(test)]
mod tests {
    use super::*;
    use skelcap_engine::geometry::camera::Camera;

    #[test]
    fn epipolar_curve_passes_through_the_point_seen_in_the_other_camera() {
        let a = Camera::look_at("a", DVec3::new(3000.0, 0.0, 2000.0), DVec3::new(0.0, 0.0, 1000.0), 1600.0, [-0.1, 0.02, 0.0, 0.0, 0.0]);
        let b = Camera::look_at("b", DVec3::new(0.0, 3000.0, 2000.0), DVec3::new(0.0, 0.0, 1000.0), 1600.0, [-0.1, 0.02, 0.0, 0.0, 0.0]);
        let x = DVec3::new(150.0, -80.0, 1200.0);
        let curve = epipolar_curve(&a, a.project(x).unwrap(), &b);
        let seen = b.project(x).unwrap();
        let nearest = curve
            .windows(2)
            .map(|s| {
                let (p, q) = (s[0], s[1]);
                let t = ((seen - p).dot(q - p) / (q - p).length_squared()).clamp(0.0, 1.0);
                (p + (q - p) * t - seen).length()
            })
            .fold(f64::INFINITY, f64::min);
        // Chords of a finely sampled curve: within a pixel of the true image point.
        assert!(nearest < 1.0, "epipolar curve misses the point by {nearest} px");
    }
}
