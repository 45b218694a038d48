//! The docs' screenshots of the marker list and the trajectory graphs, rendered by the real
//! application (egui_kittest on wgpu: Mesa lavapipe with `WGPU_BACKEND=vulkan`) on the demo take
//! after a capture with the demo subject: the list sorted worst-observed first, the marker with
//! the most doubts selected, the window zoomed onto its first gap with a frame range selected
//! around it. `SKELCAP_UPDATE_SCREENSHOTS=1 cargo test --test gui_screenshots` writes them into
//! `docs/` (`gui-marker-list.png`, the whole window, and `gui-trajectory-graphs.png`, the graphs
//! panel); otherwise into the target's temporary folder. The test checks what the pictures show:
//! the list's doubts are the run's pending decisions, and the graphs carry the frame cursor.

use std::path::{Path, PathBuf};

use egui_kittest::kittest::Queryable;
use egui_kittest::Harness;
use skelcap::gui::files::ScriptedDialogs;
use skelcap::gui::transport::FrameRange;
use skelcap::gui::{SkelcapApp, StartOptions};

fn out_dir() -> PathBuf {
    if std::env::var("SKELCAP_UPDATE_SCREENSHOTS").as_deref() == Ok("1") {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("docs")
    } else {
        Path::new(env!("CARGO_TARGET_TMPDIR")).to_path_buf()
    }
}

#[test]
fn marker_list_and_trajectory_graphs_screenshots() {
    // SAFETY: set before any thread of this test binary reads the environment for wgpu.
    unsafe { std::env::set_var("WGPU_BACKEND", std::env::var("WGPU_BACKEND").unwrap_or_else(|_| "vulkan".into())) };
    let root = tempfile::tempdir().unwrap();
    let (take, segments) = skelcap::gui::demo::demo_take(root.path()).unwrap();
    let subject = skelcap::gui::demo::demo_subject(root.path()).unwrap();
    let size = egui::vec2(1500.0, 950.0);
    let mut h = Harness::builder().with_size(size).wgpu().build_eframe(move |cc| {
        SkelcapApp::new(
            cc,
            StartOptions {
                take_dir: Some(take),
                body_segments: segments,
                model_markers: Vec::new(),
                dialogs: Box::new(ScriptedDialogs::default()),
                autostart_tracking: false,
            },
        )
    });
    h.state_mut().load_subject(&subject);
    h.state_mut().run_capture();
    h.state_mut().wait_for_job();
    h.run();

    // The list's doubts are the run's decisions still in doubt, marker by marker.
    let table = h.state().marker_panels().cached_table().clone();
    let run = h.state().session().unwrap().run.as_ref().unwrap();
    for row in &table.rows {
        let pending = run.decisions.iter().filter(|d| d.marker == row.name && d.doubt > 0.0).count();
        assert_eq!(row.doubts, pending, "{}", row.name);
    }
    let frames = run.trajectories.frame_count();
    assert_eq!(frames, 600);
    // The marker to show: the worst observed (the list's top row once sorted), and its longest
    // gap inside the take (not at either end, so the zoomed window shows it whole).
    let row = table.rows.iter().min_by(|a, b| a.observed_frames.cmp(&b.observed_frames).then(a.name.cmp(&b.name))).unwrap().clone();
    let gap = table.gaps[row.marker]
        .iter()
        .filter(|g| g.start > 80 && g.end + 80 < frames)
        .max_by_key(|g| g.len())
        .copied()
        .unwrap_or(FrameRange { start: 300, end: 310 });
    h.get_by_label("% observed").click();
    h.run();
    h.get_by_label("% observed v").click();
    h.run();
    h.get_by_label(&row.name).click();
    h.run();
    // Stand in the gap, zoom twice about it, select the frames around it.
    let middle = (gap.start + gap.end) / 2;
    h.state_mut().set_frame(middle);
    h.run();
    h.key_press(egui::Key::Equals);
    h.key_press(egui::Key::Equals);
    h.run();
    h.state_mut().set_selected_range(Some(FrameRange::new(gap.start.saturating_sub(12), gap.end + 12)));
    h.run();
    assert_eq!(h.state().transport().visible(frames).len(), 150);
    h.get_by_label_contains(&format!("Trajectory of {} (mm", row.name));

    h.remove_cursor();
    h.run();
    let image = h.render().expect("render");
    let ppp = image.width() as f32 / size.x;
    let dir = out_dir();
    std::fs::create_dir_all(&dir).unwrap();
    image.save(dir.join("gui-marker-list.png")).unwrap();

    // The graphs panel: from its title down to the camera views, between the list and the side
    // panel.
    let title = h.get_by_label_contains("Trajectory of").rect();
    let (x0, y0) = (title.left() - 4.0, title.top() - 4.0);
    // The list's right edge is the graphs' left; the side panel's first button is past their right.
    let side = h.get_by_label(skelcap::gui::commands::Command::LabelMarkers.label()).rect().left();
    // The graphs panel's default height.
    let bottom = title.top() + skelcap::gui::trajectory_graphs::GRAPHS_PANEL_HEIGHT;
    let crop = |v: f32| (v * ppp).round().max(0.0) as u32;
    let graphs = image::imageops::crop_imm(&image, crop(x0), crop(y0), crop(side - 8.0 - x0), crop(bottom - y0)).to_image();
    graphs.save(dir.join("gui-trajectory-graphs.png")).unwrap();
    eprintln!("wrote {} and {}", dir.join("gui-marker-list.png").display(), dir.join("gui-trajectory-graphs.png").display());

    // The frame cursor: the white columns of the graphs move with the frame, by the frames'
    // width on screen (a 150-frame window over the plots' width).
    let bright_columns = |img: &image::RgbaImage| -> Vec<u32> {
        let bright = |x: u32, y: u32| img.get_pixel(x, y).0[..3].iter().all(|&c| c >= 185);
        (0..img.width()).filter(|&x| (0..img.height()).filter(|&y| bright(x, y)).count() > 100).collect()
    };
    let before = bright_columns(&graphs);
    h.state_mut().set_frame(middle + 20);
    h.run();
    let image = h.render().expect("render");
    let after = image::imageops::crop_imm(&image, crop(x0), crop(y0), graphs.width(), graphs.height()).to_image();
    let after = bright_columns(&after);
    let moved: Vec<u32> = after.iter().copied().filter(|x| !before.contains(x)).collect();
    let left: Vec<u32> = before.iter().copied().filter(|x| !after.contains(x)).collect();
    assert!(!moved.is_empty() && !left.is_empty(), "the cursor did not move: {before:?} -> {after:?}");
    let shift = moved[0] as f32 - left[0] as f32;
    let per_frame = (side - 8.0 - x0 - 60.0) * ppp / 150.0;
    assert!((shift / (20.0 * per_frame) - 1.0).abs() < 0.2, "the cursor moved {shift} px for 20 frames of {per_frame} px");
}
