//! What a training run does, validated before anything is read.

use crate::nets::Architecture;
use sensors::corpus::config::Modality;
use serde::{Deserialize, Serialize};
use sim::field::FieldError;

/// The training stage (paper, "Integration into the LiDAR-BIND Framework").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Stage {
    /// Stage 1, L2L: LiDAR encoder + decoder define the latent space.
    Lidar,
    /// Stage 2, R2L / S2L: a modality encoder aligned to the frozen LiDAR embeddings.
    Cross,
    /// Stage 3: temporal fusion per modality, encoders and decoder frozen.
    Temporal,
    /// The U-Net CNN translator baseline (R2L-/S2L-BASELINE).
    Baseline,
}

impl Stage {
    /// Its name in logs, checkpoints and benchmarks.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Lidar => "stage1-l2l",
            Stage::Cross => "stage2-cross",
            Stage::Temporal => "stage3-temporal",
            Stage::Baseline => "baseline-unet",
        }
    }
}

/// Corpus size and training length.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Scale {
    /// 64 × 64 corpora cut to a few thousand samples; minutes on two CPU cores.
    Quick,
    /// The paper's scale: whole corpora, batch 64.
    Full,
}

/// The stage-2 embedding objective (embedding-loss ablation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EmbeddingLoss {
    /// InfoNCE only.
    InfoNce,
    /// InfoNCE + temporal similarity (the paper's choice).
    InfoNceSim,
    /// InfoNCE with close negatives down-weighted by LiDAR similarity.
    InfoNceModified,
}

/// How the stage-2 latent space is defined (the paper's first experiment).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Latent {
    /// Defined by LiDAR in stage 1; the modality encoder is aligned to it (LiDAR-BIND).
    LidarDefined,
    /// Defined by the modality: its encoder and the LiDAR decoder are trained end to end.
    ModalityDefined,
    /// Defined jointly: LiDAR encoder, modality encoder and decoder trained together.
    Combined,
}

/// How stage 3 combines a window.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TemporalMode {
    /// The temporal fusion convolution (the paper's choice).
    Fusion,
    /// Plain average of the window's embeddings (nothing to train).
    Windowing,
    /// A multi-frame encoder with 3D convolutions (early fusion ablation).
    EarlyFusion,
}

/// Weights of the loss terms.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LossWeights {
    /// Weight of L_sim.
    pub similarity: f64,
    /// Weight of L_T.
    pub transformation: f64,
    /// Weight of occupied pixels in the reconstruction loss.
    pub occupied_pixel: f64,
    /// Weight of the alignment term `1 − cos(e, e_L)` of stages 2 and 3: the cosine between
    /// a translated embedding and its LiDAR embedding, which the decoder reads and Table II
    /// reports, pulled up directly (InfoNCE only ranks it above the batch's negatives). Runs
    /// written before it existed have none (and a weight of 0 is not written, so their
    /// configurations, and the digests `reproduce` takes of them, are unchanged).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub alignment: f64,
    /// Weight of the latent regression of stages 2 and 3, `‖z − z_L‖² / ‖z_L‖²`: the whole
    /// latent the LiDAR decoder reads (direction and norm) pulled towards the LiDAR encoder's,
    /// so that decoded translations stay within what the decoder was trained on. Runs written
    /// before it existed have none (0 is not written, as for `alignment`).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub latent: f64,
    /// Weight of stage 3's reconstruction term: the fused latent decoded by the frozen LiDAR
    /// decoder against the LiDAR heatmap at `t` (stage 1's weighted cross-entropy), the output
    /// the SLAM reads. Runs written before it existed have none (0 is not written).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub reconstruction: f64,
}

/// How the learning rate changes over a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Schedule {
    /// The same rate at every step (runs written before schedules existed).
    Constant,
    /// Linear warm-up over the first [`WARMUP_FRACTION`] of the steps, then a half cosine down
    /// to [`FLOOR_FRACTION`] of the rate at the last step (Loshchilov & Hutter, "SGDR", ICLR
    /// 2017; the warm-up as in Goyal et al. 2017).
    Cosine,
}

