//! The radar's faults, where they happen in the IWR1443's chain (`radar::signal`):
//!
//! 1. on the propagation paths: a water film on the radome (every scene path loses the
//!    film's two-way transmission; the TX→RX leakage, inside the radome, does not) and extra
//!    multipath (each bounce gains);
//! 2. on the IF samples, after the thermal noise: another radar's crossing chirp (a glitch)
//!    and a parallel one's ghost, both arriving at the antennas, and a raised noise figure;
//! 3. in the receive chain: per-channel phase errors, then dead channels;
//! 4. at the ADC: clipping of I and Q.
//!
//! None of them draws from the radar's own noise stream, so the faulted frame has the same
//! thermal noise as the clean one.

use super::stream::{FrameFaults, Live, RUN, frame_faults, pick};
use super::{FaultId, FaultSpec, Layer, Touch, Touched};
use crate::radar::RadarConfig;
use crate::radar::signal::{self, CHANNELS, Path};
use fft::{Complex32, Complex64};
use std::f64::consts::{PI, TAU};

/// Share of a chirp's IF samples a crossing interferer's glitch covers (SWRA662 Table 2-1's
/// 1 % case).
const GLITCH_SHARE: f64 = 0.01;
/// The ADC's full scale above the frame's IF RMS at the nominal IF gain, dB.
const NOMINAL_HEADROOM_DB: f64 = 12.0;
/// Water's relative permittivity at 77 GHz, 20 °C (Liebe, Hufford & Manabe 1991's
/// double-Debye model: ε₀ = 80.1, ε₁ = 5.37, ε₂ = 3.52, γ₁ = 17.0 GHz, γ₂ = 675 GHz), as
/// ε′ − jε″ for fields going as e^{jωt}.
const WATER_PERMITTIVITY_77GHZ: (f64, f64) = (8.8, -15.9);
/// Half the angular resolution of the 8-element λ/2 array (2/N rad), radians: a bearing's
/// streak or ghost spans this much either side.
const HALF_BEAM_RAD: f64 = 1.0 / CHANNELS as f64;

/// The radar faults of a spec, on one radar's frames.
#[derive(Debug, Clone)]
pub struct RadarFaults {
    faults: FrameFaults,
}

frame_faults!(RadarFaults);

impl RadarFaults {
    /// The `radar.*` entries of `spec`, seeded `seed`.
    pub fn new(spec: &FaultSpec, seed: u64) -> Self {
        RadarFaults {
            faults: FrameFaults::new(spec, Layer::Radar, seed),
        }
    }

    /// Applies the path faults to a frame's scene paths (not its leakage).
    pub fn on_paths(&self, paths: &mut [Path], touches: &mut Vec<Touch>) {
        let f = &self.faults;
        if let Some(l) = f.on(FaultId::RadarRadomeFilm) {
            let loss = radome_two_way_amplitude(l.parameter().abs() * 1e-3);
            for p in paths.iter_mut() {
                p.amplitude *= loss;
            }
            let db = 20.0 * loss.log10();
            touches.push(f.touch(FaultId::RadarRadomeFilm, Touched::Level { db }));
        }
        if let Some(l) = f.on(FaultId::RadarMultipath) {
            let gain = 10f64.powf(l.parameter() / 20.0);
            let mut changed = 0;
            for p in paths.iter_mut().filter(|p| p.bounces > 0) {
                p.amplitude *= gain.powi(i32::from(p.bounces));
                changed += 1;
            }
            if changed > 0 {
                touches.push(f.touch(FaultId::RadarMultipath, Touched::Paths { changed }));
            }
        }
    }

