//! Absolute and relative pose error, with the evo tool's conventions.
//!
//! - Association (evo's `sync.associate_trajectories`, nearest time): each pose of the
//!   trajectory with fewer poses (the estimate when both have as many) is paired with the
//!   pose of the other nearest in time, the earlier of two equally near, if within
//!   `max_dt_ns` (evo's `--t_max_diff`, default 0.01 s); a pose of the longer one may serve
//!   twice.
//! - Alignment: the planar case of Umeyama, "Least-squares estimation of transformation
//!   parameters between two point patterns", IEEE T-PAMI 13(4), 1991: the rotation angle is
//!   atan2 of the cross-covariance's antisymmetric and symmetric parts; with scale (evo's
//!   `--correct_scale`), s = √((Sxx + Syy)² + (Sxy − Syx)²) / Σ‖p − p̄‖², the estimate scaled
//!   about the origin before the rigid part.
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

/// Pairs of (estimate, reference) poses at most `max_dt_ns` apart in time, in the time order
/// of the shorter trajectory (module docs).
pub fn associate(
    estimate: &Trajectory,
    reference: &Trajectory,
    max_dt_ns: i64,
) -> Vec<(Stamped, Stamped)> {
    let reference_shorter = estimate.poses.len() > reference.poses.len();
    let (short, long) = if reference_shorter {
        (&reference.poses, &estimate.poses)
    } else {
        (&estimate.poses, &reference.poses)
    };
    let sorted = long.windows(2).all(|w| w[0].t_ns <= w[1].t_ns);
    let max_dt = max_dt_ns.unsigned_abs();
    let mut pairs = Vec::with_capacity(short.len());
    for a in short {
        let dt = |j: usize| long[j].t_ns.abs_diff(a.t_ns);
        // The nearest, the earlier of two equally near (evo: `searchsorted(side="right")`
        // when sorted, `argmin` otherwise).
        let nearest = if sorted {
            let k = long.partition_point(|b| b.t_ns <= a.t_ns);
            [k.checked_sub(1), (k < long.len()).then_some(k)]
                .into_iter()
                .flatten()
                .min_by_key(|&j| (dt(j), j))
        } else {
            (0..long.len()).min_by_key(|&j| (dt(j), j))
        };
        if let Some(j) = nearest.filter(|&j| dt(j) <= max_dt) {
            let b = long[j];
            pairs.push(if reference_shorter { (b, *a) } else { (*a, b) });
        }
    }
    pairs
}

/// How an estimate is aligned to its reference before its errors are measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Alignment {
    /// As it is (evo's default).
    None,
    /// The rigid transform minimising the squared position error (evo's `--align`).
    Se2,
    /// The similarity: rigid transform and scale (evo's `--align --correct_scale`).
    Se2Scale,
}

impl std::str::FromStr for Alignment {
    type Err = sim::field::UnknownName;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "none" => Ok(Alignment::None),
            "se2" => Ok(Alignment::Se2),
            "se2-scale" => Ok(Alignment::Se2Scale),
            other => Err(sim::field::UnknownName {
                what: "alignment",
                name: other.to_string(),
                known: "none, se2, se2-scale",
            }),
        }
    }
}

