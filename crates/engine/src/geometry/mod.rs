//! Geometry the stages share: the capture cameras' models (OpenCV pinhole with distortion, or the
//! paper's raw 3×4 projection, §3) and the closest points of segments behind the body solids.

pub mod camera;
pub mod segment_geometry;
