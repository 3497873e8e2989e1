//! Planar rigid transforms (SE(2)).
//!
//! A `Pose2` named `a_from_b` maps points expressed in frame `b` into frame `a`, so
//! `world_from_robot * robot_from_lidar` reads as `world_from_lidar`.

use glam::DVec2;
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};
use std::ops::Mul;

/// A planar rigid transform: a rotation by `theta_rad` followed by a translation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Pose2 {
    /// Translation along x, metres.
    pub x_m: f64,
    /// Translation along y, metres.
    pub y_m: f64,
    /// Rotation, radians, counter-clockwise, kept in (−π, π].
    pub theta_rad: f64,
}

impl Pose2 {
    /// The identity transform.
    pub const IDENTITY: Pose2 = Pose2 {
        x_m: 0.0,
        y_m: 0.0,
        theta_rad: 0.0,
    };

    /// A pose from its parts; the angle is wrapped into (−π, π].
    pub fn new(x_m: f64, y_m: f64, theta_rad: f64) -> Self {
        Pose2 {
            x_m,
            y_m,
            theta_rad: wrap_angle(theta_rad),
        }
    }

    /// The translation part.
    pub fn translation(&self) -> DVec2 {
        DVec2::new(self.x_m, self.y_m)
    }

    /// The unit vector of the x axis of the transformed frame.
    pub fn heading(&self) -> DVec2 {
        DVec2::from_angle(self.theta_rad)
    }

    /// Maps a point from the child frame into the parent frame.
    pub fn transform_point(&self, p: DVec2) -> DVec2 {
        self.heading().rotate(p) + self.translation()
    }

    /// Rotates a direction from the child frame into the parent frame.
    pub fn transform_vector(&self, v: DVec2) -> DVec2 {
        self.heading().rotate(v)
    }

    /// The inverse transform (`b_from_a` for `a_from_b`).
    pub fn inverse(&self) -> Pose2 {
        let inv_rot = DVec2::from_angle(-self.theta_rad);
        let t = inv_rot.rotate(-self.translation());
        Pose2::new(t.x, t.y, -self.theta_rad)
    }

    /// Linear interpolation of translation and shortest-arc interpolation of rotation.
    pub fn lerp(&self, other: &Pose2, s: f64) -> Pose2 {
        let dtheta = wrap_angle(other.theta_rad - self.theta_rad);
        Pose2::new(
            self.x_m + (other.x_m - self.x_m) * s,
            self.y_m + (other.y_m - self.y_m) * s,
            self.theta_rad + dtheta * s,
        )
    }
}

impl Mul for Pose2 {
    type Output = Pose2;

    /// Composition: rotations add (the lint flags `+` inside `Mul`).
    #[allow(clippy::suspicious_arithmetic_impl)]
    fn mul(self, rhs: Pose2) -> Pose2 {
        let t = self.transform_point(rhs.translation());
        Pose2::new(t.x, t.y, self.theta_rad + rhs.theta_rad)
    }
}

/// Wraps an angle into (−π, π].
pub fn wrap_angle(theta_rad: f64) -> f64 {
    let mut a = theta_rad.rem_euclid(TAU);
    if a > PI {
        a -= TAU;
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: Pose2, b: Pose2) -> bool {
        (a.x_m - b.x_m).abs() < 1e-12
            && (a.y_m - b.y_m).abs() < 1e-12
            && wrap_angle(a.theta_rad - b.theta_rad).abs() < 1e-12
    }

    #[test]
    fn composition_and_inverse_round_trip() {
        let world_from_robot = Pose2::new(1.0, 2.0, 0.7);
        let robot_from_lidar = Pose2::new(0.1, -0.05, -0.2);
        let world_from_lidar = world_from_robot * robot_from_lidar;
        assert!(close(
            world_from_lidar * world_from_lidar.inverse(),
            Pose2::IDENTITY
        ));
        assert!(close(
            world_from_robot.inverse() * world_from_lidar,
            robot_from_lidar
        ));
    }

    #[test]
    fn transform_point_rotates_then_translates() {
        let p = Pose2::new(1.0, 0.0, std::f64::consts::FRAC_PI_2).transform_point(DVec2::X);
        assert!((p - DVec2::new(1.0, 1.0)).length() < 1e-12);
    }

    #[test]
    fn wrap_angle_keeps_half_open_interval() {
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(0.5) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn lerp_takes_the_short_way_round() {
        let a = Pose2::new(0.0, 0.0, 3.0);
        let b = Pose2::new(2.0, 0.0, -3.0);
        let mid = a.lerp(&b, 0.5);
        assert!((mid.x_m - 1.0).abs() < 1e-12);
        assert!((mid.theta_rad.abs() - PI).abs() < 1e-9);
    }
}
