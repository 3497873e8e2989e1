//! Occupancy maps: export for ROS `map_server`, the reference map of a world, and map IoU
//! after alignment.
//!
//! IoU compares occupied cells: |A ∩ B| / |A ∪ B| on a common lattice, after the rotation and
//! translation that maximise the overlap (a search over rotations, and over translations by
//! counting coincident cells — the cross-correlation of the two occupancy images).

use crate::slam::probability_grid::ProbabilityGrid;
use glam::DVec2;
use sim::{Pose2, RayCaster};
use std::collections::HashSet;
use std::fmt::Write as _;

/// ROS `map_server` thresholds.
pub const OCCUPIED_THRESHOLD: f32 = 0.65;
/// ROS `map_server` thresholds.
pub const FREE_THRESHOLD: f32 = 0.196;

/// A map as `map_server` files: (PGM bytes, YAML text referring to `image_name`).
pub fn map_server_files(grid: &ProbabilityGrid, image_name: &str) -> (Vec<u8>, String) {
    let (w, h) = grid.size();
    let mut pgm = format!("P5\n# bindsim map\n{w} {h}\n255\n").into_bytes();
    for y in (0..h as i64).rev() {
        for x in 0..w as i64 {
            let p = grid.raw(x, y);
            pgm.push(if p == 0.0 {
                205
            } else if p >= OCCUPIED_THRESHOLD {
                0
            } else if p <= FREE_THRESHOLD {
                254
            } else {
                (254.0 * (1.0 - p)).round() as u8
            });
        }
    }
    let o = grid.origin();
    let mut yaml = String::new();
    let _ = writeln!(yaml, "image: {image_name}");
    let _ = writeln!(yaml, "resolution: {}", grid.resolution_m());
    let _ = writeln!(yaml, "origin: [{:.6}, {:.6}, 0.0]", o.x, o.y);
    let _ = writeln!(yaml, "negate: 0");
    let _ = writeln!(yaml, "occupied_thresh: {OCCUPIED_THRESHOLD}");
    let _ = writeln!(yaml, "free_thresh: {FREE_THRESHOLD}");
    (pgm, yaml)
}

/// Occupied cells of a grid, as world positions of their centres.
pub fn occupied_points(grid: &ProbabilityGrid) -> Vec<DVec2> {
    grid.known_cells()
        .filter(|&(_, _, p)| p >= OCCUPIED_THRESHOLD)
        .map(|(x, y, _)| grid.centre_of(x, y))
        .collect()
}

/// Occupied cells of a ROS map (`map_server` thresholds applied when it was read), as
/// positions of their centres in the map's frame.
pub fn occupied_points_of_map(map: &sim::occupancy_map::OccupancyMap) -> Vec<DVec2> {
    let mut points = Vec::new();
    for j in 0..map.height {
        for i in 0..map.width {
            if map.cells[j * map.width + i] == sim::occupancy_map::Cell::Occupied {
                points.push(map.world_from_cells(DVec2::new(i as f64 + 0.5, j as f64 + 0.5)));
            }
        }
    }
    points
}

/// The reference map of a world without a run's ground truth: its static surfaces (actors
/// left out) seen within `max_range_m` from its own route, driven (seeded by `seed`) and
/// sampled every half second; and the robot's start pose, where a SLAM's map frame begins
/// (REP 105: `map` and `odom` coincide with `base_link` at the start).
pub fn world_reference(
    world: &sim::World,
    seed: u64,
    max_range_m: f64,
    route: Option<&[Pose2]>,
) -> (Vec<DVec2>, Pose2) {
    let mut w = world.clone();
    w.actors.clear();
    let start = w.robot.start;
    let mut s = sim::Simulator::new(w, sim::SimConfig::default(), seed);
    let poses = match route {
        Some(poses) => poses.to_vec(),
        None => {
            let mut poses = vec![s.world_from_robot()];
            // At most a day of route (a world's drive is limited to that).
            let (step_ns, end_ns) = (500_000_000i64, 86_400_000_000_000i64);
            let mut t = 0;
            while !s.is_done() && t < end_ns {
                t += step_ns;
                s.advance_to(t);
                poses.push(s.world_from_robot());
            }
            poses
        }
    };
    (reference_points(&s.scene(), &poses, max_range_m), start)
}

/// A trajectory's poses at least half a second apart: a route to see a world from.
pub fn route_poses(t: &crate::io::trajectory::Trajectory) -> Vec<Pose2> {
    let mut out: Vec<Pose2> = Vec::new();
    let mut last = i64::MIN;
    for p in &t.poses {
        if p.t_ns.saturating_sub(last) >= 500_000_000 {
            out.push(p.pose);
            last = p.t_ns;
        }
    }
    out
}

