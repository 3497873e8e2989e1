//! The FMCW signal chain: IF samples per virtual channel → window → range FFT → angle FFT.
//!
//! A propagation path of total length L (transmitter → … → receiver) delays the chirp by
//! τ = L / c. De-chirping leaves the beat tone s\[n\] = A exp(j(2π S τ n / f_s + 2π f₀' τ)),
//! f₀' the frequency at the first ADC sample (Stove, "Linear FMCW radar techniques", IEE
//! Proc. F 139(5), 1992). The virtual channel (TX t, RX r) adds the array phase
//! −2π (y_t sin θ_dep + y_r sin θ_arr) / λ, and TX3's chirp, one chirp period later, sees the
//! path length changed by its rate: TDM-MIMO's motion-induced phase.

use super::RadarConfig;
use fft::Complex32;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use std::f64::consts::TAU;

/// Speed of light, m/s.
pub const C_MPS: f64 = 299_792_458.0;
/// Virtual channels: 2 TX (TX1, TX3) × 4 RX.
pub const CHANNELS: usize = 8;

/// One propagation path, in the sensor frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Path {
    /// Total length transmitter → … → receiver, metres (twice the apparent range).
    pub length_m: f64,
    /// Sine of the departure azimuth (counter-clockwise from boresight).
    pub sin_dep: f64,
    /// Sine of the arrival azimuth.
    pub sin_arr: f64,
    /// Amplitude at the receiver (linear).
    pub amplitude: f64,
    /// Phase added at the scatterer, radians (speckle).
    pub phase_rad: f64,
    /// Rate of change of the path length, m/s.
    pub length_rate_mps: f64,
    /// Specular bounces besides the scatterer (0 for a direct return, 1 or 2 for multipath).
    pub bounces: u8,
}

/// The range-angle power map of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct RangeAngleMap {
    /// Range FFT bins (rows).
    pub range_bins: usize,
    /// Angle FFT bins (columns), ordered by sin θ from −1 upwards: column j is
    /// sin θ = −1 + 2 j / angle_bins.
    pub angle_bins: usize,
    /// Range of one range bin, metres.
    pub range_bin_m: f64,
    /// Power per cell, `[range][angle]`.
    pub power: Vec<f32>,
    /// Mean thermal-noise power per cell.
    pub noise_power: f32,
}

impl RangeAngleMap {
    /// Power at (range bin, angle column).
    pub fn at(&self, k: usize, j: usize) -> f32 {
        self.power[k * self.angle_bins + j]
    }

    /// The angle column nearest to sin θ = `u`.
    pub fn angle_column(&self, u: f64) -> usize {
        let j = ((u + 1.0) * 0.5 * self.angle_bins as f64).round() as i64;
        j.clamp(0, self.angle_bins as i64 - 1) as usize
    }

    /// Power at fractional (range bin, angle column), bilinear.
    pub fn sample(&self, fk: f64, fj: f64) -> f32 {
        let k0 = fk.floor().clamp(0.0, (self.range_bins - 1) as f64) as usize;
        let j0 = fj.floor().clamp(0.0, (self.angle_bins - 1) as f64) as usize;
        let k1 = (k0 + 1).min(self.range_bins - 1);
        let j1 = (j0 + 1).min(self.angle_bins - 1);
        let (tk, tj) = (
            (fk - k0 as f64).clamp(0.0, 1.0) as f32,
            (fj - j0 as f64).clamp(0.0, 1.0) as f32,
        );
        let top = self.at(k0, j0) * (1.0 - tj) + self.at(k0, j1) * tj;
        let bottom = self.at(k1, j0) * (1.0 - tj) + self.at(k1, j1) * tj;
        top * (1.0 - tk) + bottom * tk
    }
}

/// The range window, one weight per ADC sample.
pub fn window(config: &RadarConfig) -> Vec<f32> {
    let n = config.adc_samples;
    match config.range_window {
        super::Window::Rectangular => vec![1.0; n],
        super::Window::Hann => (0..n)
            .map(|i| (0.5 - 0.5 * (TAU * i as f64 / (n - 1) as f64).cos()) as f32)
            .collect(),
    }
}

/// Mean thermal-noise power per range-angle cell after both FFTs.
pub fn noise_power(config: &RadarConfig) -> f32 {
    let w2: f32 = window(config).iter().map(|w| w * w).sum();
    (config.noise_sigma() * config.noise_sigma()) as f32 * w2 * CHANNELS as f32
}

