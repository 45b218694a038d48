//! The test bench of skelcap: the simulator, which films real labelled motion (a C3D) or a subject
//! skeleton driven by a routine with a virtual camera rig and writes a take with its ground truth,
//! and the evaluator, which scores an output folder against that truth. Production code never
//! depends on this crate.

#![forbid(unsafe_code)]

pub mod asf;
pub mod evaluate;
pub mod simulate;
