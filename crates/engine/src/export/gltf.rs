//! glTF 2.0 binary export of the fitted skeleton's animation: `motion.glb` of take-format.md's
//! "More outputs", a skinned rig with the body solids that a game engine or Blender imports as one
//! animated character (Herda et al. 2000, Figure 1(b): the skeleton's motion is the method's end
//! product; §3.2.1: the solids are the body the capture tests occlusion with).
//!
//! In: a [`Skeleton`], its body [`Solid`]s (from a [`Subject`] by [`body_solids`]), one optional
//! [`Pose`] per frame and the frame rate. Out: the bytes of a GLB file (a JSON chunk and one
//! little-endian binary chunk), written by hand: the format needs a few dozen objects, no
//! dependency beyond `serde_json`.
//!
//! What is written:
//! - **Nodes**: one per joint, named by its H-Anim name, in skeleton order (node j is joint j),
//!   with the hierarchy of the skeleton; each node's rest `translation` is the joint's offset from
//!   its parent (the root's: its rest position in the world), its rest rotation the identity (our
//!   neutral pose has every frame aligned with the world). One more node, `body`, at the scene's
//!   root, carries the mesh and the skin (as glTF wants a skinned mesh: no transform of its own).
//! - **Skin**: every joint node, with `inverseBindMatrices` of the neutral pose (a translation by
//!   minus the joint's rest position: the bind rotation is the identity).
//! - **Mesh**: one triangle primitive per solid with `POSITION` (with min and max), `NORMAL`,
//!   `JOINTS_0` and `WEIGHTS_0`: each solid is bound rigidly to the joint that carries it (weight
//!   1), so it moves exactly as the segment does; and a material per solid (left side blue, right
//!   side red, trunk grey, head skin-coloured).
//! - **Animation** (`motion`): one keyframe per frame at time `k / frame_rate` s for frame k (so
//!   the last key is at `(frames − 1) / frame_rate`), LINEAR samplers: the root's translation and
//!   every joint's rotation (unit quaternions, each key's sign chosen nearest the previous key so
//!   interpolation takes the short way).
//!
//! A frame without a pose (a frame calibration did not fit) **holds the previous pose**; frames
//! before the first fitted one hold the first fitted pose (as [`crate::calibration::Calibration::filled_poses`]
//! does for the BVH), so the animation has one key per frame and plays at the take's rate.
//!
//! Axes and units: glTF is **Y up**, metres, right-handed; our world is Z up in millimetres. A
//! point (x, y, z) mm is written (x, z, −y) / 1000 m, the rotation by −90° about X that Blender's
//! importer undoes (it reads glTF (x, y, z) as (x, −z, y)), so the character stands upright in a
//! Y-up tool and reimported into a Z-up one it stands where the take had it; rotations are
//! conjugated by the same turn (quaternion (x, y, z, w) → (x, z, −y, w)). The solids' vertices are
//! given in that world at the neutral pose (the bind pose).
//!
//! Solids: the capture's limb cylinders ([`BodyShape`]) each run from one joint to another; a limb
//! whose ends are parent and child (the arms, the legs) is one cylinder on the parent's segment. A
//! limb spanning several bones (the trunk, sacroiliac to vc7, which spans the lumbar and thoracic
//! vertebrae) becomes one cylinder per bone of the path between its ends, each on its own joint,
//! so the trunk bends with the spine where one rigid cylinder would tear off it. The head sphere
//! rides on the joint that carries most of the head markers (in the capture its centre is the mean
//! of those markers, which is rigid on that joint when one joint carries them all).

use std::f64::consts::PI;

use glam::{DQuat, DVec3};
use serde_json::{json, Value};

use crate::calibration::subject::Subject;
use crate::capture::body_solids::{BodyConfig, BodyShape};
use crate::io::output_dir::PartBuffer;
use crate::skeleton::{Pose, Skeleton};

/// Settings of the glTF writer (display only: the solids' tessellation).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct GltfConfig {
    /// Facets around a cylinder and around the head sphere. Default 16: a facet's chord then
    /// stays within `r (1 − cos(π/16))` = 2% of the radius of the circle (0.9 mm on a 45 mm arm).
    pub facets_around: usize,
    /// Bands of the head sphere from pole to pole. Default 8 (as fine as the 16 facets around).
    pub sphere_bands: usize,
}

impl Default for GltfConfig {
    fn default() -> Self {
        Self { facets_around: 16, sphere_bands: 8 }
    }
}

/// Errors of the glTF writer.
#[derive(Debug, thiserror::Error)]
pub enum GltfError {
    #[error("glTF: cannot write: {0}")]
    Io(#[from] std::io::Error),
    #[error("glTF: frame rate {0} is not a positive number of Hz")]
    FrameRate(f64),
    #[error("glTF: no frame has a fitted pose, so there is no animation to write")]
    NoFittedFrame,
    #[error("glTF: frame {frame}: the pose has {found} joint rotations, the skeleton has {expected} joints")]
    PoseMismatch { frame: usize, expected: usize, found: usize },
    #[error("glTF: frame {frame}: joint `{joint}` has a non-finite rotation or position")]
    NonFinite { frame: usize, joint: String },
    #[error("glTF: solid `{solid}` is carried by joint {joint}, the skeleton has {joints} joints")]
    UnknownJoint { solid: String, joint: usize, joints: usize },
    #[error("glTF: the skeleton has {0} joints, more than JOINTS_0's 16-bit indices can name")]
    TooManyJoints(usize),
    #[error("glTF: {frames} frames make a {bytes}-byte file, past GLB's 4 GiB (32-bit lengths)")]
    TooLarge { frames: usize, bytes: u64 },
}

/// Which part of the body a solid belongs to (it picks the solid's colour).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BodyPart {
    Left,
    Right,
    Trunk,
    Head,
}

