//! The marker list, the trajectory graphs and the timeline's transport, driven through the real
//! application (egui_kittest, no GPU) on CMU's 5,202-frame karate take 135_02.c3d: the list's
//! counts are the file's own (frames present, gaps), a click selects the marker in the 3-D view and
//! the graphs, a header click sorts and the filter box filters; a click in a graph sets the frame
//! and a drag selects exactly the frames between; I/O mark in and out, Shift+L loops, [ and ]
//! change speed, = zooms; scrubbing never computes the table again nor starts a job. Skips when
//! ../shared/data is absent.

mod cli;
use cli::shared_c3d;

use egui::{Event, Key, Modifiers, PointerButton, Pos2};
use egui_kittest::kittest::{NodeT, Queryable};
use egui_kittest::Harness;
use skelcap::gui::app::Item;
use skelcap::gui::files::ScriptedDialogs;
use skelcap::gui::transport::FrameRange;
use skelcap::gui::{SkelcapApp, StartOptions};
use skelcap_engine::io::c3d::C3dPoints;

/// The app with the karate take open (None: the data is absent), stepping 1/60 s per frame.
fn karate() -> Option<(Harness<'static, SkelcapApp>, C3dPoints)> {
    let (h, file) = open("cmu/135_02.c3d")?;
    assert_eq!(file.frame_count, 5202);
    Some((h, file))
}

/// The karate take with gaps punched in (its file has none): marker m loses `m % 4` runs of
/// `m + 1` frames, at frames 1000 j + 10 m. Written to `dir`; the app opens it.
fn karate_with_gaps(dir: &std::path::Path) -> Option<(Harness<'static, SkelcapApp>, C3dPoints)> {
    let mut file = C3dPoints::read(&shared_c3d("cmu/135_02.c3d")?).unwrap();
    let n = file.labels.len();
    for m in 0..n {
        for j in 0..m % 4 {
            for f in 1000 * (j + 1) + 10 * m..1000 * (j + 1) + 10 * m + m + 1 {
                file.positions[f * n + m] = glam::DVec3::NAN;
            }
        }
    }
    let path = dir.join("karate_gaps.c3d");
    file.write(&path).unwrap();
    let (h, read) = open_path(&path);
    assert_eq!(read.positions.iter().filter(|p| !p.is_finite()).count(), (0..n).map(|m| (m % 4) * (m + 1)).sum::<usize>());
    Some((h, read))
}

/// The app with the C3D file `path` open, stepping 1/60 s per frame.
fn open(name: &str) -> Option<(Harness<'static, SkelcapApp>, C3dPoints)> {
    Some(open_path(&shared_c3d(name)?))
}

