//! The energyscape by point-spread synthesis, and what it shares with the full chain.
//!
//! The matched filter turns each echo into the call's autocorrelation (band 20–80 kHz, as
//! Cosys-Lab's `generalizedMatchedFilter.m` keeps); delay-and-sum steered to θ adds the 32
//! microphones' copies, offset by y_m (sin θ − sin θ_echo) / c for a far source. The envelope
//! of that sum, taken as its maximum over each range cell (a 3.9 cm cell spans 227 µs, far
//! more than the ~17 µs envelope, so it needs no further low-pass — the toolbox's 5 kHz
//! envelope filter serves its decimation, which the grid replaces), depends only on
//! u = sin θ − sin θ_echo and the time offset: one table B(u, δ) for the array. Each echo then paints
//! A · G_abs(L) · B(sin θ_j − sin θ_e, t_i − L/c) into cell (i, j), echoes adding in power.
//! [`super::chain`] computes the same quantity from microphone signals; tests show the two
//! agree.

use super::absorption::Air;
use super::array::{Call, MICROPHONES_YZ_M};
use super::echoes::Echo;
use crate::grid::Grid;
use fft::Complex64;
use std::f64::consts::TAU;
use std::sync::{Arc, Mutex, OnceLock};

/// FFT length of the record (15,000 samples of 33.3 ms at 450 kHz, padded).
pub const N_FFT: usize = 16384;
/// Matched-filter pass band, Hz (strictly inside, as the toolbox).
pub const BAND_HZ: (f64, f64) = (20e3, 80e3);

/// The call's spectrum, its matched-filter autocorrelation, and air absorption.
#[derive(Debug, Clone)]
pub struct Acoustics {
    /// Sample rate, Hz.
    pub sample_rate_hz: f64,
    /// Speed of sound, m/s.
    pub c_mps: f64,
    /// The air.
    pub air: Air,
    /// |S(f)|² for the pass-band bins (bin index, power).
    pub band_power: Vec<(usize, f64)>,
    /// Absorption per pass-band bin, dB/m.
    pub band_absorption: Vec<f64>,
    /// [`Self::absorption_gain`] tabulated every [`GAIN_STEP_M`] up to [`GAIN_MAX_M`].
    gain_table: Vec<f64>,
}

const GAIN_STEP_M: f64 = 0.02;
const GAIN_MAX_M: f64 = 14.0;

impl Acoustics {
    /// The call's spectrum and the air at `c_mps`.
    pub fn new(air: Air, c_mps: f64) -> Self {
        let call = Call::default();
        let mut buf: Vec<Complex64> = call
            .samples()
            .iter()
            .map(|&s| Complex64::new(s, 0.0))
            .collect();
        buf.resize(N_FFT, Complex64::new(0.0, 0.0));
        fft::forward_f64(N_FFT).process(&mut buf);
        let df = call.sample_rate_hz / N_FFT as f64;
        let band_power: Vec<(usize, f64)> = (1..N_FFT / 2)
            .filter(|&k| {
                let f = k as f64 * df;
                f > BAND_HZ.0 && f < BAND_HZ.1
            })
            .map(|k| (k, buf[k].norm_sqr()))
            .collect();
        let band_absorption = band_power
            .iter()
            .map(|&(k, _)| air.absorption_db_per_m(k as f64 * df))
            .collect();
        let mut a = Acoustics {
            sample_rate_hz: call.sample_rate_hz,
            c_mps,
            air,
            band_power,
            band_absorption,
            gain_table: Vec::new(),
        };
        a.gain_table = (0..=(GAIN_MAX_M / GAIN_STEP_M) as usize)
            .map(|i| a.absorption_gain_exact(i as f64 * GAIN_STEP_M))
            .collect();
        a
    }

    /// The matched-filter output (analytic) of an unabsorbed echo at lag `t_s`, 1/N scaled.
    pub fn acf(&self, t_s: f64) -> Complex64 {
        let df = self.sample_rate_hz / N_FFT as f64;
        self.band_power
            .iter()
            .map(|&(k, p)| Complex64::from_polar(p, TAU * k as f64 * df * t_s))
            .sum::<Complex64>()
            / N_FFT as f64
    }