impl BodyPart {
    /// The part of a limb named in the H-Anim way (`l_…` left, `r_…` right, else the trunk).
    fn of_limb(name: &str) -> Self {
        if name.starts_with("l_") {
            BodyPart::Left
        } else if name.starts_with("r_") {
            BodyPart::Right
        } else {
            BodyPart::Trunk
        }
    }

    /// Linear RGBA base colour.
    fn colour(self) -> [f64; 4] {
        match self {
            BodyPart::Left => [0.20, 0.35, 0.80, 1.0],
            BodyPart::Right => [0.80, 0.25, 0.20, 1.0],
            BodyPart::Trunk => [0.60, 0.60, 0.58, 1.0],
            BodyPart::Head => [0.85, 0.65, 0.50, 1.0],
        }
    }
}

/// The shape of a solid, in the frame of the joint that carries it (mm).
#[derive(Debug, Clone, PartialEq)]
pub enum SolidShape {
    /// A closed cylinder from `from` to `to` (its axis), of radius `radius_mm`.
    Cylinder { from: DVec3, to: DVec3, radius_mm: f64 },
    /// A sphere.
    Sphere { centre: DVec3, radius_mm: f64 },
}

/// One body solid, rigidly carried by a joint's segment.
#[derive(Debug, Clone, PartialEq)]
pub struct Solid {
    /// Its mesh primitive's and material's name (the capture's limb name, or `head`).
    pub name: String,
    /// The joint whose frame carries it.
    pub joint: usize,
    pub shape: SolidShape,
    pub part: BodyPart,
}

/// The skeleton and the solids it carries: what the GLB's nodes, skin and mesh hold.
#[derive(Debug, Clone, Copy)]
pub struct Rig<'a> {
    pub skeleton: &'a Skeleton,
    pub solids: &'a [Solid],
}

/// The solids of a subject's body as the capture sizes them ([`BodyShape`], §3.2.1), each on the
/// joint that carries it (see the module doc: a limb over several bones is a cylinder per bone).
pub fn body_solids(subject: &Subject, body: &BodyShape) -> Vec<Solid> {
    let skeleton = &subject.skeleton;
    let joints = skeleton.joints();
    let mut solids = Vec::new();
    for limb in &body.limbs {
        let (up, down) = skeleton.path(limb.proximal, limb.distal);
        let bones: Vec<usize> = up.into_iter().chain(down).collect();
        for &child in &bones {
            let Some(parent) = joints[child].parent else { continue };
            let name = if bones.len() == 1 { limb.name.to_string() } else { format!("{}_{}", limb.name, joints[child].name) };
            solids.push(Solid {
                name,
                joint: parent,
                shape: SolidShape::Cylinder { from: DVec3::ZERO, to: joints[child].offset, radius_mm: limb.radius_mm },
                part: BodyPart::of_limb(limb.name),
            });
        }
    }
    if let Some((markers, radius_mm)) = &body.head {
        let rest = skeleton.rest_positions();
        // The joint carrying most head markers (the deepest on a tie: the skull over the neck).
        let carrier =
            (0..skeleton.len()).max_by_key(|&j| (markers.iter().filter(|(m, _)| *m == j).count(), j)).filter(|_| !markers.is_empty());
        if let Some(joint) = carrier {
            // Rest frames are aligned with the world, so a rest position less the joint's is the
            // offset in the joint's frame.
            let centre = markers.iter().map(|&(j, offset)| rest[j] + offset).sum::<DVec3>() / markers.len() as f64;
            solids.push(Solid {
                name: "head".into(),
                joint,
                shape: SolidShape::Sphere { centre: centre - rest[joint], radius_mm: *radius_mm },
                part: BodyPart::Head,
            });
        }
    }
    solids
}

/// The GLB bytes of a subject's fitted motion: its skeleton and the body solids capture uses
/// (with [`BodyConfig::default`]'s sizing, which the occlusion tolerances do not change), with
/// [`GltfConfig::default`]. `poses[k]` is frame k (None: no fit there; see the module doc).
pub fn subject_glb<'p>(
    subject: &Subject,
    poses: impl IntoIterator<Item = Option<&'p Pose>>,
    frame_rate: f64,
) -> Result<Vec<u8>, GltfError> {
    let body = BodyShape::new(subject, &BodyConfig::default());
    let solids = body_solids(subject, &body);
    to_glb(&Rig { skeleton: &subject.skeleton, solids: &solids }, poses, frame_rate, &GltfConfig::default())
}

