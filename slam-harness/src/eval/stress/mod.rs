//! `bindsim stress`: every fault × severity × seed, a faulted SLAM run beside a clean one on
//! the same drive, and the robustness report (`report.rs`) with its curves (`curves.rs`).
//!
//! A unit of work is one SLAM run: the clean run of an input and seed, or one fault at one
//! severity on it. Each unit's result is a file of its own under `DIR/runs/` keyed by
//! everything that determines it, so a rerun skips what is done, `--shard K --of N` splits
//! the units between processes, and a process that finds every unit done writes the report.

mod curves;
pub mod report;

use crate::eval::run;
use crate::io::faults;
use crate::io::input::{self, Input, InputError, InputSpec, Reference, Source};
use crate::slam::{OdometryMode, SlamOptions};
use sensors::Modality;
use sensors::faults::{Fault, FaultSpec, Layer};
use sensors::record::TOPIC_PREDICTED_HEATMAP;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// A run whose APE RMSE is above this is lost: at half a metre the estimate no longer says
/// which side of a doorway the robot is on. A lost run did not crash; both count as failures.
pub const LOST_APE_M: f64 = 0.5;

/// What to stress.
#[derive(Debug, Clone)]
pub struct StressOptions {
    /// A world (shipped name, `procedural:KIND:SEED`, TOML file, `map.yaml`) driven once per
    /// seed, or a corpus folder or CARMEN log (the same scans for every seed; the seed draws
    /// the faults).
    pub input: String,
    pub source: Source,
    pub odometry: OdometryMode,
    /// A CARMEN log's reference (`--reference`).
    pub reference: Reference,
    pub faults: Vec<&'static Fault>,
    /// Each 1–5.
    pub severities: Vec<u8>,
    /// Seeds `0..seeds`.
    pub seeds: u64,
    /// Runs at once.
    pub jobs: usize,
    pub out: PathBuf,
    /// `(K, N)`: do only the units with index ≡ K (mod N).
    pub shard: Option<(usize, usize)>,
    /// The model between a world's measurements and the SLAM (`--model`): with it, every
    /// drive records all sensors, the translator turns them into LiDAR heatmaps, and the SLAM
    /// reads those.
    pub translator: Option<Arc<dyn Translator>>,
}

/// What the model measured of one translated drive.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct Translation {
    /// Mean cosine similarity to the L2L embedding of the latent decoded (the fused one, or
    /// the one source's).
    pub cosine: Option<f64>,
    /// Per source modality, the share of its samples the fusion flagged anomalous.
    pub flagged: BTreeMap<String, f64>,
    /// Per source modality, its own embedding's mean cosine similarity to the L2L one.
    #[serde(default)]
    pub source_cosine: BTreeMap<String, f64>,
    /// Per source modality, its angle to the others' fused direction in each sample,
    /// degrees: what the anomaly flag thresholds.
    #[serde(default)]
    pub deviations_deg: BTreeMap<String, Vec<f64>>,
}

/// Turns a driven corpus's measurements into the LiDAR heatmaps the SLAM reads: the
/// translators and fusion of `bindsim stress --model` (implemented where the model is; this
/// crate never depends on it).
pub trait Translator: Send + Sync {
    /// The measurement modalities it reads.
    fn sources(&self) -> Vec<Modality>;
    /// What identifies it in the results' keys: its runs and settings.
    fn key(&self) -> String;
    /// The heatmap grid it was trained on, which the drives record.
    fn grid(&self) -> Option<sensors::grid::Grid>;
    /// The fusion's anomaly threshold, degrees, if it fuses.
    fn anomaly_deg(&self) -> Option<f64>;
    /// Translates the corpus in `corpus` into a corpus in `out` holding
    /// `TOPIC_PREDICTED_HEATMAP`, with the ground truth and odometry.
    fn translate(&self, corpus: &Path, out: &Path) -> Result<Translation, String>;
}

impl std::fmt::Debug for dyn Translator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Translator({})", self.key())
    }
}

/// Why a stress run stopped.
#[derive(Debug, thiserror::Error)]
pub enum StressError {
    #[error(transparent)]
    Input(#[from] InputError),
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{0}")]
    Options(String),
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> StressError + '_ {
    move |source| StressError::Io {
        path: path.into(),
        source,
    }
}

/// One SLAM run of the sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct Unit {
    pub seed: u64,
    /// `None` for the clean run.
    pub fault: Option<&'static Fault>,
    pub severity: u8,
}

