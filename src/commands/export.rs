//! `bindsim export`.

use crate::cli::ExportArgs;
use std::process::ExitCode;
use std::time::Instant;

pub fn run(args: &ExportArgs) -> anyhow::Result<ExitCode> {
    let format: sensors::corpus::export::Format =
        args.to.parse().map_err(|e| anyhow::anyhow!("--to: {e}"))?;
    let threads = super::threads(args.threads)?;
    if !args.corpus.join("manifest.json").is_file() {
        anyhow::bail!("{}: not a corpus (no manifest.json)", args.corpus.display());
    }
    super::claim_out(
        &args.out,
        "export",
        &[args.corpus.as_path()],
        &["index.json", "shard-*"],
    )?;
    let start = Instant::now();
    let report = sensors::corpus::export::export(&args.corpus, &args.out, format, threads)?;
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
