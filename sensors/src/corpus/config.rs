//! What a corpus is made of: presets, the effective configuration, and the plan of
//! sequences and shards derived from it.
//!
//! The plan is a pure function of the configuration: sequence `i` always gets the same world,
//! seeds and split, and shard `s` always holds sequences `s·k .. (s+1)·k`, whatever the
//! thread count or the `--shard K --of N` split of the work.

use crate::faults::FaultSpec;
use crate::grid::Grid;
use crate::lidar::LidarConfig;
use crate::radar::RadarConfig;
use crate::sonar::SonarConfig;
use serde::{Deserialize, Serialize};
use sim::SimConfig;
use sim::procedural::Kind;

use sim::field::FieldError;

/// The seed derivation of every random stream (in `sim`, the lowest crate).
pub use sim::seed::mix;

pub use crate::modality::Modality;

/// Where the sequences' worlds come from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum WorldSource {
    /// A fresh procedural world per sequence (hallway, office or residential, by seed), the
    /// robot starting at a random point along its route.
    Procedural,
    /// One named world: shipped name, `procedural:KIND:SEED`, or a file path.
    Named {
        /// The world.
        world: String,
    },
    /// One sequence per listed world, each driven to the end of its route; split `eval`.
    Held {
        /// The worlds.
        worlds: Vec<String>,
    },
}

/// How the sensors' frames are recorded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Recording {
    /// A sample per frame of the anchor sensor, with the other sensors' nearest frames
    /// (skew at most half their period) and a `/pairing` record of the skews.
    Paired {
        /// The sensor whose frames define the samples (the slowest one).
        anchor: Modality,
    },
    /// Every frame of every sensor at its own rate (for SLAM evaluation).
    Native,
}

/// The effective configuration of a corpus, written into its manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CorpusConfig {
    /// Preset name.
    pub preset: String,
    /// Root seed of everything random.
    pub seed: u64,
    /// Where worlds come from.
    pub worlds: WorldSource,
    /// The sensors recorded (always LiDAR, the binding modality).
    pub modalities: Vec<Modality>,
    /// How frames are recorded.
    pub recording: Recording,
    /// Number of sequences.
    pub sequences: u64,
    /// Samples per sequence; `None` runs each sequence until the robot's task ends.
    pub samples_per_sequence: Option<u64>,
    /// Cap on the corpus's total samples (`--samples`); the last sequence is cut short.
    pub max_samples: Option<u64>,
    /// Sequences per shard.
    pub sequences_per_shard: u64,
    /// One sequence in this many goes to the validation split (by world). (default: 10)
    pub val_every: u64,
    /// The shared heatmap grid.
    pub grid: Grid,
    /// The LiDAR.
    pub lidar: LidarConfig,
    /// The radar.
    pub radar: RadarConfig,
    /// The sonar.
    pub sonar: SonarConfig,
    /// The simulator.
    pub sim: SimConfig,
    /// Faults injected into the radar's and the sonar's measurements, as a spec
    /// (`radar.interference=3,sonar.wind=2`, `sensors::faults`); empty for none. Each sequence
    /// draws them from its own streams, and the corpus records what they touched on
    /// `/faults/radar` and `/faults/sonar`.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub faults: String,
}

/// Longest a sequence may run when it runs to the end of its task, nanoseconds (30 min).
pub const MAX_SEQUENCE_NS: i64 = 30 * 60 * 1_000_000_000;

/// The presets `bindsim generate --preset` knows.
pub const PRESETS: &[(&str, &str)] = &[
    (
        "pretrain",
        "200,000 LiDAR samples: 1,000 sequences of 200 scans (5 s at 40 Hz), each in its own procedural world; 128x128 grid",
    ),
    (
        "quick",
        "3,200 LiDAR samples: 16 sequences of 200 scans in procedural worlds; 64x64 grid (tests and demos)",
    ),
    (
        "paired",
        "50,000 synchronised LiDAR + radar + sonar samples at the sonar's 10 Hz: 200 sequences of 250 in procedural worlds; 128x128 grid",
    ),
    (
        "paired-radar",
        "50,000 LiDAR + radar samples at the radar's 30 Hz: 200 sequences of 250; 128x128 grid",
    ),
    (
        "paired-sonar",
        "50,000 LiDAR + sonar samples at 10 Hz: 200 sequences of 250; 128x128 grid",
    ),
    (
        "quick-paired",
        "3,000 LiDAR + radar + sonar samples: 12 sequences of 250; 64x64 grid (tests and demos)",
    ),
    (
        "eval",
        "held-out shipped worlds (hallway, office, flat, loop, lab) driven end to end, every sensor at its own rate, split eval; 128x128 grid",
    ),
];

