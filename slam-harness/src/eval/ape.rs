//! Absolute and relative pose error, with the evo tool's conventions.
//!
//! - Association: each estimated pose is paired with the reference pose nearest in time, if
//!   within `max_dt_ns` (evo's `--t_max_diff`, default 0.01 s); a reference pose is used once.
//! - Alignment: the SE(2) case of Umeyama, "Least-squares estimation of transformation
//!   parameters between two point patterns", IEEE T-PAMI 13(4), 1991 (no scale): the rotation
//!   angle is atan2 of the cross-covariance's antisymmetric and symmetric parts.
//! - APE: translation error ‖q_i − (R p_i + t)‖ per pair; statistics RMSE, mean, median, std
//!   (population, as numpy), min, max (evo's `APE --align`).
//! - RPE by distance: pairs (i, j) along the reference, j the first pose at least `delta_m`
//!   of path after i, next i = j; error E = (Q_i⁻¹ Q_j)⁻¹ (P_i⁻¹ P_j), its translation norm and
//!   rotation angle (evo's `RPE --delta d --delta_unit m`).

use crate::io::trajectory::{Stamped, Trajectory};
use serde::ser::{Serialize, SerializeMap, Serializer};
use sim::Pose2;

/// Summary statistics of a set of errors, in the unit of the errors (serialised with it in
/// every key: see [`Ape`] and [`Rpe`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Stats {
    /// Root mean square.
    pub rmse: f64,
    /// Mean.
    pub mean: f64,
    /// Median.
    pub median: f64,
    /// Population standard deviation.
    pub std: f64,
    /// Minimum.
    pub min: f64,
    /// Maximum.
    pub max: f64,
    /// Number of values.
    pub count: usize,
}

impl Stats {
    /// Statistics of `values` (all zero for none).
    pub fn of(values: &[f64]) -> Self {
        let n = values.len();
        if n == 0 {
            return Stats::default();
        }
        let mean = values.iter().sum::<f64>() / n as f64;
        let rmse = (values.iter().map(|v| v * v).sum::<f64>() / n as f64).sqrt();
        let std = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n as f64).sqrt();
        let mut sorted = values.to_vec();
        sorted.sort_by(f64::total_cmp);
        let median = if n % 2 == 1 {
            sorted[n / 2]
        } else {
            0.5 * (sorted[n / 2 - 1] + sorted[n / 2])
        };
        Stats {
            rmse,
            mean,
            median,
            std,
            min: sorted[0],
            max: sorted[n - 1],
            count: n,
        }
    }
}

/// Pairs of (estimate, reference) poses at most `max_dt_ns` apart in time: each estimate pose
/// with its nearest reference pose, each reference pose used once (by its nearest estimate).
pub fn associate(
    estimate: &Trajectory,
    reference: &Trajectory,
    max_dt_ns: i64,
) -> Vec<(Stamped, Stamped)> {
    let refs = &reference.poses;
    let mut best: Vec<Option<(u64, usize)>> = vec![None; refs.len()];
    for (i, e) in estimate.poses.iter().enumerate() {
        let k = refs.partition_point(|r| r.t_ns < e.t_ns);
        let candidates = [k.checked_sub(1), (k < refs.len()).then_some(k)];
        let dt = |j: usize| refs[j].t_ns.abs_diff(e.t_ns);
        let nearest = candidates.into_iter().flatten().min_by_key(|&j| dt(j));
        if let Some(j) = nearest {
            let dt = dt(j);
            if dt <= max_dt_ns.unsigned_abs() && best[j].is_none_or(|(d, _)| dt < d) {
                best[j] = Some((dt, i));
            }
        }
    }
    let mut pairs: Vec<(Stamped, Stamped)> = best
        .iter()
        .enumerate()
        .filter_map(|(j, b)| b.map(|(_, i)| (estimate.poses[i], refs[j])))
        .collect();
    pairs.sort_by_key(|p| p.0.t_ns);
    pairs
}

