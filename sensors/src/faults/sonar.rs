//! The sonar's faults, where they happen in the eRTIS (`sonar`):
//!
//! 1. on the echoes: the air warmer than assumed (every echo read at the wrong range and
//!    bearing), wind (each echo's level scintillates), and another emitter's call (one more
//!    echo, from its bearing at an unrelated delay);
//! 2. on the microphones: dead ones leave the delay-and-sum with fewer copies (its own beam
//!    table, `sonar::psf::shared_table_dead`);
//! 3. on the noise: broadband noise raises it.
//!
//! None of them draws from the sonar's own noise stream, so the faulted frame has the same
//! noise draws as the clean one.

use super::stream::{FrameFaults, Live, RUN, frame_faults, pick};
use super::{FaultId, FaultSpec, Layer, Touch, Touched};
use crate::sonar::Sonar;
use crate::sonar::array::MICROPHONES_YZ_M;
use crate::sonar::echoes::Echo;
use glam::DVec2;

/// 0 °C in kelvin.
const KELVIN_0C: f64 = 273.15;
/// Half the region a foreign call paints in the mask: range, metres; bearing, radians (about
/// the 32-microphone array's main lobe).
const FOREIGN_HALF_RANGE_M: f64 = 0.1;
const FOREIGN_HALF_BEARING_RAD: f64 = 0.1;
/// Closest range a foreign call is placed at, metres.
const FOREIGN_MIN_RANGE_M: f64 = 0.2;

/// The sonar faults of a spec, on one sonar's frames.
#[derive(Debug, Clone)]
pub struct SonarFaults {
    faults: FrameFaults,
}

frame_faults!(SonarFaults);

impl SonarFaults {
    /// The `sonar.*` entries of `spec`, seeded `seed`.
    pub fn new(spec: &FaultSpec, seed: u64) -> Self {
        SonarFaults {
            faults: FrameFaults::new(spec, Layer::Sonar, seed),
        }
    }

    /// Applies the echo faults to a frame's echoes.
    pub fn on_echoes(&self, sonar: &Sonar, echoes: &mut Vec<Echo>, touches: &mut Vec<Touch>) {
        let f = &self.faults;
        let k = f.frame();
        if let Some(l) = f.on(FaultId::SonarSpeedOfSound) {
            let scale = range_scale(sonar.config().air.temperature_c, l.parameter());
            for e in echoes.iter_mut() {
                *e = misread(e, scale);
            }
            let changed = echoes.len() as u32;
            touches.push(f.touch(FaultId::SonarSpeedOfSound, Touched::Paths { changed }));
        }
        if let Some(l) = f.on(FaultId::SonarWind) {
            let sigma_db = l.parameter().abs();
            for (i, e) in echoes.iter_mut().enumerate() {
                e.amplitude *= 10f64.powf(sigma_db * l.normal(k, i as u32, 0) / 20.0);
            }
            let changed = echoes.len() as u32;
            touches.push(f.touch(FaultId::SonarWind, Touched::Paths { changed }));
        }
        if let Some(l) = f.on(FaultId::SonarForeignEmitter) {
            let (call, range_m, bearing) = foreign_call(sonar, l, k);
            echoes.push(call);
            touches.push(f.touch(
                FaultId::SonarForeignEmitter,
                Touched::Region {
                    range_m: [
                        range_m - FOREIGN_HALF_RANGE_M,
                        range_m + FOREIGN_HALF_RANGE_M,
                    ],
                    bearing_rad: [
                        bearing - FOREIGN_HALF_BEARING_RAD,
                        bearing + FOREIGN_HALF_BEARING_RAD,
                    ],
                },
            ));
        }
    }

    /// The silent microphones this frame, as a bit mask over `MICROPHONES_YZ_M`, and their
    /// touch.
    pub fn dead_mics(&self, touches: &mut Vec<Touch>) -> u32 {
        let f = &self.faults;
        let Some(l) = f.on(FaultId::SonarDeadMics) else {
            return 0;
        };
        // At most all but one: delay-and-sum over none is no sonar.
        let n = MICROPHONES_YZ_M.len();
        let dead = pick(l, n, (l.parameter().abs().round() as usize).min(n - 1));
        let elements = dead.iter().map(|&m| m as u8).collect();
        touches.push(f.touch(FaultId::SonarDeadMics, Touched::Elements { elements }));
        dead.iter().fold(0, |mask, &m| mask | (1 << m))
    }

    /// The noise amplitude's factor this frame: broadband noise, and the dead microphones'
    /// (delay-and-sum over `live` of 32 sums live noises: amplitude √(live/32) of the full
    /// array's, over the same 1/32).
    pub fn noise_gain(&self, dead: u32, touches: &mut Vec<Touch>) -> f64 {
        let f = &self.faults;
        let n = MICROPHONES_YZ_M.len() as f64;
        let live = n - f64::from(dead.count_ones());
        let mut gain = (live / n).sqrt();
        if let Some(l) = f.on(FaultId::SonarNoise) {
            let db = l.parameter().abs();
            gain *= 10f64.powf(db / 20.0);
            touches.push(f.touch(FaultId::SonarNoise, Touched::Level { db }));
        }
        gain
    }
}

/// Apparent over true range when the air is `warmer_c` warmer than the configured
/// `temperature_c`: c_assumed / c_true with c ∝ √T (an ideal gas).
pub fn range_scale(temperature_c: f64, warmer_c: f64) -> f64 {
    let assumed_k = temperature_c + KELVIN_0C;
    (assumed_k / (assumed_k + warmer_c).max(1.0)).sqrt()
}

/// An echo as the sonar reads it when sound travels 1/`scale` times as fast as it assumes:
/// the delay reads `scale` times the path, the inter-microphone delays `scale` times sin θ.
fn misread(e: &Echo, scale: f64) -> Echo {
    let r = e.point.length();
    let sin = (scale * e.point.y / r.max(1e-12)).clamp(-1.0, 1.0);
    let cos = (1.0 - sin * sin).sqrt() * e.point.x.signum();
    Echo {
        outbound_m: e.outbound_m * scale,
        point: DVec2::new(cos, sin) * (r * scale),
        amplitude: e.amplitude,
    }
}

/// Another emitter's call this frame: from its bearing (once per run, within ±60°), at an
/// unrelated delay (a uniform apparent range up to the grid's edge), its peak the fault's dB
/// above the noise. Returns the echo, its apparent range and bearing.
fn foreign_call(sonar: &Sonar, l: &Live, k: usize) -> (Echo, f64, f64) {
    let bearing = (l.draw(RUN, 0, 0) * 2.0 - 1.0) * 60f64.to_radians();
    let far_m = sonar.grid().range_max_m;
    let range_m = FOREIGN_MIN_RANGE_M + l.draw(k, 0, 0) * (far_m - FOREIGN_MIN_RANGE_M).max(0.0);
    // The beam table peaks at 1 on the echo's own cell (`psf`); absorption is undone so the
    // call lands at its level.
    let path_m = 2.0 * range_m;
    let peak = sonar.noise_amplitude() * 10f64.powf(l.parameter().abs() / 20.0);
    let amplitude = peak / sonar.acoustics().absorption_gain(path_m).max(1e-12);
    let call = Echo {
        outbound_m: range_m,
        point: DVec2::from_angle(bearing) * range_m,
        amplitude,
    };
    (call, range_m, bearing)
}

#[cfg(test)]
#[path = "sonar_tests.rs"]
mod tests;
