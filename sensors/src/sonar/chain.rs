//! The full eRTIS signal chain from microphone signals — the reference the point-spread
//! synthesis is checked against.
//!
//! Following Cosys-Lab's `generate2DEnergyscape.m` (`sensor-reference.md` §1.4), as the issue
//! asks for it: per microphone, the echoes (exact 3D paths emitter → reflection point →
//! microphone, each frequency attenuated by ISO 9613-1 over its path) are matched-filtered
//! (pass band 20–80 kHz, analytic output); delay-and-sum over the 32 microphones with
//! whole-sample steering delays towards a point 1 m away in each grid azimuth (referenced to
//! the array centre); envelope |·|, its maximum over each range cell. It is
//! noise-free and ~100× slower than [`super::psf::synthesize`].

use super::array::{EMITTER_Z_M, MICROPHONES_YZ_M};
use super::echoes::Echo;
use super::psf::{Acoustics, N_FFT, PsfTable, cell_s};
use crate::grid::Grid;
use fft::Complex64;
use std::f64::consts::TAU;

fn dist3(a: (f64, f64, f64), b: (f64, f64, f64)) -> f64 {
    ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2) + (a.2 - b.2).powi(2)).sqrt()
}

/// The energyscape of `echoes` on `grid` by the full chain, normalised like the table's.
pub fn energyscape(
    acoustics: &Acoustics,
    table: &PsfTable,
    grid: &Grid,
    echoes: &[Echo],
) -> Vec<f64> {
    let fs = acoustics.sample_rate_hz;
    let c = acoustics.c_mps;
    let df = fs / N_FFT as f64;
    let ifft = fft::inverse_f64(N_FFT);
    // Matched-filter output per microphone, built in the frequency domain.
    let mics: Vec<(f64, f64, f64)> = MICROPHONES_YZ_M.iter().map(|&(y, z)| (0.0, y, z)).collect();
    let signals: Vec<Vec<Complex64>> = mics
        .iter()
        .map(|&m| {
            let mut spec = vec![Complex64::new(0.0, 0.0); N_FFT];
            for e in echoes {
                let q = (e.point.x, e.point.y, 0.0);
                // Outbound leg from the emitter, 5 cm above the array, to the first point.
                let outbound = (e.outbound_m * e.outbound_m + EMITTER_Z_M * EMITTER_Z_M).sqrt();
                let path = outbound + dist3(q, m);
                let tau = path / c;
                for ((k, p), a) in acoustics.band_power.iter().zip(&acoustics.band_absorption) {
                    let gain = e.amplitude * 10f64.powf(-a * path / 20.0) * p;
                    spec[*k] += Complex64::from_polar(gain, -TAU * *k as f64 * df * tau);
                }
            }
            ifft.process(&mut spec);
            spec.iter().map(|x| x / N_FFT as f64).collect()
        })
        .collect();

    let (rows, cols) = (grid.range_bins as usize, grid.azimuth_bins as usize);
    let half_cell = 0.5 * cell_s(grid, c) * fs;
    let n_max = ((2.0 * grid.range_max_m / c) * fs).ceil() as usize + 8;
    let mut out = vec![0.0; rows * cols];
    for j in 0..cols {
        let az = grid.azimuth_of(j);
        let target = (az.cos(), az.sin(), 0.0);
        let centre = dist3(target, (0.0, 0.0, 0.0));
        let shifts: Vec<i64> = mics
            .iter()
            .map(|&m| ((dist3(target, m) - centre) / c * fs).round() as i64)
            .collect();
        let envelope: Vec<f64> = (0..n_max as i64)
            .map(|n| {
                let b: Complex64 = signals
                    .iter()
                    .zip(&shifts)
                    .map(|(s, &d)| {
                        let i = n + d;
                        if i >= 0 && (i as usize) < s.len() {
                            s[i as usize]
                        } else {
                            Complex64::new(0.0, 0.0)
                        }
                    })
                    .sum();
                b.norm() / mics.len() as f64
            })
            .collect();
        for i in 0..rows {
            let t = 2.0 * grid.range_of(i) / c * fs;
            let lo = (t - half_cell).round().max(0.0) as usize;
            let hi = ((t + half_cell).round() as usize).min(envelope.len() - 1);
            let m = (lo..=hi).map(|n| envelope[n]).fold(0.0, f64::max);
            out[i * cols + j] = m / table.k;
        }
    }
    out
}
