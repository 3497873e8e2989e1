//! Runs and checkpoints: `RUN/model.safetensors` (the weights of every part the run holds) and
//! `RUN/checkpoint.json` (format, the full config, grid, parts, step, metrics), each written
//! atomically (temp file + rename), weights first, so a reader never sees a new manifest
//! beside old weights. Loading rebuilds the parts from the JSON, then applies the weights
//! with shape validation, so a corrupt file, a missing tensor or a shape mismatch is a clear
//! error, never a silently half-loaded model.
//!
//! Every run is self-contained: a stage-2 run carries the frozen LiDAR encoder and decoder
//! it was aligned to, a stage-3 run the encoder it fuses, so each stage deploys alone.

use crate::config::TrainConfig;
use crate::nets::{Architecture, Decoder, EarlyFusionEncoder, Encoder, TemporalFusion, UNet};
use burn::module::Module;
use burn::store::{ModuleSnapshot, SafetensorsStore};
use burn::tensor::Device;
use sensors::grid::Grid;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Format tag of `checkpoint.json`.
pub const CHECKPOINT_FORMAT: &str = "bindsim-model/1";
/// Weights file inside a run folder.
pub const WEIGHTS_FILE: &str = "model.safetensors";
/// Manifest file inside a run folder.
pub const CHECKPOINT_FILE: &str = "checkpoint.json";

/// Why a run folder cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// Reading or writing failed.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: String,
        /// What happened.
        message: String,
    },
    /// The contents are wrong.
    #[error("{path}: {message}")]
    Invalid {
        /// The file.
        path: String,
        /// What is wrong.
        message: String,
    },
}

fn invalid(path: &Path, message: impl Into<String>) -> CheckpointError {
    CheckpointError::Invalid {
        path: path.display().to_string(),
        message: message.into(),
    }
}

/// Every network a run can hold. Absent parts have no tensors.
#[derive(Module, Debug)]
pub struct Bind {
    /// LiDAR encoder (stage 1; frozen afterwards).
    pub lidar: Option<Encoder>,
    /// LiDAR decoder (stage 1; frozen afterwards).
    pub decoder: Option<Decoder>,
    /// Radar encoder (stage 2).
    pub radar: Option<Encoder>,
    /// Sonar encoder (stage 2).
    pub sonar: Option<Encoder>,
    /// Radar temporal fusion (stage 3).
    pub radar_temporal: Option<TemporalFusion>,
    /// Sonar temporal fusion (stage 3).
    pub sonar_temporal: Option<TemporalFusion>,
    /// Radar early-fusion encoder (stage-3 ablation).
    pub radar_early: Option<EarlyFusionEncoder>,
    /// Sonar early-fusion encoder (stage-3 ablation).
    pub sonar_early: Option<EarlyFusionEncoder>,
    /// U-Net baseline translator.
    pub unet: Option<UNet>,
}

/// Which parts a run holds, and their hyper-parameters: enough to rebuild the module before
/// loading weights.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Parts {
    /// Architecture of the encoders and decoder.
    pub architecture: Option<Architecture>,
    /// LiDAR encoder present.
    pub lidar: bool,
    /// Decoder present.
    pub decoder: bool,
    /// Radar encoder present.
    pub radar: bool,
    /// Sonar encoder present.
    pub sonar: bool,
    /// Radar temporal window, if a temporal module is present.
    pub radar_temporal: Option<usize>,
    /// Sonar temporal window.
    pub sonar_temporal: Option<usize>,
    /// Radar early-fusion window.
    pub radar_early: Option<usize>,
    /// Sonar early-fusion window.
    pub sonar_early: Option<usize>,
    /// U-Net present.
    pub unet: bool,
}

impl Bind {
    /// An empty holder.
    pub fn empty() -> Self {
        Bind {
            lidar: None,
            decoder: None,
            radar: None,
            sonar: None,
            radar_temporal: None,
            sonar_temporal: None,
            radar_early: None,
            sonar_early: None,
            unet: None,
        }
    }

    /// Freshly initialised parts for `side × side` heatmaps.
    pub fn build(parts: &Parts, side: usize, device: &Device) -> Self {
        let arch = parts.architecture.unwrap_or(Architecture::Spatial);
        let enc = |present: bool| present.then(|| Encoder::new(arch, side, device));
        Bind {
            lidar: enc(parts.lidar),
            decoder: parts.decoder.then(|| Decoder::new(arch, side, device)),
            radar: enc(parts.radar),
            sonar: enc(parts.sonar),
            radar_temporal: parts.radar_temporal.map(|n| TemporalFusion::new(n, device)),
            sonar_temporal: parts.sonar_temporal.map(|n| TemporalFusion::new(n, device)),
            radar_early: parts
                .radar_early
                .map(|n| EarlyFusionEncoder::new(side, n, device)),
            sonar_early: parts
                .sonar_early
                .map(|n| EarlyFusionEncoder::new(side, n, device)),
            unet: parts.unet.then(|| UNet::new(side, device)),
        }
    }

