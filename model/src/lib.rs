//! `model`: LiDAR-BIND-T in burn — the networks, losses, three training stages, baselines,
//! fusion, checkpoints and inference (`reference/lidar-bind-t-paper.tex` is the
//! specification).
//!
//! - [`data`]: corpus shards → in-memory frames → batches of windows.
//! - [`nets`]: encoders and decoders of both architectures, temporal fusion, early fusion,
//!   the U-Net baseline.
//! - [`losses`]: L_sim, InfoNCE and its modified variant, L_T, reconstruction.
//! - [`config`]: what a run trains, validated.
//! - [`checkpoint`]: safetensors weights + config + grid + metrics, written atomically.
//! - [`train`]: the stages and the baseline.
//! - [`fusion`]: modality fusion and anomaly flagging.
//! - [`predict`]: translated LiDAR heatmaps and embedding similarities.
//!
//! The backend is chosen at run time ([`device::select`]): the pure-Rust `flex` CPU backend by
//! default, `cuda` / `wgpu` when compiled in.

pub use burn::tensor::Device;

pub mod checkpoint;
pub mod config;
pub mod data;
pub mod device;
pub mod fusion;
pub mod losses;
pub mod nets;
pub mod predict;
pub mod train;
mod workers;