/// The rigid transform `reference_from_estimate` minimising the squared position error.
pub fn umeyama_se2(pairs: &[(Stamped, Stamped)]) -> Pose2 {
    let n = pairs.len().max(1) as f64;
    let (mut pe, mut pr) = (glam::DVec2::ZERO, glam::DVec2::ZERO);
    for (e, r) in pairs {
        pe += e.pose.translation();
        pr += r.pose.translation();
    }
    pe /= n;
    pr /= n;
    let (mut sxx, mut sxy, mut syx, mut syy) = (0.0, 0.0, 0.0, 0.0);
    for (e, r) in pairs {
        let a = e.pose.translation() - pe;
        let b = r.pose.translation() - pr;
        sxx += a.x * b.x;
        sxy += a.x * b.y;
        syx += a.y * b.x;
        syy += a.y * b.y;
    }
    let theta = (sxy - syx).atan2(sxx + syy);
    let rot = glam::DVec2::from_angle(theta);
    let t = pr - rot.rotate(pe);
    Pose2::new(t.x, t.y, theta)
}

impl Stats {
    /// Writes `rmse_<unit>`, `mean_<unit>`, `median_<unit>`, `std_<unit>`, `min_<unit>` and
    /// `max_<unit>` into `map`.
    fn write_with_unit<M: SerializeMap>(&self, map: &mut M, unit: &str) -> Result<(), M::Error> {
        let values = [
            ("rmse", self.rmse),
            ("mean", self.mean),
            ("median", self.median),
            ("std", self.std),
            ("min", self.min),
            ("max", self.max),
        ];
        for (name, value) in values {
            map.serialize_entry(&format!("{name}_{unit}"), &value)?;
        }
        Ok(())
    }
}

/// [`Stats`] serialised with `unit` in its keys, and its `count`.
struct WithUnit<'a>(&'a Stats, &'static str);

impl Serialize for WithUnit<'_> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut map = serializer.serialize_map(Some(7))?;
        self.0.write_with_unit(&mut map, self.1)?;
        map.serialize_entry("count", &self.0.count)?;
        map.end()
    }
}

/// APE of an estimate against a reference. Serialised flat, metres in every key:
/// `{"rmse_m", "mean_m", "median_m", "std_m", "min_m", "max_m", "pairs", "alignment"}`.
#[derive(Debug, Clone, PartialEq)]
pub struct Ape {
    /// Translation error statistics after alignment, metres.
    pub stats: Stats,
    /// The alignment applied (`reference_from_estimate`).
    pub alignment: Pose2,
    /// Pose pairs used.
    pub pairs: usize,
}

/// APE with (`align`) or without SE(2) alignment.
pub fn ape(estimate: &Trajectory, reference: &Trajectory, max_dt_ns: i64, align: bool) -> Ape {
    let pairs = associate(estimate, reference, max_dt_ns);
    let alignment = if align {
        umeyama_se2(&pairs)
    } else {
        Pose2::IDENTITY
    };
    let errors: Vec<f64> = pairs
        .iter()
        .map(|(e, r)| {
            alignment
                .transform_point(e.pose.translation())
                .distance(r.pose.translation())
        })
        .collect();
    Ape {
        stats: Stats::of(&errors),
        alignment,
        pairs: pairs.len(),
    }
}

impl Serialize for Ape {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut map = serializer.serialize_map(Some(8))?;
        self.stats.write_with_unit(&mut map, "m")?;
        map.serialize_entry("pairs", &self.pairs)?;
        map.serialize_entry("alignment", &self.alignment)?;
        map.end()
    }
}

/// RPE over `delta_m` of reference path. Serialised as `{"delta_m", "translation":
/// {"rmse_m", …, "count"}, "rotation": {"rmse_deg", …, "count"}}`.
#[derive(Debug, Clone, PartialEq)]
pub struct Rpe {
    /// The delta, metres of path.
    pub delta_m: f64,
    /// Translation error statistics, metres.
    pub translation: Stats,
    /// Rotation error statistics, degrees.
    pub rotation_deg: Stats,
}

impl Serialize for Rpe {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut map = serializer.serialize_map(Some(3))?;
        map.serialize_entry("delta_m", &self.delta_m)?;
        map.serialize_entry("translation", &WithUnit(&self.translation, "m"))?;
        map.serialize_entry("rotation", &WithUnit(&self.rotation_deg, "deg"))?;
        map.end()
    }
}

