//! Buildings: one floor of an office building, 48–60 rooms. Two corridors run the floor's
//! length, each lined with rooms on both sides (a "double-loaded" plan, the common layout of
//! office and university floors); corridors at both ends join them into a loop. Every room
//! opens onto its corridor through a door; some have glass fronts (meeting rooms), rooms on
//! the outside walls have windows. The route laps the corridor loop and looks into a few
//! rooms on the way; desks, cabinets and plants furnish the rooms, bins and plants stand in
//! the corridors.
//!
//! These worlds exist so that large-world cost is measured on a realistic layout: hundreds
//! of walls, most of them hidden from the robot behind others.

use super::{Builder, Kind};
use crate::world::{Shape, World};
use glam::DVec2;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

/// Thickness of the outer walls, metres (reinforced concrete).
const OUTER_THICKNESS_M: f64 = 0.25;
/// Thickness of the walls between rooms and along the corridors, metres (stud drywall).
const PARTITION_THICKNESS_M: f64 = 0.12;
/// Thickness of a glass front or window, metres.
const GLASS_THICKNESS_M: f64 = 0.04;
/// How far inside a room the route passes its door before turning, metres.
const DOOR_APPROACH_M: f64 = 0.7;

/// One row of rooms between two long walls: its rooms' edges along x and which side its
/// corridor is on.
struct Row {
    /// Room edges along x, west to east; room `i` spans `xs[i]..xs[i + 1]`.
    xs: Vec<f64>,
    /// y of the wall along the corridor (with the doors).
    front_y: f64,
    /// y of the wall at the back (the outer wall, or the wall shared with the next row).
    back_y: f64,
    /// Each room's door centre along x.
    doors_x: Vec<f64>,
}

impl Row {
    /// +1 if the room lies north of its corridor wall, −1 if south.
    fn inward(&self) -> f64 {
        (self.back_y - self.front_y).signum()
    }
}

pub(super) fn generate(rng: &mut ChaCha8Rng) -> Option<World> {
    let corridor = rng.random_range(1.8..2.4);
    let depth = rng.random_range(4.0..5.5);
    let length = rng.random_range(50.0..58.0);
    // South to north: rooms, corridor 0, rooms, rooms (back to back), corridor 1, rooms.
    let x0 = corridor;
    let x1 = corridor + length;
    let width = x1 + corridor;
    let corridor_y = [depth + corridor * 0.5, 3.0 * depth + corridor * 1.5];
    let height = 4.0 * depth + 2.0 * corridor;
    let fronts = [
        (depth, 0.0),
        (depth + corridor, 2.0 * depth + corridor),
        (3.0 * depth + corridor, 2.0 * depth + corridor),
        (3.0 * depth + 2.0 * corridor, height),
    ];
    let mut b = Builder::new();
    let mut rows = Vec::new();
    for (front_y, back_y) in fronts {
        let xs = room_edges(x0, x1, rng);
        let doors_x = xs
            .windows(2)
            .map(|w| {
                let door = rng.random_range(0.95..1.15);
                rng.random_range(w[0] + 0.3 + door * 0.5..w[1] - 0.3 - door * 0.5)
            })
            .collect();
        rows.push(Row {
            xs,
            front_y,
            back_y,
            doors_x,
        });
    }

    outer_walls(&mut b, width, height, &rows, rng);
    // The wall the two middle rows share.
    let spine = if rng.random_bool(0.5) {
        "concrete"
    } else {
        "drywall"
    };
    b.wall(
        vec![
            DVec2::new(x0, rows[1].back_y),
            DVec2::new(x1, rows[1].back_y),
        ],
        PARTITION_THICKNESS_M,
        spine,
    );
    for row in &rows {
        room_walls(&mut b, row, rng);
    }

    b.route = route(
        &rows,
        corridor_y,
        [corridor * 0.5, width - corridor * 0.5],
        rng,
    );
    for row in &rows {
        for i in 0..row.xs.len() - 1 {
            furnish(&mut b, row, i, rng);
        }
    }
    corridor_clutter(&mut b, x0, x1, corridor_y, corridor, rng);

    // People walking across a few rooms.
    for _ in 0..rng.random_range(2..6) {
        let row = &rows[rng.random_range(0..rows.len())];
        let i = rng.random_range(0..row.xs.len() - 1);
        let x = rng.random_range(row.xs[i] + 0.6..row.xs[i + 1] - 0.6);
        let inward = row.inward();
        let a = DVec2::new(x, row.front_y + inward * 0.8);
        let c = DVec2::new(x, row.back_y - inward * 0.8);
        b.add_pacer(a, c, rng.random_range(0.4..1.0), rng);
    }

    let speed = rng.random_range(0.6..0.9);
    b.finish(Kind::Building, speed)
}

