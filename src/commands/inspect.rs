//! `bindsim inspect`.

use crate::cli::InspectArgs;
use sensors::corpus::InspectReport;
use std::process::ExitCode;

pub fn run(args: &InspectArgs) -> anyhow::Result<ExitCode> {
    let report = sensors::corpus::inspect(&args.dir, super::threads(args.threads)?)?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&report.summary(&args.dir))?
        );
    } else {
        print_text(args, &report);
    }
    if let Some(png) = &args.png {
        write_strip(args, png)?;
    }
    Ok(if report_problems(args, &report) {
        ExitCode::from(2)
    } else {
        ExitCode::SUCCESS
    })
}

/// The report for a person.
fn print_text(args: &InspectArgs, report: &InspectReport) {
    let m = &report.manifest;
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
    let join = |items: Vec<String>| items.join(", ");
    let splits = report.splits.iter().map(|(s, n)| format!("{s} {n}"));
    println!("splits   {}", join(splits.collect()));
    let worlds = report.world_kinds.iter().map(|(k, n)| format!("{k} ×{n}"));
    println!("worlds   {}", join(worlds.collect()));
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

/// `--png`: a strip of the first `--rows` samples of the sequence `--from` names.
fn write_strip(args: &InspectArgs, png: &std::path::Path) -> anyhow::Result<()> {
    if args.rows == 0 || args.rows > 64 {
        anyhow::bail!("--rows must be in 1..=64, got {}", args.rows);
    }
    sim::files::check_out_file(png, &[&args.dir]).map_err(|e| anyhow::anyhow!("--png {e}"))?;
    let strip = sensors::corpus::strip::render_strip(&args.dir, args.from, args.rows)?;
    sim::files::write_atomic(png, &strip.png)
        .map_err(|e| anyhow::anyhow!("{}: {e}", png.display()))?;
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
    Ok(())
}

/// One `error:` line per shard that does not verify and for missing shards; whether any.
fn report_problems(args: &InspectArgs, report: &InspectReport) -> bool {
    let mut failed = false;
    for s in &report.shards {
        if let Some(p) = &s.problem {
            eprintln!("error: {}: {p}", args.dir.join(&s.file).display());
            failed = true;
        }
    }
    if let Some(first) = report.missing.first() {
        eprintln!(
            "error: {}: incomplete, {} of {} shards missing (first: {})",
            args.dir.display(),
            report.missing.len(),
            report.manifest.shard_count,
            sensors::corpus::generate::shard_file(*first)
        );
        failed = true;
    }
    failed
}
