//! `bindsim bench generate`: corpus generation throughput and peak memory.

use super::generate::{config_from, planned_samples, progress_bar, summary};
use anyhow::Context;
use model::config::Stage;
use sensors::Modality;
use sensors::corpus::{self, GenerateOptions};
use std::collections::BTreeMap;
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

/// What `bindsim bench generate` reports.
#[derive(serde::Serialize)]
struct GenerateBench {
    bench: &'static str,
    preset: String,
    threads: usize,
    samples: u64,
    wall_s: f64,
    samples_per_s: f64,
    rays_per_s: f64,
    rays_cast: u64,
    bytes_written: u64,
    mb_per_s: f64,
    peak_rss_mib: Option<f64>,
    frames: BTreeMap<&'static str, u64>,
    frames_per_s_per_core: BTreeMap<&'static str, f64>,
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
    // `report.frames` is in the order of `Modality::ALL`.
    let frames = || Modality::ALL.iter().map(|m| m.name()).zip(report.frames);
    let json = GenerateBench {
        bench: "generate",
        preset: preset.to_string(),
        threads,
        samples: report.samples_written,
        wall_s: (wall_s * 1000.0).round() / 1000.0,
        samples_per_s: (report.samples_written as f64 / wall_s).round(),
        rays_per_s: (report.rays_cast as f64 / wall_s).round(),
        rays_cast: report.rays_cast,
        bytes_written: report.bytes_written,
        mb_per_s: (report.bytes_written as f64 / wall_s / 1e4).round() / 100.0,
        peak_rss_mib: peak_rss_bytes().map(|b| (b as f64 / 1048576.0 * 10.0).round() / 10.0),
        frames: frames().collect(),
        frames_per_s_per_core: frames()
            .map(|(m, n)| (m, (n as f64 / wall_s / threads as f64).round()))
            .collect(),
    };
    println!("{}", serde_json::to_string_pretty(&json)?);
    Ok(ExitCode::SUCCESS)
}

/// Frames of each sensor along the world's route, each model timed alone on this thread.
pub fn sensors(world: &str, frames: usize) -> anyhow::Result<ExitCode> {
    if frames == 0 {
        anyhow::bail!("--frames must be at least 1");
    }
    let report = sensors::bench::sensors(world, frames)?;
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(ExitCode::SUCCESS)
}

/// Scans per second of the SLAM on the raw LiDAR of one recorded drive, on this thread.
pub fn slam(world: &str) -> anyhow::Result<ExitCode> {
    use slam_harness::io::input::Source;
    let temp = std::env::temp_dir().join(format!("bindsim-bench-slam-{}", std::process::id()));
    let spec = super::slam::input_spec(world, Source::Lidar, 0, None, 0);
    let input = slam_harness::io::input::open(&spec, &temp, super::threads(None)?);
    let _ = std::fs::remove_dir_all(&temp);
    let beams = sensors::lidar::Lidar::new(Default::default()).beams();
    let report = slam_harness::eval::bench::slam(&input?, world, beams);
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(ExitCode::SUCCESS)
}

/// What `bindsim bench train` times: name, stage, modality, variants.
#[allow(clippy::type_complexity)]
const TRAIN_CASES: &[(&str, Stage, Option<Modality>, &[&str])] = &[
    ("stage 1 L2L spatial", Stage::Lidar, None, &[]),
    ("stage 1 L2L vit", Stage::Lidar, None, &["vit"]),
    (
        "stage 2 R2L spatial",
        Stage::Cross,
        Some(Modality::Radar),
        &[],
    ),
    (
        "stage 2 S2L spatial",
        Stage::Cross,
        Some(Modality::Sonar),
        &[],
    ),
    (
        "stage 2 R2L vit",
        Stage::Cross,
        Some(Modality::Radar),
        &["vit"],
    ),
    (
        "stage 3 R2L-T temporal fusion",
        Stage::Temporal,
        Some(Modality::Radar),
        &[],
    ),
    (
        "stage 3 R2L early fusion",
        Stage::Temporal,
        Some(Modality::Radar),
        &["early-fusion"],
    ),
    (
        "baseline U-Net R2L",
        Stage::Baseline,
        Some(Modality::Radar),
        &[],
    ),
];

/// `bindsim bench train`: training samples/s per stage and network on a small generated
/// quick-paired corpus (64 × 64).
pub fn train(steps: usize, device_name: &str) -> anyhow::Result<ExitCode> {
    use model::config::{Scale, TrainConfig};
    if steps == 0 {
        anyhow::bail!("--steps must be at least 1");
    }
    let device = super::train::device(device_name)?;
    let dir = std::env::temp_dir().join(format!("bindsim-bench-train-{}", std::process::id()));
    let config = corpus::CorpusConfig::preset("quick-paired", 0)?.with_max_samples(500);
    let options = GenerateOptions {
        threads: super::threads(None)?,
        shard: None,
    };
    let generated = corpus::generate(&config, &dir, &options, &|_| {});
    let data = generated.map_err(anyhow::Error::from).and_then(|_| {
        model::data::load(
            &dir,
            &[Modality::Lidar, Modality::Radar, Modality::Sonar],
            None,
        )
        .map_err(anyhow::Error::from)
    });
    std::fs::remove_dir_all(&dir).with_context(|| format!("removing {}", dir.display()))?;
    let data = data?;
    println!(
        "training throughput, {steps} steps each after one warm-up, {} samples of {}x{}, device {device_name}",
        data.samples(),
        data.grid.azimuth_bins,
        data.grid.range_bins
    );
    println!(
        "{:<34} {:>6} {:>10} {:>12}",
        "stage / network", "batch", "frames", "samples/s"
    );
    for &(name, stage, m, variants) in TRAIN_CASES {
        let mut c = TrainConfig::new(stage, m, Scale::Quick, 0);
        for v in variants {
            c.apply_variant(v)?;
        }
        let rate = model::train::time_steps(&c, &data, steps, &device)?;
        println!(
            "{name:<34} {:>6} {:>10} {rate:>12.1}",
            c.batch,
            c.window_frames()
        );
    }
    Ok(ExitCode::SUCCESS)
}
