//! `bindsim slam`.

use crate::cli::SlamArgs;
use anyhow::Context;
use sensors::faults::FaultSpec;
use slam_harness::io::faults::FaultRecord;
use slam_harness::io::input::{self, InputSpec, Reference, Source};
use slam_harness::slam::{OdometryMode, SlamOptions};
use std::process::ExitCode;

/// What `--input`, `--source`, `--sequence`, `--reference` and `--seed` name.
pub fn input_spec(
    input: &str,
    source: Source,
    sequence: u64,
    reference: Option<&str>,
    seed: u64,
) -> InputSpec {
    InputSpec {
        input: input.to_string(),
        source,
        sequence,
        reference: match reference {
            None => Reference::None,
            Some("log") => Reference::LogPoses,
            Some(file) => Reference::Tum(file.into()),
        },
        seed,
        faults: FaultSpec::default(),
        grid: None,
    }
}

/// Opens `spec`'s input (recording a world's drive under `out`) with `--faults`: radar and
/// sonar faults act while a world's sensors measure, the rest on what is read, seeded by
/// the spec's seed; with the record of what was injected.
pub fn open_with_faults(
    mut spec: InputSpec,
    faults: Option<&FaultSpec>,
    out: &std::path::Path,
) -> anyhow::Result<(input::Input, Option<FaultRecord>)> {
    spec.faults = faults.map(FaultSpec::measured).unwrap_or_default();
    let input = input::open(&spec, out, super::threads(None)?)?;
    let read_faults = faults
        .map(|f| f.filtered(|e| !e.fault.is_measured()))
        .filter(|f| !f.is_empty());
    Ok(match &read_faults {
        Some(read) => {
            let (faulted, record) = slam_harness::io::faults::inject(&input, read, spec.seed);
            (faulted, Some(record))
        }
        None => (input, None),
    })
}

/// `--faults`: a spec or a file of specs.
pub fn parse_faults(faults: Option<&str>) -> anyhow::Result<Option<FaultSpec>> {
    faults
        .map(FaultSpec::parse)
        .transpose()
        .map_err(|e| anyhow::anyhow!("--faults {e}"))
}

pub fn run(args: &SlamArgs) -> anyhow::Result<ExitCode> {
    if let Some(path) = &args.rerun {
        if cfg!(not(feature = "rerun")) {
            anyhow::bail!(
                "--rerun: this bindsim was built without the `rerun` cargo feature; \
                 build it with `cargo build --release --features rerun`"
            );
        }
        if path.extension().is_none_or(|e| e != "rrd") {
            anyhow::bail!(
                "--rerun {}: the recording's name must end in .rrd",
                path.display()
            );
        }
    }
    let source: Source = args.source.parse().map_err(anyhow::Error::msg)?;
    let odometry: OdometryMode = args.odometry.parse().map_err(anyhow::Error::msg)?;
    let options = SlamOptions {
        odometry,
        loop_closure: !args.no_loop_closure,
        ..SlamOptions::default()
    }
    .with_overrides(&args.set)
    .map_err(|e| anyhow::anyhow!("--set {e}"))?;
    let spec = input_spec(
        &args.input,
        source.clone(),
        args.sequence,
        args.reference.as_deref(),
        args.seed,
    );
    let faults = parse_faults(args.faults.as_deref())?;
    let inputs = [
        Some(args.input.as_str()),
        args.reference.as_deref(),
        args.faults.as_deref(),
    ];
    let inputs: Vec<&std::path::Path> = inputs.iter().flatten().map(std::path::Path::new).collect();
    super::claim_out(
        &args.out,
        "slam",
        &inputs,
        &["report.json", "trajectory.tum"],
    )?;
    if let Some(path) = &args.rerun {
        sim::files::check_out_file(path, &inputs).map_err(|e| anyhow::anyhow!("--rerun {e}"))?;
    }
    let (input, record) = open_with_faults(spec, faults.as_ref(), &args.out)?;
    if options.odometry != OdometryMode::None && input.odometry.is_none() {
        anyhow::bail!("{}: no odometry recorded; use --odometry none", args.input);
    }
    let run = slam_harness::eval::run::run(&input, options, &args.input, &source.name());
    let writing = || format!("writing {}", args.out.display());
    slam_harness::eval::run::begin_write(&args.out).with_context(writing)?;
    if let Some(record) = &record {
        let text = serde_json::to_string(record)?;
        sim::files::write_atomic(&args.out.join("faults.json"), text.as_bytes())
            .with_context(writing)?;
    }
    slam_harness::eval::run::write(&run, &args.out).with_context(writing)?;
    #[cfg(feature = "rerun")]
    if let Some(path) = &args.rerun {
        crate::recording::write(path, &input, &run)?;
    }
    for n in &run.report.notes {
        eprintln!("note: {n}");
    }
    let r = &run.report;
    let ape = r
        .ape
        .as_ref()
        .map(|a| {
            format!(
                "APE RMSE {:.4} m (mean {:.4}, max {:.4}, {} poses)",
                a.stats.rmse, a.stats.mean, a.stats.max, a.pairs
            )
        })
        .unwrap_or_else(|| "no ground truth".into());
    let odo = r
        .ape_odometry
        .as_ref()
        .map(|a| format!("; raw odometry APE RMSE {:.4} m", a.stats.rmse))
        .unwrap_or_default();
    let iou = r
        .map_iou
        .map(|v| format!("; map IoU {v:.3}"))
        .unwrap_or_default();
    eprintln!(
        "{} scans ({:.0} scans/s), {} nodes, {} submaps, {} loop closures: {ape}{odo}{iou}; wrote {}",
        r.scans,
        r.scans_per_s,
        r.nodes,
        r.submaps,
        r.loop_closures,
        args.out.display()
    );
    Ok(ExitCode::SUCCESS)
}
