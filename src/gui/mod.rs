//! The desktop application (eframe with the wgpu renderer) around the engine.
//!
//! [`app::SkelcapApp`] holds one take ([`session`]), the user's decisions ([`project`]) and the
//! views: the 3-D [`viewport`], the [`camera_views`], the [`timeline`] with its review queue and
//! [`transport`] (zoom, in/out, loop, speed), the [`marker_list`], the [`trajectory_graphs`], the
//! [`legend`] of the view's colours, the two dialogs the method needs ([`label_markers_dialog`],
//! [`confirm_binocular_dialog`]) with the first frame's [`auto_label`], and the [`edit_panel`] of edits on a frame range.
//! Engine commands run as background [`jobs`]. UI code emits [`commands::Command`]s that the app
//! applies after the frame. The engine crate (`crates/engine`) cannot depend on this module.

pub mod app;
pub mod auto_label;
pub mod body;
pub mod camera_views;
pub mod commands;
pub mod confirm_binocular_dialog;
pub mod demo;
pub mod edit_panel;
pub mod export;
pub mod files;
pub mod jobs;
pub mod label_markers_dialog;
pub mod legend;
pub mod marker_list;
pub mod opinion;
pub mod plots;
pub mod project;
pub mod review_panel;
pub mod session;
pub mod timeline;
pub mod trajectory_graphs;
pub mod transport;
pub mod viewport;

use std::path::PathBuf;

pub use app::{SkelcapApp, StartOptions};

/// Open the application window on `take_dir` (None: the bundled demo) and run until it is closed.
pub fn run(take_dir: Option<PathBuf>) -> anyhow::Result<()> {
    // The CMU 41-marker set: its body for any take whose markers it names (else the labels'
    // joints), and its markers as the labelling dialog's model.
    let set = skelcap_engine::skeleton::markerset::MarkerSet::cmu41().ok();
    let set_segments = set.as_ref().map(demo::segments_of).unwrap_or_default();
    let model_markers = set.as_ref().map(label_markers_dialog::marker_set_choices).unwrap_or_default();
    let (take_dir, body_segments, subject) = match take_dir {
        Some(dir) => (Some(dir), set_segments, None),
        None => {
            let root = demo::default_demo_root();
            let (dir, segments) = demo::demo_take(&root)?;
            // The demo's calibrated subject, so "Run capture" works at once.
            (Some(dir), segments, demo::demo_subject(&root).ok())
        }
    };
    let options = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default().with_title("skelcap").with_inner_size([1500.0, 950.0]),
        // The viewport's composite pass assumes egui's pass is single-sampled; the 3-D view
        // multisamples its own target.
        multisampling: 0,
        renderer: eframe::Renderer::Wgpu,
        ..Default::default()
    };
    eframe::run_native(
        "skelcap",
        options,
        Box::new(move |cc| {
            let mut app = SkelcapApp::new(
                cc,
                StartOptions {
                    take_dir,
                    body_segments,
                    model_markers,
                    dialogs: Box::new(files::RfdDialogs::new()),
                    // With a subject (the demo's) the take is captured at once instead, so a
                    // newcomer sees the fitted skeleton and its cylinders move.
                    autostart_tracking: subject.is_none(),
                },
            );
            if let Some(path) = subject {
                app.load_subject(&path);
                app.run_capture();
            }
            Ok(Box::new(app))
        }),
    )
    .map_err(|e| anyhow::anyhow!("cannot start the window: {e}"))
}
