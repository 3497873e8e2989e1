//! Lines of sight among a world's faces: a uniform grid over them, the faces near a point,
//! and which faces a point sees.
//!
//! A sensor that finds its echoes by pairing a scatterer with every mirror would do work
//! that grows with the world; with these queries it pairs only the faces it can reach, so
//! its work follows its view.

use crate::geometry::{point_segment_distance, segment_segment_distance};
use crate::surfaces::Face;
use glam::DVec2;

/// Cells per face at most: the grid's memory stays linear in the faces however far apart
/// they lie.
const CELLS_PER_FACE: f64 = 4.0;

/// The finest cell, metres: about a room's clutter per cell.
const MIN_CELL_M: f64 = 1.0;

/// How far past a cell a face still counts as in it, metres: a line through a cell corner
/// finds the faces of all four cells.
const CELL_SLACK_M: f64 = 1e-6;

/// The first radius tried by [`FaceGrid::sight_radius`], metres; it doubles from there.
const FIRST_SIGHT_M: f64 = 4.0;

/// A uniform grid over faces: each cell lists the faces that pass within a micrometre of it.
/// At most four cells a face, each face listed in every cell it crosses.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FaceGrid {
    origin: DVec2,
    cell_m: f64,
    width: usize,
    height: usize,
    /// Faces of cell `k` (row-major) are `items[starts[k]..starts[k + 1]]`.
    starts: Vec<u32>,
    items: Vec<u32>,
    /// How many faces it was built over.
    faces: usize,
}

impl FaceGrid {
    /// The grid over `faces`.
    pub fn new(faces: &[Face]) -> Self {
        let Some((lo, hi)) = bounds(faces) else {
            return FaceGrid::default();
        };
        let size = (hi - lo).max(DVec2::splat(MIN_CELL_M));
        let cell_m = (size.x * size.y / (CELLS_PER_FACE * faces.len() as f64))
            .sqrt()
            .max(MIN_CELL_M);
        let mut grid = FaceGrid {
            origin: lo,
            cell_m,
            width: (size.x / cell_m).floor() as usize + 1,
            height: (size.y / cell_m).floor() as usize + 1,
            starts: Vec::new(),
            items: Vec::new(),
            faces: faces.len(),
        };
        let mut pairs: Vec<(u32, u32)> = Vec::new();
        for (i, f) in faces.iter().enumerate() {
            grid.cells_of_segment(f.a, f.b, CELL_SLACK_M, |k| pairs.push((k as u32, i as u32)));
        }
        pairs.sort_unstable();
        pairs.dedup();
        let mut starts = vec![0u32; grid.width * grid.height + 1];
        for &(k, _) in &pairs {
            starts[k as usize + 1] += 1;
        }
        for k in 1..starts.len() {
            starts[k] += starts[k - 1];
        }
        grid.starts = starts;
        grid.items = pairs.into_iter().map(|(_, i)| i).collect();
        grid
    }

    /// Whether it indexes exactly `faces` (by count: a grid is built once per face list).
    fn covers(&self, faces: &[Face]) -> bool {
        self.faces == faces.len()
    }

    fn cell_of(&self, p: DVec2) -> (i64, i64) {
        let q = (p - self.origin) / self.cell_m;
        (q.x.floor() as i64, q.y.floor() as i64)
    }

    fn cell(&self, cx: i64, cy: i64) -> Option<usize> {
        (cx >= 0 && cy >= 0 && (cx as usize) < self.width && (cy as usize) < self.height)
            .then(|| cy as usize * self.width + cx as usize)
    }

    fn faces_in(&self, k: usize) -> &[u32] {
        &self.items[self.starts[k] as usize..self.starts[k + 1] as usize]
    }

