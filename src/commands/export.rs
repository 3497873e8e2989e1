//! `bindsim export`.

use crate::cli::ExportArgs;
use std::process::ExitCode;
use std::time::Instant;

pub fn run(args: &ExportArgs) -> anyhow::Result<ExitCode> {
    let tensors: Option<sensors::corpus::export::Format> = match args.to.as_str() {
        "ros2" => None,
        other => Some(other.parse().map_err(|_| {
            anyhow::anyhow!("--to: unknown format \"{other}\" (known: safetensors, npz, ros2)")
        })?),
    };
    let threads = super::threads(args.threads)?;
    if !args.corpus.join("manifest.json").is_file() {
        anyhow::bail!("{}: not a corpus (no manifest.json)", args.corpus.display());
    }
    super::claim_out(
        &args.out,
        "export",
        &[args.corpus.as_path()],
        &["index.json", "metadata.yaml", "shard-*"],
    )?;
    let start = Instant::now();
    let report = match tensors {
        Some(format) => sensors::corpus::export::export(&args.corpus, &args.out, format, threads)?,
        None => sensors::corpus::ros2::export_ros2(&args.corpus, &args.out)?,
    };
    let secs = start.elapsed().as_secs_f64().max(1e-9);
    eprintln!(
        "exported {} frames into {} files, {:.1} MB in {secs:.2} s ({:.0} MB/s) to {}",
        report.frames,
        report.files,
        report.bytes as f64 / 1e6,
        report.bytes as f64 / 1e6 / secs,
        args.out.display()
    );
    Ok(ExitCode::SUCCESS)
}
