//! Runs and checkpoints: `RUN/model.safetensors` (the weights of every part the run holds),
//! for an unfinished training run `RUN/optimizer.bpk` (Adam's moments, so a resumed run takes
//! the steps an uninterrupted one would), and `RUN/checkpoint.json` (format, the full config,
//! grid, parts, step, metrics, the other files' SHA-256, sealed), each written atomically
//! (temp file + rename), the manifest last, so a reader never sees a new manifest beside old
//! weights. Loading rebuilds the parts from the JSON, then applies the weights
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
use sensors::Modality;
use sensors::grid::Grid;
use sensors::record::seal::{seal, unseal};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Format tag of `checkpoint.json`.
pub const CHECKPOINT_FORMAT: &str = "bindsim-model/2";
/// The previous format, still read: the same manifest, with the radar and sonar networks'
/// tensors named `radar.…`, `radar_temporal.…`, `radar_early.…` (now `radar.encoder.…`,
/// `radar.temporal.…`, `radar.early.…`).
const CHECKPOINT_FORMAT_1: &str = "bindsim-model/1";
/// Weights file inside a run folder.
pub const WEIGHTS_FILE: &str = "model.safetensors";
/// Optimiser state inside an unfinished training run's folder (burnpack).
pub const OPTIMIZER_FILE: &str = "optimizer.bpk";
/// Manifest file inside a run folder.
pub const CHECKPOINT_FILE: &str = "checkpoint.json";

