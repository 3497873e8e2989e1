//! The odometry's faults (catalogue: `odometry.*`), on the readings' increments.
//!
//! The recorded readings are differenced into increments in the sensor's frame, each faulted
//! increment re-integrated from the first reading; a stuck reading repeats the last one
//! delivered while the faulted integration goes on beneath it, so it jumps when it frees.

use super::catalogue::FaultId;
use super::{Active, Frame, Process, Touch, Touched};
use rand::RngExt;
use sim::Pose2;

pub(super) fn apply(active: &mut [Active<'_>], frames: &mut [Frame], touches: &mut Vec<Touch>) {
    if !active
        .iter()
        .any(|a| a.entry.fault.layer == super::Layer::Odometry)
        || frames.iter().any(|f| f.odometry.is_none())
    {
        return;
    }
    let recorded: Vec<Pose2> = frames.iter().filter_map(|f| f.odometry).collect();
    let mut integrated = recorded[0];
    let mut delivered = recorded[0];
    for k in 1..frames.len() {
        let mut step = recorded[k - 1].inverse() * recorded[k];
        let mut stuck = false;
        let mut touched = Vec::new();
        for a in active.iter_mut() {
            let level = a.levels[k];
            if level == 0.0 {
                continue;
            }
            let x = a.parameter() * level;
            let distance = step.translation().length();
            match a.entry.fault.id {
                FaultId::OdometrySlip => {
                    step.x_m *= 1.0 + x / 100.0;
                    step.y_m *= 1.0 + x / 100.0;
                }
                FaultId::OdometryScale => {
                    step.x_m *= 1.0 + x / 100.0;
                    step.y_m *= 1.0 + x / 100.0;
                }
                FaultId::OdometryHeadingDrift => {
                    step.theta_rad += x.to_radians() * distance;
                }
                FaultId::OdometryStuck => {
                    stuck = matches!(a.entry.process, Process::Bursts { .. })
                        || a.rng.random::<f64>() < a.parameter() / 100.0;
                    if !stuck {
                        continue;
                    }
                }
                _ => continue,
            }
            if distance > 0.0 || step.theta_rad != 0.0 || stuck {
                touched.push(a.entry.fault.id);
            }
        }
        integrated = integrated * step;
        if !stuck {
            delivered = integrated;
        }
        if frames[k].odometry != Some(delivered) {
            for fault in touched {
                touches.push(Touch {
                    fault,
                    frame: k,
                    what: Touched::Odometry,
                });
            }
        }
        frames[k].odometry = Some(delivered);
    }
}