/// IoU of the ROS map at `yaml` with `world` seen from `route`, searched around the world's
/// start pose and refined below the cell (what `bindsim map-iou --world` reports).
pub fn map_iou_against_world(
    yaml: &std::path::Path,
    world: &sim::World,
    seed: u64,
    route: Option<&[Pose2]>,
) -> Result<Iou, sim::WorldFileError> {
    let map = sim::occupancy_map::map_server::read_map(yaml)?;
    let points = occupied_points_of_map(&map);
    let (reference, start) = world_reference(world, seed, REFERENCE_RANGE_M, route);
    Ok(map_iou(&points, &reference, map.resolution_m, start))
}

/// The IoU of a map's occupied `points` with `reference`, the best within ±2° and ±0.25 m of
/// `initial`, refined below the cell ([`iou_refined`]): how `map-iou` and external SLAMs'
/// maps are scored.
pub fn map_iou(points: &[DVec2], reference: &[DVec2], resolution_m: f64, initial: Pose2) -> Iou {
    iou_refined(
        points,
        reference,
        resolution_m,
        initial,
        2f64.to_radians(),
        0.25,
    )
}

/// The range a reference map's surfaces are seen within, metres: the UST-20LX's 20 m.
pub const REFERENCE_RANGE_M: f64 = 20.0;

/// Surfaces of the world seen from `poses` (sensor poses), as hit points: the reference map.
pub fn reference_points(scene: &dyn RayCaster, poses: &[Pose2], max_range_m: f64) -> Vec<DVec2> {
    let mut out = Vec::new();
    for pose in poses {
        for k in 0..1440 {
            let dir = DVec2::from_angle(pose.theta_rad + k as f64 * std::f64::consts::TAU / 1440.0);
            if let Some(hit) = scene.cast_ray(pose.translation(), dir, max_range_m) {
                out.push(pose.translation() + dir * hit.range_m);
            }
        }
    }
    out
}

fn lattice(points: &[DVec2], resolution_m: f64) -> HashSet<(i64, i64)> {
    points
        .iter()
        .map(|p| {
            (
                (p.x / resolution_m).floor() as i64,
                (p.y / resolution_m).floor() as i64,
            )
        })
        .collect()
}

/// The rotation by `angle_rad` about `centre`.
fn rotation_about(centre: DVec2, angle_rad: f64) -> Pose2 {
    Pose2::new(centre.x, centre.y, angle_rad) * Pose2::new(-centre.x, -centre.y, 0.0)
}

/// Intersection over union of two sets of `na` and `nb` cells sharing `inter`.
fn ratio(inter: usize, na: usize, nb: usize) -> f64 {
    inter as f64 / (na + nb - inter) as f64
}

/// The best alignment found and the IoU there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Iou {
    /// Intersection over union of occupied cells.
    pub iou: f64,
    /// The transform applied to the first map (`b_from_a`).
    pub b_from_a: Pose2,
}

/// [`iou`], then refined below the lattice: from the best alignment found, rotations within
/// ±0.25° in steps of 1/16° and translations within ±half a cell in tenths of a cell. For a
/// map whose frame is known only roughly (a world's start pose), where the whole-cell search
/// leaves up to half a cell of misalignment.
pub fn iou_refined(
    a: &[DVec2],
    b: &[DVec2],
    resolution_m: f64,
    initial: Pose2,
    max_angle_rad: f64,
    max_shift_m: f64,
) -> Iou {
    let coarse = iou(a, b, resolution_m, initial, max_angle_rad, max_shift_m);
    let lb = lattice(b, resolution_m);
    if a.is_empty() || lb.is_empty() {
        return coarse;
    }
    let centroid = a.iter().copied().sum::<DVec2>() / a.len() as f64;
    let mut best = coarse;
    for k in -4..=4 {
        let rot = rotation_about(centroid, (k as f64 / 16.0).to_radians());
        for dy in -5..=5 {
            for dx in -5..=5 {
                let d = Pose2::new(
                    dx as f64 * resolution_m / 10.0,
                    dy as f64 * resolution_m / 10.0,
                    0.0,
                );
                let transform = d * coarse.b_from_a * rot;
                let moved: Vec<DVec2> = a.iter().map(|&p| transform.transform_point(p)).collect();
                let la = lattice(&moved, resolution_m);
                let inter = la.iter().filter(|c| lb.contains(c)).count();
                let iou = ratio(inter, la.len(), lb.len());
                if iou > best.iou {
                    best = Iou {
                        iou,
                        b_from_a: transform,
                    };
                }
            }
        }
    }
    best
}

