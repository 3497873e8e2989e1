//! `bindsim stress`.

use crate::cli::StressArgs;
use sensors::Modality;
use sensors::faults::{CATALOGUE, Fault, catalogue};
use slam_harness::eval::stress::{self, StressOptions, Translation, Translator, report::Report};
use slam_harness::io::input::{Reference, Source};
use slam_harness::slam::OdometryMode;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Instant;

/// `all`, or named faults.
fn faults(list: &str) -> anyhow::Result<Vec<&'static Fault>> {
    if list.trim() == "all" {
        return Ok(CATALOGUE.iter().collect());
    }
    let mut named: Vec<&'static Fault> = list
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|name| {
            // `radar.*` (or `radar`): every fault of a layer.
            let layer = name.strip_suffix(".*").unwrap_or(name);
            let of_layer: Vec<&'static Fault> = CATALOGUE
                .iter()
                .filter(|f| f.layer.name() == layer)
                .collect();
            if !of_layer.is_empty() {
                return Ok(of_layer);
            }
            catalogue::by_name(name).map(|f| vec![f]).ok_or_else(|| {
                anyhow::anyhow!(
                    "--faults: unknown fault \"{name}\" (`bindsim faults list` lists them; LAYER.* names a layer's)"
                )
            })
        })
        .collect::<anyhow::Result<Vec<Vec<_>>>>()?
        .into_iter()
        .flatten()
        .collect();
    // Catalogue order, each once.
    named.sort_by_key(|f| f.id);
    named.dedup_by_key(|f| f.id);
    Ok(named)
}

/// The model `--model` names, reading the `--source` sensor (radar and sonar with
/// `--fusion`).
struct ModelTranslator {
    models: Vec<PathBuf>,
    sources: Vec<Modality>,
    temporal: bool,
    fusion: bool,
    anomaly_deg: f64,
    device: model::Device,
    grid: sensors::grid::Grid,
}

impl Translator for ModelTranslator {
    fn sources(&self) -> Vec<Modality> {
        self.sources.clone()
    }

    fn key(&self) -> String {
        let runs: Vec<String> = self
            .models
            .iter()
            .map(|m| m.display().to_string())
            .collect();
        let sources: Vec<&str> = self.sources.iter().map(|m| m.name()).collect();
        format!(
            "{} sources={} temporal={} fusion={} anomaly_deg={}",
            runs.join(","),
            sources.join(","),
            self.temporal,
            self.fusion,
            self.anomaly_deg
        )
    }

    fn grid(&self) -> Option<sensors::grid::Grid> {
        Some(self.grid)
    }

    fn anomaly_deg(&self) -> Option<f64> {
        self.fusion.then_some(self.anomaly_deg)
    }

    fn translate(&self, corpus: &Path, out: &Path) -> Result<Translation, String> {
        let report = model::predict::predict(&model::predict::PredictOptions {
            models: self.models.clone(),
            data: corpus.to_path_buf(),
            out: out.to_path_buf(),
            sources: self.sources.clone(),
            temporal: self.temporal,
            fusion: self.fusion,
            anomaly_deg: self.anomaly_deg,
            split: None,
            device: self.device.clone(),
        })
        .map_err(|e| e.to_string())?;
        let samples = report.samples.max(1) as f64;
        Ok(Translation {
            cosine: if self.fusion {
                report.cosine_fused
            } else {
                report.cosine.get(self.sources[0].name()).copied()
            },
            flagged: if self.fusion {
                self.sources
                    .iter()
                    .map(|m| {
                        let n = report.flagged.get(m.name()).copied().unwrap_or(0);
                        (m.name().to_string(), n as f64 / samples)
                    })
                    .collect()
            } else {
                BTreeMap::new()
            },
            source_cosine: report.cosine.clone(),
            // A hundredth of a degree is finer than any threshold, and keeps runs/ small.
            deviations_deg: report
                .deviations_deg
                .iter()
                .map(|(k, v)| {
                    (
                        k.clone(),
                        v.iter().map(|d| (d * 100.0).round() / 100.0).collect(),
                    )
                })
                .collect(),
        })
    }
}

/// The translator of `--model`, if given.
fn translator(args: &StressArgs) -> anyhow::Result<Option<Arc<dyn Translator>>> {
    if args.model.is_empty() {
        return Ok(None);
    }
    if !(args.anomaly_deg > 0.0 && args.anomaly_deg <= 180.0) {
        anyhow::bail!("--anomaly-deg: must be in (0, 180]");
    }
    let sources = if args.fusion {
        vec![Modality::Radar, Modality::Sonar]
    } else {
        match super::train::modality(&args.source) {
            Ok(m) if m != Modality::Lidar => vec![m],
            _ => anyhow::bail!(
                "--source {}: with --model the source is the sensor the model translates (radar or sonar; --fusion for both)",
                args.source
            ),
        }
    };
    if args.scenarios.is_some() {
        anyhow::bail!("--model: sweeps one world (--input), not --scenarios");
    }
    let mut grid = None;
    for run in &args.model {
        let info = model::checkpoint::read_info(run)
            .map_err(|e| anyhow::anyhow!("--model {}: {e}", run.display()))?;
        grid.get_or_insert(info.grid);
    }
    let grid = grid.unwrap_or_default();
    Ok(Some(Arc::new(ModelTranslator {
        models: args.model.clone(),
        sources,
        temporal: args.temporal,
        fusion: args.fusion,
        anomaly_deg: args.anomaly_deg,
        device: super::train::device(&args.device)?,
        grid,
    })))
}

