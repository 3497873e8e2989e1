//! The loss of a batch of windows, per stage (the paper's §III losses, in `crate::losses`).
//!
//! A batch may be computed in parts (one per worker thread, `parallel`): every term but
//! InfoNCE is a mean over windows (or over pixel weights), so a part reports its mean and
//! the weight of what it averaged, and the batch's term is the weighted mean of the parts'.
//! InfoNCE compares every window with every other (in-batch negatives), so a part reports the
//! embeddings it enters with (`shared`), and [`batch_terms`] computes it on the whole batch's.

use super::frozen::FrozenLatents;
use super::stage_nets::{CrossLatent, Fusion, StageNets};
use crate::config::{EmbeddingLoss, Latent, Stage, TrainConfig};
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

/// A term that adds over windows: its mean over a part of the batch, and the weight of that
/// part (windows, or the sum of the reconstruction's pixel weights).
pub(crate) struct Term {
    pub name: &'static str,
    /// Its weight in the total loss.
    pub weight: f64,
    pub mean: Tensor<1>,
    pub count: f64,
}

/// The loss of one part of a batch: the terms that add over windows, and the embeddings the
/// batch-wide terms compare across all parts (in the order [`batch_terms`] takes them).
pub(crate) struct PartLoss {
    pub local: Vec<Term>,
    pub shared: Vec<Tensor<2>>,
}

/// One batch part: the LiDAR frames of its windows and what the loss functions share.
struct Batch<'a> {
    config: &'a TrainConfig,
    corpus: &'a Corpus,
    starts: &'a [WindowStart],
    device: &'a Device,
    /// The frozen encoders' latents, where the run caches them.
    frozen: &'a FrozenLatents,
    /// `[b, len, r, c]` LiDAR frames of every window.
    lidar: Tensor<4>,
}

impl Batch<'_> {
    /// Windows in the part.
    fn size(&self) -> usize {
        self.starts.len()
    }

    /// A term averaged over the part's windows.
    fn per_window(&self, name: &'static str, weight: f64, mean: Tensor<1>) -> Term {
        Term {
            name,
            weight,
            mean,
            count: self.size() as f64,
        }
    }

    /// The reconstruction loss, weighted per pixel.
    fn reconstruction(&self, name: &'static str, logits: Tensor<4>, target: Tensor<4>) -> Term {
        let w = self.config.weights.occupied_pixel;
        let (mean, count) = losses::reconstruction_weighted(logits, target, w);
        Term {
            name,
            weight: 1.0,
            mean,
            count,
        }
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

/// The loss of the windows starting at `starts`, a part of a batch, for the stage `nets` was
/// built for; the frozen encoders' latents come from `frozen` where it has them, else from
/// the encoders.
pub(crate) fn part_loss(
    config: &TrainConfig,
    nets: &StageNets<'_>,
    frozen: &FrozenLatents,
    corpus: &Corpus,
    starts: &[WindowStart],
    device: &Device,
) -> PartLoss {
    let batch = Batch {
        config,
        corpus,
        starts,
        device,
        frozen,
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
            let source = batch.frames(*modality);
            let rec = batch.reconstruction(
                "reconstruction",
                unet.forward(Batch::both(&source)),
                Batch::both(&batch.lidar),
            );
            PartLoss {
                local: vec![rec],
                shared: Vec::new(),
            }
        }
    }
}

/// The batch-wide terms (name, weight in the total, value) of `config`'s stage on the whole
/// batch's shared embeddings, the parts' concatenated in order.
pub(crate) fn batch_terms(
    config: &TrainConfig,
    shared: Vec<Tensor<2>>,
) -> Vec<(&'static str, f64, Tensor<1>)> {
    let [queries, keys] = match <[Tensor<2>; 2]>::try_from(shared) {
        Ok(pair) => pair,
        Err(_) => return Vec::new(),
    };
    let nce = match (config.stage, config.loss) {
        (Stage::Cross, EmbeddingLoss::InfoNceModified) => {
            losses::info_nce_modified(queries, keys.clone(), keys.detach(), config.temperature)
        }
        _ => losses::info_nce(queries, keys, config.temperature),
    };
    vec![("info_nce", 1.0, nce)]
}

