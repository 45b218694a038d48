//! skelcap: skeleton-based optical motion capture after Herda, Fua, Plänkers, Boulic and Thalmann,
//! "Skeleton-Based Motion Capture for Robust Reconstruction of Human Motion" (2000).
//!
//! [`engine`] is the reconstruction core and knows nothing of any GUI; [`commands`] are the batch
//! commands of the take-format contract built on it; [`gui`] is the desktop application.

pub mod commands;
pub mod engine;
pub mod gui;
