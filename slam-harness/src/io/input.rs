//! What the SLAM runs on: a corpus sequence, a CARMEN log, or a world simulated on the fly.

use crate::io::carmen::{CarmenError, read_carmen};
use crate::io::trajectory::{Stamped, Trajectory, TumError};
use crate::scan::{HEATMAP_THRESHOLD, Scan, points_of_heatmap, points_of_laser_scan};
use foxglove::messages::{LaserScan as FgLaserScan, PoseInFrame};
use glam::DVec2;
use sensors::Modality;
use sensors::corpus::{self, CorpusConfig, CorpusError, CorpusReader, GenerateOptions};
use sensors::faults::FaultSpec;
use sensors::record::messages::{pose2, scan_from};
use sensors::record::reader::decode;
use sensors::record::{RecordError, TOPIC_GROUND_TRUTH, TOPIC_ODOMETRY};
use sim::Pose2;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Which measurements become scans.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Source {
    /// The raw UST-20LX scans (270°, 20 m).
    Lidar,
    /// Peaks of the LiDAR heatmap (the 100°, 5 m crop).
    LidarHeatmap,
    /// Peaks of the radar heatmap.
    Radar,
    /// Peaks of the sonar heatmap.
    Sonar,
    /// Peaks of any heatmap topic (e.g. predicted LiDAR).
    Topic(String),
}

impl std::str::FromStr for Source {
    type Err = sim::field::UnknownName;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "lidar" => Ok(Source::Lidar),
            "lidar-heatmap" => Ok(Source::LidarHeatmap),
            "radar" => Ok(Source::Radar),
            "sonar" => Ok(Source::Sonar),
            t if t.starts_with('/') => Ok(Source::Topic(t.to_string())),
            other => Err(sim::field::UnknownName {
                what: "source",
                name: other.to_string(),
                known: "lidar, lidar-heatmap, radar, sonar, or a heatmap topic such as /predicted/heatmap",
            }),
        }
    }
}

impl Source {
    /// The topic the source reads.
    pub fn topic(&self) -> String {
        match self {
            Source::Lidar => "/lidar/scan".into(),
            Source::LidarHeatmap => "/lidar/heatmap".into(),
            Source::Radar => "/radar/heatmap".into(),
            Source::Sonar => "/sonar/heatmap".into(),
            Source::Topic(t) => t.clone(),
        }
    }

    /// A short name for reports.
    pub fn name(&self) -> String {
        match self {
            Source::Lidar => "lidar".into(),
            Source::LidarHeatmap => "lidar-heatmap".into(),
            Source::Radar => "radar".into(),
            Source::Sonar => "sonar".into(),
            Source::Topic(t) => t.clone(),
        }
    }
}

