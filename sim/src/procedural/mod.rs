//! Procedural worlds: unlimited valid hallways, offices, residential flats and building floors
//! from a seed.
//!
//! Each generator lays out the architecture first, then the robot's route through it, then
//! furniture and clutter placed only where it keeps the route clear (every obstacle at least
//! [`PATH_CLEARANCE_M`] from the route), so every generated world is drivable. The paper's
//! data were recorded in exactly these three kinds of environment (§IV, "hallways, offices
//! and residential rooms"), and corpora draw from those three ([`Kind::PAPER`]); a building
//! floor of some fifty rooms is for measuring large worlds.
//!
//! A world is named `procedural:KIND:SEED`; the same name always gives the same world.

mod building;
mod hallway;
mod office;
mod residential;

use crate::geometry::{point_segment_distance, segment_segment_distance};
use crate::material::{MaterialId, MaterialTable};
use crate::pose::Pose2;
use crate::world::{Actor, ActorMotion, Obstacle, RobotTask, Shape, Trajectory, World};
use glam::DVec2;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::fmt;
use std::str::FromStr;

/// Smallest distance between any obstacle and the robot's route, metres (robot radius 0.18
/// plus room for pure-pursuit corner cutting).
pub const PATH_CLEARANCE_M: f64 = 0.45;

/// The kinds of procedural world.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Kind {
    /// Corridors with turns, doorways into rooms, and clutter along the walls.
    Hallway,
    /// Open-plan offices with desk clusters and an aisle loop.
    Office,
    /// Flats of connected rooms with furniture.
    Residential,
    /// A floor of 48–60 furnished rooms along two corridors joined into a loop.
    Building,
}

impl Kind {
    /// All kinds, in a fixed order.
    pub const ALL: [Kind; 4] = [
        Kind::Hallway,
        Kind::Office,
        Kind::Residential,
        Kind::Building,
    ];

    /// The kinds of environment the paper's data were recorded in (§IV), in a fixed order:
    /// the kinds a procedural corpus draws from.
    pub const PAPER: [Kind; 3] = [Kind::Hallway, Kind::Office, Kind::Residential];

    /// The kind's name in world names.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Hallway => "hallway",
            Kind::Office => "office",
            Kind::Residential => "residential",
            Kind::Building => "building",
        }
    }
}

impl fmt::Display for Kind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A procedural world name that does not name a world, or a seed without a layout.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ProceduralError {
    /// Not `procedural:KIND:SEED`.
    #[error("\"{0}\": expected procedural:KIND:SEED, e.g. procedural:office:7")]
    Form(String),
    /// An unknown kind.
    #[error("unknown procedural kind \"{0}\" (hallway, office, residential, building)")]
    Kind(String),
    /// A seed that is not a `u64`.
    #[error("\"{name}\": the seed \"{seed}\" is not a non-negative integer")]
    Seed {
        /// The whole name.
        name: String,
        /// The seed part.
        seed: String,
    },
    /// No valid layout in 64 attempts (no tested seed).
    #[error("procedural:{kind}:{seed}: no valid layout in 64 attempts")]
    NoLayout {
        /// The kind.
        kind: Kind,
        /// The seed.
        seed: u64,
    },
}

impl FromStr for Kind {
    type Err = ProceduralError;

    fn from_str(s: &str) -> Result<Self, ProceduralError> {
        Kind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| ProceduralError::Kind(s.to_string()))
    }
}

/// Parses `procedural:KIND:SEED`; `None` if `name` is not of that form.
pub fn parse_name(name: &str) -> Option<Result<(Kind, u64), ProceduralError>> {
    let rest = name.strip_prefix("procedural:")?;
    let Some((kind, seed)) = rest.split_once(':') else {
        return Some(Err(ProceduralError::Form(name.to_string())));
    };
    Some(kind.parse::<Kind>().and_then(|k| {
        seed.parse::<u64>()
            .map(|s| (k, s))
            .map_err(|_| ProceduralError::Seed {
                name: name.to_string(),
                seed: seed.to_string(),
            })
    }))
}

/// Generates the world `procedural:KIND:SEED`.
///
/// Fails only if no valid layout turns up in 64 attempts, which no tested seed does.
pub fn generate(kind: Kind, seed: u64) -> Result<World, ProceduralError> {
    // Each attempt draws a fresh layout; a layout that fails its own checks is redrawn, so
    // the result is a pure function of (kind, seed).
    for attempt in 0..64u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(crate::seed::procedural_attempt(seed, attempt));
        let world = match kind {
            Kind::Hallway => hallway::generate(&mut rng),
            Kind::Office => office::generate(&mut rng),
            Kind::Residential => residential::generate(&mut rng),
            Kind::Building => building::generate(&mut rng),
        };
        if let Some(mut world) = world
            && world.validate().is_empty()
        {
            world.name = format!("procedural:{kind}:{seed}");
            return Ok(world);
        }
    }
    Err(ProceduralError::NoLayout { kind, seed })
}

