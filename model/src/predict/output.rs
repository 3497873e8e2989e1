//! What a prediction writes: the predicted corpus (same format as its input) and
//! `embeddings.csv`.

use super::{EMBEDDINGS_FILE, PREDICTED_TOPIC, PredictError, io};
use foxglove::messages::{PoseInFrame, RawImage};
use sensors::record::manifest::{
    Manifest, SequenceRecord, ShardRecord, TopicRecord, read_json, write_json,
};
use sensors::record::reader::{ShardReader, decode};
use sensors::record::writer::ShardWriter;
use sensors::record::{TOPIC_GROUND_TRUTH, TOPIC_LIDAR_HEATMAP, TOPIC_ODOMETRY, topic_info};
use sim::field::FieldError;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// `embeddings.csv`: per sample, its sequence and time, each source's embedding cosine
/// similarity to the L2L embedding, and with fusion the fused one's and which source was
/// flagged.
pub(super) struct EmbeddingsCsv {
    path: PathBuf,
    /// Where it is written until [`EmbeddingsCsv::finish`] renames it into place.
    partial: PathBuf,
    file: std::io::BufWriter<std::fs::File>,
}

impl EmbeddingsCsv {
    /// Creates the file in `dir` with the header for `sources`.
    pub(super) fn create(dir: &Path, sources: &[&str], fusion: bool) -> Result<Self, PredictError> {
        let path = dir.join(EMBEDDINGS_FILE);
        let partial = sim::files::partial_path(&path);
        let file = std::fs::File::create(&partial).map_err(|e| io(&partial, e))?;
        let mut csv = EmbeddingsCsv {
            path,
            partial,
            file: std::io::BufWriter::new(file),
        };
        let mut header = vec!["sequence".to_string(), "t_ns".to_string()];
        header.extend(sources.iter().map(|s| format!("cos_{s}")));
        if fusion {
            header.push("cos_fused".into());
            header.extend(sources.iter().map(|s| format!("flagged_{s}")));
        }
        csv.row(&header)?;
        Ok(csv)
    }

    /// Appends one row.
    pub(super) fn row(&mut self, cells: &[String]) -> Result<(), PredictError> {
        writeln!(self.file, "{}", cells.join(",")).map_err(|e| io(&self.partial, e))
    }

    /// Flushes and fsyncs the file and renames it into place.
    pub(super) fn finish(self) -> Result<(), PredictError> {
        let file = self
            .file
            .into_inner()
            .map_err(|e| io(&self.partial, e.into_error()))?;
        file.sync_all().map_err(|e| io(&self.partial, e))?;
        std::fs::rename(&self.partial, &self.path).map_err(|e| io(&self.path, e))?;
        sim::files::sync_dir(&self.path);
        Ok(())
    }
}

/// Claims the output folder ([`sim::files::claim_out_dir`]): never the input corpus or a
/// run it reads, nor a folder holding anything but an earlier prediction (which a rerun
/// replaces).
pub(super) fn check_out(data: &Path, models: &[PathBuf], out: &Path) -> Result<(), PredictError> {
    let mut inputs = vec![data];
    inputs.extend(models.iter().map(PathBuf::as_path));
    // embeddings.csv was the first file a prediction wrote before folders were marked.
    let earlier = sim::files::named(&[EMBEDDINGS_FILE]);
    sim::files::claim_out_dir(out, "predict", &inputs, &earlier)
        .map_err(|message| FieldError::new("out", message).into())
}

