//! The robustness report: per fault and severity, the APE over seeds with a 95 % interval,
//! the success rate (neither crashed nor lost), map IoU; per fault its breakdown severity,
//! resilience rate and, against a baseline report, its corruption errors.
//!
//! Definitions (ImageNet-C: Hendrycks & Dietterich, ICLR 2019; Robo3D: Kong et al., ICCV 2023):
//! - corruption error CE_f = Σ_s APE_{f,s} / Σ_s APE^base_{f,s}; relative CE_f =
//!   Σ_s (APE_{f,s} − APE_clean) / Σ_s (APE^base_{f,s} − APE^base_clean); mCE and relative mCE
//!   their means over the faults both reports hold;
//! - resilience rate RR_f = mean_s IoU_{f,s} / IoU_clean, on the map IoU (a score bounded by 1),
//!   mRR its mean over the faults;
//! - breakdown severity: the lowest severity whose success rate is under one half.

use super::{
    LOST_APE_M, StressError, StressOptions, Translation, UnitResult, curves, write_atomic,
};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// The runs of one fault at one severity (or the clean runs), over the seeds.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Cell {
    pub severity: u8,
    pub runs: usize,
    /// Mean APE RMSE of the runs that produced a trajectory, metres.
    pub ape_mean_m: Option<f64>,
    /// Half-width of its 95 % Student-t interval (two runs at least).
    pub ape_ci95_m: Option<f64>,
    /// Share of the runs that neither crashed nor got lost.
    pub success_rate: f64,
    pub lost: usize,
    pub crashed: usize,
    pub map_iou_mean: Option<f64>,
    /// With `--model`: the mean cosine similarity to the L2L embedding over the runs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cosine_mean: Option<f64>,
    /// With `--model` and fusion: per source, the mean share of samples flagged anomalous.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub flagged: BTreeMap<String, f64>,
    /// With `--model`: per source, its own embedding's mean cosine to L2L.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub source_cosine: BTreeMap<String, f64>,
    /// With `--model` and fusion: per source, its mean angle to the others, degrees.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub deviation_deg: BTreeMap<String, f64>,
    /// With fusion, per source: the area under the ROC curve of its angle as a detector of
    /// this cell's faulted frames against the clean runs' frames (0.5: no better than chance).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub auroc: BTreeMap<String, f64>,
    /// With fusion, per source: the share of frames over the calibrated threshold
    /// ([`Anomaly::calibrated_deg`]).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub detected_calibrated: BTreeMap<String, f64>,
}

/// The faults asked for that cannot change the runs, those with the same reason together
/// (`radar.ghosts, radar.noise_figure: the scans are not the radar's`), in catalogue order.
fn not_applicable(options: &StressOptions) -> Vec<String> {
    let mut groups: Vec<(&str, Vec<&str>)> = Vec::new();
    for f in options
        .faults
        .iter()
        .filter(|f| !super::applies(f, options))
    {
        let why = super::why_not(f, options);
        match groups.iter_mut().find(|(w, _)| *w == why) {
            Some((_, names)) => names.push(f.name),
            None => groups.push((why, vec![f.name])),
        }
    }
    groups
        .into_iter()
        .map(|(why, names)| format!("{}: {why}", names.join(", ")))
        .collect()
}

/// Appends a Markdown table.
fn markdown_table(s: &mut String, header: &[String], rows: &[Vec<String>]) {
    s.push_str(&format!("| {} |\n|", header.join(" | ")));
    s.push_str(&"---|".repeat(header.len()));
    s.push('\n');
    for row in rows {
        s.push_str(&format!("| {} |\n", row.join(" | ")));
    }
}

/// Per key, the mean over `maps` of the maps that hold it.
fn mean_by_key<'a>(maps: impl Iterator<Item = &'a BTreeMap<String, f64>>) -> BTreeMap<String, f64> {
    let mut sums: BTreeMap<String, (f64, usize)> = BTreeMap::new();
    for m in maps {
        for (k, v) in m {
            let e = sums.entry(k.clone()).or_default();
            e.0 += v;
            e.1 += 1;
        }
    }
    sums.into_iter()
        .map(|(k, (sum, n))| (k, sum / n as f64))
        .collect()
}

