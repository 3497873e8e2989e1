//! Worlds from occupancy-grid maps: the ROS map_server format that slam_toolbox, Cartographer,
//! GMapping and `bindsim slam` write.
//!
//! The contours of the cells that are not free ([`contour`]), simplified to a stated
//! tolerance, become outlines ([`Shape::Outline`]: one face each segment, on the free side), so
//! a building mapped by any 2D SLAM drives like a hand-written world. Unknown cells, and
//! everything beyond the image, are solid by default: the robot and its sensors stay in the
//! space the map saw, however many gaps its walls have (glass, doors left open, beams that
//! never returned); [`Unknown::Open`] makes them open space instead. A robot placed by
//! default starts on the free cell farthest from anything not free.

pub mod contour;
pub mod map_server;

use crate::material::{MaterialId, MaterialTable};
use crate::pose::Pose2;
use crate::world::{Obstacle, RobotTask, Shape, Trajectory, World};
use crate::world_file::WorldFileError;
use glam::DVec2;
use map_server::GreyImage;
use std::collections::BTreeMap;
use std::path::Path;

/// Most cells a map may have (a 350 m square at 5 cm): beyond this an image is refused before
/// it is decoded into a grid.
pub const MAX_MAP_CELLS: usize = 50_000_000;

/// Material of imported walls unless a material image says otherwise.
pub const DEFAULT_MAP_MATERIAL: &str = "drywall";

/// A robot placed in a bare map explores it for this long, seconds, ...
pub const DEFAULT_EXPLORE_S: f64 = 600.0;
/// ... at this cruise speed, m/s.
pub const DEFAULT_EXPLORE_MPS: f64 = 0.5;

/// What a map cell holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cell {
    /// Occupancy above the map's `occupied_thresh`.
    Occupied,
    /// Occupancy below its `free_thresh`.
    Free,
    /// In between, or never seen.
    Unknown,
}

/// What a map's unknown cells (and the space beyond its image) are in the world.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Unknown {
    /// Solid: only the free cells are open space.
    #[default]
    Wall,
    /// Open space: only the occupied cells are solid.
    Open,
}

/// An occupancy grid in the world frame.
#[derive(Debug, Clone, PartialEq)]
pub struct OccupancyMap {
    /// Cells per row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Cell side, metres.
    pub resolution_m: f64,
    /// World position of cell (0, 0)'s lower-left corner, metres.
    pub origin_m: DVec2,
    /// Rotation of the grid about `origin_m`, radians.
    pub yaw_rad: f64,
    /// Cells row-major from the bottom row (+y up), `width` per row.
    pub cells: Vec<Cell>,
}

impl OccupancyMap {
    /// The cell at column `i`, row `j` (row 0 at the bottom); `None` outside the grid.
    pub fn cell(&self, i: i64, j: i64) -> Option<Cell> {
        (i >= 0 && j >= 0 && (i as usize) < self.width && (j as usize) < self.height)
            .then(|| self.cells[j as usize * self.width + i as usize])
    }

    /// A point in cell units (cell (i, j) spans [i, i+1] × [j, j+1]) in the world frame.
    pub fn world_from_cells(&self, p: DVec2) -> DVec2 {
        self.origin_m + DVec2::from_angle(self.yaw_rad).rotate(p * self.resolution_m)
    }

    /// The cell holding world point `p`: inverse of [`OccupancyMap::world_from_cells`].
    pub fn cell_at(&self, p: DVec2) -> (i64, i64) {
        let q = DVec2::from_angle(-self.yaw_rad).rotate(p - self.origin_m) / self.resolution_m;
        (q.x.floor() as i64, q.y.floor() as i64)
    }