/// The edges of 12–15 rooms between `x0` and `x1`, each 0.75–1.25 times the mean width.
fn room_edges(x0: f64, x1: f64, rng: &mut ChaCha8Rng) -> Vec<f64> {
    let rooms = rng.random_range(12..=15usize);
    let weights: Vec<f64> = (0..rooms).map(|_| rng.random_range(0.75..1.25)).collect();
    let total: f64 = weights.iter().sum();
    let mut xs = vec![x0];
    let mut x = x0;
    for w in &weights[..rooms - 1] {
        x += (x1 - x0) * w / total;
        xs.push(x);
    }
    xs.push(x1);
    xs
}

/// The outer walls: concrete, with a window in 40 % of the rooms along them.
fn outer_walls(b: &mut Builder, width: f64, height: f64, rows: &[Row], rng: &mut ChaCha8Rng) {
    let corner = |x: f64, y: f64| DVec2::new(x, y);
    for x in [0.0, width] {
        b.wall(
            vec![corner(x, 0.0), corner(x, height)],
            OUTER_THICKNESS_M,
            "concrete",
        );
    }
    for (row, y) in [(&rows[0], 0.0), (&rows[3], height)] {
        // The ends in front of the corridors at both ends of the floor.
        b.wall(
            vec![corner(0.0, y), corner(row.xs[0], y)],
            OUTER_THICKNESS_M,
            "concrete",
        );
        b.wall(
            vec![corner(row.xs[row.xs.len() - 1], y), corner(width, y)],
            OUTER_THICKNESS_M,
            "concrete",
        );
        for w in row.xs.windows(2) {
            let (a, c) = (corner(w[0], y), corner(w[1], y));
            if rng.random_bool(0.4) {
                let g0 = a + (c - a) * 0.25;
                let g1 = a + (c - a) * 0.75;
                b.wall(vec![a, g0], OUTER_THICKNESS_M, "concrete");
                b.wall(vec![g0, g1], GLASS_THICKNESS_M, "glass");
                b.wall(vec![g1, c], OUTER_THICKNESS_M, "concrete");
            } else {
                b.wall(vec![a, c], OUTER_THICKNESS_M, "concrete");
            }
        }
    }
}

/// A row's partitions (each room's west wall, and the last room's east wall) and its
/// corridor wall, broken by each room's door; a fifth of the rooms have glass fronts.
fn room_walls(b: &mut Builder, row: &Row, rng: &mut ChaCha8Rng) {
    for &x in &row.xs {
        b.wall(
            vec![DVec2::new(x, row.front_y), DVec2::new(x, row.back_y)],
            PARTITION_THICKNESS_M,
            "drywall",
        );
    }
    for (w, &door_x) in row.xs.windows(2).zip(&row.doors_x) {
        let door = rng.random_range(0.95..1.15);
        let (material, thickness) = if rng.random_bool(0.2) {
            ("glass", GLASS_THICKNESS_M)
        } else {
            ("drywall", PARTITION_THICKNESS_M)
        };
        let y = row.front_y;
        b.wall(
            vec![DVec2::new(w[0], y), DVec2::new(door_x - door * 0.5, y)],
            thickness,
            material,
        );
        b.wall(
            vec![DVec2::new(door_x + door * 0.5, y), DVec2::new(w[1], y)],
            thickness,
            material,
        );
    }
}

