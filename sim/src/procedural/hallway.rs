//! Hallways: a Manhattan corridor of 1–4 legs, doorways into rooms or door niches, glass
//! sections, and clutter (bins, cabinets, pillars, radiators) along the walls.

use super::{Builder, Kind, far_from_polyline, wall_material};
use crate::geometry::{polyline_self_intersection, segment_segment_distance};
use crate::world::{Shape, World};
use glam::DVec2;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

const WALL_T: f64 = 0.1;

/// One straight side of the corridor: from `a` to `b`, `out` pointing away from the corridor.
struct Side {
    a: DVec2,
    b: DVec2,
    out: DVec2,
}

pub(super) fn generate(rng: &mut ChaCha8Rng) -> Option<World> {
    let width = rng.random_range(1.6..3.2);
    let half = width * 0.5;
    let centre = centre_line(width, rng)?;
    let normals: Vec<DVec2> = centre
        .windows(2)
        .map(|w| (w[1] - w[0]).normalize().perp())
        .collect();
    let offset = |sign: f64| -> Vec<DVec2> {
        let n = centre.len();
        (0..n)
            .map(|j| {
                let off = if j == 0 {
                    normals[0]
                } else if j == n - 1 {
                    normals[n - 2]
                } else {
                    normals[j - 1] + normals[j]
                };
                centre[j] + off * (half * sign)
            })
            .collect()
    };
    let left = offset(1.0);
    let right = offset(-1.0);
    if polyline_self_intersection(&left).is_some() || polyline_self_intersection(&right).is_some() {
        return None;
    }

    let mut b = Builder::new();
    let first_dir = (centre[1] - centre[0]).normalize();
    let last_dir = (centre[centre.len() - 1] - centre[centre.len() - 2]).normalize();
    b.route = centre.clone();
    b.route[0] += first_dir * 0.8;
    let n = b.route.len();
    b.route[n - 1] -= last_dir * 0.8;

    let material = wall_material(rng);
    let end_material = if rng.random_bool(0.5) {
        "concrete"
    } else {
        material
    };
    b.wall(vec![left[0], right[0]], WALL_T, end_material);
    b.wall(vec![*left.last()?, *right.last()?], WALL_T, end_material);

    let mut sides = Vec::new();
    for (line, sign) in [(&left, 1.0), (&right, -1.0)] {
        for (k, w) in line.windows(2).enumerate() {
            sides.push(Side {
                a: w[0],
                b: w[1],
                out: normals[k] * sign,
            });
        }
    }
    let corridor = Corridor {
        centre: &centre,
        half,
    };
    let mut rooms: Vec<(DVec2, DVec2)> = Vec::new();
    for side in &sides {
        walls_of_side(&mut b, side, &corridor, &mut rooms, material, rng);
    }
    for side in &sides {
        clutter_along(&mut b, side, rng);
    }

    // People pacing along wide corridors, beside the robot's lane.
    if width > 2.5 {
        pacers(&mut b, &centre, &normals, half, rng);
    }

    let speed = rng.random_range(0.4..0.8);
    b.finish(Kind::Hallway, speed)
}

/// Now and then per leg, a person pacing along it to one side of the robot's lane.
fn pacers(b: &mut Builder, centre: &[DVec2], normals: &[DVec2], half: f64, rng: &mut ChaCha8Rng) {
    for k in 0..centre.len() - 1 {
        if rng.random_bool(0.5) {
            let (a, c) = (centre[k], centre[k + 1]);
            let along = (c - a).normalize();
            let side = normals[k] * (half - 0.35) * if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            let speed = rng.random_range(0.6..1.3);
            b.add_pacer(a + along * 1.0 + side, c - along * 1.0 + side, speed, rng);
        }
    }
}

/// The corridor's centre line: 1–4 legs joined by ±90° turns, or `None` when two legs that
/// do not meet come too close for both corridors and their walls.
fn centre_line(width: f64, rng: &mut ChaCha8Rng) -> Option<Vec<DVec2>> {
    let legs = rng.random_range(1..=4usize);
    let mut centre = vec![DVec2::ZERO];
    let mut dir = DVec2::X;
    for i in 0..legs {
        let len = if i == 0 {
            rng.random_range(8.0..16.0)
        } else {
            rng.random_range(width + 3.0..12.0)
        };
        let last = *centre.last()?;
        centre.push(last + dir * len);
        dir = if rng.random_bool(0.5) {
            dir.perp()
        } else {
            -dir.perp()
        };
    }
    for i in 0..centre.len() - 1 {
        for j in i + 2..centre.len() - 1 {
            let d = segment_segment_distance(centre[i], centre[i + 1], centre[j], centre[j + 1]);
            if d < width + 1.5 {
                return None;
            }
        }
    }
    Some(centre)
}

