//! Residential flats: 2–4 rooms in a row joined by doors, windows in the outer walls, and
//! furniture (sofas, beds, wardrobes, tables with chairs, plants) placed clear of the route
//! that runs through every door.

use super::{Builder, Kind};
use crate::world::{Shape, World};
use glam::DVec2;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

pub(super) fn generate(rng: &mut ChaCha8Rng) -> Option<World> {
    let rooms = rng.random_range(2..=4usize);
    let depth = rng.random_range(3.5..5.0);
    let mut xs = vec![0.0];
    for _ in 0..rooms {
        let last = *xs.last()?;
        xs.push(last + rng.random_range(3.0..5.0));
    }
    let mut b = Builder::new();
    let outer = if rng.random_bool(0.6) {
        "brick"
    } else {
        "concrete"
    };
    outer_walls(&mut b, &xs, depth, outer, rng);
    b.route = doors_and_route(&mut b, &xs, depth, rng);
    // Furniture: along the walls and free-standing, many tries per room.
    for i in 0..rooms {
        furnish(&mut b, xs[i] + 0.1, xs[i + 1] - 0.1, depth, rng);
    }

    // Sometimes a person walking across a room.
    if rng.random_bool(0.3) {
        let i = rng.random_range(0..rooms);
        let a = DVec2::new(rng.random_range(xs[i] + 0.5..xs[i + 1] - 0.5), 0.6);
        b.add_pacer(
            a,
            a + DVec2::new(0.0, depth - 1.2),
            rng.random_range(0.5..1.0),
            rng,
        );
    }

    let speed = rng.random_range(0.3..0.6);
    b.finish(Kind::Residential, speed)
}

/// The outer walls of rooms between `xs[i]` and `xs[i + 1]`, `depth` deep; each room's south
/// and north walls may hold a window.
fn outer_walls(b: &mut Builder, xs: &[f64], depth: f64, outer: &str, rng: &mut ChaCha8Rng) {
    let rooms = xs.len() - 1;
    let total = xs[rooms];
    b.wall(
        vec![DVec2::new(0.0, 0.0), DVec2::new(0.0, depth)],
        0.2,
        outer,
    );
    b.wall(
        vec![DVec2::new(total, 0.0), DVec2::new(total, depth)],
        0.2,
        outer,
    );
    for i in 0..rooms {
        for y in [0.0, depth] {
            let (a, c) = (DVec2::new(xs[i], y), DVec2::new(xs[i + 1], y));
            if rng.random_bool(0.35) {
                let g0 = a + (c - a) * 0.3;
                let g1 = a + (c - a) * 0.7;
                b.wall(vec![a, g0], 0.2, outer);
                b.wall(vec![g0, g1], 0.05, "glass");
                b.wall(vec![g1, c], 0.2, outer);
            } else {
                b.wall(vec![a, c], 0.2, outer);
            }
        }
    }
}

/// The interior walls, each with a door, and the route through every door (sometimes with a
/// detour inside a room first).
fn doors_and_route(b: &mut Builder, xs: &[f64], depth: f64, rng: &mut ChaCha8Rng) -> Vec<DVec2> {
    let rooms = xs.len() - 1;
    let total = xs[rooms];
    let mut route = vec![DVec2::new(0.9, rng.random_range(0.9..depth - 0.9))];
    for i in 1..rooms {
        let x = xs[i];
        let door = rng.random_range(0.85..1.0);
        let yc = rng.random_range(0.5 + door * 0.5..depth - 0.5 - door * 0.5);
        b.wall(
            vec![DVec2::new(x, 0.0), DVec2::new(x, yc - door * 0.5)],
            0.1,
            "drywall",
        );
        b.wall(
            vec![DVec2::new(x, yc + door * 0.5), DVec2::new(x, depth)],
            0.1,
            "drywall",
        );
        // A detour inside the room before heading for the door.
        if rng.random_bool(0.6) && xs[i] - xs[i - 1] > 3.5 {
            route.push(DVec2::new(
                rng.random_range(xs[i - 1] + 1.2..xs[i] - 1.2),
                rng.random_range(0.9..depth - 0.9),
            ));
        }
        route.push(DVec2::new(x - 0.7, yc));
        route.push(DVec2::new(x + 0.7, yc));
    }
    route.push(DVec2::new(
        rng.random_range(xs[rooms - 1] + 1.0..total - 0.9),
        rng.random_range(0.9..depth - 0.9),
    ));
    route
}

/// Fourteen tries at furniture in the room between `x0` and `x1`: against the south or north
/// wall or free-standing, tables with chairs.
fn furnish(b: &mut Builder, x0: f64, x1: f64, depth: f64, rng: &mut ChaCha8Rng) {
    for _ in 0..14 {
        let kind = rng.random_range(0..6);
        let (size, mat) = match kind {
            0 => (
                DVec2::new(rng.random_range(1.6..2.2), rng.random_range(0.8..0.95)),
                "fabric",
            ), // sofa
            1 => (
                DVec2::new(rng.random_range(1.4..1.8), rng.random_range(1.9..2.1)),
                "fabric",
            ), // bed
            2 => (
                DVec2::new(rng.random_range(0.9..1.6), rng.random_range(0.5..0.6)),
                "wood",
            ), // wardrobe
            3 => (
                DVec2::new(rng.random_range(0.8..1.4), rng.random_range(0.6..0.9)),
                "wood",
            ), // table
            4 => (
                DVec2::new(rng.random_range(0.9..1.6), rng.random_range(0.35..0.45)),
                "wood",
            ), // TV stand / shelf
            _ => (DVec2::splat(rng.random_range(0.3..0.6)), "plastic"), // plant (circle, diameter)
        };
        // Against the south or north wall, or free-standing.
        let placement = rng.random_range(0..3);
        let cx =
            rng.random_range(x0 + size.x * 0.5..(x1 - size.x * 0.5).max(x0 + size.x * 0.5 + 0.01));
        let cy = match placement {
            0 => 0.1 + size.y * 0.5 + 0.02,
            1 => depth - 0.1 - size.y * 0.5 - 0.02,
            _ => rng.random_range(
                0.3 + size.y * 0.5..(depth - 0.3 - size.y * 0.5).max(0.31 + size.y * 0.5),
            ),
        };
        let c = DVec2::new(cx, cy);
        let shape = if kind == 5 {
            Shape::Circle {
                center: c,
                radius_m: size.x * 0.5,
            }
        } else {
            Shape::Box {
                center: c,
                size_m: size,
                angle_rad: 0.0,
            }
        };
        if b.add_if_clear(shape, mat) && kind == 3 {
            // Chairs around a table.
            for off in [
                DVec2::new(0.0, size.y * 0.5 + 0.3),
                DVec2::new(0.0, -size.y * 0.5 - 0.3),
            ] {
                let chair = c + off;
                let inside = chair.x > x0 + 0.25
                    && chair.x < x1 - 0.25
                    && chair.y > 0.35
                    && chair.y < depth - 0.35;
                if inside && rng.random_bool(0.6) {
                    b.add_if_clear(
                        Shape::Circle {
                            center: chair,
                            radius_m: 0.22,
                        },
                        "wood",
                    );
                }
            }
        }
    }
}
