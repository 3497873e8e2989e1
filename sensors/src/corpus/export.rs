//! Tensors for training elsewhere: a corpus as safetensors or `.npz` files, one per shard,
//! and an index.
//!
//! `OUT/shard-NNNNN.safetensors` (<https://huggingface.co/docs/safetensors>: an 8-byte
//! little-endian header length, a JSON header naming each tensor's dtype, shape and byte
//! range, then the bytes), or `OUT/shard-NNNNN.npz` (numpy's `savez`: a ZIP of `.npy` arrays,
//! stored uncompressed), holds, for each heatmap topic `M` of the corpus (`lidar`, `radar`,
//! `sonar`, `predicted`), every frame of the shard in log-time order:
//!
//! | tensor | dtype | shape | what |
//! |---|---|---|---|
//! | `M.heatmaps` | U8 | `[N, H, W]` | the mono8 heatmaps as recorded: H range bins (row 0 nearest), W azimuth bins (column 0 the sensor's right) |
//! | `M.t_ns` | I64 | `[N]` | capture log time, ns since the Unix epoch |
//! | `M.sequence` | I64 | `[N]` | the sequence the frame belongs to |
//! | `M.pose` | F64 | `[N, 3]` | ground truth base pose in the world at capture (x m, y m, yaw rad); NaN if none was logged |
//! | `M.odometry` | F64 | `[N, 3]` | wheel odometry pose in `odom` at capture; NaN if none |
//!
//! and, for a paired corpus, per sample in log-time order `pairing.t_ns` (the anchor's time),
//! `pairing.sequence`, and `pairing.M`: the index into `M.*` of each member frame.
//! `OUT/index.json` (sealed) lists the shards with their counts and SHA-256, the grid, and
//! every sequence with its split and world. Each file is written atomically; the index last.

use super::CorpusError;
use super::reader::CorpusReader;
use crate::grid::Grid;
use crate::record::manifest::{ShardRecord, write_json};
use crate::record::messages::{Pairing, pose2};
use crate::record::reader::decode;
use crate::record::writer::hex;
use crate::record::{RecordError, TOPIC_GROUND_TRUTH, TOPIC_ODOMETRY, TOPIC_PAIRING};
use foxglove::messages::{PoseInFrame, RawImage};
use serde::Serialize;
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

/// Format tag of `index.json` and of every file's `__metadata__`.
pub const EXPORT_FORMAT: &str = "bindsim-tensors/1";

/// What an export wrote.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ExportReport {
    /// Files written (shards).
    pub files: u64,
    /// Bytes written into them.
    pub bytes: u64,
    /// Heatmap frames exported, all topics.
    pub frames: u64,
}

/// `index.json`.
#[derive(Debug, Serialize)]
struct Index<'a> {
    format: &'static str,
    corpus: String,
    grid: &'a Grid,
    /// Tensor name prefix → topic.
    heatmaps: BTreeMap<&'static str, &'static str>,
    shards: Vec<IndexShard>,
    sequences: Vec<IndexSequence>,
}

#[derive(Debug, Serialize)]
struct IndexShard {
    file: String,
    /// The corpus shard it came from.
    source: String,
    frames: BTreeMap<String, u64>,
    samples: u64,
    bytes: u64,
    sha256: String,
}

#[derive(Debug, Serialize)]
struct IndexSequence {
    index: u64,
    split: String,
    world: String,
    shard: String,
}

/// One tensor of a file being assembled.
struct Tensor {
    name: String,
    dtype: &'static str,
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

/// The frames of one heatmap topic in a shard, in file order until sorted.
#[derive(Default)]
struct Frames {
    t_ns: Vec<u64>,
    heatmaps: Vec<u8>,
}

/// The file format of an export.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// safetensors.
    Safetensors,
    /// numpy's `.npz`.
    Npz,
}

