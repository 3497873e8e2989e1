//! Motion controllers: pure pursuit along waypoints, and exploration by wandering.
//!
//! Pure pursuit: Coulter, "Implementation of the Pure Pursuit Path Tracking Algorithm",
//! CMU-RI-TR-92-01, 1992 — steer along the arc through a look-ahead point on the path,
//! curvature κ = 2 sin α / L (α: bearing of the look-ahead point, L: its distance).
//!
//! Exploration: a reactive wanderer in the manner of the vector field histogram (Borenstein &
//! Koren, IEEE T-RA 7(3), 1991): range readings around the robot give a clearance per
//! direction; the robot heads for the clearest direction near its current heading, biased
//! towards cells it has not visited, and turns in place (a circular base never collides by
//! turning) whenever nothing ahead is clear or it stops making progress.

use crate::pose::{Pose2, wrap_angle};
use crate::raycast::RayCaster;
use crate::robot::RobotConfig;
use crate::world::Trajectory;
use glam::DVec2;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use std::collections::HashMap;
use std::f64::consts::{FRAC_PI_3, TAU};

/// A velocity command for the base: forward speed and turn rate.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Command {
    /// Forward speed, m/s.
    pub v_mps: f64,
    /// Turn rate, rad/s, counter-clockwise.
    pub w_rps: f64,
}

/// What a controller sees each control step.
#[derive(Debug)]
pub struct ControlInput<'a> {
    /// Ground-truth pose (the controllers stand in for a localised robot).
    pub world_from_robot: Pose2,
    /// Simulation time, seconds.
    pub t_s: f64,
    /// Positions and radii of moving actors.
    pub actors: &'a [(DVec2, f64)],
}

/// Closest approach to a waypoint within which it counts as reached, metres.
pub const WAYPOINT_TOLERANCE_M: f64 = 0.25;
/// Distance to the last waypoint at which the robot stops, metres.
pub const GOAL_TOLERANCE_M: f64 = 0.08;

/// Pure-pursuit tracking of a waypoint path.
#[derive(Debug, Clone)]
pub struct PurePursuit {
    /// The path: the start position, then the waypoints of every lap.
    path: Vec<DVec2>,
    /// Index of the path segment the robot is on (`path[k]` → `path[k + 1]`).
    segment: usize,
    cruise_mps: f64,
    lookahead_m: f64,
    closest_m: Vec<f64>,
    done: bool,
}

impl PurePursuit {
    /// Tracks `waypoints` `laps` times from `start` at `cruise_mps`.
    pub fn new(start: DVec2, waypoints: &[DVec2], laps: u32, cruise_mps: f64) -> Self {
        let mut path = vec![start];
        for _ in 0..laps.max(1) {
            path.extend_from_slice(waypoints);
        }
        let n = path.len();
        PurePursuit {
            path,
            segment: 0,
            cruise_mps,
            lookahead_m: 0.35,
            closest_m: vec![f64::INFINITY; n - 1],
            done: false,
        }
    }

    /// Closest approach so far to each waypoint (every lap's copy separately), metres.
    pub fn closest_approach_m(&self) -> &[f64] {
        &self.closest_m
    }

    /// Whether the last waypoint has been reached.
    pub fn is_done(&self) -> bool {
        self.done
    }

    fn command(&mut self, input: &ControlInput<'_>, robot: &RobotConfig) -> Command {
        let p = input.world_from_robot.translation();
        for (d, w) in self.closest_m.iter_mut().zip(&self.path[1..]) {
            *d = d.min(p.distance(*w));
        }
        let last = self.path.len() - 1;
        // Advance along the path: to the later of the next two segments when closer to it,
        // and past a waypoint once it is reached.
        while self.segment < last - 1 {
            let next_wp = self.path[self.segment + 1];
            let on_next = seg_dist(p, self.path[self.segment + 1], self.path[self.segment + 2]);
            let on_this = seg_dist(p, self.path[self.segment], next_wp);
            if p.distance(next_wp) < WAYPOINT_TOLERANCE_M * 0.6 || on_next + 1e-9 < on_this * 0.5 {
                self.segment += 1;
            } else {
                break;
            }
        }
        let goal = self.path[last];
        if self.segment == last - 1 && p.distance(goal) < GOAL_TOLERANCE_M {
            self.done = true;
        }
        if self.done {
            return Command::default();
        }

        let target = self.lookahead_point(p);
        let to_target = input.world_from_robot.inverse().transform_point(target);
        let alpha = to_target.y.atan2(to_target.x);
        let dist = to_target.length().max(1e-6);
        if alpha.abs() > FRAC_PI_3 {
            // Turn in place towards the path.
            return Command {
                v_mps: 0.0,
                w_rps: alpha.signum() * robot.max_turn_rate_rps * 0.8,
            };
        }
        let kappa = 2.0 * alpha.sin() / dist;
        let remaining = if self.segment == last - 1 {
            p.distance(goal)
        } else {
            f64::INFINITY
        };
        let mut v = self.cruise_mps / (1.0 + 0.4 * kappa.abs());
        v = v.min(0.8 * remaining + 0.03);
        let mut w = v * kappa;
        if w.abs() > robot.max_turn_rate_rps {
            w = w.signum() * robot.max_turn_rate_rps;
            v = w.abs() / kappa.abs();
        }
        if actor_ahead(input, robot) {
            return Command::default();
        }
        Command { v_mps: v, w_rps: w }
    }

