//! The marker list: one row per marker of the shown run, with what an animator checks first.
//!
//! In: the shown run (its trajectories and decisions) and the marker set it uses. Out: a
//! [`MarkerTable`] computed once per run revision (never per GUI frame: scrubbing and redraws only
//! read it), and its drawing ([`marker_list_ui`]) with a filter box and sorting by any column;
//! clicking a row selects the marker (Ctrl+click adds it to the graphs' selection).
//!
//! Per marker, over the run's stored frames:
//! - **observed**: frames where the marker has a sample reconstructed from camera views, i.e. its
//!   source is trinocular, binocular or bound and it is not only predicted (a predicted sample is
//!   placed by the skeleton or extrapolated, not seen). `% observed` is that over the frame count.
//! - **gaps**: maximal runs of frames without an observed sample (missing or only predicted);
//!   their frame ranges are kept for the trajectory graphs' shading.
//! - **doubts**: the run's decisions about the marker that still need a look (`doubt > 0`: the
//!   review queue's items for it; a verdict settles one and the count drops).
//! - **swaps**: the run's `swapped_by_partners` decisions that name the marker (capture's step 2
//!   exchanged two markers' tracks; the decision names the first of the pair).

use egui::{Color32, RichText, Sense};
use skelcap_engine::io::trajectories::{Ident, MarkerSample, Source};
use skelcap_engine::skeleton::markerset::MarkerSet;
use skelcap_engine::tracking::DecisionKind;

use crate::gui::body::SegmentSpec;
use crate::gui::session::RunResult;
use crate::gui::timeline::needs_review;
use crate::gui::transport::FrameRange;

/// Whether a sample was seen by the cameras (not only predicted).
pub fn is_observed(sample: &MarkerSample) -> bool {
    sample.source != Source::Predicted && sample.ident != Ident::Predicted
}

/// One marker's row.
#[derive(Debug, Clone, PartialEq)]
pub struct MarkerRow {
    /// Index of the marker in the run's trajectories.
    pub marker: usize,
    /// The marker's name.
    pub name: String,
    /// The body segment carrying it (the marker set's; empty when no set names it).
    pub segment: String,
    /// Frames with an observed sample.
    pub observed_frames: usize,
    /// `observed_frames` over the run's frames, %.
    pub observed_percent: f64,
    /// Runs of frames without an observed sample.
    pub gaps: usize,
    /// Its decisions still in doubt.
    pub doubts: usize,
    /// Its `swapped_by_partners` decisions.
    pub swaps: usize,
}

/// The marker list of one run revision, and each marker's gaps.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MarkerTable {
    /// One row per marker, in the run's marker order.
    pub rows: Vec<MarkerRow>,
    /// Per marker, its gaps' frame ranges in frame order.
    pub gaps: Vec<Vec<FrameRange>>,
}

/// The segment carrying each of `names`: the built-in marker set recognised from the names (as
/// the app and calibrate recognise a take's set), else the drawn body's segments that use the
/// marker, else nothing.
pub fn segments_of(names: &[String], body_segments: &[SegmentSpec]) -> Vec<String> {
    let set = MarkerSet::recognise(names).map(|(_, set)| set);
    names
        .iter()
        .map(|name| {
            if let Some(a) = set.as_ref().and_then(|s| s.marker(name)) {
                return a.segment.clone();
            }
            body_segments.iter().find(|s| s.from.contains(name) || s.to.contains(name)).map(|s| s.name.clone()).unwrap_or_default()
        })
        .collect()
}

