//! Sensor-model throughput (`bindsim bench sensors`): each model timed alone, on one thread,
//! on the same views along a world's route; and how each model's time grows with the world
//! (`--walls N`: a world of N scattered walls against one of 100 at the same density).

use crate::grid::Grid;
use crate::lidar::Lidar;
use crate::radar::Radar;
use crate::sonar::Sonar;
use rand::SeedableRng;
use serde::Serialize;
use sim::Pose2;
use std::collections::BTreeMap;
use std::time::Instant;

/// One model's throughput.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ModelRate {
    /// Frames per second on one core.
    pub frames_per_s_per_core: f64,
    /// Milliseconds per frame.
    pub ms_per_frame: f64,
    /// Rays cast per second.
    pub rays_per_s: f64,
}

/// What `bindsim bench sensors` reports.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SensorBench {
    /// `"sensors"`.
    pub bench: &'static str,
    /// The world.
    pub world: String,
    /// Frames per model.
    pub frames: usize,
    /// The heatmap grid, `azimuth x range` bins.
    pub grid: String,
    /// Per model (`lidar`, `radar`, `sonar`).
    pub sensors: BTreeMap<&'static str, ModelRate>,
}

/// Times `frames` frames of each model (measure + heatmap) at views 100 ms apart along the
/// route of `world`, with the default configurations and grid.
pub fn sensors(world: &str, frames: usize) -> Result<SensorBench, sim::WorldFileError> {
    Ok(sensors_in(
        sim::world_file::load_world(world)?,
        world,
        frames,
    ))
}

/// What `bindsim bench sensors --walls N` reports: each model in a world of `N` scattered
/// walls and in one of 100 at the same density, and the ratio of their times per frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScalingBench {
    /// `"sensors-scaling"`.
    pub bench: &'static str,
    /// The 100-wall world's bench.
    pub small: SensorBench,
    /// The `N`-wall world's.
    pub large: SensorBench,
    /// Per model: the large world's ms per frame over the small one's.
    pub ratio: BTreeMap<&'static str, f64>,
}

/// Walls in the small world of [`scaling`].
pub const SMALL_WALLS: usize = 100;

/// Times each model in [`scattered_walls`] worlds of `walls` and of [`SMALL_WALLS`] walls.
pub fn scaling(walls: usize, frames: usize) -> ScalingBench {
    let world = |n: usize| {
        let w = scattered_walls(n, 0);
        let name = w.name.clone();
        sensors_in(w, &name, frames)
    };
    let (small, large) = (world(SMALL_WALLS), world(walls));
    let ratio = large
        .sensors
        .iter()
        .map(|(&name, rate)| {
            let r = rate.ms_per_frame / small.sensors[name].ms_per_frame;
            (name, (r * 100.0).round() / 100.0)
        })
        .collect();
    ScalingBench {
        bench: "sensors-scaling",
        small,
        large,
        ratio,
    }
}

/// Walls per square metre of [`scattered_walls`]: a cluttered room's, so that from inside, a
/// view is closed within a few metres whatever the world's size.
const SCATTERED_WALLS_PER_M2: f64 = 0.5;

/// Radius of the clearing the robot drives in, metres.
const CLEARING_M: f64 = 3.0;

/// A world of `count` straight drywall walls 0.5–1.5 m long at random angles, scattered
/// uniformly at 0.5 per m² over a square centred on a clear disc where the
/// robot drives a 2 m square, inside a boundary wall: the square's area grows with the count,
/// so what the sensors see nearby is alike in every such world and only the world's size
/// differs.
pub fn scattered_walls(count: usize, seed: u64) -> sim::World {
    use rand::RngExt;
    use sim::world::{Obstacle, RobotTask, Shape, Trajectory};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let half_m = 0.5
        * (count as f64 / SCATTERED_WALLS_PER_M2)
            .sqrt()
            .max(2.0 * CLEARING_M);
    let materials = sim::MaterialTable::builtin();
    let material = materials
        .id("drywall")
        .unwrap_or_else(|| unreachable!("built-in material drywall"));
    let mut obstacles = Vec::with_capacity(count);
    while obstacles.len() < count {
        let a = glam::DVec2::new(
            rng.random_range(-half_m..half_m),
            rng.random_range(-half_m..half_m),
        );
        let b = a + glam::DVec2::from_angle(rng.random_range(0.0..std::f64::consts::PI))
            * rng.random_range(0.5..1.5);
        if sim::geometry::point_segment_distance(glam::DVec2::ZERO, a, b) < CLEARING_M {
            continue;
        }
        obstacles.push(Obstacle {
            label: format!("walls[{}]", obstacles.len()),
            shape: Shape::Wall {
                points: vec![a, b],
                thickness_m: 0.1,
            },
            material,
        });
    }
    // A boundary, so that no ray of the small world leaves it unseen.
    let corner = |x: f64, y: f64| glam::DVec2::new(x, y);
    let edge_m = half_m + 1.5;
    obstacles.push(Obstacle {
        label: format!("walls[{}]", obstacles.len()),
        shape: Shape::Wall {
            points: vec![
                corner(-edge_m, -edge_m),
                corner(edge_m, -edge_m),
                corner(edge_m, edge_m),
                corner(-edge_m, edge_m),
                corner(-edge_m, -edge_m),
            ],
            thickness_m: 0.1,
        },
        material,
    });
    sim::World {
        name: format!("scattered-walls:{count}:{seed}"),
        description: format!("{count} random walls around a clearing"),
        materials,
        obstacles,
        actors: Vec::new(),
        robot: RobotTask {
            start: Pose2::new(-1.0, -1.0, 0.0),
            trajectory: Trajectory::Waypoints {
                points: vec![
                    corner(1.0, -1.0),
                    corner(1.0, 1.0),
                    corner(-1.0, 1.0),
                    corner(-1.0, -1.0),
                ],
                speed_mps: 0.5,
                laps: 1,
            },
        },
    }
}

