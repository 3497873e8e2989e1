//! Scan-to-grid refinement: nonlinear least squares on the interpolated probability grid.
//!
//! Cartographer's `CeresScanMatcher2D` (Hess et al., ICRA 2016, §V, Eq. (CS)): minimise
//! Σᵢ (w_occ/√N · (1 − P(T ξ pᵢ)))² + (w_t ‖t − t₀‖)² + (w_r (θ − θ₀))² over the pose
//! ξ = (t, θ), P the bicubic interpolation of the grid, (t₀, θ₀) the prior. Solved by
//! Levenberg–Marquardt on the 3 × 3 normal equations with analytic Jacobians. Unlike
//! Cartographer (N = the scan's point count) N is fixed at [`N_REF`], so a sparse scan (a
//! heatmap's hundred peaks) leans on the motion prior more than a dense one.

use crate::slam::probability_grid::ProbabilityGrid;
use glam::DVec2;
use sim::Pose2;

/// Point count at which the occupied-space weight equals Cartographer's per-scan weight
/// (`w_occ / √n`); scans with fewer points weigh proportionally less against the prior.
pub const N_REF: f64 = 400.0;

/// With [`MatchWeights::surfaces_only`], a scan with fewer points on known ground than this
/// is refined with all of them.
const MIN_KNOWN_POINTS: usize = 10;

/// Weights of the refinement (Cartographer 2D defaults).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MatchWeights {
    /// Weight of the occupied-space residuals. (default: 1)
    pub occupied: f64,
    /// Weight of the translation prior. (default: 10)
    pub translation: f64,
    /// Weight of the rotation prior. (default: 40)
    pub rotation: f64,
    /// Directions in which the scan's information is below this fraction of the
    /// best-constrained direction's keep the prior's value; 0 turns this off. (default: 0)
    pub degeneracy_ratio: f64,
    /// Fit the map's surfaces ([`ProbabilityGrid::interpolate_surfaces`]) rather than its
    /// probabilities, and leave out the points that land on unknown ground at the initial
    /// pose ([`ProbabilityGrid::is_known`]): neither a wall's confidence, nor the map's
    /// frontier, nor the grain of free space then pulls the scan back to where the map was
    /// built. (default: false)
    pub surfaces_only: bool,
    /// An accepted step that lowers the cost by at most this fraction of it ends the
    /// refinement, as Ceres Solver's `Solver::Options::function_tolerance` (default 1e-6)
    /// does for Cartographer's scan matcher; 0: it runs until a step moves the pose by under
    /// a micrometre (or 30 iterations). On the grids' bicubic surface the steps past 1e-6
    /// move the pose by about a tenth of a millimetre, each another pass over the scan.
    /// (default: 0)
    pub function_tolerance: f64,
}

impl MatchWeights {
    /// Cartographer's occupied-space weight and no prior: the fit alone decides (loop
    /// closures, uniqueness tests).
    pub const WITHOUT_PRIOR: MatchWeights = MatchWeights {
        occupied: 1.0,
        translation: 0.0,
        rotation: 0.0,
        degeneracy_ratio: 0.0,
        surfaces_only: false,
        function_tolerance: 0.0,
    };
}

impl Default for MatchWeights {
    fn default() -> Self {
        MatchWeights {
            occupied: 1.0,
            translation: 10.0,
            rotation: 40.0,
            degeneracy_ratio: 0.0,
            surfaces_only: false,
            function_tolerance: 0.0,
        }
    }
}

/// The refined pose and its mean matched probability.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Refined {
    /// `grid_from_sensor`.
    pub pose: Pose2,
    /// Mean interpolated probability of the scan's points at the pose (0–1).
    pub score: f64,
}

/// Mean interpolated probability of `points` (sensor frame) placed at `pose`, unknown cells
/// counting as [`crate::slam::probability_grid::P_UNKNOWN`].
pub fn score(grid: &ProbabilityGrid, points: &[DVec2], pose: Pose2) -> f64 {
    if points.is_empty() {
        return 0.0;
    }
    points
        .iter()
        .map(|&p| {
            grid.interpolate_with(
                pose.transform_point(p),
                crate::slam::probability_grid::P_UNKNOWN,
            )
            .0
            .clamp(0.0, 1.0)
        })
        .sum::<f64>()
        / points.len() as f64
}

