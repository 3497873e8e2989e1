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

    /// Reads the whole shard and checks it is the file a manifest recorded: `bytes` long,
    /// with SHA-256 `sha256` (hex). A bit flip anywhere, or a truncation, is an error naming
    /// the shard, before any of it is decoded.
    pub fn open_verified(path: &Path, bytes: u64, sha256: &str) -> Result<Self, RecordError> {
        use sha2::{Digest, Sha256};
        let reader = ShardReader::open(path)?;
        let len = reader.buf.len() as u64;
        if len != bytes {
            return Err(RecordError::corrupt(
                path,
                format!("damaged or truncated: {len} bytes, the manifest says {bytes}"),
            ));
        }
        let digest = super::writer::hex(&Sha256::digest(&reader.buf));
        if digest != sha256 {
            return Err(RecordError::corrupt(
                path,
                format!(
                    "damaged: sha256 {}… does not match the manifest's {}…",
                    &digest[..12],
                    sha256.get(..12).unwrap_or(sha256)
                ),
            ));
        }
        Ok(reader)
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
    /// record may claim more than [`MAX_RECORD_BYTES`] (or the whole file, if larger), no
    /// chunk more than [`MAX_CHUNK_BYTES`] decompressed: a damaged or hostile length cannot
    /// make the reader allocate what it names.
    pub fn messages(
        &self,
    ) -> Result<impl Iterator<Item = Result<RawMessage<'_>, RecordError>> + '_, RecordError> {
        self.check_chunk_sizes()?;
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

/// The most a chunk of a shard may decompress to, bytes: 256 MiB, 64 times the 4 MiB chunks
/// bindsim writes.
pub const MAX_CHUNK_BYTES: u64 = 256 << 20;

impl ShardReader {
    /// Walks the shard's top-level records (opcode, u64 length, body;
    /// <https://mcap.dev/spec#records>) and refuses a chunk (opcode 0x06) whose uncompressed
    /// size, after its start and end times, passes [`MAX_CHUNK_BYTES`]. Broken framing ends
    /// the walk: the MCAP reader then names what is wrong.
    fn check_chunk_sizes(&self) -> Result<(), RecordError> {
        let buf = &self.buf;
        let u64_at = |at: usize| -> Option<u64> {
            Some(u64::from_le_bytes(buf.get(at..at + 8)?.try_into().ok()?))
        };
        let mut at = 8;
        while let (Some(&op), Some(len)) = (buf.get(at), u64_at(at + 1)) {
            if op == 0x06
                && let Some(claimed) = u64_at(at + 9 + 16)
                && claimed > MAX_CHUNK_BYTES
            {
                return Err(RecordError::corrupt(
                    &self.path,
                    format!(
                        "the chunk at byte {at} claims {claimed} bytes decompressed, more than \
                         the {} MiB limit of a chunk",
                        MAX_CHUNK_BYTES >> 20
                    ),
                ));
            }
            let Some(next) = usize::try_from(len)
                .ok()
                .and_then(|n| (at + 9).checked_add(n))
            else {
                break;
            };
            at = next;
        }
        Ok(())
    }
}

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

#[cfg(test)]
mod tests {
    use super::*;

    /// An MCAP of one uncompressed chunk holding one message whose data is `payload`.
    fn one_message_shard(payload: &[u8]) -> Vec<u8> {
        let mut out = std::io::Cursor::new(Vec::new());
        {
            let mut w = mcap::WriteOptions::new()
                .compression(None)
                .create(&mut out)
                .expect("writer");
            let schema = w.add_schema("t", "jsonschema", b"{}").expect("schema");
            let channel = w
                .add_channel(schema, "/t", "json", &BTreeMap::new())
                .expect("channel");
            let header = mcap::records::MessageHeader {
                channel_id: channel,
                sequence: 0,
                log_time: 7,
                publish_time: 7,
            };
            w.write_to_known_channel(&header, payload).expect("message");
            w.finish().expect("finish");
        }
        out.into_inner()
    }

    /// An MCAP record: opcode, length, body.
    fn record(op: u8, body: &[u8]) -> Vec<u8> {
        let mut r = vec![op];
        r.extend((body.len() as u64).to_le_bytes());
        r.extend(body);
        r
    }

    fn string(s: &str) -> Vec<u8> {
        let mut b = (s.len() as u32).to_le_bytes().to_vec();
        b.extend(s.as_bytes());
        b
    }

    /// A shard of one zstd chunk holding `inner` and claiming `uncompressed` bytes.
    fn one_chunk_shard(inner: &[u8], uncompressed: u64) -> Vec<u8> {
        let compressed = zstd::bulk::compress(inner, 3).expect("zstd");
        let mut chunk = Vec::new();
        chunk.extend(0u64.to_le_bytes()); // message start time
        chunk.extend(0u64.to_le_bytes()); // message end time
        chunk.extend(uncompressed.to_le_bytes()); // uncompressed size
        chunk.extend(0u32.to_le_bytes()); // uncompressed CRC: none
        chunk.extend(string("zstd"));
        chunk.extend((compressed.len() as u64).to_le_bytes());
        chunk.extend(&compressed);
        let mut bytes = b"\x89MCAP0\r\n".to_vec();
        bytes.extend(record(0x01, &[string(""), string("test")].concat())); // header
        bytes.extend(record(0x06, &chunk));
        bytes.extend(record(0x0f, &0u32.to_le_bytes())); // data end
        bytes.extend(record(0x02, &[0u8; 20])); // footer
        bytes.extend(b"\x89MCAP0\r\n");
        bytes
    }

    #[test]
    fn a_compressed_chunk_naming_an_exabyte_record_is_an_error_not_an_abort() {
        // Inside the chunk, once decompressed: a message record claiming 2⁶⁰ bytes (the
        // fuzzer's finding: the mcap crate's stream reserved what the length said).
        let mut inner = vec![0x05];
        inner.extend((1u64 << 60).to_le_bytes());
        inner.extend([0u8; 22]);
        let bytes = one_chunk_shard(&inner, inner.len() as u64);
        let shard = ShardReader::from_bytes(Path::new("bomb.mcap"), bytes);
        let first = shard.messages().expect("stream").next().expect("an item");
        let e = first.expect_err("an exabyte record");
        assert!(e.to_string().contains("bomb.mcap"), "{e}");
    }

    #[test]
    fn a_chunk_claiming_to_decompress_to_terabytes_is_an_error_not_an_allocation() {
        let mut inner = vec![0x05];
        inner.extend(30u64.to_le_bytes());
        inner.extend([0u8; 30]);
        for claimed in [1u64 << 40, 5 << 30] {
            let shard =
                ShardReader::from_bytes(Path::new("bomb.mcap"), one_chunk_shard(&inner, claimed));
            // Refused before the first chunk is touched.
            let e = shard.messages().err().expect("a terabyte chunk");
            assert!(e.to_string().contains("bomb.mcap"), "{claimed}: {e}");
            assert!(e.to_string().contains("256 MiB limit of a chunk"), "{e}");
        }
    }

    #[test]
    fn a_record_length_past_the_limit_is_an_error_not_an_allocation() {
        let payload = b"the message payload";
        let bytes = one_message_shard(payload);
        let path = Path::new("s.mcap");
        // The messages' data, or the first error.
        let read = |bytes: Vec<u8>| -> Result<Vec<Vec<u8>>, RecordError> {
            let shard = ShardReader::from_bytes(path, bytes);
            shard
                .messages()?
                .map(|m| m.map(|m| m.data.into_owned()))
                .collect()
        };
        let messages = read(bytes.clone()).expect("intact");
        assert_eq!(messages.len(), 1);
        assert_eq!(messages[0], payload);
        // The message record: opcode 0x05, u64 length, then channel (2), sequence (4), log and
        // publish time (8 + 8) before the data. A length of 2⁶⁰ asks for an exabyte.
        let at = bytes
            .windows(payload.len())
            .position(|w| w == payload)
            .expect("payload")
            - 22
            - 9;
        assert_eq!(bytes[at], 0x05, "a message record");
        let mut damaged = bytes.clone();
        damaged[at + 1..at + 9].copy_from_slice(&(1u64 << 60).to_le_bytes());
        let e = read(damaged).expect_err("damaged");
        assert!(e.to_string().contains("s.mcap"), "{e}");
        // A flipped byte of the payload fails the chunk's CRC.
        let mut flipped = bytes;
        let p = at + 9 + 22;
        flipped[p] ^= 0x20;
        let e = read(flipped).expect_err("flipped");
        assert!(e.to_string().contains("s.mcap"), "{e}");
    }
}
