//! TI IWR1443 77 GHz FMCW radar (IWR1443BOOST, 3 TX / 4 RX, TDM-MIMO).
//!
//! Configuration: the TI Visualizer's `best_range_res` 2-D profile for xWR14xx, SDK 01.02, as
//! shipped in radar-lab/ti_mmwave_rospkg `cfg/1443_2d.cfg` (`shared/reference/sensor-reference.md`
//! §2.1): `profileCfg 0 77 39 7 57.14 0 0 70 1 240 4884 0 0 30` — 77 GHz start, 70 MHz/µs,
//! 240 complex ADC samples at 4.884 Msps (ADC start 7 µs, idle 39 µs, ramp end 57.14 µs),
//! TX1 + TX3 in TDM (`channelCfg 15 5 0`), 30 frames/s (`frameCfg … 33.333 …`). Derived
//! (§2.2): sampled bandwidth B = S·N/f_s = 3.44 GHz, range resolution c/2B = 4.36 cm, bin
//! spacing with a 256-point FFT 4.09 cm, unambiguous range 10.46 m. Virtual array (§2.3):
//! RX at 0, λ/2, λ, 3λ/2 and TX3 2λ from TX1 → 8 elements at λ/2, resolution ≈ 2/N rad = 14.3°.
//!
//! A frame:
//! 1. [`scatter`]: 720 rays over ±90° give surface patches (backscatter lobe per material,
//!    random phase → speckle); people are patches too.
//! 2. [`multipath`]: the image method adds first- and second-order bounce paths off every
//!    planar face (ghosts at half the total path length, along their departure and arrival
//!    directions); near-range TX→RX leakage is one more path.
//! 3. [`signal`]: IF samples per virtual channel (with thermal noise), range window, range
//!    FFT, angle FFT zero-padded over the 8 channels (rustfft), |·|².
//! 4. [`Radar::heatmap`]: dB above the noise floor, resampled onto the shared grid.
//!
//! Antenna: the one-way amplitude pattern is taken as cos θ (power −6 dB at ±60° one way,
//! −12 dB two way), the reference's ±60° field of view; TI's pattern for this board was not
//! found (§2.4). Thermal noise is set so a 1 m² point target at 10 m on boresight has 15 dB
//! SNR per range-angle cell of a single chirp pair (an assumption of the same order as TI's
//! range estimates for this class of device), plus the 12 dB of the frame's 16 chirp loops
//! (`frameCfg … 16 …`) integrated coherently at zero Doppler, as TI's range-azimuth heat map
//! is formed; one chirp pair is synthesised with the noise of the integrated frame.

pub mod multipath;
pub mod scatter;
pub mod signal;

use crate::faults::Touch;
use crate::faults::radar::RadarFaults;
use crate::grid::{Grid, Heatmap};
use glam::DVec2;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use signal::{CHANNELS, Chain, Path, RangeAngleMap};
use sim::field::FieldError;
use sim::surfaces::Surfaces;
use sim::{Pose2, RayCaster};

/// The range window.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Window {
    /// No taper: Rayleigh range resolution c/2B, −13 dB range sidelobes.
    Rectangular,
    /// Hann: −31 dB sidelobes, main lobe 1.44× wider at −3 dB.
    Hann,
}

/// IWR1443 parameters; defaults are the `1443_2d.cfg` profile (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RadarConfig {
    /// Chirp start frequency, Hz. (default: 77e9)
    pub start_frequency_hz: f64,
    /// Chirp slope, Hz/s. (default: 70e12 = 70 MHz/µs)
    pub slope_hz_per_s: f64,
    /// Complex ADC samples per chirp. (default: 240)
    pub adc_samples: usize,
    /// ADC sample rate, Hz. (default: 4.884e6)
    pub sample_rate_hz: f64,
    /// ADC start time after the ramp starts, s. (default: 7e-6)
    pub adc_start_s: f64,
    /// Chirp repetition period (idle + ramp end), s: TX3 fires this long after TX1.
    /// (default: 96.14e-6)
    pub chirp_period_s: f64,
    /// Frames per second. (default: 30)
    pub frame_rate_hz: f64,
    /// Range FFT length (zero padding). (default: 256)
    pub range_fft_size: usize,
    /// Angle FFT length over the 8 virtual channels (zero padding). (default: 64)
    pub angle_fft_size: usize,
    /// Range window. (default: rectangular — range resolution c/2B)
    pub range_window: Window,
    /// Rays cast over ±90° per frame. (default: 720)
    pub rays: usize,
    /// Farthest scatterer considered, metres (inside the 10.46 m unambiguous range).
    /// (default: 10)
    pub max_range_m: f64,
    /// Whether thermal noise is added. (default: true)
    pub noise: bool,
    /// Whether multipath paths are added. (default: true)
    pub multipath: bool,
    /// Near-range TX→RX leakage above the noise floor, dB. (default: 30)
    pub leakage_db: f64,
}

