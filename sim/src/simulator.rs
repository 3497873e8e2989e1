//! The rapier2d simulation of a world: the robot, the actors, odometry, and time.
//!
//! Top-down 2D: no gravity. Static obstacles are fixed colliders; actors are kinematic
//! bodies moved along their paths; the robot is a dynamic disc whose velocity is set each
//! step from the controller's command after wheel slip, so contacts (a push by a person, a
//! graze along a wall) move it as the physics decides. Time is an integer count of
//! nanoseconds advanced by a fixed step.

use crate::controller::{Command, ControlInput, Controller};
use crate::odometry::{OdometryConfig, WheelOdometry};
use crate::pose::Pose2;
use crate::raycast::{RapierScene, user_data_of};
use crate::robot::RobotConfig;
use crate::world::{Shape, World};
use glam::DVec2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rapier2d::prelude::*;
use serde::{Deserialize, Serialize};

/// Simulation settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// Physics step, nanoseconds: 5 ms divides the 25 ms LiDAR period. (default: 5 000 000)
    pub step_ns: i64,
    /// The robot base.
    pub robot: RobotConfig,
    /// Odometry and slip errors.
    pub odometry: OdometryConfig,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            step_ns: 5_000_000,
            robot: RobotConfig::default(),
            odometry: OdometryConfig::default(),
        }
    }
}

/// A running simulation of one world.
pub struct Simulator {
    world: World,
    config: SimConfig,
    physics: PhysicsWorld,
    robot: RigidBodyHandle,
    actor_bodies: Vec<RigidBodyHandle>,
    controller: Controller,
    odometry: WheelOdometry,
    rng: ChaCha8Rng,
    command: Command,
    t_ns: i64,
    prev: (i64, Pose2, Pose2),
}

impl std::fmt::Debug for Simulator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Simulator")
            .field("world", &self.world.name)
            .field("t_ns", &self.t_ns)
            .field("world_from_robot", &self.world_from_robot())
            .finish_non_exhaustive()
    }
}

fn v32(p: DVec2) -> Vector {
    Vector::new(p.x as f32, p.y as f32)
}

impl Simulator {
    /// Builds the physics of `world`; `seed` drives slip, odometry errors and exploration.
    ///
    /// The world should have passed [`World::validate`].
    pub fn new(world: World, config: SimConfig, seed: u64) -> Self {
        let mut physics = PhysicsWorld::new();
        physics.gravity = Vector::ZERO;
        physics.integration_parameters.dt = config.step_ns as f32 * 1e-9;

        let ground = physics.insert_body(RigidBodyBuilder::fixed());
        for o in &world.obstacles {
            let data = user_data_of(o.material);
            for b in colliders_of(&o.shape) {
                physics.insert_collider(b.user_data(data), Some(ground));
            }
        }

        let actor_bodies = world
            .actors
            .iter()
            .map(|a| {
                let body = physics.insert_body(
                    RigidBodyBuilder::kinematic_position_based()
                        .translation(v32(a.position_at(0.0))),
                );
                physics.insert_collider(
                    ColliderBuilder::ball(a.radius_m as f32).user_data(user_data_of(a.material)),
                    Some(body),
                );
                body
            })
            .collect();

        let start = world.robot.start;
        let robot = physics.insert_body(
            RigidBodyBuilder::dynamic()
                .translation(v32(start.translation()))
                .rotation(start.theta_rad as f32)
                .can_sleep(false),
        );
        physics.insert_collider(
            ColliderBuilder::ball(config.robot.radius_m as f32)
                .density(40.0)
                .friction(0.3),
            Some(robot),
        );

        let controller = Controller::of(&world.robot.trajectory, start);
        // Build the broad phase now so ray casts work before the first step.
        physics.detect_collisions(&(), &());
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let odometry = WheelOdometry::new(config.odometry, config.robot.wheel_base_m, &mut rng);
        Simulator {
            world,
            config,
            physics,
            robot,
            actor_bodies,
            controller,
            odometry,
            rng,
            command: Command::default(),
            t_ns: 0,
            prev: (0, start, Pose2::IDENTITY),
        }
    }

    /// The world being simulated.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The simulation settings.
    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// Simulation time, nanoseconds since the start.
    pub fn t_ns(&self) -> i64 {
        self.t_ns
    }

    /// Ground-truth pose of the robot base.
    pub fn world_from_robot(&self) -> Pose2 {
        let body = &self.physics.bodies[self.robot];
        let t = body.translation();
        Pose2::new(t.x as f64, t.y as f64, body.rotation().angle() as f64)
    }

