//! Multi-resolution correlative scan matching by branch and bound.
//!
//! Olson, "Real-time correlative scan matching", ICRA 2009, and its branch-and-bound form in
//! Hess et al., "Real-time loop closure in 2D LIDAR SLAM", ICRA 2016, §V-C (Algorithm 3):
//! precompute grids M_h whose cells hold the maximum of the probability grid over a
//! 2ʰ × 2ʰ window, so the score of a coarse candidate bounds every finer candidate below it;
//! search rotations at the step δθ = arccos(1 − r²/2d²) (r the resolution, d the farthest
//! point), expanding the best candidates first and pruning any whose bound cannot beat the
//! best leaf found.

use crate::slam::probability_grid::{P_UNKNOWN, ProbabilityGrid};
use glam::DVec2;
use rayon::prelude::*;
use sim::Pose2;

/// Max-pooled copies of a grid for branch and bound.
#[derive(Debug, Clone)]
pub struct Precomputed {
    /// M_h for h = 0 … depth − 1, each `width × height`, `[y][x]`, [`quantized`] to
    /// 16 bits: half the memory of `f32`s, which is what a search's scattered reads wait on.
    /// (Cartographer's 8 bits are too coarse here: the search's best poses change, and the
    /// ACES log's seeds 0–9 go from 0.24 to 0.57 m median APE.)
    levels: Vec<Vec<Cell>>,
    /// The largest value each level can read, [`UNKNOWN`] outside the grid included.
    maxima: Vec<Cell>,
    width: usize,
    height: usize,
    /// The grid's origin, and the grid's cell that is this one's (0, 0): cells are found
    /// from the grid's origin, so that a region's are the whole grid's to the bit.
    origin: DVec2,
    first_cell: (i64, i64),
    resolution_m: f64,
}

impl Precomputed {
    /// Precomputes `depth` levels of `grid`.
    pub fn new(grid: &ProbabilityGrid, depth: usize) -> Self {
        let (w, h) = grid.size();
        Self::of_cells(grid, depth, (0, 0), (w, h))
    }

    /// [`Precomputed::new`]'s levels, stored for the part of `grid` that holds anything: a
    /// finished submap's grid has grown by halves past what its scans reached, and outside
    /// its known cells every level reads [`P_UNKNOWN`] either way. The part reaches
    /// 2^(depth − 1) − 1 cells below and left of the known cells, the farthest a coarse cell's
    /// window looks back from; searched, it finds what the whole grid's levels find.
    pub fn of_known(grid: &ProbabilityGrid, depth: usize) -> Self {
        let Some((lo, hi)) = grid.known_bounds() else {
            return Self::of_cells(grid, depth, (0, 0), (0, 0));
        };
        let reach = (1usize << (depth.max(1) - 1)) - 1;
        let lo = (lo.0.saturating_sub(reach), lo.1.saturating_sub(reach));
        Self::of_cells(grid, depth, lo, hi)
    }

    /// Precomputes `depth` levels of the part of `grid` a search reaching from `lo` to `hi`
    /// (world frame, metres) reads. Searched there it finds what [`Precomputed::new`] finds:
    /// the part is padded by a coarsest cell on every side, so each max-pooled value it
    /// holds is the whole grid's. A scan's search on a submap much larger than the scan
    /// then costs the scan's area, not the submap's.
    fn of_region(grid: &ProbabilityGrid, depth: usize, lo: DVec2, hi: DVec2) -> Self {
        let (w, h) = grid.size();
        let pad = 1i64 << depth.max(1);
        let (x0, y0) = grid.cell_of(lo);
        let (x1, y1) = grid.cell_of(hi);
        let clamp = |v: i64, n: usize| v.clamp(0, n as i64) as usize;
        let (x0, y0) = (clamp(x0 - pad, w), clamp(y0 - pad, h));
        let (x1, y1) = (clamp(x1 + pad + 1, w), clamp(y1 + pad + 1, h));
        Self::of_cells(grid, depth, (x0, y0), (x1.max(x0), y1.max(y0)))
    }