impl MarkerTable {
    /// The table of `run`, with `segments[m]` the segment of marker m.
    pub fn of_run(run: &RunResult, segments: &[String]) -> Self {
        let t = &run.trajectories;
        let (frames, markers) = (t.frame_count(), t.marker_count());
        let mut observed = vec![0usize; markers];
        let mut gaps: Vec<Vec<FrameRange>> = vec![Vec::new(); markers];
        let mut gap_start: Vec<Option<usize>> = vec![None; markers];
        for f in 0..frames {
            for (m, sample) in t.frame(f).iter().enumerate() {
                if sample.as_ref().is_some_and(is_observed) {
                    observed[m] += 1;
                    if let Some(start) = gap_start[m].take() {
                        gaps[m].push(FrameRange { start, end: f - 1 });
                    }
                } else if gap_start[m].is_none() {
                    gap_start[m] = Some(f);
                }
            }
        }
        for m in 0..markers {
            if let Some(start) = gap_start[m] {
                gaps[m].push(FrameRange { start, end: frames - 1 });
            }
        }
        let rows = (0..markers)
            .map(|m| {
                let name = &t.marker_names[m];
                let about = || run.decisions.iter().filter(move |d| &d.marker == name);
                MarkerRow {
                    marker: m,
                    name: name.clone(),
                    segment: segments.get(m).cloned().unwrap_or_default(),
                    observed_frames: observed[m],
                    observed_percent: 100.0 * observed[m] as f64 / frames.max(1) as f64,
                    gaps: gaps[m].len(),
                    doubts: about().filter(|d| needs_review(d)).count(),
                    swaps: about().filter(|d| d.kind == DecisionKind::SwappedByPartners).count(),
                }
            })
            .collect();
        Self { rows, gaps }
    }
}

/// The marker list's and the graphs' state in the app: the table of the shown run (recomputed
/// only when the session's run revision changes), the list's filter and sort, the markers added
/// to the graphs by Ctrl+click, and whether the panels are shown.
#[derive(Debug, Clone)]
pub struct MarkerPanels {
    /// The list's filter and sort.
    pub list: MarkerListState,
    table: MarkerTable,
    /// The run revision `table` was computed at (None: never).
    revision: Option<u64>,
    /// How many times a table was computed (tests check that scrubbing computes none).
    computations: usize,
    /// Markers graphed beside the selected one (Ctrl+click in the list).
    pub extra: Vec<usize>,
    /// The list's panel is shown (View ▸ Marker list).
    pub show_list: bool,
    /// The graphs' panel is shown (View ▸ Trajectory graphs).
    pub show_graphs: bool,
}

impl Default for MarkerPanels {
    fn default() -> Self {
        Self {
            list: MarkerListState::default(),
            table: MarkerTable::default(),
            revision: None,
            computations: 0,
            extra: Vec::new(),
            show_list: true,
            show_graphs: true,
        }
    }
}

impl MarkerPanels {
    /// The table of `run` at `revision`, computed when the revision differs from the cached one.
    pub fn table(&mut self, run: &RunResult, revision: u64, body_segments: &[SegmentSpec]) -> &MarkerTable {
        if self.revision != Some(revision) {
            let segments = segments_of(&run.trajectories.marker_names, body_segments);
            self.table = MarkerTable::of_run(run, &segments);
            self.revision = Some(revision);
            self.computations += 1;
            // Markers of another run may not exist in this one.
            let markers = run.trajectories.marker_count();
            self.extra.retain(|&m| m < markers);
        }
        &self.table
    }

    /// The list of the cached table, with `selected` highlighted.
    pub fn list_ui(&mut self, ui: &mut egui::Ui, selected: &[usize]) -> Option<ListAction> {
        marker_list_ui(ui, &mut self.list, &self.table, selected)
    }

    /// The cached table (the last one computed).
    pub fn cached_table(&self) -> &MarkerTable {
        &self.table
    }

    /// Tables computed so far.
    pub fn computations(&self) -> usize {
        self.computations
    }
}

/// A column of the list (what it sorts by).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Column {
    Name,
    Segment,
    Observed,
    Gaps,
    Doubts,
    Swaps,
}

impl Column {
    pub const ALL: [Column; 6] = [Column::Name, Column::Segment, Column::Observed, Column::Gaps, Column::Doubts, Column::Swaps];

