//! Corpus shards → in-memory u8 frames → batches of windows of consecutive frames.
//!
//! A corpus is read once into memory as quantised bytes (a 3,000-sample 64 × 64 corpus with
//! three modalities is 37 MB). Samples are aligned per sequence: each frame of the *anchor*
//! modality (the slowest one requested) is paired with the nearest-in-time frame of every
//! other modality, so paired corpora give their recorded pairs and natively recorded ones
//! (`eval`) pair each radar/sonar frame with the LiDAR scan closest to it. Splits come from the
//! manifest (`train` / `val` / `eval`, assigned by world).

use burn::tensor::{Device, Tensor, TensorData};
use foxglove::messages::RawImage;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use sensors::corpus::config::Modality;
use sensors::corpus::{CorpusReader, nearest_index_from};
use sensors::grid::Grid;
use sensors::record::manifest::{SequenceRecord, ShardRecord};
use sensors::record::reader::decode;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Why a corpus cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// Reading or decoding failed.
    #[error(transparent)]
    Record(#[from] sensors::record::RecordError),
    /// The corpus lacks something the run needs, or is inconsistent.
    #[error("{path}: {message}")]
    Invalid {
        /// The corpus folder or shard.
        path: String,
        /// What is wrong.
        message: String,
    },
}

fn invalid(path: &Path, message: impl Into<String>) -> DataError {
    DataError::Invalid {
        path: path.display().to_string(),
        message: message.into(),
    }
}

/// One sequence's aligned samples.
#[derive(Debug, Clone)]
pub struct Sequence {
    /// Index within the corpus.
    pub index: u64,
    /// Its world.
    pub world: String,
    /// `train`, `val` or `eval`.
    pub split: String,
    /// Log time of each sample (the anchor frame's), ns.
    pub times_ns: Vec<u64>,
    /// Per modality, `samples × rows × cols` quantised values, sample-major.
    pub frames: BTreeMap<Modality, Vec<u8>>,
}

impl Sequence {
    /// Number of aligned samples.
    pub fn len(&self) -> usize {
        self.times_ns.len()
    }

    /// Whether it has no samples.
    pub fn is_empty(&self) -> bool {
        self.times_ns.is_empty()
    }
}

/// A corpus in memory.
#[derive(Debug, Clone)]
pub struct Corpus {
    /// Its folder.
    pub dir: PathBuf,
    /// The grid every heatmap lives on.
    pub grid: Grid,
    /// The aligned sequences, in corpus order.
    pub sequences: Vec<Sequence>,
}

/// Reads `modalities` from the corpus at `dir`, keeping at most `max_samples` samples
/// (whole sequences first, the last one cut) when given. Errors name the corpus and what is
/// missing.
pub fn load(
    dir: &Path,
    modalities: &[Modality],
    max_samples: Option<usize>,
) -> Result<Corpus, DataError> {
    let corpus = CorpusReader::open(dir)?;
    for &m in modalities {
        corpus.require_topic(m.heatmap_topic())?;
    }
    let manifest = corpus.manifest();
    // The anchor is the slowest modality: every one of its frames becomes a sample.
    let anchor = *modalities
        .iter()
        .min_by_key(|&&m| {
            manifest
                .shards
                .iter()
                .map(|s| s.frames.get(m.name()).copied().unwrap_or(0))
                .sum::<u64>()
        })
        .ok_or_else(|| invalid(dir, "no modality requested"))?;
    let cells = manifest.grid.len();
    let mut sequences = Vec::new();
    let mut total = 0usize;
    'shards: for shard in &manifest.shards {
        let path = corpus.shard_path(shard);
        let per_topic = shard_frames(&corpus, shard, modalities)?;
        for record in &shard.sequences {
            let Some(mut seq) = sequence_of(record, &per_topic, anchor, modalities, cells)
                .map_err(|message| invalid(&path, message))?
            else {
                continue;
            };
            if let Some(cap) = max_samples {
                let left = cap - total;
                if seq.len() > left {
                    seq.times_ns.truncate(left);
                    for v in seq.frames.values_mut() {
                        v.truncate(left * cells);
                    }
                }
            }
            total += seq.len();
            if !seq.is_empty() {
                sequences.push(seq);
            }
            if max_samples.is_some_and(|cap| total >= cap) {
                break 'shards;
            }
        }
    }
    if sequences.is_empty() {
        return Err(invalid(dir, "no samples"));
    }
    Ok(Corpus {
        dir: dir.to_path_buf(),
        grid: manifest.grid,
        sequences,
    })
}

/// Timestamped heatmap bytes, in time order.
type Frames = Vec<(u64, Vec<u8>)>;

/// The heatmaps of `modalities` in one shard, each checked against the manifest's grid.
fn shard_frames(
    corpus: &CorpusReader,
    shard: &ShardRecord,
    modalities: &[Modality],
) -> Result<BTreeMap<Modality, Frames>, DataError> {
    let grid = corpus.manifest().grid;
    let mut per_topic: BTreeMap<Modality, Frames> = BTreeMap::new();
    corpus.for_each_shard_message(shard, |path, msg| {
        let Some(&m) = modalities.iter().find(|&&m| m.heatmap_topic() == msg.topic) else {
            return Ok(());
        };
        let image: RawImage = decode(path, &msg)?;
        if image.encoding != "mono8"
            || image.width != grid.azimuth_bins
            || image.height != grid.range_bins
            || image.data.len() != grid.len()
        {
            return Err(invalid(
                path,
                format!(
                    "{} at {} ns is {}x{} {} ({} bytes); the manifest's grid is {}x{} mono8",
                    msg.topic,
                    msg.log_time_ns,
                    image.width,
                    image.height,
                    image.encoding,
                    image.data.len(),
                    grid.azimuth_bins,
                    grid.range_bins
                ),
            ));
        }
        per_topic
            .entry(m)
            .or_default()
            .push((msg.log_time_ns, image.data.to_vec()));
        Ok(())
    })?;
    for frames in per_topic.values_mut() {
        frames.sort_by_key(|(t, _)| *t);
    }
    Ok(per_topic)
}

