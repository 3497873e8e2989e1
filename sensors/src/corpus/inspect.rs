//! What a corpus holds, and whether every shard verifies against the manifest.

use super::CorpusError;
use crate::grid::Grid;
use crate::record::RecordError;
use crate::record::manifest::{Manifest, ToolRecord, read_json};
use crate::record::reader::ShardReader;
use crate::record::writer::sha256_file;
use crate::record::{TOPIC_PAIRING, TOPICS};
use rayon::prelude::*;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

/// The verdict on one shard.
#[derive(Debug, Clone, PartialEq)]
pub struct ShardCheck {
    /// Shard index.
    pub index: u64,
    /// File name.
    pub file: String,
    /// Samples the manifest records.
    pub samples: u64,
    /// Size on disk, bytes.
    pub bytes: u64,
    /// What is wrong, if anything.
    pub problem: Option<String>,
}

/// What `bindsim inspect` reports.
#[derive(Debug, Clone, PartialEq)]
pub struct InspectReport {
    /// The manifest.
    pub manifest: Manifest,
    /// Every recorded shard's verdict.
    pub shards: Vec<ShardCheck>,
    /// Shard indices the manifest does not record (an unfinished corpus).
    pub missing: Vec<u64>,
    /// Per topic: (schema, messages), summed over verified shards.
    pub topics: BTreeMap<String, (String, u64)>,
    /// Sequences per world kind (`procedural:office` or the world name).
    pub world_kinds: BTreeMap<String, u64>,
    /// Samples per split.
    pub splits: BTreeMap<String, u64>,
    /// Bytes on disk over all shards.
    pub bytes: u64,
}

impl InspectReport {
    /// Whether the corpus is complete and every shard verifies.
    pub fn ok(&self) -> bool {
        self.missing.is_empty() && self.shards.iter().all(|s| s.problem.is_none())
    }
}

/// One shard in [`InspectSummary`].
#[derive(Debug, Serialize)]
pub struct ShardSummary<'a> {
    /// Shard index.
    pub index: u64,
    /// File name.
    pub file: &'a str,
    /// Samples the manifest records.
    pub samples: u64,
    /// Size on disk, bytes.
    pub bytes: u64,
    /// Whether it verifies.
    pub ok: bool,
    /// What is wrong, if anything.
    pub problem: Option<&'a str>,
}

/// One topic in [`InspectSummary`].
#[derive(Debug, Serialize)]
pub struct TopicSummary<'a> {
    /// Its schema.
    pub schema: &'a str,
    /// Messages over the verified shards.
    pub messages: u64,
}

/// `bindsim inspect --json`: the report as one object.
#[derive(Debug, Serialize)]
pub struct InspectSummary<'a> {
    /// The corpus folder.
    pub dir: String,
    /// Its preset.
    pub preset: &'a str,
    /// Its root seed.
    pub seed: u64,
    /// The program that wrote it.
    pub tool: &'a ToolRecord,
    /// Its heatmap grid.
    pub grid: &'a Grid,
    /// Whether every shard was written.
    pub complete: bool,
    /// Whether it is complete and every shard verifies.
    pub ok: bool,
    /// Samples the manifest records.
    pub samples: u64,
    /// Bytes on disk over all shards.
    pub bytes: u64,
    /// Shards of the corpus.
    pub shard_count: u64,
    /// Shard indices not written.
    pub missing_shards: &'a [u64],
    /// Per topic: schema and messages.
    pub topics: BTreeMap<&'a str, TopicSummary<'a>>,
    /// Sequences per world kind.
    pub world_kinds: &'a BTreeMap<String, u64>,
    /// Samples per split.
    pub split_samples: &'a BTreeMap<String, u64>,
    /// Every recorded shard's verdict.
    pub shards: Vec<ShardSummary<'a>>,
}

impl InspectReport {
    /// The report as one serialisable object; `dir` names the corpus.
    pub fn summary(&self, dir: &Path) -> InspectSummary<'_> {
        let m = &self.manifest;
        InspectSummary {
            dir: dir.display().to_string(),
            preset: &m.preset,
            seed: m.seed,
            tool: &m.tool,
            grid: &m.grid,
            complete: m.complete,
            ok: self.ok(),
            samples: m.samples,
            bytes: self.bytes,
            shard_count: m.shard_count,
            missing_shards: &self.missing,
            topics: self
                .topics
                .iter()
                .map(|(t, (schema, n))| {
                    (
                        t.as_str(),
                        TopicSummary {
                            schema,
                            messages: *n,
                        },
                    )
                })
                .collect(),
            world_kinds: &self.world_kinds,
            split_samples: &self.splits,
            shards: self
                .shards
                .iter()
                .map(|s| ShardSummary {
                    index: s.index,
                    file: &s.file,
                    samples: s.samples,
                    bytes: s.bytes,
                    ok: s.problem.is_none(),
                    problem: s.problem.as_deref(),
                })
                .collect(),
        }
    }
}