/// The shipped worlds of the `eval` preset (never used by the training presets, whose worlds
/// are procedural).
pub const EVAL_WORLDS: [&str; 5] = ["hallway", "office", "flat", "loop", "lab"];

impl CorpusConfig {
    fn base(preset: &str, seed: u64) -> Self {
        CorpusConfig {
            preset: preset.to_string(),
            seed,
            worlds: WorldSource::Procedural,
            modalities: vec![Modality::Lidar],
            recording: Recording::Paired {
                anchor: Modality::Lidar,
            },
            sequences: 0,
            samples_per_sequence: Some(200),
            max_samples: None,
            sequences_per_shard: 10,
            val_every: 10,
            grid: Grid::default(),
            lidar: LidarConfig::default(),
            radar: RadarConfig::default(),
            sonar: SonarConfig::default(),
            sim: SimConfig::default(),
            faults: String::new(),
        }
    }

    /// The named preset with root `seed`.
    pub fn preset(name: &str, seed: u64) -> Result<Self, FieldError> {
        let base = Self::base(name, seed);
        let paired = |modalities: Vec<Modality>, anchor: Modality| CorpusConfig {
            modalities,
            recording: Recording::Paired { anchor },
            sequences: 200,
            samples_per_sequence: Some(250),
            sequences_per_shard: 5,
            ..Self::base(name, seed)
        };
        use Modality::{Lidar, Radar, Sonar};
        match name {
            "pretrain" => Ok(CorpusConfig {
                sequences: 1000,
                ..base
            }),
            "quick" => Ok(CorpusConfig {
                sequences: 16,
                sequences_per_shard: 4,
                grid: Grid::quick(),
                ..base
            }),
            "paired" => Ok(paired(vec![Lidar, Radar, Sonar], Sonar)),
            "paired-radar" => Ok(paired(vec![Lidar, Radar], Radar)),
            "paired-sonar" => Ok(paired(vec![Lidar, Sonar], Sonar)),
            "quick-paired" => Ok(CorpusConfig {
                sequences: 12,
                sequences_per_shard: 3,
                grid: Grid::quick(),
                ..paired(vec![Lidar, Radar, Sonar], Sonar)
            }),
            "eval" => Ok(CorpusConfig {
                worlds: WorldSource::Held {
                    worlds: EVAL_WORLDS.iter().map(|w| w.to_string()).collect(),
                },
                modalities: vec![Lidar, Radar, Sonar],
                recording: Recording::Native,
                sequences: EVAL_WORLDS.len() as u64,
                samples_per_sequence: None,
                sequences_per_shard: 1,
                ..base
            }),
            other => Err(FieldError::new(
                "preset",
                format!(
                    "unknown preset \"{other}\" (known: {})",
                    PRESETS
                        .iter()
                        .map(|(n, _)| *n)
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            )),
        }
    }

    /// One sequence through one world, until the robot's task ends: every sensor at its own
    /// rate, as `eval` records.
    pub fn world(world: &str, seed: u64) -> Self {
        CorpusConfig {
            worlds: WorldSource::Named {
                world: world.to_string(),
            },
            modalities: vec![Modality::Lidar, Modality::Radar, Modality::Sonar],
            recording: Recording::Native,
            sequences: 1,
            samples_per_sequence: None,
            sequences_per_shard: 1,
            ..Self::base("world", seed)
        }
    }

    /// Caps the total sample count (`--samples N`), dropping sequences no longer needed.
    pub fn with_max_samples(mut self, n: u64) -> Self {
        self.max_samples = Some(n);
        if let Some(per) = self.samples_per_sequence {
            self.sequences = self.sequences.min(n.div_ceil(per.max(1)));
        }
        self
    }

    /// Whether the corpus records `m`.
    pub fn has(&self, m: Modality) -> bool {
        self.modalities.contains(&m)
    }

    /// The fault spec (`faults`), parsed.
    pub fn fault_spec(&self) -> Result<FaultSpec, FieldError> {
        FaultSpec::parse(&self.faults).map_err(|e| FieldError::new("faults", e.to_string()))
    }

    /// Whether the corpus records faults on modality `m`'s measurements.
    pub fn faulted(&self, m: Modality) -> bool {
        self.has(m)
            && self.fault_spec().is_ok_and(|s| {
                s.measured()
                    .entries()
                    .iter()
                    .any(|e| e.fault.layer.sensor() == Some(m))
            })
    }

    /// Checks the configuration; the error names the bad field.
    pub fn validate(&self) -> Result<(), FieldError> {
        self.grid.validate()?;
        self.lidar.validate()?;
        self.radar.validate()?;
        self.sonar.validate()?;
        if !self.has(Modality::Lidar) {
            return Err(FieldError::new(
                "modalities",
                "every corpus records LiDAR, the binding modality",
            ));
        }
        if let Recording::Paired { anchor } = self.recording
            && !self.has(anchor)
        {
            return Err(FieldError::new(
                "recording.anchor",
                format!("{} is not among the modalities", anchor.name()),
            ));
        }
        if self.sequences == 0 {
            return Err(FieldError::new("sequences", "must be at least 1"));
        }
        if self.sequences_per_shard == 0 {
            return Err(FieldError::new("sequences_per_shard", "must be at least 1"));
        }
        if self.samples_per_sequence == Some(0) || self.max_samples == Some(0) {
            return Err(FieldError::new("samples", "must be at least 1"));
        }
        if self.val_every == 0 {
            return Err(FieldError::new("val_every", "must be at least 1"));
        }
        for e in self.fault_spec()?.entries() {
            let Some(m) = e.fault.layer.sensor().filter(|_| e.fault.is_measured()) else {
                return Err(FieldError::new(
                    "faults",
                    format!(
                        "{}: a corpus injects the faults that act inside a measurement (radar.*, sonar.*, lidar.glass); the others apply to what the SLAM reads, from any corpus or log (`bindsim slam --faults`, `bindsim stress`)",
                        e.fault.name
                    ),
                ));
            };
            if !self.has(m) {
                return Err(FieldError::new(
                    "faults",
                    format!(
                        "{}: the corpus does not record the {}",
                        e.fault.name,
                        e.fault.layer.name()
                    ),
                ));
            }
        }
        if self.sim.step_ns <= 0 {
            return Err(FieldError::new("sim.step_ns", "must be positive"));
        }
        Ok(())
    }

    /// Frame period of `m`, nanoseconds.
    pub fn period_ns(&self, m: Modality) -> i64 {
        match m {
            Modality::Lidar => (1e9 / self.lidar.rate_hz).round() as i64,
            Modality::Radar => self.radar.period_ns(),
            Modality::Sonar => self.sonar.period_ns(),
        }
    }

    /// Canonical JSON of the configuration.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).unwrap_or(serde_json::Value::Null)
    }

