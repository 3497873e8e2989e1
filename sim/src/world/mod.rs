//! The world model: static obstacles with materials, moving actors, and the robot's task.
//!
//! A `World` is plain data. It comes from a world file ([`crate::world_file`]), from the
//! shipped set ([`crate::shipped`]) or from a procedural generator ([`crate::procedural`]);
//! all three go through [`World::validate`] before a simulator is built from it.

use crate::geometry::{
    point_in_polygon, point_polygon_boundary_distance, point_segment_distance, polygon_area,
    polygon_self_intersection, polyline_self_intersection, rectangle_corners,
};
use crate::material::{MaterialId, MaterialTable};
use crate::pose::Pose2;
use crate::robot::RobotConfig;
use glam::DVec2;

/// The geometry of one static obstacle, in the world frame.
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    /// A wall along a polyline (its centre line), of the given thickness.
    Wall {
        /// Centre-line vertices, metres.
        points: Vec<DVec2>,
        /// Wall thickness, metres.
        thickness_m: f64,
    },
    /// A rectangle.
    Box {
        /// Centre, metres.
        center: DVec2,
        /// Full width (along its x axis) and depth, metres.
        size_m: DVec2,
        /// Rotation, radians.
        angle_rad: f64,
    },
    /// A disc (posts, bins, plant pots).
    Circle {
        /// Centre, metres.
        center: DVec2,
        /// Radius, metres.
        radius_m: f64,
    },
    /// A simple closed polygon (convex or not).
    Polygon {
        /// Vertices, metres, either winding.
        points: Vec<DVec2>,
    },
    /// A one-sided surface along a polyline: solid on its left, open space on its right (as
    /// an occupancy map's contours are); closed when its last point is its first. It has no
    /// thickness and only its right side reflects.
    Outline {
        /// Vertices, metres.
        points: Vec<DVec2>,
    },
}

/// A static obstacle: a shape made of a material.
#[derive(Debug, Clone, PartialEq)]
pub struct Obstacle {
    /// Where it came from, as a field path of the world file (`walls[2]`), for error messages.
    pub label: String,
    /// Its geometry.
    pub shape: Shape,
    /// Its material.
    pub material: MaterialId,
}

/// How an actor moves along its path.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActorMotion {
    /// Walk to the end of the path and back, forever.
    PingPong,
    /// Walk the closed loop through the path's points, forever.
    Loop,
}

/// A moving actor (a person): a disc walking a path at constant speed.
#[derive(Debug, Clone, PartialEq)]
pub struct Actor {
    /// Field path in the world file (`actors[0]`).
    pub label: String,
    /// Path vertices, metres; a single point is a person standing still.
    pub path: Vec<DVec2>,
    /// Walking speed, m/s.
    pub speed_mps: f64,
    /// Radius of the disc the sensors see, metres (legs at LiDAR height).
    pub radius_m: f64,
    /// Its material.
    pub material: MaterialId,
    /// Ping-pong or loop.
    pub motion: ActorMotion,
    /// Distance along the path at t = 0, metres.
    pub start_offset_m: f64,
}

/// What the robot does.
#[derive(Debug, Clone, PartialEq)]
pub enum Trajectory {
    /// Follow waypoints in order, `laps` times (a lap returns to the first waypoint).
    Waypoints {
        /// Waypoints, metres.
        points: Vec<DVec2>,
        /// Cruise speed, m/s.
        speed_mps: f64,
        /// Number of passes through the waypoints (≥ 1).
        laps: u32,
    },
    /// Wander with collision avoidance for a fixed time.
    Explore {
        /// How long to explore, seconds.
        duration_s: f64,
        /// Cruise speed, m/s.
        speed_mps: f64,
    },
}

/// The robot's start and task.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotTask {
    /// Start pose in the world frame.
    pub start: Pose2,
    /// What it does from there.
    pub trajectory: Trajectory,
}

/// A complete, validated-on-demand world.
#[derive(Debug, Clone, PartialEq)]
pub struct World {
    /// Short name (`hallway`, `procedural:office:17`).
    pub name: String,
    /// One line describing it.
    pub description: String,
    /// Materials the obstacles refer to.
    pub materials: MaterialTable,
    /// Static geometry.
    pub obstacles: Vec<Obstacle>,
    /// Moving people.
    pub actors: Vec<Actor>,
    /// The robot's start and task.
    pub robot: RobotTask,
}

