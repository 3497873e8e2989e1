//! One optimiser step's loss and gradients, the batch split into parts; on a CPU each part's
//! forward and backward pass runs on its own worker thread.
//!
//! The networks are small: on a CPU most of an operation's time is dispatch, allocation and
//! hand-offs between threads rather than arithmetic, so splitting each operation across the
//! cores (what the backend does alone) leaves them idle much of a step, while independent
//! parts of the batch, each on a single-threaded pool, keep every core busy. Two passes keep
//! the objective that of the whole batch:
//!
//! 1. each worker computes its part's loss ([`part_loss`]) and sends the means and weights of
//!    its local terms and the embeddings InfoNCE compares;
//! 2. this thread computes the batch-wide terms on all parts' embeddings together (every
//!    window still has the whole batch as negatives) and sends each worker the gradient of
//!    those terms with respect to its embeddings and the batch's total weight of every term;
//!    the worker back-propagates `Σ_t λ_t · mean_t · count_t / count_total_t + Σ ⟨e, ∂L/∂e⟩`,
//!    whose gradient is exactly its share of the whole batch's.
//!
//! The parts' gradients are added in part order, so a step depends on the number of parts
//! (`batch_parts` in the configuration), never on the number of cores.

use super::frozen::FrozenLatents;
use super::loss::{PartLoss, batch_terms, combine, part_loss};
use super::stage_nets::{MissingPart, StageNets};
use crate::checkpoint::Bind;
use crate::config::TrainConfig;
use crate::data::{Corpus, WindowStart};
use crate::workers::Workers;
use burn::module::Module;
use burn::optim::{GradientsAccumulator, GradientsParams};
use burn::tensor::{Device, Tensor, TensorData};
use std::sync::mpsc;

/// What a step computed: the terms (unweighted) and the total, and the gradients.
pub(crate) struct StepOutcome {
    pub terms: Vec<(&'static str, f64)>,
    pub total: f64,
    pub grads: GradientsParams,
}

/// What a worker reports after its forward pass.
struct Forward {
    /// Per local term: name, weight in the total, mean over the part, the part's weight.
    local: Vec<(&'static str, f64, f64, f64)>,
    /// The embeddings the batch-wide terms take.
    shared: Vec<TensorData>,
}

/// What a worker needs for its backward pass.
struct Backward {
    /// Per local term, its total weight over the batch.
    counts: Vec<f64>,
    /// Per shared embedding, the batch-wide terms' gradient with respect to it.
    shared_grads: Vec<TensorData>,
}

fn scalar(t: &Tensor<1>) -> f64 {
    t.clone().into_scalar::<f32>() as f64
}

/// `starts` split into `parts` consecutive runs, sizes differing by at most one.
fn split_starts(starts: &[WindowStart], parts: usize) -> Vec<&[WindowStart]> {
    let (base, extra) = (starts.len() / parts, starts.len() % parts);
    let mut out = Vec::with_capacity(parts);
    let mut at = 0;
    for k in 0..parts {
        let n = base + usize::from(k < extra);
        out.push(&starts[at..at + n]);
        at += n;
    }
    out
}

/// What every step of a run shares, and the workers it runs on.
pub(crate) struct Stepper<'a> {
    pub config: &'a TrainConfig,
    pub frozen: &'a Bind,
    pub frozen_latents: &'a FrozenLatents,
    pub corpus: &'a Corpus,
    pub device: &'a Device,
    /// Worker pools, on a CPU with more than one part per batch.
    workers: Option<Workers>,
}

impl<'a> Stepper<'a> {
    pub(crate) fn new(
        config: &'a TrainConfig,
        frozen: &'a Bind,
        frozen_latents: &'a FrozenLatents,
        corpus: &'a Corpus,
        device: &'a Device,
    ) -> Self {
        let cpu = *device == Device::flex();
        Stepper {
            config,
            frozen,
            frozen_latents,
            corpus,
            device,
            workers: (cpu && config.batch_parts > 1).then(|| Workers::new(config.batch_parts)),
        }
    }