fn open_path(path: &std::path::Path) -> (Harness<'static, SkelcapApp>, C3dPoints) {
    let file = C3dPoints::read(path).unwrap();
    let mut h = Harness::builder().with_size(egui::vec2(1500.0, 950.0)).with_step_dt(1.0 / 60.0).build_eframe(|cc| {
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
    h.state_mut().open_c3d(path);
    h.run();
    (h, file)
}

/// Per marker of the file: frames with a position, and runs of frames without one.
fn file_counts(file: &C3dPoints) -> Vec<(usize, usize)> {
    (0..file.labels.len())
        .map(|m| {
            let present: Vec<bool> = (0..file.frame_count).map(|f| file.position(f, m).is_some()).collect();
            let gaps = (0..present.len()).filter(|&f| !present[f] && (f == 0 || present[f - 1])).count();
            (present.iter().filter(|&&p| p).count(), gaps)
        })
        .collect()
}

fn click_at(h: &mut Harness<'static, SkelcapApp>, pos: Pos2, modifiers: Modifiers) {
    h.event(Event::PointerMoved(pos));
    h.event(Event::PointerButton { pos, button: PointerButton::Primary, pressed: true, modifiers });
    h.event(Event::PointerButton { pos, button: PointerButton::Primary, pressed: false, modifiers });
    h.run();
}

#[test]
fn the_list_counts_the_file_and_a_click_selects_in_3d_and_the_graphs() {
    let dir = tempfile::tempdir().unwrap();
    let Some((mut h, file)) = karate_with_gaps(dir.path()) else { return };
    let counts = file_counts(&file);
    let table = h.state().marker_panels().cached_table().clone();
    assert_eq!(table.rows.len(), file.labels.len());
    for (row, (present, gaps)) in table.rows.iter().zip(&counts) {
        let m = row.marker;
        assert_eq!(row.name, file.labels[m]);
        // The punched gaps, exactly: m % 4 runs of m + 1 frames.
        assert_eq!((row.observed_frames, row.gaps), (5202 - (m % 4) * (m + 1), m % 4), "{}", row.name);
        assert_eq!((row.observed_frames, row.gaps), (*present, *gaps), "{}", row.name);
        assert_eq!(row.observed_percent, 100.0 * *present as f64 / 5202.0, "{}", row.name);
        assert_eq!(table.gaps[m].len(), m % 4);
        if m % 4 > 0 {
            assert_eq!(table.gaps[m][0], FrameRange { start: 1000 + 10 * m, end: 1000 + 11 * m });
        }
        // A file of points carries no decisions.
        assert_eq!((row.doubts, row.swaps), (0, 0));
    }
    // The CMU set's segments, recognised from the labels.
    let lfhd = table.rows.iter().find(|r| r.name == "LFHD").expect("LFHD");
    assert_eq!(lfhd.segment, "skull");
    h.get_by_label(&format!("{n} of {n} markers", n = file.labels.len()));

    // A click on a row selects that marker in the 3-D view and graphs it (two markers high in
    // the list, sorted by name: both on screen).
    let mut by_name: Vec<usize> = (0..file.labels.len()).collect();
    by_name.sort_by(|&x, &y| file.labels[x].cmp(&file.labels[y]));
    let (a, b) = (by_name[3], by_name[7]);
    h.get_by_label(&file.labels[a]).click();
    h.run();
    assert_eq!(h.state().graphed_markers(), vec![a]);
    h.get_by_label_contains(&format!("Selected {}", file.labels[a]));
    h.get_by_label_contains(&format!("Trajectory of {} (mm", file.labels[a]));
    // Ctrl+click adds a second marker to the graphs; a plain click selects one alone again.
    h.get_by_label(&file.labels[b]).click_modifiers(Modifiers::COMMAND);
    h.run();
    assert_eq!(h.state().graphed_markers(), vec![a, b]);
    h.get_by_label_contains(&format!("Trajectory of {}, {} (mm", file.labels[a], file.labels[b]));
    h.get_by_label(&file.labels[b]).click();
    h.run();
    assert_eq!(h.state().graphed_markers(), vec![b]);
}

#[test]
fn a_header_sorts_and_the_filter_filters() {
    let dir = tempfile::tempdir().unwrap();
    let Some((mut h, file)) = karate_with_gaps(dir.path()) else { return };
    let counts = file_counts(&file);
    let top = |h: &Harness<'static, SkelcapApp>, name: &str| h.get_by_label(name).rect().top();
    // Sorted by name: the rows are in alphabetical order on screen.
    let mut by_name: Vec<&String> = file.labels.iter().collect();
    by_name.sort();
    assert!(top(&h, by_name[0]) < top(&h, by_name[1]) && top(&h, by_name[1]) < top(&h, by_name[2]));

    // Gaps: most gaps first, ties by name.
    h.get_by_label("Gaps").click();
    h.run();
    let mut expected: Vec<usize> = (0..file.labels.len()).collect();
    expected.sort_by(|&x, &y| counts[y].1.cmp(&counts[x].1).then(file.labels[x].cmp(&file.labels[y])));
    let shown = h.state().marker_panels().list.visible_rows(h.state().marker_panels().cached_table());
    assert_eq!(shown, expected);
    let tops: Vec<f32> = expected.iter().take(5).map(|&m| top(&h, &file.labels[m])).collect();
    assert!(tops.windows(2).all(|w| w[0] < w[1]), "rows on screen follow the sort: {tops:?}");
    // Clicking it again turns the order round.
    h.get_by_label("Gaps v").click();
    h.run();
    let shown = h.state().marker_panels().list.visible_rows(h.state().marker_panels().cached_table());
    assert_eq!(counts[shown[0]].1, counts.iter().map(|c| c.1).min().unwrap());
    // % observed, worst first after a second click.
    h.get_by_label("% observed").click();
    h.run();
    h.get_by_label("% observed v").click();
    h.run();
    let shown = h.state().marker_panels().list.visible_rows(h.state().marker_panels().cached_table());
    assert_eq!(counts[shown[0]].0, counts.iter().map(|c| c.0).min().unwrap());

    // The filter keeps the markers whose name (or segment) holds the text.
    let needle = file.labels[0].chars().take(2).collect::<String>().to_lowercase();
    let rows = h.state().marker_panels().cached_table().rows.clone();
    let matches =
        |r: &&skelcap::gui::marker_list::MarkerRow| r.name.to_lowercase().contains(&needle) || r.segment.to_lowercase().contains(&needle);
    let kept: Vec<&String> = rows.iter().filter(matches).map(|r| &r.name).collect();
    let dropped = &rows.iter().find(|r| !matches(r)).expect("a marker the filter drops").name;
    h.get_by_label("Filter").click();
    let filter = h.get_all_by_role(egui::accesskit::Role::TextInput).min_by(|p, q| p.rect().left().total_cmp(&q.rect().left())).unwrap();
    filter.click();
    h.run();
    h.get_all_by_role(egui::accesskit::Role::TextInput)
        .min_by(|p, q| p.rect().left().total_cmp(&q.rect().left()))
        .unwrap()
        .type_text(&needle);
    h.run();
    let shown = h.get_by_label_contains(" of 41 markers").accesskit_node().value().unwrap_or_default();
    assert_eq!(shown, format!("{} of {} markers", kept.len(), file.labels.len()), "filter {needle:?}");
    assert!(h.query_by_label(dropped).is_none(), "{dropped} is still listed");
    h.get_by_label(kept[0]);
}

#[test]
fn scrubbing_with_the_list_and_graphs_shown_computes_nothing_again() {
    let Some((mut h, _file)) = karate() else { return };
    h.state_mut().select(Some(Item::Marker(0)));
    h.run();
    let revision = h.state().session().unwrap().revision;
    assert_eq!(h.state().marker_panels().computations(), 1);
    for frame in [0, 1300, 2600, 5201, 1, 5200].into_iter().chain(2000..2100) {
        h.state_mut().set_frame(frame);
        h.run();
        assert_eq!(h.state().frame(), frame);
        assert!(h.state().is_idle(), "scrubbing to {frame} started a job");
    }
    assert_eq!(h.state().marker_panels().computations(), 1, "the marker table was computed again while scrubbing");
    assert_eq!(h.state().session().unwrap().revision, revision, "the run changed while scrubbing");
}

/// The first trajectory plot's row: from the graphs' title down.
fn graph_points(h: &Harness<'static, SkelcapApp>) -> (Pos2, Pos2) {
    let title = h.get_by_label_contains("Trajectory of").rect();
    let y = title.bottom() + 30.0;
    (Pos2::new(title.left() + 150.0, y), Pos2::new(title.left() + 450.0, y))
}

#[test]
fn a_click_in_a_graph_sets_the_frame_and_a_drag_selects_the_frames_between() {
    let Some((mut h, _file)) = karate() else { return };
    h.state_mut().select(Some(Item::Marker(2)));
    h.run();
    let (a, b) = graph_points(&h);
    click_at(&mut h, a, Modifiers::NONE);
    let fa = h.state().frame();
    click_at(&mut h, b, Modifiers::NONE);
    let fb = h.state().frame();
    // 300 points of a 5,202-frame window about 1,100 points wide: some 1,400 frames apart.
    assert!(fa > 0 && fb > fa + 1000, "frames {fa} and {fb}");
    assert_eq!(h.state().selected_range(), None);

    h.event(Event::PointerMoved(a));
    h.event(Event::PointerButton { pos: a, button: PointerButton::Primary, pressed: true, modifiers: Modifiers::NONE });
    for k in 1..=10 {
        h.event(Event::PointerMoved(a + (b - a) * (k as f32 / 10.0)));
    }
    h.event(Event::PointerButton { pos: b, button: PointerButton::Primary, pressed: false, modifiers: Modifiers::NONE });
    h.run();
    assert_eq!(h.state().selected_range(), Some(FrameRange { start: fa, end: fb }));
    // A drag changes the selection, not the frame.
    assert_eq!(h.state().frame(), fb);

    // Zooming in (=) about the frame narrows the graphs' window: the same two points are now
    // frames half as far apart.
    h.key_press(Key::Equals);
    h.run();
    let view = h.state().transport().visible(5202);
    assert_eq!(view.len(), 2601);
    assert!(view.contains(fb));
    click_at(&mut h, a, Modifiers::NONE);
    let za = h.state().frame();
    click_at(&mut h, b, Modifiers::NONE);
    let zb = h.state().frame();
    // (Within 5 %: the y axis' width follows the window's values.)
    let ratio = (zb - za) as f64 / (fb - fa) as f64;
    assert!((ratio - 0.5).abs() < 0.025, "{za}..{zb} against {fa}..{fb}");
}

#[test]
fn in_out_keys_loop_and_speed_keep_playback_inside_the_range() {
    let Some((mut h, file)) = karate() else { return };
    let per_step = file.frame_rate / 60.0;
    assert_eq!(per_step, 2.0, "the karate take is at 120 Hz");
    h.state_mut().set_frame(100);
    h.key_press(Key::I);
    h.run();
    h.state_mut().set_frame(150);
    h.key_press(Key::O);
    h.key_press_modifiers(Modifiers::SHIFT, Key::L);
    h.run();
    assert_eq!(h.state().transport().in_out, Some(FrameRange { start: 100, end: 150 }));
    assert!(h.state().transport().looping);
    h.get_by_label_contains("in/out 100–150");

    // Play from the out frame starts over at the in frame, and loops inside the range.
    h.key_press(Key::Space);
    h.step();
    let mut frames = vec![h.state().frame()];
    for _ in 0..80 {
        h.step();
        frames.push(h.state().frame());
    }
    assert!(frames.iter().all(|f| (100..=150).contains(f)), "{frames:?}");
    let wraps = frames.windows(2).filter(|w| w[1] < w[0]).count();
    // 80 steps of 2 frames in a 51-frame loop: three wraps.
    assert_eq!(wraps, 3, "{frames:?}");
    assert!(h.state().is_playing());
    // Each step advances two frames at 1x.
    let steps: Vec<usize> = frames.windows(2).filter(|w| w[1] > w[0]).map(|w| w[1] - w[0]).collect();
    assert!(steps.iter().all(|&d| d == 2), "{steps:?}");

    // Half speed ([): one frame a step.
    h.key_press(Key::OpenBracket);
    h.step();
    let before = h.state().frame();
    h.step();
    assert_eq!(h.state().transport().speed(), 0.5);
    assert_eq!((h.state().frame() as i64 - before as i64).rem_euclid(51), 1);

    // Loop off (the Loop button): playback stops at the out frame.
    h.get_by_label("Loop").click();
    for _ in 0..120 {
        h.step();
    }
    assert!(!h.state().transport().looping);
    assert_eq!((h.state().frame(), h.state().is_playing()), (150, false));
    // Alt+X clears in/out: play runs on past 150.
    h.key_press_modifiers(Modifiers::ALT, Key::X);
    h.run();
    assert_eq!(h.state().transport().in_out, None);
    h.key_press(Key::Space);
    for _ in 0..10 {
        h.step();
    }
    assert!(h.state().frame() > 150);
}