    /// Every cell the segment passes within `e` metres of, column by column.
    fn cells_of_segment(&self, a: DVec2, b: DVec2, e: f64, mut f: impl FnMut(usize)) {
        let (x_lo, x_hi) = (a.x.min(b.x) - e, a.x.max(b.x) + e);
        let (c0, _) = self.cell_of(DVec2::new(x_lo, a.y));
        let (c1, _) = self.cell_of(DVec2::new(x_hi, a.y));
        let y_at = |x: f64| {
            if (b.x - a.x).abs() < 1e-12 {
                (a.y.min(b.y), a.y.max(b.y))
            } else {
                let t = ((x - a.x) / (b.x - a.x)).clamp(0.0, 1.0);
                let y = a.y + (b.y - a.y) * t;
                (y, y)
            }
        };
        for cx in c0..=c1 {
            let left = (self.origin.x + cx as f64 * self.cell_m).max(x_lo);
            let right = (self.origin.x + (cx + 1) as f64 * self.cell_m).min(x_hi);
            // The segment's y over the column widened by `e` each side, so that a steep
            // segment's cells reach `e` from it across the column's edges too.
            let (l0, l1) = y_at(left - e);
            let (r0, r1) = y_at(right + e);
            let (y_lo, y_hi) = (l0.min(r0) - e, l1.max(r1) + e);
            let (_, r_lo) = self.cell_of(DVec2::new(left, y_lo));
            let (_, r_hi) = self.cell_of(DVec2::new(left, y_hi));
            for cy in r_lo..=r_hi {
                if let Some(k) = self.cell(cx, cy) {
                    f(k);
                }
            }
        }
    }

