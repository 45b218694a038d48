//! Trajectory graphs of the selected markers: x, y and z (mm) over the frames of the timeline's
//! visible window, one plot per axis with a shared frame axis.
//!
//! In: the shown run, the selected markers (the first is the primary one), their gaps (from the
//! marker list's table, computed once per run), the current frame, the visible window and the
//! selected frame range. Out: the drawing, and [`GraphAction`]s the app applies (a click sets the
//! frame, a drag selects a frame range, scrolling zooms the timeline's window).
//!
//! Each line is cut into runs of one colour: a sample's source (trinocular, binocular, bound,
//! predicted; imported points have none), in the 3-D view's colours. Frames without a sample break
//! the line; the primary marker's gaps (frames without an observed sample) are shaded. When the
//! window holds more frames than the plot has pairs of pixel columns the samples are binned per
//! pair, each bin drawn by its lowest and highest value (so a spike never disappears) in the colour of
//! its worst source: the cost per GUI frame is bounded by the plot's width, not the take's length.

use egui::{Color32, Stroke};
use skelcap_engine::io::trajectories::Source;

use crate::gui::app::{source_colour, IMPORTED_COLOUR};
use crate::gui::plots::CURSOR_COLOUR;
use crate::gui::session::RunResult;
use crate::gui::transport::FrameRange;

/// What a sample's colour says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SampleClass {
    /// Reconstructed with this source.
    Source(Source),
    /// Read from a file of 3-D points: source unknown.
    Imported,
}

impl SampleClass {
    /// Its colour, the 3-D view's for the source.
    pub fn colour(self) -> Color32 {
        match self {
            SampleClass::Source(s) => source_colour(s),
            SampleClass::Imported => IMPORTED_COLOUR,
        }
    }

    /// How much a sample of this class needs a look (a bin takes its worst sample's colour).
    fn rank(self) -> u8 {
        match self {
            SampleClass::Imported | SampleClass::Source(Source::Trinocular) => 0,
            SampleClass::Source(Source::Binocular) => 1,
            SampleClass::Source(Source::Bound) => 2,
            SampleClass::Source(Source::Predicted) => 3,
        }
    }
}

/// A stretch of one axis' curve drawn in one colour: (frame, mm) points.
#[derive(Debug, Clone, PartialEq)]
pub struct ColourRun {
    /// What colours the run.
    pub class: SampleClass,
    /// (stored frame, mm) points in frame order.
    pub points: Vec<[f64; 2]>,
}

/// The axis names, in plot order.
pub const AXES: [&str; 3] = ["x", "y", "z"];