/// A point of our world (Z up, mm) in glTF's (Y up, m).
pub fn gltf_from_world_point(p_mm: DVec3) -> DVec3 {
    DVec3::new(p_mm.x, p_mm.z, -p_mm.y) / 1000.0
}

/// A direction of our world in glTF's (the same turn, no scaling).
fn gltf_from_world_direction(d: DVec3) -> DVec3 {
    DVec3::new(d.x, d.z, -d.y)
}

/// A rotation of our world expressed in glTF's axes (conjugated by the turn between them).
pub fn gltf_from_world_rotation(q: DQuat) -> DQuat {
    DQuat::from_xyzw(q.x, q.z, -q.y, q.w)
}

// glTF's enumerations (glTF 2.0 §5.1.3, §3.7.2.1, §5.11.1).
const FLOAT: u32 = 5126;
const UNSIGNED_SHORT: u32 = 5123;
const UNSIGNED_INT: u32 = 5125;
const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;
const GLB_MAGIC: u32 = 0x4654_6C67; // "glTF"
const CHUNK_JSON: u32 = 0x4E4F_534A; // "JSON"
const CHUNK_BIN: u32 = 0x004E_4942; // "BIN\0"

/// The binary chunk under construction, with its buffer views and accessors: one view per
/// accessor, each starting on a 4-byte boundary. The views [`Binary::reserve`]s come after
/// `bytes`, their data written later.
#[derive(Default)]
struct Binary {
    bytes: Vec<u8>,
    /// Bytes of the reserved views (each a multiple of 4).
    reserved: usize,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

/// The layout of one accessor.
struct Layout {
    component_type: u32,
    /// `SCALAR`, `VEC3`, `VEC4`, `MAT4`.
    kind: &'static str,
    count: usize,
    target: Option<u32>,
}

impl Binary {
    /// The chunk's length, reserved views included.
    fn len(&self) -> usize {
        self.bytes.len() + self.reserved
    }

    /// A new view and accessor of `length` bytes (a multiple of 4) whose data the caller writes
    /// after the chunk's bytes, in the order of the reservations; returns the accessor's index.
    fn reserve(&mut self, length: usize, layout: Layout, min_max: Option<(Vec<f64>, Vec<f64>)>) -> usize {
        let offset = self.len();
        self.reserved += length;
        self.describe(offset, length, layout, min_max)
    }

    /// Append `data` as a new view and accessor (before any reservation); returns the accessor's
    /// index.
    fn push(&mut self, data: &[u8], layout: Layout, min_max: Option<(Vec<f64>, Vec<f64>)>) -> usize {
        let offset = self.bytes.len();
        self.bytes.extend_from_slice(data);
        while !self.bytes.len().is_multiple_of(4) {
            self.bytes.push(0);
        }
        self.describe(offset, data.len(), layout, min_max)
    }

    /// Record the view at `offset` of `length` bytes and its accessor.
    fn describe(&mut self, offset: usize, length: usize, layout: Layout, min_max: Option<(Vec<f64>, Vec<f64>)>) -> usize {
        let mut view = json!({ "buffer": 0, "byteOffset": offset, "byteLength": length });
        if let Some(target) = layout.target {
            view["target"] = json!(target);
        }
        self.views.push(view);
        let mut accessor = json!({ "bufferView": self.views.len() - 1, "componentType": layout.component_type, "count": layout.count, "type": layout.kind });
        if let Some((min, max)) = min_max {
            accessor["min"] = json!(min);
            accessor["max"] = json!(max);
        }
        self.accessors.push(accessor);
        self.accessors.len() - 1
    }

    /// Floats as a `kind` accessor of `width` components each (with their min and max when
    /// `bounds`).
    fn floats(&mut self, values: &[f32], kind: &'static str, width: usize, target: Option<u32>, bounds: bool) -> usize {
        let min_max = bounds.then(|| {
            let mut min = vec![f64::INFINITY; width];
            let mut max = vec![f64::NEG_INFINITY; width];
            for chunk in values.chunks(width) {
                for (c, &v) in chunk.iter().enumerate() {
                    // The f64 of the stored f32, so the bounds equal the data exactly.
                    min[c] = min[c].min(f64::from(v));
                    max[c] = max[c].max(f64::from(v));
                }
            }
            (min, max)
        });
        let data: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.push(&data, Layout { component_type: FLOAT, kind, count: values.len() / width, target }, min_max)
    }
}

/// A solid's triangles: vertices with normals in the carrying joint's frame (mm) and indices,
/// counter-clockwise seen from outside.
#[derive(Default)]
struct Tessellation {
    positions: Vec<DVec3>,
    normals: Vec<DVec3>,
    triangles: Vec<[u32; 3]>,
}

impl Tessellation {
    fn vertex(&mut self, p: DVec3, n: DVec3) -> u32 {
        self.positions.push(p);
        self.normals.push(n);
        (self.positions.len() - 1) as u32
    }