/// One thing wrong with a world: the field path it concerns and what is wrong.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WorldIssue {
    /// Field path as in the world file, e.g. `polygons[0].points` or `robot.start`.
    pub field: String,
    /// What is wrong, in a few words.
    pub message: String,
}

/// Fastest cruise speed a trajectory may ask for, m/s (a small indoor robot).
pub const MAX_SPEED_MPS: f64 = 2.0;

/// Most points a world may hold in all its shapes, actor paths and waypoints: 25 times a
/// world of 200,000 walls. A world past it is refused before its geometry is checked.
pub const MAX_WORLD_POINTS: usize = 10_000_000;

/// Longest `explore` drive a world may ask for, s: a day.
pub const MAX_DRIVE_S: f64 = 86_400.0;

/// Most laps of a waypoint route.
pub const MAX_LAPS: u32 = 10_000;

impl Shape {
    /// Distance from `p` to the obstacle's surface; 0 inside it.
    pub fn distance(&self, p: DVec2) -> f64 {
        match self {
            Shape::Wall {
                points,
                thickness_m,
            } => {
                let d = points
                    .windows(2)
                    .map(|w| point_segment_distance(p, w[0], w[1]))
                    .fold(f64::INFINITY, f64::min);
                (d - thickness_m * 0.5).max(0.0)
            }
            Shape::Box {
                center,
                size_m,
                angle_rad,
            } => {
                let corners = rectangle_corners(*center, *size_m, *angle_rad);
                polygon_distance(p, &corners)
            }
            Shape::Circle { center, radius_m } => (p.distance(*center) - radius_m).max(0.0),
            Shape::Polygon { points } => polygon_distance(p, points),
            // Which side is solid is known only locally (a hole's outline has solid all
            // around it), so only the distance to the line.
            Shape::Outline { points } => points
                .windows(2)
                .map(|w| point_segment_distance(p, w[0], w[1]))
                .fold(f64::INFINITY, f64::min),
        }
    }

    /// Axis-aligned bounds (min, max), metres.
    pub fn bounds(&self) -> (DVec2, DVec2) {
        let of = |pts: &[DVec2], pad: f64| {
            let lo = pts
                .iter()
                .fold(DVec2::splat(f64::INFINITY), |a, &p| a.min(p));
            let hi = pts
                .iter()
                .fold(DVec2::splat(f64::NEG_INFINITY), |a, &p| a.max(p));
            (lo - pad, hi + pad)
        };
        match self {
            Shape::Wall {
                points,
                thickness_m,
            } => of(points, thickness_m * 0.5),
            Shape::Box {
                center,
                size_m,
                angle_rad,
            } => of(&rectangle_corners(*center, *size_m, *angle_rad), 0.0),
            Shape::Circle { center, radius_m } => (*center - *radius_m, *center + *radius_m),
            Shape::Polygon { points } | Shape::Outline { points } => of(points, 0.0),
        }
    }

    fn numbers(&self) -> Vec<f64> {
        let flat = |pts: &[DVec2]| pts.iter().flat_map(|p| [p.x, p.y]).collect::<Vec<_>>();
        match self {
            Shape::Wall {
                points,
                thickness_m,
            } => {
                let mut v = flat(points);
                v.push(*thickness_m);
                v
            }
            Shape::Box {
                center,
                size_m,
                angle_rad,
            } => vec![center.x, center.y, size_m.x, size_m.y, *angle_rad],
            Shape::Circle { center, radius_m } => vec![center.x, center.y, *radius_m],
            Shape::Polygon { points } | Shape::Outline { points } => flat(points),
        }
    }
}

fn push(issues: &mut Vec<WorldIssue>, field: String, message: String) {
    issues.push(WorldIssue { field, message });
}

