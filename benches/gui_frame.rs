//! CPU cost of one whole GUI frame of the application on CMU's 5,202-frame karate take
//! (`../shared/data/c3d/cmu/135_02.c3d`, 41 markers) with the marker list and the trajectory
//! graphs of a selected marker shown, while scrubbing (each iteration shows another frame): egui's
//! layout of every panel (menu, timeline with its status strip, side panel, marker list, three
//! trajectory plots, camera views) and the tessellation of what it drew into meshes — everything
//! but the GPU's work. The 3-D view's own per-frame CPU work is `benches/viewport.rs`. After
//! criterion's wall-time figure it prints the thread's CPU time per frame over 2,000 more frames.
//! Prints a line and measures nothing when ../shared/data is absent.

use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion};
use skelcap::gui::app::Item;
use skelcap::gui::files::ScriptedDialogs;
use skelcap::gui::{SkelcapApp, StartOptions};

fn input(time: f64) -> egui::RawInput {
    egui::RawInput {
        screen_rect: Some(egui::Rect::from_min_size(egui::Pos2::ZERO, egui::vec2(1500.0, 950.0))),
        time: Some(time),
        ..Default::default()
    }
}

/// One GUI frame at `time`: layout and tessellation; returns the number of meshes.
fn gui_frame(ctx: &egui::Context, app: &mut SkelcapApp, time: f64) -> usize {
    let mut output = ctx.run_ui(input(time), |ui| app.ui_frame(ui));
    // No renderer takes the font atlas' updates here.
    output.textures_delta.clear();
    ctx.tessellate(output.shapes, output.pixels_per_point).len()
}

fn bench(c: &mut Criterion) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/c3d/cmu/135_02.c3d");
    if !path.exists() {
        eprintln!("skipping the GUI frame bench: {} not found (../shared/data is absent)", path.display());
        return;
    }
    let ctx = egui::Context::default();
    let cc = eframe::CreationContext::_new_kittest(ctx.clone());
    let mut app = SkelcapApp::new(
        &cc,
        StartOptions {
            take_dir: None,
            body_segments: Vec::new(),
            model_markers: Vec::new(),
            dialogs: Box::new(ScriptedDialogs::default()),
            autostart_tracking: false,
        },
    );
    app.open_c3d(&path);
    app.select(Some(Item::Marker(0)));
    let frames = app.session().map_or(0, |s| s.frame_count());
    assert_eq!(frames, 5202);
    let mut time = 0.0;
    // Warm up: fonts, the marker table (computed once), the panels' sizes.
    for _ in 0..10 {
        time += 1.0 / 60.0;
        gui_frame(&ctx, &mut app, time);
    }
    let computed = app.marker_panels().computations();
    let mut frame = 0;
    c.bench_function("GUI frame: karate take (5,202 frames, 41 markers), marker list and graphs shown, scrubbing", |b| {
        b.iter(|| {
            frame = (frame + 37) % frames;
            app.set_frame(frame);
            time += 1.0 / 60.0;
            std::hint::black_box(gui_frame(&ctx, &mut app, time))
        })
    });
    assert_eq!(app.marker_panels().computations(), computed, "scrubbing recomputed the marker table");

    // The same frames timed by this thread's CPU time (the kernel's schedstat, ns), which other
    // builders sharing the machine's two cores do not inflate as they do the wall time above:
    // with both panels, and without each (what they cost).
    for (list, graphs, what) in
        [(true, true, "list and graphs shown"), (true, false, "list only"), (false, true, "graphs only"), (false, false, "neither")]
    {
        app.show_marker_panels(list, graphs);
        gui_frame(&ctx, &mut app, time);
        let Some(cpu_before) = thread_cpu_ns() else { return };
        let n = 2000;
        for _ in 0..n {
            frame = (frame + 37) % frames;
            app.set_frame(frame);
            time += 1.0 / 60.0;
            std::hint::black_box(gui_frame(&ctx, &mut app, time));
        }
        let cpu_ms = (thread_cpu_ns().unwrap_or(cpu_before) - cpu_before) as f64 / 1e6 / n as f64;
        println!("GUI frame, karate take, {what}, scrubbing: {cpu_ms:.3} ms of CPU per frame ({n} frames)");
    }
}

/// This thread's CPU time so far, ns (Linux: the first field of /proc/thread-self/schedstat).
fn thread_cpu_ns() -> Option<u64> {
    std::fs::read_to_string("/proc/thread-self/schedstat").ok()?.split_whitespace().next()?.parse().ok()
}

criterion_group!(benches, bench);
criterion_main!(benches);
