//! CARMEN log import (the Radish datasets: MIT CSAIL, Intel, ACES…).
//!
//! Lines read (CARMEN `logger` formats):
//! - `FLASER n r₁…rₙ x y θ odom_x odom_y odom_θ ipc_timestamp hostname logger_timestamp`
//! - `ROBOTLASER1 type start_angle fov resolution max_range accuracy remission_mode n r₁…rₙ
//!   m e₁…eₘ laser_x laser_y laser_θ robot_x robot_y robot_θ tv rv fwd side turn ipc_timestamp
//!   hostname logger_timestamp`
//! - `ODOM x y θ tv rv accel ipc_timestamp hostname logger_timestamp`
//! - `PARAM name value …` — `laser_front_laser_resolution`, `laser_front_laser_fov`,
//!   `robot_front_laser_max` are used when present (a field of view of 2π or less is
//!   radians, as some logs write it; otherwise degrees, CARMEN's unit).
//!
//! Other message types are skipped. A FLASER scan spans 180° from −90°; its resolution is
//! 180/(n−1)° for odd beam counts (181, 361) and 180/n° for even ones (180, 360), unless a
//! PARAM says otherwise. Times are the log's `ipc_timestamp`s, so trajectories line up with
//! references made from the same log; where a stamp does not increase (a step backwards, a
//! run of equal coarse `%g` stamps), that scan alone is re-timed between its neighbours and a
//! note names it. Returns at
//! or beyond the maximum range (81.91 m in SICK logs) are no-returns.

use crate::io::trajectory::{Stamped, Trajectory, parse_seconds_ns};
use crate::scan::Scan;
use glam::DVec2;
use sim::Pose2;
use std::path::Path;

/// Longest usable range when no PARAM gives one, metres.
pub const DEFAULT_MAX_RANGE_M: f64 = 40.0;

/// A CARMEN log that cannot be read, with where and why.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{file}:{line}: {message}")]
pub struct CarmenError {
    /// The file.
    pub file: String,
    /// 1-based line (0: the file as a whole).
    pub line: usize,
    /// What is wrong.
    pub message: String,
}

/// What a log holds.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CarmenLog {
    /// Laser scans, in log order, with the odometry recorded beside each.
    pub scans: Vec<Scan>,
    /// The pose field of each scan line (corrected poses in `*-corrected` logs).
    pub scan_poses: Trajectory,
    /// ODOM lines (or the scans' odometry fields when there are none).
    pub odometry: Trajectory,
    /// Notes for the user (re-timed scans, skipped lines).
    pub notes: Vec<String>,
}

struct Fields<'a> {
    items: Vec<&'a str>,
    at: usize,
    line: usize,
    file: &'a str,
}

impl<'a> Fields<'a> {
    fn err(&self, message: String) -> CarmenError {
        CarmenError {
            file: self.file.to_string(),
            line: self.line,
            message,
        }
    }

    /// The next field, named `what` in the error if the line ends before it.
    fn next(&mut self, what: &str) -> Result<&'a str, CarmenError> {
        let raw = *self
            .items
            .get(self.at)
            .ok_or_else(|| self.err(format!("{} ends before its {what}", self.items[0])))?;
        self.at += 1;
        Ok(raw)
    }

    fn f64(&mut self, what: &str) -> Result<f64, CarmenError> {
        let raw = self.next(what)?;
        raw.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| {
                self.err(format!(
                    "{} {what} \"{raw}\" is not a finite number",
                    self.items[0]
                ))
            })
    }

    /// A time field in seconds, as nanoseconds (exact to the nanosecond).
    fn time_ns(&mut self, what: &str) -> Result<i64, CarmenError> {
        let raw = self.next(what)?;
        parse_seconds_ns(raw).ok_or_else(|| {
            self.err(format!(
                "{} {what} \"{raw}\" is not a finite time in seconds",
                self.items[0]
            ))
        })
    }

    fn count(&mut self, what: &str) -> Result<usize, CarmenError> {
        let v = self.f64(what)?;
        if v < 0.0 || v.fract() != 0.0 {
            return Err(self.err(format!("{} {what} {v} is not a beam count", self.items[0])));
        }
        if v > MAX_BEAMS as f64 {
            return Err(self.err(format!(
                "{} {what} {v} is more than {MAX_BEAMS}, the most beams a scan may have",
                self.items[0]
            )));
        }
        Ok(v as usize)
    }

    fn skip(&mut self, n: usize) {
        self.at += n;
    }
}

