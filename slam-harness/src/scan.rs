//! Planar scans for the SLAM: from raw LiDAR scans, from any range-azimuth heatmap, from
//! CARMEN logs — and the voxel filter that thins them.

use glam::DVec2;
use sensors::grid::Heatmap;
use sensors::lidar::LaserScan;
use sim::Pose2;

/// One scan: points in the sensor frame at a time, with the odometry pose then (if any).
#[derive(Debug, Clone, PartialEq)]
pub struct Scan {
    /// Time, seconds.
    pub t_s: f64,
    /// Returns, sensor frame, metres.
    pub points: Vec<DVec2>,
    /// Wheel odometry of the sensor at `t_s` (`odom_from_sensor`), if recorded.
    pub odometry: Option<Pose2>,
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
/// its range refined to a fraction of a bin by the parabola through it and its neighbours.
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
    fn voxel_filter_keeps_one_point_per_cell() {
        let pts: Vec<DVec2> = (0..100)
            .map(|i| DVec2::new(i as f64 * 0.001, 0.0))
            .collect();
        let kept = voxel_filter(&pts, 0.05);
        assert_eq!(kept.len(), 2);
        assert_eq!(voxel_filter(&pts, 0.05), kept);
    }
}
