//! Which networks a stage trains, which it holds frozen, and where they come from.
//!
//! A run's networks live in one [`Bind`], split by stage into the trainable parts (given to the
//! optimiser) and the frozen ones (`no_grad`). [`StageNets`] is the typed view one training
//! step works on: every network the stage needs, present. It is built when a run starts, so a
//! run folder or `--from` run that lacks a part is an error naming its file, before any step.

use super::TrainError;
use crate::checkpoint::{self, Bind, CHECKPOINT_FILE, Parts};
use crate::config::{Latent, Stage, TemporalMode, TrainConfig};
use crate::nets::{Architecture, Decoder, EarlyFusionEncoder, Encoder, TemporalFusion, UNet};
use burn::module::Module;
use burn::tensor::Device;
use sensors::Modality;
use std::path::Path;

/// A part a stage needs is not in the run.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("no {part}")]
pub struct MissingPart {
    /// The part, worded (`radar encoder`).
    pub part: String,
}

/// The networks one step of a stage uses, each present.
pub(crate) enum StageNets<'a> {
    /// Stage 1: the LiDAR encoder and decoder, both trained.
    Lidar {
        encoder: &'a Encoder,
        decoder: &'a Decoder,
    },
    /// Stage 2: the modality's encoder, trained, and the latent space it is aligned to.
    Cross {
        modality: Modality,
        encoder: &'a Encoder,
        latent: CrossLatent<'a>,
    },
    /// Stage 3: the fusion of the modality's last frames, trained against the frozen LiDAR
    /// encoder and decoder.
    Temporal {
        modality: Modality,
        lidar: &'a Encoder,
        decoder: &'a Decoder,
        fusion: Fusion<'a>,
    },
    /// The U-Net baseline, trained.
    Baseline { modality: Modality, unet: &'a UNet },
}

/// Stage 2's latent space.
pub(crate) enum CrossLatent<'a> {
    /// The frozen LiDAR encoder's.
    LidarDefined { lidar: &'a Encoder },
    /// The modality's own, decoded by a trained decoder.
    ModalityDefined { decoder: &'a Decoder },
    /// LiDAR's and the modality's together: LiDAR encoder and decoder trained with it.
    Combined {
        lidar: &'a Encoder,
        decoder: &'a Decoder,
    },
}

/// How stage 3 fuses a window of frames.
pub(crate) enum Fusion<'a> {
    /// The frozen encoder's latents through the trained temporal module.
    Module {
        encoder: &'a Encoder,
        module: &'a TemporalFusion,
    },
    /// The frozen encoder's latents averaged (nothing trains).
    Windowing { encoder: &'a Encoder },
    /// The trained multi-frame encoder on the frames themselves.
    Early(&'a EarlyFusionEncoder),
}

/// `part` from whichever of the trainable and frozen holders has it.
fn either<'a, T>(
    trainable: Option<&'a T>,
    frozen: Option<&'a T>,
    part: &str,
) -> Result<&'a T, MissingPart> {
    trainable.or(frozen).ok_or_else(|| MissingPart {
        part: part.to_string(),
    })
}

/// The modality a stage translates (LiDAR for stage 1).
pub(crate) fn source_modality(config: &TrainConfig) -> Modality {
    config.modality.unwrap_or(Modality::Lidar)
}

