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
    /// Adam learning rate.
    pub learning_rate: f64,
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
            temperature: 0.07,
            max_shift_px: 6,
            weights: LossWeights {
                similarity: 1.0,
                transformation: 1.0,
                occupied_pixel: 20.0,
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
        Ok(())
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
