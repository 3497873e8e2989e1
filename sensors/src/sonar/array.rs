//! The eRTIS array and its call.
//!
//! Microphones: the 32-element pseudo-random planar array of Cosys-Lab's Acoustic-Imaging-
//! Toolbox example `examples/energyscapeExample.m` (`structSensor.coordinatesMicrophones`),
//! metres, x forward, y left, z up, all at x = 0 (`shared/reference/sensor-reference.md` §1.1,
//! layout A; layout B of SonoTraceUE is a different array and is not mixed in). Emitter 5 cm
//! above the array centre (§1.2, A). Call: hyperbolic FM down-sweep 80 → 20 kHz over 2 ms at
//! 450 kHz with a 10 % Hann taper at each end (`fm_sweep(80e3, 20e3, fs, 2, 1, 10)`, §1.2):
//! f(t) = 1 / (1/f₀ + (t/T)(1/f₁ − 1/f₀)), phase the integral of 2π f(t).

/// (y, z) of the 32 microphones, metres (layout A).
pub const MICROPHONES_YZ_M: [(f64, f64); 32] = [
    (-0.0384, 0.0151),
    (-0.0232, 0.0101),
    (-0.0121, 0.0164),
    (-0.0046, 0.0153),
    (-0.0367, 0.0054),
    (-0.0144, 0.0061),
    (0.0054, 0.0011),
    (0.0273, -0.0027),
    (-0.0387, 0.0001),
    (-0.0281, 0.0002),
    (-0.0094, -0.0013),
    (-0.0060, -0.0000),
    (-0.0357, -0.0117),
    (-0.0318, -0.0112),
    (-0.0286, -0.0166),
    (0.0029, -0.0086),
    (-0.0011, 0.0178),
    (0.0067, 0.0115),
    (0.0103, 0.0144),
    (0.0172, 0.0140),
    (0.0384, 0.0022),
    (0.0283, 0.0162),
    (0.0354, 0.0125),
    (0.0373, 0.0150),
    (-0.0084, -0.0047),
    (0.0107, -0.0111),
    (0.0189, -0.0166),
    (0.0363, -0.0101),
    (0.0057, -0.0224),
    (-0.0036, -0.0223),
    (0.0315, -0.0161),
    (0.0083, -0.0178),
];

/// Height of the emitter above the array centre, metres.
pub const EMITTER_Z_M: f64 = 0.05;

/// The call's parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Call {
    /// Sample rate, Hz.
    pub sample_rate_hz: f64,
    /// Start frequency, Hz.
    pub f_start_hz: f64,
    /// End frequency, Hz.
    pub f_end_hz: f64,
    /// Duration, s.
    pub duration_s: f64,
    /// Fraction of the duration tapered (Hann) at each end.
    pub taper: f64,
}

impl Default for Call {
    fn default() -> Self {
        Call {
            sample_rate_hz: 450e3,
            f_start_hz: 80e3,
            f_end_hz: 20e3,
            duration_s: 2e-3,
            taper: 0.1,
        }
    }
}

impl Call {
    /// The call's samples, t = 0 … T inclusive.
    pub fn samples(&self) -> Vec<f64> {
        let n = (self.duration_s * self.sample_rate_hz).round() as usize + 1;
        let (f0, f1, big_t) = (self.f_start_hz, self.f_end_hz, self.duration_s);
        let k = (1.0 / f1 - 1.0 / f0) / big_t;
        let ramp = ((n as f64) * self.taper).round() as usize;
        (0..n)
            .map(|i| {
                let t = i as f64 / self.sample_rate_hz;
                // ∫ 2π / (1/f₀ + k t) dt = (2π / k) ln(1 + k f₀ t).
                let phase = std::f64::consts::TAU / k * (1.0 + k * f0 * t).ln();
                let w = if i < ramp {
                    0.5 - 0.5 * (std::f64::consts::PI * i as f64 / ramp as f64).cos()
                } else if i >= n - ramp {
                    0.5 - 0.5 * (std::f64::consts::PI * (n - 1 - i) as f64 / ramp as f64).cos()
                } else {
                    1.0
                };
                w * phase.sin()
            })
            .collect()
    }

    /// Instantaneous frequency at `t_s`, Hz.
    pub fn frequency_at(&self, t_s: f64) -> f64 {
        1.0 / (1.0 / self.f_start_hz
            + t_s / self.duration_s * (1.0 / self.f_end_hz - 1.0 / self.f_start_hz))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn call_has_901_samples_and_sweeps_down() {
        let call = Call::default();
        let s = call.samples();
        assert_eq!(s.len(), 901);
        assert_eq!(s[0], 0.0);
        assert!((call.frequency_at(0.0) - 80e3).abs() < 1e-6);
        assert!((call.frequency_at(2e-3) - 20e3).abs() < 1e-6);
        // The zero-crossing rate (2 f) of two stretches matches the hyperbolic law there.
        let crossings = |a: &[f64]| {
            a.windows(2)
                .filter(|w| w[0].signum() != w[1].signum())
                .count()
        };
        for (lo, hi) in [(100, 200), (700, 800)] {
            let f = crossings(&s[lo..hi]) as f64 / ((hi - lo) as f64 / 450e3) / 2.0;
            let expect = call.frequency_at((lo + hi) as f64 / 2.0 / 450e3);
            assert!((f / expect - 1.0).abs() < 0.06, "{f} vs {expect}");
        }
    }

    #[test]
    fn microphone_layout_spans_the_documented_aperture() {
        let ys: Vec<f64> = MICROPHONES_YZ_M.iter().map(|m| m.0).collect();
        let lo = ys.iter().cloned().fold(f64::INFINITY, f64::min);
        let hi = ys.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        assert!((lo + 0.0387).abs() < 1e-9 && (hi - 0.0384).abs() < 1e-9);
    }
}
