//! Multi-resolution correlative scan matching by branch and bound.
//!
//! Olson, "Real-time correlative scan matching", ICRA 2009, and its branch-and-bound form in
//! Hess et al., "Real-time loop closure in 2D LIDAR SLAM", ICRA 2016, §V-C (Algorithm 3):
//! precompute grids M_h whose cells hold the maximum of the probability grid over a
//! 2ʰ × 2ʰ window, so the score of a coarse candidate bounds every finer candidate below it;
//! search rotations at the step δθ = arccos(1 − r²/2d²) (r the resolution, d the farthest
//! point), expanding the best candidates first and pruning any whose bound cannot beat the
//! best leaf found.

use crate::slam::probability_grid::ProbabilityGrid;
use glam::DVec2;
use sim::Pose2;

/// Max-pooled copies of a grid for branch and bound.
#[derive(Debug, Clone)]
pub struct Precomputed {
    /// M_h for h = 0 … depth − 1, each `width × height`, `[y][x]`.
    levels: Vec<Vec<f32>>,
    width: usize,
    height: usize,
    origin: DVec2,
    resolution_m: f64,
}

impl Precomputed {
    /// Precomputes `depth` levels of `grid`.
    pub fn new(grid: &ProbabilityGrid, depth: usize) -> Self {
        let (w, h) = grid.size();
        let base: Vec<f32> = (0..h as i64)
            .flat_map(|y| (0..w as i64).map(move |x| (x, y)))
            .map(|(x, y)| grid.probability(x, y))
            .collect();
        let mut levels = vec![base];
        for k in 1..depth.max(1) {
            let half = 1usize << (k - 1);
            let prev = &levels[k - 1];
            let at = |x: usize, y: usize| if x < w && y < h { prev[y * w + x] } else { 0.0 };
            let mut next = vec![0.0f32; w * h];
            for y in 0..h {
                for x in 0..w {
                    next[y * w + x] = at(x, y)
                        .max(at(x + half, y))
                        .max(at(x, y + half))
                        .max(at(x + half, y + half));
                }
            }
            levels.push(next);
        }
        Precomputed {
            levels,
            width: w,
            height: h,
            origin: grid.origin(),
            resolution_m: grid.resolution_m(),
        }
    }

    fn value(&self, level: usize, x: i64, y: i64) -> f32 {
        if x < 0 || y < 0 || x >= self.width as i64 || y >= self.height as i64 {
            return crate::slam::probability_grid::P_UNKNOWN;
        }
        self.levels[level][y as usize * self.width + x as usize]
    }

