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
//!
//! The parts: `stage_nets` (what each stage trains and where it comes from), `loss` (the
//! loss of a batch), `log` (progress, `metrics.csv`); this file the loop.

mod frozen;
mod log;
mod loss;
mod stage_nets;
mod step;
#[cfg(test)]
mod tests;

pub use stage_nets::MissingPart;

use crate::checkpoint::{self, Bind, CHECKPOINT_FORMAT, CheckpointInfo};
use crate::config::{Stage, TrainConfig};
use crate::data::{self, Corpus, WindowStart};
use crate::nets::Architecture;
use burn::module::{Module, ModuleMapper, Param, ParamId};
use burn::optim::{AdamConfig, OptimizerRecord};
use burn::tensor::{Bytes, Device, Tensor};
use frozen::FrozenLatents;
use log::{MetricsCsv, RunningLoss, epoch_bar};
use loss::{combine, part_loss};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sensors::Modality;
use stage_nets::{StageNets, checked, fresh_model, initial_model, split};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;
use step::Stepper;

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
    /// A setting is out of range or does not fit the others.
    #[error(transparent)]
    Field(#[from] sim::field::FieldError),
    /// The stage starts from an earlier stage's run, and none was given ([`TrainOptions::from`]).
    #[error("a run to start from is required: {why}")]
    NeedsFrom {
        /// What the stage takes from it.
        why: String,
    },
    /// The run started from, or resumed, was trained with another architecture.
    #[error("{}: the run uses the {} architecture, this one {}", path.display(), run.name(), config.name())]
    Architecture {
        /// Its manifest.
        path: PathBuf,
        /// Its architecture.
        run: Architecture,
        /// This run's.
        config: Architecture,
    },
    /// A run started from, or resumed, cannot serve this stage.
    #[error("{}: {message}", path.display())]
    Run {
        /// Its manifest.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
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
    #[error("{}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What happened.
        #[source]
        source: std::io::Error,
    },
}

fn io(path: &Path, source: std::io::Error) -> TrainError {
    TrainError::Io {
        path: path.into(),
        source,
    }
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

fn scalar(t: &Tensor<1>) -> f64 {
    t.clone().into_scalar::<f32>() as f64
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

/// The unfinished or finished run in `options.out`, if there is one; another configuration's
/// run is an error.
fn existing_run(
    config: &TrainConfig,
    options: &TrainOptions,
    device: &Device,
) -> Result<Option<checkpoint::Run>, TrainError> {
    let manifest = options.out.join(checkpoint::CHECKPOINT_FILE);
    if !manifest.exists() {
        return Ok(None);
    }
    let run = checkpoint::load(&options.out, device)?;
    if &run.info.config != config {
        let message = format!(
            "{}: holds a run with another configuration ({} vs {}); choose a new folder",
            manifest.display(),
            run.info.config.stage.name(),
            config.stage.name()
        );
        return Err(sim::field::FieldError::new("out", message).into());
    }
    Ok(Some(run))
}

/// The corpus of `config`'s stage, checked against what the networks need.
fn stage_corpus(config: &TrainConfig, data_dir: &Path) -> Result<Corpus, TrainError> {
    let corpus = data::load(data_dir, &modalities(config), config.max_samples)?;
    let [rows, cols] = corpus.shape();
    if rows != cols || !rows.is_power_of_two() || rows < 16 {
        return Err(TrainError::Config(format!(
            "{}: the networks need a square power-of-two grid ≥ 16, the corpus has {cols}x{rows}",
            data_dir.display()
        )));
    }
    Ok(corpus)
}

/// A run being trained: what it writes and where.
struct RunFolder<'a> {
    config: &'a TrainConfig,
    options: &'a TrainOptions,
    corpus: &'a Corpus,
    frozen: &'a Bind,
    /// The frozen encoders' latents of every corpus frame.
    frozen_latents: &'a FrozenLatents,
    architecture: Architecture,
}

impl RunFolder<'_> {
    /// Saves `trainable` with the frozen parts as the checkpoint of `step`.
    fn save(
        &self,
        trainable: &Bind,
        step: usize,
        finished: bool,
        metrics: &BTreeMap<String, f64>,
        optimizer: Option<&[u8]>,
    ) -> Result<(), TrainError> {
        let whole = trainable.clone().or(self.frozen.clone());
        let info = CheckpointInfo {
            format: CHECKPOINT_FORMAT.to_string(),
            config: self.config.clone(),
            grid: self.corpus.grid,
            parts: whole.parts(self.architecture),
            step,
            finished,
            data: self.options.data.display().to_string(),
            from: self.options.from.as_ref().map(|p| p.display().to_string()),
            metrics: metrics.clone(),
            weights_sha256: None,
            optimizer_sha256: None,
        };
        checkpoint::save_with_optimizer(&self.options.out, &whole, &info, optimizer)?;
        Ok(())
    }

    /// What is on disk when a run stops after saving `step`.
    fn kept(&self, step: usize) -> String {
        if step == 0 {
            "none written yet".to_string()
        } else {
            format!("{} at step {step}", self.options.out.display())
        }
    }
}

