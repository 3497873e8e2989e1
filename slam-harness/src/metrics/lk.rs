//! Pyramidal Lucas–Kanade point tracking (Bouguet, "Pyramidal implementation of the
//! Lucas Kanade feature tracker", Intel, 2000): per level, from coarse to fine, iterate
//! η = G⁻¹ b with G = Σ ∇I ∇Iᵀ and b = Σ (I(x) − J(x + d)) ∇I over the window; the flow found
//! at one level, doubled, seeds the next. 21 × 21 window, 3 levels, at most 20 iterations,
//! stopping at |η| < 0.01 px (the parameters, OpenCV's defaults).

use super::Image;

/// Half window: 21 × 21 pixels.
const HALF_WINDOW: i64 = 10;
/// Pyramid levels.
const LEVELS: usize = 3;
const ITERATIONS: usize = 20;
const EPSILON: f64 = 0.01;

/// Halves an image with the [1 2 1]/4 kernel in each direction.
fn downsample(img: &Image) -> Image {
    let (w, h) = (img.width.div_ceil(2), img.height.div_ceil(2));
    let mut out = Image::zeros(w, h);
    let tap = |x: i64, y: i64| {
        img.at(
            x.clamp(0, img.width as i64 - 1),
            y.clamp(0, img.height as i64 - 1),
        )
    };
    for y in 0..h as i64 {
        for x in 0..w as i64 {
            let (cx, cy) = (2 * x, 2 * y);
            let mut v = 0.0;
            for (dy, wy) in [(-1, 0.25), (0, 0.5), (1, 0.25)] {
                for (dx, wx) in [(-1, 0.25), (0, 0.5), (1, 0.25)] {
                    v += wx * wy * tap(cx + dx, cy + dy);
                }
            }
            out.pixels[y as usize * w + x as usize] = v;
        }
    }
    out
}

fn pyramid(img: &Image) -> Vec<Image> {
    let mut levels = vec![img.clone()];
    for _ in 1..LEVELS {
        let next = downsample(levels.last().unwrap_or(img));
        levels.push(next);
    }
    levels
}

/// Tracks `points` (x, y pixels) from `a` to `b`; returns their positions in `b`.
pub fn track(a: &Image, b: &Image, points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let pa = pyramid(a);
    let pb = pyramid(b);
    points
        .iter()
        .map(|&(px, py)| {
            let mut g = (0.0, 0.0);
            for level in (0..LEVELS).rev() {
                let (i, j) = (&pa[level], &pb[level]);
                let scale = (1u32 << level) as f64;
                let (x, y) = (px / scale, py / scale);
                // Spatial gradient matrix over the window (central differences).
                let (mut gxx, mut gxy, mut gyy) = (0.0, 0.0, 0.0);
                let mut grads =
                    Vec::with_capacity(((2 * HALF_WINDOW + 1) * (2 * HALF_WINDOW + 1)) as usize);
                for dy in -HALF_WINDOW..=HALF_WINDOW {
                    for dx in -HALF_WINDOW..=HALF_WINDOW {
                        let (sx, sy) = (x + dx as f64, y + dy as f64);
                        let ix = 0.5 * (i.sample(sx + 1.0, sy) - i.sample(sx - 1.0, sy));
                        let iy = 0.5 * (i.sample(sx, sy + 1.0) - i.sample(sx, sy - 1.0));
                        gxx += ix * ix;
                        gxy += ix * iy;
                        gyy += iy * iy;
                        grads.push((sx, sy, ix, iy, i.sample(sx, sy)));
                    }
                }
                let det = gxx * gyy - gxy * gxy;
                let mut v = (0.0, 0.0);
                if det.abs() > 1e-12 {
                    for _ in 0..ITERATIONS {
                        let (mut bx, mut by) = (0.0, 0.0);
                        for &(sx, sy, ix, iy, iv) in &grads {
                            let diff = iv - j.sample(sx + g.0 + v.0, sy + g.1 + v.1);
                            bx += diff * ix;
                            by += diff * iy;
                        }
                        let eta = ((gyy * bx - gxy * by) / det, (gxx * by - gxy * bx) / det);
                        v = (v.0 + eta.0, v.1 + eta.1);
                        if eta.0.hypot(eta.1) < EPSILON {
                            break;
                        }
                    }
                }
                g = if level > 0 {
                    (2.0 * (g.0 + v.0), 2.0 * (g.1 + v.1))
                } else {
                    (g.0 + v.0, g.1 + v.1)
                };
            }
            (px + g.0, py + g.1)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::frames::tests::blobs;

    #[test]
    fn lk_recovers_a_known_sub_pixel_shift_within_a_tenth_of_a_pixel() {
        let shift = (0.37, -0.62);
        let a = blobs(64, 64, (0.0, 0.0));
        let b = blobs(64, 64, shift);
        let points = [(20.0, 18.0), (40.0, 30.0), (27.0, 45.0), (32.0, 32.0)];
        for (p, q) in points.iter().zip(track(&a, &b, &points)) {
            let (dx, dy) = (q.0 - p.0, q.1 - p.1);
            assert!(
                (dx - shift.0).abs() < 0.1 && (dy - shift.1).abs() < 0.1,
                "at {p:?}: ({dx:.3}, {dy:.3})"
            );
        }
    }

    #[test]
    fn lk_follows_a_larger_shift_through_the_pyramid() {
        let a = blobs(64, 64, (0.0, 0.0));
        let b = blobs(64, 64, (4.3, 2.2));
        let q = track(&a, &b, &[(27.0, 45.0)])[0];
        assert!(
            (q.0 - 31.3).abs() < 0.2 && (q.1 - 47.2).abs() < 0.2,
            "{q:?}"
        );
    }
}
