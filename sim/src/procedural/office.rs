//! Offices: an open-plan room, an aisle loop around it (sometimes with a cross aisle), desk
//! clusters with chairs in the middle, pillars, and cabinets, shelves and plants on the walls.

use super::{Builder, Kind, wall_material};
use crate::world::{Shape, World};
use glam::DVec2;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

pub(super) fn generate(rng: &mut ChaCha8Rng) -> Option<World> {
    let w = rng.random_range(8.0..16.0);
    let h = rng.random_range(6.0..12.0);
    let aisle = rng.random_range(0.9..1.4);
    let mut b = Builder::new();
    let corners = [
        DVec2::new(0.0, 0.0),
        DVec2::new(w, 0.0),
        DVec2::new(w, h),
        DVec2::new(0.0, h),
    ];
    perimeter(&mut b, &corners, rng);
    b.route = aisle_route(w, h, aisle, rng);
    // Desk clusters on a grid inside the loop.
    let inner_lo = DVec2::splat(aisle + 0.5);
    let inner_hi = DVec2::new(w - aisle - 0.5, h - aisle - 0.5);
    desk_clusters(&mut b, inner_lo, inner_hi, rng);
    // Furniture against the walls, in the band outside the aisle.
    let band = aisle - super::PATH_CLEARANCE_M - 0.08;
    for k in 0..4 {
        furniture_along(&mut b, corners[k], corners[(k + 1) % 4], band, rng);
    }

    // People at their desks or walking across the room.
    for _ in 0..rng.random_range(0..3) {
        let a = DVec2::new(
            rng.random_range(inner_lo.x..inner_hi.x),
            rng.random_range(inner_lo.y..inner_hi.y),
        );
        let c = a + DVec2::from_angle(rng.random_range(0.0..std::f64::consts::TAU))
            * rng.random_range(0.5..2.5);
        b.add_pacer(a, c, rng.random_range(0.4..1.2), rng);
    }

    let speed = rng.random_range(0.4..0.8);
    b.finish(Kind::Office, speed)
}

/// The four walls, with a run of windows along one of them (70 % of rooms).
fn perimeter(b: &mut Builder, corners: &[DVec2; 4], rng: &mut ChaCha8Rng) {
    let material = wall_material(rng);
    let window_wall = rng.random_range(0..4);
    for k in 0..4 {
        let (a, c) = (corners[k], corners[(k + 1) % 4]);
        if k == window_wall && rng.random_bool(0.7) {
            let g0 = a + (c - a) * 0.25;
            let g1 = a + (c - a) * 0.75;
            b.wall(vec![a, g0], 0.15, material);
            b.wall(vec![g0, g1], 0.04, "glass");
            b.wall(vec![g1, c], 0.15, material);
        } else {
            b.wall(vec![a, c], 0.15, material);
        }
    }
}

/// The aisle loop of a `w × h` room, entered at a random corner in a random direction, and
/// sometimes a cross aisle through the middle after it.
fn aisle_route(w: f64, h: f64, aisle: f64, rng: &mut ChaCha8Rng) -> Vec<DVec2> {
    let mut lap = vec![
        DVec2::new(aisle, aisle),
        DVec2::new(w - aisle, aisle),
        DVec2::new(w - aisle, h - aisle),
        DVec2::new(aisle, h - aisle),
    ];
    if rng.random_bool(0.5) {
        lap.reverse();
    }
    lap.rotate_left(rng.random_range(0..4));
    let mut route = lap.clone();
    route.push(lap[0]);
    // Pull the final point short of the start so the robot stops cleanly.
    let n = route.len();
    let back = (route[n - 2] - route[n - 1]).normalize();
    route[n - 1] += back * 0.6;
    if rng.random_bool(0.4) {
        let mid_y = h * 0.5;
        let end = route[n - 1];
        let x0 = if end.x < w * 0.5 { aisle } else { w - aisle };
        route.push(DVec2::new(x0, mid_y));
        route.push(DVec2::new(w - x0, mid_y));
    }
    route
}

/// Desks with chairs (or now and then a pillar) on a grid between `lo` and `hi`.
fn desk_clusters(b: &mut Builder, lo: DVec2, hi: DVec2, rng: &mut ChaCha8Rng) {
    let desk = DVec2::new(rng.random_range(1.2..2.0), rng.random_range(0.7..0.9));
    let pitch = DVec2::new(
        desk.x + rng.random_range(0.7..1.4),
        desk.y + rng.random_range(1.2..2.0),
    );
    let mut y = lo.y + desk.y * 0.5 + 0.4;
    while y + desk.y * 0.5 < hi.y + 0.3 {
        let mut x = lo.x + desk.x * 0.5;
        while x + desk.x * 0.5 < hi.x {
            if rng.random_bool(0.85) {
                let c = DVec2::new(x, y);
                let desk_mat = if rng.random_bool(0.8) {
                    "wood"
                } else {
                    "metal"
                };
                let desk_shape = Shape::Box {
                    center: c,
                    size_m: desk,
                    angle_rad: 0.0,
                };
                if b.add_if_clear(desk_shape, desk_mat) {
                    for side in [-1.0, 1.0] {
                        if rng.random_bool(0.7) {
                            let off = DVec2::new(
                                rng.random_range(-0.4..0.4) * desk.x,
                                side * (desk.y * 0.5 + 0.35),
                            );
                            let chair = Shape::Circle {
                                center: c + off,
                                radius_m: 0.25,
                            };
                            b.add_if_clear(chair, "fabric");
                        }
                    }
                }
            } else if rng.random_bool(0.5) {
                let pillar = Shape::Box {
                    center: DVec2::new(x, y),
                    size_m: DVec2::splat(0.4),
                    angle_rad: 0.0,
                };
                b.add_if_clear(pillar, "concrete");
            }
            x += pitch.x;
        }
        y += pitch.y;
    }
}

/// Cabinets and plants against the wall from `a` to `c`, within `band` of it.
fn furniture_along(b: &mut Builder, a: DVec2, c: DVec2, band: f64, rng: &mut ChaCha8Rng) {
    let along = (c - a).normalize();
    let inward = along.perp();
    let len = a.distance(c);
    let mut s = rng.random_range(0.3..1.5);
    while s < len - 0.5 {
        let base = a + along * s;
        let angle = along.y.atan2(along.x);
        match rng.random_range(0..3) {
            0 if band > 0.25 => {
                let d = rng.random_range(0.25..band.min(0.6));
                let wdt = rng.random_range(0.6..1.8);
                let mat = ["wood", "metal", "plastic"][rng.random_range(0..3)];
                let cabinet = Shape::Box {
                    center: base + inward * (0.08 + d * 0.5 + 0.01),
                    size_m: DVec2::new(wdt, d),
                    angle_rad: angle,
                };
                b.add_if_clear(cabinet, mat);
            }
            1 => {
                let r: f64 = rng.random_range(0.12..0.25);
                let r = r.min(band * 0.5).max(0.08);
                let plant = Shape::Circle {
                    center: base + inward * (0.08 + r + 0.02),
                    radius_m: r,
                };
                b.add_if_clear(plant, "plastic");
            }
            _ => {}
        }
        s += rng.random_range(0.8..3.0);
    }
}