impl Format {
    /// Every format, by name.
    pub const ALL: [(&'static str, Format); 2] =
        [("safetensors", Format::Safetensors), ("npz", Format::Npz)];

    /// The files' extension.
    fn extension(self) -> &'static str {
        match self {
            Format::Safetensors => "safetensors",
            Format::Npz => "npz",
        }
    }
}

impl std::str::FromStr for Format {
    type Err = sim::field::UnknownName;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Format::ALL
            .iter()
            .find(|(name, _)| *name == s)
            .map(|&(_, f)| f)
            .ok_or_else(|| sim::field::UnknownName {
                what: "format",
                name: s.to_string(),
                known: "safetensors, npz",
            })
    }
}

/// Exports the corpus in `corpus` to `out` (which must exist and be the caller's to fill) as
/// `format` on `threads` threads.
pub fn export(
    corpus: &Path,
    out: &Path,
    format: Format,
    threads: usize,
) -> Result<ExportReport, CorpusError> {
    let reader = CorpusReader::open(corpus)?;
    let heatmaps: BTreeMap<&'static str, &'static str> = crate::record::heatmap_topics()
        .filter(|(topic, _)| reader.has_topic(topic))
        .map(|(topic, name)| (name, topic))
        .collect();
    if heatmaps.is_empty() {
        return Err(RecordError::corrupt(corpus, "no heatmap topic to export").into());
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.max(1))
        .build()
        .map_err(|e| CorpusError::Config(format!("cannot start {threads} threads: {e}")))?;
    let shards = &reader.manifest().shards;
    let written: Vec<Result<IndexShard, CorpusError>> = pool.install(|| {
        use rayon::prelude::*;
        shards
            .par_iter()
            .map(|shard| export_shard(&reader, shard, &heatmaps, out, format))
            .collect()
    });
    let written: Vec<IndexShard> = written.into_iter().collect::<Result<_, _>>()?;
    let report = ExportReport {
        files: written.len() as u64,
        bytes: written.iter().map(|s| s.bytes).sum(),
        frames: written.iter().flat_map(|s| s.frames.values()).sum(),
    };
    let sequences = reader
        .sequences()
        .map(|s| IndexSequence {
            index: s.record.index,
            split: s.record.split.clone(),
            world: s.record.world.clone(),
            shard: file_name(s.shard, format),
        })
        .collect();
    let index = Index {
        format: EXPORT_FORMAT,
        corpus: corpus.display().to_string(),
        grid: reader.grid(),
        heatmaps,
        shards: written,
        sequences,
    };
    write_json(&out.join("index.json"), &index)?;
    Ok(report)
}

/// The exported file of `shard`.
fn file_name(shard: &ShardRecord, format: Format) -> String {
    format!("shard-{:05}.{}", shard.index, format.extension())
}

fn export_shard(
    reader: &CorpusReader,
    shard: &ShardRecord,
    heatmaps: &BTreeMap<&'static str, &'static str>,
    out: &Path,
    format: Format,
) -> Result<IndexShard, CorpusError> {
    let grid = *reader.grid();
    let mut content = read_shard(reader, shard, heatmaps, &grid)?;
    let sequence_of = |t: u64| -> i64 {
        shard
            .sequences
            .iter()
            .find(|q| (q.start_ns..=q.end_ns).contains(&t))
            .map_or(-1, |q| q.index as i64)
    };
    let mut tensors = Vec::new();
    let mut counts = BTreeMap::new();
    // Where each topic's frame times sit in its time-ordered tensors, for the pairing.
    let mut position: BTreeMap<&str, BTreeMap<u64, usize>> = BTreeMap::new();
    for (&name, f) in &mut content.frames {
        let t_ns = topic_tensors(
            name,
            f,
            &content.truth,
            &content.odometry,
            &grid,
            &sequence_of,
            &mut tensors,
        );
        counts.insert(name.to_string(), t_ns.len() as u64);
        position.insert(
            name,
            t_ns.iter().enumerate().map(|(i, &t)| (t, i)).collect(),
        );
    }
    let pairings = &mut content.pairings;
    pairings.sort_by_key(|(t, _)| *t);
    if !pairings.is_empty() {
        pairing_tensors(pairings, &position, &sequence_of, &mut tensors);
    }
    let file = file_name(shard, format);
    let path = out.join(&file);
    let metadata = BTreeMap::from([
        ("format", EXPORT_FORMAT.to_string()),
        ("source", shard.file.clone()),
        (
            "grid",
            serde_json::to_string(&grid).unwrap_or_else(|e| unreachable!("a grid serialises: {e}")),
        ),
    ]);
    let (bytes, sha256) = match format {
        Format::Safetensors => write_safetensors(&path, &tensors, &metadata)?,
        Format::Npz => write_npz(&path, &tensors)?,
    };
    Ok(IndexShard {
        file,
        source: shard.file.clone(),
        frames: counts,
        samples: pairings.len() as u64,
        bytes,
        sha256,
    })
}