/// At least 2 points, no two consecutive ones equal, no crossing (a closed one may end where
/// it starts).
fn validate_polyline(what: &str, points: &[DVec2], o: &Obstacle, issues: &mut Vec<WorldIssue>) {
    let field = format!("{}.points", o.label);
    if points.len() < 2 {
        push(issues, field, format!("{what} needs at least 2 points"));
    } else if let Some(i) = points.windows(2).position(|w| w[0] == w[1]) {
        push(issues, field, format!("points {i} and {} coincide", i + 1));
    } else if let Some((i, j)) = polyline_self_intersection(points) {
        let name = what.split(' ').nth(1).unwrap_or(what);
        push(
            issues,
            field,
            format!("the {name} crosses itself (segments {i} and {j})"),
        );
    }
}

fn polygon_distance(p: DVec2, points: &[DVec2]) -> f64 {
    if point_in_polygon(p, points) {
        0.0
    } else {
        point_polygon_boundary_distance(p, points)
    }
}

impl Actor {
    /// The actor's centre at time `t_s`, seconds.
    pub fn position_at(&self, t_s: f64) -> DVec2 {
        let closed = self.motion == ActorMotion::Loop && self.path.len() > 2;
        let mut pts = self.path.clone();
        if closed {
            pts.push(self.path[0]);
        }
        let lengths: Vec<f64> = pts.windows(2).map(|w| w[0].distance(w[1])).collect();
        let total: f64 = lengths.iter().sum();
        if total <= 0.0 || self.speed_mps <= 0.0 {
            return self.path[0];
        }
        let travelled = self.start_offset_m + self.speed_mps * t_s;
        let mut s = if closed {
            travelled.rem_euclid(total)
        } else {
            // Ping-pong: a triangle wave over [0, total].
            let period = 2.0 * total;
            let u = travelled.rem_euclid(period);
            if u > total { period - u } else { u }
        };
        for (w, len) in pts.windows(2).zip(&lengths) {
            if s <= *len {
                return if *len > 0.0 {
                    w[0] + (w[1] - w[0]) * (s / len)
                } else {
                    w[0]
                };
            }
            s -= len;
        }
        *pts.last().unwrap_or(&self.path[0])
    }
}

impl World {
    /// Distance from `p` to the nearest static obstacle, metres, and that obstacle's index.
    pub fn clearance(&self, p: DVec2) -> (f64, Option<usize>) {
        self.obstacles
            .iter()
            .enumerate()
            .map(|(i, o)| (o.shape.distance(p), Some(i)))
            .fold((f64::INFINITY, None), |a, b| if b.0 < a.0 { b } else { a })
    }

    /// Axis-aligned bounds of all static geometry (min, max), metres.
    pub fn bounds(&self) -> (DVec2, DVec2) {
        let mut lo = DVec2::splat(f64::INFINITY);
        let mut hi = DVec2::splat(f64::NEG_INFINITY);
        for o in &self.obstacles {
            let (a, b) = o.shape.bounds();
            lo = lo.min(a);
            hi = hi.max(b);
        }
        let start = self.robot.start.translation();
        (lo.min(start), hi.max(start))
    }

    /// Every problem with this world, in file order. Empty means valid.
    pub fn validate(&self) -> Vec<WorldIssue> {
        let mut issues = Vec::new();
        if let Some(issue) = self.too_many_points() {
            return vec![issue];
        }
        self.validate_materials(&mut issues);
        self.validate_obstacles(&mut issues);
        self.validate_actors(&mut issues);
        // The start's clearance is measured only in a world whose geometry is valid.
        self.validate_start(&mut issues);
        self.validate_trajectory(&mut issues);
        issues
    }

    /// The field at which the world's points pass [`MAX_WORLD_POINTS`], if they do.
    fn too_many_points(&self) -> Option<WorldIssue> {
        let mut total = 0usize;
        let shapes = self
            .obstacles
            .iter()
            .map(|o| (format!("{}.points", o.label), o.shape.numbers().len() / 2));
        let actors = self
            .actors
            .iter()
            .map(|a| (format!("{}.path", a.label), a.path.len()));
        let waypoints = match &self.robot.trajectory {
            Trajectory::Waypoints { points, .. } => points.len(),
            Trajectory::Explore { .. } => 0,
        };
        let route = std::iter::once(("robot.trajectory.waypoints".to_string(), waypoints));
        for (field, n) in shapes.chain(actors).chain(route) {
            total = total.saturating_add(n);
            if total > MAX_WORLD_POINTS {
                return Some(WorldIssue {
                    field,
                    message: format!(
                        "the world passes {MAX_WORLD_POINTS} points here (a world may hold \
                         at most that many in its shapes, paths and waypoints)"
                    ),
                });
            }
        }
        None
    }

