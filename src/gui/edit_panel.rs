//! The Edit panel: the animator's edits on the selected marker over a frame range.
//!
//! In: the shown run, the selected marker (the 3-D view's selection, or the panel's own choice),
//! the current frame. Out: at most one [`EditRequest`] per frame, which the application turns
//! into an [`Edit`] ([`build_edit`]), records through the undo history with the other
//! decisions, and re-derives the shown run from (so a re-run gets it again).
//!
//! The range is an in and an out frame, both included, in the take's frame numbers. It follows
//! the frames the user marks elsewhere, a drag over the trajectory graphs or the timeline's in
//! and out (`I`, `O`), each time these change, and can be typed. Relabel, swap and the pattern fill name a second marker.
//! The rigid-body fill takes the marker's segment mates: the subject's markers on the same
//! segment when the run fitted a skeleton, else the markers of the same segment in the marker
//! set the run's names are recognised as.

use anyhow::{anyhow, bail};

use crate::gui::transport::FrameRange;
use skelcap_engine::edit::{Edit, FillMethod, FrameSpan};
use skelcap_engine::skeleton::markerset::MarkerSet;

use crate::gui::session::RunResult;

/// An edit the user asked for, on the panel's marker and range.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EditRequest {
    Unlabel,
    Delete,
    Relabel,
    Swap,
    FillSpline,
    FillPattern,
    FillRigidBody,
    FillSkeleton,
}

impl EditRequest {
    pub const ALL: [EditRequest; 8] = [
        EditRequest::Unlabel,
        EditRequest::Delete,
        EditRequest::Relabel,
        EditRequest::Swap,
        EditRequest::FillSpline,
        EditRequest::FillPattern,
        EditRequest::FillRigidBody,
        EditRequest::FillSkeleton,
    ];

    /// Its button's text (tests click by these).
    pub fn label(self) -> &'static str {
        match self {
            EditRequest::Unlabel => "Unlabel",
            EditRequest::Delete => "Delete",
            EditRequest::Relabel => "Relabel as other",
            EditRequest::Swap => "Swap with other",
            EditRequest::FillSpline => "Fill: spline",
            EditRequest::FillPattern => "Fill: pattern of other",
            EditRequest::FillRigidBody => "Fill: rigid body",
            EditRequest::FillSkeleton => "Fill: skeleton",
        }
    }

    /// Whether it names the second marker.
    fn needs_other(self) -> bool {
        matches!(self, EditRequest::Relabel | EditRequest::Swap | EditRequest::FillPattern)
    }
}

/// The panel's state: its marker, the other marker and the range.
#[derive(Debug, Clone, Default)]
pub struct EditPanel {
    /// The marker edited (index into the run's marker names).
    pub marker: Option<usize>,
    /// The other marker of a relabel, a swap or a pattern fill.
    pub other: Option<usize>,
    /// First and last frame of the range, take frame numbers, both included.
    pub in_frame: usize,
    pub out_frame: usize,
    /// The 3-D selection last seen: a new selection becomes the panel's marker.
    last_selected: Option<usize>,
    /// The marked range last seen (stored frames): a new one becomes the panel's range.
    last_marked: Option<FrameRange>,
    request: Option<EditRequest>,
}

impl EditPanel {
    /// The request made this frame, if any (the application applies it after the frame).
    pub fn take_request(&mut self) -> Option<EditRequest> {
        self.request.take()
    }

    /// The range as a span of take frames.
    pub fn span(&self) -> FrameSpan {
        FrameSpan::new(self.in_frame.min(self.out_frame), self.in_frame.max(self.out_frame) + 1)
    }
}

