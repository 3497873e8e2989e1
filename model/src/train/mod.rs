//! The training stages and the U-Net baseline.
//!
//! A run trains one set of parts (`trainable`) against frozen ones (`frozen`, `no_grad`,
//! never given to the optimiser): stage 1 trains the LiDAR encoder + decoder; stage 2 a
//! modality encoder against the frozen LiDAR encoder (the decoder rides along, frozen, so
//! the run deploys alone); stage 3 a temporal module with encoder and decoder frozen —
//! gradients of L_T flow *through* the frozen decoder into the temporal module, the
//! decoder's weights stay bit-identical.
//!
//! Every `steps_per_epoch` steps: validation on a fixed set of `val` windows, a row of
//! `metrics.csv`, and a checkpoint. A non-finite loss stops the run with the step and term
//! named; the checkpoint on disk is then the last good one. A run folder with an unfinished
//! checkpoint resumes from it (weights and step; Adam's moment estimates restart).

use crate::checkpoint::{self, Bind, CHECKPOINT_FORMAT, CheckpointInfo, Parts};
use crate::config::{EmbeddingLoss, Latent, Stage, TemporalMode, TrainConfig};
use crate::data::{self, Corpus, WindowStart, frame};
use crate::losses;
use crate::nets::{EarlyFusionEncoder, Encoder, TemporalFusion, embedding};
use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::activation::sigmoid;
use burn::tensor::{Device, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sensors::corpus::config::Modality;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Metrics file inside a run folder.
pub const METRICS_FILE: &str = "metrics.csv";
/// Validation windows evaluated per epoch.
const VAL_WINDOWS: usize = 64;

/// Why training stopped early.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// Bad configuration or options.
    #[error("{0}")]
    Config(String),
    /// The corpus cannot be used.
    #[error(transparent)]
    Data(#[from] data::DataError),
    /// A checkpoint cannot be read or written.
    #[error(transparent)]
    Checkpoint(#[from] checkpoint::CheckpointError),
    /// A loss became NaN or infinite.
    #[error(
        "{stage}: loss term {term} is {value} at step {step}; stopped — the last good checkpoint ({kept}) is kept"
    )]
    Diverged {
        /// Stage name.
        stage: &'static str,
        /// The offending term.
        term: String,
        /// Its value.
        value: f64,
        /// The step.
        step: usize,
        /// What is on disk.
        kept: String,
    },
    /// Writing metrics failed.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: String,
        /// What happened.
        message: String,
    },
}

/// Where a run reads and writes.
#[derive(Debug, Clone)]
pub struct TrainOptions {
    /// The corpus.
    pub data: PathBuf,
    /// The run folder.
    pub out: PathBuf,
    /// The run to start from (stage 1 for stage 2, stage 2 for stage 3).
    pub from: Option<PathBuf>,
    /// The compute device (training runs on its autodiff wrapper).
    pub device: Device,
    /// Draw progress bars.
    pub progress: bool,
}

/// What a finished run reports.
#[derive(Debug, Clone)]
pub struct TrainReport {
    /// Steps done in this invocation.
    pub steps_run: usize,
    /// Total steps of the run.
    pub step: usize,
    /// Training samples per second over this invocation (frames through the trainable
    /// network, forward + backward).
    pub samples_per_s: f64,
    /// Final metrics.
    pub metrics: BTreeMap<String, f64>,
    /// Whether the run resumed from a checkpoint.
    pub resumed: bool,
    /// Trainable parameters.
    pub trainable_params: usize,
}

