//! `bindsim faults list`.

use crate::cli::FaultsCommand;
use sensors::faults::{CATALOGUE, Process};
use std::process::ExitCode;

pub fn run(command: &FaultsCommand) -> anyhow::Result<ExitCode> {
    match command {
        FaultsCommand::List { json } => {
            if *json {
                let list: Vec<serde_json::Value> = CATALOGUE
                    .iter()
                    .map(|f| {
                        serde_json::json!({
                            "name": f.name,
                            "parameter": f.parameter,
                            "unit": f.unit,
                            "severities": f.severities,
                            "process": process(&f.process),
                            "source": f.source,
                        })
                    })
                    .collect();
                println!("{}", serde_json::to_string_pretty(&list)?);
                return Ok(ExitCode::SUCCESS);
            }
            println!(
                "{} faults; --faults NAME=SEVERITY[@PROCESS],... (severity 0 off, 1–5 as below)",
                CATALOGUE.len()
            );
            println!(
                "PROCESS: always | ONSET+DURATION (s) | bursts[:MEAN_S] (Gilbert–Elliott) | drift:TAU_S (Gauss–Markov)\n"
            );
            println!(
                "{:<24} {:>6}  {:<34} {:<10} parameter",
                "fault", "unit", "severities 1–5", "process"
            );
            for f in &CATALOGUE {
                let table: Vec<String> = f.severities.iter().map(|v| format!("{v}")).collect();
                println!(
                    "{:<24} {:>6}  {:<34} {:<10} {}",
                    f.name,
                    f.unit,
                    table.join(" / "),
                    process(&f.process),
                    f.parameter
                );
                println!("{:<24} {:>6}  source: {}", "", "", f.source);
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// A process as the list shows it (a share-of-frames fault's duty is its severity's share).
fn process(p: &Process) -> String {
    match p {
        Process::Bursts { mean_burst_s, .. } => format!("bursts:{mean_burst_s}"),
        other => other.to_string(),
    }
}
