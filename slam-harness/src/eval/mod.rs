//! How a run is judged: trajectory error, map quality, heatmap metrics, scenarios.

pub mod ape;
pub mod bench;
pub mod metrics;
pub mod occupancy;
pub mod regress;
pub mod run;
pub mod scenario;
pub mod stress;