/// RPE by distance (module docs).
pub fn rpe(estimate: &Trajectory, reference: &Trajectory, max_dt_ns: i64, delta_m: f64) -> Rpe {
    let pairs = associate(estimate, reference, max_dt_ns);
    let mut trans = Vec::new();
    let mut rot = Vec::new();
    let mut i = 0;
    while i < pairs.len() {
        let mut travelled = 0.0;
        let mut j = i;
        while j + 1 < pairs.len() && travelled < delta_m {
            travelled += pairs[j]
                .1
                .pose
                .translation()
                .distance(pairs[j + 1].1.pose.translation());
            j += 1;
        }
        if travelled < delta_m {
            break;
        }
        let q = pairs[i].1.pose.inverse() * pairs[j].1.pose;
        let p = pairs[i].0.pose.inverse() * pairs[j].0.pose;
        let e = q.inverse() * p;
        trans.push(e.translation().length());
        rot.push(e.theta_rad.abs().to_degrees());
        i = j;
    }
    Rpe {
        delta_m,
        translation: Stats::of(&trans),
        rotation_deg: Stats::of(&rot),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 10 ms, nanoseconds.
    const MS_10: i64 = 10_000_000;

    fn wiggle(n: usize) -> Trajectory {
        Trajectory {
            poses: (0..n)
                .map(|i| {
                    let s = i as f64 * 0.1;
                    Stamped {
                        t_ns: i as i64 * 100_000_000,
                        pose: Pose2::new(s.cos() * 3.0 + s, (2.0 * s).sin(), 0.3 * s),
                    }
                })
                .collect(),
        }
    }

    #[test]
    fn ape_of_identical_trajectories_is_zero() {
        let t = wiggle(200);
        let a = ape(&t, &t, MS_10, true);
        assert_eq!(a.pairs, 200);
        assert!(a.stats.rmse < 1e-12 && a.stats.max < 1e-12);
    }

    #[test]
    fn a_rigidly_moved_trajectory_has_zero_aligned_ape_and_its_offset_unaligned() {
        let reference = wiggle(200);
        let moved = Pose2::new(3.0, -1.5, 0.7);
        let estimate = Trajectory {
            poses: reference
                .poses
                .iter()
                .map(|s| Stamped {
                    t_ns: s.t_ns + 2_000_000,
                    pose: moved * s.pose,
                })
                .collect(),
        };
        let aligned = ape(&estimate, &reference, MS_10, true);
        assert!(aligned.stats.rmse < 1e-9, "{:?}", aligned.stats);
        let recovered = aligned.alignment * moved;
        assert!(recovered.translation().length() < 1e-9 && recovered.theta_rad.abs() < 1e-12);
        // Unaligned, a pure translation offset is the error of every pose.
        let shifted = Trajectory {
            poses: reference
                .poses
                .iter()
                .map(|s| Stamped {
                    t_ns: s.t_ns,
                    pose: Pose2::new(s.pose.x_m + 0.3, s.pose.y_m - 0.4, s.pose.theta_rad),
                })
                .collect(),
        };
        let raw = ape(&shifted, &reference, MS_10, false);
        assert!((raw.stats.mean - 0.5).abs() < 1e-12 && (raw.stats.std).abs() < 1e-12);
    }

    #[test]
    fn stats_follow_numpy_conventions() {
        let s = Stats::of(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(s.median, 2.5);
        assert!((s.std - 1.118_033_988_749_895).abs() < 1e-12);
        assert!((s.rmse - 7.5f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn association_respects_the_tolerance() {
        let a = wiggle(10);
        let mut b = wiggle(10);
        for p in &mut b.poses {
            p.t_ns += 20_000_000;
        }
        assert!(associate(&a, &b, 10_000_000).is_empty());
        assert_eq!(associate(&a, &b, 30_000_000).len(), 10);
    }

    #[test]
    fn rpe_of_a_drifting_estimate_measures_the_drift() {
        // Reference: straight line at 0.1 m per pose; estimate stretched by 1 %.
        let reference = Trajectory {
            poses: (0..101)
                .map(|i| Stamped {
                    t_ns: i * 1_000_000_000,
                    pose: Pose2::new(i as f64 * 0.1, 0.0, 0.0),
                })
                .collect(),
        };
        let estimate = Trajectory {
            poses: (0..101)
                .map(|i| Stamped {
                    t_ns: i * 1_000_000_000,
                    pose: Pose2::new(i as f64 * 0.101, 0.0, 0.0),
                })
                .collect(),
        };
        let r = rpe(&estimate, &reference, MS_10, 1.0);
        assert_eq!(r.translation.count, 10);
        assert!(
            (r.translation.mean - 0.01).abs() < 1e-9,
            "{:?}",
            r.translation
        );
    }
}
