//! Planar scans for the SLAM: from raw LiDAR scans, from any range-azimuth heatmap, from
//! CARMEN logs — and the voxel filter that thins them.

use glam::DVec2;
use sensors::grid::Heatmap;
use sensors::lidar::LaserScan;
use sim::Pose2;

/// One scan: points in the sensor frame at a time, with the odometry pose then (if any).
#[derive(Debug, Clone, PartialEq)]
pub struct Scan {
    /// Time, nanoseconds (since the Unix epoch for corpora and logs).
    pub t_ns: i64,
    /// Returns, sensor frame, metres.
    pub points: Vec<DVec2>,
    /// Wheel odometry of the sensor at `t_ns` (`odom_from_sensor`), if recorded.
    pub odometry: Option<Pose2>,
}

impl Scan {
    /// The time in seconds (what the motion model works in).
    pub fn t_s(&self) -> f64 {
        self.t_ns as f64 * 1e-9
    }
}

/// Points of a raw scan with finite ranges in [`min_m`, `max_m`].
pub fn points_of_laser_scan(scan: &LaserScan, min_m: f64, max_m: f64) -> Vec<DVec2> {
    scan.ranges_m
        .iter()
        .enumerate()
        .filter(|(_, r)| r.is_finite() && **r >= min_m && **r <= max_m)
        .map(|(k, &r)| DVec2::from_angle(scan.angle_min_rad + k as f64 * scan.angle_step_rad) * r)
        .collect()
}

/// Threshold on heatmap values above which a column's peak counts as a return.
pub const HEATMAP_THRESHOLD: f32 = 0.35;

/// Points of a heatmap: per azimuth column, the strongest cell if it exceeds `threshold`,
/// its range refined to a fraction of a bin by the parabola through it and its neighbours,
/// its bearing the column's centre. The parabola reads a lone Gaussian spot (σ 0.6 bins, as
/// the LiDAR heatmap renders a return) up to an eighth of a bin towards the cell's centre;
/// a column's peak is the upper envelope of the spots of the beams in and beside it, which
/// no one-spot fit reads exactly.
///
/// A column without a return yields nothing, not free space (Cartographer inserts rays
/// without a return as misses, `missing_data_ray_length`).
/// History: docs/tuning-history.md#peak-refinement, docs/tuning-history.md#missing-returns.
pub fn points_of_heatmap(h: &Heatmap, threshold: f32) -> Vec<DVec2> {
    let g = h.grid;
    let (rows, cols) = (g.range_bins as usize, g.azimuth_bins as usize);
    let mut out = Vec::with_capacity(cols);
    for j in 0..cols {
        let (mut best, mut at) = (f32::NEG_INFINITY, 0);
        for i in 0..rows {
            let v = h.at(i, j);
            if v > best {
                best = v;
                at = i;
            }
        }
        if best < threshold {
            continue;
        }
        let offset = if at > 0 && at + 1 < rows {
            let (a, b, c) = (h.at(at - 1, j), best, h.at(at + 1, j));
            let denom = a - 2.0 * b + c;
            if denom.abs() > 1e-9 {
                (0.5 * (a - c) / denom).clamp(-0.5, 0.5)
            } else {
                0.0
            }
        } else {
            0.0
        } as f64;
        let range = (at as f64 + 0.5 + offset) * g.range_step_m();
        out.push(DVec2::from_angle(g.azimuth_of(j)) * range);
    }
    out
}

/// Median bearing step between consecutive returns, radians (0 for fewer than two).
pub fn median_bearing_step_rad(points: &[DVec2]) -> f64 {
    let mut steps: Vec<f64> = points
        .windows(2)
        .map(|w| w[0].angle_to(w[1]).abs())
        .collect();
    if steps.is_empty() {
        return 0.0;
    }
    let mid = steps.len() / 2;
    *steps.select_nth_unstable_by(mid, f64::total_cmp).1
}

/// The bearing from the leftmost return to the rightmost, sensor frame, radians (0 for fewer
/// than two): a scan's field of view as its returns show it.
pub fn bearing_span_rad(points: &[DVec2]) -> f64 {
    let bearings = points.iter().map(|p| p.y.atan2(p.x));
    let (lo, hi) = bearings.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), b| {
        (lo.min(b), hi.max(b))
    });
    if hi > lo { hi - lo } else { 0.0 }
}

/// Fills the gap between consecutive returns (sensor frame, in beam order) that lie on one
/// surface with points every `step_m` or closer, so that a sparse scan marks the whole
/// surface when it is inserted into a map.
///
/// A heatmap gives one return per azimuth column (~25 cm apart on a wall seen at grazing
/// incidence 4 m away); inserted as they are, they make the map's walls a comb of hit cells
/// fixed to the column pattern, at whose teeth a later scan fits best at no motion. Two
/// returns are joined when they are at most `max_gap_m` apart and their segment makes at
/// least `min_angle_rad` with the beam through its midpoint (a segment along the beam is a
/// jump in depth, from an object's edge to what lies behind it, not a surface).
/// History: docs/tuning-history.md#densify.
pub fn densify(points: &[DVec2], max_gap_m: f64, min_angle_rad: f64, step_m: f64) -> Vec<DVec2> {
    let mut out = Vec::with_capacity(points.len() * 2);
    for (k, &p) in points.iter().enumerate() {
        out.push(p);
        let Some(&q) = points.get(k + 1) else {
            break;
        };
        let d = q - p;
        let length = d.length();
        if length <= step_m || length > max_gap_m {
            continue;
        }
        let beam = (p + q).normalize_or_zero();
        if (d / length).perp_dot(beam).abs() < min_angle_rad.sin() {
            continue;
        }
        let n = (length / step_m).ceil() as usize;
        out.extend((1..n).map(|i| p + d * (i as f64 / n as f64)));
    }
    out
}

