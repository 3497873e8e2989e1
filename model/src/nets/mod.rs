//! The networks. Shapes: heatmaps `[batch, 1, rows, cols]` (rows = range bins, cols = azimuth
//! bins, both powers of two ≥ 16); latents `[batch, C, 8, 8]` with `C` = [`LATENT_CHANNELS`],
//! flattened to the `C · 64`-dimensional embedding the contrastive losses compare.
//!
//! - [`SpatialEncoder`] / [`SpatialDecoder`]: the paper's updated architecture — strided
//!   convolutions embed the heatmap into an 8 × 8 grid of transformer tokens, the
//!   transformer mixes them, 1 × 1 convolutions (not full-rank linear layers) map tokens to
//!   latent channels, and transposed convolutions decode.
//! - [`VitEncoder`] / [`VitDecoder`]: the original LiDAR-BIND — ViT patches and
//!   fully-connected layers over the flattened tokens (architecture ablation).
//! - [`TemporalFusion`]: a convolution over the time axis of a window of `N` stacked latents;
//!   [`windowing`] (plain average) is its baseline.
//! - [`EarlyFusionEncoder`]: the multi-frame encoder with 3D convolutions.
//! - [`UNet`]: the R2L/S2L-BASELINE CNN translator (no shared latent).

use burn::module::{Module, Param};
use burn::nn::conv::{
    Conv2d, Conv2dConfig, Conv3d, Conv3dConfig, ConvTranspose2d, ConvTranspose2dConfig,
};
use burn::nn::transformer::{
    TransformerEncoder, TransformerEncoderConfig, TransformerEncoderInput,
};
use burn::nn::{Gelu, Initializer, Linear, LinearConfig, PaddingConfig2d, PaddingConfig3d};
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

/// Latent channels per token position; the embedding has `LATENT_CHANNELS · 64` dimensions.
pub const LATENT_CHANNELS: usize = 16;
/// Side of the token grid.
pub const TOKEN_SIDE: usize = 8;
/// Transformer width.
const D_MODEL: usize = 64;
/// Transformer layers.
const LAYERS: usize = 2;
/// Attention heads.
const HEADS: usize = 4;

/// Which encoder/decoder architecture a model uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Architecture {
    /// The paper's updated, convolution-first architecture.
    Spatial,
    /// The original LiDAR-BIND: ViT patches + fully-connected layers.
    Vit,
}

impl Architecture {
    /// Its name on the command line and in checkpoints.
    pub fn name(self) -> &'static str {
        match self {
            Architecture::Spatial => "spatial",
            Architecture::Vit => "vit",
        }
    }
}

/// Number of stride-2 stages from a `side`-pixel input to the 8 × 8 token grid.
fn downsamplings(side: usize) -> usize {
    assert!(
        side >= 2 * TOKEN_SIDE && side.is_power_of_two(),
        "heatmap side {side} must be a power of two ≥ 16"
    );
    (side / TOKEN_SIDE).trailing_zeros() as usize
}

/// Channels after stage `k` of `n` stride-2 stages: 16, 32, …, up to `D_MODEL` at the last.
fn stage_channels(k: usize, n: usize) -> usize {
    if k + 1 == n {
        D_MODEL
    } else {
        (16 << k).min(D_MODEL)
    }
}

fn transformer(device: &Device) -> TransformerEncoder {
    TransformerEncoderConfig::new(D_MODEL, 2 * D_MODEL, HEADS, LAYERS)
        .with_norm_first(true)
        .with_dropout(0.0)
        .init(device)
}

fn positions(tokens: usize, dim: usize, device: &Device) -> Param<Tensor<3>> {
    Initializer::Normal {
        mean: 0.0,
        std: 0.02,
    }
    .init([1, tokens, dim], device)
}

fn same3x3(channels: [usize; 2], device: &Device) -> Conv2d {
    Conv2dConfig::new(channels, [3, 3])
        .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
        .init(device)
}

fn down3x3(channels: [usize; 2], device: &Device) -> Conv2d {
    Conv2dConfig::new(channels, [3, 3])
        .with_stride([2, 2])
        .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
        .init(device)
}

fn up4x4(channels: [usize; 2], device: &Device) -> ConvTranspose2d {
    ConvTranspose2dConfig::new(channels, [4, 4])
        .with_stride([2, 2])
        .with_padding([1, 1])
        .init(device)
}

