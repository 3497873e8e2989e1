//! Fréchet Video Motion Distance (Liu et al., "Fréchet Video Motion Distance", 2024), with
//! Lucas–Kanade tracks in place of PIPs++ as the paper does (§IV-B), and the feature of the
//! reference implementation DSL-Lab/FVMD-frechet-video-motion-distance
//! (`sensor-reference.md` §6):
//!
//! 1. clips of 16 frames, each starting 15 after the previous (one frame shared), a shorter
//!    tail dropped;
//! 2. 400 points on a 20 × 20 grid at 8 + i/19 · (W − 16) (y-major), tracked through the clip;
//! 3. velocity v₀ = 0, v_t = p_t − p_{t−1}; "acceleration" as the shipped code computes it:
//!    a₀ = a₁ = 0, a_t = p_t − p_{t−1} for t ≥ 2;
//! 4. cubes of 4 frames × 5 × 5 points (4 × 4 × 4 = 64), each an 8-bin histogram of
//!    θ = atan2(dx, dy) → bin ⌊(θ + π)/(π/4)⌋ clipped to 0…7, weighted by
//!    ⌈min(log₂(min(|v|, 255) + 1), 8)⌉ / 8;
//! 5. flattened C-order over (time, row, column, bin): 512 velocity + 512 acceleration values;
//! 6. FVMD = ‖μ₁ − μ₂‖² + Tr Σ₁ + Tr Σ₂ − 2 Tr √((Σ₁ + εI)(Σ₂ + εI)), ε = 10⁻⁵, Σ the unbiased
//!    covariance over clips. (So a set against itself scores −2nε ≈ −0.02, not exactly 0.)

use super::Image;
use super::lk;
use nalgebra::{DMatrix, DVector, SymmetricEigen};
use rayon::prelude::*;

/// Frames per clip.
pub const CLIP: usize = 16;
/// Grid points per side.
pub const GRID: usize = 20;
/// Feature length.
pub const FEATURE: usize = 1024;
const EPS: f64 = 1e-5;

/// The 20 × 20 grid of start points for a `w × h` image, y-major.
pub fn grid_points(w: usize, h: usize) -> Vec<(f64, f64)> {
    let coord = |i: usize, size: usize| 8.0 + i as f64 / (GRID - 1) as f64 * (size as f64 - 16.0);
    (0..GRID)
        .flat_map(|iy| (0..GRID).map(move |ix| (coord(ix, w), coord(iy, h))))
        .collect()
}

/// Bin of a motion vector (dx, dy).
pub fn angle_bin(dx: f64, dy: f64) -> usize {
    let theta = dx.atan2(dy);
    (((theta + std::f64::consts::PI) / std::f64::consts::FRAC_PI_4).floor() as i64).clamp(0, 7)
        as usize
}

/// Weight of a motion vector's magnitude.
pub fn magnitude_weight(dx: f64, dy: f64) -> f64 {
    let m = dx.hypot(dy).min(255.0);
    ((m + 1.0).log2().min(8.0)).ceil() / 8.0
}

/// The 1024-D feature of one clip's tracks: `tracks[t][point]` positions, 16 × 400.
pub fn clip_feature(tracks: &[Vec<(f64, f64)>]) -> Vec<f64> {
    let mut f = vec![0.0; FEATURE];
    for t in 0..CLIP {
        for (p, &now) in tracks[t].iter().enumerate().take(GRID * GRID) {
            let v = if t == 0 {
                (0.0, 0.0)
            } else {
                let before = tracks[t - 1][p];
                (now.0 - before.0, now.1 - before.1)
            };
            let a = if t < 2 { (0.0, 0.0) } else { v };
            let (row, col) = (p / GRID, p % GRID);
            let cube = ((t / 4) * 4 + row / 5) * 4 + col / 5;
            for (half, d) in [(0usize, v), (512, a)] {
                let w = magnitude_weight(d.0, d.1);
                if w > 0.0 {
                    f[half + cube * 8 + angle_bin(d.0, d.1)] += w;
                }
            }
        }
    }
    f
}