    /// Ground-truth velocity of the base: linear (world frame, m/s) and angular (rad/s).
    pub fn velocity(&self) -> (DVec2, f64) {
        let body = &self.physics.bodies[self.robot];
        let v = body.linvel();
        (DVec2::new(v.x as f64, v.y as f64), body.angvel() as f64)
    }

    /// Wheel-odometry estimate of the robot pose (identity at the start).
    pub fn odom_from_robot(&self) -> Pose2 {
        self.odometry.odom_from_robot()
    }

    /// Ground-truth and odometry poses at `t_ns`, interpolated within the last step.
    ///
    /// `t_ns` must lie in the last step (`t_ns() - step_ns ..= t_ns()`); outside it the
    /// nearest end is returned.
    pub fn poses_at(&self, t_ns: i64) -> (Pose2, Pose2) {
        let (t0, gt0, od0) = self.prev;
        let span = (self.t_ns - t0).max(1) as f64;
        let s = ((t_ns - t0) as f64 / span).clamp(0.0, 1.0);
        (
            gt0.lerp(&self.world_from_robot(), s),
            od0.lerp(&self.odom_from_robot(), s),
        )
    }

    /// Whether the robot has finished its task (last waypoint reached or time up).
    pub fn is_done(&self) -> bool {
        self.controller.is_done(self.t_ns as f64 * 1e-9)
    }

    /// The controller, for progress queries (closest approach to each waypoint).
    pub fn controller(&self) -> &Controller {
        &self.controller
    }

    /// Actor centres and radii at the current time.
    pub fn actors(&self) -> Vec<(DVec2, f64)> {
        self.actor_bodies
            .iter()
            .zip(&self.world.actors)
            .map(|(h, a)| {
                let t = self.physics.bodies[*h].translation();
                (DVec2::new(t.x as f64, t.y as f64), a.radius_m)
            })
            .collect()
    }

    /// A ray-casting view of the scene at the current time (the robot excluded).
    pub fn scene(&self) -> RapierScene<'_> {
        RapierScene::new(&self.physics, self.robot, &self.world.materials)
    }

    /// Advances the simulation by one fixed step.
    pub fn step(&mut self) {
        let dt_s = self.config.step_ns as f64 * 1e-9;
        let t_s = self.t_ns as f64 * 1e-9;
        let world_from_robot = self.world_from_robot();
        self.prev = (self.t_ns, world_from_robot, self.odom_from_robot());

        let actors = self.actors();
        let input = ControlInput {
            world_from_robot,
            t_s,
            actors: &actors,
        };
        let wanted = {
            let scene = RapierScene::new(&self.physics, self.robot, &self.world.materials);
            self.controller
                .command(&input, &self.config.robot, &scene, &mut self.rng)
        };
        // Acceleration limits.
        let r = &self.config.robot;
        let dv = (wanted.v_mps - self.command.v_mps)
            .clamp(-r.max_accel_mps2 * dt_s, r.max_accel_mps2 * dt_s);
        let dw = (wanted.w_rps - self.command.w_rps)
            .clamp(-r.max_turn_accel_rps2 * dt_s, r.max_turn_accel_rps2 * dt_s);
        self.command = Command {
            v_mps: self.command.v_mps + dv,
            w_rps: self.command.w_rps + dw,
        };

        let (v_body, w_body) =
            self.odometry
                .slip(self.command.v_mps, self.command.w_rps, dt_s, &mut self.rng);
        let heading = world_from_robot.heading() * v_body;
        let body = &mut self.physics.bodies[self.robot];
        body.set_linvel(v32(heading), true);
        body.set_angvel(w_body as f32, true);

        let t_next_s = t_s + dt_s;
        for (h, a) in self.actor_bodies.iter().zip(&self.world.actors) {
            self.physics.bodies[*h].set_next_kinematic_translation(v32(a.position_at(t_next_s)));
        }
        self.physics.step();
        self.odometry
            .update(self.command.v_mps, self.command.w_rps, dt_s);
        self.t_ns += self.config.step_ns;
    }

    /// Steps until the simulation time reaches `t_ns` (never past the step that covers it).
    pub fn advance_to(&mut self, t_ns: i64) {
        while self.t_ns < t_ns {
            self.step();
        }
    }
}

