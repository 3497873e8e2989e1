//! Sensor-model throughput (`bindsim bench sensors`): each model timed alone, on one thread,
//! on the same views along a world's route.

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
    let w = sim::world_file::load_world(world)?;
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
    Ok(SensorBench {
        bench: "sensors",
        world: world.to_string(),
        frames,
        grid: format!("{}x{}", grid.azimuth_bins, grid.range_bins),
        sensors: rates,
    })
}
