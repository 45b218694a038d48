//! What the 3-D viewport draws in one frame, as GPU-ready instance arrays.
//!
//! In: cached camera glyphs, the frame's markers (position, colour, radius), an optional body pose
//! (joints, bones, segment cylinders, head sphere), the selection. Out: [`SceneInstances`]: opaque
//! and translucent spheres and cylinders, and a line list (floor grid, axes, frusta, rays). This
//! is the CPU half of drawing a frame (benchmarked in `benches/viewport.rs`); the renderer only
//! uploads these arrays and issues one instanced draw per kind.

use bytemuck::{Pod, Zeroable};
use egui::Color32;
use glam::{DVec2, Vec3};

use crate::gui::body::BodyPose;
use skelcap_engine::geometry::camera::Camera;

/// A sphere: centre and radius in mm, linear RGBA.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct SphereInstance {
    pub centre_radius: [f32; 4],
    pub colour: [f32; 4],
}

/// A cylinder from `start` to `end` with a radius, mm; linear RGBA.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct CylinderInstance {
    pub start_radius: [f32; 4],
    pub end: [f32; 4],
    pub colour: [f32; 4],
}

/// One end of a line segment, mm; linear RGBA.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct LineVertex {
    pub position: [f32; 3],
    pub colour: [f32; 4],
}

/// Everything one frame of the viewport draws.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SceneInstances {
    pub spheres: Vec<SphereInstance>,
    pub cylinders: Vec<CylinderInstance>,
    /// Drawn after the opaque ones, blended, without depth writes.
    pub translucent_spheres: Vec<SphereInstance>,
    pub translucent_cylinders: Vec<CylinderInstance>,
    /// Pairs of vertices.
    pub lines: Vec<LineVertex>,
}

impl SceneInstances {
    pub fn clear(&mut self) {
        self.spheres.clear();
        self.cylinders.clear();
        self.translucent_spheres.clear();
        self.translucent_cylinders.clear();
        self.lines.clear();
    }

    fn line(&mut self, a: Vec3, b: Vec3, colour: [f32; 4]) {
        self.lines.push(LineVertex { position: a.into(), colour });
        self.lines.push(LineVertex { position: b.into(), colour });
    }
}

/// A capture camera drawn as a frustum: its centre and the four image corners at a fixed depth.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraGlyph {
    pub name: String,
    pub centre: Vec3,
    /// Image corners (top-left, top-right, bottom-right, bottom-left) pushed out along their rays.
    pub corners: [Vec3; 4],
}

/// Frustum glyphs for `cameras`, `depth_mm` deep. Cameras never move during a take, so this is
/// computed once per take rather than per frame.
pub fn camera_glyphs(cameras: &[Camera], depth_mm: f64) -> Vec<CameraGlyph> {
    cameras
        .iter()
        .map(|camera| {
            let [w, h] = camera.size.map(|s| s as f64 - 1.0);
            let corners = [DVec2::new(0.0, 0.0), DVec2::new(w, 0.0), DVec2::new(w, h), DVec2::new(0.0, h)].map(|px| {
                let (origin, direction) = camera.ray(px);
                (origin + direction * depth_mm).as_vec3()
            });
            CameraGlyph { name: camera.name.clone(), centre: camera.centre().as_vec3(), corners }
        })
        .collect()
}

/// One marker to draw.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkerDraw {
    pub position: Vec3,
    pub colour: Color32,
    pub radius_mm: f32,
}

/// Drawing options.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SceneStyle {
    /// Half the side of the floor grid, mm.
    pub floor_half_extent_mm: f32,
    /// Grid spacing, mm.
    pub floor_spacing_mm: f32,
    /// Length of the world axes, mm.
    pub axis_length_mm: f32,
    /// Radius of skeleton joints and bones, mm.
    pub joint_radius_mm: f32,
    pub bone_radius_mm: f32,
    /// Opacity of the body cylinders and head sphere.
    pub body_alpha: f32,
    pub show_body: bool,
    pub show_skeleton: bool,
    pub show_rays: bool,
}

impl Default for SceneStyle {
    fn default() -> Self {
        Self {
            floor_half_extent_mm: 3000.0,
            floor_spacing_mm: 500.0,
            axis_length_mm: 600.0,
            joint_radius_mm: 18.0,
            bone_radius_mm: 7.0,
            body_alpha: 0.28,
            show_body: true,
            show_skeleton: true,
            show_rays: true,
        }
    }
}