/// The route: one lap of the corridor loop in a random direction from the south corridor's
/// west end, looking into 5–9 rooms on the way (in through the door, across the room, out).
fn route(rows: &[Row], corridor_y: [f64; 2], end_x: [f64; 2], rng: &mut ChaCha8Rng) -> Vec<DVec2> {
    let [west, east] = end_x;
    let [south, north] = corridor_y;
    let start = DVec2::new(rows[0].xs[0] + 1.0, south);
    // The loop's legs; the long ones carry room visits (corridor 0 serves rows 0 and 1,
    // corridor 1 rows 2 and 3).
    let mut legs: Vec<(DVec2, DVec2, Option<[usize; 2]>)> = vec![
        (start, DVec2::new(east, south), Some([0, 1])),
        (DVec2::new(east, south), DVec2::new(east, north), None),
        (
            DVec2::new(east, north),
            DVec2::new(west, north),
            Some([2, 3]),
        ),
        (DVec2::new(west, north), DVec2::new(west, south), None),
        (DVec2::new(west, south), start, Some([0, 1])),
    ];
    if rng.random_bool(0.5) {
        legs.reverse();
        for leg in &mut legs {
            std::mem::swap(&mut leg.0, &mut leg.1);
        }
    }
    let visit_p = rng.random_range(5.0..9.0) / 52.0;
    let mut route = vec![legs[0].0];
    for (a, c, served) in legs {
        if let Some(served) = served {
            // Rooms whose doors lie on this leg, in the order the robot passes them.
            let (lo, hi) = (a.x.min(c.x), a.x.max(c.x));
            let mut doors: Vec<(f64, usize, usize)> = served
                .iter()
                .flat_map(|&r| {
                    rows[r]
                        .doors_x
                        .iter()
                        .enumerate()
                        .map(move |(i, &x)| (x, r, i))
                })
                .filter(|&(x, _, _)| x > lo + 0.8 && x < hi - 0.8)
                .collect();
            doors.sort_by(|p, q| p.0.total_cmp(&q.0));
            if c.x < a.x {
                doors.reverse();
            }
            for (door_x, r, i) in doors {
                if rng.random_bool(visit_p) {
                    visit_room(&mut route, &rows[r], i, door_x, a.y, c.x > a.x);
                }
            }
        }
        route.push(c);
    }
    // Stop short of the start so the lap ends cleanly.
    let n = route.len();
    let back = (route[n - 2] - route[n - 1]).normalize();
    route[n - 1] += back * 0.6;
    route
}

/// In through room `i`'s door from the corridor at `corridor_y`, across the room at half its
/// depth in the direction of travel, and back out.
fn visit_room(
    route: &mut Vec<DVec2>,
    row: &Row,
    i: usize,
    door_x: f64,
    corridor_y: f64,
    eastward: bool,
) {
    let inward = row.inward();
    let inside = DVec2::new(door_x, row.front_y + inward * DOOR_APPROACH_M);
    let centre_x = 0.5 * (row.xs[i] + row.xs[i + 1]);
    let half = (0.5 * (row.xs[i + 1] - row.xs[i]) - 1.0).clamp(0.0, 0.8);
    let mid_y = 0.5 * (row.front_y + row.back_y);
    let (first, second) = if eastward {
        (centre_x - half, centre_x + half)
    } else {
        (centre_x + half, centre_x - half)
    };
    let in_front = DVec2::new(door_x, corridor_y);
    route.extend([
        in_front,
        inside,
        DVec2::new(first, mid_y),
        DVec2::new(second, mid_y),
        inside,
        in_front,
    ]);
}