    /// Peak gain of the matched filter after `path_m` of air, relative to no air (linear
    /// interpolation of the exact value tabulated every 2 cm).
    pub fn absorption_gain(&self, path_m: f64) -> f64 {
        let x = (path_m / GAIN_STEP_M).clamp(0.0, (self.gain_table.len() - 1) as f64);
        let i = (x.floor() as usize).min(self.gain_table.len() - 2);
        let f = x - i as f64;
        self.gain_table[i] * (1.0 - f) + self.gain_table[i + 1] * f
    }

    /// Σ |S(f)|² 10^(−α(f) L / 20) / Σ |S(f)|²: each frequency attenuated by its own α.
    pub fn absorption_gain_exact(&self, path_m: f64) -> f64 {
        let total: f64 = self.band_power.iter().map(|b| b.1).sum();
        let kept: f64 = self
            .band_power
            .iter()
            .zip(&self.band_absorption)
            .map(|(&(_, p), a)| p * 10f64.powf(-a * path_m / 20.0))
            .sum();
        kept / total
    }
}

/// B(u, δ): the normalised beam envelope of one echo (module docs).
#[derive(Debug)]
pub struct PsfTable {
    u_step: f64,
    u_count: usize,
    d_step_s: f64,
    d_half: usize,
    values: Vec<f32>,
    /// Normalisation: the unnormalised value of an on-axis echo in its own cell.
    pub k: f64,
}

impl PsfTable {
    /// Builds the table for range cells of `cell_s` seconds (round trip).
    pub fn new(acoustics: &Acoustics, cell_s: f64) -> Self {
        Self::with_dead(acoustics, cell_s, 0)
    }

    /// The table of the array with the microphones in the bit mask `dead` silent: the
    /// delay-and-sum still divides by all 32, and the values stay normalised to the whole
    /// array's on-axis peak (an on-axis echo reads live/32).
    pub fn with_dead(acoustics: &Acoustics, cell_s: f64, dead: u32) -> Self {
        let c = acoustics.c_mps;
        let aperture_s = MICROPHONES_YZ_M
            .iter()
            .map(|m| m.0.abs())
            .fold(0.0, f64::max)
            * 2.0
            / c;
        // The autocorrelation (~±60 µs long) tabulated at 4× the sample rate; the envelope
        // evaluated at the sample rate.
        let acf_step = 1.0 / (4.0 * acoustics.sample_rate_hz);
        let fine_step = 1.0 / acoustics.sample_rate_hz;
        let acf_half = 80e-6;
        let acf_n = (acf_half / acf_step).ceil() as i64;
        let acf: Vec<Complex64> = (-acf_n..=acf_n)
            .map(|i| acoustics.acf(i as f64 * acf_step))
            .collect();
        let acf_at = |t: f64| -> Complex64 {
            let x = t / acf_step + acf_n as f64;
            if x < 0.0 || x >= (acf.len() - 1) as f64 {
                return Complex64::new(0.0, 0.0);
            }
            let i = x.floor() as usize;
            let f = x - i as f64;
            acf[i] * (1.0 - f) + acf[i + 1] * f
        };
        let reach = aperture_s + acf_half + cell_s;
        let fine_n = (reach / fine_step).ceil() as i64;
        let d_step_s = cell_s / 8.0;
        let d_half = (reach / d_step_s).ceil() as usize;
        let u_step = 1.0 / 128.0;
        let u_count = (4.0 / u_step) as usize + 1;
        let box_half = (0.5 * cell_s / fine_step).round() as i64;
        let ys: Vec<f64> = MICROPHONES_YZ_M
            .iter()
            .enumerate()
            .filter(|&(i, _)| dead & (1 << i) == 0)
            .map(|(_, m)| m.0)
            .collect();
        let mut values = vec![0.0f32; u_count * (2 * d_half + 1)];
        let mut envelope = vec![0.0f64; (2 * fine_n + 1) as usize];
        for iu in 0..u_count {
            let u = -2.0 + iu as f64 * u_step;
            for (idx, e) in envelope.iter_mut().enumerate() {
                let t = (idx as i64 - fine_n) as f64 * fine_step;
                let b: Complex64 = ys.iter().map(|y| acf_at(t - y * u / c)).sum::<Complex64>()
                    / MICROPHONES_YZ_M.len() as f64;
                *e = b.norm();
            }
            for id in 0..=2 * d_half {
                let centre =
                    ((id as f64 - d_half as f64) * d_step_s / fine_step).round() as i64 + fine_n;
                let lo = (centre - box_half).max(0);
                let hi = (centre + box_half).min(envelope.len() as i64 - 1);
                let m = if lo <= hi {
                    (lo..=hi).map(|j| envelope[j as usize]).fold(0.0, f64::max)
                } else {
                    0.0
                };
                values[iu * (2 * d_half + 1) + id] = m as f32;
            }
        }
        // On axis every live microphone adds the same copy: the whole array's peak is the
        // live ones' scaled by 32/live.
        let live = ys.len() as f64;
        let k = values[(u_count / 2) * (2 * d_half + 1) + d_half] as f64
            * (MICROPHONES_YZ_M.len() as f64 / live);
        for v in &mut values {
            *v = (*v as f64 / k) as f32;
        }
        PsfTable {
            u_step,
            u_count,
            d_step_s,
            d_half,
            values,
            k,
        }
    }

