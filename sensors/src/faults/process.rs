//! When a fault acts: its level per frame, 0 where it is off.
//!
//! - always on (level 1);
//! - a schedule: on from `onset_s` for `duration_s` (level 1 inside);
//! - Gilbert–Elliott bursts: a two-state Markov chain, in continuous time, between a good
//!   state (off) and a bad one (level 1), with mean bad sojourn `mean_burst_s` and a share
//!   `duty` of the time bad (Gilbert, "Capacity of a burst-noise channel", BSTJ 1960;
//!   Elliott 1963);
//! - Gauss–Markov drift: a first-order Gauss–Markov level of unit variance and correlation
//!   time `tau_s`, x_k = e^{−Δt/τ} x_{k−1} + √(1 − e^{−2Δt/τ}) w_k, which scales the
//!   fault's parameter (signed).

use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// A fault's time process.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Process {
    Always,
    Schedule { onset_s: f64, duration_s: f64 },
    Bursts { mean_burst_s: f64, duty: f64 },
    Drift { tau_s: f64 },
}

impl Process {
    /// The level at each of `times_s` (seconds from the start, ascending), drawing from `rng`
    /// (the fault's own stream) only for the random processes.
    pub fn levels(&self, times_s: &[f64], rng: &mut ChaCha8Rng) -> Vec<f64> {
        let mut stepper = self.stepper(times_s.first().copied().unwrap_or(0.0), rng);
        times_s.iter().map(|&t| stepper.next(t, rng)).collect()
    }

    /// The process as a frame-by-frame state, for a sequence whose length is not known in
    /// advance; `start_s` is the first frame's time. [`Stepper::next`] on ascending times
    /// gives exactly what [`Process::levels`] gives.
    pub fn stepper(&self, start_s: f64, rng: &mut ChaCha8Rng) -> Stepper {
        let state = match *self {
            // Start in the stationary distribution.
            Process::Bursts { duty, .. } if duty > 0.0 && duty < 1.0 => {
                f64::from(u8::from(rng.random::<f64>() < duty))
            }
            Process::Drift { .. } => rng.sample(StandardNormal),
            _ => 0.0,
        };
        Stepper {
            process: *self,
            state,
            last_s: start_s,
        }
    }

    /// Whether the numbers are usable, as a message without the field's name.
    pub fn check(&self) -> Result<(), &'static str> {
        let ok = match *self {
            Process::Always => true,
            Process::Schedule {
                onset_s,
                duration_s,
            } => onset_s >= 0.0 && duration_s > 0.0 && (onset_s + duration_s).is_finite(),
            Process::Bursts { mean_burst_s, duty } => {
                mean_burst_s > 0.0 && mean_burst_s.is_finite() && (0.0..=1.0).contains(&duty)
            }
            Process::Drift { tau_s } => tau_s > 0.0 && tau_s.is_finite(),
        };
        if ok {
            Ok(())
        } else {
            Err(
                "a schedule needs ONSET ≥ 0 and DURATION > 0 s, bursts a positive mean length, drift a positive τ",
            )
        }
    }
}

impl std::fmt::Display for Process {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Process::Always => write!(f, "always"),
            Process::Schedule {
                onset_s,
                duration_s,
            } => write!(f, "{onset_s}+{duration_s}"),
            Process::Bursts { mean_burst_s, .. } => write!(f, "bursts:{mean_burst_s}"),
            Process::Drift { tau_s } => write!(f, "drift:{tau_s}"),
        }
    }
}

/// A process's level frame by frame ([`Process::stepper`]).
#[derive(Debug, Clone)]
pub struct Stepper {
    process: Process,
    /// Bursts: 1 in the bad state; drift: the level.
    state: f64,
    last_s: f64,
}

impl Stepper {
    /// The level at `t_s` (not before the previous call's).
    pub fn next(&mut self, t_s: f64, rng: &mut ChaCha8Rng) -> f64 {
        let dt = (t_s - self.last_s).max(0.0);
        self.last_s = t_s;
        match self.process {
            Process::Always => 1.0,
            Process::Schedule {
                onset_s,
                duration_s,
            } => f64::from(u8::from(t_s >= onset_s && t_s < onset_s + duration_s)),
            Process::Bursts { duty, .. } if duty <= 0.0 => 0.0,
            Process::Bursts { duty, .. } if duty >= 1.0 => 1.0,
            Process::Bursts { mean_burst_s, duty } => {
                let mean_good_s = mean_burst_s * (1.0 - duty) / duty;
                let bad = self.state == 1.0;
                let leave_rate = if bad {
                    1.0 / mean_burst_s
                } else {
                    1.0 / mean_good_s
                };
                if rng.random::<f64>() < 1.0 - (-dt * leave_rate).exp() {
                    self.state = f64::from(u8::from(!bad));
                }
                self.state
            }
            Process::Drift { tau_s } => {
                let a = (-dt / tau_s).exp();
                let w: f64 = rng.sample(StandardNormal);
                self.state = a * self.state + (1.0 - a * a).sqrt() * w;
                self.state
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn times(n: usize, dt: f64) -> Vec<f64> {
        (0..n).map(|i| i as f64 * dt).collect()
    }

    #[test]
    fn a_schedule_is_on_exactly_inside_its_window() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let p = Process::Schedule {
            onset_s: 1.0,
            duration_s: 0.5,
        };
        let l = p.levels(&times(40, 0.05), &mut rng);
        let on: Vec<usize> = (0..40).filter(|&i| l[i] == 1.0).collect();
        assert_eq!(on, (20..30).collect::<Vec<_>>());
    }

    #[test]
    fn bursts_keep_their_duty_and_mean_length() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let p = Process::Bursts {
            mean_burst_s: 1.0,
            duty: 0.2,
        };
        let t = times(400_000, 0.025); // 10,000 s at 40 Hz
        let l = p.levels(&t, &mut rng);
        let duty = l.iter().sum::<f64>() / l.len() as f64;
        let bursts = l.windows(2).filter(|w| w[0] == 0.0 && w[1] == 1.0).count();
        let mean_burst_s = l.iter().sum::<f64>() * 0.025 / bursts as f64;
        assert!((duty - 0.2).abs() < 0.01, "duty {duty}");
        assert!(
            (mean_burst_s - 1.0).abs() < 0.08,
            "mean burst {mean_burst_s} s"
        );
    }

    #[test]
    fn drift_has_unit_variance_and_its_correlation_time() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let l = Process::Drift { tau_s: 2.0 }.levels(&times(400_000, 0.025), &mut rng);
        let n = l.len() as f64;
        let var = l.iter().map(|x| x * x).sum::<f64>() / n;
        // Lag of one τ (80 frames): correlation e^{−1}.
        let lag = 80;
        let corr = l.iter().zip(&l[lag..]).map(|(a, b)| a * b).sum::<f64>() / (n - lag as f64);
        assert!((var - 1.0).abs() < 0.05, "variance {var}");
        assert!(
            (corr / var - (-1.0f64).exp()).abs() < 0.05,
            "correlation {corr}"
        );
    }
}
