//! `bindsim bench generate`: corpus generation throughput and peak memory.

use super::generate::{config_from, planned_samples, progress_bar, summary};
use anyhow::Context;
use sensors::corpus::{self, GenerateOptions};
use std::path::Path;
use std::process::ExitCode;
use std::time::Instant;

/// Peak resident set size of this process, bytes (Linux `VmHWM`), if known.
fn peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

pub fn generate(
    preset: &str,
    threads: Option<usize>,
    samples: Option<u64>,
    out: Option<&Path>,
    seed: u64,
) -> anyhow::Result<ExitCode> {
    let config = config_from(Some(preset), None, seed, samples, None)?;
    let threads = super::threads(threads)?;
    let temp;
    let dir = match out {
        Some(d) => d.to_path_buf(),
        None => {
            temp = std::env::temp_dir().join(format!("bindsim-bench-{}", std::process::id()));
            temp.clone()
        }
    };
    if dir.join("manifest.json").exists() {
        anyhow::bail!(
            "{}: already holds a corpus; a benchmark needs an empty folder",
            dir.display()
        );
    }
    let bar = progress_bar(planned_samples(&config, None), false);
    let start = Instant::now();
    let result = corpus::generate(
        &config,
        &dir,
        &GenerateOptions {
            threads,
            shard: None,
        },
        &|n| bar.inc(n),
    );
    let wall_s = start.elapsed().as_secs_f64();
    bar.finish_and_clear();
    if out.is_none() {
        std::fs::remove_dir_all(&dir).with_context(|| format!("removing {}", dir.display()))?;
    }
    let report = result?;
    eprintln!("{}", summary(&report, wall_s, &dir));
    let rss = peak_rss_bytes();
    let json = serde_json::json!({
        "bench": "generate",
        "preset": preset,
        "threads": threads,
        "samples": report.samples_written,
        "wall_s": (wall_s * 1000.0).round() / 1000.0,
        "samples_per_s": (report.samples_written as f64 / wall_s).round(),
        "rays_per_s": (report.rays_cast as f64 / wall_s).round(),
        "rays_cast": report.rays_cast,
        "bytes_written": report.bytes_written,
        "mb_per_s": (report.bytes_written as f64 / wall_s / 1e4).round() / 100.0,
        "peak_rss_mib": rss.map(|b| (b as f64 / 1048576.0 * 10.0).round() / 10.0),
    });
    println!("{}", serde_json::to_string_pretty(&json)?);
    Ok(ExitCode::SUCCESS)
}