/// Transformer over an 8 × 8 feature map: `[b, D, 8, 8]` → `[b, D, 8, 8]`.
fn mix_tokens(
    transformer: &TransformerEncoder,
    positions: &Param<Tensor<3>>,
    x: Tensor<4>,
) -> Tensor<4> {
    let [b, d, h, w] = x.dims();
    let tokens = x.reshape([b, d, h * w]).swap_dims(1, 2) + positions.val();
    let mixed = transformer.forward(TransformerEncoderInput::new(tokens));
    mixed.swap_dims(1, 2).reshape([b, d, h, w])
}

/// The updated encoder: `[b, 1, H, W]` → latent `[b, LATENT_CHANNELS, 8, 8]`.
#[derive(Module, Debug)]
pub struct SpatialEncoder {
    stages: Vec<Conv2d>,
    positions: Param<Tensor<3>>,
    transformer: TransformerEncoder,
    to_latent: Conv2d,
    gelu: Gelu,
}

impl SpatialEncoder {
    /// An encoder for `side × side` heatmaps with `in_channels` input channels.
    pub fn new(side: usize, in_channels: usize, device: &Device) -> Self {
        let n = downsamplings(side);
        let mut stages = Vec::with_capacity(n);
        let mut c = in_channels;
        for k in 0..n {
            let out = stage_channels(k, n);
            stages.push(down3x3([c, out], device));
            c = out;
        }
        SpatialEncoder {
            stages,
            positions: positions(TOKEN_SIDE * TOKEN_SIDE, D_MODEL, device),
            transformer: transformer(device),
            to_latent: Conv2dConfig::new([D_MODEL, LATENT_CHANNELS], [1, 1]).init(device),
            gelu: Gelu::new(),
        }
    }

    /// Encodes a batch.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let mut x = x;
        for stage in &self.stages {
            x = self.gelu.forward(stage.forward(x));
        }
        self.to_latent
            .forward(mix_tokens(&self.transformer, &self.positions, x))
    }
}

/// The updated decoder: latent `[b, LATENT_CHANNELS, 8, 8]` → logits `[b, 1, H, W]`.
#[derive(Module, Debug)]
pub struct SpatialDecoder {
    from_latent: Conv2d,
    positions: Param<Tensor<3>>,
    transformer: TransformerEncoder,
    stages: Vec<ConvTranspose2d>,
    to_logits: Conv2d,
    gelu: Gelu,
}

impl SpatialDecoder {
    /// A decoder to `side × side` heatmaps.
    pub fn new(side: usize, device: &Device) -> Self {
        let n = downsamplings(side);
        let mut stages = Vec::with_capacity(n);
        for k in (0..n).rev() {
            let from = stage_channels(k, n);
            let to = if k == 0 { 8 } else { stage_channels(k - 1, n) };
            stages.push(up4x4([from, to], device));
        }
        SpatialDecoder {
            from_latent: Conv2dConfig::new([LATENT_CHANNELS, D_MODEL], [1, 1]).init(device),
            positions: positions(TOKEN_SIDE * TOKEN_SIDE, D_MODEL, device),
            transformer: transformer(device),
            stages,
            to_logits: same3x3([8, 1], device),
            gelu: Gelu::new(),
        }
    }

    /// Decodes a batch of latents into heatmap logits (apply a sigmoid for values).
    pub fn forward(&self, z: Tensor<4>) -> Tensor<4> {
        let x = self.from_latent.forward(z);
        let mut x = mix_tokens(&self.transformer, &self.positions, x);
        for stage in &self.stages {
            x = self.gelu.forward(stage.forward(x));
        }
        self.to_logits.forward(x)
    }
}

/// Splits `[b, 1, H, W]` into `[b, (H/p)(W/p), p²]` patches, row-major.
fn patches(x: Tensor<4>, p: usize) -> Tensor<3> {
    let [b, _, h, w] = x.dims();
    let (gh, gw) = (h / p, w / p);
    x.reshape([b, gh, p, gw, p])
        .swap_dims(2, 3)
        .reshape([b, gh * gw, p * p])
}

/// Inverse of [`patches`].
fn unpatch(t: Tensor<3>, p: usize, h: usize, w: usize) -> Tensor<4> {
    let [b, ..] = t.dims();
    let (gh, gw) = (h / p, w / p);
    t.reshape([b, gh, gw, p, p])
        .swap_dims(2, 3)
        .reshape([b, 1, h, w])
}