/// Ten tries at furniture in room `i` of `row`: desks and cabinets against its walls,
/// a table with chairs in larger rooms, plants in corners.
fn furnish(b: &mut Builder, row: &Row, i: usize, rng: &mut ChaCha8Rng) {
    let margin = PARTITION_THICKNESS_M * 0.5 + 0.02;
    let lo = DVec2::new(
        row.xs[i] + margin,
        row.front_y.min(row.back_y) + OUTER_THICKNESS_M * 0.5 + 0.02,
    );
    let hi = DVec2::new(
        row.xs[i + 1] - margin,
        row.front_y.max(row.back_y) - OUTER_THICKNESS_M * 0.5 - 0.02,
    );
    for _ in 0..10 {
        let kind = rng.random_range(0..4);
        let (size, material) = match kind {
            0 => (
                DVec2::new(rng.random_range(1.2..1.8), rng.random_range(0.6..0.8)),
                "wood",
            ), // desk
            1 => (
                DVec2::new(rng.random_range(0.8..1.6), rng.random_range(0.4..0.6)),
                "metal",
            ), // cabinet
            2 => (
                DVec2::new(rng.random_range(1.4..2.4), rng.random_range(0.9..1.2)),
                "wood",
            ), // meeting table
            _ => (DVec2::splat(rng.random_range(0.3..0.5)), "plastic"), // plant
        };
        // Against the back wall, against a side wall (turned), or free-standing.
        let turned = rng.random_bool(0.3);
        let size = if turned {
            DVec2::new(size.y, size.x)
        } else {
            size
        };
        let span = hi - lo - size;
        if span.x <= 0.0 || span.y <= 0.0 {
            continue;
        }
        let mut c = lo
            + size * 0.5
            + DVec2::new(rng.random_range(0.0..span.x), rng.random_range(0.0..span.y));
        match rng.random_range(0..3) {
            0 => {
                c.y = if row.inward() > 0.0 {
                    hi.y - size.y * 0.5
                } else {
                    lo.y + size.y * 0.5
                }
            }
            1 => {
                c.x = if rng.random_bool(0.5) {
                    lo.x + size.x * 0.5
                } else {
                    hi.x - size.x * 0.5
                }
            }
            _ => {}
        }
        let shape = if kind == 3 {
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
        if b.add_if_clear(shape, material) && kind == 2 {
            for side in [-1.0, 1.0] {
                for along in [-0.3, 0.3] {
                    let (long, short) = if turned {
                        (size.y, size.x)
                    } else {
                        (size.x, size.y)
                    };
                    let offset = DVec2::new(along * long, side * (short * 0.5 + 0.3));
                    let offset = if turned {
                        DVec2::new(offset.y, offset.x)
                    } else {
                        offset
                    };
                    let chair = c + offset;
                    let inside = chair.cmpgt(lo + 0.25).all() && chair.cmplt(hi - 0.25).all();
                    if inside && rng.random_bool(0.7) {
                        b.add_if_clear(
                            Shape::Circle {
                                center: chair,
                                radius_m: 0.22,
                            },
                            "fabric",
                        );
                    }
                }
            }
        }
    }
}

/// Bins and plants against the corridor walls, where they leave the route clear.
fn corridor_clutter(
    b: &mut Builder,
    x0: f64,
    x1: f64,
    corridor_y: [f64; 2],
    corridor: f64,
    rng: &mut ChaCha8Rng,
) {
    for y in corridor_y {
        let mut x = x0 + rng.random_range(1.0..4.0);
        while x < x1 - 1.0 {
            let radius_m = rng.random_range(0.15..0.22);
            let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            let offset = corridor * 0.5 - PARTITION_THICKNESS_M * 0.5 - radius_m - 0.02;
            let material = if rng.random_bool(0.5) {
                "plastic"
            } else {
                "metal"
            };
            b.add_if_clear(
                Shape::Circle {
                    center: DVec2::new(x, y + side * offset),
                    radius_m,
                },
                material,
            );
            x += rng.random_range(3.0..9.0);
        }
    }
}