/// Draw the panel. `selected` is the 3-D view's selected marker, `frame` the current take frame.
pub fn edit_markers_ui(ui: &mut egui::Ui, panel: &mut EditPanel, run: &RunResult, selected: Option<usize>, marked: Option<FrameRange>) {
    let names = &run.trajectories.marker_names;
    if selected.is_some() && selected != panel.last_selected {
        panel.marker = selected;
    }
    panel.last_selected = selected;
    if let Some(range) = marked.filter(|&r| Some(r) != panel.last_marked) {
        let first = run.trajectories.first_frame;
        (panel.in_frame, panel.out_frame) = (first + range.start, first + range.end);
    }
    panel.last_marked = marked;
    let marker_combo = |ui: &mut egui::Ui, id: &str, label: &str, value: &mut Option<usize>| {
        let shown = value.and_then(|m| names.get(m)).map_or("(none)", String::as_str);
        egui::ComboBox::new(id, label).selected_text(shown).show_ui(ui, |ui| {
            for (m, name) in names.iter().enumerate() {
                ui.selectable_value(value, Some(m), name);
            }
        });
    };
    marker_combo(ui, "edit marker", "Marker edited", &mut panel.marker);
    marker_combo(ui, "edit other marker", "Other marker", &mut panel.other);
    let last = run.trajectories.first_frame + run.trajectories.frame_count().saturating_sub(1);
    ui.horizontal(|ui| {
        let label = ui.label("Frames");
        ui.add(egui::DragValue::new(&mut panel.in_frame).range(run.trajectories.first_frame..=last)).labelled_by(label.id);
        let label = ui.label("to");
        ui.add(egui::DragValue::new(&mut panel.out_frame).range(run.trajectories.first_frame..=last)).labelled_by(label.id);
    })
    .response
    .on_hover_text("A drag over the graphs, or the timeline's in and out (I, O), sets the range");
    let has_skeleton = run.skeleton.is_some();
    for row in EditRequest::ALL.chunks(4) {
        ui.horizontal(|ui| {
            for &request in row {
                let enabled = panel.marker.is_some()
                    && (!request.needs_other() || panel.other.is_some())
                    && (request != EditRequest::FillSkeleton || has_skeleton);
                if ui.add_enabled(enabled, egui::Button::new(request.label())).clicked() {
                    panel.request = Some(request);
                }
            }
        });
    }
}

/// The edit `request` makes of the panel's marker and range on `run`.
pub fn build_edit(request: EditRequest, panel: &EditPanel, run: &RunResult) -> anyhow::Result<Edit> {
    let names = &run.trajectories.marker_names;
    let name_of =
        |m: Option<usize>, what: &str| m.and_then(|m| names.get(m)).cloned().ok_or_else(|| anyhow!("choose the {what} marker first"));
    let marker = name_of(panel.marker, "edited")?;
    let frames = panel.span();
    let other = || name_of(panel.other, "other");
    Ok(match request {
        EditRequest::Unlabel => Edit::Unlabel { marker, frames },
        EditRequest::Delete => Edit::Delete { marker, frames },
        EditRequest::Relabel => Edit::Relabel { from: marker, to: other()?, frames },
        EditRequest::Swap => Edit::Swap { a: marker, b: other()?, frames },
        EditRequest::FillSpline => Edit::Fill { marker, frames, method: FillMethod::Spline },
        EditRequest::FillPattern => Edit::Fill { marker, frames, method: FillMethod::Pattern { donor: other()? } },
        EditRequest::FillSkeleton => Edit::Fill { marker, frames, method: FillMethod::Skeleton },
        EditRequest::FillRigidBody => {
            let cluster = segment_mates(run, &marker);
            if cluster.len() < skelcap_engine::edit::gap_fill::MIN_CLUSTER_MARKERS {
                bail!(
                    "a rigid-body fill of {marker} needs {} other markers on its segment; this run has {} ({})",
                    skelcap_engine::edit::gap_fill::MIN_CLUSTER_MARKERS,
                    cluster.len(),
                    if cluster.is_empty() { "none".to_string() } else { cluster.join(", ") }
                );
            }
            Edit::Fill { marker, frames, method: FillMethod::RigidBody { cluster } }
        }
    })
}

/// The run's other markers on `marker`'s segment: the fitted subject's (same segment joint), else
/// the recognised marker set's (same segment).
pub fn segment_mates(run: &RunResult, marker: &str) -> Vec<String> {
    let names = &run.trajectories.marker_names;
    let in_run = |name: &str| name != marker && names.iter().any(|n| n == name);
    if let Some(fitted) = &run.skeleton {
        let markers = &fitted.subject.markers;
        if let Some(own) = markers.iter().find(|m| m.name == marker) {
            return markers.iter().filter(|m| m.segment_joint == own.segment_joint && in_run(&m.name)).map(|m| m.name.clone()).collect();
        }
    }
    let Some((_, set)) = MarkerSet::recognise(names) else { return Vec::new() };
    let Some(own) = set.marker(marker) else { return Vec::new() };
    set.markers.iter().filter(|m| m.segment == own.segment && in_run(&m.marker)).map(|m| m.marker.clone()).collect()
}