/// What an export takes from one shard: each heatmap topic's frames, the poses by time, the
/// pairing records.
struct ShardContent {
    frames: BTreeMap<&'static str, Frames>,
    truth: BTreeMap<u64, [f64; 3]>,
    odometry: BTreeMap<u64, [f64; 3]>,
    pairings: Vec<(u64, Pairing)>,
}

/// Reads `shard`'s heatmaps (topics `heatmaps`, named by their values' keys; each must be a
/// mono8 image on `grid`), poses and pairings.
fn read_shard(
    reader: &CorpusReader,
    shard: &ShardRecord,
    heatmaps: &BTreeMap<&'static str, &'static str>,
    grid: &Grid,
) -> Result<ShardContent, CorpusError> {
    let cells = grid.len();
    let mut content = ShardContent {
        frames: BTreeMap::new(),
        truth: BTreeMap::new(),
        odometry: BTreeMap::new(),
        pairings: Vec::new(),
    };
    let topic_name: BTreeMap<&str, &'static str> = heatmaps
        .iter()
        .map(|(&name, &topic)| (topic, name))
        .collect();
    reader.for_each_shard_message(shard, |path, msg| {
        if let Some(&name) = topic_name.get(msg.topic.as_str()) {
            let image: RawImage = decode(path, &msg)?;
            if image.encoding != "mono8"
                || image.width != grid.azimuth_bins
                || image.height != grid.range_bins
                || image.data.len() != cells
            {
                return Err(RecordError::corrupt(
                    path,
                    format!(
                        "{} at {} ns: a {}x{} {} image, not a mono8 heatmap on the {}x{} grid",
                        msg.topic,
                        msg.log_time_ns,
                        image.width,
                        image.height,
                        image.encoding,
                        grid.azimuth_bins,
                        grid.range_bins
                    ),
                ));
            }
            let f = content.frames.entry(name).or_default();
            f.t_ns.push(msg.log_time_ns);
            f.heatmaps.extend_from_slice(&image.data);
        } else if msg.topic == TOPIC_GROUND_TRUTH || msg.topic == TOPIC_ODOMETRY {
            let p: PoseInFrame = decode(path, &msg)?;
            if let Some(pose) = &p.pose {
                let q = pose2(pose);
                let map = if msg.topic == TOPIC_GROUND_TRUTH {
                    &mut content.truth
                } else {
                    &mut content.odometry
                };
                map.insert(msg.log_time_ns, [q.x_m, q.y_m, q.theta_rad]);
            }
        } else if msg.topic == TOPIC_PAIRING {
            let pairing: Pairing = serde_json::from_slice(msg.data.as_ref())
                .map_err(|e| RecordError::corrupt(path, format!("{TOPIC_PAIRING}: {e}")))?;
            content.pairings.push((msg.log_time_ns, pairing));
        }
        Ok::<(), RecordError>(())
    })?;
    Ok(content)
}

