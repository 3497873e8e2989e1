//! The eRTIS in-air imaging sonar (Cosys-Lab; Kerstens et al., "ERTIS: a fully embedded real
//! time 3D imaging sonar sensor for robotic applications", ICRA 2019).
//!
//! - [`mod@array`]: 32 MEMS microphones in the pseudo-random planar layout of Cosys-Lab's
//!   Acoustic-Imaging-Toolbox, the emitter 5 cm above, the 80→20 kHz 2 ms hyperbolic call at
//!   450 kHz; c = 343 m/s.
//! - [`absorption`]: ISO 9613-1 air absorption (≈ 1.3 dB/m at 40 kHz), applied per frequency.
//! - [`echoes`]: specular acoustics — faces echo only near normal incidence, posts from their
//!   normal-incidence point, 90° corners retro-reflect, edges diffract weakly, two-bounce
//!   phantoms.
//! - [`psf`]: the energyscape (matched filter → delay-and-sum over azimuth with the array's
//!   own response → envelope) by point-spread synthesis, [`chain`] the same from microphone
//!   signals for validation; then log → the shared grid.
//!
//! Frame rate 10 Hz: a measurement records 33.3 ms (15,000 samples, echoes to 5.7 m) and the
//! eRTIS is typically run at 10 Hz on robots; the record length bounds it at 30 Hz.
//! Thermal/ambient noise is set so a drywall at 5 m, normal incidence, stands 30 dB above it
//! (an assumption; the toolbox example's σ = 0.1 per sample against unit echoes is of that
//! order after matched filtering and beamforming).

pub mod absorption;
pub mod array;
pub mod chain;
pub mod echoes;
pub mod psf;

use crate::faults::Touch;
use crate::faults::sonar::SonarFaults;
use crate::grid::{Grid, Heatmap};
use absorption::Air;
use echoes::{Disc, Echo};
use psf::{Acoustics, PsfTable};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use sim::field::FieldError;
use sim::surfaces::Surfaces;
use sim::{Pose2, RayCaster};
use std::sync::Arc;

/// eRTIS parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SonarConfig {
    /// Measurements per second. (default: 10)
    pub frame_rate_hz: f64,
    /// Speed of sound, m/s. (default: 343)
    pub speed_of_sound_mps: f64,
    /// The air (ISO 9613-1 absorption).
    pub air: Air,
    /// Farthest echo considered (half the path), metres: the 33.3 ms record. (default: 5.7)
    pub max_range_m: f64,
    /// Whether noise is added. (default: true)
    pub noise: bool,
    /// Level of a drywall at 5 m, normal incidence, above the noise, dB. (default: 30)
    pub reference_snr_db: f64,
}

impl Default for SonarConfig {
    fn default() -> Self {
        SonarConfig {
            frame_rate_hz: 10.0,
            speed_of_sound_mps: 343.0,
            air: Air::default(),
            max_range_m: 5.7,
            noise: true,
            reference_snr_db: 30.0,
        }
    }
}

impl SonarConfig {
    /// Frame period, nanoseconds.
    pub fn period_ns(&self) -> i64 {
        (1e9 / self.frame_rate_hz).round() as i64
    }

    /// Checks the configuration; the error names the field.
    pub fn validate(&self) -> Result<(), FieldError> {
        let checks = [
            (
                self.frame_rate_hz > 0.0 && self.frame_rate_hz <= 30.0,
                "sonar.frame_rate_hz",
                "must be in (0, 30] (the 33.3 ms record)",
            ),
            (
                self.speed_of_sound_mps > 300.0 && self.speed_of_sound_mps < 400.0,
                "sonar.speed_of_sound_mps",
                "must be in (300, 400)",
            ),
            (
                self.max_range_m > 0.0 && self.max_range_m <= 5.7,
                "sonar.max_range_m",
                "must be in (0, 5.7]",
            ),
            (
                (-40.0..=60.0).contains(&self.air.temperature_c),
                "sonar.air.temperature_c",
                "must be in [-40, 60]",
            ),
            (
                (0.0..=100.0).contains(&self.air.humidity_pct),
                "sonar.air.humidity_pct",
                "must be in [0, 100]",
            ),
            (
                self.air.pressure_kpa > 50.0 && self.air.pressure_kpa < 120.0,
                "sonar.air.pressure_kpa",
                "must be in (50, 120)",
            ),
            (
                self.reference_snr_db.is_finite(),
                "sonar.reference_snr_db",
                "must be finite",
            ),
        ];
        FieldError::first_failed(&checks)
    }
}

/// One sonar measurement.
#[derive(Debug, Clone, PartialEq)]
pub struct SonarFrame {
    /// Energyscape amplitude on the grid, `[range][azimuth]`, linear.
    pub energy: Vec<f64>,
    /// Echoes synthesised.
    pub echoes: usize,
    /// Rays cast (occlusion checks).
    pub rays_cast: u64,
}

/// The eRTIS model on one grid.
#[derive(Debug)]
pub struct Sonar {
    config: SonarConfig,
    grid: Grid,
    acoustics: Acoustics,
    table: Arc<PsfTable>,
    noise_amplitude: f64,
}

/// Heatmap: dB above the noise mapped to 0 at 3 dB, to 1 at 53 dB.
const HEATMAP_FLOOR_DB: f64 = 3.0;
const HEATMAP_SPAN_DB: f64 = 50.0;
/// Background removal factor of the toolbox (`generate2DEnergyscape.m`).
const BACKGROUND_FACTOR: f64 = 1.5;