    /// The loss and gradients of the batch `starts` for `trainable`: on the workers, or
    /// (another device) the parts one after another in one graph.
    pub(crate) fn step(
        &self,
        trainable: &Bind,
        starts: &[WindowStart],
    ) -> Result<StepOutcome, MissingPart> {
        let (config, device) = (self.config, self.device);
        if let Some(workers) = &self.workers {
            return step(
                config,
                trainable,
                self.frozen,
                self.frozen_latents,
                self.corpus,
                starts,
                device,
                workers,
            );
        }
        let nets = StageNets::of(config, trainable, self.frozen)?;
        let parts = split_starts(starts, config.batch_parts)
            .into_iter()
            .map(|chunk| {
                part_loss(
                    config,
                    &nets,
                    self.frozen_latents,
                    self.corpus,
                    chunk,
                    device,
                )
            })
            .collect();
        let loss = combine(config, parts, device);
        Ok(StepOutcome {
            terms: loss.terms.iter().map(|(n, t)| (*n, scalar(t))).collect(),
            total: scalar(&loss.total),
            grads: GradientsParams::from_grads(loss.total.backward(), trainable),
        })
    }
}

/// One step's loss and gradients for `trainable`, the batch `starts` split across `workers`.
#[allow(clippy::too_many_arguments)]
fn step(
    config: &TrainConfig,
    trainable: &Bind,
    frozen: &Bind,
    frozen_latents: &FrozenLatents,
    corpus: &Corpus,
    starts: &[WindowStart],
    device: &Device,
    workers: &Workers,
) -> Result<StepOutcome, MissingPart> {
    let chunks = split_starts(starts, workers.parts());
    let (forward_tx, forward_rx) = mpsc::channel::<(usize, Result<Forward, MissingPart>)>();
    let (grads_tx, grads_rx) = mpsc::channel::<(usize, GradientsParams)>();
    std::thread::scope(|scope| {
        let mut backward_txs = Vec::with_capacity(chunks.len());
        for (k, (chunk, pool)) in chunks.iter().zip(workers.pools()).enumerate() {
            let (backward_tx, backward_rx) = mpsc::channel::<Backward>();
            backward_txs.push(backward_tx);
            let (forward_tx, grads_tx) = (forward_tx.clone(), grads_tx.clone());
            scope.spawn(move || {
                pool.install(move || {
                    // Each part's own leaves (same parameter ids): parts sharing leaf nodes
                    // would share one autodiff graph, and the first backward pass would
                    // consume the others'.
                    let trainable = &trainable.clone().fork(device);
                    let nets = match StageNets::of(config, trainable, frozen) {
                        Ok(nets) => nets,
                        Err(e) => {
                            let _ = forward_tx.send((k, Err(e)));
                            return;
                        }
                    };
                    let part = part_loss(config, &nets, frozen_latents, corpus, chunk, device);
                    let report = Forward {
                        local: part
                            .local
                            .iter()
                            .map(|t| (t.name, t.weight, scalar(&t.mean), t.count))
                            .collect(),
                        shared: part.shared.iter().map(|e| e.clone().into_data()).collect(),
                    };
                    if forward_tx.send((k, Ok(report))).is_err() {
                        return;
                    }
                    let Ok(reply) = backward_rx.recv() else {
                        return;
                    };
                    let grads = part_backward(part, reply, trainable, device);
                    let _ = grads_tx.send((k, grads));
                });
            });
        }
        drop((forward_tx, grads_tx));
        let mut forwards: Vec<Option<Forward>> = (0..chunks.len()).map(|_| None).collect();
        for (k, report) in forward_rx.iter().take(chunks.len()) {
            forwards[k] = Some(report?);
        }
        let forwards: Vec<Forward> = forwards.into_iter().flatten().collect();
        let (replies, outcome_terms, total) = batch_pass(config, &forwards, device);
        for (tx, reply) in backward_txs.iter().zip(replies) {
            let _ = tx.send(reply);
        }
        let mut parts_grads: Vec<Option<GradientsParams>> =
            (0..chunks.len()).map(|_| None).collect();
        for (k, g) in grads_rx.iter().take(chunks.len()) {
            parts_grads[k] = Some(g);
        }
        let mut accumulator = GradientsAccumulator::new();
        for g in parts_grads.into_iter().flatten() {
            accumulator.accumulate(trainable, g);
        }
        Ok(StepOutcome {
            terms: outcome_terms,
            total,
            grads: accumulator.grads(),
        })
    })
}

/// This thread's share of a step: the batch-wide terms on every part's embeddings, their
/// gradients per part, and the batch's value of every term. Returns the workers' replies in
/// part order, the terms (batch-wide first, as [`super::loss::combine`] orders them) and the
/// total loss.
fn batch_pass(
    config: &TrainConfig,
    forwards: &[Forward],
    device: &Device,
) -> (Vec<Backward>, Vec<(&'static str, f64)>, f64) {
    let n_shared = forwards.first().map_or(0, |f| f.shared.len());
    let leaves: Vec<Vec<Tensor<2>>> = forwards
        .iter()
        .map(|f| {
            f.shared
                .iter()
                .map(|d| Tensor::<2>::from_data(d.clone(), device).require_grad())
                .collect()
        })
        .collect();
    let shared: Vec<Tensor<2>> = (0..n_shared)
        .map(|s| Tensor::cat(leaves.iter().map(|l| l[s].clone()).collect(), 0))
        .collect();
    let mut terms = Vec::new();
    let mut total = 0.0;
    let mut batch_total: Option<Tensor<1>> = None;
    for (name, weight, value) in batch_terms(config, shared) {
        let v = scalar(&value);
        terms.push((name, v));
        total += weight * v;
        let weighted = value * weight;
        batch_total = Some(match batch_total {
            Some(t) => t + weighted,
            None => weighted,
        });
    }
    let grads = batch_total.map(|t| t.backward());
    let n_local = forwards.first().map_or(0, |f| f.local.len());
    let mut counts = vec![0.0; n_local];
    let mut sums = vec![0.0; n_local];
    for f in forwards {
        for (j, &(_, _, mean, count)) in f.local.iter().enumerate() {
            counts[j] += count;
            sums[j] += mean * count;
        }
    }
    if let Some(first) = forwards.first() {
        for (j, &(name, weight, _, _)) in first.local.iter().enumerate() {
            let v = sums[j] / counts[j];
            terms.push((name, v));
            total += weight * v;
        }
    }
    let replies = leaves
        .iter()
        .map(|part| Backward {
            counts: counts.clone(),
            shared_grads: part
                .iter()
                .map(|leaf| {
                    let g = grads.as_ref().and_then(|g| leaf.grad(g));
                    match g {
                        Some(g) => g.into_data(),
                        None => Tensor::<2>::zeros(leaf.dims(), device).into_data(),
                    }
                })
                .collect(),
        })
        .collect();
    (replies, terms, total)
}

/// A worker's backward pass: its share of the whole batch's loss, back-propagated.
fn part_backward(
    part: PartLoss,
    reply: Backward,
    trainable: &Bind,
    device: &Device,
) -> GradientsParams {
    let mut surrogate: Option<Tensor<1>> = None;
    let mut add = |t: Tensor<1>| {
        surrogate = Some(match surrogate.take() {
            Some(s) => s + t,
            None => t,
        });
    };
    for (term, total_count) in part.local.into_iter().zip(&reply.counts) {
        add(term.mean * (term.weight * term.count / total_count));
    }
    for (e, g) in part.shared.into_iter().zip(reply.shared_grads) {
        add((e * Tensor::<2>::from_data(g, device)).sum());
    }
    match surrogate {
        Some(s) => GradientsParams::from_grads(s.backward(), trainable),
        None => GradientsParams::new(),
    }
}
