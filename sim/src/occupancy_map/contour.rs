//! Contours of the occupied cells: marching squares, then Douglas–Peucker simplification.
//!
//! Coordinates are in cells: cell (i, j) spans [i, i+1] × [j, j+1]. Marching squares samples
//! the cell centres, so a contour crosses between an occupied and a free centre at the middle
//! of their shared edge: along a straight run of cells it lies on the cells' boundary, and at a
//! convex corner it cuts the corner cell diagonally (at most 0.35 cell off the corner). Where
//! two occupied cells touch only diagonally, the contour joins them (8-connected walls), so a
//! wall rasterised along a diagonal stays closed to rays.

use crate::geometry::{point_segment_distance, polygon_area, polygon_self_intersection};
use glam::DVec2;
use std::collections::HashMap;

/// Where a contour crosses between two neighbouring cell centres: `(i, j, vertical)`. The
/// horizontal crossing `(i, j, false)` lies between centres (i, j) and (i+1, j); the vertical
/// one `(i, j, true)` between (i, j) and (i, j+1). Indices may be -1 (the empty border).
type Crossing = (i64, i64, bool);

fn crossing_point((i, j, vertical): Crossing) -> DVec2 {
    if vertical {
        DVec2::new(i as f64 + 0.5, j as f64 + 1.0)
    } else {
        DVec2::new(i as f64 + 1.0, j as f64 + 0.5)
    }
}

/// The closed contours around the cells where `occupied(i, j)` holds, for i < width and
/// j < height (every cell outside is free). Each contour has the occupied side on its left
/// (counter-clockwise around a blob, clockwise around a hole in one), does not repeat its
/// first vertex, and is simple; contours are in the order their first cell is met row by row.
pub fn trace(width: usize, height: usize, occupied: impl Fn(i64, i64) -> bool) -> Vec<Vec<DVec2>> {
    let (w, h) = (width as i64, height as i64);
    let occ = |i: i64, j: i64| i >= 0 && j >= 0 && i < w && j < h && occupied(i, j);
    let mut next: HashMap<Crossing, Crossing> = HashMap::new();
    let mut order: Vec<Crossing> = Vec::new();
    for j in -1..h {
        for i in -1..w {
            // Corners counter-clockwise from the lower left; edge k runs from corner k to k+1.
            let corner = [occ(i, j), occ(i + 1, j), occ(i + 1, j + 1), occ(i, j + 1)];
            if corner.iter().all(|&c| c) || corner.iter().all(|&c| !c) {
                continue;
            }
            let edge = [
                (i, j, false),
                (i + 1, j, true),
                (i, j + 1, false),
                (i, j, true),
            ];
            let leaving = |k: usize| corner[k] && !corner[(k + 1) % 4];
            let entering = |k: usize| !corner[k] && corner[(k + 1) % 4];
            for k in (0..4).filter(|&k| leaving(k)) {
                // The next entering edge counter-clockwise: in a saddle this joins the two
                // occupied corners.
                let to = (1..4)
                    .map(|d| (k + d) % 4)
                    .find(|&m| entering(m))
                    .unwrap_or_else(|| unreachable!("a leaving edge has an entering partner"));
                next.insert(edge[k], edge[to]);
                order.push(edge[k]);
            }
        }
    }
    let mut contours = Vec::new();
    for start in order {
        let Some(mut at) = next.remove(&start) else {
            continue;
        };
        let mut contour = vec![crossing_point(start)];
        while at != start {
            contour.push(crossing_point(at));
            at = next
                .remove(&at)
                .unwrap_or_else(|| unreachable!("every crossing continues its contour"));
        }
        contours.push(contour);
    }
    contours
}

/// `contour` with every vertex dropped that lies within `tolerance` of the simplified line
/// (Douglas–Peucker on the closed ring, anchored at its first vertex and the vertex farthest
/// from it). Exactly collinear vertices go at any tolerance.
fn douglas_peucker(contour: &[DVec2], tolerance: f64) -> Vec<DVec2> {
    let n = contour.len();
    if n < 4 {
        return contour.to_vec();
    }
    let far = (1..n)
        .max_by(|&a, &b| {
            let (da, db) = (
                contour[a].distance(contour[0]),
                contour[b].distance(contour[0]),
            );
            da.total_cmp(&db)
        })
        .unwrap_or(n / 2);
    let mut keep = vec![false; n];
    keep[0] = true;
    keep[far] = true;
    // Spans (from, to) of ring indices, `to` possibly n (= vertex 0).
    let mut spans = vec![(0, far), (far, n)];
    while let Some((from, to)) = spans.pop() {
        let (a, b) = (contour[from], contour[to % n]);
        let worst = (from + 1..to)
            .map(|k| (k, point_segment_distance(contour[k], a, b)))
            .max_by(|x, y| x.1.total_cmp(&y.1));
        if let Some((k, d)) = worst
            && (d > tolerance || (d > 0.0 && tolerance == 0.0))
        {
            keep[k] = true;
            spans.push((from, k));
            spans.push((k, to));
        }
    }
    contour
        .iter()
        .zip(keep)
        .filter_map(|(&p, k)| k.then_some(p))
        .collect()
}