/// Moves the robot's start `fraction` (0–1) of the way along its waypoint route, heading
/// along the route, dropping the waypoints already passed. Explore tasks are unchanged.
pub fn start_along_route(world: &mut World, fraction: f64) {
    let Trajectory::Waypoints { points, .. } = &mut world.robot.trajectory else {
        return;
    };
    let mut route = vec![world.robot.start.translation()];
    route.extend_from_slice(points);
    let total: f64 = route.windows(2).map(|w| w[0].distance(w[1])).sum();
    let mut left = total * fraction.clamp(0.0, 1.0);
    for (i, w) in route.windows(2).enumerate() {
        let len = w[0].distance(w[1]);
        if left <= len && len > 0.0 {
            let p = w[0] + (w[1] - w[0]) * (left / len);
            let d = w[1] - w[0];
            world.robot.start = Pose2::new(p.x, p.y, d.y.atan2(d.x));
            points.drain(..i);
            return;
        }
        left -= len;
    }
}

/// Shared state of a generator: materials, obstacles, route.
struct Builder {
    materials: MaterialTable,
    obstacles: Vec<Obstacle>,
    actors: Vec<Actor>,
    route: Vec<DVec2>,
    counts: [usize; 5],
}

impl Builder {
    fn new() -> Self {
        Builder {
            materials: MaterialTable::builtin(),
            obstacles: Vec::new(),
            actors: Vec::new(),
            route: Vec::new(),
            counts: [0; 5],
        }
    }

    fn material(&self, name: &str) -> MaterialId {
        self.materials
            .id(name)
            .unwrap_or_else(|| unreachable!("built-in material {name}"))
    }

    /// Adds an obstacle unconditionally (architecture).
    fn add(&mut self, shape: Shape, material: &str) {
        let kind = match shape {
            Shape::Wall { .. } => 0,
            Shape::Box { .. } => 1,
            Shape::Circle { .. } => 2,
            Shape::Polygon { .. } => 3,
            Shape::Outline { .. } => 4,
        };
        let label = format!(
            "{}[{}]",
            ["walls", "boxes", "circles", "polygons", "outlines"][kind],
            self.counts[kind]
        );
        self.counts[kind] += 1;
        let material = self.material(material);
        self.obstacles.push(Obstacle {
            label,
            shape,
            material,
        });
    }

    fn wall(&mut self, points: Vec<DVec2>, thickness_m: f64, material: &str) {
        self.add(
            Shape::Wall {
                points,
                thickness_m,
            },
            material,
        );
    }

    /// Smallest distance from the shape to the route, sampled every 5 cm.
    fn route_distance(&self, shape: &Shape) -> f64 {
        let mut best = f64::INFINITY;
        for w in self.route.windows(2) {
            let n = (w[0].distance(w[1]) / 0.05).ceil().max(1.0) as usize;
            for k in 0..=n {
                let p = w[0] + (w[1] - w[0]) * (k as f64 / n as f64);
                best = best.min(shape.distance(p));
            }
        }
        best
    }

    /// Adds furniture if it keeps the route clear and does not overlap other furniture.
    fn add_if_clear(&mut self, shape: Shape, material: &str) -> bool {
        if self.route_distance(&shape) < PATH_CLEARANCE_M {
            return false;
        }
        let (lo, hi) = shape.bounds();
        let overlaps = self.obstacles.iter().any(|o| {
            !matches!(o.shape, Shape::Wall { .. }) && {
                let (a, b) = o.shape.bounds();
                lo.x < b.x && hi.x > a.x && lo.y < b.y && hi.y > a.y
            }
        });
        if overlaps {
            return false;
        }
        self.add(shape, material);
        true
    }

    /// Adds a person pacing between `a` and `b` if the path keeps clear of the route.
    fn add_pacer(&mut self, a: DVec2, b: DVec2, speed_mps: f64, rng: &mut ChaCha8Rng) -> bool {
        let clear = self
            .route
            .windows(2)
            .map(|w| segment_segment_distance(a, b, w[0], w[1]))
            .fold(f64::INFINITY, f64::min);
        let walls_clear = self
            .obstacles
            .iter()
            .all(|o| o.shape.distance(a) > 0.3 && o.shape.distance(b) > 0.3);
        if clear < 0.9 || !walls_clear {
            return false;
        }
        let label = format!("actors[{}]", self.actors.len());
        let material = self.material("person");
        self.actors.push(Actor {
            label,
            path: vec![a, b],
            speed_mps,
            radius_m: 0.2,
            material,
            motion: ActorMotion::PingPong,
            start_offset_m: rng.random_range(0.0..a.distance(b).max(0.01)),
        });
        true
    }

