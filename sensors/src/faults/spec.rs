//! Fault specs: `NAME=SEVERITY[@PROCESS]`, comma-separated, or a TOML file of named
//! scenarios.
//!
//! `PROCESS` is `always`, `ONSET+DURATION` (seconds: `10+5`), `bursts` or `bursts:MEAN_S`
//! (Gilbert–Elliott bursts of that mean length), or `drift:TAU_S` (Gauss–Markov). A TOML file
//! holds one table per scenario:
//!
//! ```toml
//! [wet-day]
//! faults = ["lidar.smoke=2", "odometry.slip=2@bursts:0.5"]
//! ```
//!
//! and is named `FILE.toml` (when it holds one scenario) or `FILE.toml:SCENARIO`.

use super::catalogue::{self, Fault, FaultId};
use super::process::Process;
use std::collections::BTreeMap;
use std::path::Path;

/// One fault of a spec.
#[derive(Debug, Clone, PartialEq)]
pub struct SpecEntry {
    pub fault: &'static Fault,
    /// 1–5.
    pub severity: u8,
    pub process: Process,
}

/// The faults of a run, at most one entry per fault.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FaultSpec {
    entries: Vec<SpecEntry>,
}

/// A spec that does not parse, naming the part that does not and why.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{what}: {why}")]
pub struct SpecError {
    /// The item or file.
    pub what: String,
    pub why: String,
}

fn error(what: impl Into<String>, why: impl Into<String>) -> SpecError {
    SpecError {
        what: what.into(),
        why: why.into(),
    }
}

/// Faults whose parameter is the share of frames they take, in bursts by default: their
/// Gilbert–Elliott duty is that share.
const SHARE_OF_FRAMES: [FaultId; 3] = [
    FaultId::LidarStale,
    FaultId::OdometryStuck,
    FaultId::TimingFrameDrops,
];

impl SpecEntry {
    /// `fault` at `severity` with `process` (its default when `None`); a bursty process of a
    /// share-of-frames fault takes that share as its duty.
    pub fn new(fault: &'static Fault, severity: u8, process: Option<Process>) -> Self {
        let mut process = process.unwrap_or(fault.process);
        if let Process::Bursts { duty, .. } = &mut process
            && SHARE_OF_FRAMES.contains(&fault.id)
        {
            *duty = fault.parameter_at(severity) / 100.0;
        }
        SpecEntry {
            fault,
            severity,
            process,
        }
    }
}

impl FaultSpec {
    /// The entries, in catalogue order.
    pub fn entries(&self) -> &[SpecEntry] {
        &self.entries
    }

    /// Whether no fault is on.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// The entries injected inside a sensor's measurement (radar, sonar): a corpus records
    /// them as it is generated, and they cannot be added to finished frames.
    pub fn measured(&self) -> FaultSpec {
        self.filtered(|e| e.fault.is_measured())
    }

    /// The entries `keep` keeps.
    pub fn filtered(&self, keep: impl Fn(&SpecEntry) -> bool) -> FaultSpec {
        FaultSpec {
            entries: self.entries.iter().filter(|e| keep(e)).cloned().collect(),
        }
    }

    /// One fault at one severity (`bindsim stress`'s unit of work); severity 0 is no fault.
    pub fn single(fault: &'static Fault, severity: u8) -> Self {
        FaultSpec {
            entries: (severity > 0)
                .then(|| SpecEntry::new(fault, severity.min(5), None))
                .into_iter()
                .collect(),
        }
    }

    /// Parses `lidar.dropout=3,odometry.slip=2@bursts`, or names a TOML file (`FILE.toml`,
    /// `FILE.toml:SCENARIO`). Severity 0 leaves a fault out.
    pub fn parse(text: &str) -> Result<Self, SpecError> {
        let (file, scenario) = match text.rsplit_once(':') {
            Some((f, s)) if f.ends_with(".toml") => (Some(f), Some(s)),
            _ if text.ends_with(".toml") => (Some(text), None),
            _ => (None, None),
        };
        match file {
            Some(file) => Self::from_file(Path::new(file), scenario),
            None => Self::parse_items(text.split(',').map(str::trim).filter(|s| !s.is_empty())),
        }
    }