    /// The parts present.
    pub fn parts(&self, architecture: Architecture) -> Parts {
        Parts {
            architecture: Some(architecture),
            lidar: self.lidar.is_some(),
            decoder: self.decoder.is_some(),
            radar: self.radar.is_some(),
            sonar: self.sonar.is_some(),
            radar_temporal: self.radar_temporal.as_ref().map(TemporalFusion::window),
            sonar_temporal: self.sonar_temporal.as_ref().map(TemporalFusion::window),
            radar_early: self.radar_early.as_ref().map(EarlyFusionEncoder::window),
            sonar_early: self.sonar_early.as_ref().map(EarlyFusionEncoder::window),
            unet: self.unet.is_some(),
        }
    }
}

/// `checkpoint.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CheckpointInfo {
    /// [`CHECKPOINT_FORMAT`].
    pub format: String,
    /// The run's configuration.
    pub config: TrainConfig,
    /// The grid the model was trained on; inputs must match it.
    pub grid: Grid,
    /// The parts in the weights file.
    pub parts: Parts,
    /// Optimiser steps done.
    pub step: usize,
    /// Whether the run finished its schedule.
    pub finished: bool,
    /// The corpus it was trained on.
    pub data: String,
    /// The run it started from (`--from`), if any.
    pub from: Option<String>,
    /// Latest metrics (`train_loss`, `val_loss`, per-term values).
    pub metrics: BTreeMap<String, f64>,
}

/// A loaded run.
#[derive(Debug)]
pub struct Run {
    /// Its folder.
    pub dir: PathBuf,
    /// Its manifest.
    pub info: CheckpointInfo,
    /// Its networks.
    pub model: Bind,
}

fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    sensors::record::writer::write_atomically(path, bytes).map_err(|e| CheckpointError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    })
}

/// Writes the weights, then the manifest, into `dir` (created if needed).
pub fn save(dir: &Path, model: &Bind, info: &CheckpointInfo) -> Result<(), CheckpointError> {
    std::fs::create_dir_all(dir).map_err(|e| CheckpointError::Io {
        path: dir.display().to_string(),
        message: e.to_string(),
    })?;
    let weights = dir.join(WEIGHTS_FILE);
    let mut store = SafetensorsStore::from_bytes(None).metadata("format", CHECKPOINT_FORMAT);
    model
        .save_into(&mut store)
        .map_err(|e| invalid(&weights, format!("cannot serialise the weights: {e}")))?;
    let bytes = store
        .get_bytes()
        .map_err(|e| invalid(&weights, format!("cannot serialise the weights: {e}")))?;
    write_atomically(&weights, &bytes)?;
    let manifest = dir.join(CHECKPOINT_FILE);
    let mut text =
        serde_json::to_string_pretty(info).map_err(|e| invalid(&manifest, e.to_string()))?;
    text.push('\n');
    write_atomically(&manifest, text.as_bytes())
}

/// Reads a run's manifest only.
pub fn read_info(dir: &Path) -> Result<CheckpointInfo, CheckpointError> {
    let path = dir.join(CHECKPOINT_FILE);
    let text = std::fs::read_to_string(&path).map_err(|e| CheckpointError::Io {
        path: path.display().to_string(),
        message: if e.kind() == std::io::ErrorKind::NotFound {
            "not a bindsim run (no checkpoint.json)".to_string()
        } else {
            e.to_string()
        },
    })?;
    let info: CheckpointInfo = serde_json::from_str(&text).map_err(|e| {
        invalid(
            &path,
            format!("line {} column {}: {e}", e.line(), e.column()),
        )
    })?;
    if info.format != CHECKPOINT_FORMAT {
        return Err(invalid(
            &path,
            format!(
                "format \"{}\", this bindsim reads \"{CHECKPOINT_FORMAT}\"",
                info.format
            ),
        ));
    }
    info.grid
        .validate()
        .map_err(|e| invalid(&path, format!("grid: {e}")))?;
    if info.grid.range_bins != info.grid.azimuth_bins {
        return Err(invalid(&path, "grid: the networks need a square grid"));
    }
    Ok(info)
}