/// Returns within this of a return make the surface around it ([`fixed_direction`]): on a
/// wall at 5 m seen at grazing incidence, a 100° / 128-column heatmap's returns are
/// ~0.25–0.3 m apart ([`densify`]), so a wall there still has a neighbour or two.
const SURFACE_RADIUS_M: f64 = 0.4;
/// A surface is flat when its returns' lesser principal variance is at most this fraction
/// of the greater (a straight wall's range noise across it against its length along it).
const FLATNESS: f64 = 0.05;

/// Principal axes of a symmetric 2 × 2 matrix [[xx, xy], [xy, yy]]: its greater and lesser
/// eigenvalues and the unit eigenvector of the greater.
fn principal_axes(xx: f64, xy: f64, yy: f64) -> (f64, f64, DVec2) {
    let mean = 0.5 * (xx + yy);
    let spread = (0.25 * (xx - yy) * (xx - yy) + xy * xy).sqrt();
    let major = DVec2::from_angle(0.5 * (2.0 * xy).atan2(xx - yy));
    (mean + spread, mean - spread, major)
}

/// The direction (sensor frame, a unit vector) in which `points` fix a translation, when they fix
/// the direction across it less than `ratio` as well — a corridor's walls fix the robot across the
/// corridor and nothing along it; `None` when they fix both. Each return fixes the translation
/// along its surface's normal n (the lesser principal axis of the returns within 0.4 m of it, where
/// they make a flat surface: the lesser principal variance at most 5 % of the greater), and the
/// scan by the information Σ n nᵀ (the point-to-line ICP's translational information); a return on
/// no flat surface (a corner, a post, clutter) fixes both directions alike, ½ I, and one with fewer
/// than two returns near it nothing. The ends of a wall (a doorway's edges) fix nothing here: seen
/// at grazing incidence 3–4 m ahead, as the hallway's are at its start, a 100° / 128-column heatmap
/// places them only to the ~0.2 m between its columns there.
pub fn fixed_direction(points: &[DVec2], ratio: f64) -> Option<DVec2> {
    let (mut ixx, mut ixy, mut iyy) = (0.0, 0.0, 0.0);
    for &p in points {
        // Two passes over the neighbours (mean, then spread) rather than a list of them: this
        // runs for every sparse scan without odometry.
        let near = || {
            points
                .iter()
                .filter(move |q| q.distance(p) <= SURFACE_RADIUS_M)
        };
        let (count, sum) = near().fold((0usize, DVec2::ZERO), |(n, s), &q| (n + 1, s + q));
        if count < 3 {
            continue;
        }
        let mean = sum / count as f64;
        let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
        for q in near() {
            let d = *q - mean;
            sxx += d.x * d.x;
            sxy += d.x * d.y;
            syy += d.y * d.y;
        }
        let (greater, lesser, along) = principal_axes(sxx, sxy, syy);
        if greater > 0.0 && lesser <= FLATNESS * greater {
            let n = along.perp();
            ixx += n.x * n.x;
            ixy += n.x * n.y;
            iyy += n.y * n.y;
        } else {
            ixx += 0.5;
            iyy += 0.5;
        }
    }
    let (greater, lesser, fixed) = principal_axes(ixx, ixy, iyy);
    (greater > 0.0 && lesser < ratio * greater).then_some(fixed)
}