/// The static colliders of an obstacle: a wall is a cuboid per segment.
fn colliders_of(shape: &Shape) -> Vec<ColliderBuilder> {
    match shape {
        Shape::Wall {
            points,
            thickness_m,
        } => points
            .windows(2)
            .map(|w| {
                let d = w[1] - w[0];
                let mid = (w[0] + w[1]) * 0.5;
                // Extend each segment by half the thickness so corners close.
                let hx = 0.5 * d.length() + 0.5 * thickness_m;
                ColliderBuilder::cuboid(hx as f32, (0.5 * thickness_m) as f32)
                    .translation(v32(mid))
                    .rotation(d.y.atan2(d.x) as f32)
            })
            .collect(),
        Shape::Box {
            center,
            size_m,
            angle_rad,
        } => vec![
            ColliderBuilder::cuboid((size_m.x * 0.5) as f32, (size_m.y * 0.5) as f32)
                .translation(v32(*center))
                .rotation(*angle_rad as f32),
        ],
        Shape::Circle { center, radius_m } => {
            vec![ColliderBuilder::ball(*radius_m as f32).translation(v32(*center))]
        }
        Shape::Polygon { points } => {
            let vertices: Vec<Vector> = points.iter().map(|&p| v32(p)).collect();
            let n = vertices.len() as u32;
            let indices = (0..n).map(|i| [i, (i + 1) % n]).collect();
            vec![ColliderBuilder::polyline(vertices, Some(indices))]
        }
        Shape::Outline { points } => {
            let vertices: Vec<Vector> = points.iter().map(|&p| v32(p)).collect();
            vec![ColliderBuilder::polyline(vertices, None)]
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::MaterialTable;
    use crate::raycast::RayCaster;
    use crate::world::{Obstacle, RobotTask, Trajectory};

    fn corridor(trajectory: Trajectory) -> World {
        let materials = MaterialTable::builtin();
        let wall = materials.id("drywall").expect("builtin");
        let w = |label: &str, pts: &[(f64, f64)]| Obstacle {
            label: label.into(),
            shape: Shape::Wall {
                points: pts.iter().map(|&(x, y)| DVec2::new(x, y)).collect(),
                thickness_m: 0.1,
            },
            material: wall,
        };
        World {
            name: "corridor".into(),
            description: String::new(),
            materials,
            obstacles: vec![w(
                "walls[0]",
                &[(0.0, 0.0), (8.0, 0.0), (8.0, 2.0), (0.0, 2.0), (0.0, 0.0)],
            )],
            actors: vec![],
            robot: RobotTask {
                start: Pose2::new(1.0, 1.0, 0.0),
                trajectory,
            },
        }
    }

    #[test]
    fn robot_drives_to_its_waypoint_and_odometry_stays_close() {
        let world = corridor(Trajectory::Waypoints {
            points: vec![DVec2::new(7.0, 1.0)],
            speed_mps: 0.6,
            laps: 1,
        });
        let mut sim = Simulator::new(world, SimConfig::default(), 7);
        while !sim.is_done() && sim.t_ns() < 30_000_000_000 {
            sim.step();
        }
        assert!(sim.is_done(), "not done after 30 s: {sim:?}");
        let p = sim.world_from_robot();
        assert!(
            (p.x_m - 7.0).abs() < 0.1 && (p.y_m - 1.0).abs() < 0.1,
            "{p:?}"
        );
        // Odometry is relative to the start and drifts, but only by a few percent here.
        let odo = sim.odom_from_robot();
        assert!((odo.x_m - 6.0).abs() < 0.3, "{odo:?}");
    }

    #[test]
    fn scene_sees_the_end_wall_but_not_the_robot() {
        let world = corridor(Trajectory::Explore {
            duration_s: 1.0,
            speed_mps: 0.5,
        });
        let sim = Simulator::new(world, SimConfig::default(), 1);
        let scene = sim.scene();
        let hit = scene
            .cast_ray(DVec2::new(1.0, 1.0), DVec2::X, 20.0)
            .expect("end wall");
        // The wall's inner face is at x = 8 − 0.05.
        assert!((hit.range_m - 6.95).abs() < 1e-4, "{}", hit.range_m);
        assert_eq!(hit.material.name, "drywall");
    }

    #[test]
    fn explorer_keeps_moving_and_never_leaves_the_room() {
        let world = corridor(Trajectory::Explore {
            duration_s: 60.0,
            speed_mps: 0.6,
        });
        let mut sim = Simulator::new(world, SimConfig::default(), 11);
        let mut path_m = 0.0;
        let mut last = sim.world_from_robot().translation();
        while !sim.is_done() {
            sim.step();
            let p = sim.world_from_robot().translation();
            path_m += p.distance(last);
            last = p;
            assert!(
                p.x > 0.2 && p.x < 7.8 && p.y > 0.2 && p.y < 1.8,
                "left the room: {p}"
            );
        }
        assert!(path_m > 10.0, "explored only {path_m} m in 60 s");
    }
}