/// Loads a run: manifest, rebuilt parts, weights with shape validation.
pub fn load(dir: &Path, device: &Device) -> Result<Run, CheckpointError> {
    let info = read_info(dir)?;
    let side = info.grid.range_bins as usize;
    let weights = dir.join(WEIGHTS_FILE);
    let bytes = std::fs::read(&weights).map_err(|e| CheckpointError::Io {
        path: weights.display().to_string(),
        message: e.to_string(),
    })?;
    let mut model = Bind::build(&info.parts, side, device);
    let mut store = SafetensorsStore::from_bytes(Some(bytes)).validate(true);
    let result = model
        .load_from(&mut store)
        .map_err(|e| invalid(&weights, format!("unreadable weights: {e}")))?;
    if !result.errors.is_empty() {
        let first = format!("{:?}", result.errors[0]);
        return Err(invalid(
            &weights,
            format!(
                "{} tensors do not fit the model described in {CHECKPOINT_FILE} (first: {first})",
                result.errors.len()
            ),
        ));
    }
    if !result.missing.is_empty() {
        return Err(invalid(
            &weights,
            format!(
                "{} tensors missing (first: {}); the file does not match {CHECKPOINT_FILE}",
                result.missing.len(),
                result.missing[0].0
            ),
        ));
    }
    Ok(Run {
        dir: dir.to_path_buf(),
        info,
        model,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Scale, Stage};
    use burn::tensor::{Distribution, Tensor};

    fn info(parts: Parts) -> CheckpointInfo {
        CheckpointInfo {
            format: CHECKPOINT_FORMAT.to_string(),
            config: TrainConfig::new(Stage::Lidar, None, Scale::Quick, 1),
            grid: Grid::quick(),
            parts,
            step: 7,
            finished: false,
            data: "corpus".into(),
            from: None,
            metrics: BTreeMap::from([("train_loss".to_string(), 0.5)]),
        }
    }

    #[test]
    fn save_load_round_trip_reproduces_outputs() {
        let d = Device::flex();
        let parts = Parts {
            architecture: Some(Architecture::Spatial),
            lidar: true,
            decoder: true,
            radar_temporal: Some(5),
            ..Parts::default()
        };
        let model = Bind::build(&parts, 64, &d);
        let dir = tempfile::tempdir().expect("tempdir");
        save(dir.path(), &model, &info(parts.clone())).expect("save");
        let run = load(dir.path(), &d).expect("load");
        assert_eq!(run.info.step, 7);
        assert_eq!(run.model.parts(Architecture::Spatial), parts);
        let x = Tensor::<4>::random([2, 1, 64, 64], Distribution::Default, &d);
        let a = model.lidar.as_ref().expect("lidar").forward(x.clone());
        let b = run.model.lidar.as_ref().expect("lidar").forward(x);
        assert_eq!(a.into_data(), b.into_data());
    }

    #[test]
    fn corrupt_and_mismatched_weights_are_named_errors() {
        let d = Device::flex();
        let parts = Parts {
            architecture: Some(Architecture::Spatial),
            lidar: true,
            ..Parts::default()
        };
        let dir = tempfile::tempdir().expect("tempdir");
        save(
            dir.path(),
            &Bind::build(&parts, 64, &d),
            &info(parts.clone()),
        )
        .expect("save");
        // Truncated weights.
        let weights = dir.path().join(WEIGHTS_FILE);
        let bytes = std::fs::read(&weights).expect("read");
        std::fs::write(&weights, &bytes[..bytes.len() / 2]).expect("write");
        let err = load(dir.path(), &d).expect_err("truncated").to_string();
        assert!(err.contains(WEIGHTS_FILE), "{err}");
        // Weights of a 64 grid described as a 128 grid: shapes differ (positions are per token,
        // but the stage count differs → missing tensors or shape errors).
        std::fs::write(&weights, &bytes).expect("write");
        let mut other = info(Parts {
            decoder: true,
            ..parts
        });
        other.grid = Grid::default();
        std::fs::write(
            dir.path().join(CHECKPOINT_FILE),
            serde_json::to_string(&other).expect("json"),
        )
        .expect("write");
        let err = load(dir.path(), &d).expect_err("mismatch").to_string();
        assert!(err.contains(WEIGHTS_FILE), "{err}");
        // Garbage manifest.
        std::fs::write(dir.path().join(CHECKPOINT_FILE), "{\"format\": 3").expect("write");
        let err = load(dir.path(), &d).expect_err("bad json").to_string();
        assert!(
            err.contains(CHECKPOINT_FILE) && err.contains("line 1"),
            "{err}"
        );
    }
}