impl Default for RadarConfig {
    fn default() -> Self {
        RadarConfig {
            start_frequency_hz: 77e9,
            slope_hz_per_s: 70e12,
            adc_samples: 240,
            sample_rate_hz: 4.884e6,
            adc_start_s: 7e-6,
            chirp_period_s: 96.14e-6,
            frame_rate_hz: 30.0,
            range_fft_size: 256,
            angle_fft_size: 64,
            range_window: Window::Rectangular,
            rays: 720,
            max_range_m: 10.0,
            noise: true,
            multipath: true,
            leakage_db: 30.0,
        }
    }
}

/// SNR of a 1 m² target at 10 m on boresight per range-angle cell, dB: 15 dB per chirp
/// pair + 10 log₁₀ 16 for the integrated loops (module docs).
const REFERENCE_SNR_DB: f64 = 15.0 + 12.04;
/// Multipath is traced from every this-many-th scatterer (power scaled to match).
const MULTIPATH_DECIMATION: usize = 4;
/// Scatterers farther than this make no multipath that lands on a 5 m grid, metres.
const MULTIPATH_RANGE_M: f64 = 5.5;
/// Paths this far below the per-cell noise floor are not synthesised (with noise on), dB.
pub const NEGLIGIBLE_DB: f64 = 20.0;
/// Range of the TX→RX coupling path, metres.
const LEAKAGE_RANGE_M: f64 = 0.04;
/// Heatmap: dB above the noise floor mapped to 0, and the span mapped onto [0, 1].
const HEATMAP_FLOOR_DB: f64 = 3.0;
const HEATMAP_SPAN_DB: f64 = 50.0;

impl RadarConfig {
    /// Sampled bandwidth B = S · N / f_s, Hz.
    pub fn bandwidth_hz(&self) -> f64 {
        self.slope_hz_per_s * self.adc_samples as f64 / self.sample_rate_hz
    }

    /// Range resolution c / 2B, metres.
    pub fn range_resolution_m(&self) -> f64 {
        signal::C_MPS / (2.0 * self.bandwidth_hz())
    }

    /// Range of one FFT bin, metres.
    pub fn range_bin_m(&self) -> f64 {
        signal::C_MPS * self.sample_rate_hz
            / (2.0 * self.slope_hz_per_s * self.range_fft_size as f64)
    }

    /// Wavelength at the centre of the sampled sweep, metres.
    pub fn wavelength_m(&self) -> f64 {
        let centre = self.start_frequency_hz
            + self.slope_hz_per_s
                * (self.adc_start_s + 0.5 * self.adc_samples as f64 / self.sample_rate_hz);
        signal::C_MPS / centre
    }

    /// Frame period, nanoseconds.
    pub fn period_ns(&self) -> i64 {
        (1e9 / self.frame_rate_hz).round() as i64
    }

    /// Standard deviation of the complex thermal noise per IF sample.
    pub fn noise_sigma(&self) -> f64 {
        // A 1 m² target at 10 m: amplitude 1/R² = 0.01, coherent gain N·8 after both FFTs;
        // noise power per cell σ²·N·8. SNR = (0.01 N 8)² / (σ² N 8).
        let gain = (self.adc_samples * CHANNELS) as f64;
        (0.01f64.powi(2) * gain / 10f64.powf(REFERENCE_SNR_DB / 10.0)).sqrt()
    }

    /// Checks the configuration; the error names the field.
    pub fn validate(&self) -> Result<(), FieldError> {
        let checks = [
            (
                self.adc_samples >= 16 && self.adc_samples <= 4096,
                "radar.adc_samples",
                "must be in 16..=4096",
            ),
            (
                self.range_fft_size >= self.adc_samples && self.range_fft_size <= 16384,
                "radar.range_fft_size",
                "must be in adc_samples..=16384",
            ),
            (
                self.angle_fft_size >= CHANNELS && self.angle_fft_size <= 4096,
                "radar.angle_fft_size",
                "must be in 8..=4096",
            ),
            (
                self.sample_rate_hz > 0.0
                    && self.slope_hz_per_s > 0.0
                    && self.start_frequency_hz > 1e9,
                "radar.chirp",
                "sample rate and slope must be positive, the start frequency above 1 GHz",
            ),
            (
                self.frame_rate_hz > 0.0 && self.frame_rate_hz <= 1000.0,
                "radar.frame_rate_hz",
                "must be in (0, 1000]",
            ),
            (
                self.rays >= 16 && self.rays <= 100_000,
                "radar.rays",
                "must be in 16..=100000",
            ),
            (
                self.max_range_m > 0.0
                    && self.max_range_m < self.range_bin_m() * self.range_fft_size as f64,
                "radar.max_range_m",
                "must be inside the unambiguous range",
            ),
            (
                self.leakage_db.is_finite(),
                "radar.leakage_db",
                "must be finite",
            ),
        ];
        FieldError::first_failed(&checks)
    }
}

