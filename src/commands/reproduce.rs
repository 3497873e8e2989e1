//! `bindsim reproduce`.

use crate::cli::ReproduceArgs;
use indicatif::{ProgressBar, ProgressStyle};
use reproduce::plan::Scale;
use reproduce::{Progress, ReproduceOptions};
use std::process::ExitCode;
use std::time::Instant;

/// A bar over the steps, with the elapsed time and the estimate of what is left.
struct Bar {
    bar: ProgressBar,
    started: Instant,
}

impl Progress for Bar {
    fn step(&self, index: usize, total: usize, name: &str, cached: bool) {
        self.bar.set_length(total as u64);
        self.bar.set_position(index as u64);
        let state = if cached { "done earlier" } else { "running" };
        self.bar.set_message(format!("{name} ({state})"));
        if !cached && self.bar.is_hidden() {
            eprintln!(
                "[{:>6.0} s] step {}/{total}: {name}",
                self.started.elapsed().as_secs_f64(),
                index + 1
            );
        }
    }
}

pub fn run(args: &ReproduceArgs) -> anyhow::Result<ExitCode> {
    let scale: Scale = args.scale.parse()?;
    let tables: reproduce::plan::Tables = args.tables.parse()?;
    let device = super::train::device(&args.device)?;
    let bar = ProgressBar::new(1).with_style(
        ProgressStyle::with_template(
            "{bar:30} {pos}/{len} steps, {elapsed} elapsed, ~{eta} left: {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let progress = Bar {
        bar,
        started: Instant::now(),
    };
    let options = ReproduceOptions {
        scale,
        tables,
        out: args.out.clone(),
        seed: args.seed,
        device,
        device_name: args.device.clone(),
        threads: super::threads(None)?,
        shard: match (args.shard, args.of) {
            (Some(k), Some(n)) => Some((k, n)),
            (None, None) => None,
            _ => anyhow::bail!("--shard and --of go together"),
        },
    };
    let outcome = reproduce::run(&options, &progress)?;
    progress.bar.finish_and_clear();
    let Some(table) = outcome.table else {
        eprintln!(
            "did {} step(s); {} left to other shards or waiting on them ({}); rerun to go on, or run without --shard to finish",
            outcome.done_here,
            outcome.left.len(),
            outcome.left.join(", ")
        );
        return Ok(ExitCode::SUCCESS);
    };
    if tables.main() {
        println!("{}", table.markdown());
    }
    if tables.ablations() {
        println!("{}", table.ablations_markdown());
    }
    eprintln!(
        "wrote {} ({}) in {:.0} s",
        args.out.display(),
        reproduce::ARTEFACTS
            .iter()
            .filter(|name| args.out.join(name).exists())
            .copied()
            .collect::<Vec<_>>()
            .join(", "),
        progress.started.elapsed().as_secs_f64()
    );
    Ok(ExitCode::SUCCESS)
}