/// Share of a run's steps spent warming up under [`Schedule::Cosine`].
pub const WARMUP_FRACTION: f64 = 0.05;
/// The rate at the end of a [`Schedule::Cosine`] run, as a share of the peak.
pub const FLOOR_FRACTION: f64 = 0.05;

fn constant() -> Schedule {
    Schedule::Constant
}

fn is_constant(s: &Schedule) -> bool {
    *s == Schedule::Constant
}

fn is_zero(w: &f64) -> bool {
    *w == 0.0
}

/// A training run's full configuration (written into every checkpoint).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// The stage.
    pub stage: Stage,
    /// The translated modality (stages 2, 3 and the baseline).
    pub modality: Option<Modality>,
    /// Encoder/decoder architecture.
    pub architecture: Architecture,
    /// Stage-2 objective.
    pub loss: EmbeddingLoss,
    /// Stage-2 latent definition.
    pub latent: Latent,
    /// Stage-3 window combination.
    pub temporal: TemporalMode,
    /// Window length N of stage 3.
    pub window: usize,
    /// Corpus size / schedule.
    pub scale: Scale,
    /// Samples kept from the corpus (`None`: all).
    pub max_samples: Option<usize>,
    /// Windows per batch.
    pub batch: usize,
    /// Parts a batch is split into, each computed on its own worker thread on a CPU (the
    /// loss stays the whole batch's: InfoNCE's negatives span every part). Results depend on
    /// this number, not on the machine's cores. Runs written before it existed used one.
    #[serde(default = "one")]
    pub batch_parts: usize,
    /// Optimiser steps.
    pub steps: usize,
    /// Steps per epoch (progress bar, validation, checkpoint).
    pub steps_per_epoch: usize,
    /// Adam learning rate (the peak, under a schedule).
    pub learning_rate: f64,
    /// How the rate changes over the steps (constant is not written: see
    /// [`LossWeights::alignment`]).
    #[serde(default = "constant", skip_serializing_if = "is_constant")]
    pub schedule: Schedule,
    /// InfoNCE temperature τ.
    pub temperature: f64,
    /// Largest displacement L_T considers, pixels.
    pub max_shift_px: usize,
    /// Loss weights.
    pub weights: LossWeights,
    /// Seed of initialisation and batch sampling.
    pub seed: u64,
}

fn one() -> usize {
    1
}

/// Batch parts of a new run: one per core of the two-core machine the defaults are sized for.
pub const BATCH_PARTS: usize = 2;

/// Names `--variant` accepts, with what each selects.
pub const VARIANTS: &[(&str, &str)] = &[
    (
        "spatial",
        "updated convolution-first encoder/decoder (default)",
    ),
    (
        "vit",
        "original LiDAR-BIND ViT patches + fully-connected layers",
    ),
    (
        "info-nce-sim",
        "stage 2: InfoNCE + temporal similarity (default)",
    ),
    ("info-nce", "stage 2: InfoNCE only"),
    (
        "info-nce-modified",
        "stage 2: InfoNCE with close negatives down-weighted",
    ),
    (
        "latent-lidar",
        "stage 2: LiDAR-defined latent space (default)",
    ),
    (
        "latent-modality",
        "stage 2: latent defined by the modality (encoder + decoder end to end)",
    ),
    (
        "latent-combined",
        "stage 2: latent defined by LiDAR and the modality together",
    ),
    ("fusion", "stage 3: temporal fusion convolution (default)"),
    ("windowing", "stage 3: plain average over the window"),
    (
        "early-fusion",
        "stage 3: multi-frame encoder with 3D convolutions",
    ),
    ("window-3", "stage 3: window of 3"),
    ("window-5", "stage 3: window of 5 (default)"),
    ("window-7", "stage 3: window of 7"),
];