/// The most beams a scan line may have: 100,000, a hundred times a Hokuyo UTM-30LX's 1,081.
/// The count is checked before the ranges are read.
pub const MAX_BEAMS: usize = 100_000;

/// Reads a log (`.gz` is decompressed).
pub fn read_carmen(path: &Path) -> Result<CarmenLog, CarmenError> {
    let file = path.display().to_string();
    let fail = |message: String| CarmenError {
        file: file.clone(),
        line: 0,
        message,
    };
    let mut bytes = sim::files::read_bytes(path).map_err(|e| fail(format!("cannot read: {e}")))?;
    if path.extension().is_some_and(|e| e == "gz") {
        let gz = flate2::read::GzDecoder::new(&bytes[..]);
        bytes = sim::files::read_to_end_within(gz, sim::files::max_file_bytes())
            .map_err(|e| fail(format!("not a readable gzip file: {e}")))?;
    }
    let text = String::from_utf8(bytes).map_err(|_| fail("not a text file".into()))?;
    parse_carmen(&text, &file)
}

/// Parses log text; `file` names it in errors.
pub fn parse_carmen(text: &str, file: &str) -> Result<CarmenLog, CarmenError> {
    let mut log = CarmenLog::default();
    let mut params = LaserParams {
        resolution_deg: None,
        fov_deg: None,
        max_range_m: DEFAULT_MAX_RANGE_M,
    };
    let mut scan_odometry: Vec<Stamped> = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let items: Vec<&str> = line.split_whitespace().collect();
        let mut f = Fields {
            items,
            at: 1,
            line: i + 1,
            file,
        };
        let laser = match f.items[0] {
            "PARAM" => {
                params.set(f.items.get(1).copied(), f.items.get(2).copied());
                None
            }
            "FLASER" => Some(flaser(&mut f, &params)?),
            "ROBOTLASER1" => Some(robotlaser1(&mut f)?),
            "ODOM" => {
                let pose = Pose2::new(f.f64("x")?, f.f64("y")?, f.f64("theta")?);
                f.skip(3);
                let t_ns = f.time_ns("ipc_timestamp")?;
                log.odometry.poses.push(Stamped { t_ns, pose });
                None
            }
            _ => None,
        };
        if let Some(laser) = laser {
            push_scan(&mut log, &mut scan_odometry, &laser);
        }
    }
    if log.scans.is_empty() {
        return Err(CarmenError {
            file: file.to_string(),
            line: 0,
            message: "no FLASER or ROBOTLASER1 scans".into(),
        });
    }
    let ordered = log.scans.windows(2).all(|w| w[1].t_ns > w[0].t_ns);
    if !ordered {
        retime(&mut log, &mut scan_odometry, file);
    }
    if log.odometry.poses.is_empty()
        || !log
            .odometry
            .poses
            .windows(2)
            .all(|w| w[1].t_ns >= w[0].t_ns)
    {
        log.odometry.poses = scan_odometry;
    }
    Ok(log)
}

/// The `PARAM` lines that describe the front laser of `FLASER` lines.
struct LaserParams {
    /// `laser_front_laser_resolution`, degrees per beam.
    resolution_deg: Option<f64>,
    /// `laser_front_laser_fov`, degrees (a value of 2π or less is read as radians).
    fov_deg: Option<f64>,
    /// `robot_front_laser_max`, metres.
    max_range_m: f64,
}

