//! `slam_harness`: the closed loop — bindsim's scan-matching SLAM and the measures it is
//! judged by.
//!
//! - [`scan`], [`carmen`], [`input`]: scans from raw LiDAR, from any heatmap (per-column
//!   peaks), from CARMEN logs; ground truth and odometry beside them.
//! - [`grid`], [`matcher`], [`correlative`], [`pose_graph`], [`slam`]: local SLAM on
//!   probability-grid submaps, branch-and-bound loop closure, sparse pose-graph optimisation;
//!   [`moving`], [`scan_to_scan`]: for sparse scans without odometry, returns on moving
//!   objects and the prediction from the scans before.
//! - [`ape`], [`occupancy`]: APE/RPE with evo's conventions, occupancy maps and their IoU.
//! - [`metrics`]: PSNR, correlation-peak distance, Lucas–Kanade, FVMD, rank correlations.
//! - [`trajectory`]: TUM files.
//! - [`run`]: one run end to end; [`scenario`]: scenario files and JUnit reports.

pub mod ape;
pub mod carmen;
pub mod correlative;
pub mod grid;
pub mod input;
pub mod matcher;
pub mod metrics;
pub mod moving;
pub mod occupancy;
pub mod pose_graph;
pub mod run;
pub mod scan;
pub mod scan_to_scan;
pub mod scenario;
pub mod slam;
pub mod trajectory;
