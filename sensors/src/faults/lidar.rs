//! The mount's and the LiDAR's faults, per return (catalogue: `mounting.*`, `lidar.*`).

use super::catalogue::FaultId;
use super::{Active, Context, Frame, Returns, Touch, Touched};
use crate::lidar::{THRESHOLD_RANGE_M, THRESHOLD_REFLECTANCE};
use glam::DVec2;
use rand::RngExt;
use sim::Pose2;

/// Reflectance assumed for a recorded return whose own is unknown, in the smoke fault's power
/// margin: a painted wall's (material table in `sim::material`, 0.5–0.8; the lower end).
const ASSUMED_REFLECTANCE: f64 = 0.5;
/// Depth of the zone in front of the window whose backscatter the receiver sees as a return,
/// metres (Hahner et al. 2021 show it within the first metres).
const BACKSCATTER_ZONE_M: f64 = 1.0;

/// The order the faults act in, as the physics happens: where the sensor really is, the
/// sweep over a moving sensor, the medium, foreign pulses, the returns lost at the receiver
/// and the window, the range noise of what is left; last the driver, whose stale scan is a
/// copy of the last one it delivered, every fault already in it.
const ORDER: [FaultId; 9] = [
    FaultId::MountingYaw,
    FaultId::MountingOffset,
    FaultId::LidarMotionSkew,
    FaultId::LidarSmoke,
    FaultId::LidarCrosstalk,
    FaultId::LidarDropout,
    FaultId::LidarBlockedSector,
    FaultId::LidarRangeNoise,
    FaultId::LidarStale,
];