    fn cylinder(from: DVec3, to: DVec3, radius: f64, facets: usize) -> Self {
        let mut t = Tessellation::default();
        let axis = (to - from).normalize_or_zero();
        if axis == DVec3::ZERO || facets < 3 {
            return t;
        }
        // u × v = axis, so increasing angle turns counter-clockwise seen from `to`.
        let u = axis.any_orthonormal_vector();
        let v = axis.cross(u);
        let around: Vec<DVec3> = (0..facets)
            .map(|k| {
                let angle = 2.0 * PI * k as f64 / facets as f64;
                u * angle.cos() + v * angle.sin()
            })
            .collect();
        let n = facets as u32;
        // The side: a ring at each end with radial normals.
        let side = t.positions.len() as u32;
        for &d in &around {
            t.vertex(from + d * radius, d);
            t.vertex(to + d * radius, d);
        }
        for k in 0..n {
            let (a0, b0) = (side + 2 * k, side + 2 * k + 1);
            let (a1, b1) = (side + 2 * ((k + 1) % n), side + 2 * ((k + 1) % n) + 1);
            t.triangles.push([a0, a1, b0]);
            t.triangles.push([b0, a1, b1]);
        }
        // The caps: fans with the axis as normal.
        for (centre, normal) in [(to, axis), (from, -axis)] {
            let c = t.vertex(centre, normal);
            let ring = t.positions.len() as u32;
            for &d in &around {
                t.vertex(centre + d * radius, normal);
            }
            for k in 0..n {
                let (r0, r1) = (ring + k, ring + (k + 1) % n);
                t.triangles.push(if normal == axis { [c, r0, r1] } else { [c, r1, r0] });
            }
        }
        t
    }

    fn sphere(centre: DVec3, radius: f64, facets: usize, bands: usize) -> Self {
        let mut t = Tessellation::default();
        if facets < 3 || bands < 2 {
            return t;
        }
        // Latitude from the +Z pole (0) to the −Z pole (π); longitude counter-clockwise about +Z.
        let direction = |band: usize, k: usize| {
            let (lat, lon) = (PI * band as f64 / bands as f64, 2.0 * PI * k as f64 / facets as f64);
            DVec3::new(lat.sin() * lon.cos(), lat.sin() * lon.sin(), lat.cos())
        };
        let top = t.vertex(centre + DVec3::Z * radius, DVec3::Z);
        let first_ring = t.positions.len() as u32;
        for band in 1..bands {
            for k in 0..facets {
                let d = direction(band, k);
                t.vertex(centre + d * radius, d);
            }
        }
        let bottom = t.vertex(centre - DVec3::Z * radius, -DVec3::Z);
        let n = facets as u32;
        let at = |band: usize, k: u32| first_ring + (band as u32 - 1) * n + k % n;
        for k in 0..n {
            t.triangles.push([top, at(1, k), at(1, k + 1)]);
            t.triangles.push([bottom, at(bands - 1, k + 1), at(bands - 1, k)]);
        }
        for band in 1..bands - 1 {
            for k in 0..n {
                let (upper0, upper1, lower0, lower1) = (at(band, k), at(band, k + 1), at(band + 1, k), at(band + 1, k + 1));
                t.triangles.push([upper0, lower0, upper1]);
                t.triangles.push([upper1, lower0, lower1]);
            }
        }
        t
    }
}

/// The GLB of `poses` on `rig` (see the module doc); `poses[k]` is frame k.
pub fn to_glb<'p>(
    rig: &Rig,
    poses: impl IntoIterator<Item = Option<&'p Pose>>,
    frame_rate: f64,
    config: &GltfConfig,
) -> Result<Vec<u8>, GltfError> {
    let mut writer = GlbWriter::new(*rig, frame_rate, config, |_| Ok(Vec::new()))?;
    for pose in poses {
        writer.push(pose)?;
    }
    let mut out = Vec::new();
    writer.finish(&mut out)?;
    Ok(out)
}

/// The GLB of a take written frame by frame: [`GlbWriter::push`] takes each frame's pose as it
/// comes and appends its keys to the channels' buffers (the root's translation, then each
/// joint's rotation); [`GlbWriter::finish`] writes the file: the JSON (whose lengths follow from
/// the frame count alone), the rig's bytes, the key times, then each channel's buffer. The bytes
/// are those of [`to_glb`] (which writes through it with buffers in memory).
pub struct GlbWriter<'r, B: PartBuffer> {
    rig: Rig<'r>,
    frame_rate: f64,
    config: GltfConfig,
    /// Channel 0: the root's translations; channel 1 + j: joint j's rotations.
    channels: Vec<B>,
    /// Per joint, the last key written (the next key's sign is chosen nearest it).
    previous: Vec<DQuat>,
    /// Frames pushed.
    frames: usize,
    /// The pose held (the last fitted one), and the frames before the first fitted one.
    held: Option<Pose>,
    leading: usize,
}

impl<'r, B: PartBuffer> GlbWriter<'r, B> {
    /// A writer for `rig` at `frame_rate`; `buffer(channel)` opens the buffer of each channel.
    pub fn new(
        rig: Rig<'r>,
        frame_rate: f64,
        config: &GltfConfig,
        mut buffer: impl FnMut(usize) -> std::io::Result<B>,
    ) -> Result<Self, GltfError> {
        if !(frame_rate.is_finite() && frame_rate > 0.0) {
            return Err(GltfError::FrameRate(frame_rate));
        }
        let n = rig.skeleton.len();
        if n > usize::from(u16::MAX) {
            return Err(GltfError::TooManyJoints(n));
        }
        if let Some(solid) = rig.solids.iter().find(|s| s.joint >= n) {
            return Err(GltfError::UnknownJoint { solid: solid.name.clone(), joint: solid.joint, joints: n });
        }
        let channels = (0..=n).map(&mut buffer).collect::<std::io::Result<Vec<B>>>()?;
        Ok(Self {
            rig,
            frame_rate,
            config: config.clone(),
            channels,
            previous: vec![DQuat::IDENTITY; n],
            frames: 0,
            held: None,
            leading: 0,
        })
    }

