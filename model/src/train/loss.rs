//! The loss of one batch of windows, per stage (the paper's §III losses, in `crate::losses`).

use super::stage_nets::{CrossLatent, Fusion, StageNets};
use crate::config::{EmbeddingLoss, Latent, TrainConfig};
use crate::data::{Corpus, WindowStart, frame};
use crate::losses;
use crate::nets::{embedding, windowing};
use burn::tensor::activation::sigmoid;
use burn::tensor::{Device, Tensor};
use sensors::Modality;

/// The loss of one batch and its named terms.
pub(crate) struct StepLoss {
    /// What the optimiser minimises.
    pub total: Tensor<1>,
    /// Each term, unweighted, for the logs.
    pub terms: Vec<(&'static str, Tensor<1>)>,
}

/// One batch: the LiDAR frames of the windows and what the loss functions share.
struct Batch<'a> {
    config: &'a TrainConfig,
    corpus: &'a Corpus,
    starts: &'a [WindowStart],
    device: &'a Device,
    /// `[b, len, r, c]` LiDAR frames of every window.
    lidar: Tensor<4>,
}

impl Batch<'_> {
    /// Windows in the batch.
    fn size(&self) -> usize {
        self.starts.len()
    }

    /// `[b, len, r, c]` frames of modality `m`.
    fn frames(&self, m: Modality) -> Tensor<4> {
        self.corpus
            .batch(m, self.starts, self.config.window_frames(), self.device)
    }

    /// `[b, 2, r, c]` → `[2b, 1, r, c]`: frame t−1 of every window, then frame t.
    fn both(x: &Tensor<4>) -> Tensor<4> {
        Tensor::cat(vec![frame(x, 0), frame(x, 1)], 0)
    }

    /// `[2b, d]` → the t−1 half and the t half.
    fn halves(&self, e: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let b = self.size();
        (e.clone().narrow(0, 0, b), e.narrow(0, b, b))
    }
}

/// The loss of the windows starting at `starts` for the stage `nets` was built for.
pub(crate) fn batch_loss(
    config: &TrainConfig,
    nets: &StageNets<'_>,
    corpus: &Corpus,
    starts: &[WindowStart],
    device: &Device,
) -> StepLoss {
    let batch = Batch {
        config,
        corpus,
        starts,
        device,
        lidar: corpus.batch(Modality::Lidar, starts, config.window_frames(), device),
    };
    match nets {
        StageNets::Lidar { encoder, decoder } => lidar_loss(&batch, encoder, decoder),
        StageNets::Cross {
            modality,
            encoder,
            latent,
        } => cross_loss(&batch, *modality, encoder, latent),
        StageNets::Temporal {
            modality,
            lidar,
            decoder,
            fusion,
        } => temporal_loss(&batch, *modality, lidar, decoder, fusion),
        StageNets::Baseline { modality, unet } => {
            let w = &config.weights;
            let source = batch.frames(*modality);
            let rec = losses::reconstruction(
                unet.forward(Batch::both(&source)),
                Batch::both(&batch.lidar),
                w.occupied_pixel,
            );
            StepLoss {
                total: rec.clone(),
                terms: vec![("reconstruction", rec)],
            }
        }
    }
}

/// Stage 1: L_rec of the LiDAR autoencoder + λ_sim L_sim of consecutive embeddings.
fn lidar_loss(
    batch: &Batch<'_>,
    encoder: &crate::nets::Encoder,
    decoder: &crate::nets::Decoder,
) -> StepLoss {
    let w = &batch.config.weights;
    let x = Batch::both(&batch.lidar);
    let z = encoder.forward(x.clone());
    let rec = losses::reconstruction(decoder.forward(z.clone()), x, w.occupied_pixel);
    let (prev, now) = batch.halves(embedding(z));
    let sim = losses::temporal_similarity(now, prev);
    StepLoss {
        total: rec.clone() + sim.clone() * w.similarity,
        terms: vec![("reconstruction", rec), ("similarity", sim)],
    }
}

