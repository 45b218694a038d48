//! skelcap: skeleton-based optical motion capture after Herda, Fua, Plänkers, Boulic and Thalmann,
//! "Skeleton-Based Motion Capture for Robust Reconstruction of Human Motion" (2000).
//!
//! The application package: [`commands`] are the batch commands of the take-format contract and
//! [`gui`] is the desktop application, both thin layers over the reconstruction engine
//! (`skelcap_engine`, which knows nothing of any GUI) and the test bench (`skelcap_sim`).

pub mod commands;
pub mod gui;
