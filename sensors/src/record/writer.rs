//! Writing one MCAP shard: zstd chunks, Foxglove schemas, atomically published.
//!
//! The shard is written to `NAME.partial`, hashed while it streams out (the MCAP writer runs
//! without seeking, so the bytes hashed are the bytes on disk), fsynced, and only then
//! renamed to `NAME`. A killed run leaves at most a `.partial` file, which never looks
//! finished.

use super::RecordError;
use foxglove::Encode;
use mcap::write::NoSeek;
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// A writer that hashes and counts what passes through it.
struct Hashing<W: Write> {
    inner: W,
    hasher: Sha256,
    bytes: u64,
}

impl<W: Write> Write for Hashing<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.hasher.update(&buf[..n]);
        self.bytes += n as u64;
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

/// What a finished shard holds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WrittenShard {
    /// File size, bytes.
    pub bytes: u64,
    /// SHA-256 of the file, lowercase hex.
    pub sha256: String,
    /// Messages written.
    pub messages: u64,
}

/// An MCAP shard being written.
pub struct ShardWriter {
    path: PathBuf,
    partial: PathBuf,
    mcap: mcap::Writer<NoSeek<Hashing<BufWriter<File>>>>,
    schemas: BTreeMap<String, u16>,
    channels: BTreeMap<String, (u16, u32)>,
    buf: Vec<u8>,
    messages: u64,
}

impl std::fmt::Debug for ShardWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ShardWriter")
            .field("path", &self.path)
            .field("messages", &self.messages)
            .finish_non_exhaustive()
    }
}

/// The `.partial` name a shard is written under until it is complete.
pub fn partial_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".partial");
    path.with_file_name(name)
}

impl ShardWriter {
    /// Starts the shard that will be published at `path`; `library` names the writer in the
    /// MCAP header (`bindsim 0.1.0`).
    pub fn create(path: &Path, library: &str) -> Result<Self, RecordError> {
        let partial = partial_path(path);
        let file = File::create(&partial).map_err(|e| RecordError::io(&partial, e))?;
        let sink = NoSeek::new(Hashing {
            inner: BufWriter::with_capacity(1 << 20, file),
            hasher: Sha256::new(),
            bytes: 0,
        });
        let mcap = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(4 << 20))
            .disable_seeking(true)
            .library(library)
            .profile("")
            .create(sink)
            .map_err(|e| RecordError::corrupt(&partial, e))?;
        Ok(ShardWriter {
            path: path.to_path_buf(),
            partial,
            mcap,
            schemas: BTreeMap::new(),
            channels: BTreeMap::new(),
            buf: Vec::with_capacity(64 << 10),
            messages: 0,
        })
    }

    /// Writes `msg` on `topic` at `log_time_ns`; the channel and schema are added on first use.
    pub fn write<M: Encode>(
        &mut self,
        topic: &str,
        log_time_ns: u64,
        msg: &M,
    ) -> Result<(), RecordError> {
        let channel = match self.channels.get_mut(topic) {
            Some(c) => c,
            None => {
                let schema = M::get_schema().ok_or_else(|| {
                    RecordError::corrupt(&self.partial, format!("{topic}: message has no schema"))
                })?;
                let schema_id = match self.schemas.get(&schema.name) {
                    Some(id) => *id,
                    None => {
                        let id = self
                            .mcap
                            .add_schema(&schema.name, &schema.encoding, &schema.data)
                            .map_err(|e| RecordError::corrupt(&self.partial, e))?;
                        self.schemas.insert(schema.name.clone(), id);
                        id
                    }
                };
                let id = self
                    .mcap
                    .add_channel(
                        schema_id,
                        topic,
                        &M::get_message_encoding(),
                        &BTreeMap::new(),
                    )
                    .map_err(|e| RecordError::corrupt(&self.partial, e))?;
                self.channels.entry(topic.to_string()).or_insert((id, 0))
            }
        };
        self.buf.clear();
        msg.encode(&mut self.buf)
            .map_err(|e| RecordError::corrupt(&self.partial, format!("{topic}: {e}")))?;
        let header = mcap::records::MessageHeader {
            channel_id: channel.0,
            sequence: channel.1,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        channel.1 += 1;
        self.mcap
            .write_to_known_channel(&header, &self.buf)
            .map_err(|e| RecordError::corrupt(&self.partial, e))?;
        self.messages += 1;
        Ok(())
    }

    /// Writes an MCAP metadata record.
    pub fn metadata(
        &mut self,
        name: &str,
        entries: BTreeMap<String, String>,
    ) -> Result<(), RecordError> {
        self.mcap
            .write_metadata(&mcap::records::Metadata {
                name: name.to_string(),
                metadata: entries,
            })
            .map_err(|e| RecordError::corrupt(&self.partial, e))
    }

    /// Finishes the MCAP, fsyncs, and renames the shard into place.
    pub fn finish(mut self) -> Result<WrittenShard, RecordError> {
        self.mcap
            .finish()
            .map_err(|e| RecordError::corrupt(&self.partial, e))?;
        let hashing = self.mcap.into_inner().into_inner();
        let Hashing {
            inner,
            hasher,
            bytes,
        } = hashing;
        let file = inner
            .into_inner()
            .map_err(|e| RecordError::io(&self.partial, e.into_error()))?;
        file.sync_all()
            .map_err(|e| RecordError::io(&self.partial, e))?;
        drop(file);
        std::fs::rename(&self.partial, &self.path).map_err(|e| RecordError::io(&self.path, e))?;
        sim::files::sync_dir(&self.path);
        Ok(WrittenShard {
            bytes,
            sha256: hex(&hasher.finalize()),
            messages: self.messages,
        })
    }
}

/// Lowercase hex of a digest.
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// [`sim::files::write_atomic`], naming the file on error.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), RecordError> {
    sim::files::write_atomic(path, bytes).map_err(|e| RecordError::io(path, e))
}

/// SHA-256 and size of a file, streamed.
pub fn sha256_file(path: &Path) -> Result<(String, u64), RecordError> {
    use std::io::Read;
    let mut f = File::open(path).map_err(|e| RecordError::io(path, e))?;
    let mut hasher = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    let mut total = 0u64;
    loop {
        let n = f.read(&mut buf).map_err(|e| RecordError::io(path, e))?;
        if n == 0 {
            break;
        }
        hasher.update(&buf[..n]);
        total += n as u64;
    }
    Ok((hex(&hasher.finalize()), total))
}