/// Appends topic `name`'s tensors (heatmaps, times, sequences, true and odometry poses, a
/// pose NaN where none was recorded at a frame's time) in time order, releasing its
/// heatmaps; returns the frame times in that order.
fn topic_tensors(
    name: &str,
    f: &mut Frames,
    truth: &BTreeMap<u64, [f64; 3]>,
    odometry: &BTreeMap<u64, [f64; 3]>,
    grid: &Grid,
    sequence_of: &impl Fn(u64) -> i64,
    tensors: &mut Vec<Tensor>,
) -> Vec<u64> {
    let cells = grid.len();
    let pose_at =
        |map: &BTreeMap<u64, [f64; 3]>, t: u64| map.get(&t).copied().unwrap_or([f64::NAN; 3]);
    let mut order: Vec<usize> = (0..f.t_ns.len()).collect();
    order.sort_by_key(|&k| f.t_ns[k]);
    let n = order.len();
    let mut images = Vec::with_capacity(n * cells);
    let (mut t_ns, mut seq, mut pose, mut odom) = (
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(3 * n),
        Vec::with_capacity(3 * n),
    );
    for &k in &order {
        let t = f.t_ns[k];
        images.extend_from_slice(&f.heatmaps[k * cells..(k + 1) * cells]);
        t_ns.push(t as i64);
        seq.push(sequence_of(t));
        pose.extend(pose_at(truth, t));
        odom.extend(pose_at(odometry, t));
    }
    f.heatmaps = Vec::new();
    let rows = grid.range_bins as usize;
    let cols = grid.azimuth_bins as usize;
    tensors.push(Tensor::new(
        format!("{name}.heatmaps"),
        "U8",
        vec![n, rows, cols],
        images,
    ));
    tensors.push(Tensor::of_i64(format!("{name}.t_ns"), &t_ns));
    tensors.push(Tensor::of_i64(format!("{name}.sequence"), &seq));
    tensors.push(Tensor::of_f64(format!("{name}.pose"), vec![n, 3], &pose));
    tensors.push(Tensor::of_f64(
        format!("{name}.odometry"),
        vec![n, 3],
        &odom,
    ));
    order.iter().map(|&k| f.t_ns[k]).collect()
}

/// Appends the pairing's tensors: each record's time and sequence, and per topic the index
/// of the record's frame in that topic's tensors (−1 where it has none).
fn pairing_tensors(
    pairings: &[(u64, Pairing)],
    position: &BTreeMap<&str, BTreeMap<u64, usize>>,
    sequence_of: &impl Fn(u64) -> i64,
    tensors: &mut Vec<Tensor>,
) {
    let t: Vec<i64> = pairings.iter().map(|(t, _)| *t as i64).collect();
    let seq: Vec<i64> = pairings.iter().map(|(t, _)| sequence_of(*t)).collect();
    tensors.push(Tensor::of_i64("pairing.t_ns".into(), &t));
    tensors.push(Tensor::of_i64("pairing.sequence".into(), &seq));
    for (&name, at) in position {
        let index: Vec<i64> = pairings
            .iter()
            .map(|(_, p)| {
                p.frames_ns
                    .get(name)
                    .and_then(|t| at.get(t))
                    .map_or(-1, |&i| i as i64)
            })
            .collect();
        tensors.push(Tensor::of_i64(format!("pairing.{name}"), &index));
    }
}

impl Tensor {
    fn new(name: String, dtype: &'static str, shape: Vec<usize>, bytes: Vec<u8>) -> Self {
        Tensor {
            name,
            dtype,
            shape,
            bytes,
        }
    }

    fn of_i64(name: String, values: &[i64]) -> Self {
        let bytes = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        Tensor::new(name, "I64", vec![values.len()], bytes)
    }

    fn of_f64(name: String, shape: Vec<usize>, values: &[f64]) -> Self {
        let bytes = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        Tensor::new(name, "F64", shape, bytes)
    }
}

