//! What a scale runs: the corpora, the trainings and the rows of Table II.

use model::config::{Scale as TrainScale, Stage, TrainConfig};
use sensors::Modality;
use sensors::corpus::CorpusConfig;
use sensors::grid::Grid;
use serde::Serialize;
use sim::field::FieldError;

/// How big a reproduction is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Scale {
    /// A minute-long cut-down with every step and artefact of the others (tests).
    Smoke,
    /// The README's quick pipeline: 64 × 64 corpora of ~3,000 samples, every training, 30 s of
    /// each eval drive.
    Quick,
    /// Sized for a 2-core CPU in about two hours: 64 × 64 corpora of 50,000 samples.
    Standard,
    /// The paper's scale: the full presets (128 × 128, 200,000 / 50,000 samples), batch 64.
    Full,
}

impl std::str::FromStr for Scale {
    type Err = FieldError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "smoke" => Ok(Scale::Smoke),
            "quick" => Ok(Scale::Quick),
            "standard" => Ok(Scale::Standard),
            "full" => Ok(Scale::Full),
            other => Err(FieldError::new(
                "scale",
                format!("unknown scale \"{other}\" (known: smoke, quick, standard, full)"),
            )),
        }
    }
}

impl Scale {
    /// Its command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Scale::Smoke => "smoke",
            Scale::Quick => "quick",
            Scale::Standard => "standard",
            Scale::Full => "full",
        }
    }
}

/// Which tables a run writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Tables {
    /// Table II.
    Main,
    /// The ablation tables (window size, fusion stage, embedding loss, architecture, latent
    /// space).
    Ablations,
    /// Both.
    All,
}

impl std::str::FromStr for Tables {
    type Err = FieldError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "main" => Ok(Tables::Main),
            "ablations" => Ok(Tables::Ablations),
            "all" => Ok(Tables::All),
            other => Err(FieldError::new(
                "tables",
                format!("unknown table set \"{other}\" (known: main, ablations, all)"),
            )),
        }
    }
}

impl Tables {
    pub fn main(self) -> bool {
        self != Tables::Ablations
    }

    pub fn ablations(self) -> bool {
        self != Tables::Main
    }
}

/// An ablation table: its lines, each a label and the row it reads, and the SLAM
/// configuration it reports (the paper's for that table).
#[derive(Debug, Clone, Serialize)]
pub struct Ablation {
    pub id: &'static str,
    pub title: &'static str,
    pub odometry: &'static str,
    pub lines: Vec<(&'static str, &'static str)>,
}

/// A corpus the run generates, by name.
#[derive(Debug, Clone, Serialize)]
pub struct CorpusPlan {
    pub name: &'static str,
    pub config: CorpusConfig,
}

/// A training the run does, by name.
#[derive(Debug, Clone, Serialize)]
pub struct TrainPlan {
    pub name: &'static str,
    /// The corpus it trains on.
    pub data: &'static str,
    /// The training it starts from.
    pub from: Option<&'static str>,
    pub config: TrainConfig,
}

/// A row of Table II: the trainings whose runs predict it, and how.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    pub name: &'static str,
    /// Run folders given to `predict` (none: the recorded LiDAR scans themselves).
    pub models: Vec<&'static str>,
    pub sources: Vec<Modality>,
    pub temporal: bool,
    pub fusion: bool,
}

/// The corpus every row is evaluated on.
pub const EVAL_CORPUS: &str = "eval";

/// The whole plan of a scale.
#[derive(Debug, Clone, Serialize)]
pub struct Plan {
    pub scale: Scale,
    pub seed: u64,
    pub corpora: Vec<CorpusPlan>,
    pub trainings: Vec<TrainPlan>,
    pub rows: Vec<Row>,
    /// Rows of Table II, when it is written.
    pub main: Vec<&'static str>,
    pub ablations: Vec<Ablation>,
}

