//! The application's marker list (left panel), trajectory graphs (a bottom panel above the
//! camera views) and the side panel's legend, and what their clicks do to the app: a row selects its marker in the 3-D view
//! and the graphs; a click in a graph sets the frame, a drag sets the selected frame range, a
//! scroll zooms the timeline's window.
//!
//! In: the shown run and its revision (the table is computed once per revision, see
//! [`MarkerPanels::table`]). Out: the selection, the frame, [`SkelcapApp::selected_range`].

use super::{Item, SkelcapApp};
use crate::gui::marker_list::{ListAction, MarkerPanels};
use crate::gui::trajectory_graphs::{trajectory_graphs_ui, GraphAction, GraphInput, GRAPHS_PANEL_HEIGHT};
use crate::gui::transport::{FrameRange, Transport};

impl SkelcapApp {
    /// The frames selected in the graphs (a drag), which range edits act on; None: no range.
    pub fn selected_range(&self) -> Option<FrameRange> {
        self.selected_range
    }

    /// Set (or clear) the selected frame range, as a drag in the graphs does.
    pub fn set_selected_range(&mut self, range: Option<FrameRange>) {
        let count = self.frame_count();
        self.selected_range = range.map(|r| r.clamped(count));
    }

    /// Whether playback is running.
    pub fn is_playing(&self) -> bool {
        self.playback.playing
    }

    /// The timeline's zoom, in/out, loop and speed.
    pub fn transport(&self) -> &Transport {
        &self.transport
    }

    /// The marker list and graphs' state (their table, filter, sort).
    pub fn marker_panels(&self) -> &MarkerPanels {
        &self.marker_panels
    }

    /// Show or hide the marker list and the graphs (View ▸ Marker list / Trajectory graphs).
    pub fn show_marker_panels(&mut self, list: bool, graphs: bool) {
        (self.marker_panels.show_list, self.marker_panels.show_graphs) = (list, graphs);
    }

    /// The markers the graphs show: the selected marker first, then those Ctrl+clicked in the list.
    pub fn graphed_markers(&self) -> Vec<usize> {
        let mut markers: Vec<usize> = match self.selection {
            Some(Item::Marker(m)) => vec![m],
            _ => Vec::new(),
        };
        for &m in &self.marker_panels.extra {
            if !markers.contains(&m) {
                markers.push(m);
            }
        }
        markers
    }

    fn list_action(&mut self, action: ListAction) {
        match action {
            ListAction::Select(m) => {
                self.selection = Some(Item::Marker(m));
                self.marker_panels.extra.clear();
            }
            ListAction::Toggle(m) => match self.selection {
                Some(Item::Marker(primary)) if primary != m => {
                    let extra = &mut self.marker_panels.extra;
                    match extra.iter().position(|&e| e == m) {
                        Some(i) => {
                            extra.remove(i);
                        }
                        None => extra.push(m),
                    }
                }
                _ => self.selection = Some(Item::Marker(m)),
            },
        }
    }

    /// The side panel's legend of the view's colours, open at start.
    pub(super) fn legend_panel_ui(&self, ui: &mut egui::Ui) {
        egui::CollapsingHeader::new("Legend").default_open(true).show(ui, |ui| crate::gui::legend::legend_ui(ui, self.colour_by));
    }

    /// The left panel with the marker list (when shown and a run exists).
    pub(super) fn marker_list_panel_ui(&mut self, ui: &mut egui::Ui) {
        if !self.marker_panels.show_list {
            return;
        }
        let selected = self.graphed_markers();
        let Some(run) = self.session.as_ref().and_then(|s| s.run.as_ref().map(|run| (run, s.revision))) else { return };
        // Computed only when the run's revision is new; every other frame reads the cache.
        self.marker_panels.table(run.0, run.1, &self.body_segments);
        let panels = &mut self.marker_panels;
        let action = egui::Panel::left("marker list")
            .default_size(390.0)
            .size_range(200.0..=700.0)
            .resizable(true)
            .show(ui, |ui| {
                ui.heading("Markers");
                panels.list_ui(ui, &selected)
            })
            .inner;
        if let Some(action) = action {
            self.list_action(action);
        }
    }

    /// The bottom panel with the graphs of the graphed markers (when shown and a run exists).
    pub(super) fn graphs_panel_ui(&mut self, ui: &mut egui::Ui) {
        if !self.marker_panels.show_graphs {
            return;
        }
        let markers = self.graphed_markers();
        let count = self.frame_count();
        let Some((run, revision)) = self.session.as_ref().and_then(|s| s.run.as_ref().map(|run| (run, s.revision))) else { return };
        let table = self.marker_panels.table(run, revision, &self.body_segments);
        let input = GraphInput {
            run,
            markers: &markers,
            gaps: &table.gaps,
            frame: self.playback.frame,
            view: self.transport.visible(count),
            selected_range: self.selected_range,
        };
        let actions = egui::Panel::bottom("trajectory graphs")
            .default_size(GRAPHS_PANEL_HEIGHT)
            .size_range(120.0..=600.0)
            .resizable(true)
            .show(ui, |ui| trajectory_graphs_ui(ui, &input))
            .inner;
        for action in actions {
            match action {
                GraphAction::SetFrame(f) => self.playback.set_frame(f, count),
                GraphAction::SelectRange(range) => self.selected_range = Some(range.clamped(count)),
                GraphAction::Zoom { factor, centre } => self.transport.zoom(factor, centre, count),
            }
        }
    }
}