    /// B(u, δ), zero outside the table.
    pub fn at(&self, u: f64, delta_s: f64) -> f32 {
        let iu = ((u + 2.0) / self.u_step).round();
        let id = (delta_s / self.d_step_s).round() + self.d_half as f64;
        if iu < 0.0 || iu >= self.u_count as f64 || id < 0.0 || id > (2 * self.d_half) as f64 {
            return 0.0;
        }
        self.values[iu as usize * (2 * self.d_half + 1) + id as usize]
    }

    /// Half-width of the table in time offset, seconds.
    pub fn reach_s(&self) -> f64 {
        self.d_half as f64 * self.d_step_s
    }
}

/// Round-trip time of one range cell of `grid`, seconds.
pub fn cell_s(grid: &Grid, c_mps: f64) -> f64 {
    2.0 * grid.range_step_m() / c_mps
}

/// The table for (air, c, grid), built once per process and shared.
pub fn shared_table(acoustics: &Acoustics, grid: &Grid) -> Arc<PsfTable> {
    shared_table_dead(acoustics, grid, 0)
}

/// [`shared_table`] for the array with the microphones in the bit mask `dead` silent.
pub fn shared_table_dead(acoustics: &Acoustics, grid: &Grid, dead: u32) -> Arc<PsfTable> {
    type Cache = Mutex<Vec<([u64; 6], Arc<PsfTable>)>>;
    static CACHE: OnceLock<Cache> = OnceLock::new();
    let key = [
        acoustics.c_mps.to_bits(),
        acoustics.air.temperature_c.to_bits(),
        acoustics.air.humidity_pct.to_bits(),
        acoustics.air.pressure_kpa.to_bits(),
        grid.range_step_m().to_bits(),
        u64::from(dead),
    ];
    let cache = CACHE.get_or_init(|| Mutex::new(Vec::new()));
    if let Some((_, t)) = cache
        .lock()
        .ok()
        .and_then(|c| c.iter().find(|(k, _)| *k == key).cloned())
    {
        return t;
    }
    let table = Arc::new(PsfTable::with_dead(
        acoustics,
        cell_s(grid, acoustics.c_mps),
        dead,
    ));
    if let Ok(mut c) = cache.lock() {
        c.push((key, table.clone()));
    }
    table
}

/// The energyscape of `echoes` on `grid` (linear amplitude, `[range][azimuth]`), echoes
/// adding in power.
pub fn synthesize(
    acoustics: &Acoustics,
    table: &PsfTable,
    grid: &Grid,
    echoes: &[Echo],
) -> Vec<f64> {
    let (rows, cols) = (grid.range_bins as usize, grid.azimuth_bins as usize);
    let mut power = vec![0.0f64; rows * cols];
    let sines: Vec<f64> = (0..cols).map(|j| grid.azimuth_of(j).sin()).collect();
    let c = acoustics.c_mps;
    for e in echoes {
        let path = e.path_m();
        let tau = path / c;
        let a = e.amplitude * acoustics.absorption_gain(path);
        let ue = e.azimuth_rad().sin();
        let reach = table.reach_s();
        let lo = (((tau - reach) * c / 2.0) / grid.range_step_m())
            .floor()
            .max(0.0) as usize;
        let hi = ((((tau + reach) * c / 2.0) / grid.range_step_m()).ceil() as usize).min(rows);
        for i in lo..hi {
            let delta = 2.0 * grid.range_of(i) / c - tau;
            let row = &mut power[i * cols..(i + 1) * cols];
            for (p, s) in row.iter_mut().zip(&sines) {
                let b = table.at(s - ue, delta) as f64 * a;
                *p += b * b;
            }
        }
    }
    power.into_iter().map(f64::sqrt).collect()
}
