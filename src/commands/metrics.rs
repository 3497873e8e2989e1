//! `bindsim metrics`.

use crate::cli::MetricsArgs;
use serde::Serialize;
use slam_harness::eval::metrics::compare::{self, HeatmapMetrics, MAX_SKEW_NS};
use slam_harness::io::input::load_heatmaps;
use std::process::ExitCode;

/// What `bindsim metrics` prints: the inputs, and the metrics.
#[derive(Serialize)]
struct Report {
    pred: String,
    pred_topic: String,
    #[serde(rename = "ref")]
    reference: String,
    ref_topic: String,
    sequence: u64,
    #[serde(flatten)]
    metrics: HeatmapMetrics,
}

pub fn run(args: &MetricsArgs) -> anyhow::Result<ExitCode> {
    let pred_topic = match &args.pred_topic {
        Some(t) => t.clone(),
        None => {
            let manifest: sensors::record::manifest::Manifest =
                sensors::record::manifest::read_json(&args.pred.join("manifest.json"))?;
            if manifest
                .topics
                .iter()
                .any(|t| t.topic == sensors::record::TOPIC_PREDICTED_HEATMAP)
            {
                sensors::record::TOPIC_PREDICTED_HEATMAP.to_string()
            } else {
                sensors::record::TOPIC_LIDAR_HEATMAP.to_string()
            }
        }
    };
    let (pred, pred_grid) = load_heatmaps(&args.pred, args.sequence, &pred_topic)?;
    let (reference, ref_grid) = load_heatmaps(&args.reference, args.sequence, &args.ref_topic)?;
    if pred_grid != ref_grid {
        anyhow::bail!(
            "{} and {} are on different grids ({}x{} vs {}x{})",
            args.pred.display(),
            args.reference.display(),
            pred_grid.azimuth_bins,
            pred_grid.range_bins,
            ref_grid.azimuth_bins,
            ref_grid.range_bins
        );
    }
    let (p, r) = compare::pair_frames(&pred, &reference);
    let Some(metrics) = compare::compare(&p, &r) else {
        anyhow::bail!(
            "no predicted frame has a reference frame within {} ms",
            MAX_SKEW_NS / 1_000_000
        );
    };
    let report = Report {
        pred: args.pred.display().to_string(),
        pred_topic,
        reference: args.reference.display().to_string(),
        ref_topic: args.ref_topic.clone(),
        sequence: args.sequence,
        metrics,
    };
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(ExitCode::SUCCESS)
}
