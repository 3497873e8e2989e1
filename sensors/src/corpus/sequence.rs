//! Recording one sequence: the robot drives, each sensor captures at its own rate, frames
//! are written at their capture times.
//!
//! Each sensor runs on its own free clock (period and a random phase per sequence). In
//! paired recordings a sample is one frame of the anchor (the slowest sensor) with the other
//! sensors' nearest frames — never more than half their period away — and a `/pairing` record
//! of the skews; in native recordings every frame of every sensor is kept. The first anchor
//! frame is 50 ms after the start so every partner frame exists.

use super::CorpusError;
use super::config::{CorpusConfig, MAX_SEQUENCE_NS, Modality, Recording, SequencePlan};
use crate::faults::glass::LidarFaults;
use crate::faults::radar::RadarFaults;
use crate::faults::sonar::SonarFaults;
use crate::faults::{FrameFaults, Touch};
use crate::lidar::Lidar;
use crate::radar::Radar;
use crate::record::manifest::SequenceRecord;
use crate::record::messages::{self, FaultMask, Pairing};
use crate::record::writer::ShardWriter;
use crate::record::{
    TOPIC_FAULTS_LIDAR, TOPIC_FAULTS_RADAR, TOPIC_FAULTS_SONAR, TOPIC_GROUND_TRUTH,
    TOPIC_LIDAR_HEATMAP, TOPIC_LIDAR_SCAN, TOPIC_ODOMETRY, TOPIC_PAIRING, TOPIC_RADAR_HEATMAP,
    TOPIC_SONAR_HEATMAP, TOPIC_TF, log_time_ns,
};
use crate::sonar::Sonar;
use crate::sonar::echoes::Disc;
use glam::DVec2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sim::surfaces::Surfaces;
use sim::{Pose2, Simulator};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};

/// Delay of the first anchor frame after the start, ns.
const FIRST_FRAME_NS: i64 = 50_000_000;

/// The sensor models of a corpus, built once per shard.
#[derive(Debug)]
pub struct Sensors {
    lidar: Lidar,
    radar: Option<Radar>,
    sonar: Option<Sonar>,
}

/// Work counters shared by the threads of a generation.
#[derive(Debug, Default)]
pub struct Counters {
    /// Rays cast by all sensors.
    pub rays: AtomicU64,
    /// Frames per modality (LiDAR, radar, sonar).
    pub frames: [AtomicU64; 3],
}

fn slot(m: Modality) -> usize {
    match m {
        Modality::Lidar => 0,
        Modality::Radar => 1,
        Modality::Sonar => 2,
    }
}

impl Sensors {
    /// The models `config` asks for.
    pub fn new(config: &CorpusConfig) -> Self {
        Sensors {
            lidar: Lidar::new(config.lidar),
            radar: config
                .has(Modality::Radar)
                .then(|| Radar::new(config.radar)),
            sonar: config
                .has(Modality::Sonar)
                .then(|| Sonar::new(config.sonar, config.grid)),
        }
    }
}

/// Resolves the world of a planned sequence.
pub fn sequence_world(plan: &SequencePlan) -> Result<sim::World, CorpusError> {
    let mut world = sim::world_file::load_world(&plan.world).map_err(CorpusError::World)?;
    if plan.start_fraction > 0.0 {
        sim::procedural::start_along_route(&mut world, plan.start_fraction);
    }
    Ok(world)
}

struct Recorder<'a> {
    config: &'a CorpusConfig,
    sensors: &'a Sensors,
    sim: Simulator,
    surfaces: Surfaces,
    rngs: [ChaCha8Rng; 3],
    /// Each sensor's injected faults (empty without `faults`).
    lidar_faults: LidarFaults,
    radar_faults: RadarFaults,
    sonar_faults: SonarFaults,
    index: u64,
    last_pose_t: Option<i64>,
    frames: BTreeMap<String, u64>,
    first: Option<u64>,
    last: u64,
}

