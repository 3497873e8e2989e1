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
use super::config::{CorpusConfig, WorldSource};
use super::sequence::{Counters, Sensors, write_sequence};
use crate::record::manifest::{
    MANIFEST_FORMAT, Manifest, ShardRecord, ToolRecord, TopicRecord, read_json, write_json,
};
use crate::record::writer::{ShardWriter, hex, partial_path, sha256_file};
use crate::record::{Recorded, TOPICS};
use rayon::prelude::*;
use sha2::{Digest, Sha256};
use sim::field::FieldError;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;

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
    /// Rays cast by this run's sensors.
    pub rays_cast: u64,
    /// Frames this run captured per modality (LiDAR, radar, sonar).
    pub frames: [u64; 3],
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

/// The topics a corpus of `config` holds, in manifest order.
pub fn topics(config: &CorpusConfig) -> Vec<TopicRecord> {
    let paired = config.modalities.len() > 1
        && matches!(config.recording, super::config::Recording::Paired { .. });
    TOPICS
        .iter()
        .filter(|t| match t.recorded {
            Recorded::Always => true,
            Recorded::With(m) => config.has(m),
            Recorded::Paired => paired,
            Recorded::Predicted => false,
            Recorded::Faulted(m) => config.faulted(m),
        })
        .map(TopicRecord::of)
        .collect()
}

/// Generates (or resumes) the corpus of `config` in `out`.
pub fn generate(
    config: &CorpusConfig,
    out: &Path,
    options: &GenerateOptions,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<GenerateReport, CorpusError> {
    config.validate()?;
    if let Some((k, n)) = options.shard
        && (n == 0 || k >= n)
    {
        return Err(FieldError::new("shard", format!("{k} of {n}: need 0 <= K < N")).into());
    }
    match &config.worlds {
        WorldSource::Named { world } => {
            sim::world_file::load_world(world).map_err(CorpusError::World)?;
        }
        WorldSource::Held { worlds } => {
            for w in worlds {
                sim::world_file::load_world(w).map_err(CorpusError::World)?;
            }
        }
        WorldSource::Procedural => {}
    }
    // Never into a folder holding anything but this corpus (or another job's part of it).
    let earlier = sim::files::named(&["manifest.json", "shard-*"]);
    sim::files::claim_out_dir(out, "generate", &[], &earlier)
        .map_err(|e| FieldError::new("out", e))?;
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

    let counters = Counters::default();
    let results: Vec<Result<(ShardRecord, bool), CorpusError>> = pool.install(|| {
        mine.par_iter()
            .map(|&s| {
                if let Some(record) = verified_record(out, s, &fingerprint)? {
                    progress(record.samples);
                    return Ok((record, false));
                }
                let record = write_shard(config, &fingerprint, out, s, progress, &counters)?;
                Ok((record, true))
            })
            .collect()
    });
    let mut report = GenerateReport {
        rays_cast: counters.rays.load(Ordering::Relaxed),
        frames: [0, 1, 2].map(|i| counters.frames[i].load(Ordering::Relaxed)),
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
            let message = format!(
                "{} holds a corpus made with other arguments (preset {}, seed {}); \
                 choose another folder or delete it",
                out.display(),
                m.preset,
                m.seed
            );
            return Err(FieldError::new("out", message).into());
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
        let message = format!(
            "{} was made with other arguments; choose another folder or delete it",
            record_path.display()
        );
        return Err(FieldError::new("out", message).into());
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
    counters: &Counters,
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
    let sensors = Sensors::new(config);
    let mut sequences = Vec::new();
    for index in config.shard_sequences(s) {
        let plan = config.sequence(index);
        sequences.push(write_sequence(
            config,
            &sensors,
            &plan,
            &mut writer,
            progress,
            counters,
        )?);
    }
    let mut frames = BTreeMap::new();
    for q in &sequences {
        for (m, n) in &q.frames {
            *frames.entry(m.clone()).or_insert(0) += n;
        }
    }
    let written = writer.finish()?;
    let record = ShardRecord {
        index: s,
        file: shard_file(s),
        config_sha256: fingerprint.to_string(),
        samples: sequences.iter().map(|q| q.samples).sum(),
        frames,
        messages: written.messages,
        bytes: written.bytes,
        sha256: written.sha256,
        sequences,
    };
    write_json(&record_path, &record)?;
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
        topics: topics(config),
        shard_count: config.shard_count(),
        complete: shards.len() as u64 == config.shard_count(),
        samples: shards.iter().map(|s| s.samples).sum(),
        shards,
    };
    write_json(&out.join("manifest.json"), &manifest)?;
    Ok(manifest)
}
