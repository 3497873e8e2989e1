//! `bindsim ape`.

use crate::cli::ApeArgs;
use slam_harness::eval::ape::{Alignment, ape_aligned};
use slam_harness::io::trajectory::Trajectory;
use std::process::ExitCode;

pub fn run(args: &ApeArgs) -> anyhow::Result<ExitCode> {
    let alignment: Alignment = args
        .align
        .parse()
        .map_err(|e| anyhow::anyhow!("--align: {e}"))?;
    if !(args.t_max_diff.is_finite() && args.t_max_diff >= 0.0 && args.t_max_diff <= 3600.0) {
        anyhow::bail!(
            "--t-max-diff: must be in [0, 3600] s, got {}",
            args.t_max_diff
        );
    }
    let reference = Trajectory::read_tum(&args.reference)?;
    let estimate = Trajectory::read_tum(&args.estimate)?;
    let max_dt_ns = (args.t_max_diff * 1e9).round() as i64;
    let ape = ape_aligned(&estimate, &reference, max_dt_ns, alignment);
    if ape.pairs == 0 {
        anyhow::bail!(
            "{} and {}: no poses within {} s of each other (--t-max-diff)",
            args.estimate.display(),
            args.reference.display(),
            args.t_max_diff
        );
    }
    let mut report = serde_json::json!({
        "reference": args.reference.display().to_string(),
        "estimate": args.estimate.display().to_string(),
        "align": args.align,
        "t_max_diff_s": args.t_max_diff,
    });
    if let (Some(out), serde_json::Value::Object(fields)) =
        (report.as_object_mut(), serde_json::to_value(&ape)?)
    {
        out.extend(fields);
    }
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(ExitCode::SUCCESS)
}