impl Unit {
    fn spec(&self) -> FaultSpec {
        match self.fault {
            Some(f) => FaultSpec::single(f, self.severity),
            None => FaultSpec::default(),
        }
    }

    fn file(&self, out: &Path) -> PathBuf {
        let name = match self.fault {
            Some(f) => format!("{}-{}.json", f.name, self.severity),
            None => "clean.json".into(),
        };
        out.join("runs")
            .join(format!("seed{}", self.seed))
            .join(name)
    }
}

/// What one unit measured (`DIR/runs/seedS/FAULT-SEVERITY.json`).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct UnitResult {
    /// Everything that determines the result; a file with another key is redone.
    pub key: String,
    pub seed: u64,
    /// The fault's name, `None` for the clean run.
    pub fault: Option<String>,
    pub severity: u8,
    pub ape_rmse_m: Option<f64>,
    pub map_iou: Option<f64>,
    /// The panic's message, if the run crashed.
    pub crashed: Option<String>,
    /// APE over [`LOST_APE_M`].
    pub lost: bool,
    pub scans_delivered: usize,
    pub seconds: f64,
    /// With `--model`: what the model measured of this run's drive.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub translation: Option<Translation>,
}

/// Whether `fault` can change a run of `options` (the report lists the others as not
/// applicable rather than run them): the odometry's faults need the SLAM to use odometry; the
/// LiDAR's, scans from the LiDAR; the radar's and the sonar's, scans from that sensor measured
/// in a world driven for the sweep (a corpus or log holds finished measurements).
pub fn applies(fault: &Fault, options: &StressOptions) -> bool {
    let world = is_world(&options.input);
    let measures = |m: Modality| match &options.translator {
        Some(t) => t.sources().contains(&m),
        None => match m {
            Modality::Radar => options.source == Source::Radar,
            Modality::Sonar => options.source == Source::Sonar,
            Modality::Lidar => false,
        },
    };
    match fault.layer {
        Layer::Odometry => options.odometry != OdometryMode::None,
        Layer::Lidar => {
            options.translator.is_none()
                && matches!(options.source, Source::Lidar | Source::LidarHeatmap)
                && (world || !fault.is_measured())
        }
        Layer::Radar => world && measures(Modality::Radar),
        Layer::Sonar => world && measures(Modality::Sonar),
        Layer::Timing | Layer::Mounting => true,
    }
}

/// Why `fault` does not apply to a run of `options` ([`applies`]).
pub fn why_not(fault: &Fault, options: &StressOptions) -> &'static str {
    match fault.layer {
        Layer::Odometry => "the SLAM runs without odometry",
        _ if fault.is_measured() && !is_world(&options.input) => {
            "it acts while the sensor measures, and a corpus or log holds finished measurements"
        }
        Layer::Lidar if options.translator.is_some() => "the scans are the model's",
        Layer::Lidar => "the scans are not the LiDAR's",
        Layer::Radar if options.translator.is_some() => "the model does not read the radar",
        Layer::Sonar if options.translator.is_some() => "the model does not read the sonar",
        Layer::Radar => "the scans are not the radar's",
        Layer::Sonar => "the scans are not the sonar's",
        Layer::Timing | Layer::Mounting => "",
    }
}

/// Whether `input` names a world to drive rather than a corpus or a log.
fn is_world(input: &str) -> bool {
    let path = Path::new(input);
    !path.is_dir() && !input::is_carmen(path)
}

/// The sweep's units: per seed the clean run, then every applicable fault at every severity.
pub fn units(options: &StressOptions) -> Vec<Unit> {
    let mut out = Vec::new();
    for seed in 0..options.seeds {
        out.push(Unit {
            seed,
            fault: None,
            severity: 0,
        });
        for &f in options.faults.iter().filter(|f| applies(f, options)) {
            for &severity in &options.severities {
                out.push(Unit {
                    seed,
                    fault: Some(f),
                    severity,
                });
            }
        }
    }
    out
}

fn key(options: &StressOptions, unit: &Unit) -> String {
    format!(
        "input={} reference={:?} source={} odometry={:?} seed={} faults={} lost_ape_m={LOST_APE_M}{}",
        options.input,
        options.reference,
        options.source.name(),
        options.odometry,
        unit.seed,
        unit.spec(),
        options
            .translator
            .as_ref()
            .map_or(String::new(), |t| format!(" model={}", t.key()))
    )
}

/// What a call did: the report when every unit is done, and the units left otherwise.
#[derive(Debug)]
pub struct Outcome {
    pub report: Option<report::Report>,
    pub done_here: usize,
    pub left: usize,
}