    /// The precomputed grids of just the cells a search of `points` (sensor frame) within
    /// `window` of `initial` reads — the returns placed at `initial`, grown by the window's
    /// shift and by its turn (a return d from the sensor moves at most d · turn) — with the
    /// same values there as [`Precomputed::new`]'s.
    pub fn for_search(
        grid: &ProbabilityGrid,
        depth: usize,
        points: &[DVec2],
        initial: Pose2,
        window: Window,
    ) -> Self {
        let reach_m = points.iter().map(|p| p.length()).fold(0.0, f64::max);
        let margin = window.linear_m + reach_m * window.angular_rad + grid.resolution_m();
        let at = initial.translation();
        let (lo, hi) = points
            .iter()
            .map(|&p| initial.transform_point(p))
            .fold((at, at), |(lo, hi), q| (lo.min(q), hi.max(q)));
        Self::of_region(grid, depth, lo - margin, hi + margin)
    }

    /// Precomputes `depth` levels of `grid`'s cells from `lo` up to (not including) `hi`.
    fn of_cells(
        grid: &ProbabilityGrid,
        depth: usize,
        lo: (usize, usize),
        hi: (usize, usize),
    ) -> Self {
        let (w, h) = (hi.0 - lo.0, hi.1 - lo.1);
        let mut base = vec![UNKNOWN; w * h];
        base.par_chunks_mut(w.max(1))
            .enumerate()
            .for_each(|(i, row)| {
                for (cell, &p) in row.iter_mut().zip(grid.raw_row(lo.1 + i, lo.0..hi.0)) {
                    *cell = if p == 0.0 { UNKNOWN } else { quantized(p) };
                }
            });
        let mut levels = vec![base];
        for k in 1..depth.max(1) {
            levels.push(max_pooled(&levels[k - 1], w, 1 << (k - 1)));
        }
        let maxima = levels
            .iter()
            .map(|l| {
                l.par_iter()
                    .copied()
                    .max()
                    .map_or(UNKNOWN, |m| m.max(UNKNOWN))
            })
            .collect();
        Precomputed {
            levels,
            maxima,
            width: w,
            height: h,
            origin: grid.origin(),
            first_cell: (lo.0 as i64, lo.1 as i64),
            resolution_m: grid.resolution_m(),
        }
    }

    #[cfg(test)]
    fn value(&self, level: usize, x: i64, y: i64) -> Cell {
        if x < 0 || y < 0 || x >= self.width as i64 || y >= self.height as i64 {
            return UNKNOWN;
        }
        self.levels[level][y as usize * self.width + x as usize]
    }

    /// Depth (number of levels).
    pub fn depth(&self) -> usize {
        self.levels.len()
    }
}

/// A quantized probability.
type Cell = u16;

/// Steps of a quantized probability from 0 to 1.
const STEPS: f32 = 65535.0;

/// A probability (0–1) in steps of 1/[`STEPS`], rounded: max-pooling commutes with it, so
/// each level is the rounded max-pool of the grid, and at this grain a search finds the same
/// poses as on the `f32` probabilities.
const fn quantized(p: f32) -> Cell {
    // Half up by truncation (p ≥ 0): `round` is a library call, this a vector instruction.
    (p * STEPS + 0.5) as Cell
}

/// What an unknown cell, or one outside the grid, reads: [`P_UNKNOWN`], [`quantized`].
const UNKNOWN: Cell = quantized(P_UNKNOWN);

