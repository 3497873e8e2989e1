//! Per source, the networks that make its latents, and the latents of a sequence: encoded
//! frame by frame, fused over the last `N` latents, or early-fused over the last `N` frames;
//! and latents decoded back into heatmaps.

use super::{BATCH, PredictError};
use crate::checkpoint::Run;
use crate::config::TemporalMode;
use crate::data::Sequence;
use crate::nets::{
    Decoder, EarlyFusionEncoder, Encoder, LATENT_CHANNELS, TOKEN_SIDE, TemporalFusion, windowing,
};
use crate::workers::map_chunks;
use burn::tensor::activation::sigmoid;
use burn::tensor::{Device, Tensor, TensorData};
use sensors::Modality;
use sim::field::FieldError;

/// One source's networks, borrowed from the run that has them.
pub(super) struct SourceNets<'a> {
    /// The source.
    pub modality: Modality,
    latents: Latents<'a>,
}

/// How a source's latents are made.
enum Latents<'a> {
    /// Each frame encoded.
    Frames(&'a Encoder),
    /// Each frame encoded, and the last `window` latents fused by `module` (averaged without
    /// one: the windowing variant).
    Fused {
        encoder: &'a Encoder,
        module: Option<&'a TemporalFusion>,
        window: usize,
    },
    /// The last `window` frames through the early-fusion encoder.
    Early(&'a EarlyFusionEncoder),
}

/// How `run` makes latents of `m` (with its temporal networks if `temporal`), if it can.
fn latents_of(run: &Run, m: Modality, temporal: bool) -> Option<Latents<'_>> {
    let nets = run.model.modality(m);
    let early = nets.and_then(|n| n.early.as_ref());
    let encoder = run.model.encoder(m);
    if !temporal {
        // An early-fusion run also holds the stage-2 encoder it started from; per-frame
        // prediction takes it from a run of its own.
        return encoder.filter(|_| early.is_none()).map(Latents::Frames);
    }
    if let Some(early) = early {
        return Some(Latents::Early(early));
    }
    let module = nets.and_then(|n| n.temporal.as_ref());
    let config = &run.info.config;
    let windowing = config.modality == Some(m)
        && config.temporal == TemporalMode::Windowing
        && config.stage == crate::config::Stage::Temporal;
    match (encoder, module) {
        (Some(encoder), Some(module)) => Some(Latents::Fused {
            encoder,
            module: Some(module),
            window: module.window(),
        }),
        (Some(encoder), None) if windowing => Some(Latents::Fused {
            encoder,
            module: None,
            window: config.window,
        }),
        _ => None,
    }
}

fn tensor4(values: Vec<f32>, shape: [usize; 4], device: &Device) -> Tensor<4> {
    Tensor::from_data(TensorData::new(values, shape), device)
}

pub(super) fn to_vec(t: Tensor<4>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap_or_default()
}

/// Frames `[first, first + n)` of modality `m` as `[n, 1, r, c]`.
pub(super) fn frames(
    seq: &Sequence,
    m: Modality,
    first: usize,
    n: usize,
    shape: [usize; 2],
    device: &Device,
) -> Tensor<4> {
    let cells = shape[0] * shape[1];
    let bytes = &seq.frames[&m][first * cells..(first + n) * cells];
    tensor4(
        bytes.iter().map(|&b| f32::from(b) / 255.0).collect(),
        [n, 1, shape[0], shape[1]],
        device,
    )
}

/// Window of `n` indices ending at `k`, clamped at the sequence start.
fn window_indices(k: usize, n: usize) -> impl Iterator<Item = usize> {
    (0..n).map(move |j| (k + j + 1).saturating_sub(n))
}

pub(super) const LATENT: usize = LATENT_CHANNELS * TOKEN_SIDE * TOKEN_SIDE;

/// Latents of one source for every sample of `seq`, `samples × LATENT`.
pub(super) fn source_latents(
    src: &SourceNets<'_>,
    seq: &Sequence,
    shape: [usize; 2],
    device: &Device,
) -> Vec<f32> {
    let m = src.modality;
    match src.latents {
        Latents::Early(early) => early_latents(early, seq, m, shape, device),
        Latents::Frames(encoder) => encode_frames(encoder, seq, m, shape, device),
        Latents::Fused {
            encoder,
            module,
            window,
        } => {
            let single = encode_frames(encoder, seq, m, shape, device);
            fuse_latents(&single, module, window, device)
        }
    }
}

/// Every frame of modality `m` in `seq` through `encoder`, `samples × LATENT`.
pub(crate) fn encode_frames(
    encoder: &Encoder,
    seq: &Sequence,
    m: Modality,
    shape: [usize; 2],
    device: &Device,
) -> Vec<f32> {
    let n_samples = seq.len();
    map_chunks(device, n_samples.div_ceil(BATCH), |c| {
        let first = c * BATCH;
        let count = BATCH.min(n_samples - first);
        to_vec(encoder.forward(frames(seq, m, first, count, shape, device)))
    })
    .concat()
}