/// Refines `initial` (also the prior) so `points` (sensor frame) fit `grid`.
pub fn refine(
    grid: &ProbabilityGrid,
    points: &[DVec2],
    initial: Pose2,
    prior: Pose2,
    w: MatchWeights,
) -> Refined {
    if points.is_empty() {
        return Refined {
            pose: initial,
            score: 0.0,
        };
    }
    // One monomorphised loop per reading of the grid: no branch per point on the hot path.
    let known: Vec<DVec2>;
    let (fitted, x) = if w.surfaces_only {
        known = points
            .iter()
            .copied()
            .filter(|&p| grid.is_known(initial.transform_point(p)))
            .collect();
        // A scan wholly in new space (the first scans of a submap) keeps all its points.
        let fitted = if known.len() >= MIN_KNOWN_POINTS {
            &known[..]
        } else {
            points
        };
        let surfaces = |q| grid.interpolate_surfaces(q);
        (
            fitted,
            levenberg_marquardt(fitted, initial, prior, w, surfaces),
        )
    } else {
        let probabilities = |q| grid.interpolate(q);
        (
            points,
            levenberg_marquardt(points, initial, prior, w, probabilities),
        )
    };
    let x = if w.degeneracy_ratio > 0.0 {
        remap_degenerate(
            grid,
            fitted,
            x,
            prior,
            w.occupied / N_REF.sqrt(),
            w.degeneracy_ratio,
        )
    } else {
        x
    };
    let pose = Pose2::new(x[0], x[1], x[2]);
    Refined {
        pose,
        score: score(grid, points, pose),
    }
}

/// Minimises the refinement's cost over (x, y, θ) from `initial`, the grid read through
/// `interpolate` (probability and gradient at a point).
fn levenberg_marquardt(
    points: &[DVec2],
    initial: Pose2,
    prior: Pose2,
    w: MatchWeights,
    interpolate: impl Fn(DVec2) -> (f64, DVec2),
) -> [f64; 3] {
    // Information grows with the number of points: each residual weighs w / √N_REF.
    let scale = w.occupied / N_REF.sqrt();
    let cost_and_normal = |x: [f64; 3]| {
        let (s, c) = x[2].sin_cos();
        let mut h = [[0.0f64; 3]; 3];
        let mut g = [0.0f64; 3];
        let mut cost = 0.0;
        for &p in points {
            let q = DVec2::new(c * p.x - s * p.y + x[0], s * p.x + c * p.y + x[1]);
            let (v, grad) = interpolate(q);
            let r = scale * (1.0 - v);
            // d r / d (tx, ty, θ) = −scale ∇P · (1, 0), (0, 1), (−s px − c py, c px − s py).
            let dq_dtheta = DVec2::new(-s * p.x - c * p.y, c * p.x - s * p.y);
            let j = [
                -scale * grad.x,
                -scale * grad.y,
                -scale * grad.dot(dq_dtheta),
            ];
            cost += r * r;
            for a in 0..3 {
                g[a] += j[a] * r;
                for b in 0..3 {
                    h[a][b] += j[a] * j[b];
                }
            }
        }
        let prior_r = [
            w.translation * (x[0] - prior.x_m),
            w.translation * (x[1] - prior.y_m),
            w.rotation * sim::pose::wrap_angle(x[2] - prior.theta_rad),
        ];
        let prior_j = [w.translation, w.translation, w.rotation];
        for a in 0..3 {
            cost += prior_r[a] * prior_r[a];
            g[a] += prior_j[a] * prior_r[a];
            h[a][a] += prior_j[a] * prior_j[a];
        }
        (cost, h, g)
    };
    let mut x = [initial.x_m, initial.y_m, initial.theta_rad];
    let mut lambda = 1e-3;
    let (mut cost, mut h, mut g) = cost_and_normal(x);
    for _ in 0..30 {
        let mut a = h;
        for (k, row) in a.iter_mut().enumerate() {
            row[k] *= 1.0 + lambda;
        }
        let Some(step) = solve3(a, [-g[0], -g[1], -g[2]]) else {
            break;
        };
        let candidate = [x[0] + step[0], x[1] + step[1], x[2] + step[2]];
        let (c2, h2, g2) = cost_and_normal(candidate);
        if c2 < cost {
            let flat = cost - c2 <= w.function_tolerance * cost;
            x = candidate;
            cost = c2;
            h = h2;
            g = g2;
            lambda = (lambda * 0.3).max(1e-9);
            let tiny = step[0].abs() < 1e-6 && step[1].abs() < 1e-6 && step[2].abs() < 1e-7;
            if flat || tiny {
                break;
            }
        } else {
            lambda *= 10.0;
            if lambda > 1e6 {
                break;
            }
        }
    }
    x
}

