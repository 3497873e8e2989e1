//! The stamps' and delivery's faults (catalogue: `timing.*`).
//!
//! The odometry's clock is the reference. A scan stamped `s` on a clock that is off is paired
//! by its consumer with the odometry reading at `s`, so a restamped scan carries the reading
//! interpolated there (from the readings of the recorded frames, held at the ends).

use super::catalogue::FaultId;
use super::{Active, Frame, Touch, Touched};
use sim::Pose2;

pub(super) fn apply(
    active: &mut [Active<'_>],
    frames: Vec<Frame>,
    touches: &mut Vec<Touch>,
) -> Vec<Frame> {
    if !active
        .iter()
        .any(|a| a.entry.fault.layer == super::Layer::Timing)
    {
        return frames;
    }
    let recorded: Vec<(i64, Option<Pose2>)> = frames.iter().map(|f| (f.t_ns, f.odometry)).collect();
    let t0 = frames.first().map_or(0, |f| f.t_ns);
    let mut kept: Vec<(usize, Frame)> = Vec::with_capacity(frames.len());
    for (k, mut frame) in frames.into_iter().enumerate() {
        let mut stamp_ns = frame.t_ns;
        let mut dropped = false;
        for a in active.iter_mut() {
            let level = a.levels[k];
            // A dropped scan's stamp is no one's concern; the draws go on all the same.
            if level == 0.0 || (dropped && a.entry.fault.id != FaultId::TimingFrameDrops) {
                continue;
            }
            let x = a.parameter() * super::signed_level(a.entry.fault.id, level);
            let before = stamp_ns;
            match a.entry.fault.id {
                FaultId::TimingClockOffset => stamp_ns += (x * 1e6).round() as i64,
                FaultId::TimingClockDrift => {
                    stamp_ns += ((frame.t_ns - t0) as f64 * x * 1e-6).round() as i64;
                }
                FaultId::TimingStampJitter => {
                    let e = super::normal(a.seed, k, super::WHOLE_FRAME, 0);
                    stamp_ns += (e * x * 1e6).round() as i64;
                }
                FaultId::TimingFrameDrops => {
                    dropped |= a.takes_frame(k);
                    if dropped {
                        touches.push(Touch {
                            fault: a.entry.fault.id,
                            frame: k,
                            what: Touched::Dropped,
                        });
                    }
                    continue;
                }
                _ => continue,
            }
            if stamp_ns != before {
                touches.push(Touch {
                    fault: a.entry.fault.id,
                    frame: k,
                    what: Touched::Stamp {
                        by_ns: stamp_ns - before,
                    },
                });
            }
        }
        if dropped {
            continue;
        }
        if stamp_ns != frame.t_ns {
            frame.odometry = odometry_at(&recorded, stamp_ns).or(frame.odometry);
            frame.t_ns = stamp_ns;
        }
        kept.push((k, frame));
    }
    if let Some(a) = active
        .iter_mut()
        .find(|a| a.entry.fault.id == FaultId::TimingOutOfOrder)
    {
        // Each swap takes a frame and its successor, so a frame is swapped with probability
        // q / (1 + q) of those drawn for: q = p / (1 − p) delivers the share p late.
        let p = (a.parameter() / 100.0).min(0.5);
        let q = p / (1.0 - p);
        let mut i = 0;
        while i + 1 < kept.len() {
            let k = kept[i].0;
            if a.levels[k] != 0.0 && super::draw(a.seed, k, super::WHOLE_FRAME, 0) < q {
                kept.swap(i, i + 1);
                touches.push(Touch {
                    fault: a.entry.fault.id,
                    frame: k,
                    what: Touched::Reordered,
                });
                i += 2;
            } else {
                i += 1;
            }
        }
    }
    kept.into_iter().map(|(_, f)| f).collect()
}

/// The odometry reading at `t_ns`, interpolated between the recorded frames' readings (held
/// before the first and after the last).
fn odometry_at(recorded: &[(i64, Option<Pose2>)], t_ns: i64) -> Option<Pose2> {
    let after = recorded.partition_point(|(t, _)| *t <= t_ns);
    match (
        after.checked_sub(1).map(|i| recorded[i]),
        recorded.get(after),
    ) {
        (Some((ta, Some(a))), Some(&(tb, Some(b)))) if tb > ta => {
            Some(a.lerp(&b, (t_ns - ta) as f64 / (tb - ta) as f64))
        }
        (Some((_, a)), _) => a,
        (None, Some((_, b))) => *b,
        (None, None) => None,
    }
}