/// Applies the mount and LiDAR faults of `active` to `frames` in place.
pub(super) fn apply(
    active: &mut [Active<'_>],
    frames: &mut [Frame],
    context: &Context<'_>,
    touches: &mut Vec<Touch>,
) {
    if !active.iter().any(|a| {
        matches!(
            a.entry.fault.layer,
            super::Layer::Lidar | super::Layer::Mounting
        )
    }) {
        return;
    }
    let twists = twists(frames, context);
    // The last scan delivered, which a stale one repeats.
    let mut stale_source: Option<Vec<DVec2>> = None;
    for k in 0..frames.len() {
        let mut r = Returns::of(&frames[k].points);
        let span = bearing_span(&r.points);
        for id in ORDER {
            let Some(a) = active.iter_mut().find(|a| a.entry.fault.id == id) else {
                continue;
            };
            let level = a.levels[k];
            if level == 0.0 {
                continue;
            }
            let before = r.clone();
            let x = a.parameter() * super::signed_level(a.entry.fault.id, level);
            match a.entry.fault.id {
                FaultId::MountingYaw => {
                    let actual = Pose2::new(0.0, 0.0, x.to_radians()).inverse();
                    transform(&mut r, actual);
                }
                FaultId::MountingOffset => {
                    let actual = Pose2::new(x * 0.01, 0.0, 0.0).inverse();
                    transform(&mut r, actual);
                }
                FaultId::LidarMotionSkew => skew(&mut r, span, x * 1e-3, twists[k]),
                FaultId::LidarSmoke => smoke(&mut r, x, context.range_m.0, a.seed, k),
                FaultId::LidarCrosstalk => {
                    let (lo, hi) = context.range_m;
                    for p in r.points.iter_mut().zip(r.origin.iter_mut()) {
                        if super::draw(a.seed, k, *p.1, 0) < x / 100.0 {
                            let range = lo + (hi - lo) * super::draw(a.seed, k, *p.1, 1);
                            *p.0 = p.0.normalize_or_zero() * range;
                            *p.1 = r.next_added;
                            r.next_added += 1;
                        }
                    }
                }
                FaultId::LidarDropout => {
                    let keep: Vec<bool> = r
                        .origin
                        .iter()
                        .map(|&id| super::draw(a.seed, k, id, 0) >= x / 100.0)
                        .collect();
                    retain(&mut r, |i, _| keep[i]);
                }
                FaultId::LidarBlockedSector => {
                    let centre = sector_centre(a, span);
                    let half = (x / 2.0).to_radians();
                    retain(&mut r, |_, p| {
                        sim::pose::wrap_angle(p.y.atan2(p.x) - centre).abs() >= half
                    });
                }
                FaultId::LidarRangeNoise => {
                    for (p, &id) in r.points.iter_mut().zip(&r.origin) {
                        let e = super::normal(a.seed, k, id, 0);
                        let range = (p.length() + e * x * 1e-3).max(context.range_m.0);
                        *p = p.normalize_or_zero() * range;
                    }
                }
                FaultId::LidarStale => {
                    if let (true, Some(previous)) = (a.takes_frame(k), &stale_source) {
                        // What the other faults did to this scan was never delivered.
                        touches.retain(|t| t.frame != k);
                        touches.push(Touch {
                            fault: a.entry.fault.id,
                            frame: k,
                            what: Touched::Scan,
                        });
                        r = Returns::stale(previous, r.recorded);
                    }
                    continue;
                }
                _ => unreachable!("ORDER holds the LiDAR and mounting faults only"),
            }
            if let Some(t) = difference(&before, &r) {
                touches.push(Touch {
                    fault: a.entry.fault.id,
                    frame: k,
                    what: t,
                });
            }
        }
        frames[k].points = r.points;
        stale_source = Some(frames[k].points.clone());
    }
}

/// What changed between two stages of a frame's returns, by recorded index; `None` if
/// nothing did.
fn difference(before: &Returns, after: &Returns) -> Option<Touched> {
    let after_by_id: std::collections::HashMap<u32, DVec2> = after
        .origin
        .iter()
        .copied()
        .zip(after.points.iter().copied())
        .collect();
    let before_ids: std::collections::HashSet<u32> = before.origin.iter().copied().collect();
    let mut changed = Vec::new();
    let mut removed = Vec::new();
    for (&id, p) in before.origin.iter().zip(&before.points) {
        if !before.is_recorded(id) {
            continue;
        }
        match after_by_id.get(&id) {
            Some(q) if q != p => changed.push(id),
            Some(_) => {}
            None => removed.push(id),
        }
    }
    let added = after
        .origin
        .iter()
        .filter(|id| !before_ids.contains(id))
        .count() as u32;
    (!changed.is_empty() || !removed.is_empty() || added > 0).then_some(Touched::Returns {
        changed,
        removed,
        added,
    })
}

fn retain(r: &mut Returns, mut keep: impl FnMut(usize, DVec2) -> bool) {
    let mut i = 0;
    let (points, origin): (Vec<DVec2>, Vec<u32>) = r
        .points
        .iter()
        .zip(&r.origin)
        .filter(|(p, _)| {
            let k = keep(i, **p);
            i += 1;
            k
        })
        .map(|(p, o)| (*p, *o))
        .unzip();
    r.points = points;
    r.origin = origin;
}

fn transform(r: &mut Returns, actual_from_nominal: Pose2) {
    for p in &mut r.points {
        *p = actual_from_nominal.transform_point(*p);
    }
}

/// The bearings the returns span, radians (min, max); the recorded FOV when it is full.
fn bearing_span(points: &[DVec2]) -> (f64, f64) {
    points
        .iter()
        .map(|p| p.y.atan2(p.x))
        .fold(None, |acc: Option<(f64, f64)>, b| match acc {
            None => Some((b, b)),
            Some((lo, hi)) => Some((lo.min(b), hi.max(b))),
        })
        .unwrap_or((0.0, 0.0))
}

/// The sector's centre: drawn once, uniformly over the span of the first frame the fault
/// acts on, then kept (the dirt stays where it is).
fn sector_centre(a: &mut Active<'_>, span: (f64, f64)) -> f64 {
    let u = *a.memo.get_or_insert_with(|| a.rng.random::<f64>());
    span.0 + (span.1 - span.0) * u
}

/// The returns of a sweep taken over `sweep_s` while the sensor moved at `twist` (its
/// velocity in its own frame: vx, vy m/s, ω rad/s), reported as if taken at the stamp: beam
/// by bearing is taken `(1 − f) sweep_s` before the stamp, `f` its place (0–1) in the span
/// of the scan's bearings (a sweep of less than a full turn, as the UST's 270°).
fn skew(r: &mut Returns, span: (f64, f64), sweep_s: f64, twist: (f64, f64, f64)) {
    let width = (span.1 - span.0).max(1e-9);
    for p in &mut r.points {
        let f = (p.y.atan2(p.x) - span.0) / width;
        let dt = (f - 1.0) * sweep_s;
        // The sensor at the beam's time, in the stamp's sensor frame (constant twist).
        let at_beam = Pose2::new(twist.0 * dt, twist.1 * dt, twist.2 * dt);
        *p = at_beam.inverse().transform_point(*p);
    }
}

/// Smoke: a return survives where its power margin over the detection threshold, times the
/// two-way transmission e^{−2αr}, is still at least 1; and backscatter from the zone before
/// the window replaces a return with probability 1 − e^{−2α·zone}, at a uniform range there.
fn smoke(r: &mut Returns, alpha_per_m: f64, range_min_m: f64, seed: u64, frame: usize) {
    let p_backscatter = 1.0 - (-2.0 * alpha_per_m * BACKSCATTER_ZONE_M).exp();
    let mut keep = Vec::with_capacity(r.points.len());
    let mut next = r.next_added;
    for (p, o) in r.points.iter_mut().zip(r.origin.iter_mut()) {
        let range = p.length();
        let margin = (ASSUMED_REFLECTANCE / THRESHOLD_REFLECTANCE
            * (THRESHOLD_RANGE_M / range.max(1e-6)).powi(2))
        .max(1.0);
        if super::draw(seed, frame, *o, 0) < p_backscatter {
            let near =
                range_min_m + (BACKSCATTER_ZONE_M - range_min_m) * super::draw(seed, frame, *o, 1);
            if near < range {
                *p = p.normalize_or_zero() * near;
                *o = next;
                next += 1;
                keep.push(true);
                continue;
            }
        }
        keep.push(margin * (-2.0 * alpha_per_m * range).exp() >= 1.0);
    }
    r.next_added = next;
    retain(r, |i, _| keep[i]);
}

/// The sensor's velocity at each frame in its own frame (vx, vy, ω), from the true poses or
/// else the odometry, by central differences; zero where neither is known.
fn twists(frames: &[Frame], context: &Context<'_>) -> Vec<(f64, f64, f64)> {
    let poses: Vec<Option<Pose2>> = match context.truth {
        Some(t) if t.len() == frames.len() => t.iter().copied().map(Some).collect(),
        _ => frames.iter().map(|f| f.odometry).collect(),
    };
    (0..frames.len())
        .map(|k| {
            let (i, j) = (k.saturating_sub(1), (k + 1).min(frames.len() - 1));
            match (poses[i], poses[j]) {
                (Some(a), Some(b)) if j > i => {
                    let dt = (frames[j].t_ns - frames[i].t_ns) as f64 * 1e-9;
                    if dt <= 0.0 {
                        return (0.0, 0.0, 0.0);
                    }
                    let d = a.inverse() * b;
                    (d.x_m / dt, d.y_m / dt, d.theta_rad / dt)
                }
                _ => (0.0, 0.0, 0.0),
            }
        })
        .collect()
}
