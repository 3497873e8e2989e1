//! `bindsim stress`.

use crate::cli::StressArgs;
use sensors::faults::{CATALOGUE, Fault, catalogue};
use slam_harness::eval::stress::{self, StressOptions, report::Report};
use slam_harness::io::input::{Reference, Source};
use slam_harness::slam::OdometryMode;
use std::process::ExitCode;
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
            catalogue::by_name(name).ok_or_else(|| {
                anyhow::anyhow!(
                    "--faults: unknown fault \"{name}\" (`bindsim faults list` lists them)"
                )
            })
        })
        .collect::<anyhow::Result<_>>()?;
    // Catalogue order, each once.
    named.sort_by_key(|f| f.id);
    named.dedup_by_key(|f| f.id);
    Ok(named)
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
            let text = std::fs::read_to_string(path)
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
    };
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
        std::fs::write(&path, &index).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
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