/// IF samples, `[channel][sample]`, for `paths`, plus thermal noise when `rng` is given.
///
/// The beat tone of each path is generated in eight interleaved lanes (sample i in lane
/// i mod 8, advanced by rot⁸), so a path costs nine sin/cos and vectorised multiply-adds; the
/// accumulators are split into real and imaginary planes for the same reason.
pub fn if_samples(
    config: &RadarConfig,
    paths: &[Path],
    rng: Option<&mut ChaCha8Rng>,
) -> Vec<Complex32> {
    const LANES: usize = 8;
    let n = config.adc_samples;
    let blocks = n.div_ceil(LANES);
    let padded = blocks * LANES;
    let mut re = vec![0.0f32; CHANNELS * padded];
    let mut im = vec![0.0f32; CHANNELS * padded];
    let lambda = config.wavelength_m();
    let f_start = config.start_frequency_hz + config.slope_hz_per_s * config.adc_start_s;
    // Element positions along the array (y, metres): TX1 at 0, TX3 at 2λ; RX at 0…3λ/2.
    let y_tx = [0.0, 2.0 * lambda];
    let y_rx = [0.0, 0.5 * lambda, lambda, 1.5 * lambda];
    let mut base_re = vec![0.0f32; padded];
    let mut base_im = vec![0.0f32; padded];
    for p in paths {
        let tau = p.length_m / C_MPS;
        let omega = TAU * config.slope_hz_per_s * tau / config.sample_rate_hz;
        let phi0 = TAU * f_start * tau + p.phase_rad;
        let (mut zr, mut zi) = ([0.0f32; LANES], [0.0f32; LANES]);
        for l in 0..LANES {
            let (s, c) = (phi0 + omega * l as f64).rem_euclid(TAU).sin_cos();
            zr[l] = c as f32;
            zi[l] = s as f32;
        }
        let (s8, c8) = (omega * LANES as f64).rem_euclid(TAU).sin_cos();
        let (rr, ri) = (c8 as f32, s8 as f32);
        for b in 0..blocks {
            let o = b * LANES;
            base_re[o..o + LANES].copy_from_slice(&zr);
            base_im[o..o + LANES].copy_from_slice(&zi);
            for l in 0..LANES {
                let (a, bi) = (zr[l], zi[l]);
                zr[l] = a * rr - bi * ri;
                zi[l] = a * ri + bi * rr;
            }
        }
        let tdm = TAU * f_start * p.length_rate_mps * config.chirp_period_s / C_MPS;
        for (t, &yt) in y_tx.iter().enumerate() {
            for (r, &yr) in y_rx.iter().enumerate() {
                let phase = -TAU * (yt * p.sin_dep + yr * p.sin_arr) / lambda
                    + if t == 1 { tdm } else { 0.0 };
                let (s, c) = phase.rem_euclid(TAU).sin_cos();
                let (cr, ci) = ((p.amplitude * c) as f32, (p.amplitude * s) as f32);
                let v = t * 4 + r;
                let xr = &mut re[v * padded..(v + 1) * padded];
                let xi = &mut im[v * padded..(v + 1) * padded];
                for ((xr, xi), (&br, &bi)) in xr
                    .iter_mut()
                    .zip(xi.iter_mut())
                    .zip(base_re.iter().zip(&base_im))
                {
                    *xr += cr * br - ci * bi;
                    *xi += cr * bi + ci * br;
                }
            }
        }
    }
    let mut x: Vec<Complex32> = (0..CHANNELS)
        .flat_map(|v| (0..n).map(move |i| (v, i)))
        .map(|(v, i)| Complex32::new(re[v * padded + i], im[v * padded + i]))
        .collect();
    if let Some(rng) = rng {
        let s = (config.noise_sigma() / std::f64::consts::SQRT_2) as f32;
        for xv in x.iter_mut() {
            let re: f32 = rng.sample(StandardNormal);
            let im: f32 = rng.sample(StandardNormal);
            *xv += Complex32::new(re * s, im * s);
        }
    }
    x
}

/// Windowed range FFT of one channel's samples, zero-padded to `n_fft`; returns the spectrum.
pub fn range_spectrum(config: &RadarConfig, samples: &[Complex32], n_fft: usize) -> Vec<Complex32> {
    let w = window(config);
    let mut buf = vec![Complex32::new(0.0, 0.0); n_fft];
    for (b, (s, w)) in buf.iter_mut().zip(samples.iter().zip(&w)) {
        *b = s * *w;
    }
    fft::forward_f32(n_fft).process(&mut buf);
    buf
}

/// The planned FFTs and window of a configuration.
pub struct Chain {
    window: Vec<f32>,
    range_fft: std::sync::Arc<dyn fft::Fft<f32>>,
    angle_fft: std::sync::Arc<dyn fft::Fft<f32>>,
}

impl std::fmt::Debug for Chain {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Chain")
            .field("range_fft", &self.range_fft.len())
            .field("angle_fft", &self.angle_fft.len())
            .finish()
    }
}

impl Chain {
    /// Plans the FFTs of `config`.
    pub fn new(config: &RadarConfig) -> Self {
        Chain {
            window: window(config),
            range_fft: fft::forward_f32(config.range_fft_size),
            angle_fft: fft::forward_f32(config.angle_fft_size),
        }
    }
}

/// The range-angle map of IF samples: range FFT per channel, then the angle FFT over the
/// eight virtual channels zero-padded to `angle_fft_size`, |·|².
pub fn range_angle_map(config: &RadarConfig, chain: &Chain, x: &[Complex32]) -> RangeAngleMap {
    let n = config.adc_samples;
    let nr = config.range_fft_size;
    let na = config.angle_fft_size;
    let (range_fft, angle_fft, w) = (&chain.range_fft, &chain.angle_fft, &chain.window);
    let mut spectra = vec![Complex32::new(0.0, 0.0); CHANNELS * nr];
    for v in 0..CHANNELS {
        let row = &mut spectra[v * nr..(v + 1) * nr];
        for (b, (s, w)) in row.iter_mut().zip(x[v * n..(v + 1) * n].iter().zip(w)) {
            *b = s * *w;
        }
        range_fft.process(row);
    }
    let mut power = vec![0.0f32; nr * na];
    let mut buf = vec![Complex32::new(0.0, 0.0); na];
    for k in 0..nr {
        buf.fill(Complex32::new(0.0, 0.0));
        for v in 0..CHANNELS {
            buf[v] = spectra[v * nr + k];
        }
        angle_fft.process(&mut buf);
        // FFT bin m holds sin θ = −2m/na (mod 2): column j = (na/2 − m) mod na.
        for (m, b) in buf.iter().enumerate() {
            let j = (na / 2 + na - m) % na;
            power[k * na + j] = b.norm_sqr();
        }
    }
    RangeAngleMap {
        range_bins: nr,
        angle_bins: na,
        range_bin_m: config.range_bin_m(),
        power,
        noise_power: noise_power(config),
    }
}