    /// The next frame's pose (None: no fit there; the previous pose is held, see the module doc).
    pub fn push(&mut self, pose: Option<&Pose>) -> Result<(), GltfError> {
        let frame = self.frames;
        self.frames += 1;
        let joints = self.rig.skeleton.joints();
        let n = joints.len();
        let Some(pose) = pose else {
            match self.held.take() {
                Some(held) => {
                    self.write_keys(&held)?;
                    self.held = Some(held);
                }
                None => self.leading += 1,
            }
            return Ok(());
        };
        if pose.rotations.len() != n {
            return Err(GltfError::PoseMismatch { frame, expected: n, found: pose.rotations.len() });
        }
        if !pose.root_translation.is_finite() {
            return Err(GltfError::NonFinite { frame, joint: joints[0].name.clone() });
        }
        if let Some(j) = pose.rotations.iter().position(|q| !q.is_finite() || q.length_squared() < 1e-12) {
            return Err(GltfError::NonFinite { frame, joint: joints[j].name.clone() });
        }
        // Frames before the first fitted one hold it.
        for _ in 0..=std::mem::take(&mut self.leading) {
            self.write_keys(pose)?;
        }
        self.held = Some(pose.clone());
        Ok(())
    }

    /// Append one key of every channel, posed `pose`.
    fn write_keys(&mut self, pose: &Pose) -> Result<(), GltfError> {
        let t = gltf_from_world_point(pose.root_translation).to_array().map(|v| v as f32);
        for v in t {
            self.channels[0].write_all(&v.to_le_bytes())?;
        }
        for (j, previous) in self.previous.iter_mut().enumerate() {
            let mut q = gltf_from_world_rotation(pose.rotations[j].normalize());
            if q.dot(*previous) < 0.0 {
                q = -q;
            }
            *previous = q;
            for v in q.to_array().map(|v| v as f32) {
                self.channels[1 + j].write_all(&v.to_le_bytes())?;
            }
        }
        Ok(())
    }