impl<'a> StageNets<'a> {
    /// The view of `config`'s stage over the split holders.
    pub(crate) fn of(
        config: &TrainConfig,
        trainable: &'a Bind,
        frozen: &'a Bind,
    ) -> Result<Self, MissingPart> {
        let m = source_modality(config);
        let lidar = || {
            either(
                trainable.lidar.as_ref(),
                frozen.lidar.as_ref(),
                "LiDAR encoder",
            )
        };
        let decoder = || {
            either(
                trainable.decoder.as_ref(),
                frozen.decoder.as_ref(),
                "decoder",
            )
        };
        let encoder = || {
            either(
                trainable.encoder(m),
                frozen.encoder(m),
                &format!("{} encoder", m.name()),
            )
        };
        let nets = |b: &'a Bind| b.modality(m);
        Ok(match config.stage {
            Stage::Lidar => StageNets::Lidar {
                encoder: lidar()?,
                decoder: decoder()?,
            },
            Stage::Cross => StageNets::Cross {
                modality: m,
                encoder: encoder()?,
                latent: match config.latent {
                    Latent::LidarDefined => CrossLatent::LidarDefined { lidar: lidar()? },
                    Latent::ModalityDefined => CrossLatent::ModalityDefined {
                        decoder: decoder()?,
                    },
                    Latent::Combined => CrossLatent::Combined {
                        lidar: lidar()?,
                        decoder: decoder()?,
                    },
                },
            },
            Stage::Temporal => StageNets::Temporal {
                modality: m,
                lidar: lidar()?,
                decoder: decoder()?,
                fusion: match config.temporal {
                    TemporalMode::Fusion => Fusion::Module {
                        encoder: encoder()?,
                        module: either(
                            nets(trainable).and_then(|n| n.temporal.as_ref()),
                            nets(frozen).and_then(|n| n.temporal.as_ref()),
                            &format!("{} temporal module", m.name()),
                        )?,
                    },
                    TemporalMode::Windowing => Fusion::Windowing {
                        encoder: encoder()?,
                    },
                    TemporalMode::EarlyFusion => Fusion::Early(either(
                        nets(trainable).and_then(|n| n.early.as_ref()),
                        nets(frozen).and_then(|n| n.early.as_ref()),
                        &format!("{} early-fusion encoder", m.name()),
                    )?),
                },
            },
            Stage::Baseline => StageNets::Baseline {
                modality: m,
                unet: either(trainable.unet.as_ref(), frozen.unet.as_ref(), "U-Net")?,
            },
        })
    }
}

/// Splits a run's networks into (trainable, frozen) for `config`'s stage.
pub(crate) fn split(config: &TrainConfig, mut model: Bind) -> (Bind, Bind) {
    let mut trainable = Bind::empty();
    let m = source_modality(config);
    match config.stage {
        Stage::Lidar => {
            trainable.lidar = model.lidar.take();
            trainable.decoder = model.decoder.take();
        }
        Stage::Cross => {
            *trainable.encoder_mut(m) = model.encoder_mut(m).take();
            match config.latent {
                Latent::LidarDefined => {}
                Latent::ModalityDefined => trainable.decoder = model.decoder.take(),
                Latent::Combined => {
                    trainable.decoder = model.decoder.take();
                    trainable.lidar = model.lidar.take();
                }
            }
        }
        Stage::Temporal => {
            if let (Some(to), Some(from)) = (trainable.modality_mut(m), model.modality_mut(m)) {
                to.temporal = from.temporal.take();
                to.early = from.early.take();
            }
        }
        Stage::Baseline => trainable.unet = model.unet.take(),
    }
    (trainable, model.no_grad())
}

/// Whether the run a stage starts from has what it needs, in this architecture.
fn check_parts(
    run: &checkpoint::Run,
    arch: Architecture,
    needed: &[(&str, bool)],
) -> Result<(), TrainError> {
    let path = run.dir.join(CHECKPOINT_FILE);
    if let Some(a) = run.info.parts.architecture
        && a != arch
    {
        return Err(TrainError::Architecture {
            path,
            run: a,
            config: arch,
        });
    }
    for (what, present) in needed {
        if !present {
            return Err(TrainError::Run {
                path,
                message: format!(
                    "the run has no {what} (it is a {} run)",
                    run.info.config.stage.name()
                ),
            });
        }
    }
    Ok(())
}

/// The LiDAR encoder and decoder of `model`, copied (the parts later stages keep frozen).
fn lidar_parts(model: &Bind) -> Bind {
    Bind {
        lidar: model.lidar.clone(),
        decoder: model.decoder.clone(),
        ..Bind::empty()
    }
}