/// [`sensors`] in a world already built, reported as `world`.
pub fn sensors_in(w: sim::World, world: &str, frames: usize) -> SensorBench {
    let surfaces = sim::surfaces::Surfaces::of(&w);
    let mut simulator = sim::Simulator::new(w, sim::SimConfig::default(), 0);
    let robot_from_sensor = simulator.config().robot.robot_from_sensor;
    let mut views = Vec::with_capacity(frames);
    for k in 0..frames {
        simulator.advance_to(k as i64 * 100_000_000);
        views.push(simulator.world_from_robot() * robot_from_sensor);
    }
    let scene = simulator.scene();
    let grid = Grid::default();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let lidar = Lidar::new(Default::default());
    let radar = Radar::new(Default::default());
    let sonar = Sonar::new(Default::default(), grid);
    let mut rates = BTreeMap::new();
    let mut time = |name: &'static str, f: &mut dyn FnMut(Pose2) -> u64| {
        let start = Instant::now();
        let rays: u64 = views.iter().map(|&v| f(v)).sum();
        let s = start.elapsed().as_secs_f64();
        let rate = ModelRate {
            frames_per_s_per_core: (frames as f64 / s).round(),
            ms_per_frame: (s * 1e3 / frames as f64 * 1000.0).round() / 1000.0,
            rays_per_s: (rays as f64 / s).round(),
        };
        rates.insert(name, rate);
    };
    time("lidar", &mut |v| {
        let scan = lidar.measure(&scene, v, &mut rng);
        std::hint::black_box(Lidar::heatmap(&scan, &grid));
        scan.rays_cast
    });
    time("radar", &mut |v| {
        let f = radar.measure(&scene, &surfaces, v, glam::DVec2::ZERO, &mut rng);
        std::hint::black_box(Radar::heatmap(&f.map, &grid));
        f.rays_cast
    });
    time("sonar", &mut |v| {
        let f = sonar.measure(&scene, &surfaces, &[], v, &mut rng);
        std::hint::black_box(sonar.heatmap(&f.energy));
        f.rays_cast
    });
    SensorBench {
        bench: "sensors",
        world: world.to_string(),
        frames,
        grid: format!("{}x{}", grid.azimuth_bins, grid.range_bins),
        sensors: rates,
    }
}

/// Calls `f` with the surfaces, the scene and the sensor pose at twelve views 1.5 s apart
/// along the route of each shipped world, two procedural ones and three of scattered walls
/// (600 and 3,000 inside a boundary, 600 with none, whose views stay open): where a sensor's
/// shortcuts are checked against its full computation.
#[cfg(test)]
pub(crate) fn for_each_test_view(
    mut f: impl FnMut(&sim::surfaces::Surfaces, &dyn sim::RayCaster, Pose2),
) {
    let mut worlds: Vec<sim::World> = ["lab", "office", "hallway", "flat", "loop"]
        .iter()
        .chain(&["procedural:office:3", "procedural:hallway:2"])
        .map(|name| sim::world_file::load_world(name).expect("a shipped or procedural world"))
        .collect();
    // And one with no boundary, whose views stay open.
    let mut open = scattered_walls(600, 3);
    open.obstacles.pop();
    worlds.extend([scattered_walls(600, 1), scattered_walls(3000, 2), open]);
    for w in worlds {
        let surfaces = sim::surfaces::Surfaces::of(&w);
        let mut simulator = sim::Simulator::new(w, sim::SimConfig::default(), 0);
        let robot_from_sensor = simulator.config().robot.robot_from_sensor;
        for k in 0..12 {
            simulator.advance_to(k * 1_500_000_000);
            let pose = simulator.world_from_robot() * robot_from_sensor;
            f(&surfaces, &simulator.scene(), pose);
        }
    }
}