fn latent_dim() -> usize {
    LATENT_CHANNELS * TOKEN_SIDE * TOKEN_SIDE
}

/// The original LiDAR-BIND encoder: ViT patches (a linear patch embedding), a transformer,
/// then a fully-connected layer from all tokens to the latent.
#[derive(Module, Debug)]
pub struct VitEncoder {
    patch: usize,
    embed: Linear,
    positions: Param<Tensor<3>>,
    transformer: TransformerEncoder,
    to_latent: Linear,
}

impl VitEncoder {
    /// An encoder for `side × side` heatmaps (8 × 8 patches of `side/8` pixels).
    pub fn new(side: usize, device: &Device) -> Self {
        downsamplings(side);
        let patch = side / TOKEN_SIDE;
        let tokens = TOKEN_SIDE * TOKEN_SIDE;
        VitEncoder {
            patch,
            embed: LinearConfig::new(patch * patch, D_MODEL).init(device),
            positions: positions(tokens, D_MODEL, device),
            transformer: transformer(device),
            to_latent: LinearConfig::new(tokens * D_MODEL, latent_dim()).init(device),
        }
    }

    /// `[b, 1, H, W]` → latent `[b, LATENT_CHANNELS, 8, 8]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let [b, ..] = x.dims();
        let tokens = self.embed.forward(patches(x, self.patch)) + self.positions.val();
        let mixed = self
            .transformer
            .forward(TransformerEncoderInput::new(tokens));
        let [_, t, d] = mixed.dims();
        self.to_latent.forward(mixed.reshape([b, t * d])).reshape([
            b,
            LATENT_CHANNELS,
            TOKEN_SIDE,
            TOKEN_SIDE,
        ])
    }
}

/// The original LiDAR-BIND decoder: a fully-connected layer from the latent to all tokens, a
/// transformer, and a linear map from each token to its patch's pixels.
#[derive(Module, Debug)]
pub struct VitDecoder {
    patch: usize,
    side: usize,
    from_latent: Linear,
    positions: Param<Tensor<3>>,
    transformer: TransformerEncoder,
    to_pixels: Linear,
}

impl VitDecoder {
    /// A decoder to `side × side` heatmaps.
    pub fn new(side: usize, device: &Device) -> Self {
        downsamplings(side);
        let patch = side / TOKEN_SIDE;
        let tokens = TOKEN_SIDE * TOKEN_SIDE;
        VitDecoder {
            patch,
            side,
            from_latent: LinearConfig::new(latent_dim(), tokens * D_MODEL).init(device),
            positions: positions(tokens, D_MODEL, device),
            transformer: transformer(device),
            to_pixels: LinearConfig::new(D_MODEL, patch * patch).init(device),
        }
    }

    /// Latent `[b, LATENT_CHANNELS, 8, 8]` → logits `[b, 1, H, W]`.
    pub fn forward(&self, z: Tensor<4>) -> Tensor<4> {
        let [b, ..] = z.dims();
        let tokens = self
            .from_latent
            .forward(z.reshape([b, latent_dim()]))
            .reshape([b, TOKEN_SIDE * TOKEN_SIDE, D_MODEL])
            + self.positions.val();
        let mixed = self
            .transformer
            .forward(TransformerEncoderInput::new(tokens));
        unpatch(
            self.to_pixels.forward(mixed),
            self.patch,
            self.side,
            self.side,
        )
    }
}

/// A heatmap encoder of either architecture.
#[derive(Module, Debug)]
#[allow(clippy::large_enum_variant)]
pub enum Encoder {
    /// Updated architecture.
    Spatial(SpatialEncoder),
    /// Original LiDAR-BIND.
    Vit(VitEncoder),
}

impl Encoder {
    /// A new encoder for `side × side` single-frame heatmaps.
    pub fn new(architecture: Architecture, side: usize, device: &Device) -> Self {
        match architecture {
            Architecture::Spatial => Encoder::Spatial(SpatialEncoder::new(side, 1, device)),
            Architecture::Vit => Encoder::Vit(VitEncoder::new(side, device)),
        }
    }

    /// `[b, 1, H, W]` → latent `[b, LATENT_CHANNELS, 8, 8]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        match self {
            Encoder::Spatial(e) => e.forward(x),
            Encoder::Vit(e) => e.forward(x),
        }
    }
}