/// `1..5`, `2..4` or `1,3,5`.
fn severities(text: &str) -> anyhow::Result<Vec<u8>> {
    let bad = || anyhow::anyhow!("--severities {text}: expected A..B or a list, each 1–5");
    let parse = |s: &str| -> anyhow::Result<u8> {
        s.trim()
            .parse::<u8>()
            .ok()
            .filter(|v| (1..=5).contains(v))
            .ok_or_else(bad)
    };
    let out: Vec<u8> = match text.split_once("..") {
        Some((a, b)) => {
            let (a, b) = (parse(a)?, parse(b)?);
            if a > b {
                return Err(bad());
            }
            (a..=b).collect()
        }
        None => text.split(',').map(parse).collect::<anyhow::Result<_>>()?,
    };
    let mut out = out;
    out.sort_unstable();
    out.dedup();
    Ok(out)
}

pub fn run(args: &StressArgs) -> anyhow::Result<ExitCode> {
    let baseline: Option<Report> = match &args.baseline {
        None => None,
        Some(path) => {
            let text = sim::files::read_text(path)
                .map_err(|e| anyhow::anyhow!("--baseline {}: {e}", path.display()))?;
            let report: Report = serde_json::from_str(&text).map_err(|e| {
                anyhow::anyhow!(
                    "--baseline {}: not a stress report.json ({e})",
                    path.display()
                )
            })?;
            Some(report)
        }
    };
    let base = StressOptions {
        input: args.input.clone().unwrap_or_default(),
        source: args.source.parse::<Source>().map_err(anyhow::Error::msg)?,
        odometry: args
            .odometry
            .parse::<OdometryMode>()
            .map_err(anyhow::Error::msg)?,
        reference: match args.reference.as_deref() {
            None => Reference::None,
            Some("log") => Reference::LogPoses,
            Some(file) => Reference::Tum(file.into()),
        },
        faults: faults(&args.faults)?,
        severities: severities(&args.severities)?,
        seeds: args.seeds,
        jobs: super::per_core(args.jobs, "--jobs")?,
        out: args.out.clone(),
        shard: args.shard.zip(args.of),
        translator: translator(args)?,
    };
    let mut inputs: Vec<&Path> = [&args.baseline, &args.scenarios]
        .into_iter()
        .flatten()
        .map(PathBuf::as_path)
        .collect();
    inputs.extend(args.input.as_deref().map(Path::new));
    super::claim_out(
        &args.out,
        "stress",
        &inputs,
        &["report.json", "runs", "inputs"],
    )?;
    let Some(dir) = &args.scenarios else {
        sweep(&base, baseline.as_ref())?;
        return Ok(ExitCode::SUCCESS);
    };
    let scenarios = slam_harness::eval::scenario::read_scenarios(dir)?;
    let mut index = String::from(
        "# Stress over scenarios\n\n| scenario | world | source | odometry | clean APE (m) | mean success | mRR | lost | crashed |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    let mut complete = true;
    for s in &scenarios {
        let options = StressOptions {
            input: s.world.clone(),
            source: s.source.clone(),
            odometry: s.odometry,
            out: args.out.join(&s.name),
            ..base.clone()
        };
        eprintln!("scenario {}:", s.name);
        match sweep(&options, baseline.as_ref())? {
            Some(r) => index.push_str(&format!(
                "| {} | {} | {} | {} | {} | {:.0} % | {} | {} | {} |\n",
                s.name,
                s.world,
                r.source,
                r.odometry,
                r.clean.ape_mean_m.map_or("–".into(), |a| format!("{a:.3}")),
                100.0 * r.mean_success_rate,
                r.mean_resilience_rate
                    .map_or("–".into(), |a| format!("{a:.3}")),
                r.lost,
                r.crashed
            )),
            None => complete = false,
        }
    }
    if complete {
        let path = args.out.join("index.md");
        sim::files::write_atomic(&path, index.as_bytes())
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        println!("{index}");
    }
    Ok(ExitCode::SUCCESS)
}

/// One input's sweep: runs what is left, prints and returns the report when all is done.
fn sweep(options: &StressOptions, baseline: Option<&Report>) -> anyhow::Result<Option<Report>> {
    let total = stress::units(options).len();
    let bar = indicatif::ProgressBar::new(total as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} runs, {elapsed} (ETA {eta})")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let started = Instant::now();
    let outcome = stress::run(options, &|done, todo| {
        bar.set_length(todo as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    let Some(mut report) = outcome.report else {
        eprintln!(
            "did {} run(s); {} left to other shards; rerun without --shard to finish",
            outcome.done_here, outcome.left
        );
        return Ok(None);
    };
    if let Some(base) = baseline {
        report = report.against(base);
        report.write(&options.out)?;
    }
    println!("{}", report.markdown());
    eprintln!(
        "{} runs ({} here) in {:.0} s wall: {} crashed, {} lost; wrote {} (report.json, report.md, report.html, curves.png)",
        report.runs,
        outcome.done_here,
        started.elapsed().as_secs_f64(),
        report.crashed,
        report.lost,
        options.out.display()
    );
    Ok(Some(report))
}
