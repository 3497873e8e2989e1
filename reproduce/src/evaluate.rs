//! The steps of a reproduction and what each measures.

use crate::plan::{CorpusPlan, EVAL_CORPUS, Plan, Row, TrainPlan};
use crate::store::Store;
use crate::{ReproduceError, ReproduceOptions, step_error};
use serde_json::{Value, json};
use slam_harness::eval::metrics::{Image, compare, fvmd};
use slam_harness::eval::occupancy;
use slam_harness::io::input::{self, InputSpec, Reference, Source};
use slam_harness::slam::{OdometryMode, SlamOptions};
use std::collections::{BTreeMap, HashMap};
use std::hash::{Hash, Hasher};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// One step of a reproduction.
#[derive(Debug, Clone)]
pub(crate) enum Step {
    /// Generate a corpus of the plan.
    Corpus(&'static str),
    /// Train one network of the plan.
    Train(&'static str),
    /// Predict the eval split for one row of Table II.
    Predict(&'static str),
    /// Compare one row's predictions with the recorded LiDAR and run the SLAM on them.
    Evaluate(&'static str),
}

/// The SLAM configurations of Table II: no odometry, and odometry weighted against scan
/// matching.
pub(crate) const ODOMETRY: [(&str, OdometryMode); 2] = [
    ("none", OdometryMode::None),
    ("weighted", OdometryMode::Weighted),
];

/// A row name as a folder name: lower case, every run of other characters one `-`.
pub(crate) fn slug(name: &str) -> String {
    let mut out = String::new();
    for c in name.to_lowercase().chars() {
        if c.is_ascii_alphanumeric() {
            out.push(c);
        } else if !out.ends_with('-') {
            out.push('-');
        }
    }
    out.trim_end_matches('-').to_string()
}

/// Every step of `plan`, each after the steps it reads.
pub(crate) fn steps(plan: &Plan) -> Vec<Step> {
    let mut out: Vec<Step> = plan.corpora.iter().map(|c| Step::Corpus(c.name)).collect();
    out.extend(plan.trainings.iter().map(|t| Step::Train(t.name)));
    for row in &plan.rows {
        if !row.models.is_empty() {
            out.push(Step::Predict(row.name));
        }
    }
    out.extend(plan.rows.iter().map(|r| Step::Evaluate(r.name)));
    out
}

fn row<'a>(plan: &'a Plan, name: &str) -> &'a Row {
    plan.rows
        .iter()
        .find(|r| r.name == name)
        .unwrap_or_else(|| unreachable!("steps name only planned rows"))
}

fn training<'a>(plan: &'a Plan, name: &str) -> &'a TrainPlan {
    plan.trainings
        .iter()
        .find(|t| t.name == name)
        .unwrap_or_else(|| unreachable!("steps name only planned trainings"))
}

fn corpus<'a>(plan: &'a Plan, name: &str) -> &'a CorpusPlan {
    plan.corpora
        .iter()
        .find(|c| c.name == name)
        .unwrap_or_else(|| unreachable!("steps name only planned corpora"))
}

impl Step {
    /// Its marker's name.
    pub(crate) fn id(&self) -> String {
        match self {
            Step::Corpus(n) => format!("corpus-{n}"),
            Step::Train(n) => format!("train-{n}"),
            Step::Predict(r) => format!("predict-{}", slug(r)),
            Step::Evaluate(r) => format!("evaluate-{}", slug(r)),
        }
    }

    /// The steps whose outputs it reads.
    pub(crate) fn inputs(&self, plan: &Plan) -> Vec<String> {
        match self {
            Step::Corpus(_) => Vec::new(),
            Step::Train(n) => {
                let t = training(plan, n);
                let mut ids = vec![Step::Corpus(t.data).id()];
                ids.extend(t.from.map(|f| Step::Train(f).id()));
                ids
            }
            Step::Predict(r) => {
                let mut ids = vec![Step::Corpus(EVAL_CORPUS).id()];
                ids.extend(row(plan, r).models.iter().map(|m| Step::Train(m).id()));
                ids
            }
            Step::Evaluate(r) => {
                let mut ids = vec![Step::Corpus(EVAL_CORPUS).id()];
                if !row(plan, r).models.is_empty() {
                    ids.push(Step::Predict(r).id());
                }
                ids
            }
        }
    }

    /// What it is asked to do, as it enters its digest.
    pub(crate) fn settings(&self, plan: &Plan) -> Value {
        match self {
            Step::Corpus(n) => json!(corpus(plan, n)),
            Step::Train(n) => json!(training(plan, n)),
            Step::Predict(r) | Step::Evaluate(r) => json!(row(plan, r)),
        }
    }
}

/// What the finished steps measured, by step id.
#[derive(Debug, Default)]
pub(crate) struct Results {
    pub by_id: BTreeMap<String, Value>,
}

impl Results {
    pub(crate) fn record(&mut self, step: &Step, measured: Value) {
        self.by_id.insert(step.id(), measured);
    }
}