/// The corridor a room must stay clear of: its centre line and half width.
struct Corridor<'a> {
    centre: &'a [DVec2],
    half: f64,
}

impl Corridor<'_> {
    /// Whether the quadrilateral `corners` (and its centre) stays clear of the corridor.
    fn clear_of(&self, corners: &[DVec2; 4]) -> bool {
        let (centre, half) = (self.centre, self.half);
        corners
            .iter()
            .chain(&[(corners[0] + corners[2]) * 0.5])
            .all(|&c| far_from_polyline(c, centre, half + 0.1))
            && [
                (corners[0], corners[1]),
                (corners[1], corners[2]),
                (corners[2], corners[3]),
                (corners[3], corners[0]),
            ]
            .iter()
            .all(|&(u, v)| {
                centre
                    .windows(2)
                    .all(|w| segment_segment_distance(u, v, w[0], w[1]) > half + 0.1)
            })
    }
}

/// One side of the corridor: doorways cut at random, each opening into a room (clear of the
/// corridor and of `rooms`) with a piece of furniture, or closed by a door in a niche, or
/// left out; then the wall pieces between the doorways kept.
fn walls_of_side(
    b: &mut Builder,
    side: &Side,
    corridor: &Corridor<'_>,
    rooms: &mut Vec<(DVec2, DVec2)>,
    material: &str,
    rng: &mut ChaCha8Rng,
) {
    let along = (side.b - side.a).normalize();
    let len = side.a.distance(side.b);
    let cuts = doorway_cuts(len, rng);
    let p = |t: f64| side.a + along * t;
    let mut kept = Vec::new();
    for &(s0, s1) in &cuts {
        let depth = rng.random_range(1.8..3.5);
        let extra = (rng.random_range(0.3..1.5), rng.random_range(0.3..1.5));
        let lo = (s0 - extra.0).max(0.3);
        let hi = (s1 + extra.1).min(len - 0.3);
        let corners = [
            p(lo) + side.out * 0.15,
            p(hi) + side.out * 0.15,
            p(hi) + side.out * depth,
            p(lo) + side.out * depth,
        ];
        let (mut lo_b, mut hi_b) = (corners[0], corners[0]);
        for c in corners {
            lo_b = lo_b.min(c);
            hi_b = hi_b.max(c);
        }
        let clear_of_rooms = rooms.iter().all(|(a, bb)| {
            lo_b.x > bb.x + 0.2 || hi_b.x < a.x - 0.2 || lo_b.y > bb.y + 0.2 || hi_b.y < a.y - 0.2
        });
        if corridor.clear_of(&corners) && clear_of_rooms {
            rooms.push((lo_b, hi_b));
            b.wall(
                vec![
                    p(lo),
                    p(lo) + side.out * depth,
                    p(hi) + side.out * depth,
                    p(hi),
                ],
                WALL_T,
                material,
            );
            furniture_in_room(b, side, lo, hi, depth, rng);
            kept.push((s0, s1));
        } else if rng.random_bool(0.5) {
            // A closed door in a shallow niche.
            let depth = 0.25;
            b.wall(
                vec![
                    p(s0),
                    p(s0) + side.out * depth,
                    p(s1) + side.out * depth,
                    p(s1),
                ],
                0.06,
                "wood",
            );
            kept.push((s0, s1));
        }
    }
    let mut from = 0.0;
    for &(s0, s1) in &kept {
        push_wall_piece(b, side, from, s0, material, rng);
        from = s1;
    }
    push_wall_piece(b, side, from, len, material, rng);
}

