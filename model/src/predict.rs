//! Inference: radar / sonar heatmaps → predicted LiDAR heatmaps, written as a corpus in the
//! same format (topic [`PREDICTED_TOPIC`], beside the reference LiDAR heatmaps, ground truth
//! and odometry copied from the input) so `bindsim slam` and `bindsim metrics` read it
//! unchanged; plus, per sample, the cosine similarity of each embedding to the L2L embedding
//! of the LiDAR frame (`embeddings.csv`, means in `predict.json`).
//!
//! Per sample and source: encode (or early-fuse the last `N` frames); with `--temporal`,
//! fuse the last `N` latents with the run's temporal module (the first samples of a sequence
//! repeat its first latent to fill the window); with several sources, `--fusion` adds the
//! normalised embeddings, dropping a modality flagged anomalous; decode with the LiDAR
//! decoder.

use crate::checkpoint::{self, Run};
use crate::config::TemporalMode;
use crate::data::{self, Corpus, Sequence};
use crate::fusion;
use crate::nets::{
    EarlyFusionEncoder, Encoder, LATENT_CHANNELS, TOKEN_SIDE, TemporalFusion, windowing,
};
use burn::tensor::activation::sigmoid;
use burn::tensor::{Device, Tensor, TensorData};
use foxglove::messages::{PoseInFrame, RawImage};
use sensors::corpus::config::Modality;
use sensors::record::manifest::{Manifest, ShardRecord, TopicRecord, read_json, write_json};
use sensors::record::reader::{ShardReader, decode};
use sensors::record::writer::ShardWriter;
use sensors::record::{TOPIC_GROUND_TRUTH, TOPIC_LIDAR_HEATMAP, TOPIC_ODOMETRY};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Per-sample embedding cosine similarities, in the output folder.
pub const EMBEDDINGS_FILE: &str = "embeddings.csv";
/// The prediction's summary (what `bindsim predict` prints), in the output folder.
pub const REPORT_FILE: &str = "predict.json";
/// Topic of the predicted LiDAR heatmaps.
pub const PREDICTED_TOPIC: &str = sensors::record::TOPIC_PREDICTED_HEATMAP;
/// Frames per inference batch.
const BATCH: usize = 64;