/// The next level of `level` (rows of `width`): each cell the maximum of the 2 × 2 cells
/// `half` apart from it, a cell past the edge counting as 0 — the rows' pairs first, in
/// place (each cell reads one not yet overwritten), then the columns', into a new level;
/// rows on the pool's threads, the same values as one thread's.
fn max_pooled(level: &[Cell], width: usize, half: usize) -> Vec<Cell> {
    let width = width.max(1);
    let mut rows = level.to_vec();
    rows.par_chunks_mut(width).for_each(|row| {
        for x in 0..row.len().saturating_sub(half) {
            row[x] = row[x].max(row[x + half]);
        }
    });
    let height = rows.len() / width;
    let mut next = vec![0; rows.len()];
    next.par_chunks_mut(width).enumerate().for_each(|(y, out)| {
        let here = &rows[y * width..(y + 1) * width];
        if y + half < height {
            let above = &rows[(y + half) * width..(y + half + 1) * width];
            for ((o, &a), &b) in out.iter_mut().zip(here).zip(above) {
                *o = a.max(b);
            }
        } else {
            out.copy_from_slice(here);
        }
    });
    next
}

/// Where to search.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Window {
    /// Half-width of the translation window, metres.
    pub linear_m: f64,
    /// Half-width of the rotation window, radians.
    pub angular_rad: f64,
}

/// The best pose found and its score (mean probability, 0–1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Match {
    /// `grid_from_sensor`.
    pub pose: Pose2,
    /// Mean probability of the points at the pose.
    pub score: f64,
}

/// How far a candidate may stray from the search's initial pose before its score suffers:
/// Cartographer's real-time correlative scan matcher multiplies each candidate's score by
/// exp(−(w_t ‖Δt‖ + w_r |Δθ|)²) (`translation_delta_cost_weight`,
/// `rotation_delta_cost_weight`), so of poses that fit alike the one nearer the prediction
/// wins.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Penalty {
    /// w_t, 1/m.
    pub translation_per_m: f64,
    /// w_r, 1/rad.
    pub rotation_per_rad: f64,
}

impl Penalty {
    /// No penalty: the best fit in the window wins.
    pub const NONE: Penalty = Penalty {
        translation_per_m: 0.0,
        rotation_per_rad: 0.0,
    };

    /// The factor of a candidate `offset_m` and `turn_rad` from the initial pose (0–1).
    fn factor(&self, offset_m: f64, turn_rad: f64) -> f32 {
        let x = self.translation_per_m * offset_m + self.rotation_per_rad * turn_rad.abs();
        (-x * x).exp() as f32
    }
}

/// Searches around `initial` for the pose scoring best, above `min_score`.
pub fn search(
    pre: &Precomputed,
    points: &[DVec2],
    initial: Pose2,
    window: Window,
    min_score: f64,
) -> Option<Match> {
    search_near(pre, points, initial, window, min_score, Penalty::NONE)
}

/// [`search`] with each candidate's score scaled down by its `penalty` for straying from
/// `initial`. The unscaled score still bounds every scaled one below it, so branch and bound
/// stays exact; the returned score is the scaled one.
pub fn search_near(
    pre: &Precomputed,
    points: &[DVec2],
    initial: Pose2,
    window: Window,
    min_score: f64,
    penalty: Penalty,
) -> Option<Match> {
    if points.is_empty() {
        return None;
    }
    let r = pre.resolution_m;
    let d = points
        .iter()
        .map(|p| p.length())
        .fold(0.0, f64::max)
        .max(r * 4.0);
    let dtheta = (1.0 - r * r / (2.0 * d * d)).acos();
    let n_angles = (window.angular_rad / dtheta).ceil() as i64;
    let rotations: Vec<Rotation> = (-n_angles..=n_angles)
        .map(|k| Rotation::of(pre, points, initial, initial.theta_rad + k as f64 * dtheta))
        .collect();
    let n_lin = (window.linear_m / r).ceil() as i64;
    let factor = |c: &Candidate| {
        let offset_m = (((c.dx * c.dx + c.dy * c.dy) as f64).sqrt()) * r;
        penalty.factor(offset_m, rotations[c.angle].theta_rad - initial.theta_rad)
    };
    let best = branch_and_bound(
        pre,
        &rotations,
        n_lin,
        min_score as f32,
        points.len() as f32,
        factor,
    );
    best.map(|c| {
        let t = initial.translation() + DVec2::new(c.dx as f64, c.dy as f64) * r;
        Match {
            pose: Pose2::new(t.x, t.y, rotations[c.angle].theta_rad),
            score: c.score as f64,
        }
    })
}

