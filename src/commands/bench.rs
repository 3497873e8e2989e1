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

/// Peak resident set size of this process, MiB to a tenth (Linux `VmHWM`), if known.
fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some((kb as f64 / 1024.0 * 10.0).round() / 10.0)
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
        peak_rss_mib: peak_rss_mib(),
        frames: frames().collect(),
        frames_per_s_per_core: frames()
            .map(|(m, n)| (m, (n as f64 / wall_s / threads as f64).round()))
            .collect(),
    };
    println!("{}", serde_json::to_string_pretty(&json)?);
    Ok(ExitCode::SUCCESS)
}

/// Exports `data` to safetensors in a temporary folder (removed after) and reports the rate.
pub fn export(data: &Path, threads: Option<usize>) -> anyhow::Result<ExitCode> {
    let threads = super::threads(threads)?;
    if !data.join("manifest.json").is_file() {
        anyhow::bail!("{}: not a corpus (no manifest.json)", data.display());
    }
    let dir = std::env::temp_dir().join(format!("bindsim-bench-export-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("{}", dir.display()))?;
    let start = Instant::now();
    let result = {
        use sensors::corpus::export::{Format, export};
        export(data, &dir, Format::Safetensors, threads)
    };
    let wall_s = start.elapsed().as_secs_f64().max(1e-9);
    std::fs::remove_dir_all(&dir).with_context(|| format!("removing {}", dir.display()))?;
    let report = result?;
    let json = serde_json::json!({
        "bench": "export",
        "format": "safetensors",
        "corpus": data.display().to_string(),
        "threads": threads,
        "files": report.files,
        "frames": report.frames,
        "bytes_written": report.bytes,
        "wall_s": (wall_s * 1000.0).round() / 1000.0,
        "mb_per_s": (report.bytes as f64 / wall_s / 1e4).round() / 100.0,
        "frames_per_s": (report.frames as f64 / wall_s).round(),
        "peak_rss_mib": peak_rss_mib(),
    });
    println!("{}", serde_json::to_string_pretty(&json)?);
    Ok(ExitCode::SUCCESS)
}

/// Frames of each sensor along the world's route, each model timed alone on this thread;
/// with `walls`, in a world of that many scattered walls and in one of 100, and the ratio.
pub fn sensors(world: &str, frames: usize, walls: Option<usize>) -> anyhow::Result<ExitCode> {
    if frames == 0 {
        anyhow::bail!("--frames must be at least 1");
    }
    let json = match walls {
        Some(0) => anyhow::bail!("--walls must be at least 1"),
        Some(n) => serde_json::to_string_pretty(&sensors::bench::scaling(n, frames))?,
        None => serde_json::to_string_pretty(&sensors::bench::sensors(world, frames)?)?,
    };
    println!("{json}");
    Ok(ExitCode::SUCCESS)
}

/// Scans per second of the SLAM on `input` (a world's recorded drive, its raw LiDAR, or a
/// log) driven `passes` times, with `odometry`, `--faults` and `--set`, and this process's
/// peak memory.
pub fn slam(
    input: &str,
    odometry: &str,
    faults: Option<&str>,
    seed: u64,
    passes: usize,
    set: &[String],
    reference: Option<&str>,
) -> anyhow::Result<ExitCode> {
    use slam_harness::io::input::Source;
    use slam_harness::slam::{OdometryMode, SlamOptions};
    if passes == 0 {
        anyhow::bail!("--passes must be at least 1");
    }
    let odometry: OdometryMode = odometry.parse().map_err(anyhow::Error::msg)?;
    let temp = std::env::temp_dir().join(format!("bindsim-bench-slam-{}", std::process::id()));
    let spec = super::slam::input_spec(input, Source::Lidar, 0, reference, seed);
    let faults = super::slam::parse_faults(faults)?;
    let opened = super::slam::open_with_faults(spec, faults.as_ref(), &temp);
    let _ = std::fs::remove_dir_all(&temp);
    let (opened, _) = opened?;
    if odometry != OdometryMode::None && opened.odometry.is_none() {
        anyhow::bail!("{input}: no odometry recorded; use --odometry none");
    }
    let options = SlamOptions {
        odometry,
        ..SlamOptions::default()
    }
    .with_overrides(set)
    .map_err(|e| anyhow::anyhow!("--set {e}"))?;
    let report = slam_harness::eval::bench::slam(&opened, &options, input, passes);
    #[derive(serde::Serialize)]
    struct WithMemory {
        #[serde(flatten)]
        report: slam_harness::eval::bench::SlamBench,
        peak_rss_mib: Option<f64>,
    }
    let report = WithMemory {
        report,
        peak_rss_mib: peak_rss_mib(),
    };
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
/// quick-paired corpus (64 × 64); with `against`, another binary's `bench train` in each round
/// before this one's, and the ratio of the medians.
pub fn train(
    steps: usize,
    device_name: &str,
    against: Option<&Path>,
    rounds: usize,
) -> anyhow::Result<ExitCode> {
    use model::config::{Scale, TrainConfig};
    if steps == 0 || rounds == 0 {
        anyhow::bail!("--steps and --rounds must be at least 1");
    }
    let device = super::train::device(device_name)?;
    let data = bench_corpus()?;
    println!(
        "training throughput, {steps} steps each after one warm-up, {} samples of {}x{}, device {device_name}, median of {rounds} round(s)",
        data.samples(),
        data.grid.azimuth_bins,
        data.grid.range_bins
    );
    let mut ours: Vec<Vec<f64>> = vec![Vec::new(); TRAIN_CASES.len()];
    let mut theirs: Vec<Vec<f64>> = vec![Vec::new(); TRAIN_CASES.len()];
    let mut setup_s = vec![0.0; TRAIN_CASES.len()];
    let mut configs = Vec::new();
    for &(_, stage, m, variants) in TRAIN_CASES {
        let mut c = TrainConfig::new(stage, m, Scale::Quick, 0);
        for v in variants {
            c.apply_variant(v)?;
        }
        configs.push(c);
    }
    for round in 0..rounds {
        if let Some(binary) = against {
            let rates = other_binary_rates(binary, steps, device_name)?;
            for (k, &(name, ..)) in TRAIN_CASES.iter().enumerate() {
                match rates.iter().find(|(n, _)| n == name) {
                    Some(&(_, rate)) => theirs[k].push(rate),
                    None => anyhow::bail!(
                        "{}: its `bench train` has no line for {name:?}",
                        binary.display()
                    ),
                }
            }
        }
        for (k, c) in configs.iter().enumerate() {
            let timing = model::train::time_steps(c, &data, steps, &device)?;
            ours[k].push(timing.samples_per_s);
            setup_s[k] = timing.setup_s;
        }
        eprintln!("round {} of {rounds} done", round + 1);
    }
    print!(
        "{:<34} {:>6} {:>7} {:>8} {:>10}",
        "stage / network", "batch", "frames", "setup s", "samples/s"
    );
    if against.is_some() {
        print!(" {:>10} {:>7}", "against", "ratio");
    }
    println!();
    for (k, &(name, ..)) in TRAIN_CASES.iter().enumerate() {
        let rate = median(&mut ours[k]);
        print!(
            "{name:<34} {:>6} {:>7} {:>8.2} {rate:>10.1}",
            configs[k].batch,
            configs[k].window_frames(),
            setup_s[k]
        );
        if against.is_some() {
            let old = median(&mut theirs[k]);
            print!(" {old:>10.1} {:>6.2}x", rate / old);
        }
        println!();
    }
    Ok(ExitCode::SUCCESS)
}

/// The 500-sample quick-paired corpus every network is timed on, generated and read back.
fn bench_corpus() -> anyhow::Result<model::data::Corpus> {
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
    data
}

/// The median of `values` (not empty).
fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    let n = values.len();
    if n % 2 == 1 {
        values[n / 2]
    } else {
        (values[n / 2 - 1] + values[n / 2]) / 2.0
    }
}

/// Runs `binary bench train` and reads its table: (network, samples/s) per line, the rate
/// being a line's last column.
fn other_binary_rates(
    binary: &Path,
    steps: usize,
    device_name: &str,
) -> anyhow::Result<Vec<(String, f64)>> {
    let output = std::process::Command::new(binary)
        .args(["bench", "train", "--steps", &steps.to_string()])
        .args(["--device", device_name])
        .output()
        .with_context(|| format!("running {}", binary.display()))?;
    if !output.status.success() {
        let stderr = String::from_utf8_lossy(&output.stderr);
        anyhow::bail!(
            "{}: `bench train` failed: {}",
            binary.display(),
            stderr.lines().last().unwrap_or("no message")
        );
    }
    let stdout = String::from_utf8_lossy(&output.stdout);
    Ok(stdout
        .lines()
        .filter_map(|line| {
            let fields: Vec<&str> = line.split_whitespace().collect();
            let (&last, rest) = fields.split_last()?;
            let rate = last.parse::<f64>().ok()?;
            // The name is what precedes the trailing numeric columns.
            let numeric = rest
                .iter()
                .rev()
                .take_while(|f| f.parse::<f64>().is_ok())
                .count();
            Some((rest[..rest.len() - numeric].join(" "), rate))
        })
        .collect())
}