/// The loss of a batch from its parts, all on this thread (one graph, so `total` back-
/// propagates through every part).
pub(crate) fn combine(config: &TrainConfig, parts: Vec<PartLoss>, device: &Device) -> StepLoss {
    let mut shared: Vec<Vec<Tensor<2>>> = Vec::new();
    let mut locals: Vec<Vec<Term>> = Vec::new();
    for part in parts {
        for (k, e) in part.shared.into_iter().enumerate() {
            if shared.len() <= k {
                shared.push(Vec::new());
            }
            shared[k].push(e);
        }
        locals.push(part.local);
    }
    let shared: Vec<Tensor<2>> = shared.into_iter().map(|e| Tensor::cat(e, 0)).collect();
    let mut weighted: Vec<(&'static str, f64, Tensor<1>)> = batch_terms(config, shared);
    for (name, weight, value) in local_means(locals) {
        weighted.push((name, weight, value));
    }
    let mut total: Option<Tensor<1>> = None;
    let mut terms = Vec::new();
    for (name, weight, value) in weighted {
        let contribution = if weight == 1.0 {
            value.clone()
        } else {
            value.clone() * weight
        };
        total = Some(match total {
            Some(t) => t + contribution,
            None => contribution,
        });
        terms.push((name, value));
    }
    StepLoss {
        total: total.unwrap_or_else(|| Tensor::zeros([1], device)),
        terms,
    }
}

/// Each local term over the whole batch: the parts' means weighted by their counts (a single
/// part's mean as it is).
fn local_means(parts: Vec<Vec<Term>>) -> Vec<(&'static str, f64, Tensor<1>)> {
    let mut parts = parts.into_iter();
    let Some(first) = parts.next() else {
        return Vec::new();
    };
    let rest: Vec<Vec<Term>> = parts.collect();
    if rest.is_empty() {
        return first
            .into_iter()
            .map(|t| (t.name, t.weight, t.mean))
            .collect();
    }
    first
        .into_iter()
        .enumerate()
        .map(|(k, t)| {
            let mut count = t.count;
            let mut sum = t.mean * t.count;
            for part in &rest {
                sum = sum + part[k].mean.clone() * part[k].count;
                count += part[k].count;
            }
            (t.name, t.weight, sum / count)
        })
        .collect()
}

/// Stage 1: L_rec of the LiDAR autoencoder + λ_sim L_sim of consecutive embeddings.
fn lidar_loss(
    batch: &Batch<'_>,
    encoder: &crate::nets::Encoder,
    decoder: &crate::nets::Decoder,
) -> PartLoss {
    let w = &batch.config.weights;
    let x = Batch::both(&batch.lidar);
    let z = encoder.forward(x.clone());
    let rec = batch.reconstruction("reconstruction", decoder.forward(z.clone()), x);
    let (prev, now) = batch.halves(embedding(z));
    let sim = losses::temporal_similarity(now, prev);
    PartLoss {
        local: vec![rec, batch.per_window("similarity", w.similarity, sim)],
        shared: Vec::new(),
    }
}

/// Stage 2: the modality encoder aligned to LiDAR (InfoNCE), or trained through a decoder,
/// per the latent-space variant; + λ_sim L_sim with `info-nce-sim`.
fn cross_loss(
    batch: &Batch<'_>,
    m: Modality,
    encoder: &crate::nets::Encoder,
    latent: &CrossLatent<'_>,
) -> PartLoss {
    let config = batch.config;
    let w = &config.weights;
    let source = batch.frames(m);
    let z = encoder.forward(Batch::both(&source));
    let (prev, now) = batch.halves(embedding(z.clone()));
    let x_l = Batch::both(&batch.lidar);
    let mut local = Vec::new();
    let mut shared = Vec::new();
    match latent {
        CrossLatent::LidarDefined { lidar } | CrossLatent::Combined { lidar, .. } => {
            let cached = match latent {
                CrossLatent::LidarDefined { .. } => {
                    batch.frozen.lidar(batch.starts, 1, batch.device)
                }
                _ => None,
            };
            let (l_now, z_l) = match cached {
                Some(z_now) => (embedding(z_now), None),
                None => {
                    let z_l = lidar.forward(x_l.clone());
                    let z_l = if config.latent == Latent::LidarDefined {
                        z_l.detach()
                    } else {
                        z_l
                    };
                    (batch.halves(embedding(z_l.clone())).1, Some(z_l))
                }
            };
            push_latent_terms(batch, &mut local, &now, &l_now);
            shared = vec![now.clone(), l_now];
            if let (CrossLatent::Combined { decoder, .. }, Some(z_l)) = (latent, z_l) {
                local.push(batch.reconstruction(
                    "reconstruction_lidar",
                    decoder.forward(z_l),
                    x_l.clone(),
                ));
                local.push(batch.reconstruction("reconstruction", decoder.forward(z), x_l));
            }
        }
        CrossLatent::ModalityDefined { decoder } => {
            local.push(batch.reconstruction("reconstruction", decoder.forward(z), x_l));
        }
    }
    if config.loss == EmbeddingLoss::InfoNceSim {
        let sim = losses::temporal_similarity(now, prev);
        local.push(batch.per_window("similarity", w.similarity, sim));
    }
    PartLoss { local, shared }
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
) -> PartLoss {
    let config = batch.config;
    let w = &config.weights;
    let n = config.window;
    let b = batch.size();
    let len = config.window_frames();
    let [rows, cols] = batch.corpus.shape();
    // Fused latents of the windows ending at t−1 (frames 0..n) and t (frames 1..=n).
    let (fused_prev, fused_now) = match fusion {
        Fusion::Early(early) => {
            let source = batch.frames(m);
            (
                early.forward(source.clone().narrow(1, 0, n)),
                early.forward(source.narrow(1, 1, n)),
            )
        }
        Fusion::Module { encoder, .. } | Fusion::Windowing { encoder } => {
            let z = batch
                .frozen
                .source(batch.starts, len, batch.device)
                .unwrap_or_else(|| {
                    let flat = batch.frames(m).reshape([b * len, 1, rows, cols]);
                    let z = encoder.forward(flat).detach();
                    let [_, c, h, wd] = z.dims();
                    z.reshape([b, len, c, h, wd])
                });
            let fuse = |x: Tensor<5>| match fusion {
                Fusion::Module { module, .. } => module.forward(x),
                _ => windowing(x),
            };
            (fuse(z.clone().narrow(1, 0, n)), fuse(z.narrow(1, 1, n)))
        }
    };
    let l_prev = frame(&batch.lidar, n - 1);
    let l_now = frame(&batch.lidar, n);
    let z_l = batch
        .frozen
        .lidar(batch.starts, n, batch.device)
        .unwrap_or_else(|| lidar.forward(l_now.clone()));
    let e_l = embedding(z_l).detach();
    let e_now = embedding(fused_now.clone());
    let sim = losses::temporal_similarity(e_now.clone(), embedding(fused_prev.clone()));
    let logits_now = decoder.forward(fused_now);
    let p_now = sigmoid(logits_now.clone());
    let p_prev = sigmoid(decoder.forward(fused_prev));
    let reconstruction = (w.reconstruction > 0.0).then(|| Term {
        weight: w.reconstruction,
        ..batch.reconstruction("reconstruction", logits_now, l_now.clone())
    });
    let lt = losses::transformation_consistency(p_now, p_prev, l_now, l_prev, config.max_shift_px);
    let mut local = vec![
        batch.per_window("similarity", w.similarity, sim),
        batch.per_window("transformation", w.transformation, lt),
    ];
    local.extend(reconstruction);
    push_latent_terms(batch, &mut local, &e_now, &e_l);
    PartLoss {
        local,
        shared: vec![e_now, e_l],
    }
}

/// The terms that pull translated embeddings `e` towards their LiDAR embeddings `e_lidar`
/// (both `[batch, dim]`), those whose weights are set: alignment `1 − cos(e, e_L)` and
/// latent regression `‖e − e_L‖² / ‖e_L‖²`, each averaged over the batch.
fn push_latent_terms(batch: &Batch<'_>, local: &mut Vec<Term>, e: &Tensor<2>, e_lidar: &Tensor<2>) {
    let w = &batch.config.weights;
    if w.alignment > 0.0 {
        let align = losses::alignment(e.clone(), e_lidar.clone());
        local.push(batch.per_window("alignment", w.alignment, align));
    }
    if w.latent > 0.0 {
        let regression = losses::latent_regression(e.clone(), e_lidar.clone());
        local.push(batch.per_window("latent", w.latent, regression));
    }
}