/// One rotation of the scan: its angle, and its points as cells relative to the initial
/// translation.
struct Rotation {
    theta_rad: f64,
    cells: Vec<(i64, i64)>,
}

impl Rotation {
    fn of(pre: &Precomputed, points: &[DVec2], initial: Pose2, theta_rad: f64) -> Self {
        let rot = DVec2::from_angle(theta_rad);
        let cells = points
            .iter()
            .map(|&p| {
                let q = (rot.rotate(p) + initial.translation() - pre.origin) / pre.resolution_m;
                (
                    q.x.floor() as i64 - pre.first_cell.0,
                    q.y.floor() as i64 - pre.first_cell.1,
                )
            })
            .collect();
        Rotation { theta_rad, cells }
    }
}

/// A node of the search tree: a rotation, an offset in cells, and the level whose cells of
/// `2^level` it covers, with its score (an upper bound of its children's).
#[derive(Clone, Copy)]
struct Candidate {
    angle: usize,
    dx: i64,
    dy: i64,
    level: usize,
    score: f32,
}

/// The best offset in `±n_lin` cells over every rotation with a score (times its `factor`,
/// at most 1) above `min_score`, depth first from the coarsest level, pruning every subtree
/// whose bound is not above the best found (Hess et al. 2016, Algorithm 3).
fn branch_and_bound(
    pre: &Precomputed,
    rotations: &[Rotation],
    n_lin: i64,
    min_score: f32,
    n_points: f32,
    factor: impl Fn(&Candidate) -> f32,
) -> Option<Candidate> {
    // Sums of quantized values, exact in integers; a score is a sum over STEPS per point.
    let full_score = STEPS * n_points;
    let top = pre.depth() - 1;
    let step = 1i64 << top;
    // The coarsest candidates; one below `min_score` is never expanded, so it is not scored
    // in full.
    let mut stack: Vec<Candidate> = Vec::new();
    for (a, rotation) in rotations.iter().enumerate() {
        let mut dy = -n_lin;
        while dy <= n_lin {
            let mut dx = -n_lin;
            while dx <= n_lin {
                if let Some(sum) =
                    bounded_sum(pre, top, &rotation.cells, dx, dy, min_score * full_score)
                {
                    stack.push(Candidate {
                        angle: a,
                        dx,
                        dy,
                        level: top,
                        score: sum as f32 / full_score,
                    });
                }
                dx += step;
            }
            dy += step;
        }
    }
    // Depth-first, best child last so it is popped first.
    stack.sort_by(|a, b| a.score.total_cmp(&b.score));
    let mut best: Option<Candidate> = None;
    let mut best_score = min_score;
    while let Some(c) = stack.pop() {
        if c.score <= best_score {
            continue;
        }
        if c.level == 0 {
            let score = c.score * factor(&c);
            if score > best_score {
                best_score = score;
                best = Some(Candidate { score, ..c });
            }
            continue;
        }
        let half = 1i64 << (c.level - 1);
        let cells = &rotations[c.angle].cells;
        let level = c.level - 1;
        let mut children: Vec<Candidate> = [(0, 0), (half, 0), (0, half), (half, half)]
            .iter()
            .map(|&(ox, oy)| (c.dx + ox, c.dy + oy))
            .filter(|&(dx, dy)| dx <= n_lin && dy <= n_lin)
            .filter_map(|(dx, dy)| {
                let sum = bounded_sum(pre, level, cells, dx, dy, best_score * full_score)?;
                Some(Candidate {
                    angle: c.angle,
                    dx,
                    dy,
                    level,
                    score: sum as f32 / full_score,
                })
            })
            .collect();
        children.sort_by(|a, b| a.score.total_cmp(&b.score));
        stack.extend(children);
    }
    best
}

