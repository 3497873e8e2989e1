//! `bindsim generate`.

use crate::cli::GenerateArgs;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use sensors::corpus::{self, CorpusConfig, GenerateOptions, GenerateReport};
use std::process::ExitCode;
use std::time::Instant;

/// The corpus configuration the flags ask for.
pub fn config_from(
    preset: Option<&str>,
    world: Option<&str>,
    seed: u64,
    samples: Option<u64>,
    config_file: Option<&std::path::Path>,
) -> anyhow::Result<CorpusConfig> {
    let mut config = match (preset, world) {
        (Some(p), None) => CorpusConfig::preset(p, seed)?,
        (None, Some(w)) => CorpusConfig::world(w, seed),
        _ => anyhow::bail!("give exactly one of --preset and --world"),
    };
    if let Some(path) = config_file {
        config = corpus::config_file::apply_config_file(config, path)?;
    }
    Ok(match samples {
        Some(0) => anyhow::bail!("--samples must be at least 1"),
        Some(n) => config.with_max_samples(n),
        None => config,
    })
}

/// Samples the selected shards will hold, if known in advance.
pub fn planned_samples(config: &CorpusConfig, shard: Option<(u64, u64)>) -> Option<u64> {
    let mut total = 0;
    for s in 0..config.shard_count() {
        if shard.is_some_and(|(k, n)| s % n != k) {
            continue;
        }
        for q in config.shard_sequences(s) {
            total += config.sequence(q).samples?;
        }
    }
    Some(total)
}

/// A progress bar over `total` samples (a spinner when unknown).
pub fn progress_bar(total: Option<u64>, quiet: bool) -> ProgressBar {
    let bar = match total {
        Some(n) => ProgressBar::new(n),
        None => ProgressBar::new_spinner(),
    };
    if quiet {
        bar.set_draw_target(ProgressDrawTarget::hidden());
    }
    let template = if total.is_some() {
        "{elapsed_precise} [{bar:40}] {human_pos}/{human_len} samples ({per_sec}, eta {eta})"
    } else {
        "{elapsed_precise} {spinner} {human_pos} samples ({per_sec})"
    };
    if let Ok(style) = ProgressStyle::with_template(template) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar
}

/// The folder inside a corpus that `generate --format ros2` writes the bag to.
pub const ROS2_BAG_DIR: &str = "ros2";

pub fn run(args: &GenerateArgs) -> anyhow::Result<ExitCode> {
    let bag = match args.format.as_str() {
        "mcap" => false,
        "ros2" => true,
        other => anyhow::bail!("--format: unknown format \"{other}\" (known: mcap, ros2)"),
    };
    let mut config = config_from(
        args.preset.as_deref(),
        args.world.as_deref(),
        args.seed,
        args.samples,
        args.config.as_deref(),
    )?;
    if let Some(spec) = &args.faults {
        // The manifest keeps the spec itself, not the file it may have come from.
        let parsed =
            sensors::faults::FaultSpec::parse(spec).map_err(|e| anyhow::anyhow!("--faults {e}"))?;
        config.faults = parsed.to_string();
        config.validate().map_err(|e| {
            if e.field == "faults" {
                anyhow::anyhow!("--faults {spec}: {}", e.message)
            } else {
                e.into()
            }
        })?;
    }
    let shard = args.shard.zip(args.of);
    let options = GenerateOptions {
        threads: super::threads(args.threads)?,
        shard,
    };
    let bar = progress_bar(planned_samples(&config, shard), args.quiet);
    let start = Instant::now();
    let report = corpus::generate(&config, &args.out, &options, &|n| bar.inc(n))?;
    bar.finish_and_clear();
    eprintln!(
        "{}",
        summary(&report, start.elapsed().as_secs_f64(), &args.out)
    );
    if !report.complete {
        eprintln!(
            "note: this job's shards are done; the corpus is complete once every job has run \
             (rerun without --shard to verify and finalise the manifest)"
        );
        if bag {
            eprintln!("note: the ROS 2 bag is written by the run that completes the corpus");
        }
    } else if bag {
        let dir = args.out.join(ROS2_BAG_DIR);
        std::fs::create_dir_all(&dir).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
        let start = Instant::now();
        let written = sensors::corpus::ros2::export_ros2(&args.out, &dir)?;
        eprintln!(
            "wrote the ROS 2 bag: {} files, {:.1} MB in {:.1} s to {}",
            written.files,
            written.bytes as f64 / 1e6,
            start.elapsed().as_secs_f64(),
            dir.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// One line saying what a generation did.
pub fn summary(r: &GenerateReport, wall_s: f64, out: &std::path::Path) -> String {
    let secs = wall_s.max(1e-9);
    format!(
        "wrote {} samples in {} shards ({} shards with {} samples verified and kept) to {} in {:.1} s: \
         {:.0} samples/s, {:.2} M rays/s, {:.1} MB/s; corpus {} ({} samples)",
        r.samples_written,
        r.shards_written,
        r.shards_skipped,
        r.samples_skipped,
        out.display(),
        wall_s,
        r.samples_written as f64 / secs,
        r.rays_cast as f64 / secs / 1e6,
        r.bytes_written as f64 / secs / 1e6,
        if r.complete { "complete" } else { "incomplete" },
        r.corpus_samples
    )
}