/// Gives every parameter of a module, in visiting order, the id `STABLE_ID_BASE + k`.
#[derive(Default)]
struct StableIds {
    next: u64,
}

/// The first stable parameter id (far from the ids burn draws at random).
const STABLE_ID_BASE: u64 = 0xB1D5_0000_0000;

impl ModuleMapper for StableIds {
    fn map_float<const D: usize>(&mut self, mut param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        param.id = ParamId::from(STABLE_ID_BASE + self.next);
        self.next += 1;
        param
    }
}

/// Trains (or resumes) the run at `options.out`.
pub fn train(config: &TrainConfig, options: &TrainOptions) -> Result<TrainReport, TrainError> {
    config.validate()?;
    let device = options.device.clone().autodiff();
    let resume = existing_run(config, options, &device)?;
    let corpus = stage_corpus(config, &options.data)?;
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
    let (start_step, model, optimizer) = match resume {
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
        Some(run) => {
            let optimizer = checkpoint::load_optimizer(&run)?;
            (run.info.step, run.model, Some(optimizer))
        }
        None => (
            0,
            initial_model(config, from.as_ref(), corpus.shape()[0], &device)?,
            None,
        ),
    };
    let resumed = optimizer.is_some();
    let (trainable, frozen) = split(config, model);
    // The optimiser's saved state is keyed by parameter id: the same ids in every process.
    let trainable = trainable.map(&mut StableIds::default());
    // Every part the stage needs, checked before the first step.
    let nets = checked(config, &trainable, &frozen, &options.out)?;
    let frozen_latents = FrozenLatents::new(&nets, &corpus, &device);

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
    let folder = RunFolder {
        config,
        options,
        corpus: &corpus,
        frozen: &frozen,
        frozen_latents: &frozen_latents,
        architecture: config.architecture,
    };
    std::fs::create_dir_all(&options.out).map_err(|e| io(&options.out, e))?;
    let metrics_csv = MetricsCsv::open(&options.out, start_step)?;
    let trainable_params = trainable.num_params();
    let report = |steps_run, step, samples_per_s, metrics| TrainReport {
        steps_run,
        step,
        samples_per_s,
        metrics,
        resumed,
        trainable_params,
    };
    if start_step == 0 || trainable_params == 0 {
        // A checkpoint exists from the start, so even a run stopped in its first epoch
        // leaves a loadable model (and `windowing` runs, which train nothing, are done).
        let done = trainable_params == 0;
        folder.save(&trainable, start_step, done, &BTreeMap::new(), None)?;
        if done {
            return Ok(report(0, start_step, 0.0, BTreeMap::new()));
        }
    }
    let started = Instant::now();
    let (step, samples, metrics) = epochs(
        &folder,
        metrics_csv,
        trainable,
        (start_step, optimizer.flatten()),
        &train_pool,
        &val,
        &device,
    )?;
    let samples_per_s = samples as f64 / started.elapsed().as_secs_f64().max(1e-9);
    Ok(report(step - start_step, step, samples_per_s, metrics))
}