/// The FVMD clip features of reference sequences already computed in this process, by a
/// hash of the frames: every row of one sensor's rate pairs its predictions with the same
/// recorded LiDAR frames, and tracking them is half a row's evaluation.
#[derive(Debug, Default)]
pub(crate) struct ReferenceFeatures {
    by_frames: Mutex<HashMap<u64, Arc<Vec<Vec<f64>>>>>,
}

impl ReferenceFeatures {
    fn of(&self, frames: &[Image]) -> Arc<Vec<Vec<f64>>> {
        let mut hasher = std::collections::hash_map::DefaultHasher::new();
        for f in frames {
            (f.width, f.height).hash(&mut hasher);
            for p in &f.pixels {
                p.to_bits().hash(&mut hasher);
            }
        }
        let key = hasher.finish();
        let cached = self.lock().get(&key).cloned();
        cached.unwrap_or_else(|| {
            let features = Arc::new(fvmd::features(frames));
            self.lock().insert(key, features.clone());
            features
        })
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<u64, Arc<Vec<Vec<f64>>>>> {
        self.by_frames.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// Does `step`; returns what it measured.
pub(crate) fn execute(
    step: &Step,
    plan: &Plan,
    store: &Store,
    options: &ReproduceOptions,
    references: &ReferenceFeatures,
) -> Result<Value, ReproduceError> {
    let id = step.id();
    match step {
        Step::Corpus(name) => {
            let c = corpus(plan, name);
            let dir = store.corpora_dir().join(name);
            let report = sensors::corpus::generate(
                &c.config,
                &dir,
                &sensors::corpus::GenerateOptions {
                    threads: options.threads,
                    shard: None,
                },
                &|_| {},
            )
            .map_err(|e| step_error(&id, e))?;
            Ok(json!({
                "samples": report.samples_written + report.samples_skipped,
            }))
        }
        Step::Train(name) => train_step(training(plan, name), store, options, &id),
        Step::Predict(name) => {
            let r = row(plan, name);
            let out = store.predictions_dir().join(slug(name));
            // A prediction is redone whole: an interrupted one is not trusted.
            if out.exists() {
                std::fs::remove_dir_all(&out).map_err(|e| crate::io_error(&out, e))?;
            }
            let report = model::predict::predict(&model::predict::PredictOptions {
                models: r.models.iter().map(|m| store.runs_dir().join(m)).collect(),
                data: store.corpora_dir().join(EVAL_CORPUS),
                out,
                sources: r.sources.clone(),
                temporal: r.temporal,
                fusion: r.fusion,
                anomaly_deg: model::fusion::DEFAULT_ANOMALY_DEG,
                split: Some("eval".into()),
                device: options.device.clone(),
            })
            .map_err(|e| step_error(&id, e))?;
            let cosine = if r.fusion {
                report.cosine_fused
            } else {
                r.sources
                    .first()
                    .and_then(|m| report.cosine.get(m.name()).copied())
            };
            Ok(json!({ "samples": report.samples, "cosine": cosine }))
        }
        Step::Evaluate(name) => {
            evaluate_row(plan, row(plan, name), store, references).map_err(|e| step_error(&id, e))
        }
    }
}

/// Trains `t` into its run folder (resuming a run of its own configuration); returns what it
/// measured.
fn train_step(
    t: &TrainPlan,
    store: &Store,
    options: &ReproduceOptions,
    id: &str,
) -> Result<Value, ReproduceError> {
    let out = store.runs_dir().join(t.name);
    // A run of another configuration (the plan of an older bindsim, whose marker no longer
    // matches) is stale and trained again.
    if let Ok(info) = model::checkpoint::read_info(&out)
        && info.config != t.config
    {
        std::fs::remove_dir_all(&out).map_err(|e| crate::io_error(&out, e))?;
    }
    let report = model::train::train(
        &t.config,
        &model::train::TrainOptions {
            data: store.corpora_dir().join(t.data),
            out,
            from: t.from.map(|f| store.runs_dir().join(f)),
            device: options.device.clone(),
            progress: false,
        },
    )
    .map_err(|e| step_error(id, e))?;
    Ok(json!({
        "step": report.step,
        "samples_per_s": report.samples_per_s,
        "metrics": report.metrics,
    }))
}

/// Heatmap metrics and the SLAM runs of one row, per eval sequence.
fn evaluate_row(
    plan: &Plan,
    r: &Row,
    store: &Store,
    references: &ReferenceFeatures,
) -> Result<Value, String> {
    let eval = store.corpora_dir().join(EVAL_CORPUS);
    let (input_dir, source): (PathBuf, Source) = if r.models.is_empty() {
        (eval.clone(), Source::Lidar)
    } else {
        (
            store.predictions_dir().join(slug(r.name)),
            Source::Topic(sensors::record::TOPIC_PREDICTED_HEATMAP.into()),
        )
    };
    let sequences: Vec<u64> = (0..plan.eval_sequences()).collect();
    // The heatmap metrics of one sequence against the recorded LiDAR heatmaps.
    let heatmaps_of = |s: u64| -> Result<Value, String> {
        let (pred, _) =
            input::load_heatmaps(&input_dir, s, sensors::record::TOPIC_PREDICTED_HEATMAP)
                .map_err(|e| e.to_string())?;
        let (reference, _) = input::load_heatmaps(&eval, s, sensors::record::TOPIC_LIDAR_HEATMAP)
            .map_err(|e| e.to_string())?;
        let (p, q) = compare::pair_frames(&pred, &reference);
        let ref_clips = references.of(&q);
        Ok(json!(compare::compare_given(&p, &q, Some(&ref_clips))))
    };
    // Every (sequence, odometry) SLAM run, on the worker threads.
    let jobs: Vec<(u64, &str, OdometryMode)> = sequences
        .iter()
        .flat_map(|&s| ODOMETRY.iter().map(move |&(n, m)| (s, n, m)))
        .collect();
    let slam_root = store.slam_dir().join(slug(r.name));
    let run_one = |&(s, mode_name, mode): &(u64, &str, OdometryMode)| -> Result<Value, String> {
        let spec = InputSpec {
            input: input_dir.display().to_string(),
            source: source.clone(),
            sequence: s,
            reference: Reference::None,
            seed: plan.seed,
            faults: sensors::faults::FaultSpec::default(),
            grid: None,
        };
        let out = slam_root.join(format!("seq{s}-{mode_name}"));
        slam_run(&spec, &source, mode, &out).map(|mut v| {
            v["sequence"] = json!(s);
            v["odometry"] = json!(mode_name);
            v
        })
    };
    // Every job on a thread of its own: the FVMD of a sequence (its Lucas–Kanade tracking)
    // takes far longer than its SLAM runs, so fixed shares of the jobs
    // per core would leave one idle.
    let heatmap_sequences: &[u64] = if r.models.is_empty() { &[] } else { &sequences };
    let (heatmaps, slam) = std::thread::scope(|scope| {
        let heatmaps: Vec<_> = heatmap_sequences
            .iter()
            .map(|&s| scope.spawn(move || heatmaps_of(s)))
            .collect();
        let slam: Vec<_> = jobs
            .iter()
            .map(|job| scope.spawn(|| run_one(job)))
            .collect();
        let join = |h: std::thread::ScopedJoinHandle<'_, Result<Value, String>>| {
            h.join().unwrap_or_else(|e| std::panic::resume_unwind(e))
        };
        (
            heatmaps
                .into_iter()
                .map(join)
                .collect::<Result<Vec<_>, _>>(),
            slam.into_iter().map(join).collect::<Vec<_>>(),
        )
    });
    let heatmaps = heatmaps?;
    let slam: Vec<Value> = slam.into_iter().collect::<Result<_, _>>()?;
    Ok(json!({ "heatmaps": heatmaps, "slam": slam }))
}

/// One SLAM run of `spec` with odometry `mode` into `out`, and the map's occupied cells in the
/// world frame (through the APE alignment) beside it, for the IoU against the L2L map.
fn slam_run(
    spec: &InputSpec,
    source: &Source,
    mode: OdometryMode,
    out: &Path,
) -> Result<Value, String> {
    let input = input::open(spec, out, 1).map_err(|e| e.to_string())?;
    let slam_options = SlamOptions {
        odometry: mode,
        ..SlamOptions::default()
    };
    let run = slam_harness::eval::run::run(&input, slam_options, &spec.input, &source.name());
    slam_harness::eval::run::write(&run, out).map_err(|e| format!("{}: {e}", out.display()))?;
    let world_from_map = run.report.ape.as_ref().map(|a| a.alignment);
    let points: Vec<[f64; 2]> = match world_from_map {
        Some(t) => occupancy::occupied_points(&run.slam.map)
            .into_iter()
            .map(|p| {
                let w = t.transform_point(p);
                [w.x, w.y]
            })
            .collect(),
        None => Vec::new(),
    };
    let points_file = out.join("occupied-world.json");
    crate::store::write_atomic(
        &points_file,
        serde_json::to_string(&points)
            .map_err(|e| e.to_string())?
            .as_bytes(),
    )
    .map_err(|e| e.to_string())?;
    let stats = |a: &slam_harness::eval::ape::Ape| json!({"rmse": a.stats.rmse, "mean": a.stats.mean, "std": a.stats.std});
    Ok(json!({
        "scans": run.report.scans,
        "ape": run.report.ape.as_ref().map(stats),
        "ape_odometry": run.report.ape_odometry.as_ref().map(stats),
        "points": points_file.display().to_string(),
        "dir": out.display().to_string(),
        "alignment": world_from_map.map(|t| [t.x_m, t.y_m, t.theta_rad]),
    }))
}
