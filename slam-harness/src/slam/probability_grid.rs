//! Probability grids: the maps the scan matcher aligns scans to.
//!
//! As Cartographer's 2D probability grid (Hess et al., "Real-time loop closure in 2D LIDAR
//! SLAM", ICRA 2016, §IV): each cell holds the probability that it is occupied, updated per
//! scan by odds multiplication with p_hit = 0.55 for the cell of a return and p_miss = 0.49 for
//! the cells the beam crossed, clamped to [0.12, 0.97]; a cell is updated at most once per
//! scan. Unknown cells read as 0.1 when scoring a match, 0.5 (neutral) when refining one.
//! The grid grows as scans reach beyond it.

use glam::DVec2;

/// Probability of a cell hit by a return.
pub const P_HIT: f64 = 0.55;
/// Probability of a cell a beam passed through.
pub const P_MISS: f64 = 0.49;
/// Clamp of cell probabilities.
pub const P_MIN: f32 = 0.12;
/// Clamp of cell probabilities.
pub const P_MAX: f32 = 0.97;
/// What an unknown cell reads as.
pub const P_UNKNOWN: f32 = 0.1;
/// What an unknown cell reads as to the refinement: neutral, so a scan reaching past the
/// mapped region is not dragged back into it (which limited-range scans otherwise are).
pub const P_NEUTRAL: f32 = 0.5;
/// Cells at least this likely occupied (one hit's worth, [`P_HIT`]) are surfaces to
/// [`ProbabilityGrid::interpolate_surfaces`].
pub const P_OCCUPIED: f32 = 0.549;

/// A growable probability grid in a fixed frame.
#[derive(Debug, Clone, PartialEq)]
pub struct ProbabilityGrid {
    resolution_m: f64,
    /// World position of the lower-left corner of cell (0, 0).
    origin: DVec2,
    width: usize,
    height: usize,
    /// Probability per cell; 0 = unknown.
    cells: Vec<f32>,
    stamp: Vec<u32>,
    scans: u32,
}

fn odds(p: f64) -> f64 {
    p / (1.0 - p)
}

impl ProbabilityGrid {
    /// An empty grid of `resolution_m` cells around `centre`.
    pub fn new(resolution_m: f64, centre: DVec2) -> Self {
        let size = 64;
        ProbabilityGrid {
            resolution_m,
            origin: centre - DVec2::splat(size as f64 * 0.5 * resolution_m),
            width: size,
            height: size,
            cells: vec![0.0; size * size],
            stamp: vec![0; size * size],
            scans: 0,
        }
    }

    /// Cell edge, metres.
    pub fn resolution_m(&self) -> f64 {
        self.resolution_m
    }

    /// (width, height) in cells.
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// World position of cell (0, 0)'s lower-left corner.
    pub fn origin(&self) -> DVec2 {
        self.origin
    }

    /// The cell holding `p`, which may lie outside the grid.
    pub fn cell_of(&self, p: DVec2) -> (i64, i64) {
        let q = (p - self.origin) / self.resolution_m;
        (q.x.floor() as i64, q.y.floor() as i64)
    }

    /// Centre of cell (x, y), world frame.
    pub fn centre_of(&self, x: i64, y: i64) -> DVec2 {
        self.origin + (DVec2::new(x as f64, y as f64) + 0.5) * self.resolution_m
    }

    /// Raw probability of a cell: 0 unknown, else in [P_MIN, P_MAX].
    pub fn raw(&self, x: i64, y: i64) -> f32 {
        if x < 0 || y < 0 || x >= self.width as i64 || y >= self.height as i64 {
            return 0.0;
        }
        self.cells[y as usize * self.width + x as usize]
    }

    /// Raw probabilities of row `y`'s cells `xs` (0 unknown, as [`ProbabilityGrid::raw`]);
    /// both must lie inside the grid.
    pub fn raw_row(&self, y: usize, xs: std::ops::Range<usize>) -> &[f32] {
        let start = y * self.width;
        &self.cells[start + xs.start..start + xs.end]
    }

