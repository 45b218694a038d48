//! Scrubbing a long take only indexes stored results: the real application on CMU's 5,202-frame
//! karate take 135_02.c3d, scrubbed across the whole take and stepped frame by frame, shows each
//! frame's markers exactly where the file has them, runs no job, and keeps the same stored run
//! (no reconstruction is redone). Skips when ../shared/data is absent.

mod cli;
use cli::shared_c3d;

use egui_kittest::kittest::Queryable;
use egui_kittest::Harness;
use skelcap::gui::files::ScriptedDialogs;
use skelcap::gui::{SkelcapApp, StartOptions};
use skelcap_engine::io::c3d::C3dPoints;

#[test]
fn scrubbing_a_5000_frame_take_reads_stored_frames_and_recomputes_nothing() {
    let Some(path) = shared_c3d("cmu/135_02.c3d") else { return };
    let file = C3dPoints::read(&path).unwrap();
    assert!(file.frame_count >= 5000, "{} frames", file.frame_count);
    let mut h = Harness::builder().with_size(egui::vec2(1500.0, 950.0)).build_eframe(|cc| {
        SkelcapApp::new(
            cc,
            StartOptions {
                take_dir: None,
                body_segments: Vec::new(),
                model_markers: Vec::new(),
                dialogs: Box::new(ScriptedDialogs::default()),
                autostart_tracking: false,
            },
        )
    });
    h.state_mut().open_c3d(&path);
    h.run();
    let stored = |h: &Harness<'static, SkelcapApp>| {
        let run = h.state().session().unwrap().run.as_ref().expect("the file's points are the run");
        (
            run.trajectories.frame_count(),
            std::ptr::from_ref(&run.trajectories) as usize,
            run.trajectories.get(0, 0).map(|s| std::ptr::from_ref(s) as usize),
        )
    };
    let before = stored(&h);
    assert_eq!(before.0, file.frame_count);

    let last = file.frame_count - 1;
    let jumps = [0, last / 4, last / 2, 3 * last / 4, last, 1, last - 1];
    let steps = 1000..1240;
    let clock = std::time::Instant::now();
    let mut scrubbed = 0usize;
    for frame in jumps.into_iter().chain(steps) {
        h.state_mut().set_frame(frame);
        h.run();
        scrubbed += 1;
        assert!(h.state().is_idle(), "scrubbing to frame {frame} started a job");
        assert_eq!(h.state().frame(), frame);
        let present = (0..file.labels.len()).filter(|&p| file.position(frame, p).is_some()).count();
        h.get_by_label_contains(&format!("Frame {frame}: {present}/{} present", file.labels.len()));
        // The markers drawn are the file's, at this frame.
        let drawn = h.state().frame_view().draws;
        for p in (0..file.labels.len()).filter_map(|p| file.position(frame, p)) {
            let nearest = drawn.iter().map(|d| (d.position.as_dvec3() - p).length()).fold(f64::INFINITY, f64::min);
            assert!(nearest < 1e-2, "frame {frame}: a marker of the file is {nearest} mm from every drawn one");
        }
    }
    let per_frame_ms = clock.elapsed().as_secs_f64() * 1e3 / scrubbed as f64;
    assert_eq!(stored(&h), before, "the stored run was replaced while scrubbing");
    eprintln!(
        "scrubbed {scrubbed} frames of {}: {per_frame_ms:.1} ms per frame (dev profile, headless egui, checks included)",
        file.frame_count
    );
}
