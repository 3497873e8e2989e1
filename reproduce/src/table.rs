//! Table II from the steps' measurements: per row the SLAM APE (mean, std) and map IoU
//! against the L2L map without and with odometry, the embedding cosine, FVMD, peak distance
//! and PSNR, each averaged over the eval worlds; the paper's numbers beside them; and the
//! correlations of FVMD and peak distance with the no-odometry APE over the models.

use crate::evaluate::{ODOMETRY, Results, slug};
use crate::paper::{self, PaperRow};
use crate::plan::Plan;
use crate::store::write_atomic;
use crate::{ReproduceError, io_error};
use serde::Serialize;
use serde_json::Value;
use slam_harness::eval::metrics::correlation::{self, Correlation};
use slam_harness::eval::occupancy;
use std::fmt::Write as _;
use std::path::Path;

/// Lattice of the map IoU, metres (the SLAM's own cell size).
const IOU_RESOLUTION_M: f64 = 0.05;
/// Search of the IoU alignment around the two maps' APE alignments to the world.
const IOU_MAX_ANGLE_DEG: f64 = 2.0;
const IOU_MAX_SHIFT_M: f64 = 0.3;

/// One SLAM configuration's columns.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Slam {
    /// APE RMSE over the poses, averaged over the eval worlds, metres.
    pub ape_rmse_m: Option<f64>,
    /// APE mean over the poses, averaged over the eval worlds, metres.
    pub ape_mean_m: Option<f64>,
    /// APE standard deviation over the poses, averaged over the eval worlds, metres.
    pub ape_std_m: Option<f64>,
    /// IoU of the map's occupied cells with the L2L map's.
    pub iou: Option<f64>,
    /// The odometry alone against the truth (APE mean), where odometry is used.
    pub odometry_ape_mean_m: Option<f64>,
}

/// One row of the table.
#[derive(Debug, Clone, Serialize)]
pub struct Line {
    pub name: &'static str,
    pub no_odom: Slam,
    pub odom: Slam,
    pub cosine: Option<f64>,
    pub fvmd: Option<f64>,
    pub peak_px: Option<f64>,
    pub psnr_db: Option<f64>,
    pub paper: Option<PaperRow>,
}

/// A metric's correlations with the no-odometry APE over the models.
#[derive(Debug, Clone, Serialize)]
pub struct Correlations {
    pub metric: &'static str,
    pub models: usize,
    pub spearman: Correlation,
    pub pearson: Correlation,
    pub kendall: Correlation,
    /// The paper's (ρ, p), (r, p), (τ, p).
    pub paper: [(f64, f64); 3],
}

/// A line of an ablation table: the SLAM configuration of its table.
#[derive(Debug, Clone, Serialize)]
pub struct AblationLine {
    pub label: &'static str,
    pub row: &'static str,
    pub slam: Slam,
    pub cosine: Option<f64>,
    pub fvmd: Option<f64>,
    /// The paper's (APE mean, std, cosine, FVMD); for the latent-space table (RMSE, mean,
    /// std, -).
    pub paper: Option<[Option<f64>; 4]>,
}

/// An ablation table.
#[derive(Debug, Clone, Serialize)]
pub struct AblationTable {
    pub id: &'static str,
    pub title: &'static str,
    pub odometry: &'static str,
    pub lines: Vec<AblationLine>,
}

/// Table II and the ablation tables.
#[derive(Debug, Clone, Serialize)]
pub struct Table {
    pub scale: crate::plan::Scale,
    pub eval_worlds: u64,
    pub lines: Vec<Line>,
    pub correlations: Vec<Correlations>,
    pub ablations: Vec<AblationTable>,
}