/// The networks a fresh run of `config` starts with: new trainable parts, the frozen ones
/// copied from `from` (the stage-1 run for stage 2, the stage-2 run for stage 3).
pub(crate) fn initial_model(
    config: &TrainConfig,
    from: Option<&checkpoint::Run>,
    side: usize,
    device: &Device,
) -> Result<Bind, TrainError> {
    let arch = config.architecture;
    let require = |why: &str| from.ok_or_else(|| TrainError::NeedsFrom { why: why.into() });
    let m = source_modality(config);
    match config.stage {
        Stage::Lidar => Ok(Bind::build(
            &Parts {
                architecture: Some(arch),
                lidar: true,
                decoder: true,
                ..Parts::default()
            },
            side,
            device,
        )),
        Stage::Baseline => Ok(Bind::build(
            &Parts {
                unet: true,
                ..Parts::default()
            },
            side,
            device,
        )),
        Stage::Cross => {
            let mut model = match (config.latent, from) {
                (Latent::LidarDefined, _) => {
                    let run = require("stage 2 aligns to the LiDAR encoder of a stage-1 run")?;
                    check_parts(run, arch, &[("lidar", run.model.lidar.is_some())])?;
                    check_parts(run, arch, &[("decoder", run.model.decoder.is_some())])?;
                    lidar_parts(&run.model)
                }
                (_, Some(run)) => {
                    check_parts(run, arch, &[])?;
                    lidar_parts(&run.model)
                }
                (Latent::ModalityDefined, None) => Bind {
                    decoder: Some(Decoder::new(arch, side, device)),
                    ..Bind::empty()
                },
                (Latent::Combined, None) => Bind {
                    lidar: Some(Encoder::new(arch, side, device)),
                    decoder: Some(Decoder::new(arch, side, device)),
                    ..Bind::empty()
                },
            };
            *model.encoder_mut(m) = Some(Encoder::new(arch, side, device));
            Ok(model)
        }
        Stage::Temporal => {
            let run = require(&format!(
                "stage 3 fuses the {} encoder of a stage-2 run",
                m.name()
            ))?;
            temporal_model(config, run, side, device)
        }
    }
}

/// Stage 3's networks: the stage-2 run's LiDAR encoder, decoder and modality encoder, and a
/// new fusion module of the configured kind.
fn temporal_model(
    config: &TrainConfig,
    run: &checkpoint::Run,
    side: usize,
    device: &Device,
) -> Result<Bind, TrainError> {
    let m = source_modality(config);
    check_parts(
        run,
        config.architecture,
        &[
            ("lidar encoder", run.model.lidar.is_some()),
            ("decoder", run.model.decoder.is_some()),
            (m.name(), run.model.encoder(m).is_some()),
        ],
    )?;
    let mut model = lidar_parts(&run.model);
    *model.encoder_mut(m) = run.model.encoder(m).cloned();
    if let Some(nets) = model.modality_mut(m) {
        match config.temporal {
            TemporalMode::Fusion => {
                nets.temporal = Some(TemporalFusion::new(config.window, device));
            }
            TemporalMode::EarlyFusion => {
                nets.early = Some(EarlyFusionEncoder::new(side, config.window, device));
            }
            TemporalMode::Windowing => {}
        }
    }
    Ok(model)
}

/// Every part `config`'s stage touches, freshly initialised (benchmarks: no run to start
/// from).
pub(crate) fn fresh_model(config: &TrainConfig, side: usize, device: &Device) -> Bind {
    let m = config.modality.unwrap_or(Modality::Radar);
    let stage = config.stage;
    let temporal = |mode: TemporalMode, of: Modality| {
        (stage == Stage::Temporal && config.temporal == mode && m == of).then_some(config.window)
    };
    let parts = Parts {
        architecture: Some(config.architecture),
        lidar: true,
        decoder: true,
        radar: stage != Stage::Lidar && m == Modality::Radar,
        sonar: stage != Stage::Lidar && m == Modality::Sonar,
        radar_temporal: temporal(TemporalMode::Fusion, Modality::Radar),
        sonar_temporal: temporal(TemporalMode::Fusion, Modality::Sonar),
        radar_early: temporal(TemporalMode::EarlyFusion, Modality::Radar),
        sonar_early: temporal(TemporalMode::EarlyFusion, Modality::Sonar),
        unet: stage == Stage::Baseline,
    };
    Bind::build(&parts, side, device)
}

/// The view of a run's split networks, or an error naming the run's manifest.
pub(crate) fn checked<'a>(
    config: &TrainConfig,
    trainable: &'a Bind,
    frozen: &'a Bind,
    run_dir: &Path,
) -> Result<StageNets<'a>, TrainError> {
    StageNets::of(config, trainable, frozen).map_err(|e| TrainError::Run {
        path: run_dir.join(CHECKPOINT_FILE),
        message: format!("{e}, which {} needs", config.stage.name()),
    })
}