/// Corpus sizes and training lengths of a scale: samples per training corpus, and per
/// training (steps, windows per batch).
struct Sizes {
    lidar_samples: Option<u64>,
    paired_samples: Option<u64>,
    eval_worlds: &'static [&'static str],
    /// Samples (LiDAR scans) per eval world, when not the whole drive.
    eval_samples: Option<u64>,
    stage1: Option<(usize, usize)>,
    stage2: Option<(usize, usize)>,
    stage3: Option<(usize, usize)>,
    baseline: Option<(usize, usize)>,
}

fn sizes(scale: Scale) -> Sizes {
    let all = &sensors::corpus::config::EVAL_WORLDS;
    match scale {
        Scale::Smoke => Sizes {
            lidar_samples: Some(400),
            paired_samples: Some(250),
            eval_worlds: &["hallway"],
            eval_samples: Some(600),
            stage1: Some((6, 4)),
            stage2: Some((6, 4)),
            stage3: Some((4, 4)),
            baseline: Some((3, 2)),
        },
        // The README's quick pipeline: the quick training defaults, evaluated on the first
        // 30 s (1,200 LiDAR scans) of each eval drive so that the whole run stays within
        // half an hour on two cores.
        Scale::Quick => Sizes {
            lidar_samples: Some(3_200),
            paired_samples: Some(3_000),
            eval_worlds: all,
            eval_samples: Some(1_200),
            stage1: None,
            stage2: None,
            stage3: None,
            baseline: None,
        },
        // The paper's 50,000 samples per sensor (generation is minutes; stage 2 overfits
        // 3,000), on the 64 × 64 grid, trained as long as two hours on two cores allow.
        Scale::Standard => Sizes {
            lidar_samples: Some(50_000),
            paired_samples: Some(50_000),
            eval_worlds: all,
            eval_samples: None,
            stage1: Some((2_500, 32)),
            stage2: Some((1_500, 64)),
            stage3: Some((1_000, 32)),
            baseline: Some((600, 16)),
        },
        Scale::Full => Sizes {
            lidar_samples: None,
            paired_samples: None,
            eval_worlds: all,
            eval_samples: None,
            stage1: None,
            stage2: None,
            stage3: None,
            baseline: None,
        },
    }
}

fn corpus(preset: &str, seed: u64, samples: Option<u64>, grid: Option<Grid>) -> CorpusConfig {
    let mut config = CorpusConfig::preset(preset, seed).unwrap_or_else(|e| {
        unreachable!("the plan names only shipped presets: {e}");
    });
    if let Some(n) = samples {
        config = config.with_max_samples(n);
    }
    if let Some(g) = grid {
        config.grid = g;
    }
    config
}