    /// Applies the IF faults to a frame's samples (`[channel][sample]`, with its thermal
    /// noise), in the chain's order (module docs).
    pub fn on_if(&self, config: &RadarConfig, x: &mut [Complex32], touches: &mut Vec<Touch>) {
        let f = &self.faults;
        let k = f.frame();
        if let Some(l) = f.on(FaultId::RadarInterference) {
            let bearing = interferer_bearing(l);
            crossing_glitches(config, l, k, bearing, x);
            touches.push(f.touch(
                FaultId::RadarInterference,
                Touched::Region {
                    range_m: [0.0, config.max_range_m],
                    bearing_rad: [bearing - HALF_BEAM_RAD, bearing + HALF_BEAM_RAD],
                },
            ));
        }
        if let Some(l) = f.on(FaultId::RadarGhosts) {
            let (range_m, bearing) = ghost_place(config, l);
            parallel_ghost(config, l, k, range_m, bearing, x);
            let half_m = config.range_resolution_m();
            touches.push(f.touch(
                FaultId::RadarGhosts,
                Touched::Region {
                    range_m: [range_m - half_m, range_m + half_m],
                    bearing_rad: [bearing - HALF_BEAM_RAD, bearing + HALF_BEAM_RAD],
                },
            ));
        }
        if let Some(l) = f.on(FaultId::RadarNoiseFigure) {
            let db = l.parameter().abs();
            // Extra noise of power σ²(10^(dB/10) − 1) brings the total to σ²·10^(dB/10).
            let s = config.noise_sigma() * (10f64.powf(db / 10.0) - 1.0).sqrt() / 2f64.sqrt();
            for (i, v) in x.iter_mut().enumerate() {
                let (re, im) = (l.normal(k, i as u32, 0), l.normal(k, i as u32, 1));
                *v += Complex32::new((re * s) as f32, (im * s) as f32);
            }
            touches.push(f.touch(FaultId::RadarNoiseFigure, Touched::Level { db }));
        }
        let n = config.adc_samples;
        if let Some(l) = f.on(FaultId::RadarPhaseError) {
            let sigma_rad = l.parameter().abs().to_radians();
            for (v, channel) in x.chunks_mut(n).enumerate() {
                let phi = channel_phase_error(l, v, sigma_rad);
                let rot = Complex32::from_polar(1.0, phi as f32);
                channel.iter_mut().for_each(|s| *s *= rot);
            }
            touches.push(f.touch(
                FaultId::RadarPhaseError,
                Touched::Elements {
                    elements: (0..CHANNELS as u8).collect(),
                },
            ));
        }
        if let Some(l) = f.on(FaultId::RadarDeadChannel) {
            let dead = dead_channels(l);
            for &v in &dead {
                x[v * n..(v + 1) * n].fill(Complex32::new(0.0, 0.0));
            }
            let elements = dead.iter().map(|&v| v as u8).collect();
            touches.push(f.touch(FaultId::RadarDeadChannel, Touched::Elements { elements }));
        }
        if let Some(l) = f.on(FaultId::RadarAdcClipping) {
            let values = clip(x, NOMINAL_HEADROOM_DB - l.parameter().abs());
            if values > 0 {
                touches.push(f.touch(FaultId::RadarAdcClipping, Touched::Clipped { values }));
            }
        }
    }
}

/// The interferer's bearing, once per run: uniform over the ±60° field of view, radians.
fn interferer_bearing(l: &Live) -> f64 {
    (l.draw(RUN, 0, 0) * 2.0 - 1.0) * 60f64.to_radians()
}

/// A crossing chirp's glitch on each TX's chirp: over `GLITCH_SHARE` of the samples from an
/// unrelated start, its beat sweeping once through the IF band (a quadratic phase), arriving
/// from `bearing` (RX phases only: it travels one way). Its energy is set so the range
/// spectrum's floor rises by the fault's dB: L·A² = N·σ²·(10^(dB/10) − 1).
fn crossing_glitches(config: &RadarConfig, l: &Live, k: usize, bearing: f64, x: &mut [Complex32]) {
    let n = config.adc_samples;
    let len = ((GLITCH_SHARE * n as f64).ceil() as usize).clamp(1, n);
    let rise = 10f64.powf(l.parameter().abs() / 10.0) - 1.0;
    let amplitude = config.noise_sigma() * (n as f64 * rise / len as f64).sqrt();
    for tx in 0..2 {
        let start = (l.draw(k, tx, 0) * (n - len + 1) as f64) as usize;
        let phase0 = l.draw(k, tx, 1) * TAU;
        let centre = (len as f64 - 1.0) / 2.0;
        for rx in 0..4 {
            // RX elements λ/2 apart (`signal::if_samples`).
            let array = -PI * rx as f64 * bearing.sin();
            let v = tx as usize * 4 + rx;
            for i in 0..len {
                let d = i as f64 - centre;
                let phase = phase0 + array + PI * d * d / len as f64;
                let (sin, cos) = phase.sin_cos();
                x[v * n + start + i] +=
                    Complex32::new((amplitude * cos) as f32, (amplitude * sin) as f32);
            }
        }
    }
}

