//! Latents of the frozen encoders, computed once per run instead of once per step.
//!
//! A frozen encoder sees the same frames every epoch and its weights never change, so its
//! latent of a corpus frame is a constant of the run: stage 2 (LiDAR-defined latent) aligns
//! to the frozen LiDAR encoder's latents, stage 3 fuses the frozen modality encoder's latents
//! and aligns them to LiDAR's. Encoding every frame once, in inference batches, replaces the
//! per-step forward passes of those encoders — which in stage 3 are most of a step (`N + 1`
//! modality frames per window) — by a lookup. Nothing trainable reads these values, so the
//! gradients are those of the per-step computation.

use super::stage_nets::{CrossLatent, Fusion, StageNets};
use crate::data::{Corpus, WindowStart};
use crate::nets::{Encoder, LATENT_CHANNELS, TOKEN_SIDE};
use crate::predict::encode_frames;
use burn::tensor::{Device, Tensor, TensorData};
use sensors::Modality;

/// Values of one latent, `LATENT_CHANNELS × 8 × 8`.
const LATENT: usize = LATENT_CHANNELS * TOKEN_SIDE * TOKEN_SIDE;

/// One frozen encoder's latent of every sample of every sequence.
struct Encoded {
    /// Per sequence, `samples × LATENT`, sample-major.
    per_sequence: Vec<Vec<f32>>,
}

impl Encoded {
    fn new(encoder: &Encoder, m: Modality, corpus: &Corpus, device: &Device) -> Self {
        let shape = corpus.shape();
        Encoded {
            per_sequence: corpus
                .sequences
                .iter()
                .map(|seq| encode_frames(encoder, seq, m, shape, device))
                .collect(),
        }
    }

    /// Latents of samples `[start + offset, start + offset + len)` of every window, as
    /// `[b, len, C, 8, 8]`.
    fn window(
        &self,
        starts: &[WindowStart],
        offset: usize,
        len: usize,
        device: &Device,
    ) -> Tensor<5> {
        let mut values = Vec::with_capacity(starts.len() * len * LATENT);
        for s in starts {
            let first = (s.sample + offset) * LATENT;
            values.extend_from_slice(&self.per_sequence[s.sequence][first..first + len * LATENT]);
        }
        Tensor::from_data(
            TensorData::new(
                values,
                [starts.len(), len, LATENT_CHANNELS, TOKEN_SIDE, TOKEN_SIDE],
            ),
            device,
        )
    }

    /// Latents of sample `start + offset` of every window, `[b, C, 8, 8]`.
    fn frame(&self, starts: &[WindowStart], offset: usize, device: &Device) -> Tensor<4> {
        self.window(starts, offset, 1, device).squeeze_dim(1)
    }
}

/// The frozen latents a stage reads, where its encoders are frozen.
pub(crate) struct FrozenLatents {
    /// The frozen LiDAR encoder's (stage 2 LiDAR-defined, stage 3).
    lidar: Option<Encoded>,
    /// The frozen modality encoder's (stage 3 fusion and windowing).
    source: Option<Encoded>,
}

impl FrozenLatents {
    /// Encodes every frame of `corpus` through the frozen encoders of `nets`.
    pub(crate) fn new(nets: &StageNets<'_>, corpus: &Corpus, device: &Device) -> Self {
        let encode = |encoder: &Encoder, m| Some(Encoded::new(encoder, m, corpus, device));
        match nets {
            StageNets::Cross {
                latent: CrossLatent::LidarDefined { lidar },
                ..
            } => FrozenLatents {
                lidar: encode(lidar, Modality::Lidar),
                source: None,
            },
            StageNets::Temporal {
                modality,
                lidar,
                fusion,
                ..
            } => FrozenLatents {
                lidar: encode(lidar, Modality::Lidar),
                source: match fusion {
                    Fusion::Module { encoder, .. } | Fusion::Windowing { encoder } => {
                        encode(encoder, *modality)
                    }
                    Fusion::Early(_) => None,
                },
            },
            _ => FrozenLatents {
                lidar: None,
                source: None,
            },
        }
    }

    /// Nothing cached: every latent computed by its encoder.
    #[cfg(test)]
    pub(crate) fn none() -> Self {
        FrozenLatents {
            lidar: None,
            source: None,
        }
    }

    /// Whether any encoder's latents are cached.
    #[cfg(test)]
    pub(crate) fn holds_any(&self) -> bool {
        self.lidar.is_some() || self.source.is_some()
    }

    /// The frozen LiDAR latent of sample `offset` of every window, if cached.
    pub(crate) fn lidar(
        &self,
        starts: &[WindowStart],
        offset: usize,
        device: &Device,
    ) -> Option<Tensor<4>> {
        Some(self.lidar.as_ref()?.frame(starts, offset, device))
    }

    /// The frozen modality latents of samples `[0, len)` of every window, if cached.
    pub(crate) fn source(
        &self,
        starts: &[WindowStart],
        len: usize,
        device: &Device,
    ) -> Option<Tensor<5>> {
        Some(self.source.as_ref()?.window(starts, 0, len, device))
    }
}