/// Why an input could not be loaded; one line naming the file.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    /// A corpus file.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// A CARMEN log.
    #[error(transparent)]
    Carmen(#[from] CarmenError),
    /// A TUM file.
    #[error(transparent)]
    Tum(#[from] TumError),
    /// A world that does not load.
    #[error(transparent)]
    World(#[from] sim::WorldFileError),
    /// The drive through a world could not be simulated.
    #[error(transparent)]
    Simulate(#[from] CorpusError),
    /// A folder that is not a corpus.
    #[error("{}: a folder without manifest.json is not a bindsim corpus", dir.display())]
    NotACorpus {
        /// The folder.
        dir: PathBuf,
    },
    /// A CARMEN log that does not exist.
    #[error("{}: no such file", path.display())]
    NoSuchLog {
        /// The log.
        path: PathBuf,
    },
    /// A CARMEN log asked for a source other than its laser.
    #[error("{}: a CARMEN log holds laser scans only (source lidar, not {asked})", path.display())]
    LaserOnly {
        /// The log.
        path: PathBuf,
        /// The source asked for.
        asked: String,
    },
    /// A corpus whose manifest's configuration does not parse.
    #[error("{}: the manifest's config does not parse", dir.display())]
    ManifestConfig {
        /// The corpus.
        dir: PathBuf,
        /// Why.
        #[source]
        source: serde_json::Error,
    },
    /// A log time past 2^63 ns (the year 2262), which the SLAM's signed times cannot hold.
    #[error("{}: log time {log_time_ns} ns is past the year 2262", dir.display())]
    TimeOutOfRange {
        /// The corpus.
        dir: PathBuf,
        /// The time.
        log_time_ns: u64,
    },
    /// A message of a corpus no sensor could have sent (a non-finite angle or pose).
    #[error("{}: {topic} at {log_time_ns} ns: {what}", shard.display())]
    Hostile {
        /// The shard.
        shard: PathBuf,
        /// The message's topic.
        topic: String,
        /// Its log time.
        log_time_ns: u64,
        /// What is wrong.
        what: String,
    },
    /// Radar or sonar faults asked of recorded measurements.
    #[error(
        "{}: {faults} act while the radar or sonar measures; give a world to drive (--input lab), or generate a corpus with `bindsim generate --faults`",
        input.display()
    )]
    MeasuredFaults {
        /// The corpus or log.
        input: PathBuf,
        /// The faults.
        faults: String,
    },
    /// A corpus sequence without a message of the source's topic.
    #[error("{}: sequence {sequence} has no {topic} messages", dir.display())]
    NoScans {
        /// The corpus.
        dir: PathBuf,
        /// The sequence.
        sequence: u64,
        /// The topic.
        topic: String,
    },
}

/// What to run the SLAM on.
#[derive(Debug, Clone, PartialEq)]
pub struct InputSpec {
    /// A corpus folder, a CARMEN log (`.clf`, `.log`, optionally `.gz`), or a world (a shipped
    /// name, `procedural:KIND:SEED`, a TOML file or a map_server `map.yaml`) to drive through.
    pub input: String,
    /// Which measurements become scans.
    pub source: Source,
    /// The corpus sequence to read.
    pub sequence: u64,
    /// A CARMEN log's reference trajectory.
    pub reference: Reference,
    /// Seed of the drive through a world.
    pub seed: u64,
    /// Faults injected while a world's radar and sonar measure (`FaultSpec::measured`); a
    /// corpus or log already holds its measurements, so takes none.
    pub faults: FaultSpec,
    /// The heatmap grid of a world's drive (`None`: the default), e.g. a model's.
    pub grid: Option<sensors::grid::Grid>,
}

/// Loads what `spec` names. A world is simulated first, one drive with every modality the
/// source needs, into the corpus `work_dir/corpus` (on `threads` threads).
pub fn open(spec: &InputSpec, work_dir: &Path, threads: usize) -> Result<Input, InputError> {
    let path = Path::new(&spec.input);
    if !spec.faults.is_empty() && (path.is_dir() || is_carmen(path)) {
        return Err(InputError::MeasuredFaults {
            input: path.into(),
            faults: spec.faults.to_string(),
        });
    }
    if path.is_dir() {
        if !path.join("manifest.json").exists() {
            return Err(InputError::NotACorpus { dir: path.into() });
        }
        return load_corpus(path, spec.sequence, &spec.source);
    }
    if is_carmen(path) {
        if !path.exists() {
            return Err(InputError::NoSuchLog { path: path.into() });
        }
        if spec.source != Source::Lidar {
            return Err(InputError::LaserOnly {
                path: path.into(),
                asked: spec.source.name(),
            });
        }
        return load_carmen(path, &spec.reference);
    }
    let dir = drive(spec, work_dir, threads)?;
    load_corpus(&dir, 0, &spec.source)
}

/// Drives through the world `spec` names, recording every modality its source needs (all of
/// them for a heatmap topic), into the corpus `work_dir/corpus`; returns that folder.
pub fn drive(spec: &InputSpec, work_dir: &Path, threads: usize) -> Result<PathBuf, InputError> {
    sim::world_file::load_world(&spec.input)?;
    let mut config = CorpusConfig::world(&spec.input, spec.seed);
    config.faults = spec.faults.to_string();
    if let Some(grid) = spec.grid {
        config.grid = grid;
    }
    config.modalities = match spec.source {
        Source::Lidar | Source::LidarHeatmap => vec![Modality::Lidar],
        Source::Radar => vec![Modality::Lidar, Modality::Radar],
        Source::Sonar => vec![Modality::Lidar, Modality::Sonar],
        Source::Topic(_) => Modality::ALL.to_vec(),
    };
    let dir = work_dir.join("corpus");
    let options = GenerateOptions {
        threads,
        shard: None,
    };
    corpus::generate(&config, &dir, &options, &|_| {})?;
    Ok(dir)
}

/// Scans with what is known about them.
#[derive(Debug, Clone, Default)]
pub struct Input {
    /// The scans, in time order.
    pub scans: Vec<Scan>,
    /// True sensor poses at the scan times, if known.
    pub ground_truth: Option<Trajectory>,
    /// Odometry sensor poses at the scan times, if recorded.
    pub odometry: Option<Trajectory>,
    /// The world the scans came from, if known (for the reference map).
    pub world: Option<String>,
    /// `robot_from_sensor`, if known (trajectories are reported for the robot base).
    pub robot_from_sensor: Option<Pose2>,
    /// Notes to pass on to the user.
    pub notes: Vec<String>,
}

/// Loads sequence `sequence` of the corpus in `dir` as scans of `source`.
pub fn load_corpus(dir: &Path, sequence: u64, source: &Source) -> Result<Input, InputError> {
    let corpus = CorpusReader::open(dir)?;
    let manifest = corpus.manifest();
    let config: CorpusConfig =
        serde_json::from_value(manifest.config.clone()).map_err(|source| {
            InputError::ManifestConfig {
                dir: dir.into(),
                source,
            }
        })?;
    let found = corpus.sequence(sequence)?;
    let topic = source.topic();
    corpus.require_topic(&topic)?;
    let robot_from_sensor = config.sim.robot.robot_from_sensor;
    let mut truth: BTreeMap<u64, Pose2> = BTreeMap::new();
    let mut odom: BTreeMap<u64, Pose2> = BTreeMap::new();
    let mut scans = Vec::new();
    corpus.for_each_message(found, |path, msg| {
        let hostile = |what: String| InputError::Hostile {
            shard: path.into(),
            topic: msg.topic.clone(),
            log_time_ns: msg.log_time_ns,
            what,
        };
        if msg.topic == TOPIC_GROUND_TRUTH || msg.topic == TOPIC_ODOMETRY {
            let p: PoseInFrame = decode(path, &msg)?;
            if let Some(pose) = &p.pose {
                let pose = finite_pose(pose).map_err(hostile)?;
                let sensor = pose * robot_from_sensor;
                let map = if msg.topic == TOPIC_GROUND_TRUTH {
                    &mut truth
                } else {
                    &mut odom
                };
                map.insert(msg.log_time_ns, sensor);
            }
        } else if msg.topic == topic {
            let points = if *source == Source::Lidar {
                let s: FgLaserScan = decode(path, &msg)?;
                check_scan_angles(&s).map_err(hostile)?;
                points_of_laser_scan(
                    &scan_from(&s),
                    config.lidar.range_min_m,
                    config.lidar.range_max_m,
                )
            } else {
                points_of_heatmap(&corpus.heatmap(path, &msg)?, HEATMAP_THRESHOLD)
            };
            scans.push((msg.log_time_ns, points));
        }
        Ok::<(), InputError>(())
    })?;
    let (scans, gt, od) = stamped(scans, &truth, &odom, dir)?;
    if scans.is_empty() {
        return Err(InputError::NoScans {
            dir: dir.into(),
            sequence,
            topic,
        });
    }
    Ok(Input {
        scans,
        ground_truth: (!gt.is_empty()).then_some(gt),
        odometry: (!od.is_empty()).then_some(od),
        world: Some(found.record.world.clone()),
        robot_from_sensor: Some(robot_from_sensor),
        notes: Vec::new(),
    })
}

/// The planar pose of a recorded pose, if every number of it is finite. (Ranges need no such
/// check: a non-finite range is no return, and dropped.)
fn finite_pose(p: &foxglove::messages::Pose) -> Result<Pose2, String> {
    let pose = pose2(p);
    if [pose.x_m, pose.y_m, pose.theta_rad]
        .iter()
        .all(|v| v.is_finite())
    {
        Ok(pose)
    } else {
        Err("a pose that is not finite".into())
    }
}

/// `Ok` if a scan's angles are finite and span at most a turn and a half (no 2D laser sees
/// more; a span of 10¹² rad would put every beam's bearing at random).
fn check_scan_angles(s: &FgLaserScan) -> Result<(), String> {
    let span = s.end_angle - s.start_angle;
    if !(s.start_angle.is_finite() && s.end_angle.is_finite()) {
        return Err(format!(
            "scan angles {} .. {} rad are not finite",
            s.start_angle, s.end_angle
        ));
    }
    if span.abs() > 3.0 * std::f64::consts::PI {
        return Err(format!("a scan spanning {span} rad, more than 3π"));
    }
    Ok(())
}

/// Scans at their log times (ns), with the true and odometry poses logged at the same times.
fn stamped(
    scans: Vec<(u64, Vec<DVec2>)>,
    truth: &BTreeMap<u64, Pose2>,
    odom: &BTreeMap<u64, Pose2>,
    dir: &Path,
) -> Result<(Vec<Scan>, Trajectory, Trajectory), InputError> {
    let mut gt = Trajectory::default();
    let mut od = Trajectory::default();
    let mut out = Vec::with_capacity(scans.len());
    for (ns, points) in scans {
        // The SLAM's times are signed: a log time past 2^63 ns (the year 2262) cannot be one.
        let t_ns = i64::try_from(ns).map_err(|_| InputError::TimeOutOfRange {
            dir: dir.into(),
            log_time_ns: ns,
        })?;
        if let Some(p) = truth.get(&ns) {
            gt.poses.push(Stamped { t_ns, pose: *p });
        }
        let odometry = odom.get(&ns).copied();
        if let Some(p) = odometry {
            od.poses.push(Stamped { t_ns, pose: p });
        }
        out.push(Scan {
            t_ns,
            points,
            odometry,
        });
    }
    Ok((out, gt, od))
}

/// Where a CARMEN log's reference trajectory comes from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Reference {
    /// None.
    None,
    /// The pose fields of the scan lines (the corrected logs).
    LogPoses,
    /// A TUM file.
    Tum(PathBuf),
}