/// `reference_from_estimate` and the scale applied before it (1 without `with_scale`),
/// minimising the squared position error (module docs).
pub fn umeyama(pairs: &[(Stamped, Stamped)], with_scale: bool) -> (Pose2, f64) {
    let n = pairs.len().max(1) as f64;
    let (mut pe, mut pr) = (glam::DVec2::ZERO, glam::DVec2::ZERO);
    for (e, r) in pairs {
        pe += e.pose.translation();
        pr += r.pose.translation();
    }
    pe /= n;
    pr /= n;
    let (mut sxx, mut sxy, mut syx, mut syy, mut spread) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (e, r) in pairs {
        let a = e.pose.translation() - pe;
        let b = r.pose.translation() - pr;
        sxx += a.x * b.x;
        sxy += a.x * b.y;
        syx += a.y * b.x;
        syy += a.y * b.y;
        spread += a.length_squared();
    }
    let theta = (sxy - syx).atan2(sxx + syy);
    let scale = if with_scale && spread > 0.0 {
        (sxx + syy).hypot(sxy - syx) / spread
    } else {
        1.0
    };
    let rot = glam::DVec2::from_angle(theta);
    let t = pr - rot.rotate(pe * scale);
    (Pose2::new(t.x, t.y, theta), scale)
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
/// `{"rmse_m", "mean_m", "median_m", "std_m", "min_m", "max_m", "pairs", "alignment"}`, and
/// `"scale"` when the alignment corrected it.
#[derive(Debug, Clone, PartialEq)]
pub struct Ape {
    /// Translation error statistics after alignment, metres.
    pub stats: Stats,
    /// The alignment applied (`reference_from_estimate`, after [`Ape::scale`]).
    pub alignment: Pose2,
    /// The scale applied to the estimate first (1 unless [`Alignment::Se2Scale`]).
    pub scale: f64,
    /// Pose pairs used.
    pub pairs: usize,
}

/// APE with (`align`) or without SE(2) alignment.
pub fn ape(estimate: &Trajectory, reference: &Trajectory, max_dt_ns: i64, align: bool) -> Ape {
    let alignment = if align {
        Alignment::Se2
    } else {
        Alignment::None
    };
    ape_aligned(estimate, reference, max_dt_ns, alignment)
}

/// APE after `alignment` (module docs).
pub fn ape_aligned(
    estimate: &Trajectory,
    reference: &Trajectory,
    max_dt_ns: i64,
    alignment: Alignment,
) -> Ape {
    let pairs = associate(estimate, reference, max_dt_ns);
    let (transform, scale) = match alignment {
        Alignment::None => (Pose2::IDENTITY, 1.0),
        Alignment::Se2 => umeyama(&pairs, false),
        Alignment::Se2Scale => umeyama(&pairs, true),
    };
    let errors: Vec<f64> = pairs
        .iter()
        .map(|(e, r)| {
            transform
                .transform_point(e.pose.translation() * scale)
                .distance(r.pose.translation())
        })
        .collect();
    Ape {
        stats: Stats::of(&errors),
        alignment: transform,
        scale,
        pairs: pairs.len(),
    }
}

impl Serialize for Ape {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut map = serializer.serialize_map(None)?;
        self.stats.write_with_unit(&mut map, "m")?;
        map.serialize_entry("pairs", &self.pairs)?;
        map.serialize_entry("alignment", &self.alignment)?;
        if self.scale != 1.0 {
            map.serialize_entry("scale", &self.scale)?;
        }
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
    fn a_scaled_and_moved_trajectory_has_zero_ape_with_scale_correction_only() {
        let reference = wiggle(200);
        let moved = Pose2::new(-2.0, 0.5, -1.1);
        let estimate = Trajectory {
            poses: reference
                .poses
                .iter()
                .map(|s| Stamped {
                    t_ns: s.t_ns,
                    pose: {
                        let p = moved * s.pose;
                        Pose2::new(0.8 * p.x_m, 0.8 * p.y_m, p.theta_rad)
                    },
                })
                .collect(),
        };
        let scaled = ape_aligned(&estimate, &reference, MS_10, Alignment::Se2Scale);
        assert!(scaled.stats.rmse < 1e-9, "{:?}", scaled.stats);
        assert!((scaled.scale - 1.25).abs() < 1e-12, "{}", scaled.scale);
        let rigid = ape_aligned(&estimate, &reference, MS_10, Alignment::Se2);
        assert!(
            rigid.stats.rmse > 0.1 && rigid.scale == 1.0,
            "{:?}",
            rigid.stats
        );
        assert!("se2-scale".parse::<Alignment>() == Ok(Alignment::Se2Scale));
        let e = "sim3".parse::<Alignment>().expect_err("unknown");
        assert!(e.to_string().contains("none, se2, se2-scale"), "{e}");
    }

    #[test]
    fn association_pairs_the_shorter_with_its_nearest_the_earlier_on_a_tie() {
        let at = |ts: &[i64]| Trajectory {
            poses: ts
                .iter()
                .map(|&t| Stamped {
                    t_ns: t,
                    pose: Pose2::new(t as f64, 0.0, 0.0),
                })
                .collect(),
        };
        // The estimate is shorter: each of its poses takes its nearest reference pose, 10
        // and 20 equally near 15 (the earlier wins), and 21 serves twice.
        let est = at(&[15, 21, 22]);
        let reference = at(&[10, 20, 21, 40]);
        let pairs = associate(&est, &reference, 5);
        let times: Vec<(i64, i64)> = pairs.iter().map(|(e, r)| (e.t_ns, r.t_ns)).collect();
        assert_eq!(times, [(15, 10), (21, 21), (22, 21)]);
        // Swapped, the reference is the shorter and leads: the same pairs, (estimate,
        // reference) swapped.
        let pairs = associate(&reference, &est, 5);
        let times: Vec<(i64, i64)> = pairs.iter().map(|(e, r)| (e.t_ns, r.t_ns)).collect();
        assert_eq!(times, [(10, 15), (21, 21), (21, 22)]);
        // Of equal length, the estimate leads.
        let pairs = associate(&at(&[15, 30]), &at(&[10, 20]), 5);
        assert_eq!(pairs.len(), 1);
        assert_eq!((pairs[0].0.t_ns, pairs[0].1.t_ns), (15, 10));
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
