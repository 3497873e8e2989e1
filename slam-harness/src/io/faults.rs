//! Sensor faults on what the SLAM runs on (`bindsim slam --faults`): the input's scans,
//! odometry readings and stamps go through [`sensors::faults::inject`]; the SLAM itself never
//! sees a fault, only what a faulty sensor would have delivered.

use crate::io::input::Input;
use crate::io::trajectory::{Stamped, Trajectory};
use crate::scan::Scan;
use sensors::faults::{self, Context, FaultSpec, Frame, Touch, Touched};
use serde::Serialize;
use std::collections::HashMap;

/// What one fault did over a run (`faults.json`).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct FaultSummary {
    /// The fault's name (`lidar.dropout`).
    pub fault: String,
    pub severity: u8,
    /// Its process as a spec writes it (`always`, `bursts:1`, `10+5`).
    pub process: String,
    /// Its parameter at this severity, in `unit`.
    pub parameter: f64,
    pub unit: String,
    /// Scans it touched.
    pub scans_touched: usize,
    /// Returns it moved, removed and added, summed over the scans.
    pub returns_changed: usize,
    pub returns_removed: usize,
    pub returns_added: usize,
}

/// `faults.json`: the spec, its seed, what each fault did, and each touched scan.
#[derive(Debug, Clone, Serialize)]
pub struct FaultRecord {
    pub spec: String,
    pub seed: u64,
    /// Scans recorded, and delivered after drops.
    pub scans_recorded: usize,
    pub scans_delivered: usize,
    pub faults: Vec<FaultSummary>,
    /// Per touched scan (index in the recorded sequence): the faults that touched it.
    pub masks: Vec<ScanMask>,
}

/// The faults that touched one recorded scan, and how.
#[derive(Debug, Clone, Serialize)]
pub struct ScanMask {
    pub scan: usize,
    pub touched: Vec<MaskEntry>,
}

/// One fault's touch of one scan: the fault's name and what it touched
/// ([`sensors::faults::Touched`], tagged by `what`).
#[derive(Debug, Clone, Serialize)]
pub struct MaskEntry {
    pub fault: String,
    #[serde(flatten)]
    pub what: Touched,
}

/// `input` as a sensor with the faults of `spec` (seeded `seed`) would have delivered it, and
/// the record of what each fault touched. A restamped scan's pose is scored at its stamp,
/// against the true pose at that time (interpolated between the recorded ones): a scan clock
/// 25 ms ahead at 0.5 m/s costs 1.25 cm, which is what a user of the stamped trajectory gets.
pub fn inject(input: &Input, spec: &FaultSpec, seed: u64) -> (Input, FaultRecord) {
    let frames: Vec<Frame> = input
        .scans
        .iter()
        .map(|s| Frame {
            t_ns: s.t_ns,
            points: s.points.clone(),
            odometry: s.odometry,
        })
        .collect();
    let truth = input.ground_truth.as_ref().and_then(|g| {
        let at: HashMap<i64, sim::Pose2> = g.poses.iter().map(|s| (s.t_ns, s.pose)).collect();
        input
            .scans
            .iter()
            .map(|s| at.get(&s.t_ns).copied())
            .collect::<Option<Vec<_>>>()
    });
    let ranges = input
        .scans
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.length()))
        .filter(|r| *r > 0.0 && r.is_finite());
    let range_m = ranges.fold((f64::INFINITY, 0.0f64), |(lo, hi), r| {
        (lo.min(r), hi.max(r))
    });
    let context = Context {
        truth: truth.as_deref(),
        range_m: if range_m.0 <= range_m.1 {
            range_m
        } else {
            (0.0, 0.0)
        },
    };
    let (delivered, touches) = faults::inject(spec, seed, &frames, &context);
    let mut out = input.clone();
    out.scans = delivered
        .iter()
        .map(|f| Scan {
            t_ns: f.t_ns,
            points: f.points.clone(),
            odometry: f.odometry,
        })
        .collect();
    if let Some(truth) = &input.ground_truth
        && delivered.iter().zip(&frames).any(|(d, f)| d.t_ns != f.t_ns)
    {
        let mut sorted = truth.poses.clone();
        sorted.sort_by_key(|p| p.t_ns);
        let mut poses: Vec<Stamped> = delivered
            .iter()
            .filter_map(|f| pose_at(&sorted, f.t_ns).map(|pose| Stamped { t_ns: f.t_ns, pose }))
            .collect();
        poses.sort_by_key(|p| p.t_ns);
        poses.dedup_by_key(|p| p.t_ns);
        out.ground_truth = Some(Trajectory { poses });
    }
    if input.odometry.is_some() {
        let mut poses: Vec<Stamped> = delivered
            .iter()
            .filter_map(|f| f.odometry.map(|pose| Stamped { t_ns: f.t_ns, pose }))
            .collect();
        poses.sort_by_key(|p| p.t_ns);
        out.odometry = Some(Trajectory { poses });
    }
    let record = FaultRecord {
        spec: spec.to_string(),
        seed,
        scans_recorded: frames.len(),
        scans_delivered: delivered.len(),
        faults: summaries(spec, &touches),
        masks: masks(&touches),
    };
    out.notes.push(format!(
        "faults {} (seed {seed}): {} of {} scans delivered; faults.json lists what each touched",
        record.spec, record.scans_delivered, record.scans_recorded
    ));
    (out, record)
}

/// The pose of `sorted` (by time) at `t_ns`, interpolated between its neighbours; `None`
/// outside its span.
fn pose_at(sorted: &[Stamped], t_ns: i64) -> Option<sim::Pose2> {
    let after = sorted.partition_point(|p| p.t_ns < t_ns);
    let b = sorted.get(after)?;
    if b.t_ns == t_ns {
        return Some(b.pose);
    }
    let a = sorted.get(after.checked_sub(1)?)?;
    let s = (t_ns - a.t_ns) as f64 / (b.t_ns - a.t_ns) as f64;
    Some(a.pose.lerp(&b.pose, s))
}

fn summaries(spec: &FaultSpec, touches: &[Touch]) -> Vec<FaultSummary> {
    spec.entries()
        .iter()
        .map(|e| {
            let mine = touches.iter().filter(|t| t.fault == e.fault.id);
            let mut s = FaultSummary {
                fault: e.fault.name.to_string(),
                severity: e.severity,
                process: e.process.to_string(),
                parameter: e.fault.parameter_at(e.severity),
                unit: e.fault.unit.to_string(),
                scans_touched: 0,
                returns_changed: 0,
                returns_removed: 0,
                returns_added: 0,
            };
            let mut scans = std::collections::HashSet::new();
            for t in mine {
                scans.insert(t.frame);
                if let Touched::Returns {
                    changed,
                    removed,
                    added,
                } = &t.what
                {
                    s.returns_changed += changed.len();
                    s.returns_removed += removed.len();
                    s.returns_added += *added as usize;
                }
            }
            s.scans_touched = scans.len();
            s
        })
        .collect()
}

fn masks(touches: &[Touch]) -> Vec<ScanMask> {
    let mut out: Vec<ScanMask> = Vec::new();
    for t in touches {
        let entry = MaskEntry {
            fault: faults::catalogue::fault(t.fault).name.to_string(),
            what: t.what.clone(),
        };
        match out.last_mut() {
            Some(m) if m.scan == t.frame => m.touched.push(entry),
            _ => out.push(ScanMask {
                scan: t.frame,
                touched: vec![entry],
            }),
        }
    }
    out
}