    /// The solid cells' contours in the world frame, each simplified to within `tolerance_m`
    /// of the traced one (solid side on the left, first vertex not repeated). Solid are the
    /// occupied cells, and with [`Unknown::Wall`] every cell not free, out to a ring of cells
    /// around the image.
    pub fn contours_m(&self, tolerance_m: f64, unknown: Unknown) -> Vec<Vec<DVec2>> {
        let tolerance = tolerance_m / self.resolution_m;
        // Traced on the grid grown by a ring of cells (solid unless unknown is open), so the
        // free space stays closed where it meets the image's edge.
        let solid = |i: i64, j: i64| match (self.cell(i - 1, j - 1), unknown) {
            (Some(Cell::Occupied), _) => true,
            (Some(Cell::Free), _) | (_, Unknown::Open) => false,
            (_, Unknown::Wall) => true,
        };
        contour::trace(self.width + 2, self.height + 2, solid)
            .iter()
            .map(|c| {
                contour::simplify(c, tolerance)
                    .into_iter()
                    .map(|p| self.world_from_cells(p - DVec2::ONE))
                    .collect()
            })
            .collect()
    }

    /// The centre of the free cell farthest from every cell that is not free, and that
    /// distance in metres; `None` if no cell is free.
    pub fn clearest_free_point(&self) -> Option<(DVec2, f64)> {
        let (w, h) = (self.width, self.height);
        // Two-pass 3-4 chamfer distance transform (Borgefors 1986), in thirds of a cell: within
        // 8% of the Euclidean distance, enough to pick a start.
        let far = u32::MAX / 2;
        let mut d: Vec<u32> = self
            .cells
            .iter()
            .map(|&c| if c == Cell::Free { far } else { 0 })
            .collect();
        let at = |i: usize, j: usize| j * w + i;
        for j in 0..h {
            for i in 0..w {
                let mut v = d[at(i, j)];
                if v == 0 {
                    continue;
                }
                // Beyond the grid is not free.
                let edge = i == 0 || j == 0 || i + 1 == w;
                if edge {
                    v = v.min(3);
                } else {
                    v = v
                        .min(d[at(i - 1, j)] + 3)
                        .min(d[at(i, j - 1)] + 3)
                        .min(d[at(i - 1, j - 1)] + 4)
                        .min(d[at(i + 1, j - 1)] + 4);
                }
                d[at(i, j)] = v;
            }
        }
        for j in (0..h).rev() {
            for i in (0..w).rev() {
                let mut v = d[at(i, j)];
                if v == 0 {
                    continue;
                }
                let edge = j + 1 == h || i == 0 || i + 1 == w;
                if edge {
                    v = v.min(3);
                } else {
                    v = v
                        .min(d[at(i + 1, j)] + 3)
                        .min(d[at(i, j + 1)] + 3)
                        .min(d[at(i + 1, j + 1)] + 4)
                        .min(d[at(i - 1, j + 1)] + 4);
                }
                d[at(i, j)] = v;
            }
        }
        let (k, &best) = d
            .iter()
            .enumerate()
            .max_by_key(|&(k, &v)| (v, usize::MAX - k))?;
        (best > 0).then(|| {
            let centre = DVec2::new((k % w) as f64 + 0.5, (k / w) as f64 + 0.5);
            (
                self.world_from_cells(centre),
                best as f64 / 3.0 * self.resolution_m,
            )
        })
    }
}

/// How a map's walls are made.
#[derive(Debug, Clone)]
pub struct WallSpec {
    /// Material of every wall the material image does not name.
    pub material: MaterialId,
    /// Simplification tolerance, metres; `None`: one cell (the map places a wall only to
    /// within its cell).
    pub tolerance_m: Option<f64>,
    /// A grey image the size of the map's, and the material of each listed grey value.
    pub material_image: Option<(GreyImage, BTreeMap<u8, MaterialId>)>,
    /// What the unknown cells are.
    pub unknown: Unknown,
}

impl OccupancyMap {
    /// The map's outlines, labelled `{label}[k]`.
    pub fn walls(&self, spec: &WallSpec, label: &str) -> Vec<Obstacle> {
        let tolerance_m = spec.tolerance_m.unwrap_or(self.resolution_m);
        let material_at = |p: DVec2| {
            let Some((image, values)) = &spec.material_image else {
                return spec.material;
            };
            let (i, j) = self.cell_at(p);
            if i < 0 || j < 0 || i as usize >= image.width || j as usize >= image.height {
                return spec.material;
            }
            // Image rows run from the top; map rows from the bottom.
            let v = image.pixels[(image.height - 1 - j as usize) * image.width + i as usize];
            values.get(&v).copied().unwrap_or(spec.material)
        };
        walls(
            &self.contours_m(tolerance_m, spec.unknown),
            label,
            0.5 * self.resolution_m,
            material_at,
        )
    }
}