    fn finish(self, kind: Kind, speed_mps: f64) -> Option<World> {
        let start_dir = self.route.get(1)? - self.route[0];
        let start = Pose2::new(
            self.route[0].x,
            self.route[0].y,
            start_dir.y.atan2(start_dir.x),
        );
        Some(World {
            name: format!("procedural:{kind}"),
            description: format!("procedurally generated {kind}"),
            materials: self.materials,
            obstacles: self.obstacles,
            actors: self.actors,
            robot: RobotTask {
                start,
                trajectory: Trajectory::Waypoints {
                    points: self.route[1..].to_vec(),
                    speed_mps,
                    laps: 1,
                },
            },
        })
    }
}

/// A random wall material for architecture.
fn wall_material(rng: &mut ChaCha8Rng) -> &'static str {
    ["drywall", "drywall", "drywall", "concrete", "brick"][rng.random_range(0..5)]
}

/// Whether `p` is at least `d` from every segment of the polyline.
fn far_from_polyline(p: DVec2, line: &[DVec2], d: f64) -> bool {
    line.windows(2)
        .all(|w| point_segment_distance(p, w[0], w[1]) >= d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simulator::{SimConfig, Simulator};

    #[test]
    fn names_round_trip_and_reject_garbage() {
        assert_eq!(
            parse_name("procedural:office:17"),
            Some(Ok((Kind::Office, 17)))
        );
        assert!(matches!(parse_name("procedural:castle:1"), Some(Err(_))));
        assert!(matches!(parse_name("procedural:office:-1"), Some(Err(_))));
        assert_eq!(parse_name("office"), None);
    }

    #[test]
    fn generation_is_a_pure_function_of_kind_and_seed() {
        for kind in Kind::ALL {
            assert_eq!(
                generate(kind, 5).expect("valid"),
                generate(kind, 5).expect("valid")
            );
            assert_ne!(
                generate(kind, 5).expect("valid"),
                generate(kind, 6).expect("valid")
            );
        }
    }

    #[test]
    fn many_seeds_give_valid_worlds_with_clear_routes() {
        for kind in Kind::ALL {
            for seed in 0..40 {
                let w = generate(kind, seed).expect("valid");
                assert!(w.validate().is_empty(), "{}: {:?}", w.name, w.validate());
                assert!(!w.obstacles.is_empty());
            }
        }
    }

    #[test]
    fn robot_drives_generated_routes_to_the_end() {
        for kind in Kind::ALL {
            // A building's lap is some 150 m of corridor and rooms.
            let (seeds, limit_s) = match kind {
                Kind::Building => (0..2, 900),
                _ => (0..4, 240),
            };
            for seed in seeds {
                let world = generate(kind, seed).expect("valid");
                let name = world.name.clone();
                let mut sim = Simulator::new(world, SimConfig::default(), seed);
                while !sim.is_done() && sim.t_ns() < limit_s * 1_000_000_000 {
                    sim.step();
                }
                assert!(
                    sim.is_done(),
                    "{name}: not done in {limit_s} s, at {:?}",
                    sim.world_from_robot()
                );
            }
        }
    }

    #[test]
    fn a_building_floor_has_fifty_rooms_or_so() {
        for seed in 0..10 {
            let w = generate(Kind::Building, seed).expect("valid");
            // Every room has a west partition, and each of the four rows one more at its
            // east end: full-depth north-south drywall walls.
            let partitions = w
                .obstacles
                .iter()
                .filter(|o| {
                    let Shape::Wall { points, .. } = &o.shape else {
                        return false;
                    };
                    let d = points[1] - points[0];
                    o.material == w.materials.id("drywall").expect("built in")
                        && d.x == 0.0
                        && d.y.abs() >= 4.0
                })
                .count();
            let rooms = partitions - 4;
            assert!((48..=60).contains(&rooms), "{}: {rooms} rooms", w.name);
            let (lo, hi) = w
                .obstacles
                .iter()
                .map(|o| o.shape.bounds())
                .reduce(|(a, b), (c, d)| (a.min(c), b.max(d)))
                .expect("walls");
            assert!(hi.x - lo.x > 50.0 && hi.y - lo.y > 19.0, "{}", w.name);
        }
    }

    #[test]
    fn start_along_route_keeps_remaining_waypoints() {
        let mut w = generate(Kind::Hallway, 3).expect("valid");
        let Trajectory::Waypoints { points, .. } = w.robot.trajectory.clone() else {
            panic!("hallways have routes");
        };
        start_along_route(&mut w, 0.5);
        let Trajectory::Waypoints { points: after, .. } = &w.robot.trajectory else {
            panic!("still a route");
        };
        assert!(after.len() <= points.len());
        assert_eq!(after.last(), points.last());
    }
}
