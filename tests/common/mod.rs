//! A small synthetic take for the GUI tests: 8 cameras in a ring, 13 markers on a swaying
//! figure (one per label joint), 120 frames at 120 Hz, exact projections plus 0.1 px noise. At
//! frame 0 the left wrist marker is seen by cameras 0 and 1 only, so its first-frame label rests on
//! a binocular match the user is asked to confirm.

#![allow(dead_code)]

use std::path::Path;

use glam::{DMat3, DQuat, DVec2, DVec3};
use rand::{Rng, SeedableRng};
use skelcap::gui::body::SegmentSpec;
use skelcap_engine::geometry::camera::Camera;
use skelcap_engine::io::calibration_file;
use skelcap_engine::io::centroids::Centroids;

pub const FRAMES: usize = 120;
/// Marker names are their joints (a gym take labelled by joint).
pub const JOINTS: [&str; 13] = [
    "skullbase",
    "vc7",
    "sacroiliac",
    "l_shoulder",
    "l_elbow",
    "l_radiocarpal",
    "r_shoulder",
    "r_elbow",
    "r_radiocarpal",
    "l_knee",
    "l_talocrural",
    "r_knee",
    "r_talocrural",
];
/// The marker seen by only two cameras in frame 0.
pub const BINOCULAR_MARKER: &str = "l_radiocarpal";

pub fn look_at(name: &str, centre: DVec3, target: DVec3) -> Camera {
    let forward = (target - centre).normalize();
    let right = forward.cross(DVec3::Z).normalize();
    let rotation = DMat3::from_cols(right, forward.cross(right), forward).transpose();
    let k = DMat3::from_cols(DVec3::new(1600.0, 0.0, 0.0), DVec3::new(0.0, 1600.0, 0.0), DVec3::new(1024.0, 1024.0, 1.0));
    let rodrigues = DQuat::from_mat3(&rotation).to_scaled_axis();
    Camera::from_opencv(name, [2048, 2048], k, [-0.03, 0.0, 0.0, 0.0, 0.0], rodrigues, -(rotation * centre)).unwrap()
}

pub fn cameras() -> Vec<Camera> {
    (0..8)
        .map(|i| {
            let a = i as f64 / 8.0 * std::f64::consts::TAU;
            look_at(&format!("cam{i}"), DVec3::new(4000.0 * a.cos(), 4000.0 * a.sin(), 2400.0), DVec3::new(0.0, 0.0, 1000.0))
        })
        .collect()
}

/// True marker positions at frame f, mm, in `JOINTS` order.
pub fn truth(f: usize) -> Vec<DVec3> {
    let t = f as f64 / 120.0;
    let sway = DVec3::new(150.0 * (t * 1.5).sin(), 60.0 * t, 0.0);
    let swing = 120.0 * (t * 4.0).sin();
    let base = [
        DVec3::new(0.0, 60.0, 1700.0),
        DVec3::new(0.0, -40.0, 1480.0),
        DVec3::new(0.0, -60.0, 1000.0),
        DVec3::new(190.0, 0.0, 1450.0),
        DVec3::new(260.0, 0.0 + swing * 0.5, 1180.0),
        DVec3::new(300.0, 40.0 + swing, 950.0),
        DVec3::new(-190.0, 0.0, 1450.0),
        DVec3::new(-260.0, 0.0 - swing * 0.5, 1180.0),
        DVec3::new(-300.0, 40.0 - swing, 950.0),
        DVec3::new(100.0, 60.0, 520.0),
        DVec3::new(100.0, 0.0, 90.0),
        DVec3::new(-100.0, 60.0, 520.0),
        DVec3::new(-100.0, 0.0, 90.0),
    ];
    base.iter().map(|p| *p + sway).collect()
}

/// Segments of the fixture's body (what a marker set gives the app).
pub fn segments() -> Vec<SegmentSpec> {
    let s = |name: &str, from: &[&str], to: &[&str], r: f32| SegmentSpec {
        name: name.into(),
        from: from.iter().map(|x| x.to_string()).collect(),
        to: to.iter().map(|x| x.to_string()).collect(),
        radius_mm: r,
    };
    vec![
        s("head", &["skullbase"], &[], 100.0),
        s("torso", &["sacroiliac"], &["vc7"], 130.0),
        s("l_upper_arm", &["l_shoulder"], &["l_elbow"], 45.0),
        s("l_forearm", &["l_elbow"], &["l_radiocarpal"], 38.0),
        s("r_upper_arm", &["r_shoulder"], &["r_elbow"], 45.0),
        s("r_forearm", &["r_elbow"], &["r_radiocarpal"], 38.0),
        s("l_thigh", &["sacroiliac"], &["l_knee"], 75.0),
        s("l_shank", &["l_knee"], &["l_talocrural"], 50.0),
        s("r_thigh", &["sacroiliac"], &["r_knee"], 75.0),
        s("r_shank", &["r_knee"], &["r_talocrural"], 50.0),
    ]
}

/// Write the take into `dir`; with `labels`, a labels.csv with clicks 10 mm off the truth.
pub fn write_take(dir: &Path, labels: bool) {
    let cameras = cameras();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let mut centroids = Centroids::with_capacity(cameras.len(), FRAMES * cameras.len() * JOINTS.len());
    let binocular = JOINTS.iter().position(|j| *j == BINOCULAR_MARKER).unwrap();
    for f in 0..FRAMES {
        let positions = truth(f);
        for (c, camera) in cameras.iter().enumerate() {
            let mut points: Vec<DVec2> = Vec::new();
            for (m, p) in positions.iter().enumerate() {
                if f == 0 && m == binocular && c > 1 {
                    continue;
                }
                if let Some(px) = camera.project(*p) {
                    points.push(px + DVec2::new(rng.random_range(-0.1..0.1), rng.random_range(-0.1..0.1)));
                }
            }
            centroids.push_cell(points);
        }
    }
    let mut manifest = format!(
        "name = \"fixture\"\nframe_rate = 120.0\nunits = \"mm\"\nmarker_count = {}\ncalibration = \"calibration.toml\"\ncentroids = \"centroids.csv\"\n",
        JOINTS.len()
    );
    if labels {
        manifest += "labels = \"labels.csv\"\n";
        let mut csv = String::from("marker,joint,x,y,z\n");
        for (j, p) in JOINTS.iter().zip(truth(0)) {
            csv += &format!("{j},{j},{:.1},{:.1},{:.1}\n", p.x + 10.0, p.y, p.z);
        }
        std::fs::write(dir.join("labels.csv"), csv).unwrap();
    }
    std::fs::write(dir.join("take.toml"), manifest).unwrap();
    std::fs::write(dir.join("calibration.toml"), calibration_file::to_toml(&cameras, 1.0)).unwrap();
    std::fs::write(dir.join("centroids.csv"), centroids.to_csv()).unwrap();
}
