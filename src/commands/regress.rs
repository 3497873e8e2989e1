//! `bindsim regress`.

use crate::cli::RegressArgs;
use slam_harness::eval::scenario::{junit_xml, read_scenarios};
use slam_harness::slam::SlamOptions;
use std::process::ExitCode;
use std::time::Instant;

pub fn run(args: &RegressArgs) -> anyhow::Result<ExitCode> {
    let scenarios = read_scenarios(&args.dir)?;
    let temp = std::env::temp_dir().join(format!("bindsim-regress-{}", std::process::id()));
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
    let mut results = Vec::new();
    let mut failed = 0;
    for s in &scenarios {
        let start = Instant::now();
        let out = root.join(&s.name);
        if out.exists() {
            std::fs::remove_dir_all(&out)?;
        }
        let input = super::slam::load(&s.world, &s.source, 0, None, s.seed, &out)?;
        let options = SlamOptions {
            odometry: s.odometry,
            ..SlamOptions::default()
        };
        let run = slam_harness::eval::run::run(&input, options, &s.world, &s.source.name());
        slam_harness::eval::run::write(&run, &out)?;
        let r = &run.report;
        let ape = r.ape.as_ref().map(|a| a.stats.rmse);
        let mut problems = Vec::new();
        match ape {
            Some(v) if v <= s.ape_rmse_max_m => {}
            Some(v) => problems.push(format!("APE RMSE {v:.4} m > {:.4} m", s.ape_rmse_max_m)),
            None => problems.push("no ground truth to compute APE".into()),
        }
        if let Some(min) = s.map_iou_min {
            match r.map_iou {
                Some(v) if v >= min => {}
                Some(v) => problems.push(format!("map IoU {v:.3} < {min:.3}")),
                None => problems.push("no map IoU".into()),
            }
        }
        let secs = start.elapsed().as_secs_f64();
        let verdict = if problems.is_empty() {
            "ok".to_string()
        } else {
            format!("REGRESSION: {}", problems.join("; "))
        };
        println!(
            "{:<width$} {:<10} {:<14} {:<9} {:>10} {:>9} {:>7} {:>9.0}  {verdict}",
            s.name,
            s.world.rsplit('/').next().unwrap_or(&s.world),
            s.source.name(),
            format!("{:?}", s.odometry).to_lowercase(),
            ape.map(|v| format!("{v:.4}")).unwrap_or_else(|| "-".into()),
            format!("{:.4}", s.ape_rmse_max_m),
            r.map_iou
                .map(|v| format!("{v:.3}"))
                .unwrap_or_else(|| "-".into()),
            r.scans_per_s,
        );
        if !problems.is_empty() {
            failed += 1;
        }
        results.push((
            s.name.clone(),
            secs,
            (!problems.is_empty()).then(|| problems.join("; ")),
        ));
    }
    if let Some(path) = &args.junit {
        std::fs::write(path, junit_xml("bindsim.regress", &results))
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    }
    if args.out.is_none() && temp.exists() {
        std::fs::remove_dir_all(&temp)?;
    }
    println!("{} scenarios, {} regressions", scenarios.len(), failed);
    Ok(if failed > 0 {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}
