//! Where scans come from (corpora, CARMEN logs, simulated worlds) and trajectories go.

pub mod carmen;
pub mod faults;
pub mod input;
pub mod trajectory;