impl TrainConfig {
    /// The defaults of `stage` at `scale`.
    pub fn new(stage: Stage, modality: Option<Modality>, scale: Scale, seed: u64) -> Self {
        let (max_samples, batch, steps, steps_per_epoch) = match (scale, stage) {
            (Scale::Quick, Stage::Lidar) => (Some(3_200), 16, 500, 100),
            (Scale::Quick, Stage::Cross) => (Some(3_000), 32, 300, 100),
            (Scale::Quick, Stage::Temporal) => (Some(3_000), 16, 200, 50),
            (Scale::Quick, Stage::Baseline) => (Some(3_000), 16, 300, 100),
            (Scale::Full, _) => (None, 64, 20_000, 500),
        };
        TrainConfig {
            stage,
            modality,
            architecture: Architecture::Spatial,
            loss: EmbeddingLoss::InfoNceSim,
            latent: Latent::LidarDefined,
            temporal: TemporalMode::Fusion,
            window: 5,
            scale,
            max_samples,
            batch,
            batch_parts: BATCH_PARTS,
            steps,
            steps_per_epoch,
            learning_rate: 1e-3,
            schedule: Schedule::Constant,
            temperature: 0.07,
            max_shift_px: 6,
            weights: LossWeights {
                similarity: 1.0,
                transformation: 1.0,
                occupied_pixel: 20.0,
                alignment: 0.0,
                // Stages 2 and 3 regress the LiDAR latent (docs/translators.md: eval cosine
                // 0.14 → 0.83 for R2L, 0.19 → 0.86 for R2L-T, and decodable heatmaps).
                latent: match stage {
                    Stage::Cross | Stage::Temporal => 1.0,
                    Stage::Lidar | Stage::Baseline => 0.0,
                },
                // Stage 3 also reconstructs the LiDAR heatmap through the frozen decoder
                // (docs/translators.md: R2L-T cosine 0.86 → 0.92, PSNR 13.6 → 17.4 dB, FVMD
                // 8,015 → 5,171 on the flat world).
                reconstruction: if stage == Stage::Temporal { 1.0 } else { 0.0 },
            },
            seed,
        }
    }

    /// Applies one variant by name ([`VARIANTS`]).
    pub fn apply_variant(&mut self, name: &str) -> Result<(), FieldError> {
        match name {
            "spatial" => self.architecture = Architecture::Spatial,
            "vit" => self.architecture = Architecture::Vit,
            "info-nce-sim" => self.loss = EmbeddingLoss::InfoNceSim,
            "info-nce" => self.loss = EmbeddingLoss::InfoNce,
            "info-nce-modified" => self.loss = EmbeddingLoss::InfoNceModified,
            "latent-lidar" => self.latent = Latent::LidarDefined,
            "latent-modality" => self.latent = Latent::ModalityDefined,
            "latent-combined" => self.latent = Latent::Combined,
            "fusion" => self.temporal = TemporalMode::Fusion,
            "windowing" => self.temporal = TemporalMode::Windowing,
            "early-fusion" => self.temporal = TemporalMode::EarlyFusion,
            "window-3" => self.window = 3,
            "window-5" => self.window = 5,
            "window-7" => self.window = 7,
            other => {
                let known: Vec<&str> = VARIANTS.iter().map(|(n, _)| *n).collect();
                return Err(FieldError::new(
                    "variant",
                    format!("unknown variant \"{other}\" (known: {})", known.join(", ")),
                ));
            }
        }
        Ok(())
    }

