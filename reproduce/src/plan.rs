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

/// The corpora of a scale: LiDAR-only pretraining, the two paired sets, and the eval drives.
fn corpora(scale: Scale, seed: u64, s: &Sizes) -> Vec<CorpusPlan> {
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
    vec![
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
    ]
}

/// Training configurations of a scale.
struct Configs {
    scale: Scale,
    seed: u64,
    sizes: Sizes,
}

impl Configs {
    /// The defaults of `stage` at this scale, `length` = (steps, batch) when the scale sets it.
    fn of(&self, stage: Stage, m: Option<Modality>, length: Option<(usize, usize)>) -> TrainConfig {
        let train_scale = if self.scale == Scale::Full {
            TrainScale::Full
        } else {
            TrainScale::Quick
        };
        let mut c = TrainConfig::new(stage, m, train_scale, self.seed);
        if self.scale != Scale::Quick && self.scale != Scale::Full {
            c.max_samples = None;
        }
        if let Some((steps, batch)) = length {
            c.steps = steps;
            c.batch = batch;
            c.batch_parts = c.batch_parts.min(batch);
            c.steps_per_epoch = c.steps_per_epoch.min(steps).max(1);
        }
        c
    }

    fn stage2(&self, m: Modality, variants: &[&str]) -> TrainConfig {
        with(self.of(Stage::Cross, Some(m), self.sizes.stage2), variants)
    }

    fn stage3(&self, m: Modality, variants: &[&str]) -> TrainConfig {
        with(
            self.of(Stage::Temporal, Some(m), self.sizes.stage3),
            variants,
        )
    }
}

/// `c` with each named variant applied.
fn with(mut c: TrainConfig, variants: &[&str]) -> TrainConfig {
    for v in variants {
        c.apply_variant(v)
            .unwrap_or_else(|e| unreachable!("the plan names listed variants: {e}"));
    }
    c
}

fn train(
    name: &'static str,
    data: &'static str,
    from: Option<&'static str>,
    config: TrainConfig,
) -> TrainPlan {
    TrainPlan {
        name,
        data,
        from,
        config,
    }
}

/// The seven trainings Table II reads.
fn main_trainings(c: &Configs) -> Vec<TrainPlan> {
    use Modality::{Radar, Sonar};
    let baseline = |m| c.of(Stage::Baseline, Some(m), c.sizes.baseline);
    vec![
        train(
            "s1",
            "lidar",
            None,
            c.of(Stage::Lidar, None, c.sizes.stage1),
        ),
        train("s2-radar", "paired-radar", Some("s1"), c.stage2(Radar, &[])),
        train("s2-sonar", "paired-sonar", Some("s1"), c.stage2(Sonar, &[])),
        train(
            "s3-radar",
            "paired-radar",
            Some("s2-radar"),
            c.stage3(Radar, &[]),
        ),
        train(
            "s3-sonar",
            "paired-sonar",
            Some("s2-sonar"),
            c.stage3(Sonar, &[]),
        ),
        train("baseline-radar", "paired-radar", None, baseline(Radar)),
        train("baseline-sonar", "paired-sonar", None, baseline(Sonar)),
    ]
}

