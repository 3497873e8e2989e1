//! What the SLAM remembers of its recent motion, and the predictions made from it.

use glam::DVec2;
use sim::Pose2;
use std::collections::VecDeque;

/// A pose at a time in seconds (what the motion model works in).
#[derive(Debug, Clone, Copy)]
pub(super) struct Timed {
    pub t_s: f64,
    pub pose: Pose2,
}

/// The last scan: its time, matched pose and odometry reading.
#[derive(Debug, Clone, Copy)]
pub(super) struct LastScan {
    pub t_s: f64,
    pub pose: Pose2,
    pub odometry: Option<Pose2>,
}

/// The matched pose and odometry reading of the last scan whose reading was new: after a
/// stretch of repeated readings the next new one is applied from here.
#[derive(Debug, Clone, Copy)]
struct OdometryAnchor {
    pose: Pose2,
    odometry: Pose2,
}

/// The prediction of a scan that is not registered by its surfaces.
#[derive(Debug, Clone, Copy)]
pub(super) enum Prediction {
    /// The odometry increment since the anchor, applied to the anchor's matched pose.
    Odometry(Pose2),
    /// Constant velocity over the recent matched poses. `standing`: the last pose, tried as
    /// well when the odometry reading repeats the last one, as it does for a standing robot
    /// and for a stalled stream (the MIT CSAIL log repeats readings for a second while the
    /// robot turns 50°, then jumps).
    ConstantVelocity {
        moving: Pose2,
        standing: Option<Pose2>,
    },
}

/// Recent matched poses, the last scan, the odometry anchor and the running match score.
#[derive(Debug)]
pub(super) struct Motion {
    last: Option<LastScan>,
    anchor: Option<OdometryAnchor>,
    /// Matched poses, oldest first, at most the velocity window.
    recent: VecDeque<Timed>,
    window: usize,
    /// Running mean of the match scores.
    score: f64,
    smoothing: f64,
}

impl Motion {
    /// Empty, averaging velocity over `window` poses and scores with weight `smoothing`.
    pub fn new(window: usize, smoothing: f64) -> Self {
        Motion {
            last: None,
            anchor: None,
            recent: VecDeque::new(),
            window,
            score: 0.5,
            smoothing,
        }
    }

    pub fn last(&self) -> Option<LastScan> {
        self.last
    }

    /// The running mean of recent match scores.
    pub fn recent_score(&self) -> f64 {
        self.score
    }

    /// The first scan, at the origin of the local frame.
    pub fn start(&mut self, t_s: f64, odometry: Option<Pose2>) {
        self.recent.push_back(Timed {
            t_s,
            pose: Pose2::IDENTITY,
        });
        self.last = Some(LastScan {
            t_s,
            pose: Pose2::IDENTITY,
            odometry,
        });
        self.anchor = odometry.map(|odometry| OdometryAnchor {
            pose: Pose2::IDENTITY,
            odometry,
        });
    }

    /// Whether `odometry` is a reading, and a new one.
    pub fn is_new(&self, odometry: Option<Pose2>) -> bool {
        odometry.is_some() && odometry != self.last.and_then(|l| l.odometry)
    }

    /// The pose at `t_s` at the velocity over the recent poses: the increment from the
    /// oldest to the last scaled in time (`unicycle`: along the base's arc, see
    /// [`unicycle_prediction`]); the last pose while there is no velocity yet.
    pub fn velocity_prediction(&self, t_s: f64, unicycle: Option<Pose2>, last: LastScan) -> Pose2 {
        match self.recent.front() {
            Some(&Timed { t_s: t0, pose: p0 }) if last.t_s > t0 => {
                let s = (t_s - last.t_s) / (last.t_s - t0);
                match unicycle {
                    Some(robot_from_sensor) => {
                        unicycle_prediction(p0, last.pose, s, robot_from_sensor)
                    }
                    None => last.pose * scaled_delta(p0, last.pose, s),
                }
            }
            _ => last.pose,
        }
    }

    /// The prediction of a scan at `t_s` with `odometry`, when the SLAM `uses_odometry`.
    pub fn predict(
        &self,
        t_s: f64,
        odometry: Option<Pose2>,
        uses_odometry: bool,
        last: LastScan,
    ) -> Prediction {
        if uses_odometry
            && self.is_new(odometry)
            && let (Some(o1), Some(anchor)) = (odometry, self.anchor)
        {
            return Prediction::Odometry(anchor.pose * (anchor.odometry.inverse() * o1));
        }
        Prediction::ConstantVelocity {
            moving: self.velocity_prediction(t_s, None, last),
            standing: (uses_odometry && odometry.is_some()).then_some(last.pose),
        }
    }