    /// Checks the combination; the error names the offending field.
    pub fn validate(&self) -> Result<(), FieldError> {
        match (self.stage, self.modality) {
            (Stage::Lidar, Some(m)) if m != Modality::Lidar => {
                return Err(FieldError::new("modality", "stage 1 trains on LiDAR only"));
            }
            (Stage::Cross | Stage::Temporal | Stage::Baseline, None | Some(Modality::Lidar)) => {
                return Err(FieldError::new(
                    "modality",
                    format!("radar or sonar is required for {}", self.stage.name()),
                ));
            }
            _ => {}
        }
        if self.batch < 2 {
            return Err(FieldError::new(
                "batch",
                "InfoNCE needs at least 2 samples per batch",
            ));
        }
        if self.batch_parts == 0 || self.batch_parts > self.batch {
            return Err(FieldError::new(
                "batch_parts",
                format!(
                    "must be between 1 and the batch ({}), not {}",
                    self.batch, self.batch_parts
                ),
            ));
        }
        if self.steps == 0 {
            return Err(FieldError::new("steps", "must be positive"));
        }
        if self.steps_per_epoch == 0 {
            return Err(FieldError::new("steps_per_epoch", "must be positive"));
        }
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            return Err(FieldError::new("learning_rate", "must be positive"));
        }
        if !(self.temperature > 0.0 && self.temperature.is_finite()) {
            return Err(FieldError::new("temperature", "must be positive"));
        }
        if self.window < 2 {
            return Err(FieldError::new("window", "must be at least 2"));
        }
        let w = &self.weights;
        for (name, value) in [
            ("weights.similarity", w.similarity),
            ("weights.transformation", w.transformation),
            ("weights.occupied_pixel", w.occupied_pixel),
            ("weights.alignment", w.alignment),
            ("weights.latent", w.latent),
            ("weights.reconstruction", w.reconstruction),
        ] {
            if !(value >= 0.0 && value.is_finite()) {
                return Err(FieldError::new(name, "must be a finite weight ≥ 0"));
            }
        }
        Ok(())
    }

    /// This configuration with `KEY=VALUE` assignments applied in order (`--set`): `KEY` a
    /// field path (`learning_rate`, `weights.alignment`), `VALUE` JSON (`3e-4`, `null`,
    /// `"cosine"`) or a bare word taken as a string (`cosine`). The result is validated.
    pub fn with_overrides(&self, assignments: &[String]) -> Result<TrainConfig, FieldError> {
        let config = sim::field::with_overrides(self, assignments)?;
        config.validate()?;
        Ok(config)
    }

    /// The learning rate of optimiser step `step` (0-based) of [`Self::steps`].
    pub fn learning_rate_at(&self, step: usize) -> f64 {
        match self.schedule {
            Schedule::Constant => self.learning_rate,
            Schedule::Cosine => {
                let warmup = ((self.steps as f64 * WARMUP_FRACTION).round() as usize).max(1);
                if step < warmup {
                    return self.learning_rate * (step + 1) as f64 / warmup as f64;
                }
                let span = (self.steps - warmup).max(1) as f64;
                let progress = ((step - warmup) as f64 / span).min(1.0);
                let cosine = 0.5 * (1.0 + (std::f64::consts::PI * progress).cos());
                self.learning_rate * (FLOOR_FRACTION + (1.0 - FLOOR_FRACTION) * cosine)
            }
        }
    }

    /// Consecutive frames each training window holds: two for the temporal-similarity pair,
    /// `N + 1` in stage 3 (two overlapping windows of `N` give fused `e_t` and `e_{t−1}`).
    pub fn window_frames(&self) -> usize {
        match self.stage {
            Stage::Temporal => self.window + 1,
            _ => 2,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cosine_schedule_warms_up_peaks_and_decays_to_its_floor() {
        let mut c = TrainConfig::new(Stage::Cross, Some(Modality::Radar), Scale::Quick, 1);
        c.steps = 1_000;
        assert_eq!(c.learning_rate_at(0), c.learning_rate);
        c.schedule = Schedule::Cosine;
        // 50 warm-up steps: 1/50 of the rate first, the whole rate at step 49 and 50.
        assert!((c.learning_rate_at(0) - c.learning_rate / 50.0).abs() < 1e-15);
        assert!((c.learning_rate_at(49) - c.learning_rate).abs() < 1e-15);
        assert!((c.learning_rate_at(50) - c.learning_rate).abs() < 1e-15);
        // Halfway through the decay: the mean of peak and floor.
        let mid = c.learning_rate * (1.0 + FLOOR_FRACTION) / 2.0;
        assert!((c.learning_rate_at(525) - mid).abs() < 1e-12);
        let last = c.learning_rate_at(999);
        assert!(
            (last - c.learning_rate * FLOOR_FRACTION).abs() < 1e-7,
            "{last}"
        );
        let rates: Vec<f64> = (50..1_000).map(|k| c.learning_rate_at(k)).collect();
        assert!(
            rates.windows(2).all(|w| w[1] <= w[0]),
            "decays monotonically"
        );
    }

    #[test]
    fn overrides_set_nested_fields_and_name_what_is_wrong() {
        let c = TrainConfig::new(Stage::Cross, Some(Modality::Radar), Scale::Quick, 1);
        let set =
            |a: &[&str]| c.with_overrides(&a.iter().map(|s| s.to_string()).collect::<Vec<_>>());
        let d = set(&[
            "schedule=cosine",
            "weights.alignment=0.5",
            "max_samples=null",
        ])
        .expect("valid overrides");
        assert_eq!(d.schedule, Schedule::Cosine);
        assert_eq!(d.weights.alignment, 0.5);
        assert_eq!(d.max_samples, None);
        assert_eq!(d.weights.similarity, c.weights.similarity);
        let err = set(&["weights.alignmnt=1"]).expect_err("typo");
        assert_eq!(err.field, "weights.alignmnt");
        assert!(
            err.message.contains("unknown field `alignmnt`"),
            "{}",
            err.message
        );
        assert_eq!(
            set(&["wieghts.latent=1"]).expect_err("typo").field,
            "wieghts.latent"
        );
        // A field at its default (not serialised) can still be set.
        let lidar = TrainConfig::new(Stage::Lidar, None, Scale::Quick, 1);
        let set_lidar = lidar
            .with_overrides(&["weights.latent=2".to_string()])
            .expect("settable");
        assert_eq!(set_lidar.weights.latent, 2.0);
        assert_eq!(
            set(&["weights.alignment=-1"]).expect_err("negative").field,
            "weights.alignment"
        );
        assert_eq!(set(&["steps=0"]).expect_err("no steps").field, "steps");
        assert!(set(&["schedule=linear"]).is_err(), "unknown schedule");
        assert_eq!(set(&["steps"]).expect_err("no value").field, "steps");
    }

    #[test]
    fn runs_written_before_schedules_and_alignment_read_as_constant_and_none() {
        let c = TrainConfig::new(Stage::Cross, Some(Modality::Radar), Scale::Quick, 1);
        let mut v = serde_json::to_value(&c).expect("json");
        let fields = v.as_object_mut().expect("object");
        assert!(!fields.contains_key("schedule"), "constant is not written");
        let weights = fields["weights"].as_object_mut().expect("weights");
        assert!(!weights.contains_key("alignment"), "0 is not written");
        weights.remove("latent");
        let old: TrainConfig = serde_json::from_value(v).expect("old run reads");
        assert_eq!(old.schedule, Schedule::Constant);
        assert_eq!(old.weights.alignment, 0.0);
        assert_eq!(old.weights.latent, 0.0);
    }

    #[test]
    fn variants_apply_and_unknown_ones_are_named() {
        let mut c = TrainConfig::new(Stage::Cross, Some(Modality::Radar), Scale::Quick, 1);
        for (name, _) in VARIANTS {
            c.apply_variant(name).expect("listed variants apply");
        }
        assert_eq!(c.window, 7);
        let err = c
            .apply_variant("transformer-xl")
            .expect_err("unknown")
            .to_string();
        assert!(
            err.contains("transformer-xl") && err.contains("window-7"),
            "{err}"
        );
    }

    #[test]
    fn stage_and_modality_must_agree() {
        let c = TrainConfig::new(Stage::Cross, None, Scale::Quick, 1);
        assert!(c.validate().expect_err("no modality").field == "modality");
        let c = TrainConfig::new(Stage::Lidar, Some(Modality::Sonar), Scale::Quick, 1);
        assert!(c.validate().is_err());
        let c = TrainConfig::new(Stage::Temporal, Some(Modality::Sonar), Scale::Quick, 1);
        c.validate().expect("valid");
        assert_eq!(c.window_frames(), 6);
    }
}