/// Loads a CARMEN log.
pub fn load_carmen(path: &Path, reference: &Reference) -> Result<Input, InputError> {
    let log = read_carmen(path)?;
    let ground_truth = match reference {
        Reference::None => None,
        Reference::LogPoses => Some(log.scan_poses.clone()),
        Reference::Tum(p) => Some(Trajectory::read_tum(p)?),
    };
    let odometry = Trajectory {
        poses: log
            .scans
            .iter()
            .filter_map(|s| s.odometry.map(|pose| Stamped { t_ns: s.t_ns, pose }))
            .collect(),
    };
    Ok(Input {
        scans: log.scans,
        ground_truth,
        odometry: (!odometry.is_empty()).then_some(odometry),
        world: None,
        robot_from_sensor: None,
        notes: log.notes,
    })
}

/// Whether `path` looks like a CARMEN log by its name.
pub fn is_carmen(path: &Path) -> bool {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    name.ends_with(".clf")
        || name.ends_with(".log")
        || name.ends_with(".log.gz")
        || name.ends_with(".clf.gz")
}

/// The heatmaps of `topic` in sequence `sequence` of the corpus in `dir`, with their log
/// times (ns), in time order, and the corpus grid.
pub fn load_heatmaps(
    dir: &Path,
    sequence: u64,
    topic: &str,
) -> Result<(Vec<(u64, sensors::grid::Heatmap)>, sensors::grid::Grid), InputError> {
    let corpus = CorpusReader::open(dir)?;
    Ok((corpus.heatmaps(sequence, topic)?, *corpus.grid()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use foxglove::messages::{Pose, Quaternion, Vector3};

    #[test]
    fn scans_and_poses_no_sensor_could_send_are_refused() {
        let scan = |start: f64, end: f64| FgLaserScan {
            start_angle: start,
            end_angle: end,
            ranges: vec![1.0, f64::NAN, 2.0],
            ..FgLaserScan::default()
        };
        check_scan_angles(&scan(-1.5, 1.5)).expect("a 3 rad scan");
        for (start, end, why) in [
            (f64::NAN, 1.0, "not finite"),
            (0.0, f64::INFINITY, "not finite"),
            (0.0, 1e12, "more than 3π"),
        ] {
            let e = check_scan_angles(&scan(start, end)).expect_err(why);
            assert!(e.contains(why), "{start}..{end}: {e}");
        }
        let pose = |x: f64, w: f64| Pose {
            position: Some(Vector3 { x, y: 0.0, z: 0.0 }),
            orientation: Some(Quaternion {
                x: 0.0,
                y: 0.0,
                z: 0.0,
                w,
            }),
        };
        assert_eq!(finite_pose(&pose(1.0, 1.0)).expect("finite").x_m, 1.0);
        for bad in [
            pose(f64::NAN, 1.0),
            pose(f64::INFINITY, 1.0),
            pose(0.0, f64::NAN),
        ] {
            assert!(finite_pose(&bad).is_err(), "{bad:?}");
        }
    }
}
