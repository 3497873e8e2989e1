//! The corpus manifest (`manifest.json`) and per-shard records (`shard-NNNNN.json`).

use super::RecordError;
use super::writer::write_atomically;
use crate::grid::Grid;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// Format tag of the manifest; bumped on incompatible changes.
pub const MANIFEST_FORMAT: &str = "bindsim-corpus/1";

/// One sequence (a continuous drive through one world).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SequenceRecord {
    /// Index within the corpus.
    pub index: u64,
    /// World name (`procedural:office:123`, `hallway`, or a file path).
    pub world: String,
    /// `train` or `val`; split by world.
    pub split: String,
    /// Samples written (paired samples, or LiDAR scans when every frame is recorded).
    pub samples: u64,
    /// Frames written per modality.
    pub frames: BTreeMap<String, u64>,
    /// Largest |capture − anchor| time per paired modality, ns.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub max_skew_ns: BTreeMap<String, i64>,
    /// Log time of the first frame, ns since the Unix epoch.
    pub start_ns: u64,
    /// Log time of the last frame, ns since the Unix epoch.
    pub end_ns: u64,
}

/// One finished shard.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShardRecord {
    /// Index within the corpus.
    pub index: u64,
    /// File name inside the corpus folder.
    pub file: String,
    /// SHA-256 of the file config this shard was made with (see [`Manifest::config_sha256`]).
    pub config_sha256: String,
    /// Samples in the shard.
    pub samples: u64,
    /// Frames per modality in the shard.
    pub frames: BTreeMap<String, u64>,
    /// Messages in the shard.
    pub messages: u64,
    /// File size, bytes.
    pub bytes: u64,
    /// SHA-256 of the file, hex.
    pub sha256: String,
    /// The sequences it holds, in order.
    pub sequences: Vec<SequenceRecord>,
}

/// A topic of the corpus.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TopicRecord {
    /// Topic name.
    pub topic: String,
    /// Foxglove schema name.
    pub schema: String,
    /// What it carries.
    pub description: String,
}

impl TopicRecord {
    /// The manifest entry of a topic of [`TOPICS`](super::TOPICS).
    pub fn of(info: &super::TopicInfo) -> Self {
        TopicRecord {
            topic: info.topic.into(),
            schema: info.schema.into(),
            description: info.description.into(),
        }
    }
}

/// The tool that wrote a corpus.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ToolRecord {
    /// `bindsim`.
    pub name: String,
    /// Its version.
    pub version: String,
}

/// The manifest of a corpus.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// [`MANIFEST_FORMAT`].
    pub format: String,
    /// The writing tool.
    pub tool: ToolRecord,
    /// Preset (`pretrain`, `quick`, `world`).
    pub preset: String,
    /// Root seed.
    pub seed: u64,
    /// SHA-256 of the canonical JSON of `config`: shards made with another config are refused.
    pub config_sha256: String,
    /// The effective corpus configuration.
    pub config: serde_json::Value,
    /// The shared range-azimuth grid of every heatmap.
    pub grid: Grid,
    /// How heatmap values are encoded.
    pub heatmap_encoding: String,
    /// Topics present.
    pub topics: Vec<TopicRecord>,
    /// Number of shards the corpus has when complete.
    pub shard_count: u64,
    /// Whether every shard is present and recorded.
    pub complete: bool,
    /// Samples in the recorded shards.
    pub samples: u64,
    /// The recorded shards, by index.
    pub shards: Vec<ShardRecord>,
}

/// Reads a JSON file into `T`, its seal checked ([`super::seal`]), naming the file on error.
pub fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T, RecordError> {
    let text = sim::files::read_text(path).map_err(|e| RecordError::io(path, e))?;
    let text = super::seal::unseal(&text).map_err(|e| RecordError::corrupt(path, e))?;
    serde_json::from_str(&text).map_err(|e| {
        RecordError::corrupt(
            path,
            format!("line {} column {}: {e}", e.line(), e.column()),
        )
    })
}

/// Writes `value` as pretty JSON, sealed ([`super::seal`]), atomically.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), RecordError> {
    let text = serde_json::to_string_pretty(value).map_err(|e| RecordError::corrupt(path, e))?;
    write_atomically(path, super::seal::seal(&text).as_bytes())
}
