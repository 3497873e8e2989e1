//! One `run` per subcommand.

mod ape;
mod bench;
mod export;
mod faults;
mod fuzz;
mod generate;
mod inspect;
mod map_iou;
mod metrics;
mod regress;
mod reproduce;
mod slam;
mod stress;
mod train;
mod worlds;

use crate::cli::{BenchCommand, Cli, Command};
use std::process::ExitCode;

/// Runs the parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Generate(args) => generate::run(&args),
        Command::Inspect(args) => inspect::run(&args),
        Command::Worlds { command } => worlds::run(&command),
        Command::Slam(args) => slam::run(&args),
        Command::Faults { command } => faults::run(&command),
        Command::Stress(args) => stress::run(&args),
        Command::Metrics(args) => metrics::run(&args),
        Command::Export(args) => export::run(&args),
        Command::Ape(args) => ape::run(&args),
        Command::MapIou(args) => map_iou::run(&args),
        Command::Regress(args) => regress::run(&args),
        Command::Train(args) => train::run_train(&args),
        Command::Predict(args) => train::run_predict(&args),
        Command::Reproduce(args) => reproduce::run(&args),
        Command::Fuzz(args) => fuzz::run(&args),
        Command::Bench { command } => match command {
            BenchCommand::Train {
                steps,
                device,
                against,
                rounds,
            } => bench::train(steps, &device, against.as_deref(), rounds),
            BenchCommand::Sensors {
                world,
                frames,
                walls,
            } => bench::sensors(&world, frames, walls),
            BenchCommand::Slam {
                input,
                odometry,
                faults,
                seed,
                passes,
                set,
                reference,
            } => bench::slam(
                &input,
                &odometry,
                faults.as_deref(),
                seed,
                passes,
                &set,
                reference.as_deref(),
            ),
            BenchCommand::Generate {
                preset,
                threads,
                samples,
                out,
                seed,
            } => bench::generate(&preset, threads, samples, out.as_deref(), seed),
            BenchCommand::Export { data, threads } => bench::export(&data, threads),
        },
    }
}

/// Claims `--out` for `command` ([`sim::files::claim_out_dir`]): `inputs` are what the
/// command reads, `earlier` the names ([`sim::files::named`]) that mark this command's
/// outputs from before folders were marked.
pub fn claim_out(
    out: &std::path::Path,
    command: &str,
    inputs: &[&std::path::Path],
    earlier: &[&str],
) -> anyhow::Result<()> {
    sim::files::claim_out_dir(out, command, inputs, &sim::files::named(earlier))
        .map_err(|e| anyhow::anyhow!("--out {e}"))
}

/// The thread count to use: `--threads`, or every core.
pub fn threads(flag: Option<usize>) -> anyhow::Result<usize> {
    per_core(flag, "--threads")
}

/// The count a flag such as `--jobs` gives, or one per core.
pub fn per_core(flag: Option<usize>, name: &str) -> anyhow::Result<usize> {
    match flag {
        Some(0) => anyhow::bail!("{name} must be at least 1"),
        Some(n) => Ok(n),
        None => Ok(std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)),
    }
}