/// Why a prediction cannot run.
#[derive(Debug, thiserror::Error)]
pub enum PredictError {
    /// Options do not fit the models or the corpus.
    #[error("{0}")]
    Config(String),
    /// The corpus cannot be read.
    #[error(transparent)]
    Data(#[from] data::DataError),
    /// A run cannot be loaded.
    #[error(transparent)]
    Checkpoint(#[from] checkpoint::CheckpointError),
    /// Writing the output failed.
    #[error(transparent)]
    Record(#[from] sensors::record::RecordError),
    /// Writing a report failed.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: String,
        /// What happened.
        message: String,
    },
}

/// What to predict.
#[derive(Debug, Clone)]
pub struct PredictOptions {
    /// Run folders (any stage ≥ 2 per source; a stage-1 run alone predicts L2L).
    pub models: Vec<PathBuf>,
    /// Input corpus.
    pub data: PathBuf,
    /// Output corpus folder.
    pub out: PathBuf,
    /// Source modalities (`lidar` for L2L).
    pub sources: Vec<Modality>,
    /// Apply each source's temporal module.
    pub temporal: bool,
    /// Fuse several sources.
    pub fusion: bool,
    /// Anomaly threshold, degrees.
    pub anomaly_deg: f64,
    /// Only this split (`None`: all).
    pub split: Option<String>,
    /// Inference device.
    pub device: Device,
}

/// Summary of a prediction.
#[derive(Debug, Clone, serde::Serialize)]
pub struct PredictReport {
    /// Samples predicted.
    pub samples: usize,
    /// Mean cosine similarity of each source's embedding (after temporal fusion when asked)
    /// to the L2L embedding.
    pub cosine: BTreeMap<String, f64>,
    /// Mean cosine similarity of the fused embedding (with `--fusion`).
    pub cosine_fused: Option<f64>,
    /// Samples where each source was flagged anomalous.
    pub flagged: BTreeMap<String, usize>,
    /// Inference frames per second.
    pub frames_per_s: f64,
}

/// One source's networks, borrowed from the run that has them.
struct SourceNets<'a> {
    modality: Modality,
    latents: Latents<'a>,
}

/// How a source's latents are made.
enum Latents<'a> {
    /// Each frame encoded.
    Frames(&'a Encoder),
    /// Each frame encoded, and the last `window` latents fused by `module` (averaged without
    /// one: the windowing variant).
    Fused {
        encoder: &'a Encoder,
        module: Option<&'a TemporalFusion>,
        window: usize,
    },
    /// The last `window` frames through the early-fusion encoder.
    Early(&'a EarlyFusionEncoder),
}

/// How `run` makes latents of `m` (with its temporal networks if `temporal`), if it can.
fn latents_of(run: &Run, m: Modality, temporal: bool) -> Option<Latents<'_>> {
    let nets = run.model.modality(m);
    let early = nets.and_then(|n| n.early.as_ref());
    let encoder = run.model.encoder(m);
    if !temporal {
        // An early-fusion run also holds the stage-2 encoder it started from; per-frame
        // prediction takes it from a run of its own.
        return encoder.filter(|_| early.is_none()).map(Latents::Frames);
    }
    if let Some(early) = early {
        return Some(Latents::Early(early));
    }
    let module = nets.and_then(|n| n.temporal.as_ref());
    let config = &run.info.config;
    let windowing = config.modality == Some(m)
        && config.temporal == TemporalMode::Windowing
        && config.stage == crate::config::Stage::Temporal;
    match (encoder, module) {
        (Some(encoder), Some(module)) => Some(Latents::Fused {
            encoder,
            module: Some(module),
            window: module.window(),
        }),
        (Some(encoder), None) if windowing => Some(Latents::Fused {
            encoder,
            module: None,
            window: config.window,
        }),
        _ => None,
    }
}

fn tensor4(values: Vec<f32>, shape: [usize; 4], device: &Device) -> Tensor<4> {
    Tensor::from_data(TensorData::new(values, shape), device)
}

fn to_vec(t: Tensor<4>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap_or_default()
}

/// Frames `[first, first + n)` of modality `m` as `[n, 1, r, c]`.
fn frames(
    seq: &Sequence,
    m: Modality,
    first: usize,
    n: usize,
    shape: [usize; 2],
    device: &Device,
) -> Tensor<4> {
    let cells = shape[0] * shape[1];
    let bytes = &seq.frames[&m][first * cells..(first + n) * cells];
    tensor4(
        bytes.iter().map(|&b| f32::from(b) / 255.0).collect(),
        [n, 1, shape[0], shape[1]],
        device,
    )
}

/// Window of `n` indices ending at `k`, clamped at the sequence start.
fn window_indices(k: usize, n: usize) -> impl Iterator<Item = usize> {
    (0..n).map(move |j| (k + j + 1).saturating_sub(n))
}

const LATENT: usize = LATENT_CHANNELS * TOKEN_SIDE * TOKEN_SIDE;

/// Latents of one source for every sample of `seq`, `samples × LATENT`.
fn source_latents(
    src: &SourceNets<'_>,
    seq: &Sequence,
    shape: [usize; 2],
    device: &Device,
) -> Vec<f32> {
    let m = src.modality;
    let n_samples = seq.len();
    let cells = shape[0] * shape[1];
    let mut out = Vec::with_capacity(n_samples * LATENT);
    let (encoder, module, n) = match src.latents {
        Latents::Early(early) => {
            let n = early.window();
            let bytes = &seq.frames[&m];
            for first in (0..n_samples).step_by(BATCH) {
                let count = BATCH.min(n_samples - first);
                let mut values = Vec::with_capacity(count * n * cells);
                for k in first..first + count {
                    for j in window_indices(k, n) {
                        values.extend(
                            bytes[j * cells..(j + 1) * cells]
                                .iter()
                                .map(|&b| f32::from(b) / 255.0),
                        );
                    }
                }
                let x = tensor4(values, [count, n, shape[0], shape[1]], device);
                out.extend(to_vec(early.forward(x)));
            }
            return out;
        }
        Latents::Frames(encoder) => (encoder, None, None),
        Latents::Fused {
            encoder,
            module,
            window,
        } => (encoder, module, Some(window)),
    };
    let mut single = Vec::with_capacity(n_samples * LATENT);
    for first in (0..n_samples).step_by(BATCH) {
        let count = BATCH.min(n_samples - first);
        single.extend(to_vec(
            encoder.forward(frames(seq, m, first, count, shape, device)),
        ));
    }
    let Some(n) = n else {
        return single;
    };
    for first in (0..n_samples).step_by(BATCH) {
        let count = BATCH.min(n_samples - first);
        let mut values = Vec::with_capacity(count * n * LATENT);
        for k in first..first + count {
            for j in window_indices(k, n) {
                values.extend_from_slice(&single[j * LATENT..(j + 1) * LATENT]);
            }
        }
        let w: Tensor<5> = Tensor::from_data(
            TensorData::new(values, [count, n, LATENT_CHANNELS, TOKEN_SIDE, TOKEN_SIDE]),
            device,
        );
        let fused = match module {
            Some(t) => t.forward(w),
            None => windowing(w),
        };
        out.extend(to_vec(fused));
    }
    out
}

/// Picks, for every source, the run that holds its networks.
fn select_sources<'a>(
    runs: &'a [Run],
    sources: &[Modality],
    temporal: bool,
) -> Result<Vec<SourceNets<'a>>, PredictError> {
    let mut out = Vec::new();
    for &m in sources {
        let latents = runs
            .iter()
            .find_map(|r| latents_of(r, m, temporal))
            .ok_or_else(|| {
                PredictError::Config(format!(
                    "no --model run has a {}{} (runs: {})",
                    m.name(),
                    if temporal {
                        " temporal module (stage 3)"
                    } else {
                        " encoder"
                    },
                    runs.iter()
                        .map(|r| format!("{} [{}]", r.dir.display(), r.info.config.stage.name()))
                        .collect::<Vec<_>>()
                        .join(", ")
                ))
            })?;
        out.push(SourceNets {
            modality: m,
            latents,
        });
    }
    Ok(out)
}