/// The loss of one batch and its named terms (detached values).
struct StepLoss {
    total: Tensor<1>,
    terms: Vec<(&'static str, Tensor<1>)>,
}

/// Field-wise union of two holders (`a` wins).
fn merge(a: Bind, b: Bind) -> Bind {
    Bind {
        lidar: a.lidar.or(b.lidar),
        decoder: a.decoder.or(b.decoder),
        radar: a.radar.or(b.radar),
        sonar: a.sonar.or(b.sonar),
        radar_temporal: a.radar_temporal.or(b.radar_temporal),
        sonar_temporal: a.sonar_temporal.or(b.sonar_temporal),
        radar_early: a.radar_early.or(b.radar_early),
        sonar_early: a.sonar_early.or(b.sonar_early),
        unet: a.unet.or(b.unet),
    }
}

/// The encoder of `m` in a holder.
pub fn encoder_of(model: &Bind, m: Modality) -> Option<&Encoder> {
    match m {
        Modality::Lidar => model.lidar.as_ref(),
        Modality::Radar => model.radar.as_ref(),
        Modality::Sonar => model.sonar.as_ref(),
    }
}

/// The temporal module of `m`.
pub fn temporal_of(model: &Bind, m: Modality) -> Option<&TemporalFusion> {
    match m {
        Modality::Radar => model.radar_temporal.as_ref(),
        Modality::Sonar => model.sonar_temporal.as_ref(),
        Modality::Lidar => None,
    }
}

/// The early-fusion encoder of `m`.
pub fn early_of(model: &Bind, m: Modality) -> Option<&EarlyFusionEncoder> {
    match m {
        Modality::Radar => model.radar_early.as_ref(),
        Modality::Sonar => model.sonar_early.as_ref(),
        Modality::Lidar => None,
    }
}

fn take_encoder(model: &mut Bind, m: Modality) -> Option<Encoder> {
    match m {
        Modality::Lidar => model.lidar.take(),
        Modality::Radar => model.radar.take(),
        Modality::Sonar => model.sonar.take(),
    }
}

fn set_encoder(model: &mut Bind, m: Modality, e: Encoder) {
    match m {
        Modality::Lidar => model.lidar = Some(e),
        Modality::Radar => model.radar = Some(e),
        Modality::Sonar => model.sonar = Some(e),
    }
}

/// Splits a model into (trainable, frozen) for `config`.
fn split(config: &TrainConfig, mut model: Bind) -> (Bind, Bind) {
    let mut trainable = Bind::empty();
    match config.stage {
        Stage::Lidar => {
            trainable.lidar = model.lidar.take();
            trainable.decoder = model.decoder.take();
        }
        Stage::Cross => {
            let m = config.modality.unwrap_or(Modality::Radar);
            if let Some(e) = take_encoder(&mut model, m) {
                set_encoder(&mut trainable, m, e);
            }
            match config.latent {
                Latent::LidarDefined => {}
                Latent::ModalityDefined => trainable.decoder = model.decoder.take(),
                Latent::Combined => {
                    trainable.decoder = model.decoder.take();
                    trainable.lidar = model.lidar.take();
                }
            }
        }
        Stage::Temporal => match config.modality {
            Some(Modality::Sonar) => {
                trainable.sonar_temporal = model.sonar_temporal.take();
                trainable.sonar_early = model.sonar_early.take();
            }
            _ => {
                trainable.radar_temporal = model.radar_temporal.take();
                trainable.radar_early = model.radar_early.take();
            }
        },
        Stage::Baseline => trainable.unet = model.unet.take(),
    }
    (trainable, model.no_grad())
}

/// The model a fresh run starts with: new trainable parts, frozen parts from `from`.
fn initial_model(
    config: &TrainConfig,
    from: Option<&checkpoint::Run>,
    side: usize,
    device: &Device,
) -> Result<Bind, TrainError> {
    let arch = config.architecture;
    let require = |what: &str| -> Result<&checkpoint::Run, TrainError> {
        from.ok_or_else(|| TrainError::Config(format!("--from RUN is required: {what}")))
    };
    let m = config.modality.unwrap_or(Modality::Lidar);
    match config.stage {
        Stage::Lidar => Ok(Bind::build(
            &Parts {
                architecture: Some(arch),
                lidar: true,
                decoder: true,
                ..Parts::default()
            },
            side,
            device,
        )),
        Stage::Baseline => Ok(Bind::build(
            &Parts {
                unet: true,
                ..Parts::default()
            },
            side,
            device,
        )),
        Stage::Cross => {
            let base = match (config.latent, from) {
                (Latent::LidarDefined, _) => {
                    let run = require("stage 2 aligns to the LiDAR encoder of a stage-1 run")?;
                    check_parts(run, arch, &[("lidar", run.model.lidar.is_some())])?;
                    check_parts(run, arch, &[("decoder", run.model.decoder.is_some())])?;
                    clone_parts(&run.model, true, true)
                }
                (_, Some(run)) => {
                    check_parts(run, arch, &[])?;
                    clone_parts(&run.model, true, true)
                }
                (Latent::ModalityDefined, None) => Bind {
                    decoder: Some(crate::nets::Decoder::new(arch, side, device)),
                    ..Bind::empty()
                },
                (Latent::Combined, None) => Bind {
                    lidar: Some(Encoder::new(arch, side, device)),
                    decoder: Some(crate::nets::Decoder::new(arch, side, device)),
                    ..Bind::empty()
                },
            };
            let mut model = base;
            set_encoder(&mut model, m, Encoder::new(arch, side, device));
            Ok(model)
        }
        Stage::Temporal => {
            let run = require(&format!(
                "stage 3 fuses the {} encoder of a stage-2 run",
                m.name()
            ))?;
            check_parts(
                run,
                arch,
                &[
                    ("lidar encoder", run.model.lidar.is_some()),
                    ("decoder", run.model.decoder.is_some()),
                    (m.name(), encoder_of(&run.model, m).is_some()),
                ],
            )?;
            let mut model = clone_parts(&run.model, true, true);
            if let Some(e) = encoder_of(&run.model, m) {
                set_encoder(&mut model, m, e.clone());
            }
            match (config.temporal, m) {
                (TemporalMode::Fusion, Modality::Sonar) => {
                    model.sonar_temporal = Some(TemporalFusion::new(config.window, device));
                }
                (TemporalMode::Fusion, _) => {
                    model.radar_temporal = Some(TemporalFusion::new(config.window, device));
                }
                (TemporalMode::EarlyFusion, Modality::Sonar) => {
                    model.sonar_early = Some(EarlyFusionEncoder::new(side, config.window, device));
                }
                (TemporalMode::EarlyFusion, _) => {
                    model.radar_early = Some(EarlyFusionEncoder::new(side, config.window, device));
                }
                (TemporalMode::Windowing, _) => {}
            }
            Ok(model)
        }
    }
}

fn clone_parts(model: &Bind, lidar: bool, decoder: bool) -> Bind {
    Bind {
        lidar: if lidar { model.lidar.clone() } else { None },
        decoder: if decoder { model.decoder.clone() } else { None },
        ..Bind::empty()
    }
}

fn check_parts(
    run: &checkpoint::Run,
    arch: crate::nets::Architecture,
    needed: &[(&str, bool)],
) -> Result<(), TrainError> {
    let path = run.dir.join(checkpoint::CHECKPOINT_FILE);
    if let Some(a) = run.info.parts.architecture
        && a != arch
    {
        return Err(TrainError::Config(format!(
            "{}: the run uses the {} architecture, this one {} (pass --variant {})",
            path.display(),
            a.name(),
            arch.name(),
            a.name()
        )));
    }
    for (what, present) in needed {
        if !present {
            return Err(TrainError::Config(format!(
                "{}: the run has no {what} (it is a {} run)",
                path.display(),
                run.info.config.stage.name()
            )));
        }
    }
    Ok(())
}

fn scalar(t: &Tensor<1>) -> f64 {
    t.clone().into_scalar::<f32>() as f64
}

/// The loss of one batch of windows for `config`'s stage.
fn batch_loss(
    config: &TrainConfig,
    trainable: &Bind,
    frozen: &Bind,
    corpus: &Corpus,
    starts: &[WindowStart],
    device: &Device,
) -> StepLoss {
    let len = config.window_frames();
    let m = config.modality.unwrap_or(Modality::Lidar);
    let lidar = corpus.batch(Modality::Lidar, starts, len, device);
    let b = starts.len();
    let [rows, cols] = corpus.shape();
    let w = &config.weights;
    let both = |x: &Tensor<4>| -> Tensor<4> {
        // [b, 2, r, c] → [2b, 1, r, c]: frame t−1 of every window, then frame t.
        Tensor::cat(vec![frame(x, 0), frame(x, 1)], 0)
    };
    let halves =
        |e: Tensor<2>| -> (Tensor<2>, Tensor<2>) { (e.clone().narrow(0, 0, b), e.narrow(0, b, b)) };
    match config.stage {
        Stage::Lidar => {
            let enc = trainable
                .lidar
                .as_ref()
                .expect("stage 1 trains the LiDAR encoder");
            let dec = trainable
                .decoder
                .as_ref()
                .expect("stage 1 trains the decoder");
            let x = both(&lidar);
            let z = enc.forward(x.clone());
            let rec = losses::reconstruction(dec.forward(z.clone()), x, w.occupied_pixel);
            let (prev, now) = halves(embedding(z));
            let sim = losses::temporal_similarity(now, prev);
            StepLoss {
                total: rec.clone() + sim.clone() * w.similarity,
                terms: vec![("reconstruction", rec), ("similarity", sim)],
            }
        }
        Stage::Cross => {
            let source = corpus.batch(m, starts, len, device);
            let enc = encoder_of(trainable, m).expect("stage 2 trains the modality encoder");
            let z = enc.forward(both(&source));
            let (prev, now) = halves(embedding(z.clone()));
            let x_l = both(&lidar);
            let mut terms = Vec::new();
            let mut total = Tensor::<1>::zeros([1], device);
            match config.latent {
                Latent::LidarDefined | Latent::Combined => {
                    let lidar_enc = trainable
                        .lidar
                        .as_ref()
                        .or(frozen.lidar.as_ref())
                        .expect("a LiDAR encoder");
                    let z_l = lidar_enc.forward(x_l.clone());
                    let z_l = if config.latent == Latent::LidarDefined {
                        z_l.detach()
                    } else {
                        z_l
                    };
                    let (_, l_now) = halves(embedding(z_l.clone()));
                    let nce = match config.loss {
                        EmbeddingLoss::InfoNceModified => losses::info_nce_modified(
                            now.clone(),
                            l_now.clone(),
                            l_now.clone().detach(),
                            config.temperature,
                        ),
                        _ => losses::info_nce(now.clone(), l_now, config.temperature),
                    };
                    total = total + nce.clone();
                    terms.push(("info_nce", nce));
                    if config.latent == Latent::Combined {
                        let dec = trainable
                            .decoder
                            .as_ref()
                            .expect("combined trains the decoder");
                        let rec_l =
                            losses::reconstruction(dec.forward(z_l), x_l.clone(), w.occupied_pixel);
                        let rec_m = losses::reconstruction(dec.forward(z), x_l, w.occupied_pixel);
                        total = total + rec_l.clone() + rec_m.clone();
                        terms.push(("reconstruction_lidar", rec_l));
                        terms.push(("reconstruction", rec_m));
                    }
                }
                Latent::ModalityDefined => {
                    let dec = trainable.decoder.as_ref().expect("trains the decoder");
                    let rec = losses::reconstruction(dec.forward(z), x_l, w.occupied_pixel);
                    total = total + rec.clone();
                    terms.push(("reconstruction", rec));
                }
            }
            if config.loss == EmbeddingLoss::InfoNceSim {
                let sim = losses::temporal_similarity(now, prev);
                total = total + sim.clone() * w.similarity;
                terms.push(("similarity", sim));
            }
            StepLoss { total, terms }
        }
        Stage::Temporal => {
            let n = config.window;
            let source = corpus.batch(m, starts, len, device);
            let lidar_enc = frozen.lidar.as_ref().expect("frozen LiDAR encoder");
            let dec = frozen.decoder.as_ref().expect("frozen decoder");
            // Fused latents of the windows ending at t−1 (frames 0..n) and t (frames 1..=n).
            let (fused_prev, fused_now) = if let Some(early) = early_of(trainable, m) {
                let a = early.forward(source.clone().narrow(1, 0, n));
                let c = early.forward(source.narrow(1, 1, n));
                (a, c)
            } else {
                let enc = encoder_of(frozen, m).expect("frozen modality encoder");
                let flat = source.reshape([b * len, 1, rows, cols]);
                let z = enc.forward(flat).detach();
                let [_, c, h, wd] = z.dims();
                let z = z.reshape([b, len, c, h, wd]);
                let fuse = |x: Tensor<5>| match temporal_of(trainable, m) {
                    Some(t) => t.forward(x),
                    None => crate::nets::windowing(x),
                };
                (fuse(z.clone().narrow(1, 0, n)), fuse(z.narrow(1, 1, n)))
            };
            let l_prev = frame(&lidar, n - 1);
            let l_now = frame(&lidar, n);
            let e_l = embedding(lidar_enc.forward(l_now.clone())).detach();
            let e_now = embedding(fused_now.clone());
            let nce = losses::info_nce(e_now.clone(), e_l, config.temperature);
            let sim = losses::temporal_similarity(e_now, embedding(fused_prev.clone()));
            let p_now = sigmoid(dec.forward(fused_now));
            let p_prev = sigmoid(dec.forward(fused_prev));
            let lt = losses::transformation_consistency(
                p_now,
                p_prev,
                l_now,
                l_prev,
                config.max_shift_px,
            );
            StepLoss {
                total: nce.clone() + sim.clone() * w.similarity + lt.clone() * w.transformation,
                terms: vec![
                    ("info_nce", nce),
                    ("similarity", sim),
                    ("transformation", lt),
                ],
            }
        }
        Stage::Baseline => {
            let source = corpus.batch(m, starts, len, device);
            let unet = trainable.unet.as_ref().expect("baseline trains the U-Net");
            let rec =
                losses::reconstruction(unet.forward(both(&source)), both(&lidar), w.occupied_pixel);
            StepLoss {
                total: rec.clone(),
                terms: vec![("reconstruction", rec)],
            }
        }
    }
}

/// Evenly spaced validation windows (deterministic), at most [`VAL_WINDOWS`].
fn val_windows(pool: &[WindowStart]) -> Vec<WindowStart> {
    if pool.len() <= VAL_WINDOWS {
        return pool.to_vec();
    }
    (0..VAL_WINDOWS)
        .map(|k| pool[k * pool.len() / VAL_WINDOWS])
        .collect()
}

/// Modalities a stage reads.
pub fn modalities(config: &TrainConfig) -> Vec<Modality> {
    match (config.stage, config.modality) {
        (Stage::Lidar, _) | (_, None) => vec![Modality::Lidar],
        (_, Some(m)) => vec![Modality::Lidar, m],
    }
}

fn io(path: &Path, e: impl std::fmt::Display) -> TrainError {
    TrainError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// Trains (or resumes) the run at `options.out`.
pub fn train(config: &TrainConfig, options: &TrainOptions) -> Result<TrainReport, TrainError> {
    config.validate().map_err(TrainError::Config)?;
    let inner = options.device.clone();
    let device = inner.clone().autodiff();
    let existing = options.out.join(checkpoint::CHECKPOINT_FILE);
    let resume = if existing.exists() {
        let run = checkpoint::load(&options.out, &device)?;
        if &run.info.config != config {
            return Err(TrainError::Config(format!(
                "{}: holds a run with another configuration ({} vs {}); choose a new --out",
                existing.display(),
                run.info.config.stage.name(),
                config.stage.name()
            )));
        }
        Some(run)
    } else {
        None
    };
    let corpus = data::load(&options.data, &modalities(config), config.max_samples)?;
    let [rows, cols] = corpus.shape();
    if rows != cols || !rows.is_power_of_two() || rows < 16 {
        return Err(TrainError::Config(format!(
            "{}: the networks need a square power-of-two grid ≥ 16, the corpus has {cols}x{rows}",
            options.data.display()
        )));
    }
    let from = match &options.from {
        Some(dir) => {
            let run = checkpoint::load(dir, &device)?;
            corpus.check_grid(&run.info.grid, dir)?;
            Some(run)
        }
        None => None,
    };
    if let Some(run) = &resume {
        corpus.check_grid(&run.info.grid, &options.out)?;
    }
    device.seed(config.seed);
    let (start_step, model, resumed) = match resume {
        Some(run) if run.info.finished => {
            return Ok(TrainReport {
                steps_run: 0,
                step: run.info.step,
                samples_per_s: 0.0,
                metrics: run.info.metrics,
                resumed: true,
                trainable_params: 0,
            });
        }
        Some(run) => (run.info.step, run.model, true),
        None => (
            0,
            initial_model(config, from.as_ref(), rows, &device)?,
            false,
        ),
    };
    let architecture = config.architecture;
    let (mut trainable, frozen) = split(config, model);
    let trainable_params = trainable.num_params();

    let len = config.window_frames();
    let train_pool = corpus.windows(Some("train"), len);
    if train_pool.is_empty() {
        return Err(TrainError::Config(format!(
            "{}: no train sequence with {len} consecutive samples",
            options.data.display()
        )));
    }
    let val_pool = corpus.windows(Some("val"), len);
    let val = val_windows(if val_pool.is_empty() {
        &train_pool
    } else {
        &val_pool
    });

    let info_for = |step: usize, finished: bool, metrics: &BTreeMap<String, f64>| CheckpointInfo {
        format: CHECKPOINT_FORMAT.to_string(),
        config: config.clone(),
        grid: corpus.grid,
        parts: Parts::default(),
        step,
        finished,
        data: options.data.display().to_string(),
        from: options.from.as_ref().map(|p| p.display().to_string()),
        metrics: metrics.clone(),
    };
    let save = |trainable: &Bind, info: CheckpointInfo| -> Result<(), TrainError> {
        let whole = merge(trainable.clone(), frozen.clone());
        let info = CheckpointInfo {
            parts: whole.parts(architecture),
            ..info
        };
        checkpoint::save(&options.out, &whole, &info)?;
        Ok(())
    };
    std::fs::create_dir_all(&options.out).map_err(|e| io(&options.out, e))?;
    let metrics_path = options.out.join(METRICS_FILE);
    let mut metrics_file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&metrics_path)
        .map_err(|e| io(&metrics_path, e))?;
    let write_header = metrics_file
        .metadata()
        .map(|m| m.len() == 0)
        .unwrap_or(true);

    let trains_nothing = trainable_params == 0;
    let mut optim = AdamConfig::new().init();
    let mut metrics = BTreeMap::new();
    let started = Instant::now();
    let mut samples = 0usize;
    let mut step = start_step;
    let mut header_done = !write_header;
    let kept = |step: usize| {
        if step == 0 {
            "none written yet".to_string()
        } else {
            format!("{} at step {step}", options.out.display())
        }
    };
    let mut last_saved = start_step;
    if start_step == 0 || trains_nothing {
        // A checkpoint exists from the start, so even a run stopped in its first epoch
        // leaves a loadable model (and `windowing` runs, which train nothing, are done).
        save(&trainable, info_for(start_step, trains_nothing, &metrics))?;
        if trains_nothing {
            return Ok(TrainReport {
                steps_run: 0,
                step: start_step,
                samples_per_s: 0.0,
                metrics,
                resumed,
                trainable_params,
            });
        }
    }
    while step < config.steps {
        let epoch = step / config.steps_per_epoch;
        let epoch_end = ((epoch + 1) * config.steps_per_epoch).min(config.steps);
        let bar = if options.progress {
            indicatif::ProgressBar::new((epoch_end - step) as u64)
        } else {
            indicatif::ProgressBar::hidden()
        };
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{prefix} [{bar:30}] {pos}/{len} {per_sec} {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        bar.set_prefix(format!("{} epoch {}", config.stage.name(), epoch + 1));
        let mut sums: BTreeMap<&'static str, f64> = BTreeMap::new();
        let mut count = 0usize;
        while step < epoch_end {
            let mut rng = ChaCha8Rng::seed_from_u64(sensors::corpus::config::mix(
                config.seed,
                step as u64,
                b"batch",
            ));
            let starts = data::sample_starts(&train_pool, config.batch, &mut rng);
            let loss = batch_loss(config, &trainable, &frozen, &corpus, &starts, &device);
            let total = scalar(&loss.total);
            for (name, t) in &loss.terms {
                let v = scalar(t);
                if !v.is_finite() {
                    return Err(TrainError::Diverged {
                        stage: config.stage.name(),
                        term: name.to_string(),
                        value: v,
                        step,
                        kept: kept(last_saved),
                    });
                }
                *sums.entry(name).or_default() += v;
            }
            if !total.is_finite() {
                return Err(TrainError::Diverged {
                    stage: config.stage.name(),
                    term: "total".into(),
                    value: total,
                    step,
                    kept: kept(last_saved),
                });
            }
            *sums.entry("loss").or_default() += total;
            count += 1;
            let grads = GradientsParams::from_grads(loss.total.backward(), &trainable);
            trainable = optim.step(config.learning_rate, trainable, grads);
            step += 1;
            samples += config.batch * len;
            bar.inc(1);
            bar.set_message(
                sums.iter()
                    .map(|(k, v)| format!("{k} {:.4}", v / count as f64))
                    .collect::<Vec<_>>()
                    .join("  "),
            );
        }
        bar.finish_and_clear();
        // Validation.
        let mut val_sum = 0.0;
        let mut val_batches = 0;
        for chunk in val.chunks(config.batch.max(2)) {
            if chunk.len() < 2 {
                continue;
            }
            let loss = batch_loss(config, &trainable, &frozen, &corpus, chunk, &device);
            val_sum += scalar(&loss.total.detach());
            val_batches += 1;
        }
        let val_loss = if val_batches > 0 {
            val_sum / val_batches as f64
        } else {
            f64::NAN
        };
        let elapsed = started.elapsed().as_secs_f64();
        metrics.clear();
        for (k, v) in &sums {
            let key = if *k == "loss" {
                "train_loss".to_string()
            } else {
                format!("train_{k}")
            };
            metrics.insert(key, v / count.max(1) as f64);
        }
        metrics.insert("val_loss".into(), val_loss);
        metrics.insert("samples_per_s".into(), samples as f64 / elapsed.max(1e-9));
        if !header_done {
            let names: Vec<String> = metrics.keys().cloned().collect();
            writeln!(metrics_file, "epoch,step,{}", names.join(","))
                .map_err(|e| io(&metrics_path, e))?;
            header_done = true;
        }
        let values: Vec<String> = metrics.values().map(|v| format!("{v:.6}")).collect();
        writeln!(metrics_file, "{},{step},{}", epoch + 1, values.join(","))
            .map_err(|e| io(&metrics_path, e))?;
        if options.progress {
            eprintln!(
                "{} epoch {}: step {step}/{}  train {:.4}  val {:.4}  {:.0} samples/s",
                config.stage.name(),
                epoch + 1,
                config.steps,
                metrics["train_loss"],
                val_loss,
                metrics["samples_per_s"]
            );
        }
        save(&trainable, info_for(step, step >= config.steps, &metrics))?;
        last_saved = step;
    }
    let elapsed = started.elapsed().as_secs_f64();
    Ok(TrainReport {
        steps_run: step - start_step,
        step,
        samples_per_s: samples as f64 / elapsed.max(1e-9),
        metrics,
        resumed,
        trainable_params,
    })
}

/// Every part `config`'s stage touches, freshly initialised (benchmarks: no `--from` run).
fn fresh_model(config: &TrainConfig, side: usize, device: &Device) -> Bind {
    let m = config.modality.unwrap_or(Modality::Radar);
    let window = config.window;
    let parts = Parts {
        architecture: Some(config.architecture),
        lidar: true,
        decoder: true,
        radar: config.stage != Stage::Lidar && m == Modality::Radar,
        sonar: config.stage != Stage::Lidar && m == Modality::Sonar,
        radar_temporal: (config.stage == Stage::Temporal
            && config.temporal == TemporalMode::Fusion
            && m == Modality::Radar)
            .then_some(window),
        sonar_temporal: (config.stage == Stage::Temporal
            && config.temporal == TemporalMode::Fusion
            && m == Modality::Sonar)
            .then_some(window),
        radar_early: (config.stage == Stage::Temporal
            && config.temporal == TemporalMode::EarlyFusion
            && m == Modality::Radar)
            .then_some(window),
        sonar_early: (config.stage == Stage::Temporal
            && config.temporal == TemporalMode::EarlyFusion
            && m == Modality::Sonar)
            .then_some(window),
        unet: config.stage == Stage::Baseline,
    };
    Bind::build(&parts, side, device)
}

/// Times `steps` optimiser steps of `config`'s stage on `corpus` after one warm-up step;
/// returns training samples (frames through the trainable network) per second.
pub fn time_steps(
    config: &TrainConfig,
    corpus: &Corpus,
    steps: usize,
    device: &Device,
) -> Result<f64, TrainError> {
    config.validate().map_err(TrainError::Config)?;
    let device = device.clone().autodiff();
    device.seed(config.seed);
    let [side, _] = corpus.shape();
    let (mut trainable, frozen) = split(config, fresh_model(config, side, &device));
    let len = config.window_frames();
    let pool = corpus.windows(None, len);
    if pool.is_empty() {
        return Err(TrainError::Config("no window fits the corpus".into()));
    }
    let mut optim = AdamConfig::new().init();
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let mut started = Instant::now();
    for k in 0..=steps {
        if k == 1 {
            started = Instant::now();
        }
        let starts = data::sample_starts(&pool, config.batch, &mut rng);
        let loss = batch_loss(config, &trainable, &frozen, corpus, &starts, &device);
        let grads = GradientsParams::from_grads(loss.total.backward(), &trainable);
        trainable = optim.step(config.learning_rate, trainable, grads);
    }
    let elapsed = started.elapsed().as_secs_f64();
    Ok((steps * config.batch * len) as f64 / elapsed.max(1e-9))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Scale;
    use burn::store::{ModuleSnapshot, SafetensorsStore};
    use sensors::corpus::{CorpusConfig, GenerateOptions, generate};

    /// A 64 × 64 LiDAR + radar + sonar corpus of `samples` samples.
    fn corpus(dir: &Path, samples: u64) {
        let config = CorpusConfig::preset("quick-paired", 3)
            .expect("preset")
            .with_max_samples(samples);
        generate(
            &config,
            dir,
            &GenerateOptions {
                threads: 1,
                shard: None,
            },
            &|_| {},
        )
        .expect("generate");
    }

    fn tiny(stage: Stage, modality: Option<Modality>, steps: usize) -> TrainConfig {
        TrainConfig {
            batch: 4,
            steps,
            steps_per_epoch: steps.min(10),
            max_samples: None,
            ..TrainConfig::new(stage, modality, Scale::Quick, 5)
        }
    }

    fn options(data: &Path, out: &Path, from: Option<&Path>) -> TrainOptions {
        TrainOptions {
            data: data.to_path_buf(),
            out: out.to_path_buf(),
            from: from.map(Path::to_path_buf),
            device: Device::flex(),
            progress: false,
        }
    }

    /// The safetensors bytes of the named parts of a run.
    fn bytes_of(model: &Bind, lidar: bool, decoder: bool, radar: bool) -> Vec<u8> {
        let part = Bind {
            lidar: if lidar { model.lidar.clone() } else { None },
            decoder: if decoder { model.decoder.clone() } else { None },
            radar: if radar { model.radar.clone() } else { None },
            ..Bind::empty()
        };
        let mut store = SafetensorsStore::from_bytes(None);
        part.save_into(&mut store).expect("serialise");
        store.get_bytes().expect("bytes")
    }

    /// The tensors of two safetensors files, by name: `(name, raw bytes)`.
    fn tensors(bytes: &[u8]) -> Vec<(String, Vec<u8>)> {
        let n = u64::from_le_bytes(bytes[..8].try_into().expect("header length")) as usize;
        let header: serde_json::Map<String, serde_json::Value> =
            serde_json::from_slice(&bytes[8..8 + n]).expect("header");
        let data = &bytes[8 + n..];
        let mut out: Vec<(String, Vec<u8>)> = header
            .iter()
            .filter(|(k, _)| k.as_str() != "__metadata__")
            .map(|(k, v)| {
                let o = &v["data_offsets"];
                let (a, b) = (
                    o[0].as_u64().expect("a") as usize,
                    o[1].as_u64().expect("b") as usize,
                );
                (k.clone(), data[a..b].to_vec())
            })
            .collect();
        out.sort();
        out
    }

    /// Fails naming every tensor whose bytes differ (or that only one side has).
    fn assert_same_tensors(a: &[u8], b: &[u8], what: &str) {
        let (a, b) = (tensors(a), tensors(b));
        let names = |t: &[(String, Vec<u8>)]| t.iter().map(|(k, _)| k.clone()).collect::<Vec<_>>();
        assert_eq!(names(&a), names(&b), "{what}: different tensors");
        let changed: Vec<&str> = a
            .iter()
            .zip(&b)
            .filter(|(x, y)| x.1 != y.1)
            .map(|(x, _)| x.0.as_str())
            .collect();
        assert!(!a.is_empty(), "{what}: no tensors");
        assert!(changed.is_empty(), "{what}: changed {changed:?}");
    }

    #[test]
    fn stages_lower_the_loss_train_what_they_should_and_leave_frozen_parts_bit_identical() {
        let root = tempfile::tempdir().expect("tempdir");
        let data = root.path().join("data");
        corpus(&data, 120);
        let d = Device::flex();

        // Stage 1: a tiny run lowers the reconstruction loss.
        let s1 = root.path().join("s1");
        let report = train(&tiny(Stage::Lidar, None, 40), &options(&data, &s1, None)).expect("s1");
        assert_eq!(report.step, 40);
        let csv = std::fs::read_to_string(s1.join(METRICS_FILE)).expect("metrics");
        let rows: Vec<&str> = csv.lines().collect();
        assert_eq!(rows.len(), 1 + 4, "{csv}");
        let col = rows[0]
            .split(',')
            .position(|c| c == "train_loss")
            .expect("column");
        let loss = |r: &str| {
            r.split(',')
                .nth(col)
                .expect("value")
                .parse::<f64>()
                .expect("f64")
        };
        let (first, last) = (loss(rows[1]), loss(rows[4]));
        assert!(last < 0.9 * first, "loss {first} → {last}");
        let stage1 = checkpoint::load(&s1, &d).expect("load s1");

        // Stage 2: the radar encoder moves, the LiDAR encoder and decoder do not.
        let s2 = root.path().join("s2");
        train(
            &tiny(Stage::Cross, Some(Modality::Radar), 3),
            &options(&data, &s2, Some(&s1)),
        )
        .expect("s2");
        let stage2 = checkpoint::load(&s2, &d).expect("load s2");
        assert_same_tensors(
            &bytes_of(&stage2.model, true, true, false),
            &bytes_of(&stage1.model, true, true, false),
            "frozen LiDAR encoder/decoder in stage 2",
        );
        let fresh = initial_model(
            &tiny(Stage::Cross, Some(Modality::Radar), 3),
            Some(&stage1),
            64,
            &d,
        )
        .expect("initial");
        assert_ne!(
            bytes_of(&stage2.model, false, false, true),
            bytes_of(&fresh, false, false, true),
            "the radar encoder did not train"
        );

        // Stage 3: encoder, LiDAR encoder and decoder stay, though L_T back-propagates
        // through the decoder into the temporal module.
        let s3 = root.path().join("s3");
        train(
            &tiny(Stage::Temporal, Some(Modality::Radar), 3),
            &options(&data, &s3, Some(&s2)),
        )
        .expect("s3");
        let stage3 = checkpoint::load(&s3, &d).expect("load s3");
        assert_same_tensors(
            &bytes_of(&stage3.model, true, true, true),
            &bytes_of(&stage2.model, true, true, true),
            "frozen parts in stage 3",
        );
        assert!(stage3.model.radar_temporal.is_some());
        assert_eq!(stage3.info.step, 3);
        assert!(stage3.info.finished);
    }

    #[test]
    fn a_diverging_run_stops_naming_the_step_and_keeps_the_last_good_checkpoint() {
        let root = tempfile::tempdir().expect("tempdir");
        let data = root.path().join("data");
        corpus(&data, 60);
        let out = root.path().join("run");
        let config = TrainConfig {
            learning_rate: 1e30,
            ..tiny(Stage::Lidar, None, 20)
        };
        let err = train(&config, &options(&data, &out, None)).expect_err("diverges");
        let text = err.to_string();
        assert!(
            matches!(err, TrainError::Diverged { .. }) && text.contains("at step"),
            "{text}"
        );
        // What is on disk is loadable and not the diverged weights.
        let run = checkpoint::load(&out, &Device::flex()).expect("last good checkpoint");
        assert!(!run.info.finished);
        let x = Tensor::<4>::zeros([1, 1, 64, 64], &Device::flex());
        let z = run.model.lidar.as_ref().expect("lidar").forward(x);
        let v = z.into_data().try_to_vec::<f32>().expect("f32");
        assert!(v.iter().all(|x| x.is_finite()));
    }

    #[test]
    fn a_stopped_run_resumes_from_its_checkpoint() {
        let root = tempfile::tempdir().expect("tempdir");
        let data = root.path().join("data");
        corpus(&data, 60);
        let out = root.path().join("run");
        // "Stopped" after 10 of 20 steps: a 10-step run with the 20-step config's checkpoint.
        let full = tiny(Stage::Lidar, None, 20);
        let mut info_config = full.clone();
        info_config.steps = 10;
        train(&info_config, &options(&data, &out, None)).expect("first half");
        let mut info = checkpoint::read_info(&out).expect("info");
        info.config = full.clone();
        info.finished = false;
        std::fs::write(
            out.join(checkpoint::CHECKPOINT_FILE),
            serde_json::to_string(&info).expect("json"),
        )
        .expect("write");
        let report = train(&full, &options(&data, &out, None)).expect("resume");
        assert!(report.resumed);
        assert_eq!((report.steps_run, report.step), (10, 20));
        // A finished run is not retrained; another configuration is refused.
        let again = train(&full, &options(&data, &out, None)).expect("finished");
        assert_eq!(again.steps_run, 0);
        let other = TrainConfig { seed: 99, ..full };
        let err = train(&other, &options(&data, &out, None)).expect_err("other config");
        assert!(err.to_string().contains("another configuration"), "{err}");
    }
}
