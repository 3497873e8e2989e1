//! Tensors for training elsewhere: a corpus as safetensors files, one per shard, and an index.
//!
//! `OUT/shard-NNNNN.safetensors` (<https://huggingface.co/docs/safetensors>: an 8-byte
//! little-endian header length, a JSON header naming each tensor's dtype, shape and byte
//! range, then the bytes) holds, for each heatmap topic `M` of the corpus (`lidar`, `radar`,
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

/// The heatmap topics a corpus may hold, by the name their tensors carry.
const HEATMAP_TOPICS: [(&str, &str); 4] = [
    ("lidar", crate::record::TOPIC_LIDAR_HEATMAP),
    ("radar", crate::record::TOPIC_RADAR_HEATMAP),
    ("sonar", crate::record::TOPIC_SONAR_HEATMAP),
    ("predicted", crate::record::TOPIC_PREDICTED_HEATMAP),
];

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

/// Exports the corpus in `corpus` to `out` (which must exist and be the caller's to fill) on
/// `threads` threads.
pub fn export_safetensors(
    corpus: &Path,
    out: &Path,
    threads: usize,
) -> Result<ExportReport, CorpusError> {
    let reader = CorpusReader::open(corpus)?;
    let heatmaps: BTreeMap<&'static str, &'static str> = HEATMAP_TOPICS
        .iter()
        .filter(|(_, topic)| reader.has_topic(topic))
        .map(|&(name, topic)| (name, topic))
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
            .map(|shard| export_shard(&reader, shard, &heatmaps, out))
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
            shard: safetensors_name(s.shard),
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
fn safetensors_name(shard: &ShardRecord) -> String {
    format!("shard-{:05}.safetensors", shard.index)
}

fn export_shard(
    reader: &CorpusReader,
    shard: &ShardRecord,
    heatmaps: &BTreeMap<&'static str, &'static str>,
    out: &Path,
) -> Result<IndexShard, CorpusError> {
    let grid = *reader.grid();
    let cells = grid.len();
    let mut frames: BTreeMap<&'static str, Frames> = BTreeMap::new();
    let mut truth: BTreeMap<u64, [f64; 3]> = BTreeMap::new();
    let mut odometry: BTreeMap<u64, [f64; 3]> = BTreeMap::new();
    let mut pairings: Vec<(u64, Pairing)> = Vec::new();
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
            let f = frames.entry(name).or_default();
            f.t_ns.push(msg.log_time_ns);
            f.heatmaps.extend_from_slice(&image.data);
        } else if msg.topic == TOPIC_GROUND_TRUTH || msg.topic == TOPIC_ODOMETRY {
            let p: PoseInFrame = decode(path, &msg)?;
            if let Some(pose) = &p.pose {
                let q = pose2(pose);
                let map = if msg.topic == TOPIC_GROUND_TRUTH {
                    &mut truth
                } else {
                    &mut odometry
                };
                map.insert(msg.log_time_ns, [q.x_m, q.y_m, q.theta_rad]);
            }
        } else if msg.topic == TOPIC_PAIRING {
            let pairing: Pairing = serde_json::from_slice(msg.data.as_ref())
                .map_err(|e| RecordError::corrupt(path, format!("{TOPIC_PAIRING}: {e}")))?;
            pairings.push((msg.log_time_ns, pairing));
        }
        Ok::<(), RecordError>(())
    })?;

    let sequence_of = |t: u64| -> i64 {
        shard
            .sequences
            .iter()
            .find(|q| (q.start_ns..=q.end_ns).contains(&t))
            .map_or(-1, |q| q.index as i64)
    };
    let pose_at =
        |map: &BTreeMap<u64, [f64; 3]>, t: u64| map.get(&t).copied().unwrap_or([f64::NAN; 3]);
    let mut tensors = Vec::new();
    let mut counts = BTreeMap::new();
    // Each topic's frames in time order, and where each time sits, for the pairing.
    let mut position: BTreeMap<&str, BTreeMap<u64, usize>> = BTreeMap::new();
    for (&name, f) in &mut frames {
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
            pose.extend(pose_at(&truth, t));
            odom.extend(pose_at(&odometry, t));
        }
        position.insert(
            name,
            t_ns.iter()
                .enumerate()
                .map(|(i, &t)| (t as u64, i))
                .collect(),
        );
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
        counts.insert(name.to_string(), n as u64);
    }
    pairings.sort_by_key(|(t, _)| *t);
    if !pairings.is_empty() {
        let t: Vec<i64> = pairings.iter().map(|(t, _)| *t as i64).collect();
        let seq: Vec<i64> = pairings.iter().map(|(t, _)| sequence_of(*t)).collect();
        tensors.push(Tensor::of_i64("pairing.t_ns".into(), &t));
        tensors.push(Tensor::of_i64("pairing.sequence".into(), &seq));
        for (&name, at) in &position {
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
    let file = safetensors_name(shard);
    let path = out.join(&file);
    let metadata = BTreeMap::from([
        ("format", EXPORT_FORMAT.to_string()),
        ("source", shard.file.clone()),
        (
            "grid",
            serde_json::to_string(&grid).unwrap_or_else(|e| unreachable!("a grid serialises: {e}")),
        ),
    ]);
    let (bytes, sha256) = write_safetensors(&path, &tensors, &metadata)?;
    Ok(IndexShard {
        file,
        source: shard.file.clone(),
        frames: counts,
        samples: pairings.len() as u64,
        bytes,
        sha256,
    })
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
    let partial = sim::files::partial_path(path);
    let io = |e: std::io::Error| RecordError::io(&partial, e);
    let file = std::fs::File::create(&partial).map_err(io)?;
    let mut w = std::io::BufWriter::with_capacity(1 << 20, file);
    let mut hasher = Sha256::new();
    {
        let mut put = |bytes: &[u8]| -> Result<(), RecordError> {
            hasher.update(bytes);
            w.write_all(bytes).map_err(io)
        };
        put(&(text.len() as u64).to_le_bytes())?;
        put(&text)?;
        for t in tensors {
            put(&t.bytes)?;
        }
    }
    let file = w.into_inner().map_err(|e| io(e.into_error()))?;
    file.sync_all().map_err(io)?;
    drop(file);
    std::fs::rename(&partial, path).map_err(|e| RecordError::io(path, e))?;
    sim::files::sync_dir(path);
    Ok(((8 + text.len() + at) as u64, hex(&hasher.finalize())))
}
