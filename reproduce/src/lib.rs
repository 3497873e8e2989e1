//! `bindsim reproduce`: the paper's main experiment end to end, cached and resumable.
//!
//! [`plan::Plan`] lists what a scale runs; [`run`] does it step by step: generate the corpora,
//! train the seven networks (L2L, R2L, S2L, R2L-T, S2L-T and the two U-Net baselines),
//! predict the `eval` split (shipped worlds, never trained on) for every row of Table II,
//! compare each prediction with the recorded LiDAR heatmaps (cosine, FVMD, peak distance,
//! PSNR), run the SLAM on it with `--odometry none` and `weighted`, and write the table
//! ([`table`]). Every finished step leaves a marker (`steps/ID.json`) holding a digest of
//! what it was asked to do (its settings and its inputs' digests) and what it measured; a
//! rerun skips a step whose marker matches and redoes one that was interrupted (a training
//! resumes from its last checkpoint, a corpus keeps its verified shards).

pub mod paper;
pub mod plan;
pub mod table;

mod evaluate;
mod figure;
mod store;

use plan::{EVAL_CORPUS, Plan, Scale, Tables};
use serde::Serialize;
use sim::field::FieldError;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;
use store::Store;

/// What to reproduce, and where.
#[derive(Debug, Clone)]
pub struct ReproduceOptions {
    pub scale: Scale,
    /// Which tables.
    pub tables: Tables,
    /// The run folder.
    pub out: PathBuf,
    /// Root seed of corpora and trainings.
    pub seed: u64,
    /// Training and inference device.
    pub device: burn::tensor::Device,
    /// The device's name, for `reproduce.json`.
    pub device_name: String,
    /// Worker threads for corpus generation and the SLAM runs.
    pub threads: usize,
    /// `Some((k, n))`: only the steps whose index is k modulo n, of those whose inputs are
    /// done (machines sharing one run folder; a run without it finishes and writes the
    /// tables).
    pub shard: Option<(usize, usize)>,
}

/// What a run did: the tables when every step is done, else the steps left.
#[derive(Debug)]
pub struct Outcome {
    pub table: Option<table::Table>,
    /// Steps not done: another shard's, or waiting on one.
    pub left: Vec<String>,
    /// Steps this invocation did.
    pub done_here: usize,
}

/// Why a reproduction stopped.
#[derive(Debug, thiserror::Error)]
pub enum ReproduceError {
    /// An option does not fit, or `--out` holds something else.
    #[error(transparent)]
    Field(#[from] FieldError),
    /// A step failed.
    #[error("step {step}: {message}")]
    Step { step: String, message: String },
    /// Reading or writing the run folder failed.
    #[error("{}: {message}", path.display())]
    Io { path: PathBuf, message: String },
}

pub(crate) fn io_error(path: &Path, e: impl std::fmt::Display) -> ReproduceError {
    ReproduceError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

pub(crate) fn step_error(step: &str, e: impl std::fmt::Display) -> ReproduceError {
    ReproduceError::Step {
        step: step.to_string(),
        message: e.to_string(),
    }
}

/// Progress of a run: a step began (its index, the number of steps, its name, whether it
/// was found done).
pub trait Progress {
    fn step(&self, index: usize, total: usize, name: &str, cached: bool);
}

/// What `reproduce.json` records.
#[derive(Debug, Serialize)]
struct Record<'a> {
    format: &'static str,
    scale: Scale,
    seed: u64,
    device: &'a str,
    commit: Option<String>,
    plan: &'a Plan,
    /// Seconds each step took in this invocation (0 for steps found done).
    step_seconds: &'a BTreeMap<String, f64>,
    total_seconds: f64,
    artefacts: BTreeMap<&'static str, String>,
}

/// The format of `reproduce.json`.
pub const RECORD_FORMAT: &str = "bindsim-reproduce/1";

/// The files a finished run writes at its top level.
pub const ARTEFACTS: [&str; 8] = [
    "table2.md",
    "table2.csv",
    "table2.json",
    "correlations.json",
    "ablations.md",
    "ablations.json",
    "figure.png",
    "reproduce.json",
];

/// Runs (or resumes) the reproduction `options` describe.
pub fn run(options: &ReproduceOptions, progress: &dyn Progress) -> Result<Outcome, ReproduceError> {
    if let Some((k, n)) = options.shard
        && (n == 0 || k >= n)
    {
        let message = format!("shard {k} of {n}: needs 0 <= K < N");
        return Err(FieldError::new("shard", message).into());
    }
    let plan = Plan::new(options.scale, options.seed, options.tables);
    let store = Store::open(&options.out, &plan)?;
    let started = Instant::now();
    let mut seconds = BTreeMap::new();
    let steps = evaluate::steps(&plan);
    let total = steps.len();
    let mut results = evaluate::Results::default();
    let references = evaluate::ReferenceFeatures::default();
    let (mut left, mut done_here) = (Vec::new(), 0);
    for (k, step) in steps.iter().enumerate() {
        let id = step.id();
        let digest = store.digest(&plan, step)?;
        if let Some(done) = store.done(&id, &digest)? {
            progress.step(k, total, &id, true);
            results.record(step, done);
            seconds.insert(id, 0.0);
            continue;
        }
        let mine = options.shard.is_none_or(|(shard, n)| k % n == shard);
        if !mine || !store.inputs_done(&plan, step)? {
            left.push(id);
            continue;
        }
        progress.step(k, total, &id, false);
        done_here += 1;
        let t = Instant::now();
        let measured = evaluate::execute(step, &plan, &store, options, &references)?;
        store.mark(&id, &digest, &measured)?;
        // What the marker holds, read back: a rerun builds the table from markers, and JSON
        // text does not give every f64 back to the last bit, so both runs use the text's.
        let kept = store.done(&id, &digest)?.unwrap_or(measured);
        results.record(step, kept);
        seconds.insert(id, t.elapsed().as_secs_f64());
    }
    if !left.is_empty() {
        return Ok(Outcome {
            table: None,
            left,
            done_here,
        });
    }
    let table = table::Table::new(&plan, &results);
    table.write(&options.out)?;
    figure::write(&plan, &results, &options.out)?;
    let mut artefacts = BTreeMap::new();
    for (name, path) in [
        ("corpora", store.corpora_dir()),
        ("runs", store.runs_dir()),
        ("predictions", store.predictions_dir()),
        ("slam", store.slam_dir()),
        ("steps", store.steps_dir()),
    ] {
        artefacts.insert(name, path.display().to_string());
    }
    for name in ARTEFACTS {
        let path = options.out.join(name);
        if path.exists() || name == "reproduce.json" {
            artefacts.insert(name, path.display().to_string());
        }
    }
    let record = Record {
        format: RECORD_FORMAT,
        scale: options.scale,
        seed: options.seed,
        device: &options.device_name,
        commit: option_env!("BINDSIM_COMMIT").map(str::to_string),
        plan: &plan,
        step_seconds: &seconds,
        total_seconds: started.elapsed().as_secs_f64(),
        artefacts,
    };
    store.write_json(&options.out.join("reproduce.json"), &record)?;
    Ok(Outcome {
        table: Some(table),
        left,
        done_here,
    })
}

/// The eval corpus of a run folder.
pub fn eval_corpus(out: &Path) -> PathBuf {
    out.join("corpora").join(EVAL_CORPUS)
}