    /// The cells that were ever hit or crossed: the lower-left one and one past the
    /// upper-right, or `None` before the first scan.
    pub fn known_bounds(&self) -> Option<((usize, usize), (usize, usize))> {
        use rayon::prelude::*;
        // Each row's known span, rows on the pool's threads, then their union.
        (self.cells.par_chunks(self.width.max(1)))
            .enumerate()
            .filter_map(|(y, row)| {
                let first = row.iter().position(|&p| p != 0.0)?;
                let last = row.iter().rposition(|&p| p != 0.0).unwrap_or(first);
                Some(((first, y), (last + 1, y + 1)))
            })
            .reduce_with(|(lo_a, hi_a), (lo_b, hi_b)| {
                (
                    (lo_a.0.min(lo_b.0), lo_a.1.min(lo_b.1)),
                    (hi_a.0.max(hi_b.0), hi_a.1.max(hi_b.1)),
                )
            })
    }

    /// Probability of a cell as the matcher sees it (unknown → [`P_UNKNOWN`]).
    pub fn probability(&self, x: i64, y: i64) -> f32 {
        let p = self.raw(x, y);
        if p == 0.0 { P_UNKNOWN } else { p }
    }

    /// Grows the grid so `p` (and a margin) lies inside.
    fn ensure(&mut self, p: DVec2) {
        let (x, y) = self.cell_of(p);
        let margin = 16;
        if x >= margin
            && y >= margin
            && x < self.width as i64 - margin
            && y < self.height as i64 - margin
        {
            return;
        }
        let grow_left = if x < margin {
            (margin - x) as usize + self.width / 2
        } else {
            0
        };
        let grow_down = if y < margin {
            (margin - y) as usize + self.height / 2
        } else {
            0
        };
        let grow_right = if x >= self.width as i64 - margin {
            (x - self.width as i64 + margin) as usize + self.width / 2
        } else {
            0
        };
        let grow_up = if y >= self.height as i64 - margin {
            (y - self.height as i64 + margin) as usize + self.height / 2
        } else {
            0
        };
        let (w, h) = (
            self.width + grow_left + grow_right,
            self.height + grow_down + grow_up,
        );
        let mut cells = vec![0.0; w * h];
        let mut stamp = vec![0; w * h];
        for row in 0..self.height {
            let src = row * self.width;
            let dst = (row + grow_down) * w + grow_left;
            cells[dst..dst + self.width].copy_from_slice(&self.cells[src..src + self.width]);
            stamp[dst..dst + self.width].copy_from_slice(&self.stamp[src..src + self.width]);
        }
        self.origin -= DVec2::new(grow_left as f64, grow_down as f64) * self.resolution_m;
        self.width = w;
        self.height = h;
        self.cells = cells;
        self.stamp = stamp;
    }

    fn update(&mut self, x: i64, y: i64, p_update: f64) {
        let i = y as usize * self.width + x as usize;
        if self.stamp[i] == self.scans {
            return;
        }
        self.stamp[i] = self.scans;
        let p = self.cells[i];
        let new = if p == 0.0 {
            p_update
        } else {
            let o = odds(p as f64) * odds(p_update);
            o / (1.0 + o)
        };
        self.cells[i] = (new as f32).clamp(P_MIN, P_MAX);
    }

    /// Frees the record of which scan last updated each cell (4 bytes a cell), kept so that
    /// a scan updates a cell once: a grid that takes no more scans, a finished submap, needs
    /// it no longer. A later insert starts a fresh one.
    pub fn finish_updates(&mut self) {
        self.stamp = Vec::new();
    }

