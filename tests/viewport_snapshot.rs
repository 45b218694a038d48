//! The 3-D viewport rendered for real (wgpu on lavapipe/llvmpipe, `WGPU_BACKEND=vulkan` pinned)
//! and compared with the committed image `tests/snapshots/viewport_fixture.png`: 8 camera
//! frusta, 13 markers, the skeleton and translucent body cylinders of the test fixture's frame 0.
//! Regenerate with `UPDATE_SNAPSHOTS=1` after an intended change of the look.

mod common;

use egui_kittest::Harness;
use glam::Vec2;
use skelcap::gui::body::{BodyModel, BodyPose};
use skelcap::gui::viewport::eye::Eye;
use skelcap::gui::viewport::renderer::ViewportRenderer;
use skelcap::gui::viewport::scene::{bounds, camera_glyphs, CameraGlyph, MarkerDraw, SceneInput, SceneStyle};
use skelcap::gui::viewport::{viewport_ui, BACKGROUND};
use skelcap_engine::io::trajectories::{Ident, MarkerSample, Source, Trajectories};

/// Rays from every camera to the selection, as before rays followed the supporting views.
const ALL_CAMERAS: [usize; 8] = [0, 1, 2, 3, 4, 5, 6, 7];

struct ViewportOnly {
    glyphs: Vec<CameraGlyph>,
    markers: Vec<MarkerDraw>,
    pose: BodyPose,
    eye: Eye,
}

impl ViewportOnly {
    fn new(cc: &eframe::CreationContext<'_>) -> Self {
        ViewportRenderer::install(cc.wgpu_render_state.as_ref().expect("the snapshot harness has a wgpu renderer"));
        let names: Vec<String> = common::JOINTS.iter().map(|s| s.to_string()).collect();
        let mut t = Trajectories::new(names.clone(), 0, 1, 120.0);
        let mut markers = Vec::new();
        for (m, p) in common::truth(0).into_iter().enumerate() {
            let source = if m == 6 { Source::Binocular } else { Source::Trinocular };
            t.set(0, m, Some(MarkerSample { position: p, source, ident: Ident::Tracked, views: 4 }));
            markers.push(MarkerDraw { position: p.as_vec3(), colour: skelcap::gui::app::source_colour(source), radius_mm: 14.0 });
        }
        let mut pose = BodyPose::default();
        BodyModel::new(&common::segments(), &names).pose(t.frame(0), &mut pose);
        let mut app = Self { glyphs: camera_glyphs(&common::cameras(), 350.0), markers, pose, eye: Eye::default() };
        let (lo, hi) = bounds(&app.input()).unwrap();
        app.eye.frame_all(lo, hi);
        // Closer than frame-all (which includes the cameras 4 m away), so the body fills the view.
        app.eye.target = glam::Vec3::new(0.0, 0.0, 900.0);
        app.eye.distance_mm = 3800.0;
        app
    }

    fn input(&self) -> SceneInput<'_> {
        SceneInput {
            cameras: &self.glyphs,
            markers: &self.markers,
            selected: Some(5),
            ray_cameras: &ALL_CAMERAS[..self.glyphs.len().min(ALL_CAMERAS.len())],
            body: Some(&self.pose),
            style: SceneStyle { joint_radius_mm: 8.0, ..SceneStyle::default() },
        }
    }
}

impl eframe::App for ViewportOnly {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        let mut eye = self.eye;
        egui::CentralPanel::no_frame().show(ui, |ui| viewport_ui(ui, &mut eye, &self.input(), true));
    }
}

#[test]
fn viewport_renders_cameras_markers_skeleton_and_body() {
    // SAFETY: set before any thread of this test binary reads the environment for wgpu.
    unsafe { std::env::set_var("WGPU_BACKEND", std::env::var("WGPU_BACKEND").unwrap_or_else(|_| "vulkan".into())) };
    let size = egui::vec2(640.0, 480.0);
    let mut h = Harness::builder().with_size(size).wgpu().build_eframe(|cc| ViewportOnly::new(cc));
    h.run();
    let image = h.render().expect("render");
    let app = h.state();
    let clip_from_world = app.eye.clip_from_world(size.x / size.y);
    let at = |p: glam::Vec3| {
        let s = app.eye.screen_position(&clip_from_world, p, Vec2::new(size.x, size.y)).unwrap();
        let ppp = image.width() as f32 / size.x;
        image.get_pixel((s.x * ppp) as u32, (s.y * ppp) as u32).0
    };
    let background = BACKGROUND.to_array();
    let corner = image.get_pixel(2, image.height() - 2).0;
    assert!(corner.iter().zip(background).all(|(a, b)| a.abs_diff(b) <= 2), "corner {corner:?} is not the background");
    // The head marker (a trinocular green sphere seen through the translucent head) and the
    // selected wrist (yellow, inside its forearm cylinder) are drawn in their colours.
    let head = at(app.markers[0].position);
    assert!(head[1] > head[0] + 40 && head[1] >= head[2] && head[1] > 120, "head marker pixel {head:?} is not green");
    let wrist = at(app.markers[5].position);
    assert!(wrist[0] > 150 && wrist[1] > 150 && wrist[2] + 30 < wrist[0], "selected wrist pixel {wrist:?} is not yellow");
    h.snapshot("viewport_fixture");
}