impl<'a> Recorder<'a> {
    /// A recorder at the start of `plan`'s drive, each sensor with its own seeded noise.
    fn new(
        config: &'a CorpusConfig,
        sensors: &'a Sensors,
        plan: &SequencePlan,
    ) -> Result<Self, CorpusError> {
        let world = sequence_world(plan)?;
        let surfaces = if config.has(Modality::Radar) || config.has(Modality::Sonar) {
            Surfaces::of(&world)
        } else {
            Surfaces::default()
        };
        let rng_of = |m: Modality| {
            ChaCha8Rng::seed_from_u64(
                plan.sensor_seed ^ super::config::mix(plan.index, slot(m) as u64, b"rng"),
            )
        };
        // The faults' streams: per sequence, apart from every sensor's noise.
        let spec = config.fault_spec()?;
        let fault_seed = plan.sensor_seed ^ super::config::mix(plan.index, 3, b"faults");
        Ok(Recorder {
            config,
            sensors,
            sim: Simulator::new(world, config.sim, plan.sim_seed),
            surfaces,
            rngs: [
                rng_of(Modality::Lidar),
                rng_of(Modality::Radar),
                rng_of(Modality::Sonar),
            ],
            lidar_faults: LidarFaults::new(&spec, fault_seed),
            radar_faults: RadarFaults::new(&spec, fault_seed),
            sonar_faults: SonarFaults::new(&spec, fault_seed),
            index: plan.index,
            last_pose_t: None,
            frames: BTreeMap::new(),
            first: None,
            last: 0,
        })
    }

    /// Captures modality `m` at `t_ns` and writes the frame with the poses at that time.
    fn capture(
        &mut self,
        m: Modality,
        t_ns: i64,
        writer: &mut ShardWriter,
        counters: &Counters,
    ) -> Result<u64, CorpusError> {
        self.sim.advance_to(t_ns);
        let (world_from_robot, odom_from_robot) = self.sim.poses_at(t_ns);
        let robot_from_sensor = self.config.sim.robot.robot_from_sensor;
        let world_from_sensor = world_from_robot * robot_from_sensor;
        let t = log_time_ns(self.index, t_ns);
        if self.last_pose_t != Some(t_ns) {
            write_poses(writer, t, world_from_robot, odom_from_robot)?;
            self.last_pose_t = Some(t_ns);
        }
        let scene = self.sim.scene();
        let grid = &self.config.grid;
        let rng = &mut self.rngs[slot(m)];
        // Every sensor measures through its faults (none: exactly the clean measurement).
        let t_s = t_ns as f64 * 1e-9;
        let rays = match m {
            Modality::Lidar => {
                let faults = &mut self.lidar_faults;
                faults.begin(t_s);
                let (scan, touches) =
                    self.sensors
                        .lidar
                        .measure_faulted(&scene, world_from_sensor, rng, faults);
                write_mask(writer, TOPIC_FAULTS_LIDAR, t, faults, &touches)?;
                let heatmap = Lidar::heatmap(&scan, grid);
                writer.write(
                    TOPIC_LIDAR_SCAN,
                    t,
                    &messages::laser_scan("lidar", &scan, t),
                )?;
                writer.write(
                    TOPIC_LIDAR_HEATMAP,
                    t,
                    &messages::heatmap_image("lidar", &heatmap, t),
                )?;
                scan.rays_cast
            }
            Modality::Radar => {
                let Some(radar) = &self.sensors.radar else {
                    return Ok(0);
                };
                let velocity = sensor_velocity(&self.sim, world_from_robot, robot_from_sensor);
                let faults = &mut self.radar_faults;
                faults.begin(t_s);
                let (frame, touches) = radar.measure_faulted(
                    &scene,
                    &self.surfaces,
                    world_from_sensor,
                    velocity,
                    rng,
                    faults,
                );
                let heatmap = Radar::heatmap(&frame.map, grid);
                writer.write(
                    TOPIC_RADAR_HEATMAP,
                    t,
                    &messages::heatmap_image("radar", &heatmap, t),
                )?;
                write_mask(writer, TOPIC_FAULTS_RADAR, t, faults, &touches)?;
                frame.rays_cast
            }
            Modality::Sonar => {
                let Some(sonar) = &self.sensors.sonar else {
                    return Ok(0);
                };
                let discs = actor_discs(&self.sim);
                let faults = &mut self.sonar_faults;
                faults.begin(t_s);
                let (frame, touches) = sonar.measure_faulted(
                    &scene,
                    &self.surfaces,
                    &discs,
                    world_from_sensor,
                    rng,
                    faults,
                );
                let heatmap = sonar.heatmap(&frame.energy);
                writer.write(
                    TOPIC_SONAR_HEATMAP,
                    t,
                    &messages::heatmap_image("sonar", &heatmap, t),
                )?;
                write_mask(writer, TOPIC_FAULTS_SONAR, t, faults, &touches)?;
                frame.rays_cast
            }
        };
        counters.rays.fetch_add(rays, Ordering::Relaxed);
        counters.frames[slot(m)].fetch_add(1, Ordering::Relaxed);
        *self.frames.entry(m.name().to_string()).or_insert(0) += 1;
        self.first.get_or_insert(t);
        self.last = self.last.max(t);
        Ok(t)
    }
}