    /// The header text (tests click it to sort).
    pub fn title(self) -> &'static str {
        match self {
            Column::Name => "Marker",
            Column::Segment => "Segment",
            Column::Observed => "% observed",
            Column::Gaps => "Gaps",
            Column::Doubts => "Doubts",
            Column::Swaps => "Swaps",
        }
    }

    fn width(self) -> f32 {
        match self {
            Column::Name => 64.0,
            Column::Segment => 76.0,
            Column::Observed => 70.0,
            Column::Gaps | Column::Doubts | Column::Swaps => 44.0,
        }
    }

    fn compare(self, a: &MarkerRow, b: &MarkerRow) -> std::cmp::Ordering {
        match self {
            Column::Name => a.name.cmp(&b.name),
            Column::Segment => a.segment.cmp(&b.segment),
            Column::Observed => a.observed_percent.total_cmp(&b.observed_percent),
            Column::Gaps => a.gaps.cmp(&b.gaps),
            Column::Doubts => a.doubts.cmp(&b.doubts),
            Column::Swaps => a.swaps.cmp(&b.swaps),
        }
    }
}

/// The list's filter and sort order.
#[derive(Debug, Clone, PartialEq)]
pub struct MarkerListState {
    /// Rows whose marker or segment name contains this (case-insensitive) are shown.
    pub filter: String,
    /// The column sorted by.
    pub sort: Column,
    /// Largest (or last by name) first.
    pub descending: bool,
}

impl Default for MarkerListState {
    fn default() -> Self {
        Self { filter: String::new(), sort: Column::Name, descending: false }
    }
}

impl MarkerListState {
    /// Sort by `column`; the column already sorted by flips its order.
    pub fn sort_by(&mut self, column: Column) {
        if self.sort == column {
            self.descending = !self.descending;
        } else {
            self.sort = column;
            // Numbers read best largest first (the worst marker on top); names A to Z.
            self.descending = !matches!(column, Column::Name | Column::Segment);
        }
    }

    /// The rows shown, as indices into `table.rows`: filtered, then sorted (ties by name).
    pub fn visible_rows(&self, table: &MarkerTable) -> Vec<usize> {
        let needle = self.filter.trim().to_lowercase();
        let mut rows: Vec<usize> = (0..table.rows.len())
            .filter(|&i| {
                let r = &table.rows[i];
                needle.is_empty() || r.name.to_lowercase().contains(&needle) || r.segment.to_lowercase().contains(&needle)
            })
            .collect();
        rows.sort_by(|&a, &b| {
            let (a, b) = (&table.rows[a], &table.rows[b]);
            let order = self.sort.compare(a, b);
            if self.descending { order.reverse() } else { order }.then_with(|| a.name.cmp(&b.name))
        });
        rows
    }
}

/// What a click in the list asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ListAction {
    /// Select this marker alone (a plain click).
    Select(usize),
    /// Add it to the graphs' selection or take it out (Ctrl+click).
    Toggle(usize),
}

/// Below this % observed a row's figure is red: a marker the cameras miss in more than a tenth
/// of the frames needs filling before export.
const OBSERVED_POOR_PERCENT: f64 = 90.0;
/// Below this % observed a row's figure is yellow: the identification rate the project's capture
/// tests hold a take to (99 %) is not met for the marker.
const OBSERVED_FAIR_PERCENT: f64 = 99.0;

/// Text colour of a row's % observed: red below [`OBSERVED_POOR_PERCENT`], yellow below
/// [`OBSERVED_FAIR_PERCENT`], else the default.
fn observed_colour(percent: f64) -> Option<Color32> {
    if percent < OBSERVED_POOR_PERCENT {
        Some(Color32::from_rgb(255, 110, 100))
    } else if percent < OBSERVED_FAIR_PERCENT {
        Some(Color32::from_rgb(240, 210, 90))
    } else {
        None
    }
}

