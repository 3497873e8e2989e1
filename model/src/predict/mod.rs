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

mod latents;
mod output;

use crate::checkpoint::{self, Run};
use crate::data::{self, Corpus, Sequence};
use crate::fusion;
use crate::nets::{Decoder, Encoder};
use burn::tensor::Device;
pub(crate) use latents::encode_frames;
use latents::{LATENT, SourceNets, decode_heatmaps, select_sources, source_latents};
use output::{EmbeddingsCsv, check_out, write_corpus};
use sensors::Modality;
use sim::field::FieldError;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Per-sample embedding cosine similarities, in the output folder.
pub const EMBEDDINGS_FILE: &str = "embeddings.csv";
/// The prediction's summary (what `bindsim predict` prints), in the output folder.
pub const REPORT_FILE: &str = "predict.json";
/// Everything a prediction writes into its folder (besides the folder's mark).
const OUTPUTS: [&str; 4] = ["manifest.json", REPORT_FILE, EMBEDDINGS_FILE, "shard-*"];
/// Topic of the predicted LiDAR heatmaps.
pub const PREDICTED_TOPIC: &str = sensors::record::TOPIC_PREDICTED_HEATMAP;
/// Frames per inference batch.
pub(crate) const BATCH: usize = 64;

/// Why a prediction cannot run.
#[derive(Debug, thiserror::Error)]
pub enum PredictError {
    /// Options do not fit the models or the corpus.
    #[error("{0}")]
    Config(String),
    /// A setting is out of range or does not fit the others.
    #[error(transparent)]
    Field(#[from] FieldError),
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
    /// With fusion: each source's mean angle to the others' fused direction, degrees (what
    /// the anomaly threshold is compared with).
    pub deviation_deg: BTreeMap<String, f64>,
    /// With fusion: each source's angle per sample, in prediction order (for scoring the
    /// anomaly flag as a detector at any threshold; not in `predict.json`).
    #[serde(skip)]
    pub deviations_deg: BTreeMap<String, Vec<f64>>,
    /// Inference frames per second.
    pub frames_per_s: f64,
}

pub(crate) fn io(path: &Path, e: impl std::fmt::Display) -> PredictError {
    PredictError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// Means of the per-sample similarities, and the flags, over the samples predicted.
#[derive(Debug, Default)]
struct Tally {
    samples: usize,
    cosine: BTreeMap<String, f64>,
    cosine_fused: f64,
    flagged: BTreeMap<String, usize>,
    deviations_deg: BTreeMap<String, Vec<f64>>,
}

/// The run that holds the LiDAR encoder and decoder every prediction decodes with, and them;
/// every run must share its grid.
fn reference_of(runs: &[Run]) -> Result<(&Run, &Encoder, &Decoder), PredictError> {
    let (reference, lidar, decoder) = runs
        .iter()
        .find_map(|r| Some((r, r.model.lidar.as_ref()?, r.model.decoder.as_ref()?)))
        .ok_or_else(|| {
            PredictError::Field(FieldError::new(
                "models",
                "no run holds the LiDAR encoder and decoder (every stage ≥ 1 run does)",
            ))
        })?;
    if let Some(r) = runs.iter().find(|r| r.info.grid != reference.info.grid) {
        return Err(PredictError::Config(format!(
            "{} and {} were trained on different grids",
            r.dir.display(),
            reference.dir.display()
        )));
    }
    Ok((reference, lidar, decoder))
}

/// Runs the prediction.
pub fn predict(options: &PredictOptions) -> Result<PredictReport, PredictError> {
    if options.sources.is_empty() {
        return Err(FieldError::new("sources", "name at least one").into());
    }
    if options.sources.len() > 1 && !options.fusion {
        let message = "several sources need fusion (or predict one source at a time)";
        return Err(FieldError::new("fusion", message).into());
    }
    check_out(&options.data, &options.models, &options.out)?;
    // An earlier prediction there stops looking complete before anything of it is replaced.
    sim::files::remove_named(&options.out, &OUTPUTS).map_err(|e| io(&options.out, e))?;
    let device = &options.device;
    let runs: Vec<Run> = options
        .models
        .iter()
        .map(|dir| checkpoint::load(dir, device))
        .collect::<Result<_, _>>()?;
    if let [run] = runs.as_slice()
        && let Some(unet) = &run.model.unet
    {
        return baseline(options, run, unet);
    }
    let (reference, lidar, decoder) = reference_of(&runs)?;
    let nets = select_sources(&runs, &options.sources, options.temporal)?;
    let mut modalities = vec![Modality::Lidar];
    modalities.extend(options.sources.iter().filter(|&&m| m != Modality::Lidar));
    let corpus: Corpus = data::load(&options.data, &modalities, None)?;
    corpus.check_grid(&reference.info.grid, &reference.dir)?;

    std::fs::create_dir_all(&options.out).map_err(|e| io(&options.out, e))?;
    let names: Vec<&str> = nets.iter().map(|s| s.modality.name()).collect();
    let mut csv = EmbeddingsCsv::create(&options.out, &names, options.fusion)?;
    let started = std::time::Instant::now();
    let mut predicted: BTreeMap<u64, Vec<(u64, Vec<u8>)>> = BTreeMap::new();
    let mut tally = Tally::default();
    for seq in &corpus.sequences {
        if options.split.as_ref().is_some_and(|s| s != &seq.split) {
            continue;
        }
        let shape = corpus.shape();
        let lidar_latents = encode_frames(lidar, seq, Modality::Lidar, shape, device);
        let per_source: Vec<Vec<f32>> = nets
            .iter()
            .map(|s| source_latents(s, seq, shape, device))
            .collect();
        let latents = translate(
            seq,
            &nets,
            &lidar_latents,
            &per_source,
            options,
            &mut tally,
            &mut csv,
        )?;
        predicted.insert(
            seq.index,
            decode_heatmaps(decoder, &latents, seq, shape, device),
        );
    }
    csv.finish()?;
    let samples = tally.samples;
    let n = samples.max(1) as f64;
    let report = PredictReport {
        samples,
        cosine: tally.cosine.into_iter().map(|(k, v)| (k, v / n)).collect(),
        cosine_fused: options.fusion.then(|| tally.cosine_fused / n),
        flagged: tally.flagged,
        deviation_deg: tally
            .deviations_deg
            .iter()
            .map(|(k, v)| (k.clone(), v.iter().sum::<f64>() / n))
            .collect(),
        deviations_deg: tally.deviations_deg,
        frames_per_s: samples as f64 / started.elapsed().as_secs_f64().max(1e-9),
    };
    write_outputs(options, &predicted, report)
}

/// The predicted corpus and `predict.json`; an error if no sample was predicted.
fn write_outputs(
    options: &PredictOptions,
    predicted: &BTreeMap<u64, Vec<(u64, Vec<u8>)>>,
    report: PredictReport,
) -> Result<PredictReport, PredictError> {
    if report.samples == 0 {
        return Err(PredictError::Config(format!(
            "{}: no sequence in split {}",
            options.data.display(),
            options.split.as_deref().unwrap_or("(any)")
        )));
    }
    let report_path = options.out.join(REPORT_FILE);
    let text = serde_json::to_string_pretty(&report).map_err(|e| io(&report_path, e))?;
    sim::files::write_atomic(&report_path, (text + "\n").as_bytes())
        .map_err(|e| io(&report_path, e))?;
    // The manifest last: a folder with one holds a whole prediction.
    write_corpus(&options.data, &options.out, predicted)?;
    Ok(report)
}

/// A U-Net baseline run's prediction: each source frame translated straight into a LiDAR
/// heatmap (no shared latent, so no embedding similarity to report).
fn baseline(
    options: &PredictOptions,
    run: &Run,
    unet: &crate::nets::UNet,
) -> Result<PredictReport, PredictError> {
    let source = match (options.sources.as_slice(), run.info.config.modality) {
        ([m], Some(trained)) if *m == trained => *m,
        _ => {
            let message = format!(
                "{}: a baseline run translates {} alone; name it as the one source",
                run.dir.display(),
                run.info.config.modality.map_or("nothing", |m| m.name())
            );
            return Err(FieldError::new("sources", message).into());
        }
    };
    let device = &options.device;
    let corpus: Corpus = data::load(&options.data, &[Modality::Lidar, source], None)?;
    corpus.check_grid(&run.info.grid, &run.dir)?;
    std::fs::create_dir_all(&options.out).map_err(|e| io(&options.out, e))?;
    let csv = EmbeddingsCsv::create(&options.out, &[], false)?;
    let started = std::time::Instant::now();
    let shape = corpus.shape();
    let mut predicted: BTreeMap<u64, Vec<(u64, Vec<u8>)>> = BTreeMap::new();
    let mut samples = 0;
    for seq in &corpus.sequences {
        if options.split.as_ref().is_some_and(|s| s != &seq.split) {
            continue;
        }
        let heatmaps = crate::workers::map_chunks(device, seq.len().div_ceil(BATCH), |c| {
            let first = c * BATCH;
            let count = BATCH.min(seq.len() - first);
            let x = latents::frames(seq, source, first, count, shape, device);
            let values = latents::to_vec(burn::tensor::activation::sigmoid(unet.forward(x)));
            latents::heatmap_bytes(&values, &seq.times_ns[first..first + count], shape)
        })
        .concat();
        samples += seq.len();
        predicted.insert(seq.index, heatmaps);
    }
    csv.finish()?;
    let report = PredictReport {
        samples,
        cosine: BTreeMap::new(),
        cosine_fused: None,
        flagged: BTreeMap::new(),
        deviation_deg: BTreeMap::new(),
        deviations_deg: BTreeMap::new(),
        frames_per_s: samples as f64 / started.elapsed().as_secs_f64().max(1e-9),
    };
    write_outputs(options, &predicted, report)
}

/// The latent each sample of `seq` is decoded from: its one source's, or with fusion the
/// fused one (a source flagged anomalous dropped); each sample's similarities to the L2L
/// latent go to `csv` and `tally`.
fn translate(
    seq: &Sequence,
    nets: &[SourceNets<'_>],
    lidar_latents: &[f32],
    per_source: &[Vec<f32>],
    options: &PredictOptions,
    tally: &mut Tally,
    csv: &mut EmbeddingsCsv,
) -> Result<Vec<f32>, PredictError> {
    let n = seq.len();
    let mut out = Vec::with_capacity(n * LATENT);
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
            *tally
                .cosine
                .entry(s.modality.name().to_string())
                .or_default() += c;
            row.push(format!("{c:.6}"));
        }
        let latent = if options.fusion {
            let f = fusion::fuse(&inputs, options.anomaly_deg, previous.as_deref());
            let c = fusion::cosine(&f.latent, l);
            tally.cosine_fused += c;
            row.push(format!("{c:.6}"));
            for (s, &d) in nets.iter().zip(&f.deviation_deg) {
                tally
                    .deviations_deg
                    .entry(s.modality.name().to_string())
                    .or_default()
                    .push(d);
            }
            for (s, &flag) in nets.iter().zip(&f.flagged) {
                row.push(u8::from(flag).to_string());
                if flag {
                    *tally
                        .flagged
                        .entry(s.modality.name().to_string())
                        .or_default() += 1;
                }
            }
            previous = Some(f.latent.clone());
            f.latent
        } else {
            inputs[0].to_vec()
        };
        csv.row(&row)?;
        out.extend(latent);
    }
    tally.samples += n;
    Ok(out)
}
