//! What a run reports while it trains: a progress bar per epoch with the running losses, a row
//! of `metrics.csv` per epoch, and one line per epoch on stderr.

use super::{METRICS_FILE, TrainError};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Running means of the loss terms over an epoch's steps.
#[derive(Debug, Default)]
pub(crate) struct RunningLoss {
    sums: BTreeMap<&'static str, f64>,
    count: usize,
}

impl RunningLoss {
    /// Adds one step's terms and total (`loss`).
    pub(crate) fn add(&mut self, terms: &[(&'static str, f64)], total: f64) {
        for (name, v) in terms {
            *self.sums.entry(name).or_default() += v;
        }
        *self.sums.entry("loss").or_default() += total;
        self.count += 1;
    }

    /// `name mean` pairs, for the progress bar.
    pub(crate) fn summary(&self) -> String {
        self.sums
            .iter()
            .map(|(k, v)| format!("{k} {:.4}", v / self.count as f64))
            .collect::<Vec<_>>()
            .join("  ")
    }

    /// The means as metrics: `train_loss`, `train_<term>`.
    pub(crate) fn metrics(&self) -> BTreeMap<String, f64> {
        self.sums
            .iter()
            .map(|(k, v)| {
                let key = if *k == "loss" {
                    "train_loss".to_string()
                } else {
                    format!("train_{k}")
                };
                (key, v / self.count.max(1) as f64)
            })
            .collect()
    }
}

/// The progress bar of one epoch (hidden when `show` is false).
pub(crate) fn epoch_bar(show: bool, steps: usize, prefix: String) -> indicatif::ProgressBar {
    let bar = if show {
        indicatif::ProgressBar::new(steps as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {per_sec} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_prefix(prefix);
    bar
}

/// `RUN/metrics.csv`, appended to: `epoch,step,<metric>...`, the header written once.
#[derive(Debug)]
pub(crate) struct MetricsCsv {
    path: PathBuf,
    file: File,
    header_written: bool,
}

impl MetricsCsv {
    /// Opens (or creates) the file of the run in `dir`, resuming at `step`: rows after it (an
    /// epoch whose checkpoint a stopped run never wrote, or half a row) are dropped first, so
    /// a resumed run's file is an uninterrupted run's.
    pub(crate) fn open(dir: &Path, step: usize) -> Result<Self, TrainError> {
        let path = dir.join(METRICS_FILE);
        if let Ok(text) = std::fs::read_to_string(&path) {
            let kept = rows_through(&text, step);
            if kept.len() != text.len() {
                sim::files::write_atomic(&path, kept.as_bytes())
                    .map_err(|e| super::io(&path, e))?;
            }
        }
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(|e| super::io(&path, e))?;
        let header_written = file.metadata().map(|m| m.len() > 0).unwrap_or(false);
        Ok(MetricsCsv {
            path,
            file,
            header_written,
        })
    }

    /// Appends the row of an epoch (1-based) ending at `step`.
    pub(crate) fn row(
        &mut self,
        epoch: usize,
        step: usize,
        metrics: &BTreeMap<String, f64>,
    ) -> Result<(), TrainError> {
        if !self.header_written {
            let names: Vec<&str> = metrics.keys().map(String::as_str).collect();
            writeln!(self.file, "epoch,step,{}", names.join(","))
                .map_err(|e| super::io(&self.path, e))?;
            self.header_written = true;
        }
        let values: Vec<String> = metrics.values().map(|v| format!("{v:.6}")).collect();
        writeln!(self.file, "{epoch},{step},{}", values.join(","))
            .map_err(|e| super::io(&self.path, e))
    }
}

/// The header and the whole rows of a `metrics.csv` whose step is at most `step`.
fn rows_through(text: &str, step: usize) -> String {
    let mut kept = String::new();
    for (i, line) in text.split_inclusive('\n').enumerate() {
        let whole = line.ends_with('\n');
        let row_step = line.split(',').nth(1).and_then(|s| s.parse::<usize>().ok());
        if whole && (i == 0 || row_step.is_some_and(|s| s <= step)) {
            kept.push_str(line);
        }
    }
    kept
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_resumed_metrics_file_keeps_the_header_and_the_rows_through_its_step() {
        let text = "epoch,step,loss\n1,10,0.5\n2,20,0.4\n3,30,0.3\n4,4";
        assert_eq!(
            super::rows_through(text, 20),
            "epoch,step,loss\n1,10,0.5\n2,20,0.4\n"
        );
        assert_eq!(super::rows_through(text, 0), "epoch,step,loss\n");
        assert_eq!(super::rows_through("", 5), "");
    }
}
