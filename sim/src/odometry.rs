//! Wheel odometry and wheel slip.
//!
//! The encoders count wheel rotation, which follows the *commanded* wheel speeds (the motor
//! controllers track them); the body moves by what the wheels achieve on the floor after
//! slip, and by whatever the physics does when it touches something. Odometry integrates the
//! encoder counts through the nominal kinematics, so it drifts from ground truth the way real
//! wheel odometry does: systematic wheel-radius and wheel-base errors (Borenstein & Feng,
//! "Measurement and correction of systematic odometry errors in mobile robots", IEEE T-RA
//! 12(6), 1996), slip, and encoder quantisation.
//!
//! Integration uses the midpoint (second-order Runge–Kutta) update of the unicycle model.

use crate::pose::Pose2;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// Error model of the wheel encoders and of the floor contact.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OdometryConfig {
    /// 1σ relative error of each wheel's effective radius, fixed per run. (default: 0.005)
    pub wheel_radius_sigma: f64,
    /// 1σ relative error of the effective wheel base, fixed per run. (default: 0.01)
    pub wheel_base_sigma: f64,
    /// Encoder resolution, ticks per metre of wheel travel: 4096-line encoder on a 70 mm wheel.
    /// (default: 18 626)
    pub ticks_per_m: f64,
    /// Mean longitudinal slip (fraction of commanded speed the body loses). (default: 0.01)
    pub slip_mean: f64,
    /// 1σ of the slip process around its mean. (default: 0.01)
    pub slip_sigma: f64,
    /// Mean rotational slip (fraction of commanded turn rate lost). (default: 0.03)
    pub turn_slip_mean: f64,
    /// 1σ of the rotational slip process. (default: 0.02)
    pub turn_slip_sigma: f64,
    /// Correlation time of both slip processes (Ornstein–Uhlenbeck), seconds. (default: 1.0)
    pub slip_tau_s: f64,
}

impl Default for OdometryConfig {
    fn default() -> Self {
        OdometryConfig {
            wheel_radius_sigma: 0.005,
            wheel_base_sigma: 0.01,
            ticks_per_m: 4096.0 / (std::f64::consts::PI * 0.070),
            slip_mean: 0.01,
            slip_sigma: 0.01,
            turn_slip_mean: 0.03,
            turn_slip_sigma: 0.02,
            slip_tau_s: 1.0,
        }
    }
}

/// Integrates encoder ticks into an odometry pose, starting from the identity.
#[derive(Debug, Clone)]
pub struct WheelOdometry {
    config: OdometryConfig,
    wheel_base_m: f64,
    /// True effective radius over nominal, per wheel (left, right).
    scale: [f64; 2],
    /// True wheel base over nominal.
    base_scale: f64,
    /// Fractional ticks not yet counted (left, right).
    residual_ticks: [f64; 2],
    odom_from_robot: Pose2,
    slip: [f64; 2],
}

impl WheelOdometry {
    /// Draws the run's systematic errors from `rng`.
    pub fn new(config: OdometryConfig, wheel_base_m: f64, rng: &mut ChaCha8Rng) -> Self {
        let unit = Normal::new(0.0, 1.0).expect("unit normal");
        let mut draw = |sigma: f64| 1.0 + sigma * unit.sample(rng);
        let scale = [
            draw(config.wheel_radius_sigma),
            draw(config.wheel_radius_sigma),
        ];
        let base_scale = draw(config.wheel_base_sigma);
        WheelOdometry {
            config,
            wheel_base_m,
            scale,
            base_scale,
            residual_ticks: [0.0; 2],
            odom_from_robot: Pose2::IDENTITY,
            slip: [config.slip_mean, config.turn_slip_mean],
        }
    }

    /// The odometry estimate of the robot pose, in the odometry frame (identity at start).
    pub fn odom_from_robot(&self) -> Pose2 {
        self.odom_from_robot
    }