/// The inputs of one frame.
pub struct SceneInput<'a> {
    pub cameras: &'a [CameraGlyph],
    pub markers: &'a [MarkerDraw],
    /// Index into `markers`.
    pub selected: Option<usize>,
    /// The cameras (indices into `cameras`) whose views support the selection: the rays are
    /// drawn from these (none for a marker no camera saw, such as a predicted one).
    pub ray_cameras: &'a [usize],
    pub body: Option<&'a BodyPose>,
    pub style: SceneStyle,
}

/// sRGB colour to the linear RGBA the shaders blend in.
pub fn linear(c: Color32) -> [f32; 4] {
    egui::Rgba::from(c).to_rgba_unmultiplied()
}

fn with_alpha(c: Color32, alpha: f32) -> [f32; 4] {
    let mut l = linear(c);
    l[3] = alpha;
    l
}

pub const SELECTION_COLOUR: Color32 = Color32::from_rgb(255, 240, 80);
const GRID_COLOUR: Color32 = Color32::from_gray(70);
const FRUSTUM_COLOUR: Color32 = Color32::from_rgb(120, 180, 255);
const RAY_COLOUR: Color32 = Color32::from_rgb(255, 230, 120);
const BONE_COLOUR: Color32 = Color32::from_rgb(235, 235, 240);
/// Skeleton joints: magenta, apart from every marker colour (sources green, blue, yellow,
/// orange; identifications purple; unlabeled grey, labelled white), so a joint is never read as a
/// predicted marker.
pub const JOINT_COLOUR: Color32 = Color32::from_rgb(235, 60, 200);
const BODY_COLOUR: Color32 = Color32::from_rgb(120, 200, 255);

/// Fill `out` with the instances of one frame (buffers are reused across frames).
pub fn build_scene(input: &SceneInput, out: &mut SceneInstances) {
    out.clear();
    let style = &input.style;
    floor_and_axes(style, out);
    let frustum = linear(FRUSTUM_COLOUR);
    for glyph in input.cameras {
        for (i, corner) in glyph.corners.iter().enumerate() {
            out.line(glyph.centre, *corner, frustum);
            out.line(*corner, glyph.corners[(i + 1) % 4], frustum);
        }
        // A tick on the top edge tells up from down.
        let top_middle = 0.5 * (glyph.corners[0] + glyph.corners[1]);
        let up = top_middle - 0.5 * (glyph.corners[2] + glyph.corners[3]);
        out.line(top_middle, top_middle + up * 0.2, frustum);
        out.spheres.push(SphereInstance { centre_radius: glyph.centre.extend(25.0).into(), colour: frustum });
    }
    for (i, marker) in input.markers.iter().enumerate() {
        let selected = input.selected == Some(i);
        let (colour, radius) = if selected { (SELECTION_COLOUR, marker.radius_mm * 1.6) } else { (marker.colour, marker.radius_mm) };
        out.spheres.push(SphereInstance { centre_radius: marker.position.extend(radius).into(), colour: linear(colour) });
    }
    if let (true, Some(i)) = (style.show_rays, input.selected) {
        if let Some(marker) = input.markers.get(i) {
            let ray = linear(RAY_COLOUR);
            for glyph in input.ray_cameras.iter().filter_map(|&c| input.cameras.get(c)) {
                out.line(glyph.centre, marker.position, ray);
            }
        }
    }
    if let Some(body) = input.body {
        if style.show_skeleton {
            let bone = linear(BONE_COLOUR);
            for &[a, b] in &body.bones {
                if let (Some(pa), Some(pb)) = (body.joints[a], body.joints[b]) {
                    out.cylinders.push(CylinderInstance {
                        start_radius: pa.extend(style.bone_radius_mm).into(),
                        end: pb.extend(0.0).into(),
                        colour: bone,
                    });
                }
            }
            let joint = linear(JOINT_COLOUR);
            for p in body.joints.iter().flatten() {
                out.spheres.push(SphereInstance { centre_radius: p.extend(style.joint_radius_mm).into(), colour: joint });
            }
        }
        if style.show_body {
            let skin = with_alpha(BODY_COLOUR, style.body_alpha);
            for segment in &body.segments {
                out.translucent_cylinders.push(CylinderInstance {
                    start_radius: segment.start.extend(segment.radius_mm).into(),
                    end: segment.end.extend(0.0).into(),
                    colour: skin,
                });
            }
            if let Some((centre, radius)) = body.head {
                out.translucent_spheres.push(SphereInstance { centre_radius: centre.extend(radius).into(), colour: skin });
            }
        }
    }
}