/// The ghost's place, once per run: a range inside the heatmap's first 5 m and a bearing
/// within ±50°.
fn ghost_place(config: &RadarConfig, l: &Live) -> (f64, f64) {
    let far_m = config.max_range_m.min(5.0);
    let range_m = 0.5 + l.draw(RUN, 0, 0) * (far_m - 1.0).max(0.0);
    let bearing = (l.draw(RUN, 0, 1) * 2.0 - 1.0) * 50f64.to_radians();
    (range_m, bearing)
}

/// A parallel interferer's constant beat: a tone at the ghost's range from its bearing, with
/// an unrelated phase between TX1's and TX3's chirps. Its amplitude a gives the cell SNR of
/// the fault's dB were the eight channels coherent: a²·8N / σ² = 10^(dB/10).
fn parallel_ghost(
    config: &RadarConfig,
    l: &Live,
    k: usize,
    range_m: f64,
    bearing: f64,
    x: &mut [Complex32],
) {
    let n = config.adc_samples;
    let snr = 10f64.powf(l.parameter().abs() / 10.0);
    let amplitude = config.noise_sigma() * (snr / (CHANNELS * n) as f64).sqrt();
    let tone = Path {
        length_m: 2.0 * range_m,
        sin_dep: 0.0,
        sin_arr: bearing.sin(),
        amplitude,
        phase_rad: l.draw(k, 0, 0) * TAU,
        length_rate_mps: 0.0,
        bounces: 0,
    };
    let ghost = signal::if_samples(config, &[tone], None);
    let tx3 = Complex32::from_polar(1.0, (l.draw(k, 1, 0) * TAU) as f32);
    for (v, (xv, gv)) in x.chunks_mut(n).zip(ghost.chunks(n)).enumerate() {
        let turn = if v >= 4 {
            tx3
        } else {
            Complex32::new(1.0, 0.0)
        };
        for (s, g) in xv.iter_mut().zip(gv) {
            *s += g * turn;
        }
    }
}

/// Channel `v`'s phase error, once per run: normal with 1σ `sigma_rad`.
fn channel_phase_error(l: &Live, v: usize, sigma_rad: f64) -> f64 {
    l.normal(RUN, v as u32, 1) * sigma_rad
}

/// The dead channels, once per run: the first of a seeded shuffle of the eight.
fn dead_channels(l: &Live) -> Vec<usize> {
    let count = l.parameter().abs().round() as usize;
    pick(l, CHANNELS, count)
}

/// Clips I and Q at a full scale `headroom_db` above the frame's IF RMS; returns how many
/// values clipped.
fn clip(x: &mut [Complex32], headroom_db: f64) -> u32 {
    let power: f64 = x.iter().map(|v| f64::from(v.norm_sqr())).sum::<f64>() / x.len() as f64;
    let full_scale = (power.sqrt() * 10f64.powf(headroom_db / 20.0)) as f32;
    let mut clipped = 0;
    for v in x.iter_mut() {
        for c in [&mut v.re, &mut v.im] {
            if c.abs() > full_scale {
                *c = c.signum() * full_scale;
                clipped += 1;
            }
        }
    }
    clipped
}

/// Amplitude transmission of a water film `thickness_m` thick, both ways (|t|²): a lossy slab
/// in air at normal incidence, t = (1 − r²) e^{−jδ} / (1 − r² e^{−2jδ}) with r = (1 − n)/(1 + n),
/// δ = k₀ n d (Born & Wolf, "Principles of optics", § 1.6.4), n = √ε of water at 77 GHz.
pub fn radome_two_way_amplitude(thickness_m: f64) -> f64 {
    if thickness_m <= 0.0 {
        return 1.0;
    }
    let (re, im) = WATER_PERMITTIVITY_77GHZ;
    let n = Complex64::new(re, im).sqrt();
    let one = Complex64::new(1.0, 0.0);
    let r = (one - n) / (one + n);
    let k0 = TAU * 77e9 / signal::C_MPS;
    let delta = n * (k0 * thickness_m);
    let j = Complex64::new(0.0, 1.0);
    let t = (one - r * r) * (-j * delta).exp() / (one - r * r * (-j * delta * 2.0).exp());
    t.norm_sqr()
}

#[cfg(test)]
#[path = "radar_tests.rs"]
mod tests;
