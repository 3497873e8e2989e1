//! SLAM throughput (`bindsim bench slam`): scans per second on one thread, local SLAM alone and
//! with loop closure.

use crate::io::input::Input;
use crate::slam::{Slam, SlamOptions};
use serde::Serialize;
use std::collections::BTreeMap;
use std::time::Instant;

/// One configuration's throughput.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SlamRate {
    /// Scans per second.
    pub scans_per_s: f64,
    /// Milliseconds per scan.
    pub ms_per_scan: f64,
    /// Loop closures found.
    pub loop_closures: usize,
}

/// What `bindsim bench slam` reports.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SlamBench {
    /// `"slam"`.
    pub bench: &'static str,
    /// The input.
    pub world: String,
    /// Scans of the drive.
    pub scans: usize,
    /// Mean returns per scan (beams with a return in range).
    pub returns_per_scan: f64,
    /// Beams per scan of the LiDAR.
    pub beams_per_scan: usize,
    /// Threads the SLAM ran on.
    pub threads: usize,
    /// `local` and `with_loop_closure`.
    pub slam: BTreeMap<&'static str, SlamRate>,
}

/// Runs the default SLAM over `input` twice, without and with loop closure, timing each;
/// `label` names the input and `beams_per_scan` the LiDAR's beams.
pub fn slam(input: &Input, label: &str, beams_per_scan: usize) -> SlamBench {
    let scans = input.scans.len();
    let returns = input.scans.iter().map(|s| s.points.len()).sum::<usize>() as f64;
    let mut rates = BTreeMap::new();
    for (name, loop_closure) in [("local", false), ("with_loop_closure", true)] {
        let start = Instant::now();
        let mut slam = Slam::new(SlamOptions {
            loop_closure,
            ..SlamOptions::default()
        });
        for s in &input.scans {
            slam.add_scan(s);
        }
        let result = slam.finish();
        let secs = start.elapsed().as_secs_f64();
        let rate = SlamRate {
            scans_per_s: (scans as f64 / secs).round(),
            ms_per_scan: (secs * 1e3 / scans as f64 * 1000.0).round() / 1000.0,
            loop_closures: result.loop_closures,
        };
        rates.insert(name, rate);
    }
    SlamBench {
        bench: "slam",
        world: label.to_string(),
        scans,
        returns_per_scan: (returns / scans.max(1) as f64).round(),
        beams_per_scan,
        threads: 1,
        slam: rates,
    }
}