fn floor_and_axes(style: &SceneStyle, out: &mut SceneInstances) {
    let grid = linear(GRID_COLOUR);
    let half = style.floor_half_extent_mm;
    let lines_per_side = (half / style.floor_spacing_mm.max(1.0)).floor() as i32;
    for k in -lines_per_side..=lines_per_side {
        let v = k as f32 * style.floor_spacing_mm;
        out.line(Vec3::new(v, -half, 0.0), Vec3::new(v, half, 0.0), grid);
        out.line(Vec3::new(-half, v, 0.0), Vec3::new(half, v, 0.0), grid);
    }
    let l = style.axis_length_mm;
    // Raised a hair so the axes win the depth test against the grid lines they lie on.
    let lift = Vec3::Z * 1.0;
    out.line(lift, lift + Vec3::X * l, linear(Color32::from_rgb(230, 60, 60)));
    out.line(lift, lift + Vec3::Y * l, linear(Color32::from_rgb(60, 210, 60)));
    out.line(lift, lift + Vec3::Z * l, linear(Color32::from_rgb(70, 110, 255)));
}

/// The box holding the performer: its markers and body joints, without the cameras around it
/// (F frames the performer; None when there is neither: then [`bounds`]).
pub fn performer_bounds(input: &SceneInput) -> Option<(Vec3, Vec3)> {
    let points = input.markers.iter().map(|m| m.position).chain(input.body.into_iter().flat_map(|b| b.joints.iter().flatten().copied()));
    points.fold(None, |acc, p| match acc {
        None => Some((p, p)),
        Some((lo, hi)) => Some((lo.min(p), hi.max(p))),
    })
}

/// The box holding every marker, camera and body joint, for frame-all (None when empty).
pub fn bounds(input: &SceneInput) -> Option<(Vec3, Vec3)> {
    let points = input
        .markers
        .iter()
        .map(|m| m.position)
        .chain(input.cameras.iter().map(|c| c.centre))
        .chain(input.body.into_iter().flat_map(|b| b.joints.iter().flatten().copied()));
    points.fold(None, |acc, p| match acc {
        None => Some((p, p)),
        Some((lo, hi)) => Some((lo.min(p), hi.max(p))),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gui::body::Capsule;

    #[test]
    fn a_frame_has_one_instance_per_marker_camera_joint_and_segment() {
        let glyph = CameraGlyph { name: "c".into(), centre: Vec3::new(0.0, -3000.0, 2000.0), corners: [Vec3::ZERO; 4] };
        let cameras = vec![glyph; 8];
        let markers: Vec<MarkerDraw> = (0..41)
            .map(|i| MarkerDraw { position: Vec3::new(i as f32 * 10.0, 0.0, 1000.0), colour: Color32::GREEN, radius_mm: 12.0 })
            .collect();
        let body = BodyPose {
            joints: vec![Some(Vec3::ZERO), Some(Vec3::Z * 400.0), None],
            bones: vec![[0, 1], [1, 2]],
            segments: vec![Capsule { start: Vec3::ZERO, end: Vec3::Z * 400.0, radius_mm: 60.0 }],
            head: Some((Vec3::Z * 1700.0, 100.0)),
        };
        let all: Vec<usize> = (0..cameras.len()).collect();
        let input = SceneInput {
            cameras: &cameras,
            markers: &markers,
            selected: Some(3),
            ray_cameras: &all,
            body: Some(&body),
            style: SceneStyle::default(),
        };
        let mut out = SceneInstances::default();
        build_scene(&input, &mut out);
        // 8 camera centres + 41 markers + 2 known joints.
        assert_eq!(out.spheres.len(), 8 + 41 + 2);
        // The bone to the missing joint is skipped.
        assert_eq!(out.cylinders.len(), 1);
        assert_eq!((out.translucent_cylinders.len(), out.translucent_spheres.len()), (1, 1));
        // Grid 13 + 13 lines, 3 axes, 9 per frustum, 8 rays to the selection; two vertices each.
        assert_eq!(out.lines.len(), 2 * (26 + 3 + 8 * 9 + 8));
        assert_eq!(out.spheres[8 + 3].centre_radius[3], 12.0 * 1.6);
        assert_eq!(out.spheres[8 + 3].colour, linear(SELECTION_COLOUR));
        let (lo, hi) = bounds(&input).unwrap();
        assert_eq!((lo, hi), (Vec3::new(0.0, -3000.0, 0.0), Vec3::new(400.0, 0.0, 2000.0)));
    }
}
