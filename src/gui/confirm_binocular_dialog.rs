//! The binocular confirmation dialog: a marker identified from only two views is shown in those
//! two camera views (with each other's epipolar curve) and, as the selection, in the 3-D view,
//! with its reprojection residual and the skeleton's opinion (when a subject is loaded,
//! calibrated or fitted by the run: the nearest marker where the skeleton, fitted to the frame's
//! other markers, carries it, its distance, and whether the point passes the claimed marker's
//! search radius; [`skelcap_engine::capture::skeleton_opinion`]); the user accepts or rejects it.
//! The verdict is a decision of the project, so it is kept across re-runs and can be undone.

use crate::gui::camera_views::{camera_view_ui, ViewOverlay};
use skelcap_engine::geometry::camera::Camera;
use skelcap_engine::tracking::Decision;

/// A candidate as the dialog shows it.
pub struct BinocularCandidate<'a> {
    pub decision: &'a Decision,
    /// Index of this candidate among those pending, and how many there are.
    pub position: (usize, usize),
    /// Reprojection residual, pixels (None when the point could not be found in the run).
    pub rms_px: Option<f32>,
    /// The two cameras and what each view shows.
    pub views: Vec<(&'a Camera, ViewOverlay)>,
    /// What the skeleton says about the match (text for the user, with its figures).
    pub skeleton_opinion: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BinocularAction {
    Accept,
    Reject,
    Next,
    Close,
}

/// Decisions that ask for a binocular confirmation and have no verdict yet.
pub fn is_binocular(decision: &Decision) -> bool {
    decision.kind.is_binocular()
}

pub fn confirm_binocular_dialog(ctx: &egui::Context, candidate: Option<&BinocularCandidate>) -> Option<BinocularAction> {
    let mut action = None;
    egui::Window::new("Confirm binocular match").collapsible(false).default_width(460.0).show(ctx, |ui| {
        let Some(c) = candidate else {
            ui.label("No binocular match is waiting for confirmation.");
            if ui.button("Close").clicked() {
                action = Some(BinocularAction::Close);
            }
            return;
        };
        ui.label(format!("Match {} of {}", c.position.0 + 1, c.position.1));
        ui.label(format!("Marker {} at frame {}", c.decision.marker, c.decision.frame));
        ui.label(&c.decision.reason);
        ui.label(match c.rms_px {
            Some(r) => format!("Residual: {r:.2} px"),
            None => "Residual: unknown".to_string(),
        });
        ui.label(format!("Skeleton: {}", c.skeleton_opinion));
        ui.horizontal(|ui| {
            let width = ((ui.available_width() - 8.0) / 2.0).clamp(120.0, 300.0);
            for (camera, overlay) in &c.views {
                camera_view_ui(ui, camera, overlay, width);
            }
        });
        ui.horizontal(|ui| {
            if ui.button("Accept match").clicked() {
                action = Some(BinocularAction::Accept);
            }
            if ui.button("Reject match").clicked() {
                action = Some(BinocularAction::Reject);
            }
            if ui.button("Later").clicked() {
                action = Some(BinocularAction::Next);
            }
            if ui.button("Close").clicked() {
                action = Some(BinocularAction::Close);
            }
        });
    });
    action
}
