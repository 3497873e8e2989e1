//! SLAM throughput (`bindsim bench slam`): scans per second, local SLAM alone and with loop
//! closure, over the whole run and over each half of it, so a SLAM that slows as its map
//! grows shows.

use crate::io::input::Input;
use crate::scan::Scan;
use crate::slam::SlamOptions;
use serde::Serialize;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// One configuration's throughput.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SlamRate {
    /// Scans per second, the final optimisation and map included.
    pub scans_per_s: f64,
    /// Milliseconds per scan.
    pub ms_per_scan: f64,
    /// Scans per second over the first and over the second half of the scans, each scan
    /// timed alone (the final optimisation and map left out).
    pub halves_scans_per_s: [f64; 2],
    /// The second half's rate over the first's: under 1 the SLAM slows as its map grows.
    pub second_half_ratio: f64,
    /// Loop closures found.
    pub loop_closures: usize,
}

/// What `bindsim bench slam` reports.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SlamBench {
    /// `"slam"`.
    pub bench: &'static str,
    /// The input.
    pub input: String,
    /// Passes over the input's scans (forwards, backwards, forwards, …).
    pub passes: usize,
    /// Scans of all passes.
    pub scans: usize,
    /// Mean returns per scan.
    pub returns_per_scan: f64,
    /// Threads the loop-closure search may run on (the machine's cores).
    pub threads: usize,
    /// `local` and `with_loop_closure`.
    pub slam: BTreeMap<&'static str, SlamRate>,
}

/// The scans of `input` driven `passes` times, every other pass backwards: the robot turns
/// round at each end and retraces its path, so the drive stays continuous (the odometry
/// readings of a backward pass are the forward pass's in reverse) while the map keeps the
/// size of one pass. Times go on increasing by the same steps, mirrored.
pub fn replayed(scans: &[Scan], passes: usize) -> Vec<Scan> {
    let (Some(first), Some(last)) = (scans.first(), scans.last()) else {
        return Vec::new();
    };
    let span_ns = last.t_ns - first.t_ns;
    // The turn at each end takes one step of the log's mean interval.
    let step_ns = span_ns / (scans.len() as i64 - 1).max(1);
    let mut out = Vec::with_capacity(scans.len() * passes);
    for pass in 0..passes as i64 {
        let start_ns = first.t_ns + pass * (span_ns + step_ns);
        if pass % 2 == 0 {
            out.extend(scans.iter().map(|s| Scan {
                t_ns: start_ns + (s.t_ns - first.t_ns),
                ..s.clone()
            }));
        } else {
            out.extend(scans.iter().rev().map(|s| Scan {
                t_ns: start_ns + (last.t_ns - s.t_ns),
                ..s.clone()
            }));
        }
    }
    out
}

/// Runs `options`' SLAM over `input`'s scans driven `passes` times ([`replayed`]), twice:
/// without and with loop closure, timing each scan; `label` names the input.
pub fn slam(input: &Input, options: &SlamOptions, label: &str, passes: usize) -> SlamBench {
    let scans = replayed(&input.scans, passes.max(1));
    let (ordered, _, _) = crate::eval::run::delivery_order(&scans);
    let returns = ordered.iter().map(|s| s.points.len()).sum::<usize>() as f64;
    let n = ordered.len();
    let mut rates = BTreeMap::new();
    for (name, loop_closure) in [("local", false), ("with_loop_closure", true)] {
        let start = Instant::now();
        let mut slam = crate::eval::run::slam_for(
            input,
            SlamOptions {
                loop_closure,
                ..options.clone()
            },
        );
        let mut halves = [Duration::ZERO; 2];
        for (i, s) in ordered.iter().enumerate() {
            let scan_start = Instant::now();
            slam.add_scan(s);
            halves[usize::from(2 * i >= n)] += scan_start.elapsed();
        }
        let result = slam.finish();
        let secs = start.elapsed().as_secs_f64();
        let rate = |scans: usize, secs: f64| (scans as f64 / secs.max(1e-9)).round();
        let half_rates = [
            rate(n / 2, halves[0].as_secs_f64()),
            rate(n - n / 2, halves[1].as_secs_f64()),
        ];
        rates.insert(
            name,
            SlamRate {
                scans_per_s: rate(n, secs),
                ms_per_scan: (secs * 1e3 / n.max(1) as f64 * 1000.0).round() / 1000.0,
                halves_scans_per_s: half_rates,
                second_half_ratio: (half_rates[1] / half_rates[0].max(1.0) * 1000.0).round()
                    / 1000.0,
                loop_closures: result.loop_closures,
            },
        );
    }
    SlamBench {
        bench: "slam",
        input: label.to_string(),
        passes: passes.max(1),
        scans: n,
        returns_per_scan: (returns / n.max(1) as f64).round(),
        threads: std::thread::available_parallelism().map_or(1, |t| t.get()),
        slam: rates,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec2;
    use sim::Pose2;

    #[test]
    fn a_replayed_drive_turns_round_and_keeps_its_time_going() {
        let scans: Vec<Scan> = (0..4)
            .map(|i| Scan {
                t_ns: 1_000 + 10 * i,
                points: vec![DVec2::new(i as f64, 0.0)],
                odometry: Some(Pose2::new(i as f64, 0.0, 0.0)),
            })
            .collect();
        let twice = replayed(&scans, 3);
        assert_eq!(twice.len(), 12);
        let times: Vec<i64> = twice.iter().map(|s| s.t_ns).collect();
        assert_eq!(
            times,
            [
                1000, 1010, 1020, 1030, 1040, 1050, 1060, 1070, 1080, 1090, 1100, 1110
            ]
        );
        let xs: Vec<f64> = twice
            .iter()
            .map(|s| s.odometry.expect("odometry").x_m)
            .collect();
        assert_eq!(xs, [0., 1., 2., 3., 3., 2., 1., 0., 0., 1., 2., 3.]);
        assert_eq!(twice[5].points, scans[2].points);
        assert!(replayed(&[], 2).is_empty());
        assert_eq!(replayed(&scans, 1), scans);
    }
}