    /// The point `lookahead_m` ahead along the path from the robot's projection onto it.
    fn lookahead_point(&self, p: DVec2) -> DVec2 {
        let (a, b) = (self.path[self.segment], self.path[self.segment + 1]);
        let ab = b - a;
        let s = if ab.length_squared() > 0.0 {
            ((p - a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0)
        } else {
            1.0
        };
        let mut left = self.lookahead_m;
        let mut from = a + ab * s;
        for k in self.segment..self.path.len() - 1 {
            let to = self.path[k + 1];
            let seg = from.distance(to);
            if seg >= left {
                return from + (to - from) * (left / seg);
            }
            left -= seg;
            from = to;
        }
        self.path[self.path.len() - 1]
    }
}

fn seg_dist(p: DVec2, a: DVec2, b: DVec2) -> f64 {
    crate::geometry::point_segment_distance(p, a, b)
}

/// Whether a person stands in the way: within 0.35 m of the robot's edge, ±40° ahead.
fn actor_ahead(input: &ControlInput<'_>, robot: &RobotConfig) -> bool {
    let robot_from_world = input.world_from_robot.inverse();
    input.actors.iter().any(|&(c, r)| {
        let q = robot_from_world.transform_point(c);
        let gap = q.length() - r - robot.radius_m;
        gap < 0.35 && q.x > 0.0 && q.y.atan2(q.x).abs() < 40f64.to_radians()
    })
}

/// Number of directions the explorer senses.
const EXPLORE_RAYS: usize = 36;
/// How far the explorer's range readings reach, metres.
const EXPLORE_RANGE_M: f64 = 4.0;
/// Edge of the visit-count cells, metres.
const VISIT_CELL_M: f64 = 0.5;

/// A reactive explorer with collision avoidance and stuck recovery.
#[derive(Debug, Clone)]
pub struct Explorer {
    cruise_mps: f64,
    duration_s: f64,
    target_heading_rad: f64,
    next_decision_s: f64,
    visits: HashMap<(i64, i64), u32>,
    progress_anchor: (f64, DVec2),
    escape_until_s: f64,
    clearance_m: [f64; EXPLORE_RAYS],
    wander_rad: f64,
}

impl Explorer {
    /// Explores for `duration_s` at up to `cruise_mps`.
    pub fn new(start: Pose2, duration_s: f64, cruise_mps: f64) -> Self {
        Explorer {
            cruise_mps,
            duration_s,
            target_heading_rad: start.theta_rad,
            next_decision_s: 0.0,
            visits: HashMap::new(),
            progress_anchor: (0.0, start.translation()),
            escape_until_s: -1.0,
            clearance_m: [EXPLORE_RANGE_M; EXPLORE_RAYS],
            wander_rad: 0.0,
        }
    }

    /// Whether the exploration time is up.
    pub fn is_done(&self, t_s: f64) -> bool {
        t_s >= self.duration_s
    }

    fn direction(i: usize) -> f64 {
        i as f64 * TAU / EXPLORE_RAYS as f64
    }

    /// Clearance along world heading `h`: the worst reading within ±25°.
    fn clearance_towards(&self, h: f64) -> f64 {
        let step = TAU / EXPLORE_RAYS as f64;
        let centre = (h.rem_euclid(TAU) / step).round() as i64;
        (-2..=2)
            .map(|k| self.clearance_m[(centre + k).rem_euclid(EXPLORE_RAYS as i64) as usize])
            .fold(f64::INFINITY, f64::min)
    }