/// A world from a map_server YAML file alone: its walls in [`DEFAULT_MAP_MATERIAL`], the
/// robot exploring from the clearest free cell.
pub fn read_map_world(yaml_path: &Path) -> Result<World, WorldFileError> {
    let file = yaml_path.display().to_string();
    let fail = |field: &str, message: String| WorldFileError {
        file: file.clone(),
        line: 0,
        field: field.to_string(),
        message,
    };
    let map = map_server::read_map(yaml_path)?;
    let materials = MaterialTable::builtin();
    let material = materials
        .id(DEFAULT_MAP_MATERIAL)
        .ok_or_else(|| fail("(material)", format!("no {DEFAULT_MAP_MATERIAL}")))?;
    let spec = WallSpec {
        material,
        tolerance_m: None,
        material_image: None,
        unknown: Unknown::default(),
    };
    let obstacles = map.walls(&spec, "outlines");
    let (start, _) = map
        .clearest_free_point()
        .ok_or_else(|| fail("(image)", "no free cell to start the robot on".into()))?;
    let world = World {
        name: yaml_path
            .file_stem()
            .map_or("map".into(), |s| s.to_string_lossy().into_owned()),
        description: format!("imported from {file}"),
        materials,
        obstacles,
        actors: Vec::new(),
        robot: RobotTask {
            start: Pose2::new(start.x, start.y, 0.0),
            trajectory: Trajectory::Explore {
                duration_s: DEFAULT_EXPLORE_S,
                speed_mps: DEFAULT_EXPLORE_MPS,
            },
        },
    };
    match world.validate().into_iter().next() {
        Some(issue) => Err(fail(&issue.field, issue.message)),
        None => Ok(world),
    }
}

