//! Small exact planar predicates used by world validation and the procedural generators.
//!
//! Segment intersection uses the orientation test of Cormen et al., *Introduction to
//! Algorithms*, §33.1; distances are the usual clamped projections.

use glam::DVec2;

/// The signed doubled area of the triangle (a, b, c): > 0 counter-clockwise.
pub fn orient(a: DVec2, b: DVec2, c: DVec2) -> f64 {
    (b - a).perp_dot(c - a)
}

/// Whether the closed segments [a, b] and [c, d] share a point.
pub fn segments_intersect(a: DVec2, b: DVec2, c: DVec2, d: DVec2) -> bool {
    let d1 = orient(c, d, a);
    let d2 = orient(c, d, b);
    let d3 = orient(a, b, c);
    let d4 = orient(a, b, d);
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
    {
        return true;
    }
    let on = |p: DVec2, q: DVec2, r: DVec2, o: f64| {
        o == 0.0
            && r.x >= p.x.min(q.x)
            && r.x <= p.x.max(q.x)
            && r.y >= p.y.min(q.y)
            && r.y <= p.y.max(q.y)
    };
    on(c, d, a, d1) || on(c, d, b, d2) || on(a, b, c, d3) || on(a, b, d, d4)
}

/// Distance from point `p` to the segment [a, b].
pub fn point_segment_distance(p: DVec2, a: DVec2, b: DVec2) -> f64 {
    let ab = b - a;
    let len2 = ab.length_squared();
    if len2 == 0.0 {
        return p.distance(a);
    }
    let s = ((p - a).dot(ab) / len2).clamp(0.0, 1.0);
    p.distance(a + ab * s)
}

/// Distance between the segments [a, b] and [c, d] (0 when they cross).
pub fn segment_segment_distance(a: DVec2, b: DVec2, c: DVec2, d: DVec2) -> f64 {
    if segments_intersect(a, b, c, d) {
        return 0.0;
    }
    point_segment_distance(a, c, d)
        .min(point_segment_distance(b, c, d))
        .min(point_segment_distance(c, a, b))
        .min(point_segment_distance(d, a, b))
}

/// A pair of non-adjacent edges of the closed polygon that touch, if any: the first in
/// order for a small polygon, some pair for a large one (found by a sweep).
///
/// Edge `i` joins vertex `i` to vertex `i + 1 (mod n)`.
pub fn polygon_self_intersection(points: &[DVec2]) -> Option<(usize, usize)> {
    let n = points.len();
    let edges: Vec<(DVec2, DVec2)> = (0..n).map(|i| (points[i], points[(i + 1) % n])).collect();
    touching_pair(&edges, |i, j| j == i + 1 || (i == 0 && j == n - 1))
}

/// A pair of non-adjacent segments of the polyline that touch, if any (the first in order
/// for a small polyline). A closed polyline (last point equal to the first) may touch at
/// that point.
pub fn polyline_self_intersection(points: &[DVec2]) -> Option<(usize, usize)> {
    let n = points.len();
    let closed = n > 3 && points[0] == points[n - 1];
    let segments: Vec<(DVec2, DVec2)> = points.windows(2).map(|w| (w[0], w[1])).collect();
    touching_pair(&segments, |i, j| {
        j == i + 1 || (closed && i == 0 && j == n - 2)
    })
}

/// Below this many segments every pair is tried in order, so the pair reported is the first.
const SWEEP_FROM: usize = 64;

/// Some pair `(i, j)`, `i < j`, of `segments` that touch and that `adjacent` does not
/// exempt. Small sets try every pair in order; larger ones sweep the segments by their
/// lowest x and try only pairs whose x and y extents overlap, so a wall or contour of many
/// short segments costs about n log n, not n² (segments spanning the whole width of the set
/// still meet every other one).
fn touching_pair(
    segments: &[(DVec2, DVec2)],
    adjacent: impl Fn(usize, usize) -> bool,
) -> Option<(usize, usize)> {
    let n = segments.len();
    let touch = |i: usize, j: usize| {
        let ((a, b), (c, d)) = (segments[i], segments[j]);
        !adjacent(i, j) && segments_intersect(a, b, c, d)
    };
    if n < SWEEP_FROM {
        for i in 0..n {
            for j in (i + 1)..n {
                if touch(i, j) {
                    return Some((i, j));
                }
            }
        }
        return None;
    }
    let lo = |k: usize| segments[k].0.min(segments[k].1);
    let hi = |k: usize| segments[k].0.max(segments[k].1);
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_unstable_by(|&p, &q| lo(p).x.total_cmp(&lo(q).x));
    for (k, &p) in order.iter().enumerate() {
        let (p_lo, p_hi) = (lo(p), hi(p));
        for &q in &order[k + 1..] {
            let q_lo = lo(q);
            if q_lo.x > p_hi.x {
                break;
            }
            if q_lo.y > p_hi.y || hi(q).y < p_lo.y {
                continue;
            }
            let (i, j) = (p.min(q), p.max(q));
            if touch(i, j) {
                return Some((i, j));
            }
        }
    }
    None
}

/// The signed area of a closed polygon (> 0 counter-clockwise), shoelace formula.
pub fn polygon_area(points: &[DVec2]) -> f64 {
    let n = points.len();
    (0..n)
        .map(|i| points[i].perp_dot(points[(i + 1) % n]))
        .sum::<f64>()
        * 0.5
}