/// A heatmap decoder of either architecture.
#[derive(Module, Debug)]
#[allow(clippy::large_enum_variant)]
pub enum Decoder {
    /// Updated architecture.
    Spatial(SpatialDecoder),
    /// Original LiDAR-BIND.
    Vit(VitDecoder),
}

impl Decoder {
    /// A new decoder to `side × side` heatmaps.
    pub fn new(architecture: Architecture, side: usize, device: &Device) -> Self {
        match architecture {
            Architecture::Spatial => Decoder::Spatial(SpatialDecoder::new(side, device)),
            Architecture::Vit => Decoder::Vit(VitDecoder::new(side, device)),
        }
    }

    /// Latent `[b, LATENT_CHANNELS, 8, 8]` → logits `[b, 1, H, W]`.
    pub fn forward(&self, z: Tensor<4>) -> Tensor<4> {
        match self {
            Decoder::Spatial(d) => d.forward(z),
            Decoder::Vit(d) => d.forward(z),
        }
    }
}

/// Flattens latents `[b, C, h, w]` into embeddings `[b, C·h·w]`.
pub fn embedding(latent: Tensor<4>) -> Tensor<2> {
    latent.flatten(1, 3)
}

/// The temporal fusion module: a convolution whose kernel spans the whole time axis of a
/// window of `N` stacked latents and 3 × 3 token positions (so only local spatial features
/// mix), on a residual path around the window average:
/// `fused = mean_t z_t + W₂ ∗ GELU(W₁ ∗ [z_{t−N+1} … z_t])`.
/// `[b, N, C, 8, 8]` → `[b, C, 8, 8]`. `W₂` starts at zero, so an untrained module is
/// exactly [`windowing`] and training only has to learn the correction.
#[derive(Module, Debug)]
pub struct TemporalFusion {
    window: usize,
    over_time: Conv2d,
    out: Conv2d,
    gelu: Gelu,
}

impl TemporalFusion {
    /// A module for windows of `window` latents.
    pub fn new(window: usize, device: &Device) -> Self {
        assert!(window >= 1, "window must be at least 1");
        let hidden = 2 * LATENT_CHANNELS;
        TemporalFusion {
            window,
            over_time: same3x3([window * LATENT_CHANNELS, hidden], device),
            out: Conv2dConfig::new([hidden, LATENT_CHANNELS], [3, 3])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .with_initializer(Initializer::Zeros)
                .init(device),
            gelu: Gelu::new(),
        }
    }

    /// The window length `N`.
    pub fn window(&self) -> usize {
        self.window
    }

    /// Fuses a window of latents, oldest first.
    pub fn forward(&self, window: Tensor<5>) -> Tensor<4> {
        let [b, n, c, h, w] = window.dims();
        assert_eq!(n, self.window, "window length");
        let stacked = window.clone().reshape([b, n * c, h, w]);
        let correction = self
            .out
            .forward(self.gelu.forward(self.over_time.forward(stacked)));
        windowing(window) + correction
    }
}

/// Temporal windowing: the plain average of a window of latents, `[b, N, C, h, w]` →
/// `[b, C, h, w]` (the paper's baseline to temporal fusion).
pub fn windowing(window: Tensor<5>) -> Tensor<4> {
    window.mean_dim(1).squeeze_dim(1)
}

/// The early-fusion encoder of the ablation: a window of `N` frames `[b, N, H, W]` enters as
/// one volume `[b, 1, N, H, W]`; 3D convolutions (3 × 3 × 3, stride 1 in time, 2 in space)
/// extract spatio-temporal features, the last one spans the remaining time axis, then the
/// same token transformer and 1 × 1 latent projection as [`SpatialEncoder`].
/// → latent `[b, LATENT_CHANNELS, 8, 8]` for the window's last instant.
#[derive(Module, Debug)]
pub struct EarlyFusionEncoder {
    window: usize,
    stages: Vec<Conv3d>,
    positions: Param<Tensor<3>>,
    transformer: TransformerEncoder,
    to_latent: Conv2d,
    gelu: Gelu,
}

