//! The robot platform: a small differential-drive base carrying the sensors.
//!
//! Dimensions follow the class of platform in the paper's Figure 3 (a ~35 cm indoor base
//! with LiDAR, radar and sonar on the front): the numbers are defaults, not measurements.

use crate::pose::Pose2;
use serde::{Deserialize, Serialize};

/// Physical and control limits of the differential-drive base.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotConfig {
    /// Radius of the circular footprint, metres. (default: 0.18)
    pub radius_m: f64,
    /// Distance between the wheels, metres. (default: 0.30)
    pub wheel_base_m: f64,
    /// Largest turn rate, rad/s. (default: 1.5)
    pub max_turn_rate_rps: f64,
    /// Largest linear acceleration, m/s². (default: 0.8)
    pub max_accel_mps2: f64,
    /// Largest angular acceleration, rad/s². (default: 4.0)
    pub max_turn_accel_rps2: f64,
    /// Where the sensors sit on the base (`robot_from_sensor`): 10 cm ahead of the centre.
    pub robot_from_sensor: Pose2,
}

impl Default for RobotConfig {
    fn default() -> Self {
        RobotConfig {
            radius_m: 0.18,
            wheel_base_m: 0.30,
            max_turn_rate_rps: 1.5,
            max_accel_mps2: 0.8,
            max_turn_accel_rps2: 4.0,
            robot_from_sensor: Pose2::new(0.10, 0.0, 0.0),
        }
    }
}