/// The last `early.window()` frames of `m` before every sample through the early-fusion
/// encoder.
fn early_latents(
    early: &EarlyFusionEncoder,
    seq: &Sequence,
    m: Modality,
    shape: [usize; 2],
    device: &Device,
) -> Vec<f32> {
    let n_samples = seq.len();
    let n = early.window();
    let cells = shape[0] * shape[1];
    let bytes = &seq.frames[&m];
    map_chunks(device, n_samples.div_ceil(BATCH), |c| {
        let first = c * BATCH;
        let count = BATCH.min(n_samples - first);
        let mut values = Vec::with_capacity(count * n * cells);
        for k in first..first + count {
            for j in window_indices(k, n) {
                values.extend(
                    bytes[j * cells..(j + 1) * cells]
                        .iter()
                        .map(|&b| f32::from(b) / 255.0),
                );
            }
        }
        let x = tensor4(values, [count, n, shape[0], shape[1]], device);
        to_vec(early.forward(x))
    })
    .concat()
}

/// The last `n` latents before every sample fused by `module` (averaged without one).
fn fuse_latents(
    single: &[f32],
    module: Option<&TemporalFusion>,
    n: usize,
    device: &Device,
) -> Vec<f32> {
    let n_samples = single.len() / LATENT;
    let mut out = Vec::with_capacity(single.len());
    for first in (0..n_samples).step_by(BATCH) {
        let count = BATCH.min(n_samples - first);
        let mut values = Vec::with_capacity(count * n * LATENT);
        for k in first..first + count {
            for j in window_indices(k, n) {
                values.extend_from_slice(&single[j * LATENT..(j + 1) * LATENT]);
            }
        }
        let w: Tensor<5> = Tensor::from_data(
            TensorData::new(values, [count, n, LATENT_CHANNELS, TOKEN_SIDE, TOKEN_SIDE]),
            device,
        );
        let fused = match module {
            Some(t) => t.forward(w),
            None => windowing(w),
        };
        out.extend(to_vec(fused));
    }
    out
}

/// `samples × LATENT` latents through `decoder` into heatmap bytes (sigmoid, 0–255), stamped
/// with the sample times of `seq`.
pub(super) fn decode_heatmaps(
    decoder: &Decoder,
    latents: &[f32],
    seq: &Sequence,
    shape: [usize; 2],
    device: &Device,
) -> Vec<(u64, Vec<u8>)> {
    let n = latents.len() / LATENT;
    map_chunks(device, n.div_ceil(BATCH), |c| {
        let first = c * BATCH;
        let count = BATCH.min(n - first);
        let z: Tensor<4> = Tensor::from_data(
            TensorData::new(
                latents[first * LATENT..(first + count) * LATENT].to_vec(),
                [count, LATENT_CHANNELS, TOKEN_SIDE, TOKEN_SIDE],
            ),
            device,
        );
        heatmap_bytes(
            &to_vec(sigmoid(decoder.forward(z))),
            &seq.times_ns[first..first + count],
            shape,
        )
    })
    .concat()
}

/// Probabilities of `times.len()` heatmaps as bytes (0–255), each with its time.
pub(super) fn heatmap_bytes(
    values: &[f32],
    times: &[u64],
    shape: [usize; 2],
) -> Vec<(u64, Vec<u8>)> {
    let cells = shape[0] * shape[1];
    times
        .iter()
        .enumerate()
        .map(|(k, &t)| {
            let bytes = values[k * cells..(k + 1) * cells]
                .iter()
                .map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
                .collect();
            (t, bytes)
        })
        .collect()
}

/// Picks, for every source, the run that holds its networks.
pub(super) fn select_sources<'a>(
    runs: &'a [Run],
    sources: &[Modality],
    temporal: bool,
) -> Result<Vec<SourceNets<'a>>, PredictError> {
    let mut out = Vec::new();
    for &m in sources {
        let latents = runs
            .iter()
            .find_map(|r| latents_of(r, m, temporal))
            .ok_or_else(|| {
                let what = if temporal {
                    " temporal module (stage 3)"
                } else {
                    " encoder"
                };
                let held: Vec<String> = runs
                    .iter()
                    .map(|r| format!("{} [{}]", r.dir.display(), r.info.config.stage.name()))
                    .collect();
                let message = format!(
                    "no run has a {}{what} (runs: {})",
                    m.name(),
                    held.join(", ")
                );
                PredictError::Field(FieldError::new("models", message))
            })?;
        out.push(SourceNets {
            modality: m,
            latents,
        });
    }
    Ok(out)
}