/// The curve of `marker`'s coordinate `axis` (0 x, 1 y, 2 z) over `view`, at most about two
/// points per pixel column of `columns`, cut into runs of one colour (a run starts at the last
/// point of the one before, so the line stays connected) and broken where no sample is.
pub fn axis_runs(run: &RunResult, marker: usize, axis: usize, view: FrameRange, columns: usize) -> Vec<ColourRun> {
    let t = &run.trajectories;
    let mut runs: Vec<ColourRun> = Vec::new();
    if marker >= t.marker_count() || t.frame_count() == 0 {
        return runs;
    }
    let view = view.clamped(t.frame_count());
    let class_of = |s: &skelcap_engine::io::trajectories::MarkerSample| {
        if run.imported {
            SampleClass::Imported
        } else {
            SampleClass::Source(s.source)
        }
    };
    // `None`: a break (no sample in the frame or bin).
    let push = |point: Option<([f64; 2], SampleClass)>, runs: &mut Vec<ColourRun>, broken: &mut bool| {
        let Some((p, class)) = point else {
            *broken = true;
            return;
        };
        match runs.last_mut() {
            Some(last) if !*broken && last.class == class => last.points.push(p),
            Some(last) if !*broken => {
                let joint = *last.points.last().unwrap_or(&p);
                runs.push(ColourRun { class, points: vec![joint, p] });
            }
            _ => runs.push(ColourRun { class, points: vec![p] }),
        }
        *broken = false;
    };
    let mut broken = true;
    let n = view.len();
    let columns = columns.max(1);
    if n <= 2 * columns {
        for f in view.start..=view.end {
            let point = t.get(f, marker).map(|s| ([f as f64, s.position[axis]], class_of(s)));
            push(point, &mut runs, &mut broken);
        }
        return runs;
    }
    for c in 0..columns {
        let a = view.start + c * n / columns;
        let b = view.start + ((c + 1) * n / columns).max(c * n / columns + 1);
        // (frame, value) of the bin's lowest and highest sample.
        let (mut lo, mut hi) = (None::<(usize, f64)>, None::<(usize, f64)>);
        let mut worst: Option<SampleClass> = None;
        for f in a..b.min(view.end + 1) {
            let Some(s) = t.get(f, marker) else { continue };
            let v = s.position[axis];
            if lo.is_none_or(|(_, l)| v < l) {
                lo = Some((f, v));
            }
            if hi.is_none_or(|(_, h)| v > h) {
                hi = Some((f, v));
            }
            let class = class_of(s);
            if worst.is_none_or(|w| class.rank() > w.rank()) {
                worst = Some(class);
            }
        }
        match (lo, hi, worst) {
            (Some(lo), Some(hi), Some(class)) => {
                let (first, second) = if lo.0 <= hi.0 { (lo, hi) } else { (hi, lo) };
                push(Some(([first.0 as f64, first.1], class)), &mut runs, &mut broken);
                if second.0 != first.0 {
                    push(Some(([second.0 as f64, second.1], class)), &mut runs, &mut broken);
                }
            }
            _ => push(None, &mut runs, &mut broken),
        }
    }
    runs
}

/// What the graphs ask the app to do.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GraphAction {
    /// A click: show this frame.
    SetFrame(usize),
    /// A drag over these frames: the selected range.
    SelectRange(FrameRange),
    /// Zoom the timeline's window by `factor` (> 1 in) about `centre`.
    Zoom { factor: f64, centre: usize },
}

/// What the graphs show.
pub struct GraphInput<'a> {
    /// The shown run.
    pub run: &'a RunResult,
    /// The markers drawn, the primary one first (its gaps are shaded).
    pub markers: &'a [usize],
    /// Per marker of the run, its gaps.
    pub gaps: &'a [Vec<FrameRange>],
    /// The current stored frame (the cursor).
    pub frame: usize,
    /// The timeline's visible window: the graphs' frame axis.
    pub view: FrameRange,
    /// The selected frame range, shaded.
    pub selected_range: Option<FrameRange>,
}

/// Gap shading: a red tint (the timeline's "markers missing" red), faint enough to read the
/// predicted curve through it.
const GAP_FILL: Color32 = Color32::from_rgba_premultiplied(70, 18, 18, 70);
/// Width of a bin of a long window, points: two, so a bin's low and high sample are a pixel apart
/// (a one-point bin doubles the line's vertices for no visible detail).
const POINTS_PER_BIN: f32 = 2.0;
/// The graphs panel's height at start, points: three plots of about 80 points and their title.
pub const GRAPHS_PANEL_HEIGHT: f32 = 270.0;
/// Height of one axis' plot, at least, points.
const MIN_PLOT_HEIGHT: f32 = 70.0;
/// The selected range: a faint white band with edges.
const RANGE_FILL: Color32 = Color32::from_rgba_premultiplied(40, 40, 60, 40);
/// Scroll distance (points) that zooms the window by a factor of 2.
const SCROLL_POINTS_PER_ZOOM_STEP: f64 = 100.0;