    /// Senses the clearance around `pose` and picks the heading to drive: the clearest,
    /// least-visited direction near the current heading plus a random wander, or while
    /// escaping (too little progress in 4 s) simply the clearest.
    fn decide(
        &mut self,
        pose: Pose2,
        t: f64,
        robot: &RobotConfig,
        scene: &dyn RayCaster,
        rng: &mut ChaCha8Rng,
    ) {
        let p = pose.translation();
        *self.visits.entry(visit_cell(p)).or_insert(0) += 1;
        for i in 0..EXPLORE_RAYS {
            let dir = DVec2::from_angle(Self::direction(i));
            self.clearance_m[i] = scene
                .cast_ray(p, dir, EXPLORE_RANGE_M)
                .map(|h| h.range_m)
                .unwrap_or(EXPLORE_RANGE_M);
        }
        // Stuck: too little progress in 4 s.
        if t - self.progress_anchor.0 > 4.0 {
            if p.distance(self.progress_anchor.1) < 0.15 {
                self.escape_until_s = t + 1.5;
            }
            self.progress_anchor = (t, p);
        }
        let wander: f64 = rng.random_range(-0.15..0.15);
        self.wander_rad = (self.wander_rad * 0.9 + wander).clamp(-0.6, 0.6);
        let preferred = pose.theta_rad + self.wander_rad;
        let escaping = t < self.escape_until_s;
        let mut best = (f64::NEG_INFINITY, self.target_heading_rad);
        for i in 0..EXPLORE_RAYS {
            let h = Self::direction(i);
            let clear = self.clearance_towards(h);
            if clear < robot.radius_m + 0.3 {
                continue;
            }
            let ahead = p + DVec2::from_angle(h) * clear.min(1.5);
            let visits = *self.visits.get(&visit_cell(ahead)).unwrap_or(&0) as f64;
            let turn = wrap_angle(h - preferred).abs();
            let score = if escaping {
                clear - 0.2 * turn
            } else {
                clear.min(2.5) - 0.9 * turn + 1.0 / (1.0 + visits)
            };
            if score > best.0 {
                best = (score, h);
            }
        }
        if best.0 == f64::NEG_INFINITY {
            // Boxed in: face the clearest single reading.
            let (i, _) =
                self.clearance_m
                    .iter()
                    .enumerate()
                    .fold(
                        (0, f64::NEG_INFINITY),
                        |a, (i, &c)| if c > a.1 { (i, c) } else { a },
                    );
            best.1 = Self::direction(i);
        }
        self.target_heading_rad = best.1;
    }

    fn command(
        &mut self,
        input: &ControlInput<'_>,
        robot: &RobotConfig,
        scene: &dyn RayCaster,
        rng: &mut ChaCha8Rng,
    ) -> Command {
        let pose = input.world_from_robot;
        let t = input.t_s;
        if self.is_done(t) {
            return Command::default();
        }
        if t >= self.next_decision_s {
            // Sense and decide at 10 Hz.
            self.next_decision_s = t + 0.1;
            self.decide(pose, t, robot, scene, rng);
        }

        let err = wrap_angle(self.target_heading_rad - pose.theta_rad);
        let w = (2.0 * err).clamp(-robot.max_turn_rate_rps, robot.max_turn_rate_rps);
        let front = self.clearance_towards(pose.theta_rad);
        let room = ((front - robot.radius_m - 0.2) / 0.8).clamp(0.0, 1.0);
        let v = if err.abs() > 0.8 || t < self.escape_until_s && err.abs() > 0.2 {
            0.0
        } else {
            self.cruise_mps * room * err.cos().max(0.0)
        };
        if actor_ahead(input, robot) {
            return Command {
                v_mps: 0.0,
                w_rps: w,
            };
        }
        Command { v_mps: v, w_rps: w }
    }
}

/// The visit-count cell of a point (cells of [`VISIT_CELL_M`]).
fn visit_cell(q: DVec2) -> (i64, i64) {
    (
        (q.x / VISIT_CELL_M).floor() as i64,
        (q.y / VISIT_CELL_M).floor() as i64,
    )
}

/// The robot's controller, chosen by the world's trajectory.
#[derive(Debug, Clone)]
pub enum Controller {
    /// Follow waypoints.
    Pursuit(PurePursuit),
    /// Wander.
    Explore(Box<Explorer>),
}

impl Controller {
    /// The controller that drives `trajectory` from `start`.
    pub fn of(trajectory: &Trajectory, start: Pose2) -> Self {
        match trajectory {
            Trajectory::Waypoints {
                points,
                speed_mps,
                laps,
            } => Controller::Pursuit(PurePursuit::new(
                start.translation(),
                points,
                *laps,
                *speed_mps,
            )),
            Trajectory::Explore {
                duration_s,
                speed_mps,
            } => Controller::Explore(Box::new(Explorer::new(start, *duration_s, *speed_mps))),
        }
    }

    /// The command for this control step.
    pub fn command(
        &mut self,
        input: &ControlInput<'_>,
        robot: &RobotConfig,
        scene: &dyn RayCaster,
        rng: &mut ChaCha8Rng,
    ) -> Command {
        match self {
            Controller::Pursuit(c) => c.command(input, robot),
            Controller::Explore(c) => c.command(input, robot, scene, rng),
        }
    }

    /// Whether the task is complete.
    pub fn is_done(&self, t_s: f64) -> bool {
        match self {
            Controller::Pursuit(c) => c.is_done(),
            Controller::Explore(c) => c.is_done(t_s),
        }
    }
}