/// The epochs from `start_step` to the end of the schedule, each ending in validation, a row of
/// `metrics.csv` and a checkpoint. Returns the last step, the training samples seen, and the
/// last epoch's metrics.
fn epochs(
    folder: &RunFolder<'_>,
    mut metrics_csv: MetricsCsv,
    mut trainable: Bind,
    (start_step, optimizer): (usize, Option<Vec<u8>>),
    train_pool: &[WindowStart],
    val: &[WindowStart],
    device: &Device,
) -> Result<(usize, usize, BTreeMap<String, f64>), TrainError> {
    let (config, options) = (folder.config, folder.options);
    let stepper = Stepper::new(
        config,
        folder.frozen,
        folder.frozen_latents,
        folder.corpus,
        device,
    );
    let mut optim = AdamConfig::new().init();
    if let Some(bytes) = optimizer {
        let state = folder.options.out.join(checkpoint::OPTIMIZER_FILE);
        let record = OptimizerRecord::from_bytes(Bytes::from_bytes_vec(bytes))
            .map_err(|e| TrainError::Config(format!("{}: {e}", state.display())))?;
        optim = optim.load_record(record);
    }
    let mut metrics = BTreeMap::new();
    let started = Instant::now();
    let (mut step, mut samples, mut last_saved) = (start_step, 0usize, start_step);
    while step < config.steps {
        let epoch = step / config.steps_per_epoch;
        let epoch_end = ((epoch + 1) * config.steps_per_epoch).min(config.steps);
        let prefix = format!("{} epoch {}", config.stage.name(), epoch + 1);
        let bar = epoch_bar(options.progress, epoch_end - step, prefix);
        let mut running = RunningLoss::default();
        while step < epoch_end {
            let mut rng =
                ChaCha8Rng::seed_from_u64(sim::seed::mix(config.seed, step as u64, b"batch"));
            let starts = data::sample_starts(train_pool, config.batch, &mut rng);
            let outcome = stepper
                .step(&trainable, &starts)
                .map_err(|e| TrainError::Config(format!("{}: {e}", options.out.display())))?;
            let (terms, total) = (outcome.terms, outcome.total);
            let bad = terms
                .iter()
                .copied()
                .chain([("total", total)])
                .find(|(_, v)| !v.is_finite());
            if let Some((term, value)) = bad {
                return Err(TrainError::Diverged {
                    stage: config.stage.name(),
                    term: term.to_string(),
                    value,
                    step,
                    kept: folder.kept(last_saved),
                });
            }
            running.add(&terms, total);
            trainable = optim.step(config.learning_rate_at(step), trainable, outcome.grads);
            step += 1;
            samples += config.batch * config.window_frames();
            bar.inc(1);
            bar.set_message(running.summary());
        }
        bar.finish_and_clear();
        let val_loss = validation_loss(folder, &trainable, val, device)?;
        metrics = running.metrics();
        metrics.insert("val_loss".into(), val_loss);
        let elapsed = started.elapsed().as_secs_f64();
        metrics.insert("samples_per_s".into(), samples as f64 / elapsed.max(1e-9));
        metrics_csv.row(epoch + 1, step, &metrics)?;
        if options.progress {
            eprintln!(
                "{} epoch {}: step {step}/{}  train {:.4}  val {val_loss:.4}  {:.0} samples/s",
                config.stage.name(),
                epoch + 1,
                config.steps,
                metrics["train_loss"],
                metrics["samples_per_s"]
            );
        }
        let finished = step >= config.steps;
        // An unfinished run keeps Adam's moments, so resuming it takes the same steps.
        let state = if finished {
            None
        } else {
            let bytes = optim.to_record().into_bytes().map_err(|e| {
                TrainError::Config(format!("cannot serialise the optimiser state: {e}"))
            })?;
            Some(bytes.to_vec())
        };
        folder.save(&trainable, step, finished, &metrics, state.as_deref())?;
        last_saved = step;
    }
    Ok((step, samples, metrics))
}

/// The mean loss over the validation windows, in batches of at least two (NaN if none).
fn validation_loss(
    folder: &RunFolder<'_>,
    trainable: &Bind,
    val: &[WindowStart],
    device: &Device,
) -> Result<f64, TrainError> {
    let config = folder.config;
    let nets = checked(config, trainable, folder.frozen, &folder.options.out)?;
    let mut sum = 0.0;
    let mut batches = 0;
    for chunk in val.chunks(config.batch.max(2)) {
        if chunk.len() < 2 {
            continue;
        }
        let part = part_loss(
            config,
            &nets,
            folder.frozen_latents,
            folder.corpus,
            chunk,
            device,
        );
        let loss = combine(config, vec![part], device);
        sum += scalar(&loss.total.detach());
        batches += 1;
    }
    Ok(if batches > 0 {
        sum / batches as f64
    } else {
        f64::NAN
    })
}

/// What [`time_steps`] measures.
#[derive(Debug, Clone, Copy)]
pub struct StepTiming {
    /// Training samples (frames through the trainable network) per second of the timed steps.
    pub samples_per_s: f64,
    /// Seconds spent once per run before the first step: encoding the corpus through the
    /// frozen encoders.
    pub setup_s: f64,
}

/// Times `steps` optimiser steps of `config`'s stage on `corpus` after one warm-up step.
pub fn time_steps(
    config: &TrainConfig,
    corpus: &Corpus,
    steps: usize,
    device: &Device,
) -> Result<StepTiming, TrainError> {
    config.validate()?;
    let device = device.clone().autodiff();
    device.seed(config.seed);
    let [side, _] = corpus.shape();
    let (mut trainable, frozen) = split(config, fresh_model(config, side, &device));
    let len = config.window_frames();
    let pool = corpus.windows(None, len);
    if pool.is_empty() {
        return Err(TrainError::Config("no window fits the corpus".into()));
    }
    let lacks =
        |e: MissingPart| TrainError::Config(format!("{e}: the benchmark's fresh model lacks it"));
    let setup = Instant::now();
    let frozen_latents = FrozenLatents::new(
        &StageNets::of(config, &trainable, &frozen).map_err(lacks)?,
        corpus,
        &device,
    );
    let setup_s = setup.elapsed().as_secs_f64();
    let stepper = Stepper::new(config, &frozen, &frozen_latents, corpus, &device);
    let mut optim = AdamConfig::new().init();
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let mut started = Instant::now();
    for k in 0..=steps {
        if k == 1 {
            started = Instant::now();
        }
        let starts = data::sample_starts(&pool, config.batch, &mut rng);
        let outcome = stepper.step(&trainable, &starts).map_err(lacks)?;
        trainable = optim.step(config.learning_rate, trainable, outcome.grads);
    }
    let elapsed = started.elapsed().as_secs_f64();
    Ok(StepTiming {
        samples_per_s: (steps * config.batch * len) as f64 / elapsed.max(1e-9),
        setup_s,
    })
}