/// A faulted sensor's mask of its current frame on `topic` (a sensor without faults writes
/// none: its corpus has no mask topic).
fn write_mask(
    writer: &mut ShardWriter,
    topic: &str,
    t: u64,
    faults: &FrameFaults,
    touches: &[Touch],
) -> Result<(), CorpusError> {
    if !faults.is_empty() {
        writer.write(topic, t, &FaultMask::of(faults.frame() as u64, touches))?;
    }
    Ok(())
}

/// The true and odometry poses of the robot, and its transform, at log time `t`.
fn write_poses(
    writer: &mut ShardWriter,
    t: u64,
    world_from_robot: Pose2,
    odom_from_robot: Pose2,
) -> Result<(), CorpusError> {
    writer.write(
        TOPIC_GROUND_TRUTH,
        t,
        &messages::pose_in_frame("world", world_from_robot, t),
    )?;
    writer.write(
        TOPIC_ODOMETRY,
        t,
        &messages::pose_in_frame("odom", odom_from_robot, t),
    )?;
    writer.write(
        TOPIC_TF,
        t,
        &messages::frame_transform("world", "base_link", world_from_robot, t),
    )?;
    Ok(())
}

/// The sensor's velocity in the world frame, m/s: the robot's plus ω × its lever arm.
fn sensor_velocity(sim: &Simulator, world_from_robot: Pose2, robot_from_sensor: Pose2) -> DVec2 {
    let (v, w) = sim.velocity();
    let arm = world_from_robot.transform_vector(robot_from_sensor.translation());
    v + DVec2::new(-arm.y, arm.x) * w
}

/// The moving actors as discs with their sonar reflectance (the sonar sees them as bodies).
fn actor_discs(sim: &Simulator) -> Vec<Disc> {
    let materials = &sim.world().materials;
    sim.actors()
        .iter()
        .zip(&sim.world().actors)
        .map(|(&(center, radius_m), a)| Disc {
            center,
            radius_m,
            reflectance: materials.get(a.material).sonar.reflectance,
        })
        .collect()
}

/// Frame time of `m` nearest to `t_ns` on its clock.
fn nearest_frame(config: &CorpusConfig, plan: &SequencePlan, m: Modality, t_ns: i64) -> i64 {
    let (p, o) = (config.period_ns(m), plan.offsets_ns[slot(m)]);
    let k = ((t_ns - o) as f64 / p as f64).round().max(0.0) as i64;
    o + k * p
}