impl Sonar {
    /// A sonar rendering onto `grid`.
    pub fn new(config: SonarConfig, grid: Grid) -> Self {
        let acoustics = Acoustics::new(config.air, config.speed_of_sound_mps);
        let table = psf::shared_table(&acoustics, &grid);
        let drywall = sim::MaterialTable::builtin();
        let r = drywall
            .id("drywall")
            .map(|id| drywall.get(id).sonar.reflectance)
            .unwrap_or(1.0);
        let reference = r / (2.0 * 5.0) * acoustics.absorption_gain(10.0);
        Sonar {
            noise_amplitude: reference / 10f64.powf(config.reference_snr_db / 20.0),
            config,
            grid,
            acoustics,
            table,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &SonarConfig {
        &self.config
    }

    /// The grid it renders onto.
    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    /// The acoustics (call spectrum, absorption).
    pub fn acoustics(&self) -> &Acoustics {
        &self.acoustics
    }

    /// The beam table.
    pub fn table(&self) -> &PsfTable {
        &self.table
    }

    /// Mean noise amplitude per cell.
    pub fn noise_amplitude(&self) -> f64 {
        self.noise_amplitude
    }

    /// Echoes seen from the sensor pose.
    pub fn echoes(
        &self,
        scene: &dyn RayCaster,
        surfaces: &Surfaces,
        discs: &[Disc],
        world_from_sensor: Pose2,
        rays: &mut u64,
    ) -> Vec<Echo> {
        echoes::echoes(
            scene,
            surfaces,
            discs,
            world_from_sensor,
            self.config.max_range_m,
            rays,
        )
    }

    /// The energyscape of `echoes`, with noise from `rng` when enabled.
    pub fn energyscape(&self, echoes: &[Echo], rng: &mut ChaCha8Rng) -> Vec<f64> {
        self.energyscape_with(echoes, rng, &self.table, 1.0)
    }

    /// [`Sonar::energyscape`] through `table` (the array's beam), the noise's amplitude
    /// times `noise_gain`; the same draws from `rng` whatever the two are.
    fn energyscape_with(
        &self,
        echoes: &[Echo],
        rng: &mut ChaCha8Rng,
        table: &PsfTable,
        noise_gain: f64,
    ) -> Vec<f64> {
        let mut e = psf::synthesize(&self.acoustics, table, &self.grid, echoes);
        if self.config.noise {
            let s = self.noise_amplitude / std::f64::consts::SQRT_2 * noise_gain;
            for v in &mut e {
                let re: f64 = rand::RngExt::sample(rng, StandardNormal);
                let im: f64 = rand::RngExt::sample(rng, StandardNormal);
                *v = (*v * *v + s * s * (re * re + im * im)).sqrt();
            }
        }
        e
    }

    /// Measures one frame.
    pub fn measure(
        &self,
        scene: &dyn RayCaster,
        surfaces: &Surfaces,
        discs: &[Disc],
        world_from_sensor: Pose2,
        rng: &mut ChaCha8Rng,
    ) -> SonarFrame {
        let none = SonarFaults::new(&crate::faults::FaultSpec::default(), 0);
        self.measure_faulted(scene, surfaces, discs, world_from_sensor, rng, &none)
            .0
    }

    /// [`Sonar::measure`] with `faults` (whose frame the caller has begun) on the echoes, the
    /// microphones and the noise; the noise draws from `rng` are the clean frame's.
    pub fn measure_faulted(
        &self,
        scene: &dyn RayCaster,
        surfaces: &Surfaces,
        discs: &[Disc],
        world_from_sensor: Pose2,
        rng: &mut ChaCha8Rng,
        faults: &SonarFaults,
    ) -> (SonarFrame, Vec<Touch>) {
        let mut rays = 0;
        let mut echoes = self.echoes(scene, surfaces, discs, world_from_sensor, &mut rays);
        let mut touches = Vec::new();
        faults.on_echoes(self, &mut echoes, &mut touches);
        let dead = faults.dead_mics(&mut touches);
        let table = if dead == 0 {
            self.table.clone()
        } else {
            psf::shared_table_dead(&self.acoustics, &self.grid, dead)
        };
        let noise_gain = faults.noise_gain(dead, &mut touches);
        let frame = SonarFrame {
            energy: self.energyscape_with(&echoes, rng, &table, noise_gain),
            echoes: echoes.len(),
            rays_cast: rays,
        };
        (frame, touches)
    }

    /// The heatmap of an energyscape: background removal, log, 3 dB above the noise → 0,
    /// 53 dB → 1.
    ///
    /// Background removal is the toolbox's step 8 (`sensor-reference.md` §1.4): subtract
    /// 1.5 × the mean over azimuth of each range row and clip at 0, which takes out the
    /// range rings a 32-element delay-and-sum array leaves around every strong echo.
    pub fn heatmap(&self, energy: &[f64]) -> Heatmap {
        let floor_db = 20.0 * self.noise_amplitude.log10() + HEATMAP_FLOOR_DB;
        let cols = self.grid.azimuth_bins as usize;
        let mut values = Vec::with_capacity(energy.len());
        for row in energy.chunks(cols) {
            let mean = row.iter().sum::<f64>() / cols as f64;
            values.extend(row.iter().map(|&e| {
                let kept = (e - BACKGROUND_FACTOR * mean).max(0.0) + self.noise_amplitude;
                ((20.0 * kept.log10() - floor_db) / HEATMAP_SPAN_DB).clamp(0.0, 1.0) as f32
            }));
        }
        Heatmap {
            grid: self.grid,
            values,
        }
    }
}

#[cfg(test)]
mod tests;
