//! Reading MCAP shards back: per-topic counts, messages, decoding.

use super::RecordError;
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One message of a shard.
#[derive(Debug, Clone)]
pub struct RawMessage<'a> {
    /// Its topic.
    pub topic: String,
    /// Its schema's name (`foxglove.LaserScan`).
    pub schema: String,
    /// Log time, nanoseconds since the Unix epoch.
    pub log_time_ns: u64,
    /// The encoded message.
    pub data: Cow<'a, [u8]>,
}

/// A shard loaded into memory.
#[derive(Debug)]
pub struct ShardReader {
    path: PathBuf,
    buf: Vec<u8>,
}

impl ShardReader {
    /// Reads the whole shard.
    pub fn open(path: &Path) -> Result<Self, RecordError> {
        let buf = std::fs::read(path).map_err(|e| RecordError::io(path, e))?;
        Ok(ShardReader {
            path: path.to_path_buf(),
            buf,
        })
    }

    /// The shard's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Message count per topic, from the summary section (sorted by topic).
    pub fn topic_counts(&self) -> Result<BTreeMap<String, u64>, RecordError> {
        let summary = mcap::Summary::read(&self.buf)
            .map_err(|e| RecordError::corrupt(&self.path, e))?
            .ok_or_else(|| {
                RecordError::corrupt(&self.path, "no MCAP summary section (truncated?)")
            })?;
        let stats = summary
            .stats
            .ok_or_else(|| RecordError::corrupt(&self.path, "no MCAP statistics record"))?;
        let mut counts = BTreeMap::new();
        for (id, n) in stats.channel_message_counts {
            let channel = summary.channels.get(&id).ok_or_else(|| {
                RecordError::corrupt(&self.path, format!("statistics name unknown channel {id}"))
            })?;
            *counts.entry(channel.topic.clone()).or_insert(0) += n;
        }
        Ok(counts)
    }

    /// Schema name per topic (sorted by topic).
    pub fn topic_schemas(&self) -> Result<BTreeMap<String, String>, RecordError> {
        let summary = mcap::Summary::read(&self.buf)
            .map_err(|e| RecordError::corrupt(&self.path, e))?
            .ok_or_else(|| {
                RecordError::corrupt(&self.path, "no MCAP summary section (truncated?)")
            })?;
        Ok(summary
            .channels
            .values()
            .map(|c| {
                (
                    c.topic.clone(),
                    c.schema
                        .as_ref()
                        .map(|s| s.name.clone())
                        .unwrap_or_default(),
                )
            })
            .collect())
    }

    /// Every message in file order, decompressed chunk by chunk.
    pub fn messages(
        &self,
    ) -> Result<impl Iterator<Item = Result<RawMessage<'_>, RecordError>> + '_, RecordError> {
        let stream =
            mcap::MessageStream::new(&self.buf).map_err(|e| RecordError::corrupt(&self.path, e))?;
        Ok(stream.map(|m| {
            let m = m.map_err(|e| RecordError::corrupt(&self.path, e))?;
            Ok(RawMessage {
                topic: m.channel.topic.clone(),
                schema: m
                    .channel
                    .schema
                    .as_ref()
                    .map(|s| s.name.clone())
                    .unwrap_or_default(),
                log_time_ns: m.log_time,
                data: m.data,
            })
        }))
    }
}

/// Decodes a protobuf message, naming the shard and topic on failure.
pub fn decode<M: prost::Message + Default>(
    path: &Path,
    msg: &RawMessage<'_>,
) -> Result<M, RecordError> {
    M::decode(msg.data.as_ref()).map_err(|e| {
        RecordError::corrupt(
            path,
            format!("{} at {} ns: {e}", msg.topic, msg.log_time_ns),
        )
    })
}
