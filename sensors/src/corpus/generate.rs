//! Deterministic, streaming, resumable, sharded corpus generation.
//!
//! - Deterministic: every sequence draws from seeds derived from (root seed, sequence index),
//!   and each shard is written by one thread from its own sequences, so the bytes of a shard
//!   do not depend on the thread count or on which job of a `--shard K --of N` split made it.
//! - Streaming: a shard is written message by message (the MCAP writer holds one chunk), so
//!   memory does not grow with the corpus.
//! - Resumable: a shard counts as finished only when its record `shard-NNNNN.json` exists,
//!   names this configuration, and matches the file's SHA-256; anything else is regenerated.
//! - Sharded: job K of N makes the shards whose index ≡ K (mod N); the manifest lists what is
//!   present and says whether the corpus is complete.

use super::CorpusError;
use super::config::{CorpusConfig, MAX_SEQUENCE_NS, SequencePlan, WorldSource};
use crate::lidar::Lidar;
use crate::record::manifest::{
    MANIFEST_FORMAT, Manifest, SequenceRecord, ShardRecord, ToolRecord, TopicRecord, read_json,
    write_json,
};
use crate::record::messages;
use crate::record::writer::{ShardWriter, hex, partial_path, sha256_file};
use crate::record::{
    TOPIC_GROUND_TRUTH, TOPIC_LIDAR_HEATMAP, TOPIC_LIDAR_SCAN, TOPIC_ODOMETRY, TOPIC_TF,
    log_time_ns,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use sha2::{Digest, Sha256};
use sim::Simulator;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Name and version written into every shard and manifest.
pub const TOOL_NAME: &str = "bindsim";
/// The tool version.
pub const TOOL_VERSION: &str = env!("CARGO_PKG_VERSION");

/// How to run a generation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GenerateOptions {
    /// Worker threads (≥ 1).
    pub threads: usize,
    /// `Some((k, n))`: make only the shards with index ≡ k (mod n).
    pub shard: Option<(u64, u64)>,
}

/// What a generation did.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct GenerateReport {
    /// Shards this run wrote.
    pub shards_written: u64,
    /// Shards found finished and verified, so skipped.
    pub shards_skipped: u64,
    /// Samples this run wrote.
    pub samples_written: u64,
    /// Samples in the skipped shards.
    pub samples_skipped: u64,
    /// LiDAR rays cast by this run.
    pub rays_cast: u64,
    /// Bytes this run wrote into shards.
    pub bytes_written: u64,
    /// Whether every shard of the corpus is now present.
    pub complete: bool,
    /// Samples in the whole corpus as far as present.
    pub corpus_samples: u64,
}

/// The file name of shard `index`.
pub fn shard_file(index: u64) -> String {
    format!("shard-{index:05}.mcap")
}

/// The record file name of shard `index`.
pub fn shard_record_file(index: u64) -> String {
    format!("shard-{index:05}.json")
}

/// SHA-256 of the canonical JSON of the configuration.
pub fn config_sha256(config: &CorpusConfig) -> String {
    hex(&Sha256::digest(config.to_json().to_string().as_bytes()))
}

/// The topics a LiDAR corpus holds.
pub fn lidar_topics() -> Vec<TopicRecord> {
    let t = |topic: &str, schema: &str, description: &str| TopicRecord {
        topic: topic.into(),
        schema: schema.into(),
        description: description.into(),
    };
    vec![
        t(
            TOPIC_LIDAR_SCAN,
            "foxglove.LaserScan",
            "raw UST-20LX scans (1081 beams, ranges in m, inf = no return)",
        ),
        t(
            TOPIC_LIDAR_HEATMAP,
            "foxglove.RawImage",
            "LiDAR range-azimuth heatmap on the shared grid (mono8)",
        ),
        t(
            TOPIC_GROUND_TRUTH,
            "foxglove.PoseInFrame",
            "ground-truth pose of base_link in world",
        ),
        t(
            TOPIC_ODOMETRY,
            "foxglove.PoseInFrame",
            "wheel-odometry pose of base_link in odom",
        ),
        t(
            TOPIC_TF,
            "foxglove.FrameTransform",
            "world->base_link per sample, base_link->lidar per sequence",
        ),
    ]
}

