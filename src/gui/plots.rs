//! The side panel's plots (egui_plot): the markers each identification step produced per frame,
//! and the identified percentage of each command's latest run (the skeleton-free baseline against
//! skeleton-based capture, the paper's Figures 4-5).
//!
//! In: the shown run and the session's curves. Out: the series, as plain data the tests read
//! ([`step_series`], [`survival_series`]), and their drawing ([`plots_ui`]). For a capture run the
//! steps are the report's marker inventory (§3.2.2 steps 1-5, the paper's Figure 6); for a
//! tracking run, the tracker's counts by source and by identification. Both carry the current
//! frame as a cursor line.

use crate::gui::session::RunResult;

/// One named curve: a value per stored frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    pub name: String,
    pub values: Vec<f64>,
}

/// The title of the per-step plot of `run`.
pub fn step_title(run: &RunResult) -> &'static str {
    if run.report.inventory.is_some() {
        "Marker inventory per step (§3.2.2, Figure 6)"
    } else {
        "Markers identified per step"
    }
}

/// The per-step series of `run`.
pub fn step_series(run: &RunResult) -> Vec<Series> {
    let series = |name: &str, values: Vec<f64>| Series { name: name.to_string(), values };
    if let Some(inventory) = &run.report.inventory {
        let of = |f: &dyn Fn(&skelcap_engine::capture::InventoryCounts) -> usize| inventory.iter().map(|c| f(c) as f64).collect();
        return vec![
            series("step 1 binocular", of(&|c| c.binocular)),
            series("step 2 tracked", of(&|c| c.tracked)),
            series("step 3 joint", of(&|c| c.joint)),
            series("step 4 bound", of(&|c| c.bound)),
            series("step 5 predicted", of(&|c| c.predicted)),
        ];
    }
    let of = |f: &dyn Fn(&skelcap_engine::tracking::FrameStats) -> usize| run.stats.iter().map(|s| f(s) as f64).collect();
    vec![
        series("trinocular", of(&|s| s.trinocular)),
        series("binocular", of(&|s| s.binocular)),
        series("tracked", of(&|s| s.by_ident.tracked + s.by_ident.label)),
        series("joint", of(&|s| s.by_ident.joint)),
        series("predicted", of(&|s| s.by_ident.predicted)),
    ]
}

/// The identified-percentage curve of each command's latest run, the baseline named as such.
pub fn survival_series(curves: &[(String, Vec<f64>)]) -> Vec<Series> {
    curves
        .iter()
        .map(|(command, curve)| Series {
            name: if command == "track" { "track (baseline)".to_string() } else { command.clone() },
            values: curve.clone(),
        })
        .collect()
}

fn line(series: &Series) -> egui_plot::Line<'static> {
    let points: egui_plot::PlotPoints = series.values.iter().enumerate().map(|(i, v)| [i as f64, *v]).collect();
    egui_plot::Line::new(series.name.clone(), points)
}

/// The current frame's line, in these plots and the trajectory graphs.
pub const CURSOR_COLOUR: egui::Color32 = egui::Color32::WHITE;

fn cursor(frame: usize) -> egui_plot::VLine {
    egui_plot::VLine::new("frame", frame as f64).color(CURSOR_COLOUR).width(1.0)
}

/// Both plots, one above the other, with the current stored frame `frame` as a cursor line.
pub fn plots_ui(ui: &mut egui::Ui, run: &RunResult, curves: &[(String, Vec<f64>)], frame: usize) {
    use egui_plot::{Legend, Plot};
    ui.label(step_title(run));
    Plot::new("steps").height(140.0).legend(Legend::default()).show(ui, |plot| {
        for s in step_series(run) {
            plot.line(line(&s));
        }
        plot.vline(cursor(frame));
    });
    ui.label("Markers identified, % (baseline vs skeleton)");
    Plot::new("survival").height(140.0).legend(Legend::default()).include_y(0.0).include_y(100.0).show(ui, |plot| {
        for s in survival_series(curves) {
            plot.line(line(&s));
        }
        plot.vline(cursor(frame));
    });
}