/// Simulates and writes sequence `plan`; returns its record.
pub fn write_sequence(
    config: &CorpusConfig,
    sensors: &Sensors,
    plan: &SequencePlan,
    writer: &mut ShardWriter,
    progress: &(dyn Fn(u64) + Sync),
    counters: &Counters,
) -> Result<SequenceRecord, CorpusError> {
    let mut rec = Recorder::new(config, sensors, plan)?;
    let t0 = log_time_ns(plan.index, 0);
    for &m in &config.modalities {
        writer.write(
            TOPIC_TF,
            t0,
            &messages::frame_transform(
                "base_link",
                m.name(),
                config.sim.robot.robot_from_sensor,
                t0,
            ),
        )?;
    }
    let mut drive = Drive {
        config,
        plan,
        writer,
        progress,
        counters,
        samples: 0,
    };
    let max_skew = match config.recording {
        Recording::Paired { anchor } => drive.paired(&mut rec, anchor)?,
        Recording::Native => {
            drive.native(&mut rec)?;
            BTreeMap::new()
        }
    };
    let record = SequenceRecord {
        index: plan.index,
        world: plan.world.clone(),
        split: plan.split.clone(),
        samples: drive.samples,
        frames: rec.frames.clone(),
        max_skew_ns: if config.modalities.len() > 1 {
            max_skew
        } else {
            BTreeMap::new()
        },
        start_ns: rec.first.unwrap_or(t0),
        end_ns: rec.last.max(t0),
    };
    let meta: BTreeMap<String, String> = [
        ("index", record.index.to_string()),
        ("world", record.world.clone()),
        ("split", record.split.clone()),
        ("samples", record.samples.to_string()),
        ("start_ns", record.start_ns.to_string()),
        ("end_ns", record.end_ns.to_string()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    writer.metadata("bindsim.sequence", meta)?;
    Ok(record)
}

/// One sequence being recorded: where frames go and how many samples are done.
struct Drive<'a, 'w> {
    config: &'a CorpusConfig,
    plan: &'a SequencePlan,
    writer: &'w mut ShardWriter,
    progress: &'a (dyn Fn(u64) + Sync),
    counters: &'a Counters,
    samples: u64,
}

impl Drive<'_, '_> {
    /// Whether the sequence is done at `t_ns`: its planned samples recorded (or, unplanned,
    /// the route driven), or the time cap reached.
    fn done(&self, rec: &Recorder<'_>, t_ns: i64) -> bool {
        let enough = match self.plan.samples {
            Some(n) => self.samples >= n,
            None => self.samples > 0 && rec.sim.is_done(),
        };
        enough || t_ns > MAX_SEQUENCE_NS
    }

    /// Paired recording: per sample, the anchor's frame and each other modality's nearest
    /// frame, in time order, and a pairing message. Returns the largest |skew| per modality.
    fn paired(
        &mut self,
        rec: &mut Recorder<'_>,
        anchor: Modality,
    ) -> Result<BTreeMap<String, i64>, CorpusError> {
        let (config, plan) = (self.config, self.plan);
        let mut max_skew: BTreeMap<String, i64> = BTreeMap::new();
        loop {
            let t_a = FIRST_FRAME_NS
                + plan.offsets_ns[slot(anchor)]
                + self.samples as i64 * config.period_ns(anchor);
            if self.done(rec, t_a) {
                return Ok(max_skew);
            }
            let mut members: Vec<(i64, Modality)> = config
                .modalities
                .iter()
                .map(|&m| {
                    let t = if m == anchor {
                        t_a
                    } else {
                        nearest_frame(config, plan, m, t_a)
                    };
                    (t, m)
                })
                .collect();
            members.sort();
            let mut pairing = Pairing {
                anchor: anchor.name().to_string(),
                sample: self.samples,
                frames_ns: BTreeMap::new(),
                skew_ns: BTreeMap::new(),
            };
            for (t, m) in members {
                let logged = rec.capture(m, t, self.writer, self.counters)?;
                pairing.frames_ns.insert(m.name().to_string(), logged);
                pairing.skew_ns.insert(m.name().to_string(), t - t_a);
                let e = max_skew.entry(m.name().to_string()).or_insert(0);
                *e = (*e).max((t - t_a).abs());
            }
            if config.modalities.len() > 1 {
                let t = log_time_ns(plan.index, t_a);
                self.writer.write(TOPIC_PAIRING, t, &pairing)?;
            }
            self.samples += 1;
            (self.progress)(1);
        }
    }

    /// Native recording: every modality at its own rate, frames in time order; a sample is
    /// a LiDAR frame.
    fn native(&mut self, rec: &mut Recorder<'_>) -> Result<(), CorpusError> {
        let config = self.config;
        let mut next: Vec<(i64, Modality)> = config
            .modalities
            .iter()
            .map(|&m| (FIRST_FRAME_NS + self.plan.offsets_ns[slot(m)], m))
            .collect();
        loop {
            let (i, &(t, m)) = next
                .iter()
                .enumerate()
                .min_by_key(|(_, e)| **e)
                .ok_or_else(|| CorpusError::Config("no modalities".into()))?;
            if self.done(rec, t) {
                return Ok(());
            }
            rec.capture(m, t, self.writer, self.counters)?;
            next[i].0 += config.period_ns(m);
            if m == Modality::Lidar {
                self.samples += 1;
                (self.progress)(1);
            }
        }
    }
}