/// Whether `p` lies strictly inside the closed polygon (even-odd rule).
pub fn point_in_polygon(p: DVec2, points: &[DVec2]) -> bool {
    let n = points.len();
    let mut inside = false;
    let mut j = n - 1;
    for i in 0..n {
        let (a, b) = (points[i], points[j]);
        if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// Distance from `p` to the boundary of the closed polygon.
pub fn point_polygon_boundary_distance(p: DVec2, points: &[DVec2]) -> f64 {
    let n = points.len();
    (0..n)
        .map(|i| point_segment_distance(p, points[i], points[(i + 1) % n]))
        .fold(f64::INFINITY, f64::min)
}

/// The four corners of a rectangle, counter-clockwise.
pub fn rectangle_corners(center: DVec2, size: DVec2, angle_rad: f64) -> [DVec2; 4] {
    let rot = DVec2::from_angle(angle_rad);
    let h = size * 0.5;
    [
        DVec2::new(-h.x, -h.y),
        DVec2::new(h.x, -h.y),
        DVec2::new(h.x, h.y),
        DVec2::new(-h.x, h.y),
    ]
    .map(|c| center + rot.rotate(c))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f64, y: f64) -> DVec2 {
        DVec2::new(x, y)
    }

    #[test]
    fn crossing_and_touching_segments_intersect() {
        assert!(segments_intersect(
            v(0., 0.),
            v(2., 2.),
            v(0., 2.),
            v(2., 0.)
        ));
        assert!(segments_intersect(
            v(0., 0.),
            v(1., 0.),
            v(1., 0.),
            v(1., 1.)
        ));
        assert!(!segments_intersect(
            v(0., 0.),
            v(1., 0.),
            v(0., 1.),
            v(1., 1.)
        ));
        assert!(!segments_intersect(
            v(0., 0.),
            v(1., 0.),
            v(2., 0.),
            v(3., 0.)
        ));
    }

    #[test]
    fn bow_tie_is_self_intersecting_and_square_is_not() {
        let bow = [v(0., 0.), v(1., 1.), v(1., 0.), v(0., 1.)];
        assert_eq!(polygon_self_intersection(&bow), Some((0, 2)));
        let square = [v(0., 0.), v(1., 0.), v(1., 1.), v(0., 1.)];
        assert_eq!(polygon_self_intersection(&square), None);
        assert!((polygon_area(&square) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn distances_are_euclidean() {
        assert!((point_segment_distance(v(0., 1.), v(-1., 0.), v(1., 0.)) - 1.0).abs() < 1e-12);
        assert!((point_segment_distance(v(3., 4.), v(-1., 0.), v(0., 0.)) - 5.0).abs() < 1e-12);
        let d = segment_segment_distance(v(0., 0.), v(1., 0.), v(0., 2.), v(1., 2.));
        assert!((d - 2.0).abs() < 1e-12);
    }

    #[test]
    fn point_in_polygon_even_odd() {
        let square = [v(0., 0.), v(2., 0.), v(2., 2.), v(0., 2.)];
        assert!(point_in_polygon(v(1., 1.), &square));
        assert!(!point_in_polygon(v(3., 1.), &square));
    }

    #[test]
    fn the_sweep_finds_a_crossing_exactly_when_some_pair_crosses() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let brute = |pts: &[DVec2]| {
            let n = pts.len();
            (0..n - 1).any(|i| {
                ((i + 2)..n - 1).any(|j| segments_intersect(pts[i], pts[i + 1], pts[j], pts[j + 1]))
            })
        };
        let (mut crossing, mut clear) = (0, 0);
        for _ in 0..300 {
            // A random walk: short steps make clear polylines, long ones crossing ones.
            let n = rng.random_range(64..300);
            let step = rng.random_range(0.05..3.0);
            let mut p = DVec2::ZERO;
            let pts: Vec<DVec2> = (0..n)
                .map(|k| {
                    p += DVec2::new(
                        1.0 + rng.random_range(-0.5..0.5) * step * (k % 3) as f64,
                        rng.random_range(-step..step),
                    );
                    p
                })
                .collect();
            let found = polyline_self_intersection(&pts);
            assert_eq!(found.is_some(), brute(&pts));
            if let Some((i, j)) = found {
                assert!(j > i + 1);
                assert!(segments_intersect(pts[i], pts[i + 1], pts[j], pts[j + 1]));
                crossing += 1;
            } else {
                clear += 1;
            }
        }
        assert!(
            crossing > 30 && clear > 30,
            "{crossing} crossing, {clear} clear"
        );
        // A closed square traced by many points is not a crossing; a long zigzag wall of
        // 200,000 points is checked (the pairwise test would try 2·10¹⁰ pairs).
        let side = 100;
        let mut square: Vec<DVec2> = Vec::new();
        for (from, to) in [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]
            .iter()
            .zip([(1.0, 0.0), (1.0, 1.0), (0.0, 1.0), (0.0, 0.0)])
        {
            let (a, b) = (DVec2::from(*from), DVec2::from(to));
            square.extend((0..side).map(|k| a + (b - a) * (k as f64 / side as f64)));
        }
        square.push(DVec2::ZERO);
        assert_eq!(polyline_self_intersection(&square), None);
        assert!(polygon_self_intersection(&square[..square.len() - 1]).is_none());
        let zigzag: Vec<DVec2> = (0..200_000)
            .map(|k| DVec2::new(k as f64 * 0.01, if k % 2 == 0 { 0.0 } else { 0.02 }))
            .collect();
        assert_eq!(polyline_self_intersection(&zigzag), None);
    }
}
