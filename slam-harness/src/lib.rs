//! `slam_harness`: the closed loop — bindsim's scan-matching SLAM and the measures it is
//! judged by.
//!
//! - [`slam`]: the SLAM ([`slam::Slam`], every setting in [`slam::SlamOptions`]): local
//!   matching on probability-grid submaps ([`slam::probability_grid`]) by least-squares
//!   refinement ([`slam::refinement`]) and correlative search ([`slam::search`]), loop
//!   closure and the pose graph ([`slam::pose_graph`]); for sparse scans without odometry,
//!   returns on moving objects ([`slam::moving_objects`]) and the prediction from the scans
//!   before ([`slam::scan_to_scan`]).
//! - [`scan`]: what the SLAM consumes — scans from raw LiDAR and from any heatmap
//!   (per-column peaks), and the filters that thin and join their returns.
//! - [`io`]: where scans come from and trajectories go — corpus sequences and CARMEN logs
//!   ([`io::input`], [`io::carmen`]), TUM files ([`io::trajectory`]).
//! - [`eval`]: how a run is judged — APE/RPE with evo's conventions ([`eval::ape`]),
//!   occupancy maps and their IoU ([`eval::occupancy`]), heatmap metrics (PSNR,
//!   correlation-peak distance, Lucas–Kanade, FVMD: [`eval::metrics`]), one run end to end
//!   ([`eval::run`]), scenario files and JUnit reports ([`eval::scenario`]).

pub mod eval;
pub mod io;
pub mod scan;
pub mod slam;