    /// The cells of the square about `p` of half-side `radius_m`.
    fn cells_near(&self, p: DVec2, radius_m: f64) -> impl Iterator<Item = usize> + '_ {
        let (x0, y0) = self.cell_of(p - DVec2::splat(radius_m));
        let (x1, y1) = self.cell_of(p + DVec2::splat(radius_m));
        let (x0, x1) = (x0.max(0), x1.min(self.width as i64 - 1));
        (y0.max(0)..=y1.min(self.height as i64 - 1))
            .flat_map(move |cy| (x0..=x1).map(move |cx| cy as usize * self.width + cx as usize))
    }

    /// The indices of the faces within `radius_m` of `p`, ascending.
    fn within(&self, faces: &[Face], p: DVec2, radius_m: f64) -> Vec<usize> {
        let mut out: Vec<usize> = self
            .cells_near(p, radius_m)
            .flat_map(|k| self.faces_in(k).iter().map(|&i| i as usize))
            .collect();
        out.sort_unstable();
        out.dedup();
        out.retain(|&i| point_segment_distance(p, faces[i].a, faces[i].b) <= radius_m);
        out
    }

    /// Distance along the ray from `p` in unit direction `dir` to the first face it meets,
    /// or `max_m` if none within it (Amanatides & Woo's cell walk).
    #[cfg(test)]
    fn first_hit(&self, faces: &[Face], p: DVec2, dir: DVec2, max_m: f64) -> f64 {
        self.first_face(faces, p, dir, max_m).0
    }

    /// The distance along the ray from `p` in unit direction `dir` to the first face it
    /// meets, and that face; `max_m` and none if none within it (Amanatides & Woo's cell walk).
    fn first_face(&self, faces: &[Face], p: DVec2, dir: DVec2, max_m: f64) -> (f64, Option<usize>) {
        let (mut cx, mut cy) = self.cell_of(p);
        let step = |d: f64| if d > 0.0 { 1 } else { -1 };
        let (sx, sy) = (step(dir.x), step(dir.y));
        let boundary = |c: i64, s: i64, o: f64| o + (c + i64::from(s > 0)) as f64 * self.cell_m;
        let next = |c: i64, s: i64, o: f64, pc: f64, d: f64| {
            if d.abs() < 1e-300 {
                f64::INFINITY
            } else {
                (boundary(c, s, o) - pc) / d
            }
        };
        let mut t_x = next(cx, sx, self.origin.x, p.x, dir.x);
        let mut t_y = next(cy, sy, self.origin.y, p.y, dir.y);
        let (dt_x, dt_y) = (self.cell_m / dir.x.abs(), self.cell_m / dir.y.abs());
        let mut best = (max_m, None);
        loop {
            let t_exit = t_x.min(t_y);
            if let Some(k) = self.cell(cx, cy) {
                for &i in self.faces_in(k) {
                    let f = &faces[i as usize];
                    if let Some(t) = ray_segment(p, dir, f.a, f.b)
                        && t < best.0
                    {
                        best = (t, Some(i as usize));
                    }
                }
            }
            // Every face met later in the walk is met past this cell.
            if best.0 <= t_exit || t_exit > max_m {
                return best;
            }
            let leaving = (cx < 0 && sx < 0)
                || (cy < 0 && sy < 0)
                || (cx >= self.width as i64 && sx > 0)
                || (cy >= self.height as i64 && sy > 0);
            if leaving {
                return best;
            }
            if t_x < t_y {
                cx += sx;
                t_x += dt_x;
            } else {
                cy += sy;
                t_y += dt_y;
            }
        }
    }

    /// How far any line of sight from `p` runs before some face stops it, metres, if that is
    /// less than `cap_m`; `None` if the faces within `cap_m` leave the view open.
    #[cfg(test)]
    fn sight_radius(&self, faces: &[Face], p: DVec2, cap_m: f64) -> Option<f64> {
        self.view(faces, p, cap_m, false).map(|v| v.sight_m)
    }

    /// What `p` sees when the faces close its view within `cap_m`.
    ///
    /// Between two consecutive critical bearings — the ends of the faces (clipped to the
    /// radius tried) and the points where faces cross — one face is nearest, found by a walk
    /// along the interval's middle bearing; its distance along the bearing (d / cos) is
    /// largest at the interval's ends, so the sight's supremum is the largest of those. The
    /// radius tried doubles from [`FIRST_SIGHT_M`]; an interval closed within one radius is
    /// closed for good (a face farther out cannot be nearer), so each larger radius revisits
    /// only the sectors still open, split by the critical bearings that fall inside them.
    /// Only faces stop sight here: posts, people and wall ends let it through, so a sensor's
    /// true sight is never longer.
    ///
    /// With `open_at_cap`, a view still open at `cap_m` is returned too, marked open, with the
    /// nearest faces of the bearings that are closed within it.
    fn view(&self, faces: &[Face], p: DVec2, cap_m: f64, open_at_cap: bool) -> Option<View> {
        let mut view = View {
            sight_m: 0.0,
            nearest: Vec::new(),
            open: false,
        };
        let mut radius_m = FIRST_SIGHT_M.min(cap_m);
        // The sectors still open; `None`: the whole circle, not yet looked at.
        let mut open: Option<Vec<Sector>> = None;
        loop {
            let still_open = self.close_sectors(faces, p, radius_m, open.as_deref(), &mut view);
            if still_open.is_empty() {
                break;
            }
            if radius_m >= cap_m {
                if !open_at_cap {
                    return None;
                }
                view.open = true;
                break;
            }
            open = Some(still_open);
            radius_m = (2.0 * radius_m).min(cap_m);
        }
        view.nearest.sort_unstable();
        view.nearest.dedup();
        Some(view)
    }

    /// Looks along the bearings of `sectors` (every bearing if `None`) as far as `radius_m`:
    /// adds to `view` the nearest face of each interval between critical bearings, and
    /// returns the intervals not closed within the radius, in angular order.
    fn close_sectors(
        &self,
        faces: &[Face],
        p: DVec2,
        radius_m: f64,
        sectors: Option<&[Sector]>,
        view: &mut View,
    ) -> Vec<Sector> {
        let bearings = self.critical_bearings(faces, p, radius_m);
        // The intervals to look along: between consecutive critical bearings around the
        // circle, or inside each open sector between its ends and the bearings within it.
        let mut intervals: Vec<Sector> = Vec::new();
        match sectors {
            None => {
                if bearings.is_empty() {
                    // No face within the radius: open all round.
                    return vec![Sector::FULL];
                }
                let n = bearings.len();
                for k in 0..n {
                    let (to, u_to) = if k + 1 < n {
                        bearings[k + 1]
                    } else {
                        (bearings[0].0 + std::f64::consts::TAU, bearings[0].1)
                    };
                    intervals.push(Sector::between(bearings[k], (to, u_to)));
                }
            }
            Some(sectors) => {
                for s in sectors {
                    let mut last = (s.from, s.u_from);
                    for &(a, u) in s.inside(&bearings) {
                        intervals.push(Sector::between(last, (a, u)));
                        last = (a, u);
                    }
                    for &(a, u) in s.inside_wrapped(&bearings) {
                        let a = a + std::f64::consts::TAU;
                        intervals.push(Sector::between(last, (a, u)));
                        last = (a, u);
                    }
                    intervals.push(Sector::between(last, (s.to, s.u_to)));
                }
            }
        }
        let open_m = radius_m * (1.0 - 1e-12);
        let mut still_open = Vec::new();
        for interval in intervals {
            let (_, face) = self.first_face(faces, p, interval.middle(), radius_m);
            let Some(face) = face else {
                // Nothing within the radius along the whole interval.
                still_open.push(interval);
                continue;
            };
            let f = &faces[face];
            let mut reach_m: f64 = 0.0;
            for end in [interval.u_from, interval.u_to] {
                reach_m = reach_m.max(ray_line(p, end, f.a, f.b).unwrap_or(f64::INFINITY));
            }
            view.nearest.push(face);
            if reach_m >= open_m {
                // The face reaches the radius at an end of the interval: the nearest along
                // its middle, but the interval is not closed within the radius.
                still_open.push(interval);
            } else {
                view.sight_m = view.sight_m.max(reach_m);
            }
        }
        still_open
    }

    /// The critical bearings within `radius_m` of `p` — the ends of the faces clipped to the
    /// disc, and the points where faces cross — as angle and unit vector, by angle.
    fn critical_bearings(&self, faces: &[Face], p: DVec2, radius_m: f64) -> Vec<(f64, DVec2)> {
        let mut bearings: Vec<(f64, DVec2)> = Vec::new();
        let mut bear = |q: DVec2| {
            if let Some(u) = (q - p).try_normalize() {
                bearings.push((u.to_angle(), u));
            }
        };
        for i in self.within(faces, p, radius_m) {
            let f = &faces[i];
            let (a, b) = clip_to_disc(f.a, f.b, p, radius_m);
            bear(a);
            bear(b);
        }
        for k in self.cells_near(p, radius_m) {
            let here = self.faces_in(k);
            for (m, &i) in here.iter().enumerate() {
                for &j in &here[m + 1..] {
                    let (f, g) = (&faces[i as usize], &faces[j as usize]);
                    if let Some(x) = segment_crossing(f.a, f.b, g.a, g.b)
                        && x.distance(p) < radius_m
                    {
                        bear(x);
                    }
                }
            }
        }
        bearings.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
        bearings
    }

    /// The faces a line of sight from `p` might reach within `slack_m` of where it ends,
    /// ascending. A point of a face at most `slack_m` past where a line of sight ends lies
    /// within `slack_m` of the face nearest along that bearing ([`FaceGrid::view`]). Where the
    /// view is still open at `cap_m`, a line of sight along an open bearing leaves the disc,
    /// so every face reaching within `slack_m` of beyond it is in too.
    fn in_sight(&self, faces: &[Face], p: DVec2, cap_m: f64, slack_m: f64) -> Vec<usize> {
        let Some(view) = self.view(faces, p, cap_m, true) else {
            unreachable!("a view open at the cap is returned")
        };
        let mut out = view.nearest.clone();
        if view.open {
            let reach_m = cap_m - slack_m;
            out.extend(
                (0..faces.len())
                    .filter(|&i| faces[i].a.distance(p).max(faces[i].b.distance(p)) >= reach_m),
            );
        }
        for &i in &view.nearest {
            let f = &faces[i];
            self.cells_of_segment(f.a, f.b, slack_m, |k| {
                out.extend(self.faces_in(k).iter().map(|&j| j as usize).filter(|&j| {
                    segment_segment_distance(f.a, f.b, faces[j].a, faces[j].b) <= slack_m
                }));
            });
        }
        out.sort_unstable();
        out.dedup();
        out
    }
}

