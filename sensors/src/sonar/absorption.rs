//! Atmospheric absorption of sound, ISO 9613-1:1993 (pure tones).
//!
//! The formulas as restated in `shared/reference/sensor-reference.md` §4: the molar
//! water-vapour concentration from relative humidity, the oxygen and nitrogen relaxation
//! frequencies, and α = 8.686 f² {1.84·10⁻¹¹ (p_a/p_r)⁻¹ (T/T₀)^½ + (T/T₀)^−5/2 [0.01275
//! e^(−2239.1/T) / (f_rO + f²/f_rO) + 0.1068 e^(−3352/T) / (f_rN + f²/f_rN)]} dB/m.

use serde::{Deserialize, Serialize};

/// The air the sound travels through.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Air {
    /// Temperature, °C. (default: 20)
    pub temperature_c: f64,
    /// Relative humidity, %. (default: 50)
    pub humidity_pct: f64,
    /// Ambient pressure, kPa. (default: 101.325)
    pub pressure_kpa: f64,
}

impl Default for Air {
    fn default() -> Self {
        Air {
            temperature_c: 20.0,
            humidity_pct: 50.0,
            pressure_kpa: 101.325,
        }
    }
}

impl Air {
    /// Absorption coefficient at `f_hz`, dB per metre.
    pub fn absorption_db_per_m(&self, f_hz: f64) -> f64 {
        const T0: f64 = 293.15;
        const T01: f64 = 273.16;
        const PR: f64 = 101.325;
        let t = self.temperature_c + 273.15;
        let pa = self.pressure_kpa / PR;
        let c = -6.8346 * (T01 / t).powf(1.261) + 4.6151;
        let h = self.humidity_pct * 10f64.powf(c) / pa;
        let fro = pa * (24.0 + 4.04e4 * h * (0.02 + h) / (0.391 + h));
        let frn = pa
            * (t / T0).powf(-0.5)
            * (9.0 + 280.0 * h * (-4.170 * ((t / T0).powf(-1.0 / 3.0) - 1.0)).exp());
        let f2 = f_hz * f_hz;
        8.686
            * f2
            * (1.84e-11 / pa * (t / T0).sqrt()
                + (t / T0).powf(-2.5)
                    * (0.01275 * (-2239.1 / t).exp() / (fro + f2 / fro)
                        + 0.1068 * (-3352.0 / t).exp() / (frn + f2 / frn)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_reference_table_at_20_c_50_percent() {
        // sensor-reference.md §4, computed from the same formula there.
        let air = Air::default();
        for (khz, db_m) in [
            (20.0, 0.524),
            (25.0, 0.732),
            (30.0, 0.937),
            (40.0, 1.318),
            (50.0, 1.661),
            (60.0, 1.980),
            (70.0, 2.291),
            (80.0, 2.606),
        ] {
            let a = air.absorption_db_per_m(khz * 1e3);
            assert!(
                (a - db_m).abs() < 0.002,
                "{khz} kHz: {a} dB/m, table {db_m}"
            );
        }
        // ISO's own sanity value: 1 kHz ≈ 4.7 dB/km.
        assert!((air.absorption_db_per_m(1000.0) * 1000.0 - 4.7).abs() < 0.15);
    }
}