/// One radar frame.
#[derive(Debug, Clone, PartialEq)]
pub struct RadarFrame {
    /// The range-angle power map.
    pub map: RangeAngleMap,
    /// Rays cast (scatterers and multipath visibility).
    pub rays_cast: u64,
    /// Propagation paths synthesised.
    pub paths: usize,
}

/// The IWR1443 model.
#[derive(Debug)]
pub struct Radar {
    config: RadarConfig,
    chain: Chain,
}

/// One-way antenna amplitude gain at `bearing_rad` (module docs).
pub fn antenna_gain(bearing_rad: f64) -> f64 {
    bearing_rad.cos().max(0.0)
}

impl Radar {
    /// A radar with `config` (which must pass [`RadarConfig::validate`]).
    pub fn new(config: RadarConfig) -> Self {
        Radar {
            chain: Chain::new(&config),
            config,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &RadarConfig {
        &self.config
    }

    /// Every propagation path of a frame from the sensor pose: scatterers, multipath, and last
    /// the leakage.
    pub fn paths(
        &self,
        scene: &dyn RayCaster,
        surfaces: &Surfaces,
        world_from_sensor: Pose2,
        sensor_velocity: DVec2,
        rays: &mut u64,
    ) -> Vec<Path> {
        let origin = world_from_sensor.translation();
        let scatterers = scatter::cast(
            scene,
            world_from_sensor,
            std::f64::consts::FRAC_PI_2,
            self.config.rays,
            self.config.max_range_m,
            rays,
        );
        let mut paths = Vec::with_capacity(scatterers.len() * 2 + 1);
        let mirrors = if self.config.multipath {
            multipath::mirrors(surfaces, origin)
        } else {
            Vec::new()
        };
        for (k, s) in scatterers.iter().enumerate() {
            let near = s.point.distance(origin) < MULTIPATH_RANGE_M;
            if self.config.multipath && near && k % MULTIPATH_DECIMATION == 0 {
                // This scatterer stands for the decimated ones around it: its direct path
                // keeps its own power, its multipath carries theirs too.
                let legs = multipath::legs(scene, surfaces, &mirrors, origin, s, rays);
                let start = paths.len();
                multipath::paths(
                    s,
                    &legs,
                    world_from_sensor,
                    sensor_velocity,
                    antenna_gain,
                    &mut paths,
                );
                let scale = (MULTIPATH_DECIMATION as f64).sqrt();
                for p in &mut paths[start + 1..] {
                    p.amplitude *= scale;
                }
            } else {
                let legs = [multipath::Leg {
                    length_m: s.point.distance(origin),
                    dir: (s.point - origin).normalize(),
                    gain: 1.0,
                    cos_incidence: (-(s.point - origin).normalize().dot(s.normal)).abs(),
                }];
                multipath::paths(
                    s,
                    &legs,
                    world_from_sensor,
                    sensor_velocity,
                    antenna_gain,
                    &mut paths,
                );
            }
        }
        paths.push(self.leakage());
        paths
    }

    /// The TX→RX coupling path: boresight, 4 cm, `leakage_db` above the noise floor.
    fn leakage(&self) -> Path {
        let cell_noise = (signal::noise_power(&self.config) as f64).sqrt();
        let gain: f64 = signal::window(&self.config)
            .iter()
            .map(|&w| w as f64)
            .sum::<f64>()
            * CHANNELS as f64;
        Path {
            length_m: 2.0 * LEAKAGE_RANGE_M,
            sin_dep: 0.0,
            sin_arr: 0.0,
            amplitude: cell_noise * 10f64.powf(self.config.leakage_db / 20.0) / gain,
            phase_rad: 0.0,
            length_rate_mps: 0.0,
            bounces: 0,
        }
    }

    /// Synthesises the frame of `paths` (noise drawn from `rng` if enabled).
    ///
    /// With noise on, paths whose own peak would sit more than [`NEGLIGIBLE_DB`] below the
    /// noise floor are left out: each adds under 1 % of the noise power even in its own cell.
    pub fn frame(&self, paths: &[Path], rng: &mut ChaCha8Rng) -> RangeAngleMap {
        self.frame_faulted(paths, rng, None, &mut Vec::new())
    }

    /// [`Radar::frame`] with `faults`' IF faults on the samples before the FFTs; what they
    /// touched goes to `touches`.
    pub(crate) fn frame_faulted(
        &self,
        paths: &[Path],
        rng: &mut ChaCha8Rng,
        faults: Option<&RadarFaults>,
        touches: &mut Vec<Touch>,
    ) -> RangeAngleMap {
        let mut x = if self.config.noise {
            let gain = (self.config.adc_samples * CHANNELS) as f64;
            let floor = (signal::noise_power(&self.config) as f64).sqrt() / gain;
            let threshold = floor * 10f64.powf(-NEGLIGIBLE_DB / 20.0);
            let kept: Vec<Path> = paths
                .iter()
                .filter(|p| p.amplitude >= threshold)
                .copied()
                .collect();
            signal::if_samples(&self.config, &kept, Some(rng))
        } else {
            signal::if_samples(&self.config, paths, None)
        };
        if let Some(faults) = faults {
            faults.on_if(&self.config, &mut x, touches);
        }
        signal::range_angle_map(&self.config, &self.chain, &x)
    }

    /// Measures one frame from the sensor pose (`sensor_velocity` in the world frame).
    pub fn measure(
        &self,
        scene: &dyn RayCaster,
        surfaces: &Surfaces,
        world_from_sensor: Pose2,
        sensor_velocity: DVec2,
        rng: &mut ChaCha8Rng,
    ) -> RadarFrame {
        let none = RadarFaults::new(&crate::faults::FaultSpec::default(), 0);
        self.measure_faulted(
            scene,
            surfaces,
            world_from_sensor,
            sensor_velocity,
            rng,
            &none,
        )
        .0
    }

    /// [`Radar::measure`] with `faults` (whose frame the caller has begun): the path faults on
    /// the scene's paths, the IF faults on the samples. The thermal noise is the clean
    /// frame's, drawn from `rng` alike; the faults draw from their own streams.
    pub fn measure_faulted(
        &self,
        scene: &dyn RayCaster,
        surfaces: &Surfaces,
        world_from_sensor: Pose2,
        sensor_velocity: DVec2,
        rng: &mut ChaCha8Rng,
        faults: &RadarFaults,
    ) -> (RadarFrame, Vec<Touch>) {
        let mut rays = 0;
        let mut paths = self.paths(
            scene,
            surfaces,
            world_from_sensor,
            sensor_velocity,
            &mut rays,
        );
        let mut touches = Vec::new();
        // The last path is the TX→RX leakage, inside the radome ([`Radar::paths`]).
        if let Some((_leakage, scene_paths)) = paths.split_last_mut() {
            faults.on_paths(scene_paths, &mut touches);
        }
        let map = self.frame_faulted(&paths, rng, Some(faults), &mut touches);
        let frame = RadarFrame {
            map,
            rays_cast: rays,
            paths: paths.len(),
        };
        (frame, touches)
    }

    /// The heatmap of a map on `grid`: power in dB above the noise floor, 3 dB → 0 and 53 dB →
    /// 1, bilinear in (range, sin θ).
    pub fn heatmap(map: &RangeAngleMap, grid: &Grid) -> Heatmap {
        let mut h = Heatmap::zeros(*grid);
        let floor_db = 10.0 * (map.noise_power.max(1e-30) as f64).log10() + HEATMAP_FLOOR_DB;
        let w = grid.azimuth_bins as usize;
        let columns: Vec<f64> = (0..w)
            .map(|j| (grid.azimuth_of(j).sin() + 1.0) * 0.5 * map.angle_bins as f64)
            .collect();
        for i in 0..grid.range_bins as usize {
            let fk = grid.range_of(i) / map.range_bin_m;
            for (j, &fj) in columns.iter().enumerate() {
                let p = map.sample(fk, fj) as f64;
                let db = 10.0 * p.max(1e-30).log10();
                h.values[i * w + j] = ((db - floor_db) / HEATMAP_SPAN_DB).clamp(0.0, 1.0) as f32;
            }
        }
        h
    }
}

#[cfg(test)]
mod tests;