/// The three plots, stacked over the available height.
pub fn trajectory_graphs_ui(ui: &mut egui::Ui, input: &GraphInput<'_>) -> Vec<GraphAction> {
    let mut actions = Vec::new();
    let Some(&primary) = input.markers.first() else {
        ui.weak("Select a marker (in the list or the 3-D view) to graph its trajectory.");
        return actions;
    };
    let names: Vec<&str> = input.markers.iter().filter_map(|&m| input.run.trajectories.marker_names.get(m).map(String::as_str)).collect();
    ui.label(format!("Trajectory of {} (mm; drag to select frames, click to set the frame, scroll to zoom)", names.join(", ")));
    // A third of the panel each, never so low that the y axis loses its tick labels.
    let height = ((ui.available_height() - 12.0) / 3.0).max(MIN_PLOT_HEIGHT);
    let drag_id = ui.scope_id().with("graph drag anchor");
    let view = input.view;
    for (axis, axis_name) in AXES.iter().enumerate() {
        let columns = (ui.available_width() / POINTS_PER_BIN).max(1.0) as usize;
        let plot = egui_plot::Plot::new(("trajectory", axis))
            .height(height)
            .allow_drag(false)
            .allow_zoom(false)
            .allow_scroll(false)
            .allow_boxed_zoom(false)
            .allow_double_click_reset(false)
            .show_x(false)
            .y_axis_label(axis_name.to_uppercase())
            .y_axis_min_width(44.0)
            .show_axes([axis == 2, true]);
        let response = plot.show(ui, |plot_ui| {
            plot_ui.set_plot_bounds_x(view.start as f64..=view.end as f64 + 1.0);
            for (k, &marker) in input.markers.iter().enumerate() {
                let width = if k == 0 { 1.8 } else { 1.0 };
                for run in axis_runs(input.run, marker, axis, view, columns) {
                    plot_ui
                        .line(egui_plot::Line::new(run.class.name(), run.points).color(run.class.colour()).width(width).allow_hover(false));
                }
            }
        });
        let transform = response.transform;
        let frame_rect = *transform.frame();
        let painter = ui.painter().with_clip_rect(frame_rect);
        let x_of = |f: f64| transform.position_from_point_x(f);
        if let Some(gaps) = input.gaps.get(primary) {
            for gap in gaps.iter().filter(|g| g.end >= view.start && g.start <= view.end) {
                let rect = egui::Rect::from_x_y_ranges(x_of(gap.start as f64)..=x_of(gap.end as f64 + 1.0), frame_rect.y_range());
                painter.rect_filled(rect, 0.0, GAP_FILL);
            }
        }
        if let Some(range) = input.selected_range {
            let rect = egui::Rect::from_x_y_ranges(x_of(range.start as f64)..=x_of(range.end as f64 + 1.0), frame_rect.y_range());
            painter.rect_filled(rect, 0.0, RANGE_FILL);
            painter.vline(rect.left(), frame_rect.y_range(), Stroke::new(1.0, Color32::LIGHT_GRAY));
            painter.vline(rect.right(), frame_rect.y_range(), Stroke::new(1.0, Color32::LIGHT_GRAY));
        }
        painter.vline(x_of(input.frame as f64 + 0.5), frame_rect.y_range(), Stroke::new(1.5, CURSOR_COLOUR));

        let r = &response.response;
        let frame_at = |pos: egui::Pos2| {
            let x = transform.value_from_position(pos).x.floor().max(0.0) as usize;
            x.clamp(view.start, view.end)
        };
        if r.drag_started() {
            // From where the button went down, not where the drag was recognised.
            if let Some(pos) = ui.input(|i| i.pointer.press_origin()).or(r.interact_pointer_pos()) {
                ui.data_mut(|d| d.insert_temp(drag_id, frame_at(pos)));
            }
        }
        if r.dragged() || r.drag_stopped() {
            let anchor = ui.data(|d| d.get_temp::<usize>(drag_id));
            if let (Some(anchor), Some(pos)) = (anchor, r.interact_pointer_pos()) {
                actions.push(GraphAction::SelectRange(FrameRange::new(anchor, frame_at(pos))));
            }
        }
        if r.clicked() {
            if let Some(pos) = r.interact_pointer_pos() {
                actions.push(GraphAction::SetFrame(frame_at(pos)));
            }
        }
        if let Some(pos) = r.hover_pos() {
            let scroll = ui.input(|i| i.smooth_scroll_delta.y);
            if scroll != 0.0 {
                actions.push(GraphAction::Zoom { factor: (scroll as f64 / SCROLL_POINTS_PER_ZOOM_STEP).exp2(), centre: frame_at(pos) });
            }
        }
    }
    actions
}