/// Cells summed between checks of [`bounded_sum`]'s bound.
const CHUNK: usize = 16;

/// The sum [`branch_and_bound`] scores a candidate by (level `level`'s values at `cells`
/// shifted by `dx`, `dy`), or `None` as soon as it is certain to come to less than `floor`:
/// the sum so far plus the level's largest value for every cell left is below it, with room
/// for the rounding of `floor`, an `f32` product (a relative 10⁻⁶). Such a candidate could
/// never beat the best found, which only rises, so leaving it out changes nothing the search
/// returns — it is only not scored in full.
fn bounded_sum(
    pre: &Precomputed,
    level: usize,
    cells: &[(i64, i64)],
    dx: i64,
    dy: i64,
    floor: f32,
) -> Option<u64> {
    let floor = f64::from(floor) * (1.0 - 1e-6);
    let max = u64::from(pre.maxima[level]);
    let grid = &pre.levels[level];
    let (w, h) = (pre.width as u64, pre.height as u64);
    let mut sum = 0u64;
    let mut left = cells.len() as u64;
    for chunk in cells.chunks(CHUNK) {
        for &(x, y) in chunk {
            // A negative coordinate wraps past the width or height: one test per axis.
            let (x, y) = ((x + dx) as u64, (y + dy) as u64);
            sum += u64::from(if x < w && y < h {
                grid[(y * w + x) as usize]
            } else {
                UNKNOWN
            });
        }
        left -= chunk.len() as u64;
        if ((sum + left * max) as f64) < floor {
            return None;
        }
    }
    Some(sum)
}

/// The rotation of `predicted` in ±`window_rad` (steps of `step_rad`) at which `points`
/// (sensor frame) best fit `grid`'s surfaces ([`ProbabilityGrid::interpolate_surfaces`]),
/// its translation kept: the angular half of Cartographer's real-time correlative scan
/// matcher (`use_online_correlative_scan_matching`, recommended there without an IMU); of
/// the rotations that fit as well as the best (within `ROTATION_TIE`, 0.01), the one nearest
/// the prediction.
/// Refinement from a prediction that missed a turn, with its prior there, stops part of the
/// way (a hundred returns weigh little against the prior), so a turn that starts between two
/// scans is under-rotated, and the error stays in the map; from the rotation found here, the
/// prior with it, it does not.
pub fn best_rotation(
    grid: &ProbabilityGrid,
    points: &[DVec2],
    predicted: Pose2,
    window_rad: f64,
    step_rad: f64,
) -> Pose2 {
    let steps = (window_rad / step_rad).round() as i64;
    let candidates = (-steps..=steps).map(|i| {
        let turn_rad = i as f64 * step_rad;
        (turn_rad.abs(), predicted * Pose2::new(0.0, 0.0, turn_rad))
    });
    nearest_of_the_best(grid, points, predicted, candidates, ROTATION_TIE).0
}