/// Runs (or resumes) the sweep `options` describes; `progress(done, total)` after each unit.
pub fn run(
    options: &StressOptions,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Outcome, StressError> {
    validate(options)?;
    std::fs::create_dir_all(&options.out).map_err(io_error(&options.out))?;
    let all = units(options);
    let todo: Vec<(usize, &Unit)> = all
        .iter()
        .enumerate()
        .filter(|(i, _)| options.shard.is_none_or(|(k, n)| i % n == k))
        .filter(|(_, u)| read_result(&u.file(&options.out), &key(options, u)).is_none())
        .collect();
    let inputs = Inputs::default();
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let failure: Mutex<Option<StressError>> = Mutex::new(None);
    std::thread::scope(|scope| {
        for _ in 0..options.jobs.clamp(1, todo.len().max(1)) {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&(_, unit)) = todo.get(i) else { break };
                    if failure.lock().is_ok_and(|f| f.is_some()) {
                        break;
                    }
                    match run_unit(options, unit, &inputs) {
                        Ok(()) => {
                            progress(done.fetch_add(1, Ordering::Relaxed) + 1, todo.len());
                        }
                        Err(e) => {
                            if let Ok(mut f) = failure.lock() {
                                f.get_or_insert(e);
                            }
                            break;
                        }
                    }
                }
            });
        }
    });
    if let Some(e) = failure.into_inner().ok().flatten() {
        return Err(e);
    }
    let results: Vec<Option<UnitResult>> = all
        .iter()
        .map(|u| read_result(&u.file(&options.out), &key(options, u)))
        .collect();
    let left = results.iter().filter(|r| r.is_none()).count();
    let report = if left == 0 {
        let results: Vec<UnitResult> = results.into_iter().flatten().collect();
        let report = report::Report::new(options, &results);
        report.write(&options.out)?;
        Some(report)
    } else {
        None
    };
    Ok(Outcome {
        report,
        done_here: done.into_inner(),
        left,
    })
}

fn validate(options: &StressOptions) -> Result<(), StressError> {
    let bad = |m: &str| Err(StressError::Options(m.to_string()));
    if options.faults.is_empty() {
        return bad("--faults: no fault named");
    }
    if options.severities.is_empty() || options.severities.iter().any(|s| !(1..=5).contains(s)) {
        return bad("--severities: each is 1–5 (e.g. 1..5 or 1,3,5)");
    }
    if options.seeds == 0 {
        return bad("--seeds: at least 1");
    }
    if let Some((k, n)) = options.shard
        && (n == 0 || k >= n)
    {
        return bad("--shard K --of N: needs 0 <= K < N");
    }
    Ok(())
}

/// One seed's input, loaded on first use; its own lock, so other seeds load meanwhile.
type Slot = Arc<Mutex<Option<Loaded>>>;

/// An input as the SLAM reads it, and what the model measured of it (with `--model`).
type Loaded = (Arc<Input>, Option<Translation>);

/// Clean inputs loaded so far, one per seed (a world's drive differs per seed; a log's does
/// not).
#[derive(Default)]
struct Inputs {
    loaded: Mutex<HashMap<u64, Slot>>,
}

impl Inputs {
    /// The clean input of `seed`, loaded (or simulated) on first use; other seeds' loads go
    /// on meanwhile.
    fn get(&self, options: &StressOptions, seed: u64) -> Result<Loaded, StressError> {
        let slot_seed = if is_world(&options.input) { seed } else { 0 };
        let slot = {
            let mut map = self.loaded.lock().map_err(|_| poisoned())?;
            map.entry(slot_seed).or_default().clone()
        };
        let mut slot = slot.lock().map_err(|_| poisoned())?;
        if let Some(loaded) = &*slot {
            return Ok(loaded.clone());
        }
        let work = options.out.join("inputs").join(format!("seed{slot_seed}"));
        let (input, translation) = open(options, slot_seed, FaultSpec::default(), &work)?;
        let loaded = (Arc::new(input), translation);
        *slot = Some(loaded.clone());
        Ok(loaded)
    }
}