impl LaserParams {
    /// Applies one `PARAM name value` line; other names and non-positive values are ignored.
    fn set(&mut self, name: Option<&str>, value: Option<&str>) {
        let value = value.and_then(|v| v.parse::<f64>().ok());
        match (name, value) {
            (Some("laser_front_laser_resolution"), Some(v)) if v > 0.0 => {
                self.resolution_deg = Some(v)
            }
            // CARMEN's unit is degrees (180, 100), but some logs carry radians (the corrected
            // CSAIL log's 3.14159): no scanning laser spans 2π degrees or less.
            (Some("laser_front_laser_fov"), Some(v)) if v > 0.0 => {
                self.fov_deg = Some(if v <= std::f64::consts::TAU {
                    v.to_degrees()
                } else {
                    v
                })
            }
            (Some("robot_front_laser_max"), Some(v)) if v > 0.0 => self.max_range_m = v,
            _ => {}
        }
    }
}

/// One laser line: its time, beams, the log's pose estimate and the odometry pose.
struct LaserLine {
    t_ns: i64,
    start_rad: f64,
    step_rad: f64,
    ranges: Vec<f64>,
    max_range_m: f64,
    pose: Pose2,
    odometry: Pose2,
}

/// A `FLASER` line (fields in the module doc). The beam spacing is the `PARAM` resolution,
/// else inferred from the count over the field of view (180° unless a `PARAM` says
/// otherwise), centred on the heading.
fn flaser(f: &mut Fields<'_>, params: &LaserParams) -> Result<LaserLine, CarmenError> {
    let n = f.count("beam count")?;
    if n == 0 {
        return Err(f.err("FLASER with no beams".into()));
    }
    let mut ranges = Vec::with_capacity(n);
    for k in 0..n {
        ranges.push(f.f64(&format!("range {}", k + 1))?);
    }
    let pose = Pose2::new(f.f64("x")?, f.f64("y")?, f.f64("theta")?);
    let odometry = Pose2::new(f.f64("odom_x")?, f.f64("odom_y")?, f.f64("odom_theta")?);
    let t_ns = f.time_ns("ipc_timestamp")?;
    let fov = params.fov_deg.unwrap_or(180.0).to_radians();
    let step_rad = match params.resolution_deg {
        Some(r) => r.to_radians(),
        None if n % 2 == 1 => fov / (n - 1).max(1) as f64,
        None => fov / n as f64,
    };
    Ok(LaserLine {
        t_ns,
        start_rad: -0.5 * fov,
        step_rad,
        ranges,
        max_range_m: params.max_range_m,
        pose,
        odometry,
    })
}

/// A `ROBOTLASER1` line (fields in the module doc). The laser pose is the log's estimate; its
/// odometry is the robot pose field.
fn robotlaser1(f: &mut Fields<'_>) -> Result<LaserLine, CarmenError> {
    f.skip(1);
    let start_rad = f.f64("start_angle")?;
    let _fov = f.f64("field_of_view")?;
    let step_rad = f.f64("angular_resolution")?;
    let max_range_m = f.f64("maximum_range")?;
    f.skip(2);
    let n = f.count("num_readings")?;
    let mut ranges = Vec::with_capacity(n);
    for k in 0..n {
        ranges.push(f.f64(&format!("range {}", k + 1))?);
    }
    let m = f.count("num_remissions")?;
    f.skip(m);
    let pose = Pose2::new(
        f.f64("laser_pose_x")?,
        f.f64("laser_pose_y")?,
        f.f64("laser_pose_theta")?,
    );
    let odometry = Pose2::new(
        f.f64("robot_pose_x")?,
        f.f64("robot_pose_y")?,
        f.f64("robot_pose_theta")?,
    );
    f.skip(5);
    let t_ns = f.time_ns("ipc_timestamp")?;
    Ok(LaserLine {
        t_ns,
        start_rad,
        step_rad,
        ranges,
        max_range_m,
        pose,
        odometry,
    })
}