/// Generates (or resumes) the corpus of `config` in `out`.
pub fn generate(
    config: &CorpusConfig,
    out: &Path,
    options: &GenerateOptions,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<GenerateReport, CorpusError> {
    config.validate().map_err(CorpusError::Config)?;
    if let Some((k, n)) = options.shard
        && (n == 0 || k >= n)
    {
        return Err(CorpusError::Config(format!(
            "--shard {k} --of {n}: need 0 <= K < N"
        )));
    }
    if let WorldSource::Named { world } = &config.worlds {
        sim::world_file::load_world(world).map_err(CorpusError::World)?;
    }
    std::fs::create_dir_all(out).map_err(|e| CorpusError::io(out, e))?;
    let fingerprint = config_sha256(config);
    check_existing(out, &fingerprint)?;

    let mine: Vec<u64> = (0..config.shard_count())
        .filter(|s| options.shard.is_none_or(|(k, n)| s % n == k))
        .collect();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(options.threads.max(1))
        .build()
        .map_err(|e| {
            CorpusError::Config(format!("cannot start {} threads: {e}", options.threads))
        })?;

    let rays = AtomicU64::new(0);
    let results: Vec<Result<(ShardRecord, bool), CorpusError>> = pool.install(|| {
        mine.par_iter()
            .map(|&s| {
                if let Some(record) = verified_record(out, s, &fingerprint)? {
                    progress(record.samples);
                    return Ok((record, false));
                }
                let record = write_shard(config, &fingerprint, out, s, progress, &rays)?;
                Ok((record, true))
            })
            .collect()
    });
    let mut report = GenerateReport {
        rays_cast: rays.load(Ordering::Relaxed),
        ..Default::default()
    };
    for r in results {
        let (record, written) = r?;
        if written {
            report.shards_written += 1;
            report.samples_written += record.samples;
            report.bytes_written += record.bytes;
        } else {
            report.shards_skipped += 1;
            report.samples_skipped += record.samples;
        }
    }
    let manifest = write_manifest(config, &fingerprint, out)?;
    report.complete = manifest.complete;
    report.corpus_samples = manifest.samples;
    Ok(report)
}

/// Refuses a folder that holds a corpus made with another configuration.
fn check_existing(out: &Path, fingerprint: &str) -> Result<(), CorpusError> {
    let manifest_path = out.join("manifest.json");
    if manifest_path.exists() {
        let m: Manifest = read_json(&manifest_path)?;
        if m.config_sha256 != fingerprint {
            return Err(CorpusError::Mismatch(format!(
                "{} holds a corpus made with other arguments (preset {}, seed {}); \
                 choose another --out or delete it",
                out.display(),
                m.preset,
                m.seed
            )));
        }
    }
    Ok(())
}

/// The record of shard `s` if the shard is finished, of this configuration, and intact.
fn verified_record(
    out: &Path,
    s: u64,
    fingerprint: &str,
) -> Result<Option<ShardRecord>, CorpusError> {
    let record_path = out.join(shard_record_file(s));
    let shard_path = out.join(shard_file(s));
    if !record_path.exists() || !shard_path.exists() {
        return Ok(None);
    }
    let Ok(record) = read_json::<ShardRecord>(&record_path) else {
        return Ok(None);
    };
    if record.config_sha256 != fingerprint {
        return Err(CorpusError::Mismatch(format!(
            "{} was made with other arguments; choose another --out or delete the folder",
            record_path.display()
        )));
    }
    let (sha, bytes) = sha256_file(&shard_path)?;
    Ok((sha == record.sha256 && bytes == record.bytes).then_some(record))
}

fn write_shard(
    config: &CorpusConfig,
    fingerprint: &str,
    out: &Path,
    s: u64,
    progress: &(dyn Fn(u64) + Sync),
    rays: &AtomicU64,
) -> Result<ShardRecord, CorpusError> {
    let shard_path = out.join(shard_file(s));
    let record_path = out.join(shard_record_file(s));
    // A stale record must not vouch for the shard being rewritten.
    for stale in [&record_path, &partial_path(&shard_path)] {
        if stale.exists() {
            std::fs::remove_file(stale).map_err(|e| CorpusError::io(stale, e))?;
        }
    }
    let mut writer = ShardWriter::create(&shard_path, &format!("{TOOL_NAME} {TOOL_VERSION}"))?;
    let mut sequences = Vec::new();
    for index in config.shard_sequences(s) {
        let plan = config.sequence(index);
        sequences.push(write_sequence(config, &plan, &mut writer, progress, rays)?);
    }
    let written = writer.finish()?;
    let record = ShardRecord {
        index: s,
        file: shard_file(s),
        config_sha256: fingerprint.to_string(),
        samples: sequences.iter().map(|q| q.samples).sum(),
        messages: written.messages,
        bytes: written.bytes,
        sha256: written.sha256,
        sequences,
    };
    write_json(&record_path, &record)?;
    Ok(record)
}

/// Resolves the world of a planned sequence.
pub fn sequence_world(plan: &SequencePlan) -> Result<sim::World, CorpusError> {
    let mut world = sim::world_file::load_world(&plan.world).map_err(CorpusError::World)?;
    if plan.start_fraction > 0.0 {
        sim::procedural::start_along_route(&mut world, plan.start_fraction);
    }
    Ok(world)
}

fn write_sequence(
    config: &CorpusConfig,
    plan: &SequencePlan,
    writer: &mut ShardWriter,
    progress: &(dyn Fn(u64) + Sync),
    rays: &AtomicU64,
) -> Result<SequenceRecord, CorpusError> {
    let world = sequence_world(plan)?;
    let mut sim = Simulator::new(world, config.sim, plan.sim_seed);
    let lidar = Lidar::new(config.lidar);
    let mut rng = ChaCha8Rng::seed_from_u64(plan.sensor_seed);
    let robot_from_sensor = config.sim.robot.robot_from_sensor;
    let period = config.lidar_period_ns();
    let t0 = log_time_ns(plan.index, 0);
    writer.write(
        TOPIC_TF,
        t0,
        &messages::frame_transform("base_link", "lidar", robot_from_sensor, t0),
    )?;
    let mut k: u64 = 0;
    let mut last = t0;
    loop {
        let t_ns = k as i64 * period;
        let enough = match plan.samples {
            Some(n) => k >= n,
            None => k > 0 && sim.is_done(),
        };
        if enough || t_ns > MAX_SEQUENCE_NS {
            break;
        }
        sim.advance_to(t_ns);
        let (world_from_robot, odom_from_robot) = sim.poses_at(t_ns);
        let scan = lidar.measure(&sim.scene(), world_from_robot * robot_from_sensor, &mut rng);
        rays.fetch_add(scan.rays_cast, Ordering::Relaxed);
        let heatmap = Lidar::heatmap(&scan, &config.grid);
        let t = log_time_ns(plan.index, t_ns);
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
        progress(1);
        last = t;
        k += 1;
    }
    let record = SequenceRecord {
        index: plan.index,
        world: plan.world.clone(),
        split: plan.split.clone(),
        samples: k,
        start_ns: t0,
        end_ns: last,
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

/// Writes `manifest.json` from the shard records present; returns it.
pub fn write_manifest(
    config: &CorpusConfig,
    fingerprint: &str,
    out: &Path,
) -> Result<Manifest, CorpusError> {
    let mut shards = Vec::new();
    for s in 0..config.shard_count() {
        let path: PathBuf = out.join(shard_record_file(s));
        if path.exists() && out.join(shard_file(s)).exists() {
            let record: ShardRecord = read_json(&path)?;
            if record.config_sha256 == fingerprint {
                shards.push(record);
            }
        }
    }
    let manifest = Manifest {
        format: MANIFEST_FORMAT.to_string(),
        tool: ToolRecord {
            name: TOOL_NAME.to_string(),
            version: TOOL_VERSION.to_string(),
        },
        preset: config.preset.clone(),
        seed: config.seed,
        config_sha256: fingerprint.to_string(),
        config: config.to_json(),
        grid: config.grid,
        heatmap_encoding: crate::grid::HEATMAP_ENCODING.to_string(),
        topics: lidar_topics(),
        shard_count: config.shard_count(),
        complete: shards.len() as u64 == config.shard_count(),
        samples: shards.iter().map(|s| s.samples).sum(),
        shards,
    };
    write_json(&out.join("manifest.json"), &manifest)?;
    Ok(manifest)
}