/// Reads the manifest of `dir` and verifies every shard (size, SHA-256, per-topic counts).
pub fn inspect(dir: &Path, threads: usize) -> Result<InspectReport, CorpusError> {
    let manifest_path = dir.join("manifest.json");
    if !manifest_path.exists() {
        return Err(CorpusError::Config(format!(
            "{}: no manifest.json (not a bindsim corpus, or generation never finished a shard)",
            dir.display()
        )));
    }
    let manifest: Manifest = read_json(&manifest_path)?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.max(1))
        .build()
        .map_err(|e| CorpusError::Config(format!("cannot start threads: {e}")))?;
    let checked: Vec<(ShardCheck, TopicCounts)> = pool.install(|| {
        manifest
            .shards
            .par_iter()
            .map(|record| {
                let path = dir.join(&record.file);
                let mut check = ShardCheck {
                    index: record.index,
                    file: record.file.clone(),
                    samples: record.samples,
                    bytes: 0,
                    problem: None,
                };
                match verify_shard(&path, record, &manifest) {
                    Ok((bytes, topics)) => {
                        check.bytes = bytes;
                        (check, topics)
                    }
                    Err(problem) => {
                        check.problem = Some(problem);
                        (check, BTreeMap::new())
                    }
                }
            })
            .collect()
    });
    let recorded: std::collections::BTreeSet<u64> =
        manifest.shards.iter().map(|s| s.index).collect();
    let missing = (0..manifest.shard_count)
        .filter(|s| !recorded.contains(s))
        .collect();
    let mut topics: BTreeMap<String, (String, u64)> = BTreeMap::new();
    let mut shards = Vec::new();
    for (check, t) in checked {
        for (topic, (schema, n)) in t {
            let e = topics.entry(topic).or_insert((schema, 0));
            e.1 += n;
        }
        shards.push(check);
    }
    let mut world_kinds = BTreeMap::new();
    let mut splits = BTreeMap::new();
    for q in manifest.shards.iter().flat_map(|s| &s.sequences) {
        let kind = match q.world.rsplit_once(':') {
            Some((prefix, _)) if q.world.starts_with("procedural:") => prefix.to_string(),
            _ => q.world.clone(),
        };
        *world_kinds.entry(kind).or_insert(0) += 1;
        *splits.entry(q.split.clone()).or_insert(0) += q.samples;
    }
    let bytes = shards.iter().map(|s| s.bytes).sum();
    Ok(InspectReport {
        manifest,
        shards,
        missing,
        topics,
        world_kinds,
        splits,
        bytes,
    })
}

type TopicCounts = BTreeMap<String, (String, u64)>;

fn verify_shard(
    path: &Path,
    record: &crate::record::manifest::ShardRecord,
    manifest: &Manifest,
) -> Result<(u64, TopicCounts), String> {
    if !path.exists() {
        return Err("missing".into());
    }
    let (sha, bytes) = sha256_file(path).map_err(|e| with_causes(&e))?;
    if bytes != record.bytes {
        return Err(format!(
            "size {bytes} bytes, manifest says {}",
            record.bytes
        ));
    }
    if sha != record.sha256 {
        return Err(format!(
            "sha256 {}… does not match the manifest's {}…",
            &sha[..12],
            &record.sha256[..12.min(record.sha256.len())]
        ));
    }
    let reader = ShardReader::open(path).map_err(|e: RecordError| with_causes(&e))?;
    let counts = reader.topic_counts().map_err(|e| with_causes(&e))?;
    let schemas = reader.topic_schemas().map_err(|e| with_causes(&e))?;
    let frames = |m: &str| record.frames.get(m).copied().unwrap_or(0);
    let expected = TOPICS
        .iter()
        .filter_map(|t| Some((t.topic, frames(t.frames?))));
    // Only the topics the corpus declares (a predicted corpus carries no raw scans).
    let declared = |topic: &str| manifest.topics.iter().any(|t| t.topic == topic);
    for (topic, want) in expected.filter(|(t, _)| declared(t)) {
        let got = counts.get(topic).copied().unwrap_or(0);
        if got != want {
            return Err(format!("{got} messages on {topic}, manifest says {want}"));
        }
    }
    if let Some(&pairs) = counts.get(TOPIC_PAIRING)
        && pairs != record.samples
    {
        return Err(format!(
            "{pairs} pairing records, manifest says {} samples",
            record.samples
        ));
    }
    for t in &manifest.topics {
        match schemas.get(&t.topic) {
            Some(s) if *s == t.schema => {}
            Some(s) => {
                return Err(format!(
                    "{} has schema {s}, manifest says {}",
                    t.topic, t.schema
                ));
            }
            None if record.samples == 0 => {}
            None => return Err(format!("no {} channel", t.topic)),
        }
    }
    let topics = counts
        .into_iter()
        .map(|(t, n)| {
            let schema = schemas.get(&t).cloned().unwrap_or_default();
            (t, (schema, n))
        })
        .collect();
    Ok((bytes, topics))
}

/// An error and its causes as one line (`a: b: c`), for a shard's `problem` (and what a
/// reader's error says in `bindsim fuzz`).
pub fn with_causes(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        text.push_str(": ");
        text.push_str(&c.to_string());
        cause = c.source();
    }
    text
}