/// A piece of furniture against the far wall of the room between `lo` and `hi` along `side`,
/// `depth` deep.
fn furniture_in_room(
    b: &mut Builder,
    side: &Side,
    lo: f64,
    hi: f64,
    depth: f64,
    rng: &mut ChaCha8Rng,
) {
    let along = (side.b - side.a).normalize();
    let fw = rng.random_range(0.6..(hi - lo).clamp(0.61, 2.0));
    let fd = rng.random_range(0.4..0.8);
    let mid = (lo + hi) * 0.5;
    let centre_f = side.a + along * mid + side.out * (depth - 0.05 - fd * 0.5);
    let angle = along.y.atan2(along.x);
    let mat = ["wood", "metal", "fabric"][rng.random_range(0..3)];
    b.add_if_clear(
        Shape::Box {
            center: centre_f,
            size_m: DVec2::new(fw, fd),
            angle_rad: angle,
        },
        mat,
    );
}

/// Doorways along a wall of length `len`: (start, end) distances, 0.8–1.2 m wide, 1.5–4 m
/// apart, none within 1.2 m of the ends.
fn doorway_cuts(len: f64, rng: &mut ChaCha8Rng) -> Vec<(f64, f64)> {
    let mut cuts: Vec<(f64, f64)> = Vec::new();
    let mut s = rng.random_range(1.2..3.0);
    while s + 1.2 + 1.2 < len {
        if rng.random_bool(0.45) {
            let door = rng.random_range(0.8..1.2);
            cuts.push((s, s + door));
            s += door;
        }
        s += rng.random_range(1.5..4.0);
    }
    cuts
}

/// Bins, cabinets, pillars and radiators against one side of the corridor, 1–4 m apart.
fn clutter_along(b: &mut Builder, side: &Side, rng: &mut ChaCha8Rng) {
    let along = (side.b - side.a).normalize();
    let len = side.a.distance(side.b);
    let mut s = rng.random_range(0.5..2.0);
    while s < len - 0.5 {
        let base = side.a + along * s;
        let inward = -side.out;
        let angle = along.y.atan2(along.x);
        let (shape, material) = match rng.random_range(0..4) {
            0 => {
                let r = rng.random_range(0.1..0.2);
                let center = base + inward * (WALL_T * 0.5 + r + 0.02);
                (
                    Shape::Circle {
                        center,
                        radius_m: r,
                    },
                    "metal",
                )
            }
            1 => {
                let d = rng.random_range(0.25..0.5);
                let w = rng.random_range(0.5..1.2);
                let shape = Shape::Box {
                    center: base + inward * (WALL_T * 0.5 + d * 0.5 + 0.01),
                    size_m: DVec2::new(w, d),
                    angle_rad: angle,
                };
                (
                    shape,
                    if rng.random_bool(0.5) {
                        "metal"
                    } else {
                        "wood"
                    },
                )
            }
            2 => {
                let r = rng.random_range(0.1..0.18);
                let center = base + inward * (WALL_T * 0.5 + r * 0.5);
                (
                    Shape::Circle {
                        center,
                        radius_m: r,
                    },
                    "concrete",
                )
            }
            _ => {
                let w = rng.random_range(0.6..1.2);
                let shape = Shape::Box {
                    center: base + inward * (WALL_T * 0.5 + 0.08),
                    size_m: DVec2::new(w, 0.12),
                    angle_rad: angle,
                };
                (shape, "metal")
            }
        };
        b.add_if_clear(shape, material);
        s += rng.random_range(1.0..4.0);
    }
}

/// A straight wall piece of the side from `s0` to `s1`, sometimes glass.
fn push_wall_piece(
    b: &mut Builder,
    side: &Side,
    s0: f64,
    s1: f64,
    material: &str,
    rng: &mut ChaCha8Rng,
) {
    if s1 - s0 < 0.05 {
        return;
    }
    let along = (side.b - side.a).normalize();
    let p = |t: f64| side.a + along * t;
    if s1 - s0 > 3.0 && rng.random_bool(0.15) {
        // A glass panel in the middle of the piece.
        let g0 = s0 + (s1 - s0) * 0.3;
        let g1 = s0 + (s1 - s0) * 0.7;
        b.wall(vec![p(s0), p(g0)], WALL_T, material);
        b.wall(vec![p(g0), p(g1)], 0.03, "glass");
        b.wall(vec![p(g1), p(s1)], WALL_T, material);
    } else {
        b.wall(vec![p(s0), p(s1)], WALL_T, material);
    }
}