/// A file written through a temporary beside it, hashed as it goes.
struct HashedFile {
    path: std::path::PathBuf,
    partial: std::path::PathBuf,
    w: std::io::BufWriter<std::fs::File>,
    hasher: Sha256,
    bytes: u64,
}

impl HashedFile {
    fn create(path: &Path) -> Result<Self, RecordError> {
        let partial = sim::files::partial_path(path);
        let file = std::fs::File::create(&partial).map_err(|e| RecordError::io(&partial, e))?;
        Ok(HashedFile {
            path: path.to_path_buf(),
            w: std::io::BufWriter::with_capacity(1 << 20, file),
            partial,
            hasher: Sha256::new(),
            bytes: 0,
        })
    }

    fn put(&mut self, bytes: &[u8]) -> Result<(), RecordError> {
        self.hasher.update(bytes);
        self.bytes += bytes.len() as u64;
        self.w
            .write_all(bytes)
            .map_err(|e| RecordError::io(&self.partial, e))
    }

    /// Fsyncs and renames the file into place: its size and SHA-256.
    fn finish(self) -> Result<(u64, String), RecordError> {
        let io = |e: std::io::Error| RecordError::io(&self.partial, e);
        let file = self.w.into_inner().map_err(|e| io(e.into_error()))?;
        file.sync_all().map_err(io)?;
        drop(file);
        std::fs::rename(&self.partial, &self.path).map_err(|e| RecordError::io(&self.path, e))?;
        sim::files::sync_dir(&self.path);
        Ok((self.bytes, hex(&self.hasher.finalize())))
    }
}

/// Writes `tensors` as numpy's `.npz` at `path`: a ZIP (stored, no compression, as `np.savez`
/// writes) of one `.npy` (format 1.0: magic, header dict padded to 64 bytes, data) per
/// tensor; its size and SHA-256. A member past 4 GiB, which needs ZIP64, is refused.
fn write_npz(path: &Path, tensors: &[Tensor]) -> Result<(u64, String), RecordError> {
    let mut f = HashedFile::create(path)?;
    let mut central = Vec::new();
    let mut count = 0u16;
    for t in tensors {
        let npy = npy_header(t);
        let size = npy.len() as u64 + t.bytes.len() as u64;
        let offset = f.bytes;
        if size > u32::MAX as u64 || offset > u32::MAX as u64 {
            return Err(RecordError::corrupt(
                path,
                format!(
                    "{}: past 4 GiB, which an .npz without ZIP64 cannot hold",
                    t.name
                ),
            ));
        }
        let mut crc = crc32fast::Hasher::new();
        crc.update(&npy);
        crc.update(&t.bytes);
        let crc = crc.finalize();
        let name = format!("{}.npy", t.name);
        f.put(&zip_local_header(&name, crc, size as u32))?;
        f.put(&npy)?;
        f.put(&t.bytes)?;
        central.extend(zip_central_entry(&name, crc, size as u32, offset as u32));
        count += 1;
    }
    let start = f.bytes;
    if start > u32::MAX as u64 {
        return Err(RecordError::corrupt(
            path,
            "past 4 GiB, which an .npz without ZIP64 cannot hold",
        ));
    }
    let mut end = 0x0605_4b50u32.to_le_bytes().to_vec();
    end.extend([0u8; 4]); // this disk, the central directory's disk
    end.extend(count.to_le_bytes());
    end.extend(count.to_le_bytes());
    end.extend((central.len() as u32).to_le_bytes());
    end.extend((start as u32).to_le_bytes());
    end.extend(0u16.to_le_bytes()); // comment
    f.put(&central)?;
    f.put(&end)?;
    f.finish()
}