/// Stage 2: the modality encoder aligned to LiDAR (InfoNCE), or trained through a decoder,
/// per the latent-space variant; + λ_sim L_sim with `info-nce-sim`.
fn cross_loss(
    batch: &Batch<'_>,
    m: Modality,
    encoder: &crate::nets::Encoder,
    latent: &CrossLatent<'_>,
) -> StepLoss {
    let config = batch.config;
    let w = &config.weights;
    let source = batch.frames(m);
    let z = encoder.forward(Batch::both(&source));
    let (prev, now) = batch.halves(embedding(z.clone()));
    let x_l = Batch::both(&batch.lidar);
    let mut terms = Vec::new();
    let mut total = Tensor::<1>::zeros([1], batch.device);
    match latent {
        CrossLatent::LidarDefined { lidar } | CrossLatent::Combined { lidar, .. } => {
            let z_l = lidar.forward(x_l.clone());
            let z_l = if config.latent == Latent::LidarDefined {
                z_l.detach()
            } else {
                z_l
            };
            let (_, l_now) = batch.halves(embedding(z_l.clone()));
            let nce = match config.loss {
                EmbeddingLoss::InfoNceModified => losses::info_nce_modified(
                    now.clone(),
                    l_now.clone(),
                    l_now.clone().detach(),
                    config.temperature,
                ),
                _ => losses::info_nce(now.clone(), l_now, config.temperature),
            };
            total = total + nce.clone();
            terms.push(("info_nce", nce));
            if let CrossLatent::Combined { decoder, .. } = latent {
                let rec_l =
                    losses::reconstruction(decoder.forward(z_l), x_l.clone(), w.occupied_pixel);
                let rec_m = losses::reconstruction(decoder.forward(z), x_l, w.occupied_pixel);
                total = total + rec_l.clone() + rec_m.clone();
                terms.push(("reconstruction_lidar", rec_l));
                terms.push(("reconstruction", rec_m));
            }
        }
        CrossLatent::ModalityDefined { decoder } => {
            let rec = losses::reconstruction(decoder.forward(z), x_l, w.occupied_pixel);
            total = total + rec.clone();
            terms.push(("reconstruction", rec));
        }
    }
    if config.loss == EmbeddingLoss::InfoNceSim {
        let sim = losses::temporal_similarity(now, prev);
        total = total + sim.clone() * w.similarity;
        terms.push(("similarity", sim));
    }
    StepLoss { total, terms }
}

/// Stage 3: the fused latents of the windows ending at t−1 and t, aligned to LiDAR
/// (InfoNCE), similar to each other (L_sim), and decoded into heatmaps that move as the
/// LiDAR frames do (L_T, through the frozen decoder).
fn temporal_loss(
    batch: &Batch<'_>,
    m: Modality,
    lidar: &crate::nets::Encoder,
    decoder: &crate::nets::Decoder,
    fusion: &Fusion<'_>,
) -> StepLoss {
    let config = batch.config;
    let w = &config.weights;
    let n = config.window;
    let b = batch.size();
    let len = config.window_frames();
    let [rows, cols] = batch.corpus.shape();
    let source = batch.frames(m);
    // Fused latents of the windows ending at t−1 (frames 0..n) and t (frames 1..=n).
    let (fused_prev, fused_now) = match fusion {
        Fusion::Early(early) => (
            early.forward(source.clone().narrow(1, 0, n)),
            early.forward(source.narrow(1, 1, n)),
        ),
        Fusion::Module { encoder, .. } | Fusion::Windowing { encoder } => {
            let flat = source.reshape([b * len, 1, rows, cols]);
            let z = encoder.forward(flat).detach();
            let [_, c, h, wd] = z.dims();
            let z = z.reshape([b, len, c, h, wd]);
            let fuse = |x: Tensor<5>| match fusion {
                Fusion::Module { module, .. } => module.forward(x),
                _ => windowing(x),
            };
            (fuse(z.clone().narrow(1, 0, n)), fuse(z.narrow(1, 1, n)))
        }
    };
    let l_prev = frame(&batch.lidar, n - 1);
    let l_now = frame(&batch.lidar, n);
    let e_l = embedding(lidar.forward(l_now.clone())).detach();
    let e_now = embedding(fused_now.clone());
    let nce = losses::info_nce(e_now.clone(), e_l, config.temperature);
    let sim = losses::temporal_similarity(e_now, embedding(fused_prev.clone()));
    let p_now = sigmoid(decoder.forward(fused_now));
    let p_prev = sigmoid(decoder.forward(fused_prev));
    let lt = losses::transformation_consistency(p_now, p_prev, l_now, l_prev, config.max_shift_px);
    StepLoss {
        total: nce.clone() + sim.clone() * w.similarity + lt.clone() * w.transformation,
        terms: vec![
            ("info_nce", nce),
            ("similarity", sim),
            ("transformation", lt),
        ],
    }
}