fn io(path: &Path, e: impl std::fmt::Display) -> PredictError {
    PredictError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// Runs the prediction.
pub fn predict(options: &PredictOptions) -> Result<PredictReport, PredictError> {
    if options.sources.is_empty() {
        return Err(PredictError::Config("--sources: name at least one".into()));
    }
    if options.sources.len() > 1 && !options.fusion {
        return Err(PredictError::Config(
            "several --sources need --fusion (or predict one source at a time)".into(),
        ));
    }
    check_out(&options.data, &options.out)?;
    let device = &options.device;
    let runs: Vec<Run> = options
        .models
        .iter()
        .map(|dir| checkpoint::load(dir, device))
        .collect::<Result<_, _>>()?;
    let (reference, lidar_enc, decoder) = runs
        .iter()
        .find_map(|r| Some((r, r.model.lidar.as_ref()?, r.model.decoder.as_ref()?)))
        .ok_or_else(|| {
            PredictError::Config(
                "no --model run holds the LiDAR encoder and decoder (every stage ≥ 1 run does)"
                    .into(),
            )
        })?;
    let grid = reference.info.grid;
    for r in &runs {
        if r.info.grid != grid {
            return Err(PredictError::Config(format!(
                "{} and {} were trained on different grids",
                r.dir.display(),
                reference.dir.display()
            )));
        }
    }
    let nets = select_sources(&runs, &options.sources, options.temporal)?;
    let mut modalities = vec![Modality::Lidar];
    modalities.extend(options.sources.iter().filter(|&&m| m != Modality::Lidar));
    let corpus: Corpus = data::load(&options.data, &modalities, None)?;
    corpus.check_grid(&grid, &reference.dir)?;
    let shape = corpus.shape();

    std::fs::create_dir_all(&options.out).map_err(|e| io(&options.out, e))?;
    let emb_path = options.out.join(EMBEDDINGS_FILE);
    let mut emb_csv =
        std::io::BufWriter::new(std::fs::File::create(&emb_path).map_err(|e| io(&emb_path, e))?);
    let mut header = vec!["sequence".to_string(), "t_ns".to_string()];
    for s in &nets {
        header.push(format!("cos_{}", s.modality.name()));
    }
    if options.fusion {
        header.push("cos_fused".into());
        for s in &nets {
            header.push(format!("flagged_{}", s.modality.name()));
        }
    }
    writeln!(emb_csv, "{}", header.join(",")).map_err(|e| io(&emb_path, e))?;

    let started = std::time::Instant::now();
    let mut predicted: BTreeMap<u64, Vec<(u64, Vec<u8>)>> = BTreeMap::new();
    let mut cos_sum: BTreeMap<String, f64> = BTreeMap::new();
    let mut fused_sum = 0.0;
    let mut flagged: BTreeMap<String, usize> = BTreeMap::new();
    let mut samples = 0usize;
    for seq in &corpus.sequences {
        if options.split.as_ref().is_some_and(|s| s != &seq.split) {
            continue;
        }
        let n = seq.len();
        let mut lidar_latents = Vec::with_capacity(n * LATENT);
        for first in (0..n).step_by(BATCH) {
            let count = BATCH.min(n - first);
            lidar_latents.extend(to_vec(lidar_enc.forward(frames(
                seq,
                Modality::Lidar,
                first,
                count,
                shape,
                device,
            ))));
        }
        let per_source: Vec<Vec<f32>> = nets
            .iter()
            .map(|s| source_latents(s, seq, shape, device))
            .collect();
        let mut out_latents = Vec::with_capacity(n * LATENT);
        let mut previous: Option<Vec<f32>> = None;
        for k in 0..n {
            let l = &lidar_latents[k * LATENT..(k + 1) * LATENT];
            let inputs: Vec<&[f32]> = per_source
                .iter()
                .map(|v| &v[k * LATENT..(k + 1) * LATENT])
                .collect();
            let mut row = vec![seq.index.to_string(), seq.times_ns[k].to_string()];
            for (s, e) in nets.iter().zip(&inputs) {
                let c = fusion::cosine(e, l);
                *cos_sum.entry(s.modality.name().to_string()).or_default() += c;
                row.push(format!("{c:.6}"));
            }
            let latent = if options.fusion {
                let f = fusion::fuse(&inputs, options.anomaly_deg, previous.as_deref());
                let c = fusion::cosine(&f.latent, l);
                fused_sum += c;
                row.push(format!("{c:.6}"));
                for (s, &flag) in nets.iter().zip(&f.flagged) {
                    row.push(u8::from(flag).to_string());
                    if flag {
                        *flagged.entry(s.modality.name().to_string()).or_default() += 1;
                    }
                }
                previous = Some(f.latent.clone());
                f.latent
            } else {
                inputs[0].to_vec()
            };
            writeln!(emb_csv, "{}", row.join(",")).map_err(|e| io(&emb_path, e))?;
            out_latents.extend(latent);
        }
        let mut heatmaps = Vec::with_capacity(n);
        for first in (0..n).step_by(BATCH) {
            let count = BATCH.min(n - first);
            let z: Tensor<4> = Tensor::from_data(
                TensorData::new(
                    out_latents[first * LATENT..(first + count) * LATENT].to_vec(),
                    [count, LATENT_CHANNELS, TOKEN_SIDE, TOKEN_SIDE],
                ),
                device,
            );
            let values = to_vec(sigmoid(decoder.forward(z)));
            let cells = shape[0] * shape[1];
            for k in 0..count {
                let bytes: Vec<u8> = values[k * cells..(k + 1) * cells]
                    .iter()
                    .map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
                    .collect();
                heatmaps.push((seq.times_ns[first + k], bytes));
            }
        }
        samples += n;
        predicted.insert(seq.index, heatmaps);
    }
    emb_csv.flush().map_err(|e| io(&emb_path, e))?;
    if samples == 0 {
        return Err(PredictError::Config(format!(
            "{}: no sequence in split {}",
            options.data.display(),
            options.split.as_deref().unwrap_or("(any)")
        )));
    }
    let frames_per_s = samples as f64 / started.elapsed().as_secs_f64().max(1e-9);
    write_corpus(&options.data, &options.out, &predicted)?;
    let report = PredictReport {
        samples,
        cosine: cos_sum
            .into_iter()
            .map(|(k, v)| (k, v / samples as f64))
            .collect(),
        cosine_fused: options.fusion.then(|| fused_sum / samples as f64),
        flagged,
        frames_per_s,
    };
    let report_path = options.out.join(REPORT_FILE);
    let text = serde_json::to_string_pretty(&report).map_err(|e| io(&report_path, e))?;
    std::fs::write(&report_path, text + "\n").map_err(|e| io(&report_path, e))?;
    Ok(report)
}

/// Writes the predicted corpus: per input shard holding a predicted sequence, a shard with
/// the predictions, the reference LiDAR heatmaps, ground truth and odometry; then the
/// manifest (input config and grid, its own topics and shard records).
/// Refuses an output folder that would overwrite data: the input corpus itself, or a folder
/// holding anything but an earlier prediction (which a rerun replaces).
fn check_out(data: &Path, out: &Path) -> Result<(), PredictError> {
    let same = match (data.canonicalize(), out.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    if same {
        return Err(PredictError::Config(format!(
            "{}: --out is the input corpus; choose a new folder",
            out.display()
        )));
    }
    let Ok(mut entries) = std::fs::read_dir(out) else {
        return Ok(()); // absent: created later; unreadable: creating files there reports it
    };
    let nonempty = entries.next().is_some();
    // embeddings.csv is the first file a prediction writes, so it marks an interrupted one too.
    if nonempty && !out.join(EMBEDDINGS_FILE).exists() {
        return Err(PredictError::Config(format!(
            "{}: holds files that bindsim predict did not write; choose a new --out",
            out.display()
        )));
    }
    Ok(())
}

fn write_corpus(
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
        let reader = ShardReader::open(&in_path)?;
        let mut writer = ShardWriter::create(&out_path, "bindsim predict")?;
        let mut frames: BTreeMap<String, u64> = BTreeMap::new();
        let ranges: Vec<(u64, u64)> = sequences.iter().map(|q| (q.start_ns, q.end_ns)).collect();
        let within = |t: u64| ranges.iter().any(|&(a, b)| t >= a && t <= b);
        let mut lidar_per_sequence: BTreeMap<usize, u64> = BTreeMap::new();
        for msg in reader.messages()? {
            let msg = msg?;
            if !within(msg.log_time_ns) {
                continue;
            }
            if msg.topic == TOPIC_LIDAR_HEATMAP {
                let img: RawImage = decode(&in_path, &msg)?;
                writer.write(&msg.topic, msg.log_time_ns, &img)?;
                *frames.entry("lidar".into()).or_default() += 1;
                if let Some(k) = sequences
                    .iter()
                    .position(|q| msg.log_time_ns >= q.start_ns && msg.log_time_ns <= q.end_ns)
                {
                    *lidar_per_sequence.entry(k).or_default() += 1;
                }
            } else if msg.topic == TOPIC_GROUND_TRUTH || msg.topic == TOPIC_ODOMETRY {
                let p: PoseInFrame = decode(&in_path, &msg)?;
                writer.write(&msg.topic, msg.log_time_ns, &p)?;
            }
        }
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
    topics.push(TopicRecord {
        topic: PREDICTED_TOPIC.to_string(),
        schema: "foxglove.RawImage".to_string(),
        description: "LiDAR heatmaps predicted by `bindsim predict`".to_string(),
    });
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