    /// Number of shards.
    pub fn shard_count(&self) -> u64 {
        self.sequences.div_ceil(self.sequences_per_shard)
    }

    /// The plan of sequence `index`.
    pub fn sequence(&self, index: u64) -> SequencePlan {
        let seed = self.seed;
        let samples = match (self.samples_per_sequence, self.max_samples) {
            (Some(per), Some(max)) => Some(per.min(max.saturating_sub(index * per))),
            (Some(per), None) => Some(per),
            (None, max) => max,
        };
        let unit = |tag: &[u8]| (mix(seed, index, tag) >> 11) as f64 / (1u64 << 53) as f64;
        let (world, start_fraction) = match &self.worlds {
            WorldSource::Procedural => {
                let kind =
                    Kind::PAPER[(mix(seed, index, b"kind") % Kind::PAPER.len() as u64) as usize];
                let world_seed = mix(seed, index, b"world") % 1_000_000_000;
                (
                    format!("procedural:{kind}:{world_seed}"),
                    0.6 * unit(b"start"),
                )
            }
            WorldSource::Named { world } => (world.clone(), 0.0),
            WorldSource::Held { worlds } => (worlds[index as usize % worlds.len()].clone(), 0.0),
        };
        let split = if matches!(self.worlds, WorldSource::Held { .. }) {
            "eval"
        } else if mix(seed, index, b"split").is_multiple_of(self.val_every) && self.sequences > 1 {
            "val"
        } else {
            "train"
        };
        // Free-running sensor clocks: each starts at its own random phase.
        let offsets_ns = [Modality::Lidar, Modality::Radar, Modality::Sonar].map(|m| {
            let tag = [b"phase-".as_slice(), m.name().as_bytes()].concat();
            (unit(&tag) * self.period_ns(m) as f64) as i64
        });
        SequencePlan {
            index,
            world,
            start_fraction,
            samples,
            split: split.to_string(),
            sim_seed: mix(seed, index, b"sim"),
            sensor_seed: mix(seed, index, b"lidar"),
            offsets_ns,
        }
    }

