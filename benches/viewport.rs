//! CPU cost of one frame of the 3-D viewport: from a frame of trajectories (41 markers) to the
//! instance arrays of markers, 8 camera frusta, the skeleton and the body cylinders — everything
//! the app does per frame before handing the arrays to the GPU.

use criterion::{criterion_group, criterion_main, Criterion};
use glam::{DMat3, DQuat, DVec3};
use skelcap::gui::body::{BodyModel, BodyPose, SegmentSpec};
use skelcap::gui::viewport::scene::{build_scene, camera_glyphs, MarkerDraw, SceneInput, SceneInstances, SceneStyle};
use skelcap_engine::geometry::camera::Camera;
use skelcap_engine::io::trajectories::{Ident, MarkerSample, Source, Trajectories};

fn look_at(i: usize) -> Camera {
    let a = i as f64 / 8.0 * std::f64::consts::TAU;
    let centre = DVec3::new(4000.0 * a.cos(), 4000.0 * a.sin(), 2500.0);
    let forward = (DVec3::new(0.0, 0.0, 1000.0) - centre).normalize();
    let right = forward.cross(DVec3::Z).normalize();
    let rotation = DMat3::from_cols(right, forward.cross(right), forward).transpose();
    let k = DMat3::from_cols(DVec3::new(1600.0, 0.0, 0.0), DVec3::new(0.0, 1600.0, 0.0), DVec3::new(1024.0, 1024.0, 1.0));
    let rodrigues = DQuat::from_mat3(&rotation).to_scaled_axis();
    Camera::from_opencv(format!("cam{i}"), [2048, 2048], k, [-0.05, 0.0, 0.0, 0.0, 0.0], rodrigues, -(rotation * centre)).unwrap()
}

fn bench(c: &mut Criterion) {
    let cameras: Vec<Camera> = (0..8).map(look_at).collect();
    let glyphs = camera_glyphs(&cameras, 350.0);
    let names: Vec<String> = (0..41).map(|m| format!("M{m}")).collect();
    let frames = 100;
    let mut t = Trajectories::new(names.clone(), 0, frames, 120.0);
    for f in 0..frames {
        for m in 0..41 {
            let p = DVec3::new(m as f64 * 20.0, (f as f64 * 0.1).sin() * 100.0, 100.0 + m as f64 * 40.0);
            t.set(f, m, Some(MarkerSample { position: p, source: Source::Trinocular, ident: Ident::Tracked, views: 5 }));
        }
    }
    // 19 segments chained over pairs of markers, plus a head: a CMU-41-sized body.
    let mut segments: Vec<SegmentSpec> = (0..19)
        .map(|s| SegmentSpec {
            name: format!("s{s}"),
            from: vec![names[2 * s].clone(), names[2 * s + 1].clone()],
            to: vec![names[2 * s + 2].clone(), names[2 * s + 3].clone()],
            radius_mm: 60.0,
        })
        .collect();
    segments.push(SegmentSpec { name: "head".into(), from: names[37..41].to_vec(), to: vec![], radius_mm: 100.0 });
    let body = BodyModel::new(&segments, &names);
    let mut pose = BodyPose::default();
    let mut instances = SceneInstances::default();
    let mut draws: Vec<MarkerDraw> = Vec::with_capacity(64);
    let mut f = 0;
    let all_cameras: Vec<usize> = (0..glyphs.len()).collect();
    c.bench_function("viewport frame: 41 markers, 8 cameras, skeleton, cylinders", |b| {
        b.iter(|| {
            f = (f + 1) % frames;
            draws.clear();
            for s in t.frame(f).iter().flatten() {
                draws.push(MarkerDraw { position: s.position.as_vec3(), colour: egui::Color32::GREEN, radius_mm: 12.0 });
            }
            body.pose(t.frame(f), &mut pose);
            let input = SceneInput {
                cameras: &glyphs,
                markers: &draws,
                selected: Some(3),
                ray_cameras: &all_cameras,
                body: Some(&pose),
                style: SceneStyle::default(),
            };
            build_scene(&input, &mut instances);
            std::hint::black_box(instances.spheres.len() + instances.lines.len())
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
