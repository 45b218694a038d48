//! Outputs a reconstruction is written as (take-format.md "Outputs"): the skeleton's motion as BVH,
//! and as a skinned glTF rig with the body solids (`motion.glb`), the joints' positions as
//! `joints.csv`, and `report.json` with the per-frame statistics and the decisions taken.

pub mod bvh;
pub mod gltf;
pub mod joints_csv;
pub mod report;