    /// Inserts one scan: `points` (world frame) seen from `origin`.
    pub fn insert(&mut self, origin: DVec2, points: &[DVec2]) {
        if self.stamp.len() != self.cells.len() {
            // Every stamp below the next scan's number: no cell counts as updated yet.
            self.stamp = vec![0; self.cells.len()];
        }
        self.ensure(origin);
        for &p in points {
            self.ensure(p);
        }
        self.scans += 1;
        for &p in points {
            let (x, y) = self.cell_of(p);
            self.update(x, y, P_HIT);
        }
        let (ox, oy) = self.cell_of(origin);
        for &p in points {
            let (x1, y1) = self.cell_of(p);
            // Bresenham from the origin's cell to (not including) the hit cell.
            let (dx, dy) = ((x1 - ox).abs(), -(y1 - oy).abs());
            let (sx, sy) = (if ox < x1 { 1 } else { -1 }, if oy < y1 { 1 } else { -1 });
            let (mut x, mut y, mut err) = (ox, oy, dx + dy);
            while (x, y) != (x1, y1) {
                self.update(x, y, P_MISS);
                let e2 = 2 * err;
                if e2 >= dy {
                    err += dy;
                    x += sx;
                }
                if e2 <= dx {
                    err += dx;
                    y += sy;
                }
            }
        }
    }

    /// Probability at a continuous position and its gradient (per metre), by Catmull–Rom
    /// bicubic interpolation of the cell probabilities (Keys, "Cubic convolution
    /// interpolation for digital image processing", IEEE T-ASSP 29(6), 1981).
    pub fn interpolate(&self, p: DVec2) -> (f64, DVec2) {
        self.interpolate_with(p, P_NEUTRAL)
    }

    /// [`Self::interpolate`] with unknown cells read as `unknown`.
    pub fn interpolate_with(&self, p: DVec2, unknown: f32) -> (f64, DVec2) {
        self.interpolate_by(p, |raw| if raw == 0.0 { unknown } else { raw })
    }

    /// [`Self::interpolate`] on the map's surfaces alone: every cell at least [`P_OCCUPIED`]
    /// reads as [`P_MAX`], however often it was hit, and every other cell, free or unknown,
    /// as [`P_NEUTRAL`]. Only surfaces then pull a scan. Read as probabilities, three other
    /// things do: a wall's older part is more certain than the part a turn or the range limit
    /// has just revealed, and a scan slides along the wall towards the older part; unknown
    /// ground beyond the map's frontier reads above free ground, and a scan reaching past the
    /// frontier is pulled back; and free space is more or less certain where rays crossed it
    /// more or less often, so a point in it — a person who has moved, whose old place one miss
    /// has already cleared — is pulled along that grain.
    ///
    /// A straight wall still has a grain of its own: where it straddles two rows of cells it
    /// steps between them (history: docs/tuning-history.md#along-wall-averaging).
    pub fn interpolate_surfaces(&self, p: DVec2) -> (f64, DVec2) {
        self.interpolate_by(p, |raw| if raw >= P_OCCUPIED { P_MAX } else { P_NEUTRAL })
    }

    /// Whether the cell holding `p` is known (hit or crossed by a ray).
    pub fn is_known(&self, p: DVec2) -> bool {
        let (x, y) = self.cell_of(p);
        self.raw(x, y) != 0.0
    }

