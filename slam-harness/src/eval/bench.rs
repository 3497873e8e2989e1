//! SLAM throughput (`bindsim bench slam`): scans per second, local SLAM alone and with loop
//! closure, over the whole run and over each half of it, so a SLAM that slows as its map
//! grows shows.

use crate::eval::run::{reported_ape, to_base};
use crate::io::input::Input;
use crate::io::trajectory::{Stamped, Trajectory};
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
    /// APE RMSE over every pass against the ground truth driven the same way (se2-aligned,
    /// as `bindsim slam` reports it), metres; `null` without a reference.
    pub ape_rmse_m: Option<f64>,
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
    Replay::new(first.t_ns, last.t_ns, scans.len()).drive(
        scans,
        passes,
        |s| s.t_ns,
        |s, t_ns| Scan { t_ns, ..s.clone() },
    )
}

/// `trajectory` (poses at the scan times of a drive from `first_ns` to `last_ns` over
/// `scans` scans) driven as [`replayed`] drives the scans.
pub fn replayed_trajectory(
    trajectory: &Trajectory,
    first_ns: i64,
    last_ns: i64,
    scans: usize,
    passes: usize,
) -> Trajectory {
    let poses = Replay::new(first_ns, last_ns, scans).drive(
        &trajectory.poses,
        passes,
        |p| p.t_ns,
        |p, t_ns| Stamped { t_ns, ..*p },
    );
    Trajectory { poses }
}

/// The clock of a replayed drive: pass `k` starts one mean scan interval (the turn) after
/// pass `k − 1` ends, and a backward pass runs its times mirrored.
struct Replay {
    first_ns: i64,
    last_ns: i64,
    step_ns: i64,
}

impl Replay {
    fn new(first_ns: i64, last_ns: i64, scans: usize) -> Self {
        Replay {
            first_ns,
            last_ns,
            step_ns: (last_ns - first_ns) / (scans as i64 - 1).max(1),
        }
    }

    /// `items` (each at time `t_ns(item)`) driven `passes` times, every other pass
    /// backwards, each re-stamped by `at(item, its time in that pass)`.
    fn drive<T>(
        &self,
        items: &[T],
        passes: usize,
        t_ns: impl Fn(&T) -> i64,
        at: impl Fn(&T, i64) -> T,
    ) -> Vec<T> {
        let mut out = Vec::with_capacity(items.len() * passes);
        for pass in 0..passes as i64 {
            let stamp = |item: &T| at(item, self.time_ns(pass, t_ns(item)));
            if pass % 2 == 0 {
                out.extend(items.iter().map(stamp));
            } else {
                out.extend(items.iter().rev().map(stamp));
            }
        }
        out
    }

    /// The time in pass `pass` of what the drive met at `t_ns`.
    fn time_ns(&self, pass: i64, t_ns: i64) -> i64 {
        let start_ns = self.first_ns + pass * (self.last_ns - self.first_ns + self.step_ns);
        if pass % 2 == 0 {
            start_ns + (t_ns - self.first_ns)
        } else {
            start_ns + (self.last_ns - t_ns)
        }
    }
}

/// Runs `options`' SLAM over `input`'s scans driven `passes` times ([`replayed`]), twice:
/// without and with loop closure, timing each scan; `label` names the input.
pub fn slam(input: &Input, options: &SlamOptions, label: &str, passes: usize) -> SlamBench {
    let scans = replayed(&input.scans, passes.max(1));
    let ground_truth = match (&input.ground_truth, input.scans.first(), input.scans.last()) {
        (Some(g), Some(first), Some(last)) => Some(replayed_trajectory(
            g,
            first.t_ns,
            last.t_ns,
            input.scans.len(),
            passes.max(1),
        )),
        _ => None,
    }
    .map(|g| to_base(&g, input.robot_from_sensor));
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
                ape_rmse_m: ground_truth.as_ref().map(|g| {
                    let estimate = to_base(&result.trajectory, input.robot_from_sensor);
                    reported_ape(&estimate, g).stats.rmse
                }),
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
        // The ground truth goes with its scans: pose for pose at the same times.
        let truth = Trajectory {
            poses: scans
                .iter()
                .map(|s| Stamped {
                    t_ns: s.t_ns,
                    pose: Pose2::new(s.points[0].x, 1.0, 0.0),
                })
                .collect(),
        };
        let replayed_truth = replayed_trajectory(&truth, 1_000, 1_030, 4, 3);
        assert_eq!(replayed_truth.len(), 12);
        for (scan, pose) in twice.iter().zip(&replayed_truth.poses) {
            assert_eq!(pose.t_ns, scan.t_ns);
            assert_eq!(pose.pose.x_m, scan.points[0].x);
        }
    }
}