    /// Depth (number of levels).
    pub fn depth(&self) -> usize {
        self.levels.len()
    }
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

/// Searches around `initial` for the pose scoring best, above `min_score`.
pub fn search(
    pre: &Precomputed,
    points: &[DVec2],
    initial: Pose2,
    window: Window,
    min_score: f64,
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
    let n_lin = (window.linear_m / r).ceil() as i64;
    let top = pre.depth() - 1;
    let step = 1i64 << top;

    // Each rotation's points as cell coordinates relative to the initial translation.
    let rotated: Vec<(f64, Vec<(i64, i64)>)> = (-n_angles..=n_angles)
        .map(|k| {
            let theta = initial.theta_rad + k as f64 * dtheta;
            let rot = DVec2::from_angle(theta);
            let cells = points
                .iter()
                .map(|&p| {
                    let q = (rot.rotate(p) + initial.translation() - pre.origin) / r;
                    (q.x.floor() as i64, q.y.floor() as i64)
                })
                .collect();
            (theta, cells)
        })
        .collect();
    let n = points.len() as f32;
    let score = |level: usize, cells: &[(i64, i64)], dx: i64, dy: i64| -> f32 {
        cells
            .iter()
            .map(|&(x, y)| pre.value(level, x + dx, y + dy))
            .sum::<f32>()
            / n
    };

    #[derive(Clone, Copy)]
    struct Cand {
        angle: usize,
        dx: i64,
        dy: i64,
        level: usize,
        score: f32,
    }
    let mut stack: Vec<Cand> = Vec::new();
    for (a, (_, cells)) in rotated.iter().enumerate() {
        let mut dy = -n_lin;
        while dy <= n_lin {
            let mut dx = -n_lin;
            while dx <= n_lin {
                stack.push(Cand {
                    angle: a,
                    dx,
                    dy,
                    level: top,
                    score: score(top, cells, dx, dy),
                });
                dx += step;
            }
            dy += step;
        }
    }
    // Depth-first, best child last so it is popped first.
    stack.sort_by(|a, b| a.score.total_cmp(&b.score));
    let mut best: Option<Cand> = None;
    let mut best_score = min_score as f32;
    while let Some(c) = stack.pop() {
        if c.score <= best_score {
            continue;
        }
        if c.level == 0 {
            best_score = c.score;
            best = Some(c);
            continue;
        }
        let half = 1i64 << (c.level - 1);
        let cells = &rotated[c.angle].1;
        let mut children: Vec<Cand> = [(0, 0), (half, 0), (0, half), (half, half)]
            .iter()
            .map(|&(ox, oy)| (c.dx + ox, c.dy + oy))
            .filter(|&(dx, dy)| dx <= n_lin && dy <= n_lin)
            .map(|(dx, dy)| Cand {
                angle: c.angle,
                dx,
                dy,
                level: c.level - 1,
                score: score(c.level - 1, cells, dx, dy),
            })
            .collect();
        children.sort_by(|a, b| a.score.total_cmp(&b.score));
        stack.extend(children);
    }
    best.map(|c| {
        let t = initial.translation() + DVec2::new(c.dx as f64, c.dy as f64) * r;
        Match {
            pose: Pose2::new(t.x, t.y, rotated[c.angle].0),
            score: c.score as f64,
        }
    })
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
mod tests {
    use super::*;

    /// A sparse scan's weights without odometry (`sparse.registration.prior_weight` = 1).
    const SPARSE_WITHOUT_ODOMETRY: crate::slam::refinement::MatchWeights =
        crate::slam::refinement::MatchWeights {
            occupied: 1.0,
            translation: 1.0,
            rotation: 1.0,
            degeneracy_ratio: 0.0,
            surfaces_only: true,
        };

    /// Where `points` fit `grid`'s surfaces best near the origin, refined without a prior.
    fn optimum_of(grid: &ProbabilityGrid, points: &[DVec2]) -> Pose2 {
        let free = crate::slam::refinement::MatchWeights {
            surfaces_only: true,
            ..crate::slam::refinement::MatchWeights::WITHOUT_PRIOR
        };
        crate::slam::refinement::refine(grid, points, Pose2::IDENTITY, Pose2::IDENTITY, free).pose
    }

    #[test]
    fn the_rotation_search_finds_a_turn_that_the_prior_holds_refinement_from() {
        let (g, pts) = crate::slam::refinement::tests::room();
        let w = SPARSE_WITHOUT_ODOMETRY;
        // The sensor is really at the origin; the prediction missed an 8° turn. Refined from
        // it, with the prior there, the scan stops short of the turn.
        let predicted = Pose2::new(0.0, 0.0, 8f64.to_radians());
        let refined = crate::slam::refinement::refine(&g, &pts, predicted, predicted, w);
        assert!(
            refined.pose.theta_rad > 0.5f64.to_radians(),
            "{:?}",
            refined.pose
        );
        // The search lands within the walls' cells (where every rotation fits the surfaces
        // alike), and refinement from there, the prior with it, reaches the turn.
        let found = best_rotation(
            &g,
            &pts,
            predicted,
            10f64.to_radians(),
            0.25f64.to_radians(),
        );
        assert!(found.theta_rad.abs() < 1f64.to_radians(), "{:?}", found);
        assert_eq!(found.translation(), predicted.translation());
        let refined = crate::slam::refinement::refine(&g, &pts, found, found, w);
        assert!(
            refined.pose.theta_rad.abs() < 0.3f64.to_radians(),
            "{:?}",
            refined.pose
        );
        // A prediction at the map's optimum is kept.
        let optimum = optimum_of(&g, &pts);
        let kept = best_rotation(&g, &pts, optimum, 10f64.to_radians(), 0.25f64.to_radians());
        assert_eq!(kept, optimum);
        assert_eq!(best_rotation(&g, &[], predicted, 0.1, 0.01), predicted);
    }

    #[test]
    fn of_rotations_that_fit_alike_the_search_keeps_the_prediction() {
        // A ring of wall around the sensor fits every rotation alike (up to the cells' grain).
        let ring: Vec<DVec2> = (0..360)
            .map(|i| DVec2::from_angle((i as f64).to_radians()) * 2.0)
            .collect();
        let mut g = ProbabilityGrid::new(0.05, DVec2::ZERO);
        for _ in 0..30 {
            g.insert(DVec2::ZERO, &ring);
        }
        let scan: Vec<DVec2> = ring.iter().step_by(3).copied().collect();
        let predicted = Pose2::new(0.0, 0.0, 0.3);
        let found = best_rotation(
            &g,
            &scan,
            predicted,
            5f64.to_radians(),
            0.25f64.to_radians(),
        );
        // Within the grain (taking the best score outright picks 2.25° away).
        assert_eq!(found.translation(), predicted.translation());
        assert!(
            (found.theta_rad - predicted.theta_rad).abs() <= 0.6f64.to_radians(),
            "{:?}",
            found
        );
    }

    #[test]
    fn the_translation_search_puts_returns_back_on_surfaces_beyond_refinements_reach() {
        let (g, pts) = crate::slam::refinement::tests::room();
        let w = SPARSE_WITHOUT_ODOMETRY;
        // The sensor is really at the origin; the prediction is 15 cm off, three cells, where
        // no surface pulls the returns: refined from it, with the prior there, the scan stays.
        let predicted = Pose2::new(0.12, -0.09, 0.0);
        let refined = crate::slam::refinement::refine(&g, &pts, predicted, predicted, w);
        assert!(
            refined.pose.translation().length() > 0.1,
            "{:?}",
            refined.pose
        );
        // The search lands within a cell of the truth, and refinement from there, the prior
        // with it, reaches the map's optimum (within half a cell of the truth: the returns
        // sit at cell centres).
        let optimum = optimum_of(&g, &pts);
        let found = best_translation(&g, &pts, predicted, 0.15, 0.025, None);
        assert!(found.translation().length() < 0.03, "{:?}", found);
        assert_eq!(found.theta_rad, predicted.theta_rad);
        let refined = crate::slam::refinement::refine(&g, &pts, found, found, w);
        assert!(
            (optimum.inverse() * refined.pose).translation().length() < 0.01,
            "{:?} against {:?}",
            refined.pose,
            optimum
        );
        // A prediction at the map's optimum is kept; beyond the radius nothing is found.
        assert_eq!(
            best_translation(&g, &pts, optimum, 0.15, 0.025, None),
            optimum
        );
        let far = Pose2::new(0.3, 0.0, 0.0);
        let found = best_translation(&g, &pts, far, 0.15, 0.025, None);
        assert!(found.x_m >= 0.15 - 1e-9, "{:?}", found);
        assert_eq!(
            best_translation(&g, &[], predicted, 0.15, 0.025, None),
            predicted
        );
    }

    #[test]
    fn along_a_corridor_the_translation_search_keeps_the_prediction() {
        // Two walls, slightly slanted so that their cells step from row to row: along them
        // every offset fits alike, up to the cells' grain; across them one offset fits.
        let wall = |y0: f64| {
            (0..300).map(move |i| {
                let x = -6.0 + i as f64 * 0.04;
                DVec2::new(x, y0 + 0.006 * x)
            })
        };
        let walls: Vec<DVec2> = wall(1.0).chain(wall(-1.0)).collect();
        let mut g = ProbabilityGrid::new(0.05, DVec2::ZERO);
        for _ in 0..30 {
            g.insert(DVec2::ZERO, &walls);
        }
        let scan: Vec<DVec2> = walls
            .iter()
            .filter(|p| (-2.0..4.0).contains(&p.x))
            .step_by(3)
            .copied()
            .collect();
        let predicted = Pose2::new(0.1, 0.06, 0.0);
        let found = best_translation(&g, &scan, predicted, 0.15, 0.025, None);
        assert!(found.y_m.abs() <= 0.02, "{:?}", found);
        assert!((found.x_m - predicted.x_m).abs() <= 0.03, "{:?}", found);
    }

    #[test]
    fn searched_across_a_corridor_the_translation_search_ignores_the_walls_grain() {
        // A corridor whose walls the map holds as a comb (hit for 0.25 m, unhit for the next
        // 0.25 m: a young map's grain), and a scan from the origin whose returns lie on
        // 0.1–0.35 m of every 0.5 m, 40 % of them in the comb's gaps.
        let walls = |keep: &dyn Fn(f64) -> bool| -> Vec<DVec2> {
            (0..300)
                .map(|i| -6.0 + i as f64 * 0.04)
                .filter(|&x| keep(x.rem_euclid(0.5)))
                .flat_map(|x| [DVec2::new(x, 1.025), DVec2::new(x, -1.025)])
                .collect()
        };
        let map = walls(&|phase| phase < 0.25);
        let mut g = ProbabilityGrid::new(0.05, DVec2::ZERO);
        for _ in 0..30 {
            g.insert(DVec2::ZERO, &map);
        }
        let scan: Vec<DVec2> = walls(&|phase| (0.1..0.35).contains(&phase))
            .into_iter()
            .filter(|p| (-2.0..4.0).contains(&p.x))
            .collect();
        // The prediction is a cell off across the corridor and right along it. Over the disc
        // the search moves the scan 0.1 m along the walls, onto the comb's teeth.
        let predicted = Pose2::new(0.0, 0.05, 0.0);
        let disc = best_translation(&g, &scan, predicted, 0.15, 0.025, None);
        assert!(disc.x_m < -0.07, "{disc:?}");
        // Across the corridor only, it keeps the way along and finds the walls.
        let line = Line {
            direction: DVec2::Y,
            margin: f64::INFINITY,
        };
        let across = best_translation(&g, &scan, predicted, 0.15, 0.025, Some(line));
        assert_eq!(across.x_m, predicted.x_m);
        assert!(across.y_m.abs() < 0.013, "{across:?}");
        assert_eq!(across.theta_rad, predicted.theta_rad);
    }

    #[test]
    fn a_short_face_across_a_corridor_takes_the_scan_off_its_line_only_past_the_margin() {
        // Two walls 2.05 m apart and a 0.6 m face across the corridor 3 m ahead; the scan is
        // from the origin, and the prediction 0.1 m ahead along the walls, a cell off across.
        let corridor = |x_range: std::ops::Range<f64>| -> Vec<DVec2> {
            let walls = (0..300)
                .map(|i| -6.0 + i as f64 * 0.04)
                .filter(|x| x_range.contains(x))
                .flat_map(|x| [DVec2::new(x, 1.025), DVec2::new(x, -1.025)]);
            let face = (0..15).map(|i| DVec2::new(3.025, -0.3 + i as f64 * 0.04));
            walls.chain(face).collect()
        };
        let mut g = ProbabilityGrid::new(0.05, DVec2::ZERO);
        for _ in 0..30 {
            g.insert(DVec2::ZERO, &corridor(-6.0..6.0));
        }
        let scan = corridor(-2.0..3.0);
        let predicted = Pose2::new(0.1, 0.05, 0.0);
        let line = |margin| Line {
            direction: DVec2::Y,
            margin,
        };
        // The face's 15 of 265 returns fit 0.1 m back: clearly better than on the line.
        let found = best_translation(&g, &scan, predicted, 0.15, 0.025, Some(line(0.01)));
        assert!(found.x_m.abs() <= 0.025, "{found:?}");
        assert!(found.y_m.abs() <= 0.013, "{found:?}");
        // A margin above that gain keeps the scan on the line, as the line alone does.
        for margin in [0.2, f64::INFINITY] {
            let held = best_translation(&g, &scan, predicted, 0.15, 0.025, Some(line(margin)));
            assert_eq!(held.x_m, predicted.x_m, "margin {margin}");
            assert!(held.y_m.abs() <= 0.013, "margin {margin}: {held:?}");
        }
    }

    #[test]
    fn branch_and_bound_finds_a_large_offset_exhaustive_search_would() {
        let (g, pts) = crate::slam::refinement::tests::room();
        let pre = Precomputed::new(&g, 6);
        // The sensor is really at the origin; we guess 0.6 m and 12° off.
        let guess = Pose2::new(0.45, -0.4, 0.21);
        let m = search(
            &pre,
            &pts,
            guess,
            Window {
                linear_m: 1.0,
                angular_rad: 0.35,
            },
            0.5,
        )
        .expect("found");
        assert!(m.pose.translation().length() < 0.06, "{:?}", m.pose);
        assert!(m.pose.theta_rad.abs() < 0.02, "{:?}", m.pose);
        assert!(m.score > 0.6, "{}", m.score);
        // Nothing that fits exists far away.
        assert!(
            search(
                &pre,
                &pts,
                Pose2::new(30.0, 30.0, 0.0),
                Window {
                    linear_m: 0.5,
                    angular_rad: 0.1
                },
                0.5
            )
            .is_none()
        );
    }
}