/// The `.npy` (format 1.0) header of `t`: magic, version, the header dict padded with spaces
/// and a newline to a multiple of 64 bytes.
fn npy_header(t: &Tensor) -> Vec<u8> {
    let descr = match t.dtype {
        "U8" => "|u1",
        "I64" => "<i8",
        _ => "<f8",
    };
    let shape: Vec<String> = t.shape.iter().map(|d| d.to_string()).collect();
    let shape = match shape.len() {
        1 => format!("({},)", shape[0]),
        _ => format!("({})", shape.join(", ")),
    };
    let mut dict = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    // magic (6) + version (2) + length (2) + dict + '\n' to a multiple of 64.
    while (10 + dict.len() + 1) % 64 != 0 {
        dict.push(' ');
    }
    dict.push('\n');
    let mut npy = b"\x93NUMPY\x01\x00".to_vec();
    npy.extend((dict.len() as u16).to_le_bytes());
    npy.extend(dict.as_bytes());
    npy
}

/// A ZIP local file header (APPNOTE 4.3.7) for a stored member `name` of `size` bytes:
/// version 2.0, no flags, DOS time 1980-01-01.
fn zip_local_header(name: &str, crc: u32, size: u32) -> Vec<u8> {
    let mut local = 0x0403_4b50u32.to_le_bytes().to_vec();
    local.extend(20u16.to_le_bytes()); // version needed
    local.extend(0u16.to_le_bytes()); // flags
    local.extend(0u16.to_le_bytes()); // method: stored
    local.extend(0u16.to_le_bytes()); // time
    local.extend(0x21u16.to_le_bytes()); // date: 1980-01-01
    local.extend(crc.to_le_bytes());
    local.extend(size.to_le_bytes());
    local.extend(size.to_le_bytes());
    local.extend((name.len() as u16).to_le_bytes());
    local.extend(0u16.to_le_bytes()); // extra
    local.extend(name.as_bytes());
    local
}

/// The ZIP central directory entry (APPNOTE 4.3.12) of that member, whose local header is at
/// `offset`.
fn zip_central_entry(name: &str, crc: u32, size: u32, offset: u32) -> Vec<u8> {
    let mut central = 0x0201_4b50u32.to_le_bytes().to_vec();
    central.extend(20u16.to_le_bytes()); // version made by
    central.extend(20u16.to_le_bytes()); // version needed
    central.extend([0u8; 4]); // flags, method
    central.extend(0u16.to_le_bytes()); // time
    central.extend(0x21u16.to_le_bytes()); // date
    central.extend(crc.to_le_bytes());
    central.extend(size.to_le_bytes());
    central.extend(size.to_le_bytes());
    central.extend((name.len() as u16).to_le_bytes());
    central.extend([0u8; 12]); // extra, comment, disk, internal and external attributes
    central.extend(offset.to_le_bytes());
    central.extend(name.as_bytes());
    central
}

/// Writes `tensors` as a safetensors file at `path` (through a temporary file), in their
/// order; its size and SHA-256.
fn write_safetensors(
    path: &Path,
    tensors: &[Tensor],
    metadata: &BTreeMap<&str, String>,
) -> Result<(u64, String), RecordError> {
    let mut header = serde_json::Map::new();
    header.insert("__metadata__".into(), serde_json::json!(metadata));
    let mut at = 0usize;
    for t in tensors {
        header.insert(
            t.name.clone(),
            serde_json::json!({"dtype": t.dtype, "shape": t.shape, "data_offsets": [at, at + t.bytes.len()]}),
        );
        at += t.bytes.len();
    }
    let mut text = serde_json::to_vec(&header).map_err(|e| RecordError::corrupt(path, e))?;
    // The data starts 8-byte aligned (the format allows trailing spaces in the header).
    while (8 + text.len()) % 8 != 0 {
        text.push(b' ');
    }
    let mut f = HashedFile::create(path)?;
    f.put(&(text.len() as u64).to_le_bytes())?;
    f.put(&text)?;
    for t in tensors {
        f.put(&t.bytes)?;
    }
    f.finish()
}
