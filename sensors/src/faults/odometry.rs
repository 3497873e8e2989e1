//! The odometry's faults (catalogue: `odometry.*`), on the readings' increments.
//!
//! The recorded readings are differenced into increments in the sensor's frame, each faulted
//! increment re-integrated from the first reading; a stuck reading repeats the last one
//! delivered while the faulted integration goes on beneath it, so it jumps when it frees.

use super::catalogue::FaultId;
use super::{Active, Frame, Touch, Touched};
use sim::Pose2;

/// `odometry.noise`'s heading error per metre at its reference share (5 %, severity 3),
/// rad/m: the benchmark recipe's 0.01 rad/m (catalogue source).
const NOISE_HEADING_RAD_PER_M: f64 = 0.01;
const NOISE_REFERENCE: f64 = 0.05;

pub(super) fn apply(active: &mut [Active<'_>], frames: &mut [Frame], touches: &mut Vec<Touch>) {
    if !active
        .iter()
        .any(|a| a.entry.fault.layer == super::Layer::Odometry)
    {
        return;
    }
    // The frames that carry a reading; the others keep none.
    let with: Vec<usize> = (0..frames.len())
        .filter(|&k| frames[k].odometry.is_some())
        .collect();
    let recorded: Vec<Pose2> = with.iter().filter_map(|&k| frames[k].odometry).collect();
    let Some(&first) = recorded.first() else {
        return;
    };
    let mut integrated = first;
    let mut delivered = first;
    // Until a fault first acts, the readings are passed on as recorded (bit for bit).
    let mut diverged = false;
    for (i, &k) in with.iter().enumerate().skip(1) {
        let mut step = recorded[i - 1].inverse() * recorded[i];
        let mut stuck = false;
        let mut touched = Vec::new();
        for a in active.iter_mut() {
            let level = a.levels[k];
            if level == 0.0 {
                continue;
            }
            let x = a.parameter() * super::signed_level(a.entry.fault.id, level);
            let distance = step.translation().length();
            match a.entry.fault.id {
                // Wheels turning more (spin) or less than the encoders assume: every wheel's
                // travel scales, so the distance and the turn dθ = (d_R − d_L)/b both do.
                FaultId::OdometrySlip | FaultId::OdometryScale => {
                    let f = 1.0 + x / 100.0;
                    step = Pose2::new(step.x_m * f, step.y_m * f, step.theta_rad * f);
                }
                FaultId::OdometryHeadingDrift => {
                    step.theta_rad += x.to_radians() * distance;
                }
                FaultId::OdometryNoise => {
                    let share = x.abs() / 100.0;
                    let noise = |j| super::normal(a.seed, k, super::WHOLE_FRAME, j);
                    let heading_rad_per_m = NOISE_HEADING_RAD_PER_M * share / NOISE_REFERENCE;
                    step = Pose2::new(
                        step.x_m + noise(0) * share * distance,
                        step.y_m + noise(1) * share * distance,
                        step.theta_rad
                            + noise(2)
                                * (share * step.theta_rad.abs() + heading_rad_per_m * distance),
                    );
                }
                FaultId::OdometryStuck => {
                    stuck = a.takes_frame(k);
                    if !stuck {
                        continue;
                    }
                }
                _ => continue,
            }
            touched.push(a.entry.fault.id);
        }
        diverged |= !touched.is_empty();
        integrated = if diverged {
            integrated * step
        } else {
            recorded[i]
        };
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
