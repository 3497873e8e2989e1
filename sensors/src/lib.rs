//! `sensors`: bindsim's sensor models, the shared range-azimuth grid, and corpora.
//!
//! - [`lidar`]: the Hokuyo UST-20LX model (raw scans, heatmaps).
//! - [`grid`]: the shared polar grid every modality is rendered on.
//! - [`record`]: MCAP shards with Foxglove schemas, the manifest.
//! - [`corpus`]: presets, deterministic sharded generation, inspection.
//!
//! ```
//! use sensors::lidar::{Lidar, LidarConfig};
//! use rand::SeedableRng;
//! let world = sim::shipped::load("office").expect("listed").expect("valid");
//! let sim = sim::Simulator::new(world, sim::SimConfig::default(), 1);
//! let lidar = Lidar::new(LidarConfig::default());
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
//! let scan = lidar.measure(&sim.scene(), sim.world_from_robot(), &mut rng);
//! assert_eq!(scan.ranges_m.len(), 1081);
//! ```

pub mod bench;
pub mod corpus;
pub mod faults;
pub mod grid;
pub mod lidar;
pub mod modality;
pub mod radar;
pub mod record;
pub mod sonar;

pub use modality::Modality;
