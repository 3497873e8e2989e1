//! `sim`: bindsim's 2D world model and its rapier2d simulation.
//!
//! - [`World`]: static obstacles with materials, moving actors, the robot's task; read from
//!   TOML ([`world_file`]), shipped inside the binary ([`shipped`]), or generated from a seed
//!   ([`procedural`]).
//! - [`Simulator`]: a rapier2d world built from a `World` — a differential-drive robot
//!   following waypoints or exploring, people walking their paths, wheel odometry with slip —
//!   advanced in fixed steps of integer nanoseconds.
//! - [`RayCaster`]: the one thing sensors need from the world (first hit along a ray).
//!
//! ```
//! let world = sim::shipped::load("hallway").expect("listed").expect("valid");
//! let mut sim = sim::Simulator::new(world, sim::SimConfig::default(), 42);
//! for _ in 0..200 {
//!     sim.step();
//! }
//! assert_eq!(sim.t_ns(), 1_000_000_000);
//! ```

pub mod controller;
pub mod field;
pub mod files;
pub mod geometry;
pub mod material;
pub mod occupancy_map;
pub mod odometry;
pub mod pose;
pub mod procedural;
pub mod raycast;
pub mod render;
pub mod robot;
pub mod seed;
pub mod shipped;
pub mod sight;
pub mod simulator;
pub mod surfaces;
pub mod world;
pub mod world_file;

pub use material::{Material, MaterialId, MaterialTable};
pub use pose::Pose2;
pub use raycast::{RayCaster, RayHit};
pub use simulator::{SimConfig, Simulator};
pub use world::World;
pub use world_file::WorldFileError;