/// An interval of bearings from `from` to `to` (radians, `from` in (−π, π], `to` above it
/// by at most a turn), with their unit vectors.
#[derive(Debug, Clone, Copy)]
struct Sector {
    from: f64,
    u_from: DVec2,
    to: f64,
    u_to: DVec2,
}

impl Sector {
    /// Every bearing.
    const FULL: Sector = Sector {
        from: -std::f64::consts::PI,
        u_from: DVec2::NEG_X,
        to: std::f64::consts::PI,
        u_to: DVec2::NEG_X,
    };

    fn between(from: (f64, DVec2), to: (f64, DVec2)) -> Sector {
        Sector {
            from: from.0,
            u_from: from.1,
            to: to.0,
            u_to: to.1,
        }
    }

    /// A bearing between the ends: the bisector, unless the interval is too wide for one.
    fn middle(&self) -> DVec2 {
        if self.to - self.from < 3.0 {
            (self.u_from + self.u_to).normalize()
        } else {
            DVec2::from_angle(0.5 * (self.from + self.to))
        }
    }

    /// The bearings (sorted by angle in (−π, π]) strictly inside, without wrapping.
    fn inside<'a>(&self, bearings: &'a [(f64, DVec2)]) -> &'a [(f64, DVec2)] {
        let lo = bearings.partition_point(|b| b.0 <= self.from);
        let hi = bearings.partition_point(|b| b.0 < self.to);
        &bearings[lo..hi.max(lo)]
    }

    /// The bearings strictly inside once a turn is added to them (a sector past +π; one
    /// that begins past +π has none [`Sector::inside`] finds).
    fn inside_wrapped<'a>(&self, bearings: &'a [(f64, DVec2)]) -> &'a [(f64, DVec2)] {
        let tau = std::f64::consts::TAU;
        if self.to <= std::f64::consts::PI {
            return &[];
        }
        let lo = bearings.partition_point(|b| b.0 + tau <= self.from);
        let hi = bearings.partition_point(|b| b.0 + tau < self.to);
        &bearings[lo..hi.max(lo)]
    }
}