/// Features of every 16-frame clip of `frames` (LK tracks from the grid).
pub fn features(frames: &[Image]) -> Vec<Vec<f64>> {
    let starts: Vec<usize> = (0..)
        .map(|k| k * (CLIP - 1))
        .take_while(|s| s + CLIP <= frames.len())
        .collect();
    starts
        .par_iter()
        .map(|&start| {
            let clip = &frames[start..start + CLIP];
            let mut tracks = vec![grid_points(clip[0].width, clip[0].height)];
            for t in 1..CLIP {
                let next = lk::track(&clip[t - 1], &clip[t], &tracks[t - 1]);
                tracks.push(next);
            }
            clip_feature(&tracks)
        })
        .collect()
}

/// Mean and sample covariance of the rows of `x`. The covariance is one matrix product of
/// the centred `n × d` rows (`d` = 1,024 features): a sum of `n` outer products took minutes
/// on a 15,000-clip eval sequence.
fn mean_cov(x: &[Vec<f64>]) -> (DVector<f64>, DMatrix<f64>) {
    let n = x.len();
    let d = x.first().map_or(0, |r| r.len());
    let mut mu = DVector::zeros(d);
    for r in x {
        mu += DVector::from_column_slice(r);
    }
    mu /= n.max(1) as f64;
    if n < 2 {
        return (mu, DMatrix::zeros(d, d));
    }
    let centred = DMatrix::from_fn(n, d, |i, j| x[i][j] - mu[j]);
    let cov = centred.transpose() * &centred / (n - 1) as f64;
    (mu, cov)
}

/// Variance at or below which a feature dimension counts as constant (far below [`EPS`]).
const CONSTANT_VARIANCE: f64 = 1e-12;

/// Fréchet distance between the Gaussians fitted to two feature sets (rows = clips).
///
/// Dimensions constant in both sets (many histogram bins never fill) are split off before the
/// eigen-decompositions: there both covariances are `EPS·I` and uncoupled from the rest, so
/// each adds exactly `EPS` to `Tr √(A₁A₂)` and nothing to the traces.
pub fn frechet(a: &[Vec<f64>], b: &[Vec<f64>]) -> f64 {
    let (m1, s1) = mean_cov(a);
    let (m2, s2) = mean_cov(b);
    let kept: Vec<usize> = (0..m1.len())
        .filter(|&j| s1[(j, j)] > CONSTANT_VARIANCE || s2[(j, j)] > CONSTANT_VARIANCE)
        .collect();
    let constant = (m1.len() - kept.len()) as f64;
    let sub = |s: &DMatrix<f64>| s.select_rows(&kept).select_columns(&kept);
    let (k1, k2) = (sub(&s1), sub(&s2));
    let mean_term = (&m1 - &m2).norm_squared();
    mean_term + k1.trace() + k2.trace() - 2.0 * (tr_sqrt_product(k1, k2) + constant * EPS)
}

/// `Tr √(A₁A₂)` of `A = S + EPS·I`.
fn tr_sqrt_product(s1: DMatrix<f64>, s2: DMatrix<f64>) -> f64 {
    let d = s1.nrows();
    let eye = DMatrix::<f64>::identity(d, d) * EPS;
    let (a1, a2) = (&s1 + &eye, &s2 + &eye);
    // Tr √(A₁A₂) = Σ √λ(A₁^½ A₂ A₁^½), the symmetric form of the same eigenvalues.
    let e1 = SymmetricEigen::new(a1);
    let sqrt1 = &e1.eigenvectors
        * DMatrix::from_diagonal(&e1.eigenvalues.map(|l| l.max(0.0).sqrt()))
        * e1.eigenvectors.transpose();
    let inner = &sqrt1 * a2 * &sqrt1;
    let inner = (&inner + inner.transpose()) * 0.5;
    SymmetricEigen::new(inner)
        .eigenvalues
        .iter()
        .map(|l| l.max(0.0).sqrt())
        .sum()
}

/// FVMD between a predicted and a reference frame sequence.
pub fn fvmd(pred: &[Image], reference: &[Image]) -> Option<f64> {
    fvmd_of_features(&features(pred), &features(reference))
}

