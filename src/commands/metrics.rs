//! `bindsim metrics`.

use crate::cli::MetricsArgs;
use slam_harness::eval::metrics::{Image, frames, fvmd};
use slam_harness::io::input::load_heatmaps;
use std::process::ExitCode;

/// Frames further apart than this are not paired, nanoseconds.
const MAX_SKEW_NS: u64 = 20_000_000;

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
                "/lidar/heatmap".to_string()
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
    // Pair each prediction with the reference frame nearest in time.
    let mut pairs: Vec<(Image, Image)> = Vec::new();
    let mut k = 0;
    for (t, h) in &pred {
        while k + 1 < reference.len()
            && reference[k + 1].0.abs_diff(*t) <= reference[k].0.abs_diff(*t)
        {
            k += 1;
        }
        if let Some((tr, r)) = reference.get(k)
            && tr.abs_diff(*t) <= MAX_SKEW_NS
        {
            pairs.push((Image::from(h), Image::from(r)));
        }
    }
    if pairs.is_empty() {
        anyhow::bail!("no predicted frame has a reference frame within 20 ms");
    }
    let (p, r): (Vec<Image>, Vec<Image>) = pairs.into_iter().unzip();
    let psnrs: Vec<f64> = p.iter().zip(&r).map(|(a, b)| frames::psnr(a, b)).collect();
    let finite: Vec<f64> = psnrs.iter().copied().filter(|v| v.is_finite()).collect();
    let (pred_shifts, ref_shifts) = (frames::peak_shifts(&p), frames::peak_shifts(&r));
    let (pred_clips, ref_clips) = rayon::join(|| fvmd::features(&p), || fvmd::features(&r));
    let json = serde_json::json!({
        "pred": args.pred.display().to_string(),
        "pred_topic": pred_topic,
        "ref": args.reference.display().to_string(),
        "ref_topic": args.ref_topic,
        "sequence": args.sequence,
        "frames": p.len(),
        "psnr_db": if finite.is_empty() { serde_json::Value::Null } else { (finite.iter().sum::<f64>() / finite.len() as f64).into() },
        "identical_frames": psnrs.len() - finite.len(),
        "peak_distance_px": frames::shift_distance(&pred_shifts, &ref_shifts),
        "pred_moving_pairs": frames::moving_fraction(&pred_shifts),
        "ref_moving_pairs": frames::moving_fraction(&ref_shifts),
        "fvmd": fvmd::fvmd_of_features(&pred_clips, &ref_clips),
        "fvmd_clips": ref_clips.len(),
    });
    println!("{}", serde_json::to_string_pretty(&json)?);
    Ok(ExitCode::SUCCESS)
}