/// Loads (or drives) the input of `options` with seed `seed`, its radar and sonar measuring
/// under `measured`, in `work`, through the translator if there is one; checks it can be
/// scored.
fn open(
    options: &StressOptions,
    seed: u64,
    measured: FaultSpec,
    work: &Path,
) -> Result<(Input, Option<Translation>), StressError> {
    let predicted = Source::Topic(TOPIC_PREDICTED_HEATMAP.into());
    let spec = InputSpec {
        input: options.input.clone(),
        source: if options.translator.is_some() {
            predicted.clone()
        } else {
            options.source.clone()
        },
        sequence: 0,
        reference: options.reference.clone(),
        seed,
        faults: measured,
        grid: options.translator.as_ref().and_then(|t| t.grid()),
    };
    let (loaded, translation) = match &options.translator {
        None => (input::open(&spec, work, 1)?, None),
        Some(t) => {
            let corpus = input::drive(&spec, work, 1)?;
            let out = work.join("predicted");
            if out.exists() {
                std::fs::remove_dir_all(&out).map_err(io_error(&out))?;
            }
            let translation = t
                .translate(&corpus, &out)
                .map_err(|e| StressError::Options(format!("{}: {e}", options.input)))?;
            (input::load_corpus(&out, 0, &predicted)?, Some(translation))
        }
    };
    if options.odometry != OdometryMode::None && loaded.odometry.is_none() {
        return Err(StressError::Options(format!(
            "{}: no odometry recorded; use --odometry none",
            options.input
        )));
    }
    if loaded.ground_truth.is_none() {
        return Err(StressError::Options(format!(
            "{}: no true poses to score against (a CARMEN log needs --reference)",
            options.input
        )));
    }
    Ok((loaded, translation))
}

fn poisoned() -> StressError {
    StressError::Options("a worker thread stopped".into())
}

fn run_unit(options: &StressOptions, unit: &Unit, inputs: &Inputs) -> Result<(), StressError> {
    let start = Instant::now();
    let spec = unit.spec();
    // A radar or sonar fault acts while the world's sensor measures: its own drive, the same
    // seed and trajectory as the clean one, its corpus removed once read.
    let measured = spec.measured();
    let (clean, translation) = if measured.is_empty() {
        inputs.get(options, unit.seed)?
    } else {
        let work = options.out.join("inputs").join(format!(
            "seed{}-{}-{}",
            unit.seed,
            unit.fault.map_or("clean", |f| f.name),
            unit.severity
        ));
        let loaded = open(options, unit.seed, measured, &work);
        std::fs::remove_dir_all(&work).ok();
        let (input, translation) = loaded?;
        (Arc::new(input), translation)
    };
    let spec = spec.filtered(|e| !e.fault.is_measured());
    let slam_options = SlamOptions {
        odometry: options.odometry,
        ..SlamOptions::default()
    };
    let label = options.input.clone();
    let source = options.source.name();
    let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        let (input, record) = if spec.is_empty() {
            ((*clean).clone(), None)
        } else {
            let (faulted, record) = faults::inject(&clean, &spec, unit.seed);
            (faulted, Some(record))
        };
        let delivered = input.scans.len();
        if delivered == 0 {
            return (None, None, delivered, record);
        }
        let r = run::run(&input, slam_options.clone(), &label, &source);
        (
            // No pose associated with the truth is no score, not a perfect one.
            r.report.ape.filter(|a| a.pairs > 0).map(|a| a.stats.rmse),
            r.report.map_iou,
            delivered,
            record,
        )
    }));
    let (ape, iou, delivered, crashed) = match outcome {
        Ok((ape, iou, delivered, _)) => (ape, iou, delivered, None),
        Err(payload) => {
            let message = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "panic".into());
            (None, None, 0, Some(message))
        }
    };
    let result = UnitResult {
        key: key(options, unit),
        seed: unit.seed,
        fault: unit.fault.map(|f| f.name.to_string()),
        severity: unit.severity,
        ape_rmse_m: ape,
        map_iou: iou,
        lost: crashed.is_none() && ape.is_none_or(|a| a > LOST_APE_M),
        crashed,
        scans_delivered: delivered,
        seconds: start.elapsed().as_secs_f64(),
        translation,
    };
    let path = unit.file(&options.out);
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(io_error(dir))?;
    }
    let text =
        serde_json::to_string_pretty(&result).map_err(|e| StressError::Options(e.to_string()))?;
    write_atomic(&path, text.as_bytes())
}

/// Writes `bytes` to `path` through a per-process temporary file, so a reader (or a shard
/// beside this one) never sees half a file.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), StressError> {
    sim::files::write_atomic(path, bytes).map_err(io_error(path))
}

/// A unit's result, if its file exists, parses and has `key`.
fn read_result(path: &Path, key: &str) -> Option<UnitResult> {
    let text = std::fs::read_to_string(path).ok()?;
    let r: UnitResult = serde_json::from_str(&text).ok()?;
    (r.key == key).then_some(r)
}
