//! The reconstruction engine: everything from take files to labeled trajectories, with no GUI
//! dependency (a test greps these sources to keep it so).
//!
//! Modules follow the method's order (Herda et al. 2000, Figure 1(b)):
//! take I/O ([`take`], [`calibration_file`], [`centroids`], [`labels`]) → [`camera`] models →
//! [`triangulation`] (§3.1.1 stereo matching) → [`tracking`] (§3.1.1 2-D/3-D tracking) →
//! outputs ([`trajectories`], [`output_dir`]).

pub mod asf;
pub mod assignment;
pub mod bvh;
pub mod body_solids;
pub mod c3d;
pub mod capture;
pub mod calibration;
pub mod calibration_file;
pub mod camera;
pub mod centroids;
pub mod evaluate;
pub mod fitting;
pub mod kinematics;
pub mod gym_tracking;
pub mod initial_pose;
pub mod hinge_pair;
pub mod joint_localisation;
pub mod joints_csv;
pub mod labels;
pub mod marker_pairs;
pub mod output_dir;
pub mod report;
pub mod simulate;
pub mod rigid_offsets;
pub mod segment_geometry;
pub mod skeleton;
pub mod subject;
pub mod take;
pub mod tracking;
pub mod trajectories;
pub mod triangulation;