/// IoU of two occupied-cell sets (world points) on a lattice of `resolution_m`, maximised over
/// rotations within ±`max_angle_rad` of `initial` and translations within ±`max_shift_m`.
pub fn iou(
    a: &[DVec2],
    b: &[DVec2],
    resolution_m: f64,
    initial: Pose2,
    max_angle_rad: f64,
    max_shift_m: f64,
) -> Iou {
    let lb = lattice(b, resolution_m);
    if a.is_empty() || lb.is_empty() {
        return Iou {
            iou: 0.0,
            b_from_a: initial,
        };
    }
    let centroid = a.iter().copied().sum::<DVec2>() / a.len() as f64;
    let shift = (max_shift_m / resolution_m).round() as i64;
    let angle_step = 0.25f64.to_radians();
    let n_angles = (max_angle_rad / angle_step).round() as i64;
    let mut best = (0usize, Pose2::IDENTITY, 0usize);
    // Smallest rotations first, so ties keep the simplest alignment.
    let angles = std::iter::once(0).chain((1..=n_angles).flat_map(|k| [-k, k]));
    for k in angles {
        // Rotate about the centroid, then apply the initial transform.
        let rot = rotation_about(centroid, k as f64 * angle_step);
        let moved: Vec<DVec2> = a
            .iter()
            .map(|&p| (initial * rot).transform_point(p))
            .collect();
        let la = lattice(&moved, resolution_m);
        for dy in -shift..=shift {
            for dx in -shift..=shift {
                let hits = la
                    .iter()
                    .filter(|&&(x, y)| lb.contains(&(x + dx, y + dy)))
                    .count();
                if hits > best.0 {
                    let d = Pose2::new(dx as f64 * resolution_m, dy as f64 * resolution_m, 0.0);
                    best = (hits, d * initial * rot, la.len());
                }
            }
        }
    }
    let (inter, transform, na) = best;
    Iou {
        iou: ratio(inter, na, lb.len()),
        b_from_a: transform,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn room(res: f64) -> Vec<DVec2> {
        let mut pts = Vec::new();
        for i in 0..80 {
            let s = i as f64 * res;
            pts.push(DVec2::new(s, 0.0));
            pts.push(DVec2::new(0.0, s));
            pts.push(DVec2::new(s, 3.0));
            pts.push(DVec2::new(1.5 + 0.3 * (s * 2.0).sin(), s));
        }
        pts.iter()
            .map(|p| (*p / res).floor() * res + res * 0.5)
            .collect()
    }

    #[test]
    fn iou_of_a_map_with_itself_is_one() {
        let m = room(0.05);
        let r = iou(&m, &m, 0.05, Pose2::IDENTITY, 0.0, 0.2);
        assert_eq!(r.iou, 1.0);
    }

    #[test]
    fn iou_of_a_shifted_copy_is_one_after_alignment() {
        let m = room(0.05);
        let shifted: Vec<DVec2> = m.iter().map(|p| *p + DVec2::new(0.35, -0.2)).collect();
        let unaligned = iou(&m, &shifted, 0.05, Pose2::IDENTITY, 0.0, 0.0);
        assert!(unaligned.iou < 0.2, "{}", unaligned.iou);
        let aligned = iou(&m, &shifted, 0.05, Pose2::IDENTITY, 1f64.to_radians(), 0.5);
        assert_eq!(aligned.iou, 1.0, "{aligned:?}");
        assert!(
            (aligned.b_from_a.x_m - 0.35).abs() < 1e-9 && (aligned.b_from_a.y_m + 0.2).abs() < 1e-9,
            "{aligned:?}"
        );
    }

    #[test]
    fn pgm_has_ros_values_and_yaml_the_origin() {
        let mut g = ProbabilityGrid::new(0.05, DVec2::ZERO);
        for _ in 0..100 {
            g.insert(DVec2::ZERO, &[DVec2::new(1.0, 0.0)]);
        }
        let (pgm, yaml) = map_server_files(&g, "map.pgm");
        assert!(pgm.starts_with(b"P5\n"));
        assert!(pgm.contains(&0) && pgm.contains(&254) && pgm.contains(&205));
        assert!(yaml.contains("resolution: 0.05") && yaml.contains("image: map.pgm"));
    }
}
