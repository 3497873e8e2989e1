//! `bindsim regress`.

use crate::cli::RegressArgs;
use slam_harness::eval::regress::{Outcome, junit_xml, run_scenarios};
use slam_harness::eval::scenario::read_scenarios;
use std::process::ExitCode;

pub fn run(args: &RegressArgs) -> anyhow::Result<ExitCode> {
    let scenarios = read_scenarios(&args.dir)?;
    let jobs = super::per_core(args.jobs, "--jobs")?;
    let temp = std::env::temp_dir().join(format!("bindsim-regress-{}", std::process::id()));
    if let Some(path) = &args.junit {
        sim::files::check_out_file(path, &[args.dir.as_path()])
            .map_err(|e| anyhow::anyhow!("--junit {e}"))?;
        // An earlier suite's verdict stops standing before its scenarios are rerun.
        if path.is_file() {
            std::fs::remove_file(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        }
    }
    if let Some(out) = &args.out {
        // Before marks: a folder of scenario folders, each with its report.
        let names: Vec<String> = scenarios.iter().map(|s| s.name.clone()).collect();
        let earlier = |p: &std::path::Path| {
            p.join("report.json").is_file()
                && p.file_name()
                    .is_some_and(|n| names.iter().any(|s| **s == *n))
        };
        sim::files::claim_out_dir(out, "regress", &[args.dir.as_path()], &earlier)
            .map_err(|e| anyhow::anyhow!("--out {e}"))?;
    }
    let root = args.out.clone().unwrap_or_else(|| temp.clone());
    let width = scenarios
        .iter()
        .map(|s| s.name.len())
        .max()
        .unwrap_or(0)
        .max(8);
    println!(
        "{:<width$} {:<10} {:<14} {:<9} {:>10} {:>9} {:>7} {:>9}  result",
        "scenario", "world", "source", "odometry", "APE RMSE", "limit", "IoU", "scans/s"
    );
    let row = |o: &Outcome| {
        let s = &o.scenario;
        let verdict = if o.passed() {
            "ok".to_string()
        } else {
            format!("REGRESSION: {}", o.problems.join("; "))
        };
        let or_dash = |v: Option<f64>, digits: usize| {
            v.map(|v| format!("{v:.digits$}"))
                .unwrap_or_else(|| "-".into())
        };
        println!(
            "{:<width$} {:<10} {:<14} {:<9} {:>10} {:>9} {:>7} {:>9.0}  {verdict}",
            s.name,
            s.world.rsplit('/').next().unwrap_or(&s.world),
            if s.external.is_some() {
                "external".to_string()
            } else {
                s.source.name()
            },
            format!("{:?}", s.odometry).to_lowercase(),
            or_dash(o.ape_rmse_m, 4),
            format!("{:.4}", s.ape_rmse_max_m),
            or_dash(o.map_iou, 3),
            o.scans_per_s,
        );
    };
    let outcomes = run_scenarios(&scenarios, &root, jobs, &row)?;
    if let Some(path) = &args.junit {
        sim::files::write_atomic(path, junit_xml("bindsim.regress", &outcomes).as_bytes())
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    }
    if args.out.is_none() && temp.exists() {
        std::fs::remove_dir_all(&temp)?;
    }
    let failed = outcomes.iter().filter(|o| !o.passed()).count();
    println!("{} scenarios, {failed} regressions", outcomes.len());
    Ok(if failed > 0 {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}