/// FVMD from clip features already computed ([`features`]); `None` if either side has no clip.
pub fn fvmd_of_features(pred: &[Vec<f64>], reference: &[Vec<f64>]) -> Option<f64> {
    (!pred.is_empty() && !reference.is_empty()).then(|| frechet(pred, reference))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn single_vector_cases_match_the_reference_sheet() {
        // sensor-reference.md §6.2.
        let cases = [
            ((1.0, 0.0), 6, 0.125),
            ((0.0, 1.0), 4, 0.125),
            ((-1.0, 0.0), 2, 0.125),
            ((0.0, -2.0), 7, 0.25),
            ((-3.0, -4.0), 0, 0.375),
            ((0.3, -0.2), 6, 0.125),
            ((300.0, 0.0), 6, 1.0),
            ((-1e-9, -1.0), 0, 0.125),
            ((1e-9, -1.0), 7, 0.125),
        ];
        for ((dx, dy), bin, w) in cases {
            assert_eq!(angle_bin(dx, dy), bin, "({dx}, {dy})");
            assert_eq!(magnitude_weight(dx, dy), w, "({dx}, {dy})");
        }
        assert_eq!(magnitude_weight(0.0, 0.0), 0.0);
    }

    #[test]
    fn constant_flow_feature_equals_the_hand_computed_histogram() {
        // §6.3: every point moves (+2, 0) px per frame, integer positions.
        let start: Vec<(f64, f64)> = (0..GRID * GRID)
            .map(|p| ((p % GRID) as f64 * 12.0, (p / GRID) as f64 * 12.0))
            .collect();
        let tracks: Vec<Vec<(f64, f64)>> = (0..CLIP)
            .map(|t| {
                start
                    .iter()
                    .map(|&(x, y)| (x + 2.0 * t as f64, y))
                    .collect()
            })
            .collect();
        let f = clip_feature(&tracks);
        let nonzero: Vec<usize> = (0..FEATURE).filter(|&i| f[i] != 0.0).collect();
        assert_eq!(nonzero.len(), 128);
        assert!(nonzero.iter().all(|i| i % 8 == 6));
        for i in (6..128).step_by(8) {
            assert_eq!(f[i], 18.75, "velocity, first time cube, index {i}");
        }
        for i in (134..512).step_by(8) {
            assert_eq!(f[i], 25.0, "velocity, later cubes, index {i}");
        }
        for i in (518..640).step_by(8) {
            assert_eq!(f[i], 12.5, "acceleration, first time cube, index {i}");
        }
        for i in (646..1024).step_by(8) {
            assert_eq!(f[i], 25.0, "acceleration, later cubes, index {i}");
        }
        assert_eq!(f[..512].iter().sum::<f64>(), 1500.0);
        assert_eq!(f[512..].iter().sum::<f64>(), 1400.0);
    }

    #[test]
    fn fvmd_of_a_sequence_with_itself_is_zero_within_epsilon() {
        let frames: Vec<Image> = (0..61)
            .map(|k| {
                crate::eval::metrics::frames::tests::blobs(
                    64,
                    64,
                    (0.3 * k as f64, 0.1 * (k as f64 * 0.2).sin()),
                )
            })
            .collect();
        let f = features(&frames);
        assert_eq!(f.len(), 4);
        let d = frechet(&f, &f);
        // The reference adds ε inside the square root only, so a set scores −2 · 1024 · 10⁻⁵
        // against itself, up to the eigen-solver's rounding on a trace of order 10⁴ (the
        // square root of eigenvalues near zero amplifies it: 10⁻² here is 10⁻⁶ of the trace).
        assert!(d.abs() <= 2.0 * FEATURE as f64 * EPS + 1e-2, "{d}");
        // A still sequence is far from a moving one.
        let still: Vec<Image> = (0..61).map(|_| frames[0].clone()).collect();
        assert!(fvmd(&still, &frames).expect("clips") > 100.0);
    }

    #[test]
    fn grid_points_follow_the_reference_spacing() {
        let g = grid_points(256, 256);
        assert_eq!(g.len(), 400);
        assert_eq!(g[0], (8.0, 8.0));
        assert!((g[1].0 - 20.631_578_947).abs() < 1e-6);
        assert_eq!(g[399], (248.0, 248.0));
        assert_eq!(g[20], (8.0, g[20].1));
    }
}
