//! The skelcap reconstruction engine: from a take's files to labelled marker trajectories and a
//! fitted skeleton, after Herda, Fua, Plänkers, Boulic and Thalmann, *Skeleton-Based Motion Capture
//! for Robust Reconstruction of Human Motion* (EPFL, 2000). It has no GUI dependency: the crate
//! does not depend on egui, eframe, wgpu or rfd, so the compiler keeps the boundary.
//!
//! One folder per stage of the method, in the order of the paper's Figure 1(b); a stage uses only
//! the stages above it (`tests/architecture.rs` checks the order and that there are no cycles):
//!
//! | layer | stage | paper |
//! |---|---|---|
//! | [`geometry`] | camera models, segment geometry | §3 |
//! | [`io`] | take folders, centroids, labels, trajectories, C3D, staged outputs | §3, take-format.md |
//! | [`stereo`] | trinocular / binocular triangulation | §3.1.1 |
//! | [`tracking`] | 2-D/3-D tracking with the 4-frame window, the skeleton-free baseline | §3.1.1 |
//! | [`skeleton`] | the H-Anim template, marker sets, kinematics, per-frame fitting | §3.1.3–3.1.4, §4.3.3 |
//! | [`calibration`] | gym tracking, joint localisation, scaling, marker model, the subject file | §3.1.2–3.1.4, §4.3.5 |
//! | [`capture`] | skeleton-based capture: visibility, occlusion, the marker inventory | §3.2 |
//! | [`edit`] | the animator's edits on a frame range: unlabel, relabel, swap, delete, gap fill | issue 24 |
//! | [`export`] | BVH, glTF, joints.csv, report.json | take-format.md |

#![forbid(unsafe_code)]

pub mod calibration;
pub mod capture;
pub mod edit;
pub mod export;
pub mod geometry;
pub mod io;
pub mod skeleton;
pub mod stereo;
pub mod tracking;