/// Why a run folder cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// Reading or writing failed.
    #[error("{}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What happened.
        #[source]
        source: std::io::Error,
    },
    /// A file could not be written in place.
    #[error(transparent)]
    Write(#[from] sensors::record::RecordError),
    /// The folder holds no `checkpoint.json`.
    #[error("{}: not a bindsim run (no {CHECKPOINT_FILE})", dir.display())]
    NotARun {
        /// The folder.
        dir: PathBuf,
    },
    /// The contents are wrong.
    #[error("{}: {message}", path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

fn invalid(path: &Path, message: impl Into<String>) -> CheckpointError {
    CheckpointError::Invalid {
        path: path.into(),
        message: message.into(),
    }
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io {
        path: path.into(),
        source,
    }
}

/// The networks that translate one modality (radar or sonar) into the LiDAR latent space.
/// Absent parts have no tensors.
#[derive(Module, Debug)]
pub struct ModalityNets {
    /// Its encoder (stage 2).
    pub encoder: Option<Encoder>,
    /// Its temporal fusion module (stage 3).
    pub temporal: Option<TemporalFusion>,
    /// Its early-fusion encoder (the stage-3 ablation that replaces encoder and fusion).
    pub early: Option<EarlyFusionEncoder>,
}

/// Every network a run can hold; tensors are named by path (`radar.encoder.…`). Absent parts
/// have no tensors.
#[derive(Module, Debug)]
pub struct Bind {
    /// LiDAR encoder (stage 1; frozen afterwards).
    pub lidar: Option<Encoder>,
    /// LiDAR decoder (stage 1; frozen afterwards).
    pub decoder: Option<Decoder>,
    /// Radar networks (stages 2 and 3).
    pub radar: ModalityNets,
    /// Sonar networks (stages 2 and 3).
    pub sonar: ModalityNets,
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

impl ModalityNets {
    /// No networks.
    pub fn empty() -> Self {
        ModalityNets {
            encoder: None,
            temporal: None,
            early: None,
        }
    }

    /// Part-wise union (`self` wins).
    fn or(self, other: ModalityNets) -> ModalityNets {
        ModalityNets {
            encoder: self.encoder.or(other.encoder),
            temporal: self.temporal.or(other.temporal),
            early: self.early.or(other.early),
        }
    }
}

impl Bind {
    /// An empty holder.
    pub fn empty() -> Self {
        Bind {
            lidar: None,
            decoder: None,
            radar: ModalityNets::empty(),
            sonar: ModalityNets::empty(),
            unet: None,
        }
    }

    /// Freshly initialised parts for `side × side` heatmaps.
    pub fn build(parts: &Parts, side: usize, device: &Device) -> Self {
        let arch = parts.architecture.unwrap_or(Architecture::Spatial);
        let enc = |present: bool| present.then(|| Encoder::new(arch, side, device));
        let nets = |encoder: bool, temporal: Option<usize>, early: Option<usize>| ModalityNets {
            encoder: enc(encoder),
            temporal: temporal.map(|n| TemporalFusion::new(n, device)),
            early: early.map(|n| EarlyFusionEncoder::new(side, n, device)),
        };
        Bind {
            lidar: enc(parts.lidar),
            decoder: parts.decoder.then(|| Decoder::new(arch, side, device)),
            radar: nets(parts.radar, parts.radar_temporal, parts.radar_early),
            sonar: nets(parts.sonar, parts.sonar_temporal, parts.sonar_early),
            unet: parts.unet.then(|| UNet::new(side, device)),
        }
    }

    /// The parts present.
    pub fn parts(&self, architecture: Architecture) -> Parts {
        Parts {
            architecture: Some(architecture),
            lidar: self.lidar.is_some(),
            decoder: self.decoder.is_some(),
            radar: self.radar.encoder.is_some(),
            sonar: self.sonar.encoder.is_some(),
            radar_temporal: self.radar.temporal.as_ref().map(TemporalFusion::window),
            sonar_temporal: self.sonar.temporal.as_ref().map(TemporalFusion::window),
            radar_early: self.radar.early.as_ref().map(EarlyFusionEncoder::window),
            sonar_early: self.sonar.early.as_ref().map(EarlyFusionEncoder::window),
            unet: self.unet.is_some(),
        }
    }

    /// The networks of `m` (none for LiDAR, whose encoder is [`Bind::lidar`]).
    pub fn modality(&self, m: Modality) -> Option<&ModalityNets> {
        match m {
            Modality::Lidar => None,
            Modality::Radar => Some(&self.radar),
            Modality::Sonar => Some(&self.sonar),
        }
    }

    /// The networks of `m`, to change (none for LiDAR).
    pub fn modality_mut(&mut self, m: Modality) -> Option<&mut ModalityNets> {
        match m {
            Modality::Lidar => None,
            Modality::Radar => Some(&mut self.radar),
            Modality::Sonar => Some(&mut self.sonar),
        }
    }

    /// The encoder of `m`, if the run holds it.
    pub fn encoder(&self, m: Modality) -> Option<&Encoder> {
        match self.modality(m) {
            None => self.lidar.as_ref(),
            Some(nets) => nets.encoder.as_ref(),
        }
    }

    /// The encoder slot of `m`.
    pub fn encoder_mut(&mut self, m: Modality) -> &mut Option<Encoder> {
        match m {
            Modality::Lidar => &mut self.lidar,
            Modality::Radar => &mut self.radar.encoder,
            Modality::Sonar => &mut self.sonar.encoder,
        }
    }

    /// Part-wise union (`self` wins).
    pub fn or(self, other: Bind) -> Bind {
        Bind {
            lidar: self.lidar.or(other.lidar),
            decoder: self.decoder.or(other.decoder),
            radar: self.radar.or(other.radar),
            sonar: self.sonar.or(other.sonar),
            unet: self.unet.or(other.unet),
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
    /// SHA-256 of [`WEIGHTS_FILE`] (hex), checked before the weights are used; `None` in runs
    /// written before bindsim recorded it. [`save`] fills it in.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weights_sha256: Option<String>,
    /// SHA-256 of [`OPTIMIZER_FILE`] (hex) when the run saved its optimiser state.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub optimizer_sha256: Option<String>,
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
    Ok(sensors::record::writer::write_atomically(path, bytes)?)
}

/// Writes the weights, then the manifest, into `dir` (created if needed).
pub fn save(dir: &Path, model: &Bind, info: &CheckpointInfo) -> Result<(), CheckpointError> {
    save_with_optimizer(dir, model, info, None)
}

/// [`save`], with the optimiser state `optimizer` (burnpack bytes) written before the
/// manifest when given, and an older one removed when not.
pub fn save_with_optimizer(
    dir: &Path,
    model: &Bind,
    info: &CheckpointInfo,
    optimizer: Option<&[u8]>,
) -> Result<(), CheckpointError> {
    std::fs::create_dir_all(dir).map_err(io_error(dir))?;
    let weights = dir.join(WEIGHTS_FILE);
    let mut store = SafetensorsStore::from_bytes(None).metadata("format", CHECKPOINT_FORMAT);
    model
        .save_into(&mut store)
        .map_err(|e| invalid(&weights, format!("cannot serialise the weights: {e}")))?;
    let bytes = store
        .get_bytes()
        .map_err(|e| invalid(&weights, format!("cannot serialise the weights: {e}")))?;
    let bytes = canonical_safetensors(bytes.to_vec());
    write_atomically(&weights, &bytes)?;
    let state = dir.join(OPTIMIZER_FILE);
    match optimizer {
        Some(b) => write_atomically(&state, b)?,
        None => sim::files::remove_named(dir, &[OPTIMIZER_FILE]).map_err(io_error(&state))?,
    }
    let manifest = dir.join(CHECKPOINT_FILE);
    let info = CheckpointInfo {
        weights_sha256: Some(sha256_hex(&bytes)),
        optimizer_sha256: optimizer.map(sha256_hex),
        ..info.clone()
    };
    let text =
        serde_json::to_string_pretty(&info).map_err(|e| invalid(&manifest, e.to_string()))?;
    write_atomically(&manifest, seal(&text).as_bytes())
}

/// Reads a run's manifest only.
pub fn read_info(dir: &Path) -> Result<CheckpointInfo, CheckpointError> {
    let path = dir.join(CHECKPOINT_FILE);
    let text = sim::files::read_text(&path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            CheckpointError::NotARun { dir: dir.into() }
        } else {
            io_error(&path)(e)
        }
    })?;
    parse_info(&text, &path)
}

/// A safetensors file with its JSON header's members in sorted order (burn writes the
/// metadata from a hash map, in an order that changes from run to run), padded with spaces to
/// its old length so every tensor keeps its offset: the same weights, the same bytes.
fn canonical_safetensors(bytes: Vec<u8>) -> Vec<u8> {
    let Some(len) = bytes
        .get(..8)
        .map(|b| u64::from_le_bytes(b.try_into().unwrap_or([0; 8])))
    else {
        return bytes;
    };
    let Some(header) = usize::try_from(len).ok().and_then(|n| bytes.get(8..8 + n)) else {
        return bytes;
    };
    // serde_json's map is a BTreeMap: members come out sorted, nested ones too.
    let Ok(value) = serde_json::from_slice::<serde_json::Value>(header) else {
        return bytes;
    };
    let Ok(mut sorted) = serde_json::to_vec(&value) else {
        return bytes;
    };
    if sorted.len() > header.len() {
        return bytes;
    }
    sorted.resize(header.len(), b' ');
    let mut out = bytes;
    out[8..8 + sorted.len()].copy_from_slice(&sorted);
    out
}

fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::{Digest, Sha256};
    sensors::record::writer::hex(&Sha256::digest(bytes))
}

/// A run's manifest from its text, its seal checked ([`sensors::record::seal`]); `path` names
/// it in errors.
pub fn parse_info(text: &str, path: &Path) -> Result<CheckpointInfo, CheckpointError> {
    let text = unseal(text).map_err(|e| invalid(path, e))?;
    let info: CheckpointInfo = serde_json::from_str(&text).map_err(|e| {
        invalid(
            path,
            format!("line {} column {}: {e}", e.line(), e.column()),
        )
    })?;
    if info.format != CHECKPOINT_FORMAT && info.format != CHECKPOINT_FORMAT_1 {
        return Err(invalid(
            path,
            format!(
                "format \"{}\", this bindsim reads \"{CHECKPOINT_FORMAT}\" and \"{CHECKPOINT_FORMAT_1}\"",
                info.format
            ),
        ));
    }
    info.grid
        .validate()
        .map_err(|e| invalid(path, format!("grid: {e}")))?;
    if info.grid.range_bins != info.grid.azimuth_bins {
        return Err(invalid(path, "grid: the networks need a square grid"));
    }
    Ok(info)
}

/// Loads a run: manifest, rebuilt parts, weights with shape validation.
pub fn load(dir: &Path, device: &Device) -> Result<Run, CheckpointError> {
    let info = read_info(dir)?;
    let side = info.grid.range_bins as usize;
    let weights = dir.join(WEIGHTS_FILE);
    let bytes = sim::files::read_bytes(&weights).map_err(io_error(&weights))?;
    if let Some(want) = &info.weights_sha256 {
        check_sha256(&bytes, want, &weights)?;
    }
    let mut model = Bind::build(&info.parts, side, device);
    load_weights(&mut model, bytes, &info.format, &weights)?;
    Ok(Run {
        dir: dir.to_path_buf(),
        info,
        model,
    })
}

/// The optimiser state `run` saved, checked against its manifest; `None` if it saved none.
pub fn load_optimizer(run: &Run) -> Result<Option<Vec<u8>>, CheckpointError> {
    let Some(want) = &run.info.optimizer_sha256 else {
        return Ok(None);
    };
    let path = run.dir.join(OPTIMIZER_FILE);
    let bytes = sim::files::read_bytes(&path).map_err(io_error(&path))?;
    check_sha256(&bytes, want, &path)?;
    Ok(Some(bytes))
}

/// `Ok` if `bytes` have the SHA-256 `want` (hex) the manifest recorded for `path`.
fn check_sha256(bytes: &[u8], want: &str, path: &Path) -> Result<(), CheckpointError> {
    let got = sha256_hex(bytes);
    if got == want {
        return Ok(());
    }
    Err(invalid(
        path,
        format!(
            "damaged: sha256 {}… does not match {CHECKPOINT_FILE}'s {}…",
            &got[..12],
            want.get(..12).unwrap_or(want)
        ),
    ))
}

/// Loads a safetensors file's `bytes` into `model`, whose every tensor it must hold with the
/// model's shape; `format` is the run's checkpoint format, `weights` names the file in errors.
pub fn load_weights(
    model: &mut Bind,
    bytes: Vec<u8>,
    format: &str,
    weights: &Path,
) -> Result<(), CheckpointError> {
    let mut store = SafetensorsStore::from_bytes(Some(bytes)).validate(true);
    if format == CHECKPOINT_FORMAT_1 {
        // Applied in this order: the first rule would also rename what the later ones make
        // (`radar.temporal.…` into `radar.encoder.temporal.…`).
        store = store
            .with_key_remapping(r"^(radar|sonar)\.", "$1.encoder.")
            .with_key_remapping(r"^(radar|sonar)_temporal\.", "$1.temporal.")
            .with_key_remapping(r"^(radar|sonar)_early\.", "$1.early.");
    }
    let result = model
        .load_from(&mut store)
        .map_err(|e| invalid(weights, format!("unreadable weights: {e}")))?;
    if !result.errors.is_empty() {
        let first = format!("{:?}", result.errors[0]);
        return Err(invalid(
            weights,
            format!(
                "{} tensors do not fit the model described in {CHECKPOINT_FILE} (first: {first})",
                result.errors.len()
            ),
        ));
    }
    if !result.missing.is_empty() {
        return Err(invalid(
            weights,
            format!(
                "{} tensors missing (first: {}); the file does not match {CHECKPOINT_FILE}",
                result.missing.len(),
                result.missing[0].0
            ),
        ));
    }
    Ok(())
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
            weights_sha256: None,
            optimizer_sha256: None,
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
        assert!(run.model.radar.temporal.is_some());
        let b = run.model.lidar.as_ref().expect("lidar").forward(x);
        assert_eq!(a.into_data(), b.into_data());
    }

    /// `bytes` (a safetensors file) with every tensor renamed by `rename`.
    fn renamed(bytes: &[u8], rename: impl Fn(&str) -> String) -> Vec<u8> {
        let n = u64::from_le_bytes(bytes[..8].try_into().expect("header length")) as usize;
        let header: serde_json::Map<String, serde_json::Value> =
            serde_json::from_slice(&bytes[8..8 + n]).expect("header");
        let header: serde_json::Map<String, serde_json::Value> = header
            .into_iter()
            .map(|(k, v)| {
                if k == "__metadata__" {
                    (k, v)
                } else {
                    (rename(&k), v)
                }
            })
            .collect();
        let text = serde_json::to_vec(&header).expect("json");
        let mut out = (text.len() as u64).to_le_bytes().to_vec();
        out.extend(text);
        out.extend(&bytes[8 + n..]);
        out
    }

    #[test]
    fn a_format_1_run_loads_with_its_old_tensor_names() {
        let d = Device::flex();
        let parts = Parts {
            architecture: Some(Architecture::Spatial),
            lidar: true,
            radar: true,
            radar_temporal: Some(3),
            sonar_early: Some(3),
            ..Parts::default()
        };
        let model = Bind::build(&parts, 64, &d);
        let dir = tempfile::tempdir().expect("tempdir");
        let mut old = info(parts.clone());
        old.format = CHECKPOINT_FORMAT_1.into();
        save(dir.path(), &model, &old).expect("save");
        let weights = dir.path().join(WEIGHTS_FILE);
        let bytes = std::fs::read(&weights).expect("read");
        let v1 = renamed(&bytes, |k| {
            k.replacen("radar.encoder.", "radar.", 1)
                .replacen("radar.temporal.", "radar_temporal.", 1)
                .replacen("sonar.early.", "sonar_early.", 1)
        });
        assert_ne!(v1, bytes, "the old names differ");
        std::fs::write(&weights, &v1).expect("write");
        // A format-1 run's manifest: unsealed, without the weights' hash.
        std::fs::write(
            dir.path().join(CHECKPOINT_FILE),
            serde_json::to_string(&old).expect("json"),
        )
        .expect("write");
        let run = load(dir.path(), &d).expect("format 1 loads");
        let x = Tensor::<4>::random([1, 1, 64, 64], Distribution::Default, &d);
        let encode = |b: &Bind| {
            b.radar
                .encoder
                .as_ref()
                .expect("radar")
                .forward(x.clone())
                .into_data()
        };
        assert_eq!(encode(&run.model), encode(&model));
        // The same file under the current format is refused: its names do not fit.
        let mut current = old;
        current.format = CHECKPOINT_FORMAT.into();
        std::fs::write(
            dir.path().join(CHECKPOINT_FILE),
            serde_json::to_string(&current).expect("json"),
        )
        .expect("write");
        let err = load(dir.path(), &d).expect_err("names").to_string();
        assert!(err.contains(WEIGHTS_FILE), "{err}");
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

    #[test]
    fn the_same_weights_are_saved_as_the_same_bytes() {
        let d = Device::flex();
        let parts = Parts {
            architecture: Some(Architecture::Spatial),
            lidar: true,
            ..Parts::default()
        };
        let model = Bind::build(&parts, 64, &d);
        let dirs = [
            tempfile::tempdir().expect("a"),
            tempfile::tempdir().expect("b"),
        ];
        let files: Vec<Vec<u8>> = dirs
            .iter()
            .map(|dir| {
                save(dir.path(), &model, &info(parts.clone())).expect("save");
                std::fs::read(dir.path().join(WEIGHTS_FILE)).expect("read")
            })
            .collect();
        assert!(files[0] == files[1], "two saves of one model differ");
        load(dirs[0].path(), &d).expect("loads");
    }

    #[test]
    fn a_bit_flip_anywhere_in_a_run_or_a_truncation_is_an_error_naming_the_file() {
        let d = Device::flex();
        let parts = Parts {
            architecture: Some(Architecture::Spatial),
            lidar: true,
            decoder: true,
            ..Parts::default()
        };
        let dir = tempfile::tempdir().expect("tempdir");
        save(dir.path(), &Bind::build(&parts, 64, &d), &info(parts)).expect("save");
        load(dir.path(), &d).expect("intact");
        for (name, stride) in [(CHECKPOINT_FILE, 1), (WEIGHTS_FILE, 4093)] {
            let path = dir.path().join(name);
            let intact = std::fs::read(&path).expect("read");
            // Every byte of the manifest; in the weights the safetensors header and a byte of
            // every 4 KiB of tensor data, and the last byte.
            let positions: Vec<usize> = if stride == 1 {
                (0..intact.len()).collect()
            } else {
                let n = u64::from_le_bytes(intact[..8].try_into().expect("len")) as usize;
                let header = 8 + n;
                (0..header)
                    .chain((header..intact.len()).step_by(stride))
                    .chain([intact.len() - 1])
                    .collect()
            };
            for i in positions {
                let mut damaged = intact.clone();
                damaged[i] ^= 1 << (i % 8);
                std::fs::write(&path, &damaged).expect("write");
                let err = load(dir.path(), &d).expect_err("damaged").to_string();
                assert!(err.contains(name), "byte {i} of {name}: {err}");
                assert!(!err.contains('\n'), "byte {i} of {name}: {err}");
            }
            for len in [0, 1, intact.len() / 2, intact.len() - 1] {
                std::fs::write(&path, &intact[..len]).expect("write");
                let err = load(dir.path(), &d).expect_err("truncated").to_string();
                assert!(err.contains(name), "{len} bytes of {name}: {err}");
            }
            std::fs::write(&path, &intact).expect("restore");
        }
        load(dir.path(), &d).expect("restored");
    }
}