    /// Bicubic interpolation of the cells as `read` maps their raw values (0 = unknown).
    fn interpolate_by(&self, p: DVec2, read: impl Fn(f32) -> f32) -> (f64, DVec2) {
        let q = (p - self.origin) / self.resolution_m - 0.5;
        let (x0, y0) = (q.x.floor() as i64, q.y.floor() as i64);
        let (fx, fy) = (q.x - x0 as f64, q.y - y0 as f64);
        let (wx, dwx) = cubic_weights(fx);
        let (wy, dwy) = cubic_weights(fy);
        // The 4 × 4 cells around p, read row by row where they all lie inside the grid.
        let inside =
            x0 >= 1 && y0 >= 1 && x0 + 2 < self.width as i64 && y0 + 2 < self.height as i64;
        let (mut v, mut gx, mut gy) = (0.0, 0.0, 0.0);
        for (j, (wyj, dwyj)) in wy.iter().zip(&dwy).enumerate() {
            let y = y0 - 1 + j as i64;
            let cells: [f32; 4] = if inside {
                let start = y as usize * self.width + (x0 - 1) as usize;
                let mut cells = [0.0; 4];
                cells.copy_from_slice(&self.cells[start..start + 4]);
                cells
            } else {
                std::array::from_fn(|i| self.raw(x0 - 1 + i as i64, y))
            };
            let (mut row, mut drow) = (0.0, 0.0);
            for ((wxi, dwxi), &raw) in wx.iter().zip(&dwx).zip(&cells) {
                let c = read(raw) as f64;
                row += wxi * c;
                drow += dwxi * c;
            }
            v += wyj * row;
            gx += wyj * drow;
            gy += dwyj * row;
        }
        (v, DVec2::new(gx, gy) / self.resolution_m)
    }

    /// All cells as (x, y, raw probability) for known cells.
    pub fn known_cells(&self) -> impl Iterator<Item = (i64, i64, f32)> + '_ {
        self.cells
            .iter()
            .enumerate()
            .filter(|(_, p)| **p > 0.0)
            .map(move |(i, &p)| ((i % self.width) as i64, (i / self.width) as i64, p))
    }
}