/// Solution remapping (Zhang, Kaess & Singh, "On degeneracy of optimization-based state
/// estimation problems", ICRA 2016): the update from `prior` to `x` is kept only along the
/// eigenvectors of the scan term's information JᵀJ (at `x`, pose about the sensor origin)
/// whose eigenvalue is at least `ratio` of the largest. Along a featureless corridor seen by
/// a short-range scan the fit is flat but for the pull of the map's frontier, and the
/// prediction is the better estimate.
///
/// Known limits: JᵀJ at the optimum of a peaked grid understates the curvature across the
/// walls, and translation and rotation couple about the origin, so a weakly observed
/// combination of sideways shift and turn is also held at the prior. On the shipped worlds
/// and the MIT CSAIL log it helps (history: docs/tuning-history.md#degeneracy); a
/// curvature-based measure is the better tool.
fn remap_degenerate(
    grid: &ProbabilityGrid,
    points: &[DVec2],
    x: [f64; 3],
    prior: Pose2,
    scale: f64,
    ratio: f64,
) -> [f64; 3] {
    use nalgebra::{Matrix3, SymmetricEigen, Vector3};
    let (s, c) = x[2].sin_cos();
    let mut information = Matrix3::<f64>::zeros();
    for &p in points {
        let q = DVec2::new(c * p.x - s * p.y + x[0], s * p.x + c * p.y + x[1]);
        let (_, grad) = grid.interpolate(q);
        let dq_dtheta = DVec2::new(-s * p.x - c * p.y, c * p.x - s * p.y);
        let j = Vector3::new(grad.x, grad.y, grad.dot(dq_dtheta)) * scale;
        information += j * j.transpose();
    }
    let eigen = SymmetricEigen::new(information);
    let largest = eigen.eigenvalues.max();
    let update = Vector3::new(
        x[0] - prior.x_m,
        x[1] - prior.y_m,
        sim::pose::wrap_angle(x[2] - prior.theta_rad),
    );
    let mut kept = Vector3::zeros();
    for (k, &lambda) in eigen.eigenvalues.iter().enumerate() {
        if lambda >= ratio * largest {
            let v = eigen.eigenvectors.column(k);
            kept += v * v.dot(&update);
        }
    }
    [
        prior.x_m + kept[0],
        prior.y_m + kept[1],
        prior.theta_rad + kept[2],
    ]
}

