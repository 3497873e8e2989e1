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
        let buf = sim::files::read_bytes(path).map_err(|e| RecordError::io(path, e))?;
        Ok(ShardReader {
            path: path.to_path_buf(),
            buf,
        })
    }

    /// A shard already in memory; `path` names it in errors.
    pub fn from_bytes(path: &Path, buf: Vec<u8>) -> Self {
        ShardReader {
            path: path.to_path_buf(),
            buf,
        }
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

    /// Every message in file order, decompressed chunk by chunk, each chunk's CRC checked. No
    /// record may claim more than [`MAX_RECORD_BYTES`] (or the whole file, if larger): a
    /// damaged length cannot make the reader allocate what it names.
    pub fn messages(
        &self,
    ) -> Result<impl Iterator<Item = Result<RawMessage<'_>, RecordError>> + '_, RecordError> {
        let options = mcap::sans_io::LinearReaderOptions::default()
            .with_record_length_limit(self.buf.len().max(MAX_RECORD_BYTES))
            .with_validate_chunk_crcs(true);
        Ok(Messages {
            shard: self,
            reader: mcap::sans_io::MessageReader::new_with_options(options),
            at: 0,
        })
    }
}

/// The longest record a shard's reader accepts, bytes: 64 MiB, 256 times a 512 × 512 heatmap.
pub const MAX_RECORD_BYTES: usize = 64 << 20;

/// [`ShardReader::messages`]: the sans-I/O reader fed from the shard in memory.
struct Messages<'a> {
    shard: &'a ShardReader,
    reader: mcap::sans_io::MessageReader,
    /// Bytes of the shard handed to the reader so far.
    at: usize,
}

impl<'a> Iterator for Messages<'a> {
    type Item = Result<RawMessage<'a>, RecordError>;

    fn next(&mut self) -> Option<Self::Item> {
        use mcap::sans_io::MessageReadEvent;
        loop {
            match self.reader.next_event()? {
                Ok(MessageReadEvent::ReadRequest(need)) => {
                    let rest = &self.shard.buf[self.at..];
                    let n = need.min(rest.len());
                    self.reader.insert(n).copy_from_slice(&rest[..n]);
                    self.reader.notify_read(n);
                    self.at += n;
                }
                Ok(MessageReadEvent::Message(m)) => {
                    return Some(Ok(RawMessage {
                        topic: m.channel.topic.clone(),
                        schema: m
                            .channel
                            .schema
                            .as_ref()
                            .map(|s| s.name.clone())
                            .unwrap_or_default(),
                        log_time_ns: m.log_time,
                        data: m.data,
                    }));
                }
                Err(e) => return Some(Err(RecordError::corrupt(&self.shard.path, e))),
            }
        }
    }
}

impl ShardReader {
    /// Decodes every message as the readers do, by its schema — scans, heatmaps on `grid`,
    /// poses, transforms, pairing and fault records — and returns how many there were; the
    /// error names the first that fails.
    pub fn check_messages(&self, grid: &crate::grid::Grid) -> Result<u64, RecordError> {
        use super::messages::{FaultMask, Pairing, heatmap_from, scan_from};
        use foxglove::messages::{FrameTransform, LaserScan, PoseInFrame, RawImage};
        let path = self.path.as_path();
        let json = |msg: &RawMessage<'_>, e: serde_json::Error| {
            RecordError::corrupt(
                path,
                format!("{} at {} ns: {e}", msg.topic, msg.log_time_ns),
            )
        };
        let mut n = 0;
        for msg in self.messages()? {
            let msg = msg?;
            match msg.schema.as_str() {
                "foxglove.LaserScan" => drop(scan_from(&decode::<LaserScan>(path, &msg)?)),
                "foxglove.RawImage" => {
                    heatmap_from(&decode::<RawImage>(path, &msg)?, grid).map_err(|e| {
                        RecordError::corrupt(
                            path,
                            format!("{} at {} ns: {e}", msg.topic, msg.log_time_ns),
                        )
                    })?;
                }
                "foxglove.PoseInFrame" => drop(decode::<PoseInFrame>(path, &msg)?),
                "foxglove.FrameTransform" => drop(decode::<FrameTransform>(path, &msg)?),
                "bindsim.Pairing" => {
                    drop(serde_json::from_slice::<Pairing>(&msg.data).map_err(|e| json(&msg, e))?)
                }
                "bindsim.FaultMask" => drop(
                    serde_json::from_slice::<FaultMask>(&msg.data).map_err(|e| json(&msg, e))?,
                ),
                other => {
                    return Err(RecordError::corrupt(
                        path,
                        format!("{}: unknown schema \"{other}\"", msg.topic),
                    ));
                }
            }
            n += 1;
        }
        Ok(n)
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