/// Scan times that do not increase (a stamp stepping backwards, runs of equal coarse `%g`
/// stamps): keeps the most stamps it can — the longest strictly increasing run of them, in
/// order — and re-times only the others, evenly between the kept stamps around them (after the
/// last one, at the median scan interval). The scan's pose and odometry move with it.
fn retime(log: &mut CarmenLog, scan_odometry: &mut [Stamped], file: &str) {
    let times: Vec<i64> = log.scans.iter().map(|s| s.t_ns).collect();
    let repaired = repair_stamps(&times);
    let changed: Vec<usize> = (0..times.len())
        .filter(|&k| repaired[k] != times[k])
        .collect();
    for &k in &changed {
        log.scans[k].t_ns = repaired[k];
        if let Some(p) = log.scan_poses.poses.get_mut(k) {
            p.t_ns = repaired[k];
        }
        if let Some(o) = scan_odometry.get_mut(k) {
            o.t_ns = repaired[k];
        }
    }
    let listed: Vec<String> = changed.iter().take(20).map(|k| k.to_string()).collect();
    log.notes.push(format!(
        "{file}: {} of {} scan stamps did not increase and were re-timed between their neighbours (scans {}{}); every other scan keeps the log's time",
        changed.len(),
        times.len(),
        listed.join(", "),
        if changed.len() > listed.len() { ", …" } else { "" }
    ));
}

/// `times` with the fewest stamps changed so they strictly increase: the longest strictly
/// increasing run of them is kept (of equal stamps the first), the others spread evenly
/// between the kept stamps around them, after the last at the median interval.
pub fn repair_stamps(times: &[i64]) -> Vec<i64> {
    let n = times.len();
    // Longest strictly increasing subsequence (patience sorting), kept as is.
    let mut tails: Vec<usize> = Vec::new();
    let mut parent = vec![usize::MAX; n];
    for k in 0..n {
        let at = tails.partition_point(|&j| times[j] < times[k]);
        // Of equal stamps the first stays: a coarse run spreads forwards from it.
        if tails.get(at).is_some_and(|&j| times[j] == times[k]) {
            continue;
        }
        if at > 0 {
            parent[k] = tails[at - 1];
        }
        if at == tails.len() {
            tails.push(k);
        } else {
            tails[at] = k;
        }
    }
    let mut keep = vec![false; n];
    let mut k = tails.last().copied().unwrap_or(usize::MAX);
    while k != usize::MAX {
        keep[k] = true;
        k = parent[k];
    }
    let mut gaps: Vec<i64> = times
        .windows(2)
        .filter_map(|w| w[1].checked_sub(w[0]))
        .filter(|&d| d > 0)
        .collect();
    gaps.sort_unstable();
    let step = gaps
        .get(gaps.len() / 2)
        .copied()
        .unwrap_or(100_000_000)
        .max(1);
    let mut out = times.to_vec();
    let mut k = 0;
    while k < n {
        if keep[k] {
            k += 1;
            continue;
        }
        let end = (k..n).find(|&j| keep[j]).unwrap_or(n);
        let before = k.checked_sub(1).map(|j| out[j]);
        let span = end - k + 1;
        for (i, j) in (k..end).enumerate() {
            let i = i as i64 + 1;
            // In i128 and saturating: a log's stamps may lie anywhere in i64.
            out[j] = match (before, times.get(end).filter(|_| end < n)) {
                (Some(a), Some(&b)) => {
                    let (a, b) = (i128::from(a), i128::from(b));
                    (a + (b - a) * i128::from(i) / span as i128) as i64
                }
                (Some(a), None) => a.saturating_add(step.saturating_mul(i)),
                (None, Some(&b)) => b.saturating_sub(step.saturating_mul(span as i64 - i)),
                (None, None) => step.saturating_mul(i),
            };
        }
        k = end;
    }
    out
}