/// Catmull–Rom weights and their derivatives for the four samples around fraction `t`.
fn cubic_weights(t: f64) -> ([f64; 4], [f64; 4]) {
    let (t2, t3) = (t * t, t * t * t);
    (
        [
            0.5 * (-t3 + 2.0 * t2 - t),
            0.5 * (3.0 * t3 - 5.0 * t2 + 2.0),
            0.5 * (-3.0 * t3 + 4.0 * t2 + t),
            0.5 * (t3 - t2),
        ],
        [
            0.5 * (-3.0 * t2 + 4.0 * t - 1.0),
            0.5 * (9.0 * t2 - 10.0 * t),
            0.5 * (-9.0 * t2 + 8.0 * t + 1.0),
            0.5 * (3.0 * t2 - 2.0 * t),
        ],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_grid_whose_update_record_was_freed_takes_scans_as_before() {
        let scan = [
            DVec2::new(1.0, 0.0),
            DVec2::new(0.0, 2.0),
            DVec2::new(-30.0, 4.0),
        ];
        let mut kept = ProbabilityGrid::new(0.05, DVec2::ZERO);
        kept.insert(DVec2::ZERO, &scan);
        let mut freed = kept.clone();
        freed.finish_updates();
        assert!(freed.stamp.is_empty());
        for g in [&mut kept, &mut freed] {
            g.insert(DVec2::new(0.1, 0.0), &scan);
            g.insert(DVec2::new(0.1, 0.0), &scan);
        }
        assert_eq!(freed.cells, kept.cells);
        assert_eq!((freed.origin, freed.size()), (kept.origin, kept.size()));
    }

    #[test]
    fn hits_raise_and_misses_lower_probability() {
        let mut g = ProbabilityGrid::new(0.05, DVec2::ZERO);
        for _ in 0..20 {
            g.insert(DVec2::ZERO, &[DVec2::new(1.0, 0.0)]);
        }
        let (hx, hy) = g.cell_of(DVec2::new(1.0, 0.0));
        let (mx, my) = g.cell_of(DVec2::new(0.5, 0.0));
        assert!(g.probability(hx, hy) > 0.8);
        assert!(g.probability(mx, my) < 0.4);
        assert_eq!(g.probability(hx, hy + 10), P_UNKNOWN);
    }

    #[test]
    fn surfaces_read_as_certain_however_often_they_were_hit() {
        let wall = |f: fn(f64) -> DVec2| (0..=20).map(move |i| f(-0.5 + 0.05 * i as f64));
        let old: Vec<DVec2> = wall(|s| DVec2::new(1.0, s)).collect();
        let new: Vec<DVec2> = wall(|s| DVec2::new(s, 1.0)).collect();
        let mut g = ProbabilityGrid::new(0.05, DVec2::ZERO);
        for _ in 0..20 {
            g.insert(DVec2::ZERO, &old);
        }
        g.insert(DVec2::ZERO, &new);
        let at = |p: DVec2| g.centre_of(g.cell_of(p).0, g.cell_of(p).1);
        let (on_new, on_old) = (at(DVec2::new(0.0, 1.0)), at(DVec2::new(1.0, 0.0)));
        // As probabilities the once-hit wall is far less certain than the old one ...
        assert!(g.interpolate(on_new).0 < 0.7 && g.interpolate(on_old).0 > 0.9);
        // ... as surfaces both are walls.
        let (a, b) = (
            g.interpolate_surfaces(on_new).0,
            g.interpolate_surfaces(on_old).0,
        );
        assert!(a > 0.9 && (a - b).abs() < 0.05, "{a} vs {b}");
    }

    #[test]
    fn away_from_surfaces_free_and_unknown_ground_read_alike_and_pull_nothing() {
        // A wall at x = 2 seen from the origin, its upper half 20 times and its lower half
        // once: free space crossed by 20 rays above y = 0 and by one below, unknown ground
        // beyond the fan's edge. As probabilities both boundaries pull, as surfaces neither.
        let mut g = ProbabilityGrid::new(0.05, DVec2::ZERO);
        let wall = |from: i32, to: i32| -> Vec<DVec2> {
            (from..to)
                .map(|i| DVec2::new(2.0, 0.02 * i as f64))
                .collect()
        };
        for _ in 0..20 {
            g.insert(DVec2::ZERO, &wall(0, 50));
        }
        g.insert(DVec2::ZERO, &wall(-50, 0));
        let grain = DVec2::new(1.0, 0.0);
        let frontier = DVec2::new(1.0, 0.5);
        assert!(g.interpolate(grain).1.length() > 0.5);
        assert!(g.interpolate(frontier).1.length() > 0.5);
        for p in [grain, frontier, DVec2::new(1.0, 0.25), DVec2::new(5.0, 5.0)] {
            let (v, gradient) = g.interpolate_surfaces(p);
            assert!((v - f64::from(P_NEUTRAL)).abs() < 1e-6 && gradient.length() < 1e-6);
        }
    }

    #[test]
    fn the_grid_grows_to_fit_far_points_and_keeps_what_it_knew() {
        let mut g = ProbabilityGrid::new(0.05, DVec2::ZERO);
        g.insert(DVec2::ZERO, &[DVec2::new(0.5, 0.0)]);
        let before = g.interpolate(DVec2::new(0.5, 0.0)).0;
        g.insert(DVec2::ZERO, &[DVec2::new(-12.0, 7.0)]);
        assert!(g.size().0 > 64);
        assert!((g.interpolate(DVec2::new(0.5, 0.0)).0 - before).abs() < 1e-6);
    }

    #[test]
    fn interpolation_gradient_matches_finite_differences() {
        let mut g = ProbabilityGrid::new(0.05, DVec2::ZERO);
        let wall: Vec<DVec2> = (0..60)
            .map(|i| DVec2::new(1.0, -1.5 + i as f64 * 0.05))
            .collect();
        for _ in 0..10 {
            g.insert(DVec2::ZERO, &wall);
        }
        let p = DVec2::new(0.987, 0.31);
        let (_, grad) = g.interpolate(p);
        let h = 1e-5;
        let fx =
            (g.interpolate(p + DVec2::X * h).0 - g.interpolate(p - DVec2::X * h).0) / (2.0 * h);
        let fy =
            (g.interpolate(p + DVec2::Y * h).0 - g.interpolate(p - DVec2::Y * h).0) / (2.0 * h);
        assert!(
            (grad.x - fx).abs() < 1e-4 && (grad.y - fy).abs() < 1e-4,
            "{grad} vs ({fx}, {fy})"
        );
    }
}