/// The fusion's anomaly flag as a fault detector (`--model` with fusion).
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct Anomaly {
    /// The lowest severity counted as a fault to detect.
    pub from_severity: u8,
    /// The fusion's threshold (`--anomaly-deg`), degrees.
    pub threshold_deg: Option<f64>,
    /// Per source: the share of its samples flagged in the runs of its own faults at
    /// `from_severity` and above (every sample of such a run is faulted).
    pub detection_rate: BTreeMap<String, f64>,
    /// Per source: the share of its samples flagged in the clean runs.
    pub false_alarm_rate: BTreeMap<String, f64>,
    /// Per source: the angle over which 5 % of the clean runs' frames lie, degrees: a
    /// threshold calibrated on these clean runs.
    pub calibrated_deg: BTreeMap<String, f64>,
    /// Per source: the share of its faults' frames (`from_severity` and above) over the
    /// calibrated threshold.
    pub detection_rate_calibrated: BTreeMap<String, f64>,
    /// Per source: the area under the ROC curve of its angle, its faults' frames
    /// (`from_severity` and above) against the clean ones.
    pub auroc: BTreeMap<String, f64>,
    /// Per source, leave one seed out (two seeds at least): each seed's frames against the
    /// threshold calibrated on the other seeds' clean runs — the share of its faults' frames
    /// over it, and of its clean frames.
    #[serde(default)]
    pub detection_rate_held_out: BTreeMap<String, f64>,
    #[serde(default)]
    pub false_alarm_rate_held_out: BTreeMap<String, f64>,
}

/// The calibrated threshold's false-alarm rate on the clean frames.
pub const CALIBRATED_FALSE_ALARM: f64 = 0.05;

/// Area under the ROC curve of `positive` against `negative` scores (Mann–Whitney U over the
/// pairs, ties counting a half); `None` when either is empty.
pub fn auroc(positive: &[f64], negative: &[f64]) -> Option<f64> {
    if positive.is_empty() || negative.is_empty() {
        return None;
    }
    let mut neg = negative.to_vec();
    neg.sort_by(f64::total_cmp);
    let mut wins = 0.0;
    for &p in positive {
        let below = neg.partition_point(|&n| n < p);
        let equal = neg[below..].partition_point(|&n| n <= p);
        wins += below as f64 + 0.5 * equal as f64;
    }
    Some(wins / (positive.len() as f64 * neg.len() as f64))
}

/// The value over which a share `tail` of `values` lies (the (1 − tail) quantile, nearest
/// rank); `None` when empty.
fn upper_quantile(values: &[f64], tail: f64) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let rank = ((1.0 - tail) * v.len() as f64).ceil() as usize;
    Some(v[rank.clamp(1, v.len()) - 1])
}

/// Every run's angles of `source`, pooled.
fn pooled<'a>(runs: impl Iterator<Item = &'a UnitResult>, source: &str) -> Vec<f64> {
    runs.filter_map(|r| r.translation.as_ref()?.deviations_deg.get(source))
        .flatten()
        .copied()
        .collect()
}

/// Share of `values` over `threshold`.
fn share_over(values: &[f64], threshold: f64) -> Option<f64> {
    (!values.is_empty())
        .then(|| values.iter().filter(|&&v| v > threshold).count() as f64 / values.len() as f64)
}

/// Severities from which a fault is counted as one the anomaly flag should catch.
pub const DETECT_FROM_SEVERITY: u8 = 3;

/// One fault's row.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct FaultRow {
    pub fault: String,
    pub unit: String,
    /// The fault's parameter at each reported severity.
    pub parameters: Vec<f64>,
    pub cells: Vec<Cell>,
    pub breakdown_severity: Option<u8>,
    pub resilience_rate: Option<f64>,
    /// Whether the mean APE never falls from one severity to the next (clean first) by more
    /// than the two intervals' half-widths (1 cm at least).
    pub monotone: bool,
    /// Against `--baseline`.
    pub corruption_error: Option<f64>,
    pub relative_corruption_error: Option<f64>,
}

