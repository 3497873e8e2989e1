//! `bindsim train` and `bindsim predict`.

use crate::cli::{PredictArgs, TrainArgs};
use model::config::{Scale, Stage, TrainConfig, VARIANTS};
use model::device::{DeviceKind, select};
use model::train::TrainError;
use sensors::corpus::config::Modality;
use std::process::ExitCode;

/// The modality `name` names (`lidar`, `radar`, `sonar`).
pub fn modality(name: &str) -> anyhow::Result<Modality> {
    name.parse().map_err(anyhow::Error::msg)
}

/// The compute device named by `--device`.
pub fn device(name: &str) -> anyhow::Result<model::Device> {
    let kind: DeviceKind = name
        .parse()
        .map_err(|e: sim::field::UnknownName| anyhow::anyhow!("--device: {e}"))?;
    Ok(select(kind)?)
}

/// The typed configuration of `bindsim train`'s flags.
pub fn config(args: &TrainArgs) -> anyhow::Result<TrainConfig> {
    let stage = match (args.stage, args.baseline.as_deref()) {
        (Some(1), None) => Stage::Lidar,
        (Some(2), None) => Stage::Cross,
        (Some(3), None) => Stage::Temporal,
        (None, Some("unet")) => Stage::Baseline,
        (None, Some(other)) => {
            anyhow::bail!("--baseline: unknown baseline \"{other}\" (known: unet)")
        }
        (Some(n), _) => anyhow::bail!("--stage: {n} is not a stage (1, 2 or 3)"),
        (None, None) => anyhow::bail!("--stage or --baseline is required"),
    };
    let scale = match args.scale.as_str() {
        "quick" => Scale::Quick,
        "full" => Scale::Full,
        other => anyhow::bail!("--scale: unknown scale \"{other}\" (known: quick, full)"),
    };
    let m = args.modality.as_deref().map(modality).transpose()?;
    let mut config = TrainConfig::new(stage, m, scale, args.seed);
    for v in &args.variant {
        config.apply_variant(v)?;
    }
    if let Some(n) = args.steps {
        config.steps = n;
        config.steps_per_epoch = config.steps_per_epoch.min(n.max(1));
    }
    if let Some(n) = args.batch {
        config.batch = n;
    }
    config.validate()?;
    let config = config
        .with_overrides(&args.set)
        .map_err(|e| anyhow::anyhow!("--set {e}"))?;
    Ok(config)
}

pub fn run_train(args: &TrainArgs) -> anyhow::Result<ExitCode> {
    if args.variant.iter().any(|v| v == "help") {
        for (name, what) in VARIANTS {
            println!("{name:<20} {what}");
        }
        return Ok(ExitCode::SUCCESS);
    }
    let config = config(args)?;
    let mut inputs = vec![args.data.as_path()];
    inputs.extend(args.from.as_deref());
    super::claim_out(
        &args.out,
        "train",
        &inputs,
        &["checkpoint.json", "metrics.csv"],
    )?;
    let options = model::train::TrainOptions {
        data: args.data.clone(),
        out: args.out.clone(),
        from: args.from.clone(),
        device: device(&args.device)?,
        progress: true,
    };
    let report = model::train::train(&config, &options).map_err(flags_of)?;
    let metric = |k: &str| report.metrics.get(k).copied().unwrap_or(f64::NAN);
    if report.steps_run == 0 && report.resumed {
        println!(
            "{}: already finished ({} steps); train loss {:.4}, val loss {:.4}",
            args.out.display(),
            report.step,
            metric("train_loss"),
            metric("val_loss")
        );
    } else {
        println!(
            "{} {}: {} steps{} ({} trainable parameters), {:.1} samples/s; train loss {:.4}, val loss {:.4} → {}",
            config.stage.name(),
            config.modality.map(|m| m.name()).unwrap_or("lidar"),
            report.step,
            if report.resumed { " (resumed)" } else { "" },
            report.trainable_params,
            report.samples_per_s,
            metric("train_loss"),
            metric("val_loss"),
            args.out.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// A training error, worded with the flags that fix it.
fn flags_of(e: TrainError) -> anyhow::Error {
    match &e {
        TrainError::NeedsFrom { why } => anyhow::anyhow!("--from RUN is required: {why}"),
        TrainError::Architecture { run, .. } => {
            anyhow::anyhow!("{e} (pass --variant {})", run.name())
        }
        _ => e.into(),
    }
}

pub fn run_predict(args: &PredictArgs) -> anyhow::Result<ExitCode> {
    if !(args.anomaly_deg > 0.0 && args.anomaly_deg <= 180.0) {
        anyhow::bail!("--anomaly-deg: must be in (0, 180]");
    }
    let sources = args
        .sources
        .iter()
        .map(|s| modality(s).map_err(|e| anyhow::anyhow!("--sources: {e}")))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let options = model::predict::PredictOptions {
        models: args.model.clone(),
        data: args.data.clone(),
        out: args.out.clone(),
        sources,
        temporal: args.temporal,
        fusion: args.fusion,
        anomaly_deg: args.anomaly_deg,
        split: args.split.clone(),
        device: device(&args.device)?,
    };
    let report = model::predict::predict(&options)?;
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(ExitCode::SUCCESS)
}