/// Keeps one point per `cell_m` square cell (the one nearest the cell's centre), in a
/// deterministic order — Cartographer's voxel filter in 2D.
pub fn voxel_filter(points: &[DVec2], cell_m: f64) -> Vec<DVec2> {
    let mut cells: Vec<((i64, i64), f64, DVec2)> = points
        .iter()
        .map(|&p| {
            let key = ((p.x / cell_m).floor() as i64, (p.y / cell_m).floor() as i64);
            let centre = DVec2::new((key.0 as f64 + 0.5) * cell_m, (key.1 as f64 + 0.5) * cell_m);
            (key, p.distance_squared(centre), p)
        })
        .collect();
    cells.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
    cells.dedup_by(|b, a| a.0 == b.0);
    cells.into_iter().map(|(_, _, p)| p).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use sensors::grid::Grid;

    #[test]
    fn heatmap_peaks_become_points_at_sub_bin_range() {
        let grid = Grid::default();
        let mut h = Heatmap::zeros(grid);
        let (range, az) = (2.513, 10f64.to_radians());
        h.splat_max(range, az, (0.6, 0.6), 1.0);
        let pts = points_of_heatmap(&h, HEATMAP_THRESHOLD);
        assert!(!pts.is_empty());
        let j = grid.azimuth_bin(az).expect("inside");
        let p = pts
            .iter()
            .min_by(|a, b| {
                (a.y.atan2(a.x) - grid.azimuth_of(j))
                    .abs()
                    .total_cmp(&(b.y.atan2(b.x) - grid.azimuth_of(j)).abs())
            })
            .expect("a point");
        assert!((p.length() - range).abs() < 0.01, "{}", p.length());
    }

    #[test]
    fn densify_fills_a_surface_but_not_a_depth_jump() {
        // A wall 1 m to the left seen at grazing incidence (returns 0.21 m apart), then a
        // short jump along the beam to a wall behind, then a gap wider than the limit.
        let pts = [
            DVec2::new(3.0, 1.0),
            DVec2::new(3.21, 1.0),
            DVec2::new(3.21 * 1.05, 1.05),
            DVec2::new(6.0, 1.05),
        ];
        let out = densify(&pts, 0.3, 8f64.to_radians(), 0.025);
        // 0.21 m in steps of at most 0.025 m: 9 steps, 8 points inside the first segment;
        // none in the jump (0.17 m, along the beam) or the gap (2.6 m).
        assert_eq!(out.len(), pts.len() + 8);
        assert_eq!(out[0], pts[0]);
        for (i, q) in out[1..9].iter().enumerate() {
            let expected = 3.0 + 0.21 * (i + 1) as f64 / 9.0;
            assert!(
                (q.y - 1.0).abs() < 1e-12 && (q.x - expected).abs() < 1e-12,
                "{q}"
            );
        }
        assert_eq!(&out[9..], &pts[1..]);
    }

    /// Returns 0.05 m apart along the segment from `a` to `b`.
    fn segment(a: DVec2, b: DVec2) -> impl Iterator<Item = DVec2> {
        let n = (a.distance(b) / 0.05).round() as usize;
        (0..=n).map(move |i| a.lerp(b, i as f64 / n as f64))
    }

    #[test]
    fn a_corridor_fixes_the_translation_only_across_it() {
        // Two walls 1 m either side, slanted 30° in the sensor frame, with a doorway in one
        // and a lone return far down the corridor.
        let along = DVec2::from_angle(30f64.to_radians());
        let across = along.perp();
        let wall = |offset: f64, from: f64, to: f64| {
            segment(across * offset + along * from, across * offset + along * to)
        };
        let mut corridor: Vec<DVec2> = wall(1.0, 0.5, 2.0)
            .chain(wall(1.0, 3.0, 4.5))
            .chain(wall(-1.0, 0.5, 4.5))
            .collect();
        corridor.push(along * 6.0);
        let fixed = fixed_direction(&corridor, 0.04).expect("degenerate along the corridor");
        assert!(fixed.dot(across).abs() > 0.999, "{fixed}");
        // An end wall across the corridor fixes the way along it too.
        let mut closed = corridor.clone();
        closed.extend(segment(
            along * 4.5 + across * 0.9,
            along * 4.5 - across * 0.9,
        ));
        assert_eq!(fixed_direction(&closed, 0.04), None);
        // So do a few returns on no flat surface (a post's six: ½ I each); one post against
        // some 140 wall returns is below 4 %, five are above.
        let post = |c: DVec2| (0..6).map(move |k| c + DVec2::from_angle(k as f64 * 0.5) * 0.1);
        let mut with_posts = corridor.clone();
        with_posts.extend(post(along * 2.5));
        assert!(fixed_direction(&with_posts, 0.04).is_some());
        with_posts.extend((0..4).flat_map(|k| post(along * (1.0 + k as f64))));
        assert_eq!(fixed_direction(&with_posts, 0.04), None);
        // Returns too far apart to make a surface count for nothing.
        let sparse: Vec<DVec2> = (0..10)
            .map(|k| DVec2::new(k as f64, 0.3 * k as f64))
            .collect();
        assert_eq!(fixed_direction(&sparse, 0.04), None);
        assert_eq!(fixed_direction(&[], 0.04), None);
    }

    #[test]
    fn median_bearing_step_of_a_fan() {
        let fan: Vec<DVec2> = (0..50)
            .map(|k| DVec2::from_angle((k as f64 * 0.75).to_radians()) * (1.0 + k as f64 * 0.1))
            .collect();
        assert!((median_bearing_step_rad(&fan) - 0.75f64.to_radians()).abs() < 1e-12);
        assert_eq!(median_bearing_step_rad(&fan[..1]), 0.0);
    }

    #[test]
    fn voxel_filter_keeps_one_point_per_cell() {
        let pts: Vec<DVec2> = (0..100)
            .map(|i| DVec2::new(i as f64 * 0.001, 0.0))
            .collect();
        let kept = voxel_filter(&pts, 0.05);
        assert_eq!(kept.len(), 2);
        assert_eq!(voxel_filter(&pts, 0.05), kept);
    }
}