/// The translation of `predicted` within `radius_m` (a disc, on a grid of `step_m`) at
/// which `points` (sensor frame) best fit `grid`'s surfaces, its rotation kept: the linear
/// half of the real-time correlative matcher ([`best_rotation`]; Cartographer searches
/// 0.1 m and 20° jointly by default); of the offsets that fit as well as the best (within
/// `TRANSLATION_TIE`, 0.02), the one nearest the prediction.
/// Refinement reads the surfaces by bicubic interpolation of the cells, so a surface pulls a
/// return only within about a cell of it, and a sparse scan's returns that land on unknown
/// ground are left out of it. Where the view holds a long wall and only a few returns on
/// anything across it, a prediction a few centimetres off along the wall puts those few in
/// free or unknown space, refinement keeps the prediction, and the constant-velocity model
/// carries the error on. The search counts those returns wherever they land.
/// With a [`Line`] it also searches the offsets along the line's direction alone, every
/// `step_m` within `radius_m`, and keeps the best of those unless the disc's fits better by
/// more than the line's margin: the direction the scan fixes where it fixes nothing across it
/// ([`crate::scan::fixed_direction`]), in which the search would otherwise pick among the
/// offsets along the walls by the cells' grain.
pub fn best_translation(
    grid: &ProbabilityGrid,
    points: &[DVec2],
    predicted: Pose2,
    radius_m: f64,
    step_m: f64,
    line: Option<Line>,
) -> Pose2 {
    let steps = (radius_m / step_m).floor() as i64;
    let best_of = |offsets: Vec<DVec2>| {
        let candidates = offsets.into_iter().map(|offset| {
            let t = predicted.translation() + offset;
            (offset.length(), Pose2::new(t.x, t.y, predicted.theta_rad))
        });
        nearest_of_the_best(grid, points, predicted, candidates, TRANSLATION_TIE)
    };
    let disc = || {
        best_of(
            (-steps..=steps)
                .flat_map(|i| {
                    (-steps..=steps).map(move |j| DVec2::new(i as f64, j as f64) * step_m)
                })
                .filter(|offset| offset.length() <= radius_m + 1e-9)
                .collect(),
        )
    };
    let Some(line) = line else {
        return disc().0;
    };
    let (along, along_fit) = best_of(
        (-steps..=steps)
            .map(|i| line.direction * (i as f64 * step_m))
            .collect(),
    );
    if line.margin.is_finite() {
        let (off, off_fit) = disc();
        if off_fit > along_fit + line.margin {
            return off;
        }
    }
    along
}

/// The one direction a scan's surfaces fix, for [`best_translation`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Line {
    /// Unit vector, grid frame.
    pub direction: DVec2,
    /// How much better (in mean surface fit, 0–1) an offset off the line must fit than the
    /// best along it to be taken; infinite searches the line alone.
    pub margin: f64,
}

/// Of `candidates` (each with its distance from `predicted`), the nearest of those at which
/// `points` fit `grid`'s surfaces within `tie` of the best: where the surfaces' cells hold
/// the points over a range of poses (along a wall, within its cells), all of them fit alike,
/// and taking the best outright would pick among them by the cells' grain. `predicted`
/// itself when there are no points.
fn nearest_of_the_best(
    grid: &ProbabilityGrid,
    points: &[DVec2],
    predicted: Pose2,
    candidates: impl Iterator<Item = (f64, Pose2)>,
    tie: f64,
) -> (Pose2, f64) {
    if points.is_empty() {
        return (predicted, 0.0);
    }
    let fit = |pose: Pose2| {
        points
            .iter()
            .map(|&p| {
                grid.interpolate_surfaces(pose.transform_point(p))
                    .0
                    .clamp(0.0, 1.0)
            })
            .sum::<f64>()
            / points.len() as f64
    };
    let scored: Vec<(f64, Pose2, f64)> = candidates.map(|(d, pose)| (d, pose, fit(pose))).collect();
    let best = scored
        .iter()
        .map(|&(_, _, s)| s)
        .fold(f64::NEG_INFINITY, f64::max);
    scored
        .iter()
        .filter(|&&(_, _, s)| s >= best - tie)
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map_or((predicted, 0.0), |&(_, pose, fit)| (pose, fit))
}

/// Rotation-search scores within this of the best count as equally good.
const ROTATION_TIE: f64 = 0.01;

/// Translation-search scores within this of the best count as equally good. A return moving
/// on or off a surface changes the score of a scan of n returns by (0.97 − 0.5) / n, so at
/// n = 100 this is four returns (history: docs/tuning-history.md#translation-search).
const TRANSLATION_TIE: f64 = 0.02;

#[cfg(test)]
mod tests;