/// Solves the 3 × 3 system A x = b (Cramer's rule); `None` if singular.
fn solve3(a: [[f64; 3]; 3], b: [f64; 3]) -> Option<[f64; 3]> {
    let det = |m: [[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(a);
    if d.abs() < 1e-300 {
        return None;
    }
    let mut out = [0.0; 3];
    for (k, o) in out.iter_mut().enumerate() {
        let mut m = a;
        for r in 0..3 {
            m[r][k] = b[r];
        }
        *o = det(m) / d;
    }
    Some(out)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A room's walls as points, and the grid built from them.
    pub(crate) fn room() -> (ProbabilityGrid, Vec<DVec2>) {
        let mut pts = Vec::new();
        for i in 0..100 {
            let s = -2.0 + i as f64 * 0.04;
            pts.push(DVec2::new(3.0, s));
            pts.push(DVec2::new(s, 2.0));
            pts.push(DVec2::new(s * 0.5 - 1.0, -2.0));
        }
        pts.push(DVec2::new(1.0, 0.5));
        let mut g = ProbabilityGrid::new(0.05, DVec2::ZERO);
        for _ in 0..30 {
            g.insert(DVec2::ZERO, &pts);
        }
        (g, pts)
    }

    #[test]
    fn refinement_converges_from_a_small_offset() {
        let (g, pts) = room();
        let loose = MatchWeights {
            translation: 0.1,
            rotation: 0.1,
            ..Default::default()
        };
        // The map's optimum (returns sit at cell centres, so it is within half a cell of the
        // true pose), and the same optimum reached from 5 cm and 1° away.
        let best = refine(&g, &pts, Pose2::IDENTITY, Pose2::IDENTITY, loose);
        assert!(
            best.pose.translation().length() < 0.036 && best.score > 0.9,
            "{best:?}"
        );
        let start = Pose2::new(
            best.pose.x_m + 0.04,
            best.pose.y_m - 0.03,
            best.pose.theta_rad + 0.02,
        );
        let r = refine(&g, &pts, start, start, loose);
        assert!(
            r.pose.translation().distance(best.pose.translation()) < 0.002,
            "{:?} vs {:?}",
            r.pose,
            best.pose
        );
        assert!((r.pose.theta_rad - best.pose.theta_rad).abs() < 0.001);
    }

    #[test]
    fn a_function_tolerance_ends_at_the_same_optimum_to_a_tenth_of_a_millimetre() {
        let (g, pts) = room();
        let start = Pose2::new(0.04, -0.03, 0.02);
        let loose = MatchWeights {
            translation: 0.1,
            rotation: 0.1,
            ..Default::default()
        };
        let full = refine(&g, &pts, start, start, loose);
        let early = MatchWeights {
            function_tolerance: 1e-6,
            ..loose
        };
        let r = refine(&g, &pts, start, start, early);
        // From 5 cm and 1° away: the start is far from both.
        assert!(start.translation().distance(full.pose.translation()) > 0.02);
        assert!(
            r.pose.translation().distance(full.pose.translation()) < 1e-4
                && (r.pose.theta_rad - full.pose.theta_rad).abs() < 1e-4,
            "{:?} vs {:?}",
            r.pose,
            full.pose
        );
        // A tolerance that ends it after the first step does not.
        let first = MatchWeights {
            function_tolerance: 1.0,
            ..loose
        };
        let r = refine(&g, &pts, start, start, first);
        assert!(r.pose.translation().distance(full.pose.translation()) > 1e-3);
    }

    #[test]
    fn a_corridor_keeps_the_prior_along_its_axis_and_a_room_is_unchanged() {
        // Two walls along x, 1 m either side, mapped over x ∈ [−1, 2]: nothing fixes the
        // along-corridor position but the prior.
        let wall = |y: f64| (0..60).map(move |i| DVec2::new(-1.0 + i as f64 * 0.05, y));
        let mapped: Vec<DVec2> = wall(1.0).chain(wall(-1.0)).collect();
        let mut g = ProbabilityGrid::new(0.05, DVec2::ZERO);
        for _ in 0..30 {
            g.insert(DVec2::ZERO, &mapped);
        }
        // The scan reaches 0.6 m past the mapped end, whose edge pulls it back.
        let scan: Vec<DVec2> = wall(1.0)
            .chain(wall(-1.0))
            .map(|p| p + DVec2::new(1.5, 0.0))
            .filter(|p| p.x > 0.0)
            .collect();
        let prior = Pose2::new(0.12, 0.06, 0.0);
        let weights = MatchWeights {
            translation: 0.1,
            rotation: 0.1,
            degeneracy_ratio: 0.1,
            ..Default::default()
        };
        let r = refine(&g, &scan, prior, prior, weights);
        assert!(
            (r.pose.x_m - prior.x_m).abs() < 1e-3,
            "along the corridor: {:?}",
            r.pose
        );
        // Without the remapping the frontier drags the scan back by 0.4 m.
        let free = MatchWeights {
            degeneracy_ratio: 0.0,
            ..weights
        };
        let dragged = refine(&g, &scan, prior, prior, free);
        assert!(dragged.pose.x_m < prior.x_m - 0.3, "{:?}", dragged.pose);
        // Where every direction is constrained the remapping changes nothing.
        let (room, pts) = room();
        let start = Pose2::new(0.04, -0.03, 0.02);
        let plain = refine(&room, &pts, start, start, free);
        let remapped = refine(&room, &pts, start, start, weights);
        assert!(
            plain
                .pose
                .translation()
                .distance(remapped.pose.translation())
                < 1e-9
                && (plain.pose.theta_rad - remapped.pose.theta_rad).abs() < 1e-9,
            "{:?} vs {:?}",
            plain.pose,
            remapped.pose
        );
    }

    #[test]
    fn fitting_surfaces_holds_a_scan_that_confidence_and_the_frontier_drag() {
        // A corridor (walls 1 m either side along x, on cell centres) mapped over x ∈ [−1, 2]:
        // the part x < 0.5 thirty times, the rest once, as when a turn or the range limit has
        // just revealed it. Nothing but the prior fixes the position along the corridor.
        const Y: f64 = 1.025;
        let wall = |y: f64, x0: f64, x1: f64| {
            let n = ((x1 - x0) / 0.05).round() as usize;
            (0..n).map(move |i| DVec2::new(x0 + i as f64 * 0.05, y))
        };
        let older: Vec<DVec2> = wall(Y, -1.0, 0.5).chain(wall(-Y, -1.0, 0.5)).collect();
        let newer: Vec<DVec2> = wall(Y, 0.5, 2.0).chain(wall(-Y, 0.5, 2.0)).collect();
        let mut g = ProbabilityGrid::new(0.05, DVec2::ZERO);
        for _ in 0..30 {
            g.insert(DVec2::ZERO, &older);
        }
        g.insert(DVec2::ZERO, &newer);
        let weights = MatchWeights {
            translation: 0.1,
            rotation: 0.1,
            ..Default::default()
        };
        let surfaces = MatchWeights {
            surfaces_only: true,
            ..weights
        };
        let prior = Pose2::new(0.12, 0.06, 0.0);
        // Within the mapped part the walls' uneven confidence moves the scan along the
        // corridor; the surfaces do not (the walls still fix the sideways offset).
        let inside: Vec<DVec2> = wall(Y, -0.6, 1.4).chain(wall(-Y, -0.6, 1.4)).collect();
        let dragged = refine(&g, &inside, prior, prior, weights);
        assert!(
            (dragged.pose.x_m - prior.x_m).abs() > 0.05,
            "{:?}",
            dragged.pose
        );
        let held = refine(&g, &inside, prior, prior, surfaces);
        assert!((held.pose.x_m - prior.x_m).abs() < 0.01, "{:?}", held.pose);
        assert!(held.pose.y_m.abs() < 0.01, "{:?}", held.pose);
        // A scan reaching 0.6 m past the mapped end: its points on unknown ground are left
        // out (with them the walls' ends pull it back 6.6 cm); the few at the very ends still
        // feel the edge, by under 2.5 cm.
        let past: Vec<DVec2> = wall(Y, 0.0, 2.5).chain(wall(-Y, 0.0, 2.5)).collect();
        let held = refine(&g, &past, prior, prior, surfaces);
        assert!((held.pose.x_m - prior.x_m).abs() < 0.025, "{:?}", held.pose);
    }

    #[test]
    fn solve3_inverts() {
        let x = solve3(
            [[4.0, 1.0, 0.0], [1.0, 3.0, 1.0], [0.0, 1.0, 2.0]],
            [1.0, 2.0, 3.0],
        )
        .expect("regular");
        assert!((4.0 * x[0] + x[1] - 1.0).abs() < 1e-12 && (x[1] + 2.0 * x[2] - 3.0).abs() < 1e-12);
    }
}