/// The trainings only the ablation tables read (all on radar, as the paper's).
fn ablation_trainings(c: &Configs) -> Vec<TrainPlan> {
    use Modality::Radar;
    let s3 = |name, variants: &[&str]| {
        train(
            name,
            "paired-radar",
            Some("s2-radar"),
            c.stage3(Radar, variants),
        )
    };
    let s2 = |name, from, variants: &[&str]| {
        train(name, "paired-radar", Some(from), c.stage2(Radar, variants))
    };
    let s1_vit = || with(c.of(Stage::Lidar, None, c.sizes.stage1), &["vit"]);
    // The original LiDAR-BIND: ViT, and no temporal similarity in stage 1 or 2, nor latent
    // regression in stage 2.
    let mut s1_original = s1_vit();
    s1_original.weights.similarity = 0.0;
    let mut s2_original = c.stage2(Radar, &["vit", "info-nce"]);
    s2_original.weights.latent = 0.0;
    vec![
        s3("s3-radar-w3", &["window-3"]),
        s3("s3-radar-w7", &["window-7"]),
        s3("s3-radar-windowing3", &["windowing", "window-3"]),
        s3("s3-radar-windowing5", &["windowing"]),
        s3("s3-radar-windowing7", &["windowing", "window-7"]),
        s3("s3-radar-early", &["early-fusion"]),
        s2("s2-radar-infonce", "s1", &["info-nce"]),
        s2("s2-radar-modified", "s1", &["info-nce-modified"]),
        s2("s2-radar-latent-modality", "s1", &["latent-modality"]),
        s2("s2-radar-latent-combined", "s1", &["latent-combined"]),
        train("s1-vit-original", "lidar", None, s1_original),
        train(
            "s2-radar-vit-original",
            "paired-radar",
            Some("s1-vit-original"),
            s2_original,
        ),
        train("s1-vit", "lidar", None, s1_vit()),
        s2("s2-radar-vit", "s1-vit", &["vit"]),
    ]
}

fn row(
    name: &'static str,
    models: Vec<&'static str>,
    sources: Vec<Modality>,
    temporal: bool,
) -> Row {
    Row {
        name,
        fusion: sources.len() > 1,
        models,
        sources,
        temporal,
    }
}

/// The rows of Table II, in the paper's order.
fn main_rows() -> Vec<Row> {
    use Modality::{Lidar, Radar, Sonar};
    vec![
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
    ]
}

/// The rows only the ablation tables read.
fn ablation_rows() -> Vec<Row> {
    let radar = |name, model, temporal| row(name, vec![model], vec![Modality::Radar], temporal);
    vec![
        radar("R2L-T (3)", "s3-radar-w3", true),
        radar("R2L-T (7)", "s3-radar-w7", true),
        radar("Windowing (3)", "s3-radar-windowing3", true),
        radar("Windowing (5)", "s3-radar-windowing5", true),
        radar("Windowing (7)", "s3-radar-windowing7", true),
        radar("Early fusion", "s3-radar-early", true),
        radar("R2L InfoNCE", "s2-radar-infonce", false),
        radar("R2L InfoNCE modified", "s2-radar-modified", false),
        radar("R2L radar latent", "s2-radar-latent-modality", false),
        radar("R2L combined latent", "s2-radar-latent-combined", false),
        radar("Original R2L", "s2-radar-vit-original", false),
        radar("Original R2L + improvements", "s2-radar-vit", false),
    ]
}

/// The paper's ablation tables: each line a label and the row it reads.
fn ablation_tables() -> Vec<Ablation> {
    let ablation = |id, title, odometry, lines| Ablation {
        id,
        title,
        odometry,
        lines,
    };
    vec![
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
    ]
}

/// Keeps only the rows `ablations` read and the trainings those rows need (each with the
/// trainings it starts from).
fn keep_only_ablations(
    ablations: &[Ablation],
    rows: &mut Vec<Row>,
    trainings: &mut Vec<TrainPlan>,
) {
    let read: Vec<&str> = ablations
        .iter()
        .flat_map(|a| a.lines.iter().map(|(_, r)| *r))
        .collect();
    rows.retain(|r| read.contains(&r.name));
    let mut keep: Vec<&str> = rows.iter().flat_map(|r| r.models.clone()).collect();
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

impl Plan {
    /// The plan of `scale` with root `seed`, for `tables`.
    pub fn new(scale: Scale, seed: u64, tables: Tables) -> Self {
        let configs = Configs {
            scale,
            seed,
            sizes: sizes(scale),
        };
        let corpora = corpora(scale, seed, &configs.sizes);
        let mut trainings = main_trainings(&configs);
        let mut rows = main_rows();
        let main: Vec<&'static str> = rows.iter().map(|r| r.name).collect();
        let mut ablations = Vec::new();
        if tables.ablations() {
            trainings.extend(ablation_trainings(&configs));
            rows.extend(ablation_rows());
            ablations = ablation_tables();
        }
        if !tables.main() {
            keep_only_ablations(&ablations, &mut rows, &mut trainings);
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