/// The samples of one sequence: one per frame of `anchor` within it, each with the nearest
/// frame in time of every modality (the later of two equally near, [`nearest_index_from`]).
/// `None` when the anchor
/// has no frame there; an error when another modality has none.
fn sequence_of(
    record: &SequenceRecord,
    per_topic: &BTreeMap<Modality, Frames>,
    anchor: Modality,
    modalities: &[Modality],
    cells: usize,
) -> Result<Option<Sequence>, String> {
    let within = |m: Modality| -> Vec<&(u64, Vec<u8>)> {
        per_topic
            .get(&m)
            .map(|v| {
                v.iter()
                    .filter(|(t, _)| *t >= record.start_ns && *t <= record.end_ns)
                    .collect()
            })
            .unwrap_or_default()
    };
    let anchors = within(anchor);
    if anchors.is_empty() {
        return Ok(None);
    }
    let mut seq = Sequence {
        index: record.index,
        world: record.world.clone(),
        split: record.split.clone(),
        times_ns: anchors.iter().map(|(t, _)| *t).collect(),
        frames: BTreeMap::new(),
    };
    for &m in modalities {
        let own = within(m);
        if own.is_empty() {
            return Err(format!(
                "sequence {} has no {} frames",
                record.index,
                m.name()
            ));
        }
        let mut bytes = Vec::with_capacity(anchors.len() * cells);
        let mut k = 0;
        for (t, _) in &anchors {
            // `own` is not empty (checked above).
            k = nearest_index_from(|i| own[i].0, own.len(), *t, k).unwrap_or(0);
            bytes.extend_from_slice(&own[k].1);
        }
        seq.frames.insert(m, bytes);
    }
    Ok(Some(seq))
}

/// Where a window starts: sequence position within the corpus, first sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WindowStart {
    /// Position in [`Corpus::sequences`].
    pub sequence: usize,
    /// First sample of the window.
    pub sample: usize,
}

impl Corpus {
    /// Samples in total.
    pub fn samples(&self) -> usize {
        self.sequences.iter().map(Sequence::len).sum()
    }

    /// Rows and columns of a heatmap.
    pub fn shape(&self) -> [usize; 2] {
        [
            self.grid.range_bins as usize,
            self.grid.azimuth_bins as usize,
        ]
    }

    /// Checks the corpus grid against a model's; the error names both.
    pub fn check_grid(&self, model: &Grid, model_path: &Path) -> Result<(), DataError> {
        if &self.grid == model {
            return Ok(());
        }
        Err(invalid(
            &self.dir,
            format!(
                "the corpus grid is {}x{} bins, {}° / {} m; the model in {} was trained on {}x{}, {}° / {} m",
                self.grid.azimuth_bins,
                self.grid.range_bins,
                self.grid.fov_deg,
                self.grid.range_max_m,
                model_path.display(),
                model.azimuth_bins,
                model.range_bins,
                model.fov_deg,
                model.range_max_m
            ),
        ))
    }

    /// Every start of a window of `len` consecutive samples in the sequences of `split`
    /// (`None`: every split), in corpus order.
    pub fn windows(&self, split: Option<&str>, len: usize) -> Vec<WindowStart> {
        let mut out = Vec::new();
        for (k, seq) in self.sequences.iter().enumerate() {
            if split.is_some_and(|s| s != seq.split) || seq.len() < len {
                continue;
            }
            out.extend((0..=seq.len() - len).map(|sample| WindowStart {
                sequence: k,
                sample,
            }));
        }
        out
    }

    /// The frames of `modality` for `starts`, each a window of `len` consecutive samples,
    /// as `[batch, len, rows, cols]` values in [0, 1] (the one place bytes become floats).
    pub fn batch(
        &self,
        modality: Modality,
        starts: &[WindowStart],
        len: usize,
        device: &Device,
    ) -> Tensor<4> {
        let [rows, cols] = self.shape();
        let cells = rows * cols;
        let mut values = Vec::with_capacity(starts.len() * len * cells);
        for s in starts {
            let frames = &self.sequences[s.sequence].frames[&modality];
            let bytes = &frames[s.sample * cells..(s.sample + len) * cells];
            values.extend(bytes.iter().map(|&b| f32::from(b) / 255.0));
        }
        Tensor::from_data(
            TensorData::new(values, [starts.len(), len, rows, cols]),
            device,
        )
    }
}

/// Draws `n` window starts uniformly (with replacement) from `pool`.
pub fn sample_starts(pool: &[WindowStart], n: usize, rng: &mut ChaCha8Rng) -> Vec<WindowStart> {
    (0..n)
        .map(|_| pool[rng.random_range(0..pool.len())])
        .collect()
}

/// Frame `k` of a `[batch, len, rows, cols]` window batch as `[batch, 1, rows, cols]`.
pub fn frame(batch: &Tensor<4>, k: usize) -> Tensor<4> {
    batch.clone().narrow(1, k, 1)
}