    /// Each material's coefficients in range.
    fn validate_materials(&self, issues: &mut Vec<WorldIssue>) {
        for (id, m) in self.materials.iter() {
            let _ = id;
            let field = format!("materials.{}", m.name);
            for (name, v) in [
                ("lidar.reflectivity", m.lidar.reflectivity),
                ("lidar.transparency", m.lidar.transparency),
                ("radar.reflectance", m.radar.reflectance),
                ("sonar.reflectance", m.sonar.reflectance),
            ] {
                if !(0.0..=1.0).contains(&v) {
                    push(
                        issues,
                        format!("{field}.{name}"),
                        format!("must be in [0, 1], got {v}"),
                    );
                }
            }
            for (name, v) in [
                ("radar.lobe_width_deg", m.radar.lobe_width_deg),
                ("sonar.lobe_width_deg", m.sonar.lobe_width_deg),
            ] {
                if !(v > 0.0 && v <= 90.0) {
                    push(
                        issues,
                        format!("{field}.{name}"),
                        format!("must be in (0, 90] degrees, got {v}"),
                    );
                }
            }
        }
    }

    /// Every obstacle finite and well formed.
    fn validate_obstacles(&self, issues: &mut Vec<WorldIssue>) {
        for o in &self.obstacles {
            if let Some(bad) = o.shape.numbers().into_iter().find(|v| !v.is_finite()) {
                push(
                    issues,
                    o.label.clone(),
                    format!("every number must be finite, got {bad}"),
                );
                continue;
            }
            self.validate_shape(o, issues);
        }
    }

    /// The problems of one obstacle's shape.
    fn validate_shape(&self, o: &Obstacle, issues: &mut Vec<WorldIssue>) {
        match &o.shape {
            Shape::Outline { points } => validate_polyline("an outline", points, o, issues),
            Shape::Wall {
                points,
                thickness_m,
            } => {
                validate_polyline("a wall", points, o, issues);
                if *thickness_m <= 0.0 {
                    push(
                        issues,
                        format!("{}.thickness_m", o.label),
                        format!("must be positive, got {thickness_m}"),
                    );
                }
            }
            Shape::Box { size_m, .. } => {
                if size_m.x <= 0.0 || size_m.y <= 0.0 {
                    push(
                        issues,
                        format!("{}.size_m", o.label),
                        format!(
                            "both sides must be positive, got [{}, {}]",
                            size_m.x, size_m.y
                        ),
                    );
                }
            }
            Shape::Circle { radius_m, .. } => {
                if *radius_m <= 0.0 {
                    push(
                        issues,
                        format!("{}.radius_m", o.label),
                        format!("must be positive, got {radius_m}"),
                    );
                }
            }
            Shape::Polygon { points } => {
                if points.len() < 3 {
                    push(
                        issues,
                        format!("{}.points", o.label),
                        "a polygon needs at least 3 points".into(),
                    );
                } else if let Some((i, j)) = polygon_self_intersection(points) {
                    push(
                        issues,
                        format!("{}.points", o.label),
                        format!("the polygon is self-intersecting (edges {i} and {j} cross)"),
                    );
                } else if polygon_area(points).abs() < 1e-9 {
                    push(
                        issues,
                        format!("{}.points", o.label),
                        "the polygon has zero area".into(),
                    );
                }
            }
        }
    }

    /// Every actor finite, with a path, a radius and a walking speed.
    fn validate_actors(&self, issues: &mut Vec<WorldIssue>) {
        for a in &self.actors {
            let numbers = a.path.iter().flat_map(|p| [p.x, p.y]).chain([
                a.speed_mps,
                a.radius_m,
                a.start_offset_m,
            ]);
            if let Some(bad) = numbers.into_iter().find(|v| !v.is_finite()) {
                push(
                    issues,
                    a.label.clone(),
                    format!("every number must be finite, got {bad}"),
                );
                continue;
            }
            if a.path.is_empty() {
                push(
                    issues,
                    format!("{}.path", a.label),
                    "needs at least one point".into(),
                );
            }
            if a.radius_m <= 0.0 {
                push(
                    issues,
                    format!("{}.radius_m", a.label),
                    format!("must be positive, got {}", a.radius_m),
                );
            }
            if !(0.0..=3.0).contains(&a.speed_mps) {
                push(
                    issues,
                    format!("{}.speed_mps", a.label),
                    format!("must be in [0, 3] m/s, got {}", a.speed_mps),
                );
            }
        }
    }