/// What a point sees ([`FaceGrid::view`]).
struct View {
    /// The longest line of sight, metres.
    sight_m: f64,
    /// The faces nearest along some bearing, ascending.
    nearest: Vec<usize>,
    /// Some bearing sees no face within the radius.
    open: bool,
}

/// Where the ray from `p` in unit direction `dir` meets the line through `a` and `b`, as a
/// distance (`None` if parallel or behind).
fn ray_line(p: DVec2, dir: DVec2, a: DVec2, b: DVec2) -> Option<f64> {
    let e = b - a;
    let denom = dir.perp_dot(e);
    if denom.abs() < 1e-15 {
        return None;
    }
    let t = (a - p).perp_dot(e) / denom;
    (t >= 0.0).then_some(t)
}

/// The faces' bounding box.
fn bounds(faces: &[Face]) -> Option<(DVec2, DVec2)> {
    let mut it = faces.iter().flat_map(|f| [f.a, f.b]);
    let first = it.next()?;
    Some(it.fold((first, first), |(lo, hi), q| (lo.min(q), hi.max(q))))
}

/// Where the ray from `p` in unit direction `dir` meets the segment [a, b], as a distance.
fn ray_segment(p: DVec2, dir: DVec2, a: DVec2, b: DVec2) -> Option<f64> {
    let e = b - a;
    let denom = dir.perp_dot(e);
    if denom.abs() < 1e-15 {
        return None;
    }
    let w = a - p;
    let t = w.perp_dot(e) / denom;
    let s = w.perp_dot(dir) / denom;
    (t >= 0.0 && (0.0..=1.0).contains(&s)).then_some(t)
}

/// Where the segments [a, b] and [c, d] cross, if they do.
fn segment_crossing(a: DVec2, b: DVec2, c: DVec2, d: DVec2) -> Option<DVec2> {
    let (e, g) = (b - a, d - c);
    let denom = e.perp_dot(g);
    if denom.abs() < 1e-15 {
        return None;
    }
    let w = c - a;
    let t = w.perp_dot(g) / denom;
    let s = w.perp_dot(e) / denom;
    ((0.0..=1.0).contains(&t) && (0.0..=1.0).contains(&s)).then(|| a + e * t)
}