    /// Records the scan at `t_s` matched at `pose` with `score`.
    pub fn record(&mut self, t_s: f64, pose: Pose2, odometry: Option<Pose2>, score: f64) {
        let odometry_is_new = self.is_new(odometry);
        self.score += self.smoothing * (score - self.score);
        self.recent.push_back(Timed { t_s, pose });
        if self.recent.len() > self.window {
            self.recent.pop_front();
        }
        self.last = Some(LastScan {
            t_s,
            pose,
            odometry,
        });
        if odometry_is_new && let Some(odometry) = odometry {
            self.anchor = Some(OdometryAnchor { pose, odometry });
        }
    }
}

/// The next sensor pose of a base driving on a circular arc (a unicycle: forward speed and
/// turn rate, no side slip), the arc fitted to the base's move from `first` to `last`
/// (sensor poses, `robot_from_sensor` apart from the base) and continued for `s` times as
/// long. The chord of an arc through angle Δθ points Δθ/2 off the start heading, so the
/// base's forward progress is the move's component along that direction. A wheeled base
/// does not slip sideways, so a sideways slide the matcher made along a single wall is not
/// fed back into the next prediction, as a free constant-velocity model does.
pub(super) fn unicycle_prediction(
    first: Pose2,
    last: Pose2,
    s: f64,
    robot_from_sensor: Pose2,
) -> Pose2 {
    let sensor_from_robot = robot_from_sensor.inverse();
    let (a, b) = (first * sensor_from_robot, last * sensor_from_robot);
    let d = a.inverse() * b;
    let chord_m = d.translation().dot(DVec2::from_angle(0.5 * d.theta_rad)) * s;
    let theta = d.theta_rad * s;
    let step = DVec2::from_angle(0.5 * theta) * chord_m;
    b * Pose2::new(step.x, step.y, theta) * robot_from_sensor
}

/// Pose increment `a⁻¹ b` scaled by `s` (translation and angle linearly).
pub(super) fn scaled_delta(a: Pose2, b: Pose2, s: f64) -> Pose2 {
    let d = a.inverse() * b;
    Pose2::new(d.x_m * s, d.y_m * s, d.theta_rad * s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_unicycle_prediction_follows_an_arc_and_drops_a_sideways_slide() {
        // A base on a circle (0.5 m/s, 40°/s, one pose per 25 ms), its sensor 10 cm ahead.
        let robot_from_sensor = Pose2::new(0.1, 0.0, 0.0);
        let base = |k: f64| {
            let theta = (40.0f64 * 0.025 * k).to_radians();
            let r = 0.5 / 40f64.to_radians();
            Pose2::new(r * theta.sin(), r * (1.0 - theta.cos()), theta)
        };
        let sensor = |k: f64| base(k) * robot_from_sensor;
        let next = unicycle_prediction(sensor(0.0), sensor(9.0), 1.0 / 9.0, robot_from_sensor);
        let error = next.inverse() * sensor(10.0);
        assert!(
            error.translation().length() < 1e-3 && error.theta_rad.abs() < 1e-6,
            "{error:?}"
        );
        // Matched poses that slid sideways (1 cm per scan along a wall, heading unchanged)
        // while the base drove 1.25 cm per scan: the unicycle keeps the forward progress
        // and drops the slide, which the free constant-velocity model carries on.
        let slid = |k: f64| Pose2::new(0.0125 * k, 0.01 * k, 0.0);
        let unicycle = unicycle_prediction(slid(0.0), slid(9.0), 1.0 / 9.0, Pose2::IDENTITY);
        let free = slid(9.0) * scaled_delta(slid(0.0), slid(9.0), 1.0 / 9.0);
        assert!((unicycle.x_m - 0.125).abs() < 1e-9 && (unicycle.y_m - 0.09).abs() < 1e-9);
        assert!((free.y_m - 0.10).abs() < 1e-9);
    }

    #[test]
    fn a_repeated_odometry_reading_predicts_from_velocity_and_standing() {
        let mut motion = Motion::new(10, 0.1);
        let o = Some(Pose2::new(1.0, 0.0, 0.0));
        motion.start(0.0, o);
        motion.record(
            0.1,
            Pose2::new(0.1, 0.0, 0.0),
            Some(Pose2::new(1.1, 0.0, 0.0)),
            0.6,
        );
        let last = motion.last().expect("ok");
        // A new reading: the increment from the anchor (the last scan).
        match motion.predict(0.2, Some(Pose2::new(1.3, 0.0, 0.0)), true, last) {
            Prediction::Odometry(p) => assert!((p.x_m - 0.3).abs() < 1e-12, "{p:?}"),
            other => panic!("{other:?}"),
        }
        // The same reading again: constant velocity (0.1 m per 0.1 s), and standing.
        match motion.predict(0.2, last.odometry, true, last) {
            Prediction::ConstantVelocity { moving, standing } => {
                assert!((moving.x_m - 0.2).abs() < 1e-12, "{moving:?}");
                assert_eq!(standing, Some(last.pose));
            }
            other => panic!("{other:?}"),
        }
        // Without odometry in use, no standing alternative.
        assert!(matches!(
            motion.predict(0.2, last.odometry, false, last),
            Prediction::ConstantVelocity { standing: None, .. }
        ));
    }
}
