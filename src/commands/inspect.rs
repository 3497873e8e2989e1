//! `bindsim inspect`.

use crate::cli::InspectArgs;
use std::process::ExitCode;

pub fn run(args: &InspectArgs) -> anyhow::Result<ExitCode> {
    let report = sensors::corpus::inspect(&args.dir, super::threads(args.threads)?)?;
    let m = &report.manifest;
    if args.json {
        let shards: Vec<serde_json::Value> = report
            .shards
            .iter()
            .map(|s| {
                serde_json::json!({"index": s.index, "file": s.file, "samples": s.samples,
                                   "bytes": s.bytes, "ok": s.problem.is_none(), "problem": s.problem})
            })
            .collect();
        let topics: serde_json::Map<String, serde_json::Value> = report
            .topics
            .iter()
            .map(|(t, (schema, n))| {
                (
                    t.clone(),
                    serde_json::json!({"schema": schema, "messages": n}),
                )
            })
            .collect();
        let out = serde_json::json!({
            "dir": args.dir.display().to_string(), "preset": m.preset, "seed": m.seed,
            "tool": m.tool, "grid": m.grid, "complete": m.complete, "ok": report.ok(),
            "samples": m.samples, "bytes": report.bytes, "shard_count": m.shard_count,
            "missing_shards": report.missing, "topics": topics, "world_kinds": report.world_kinds,
            "split_samples": report.splits, "shards": shards,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!("corpus   {}", args.dir.display());
        println!(
            "made by  {} {} · preset {} · seed {}",
            m.tool.name, m.tool.version, m.preset, m.seed
        );
        println!(
            "grid     {} azimuth x {} range bins, ±{}°, 0–{} m",
            m.grid.azimuth_bins,
            m.grid.range_bins,
            m.grid.fov_deg / 2.0,
            m.grid.range_max_m
        );
        println!(
            "holds    {} samples in {}/{} shards, {:.1} MB",
            m.samples,
            m.shards.len(),
            m.shard_count,
            report.bytes as f64 / 1e6
        );
        let splits: Vec<String> = report
            .splits
            .iter()
            .map(|(s, n)| format!("{s} {n}"))
            .collect();
        println!("splits   {}", splits.join(", "));
        let worlds: Vec<String> = report
            .world_kinds
            .iter()
            .map(|(k, n)| format!("{k} ×{n}"))
            .collect();
        println!("worlds   {}", worlds.join(", "));
        println!("topics");
        for (topic, (schema, n)) in &report.topics {
            println!("  {topic:<22} {schema:<24} {n:>9} messages");
        }
        let bad = report.shards.iter().filter(|s| s.problem.is_some()).count();
        println!(
            "verify   {} of {} shards verify against the manifest",
            report.shards.len() - bad,
            report.shards.len()
        );
    }
    if let Some(png) = &args.png {
        if args.rows == 0 || args.rows > 64 {
            anyhow::bail!("--rows must be in 1..=64, got {}", args.rows);
        }
        let strip = sensors::corpus::strip::render_strip(&args.dir, args.from, args.rows)?;
        std::fs::write(png, &strip.png).map_err(|e| anyhow::anyhow!("{}: {e}", png.display()))?;
        eprintln!(
            "wrote {}: {} samples of sequence {} ({}), columns {}{}",
            png.display(),
            strip.rows,
            strip.sequence.index,
            strip.sequence.world,
            strip.columns.join(" | "),
            if strip.overlay {
                "; red: ground-truth geometry"
            } else {
                "; no overlay (the world could not be loaded)"
            }
        );
    }
    let mut failed = false;
    for s in &report.shards {
        if let Some(p) = &s.problem {
            eprintln!("error: {}: {p}", args.dir.join(&s.file).display());
            failed = true;
        }
    }
    if !report.missing.is_empty() {
        eprintln!(
            "error: {}: incomplete, {} of {} shards missing (first: {})",
            args.dir.display(),
            report.missing.len(),
            m.shard_count,
            sensors::corpus::generate::shard_file(report.missing[0])
        );
        failed = true;
    }
    Ok(if failed {
        ExitCode::from(2)
    } else {
        ExitCode::SUCCESS
    })
}