/// The part of [a, b] inside the disc of `radius_m` about `p`, as its two ends (the segment
/// must come within the radius).
fn clip_to_disc(a: DVec2, b: DVec2, p: DVec2, radius_m: f64) -> (DVec2, DVec2) {
    let d = b - a;
    let (fa, r2) = (a - p, radius_m * radius_m);
    let (qa, qb, qc) = (d.dot(d), 2.0 * fa.dot(d), fa.dot(fa) - r2);
    if qa < 1e-24 {
        return (a, b);
    }
    let root = (qb * qb - 4.0 * qa * qc).max(0.0).sqrt();
    let t0 = ((-qb - root) / (2.0 * qa)).clamp(0.0, 1.0);
    let t1 = ((-qb + root) / (2.0 * qa)).clamp(0.0, 1.0);
    (a + d * t0, a + d * t1)
}

/// The faces of `faces` within `radius_m` of `p`, ascending, through `grid` when it was
/// built over them, else by one pass over all.
pub(crate) fn faces_within(grid: &FaceGrid, faces: &[Face], p: DVec2, radius_m: f64) -> Vec<usize> {
    if grid.covers(faces) && !faces.is_empty() {
        grid.within(faces, p, radius_m)
    } else {
        (0..faces.len())
            .filter(|&i| point_segment_distance(p, faces[i].a, faces[i].b) <= radius_m)
            .collect()
    }
}