/// `contour` simplified to within `tolerance` (cells) where that keeps it simple with at least
/// three vertices and, around free space (a clockwise ring), at least half the space; else at
/// half, a quarter of it, and at last with only collinear vertices dropped (always simple:
/// the traced contour is). A narrow room or corridor thus keeps its floor, where a thin wall
/// may thin to a line.
pub fn simplify(contour: &[DVec2], tolerance: f64) -> Vec<DVec2> {
    let traced_area = polygon_area(contour);
    for t in [tolerance, tolerance * 0.5, tolerance * 0.25] {
        let s = douglas_peucker(contour, t);
        let keeps_free_space = traced_area >= 0.0 || polygon_area(&s) <= 0.5 * traced_area;
        if s.len() >= 3 && polygon_self_intersection(&s).is_none() && keeps_free_space {
            return s;
        }
    }
    douglas_peucker(contour, 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(rows: &[&str]) -> (usize, usize, impl Fn(i64, i64) -> bool) {
        let h = rows.len();
        let w = rows[0].len();
        let cells: Vec<Vec<bool>> = rows
            .iter()
            .rev()
            .map(|r| r.bytes().map(|b| b == b'#').collect())
            .collect();
        (w, h, move |i: i64, j: i64| cells[j as usize][i as usize])
    }

    #[test]
    fn a_block_gives_one_counter_clockwise_contour_on_its_boundary() {
        let (w, h, occ) = grid(&["....", ".##.", ".##.", "...."]);
        let contours = trace(w, h, occ);
        assert_eq!(contours.len(), 1);
        let c = simplify(&contours[0], 0.0);
        // Corners cut by half a cell: an octagon around the 2×2 block [1, 3]².
        assert_eq!(c.len(), 8, "{c:?}");
        assert!(polygon_area(&c) > 0.0, "counter-clockwise around a blob");
        assert!((polygon_area(&c) - (4.0 - 4.0 * 0.125)).abs() < 1e-12);
        for p in &c {
            assert!(p.x >= 1.0 && p.x <= 3.0 && p.y >= 1.0 && p.y <= 3.0, "{p}");
        }
    }

    #[test]
    fn a_ring_gives_an_outer_and_a_clockwise_inner_contour() {
        let (w, h, occ) = grid(&["#####", "#...#", "#...#", "#####"]);
        let contours = trace(w, h, occ);
        assert_eq!(contours.len(), 2);
        let areas: Vec<f64> = contours.iter().map(|c| polygon_area(c)).collect();
        assert!(areas.iter().any(|&a| a > 0.0) && areas.iter().any(|&a| a < 0.0));
        // The hole's contour runs on the inner faces of the ring, x in [1, 4], y in [1, 3].
        let hole = &contours[areas.iter().position(|&a| a < 0.0).expect("a hole")];
        assert!(
            hole.iter()
                .all(|p| (1.0..=4.0).contains(&p.x) && (1.0..=3.0).contains(&p.y))
        );
    }

    #[test]
    fn cells_touching_at_a_corner_make_one_wall_and_a_diagonal_simplifies_to_a_quad() {
        let (w, h, occ) = grid(&["...#", "..#.", ".#..", "#..."]);
        let contours = trace(w, h, occ);
        assert_eq!(contours.len(), 1, "diagonal neighbours join");
        let s = simplify(&contours[0], 0.5);
        assert!(s.len() <= 6, "{s:?}");
        assert!(polygon_self_intersection(&s).is_none());
        // Every traced vertex stays within the tolerance of the simplified ring.
        for p in &contours[0] {
            let d = (0..s.len())
                .map(|k| point_segment_distance(*p, s[k], s[(k + 1) % s.len()]))
                .fold(f64::INFINITY, f64::min);
            assert!(d <= 0.5 + 1e-12, "{p} is {d} off");
        }
    }

    #[test]
    fn simplification_falls_back_rather_than_cross_itself() {
        // A thin comb: a coarse tolerance would fold its teeth onto each other.
        let (w, h, occ) = grid(&["#.#.#.#", "#.#.#.#", "#######"]);
        let contours = trace(w, h, occ);
        assert_eq!(contours.len(), 1);
        for t in [0.0, 0.5, 1.0, 3.0] {
            let s = simplify(&contours[0], t);
            assert!(
                s.len() >= 3 && polygon_self_intersection(&s).is_none(),
                "t = {t}"
            );
        }
    }

    #[test]
    fn a_narrow_room_keeps_its_floor_at_a_coarse_tolerance() {
        // Free cells two wide inside a wall: at one cell's tolerance the room's ring could
        // fold to a line down its middle.
        let (w, h, occ) = grid(&["##########", "#........#", "#........#", "##########"]);
        let contours = trace(w, h, occ);
        let room = contours
            .iter()
            .find(|c| polygon_area(c) < 0.0)
            .expect("the room's clockwise ring");
        let traced = polygon_area(room);
        for t in [0.5, 1.0, 2.0] {
            let s = simplify(room, t);
            assert!(polygon_area(&s) <= 0.5 * traced, "t = {t}: {s:?}");
        }
        // A wall alone may thin: the block's ring simplifies at the tolerance asked.
        let (w, h, occ) = grid(&["##########", "##########"]);
        let block = &trace(w, h, occ)[0];
        assert!(simplify(block, 1.0).len() < block.len());
    }
}
