//! The scripted worlds shipped in `worlds/`, embedded so the binary runs with no files.

use crate::world::World;
use crate::world_file::{WorldFileError, parse_world};

/// (name, TOML source) of every shipped world, in presentation order.
pub const SHIPPED: &[(&str, &str)] = &[
    ("hallway", include_str!("../../worlds/hallway.toml")),
    ("office", include_str!("../../worlds/office.toml")),
    ("flat", include_str!("../../worlds/flat.toml")),
    ("loop", include_str!("../../worlds/loop.toml")),
    ("lab", include_str!("../../worlds/lab.toml")),
];

/// The names of the shipped worlds.
pub fn names() -> Vec<&'static str> {
    SHIPPED.iter().map(|(n, _)| *n).collect()
}

/// The TOML source of a shipped world.
pub fn source(name: &str) -> Option<&'static str> {
    SHIPPED.iter().find(|(n, _)| *n == name).map(|(_, s)| *s)
}

/// Parses a shipped world; `None` if there is no world of that name.
pub fn load(name: &str) -> Option<Result<World, WorldFileError>> {
    source(name).map(|text| parse_world(text, &format!("worlds/{name}.toml")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_shipped_world_parses_and_validates() {
        for name in names() {
            let world = load(name)
                .expect("listed")
                .unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(world.name, name);
            assert!(world.validate().is_empty());
        }
    }

    #[test]
    fn robot_reaches_every_waypoint_in_every_shipped_world() {
        use crate::controller::{Controller, WAYPOINT_TOLERANCE_M};
        use crate::simulator::{SimConfig, Simulator};
        for name in names() {
            let world = load(name).expect("listed").expect("valid");
            let mut sim = Simulator::new(world, SimConfig::default(), 1);
            while !sim.is_done() && sim.t_ns() < 600_000_000_000 {
                sim.step();
            }
            assert!(
                sim.is_done(),
                "{name}: unfinished after 600 s at {:?}",
                sim.world_from_robot()
            );
            let Controller::Pursuit(p) = sim.controller() else {
                panic!("{name}: shipped worlds follow waypoints");
            };
            for (i, d) in p.closest_approach_m().iter().enumerate() {
                assert!(
                    *d <= WAYPOINT_TOLERANCE_M,
                    "{name}: waypoint {i} missed by {d:.3} m"
                );
            }
        }
    }
}