    /// The sequences of shard `shard`.
    pub fn shard_sequences(&self, shard: u64) -> std::ops::Range<u64> {
        let lo = shard * self.sequences_per_shard;
        lo..(lo + self.sequences_per_shard).min(self.sequences)
    }
}

/// Everything needed to make one sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct SequencePlan {
    /// Index within the corpus.
    pub index: u64,
    /// World name.
    pub world: String,
    /// Fraction of the route to skip before starting (procedural worlds).
    pub start_fraction: f64,
    /// Samples to record; `None` until the task ends.
    pub samples: Option<u64>,
    /// `train`, `val` or `eval`.
    pub split: String,
    /// Seed of the simulator (slip, odometry, exploration).
    pub sim_seed: u64,
    /// Seed of the sensor noise.
    pub sensor_seed: u64,
    /// Clock phase of LiDAR, radar and sonar, nanoseconds in [0, period).
    pub offsets_ns: [i64; 3],
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pretrain_has_200k_samples_in_1000_worlds() {
        let c = CorpusConfig::preset("pretrain", 0).expect("known");
        assert_eq!(
            c.sequences * c.samples_per_sequence.expect("fixed"),
            200_000
        );
        let worlds: std::collections::BTreeSet<String> =
            (0..c.sequences).map(|i| c.sequence(i).world).collect();
        assert_eq!(worlds.len(), 1000);
        assert!(c.validate().is_ok());
    }

    #[test]
    fn max_samples_cuts_the_last_sequence() {
        let c = CorpusConfig::preset("quick", 3)
            .expect("known")
            .with_max_samples(450);
        assert_eq!(c.sequences, 3);
        let total: u64 = (0..c.sequences)
            .map(|i| c.sequence(i).samples.expect("fixed"))
            .sum();
        assert_eq!(total, 450);
    }

    #[test]
    fn splits_are_roughly_one_in_ten_and_stable() {
        let c = CorpusConfig::preset("pretrain", 0).expect("known");
        let val = (0..c.sequences)
            .filter(|&i| c.sequence(i).split == "val")
            .count();
        assert!((60..=140).contains(&val), "{val}");
        assert_eq!(c.sequence(17), c.sequence(17));
    }

    #[test]
    fn paired_presets_have_50k_samples_and_eval_holds_the_shipped_worlds() {
        for name in ["paired", "paired-radar", "paired-sonar"] {
            let c = CorpusConfig::preset(name, 0).expect("known");
            assert_eq!(
                c.sequences * c.samples_per_sequence.expect("fixed"),
                50_000,
                "{name}"
            );
            assert!(c.validate().is_ok());
        }
        let eval = CorpusConfig::preset("eval", 0).expect("known");
        let worlds: Vec<String> = (0..eval.sequences)
            .map(|i| eval.sequence(i).world)
            .collect();
        assert_eq!(worlds, EVAL_WORLDS.map(String::from).to_vec());
        assert!((0..eval.sequences).all(|i| eval.sequence(i).split == "eval"));
        // Training presets never draw a shipped world.
        let paired = CorpusConfig::preset("paired", 0).expect("known");
        assert!((0..paired.sequences).all(|i| paired.sequence(i).world.starts_with("procedural:")));
    }

    #[test]
    fn shards_partition_the_sequences() {
        let c = CorpusConfig::preset("quick", 0)
            .expect("known")
            .with_max_samples(1000);
        let covered: Vec<u64> = (0..c.shard_count())
            .flat_map(|s| c.shard_sequences(s))
            .collect();
        assert_eq!(covered, (0..c.sequences).collect::<Vec<_>>());
    }
}