impl SampleClass {
    /// The name its line carries.
    pub fn name(self) -> &'static str {
        match self {
            SampleClass::Source(s) => s.as_str(),
            SampleClass::Imported => "imported",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gui::session::{FramePoints, FrameStatus};
    use glam::DVec3;
    use skelcap_engine::export::report::{Report, ReportHeader};
    use skelcap_engine::io::trajectories::{Ident, MarkerSample, Trajectories};
    use skelcap_engine::tracking::FrameStats;

    /// One marker over `frames` frames at x = frame, binocular in frames 4-5, missing in 7.
    fn run(frames: usize) -> RunResult {
        let names = vec!["A".to_string()];
        let mut t = Trajectories::new(names.clone(), 0, frames, 120.0);
        for f in (0..frames).filter(|&f| f != 7) {
            let source = if (4..=5).contains(&f) { Source::Binocular } else { Source::Trinocular };
            t.set(f, 0, Some(MarkerSample { position: DVec3::new(f as f64, 0.0, 0.0), source, ident: Ident::Tracked, views: 3 }));
        }
        let header = ReportHeader { command: "capture", take: "t", first_frame: 0, frame_rate: 120.0, marker_names: names, seconds: 0.0 };
        let stats = vec![FrameStats::default(); frames];
        RunResult {
            trajectories: t,
            stats: stats.clone(),
            decisions: Vec::new(),
            points: FramePoints::default(),
            report: Report::new(header, stats, Vec::new(), Vec::new(), serde_json::Value::Null),
            status: vec![FrameStatus::Trinocular; frames],
            imported: false,
            skeleton: None,
            marker_views: None,
            calibrated: false,
        }
    }

    #[test]
    fn runs_follow_the_source_and_break_at_missing_frames() {
        let runs = axis_runs(&run(10), 0, 0, FrameRange::whole(10), 100);
        let tri = SampleClass::Source(Source::Trinocular);
        let bin = SampleClass::Source(Source::Binocular);
        let summary: Vec<(SampleClass, Vec<f64>)> = runs.iter().map(|r| (r.class, r.points.iter().map(|p| p[0]).collect())).collect();
        assert_eq!(
            summary,
            vec![
                (tri, vec![0.0, 1.0, 2.0, 3.0]),
                // A binocular run starts at the trinocular point before it: the line stays whole.
                (bin, vec![3.0, 4.0, 5.0]),
                (tri, vec![5.0, 6.0]),
                // Frame 7 has no sample: a new line.
                (tri, vec![8.0, 9.0]),
            ]
        );
    }

    #[test]
    fn a_long_window_is_binned_to_the_plot_width() {
        let runs = axis_runs(&run(5202), 0, 0, FrameRange::whole(5202), 500);
        let points: usize = runs.iter().map(|r| r.points.len()).sum();
        assert!(points <= 2 * 500 + runs.len(), "{points} points for 500 columns");
        // The first bins (frames 0-10 and 10-20) hold the binocular and the missing frame: the
        // worst source colours them, and a bin with samples never breaks the line.
        assert_eq!(runs[0].class, SampleClass::Source(Source::Binocular));
        // The extremes of the whole curve survive binning.
        let xs: Vec<f64> = runs.iter().flat_map(|r| r.points.iter().map(|p| p[1])).collect();
        assert_eq!(xs.iter().copied().fold(f64::INFINITY, f64::min), 0.0);
        assert_eq!(xs.iter().copied().fold(f64::NEG_INFINITY, f64::max), 5201.0);
    }
}