fn mean(values: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    let v: Vec<f64> = values.flatten().filter(|x| x.is_finite()).collect();
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// The world-frame occupied cells a SLAM run left (empty if it had no alignment).
fn points(run: &Value) -> Vec<glam::DVec2> {
    let Some(file) = run["points"].as_str() else {
        return Vec::new();
    };
    let text = std::fs::read_to_string(file).unwrap_or_default();
    let raw: Vec<[f64; 2]> = serde_json::from_str(&text).unwrap_or_default();
    raw.into_iter()
        .map(|[x, y]| glam::DVec2::new(x, y))
        .collect()
}

fn runs<'a>(results: &'a Results, row: &str, mode: &str) -> Vec<&'a Value> {
    let key = format!("evaluate-{}", slug(row));
    results.by_id.get(&key).map_or(Vec::new(), |v| {
        v["slam"].as_array().map_or(Vec::new(), |a| {
            a.iter().filter(|r| r["odometry"] == mode).collect()
        })
    })
}

fn slam_columns(results: &Results, row: &str, mode: &str, with_iou: bool) -> Slam {
    let mine = runs(results, row, mode);
    let reference = runs(results, "L2L", mode);
    let iou = with_iou.then(|| {
        mean(mine.iter().map(|run| {
            let other = reference
                .iter()
                .find(|r| r["sequence"] == run["sequence"])?;
            let (a, b) = (points(run), points(other));
            if a.is_empty() || b.is_empty() {
                return Some(0.0);
            }
            let found = occupancy::iou(
                &a,
                &b,
                IOU_RESOLUTION_M,
                sim::Pose2::IDENTITY,
                IOU_MAX_ANGLE_DEG.to_radians(),
                IOU_MAX_SHIFT_M,
            );
            Some(found.iou)
        }))
    });
    Slam {
        ape_rmse_m: mean(mine.iter().map(|r| r["ape"]["rmse"].as_f64())),
        ape_mean_m: mean(mine.iter().map(|r| r["ape"]["mean"].as_f64())),
        ape_std_m: mean(mine.iter().map(|r| r["ape"]["std"].as_f64())),
        iou: iou.flatten(),
        odometry_ape_mean_m: mean(mine.iter().map(|r| r["ape_odometry"]["mean"].as_f64())),
    }
}

impl Table {
    /// The table of `plan` from what its steps measured.
    pub(crate) fn new(plan: &Plan, results: &Results) -> Self {
        let mut lines: Vec<Line> = Vec::new();
        for row in &plan.rows {
            let predicted = !row.models.is_empty();
            let heatmaps: Vec<Value> = results
                .by_id
                .get(&format!("evaluate-{}", slug(row.name)))
                .and_then(|v| v["heatmaps"].as_array().cloned())
                .unwrap_or_default();
            let of = |key: &str| mean(heatmaps.iter().map(|h| h[key].as_f64()));
            let cosine = results
                .by_id
                .get(&format!("predict-{}", slug(row.name)))
                .and_then(|v| v["cosine"].as_f64());
            let odometry = |mode| slam_columns(results, row.name, mode, predicted);
            lines.push(Line {
                name: row.name,
                no_odom: odometry(ODOMETRY[0].0),
                odom: odometry(ODOMETRY[1].0),
                cosine,
                fvmd: of("fvmd"),
                peak_px: of("peak_distance_px"),
                psnr_db: of("psnr_db"),
                paper: paper::TABLE_II.iter().find(|p| p.name == row.name).copied(),
            });
        }
        let ablations = plan
            .ablations
            .iter()
            .map(|a| AblationTable {
                id: a.id,
                title: a.title,
                odometry: a.odometry,
                lines: a
                    .lines
                    .iter()
                    .filter_map(|&(label, row)| {
                        let line = lines.iter().find(|l| l.name == row)?;
                        let paper = paper::ABLATIONS
                            .iter()
                            .find(|(id, _)| *id == a.id)
                            .and_then(|(_, rows)| rows.iter().find(|(l, _)| *l == label))
                            .map(|(_, v)| *v);
                        Some(AblationLine {
                            label,
                            row,
                            slam: if a.odometry == "none" {
                                line.no_odom
                            } else {
                                line.odom
                            },
                            cosine: line.cosine,
                            fvmd: line.fvmd,
                            paper,
                        })
                    })
                    .collect(),
            })
            .collect();
        lines.retain(|l| plan.main.contains(&l.name));
        let correlations = paper::CORRELATIONS
            .iter()
            .map(|&(metric, paper)| {
                let pairs: Vec<(f64, f64)> = lines
                    .iter()
                    .filter_map(|l| {
                        let m = if metric == "fvmd" { l.fvmd } else { l.peak_px };
                        Some((m?, l.no_odom.ape_mean_m?))
                    })
                    .collect();
                let (x, y): (Vec<f64>, Vec<f64>) = pairs.into_iter().unzip();
                Correlations {
                    metric,
                    models: x.len(),
                    spearman: correlation::spearman(&x, &y),
                    pearson: correlation::pearson(&x, &y),
                    kendall: correlation::kendall(&x, &y),
                    paper,
                }
            })
            .collect();
        Table {
            scale: plan.scale,
            eval_worlds: plan.eval_sequences(),
            lines,
            correlations,
            ablations,
        }
    }