/// [`FaceGrid::in_sight`] when `grid` was built over `faces`; `None` (no bound) when not.
pub(crate) fn in_sight(
    grid: &FaceGrid,
    faces: &[Face],
    p: DVec2,
    cap_m: f64,
    slack_m: f64,
) -> Option<Vec<usize>> {
    (grid.covers(faces) && !faces.is_empty()).then(|| grid.in_sight(faces, p, cap_m, slack_m))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::MaterialId;
    use rand::{RngExt, SeedableRng};

    /// Both faces of `n` random sticks in a square of half-side `half_m`, inside a closed
    /// square room of half-side `half_m + 1`.
    fn cluttered_room(n: usize, half_m: f64, seed: u64) -> Vec<Face> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut segments = Vec::new();
        for _ in 0..n {
            let a = DVec2::new(
                rng.random_range(-half_m..half_m),
                rng.random_range(-half_m..half_m),
            );
            let b = a + DVec2::from_angle(rng.random_range(0.0..6.3)) * rng.random_range(0.3..2.0);
            segments.push((a, b));
        }
        let r = half_m + 1.0;
        let corners = [(-r, -r), (r, -r), (r, r), (-r, r)].map(|(x, y)| DVec2::new(x, y));
        for k in 0..4 {
            segments.push((corners[k], corners[(k + 1) % 4]));
        }
        segments
            .into_iter()
            .flat_map(|(a, b)| {
                let n = (b - a).normalize().perp();
                [1.0, -1.0].map(|side| Face {
                    a,
                    b,
                    normal: n * side,
                    material: MaterialId(0),
                })
            })
            .collect()
    }

    fn brute_first_hit(faces: &[Face], p: DVec2, dir: DVec2, max_m: f64) -> f64 {
        faces
            .iter()
            .filter_map(|f| ray_segment(p, dir, f.a, f.b))
            .fold(max_m, f64::min)
    }

    #[test]
    fn the_grid_finds_the_faces_and_first_hits_one_pass_finds() {
        let faces = cluttered_room(300, 12.0, 1);
        let grid = FaceGrid::new(&faces);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        for _ in 0..200 {
            let p = DVec2::new(rng.random_range(-16.0..16.0), rng.random_range(-16.0..16.0));
            let r = rng.random_range(0.1..9.0);
            let slow: Vec<usize> = (0..faces.len())
                .filter(|&i| point_segment_distance(p, faces[i].a, faces[i].b) <= r)
                .collect();
            assert_eq!(grid.within(&faces, p, r), slow);
            let dir = DVec2::from_angle(rng.random_range(0.0..6.3));
            let max_m = rng.random_range(1.0..40.0);
            let (fast, slow) = (
                grid.first_hit(&faces, p, dir, max_m),
                brute_first_hit(&faces, p, dir, max_m),
            );
            assert_eq!(fast, slow, "{p} {dir}");
        }
        // Axis-aligned rays along cell boundaries, and from outside the grid.
        for (p, dir) in [
            (DVec2::new(0.0, 0.0), DVec2::X),
            (DVec2::new(-13.0, 0.5), DVec2::Y),
            (DVec2::new(-40.0, 0.25), DVec2::X),
        ] {
            assert_eq!(
                grid.first_hit(&faces, p, dir, 60.0),
                brute_first_hit(&faces, p, dir, 60.0)
            );
        }
    }

    /// Each of 20,000 rays from `p` around the circle ends (one pass over all faces) on a
    /// face of `seen`.
    fn assert_rays_end_in(faces: &[Face], p: DVec2, seen: &[usize]) {
        for k in 0..20_000 {
            let dir = DVec2::from_angle(k as f64 * std::f64::consts::TAU / 20_000.0);
            let nearest = (0..faces.len())
                .filter_map(|i| ray_segment(p, dir, faces[i].a, faces[i].b).map(|t| (t, i)))
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .expect("a closed room");
            assert!(
                seen.binary_search(&nearest.1).is_ok(),
                "{p}: face {}",
                nearest.1
            );
        }
    }

    #[test]
    fn no_line_of_sight_runs_past_the_sight_radius_and_one_nearly_reaches_it() {
        let faces = cluttered_room(150, 10.0, 3);
        let grid = FaceGrid::new(&faces);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        for _ in 0..20 {
            let p = DVec2::new(rng.random_range(-9.0..9.0), rng.random_range(-9.0..9.0));
            let sight = grid.sight_radius(&faces, p, 64.0).expect("a closed room");
            let longest = (0..20_000)
                .map(|k| {
                    let dir = DVec2::from_angle(k as f64 * std::f64::consts::TAU / 20_000.0);
                    brute_first_hit(&faces, p, dir, 100.0)
                })
                .fold(0.0, f64::max);
            assert!(
                longest <= sight + 1e-9,
                "{p}: a ray runs {longest} > {sight}"
            );
            // And some line of sight reaches it: just past a face's end, or a crossing.
            let mut critical: Vec<DVec2> = faces.iter().flat_map(|f| [f.a, f.b]).collect();
            for (i, f) in faces.iter().enumerate() {
                critical.extend(
                    faces[i + 1..]
                        .iter()
                        .filter_map(|g| segment_crossing(f.a, f.b, g.a, g.b)),
                );
            }
            let attained = critical
                .iter()
                .flat_map(|q| [-1e-9, 1e-9].map(|e| (*q - p).to_angle() + e))
                .map(|theta| brute_first_hit(&faces, p, DVec2::from_angle(theta), 100.0))
                .fold(0.0, f64::max);
            // (the rays pass 1e-9 rad beside the critical bearing; the sight is the limit)
            assert!(
                (attained - sight).abs() < 1e-6,
                "{p}: {attained} against {sight}"
            );
        }
        // Every face a line of sight ends on is in sight, and faces hidden behind are not.
        for _ in 0..10 {
            let p = DVec2::new(rng.random_range(-9.0..9.0), rng.random_range(-9.0..9.0));
            let seen = grid.in_sight(&faces, p, 64.0, 0.05);
            assert_rays_end_in(&faces, p, &seen);
            assert!(
                seen.len() < faces.len() / 2,
                "{p}: {} of {}",
                seen.len(),
                faces.len()
            );
        }
        // A cap shorter than the sight leaves the view open: the faces along the bearings
        // closed within it are in, and so is every face reaching past it; the hidden ones
        // within it are not.
        let mut hidden_within = 0;
        for _ in 0..10 {
            let p = DVec2::new(rng.random_range(-6.0..6.0), rng.random_range(-6.0..6.0));
            let cap_m = 4.0;
            let seen = grid.in_sight(&faces, p, cap_m, 0.05);
            assert_rays_end_in(&faces, p, &seen);
            hidden_within += (0..faces.len())
                .filter(|&i| {
                    let f = &faces[i];
                    f.a.distance(p).max(f.b.distance(p)) < cap_m - 0.05
                        && seen.binary_search(&i).is_err()
                })
                .count();
        }
        assert!(hidden_within > 0, "no face within the cap is left out");
        // A room larger than the cap, and a single wall, leave the view open.
        assert_eq!(grid.sight_radius(&faces, DVec2::ZERO, 1.0), None);
        let wall = &faces[..2];
        assert_eq!(
            FaceGrid::new(wall).sight_radius(wall, DVec2::ZERO, 64.0),
            None
        );
    }

    #[test]
    fn a_view_that_takes_many_radii_closes_where_its_lines_of_sight_end() {
        // Lines of sight slip between sticks for 24-40 m here (the bench's scattered walls,
        // no boundary): the view takes five or six radii, and sectors split past ±π are
        // split again.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let half_m = 70.7;
        let mut faces = Vec::new();
        while faces.len() < 20_000 {
            let a = DVec2::new(
                rng.random_range(-half_m..half_m),
                rng.random_range(-half_m..half_m),
            );
            if a.length() < 3.5 {
                continue;
            }
            let b = a + DVec2::from_angle(rng.random_range(0.0..6.3)) * rng.random_range(0.5..1.5);
            let n = (b - a).normalize().perp();
            faces.extend([1.0, -1.0].map(|side| Face {
                a,
                b,
                normal: n * side,
                material: MaterialId(0),
            }));
        }
        let grid = FaceGrid::new(&faces);
        for _ in 0..6 {
            let p = DVec2::new(rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0));
            let sight = grid
                .sight_radius(&faces, p, 64.0)
                .expect("closed within 64 m");
            let rays: Vec<(f64, usize)> = (0..20_000)
                .map(|k| {
                    let dir = DVec2::from_angle(k as f64 * std::f64::consts::TAU / 20_000.0);
                    grid.first_face(&faces, p, dir, 100.0)
                })
                .map(|(t, face)| (t, face.expect("closed within 64 m")))
                .collect();
            let longest = rays.iter().map(|r| r.0).fold(0.0, f64::max);
            assert!(
                longest <= sight + 1e-9,
                "{p}: a ray runs {longest} > {sight}"
            );
            // Some line of sight reaches it: just past a face's end, or a crossing.
            let near = grid.within(&faces, p, sight + 0.1);
            let mut critical: Vec<DVec2> = near
                .iter()
                .flat_map(|&i| [faces[i].a, faces[i].b])
                .collect();
            for (m, &i) in near.iter().enumerate() {
                let f = &faces[i];
                critical.extend(
                    near[m + 1..]
                        .iter()
                        .filter_map(|&j| segment_crossing(f.a, f.b, faces[j].a, faces[j].b)),
                );
            }
            let attained = critical
                .iter()
                .flat_map(|q| [-1e-9, 1e-9].map(|e| (*q - p).to_angle() + e))
                .map(|theta| grid.first_hit(&faces, p, DVec2::from_angle(theta), 100.0))
                .fold(0.0, f64::max);
            assert!(
                (attained - sight).abs() < 1e-6,
                "{p}: {attained} against {sight}"
            );
            // What is in sight is what the rays end on and the faces beside those: the
            // faces reaching past the cap are not added to a view that closes.
            let mut ended: Vec<usize> = rays.iter().map(|r| r.1).collect();
            ended.sort_unstable();
            ended.dedup();
            let seen = grid.in_sight(&faces, p, 64.0, 0.05);
            for i in &ended {
                assert!(seen.binary_search(i).is_ok(), "{p}: face {i}");
            }
            assert!(
                seen.len() <= 3 * ended.len(),
                "{p}: {} in sight, rays end on {}",
                seen.len(),
                ended.len()
            );
        }
    }
}