    fn parse_items<'a>(items: impl Iterator<Item = &'a str>) -> Result<Self, SpecError> {
        let mut by_id: BTreeMap<FaultId, SpecEntry> = BTreeMap::new();
        for item in items {
            let Some((name, rest)) = item.split_once('=') else {
                return Err(error(item, "expected NAME=SEVERITY[@PROCESS]"));
            };
            let name = name.trim();
            let fault = catalogue::by_name(name).ok_or_else(|| {
                error(
                    item,
                    format!("unknown fault \"{name}\" (`bindsim faults list` lists them)"),
                )
            })?;
            let (severity, process) = match rest.split_once('@') {
                Some((s, p)) => (s.trim(), Some(p.trim())),
                None => (rest.trim(), None),
            };
            let severity: u8 = severity
                .parse()
                .ok()
                .filter(|s| *s <= 5)
                .ok_or_else(|| error(item, "the severity is a whole number 0–5"))?;
            let process = process
                .map(|p| parse_process(p).map_err(|why| error(item, why)))
                .transpose()?;
            if by_id.contains_key(&fault.id) {
                return Err(error(item, format!("{name} is given twice")));
            }
            if severity > 0 {
                by_id.insert(fault.id, SpecEntry::new(fault, severity, process));
            }
        }
        Ok(FaultSpec {
            entries: by_id.into_values().collect(),
        })
    }

    fn from_file(path: &Path, scenario: Option<&str>) -> Result<Self, SpecError> {
        let shown = path.display().to_string();
        let text = sim::files::read_text(path).map_err(|e| error(&shown, e.to_string()))?;
        let table: toml::Table = text
            .parse()
            .map_err(|e: toml::de::Error| error(&shown, e.message().to_string()))?;
        let names: Vec<&String> = table.keys().collect();
        let listed = || {
            names
                .iter()
                .map(|n| n.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        };
        let name = match scenario {
            Some(s) => s.to_string(),
            None if names.len() == 1 => names[0].clone(),
            None => {
                return Err(error(
                    &shown,
                    format!(
                        "holds {} scenarios ({}); name one as FILE.toml:SCENARIO",
                        names.len(),
                        listed()
                    ),
                ));
            }
        };
        let at = format!("{shown}: [{name}]");
        let body = table.get(&name).and_then(|v| v.as_table()).ok_or_else(|| {
            error(
                &shown,
                format!("no scenario [{name}] (it has: {})", listed()),
            )
        })?;
        if let Some(key) = body.keys().find(|k| k.as_str() != "faults") {
            return Err(error(&at, format!("unknown key \"{key}\" (only `faults`)")));
        }
        let items = body
            .get("faults")
            .and_then(|v| v.as_array())
            .ok_or_else(|| error(&at, "needs faults = [\"NAME=SEVERITY\", ...]"))?;
        let items: Vec<&str> = items
            .iter()
            .map(|v| {
                v.as_str()
                    .ok_or_else(|| error(&at, "each fault is a string \"NAME=SEVERITY\""))
            })
            .collect::<Result<_, _>>()?;
        Self::parse_items(items.into_iter()).map_err(|e| error(format!("{at}: {}", e.what), e.why))
    }
}

fn parse_process(text: &str) -> Result<Process, String> {
    let number = |s: &str| -> Result<f64, String> {
        s.trim()
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| format!("\"{s}\" is not a number of seconds"))
    };
    let process = match text {
        "always" => Process::Always,
        "bursts" => Process::Bursts {
            mean_burst_s: 1.0,
            duty: 0.1,
        },
        _ => {
            if let Some(mean) = text.strip_prefix("bursts:") {
                Process::Bursts {
                    mean_burst_s: number(mean)?,
                    duty: 0.1,
                }
            } else if let Some(tau) = text.strip_prefix("drift:") {
                Process::Drift {
                    tau_s: number(tau)?,
                }
            } else if let Some((onset, duration)) = text.split_once('+') {
                Process::Schedule {
                    onset_s: number(onset)?,
                    duration_s: number(duration)?,
                }
            } else {
                return Err(format!(
                    "unknown process \"{text}\" (always, ONSET+DURATION, bursts[:MEAN_S], drift:TAU_S)"
                ));
            }
        }
    };
    process.check().map_err(str::to_string)?;
    Ok(process)
}

impl std::fmt::Display for FaultSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let items: Vec<String> = self
            .entries
            .iter()
            .map(|e| {
                if e.process == SpecEntry::new(e.fault, e.severity, None).process {
                    format!("{}={}", e.fault.name, e.severity)
                } else {
                    format!("{}={}@{}", e.fault.name, e.severity, e.process)
                }
            })
            .collect();
        write!(f, "{}", items.join(","))
    }
}