/// Outlines along `contours` (as [`OccupancyMap::contours_m`] gives them), labelled
/// `{label}[k]`. `material_at` names the material of the occupied side of each contour
/// segment, from a point `inside_m` inside it; a contour of one material becomes one closed
/// outline, one of several an open outline per run.
pub fn walls(
    contours: &[Vec<DVec2>],
    label: &str,
    inside_m: f64,
    material_at: impl Fn(DVec2) -> MaterialId,
) -> Vec<Obstacle> {
    let mut out = Vec::new();
    let mut push = |points: Vec<DVec2>, material: MaterialId| {
        out.push(Obstacle {
            label: format!("{label}[{}]", out.len()),
            shape: Shape::Outline { points },
            material,
        })
    };
    for c in contours {
        let n = c.len();
        let material: Vec<MaterialId> = (0..n)
            .map(|k| {
                let (a, b) = (c[k], c[(k + 1) % n]);
                let left = (b - a).perp().normalize_or_zero();
                material_at((a + b) * 0.5 + left * inside_m)
            })
            .collect();
        // Start at a change of material, if there is one.
        let Some(first) = (0..n).find(|&k| material[k] != material[(k + n - 1) % n]) else {
            let mut ring = c.clone();
            ring.push(c[0]);
            push(ring, material[0]);
            continue;
        };
        let mut run = vec![c[first]];
        for s in 0..n {
            let k = (first + s) % n;
            run.push(c[(k + 1) % n]);
            if material[(k + 1) % n] != material[k] || s + 1 == n {
                push(
                    std::mem::replace(&mut run, vec![c[(k + 1) % n]]),
                    material[k],
                );
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map(rows: &[&str], resolution_m: f64, origin_m: DVec2, yaw_rad: f64) -> OccupancyMap {
        let cells = rows
            .iter()
            .rev()
            .flat_map(|r| {
                r.bytes().map(|b| match b {
                    b'#' => Cell::Occupied,
                    b'.' => Cell::Free,
                    _ => Cell::Unknown,
                })
            })
            .collect();
        OccupancyMap {
            width: rows[0].len(),
            height: rows.len(),
            resolution_m,
            origin_m,
            yaw_rad,
            cells,
        }
    }

    #[test]
    fn contours_land_in_the_world_frame_through_resolution_origin_and_yaw() {
        let m = map(&["###", "#.#", "###"], 0.1, DVec2::new(2.0, -1.0), 0.0);
        let contours = m.contours_m(0.0, Unknown::Open);
        assert_eq!(contours.len(), 2);
        // The room's contour runs on the inner faces: x in [2.1, 2.2], y in [-0.9, -0.8].
        let hole = contours
            .iter()
            .find(|c| c.iter().all(|p| p.x > 2.05 && p.x < 2.25))
            .expect("the hole's contour");
        assert!(hole.iter().all(|p| p.y > -0.95 && p.y < -0.75), "{hole:?}");
        let turned = map(
            &["###", "#.#", "###"],
            0.1,
            DVec2::ZERO,
            std::f64::consts::FRAC_PI_2,
        );
        // A quarter turn maps cell-frame +x onto world +y.
        for p in turned.contours_m(0.0, Unknown::Open).concat() {
            assert!(p.x <= 1e-12 && p.x >= -0.3 - 1e-12 && p.y >= 0.0, "{p}");
        }
    }

    #[test]
    fn the_clearest_free_point_is_the_middle_of_the_largest_room() {
        let m = map(
            &[
                "############",
                "#...#......#",
                "#...#......#",
                "#..........#",
                "#...#......#",
                "#...#......#",
                "#...#......#",
                "############",
            ],
            1.0,
            DVec2::ZERO,
            0.0,
        );
        let (p, d) = m.clearest_free_point().expect("free cells");
        // The right room (x 5-11, y 1-7) has cells 3 from every wall; the left one none.
        assert!(
            (7.0..=9.0).contains(&p.x) && (3.0..=5.0).contains(&p.y),
            "{p}"
        );
        assert_eq!(d, 3.0);
        assert!(
            map(&["###"], 1.0, DVec2::ZERO, 0.0)
                .clearest_free_point()
                .is_none()
        );
    }

    /// A shipped world rasterised at 5 cm, written as map_server files and read back: the
    /// ranges a LiDAR measures from the same poses agree to about a cell.
    #[test]
    fn a_rasterised_world_imports_back_to_the_same_ranges() {
        use crate::raycast::RayCaster;
        use crate::simulator::{SimConfig, Simulator};
        let world = crate::world_file::load_world("lab").expect("shipped");
        let res = 0.05;
        let (lo, hi) = world.bounds();
        let (lo, hi) = (lo - 0.5, hi + 0.5);
        let (w, h) = (
            ((hi.x - lo.x) / res).ceil() as usize,
            ((hi.y - lo.y) / res).ceil() as usize,
        );
        let mut pgm = format!("P5\n{w} {h}\n255\n").into_bytes();
        for j in (0..h).rev() {
            for i in 0..w {
                let c = lo + DVec2::new(i as f64 + 0.5, j as f64 + 0.5) * res;
                let solid = world
                    .obstacles
                    .iter()
                    .any(|o| o.shape.distance(c) < 0.5 * res);
                pgm.push(if solid { 0 } else { 254 });
            }
        }
        let dir = std::env::temp_dir().join(format!("bindsim-roundtrip-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        std::fs::write(dir.join("lab.pgm"), pgm).expect("write");
        let yaml = format!(
            "image: lab.pgm\nresolution: {res}\norigin: [{}, {}, 0.0]\nnegate: 0\n\
             occupied_thresh: 0.65\nfree_thresh: 0.196\n",
            lo.x, lo.y
        );
        std::fs::write(dir.join("lab.yaml"), yaml).expect("write");
        let imported = read_map_world(&dir.join("lab.yaml")).expect("imports");
        std::fs::remove_dir_all(&dir).ok();
        assert!(imported.obstacles.len() > 5);
        let original = Simulator::new(world.clone(), SimConfig::default(), 0);
        let copy = Simulator::new(imported, SimConfig::default(), 0);
        let (a, b) = (original.scene(), copy.scene());
        let mut errors = Vec::new();
        for k in 0..6 {
            let p = world.robot.start.translation() + DVec2::new(0.3 * k as f64, 0.1);
            for r in 0..720 {
                let d = DVec2::from_angle(r as f64 * std::f64::consts::TAU / 720.0);
                if let (Some(x), Some(y)) = (a.cast_ray(p, d, 20.0), b.cast_ray(p, d, 20.0)) {
                    errors.push((x.range_m - y.range_m).abs());
                }
            }
        }
        errors.sort_by(f64::total_cmp);
        let median = errors[errors.len() / 2];
        let p90 = errors[errors.len() * 9 / 10];
        assert!(errors.len() > 3000, "{} rays hit both", errors.len());
        assert!(
            median < 0.03 && p90 < 0.1,
            "median {median} m, 90th {p90} m"
        );
    }

    /// The nearest crossing of the ray from `p` along `dir` with any contour segment.
    fn first_crossing(contours: &[Vec<DVec2>], p: DVec2, dir: DVec2) -> Option<f64> {
        contours
            .iter()
            .flat_map(|c| (0..c.len()).map(move |k| (c[k], c[(k + 1) % c.len()])))
            .filter_map(|(a, b)| {
                let e = b - a;
                let denom = dir.perp_dot(e);
                if denom.abs() < 1e-12 {
                    return None;
                }
                let t = (a - p).perp_dot(e) / denom;
                let s = (a - p).perp_dot(dir) / denom;
                (t > 0.0 && (0.0..=1.0).contains(&s)).then_some(t)
            })
            .min_by(f64::total_cmp)
    }

    #[test]
    fn unknown_cells_and_the_edge_of_the_image_close_the_free_space_unless_open() {
        // A room whose top wall has a doorway onto free cells that reach the image's edge,
        // and unknown cells below it.
        let m = map(
            &[
                "..........",
                ".####..##.",
                ".#......#.",
                ".#......#.",
                ".########.",
                "??????????",
            ],
            1.0,
            DVec2::ZERO,
            0.0,
        );
        let centre = DVec2::new(4.5, 3.0);
        let rays = (0..360).map(|k| DVec2::from_angle(k as f64 * std::f64::consts::TAU / 360.0));
        let walled = m.contours_m(0.0, Unknown::Wall);
        for dir in rays.clone() {
            let t = first_crossing(&walled, centre, dir);
            assert!(t.is_some_and(|t| t < 12.0), "{dir}: {t:?}");
        }
        let open = m.contours_m(0.0, Unknown::Open);
        assert!(
            rays.clone()
                .any(|d| first_crossing(&open, centre, d).is_none())
        );
        // The free cells' boundary is the same either way inside the image.
        let room_side = |c: &[Vec<DVec2>]| {
            c.iter()
                .flatten()
                .filter(|p| p.y > 1.2 && p.y < 4.8 && p.x > 1.2 && p.x < 8.8)
                .count()
        };
        assert!(room_side(&walled) > 0);
        assert_eq!(room_side(&walled), room_side(&open));
    }

    #[test]
    fn a_contour_of_two_materials_splits_into_runs_that_share_their_ends() {
        let m = map(&["####", "#..#", "#..#", "####"], 1.0, DVec2::ZERO, 0.0);
        let contours = m.contours_m(0.0, Unknown::Open);
        let (glass, brick) = (MaterialId(1), MaterialId(2));
        let split = walls(&contours, "map.outlines", 0.5, |p| {
            if p.x > 2.0 { glass } else { brick }
        });
        let runs: Vec<_> = split.iter().filter(|o| o.material == glass).collect();
        assert!(!runs.is_empty() && split.len() > contours.len());
        for o in &split {
            let Shape::Outline { points } = &o.shape else {
                panic!("outlines");
            };
            assert!(points.len() >= 2);
            // Each run starts where some other run ends: the contour stays closed.
            let ends: Vec<DVec2> = split
                .iter()
                .filter_map(|q| match &q.shape {
                    Shape::Outline { points } => points.last().copied(),
                    _ => None,
                })
                .collect();
            assert!(ends.contains(&points[0]), "{} starts at a gap", o.label);
        }
        let one = walls(&contours, "map.outlines", 0.5, |_| brick);
        assert_eq!(one.len(), contours.len());
        for o in &one {
            let Shape::Outline { points } = &o.shape else {
                panic!("outlines");
            };
            assert_eq!(
                points.first(),
                points.last(),
                "one material: a closed outline"
            );
        }
    }
}