    /// The robot's start finite and clear of every obstacle (checked only when nothing else is wrong).
    fn validate_start(&self, issues: &mut Vec<WorldIssue>) {
        let start = self.robot.start;
        let robot_radius_m = RobotConfig::default().radius_m;
        if ![start.x_m, start.y_m, start.theta_rad]
            .iter()
            .all(|v| v.is_finite())
        {
            push(
                issues,
                "robot.start".into(),
                "every number must be finite".into(),
            );
        } else if issues.is_empty() {
            let (d, idx) = self.clearance(start.translation());
            if d < robot_radius_m {
                let what = idx.map(|i| self.obstacles[i].label.as_str()).unwrap_or("?");
                push(
                    issues,
                    "robot.start".into(),
                    format!(
                        "the robot (radius {robot_radius_m} m) spawns inside or touching {what} \
                         ({d:.3} m from it)"
                    ),
                );
            }
        }
    }

    /// The waypoints reachable and clear, or the exploration finite.
    fn validate_trajectory(&self, issues: &mut Vec<WorldIssue>) {
        let robot_radius_m = RobotConfig::default().radius_m;
        match &self.robot.trajectory {
            Trajectory::Waypoints {
                points,
                speed_mps,
                laps,
            } => {
                let field = "robot.trajectory";
                if points.is_empty() {
                    push(
                        issues,
                        format!("{field}.waypoints"),
                        "needs at least one waypoint".into(),
                    );
                }
                if !(speed_mps.is_finite() && *speed_mps > 0.0 && *speed_mps <= MAX_SPEED_MPS) {
                    push(
                        issues,
                        format!("{field}.speed_mps"),
                        format!("must be in (0, {MAX_SPEED_MPS}] m/s, got {speed_mps}"),
                    );
                }
                if *laps == 0 || *laps > MAX_LAPS {
                    push(
                        issues,
                        format!("{field}.laps"),
                        format!("must be in 1..={MAX_LAPS}, got {laps}"),
                    );
                }
                for (i, p) in points.iter().enumerate() {
                    if !(p.x.is_finite() && p.y.is_finite()) {
                        push(
                            issues,
                            format!("{field}.waypoints"),
                            format!("waypoint {i} is not finite"),
                        );
                    } else if self
                        .obstacles
                        .iter()
                        .all(|o| o.shape.numbers().iter().all(|v| v.is_finite()))
                    {
                        let (d, idx) = self.clearance(*p);
                        if d < robot_radius_m {
                            let what = idx.map(|i| self.obstacles[i].label.as_str()).unwrap_or("?");
                            push(
                                issues,
                                format!("{field}.waypoints"),
                                format!(
                                    "waypoint {i} ({}, {}) is {d:.3} m from {what}, closer than \
                                     the robot radius {robot_radius_m} m",
                                    p.x, p.y
                                ),
                            );
                        }
                    }
                }
            }
            Trajectory::Explore {
                duration_s,
                speed_mps,
            } => {
                let field = "robot.trajectory";
                if !(duration_s.is_finite() && *duration_s > 0.0 && *duration_s <= MAX_DRIVE_S) {
                    push(
                        issues,
                        format!("{field}.duration_s"),
                        format!("must be in (0, {MAX_DRIVE_S}] s, got {duration_s}"),
                    );
                }
                if !(speed_mps.is_finite() && *speed_mps > 0.0 && *speed_mps <= MAX_SPEED_MPS) {
                    push(
                        issues,
                        format!("{field}.speed_mps"),
                        format!("must be in (0, {MAX_SPEED_MPS}] m/s, got {speed_mps}"),
                    );
                }
            }
        }
    }
}

#[cfg(test)]
mod tests;