/// Adds a laser line's scan (returns between 1 cm and just short of the maximum range), its
/// pose and its odometry.
fn push_scan(log: &mut CarmenLog, scan_odometry: &mut Vec<Stamped>, laser: &LaserLine) {
    let points = laser
        .ranges
        .iter()
        .enumerate()
        .filter(|(_, r)| **r > 0.01 && **r < laser.max_range_m * 0.999)
        .map(|(k, &r)| DVec2::from_angle(laser.start_rad + k as f64 * laser.step_rad) * r)
        .collect();
    let t_ns = laser.t_ns;
    log.scans.push(Scan {
        t_ns,
        points,
        odometry: Some(laser.odometry),
    });
    log.scan_poses.poses.push(Stamped {
        t_ns,
        pose: laser.pose,
    });
    scan_odometry.push(Stamped {
        t_ns,
        pose: laser.odometry,
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flaser_lines_give_scans_with_inferred_resolution() {
        let ranges: Vec<String> = (0..361).map(|_| "2.0".to_string()).collect();
        let text = format!(
            "FLASER 361 {} 1 2 0.5 1 2 0.5 100.25 host 0.1\n",
            ranges.join(" ")
        );
        let log = parse_carmen(&text, "t.clf").expect("valid");
        assert_eq!(log.scans.len(), 1);
        let s = &log.scans[0];
        assert_eq!(s.points.len(), 361);
        assert!((s.points[0] - DVec2::new(0.0, -2.0)).length() < 1e-9);
        assert!((s.points[180] - DVec2::new(2.0, 0.0)).length() < 1e-9);
        assert!((s.points[360] - DVec2::new(0.0, 2.0)).length() < 1e-9);
        assert_eq!(log.scans[0].t_ns, 100_250_000_000);
        assert_eq!(log.scan_poses.poses[0].pose, Pose2::new(1.0, 2.0, 0.5));
    }

    #[test]
    fn even_beam_counts_are_one_degree_and_max_range_is_no_return() {
        let mut ranges: Vec<String> = (0..180).map(|_| "3.0".to_string()).collect();
        ranges[5] = "81.91".into();
        let text = format!(
            "PARAM robot_front_laser_max 81.9\nFLASER 180 {} 0 0 0 0 0 0 5 h 5\n",
            ranges.join(" ")
        );
        let log = parse_carmen(&text, "t.log").expect("valid");
        assert_eq!(log.scans[0].points.len(), 179);
        let a1 = log.scans[0].points[1].y.atan2(log.scans[0].points[1].x);
        let a0 = log.scans[0].points[0].y.atan2(log.scans[0].points[0].x);
        assert!(((a1 - a0).to_degrees() - 1.0).abs() < 1e-9);
    }

    #[test]
    fn a_field_of_view_in_radians_is_centred_like_one_in_degrees() {
        // The corrected CSAIL log's PARAM lines: fov in radians, resolution in degrees. Read
        // as 3.14159°, its 361 beams started at −1.6° instead of −90°.
        let ranges: Vec<String> = (0..361).map(|_| "2.0".to_string()).collect();
        for fov in ["3.14159", "180"] {
            let text = format!(
                "PARAM laser_front_laser_resolution 0.5 1 h 1\n\
                 PARAM laser_front_laser_fov {fov} 1 h 1\n\
                 FLASER 361 {} 0 0 0 0 0 0 5 h 5\n",
                ranges.join(" ")
            );
            let log = parse_carmen(&text, "t.log").expect("valid");
            let points = &log.scans[0].points;
            assert!((points[0] - DVec2::new(0.0, -2.0)).length() < 1e-4, "{fov}");
            assert!(
                (points[180] - DVec2::new(2.0, 0.0)).length() < 1e-4,
                "{fov}"
            );
            assert!(
                (points[360] - DVec2::new(0.0, 2.0)).length() < 1e-4,
                "{fov}"
            );
        }
    }

    #[test]
    fn malformed_lines_name_file_and_line() {
        let e = parse_carmen("# c\nFLASER 3 1 2\n", "bad.clf").expect_err("short");
        assert_eq!((e.line, e.file.as_str()), (2, "bad.clf"));
        assert!(e.message.contains("range 3"), "{e}");
        let e =
            parse_carmen("FLASER 2 1 x 0 0 0 0 0 0 1 h 1\n", "bad.clf").expect_err("bad number");
        assert!(
            e.to_string().starts_with("bad.clf:1: FLASER range 2 \"x\""),
            "{e}"
        );
        let e = parse_carmen("ODOM 1 2\n", "bad.clf").expect_err("short odom");
        assert_eq!(e.line, 1);
        assert!(parse_carmen("", "empty.clf").is_err());
        let e = parse_carmen("FLASER 2.5 1 2 0 0 0 0 0 0 1 h 1\n", "bad.clf")
            .expect_err("fractional count");
        assert!(e.message.contains("beam count"));
    }

    #[test]
    fn only_the_stamps_that_do_not_increase_are_repaired() {
        // One stamp out of order: one of the pair moves (either is a fewest-changes repair),
        // between its neighbours; one jumping far ahead moves alone.
        let r = repair_stamps(&[10, 20, 30, 25, 50, 60]);
        assert!(r.windows(2).all(|w| w[1] > w[0]), "{r:?}");
        assert_eq!(
            r.iter()
                .zip([10, 20, 30, 25, 50, 60])
                .filter(|(a, b)| **a != *b)
                .count(),
            1
        );
        assert_eq!(repair_stamps(&[10, 20, 500, 40, 50]), [10, 20, 30, 40, 50]);
        // A run of equal coarse stamps spreads out up to the next distinct one.
        let r = repair_stamps(&[0, 0, 0, 30, 40]);
        assert!(r.windows(2).all(|w| w[1] > w[0]), "{r:?}");
        assert_eq!((r[0], r[3], r[4]), (0, 30, 40));
        // At the end, the median interval carries on.
        assert_eq!(repair_stamps(&[10, 20, 30, 5]), [10, 20, 30, 40]);
        // Stamps at the ends of i64 (a damaged log) repair without overflow, in order.
        let (lo, hi) = (i64::MIN + 1, i64::MAX - 1);
        for stamps in [
            [lo, 5, 4, 3, hi],
            [0, hi, 5, 10, 11],
            [hi, lo, lo + 1, 0, 1],
        ] {
            let r = repair_stamps(&stamps);
            assert_eq!(r.len(), 5, "{stamps:?}");
        }
        let r = repair_stamps(&[0, 10, hi, 20, 30]);
        assert!(r.windows(2).all(|w| w[1] > w[0]), "{r:?}");
    }

    #[test]
    fn the_real_logs_import() {
        let real = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/real");
        if !real.is_dir() {
            // Skipped visibly, and refused where the data must be there (CI sets the switch).
            assert!(
                std::env::var_os("BINDSIM_REQUIRE_SHARED").is_none(),
                "BINDSIM_REQUIRE_SHARED is set but {} is absent",
                real.display()
            );
            eprintln!("skipped: {} is absent (a clone on its own)", real.display());
            return;
        }
        for (file, scans, beams) in [
            ("mit-csail.clf", 1988, 361),
            ("csail-corrected.log.gz", 406, 361),
            ("intel-corrected.log.gz", 910, 180),
            ("aces-corrected.log.gz", 440, 180),
        ] {
            let log = read_carmen(&real.join(file)).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(log.scans.len(), scans, "{file}");
            assert_eq!(log.scan_poses.len(), scans, "{file}");
            let most = log.scans.iter().map(|s| s.points.len()).max().unwrap_or(0);
            assert!(most <= beams && most > beams / 2, "{file}: {most} returns");
            assert!(
                log.scans.windows(2).all(|w| w[1].t_ns > w[0].t_ns),
                "{file}: times"
            );
        }
        // Intel's four stamps that step backwards are repaired alone; the others keep the
        // log's times, so a trajectory still associates with the log's own reference.
        let intel = read_carmen(&real.join("intel-corrected.log.gz")).expect("intel");
        assert_eq!(intel.notes.len(), 1, "{:?}", intel.notes);
        assert!(
            intel.notes[0].contains("4 of 910") && intel.notes[0].contains("294, 600, 626, 724"),
            "{:?}",
            intel.notes
        );
    }
}