impl Plan {
    /// The plan of `scale` with root `seed`, for `tables`.
    pub fn new(scale: Scale, seed: u64, tables: Tables) -> Self {
        let s = sizes(scale);
        // The paper's grid at full scale, the quick presets' 64 × 64 below it.
        let grid = (scale != Scale::Full).then(Grid::quick);
        let lidar_preset = if scale == Scale::Full {
            "pretrain"
        } else {
            "quick"
        };
        let mut eval = corpus("eval", seed, None, grid);
        if let sensors::corpus::WorldSource::Held { worlds } = &mut eval.worlds {
            *worlds = s.eval_worlds.iter().map(|w| w.to_string()).collect();
            eval.sequences = worlds.len() as u64;
        }
        eval.max_samples = s.eval_samples;
        let mut lidar = corpus(lidar_preset, seed, None, grid);
        if let Some(n) = s.lidar_samples {
            // `quick` has 16 sequences of 200 samples; more samples need more sequences.
            lidar.sequences = n.div_ceil(lidar.samples_per_sequence.unwrap_or(200));
            lidar = lidar.with_max_samples(n);
        }
        let corpora = vec![
            CorpusPlan {
                name: "lidar",
                config: lidar,
            },
            CorpusPlan {
                name: "paired-radar",
                config: corpus("paired-radar", seed, s.paired_samples, grid),
            },
            CorpusPlan {
                name: "paired-sonar",
                config: corpus("paired-sonar", seed, s.paired_samples, grid),
            },
            CorpusPlan {
                name: EVAL_CORPUS,
                config: eval,
            },
        ];
        let train_scale = if scale == Scale::Full {
            TrainScale::Full
        } else {
            TrainScale::Quick
        };
        let config = |stage, m, length: Option<(usize, usize)>| {
            let mut c = TrainConfig::new(stage, m, train_scale, seed);
            if scale != Scale::Quick && scale != Scale::Full {
                c.max_samples = None;
            }
            if let Some((steps, batch)) = length {
                c.steps = steps;
                c.batch = batch;
                c.batch_parts = c.batch_parts.min(batch);
                c.steps_per_epoch = c.steps_per_epoch.min(steps).max(1);
            }
            c
        };
        let (radar, sonar) = (Some(Modality::Radar), Some(Modality::Sonar));
        let train = |name, data, from, config| TrainPlan {
            name,
            data,
            from,
            config,
        };
        let with = |mut c: TrainConfig, variants: &[&str]| {
            for v in variants {
                c.apply_variant(v)
                    .unwrap_or_else(|e| unreachable!("the plan names listed variants: {e}"));
            }
            c
        };
        let mut trainings = vec![
            train("s1", "lidar", None, config(Stage::Lidar, None, s.stage1)),
            train(
                "s2-radar",
                "paired-radar",
                Some("s1"),
                config(Stage::Cross, radar, s.stage2),
            ),
            train(
                "s2-sonar",
                "paired-sonar",
                Some("s1"),
                config(Stage::Cross, sonar, s.stage2),
            ),
            train(
                "s3-radar",
                "paired-radar",
                Some("s2-radar"),
                config(Stage::Temporal, radar, s.stage3),
            ),
            train(
                "s3-sonar",
                "paired-sonar",
                Some("s2-sonar"),
                config(Stage::Temporal, sonar, s.stage3),
            ),
            train(
                "baseline-radar",
                "paired-radar",
                None,
                config(Stage::Baseline, radar, s.baseline),
            ),
            train(
                "baseline-sonar",
                "paired-sonar",
                None,
                config(Stage::Baseline, sonar, s.baseline),
            ),
        ];
        let s3 = |variants: &[&str]| with(config(Stage::Temporal, radar, s.stage3), variants);
        let s2 = |variants: &[&str]| with(config(Stage::Cross, radar, s.stage2), variants);
        // The original LiDAR-BIND: ViT, and no temporal similarity in stage 1 or 2.
        let mut s1_original = with(config(Stage::Lidar, None, s.stage1), &["vit"]);
        s1_original.weights.similarity = 0.0;
        let ablation_trainings = vec![
            train(
                "s3-radar-w3",
                "paired-radar",
                Some("s2-radar"),
                s3(&["window-3"]),
            ),
            train(
                "s3-radar-w7",
                "paired-radar",
                Some("s2-radar"),
                s3(&["window-7"]),
            ),
            train(
                "s3-radar-windowing3",
                "paired-radar",
                Some("s2-radar"),
                s3(&["windowing", "window-3"]),
            ),
            train(
                "s3-radar-windowing5",
                "paired-radar",
                Some("s2-radar"),
                s3(&["windowing"]),
            ),
            train(
                "s3-radar-windowing7",
                "paired-radar",
                Some("s2-radar"),
                s3(&["windowing", "window-7"]),
            ),
            train(
                "s3-radar-early",
                "paired-radar",
                Some("s2-radar"),
                s3(&["early-fusion"]),
            ),
            train(
                "s2-radar-infonce",
                "paired-radar",
                Some("s1"),
                s2(&["info-nce"]),
            ),
            train(
                "s2-radar-modified",
                "paired-radar",
                Some("s1"),
                s2(&["info-nce-modified"]),
            ),
            train(
                "s2-radar-latent-modality",
                "paired-radar",
                Some("s1"),
                s2(&["latent-modality"]),
            ),
            train(
                "s2-radar-latent-combined",
                "paired-radar",
                Some("s1"),
                s2(&["latent-combined"]),
            ),
            train("s1-vit-original", "lidar", None, s1_original),
            train(
                "s2-radar-vit-original",
                "paired-radar",
                Some("s1-vit-original"),
                s2(&["vit", "info-nce"]),
            ),
            train(
                "s1-vit",
                "lidar",
                None,
                with(config(Stage::Lidar, None, s.stage1), &["vit"]),
            ),
            train("s2-radar-vit", "paired-radar", Some("s1-vit"), s2(&["vit"])),
        ];
        let row = |name, models: Vec<&'static str>, sources: Vec<Modality>, temporal| Row {
            name,
            fusion: sources.len() > 1,
            models,
            sources,
            temporal,
        };
        use Modality::{Lidar, Radar, Sonar};
        let mut rows = vec![
            row("LiDAR", vec![], vec![Lidar], false),
            row("L2L", vec!["s1"], vec![Lidar], false),
            row("R2L", vec!["s2-radar"], vec![Radar], false),
            row("S2L", vec!["s2-sonar"], vec![Sonar], false),
            row(
                "Fusion",
                vec!["s2-radar", "s2-sonar"],
                vec![Radar, Sonar],
                false,
            ),
            row("R2L-BASELINE", vec!["baseline-radar"], vec![Radar], false),
            row("S2L-BASELINE", vec!["baseline-sonar"], vec![Sonar], false),
            row("R2L-T", vec!["s3-radar"], vec![Radar], true),
            row("S2L-T", vec!["s3-sonar"], vec![Sonar], true),
            row(
                "Temporal Fusion",
                vec!["s3-radar", "s3-sonar"],
                vec![Radar, Sonar],
                true,
            ),
        ];
        let main: Vec<&'static str> = rows.iter().map(|r| r.name).collect();
        let ablation_rows = vec![
            row("R2L-T (3)", vec!["s3-radar-w3"], vec![Radar], true),
            row("R2L-T (7)", vec!["s3-radar-w7"], vec![Radar], true),
            row(
                "Windowing (3)",
                vec!["s3-radar-windowing3"],
                vec![Radar],
                true,
            ),
            row(
                "Windowing (5)",
                vec!["s3-radar-windowing5"],
                vec![Radar],
                true,
            ),
            row(
                "Windowing (7)",
                vec!["s3-radar-windowing7"],
                vec![Radar],
                true,
            ),
            row("Early fusion", vec!["s3-radar-early"], vec![Radar], true),
            row("R2L InfoNCE", vec!["s2-radar-infonce"], vec![Radar], false),
            row(
                "R2L InfoNCE modified",
                vec!["s2-radar-modified"],
                vec![Radar],
                false,
            ),
            row(
                "R2L radar latent",
                vec!["s2-radar-latent-modality"],
                vec![Radar],
                false,
            ),
            row(
                "R2L combined latent",
                vec!["s2-radar-latent-combined"],
                vec![Radar],
                false,
            ),
            row(
                "Original R2L",
                vec!["s2-radar-vit-original"],
                vec![Radar],
                false,
            ),
            row(
                "Original R2L + improvements",
                vec!["s2-radar-vit"],
                vec![Radar],
                false,
            ),
        ];
        let ablation = |id, title, odometry, lines| Ablation {
            id,
            title,
            odometry,
            lines,
        };
        let ablations = vec![
            ablation(
                "window-size",
                "Impact of temporal window size",
                "weighted",
                vec![
                    ("Temporal Fusion (3)", "R2L-T (3)"),
                    ("Temporal Fusion (5)", "R2L-T"),
                    ("Temporal Fusion (7)", "R2L-T (7)"),
                    ("Windowing (3)", "Windowing (3)"),
                    ("Windowing (5)", "Windowing (5)"),
                    ("Windowing (7)", "Windowing (7)"),
                ],
            ),
            ablation(
                "fusion-stage",
                "Early fusion vs. latent fusion",
                "weighted",
                vec![("Early Fusion", "Early fusion"), ("Latent Fusion", "R2L-T")],
            ),
            ablation(
                "embedding-loss",
                "Embedding loss functions",
                "none",
                vec![
                    ("InfoNCE", "R2L InfoNCE"),
                    ("InfoNCE + Temporal Similarity", "R2L"),
                    ("InfoNCE modified", "R2L InfoNCE modified"),
                ],
            ),
            ablation(
                "architecture",
                "Optimised architecture for spatial encoding",
                "none",
                vec![
                    ("Original R2L", "Original R2L"),
                    (
                        "Original R2L with proposed improvements",
                        "Original R2L + improvements",
                    ),
                    ("New R2L", "R2L"),
                ],
            ),
            ablation(
                "latent-space",
                "Latent space configurations",
                "none",
                vec![
                    ("Radar latent", "R2L radar latent"),
                    ("LiDAR latent", "R2L"),
                    ("Combined latent", "R2L combined latent"),
                ],
            ),
        ];
        if tables.ablations() {
            trainings.extend(ablation_trainings);
            rows.extend(ablation_rows);
        }
        let ablations = if tables.ablations() {
            ablations
        } else {
            Vec::new()
        };
        if !tables.main() {
            // Only what the ablation tables read.
            let read: Vec<&str> = ablations
                .iter()
                .flat_map(|a| a.lines.iter().map(|(_, r)| *r))
                .collect();
            rows.retain(|r| read.contains(&r.name));
            let used: Vec<&str> = rows.iter().flat_map(|r| r.models.clone()).collect();
            // A training is kept when a row reads it or a kept training starts from it.
            let mut keep: Vec<&str> = used;
            for t in trainings.iter().rev() {
                if keep.contains(&t.name)
                    && let Some(from) = t.from
                    && !keep.contains(&from)
                {
                    keep.push(from);
                }
            }
            trainings.retain(|t| keep.contains(&t.name));
        }
        Plan {
            scale,
            seed,
            corpora,
            trainings,
            rows,
            main: if tables.main() { main } else { Vec::new() },
            ablations,
        }
    }

    /// The eval corpus's sequences (one per eval world).
    pub fn eval_sequences(&self) -> u64 {
        self.corpora
            .iter()
            .find(|c| c.name == EVAL_CORPUS)
            .map_or(0, |c| c.config.sequences)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_training_starts_from_a_planned_one_and_every_row_names_planned_runs() {
        for scale in [Scale::Smoke, Scale::Quick, Scale::Standard, Scale::Full] {
            let plan = Plan::new(scale, 0, Tables::All);
            let names: Vec<&str> = plan.trainings.iter().map(|t| t.name).collect();
            let corpora: Vec<&str> = plan.corpora.iter().map(|c| c.name).collect();
            for (k, t) in plan.trainings.iter().enumerate() {
                t.config.validate().expect("valid training");
                assert!(corpora.contains(&t.data), "{}: {}", t.name, t.data);
                if let Some(from) = t.from {
                    let at = names.iter().position(|n| *n == from).expect("planned");
                    assert!(at < k, "{} starts from a later training", t.name);
                }
            }
            for row in &plan.rows {
                for m in &row.models {
                    assert!(names.contains(m), "{}: {m}", row.name);
                }
            }
            assert_eq!(plan.main.len(), 10, "Table II has ten rows");
            for a in &plan.ablations {
                for (_, r) in &a.lines {
                    assert!(plan.rows.iter().any(|row| row.name == *r), "{}: {r}", a.id);
                }
            }
            let only = Plan::new(scale, 0, Tables::Ablations);
            assert!(only.main.is_empty() && only.ablations.len() == 5);
            assert!(!only.rows.iter().any(|r| r.name == "S2L"), "no sonar row");
            assert!(
                only.trainings.iter().any(|t| t.name == "s1"),
                "s2-radar needs s1"
            );
        }
        assert_eq!(Plan::new(Scale::Smoke, 0, Tables::Main).eval_sequences(), 1);
        assert_eq!(
            Plan::new(Scale::Standard, 0, Tables::Main).eval_sequences(),
            5
        );
        let err = "medium".parse::<Scale>().expect_err("unknown");
        assert!(err.to_string().contains("standard"), "{err}");
    }
}