/// The list: filter box, sortable header, one row per shown marker (`selected` highlighted).
pub fn marker_list_ui(ui: &mut egui::Ui, state: &mut MarkerListState, table: &MarkerTable, selected: &[usize]) -> Option<ListAction> {
    let mut action = None;
    ui.horizontal(|ui| {
        ui.label("Filter");
        ui.add(egui::TextEdit::singleline(&mut state.filter).hint_text("marker or segment").desired_width(f32::INFINITY));
    });
    let rows = state.visible_rows(table);
    ui.weak(format!("{} of {} markers", rows.len(), table.rows.len()));
    ui.horizontal(|ui| {
        for column in Column::ALL {
            let arrow = match (state.sort == column, state.descending) {
                (false, _) => "",
                (true, false) => " ^",
                (true, true) => " v",
            };
            let header = egui::Button::new(RichText::new(format!("{}{arrow}", column.title())).strong()).frame(false);
            if ui.add_sized([column.width(), 18.0], header).clicked() {
                state.sort_by(column);
            }
        }
    });
    ui.separator();
    // Each row is one widget (its accessible name the marker's) with its cells painted: a list of
    // a few dozen rows of six widgets each cost more than the rest of the frame.
    let row_height = ui.spacing().interact_size.y;
    let gap = ui.spacing().item_spacing.x;
    let width: f32 = Column::ALL.iter().map(|c| c.width() + gap).sum();
    let font = egui::TextStyle::Body.resolve(ui.style());
    egui::ScrollArea::vertical().id_salt("marker list").auto_shrink([false, false]).show_rows(ui, row_height, rows.len(), |ui, range| {
        for &i in &rows[range] {
            let row = &table.rows[i];
            let is_selected = selected.contains(&row.marker);
            let (rect, response) = ui.allocate_exact_size(egui::vec2(width, row_height), Sense::click());
            response.widget_info(|| egui::WidgetInfo::selected(egui::Role::Button, true, is_selected, &row.name));
            if ui.is_rect_visible(rect) {
                let visuals = ui.style().interact_selectable(&response, is_selected);
                if is_selected || response.hovered() {
                    ui.painter().rect_filled(rect, 2.0, visuals.weak_bg_fill);
                }
                let mut x = rect.left();
                for column in Column::ALL {
                    let (text, colour) = match column {
                        Column::Name => (row.name.clone(), visuals.text_color()),
                        Column::Segment => (row.segment.clone(), visuals.text_color()),
                        Column::Observed => {
                            (format!("{:.1}", row.observed_percent), observed_colour(row.observed_percent).unwrap_or(visuals.text_color()))
                        }
                        Column::Gaps => (row.gaps.to_string(), visuals.text_color()),
                        Column::Doubts => (row.doubts.to_string(), visuals.text_color()),
                        Column::Swaps => (row.swaps.to_string(), visuals.text_color()),
                    };
                    let centre = egui::pos2(x + column.width() / 2.0, rect.center().y);
                    ui.painter().with_clip_rect(rect).text(centre, egui::Align2::CENTER_CENTER, text, font.clone(), colour);
                    x += column.width() + gap;
                }
            }
            if response.clicked() {
                let toggle = ui.input(|i| i.modifiers.command);
                action = Some(if toggle { ListAction::Toggle(row.marker) } else { ListAction::Select(row.marker) });
            }
        }
    });
    action
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gui::session::{FramePoints, FrameStatus};
    use glam::DVec3;
    use skelcap_engine::export::report::{Report, ReportHeader};
    use skelcap_engine::io::trajectories::Trajectories;
    use skelcap_engine::tracking::{Decision, FrameStats};

    /// A 10-frame run of three markers: A seen throughout but predicted in frames 3-4; B missing
    /// in frames 0-1 and 9; C never seen.
    fn run() -> RunResult {
        let names: Vec<String> = ["A", "B", "C"].iter().map(|s| s.to_string()).collect();
        let mut t = Trajectories::new(names.clone(), 100, 10, 120.0);
        let s = |source, ident| Some(MarkerSample { position: DVec3::ZERO, source, ident, views: 3 });
        for f in 0..10 {
            let a = if (3..=4).contains(&f) { s(Source::Predicted, Ident::Predicted) } else { s(Source::Trinocular, Ident::Tracked) };
            t.set(f, 0, a);
            if (2..9).contains(&f) {
                t.set(f, 1, s(Source::Binocular, Ident::Tracked));
            }
        }
        let d = |frame, marker: &str, kind, doubt| Decision { frame, marker: marker.into(), kind, reason: String::new(), doubt };
        let decisions = vec![
            d(102, "B", DecisionKind::BinocularMatch, 0.6),
            d(103, "B", DecisionKind::BinocularMatch, 0.0),
            d(105, "A", DecisionKind::SwappedByPartners, 0.5),
            d(106, "A", DecisionKind::SwappedByPartners, 0.0),
        ];
        let header = ReportHeader { command: "capture", take: "t", first_frame: 100, frame_rate: 120.0, marker_names: names, seconds: 0.0 };
        let stats = vec![FrameStats::default(); 10];
        RunResult {
            trajectories: t,
            stats: stats.clone(),
            decisions,
            points: FramePoints::default(),
            report: Report::new(header, stats, Vec::new(), Vec::new(), serde_json::Value::Null),
            status: vec![FrameStatus::Trinocular; 10],
            imported: false,
            skeleton: None,
            marker_views: None,
            calibrated: false,
        }
    }

    #[test]
    fn observed_gaps_doubts_and_swaps_per_marker() {
        let table = MarkerTable::of_run(&run(), &["head".into(), "arm".into()]);
        let row = |m: usize| {
            let r = &table.rows[m];
            (r.segment.as_str(), r.observed_frames, r.observed_percent, r.gaps, r.doubts, r.swaps)
        };
        // A: 8 of 10 frames seen (3-4 only predicted), one gap; two swaps, one still in doubt.
        assert_eq!(row(0), ("head", 8, 80.0, 1, 1, 2));
        assert_eq!(table.gaps[0], vec![FrameRange { start: 3, end: 4 }]);
        // B: frames 2-8 seen, gaps 0-1 and 9; one pending doubt (the settled one is not counted).
        assert_eq!(row(1), ("arm", 7, 70.0, 2, 1, 0));
        assert_eq!(table.gaps[1], vec![FrameRange { start: 0, end: 1 }, FrameRange { start: 9, end: 9 }]);
        // C: never seen, one gap over the whole run, no segment given.
        assert_eq!(row(2), ("", 0, 0.0, 1, 0, 0));
        assert_eq!(table.gaps[2], vec![FrameRange::whole(10)]);
    }

    #[test]
    fn filter_and_sort() {
        let table = MarkerTable::of_run(&run(), &["head".into(), "arm".into(), "Arm2".into()]);
        let mut state = MarkerListState::default();
        assert_eq!(state.visible_rows(&table), vec![0, 1, 2]);
        state.sort_by(Column::Observed);
        assert_eq!(state.visible_rows(&table), vec![0, 1, 2], "largest % first");
        state.sort_by(Column::Observed);
        assert_eq!(state.visible_rows(&table), vec![2, 1, 0]);
        state.sort_by(Column::Gaps);
        // B has 2 gaps; A and C one each, tied by name.
        assert_eq!(state.visible_rows(&table), vec![1, 0, 2]);
        state.filter = "ARM".into();
        assert_eq!(state.visible_rows(&table), vec![1, 2], "segment names match too, case-insensitive");
    }

    #[test]
    fn segments_come_from_the_recognised_marker_set() {
        let names: Vec<String> = ["LFHD", "C7", "RANK"].iter().map(|s| s.to_string()).collect();
        assert_eq!(segments_of(&names, &[]), ["skull", "t10", "r_calf"]);
        let body = [SegmentSpec { name: "trunk".into(), from: vec!["X".into()], to: vec![], radius_mm: 1.0 }];
        assert_eq!(segments_of(&["X".to_string(), "Y".to_string()], &body), ["trunk", ""]);
    }
}