impl EarlyFusionEncoder {
    /// An encoder for windows of `window` frames of `side × side`.
    pub fn new(side: usize, window: usize, device: &Device) -> Self {
        let n = downsamplings(side);
        let mut stages = Vec::with_capacity(n);
        let mut c = 1;
        for k in 0..n {
            let out = stage_channels(k, n);
            let last = k + 1 == n;
            let (kt, pt) = if last { (window, 0) } else { (3, 1) };
            stages.push(
                Conv3dConfig::new([c, out], [kt, 3, 3])
                    .with_stride([1, 2, 2])
                    .with_padding(PaddingConfig3d::Explicit(pt, 1, 1))
                    .init(device),
            );
            c = out;
        }
        EarlyFusionEncoder {
            window,
            stages,
            positions: positions(TOKEN_SIDE * TOKEN_SIDE, D_MODEL, device),
            transformer: transformer(device),
            to_latent: Conv2dConfig::new([D_MODEL, LATENT_CHANNELS], [1, 1]).init(device),
            gelu: Gelu::new(),
        }
    }

    /// The window length `N`.
    pub fn window(&self) -> usize {
        self.window
    }

    /// `[b, N, H, W]` → latent `[b, LATENT_CHANNELS, 8, 8]`.
    pub fn forward(&self, frames: Tensor<4>) -> Tensor<4> {
        let [b, n, h, w] = frames.dims();
        assert_eq!(n, self.window, "window length");
        let mut x: Tensor<5> = frames.reshape([b, 1, n, h, w]);
        for stage in &self.stages {
            x = self.gelu.forward(stage.forward(x));
        }
        let [b, d, t, h, w] = x.dims();
        debug_assert_eq!(t, 1);
        let x = x.reshape([b, d, h, w]);
        self.to_latent
            .forward(mix_tokens(&self.transformer, &self.positions, x))
    }
}

/// Two 3 × 3 convolutions with GELU, keeping the size.
#[derive(Module, Debug)]
pub struct DoubleConv {
    a: Conv2d,
    b: Conv2d,
    gelu: Gelu,
}

impl DoubleConv {
    fn new(channels: [usize; 2], device: &Device) -> Self {
        DoubleConv {
            a: same3x3(channels, device),
            b: same3x3([channels[1], channels[1]], device),
            gelu: Gelu::new(),
        }
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        self.gelu
            .forward(self.b.forward(self.gelu.forward(self.a.forward(x))))
    }
}

/// The CNN translator baseline (U-Net, Ronneberger et al. 2015): three stride-2 levels with
/// skip connections, `[b, 1, H, W]` source heatmap → LiDAR logits `[b, 1, H, W]`.
#[derive(Module, Debug)]
pub struct UNet {
    down: Vec<DoubleConv>,
    pool: Vec<Conv2d>,
    bottom: DoubleConv,
    up: Vec<ConvTranspose2d>,
    merge: Vec<DoubleConv>,
    to_logits: Conv2d,
}

/// Channels per U-Net level.
const UNET_CHANNELS: [usize; 3] = [16, 32, 64];

impl UNet {
    /// A U-Net for `side × side` heatmaps.
    pub fn new(side: usize, device: &Device) -> Self {
        assert!(
            side.is_multiple_of(8),
            "U-Net side {side} must be a multiple of 8"
        );
        let mut down = Vec::new();
        let mut pool = Vec::new();
        let mut c = 1;
        for &k in &UNET_CHANNELS {
            down.push(DoubleConv::new([c, k], device));
            pool.push(down3x3([k, k], device));
            c = k;
        }
        let bottom = DoubleConv::new([c, 2 * c], device);
        let mut up = Vec::new();
        let mut merge = Vec::new();
        let mut c = 2 * c;
        for &k in UNET_CHANNELS.iter().rev() {
            up.push(up4x4([c, k], device));
            merge.push(DoubleConv::new([2 * k, k], device));
            c = k;
        }
        UNet {
            down,
            pool,
            bottom,
            up,
            merge,
            to_logits: Conv2dConfig::new([c, 1], [1, 1]).init(device),
        }
    }

    /// Translates a batch.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let mut skips = Vec::with_capacity(self.down.len());
        let mut x = x;
        for (block, pool) in self.down.iter().zip(&self.pool) {
            let y = block.forward(x);
            x = pool.forward(y.clone());
            skips.push(y);
        }
        x = self.bottom.forward(x);
        for ((up, merge), skip) in self.up.iter().zip(&self.merge).zip(skips.into_iter().rev()) {
            x = merge.forward(Tensor::cat(vec![up.forward(x), skip], 1));
        }
        self.to_logits.forward(x)
    }
}

#[cfg(test)]
mod tests;