/// Writes the predicted corpus: per input shard holding a predicted sequence, a shard with
/// the predictions, the reference LiDAR heatmaps, ground truth and odometry; then the
/// manifest (input config and grid, its own topics and shard records).
pub(super) fn write_corpus(
    input: &Path,
    out: &Path,
    predicted: &BTreeMap<u64, Vec<(u64, Vec<u8>)>>,
) -> Result<(), PredictError> {
    let manifest: Manifest = read_json(&input.join("manifest.json"))?;
    let grid = manifest.grid;
    let mut shards = Vec::new();
    for shard in &manifest.shards {
        let mut sequences: Vec<_> = shard
            .sequences
            .iter()
            .filter(|q| predicted.contains_key(&q.index))
            .cloned()
            .collect();
        if sequences.is_empty() {
            continue;
        }
        let in_path = input.join(&shard.file);
        let out_path = out.join(&shard.file);
        let reader = ShardReader::open_verified(&in_path, shard.bytes, &shard.sha256)?;
        let mut writer = ShardWriter::create(&out_path, "bindsim predict")?;
        let (mut frames, lidar_per_sequence) =
            copy_reference(&reader, &in_path, &mut writer, &sequences)?;
        let mut count = 0;
        for (k, q) in sequences.iter_mut().enumerate() {
            let own = &predicted[&q.index];
            q.frames = BTreeMap::from([
                (
                    "lidar".to_string(),
                    lidar_per_sequence.get(&k).copied().unwrap_or(0),
                ),
                ("predicted".to_string(), own.len() as u64),
            ]);
            q.samples = own.len() as u64;
            q.max_skew_ns.clear();
            for (t, bytes) in own {
                let h = sensors::grid::Heatmap::from_u8(grid, bytes).ok_or_else(|| {
                    PredictError::Config("predicted heatmap does not fit the grid".into())
                })?;
                let img = sensors::record::messages::heatmap_image("predicted", &h, *t);
                writer.write(PREDICTED_TOPIC, *t, &img)?;
                count += 1;
            }
        }
        frames.insert("predicted".into(), count);
        let written = writer.finish()?;
        shards.push(ShardRecord {
            index: shard.index,
            file: shard.file.clone(),
            config_sha256: shard.config_sha256.clone(),
            samples: count,
            frames,
            messages: written.messages,
            bytes: written.bytes,
            sha256: written.sha256,
            sequences,
        });
    }
    let keep = [TOPIC_LIDAR_HEATMAP, TOPIC_GROUND_TRUTH, TOPIC_ODOMETRY];
    let mut topics: Vec<TopicRecord> = manifest
        .topics
        .iter()
        .filter(|t| keep.contains(&t.topic.as_str()))
        .cloned()
        .collect();
    topics.extend(topic_info(PREDICTED_TOPIC).map(TopicRecord::of));
    let out_manifest = Manifest {
        topics,
        complete: shards.len() == manifest.shards.len(),
        samples: shards.iter().map(|s| s.samples).sum(),
        shards,
        ..manifest
    };
    write_json(&out.join("manifest.json"), &out_manifest)?;
    Ok(())
}

/// Copies the LiDAR heatmaps, ground truth and odometry of `sequences` from `reader` into
/// `writer`; returns the frames copied per modality name and the LiDAR frames per sequence
/// (by position in `sequences`).
#[allow(clippy::type_complexity)]
fn copy_reference(
    reader: &ShardReader,
    in_path: &Path,
    writer: &mut ShardWriter,
    sequences: &[SequenceRecord],
) -> Result<(BTreeMap<String, u64>, BTreeMap<usize, u64>), PredictError> {
    let mut frames: BTreeMap<String, u64> = BTreeMap::new();
    let mut lidar_per_sequence: BTreeMap<usize, u64> = BTreeMap::new();
    let ranges: Vec<(u64, u64)> = sequences.iter().map(|q| (q.start_ns, q.end_ns)).collect();
    let within = |t: u64| ranges.iter().any(|&(a, b)| t >= a && t <= b);
    for msg in reader.messages()? {
        let msg = msg?;
        if !within(msg.log_time_ns) {
            continue;
        }
        if msg.topic == TOPIC_LIDAR_HEATMAP {
            let img: RawImage = decode(in_path, &msg)?;
            writer.write(&msg.topic, msg.log_time_ns, &img)?;
            *frames.entry("lidar".into()).or_default() += 1;
            if let Some(k) = sequences
                .iter()
                .position(|q| msg.log_time_ns >= q.start_ns && msg.log_time_ns <= q.end_ns)
            {
                *lidar_per_sequence.entry(k).or_default() += 1;
            }
        } else if msg.topic == TOPIC_GROUND_TRUTH || msg.topic == TOPIC_ODOMETRY {
            let p: PoseInFrame = decode(in_path, &msg)?;
            writer.write(&msg.topic, msg.log_time_ns, &p)?;
        }
    }
    Ok((frames, lidar_per_sequence))
}