    /// `table2.md`, `table2.csv`, `table2.json` and `correlations.json` in `dir` (with Table
    /// II), `ablations.md` and `ablations.json` (with ablations).
    pub fn write(&self, dir: &Path) -> Result<(), ReproduceError> {
        if !self.ablations.is_empty() {
            write_atomic(
                &dir.join("ablations.md"),
                self.ablations_markdown().as_bytes(),
            )?;
            let json =
                serde_json::to_string_pretty(&self.ablations).map_err(|e| io_error(dir, e))?;
            write_atomic(&dir.join("ablations.json"), json.as_bytes())?;
        }
        if self.lines.is_empty() {
            return Ok(());
        }
        write_atomic(&dir.join("table2.md"), self.markdown().as_bytes())?;
        write_atomic(&dir.join("table2.csv"), self.csv().as_bytes())?;
        let json = serde_json::to_string_pretty(self).map_err(|e| io_error(dir, e))?;
        write_atomic(&dir.join("table2.json"), json.as_bytes())?;
        let corr =
            serde_json::to_string_pretty(&self.correlations).map_err(|e| io_error(dir, e))?;
        write_atomic(&dir.join("correlations.json"), corr.as_bytes())
    }

    /// The paper's layout, each cell "ours (paper)".
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "# Table II — scale {}, {} eval world(s); each cell: ours (paper)\n",
            self.scale.name(),
            self.eval_worlds
        );
        let _ = writeln!(
            s,
            "| Method | no-odom APE mean ↓ | std ↓ | IoU ↑ | odom APE mean ↓ | std ↓ | IoU ↑ | odometry alone | Cos. Sim. ↑ | FVMD ↓ | Peak Dist. ↓ | PSNR ↑ |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|---|");
        for l in &self.lines {
            let p = l.paper;
            let pp = |f: fn(&PaperRow) -> Option<f64>| p.as_ref().and_then(f);
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                l.name,
                cell(l.no_odom.ape_mean_m, pp(|p| p.no_odom[0]), 3),
                cell(l.no_odom.ape_std_m, pp(|p| p.no_odom[1]), 3),
                cell(l.no_odom.iou, pp(|p| p.no_odom[2]), 3),
                cell(l.odom.ape_mean_m, pp(|p| p.odom[0]), 3),
                cell(l.odom.ape_std_m, pp(|p| p.odom[1]), 3),
                cell(l.odom.iou, pp(|p| p.odom[2]), 3),
                cell(l.odom.odometry_ape_mean_m, None, 3),
                cell(l.cosine, pp(|p| p.cosine), 3),
                cell(l.fvmd, pp(|p| p.fvmd), 1),
                cell(l.peak_px, pp(|p| p.peak_px), 3),
                cell(l.psnr_db, pp(|p| p.psnr_db), 2),
            );
        }
        let _ = writeln!(
            s,
            "\nCorrelation with the no-odometry APE mean over the models (ours; paper):\n"
        );
        let _ = writeln!(
            s,
            "| metric | models | Spearman ρ (p) | Pearson r (p) | Kendall τ (p) |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|");
        for c in &self.correlations {
            let f = |x: &Correlation, p: (f64, f64)| {
                format!("{:.2} ({:.3}); {:.2} ({:.4})", x.value, x.p_value, p.0, p.1)
            };
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} |",
                c.metric,
                c.models,
                f(&c.spearman, c.paper[0]),
                f(&c.pearson, c.paper[1]),
                f(&c.kendall, c.paper[2])
            );
        }
        s
    }

    /// The ablation tables, each cell "ours (paper)".
    pub fn ablations_markdown(&self) -> String {
        let mut s = String::new();
        for a in &self.ablations {
            let latent = a.id == "latent-space";
            let _ = writeln!(
                s,
                "## {} — SLAM odometry {}; each cell: ours (paper)\n",
                a.title, a.odometry
            );
            if latent {
                let _ = writeln!(
                    s,
                    "| latent | APE RMSE ↓ | mean ↓ | std ↓ |\n|---|---|---|---|"
                );
            } else {
                let _ = writeln!(
                    s,
                    "| variant | APE mean ↓ | std ↓ | Cos. Sim. ↑ | FVMD ↓ |\n|---|---|---|---|---|"
                );
            }
            for l in &a.lines {
                let p = |k: usize| l.paper.and_then(|p| p[k]);
                let cells = if latent {
                    [
                        cell(l.slam.ape_rmse_m, p(0), 3),
                        cell(l.slam.ape_mean_m, p(1), 3),
                        cell(l.slam.ape_std_m, p(2), 3),
                    ]
                    .join(" | ")
                } else {
                    [
                        cell(l.slam.ape_mean_m, p(0), 3),
                        cell(l.slam.ape_std_m, p(1), 3),
                        cell(l.cosine, p(2), 3),
                        cell(l.fvmd, p(3), 1),
                    ]
                    .join(" | ")
                };
                let _ = writeln!(s, "| {} | {cells} |", l.label);
            }
            s.push('\n');
        }
        s
    }

    /// One line per row; our columns, then the paper's with a `paper_` prefix.
    pub fn csv(&self) -> String {
        let columns = [
            "no_odom_ape_mean_m",
            "no_odom_ape_std_m",
            "no_odom_iou",
            "odom_ape_mean_m",
            "odom_ape_std_m",
            "odom_iou",
            "cosine",
            "fvmd",
            "peak_px",
            "psnr_db",
        ];
        let mut s = format!("method,{},odometry_alone_ape_mean_m", columns.join(","));
        for c in columns {
            let _ = write!(s, ",paper_{c}");
        }
        s.push('\n');
        let num = |v: Option<f64>| v.map_or(String::new(), |x| format!("{x}"));
        for l in &self.lines {
            let ours = [
                l.no_odom.ape_mean_m,
                l.no_odom.ape_std_m,
                l.no_odom.iou,
                l.odom.ape_mean_m,
                l.odom.ape_std_m,
                l.odom.iou,
                l.cosine,
                l.fvmd,
                l.peak_px,
                l.psnr_db,
            ];
            let theirs = l.paper.map_or([None; 10], |p| {
                [
                    p.no_odom[0],
                    p.no_odom[1],
                    p.no_odom[2],
                    p.odom[0],
                    p.odom[1],
                    p.odom[2],
                    p.cosine,
                    p.fvmd,
                    p.peak_px,
                    p.psnr_db,
                ]
            });
            let _ = write!(s, "\"{}\"", l.name);
            for v in ours {
                let _ = write!(s, ",{}", num(v));
            }
            let _ = write!(s, ",{}", num(l.odom.odometry_ape_mean_m));
            for v in theirs {
                let _ = write!(s, ",{}", num(v));
            }
            s.push('\n');
        }
        s
    }
}

/// "ours (paper)", "-" where there is no value.
fn cell(ours: Option<f64>, paper: Option<f64>, digits: usize) -> String {
    let f = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.digits$}"));
    match paper {
        Some(_) => format!("{} ({})", f(ours), f(paper)),
        None => f(ours),
    }
}