/// `report.json`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Report {
    pub format: String,
    pub input: String,
    pub source: String,
    pub odometry: String,
    pub seeds: u64,
    pub severities: Vec<u8>,
    pub lost_ape_m: f64,
    pub clean: Cell,
    pub faults: Vec<FaultRow>,
    /// Faults asked for that cannot change these runs, with why.
    pub not_applicable: Vec<String>,
    pub runs: usize,
    pub crashed: usize,
    pub lost: usize,
    /// Mean over the faults' cells of the success rate.
    pub mean_success_rate: f64,
    pub mean_resilience_rate: Option<f64>,
    /// The baseline report's input, when CE is computed.
    pub baseline: Option<String>,
    pub mean_corruption_error: Option<f64>,
    pub mean_relative_corruption_error: Option<f64>,
    /// Wall time summed over the runs, seconds.
    pub run_seconds: f64,
    /// The model the scans came through (`--model`), as its key.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub anomaly: Option<Anomaly>,
}

/// The report's format tag.
pub const FORMAT: &str = "bindsim-stress/1";

/// Student's t at 97.5 % for 1–30 degrees of freedom.
const T975: [f64; 30] = [
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
    2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
    2.052, 2.048, 2.045, 2.042,
];

fn cell(severity: u8, runs: &[&UnitResult]) -> Cell {
    let apes: Vec<f64> = runs.iter().filter_map(|r| r.ape_rmse_m).collect();
    let mean = |v: &[f64]| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
    let ape_mean_m = mean(&apes);
    let ape_ci95_m = (apes.len() >= 2).then(|| {
        let m = ape_mean_m.unwrap_or(0.0);
        let n = apes.len();
        let sd = (apes.iter().map(|a| (a - m).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt();
        T975.get(n - 2).copied().unwrap_or(1.96) * sd / (n as f64).sqrt()
    });
    let ious: Vec<f64> = runs.iter().filter_map(|r| r.map_iou).collect();
    let translations: Vec<&Translation> =
        runs.iter().filter_map(|r| r.translation.as_ref()).collect();
    let cosines: Vec<f64> = translations.iter().filter_map(|t| t.cosine).collect();
    let crashed = runs.iter().filter(|r| r.crashed.is_some()).count();
    let lost = runs.iter().filter(|r| r.lost).count();
    Cell {
        severity,
        runs: runs.len(),
        ape_mean_m,
        ape_ci95_m,
        success_rate: if runs.is_empty() {
            0.0
        } else {
            (runs.len() - crashed - lost) as f64 / runs.len() as f64
        },
        lost,
        crashed,
        map_iou_mean: mean(&ious),
        cosine_mean: mean(&cosines),
        flagged: mean_by_key(translations.iter().map(|t| &t.flagged)),
        source_cosine: mean_by_key(translations.iter().map(|t| &t.source_cosine)),
        deviation_deg: {
            let means: Vec<BTreeMap<String, f64>> = translations
                .iter()
                .map(|t| {
                    t.deviations_deg
                        .iter()
                        .filter(|(_, v)| !v.is_empty())
                        .map(|(k, v)| (k.clone(), v.iter().sum::<f64>() / v.len() as f64))
                        .collect()
                })
                .collect();
            mean_by_key(means.iter())
        },
        auroc: BTreeMap::new(),
        detected_calibrated: BTreeMap::new(),
    }
}

/// The anomaly flag's detection and false-alarm rates over `results`, per source the fusion
/// flags, at the fusion's threshold and at one calibrated on the clean runs; and each fault
/// cell's AUROC and detections at the calibrated threshold, filled into `faults`.
fn anomaly(
    options: &StressOptions,
    results: &[UnitResult],
    faults: &mut [FaultRow],
) -> Option<Anomaly> {
    let sources: Vec<String> = results
        .iter()
        .filter_map(|r| r.translation.as_ref())
        .flat_map(|t| t.deviations_deg.keys().cloned())
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .collect();
    if sources.is_empty() {
        return None;
    }
    let mean = |v: Vec<f64>| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
    let flagged = |r: &UnitResult, source: &str| {
        r.translation
            .as_ref()
            .and_then(|t| t.flagged.get(source).copied())
    };
    let fault_of = |r: &UnitResult| {
        r.fault
            .as_deref()
            .and_then(sensors::faults::catalogue::by_name)
    };
    let mut a = Anomaly {
        from_severity: DETECT_FROM_SEVERITY,
        threshold_deg: options.translator.as_ref().and_then(|t| t.anomaly_deg()),
        ..Anomaly::default()
    };
    for source in sources {
        let own = |r: &&UnitResult| {
            r.severity >= DETECT_FROM_SEVERITY
                && fault_of(r)
                    .is_some_and(|f| f.layer.name() == source && super::applies(f, options))
        };
        let clean_runs = || results.iter().filter(|r| r.fault.is_none());
        if let Some(d) = mean(
            results
                .iter()
                .filter(own)
                .filter_map(|r| flagged(r, &source))
                .collect(),
        ) {
            a.detection_rate.insert(source.clone(), d);
        }
        if let Some(f) = mean(clean_runs().filter_map(|r| flagged(r, &source)).collect()) {
            a.false_alarm_rate.insert(source.clone(), f);
        }
        let (detected, alarms) = held_out(results, &source, &|r| own(&r));
        if let Some(d) = detected {
            a.detection_rate_held_out.insert(source.clone(), d);
        }
        if let Some(f) = alarms {
            a.false_alarm_rate_held_out.insert(source.clone(), f);
        }
        let clean = pooled(clean_runs(), &source);
        let Some(threshold) = upper_quantile(&clean, CALIBRATED_FALSE_ALARM) else {
            continue;
        };
        a.calibrated_deg.insert(source.clone(), threshold);
        let faulted = pooled(results.iter().filter(own), &source);
        if let Some(d) = share_over(&faulted, threshold) {
            a.detection_rate_calibrated.insert(source.clone(), d);
        }
        if let Some(u) = auroc(&faulted, &clean) {
            a.auroc.insert(source.clone(), u);
        }
        score_cells(faults, results, &source, &clean, threshold);
    }
    Some(a)
}

/// Leave one seed out (two seeds at least): each seed's faulted (`own`) and clean frames of
/// `source` against the threshold calibrated on the other seeds' clean runs; the shares over
/// it (detections, false alarms).
fn held_out(
    results: &[UnitResult],
    source: &str,
    own: &dyn Fn(&UnitResult) -> bool,
) -> (Option<f64>, Option<f64>) {
    let seeds: std::collections::BTreeSet<u64> = results.iter().map(|r| r.seed).collect();
    if seeds.len() < 2 {
        return (None, None);
    }
    let clean_runs = || results.iter().filter(|r| r.fault.is_none());
    let (mut detected, mut faulted, mut alarms, mut clean) = (0.0, 0.0, 0.0, 0.0);
    for &seed in &seeds {
        let others = pooled(clean_runs().filter(|r| r.seed != seed), source);
        let Some(t) = upper_quantile(&others, CALIBRATED_FALSE_ALARM) else {
            continue;
        };
        let f = pooled(results.iter().filter(|r| own(r) && r.seed == seed), source);
        let c = pooled(clean_runs().filter(|r| r.seed == seed), source);
        detected += f.iter().filter(|&&v| v > t).count() as f64;
        faulted += f.len() as f64;
        alarms += c.iter().filter(|&&v| v > t).count() as f64;
        clean += c.len() as f64;
    }
    (
        (faulted > 0.0).then(|| detected / faulted),
        (clean > 0.0).then(|| alarms / clean),
    )
}

/// Each fault cell's AUROC of `source`'s angle against the `clean` frames, and its share over
/// the calibrated `threshold`.
fn score_cells(
    faults: &mut [FaultRow],
    results: &[UnitResult],
    source: &str,
    clean: &[f64],
    threshold: f64,
) {
    for row in faults.iter_mut() {
        for c in &mut row.cells {
            let runs = results
                .iter()
                .filter(|r| r.fault.as_deref() == Some(&row.fault) && r.severity == c.severity);
            let cell = pooled(runs, source);
            if let Some(u) = auroc(&cell, clean) {
                c.auroc.insert(source.to_string(), u);
            }
            if let Some(d) = share_over(&cell, threshold) {
                c.detected_calibrated.insert(source.to_string(), d);
            }
        }
    }
}

fn monotone(clean: &Cell, cells: &[Cell]) -> bool {
    let chain: Vec<&Cell> = std::iter::once(clean).chain(cells).collect();
    chain
        .windows(2)
        .all(|w| match (w[0].ape_mean_m, w[1].ape_mean_m) {
            (Some(a), Some(b)) => {
                let noise =
                    (w[0].ape_ci95_m.unwrap_or(0.0) + w[1].ape_ci95_m.unwrap_or(0.0)).max(0.01);
                b >= a - noise
            }
            // A severity whose runs all failed to give a trajectory is worse than any that did.
            (Some(_), None) | (None, None) => true,
            (None, Some(_)) => false,
        })
}

impl Report {
    /// The report of `results` (every unit of `options`), and against `baseline` if given.
    pub fn new(options: &StressOptions, results: &[UnitResult]) -> Report {
        let clean_runs: Vec<&UnitResult> = results.iter().filter(|r| r.fault.is_none()).collect();
        let clean = cell(0, &clean_runs);
        let faults: Vec<FaultRow> = options
            .faults
            .iter()
            .filter(|f| super::applies(f, options))
            .map(|f| {
                let cells: Vec<Cell> = options
                    .severities
                    .iter()
                    .map(|&s| {
                        let runs: Vec<&UnitResult> = results
                            .iter()
                            .filter(|r| r.fault.as_deref() == Some(f.name) && r.severity == s)
                            .collect();
                        cell(s, &runs)
                    })
                    .collect();
                let resilience_rate = clean.map_iou_mean.filter(|c| *c > 0.0).and_then(|c| {
                    let v: Vec<f64> = cells.iter().filter_map(|x| x.map_iou_mean).collect();
                    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64 / c)
                });
                FaultRow {
                    fault: f.name.to_string(),
                    unit: f.unit.to_string(),
                    parameters: options
                        .severities
                        .iter()
                        .map(|&s| f.parameter_at(s))
                        .collect(),
                    breakdown_severity: cells
                        .iter()
                        .find(|c| c.success_rate < 0.5)
                        .map(|c| c.severity),
                    resilience_rate,
                    monotone: monotone(&clean, &cells),
                    cells,
                    corruption_error: None,
                    relative_corruption_error: None,
                }
            })
            .collect();
        let mut faults = faults;
        let anomaly = anomaly(options, results, &mut faults);
        let all_cells: Vec<&Cell> = faults.iter().flat_map(|f| &f.cells).collect();
        let rr: Vec<f64> = faults.iter().filter_map(|f| f.resilience_rate).collect();
        Report {
            format: FORMAT.into(),
            input: options.input.clone(),
            source: options.source.name(),
            odometry: format!("{:?}", options.odometry).to_lowercase(),
            seeds: options.seeds,
            severities: options.severities.clone(),
            lost_ape_m: LOST_APE_M,
            runs: results.len(),
            crashed: results.iter().filter(|r| r.crashed.is_some()).count(),
            lost: results.iter().filter(|r| r.lost).count(),
            mean_success_rate: if all_cells.is_empty() {
                0.0
            } else {
                all_cells.iter().map(|c| c.success_rate).sum::<f64>() / all_cells.len() as f64
            },
            mean_resilience_rate: (!rr.is_empty())
                .then(|| rr.iter().sum::<f64>() / rr.len() as f64),
            clean,
            faults,
            not_applicable: not_applicable(options),
            baseline: None,
            mean_corruption_error: None,
            mean_relative_corruption_error: None,
            run_seconds: results.iter().map(|r| r.seconds).sum(),
            model: options.translator.as_ref().map(|t| t.key()),
            anomaly,
        }
    }

    /// Adds the corruption errors against `baseline` (another stress report), over the faults
    /// and severities both hold.
    pub fn against(mut self, baseline: &Report) -> Report {
        let mut ce = Vec::new();
        let mut rce = Vec::new();
        for row in &mut self.faults {
            let Some(base) = baseline.faults.iter().find(|b| b.fault == row.fault) else {
                continue;
            };
            let (mut ours, mut theirs, mut ours_rel, mut theirs_rel) = (0.0, 0.0, 0.0, 0.0);
            for c in &row.cells {
                let Some(b) = base.cells.iter().find(|b| b.severity == c.severity) else {
                    continue;
                };
                if let (Some(a), Some(bb)) = (c.ape_mean_m, b.ape_mean_m) {
                    ours += a;
                    theirs += bb;
                    ours_rel += a - self.clean.ape_mean_m.unwrap_or(0.0);
                    theirs_rel += bb - baseline.clean.ape_mean_m.unwrap_or(0.0);
                }
            }
            if theirs > 0.0 {
                row.corruption_error = Some(ours / theirs);
                ce.push(ours / theirs);
            }
            if theirs_rel > 0.0 {
                row.relative_corruption_error = Some(ours_rel / theirs_rel);
                rce.push(ours_rel / theirs_rel);
            }
        }
        let mean = |v: &[f64]| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
        self.baseline = Some(baseline.input.clone());
        self.mean_corruption_error = mean(&ce);
        self.mean_relative_corruption_error = mean(&rce);
        self
    }

    /// The per-fault table as text cells, its header first: fault, unit, one cell per
    /// severity (`parameter: APE mean (± 95 % half-width), success rate`), breakdown, RR,
    /// monotone, CE, relative CE. Markdown and HTML both render it.
    pub fn table(&self) -> (Vec<String>, Vec<Vec<String>>) {
        let m = |v: Option<f64>| v.map_or("–".into(), |x| format!("{x:.3}"));
        let mut header = vec!["fault".to_string(), "unit".to_string()];
        header.extend(self.severities.iter().map(|s| s.to_string()));
        header.extend(["breakdown", "RR", "monotone", "CE", "rCE"].map(String::from));
        let rows = self
            .faults
            .iter()
            .map(|row| {
                let mut cells = vec![row.fault.clone(), row.unit.clone()];
                cells.extend(row.cells.iter().zip(&row.parameters).map(|(c, p)| {
                    format!(
                        "{p}: {} (± {}), {:.0} %",
                        m(c.ape_mean_m),
                        m(c.ape_ci95_m),
                        100.0 * c.success_rate
                    )
                }));
                cells.extend([
                    row.breakdown_severity.map_or("–".into(), |b| b.to_string()),
                    m(row.resilience_rate),
                    (if row.monotone { "yes" } else { "no" }).to_string(),
                    m(row.corruption_error),
                    m(row.relative_corruption_error),
                ]);
                cells
            })
            .collect();
        (header, rows)
    }

    /// The tables, in Markdown.
    pub fn markdown(&self) -> String {
        let m = |v: Option<f64>| v.map_or("–".into(), |x| format!("{x:.3}"));
        let mut s = format!(
            "# Stress report — {} ({}, odometry {}), {} seed(s)\n\n\
             Clean: APE {} m (± {}), map IoU {}, success {:.0} %. Runs {}: crashed {}, lost {} \
             (APE over {} m). Mean success rate {:.0} %, mRR {}{}.\n\n",
            self.input,
            self.source,
            self.odometry,
            self.seeds,
            m(self.clean.ape_mean_m),
            m(self.clean.ape_ci95_m),
            m(self.clean.map_iou_mean),
            100.0 * self.clean.success_rate,
            self.runs,
            self.crashed,
            self.lost,
            self.lost_ape_m,
            100.0 * self.mean_success_rate,
            m(self.mean_resilience_rate),
            match (&self.baseline, self.mean_corruption_error) {
                (Some(b), ce) => format!(
                    ", mCE {} and relative mCE {} against {b}",
                    m(ce),
                    m(self.mean_relative_corruption_error)
                ),
                _ => String::new(),
            }
        );
        if !self.not_applicable.is_empty() {
            s.push_str(&format!("Not run: {}.\n\n", self.not_applicable.join("; ")));
        }
        s.push_str(
            "APE mean in metres (95 % interval half-width), success rate, per severity:\n\n",
        );
        let (header, rows) = self.table();
        markdown_table(&mut s, &header, &rows);
        if let Some(model) = &self.model {
            let (paragraphs, header, rows) = self.model_section(model);
            for p in paragraphs {
                s.push_str(&format!("\n{p}\n"));
            }
            s.push('\n');
            markdown_table(&mut s, &header, &rows);
        }
        s
    }

    /// The model's section: its cosine and anomaly flags per fault and severity, and the
    /// flag's detection and false-alarm rates.
    pub(super) fn model_section(
        &self,
        model: &str,
    ) -> (Vec<String>, Vec<String>, Vec<Vec<String>>) {
        let join = |map: &BTreeMap<String, f64>, f: &dyn Fn(f64) -> String| {
            if map.is_empty() {
                return "–".to_string();
            }
            map.iter()
                .map(|(k, v)| format!("{k} {}", f(*v)))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let pct = |v: Option<&f64>| v.map_or("–".into(), |x| format!("{:.0} %", 100.0 * x));
        let m = |v: Option<f64>| v.map_or("–".into(), |x| format!("{x:.3}"));
        let mut paragraphs = vec![format!(
            "Through the model {model}: clean cosine to L2L {} (per source {}; angle to the other {}; flagged {}).",
            m(self.clean.cosine_mean),
            join(&self.clean.source_cosine, &|v| format!("{v:.3}")),
            join(&self.clean.deviation_deg, &|v| format!("{v:.1}°")),
            join(&self.clean.flagged, &|v| pct(Some(&v))),
        )];
        if let Some(a) = &self.anomaly {
            for (source, d) in &a.detection_rate {
                paragraphs.push(format!(
                    "Anomaly flag on {source} faults at severity ≥ {}: at the fusion's threshold ({}°), detection rate {} of their frames, false-alarm rate {} of the clean frames; at {} (5 % of the clean frames above it), detection rate {}; calibrated on the other seeds' clean runs, each seed's detection rate {} and false-alarm rate {}; AUROC {}.",
                    a.from_severity,
                    m(a.threshold_deg),
                    pct(Some(d)),
                    pct(a.false_alarm_rate.get(source)),
                    a.calibrated_deg
                        .get(source)
                        .map_or("–".into(), |t| format!("{t:.2}°")),
                    pct(a.detection_rate_calibrated.get(source)),
                    pct(a.detection_rate_held_out.get(source)),
                    pct(a.false_alarm_rate_held_out.get(source)),
                    m(a.auroc.get(source).copied())
                ));
            }
        }
        paragraphs.push(
            "Per fault and severity: the fused cosine to L2L; the faulted sensor's own cosine, its angle to the other sensor, the share of its frames the fusion flagged and the share over the calibrated threshold, and the angle's AUROC against the clean frames:".into(),
        );
        let header = [
            "fault",
            "severity",
            "parameter",
            "fused cos",
            "own cos",
            "angle",
            "flagged",
            "over calibrated",
            "AUROC",
        ]
        .map(String::from)
        .to_vec();
        let mut rows = Vec::new();
        for row in &self.faults {
            let layer = row.fault.split('.').next().unwrap_or("");
            for (c, p) in row.cells.iter().zip(&row.parameters) {
                rows.push(vec![
                    row.fault.clone(),
                    c.severity.to_string(),
                    format!("{p} {}", row.unit),
                    m(c.cosine_mean),
                    m(c.source_cosine.get(layer).copied()),
                    c.deviation_deg
                        .get(layer)
                        .map_or("–".into(), |d| format!("{d:.1}°")),
                    pct(c.flagged.get(layer)),
                    pct(c.detected_calibrated.get(layer)),
                    m(c.auroc.get(layer).copied()),
                ]);
            }
        }
        (paragraphs, header, rows)
    }

    /// Writes `report.md`, `curves.png`, `report.html` and, last, `report.json` into `dir`,
    /// the old `report.json` removed first: a folder with one holds a whole sweep's report.
    pub fn write(&self, dir: &Path) -> Result<(), StressError> {
        let write = |name: &str, bytes: &[u8]| write_atomic(&dir.join(name), bytes);
        sim::files::remove_named(dir, &["report.json"]).map_err(super::io_error(dir))?;
        write("report.md", self.markdown().as_bytes())?;
        let png = curves::png(self).map_err(StressError::Options)?;
        write("curves.png", &png)?;
        write("report.html", curves::html(self).as_bytes())?;
        let json = serde_json::to_string_pretty(self)
            .unwrap_or_else(|e| unreachable!("a report serialises: {e}"));
        write("report.json", json.as_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn auroc_counts_the_pairs_a_positive_wins_and_ties_as_halves() {
        assert_eq!(auroc(&[3.0, 4.0], &[1.0, 2.0]), Some(1.0));
        assert_eq!(auroc(&[1.0, 2.0], &[3.0, 4.0]), Some(0.0));
        // 2 beats 1 and ties 2: (1 + 0.5) of 2 pairs; 0 beats nothing.
        assert_eq!(auroc(&[2.0, 0.0], &[1.0, 2.0]), Some(0.375));
        assert_eq!(auroc(&[], &[1.0]), None);
    }

    #[test]
    fn the_calibrated_threshold_leaves_its_share_above() {
        let clean: Vec<f64> = (1..=100).map(f64::from).collect();
        let t = upper_quantile(&clean, CALIBRATED_FALSE_ALARM).expect("values");
        assert_eq!(t, 95.0);
        assert_eq!(share_over(&clean, t), Some(0.05));
    }
}