    /// Advances the slip processes by `dt_s` and returns what the floor delivers of a
    /// commanded (v, ω): the body's (v, ω).
    pub fn slip(&mut self, v_mps: f64, w_rps: f64, dt_s: f64, rng: &mut ChaCha8Rng) -> (f64, f64) {
        // Exact discretisation of an Ornstein–Uhlenbeck process.
        let a = (-dt_s / self.config.slip_tau_s).exp();
        let means = [self.config.slip_mean, self.config.turn_slip_mean];
        let sigmas = [self.config.slip_sigma, self.config.turn_slip_sigma];
        for i in 0..2 {
            let noise: f64 = rng.sample(rand_distr::StandardNormal);
            self.slip[i] =
                means[i] + (self.slip[i] - means[i]) * a + sigmas[i] * (1.0 - a * a).sqrt() * noise;
        }
        (
            v_mps * (1.0 - self.slip[0].clamp(0.0, 0.5)),
            w_rps * (1.0 - self.slip[1].clamp(0.0, 0.5)),
        )
    }

    /// Counts the encoder ticks of commanded (v, ω) over `dt_s` and integrates them.
    pub fn update(&mut self, v_mps: f64, w_rps: f64, dt_s: f64) {
        let half_base = 0.5 * self.wheel_base_m * self.base_scale;
        let travel = [
            (v_mps - w_rps * half_base) * dt_s * self.scale[0],
            (v_mps + w_rps * half_base) * dt_s * self.scale[1],
        ];
        let mut measured = [0.0; 2];
        for i in 0..2 {
            let ticks = travel[i] * self.config.ticks_per_m + self.residual_ticks[i];
            let whole = ticks.trunc();
            self.residual_ticks[i] = ticks - whole;
            measured[i] = whole / self.config.ticks_per_m;
        }
        let ds = 0.5 * (measured[0] + measured[1]);
        let dtheta = (measured[1] - measured[0]) / self.wheel_base_m;
        let p = self.odom_from_robot;
        let mid = p.theta_rad + 0.5 * dtheta;
        self.odom_from_robot = Pose2::new(
            p.x_m + ds * mid.cos(),
            p.y_m + ds * mid.sin(),
            p.theta_rad + dtheta,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn perfect_encoders_integrate_a_straight_line() {
        let config = OdometryConfig {
            wheel_radius_sigma: 0.0,
            wheel_base_sigma: 0.0,
            ..Default::default()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut odo = WheelOdometry::new(config, 0.3, &mut rng);
        for _ in 0..1000 {
            odo.update(0.5, 0.0, 0.005);
        }
        let p = odo.odom_from_robot();
        assert!((p.x_m - 2.5).abs() < 1.0 / config.ticks_per_m, "{p:?}");
        assert_eq!(p.y_m, 0.0);
    }

    #[test]
    fn a_full_turn_in_place_returns_to_heading() {
        let config = OdometryConfig {
            wheel_radius_sigma: 0.0,
            wheel_base_sigma: 0.0,
            ..Default::default()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut odo = WheelOdometry::new(config, 0.3, &mut rng);
        let steps = 2000;
        let w = std::f64::consts::TAU / (steps as f64 * 0.005);
        for _ in 0..steps {
            odo.update(0.0, w, 0.005);
        }
        let p = odo.odom_from_robot();
        assert!(p.theta_rad.abs() < 1e-3, "{p:?}");
        assert!(p.translation().length() < 1e-9);
    }

    #[test]
    fn wheel_base_error_biases_heading() {
        let config = OdometryConfig {
            wheel_radius_sigma: 0.0,
            wheel_base_sigma: 0.05,
            ..Default::default()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut odo = WheelOdometry::new(config, 0.3, &mut rng);
        for _ in 0..1000 {
            odo.update(0.0, 1.0, 0.005);
        }
        // 5 s at 1 rad/s; a wheel-base error of some percent shows as heading error.
        let err = crate::pose::wrap_angle(odo.odom_from_robot().theta_rad - 5.0);
        assert!(err.abs() > 1e-3, "{err}");
    }
}