    /// Write the GLB file to `out`.
    pub fn finish(mut self, out: &mut dyn std::io::Write) -> Result<(), GltfError> {
        let (rig, config, frame_rate) = (self.rig, &self.config, self.frame_rate);
        if self.held.is_none() {
            return Err(GltfError::NoFittedFrame);
        }
        let skeleton = rig.skeleton;
        let joints = skeleton.joints();
        let n = skeleton.len();
        let frames = self.frames;
        // Refuse a take too long for GLB before building it: the animation dominates (a time, a
        // translation and a rotation per joint per frame). The container checks the real size.
        let estimate = 4096 + frames as u64 * (4 + 12 + 16 * n as u64) + rig.solids.len() as u64 * 64 * 1024;
        if estimate > u64::from(u32::MAX) {
            return Err(GltfError::TooLarge { frames, bytes: estimate });
        }

        let mut binary = Binary::default();
        let rest = skeleton.rest_positions();

        // Nodes: joint j is node j.
        let mut nodes: Vec<Value> = joints
            .iter()
            .map(|joint| {
                let t = gltf_from_world_point(joint.offset).to_array().map(|v| f64::from(v as f32));
                json!({ "name": joint.name, "translation": t })
            })
            .collect();
        for (j, joint) in joints.iter().enumerate() {
            if let Some(p) = joint.parent {
                let children = nodes[p].as_object_mut().map(|o| o.entry("children").or_insert_with(|| json!([])));
                if let Some(Value::Array(children)) = children {
                    children.push(json!(j));
                }
            }
        }

        // Skin: the neutral pose is the bind pose; its rotations are the identity.
        let mut inverse_bind = Vec::with_capacity(16 * n);
        for p in &rest {
            let t = gltf_from_world_point(*p);
            inverse_bind.extend([1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -t.x, -t.y, -t.z, 1.0].map(|v| v as f32));
        }
        let inverse_bind = binary.floats(&inverse_bind, "MAT4", 16, None, false);
        let skin = json!({ "name": "skeleton", "joints": (0..n).collect::<Vec<_>>(), "inverseBindMatrices": inverse_bind, "skeleton": 0 });

        // Mesh: one primitive per solid, its vertices at the bind pose in glTF's world.
        let mut primitives = Vec::new();
        let mut materials = Vec::new();
        for solid in rig.solids {
            let tessellation = match solid.shape {
                SolidShape::Cylinder { from, to, radius_mm } => Tessellation::cylinder(from, to, radius_mm, config.facets_around),
                SolidShape::Sphere { centre, radius_mm } => {
                    Tessellation::sphere(centre, radius_mm, config.facets_around, config.sphere_bands)
                }
            };
            if tessellation.triangles.is_empty() {
                continue;
            }
            let positions: Vec<f32> = tessellation
                .positions
                .iter()
                .flat_map(|p| gltf_from_world_point(rest[solid.joint] + *p).to_array().map(|v| v as f32))
                .collect();
            let normals: Vec<f32> =
                tessellation.normals.iter().flat_map(|d| gltf_from_world_direction(d.normalize()).to_array().map(|v| v as f32)).collect();
            let count = tessellation.positions.len();
            let joint_indices: Vec<u8> = (0..count).flat_map(|_| [solid.joint as u16, 0, 0, 0]).flat_map(u16::to_le_bytes).collect();
            let weights: Vec<f32> = (0..count).flat_map(|_| [1.0, 0.0, 0.0, 0.0]).collect();
            let position = binary.floats(&positions, "VEC3", 3, Some(ARRAY_BUFFER), true);
            let normal = binary.floats(&normals, "VEC3", 3, Some(ARRAY_BUFFER), false);
            let joint_accessor = binary.push(
                &joint_indices,
                Layout { component_type: UNSIGNED_SHORT, kind: "VEC4", count, target: Some(ARRAY_BUFFER) },
                None,
            );
            let weight = binary.floats(&weights, "VEC4", 4, Some(ARRAY_BUFFER), false);
            let flat = tessellation.triangles.iter().flatten();
            let (indices, component_type) = if count <= usize::from(u16::MAX) {
                (flat.flat_map(|&i| (i as u16).to_le_bytes()).collect::<Vec<u8>>(), UNSIGNED_SHORT)
            } else {
                (flat.flat_map(|&i| i.to_le_bytes()).collect(), UNSIGNED_INT)
            };
            let index_count = 3 * tessellation.triangles.len();
            let indices = binary.push(
                &indices,
                Layout { component_type, kind: "SCALAR", count: index_count, target: Some(ELEMENT_ARRAY_BUFFER) },
                None,
            );
            primitives.push(json!({
                "attributes": { "POSITION": position, "NORMAL": normal, "JOINTS_0": joint_accessor, "WEIGHTS_0": weight },
                "indices": indices,
                "material": materials.len(),
                "mode": 4,
            }));
            materials.push(json!({
                "name": solid.name,
                "pbrMetallicRoughness": { "baseColorFactor": solid.part.colour(), "metallicFactor": 0.0, "roughnessFactor": 0.8 },
            }));
        }

        // Animation: a key per frame (written after the rig's bytes, see `finish`'s end); a frame
        // without a pose holds the previous one.
        let time_bounds = (f64::from(0.0f32), f64::from(((frames - 1) as f64 / frame_rate) as f32));
        let time = binary.reserve(
            4 * frames,
            Layout { component_type: FLOAT, kind: "SCALAR", count: frames, target: None },
            Some((vec![time_bounds.0], vec![time_bounds.1])),
        );
        let translations = binary.reserve(12 * frames, Layout { component_type: FLOAT, kind: "VEC3", count: frames, target: None }, None);
        let mut samplers = vec![json!({ "input": time, "output": translations, "interpolation": "LINEAR" })];
        let mut channels = vec![json!({ "sampler": 0, "target": { "node": 0, "path": "translation" } })];
        for j in 0..n {
            let output = binary.reserve(16 * frames, Layout { component_type: FLOAT, kind: "VEC4", count: frames, target: None }, None);
            channels.push(json!({ "sampler": samplers.len(), "target": { "node": j, "path": "rotation" } }));
            samplers.push(json!({ "input": time, "output": output, "interpolation": "LINEAR" }));
        }

        let body_node = nodes.len();
        nodes.push(json!({ "name": "body", "mesh": 0, "skin": 0 }));
        let roots: Vec<usize> = (0..n).filter(|&j| joints[j].parent.is_none()).chain([body_node]).collect();
        let mut document = json!({
            "asset": { "version": "2.0", "generator": "skelcap" },
            "scene": 0,
            "scenes": [{ "name": "take", "nodes": roots }],
            "nodes": nodes,
            "skins": [skin],
            "animations": [{ "name": "motion", "samplers": samplers, "channels": channels }],
            "buffers": [{ "byteLength": binary.len() }],
            "bufferViews": binary.views,
            "accessors": binary.accessors,
        });
        if primitives.is_empty() {
            // A skin needs a mesh to deform; without solids the rig is the joints alone.
            if let Some(nodes) = document["nodes"].as_array_mut() {
                nodes.pop();
            }
            document["scenes"][0]["nodes"] = json!((0..n).filter(|&j| joints[j].parent.is_none()).collect::<Vec<_>>());
            if let Some(map) = document.as_object_mut() {
                map.remove("skins");
            }
        } else {
            document["meshes"] = json!([{ "name": "body", "primitives": primitives }]);
            document["materials"] = json!(materials);
        }
        let mut json_bytes = document.to_string().into_bytes();
        while !json_bytes.len().is_multiple_of(4) {
            json_bytes.push(b' ');
        }
        let bin_len = binary.len();
        let total = 12 + 8 + json_bytes.len() + 8 + bin_len;
        let too_large = GltfError::TooLarge { frames, bytes: bin_len as u64 };
        let [Some(total_u32), Some(json_u32), Some(bin_u32)] = [total, json_bytes.len(), bin_len].map(|n| u32::try_from(n).ok()) else {
            return Err(too_large);
        };
        let mut head = Vec::with_capacity(28 + json_bytes.len());
        for word in [GLB_MAGIC, 2, total_u32, json_u32, CHUNK_JSON] {
            head.extend(word.to_le_bytes());
        }
        head.extend(&json_bytes);
        for word in [bin_u32, CHUNK_BIN] {
            head.extend(word.to_le_bytes());
        }
        out.write_all(&head)?;
        out.write_all(&binary.bytes)?;
        let mut times = Vec::with_capacity(4 * 1024);
        for k in 0..frames {
            times.extend(((k as f64 / frame_rate) as f32).to_le_bytes());
            if times.len() >= 4 * 1024 {
                out.write_all(&times)?;
                times.clear();
            }
        }
        out.write_all(&times)?;
        for channel in &mut self.channels {
            channel.copy_into(out)?;
        }
        Ok(())
    }
}
#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::kinematics::forward_kinematics;
    use std::path::Path;

    fn demo_subject() -> Subject {
        Subject::parse(Path::new("assets/subjects/demo_subject.json"), include_str!("../../../../assets/subjects/demo_subject.json"))
            .unwrap()
    }

    fn word(bytes: &[u8], at: usize) -> u32 {
        u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap())
    }

    /// The JSON document and the binary chunk of a GLB, checking the container on the way.
    fn read_glb(glb: &[u8]) -> (Value, Vec<u8>) {
        assert_eq!(word(glb, 0), GLB_MAGIC);
        assert_eq!(word(glb, 4), 2);
        assert_eq!(word(glb, 8) as usize, glb.len());
        let json_length = word(glb, 12) as usize;
        assert_eq!(word(glb, 16), CHUNK_JSON);
        assert_eq!(json_length % 4, 0);
        let document: Value = serde_json::from_slice(&glb[20..20 + json_length]).unwrap();
        let at = 20 + json_length;
        let bin_length = word(glb, at) as usize;
        assert_eq!(word(glb, at + 4), CHUNK_BIN);
        assert_eq!(bin_length % 4, 0);
        assert_eq!(at + 8 + bin_length, glb.len());
        (document, glb[at + 8..].to_vec())
    }

    /// An accessor's floats.
    fn floats(document: &Value, bin: &[u8], accessor: usize) -> Vec<f32> {
        let a = &document["accessors"][accessor];
        let view = &document["bufferViews"][a["bufferView"].as_u64().unwrap() as usize];
        let (offset, length) = (view["byteOffset"].as_u64().unwrap() as usize, view["byteLength"].as_u64().unwrap() as usize);
        assert_eq!(offset % 4, 0, "views start on 4 bytes");
        bin[offset..offset + length].chunks(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect()
    }

    #[test]
    fn the_axes_turn_z_up_millimetres_into_y_up_metres_as_a_proper_rotation() {
        assert_eq!(gltf_from_world_point(DVec3::new(1000.0, 2000.0, 3000.0)), DVec3::new(1.0, 3.0, -2.0));
        // Conjugating a rotation is the same as turning the points it moves.
        let q = DQuat::from_scaled_axis(DVec3::new(0.3, -0.7, 1.1));
        let p = DVec3::new(120.0, -45.0, 900.0);
        let turned = gltf_from_world_rotation(q) * gltf_from_world_point(p);
        assert!((turned - gltf_from_world_point(q * p)).length() < 1e-12);
    }

    #[test]
    fn the_solids_are_the_capture_limbs_with_the_trunk_split_along_the_spine_and_the_head() {
        let subject = demo_subject();
        let body = BodyShape::new(&subject, &BodyConfig::default());
        let solids = body_solids(&subject, &body);
        let names: Vec<&str> = solids.iter().map(|s| s.name.as_str()).collect();
        let j = |name: &str| subject.skeleton.joint_index(name).unwrap();
        // The trunk from sacroiliac up to the root and down the spine to vc7: 8 bones.
        assert_eq!(names.iter().filter(|n| n.starts_with("trunk_")).count(), 8, "{names:?}");
        assert!(names.contains(&"trunk_vc7") && names.contains(&"l_forearm") && names.contains(&"head"), "{names:?}");
        let forearm = solids.iter().find(|s| s.name == "l_forearm").unwrap();
        assert_eq!(forearm.joint, j("l_elbow"));
        assert_eq!(forearm.part, BodyPart::Left);
        let limb = body.limbs.iter().find(|l| l.name == "l_forearm").unwrap();
        assert_eq!(
            forearm.shape,
            SolidShape::Cylinder { from: DVec3::ZERO, to: subject.skeleton.joints()[j("l_radiocarpal")].offset, radius_mm: limb.radius_mm }
        );
        // The head sphere's centre, posed on its joint, is the capture's at a posed frame.
        let head = solids.iter().find(|s| s.name == "head").unwrap();
        let SolidShape::Sphere { centre, radius_mm } = head.shape else { panic!("the head is a sphere") };
        let mut pose = Pose::rest(&subject.skeleton);
        pose.rotations[j("vc7")] = DQuat::from_rotation_x(0.4);
        pose.rotations[j("skullbase")] = DQuat::from_rotation_y(-0.3);
        let frames = forward_kinematics(&subject.skeleton, &pose).unwrap();
        let mut posed = crate::capture::body_solids::PosedBody::default();
        body.pose(&frames, &mut posed);
        let (capture_centre, capture_radius) = posed.head.unwrap();
        assert_eq!(radius_mm, capture_radius);
        let markers = &body.head.as_ref().unwrap().0;
        if markers.iter().all(|(m, _)| *m == head.joint) {
            assert!(frames.point(head.joint, centre).distance(capture_centre) < 1e-9);
        }
    }

    #[test]
    fn the_glb_is_aligned_and_its_animation_holds_the_last_pose_through_missing_frames() {
        let subject = demo_subject();
        let skeleton = &subject.skeleton;
        let pose = |k: usize| {
            let mut p = Pose::rest(skeleton);
            p.root_translation += DVec3::new(10.0 * k as f64, -5.0 * k as f64, 2.0);
            p.rotations[0] = DQuat::from_rotation_z(0.1 * k as f64);
            p.rotations[skeleton.joint_index("l_elbow").unwrap()] = DQuat::from_rotation_x(-0.2 * k as f64);
            p
        };
        let poses: Vec<Option<Pose>> = vec![None, Some(pose(1)), Some(pose(2)), None, None, Some(pose(5))];
        let glb = subject_glb(&subject, poses.iter().map(Option::as_ref), 100.0).unwrap();
        let (document, bin) = read_glb(&glb);
        for view in document["bufferViews"].as_array().unwrap() {
            assert_eq!(view["byteOffset"].as_u64().unwrap() % 4, 0);
        }
        assert_eq!(document["nodes"].as_array().unwrap().len(), skeleton.len() + 1);
        let animation = &document["animations"][0];
        let sampler = |channel: usize| &animation["samplers"][animation["channels"][channel]["sampler"].as_u64().unwrap() as usize];
        let times = floats(&document, &bin, sampler(0)["input"].as_u64().unwrap() as usize);
        assert_eq!(times, [0.0, 0.01, 0.02, 0.03, 0.04, 0.05]);
        let translations = floats(&document, &bin, sampler(0)["output"].as_u64().unwrap() as usize);
        // Frame 0 holds the first fitted pose (frame 1's); frames 3 and 4 hold frame 2's.
        let expected: Vec<f32> =
            [1, 1, 2, 2, 2, 5].iter().flat_map(|&k| gltf_from_world_point(pose(k).root_translation).to_array().map(|v| v as f32)).collect();
        assert_eq!(translations, expected);
        // Every joint node, in node order, is posed through its rotation channel.
        for (channel, node) in animation["channels"].as_array().unwrap().iter().skip(1).zip(0..) {
            assert_eq!(channel["target"]["node"], node);
        }
        // Rebuild the root's world rotation at frame 5 from its channel.
        let rotations = floats(&document, &bin, sampler(1)["output"].as_u64().unwrap() as usize);
        let q = DQuat::from_xyzw(rotations[20].into(), rotations[21].into(), rotations[22].into(), rotations[23].into());
        assert!(q.angle_between(gltf_from_world_rotation(pose(5).rotations[0])) < 1e-6);
        // Every vertex is bound to one joint with weight 1, and POSITION has bounds.
        let primitive = &document["meshes"][0]["primitives"][0];
        let weights = floats(&document, &bin, primitive["attributes"]["WEIGHTS_0"].as_u64().unwrap() as usize);
        assert!(weights.chunks(4).all(|w| w == [1.0, 0.0, 0.0, 0.0]));
        let position = &document["accessors"][primitive["attributes"]["POSITION"].as_u64().unwrap() as usize];
        assert_eq!(position["min"].as_array().unwrap().len(), 3);
        // The same input gives the same bytes.
        assert_eq!(glb, subject_glb(&subject, poses.iter().map(Option::as_ref), 100.0).unwrap());
    }

    #[test]
    fn bad_input_is_refused_with_a_message() {
        let subject = demo_subject();
        let rest = Pose::rest(&subject.skeleton);
        let e = subject_glb(&subject, [Some(&rest)], 0.0).unwrap_err();
        assert_eq!(e.to_string(), "glTF: frame rate 0 is not a positive number of Hz");
        let e = subject_glb(&subject, [None, None], 120.0).unwrap_err();
        assert_eq!(e.to_string(), "glTF: no frame has a fitted pose, so there is no animation to write");
        let bad = Pose { root_translation: DVec3::ZERO, rotations: vec![DQuat::IDENTITY] };
        let e = subject_glb(&subject, [Some(&rest), Some(&bad)], 120.0).unwrap_err();
        assert_eq!(e.to_string(), "glTF: frame 1: the pose has 1 joint rotations, the skeleton has 34 joints");
        let mut nan = rest.clone();
        nan.rotations[3] = DQuat::from_xyzw(f64::NAN, 0.0, 0.0, 1.0);
        let e = subject_glb(&subject, [Some(&nan)], 120.0).unwrap_err();
        assert!(e.to_string().starts_with("glTF: frame 0: joint `"), "{e}");
    }
}
