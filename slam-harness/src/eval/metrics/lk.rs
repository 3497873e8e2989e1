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

/// One axis of a bilinear sample, clamped as [`Image::sample`] clamps: the two pixel indices
/// and the weight of the second.
#[derive(Debug, Clone, Copy)]
struct Tap {
    lo: usize,
    hi: usize,
    frac: f64,
}

impl Tap {
    fn new(coord: f64, size: usize) -> Tap {
        let c = coord.clamp(0.0, (size - 1) as f64);
        let lo = c.floor() as i64;
        Tap {
            lo: lo as usize,
            hi: (lo + 1).min(size as i64 - 1) as usize,
            frac: c - lo as f64,
        }
    }
}

/// Bilinear sample from a column and a row tap: the arithmetic of [`Image::sample`], so the
/// value is bit-identical; bilinear sampling is separable, so a window needs only one tap
/// per column and one per row instead of a floor per pixel. ([`sample_grid`] is this over a
/// whole window.)
#[cfg(test)]
fn sample(img: &Image, col: Tap, row: Tap) -> f64 {
    let v = |x: usize, y: usize| img.pixels[y * img.width + x] as f64;
    (v(col.lo, row.lo) * (1.0 - col.frac) + v(col.hi, row.lo) * col.frac) * (1.0 - row.frac)
        + (v(col.lo, row.hi) * (1.0 - col.frac) + v(col.hi, row.hi) * col.frac) * row.frac
}

/// Taps for the coordinates `(base + d) + shift`, d = −HALF_WINDOW − 1 … HALF_WINDOW + 1 (the
/// window and the one-pixel border its central differences need).
fn taps(base: f64, shift: f64, size: usize, out: &mut Vec<Tap>) {
    out.clear();
    out.extend(
        (-HALF_WINDOW - 1..=HALF_WINDOW + 1).map(|d| Tap::new(base + d as f64 + shift, size)),
    );
}

/// Bilinear samples at every (column tap, row tap) pair, row-major into `out`:
/// `out[r · cols.len() + c] = sample(img, cols[c], rows[r])`, bit for bit. Each image row's
/// horizontal interpolation is computed once into `rows_buf` and shared by the (up to two)
/// window rows that read it, which halves the arithmetic of a window.
fn sample_grid(
    img: &Image,
    cols: &[Tap],
    rows: &[Tap],
    rows_buf: &mut Vec<f64>,
    out: &mut Vec<f64>,
) {
    let n = cols.len();
    // Row taps are monotone (coordinates ascend, clamping preserves order).
    let y0 = rows.first().map_or(0, |t| t.lo);
    let y1 = rows.last().map_or(0, |t| t.hi);
    rows_buf.clear();
    for y in y0..=y1 {
        let line = &img.pixels[y * img.width..(y + 1) * img.width];
        rows_buf.extend(
            cols.iter()
                .map(|t| line[t.lo] as f64 * (1.0 - t.frac) + line[t.hi] as f64 * t.frac),
        );
    }
    out.clear();
    for t in rows {
        let lo = &rows_buf[(t.lo - y0) * n..(t.lo - y0 + 1) * n];
        let hi = &rows_buf[(t.hi - y0) * n..(t.hi - y0 + 1) * n];
        out.extend(
            lo.iter()
                .zip(hi)
                .map(|(a, b)| a * (1.0 - t.frac) + b * t.frac),
        );
    }
}

/// Tracks `points` (x, y pixels) from `a` to `b`; returns their positions in `b`.
pub fn track(a: &Image, b: &Image, points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let pa = pyramid(a);
    let pb = pyramid(b);
    let side = (2 * HALF_WINDOW + 1) as usize;
    let border = side + 2;
    let (mut cols, mut rows) = (Vec::new(), Vec::new());
    let (mut rows_buf, mut grid) = (Vec::new(), Vec::new());
    let mut window: Vec<(f64, f64, f64)> = Vec::with_capacity(side * side);
    points
        .iter()
        .map(|&(px, py)| {
            let mut g = (0.0, 0.0);
            for level in (0..LEVELS).rev() {
                let (i, j) = (&pa[level], &pb[level]);
                let scale = (1u32 << level) as f64;
                let (x, y) = (px / scale, py / scale);
                // Spatial gradient matrix over the window (central differences); grid row and
                // column k + 1 are the window offset k.
                taps(x, 0.0, i.width, &mut cols);
                taps(y, 0.0, i.height, &mut rows);
                sample_grid(i, &cols, &rows, &mut rows_buf, &mut grid);
                let at = |r: usize, c: usize| grid[r * border + c];
                let (mut gxx, mut gxy, mut gyy) = (0.0, 0.0, 0.0);
                window.clear();
                for r in 1..=side {
                    for c in 1..=side {
                        let ix = 0.5 * (at(r, c + 1) - at(r, c - 1));
                        let iy = 0.5 * (at(r + 1, c) - at(r - 1, c));
                        gxx += ix * ix;
                        gxy += ix * iy;
                        gyy += iy * iy;
                        window.push((ix, iy, at(r, c)));
                    }
                }
                let det = gxx * gyy - gxy * gxy;
                let mut v = (0.0, 0.0);
                if det.abs() > 1e-12 {
                    for _ in 0..ITERATIONS {
                        taps(x, g.0 + v.0, j.width, &mut cols);
                        taps(y, g.1 + v.1, j.height, &mut rows);
                        // The window itself, without the border: `grid[k]` is window pixel k.
                        sample_grid(
                            j,
                            &cols[1..=side],
                            &rows[1..=side],
                            &mut rows_buf,
                            &mut grid,
                        );
                        let (mut bx, mut by) = (0.0, 0.0);
                        for (&(ix, iy, iv), &jv) in window.iter().zip(&grid) {
                            let diff = iv - jv;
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
    use crate::eval::metrics::frames::tests::blobs;

    #[test]
    fn separable_taps_sample_exactly_as_the_image_does() {
        let img = blobs(64, 48, (0.0, 0.0));
        let coords = [-3.2, 0.0, 0.4, 17.5, 31.999, 46.7, 47.0, 62.3, 63.0, 70.1];
        for &x in &coords {
            for &y in &coords {
                let fast = sample(&img, Tap::new(x, img.width), Tap::new(y, img.height));
                assert_eq!(fast, img.sample(x, y), "at ({x}, {y})");
            }
        }
    }

    #[test]
    fn a_sampled_grid_equals_sampling_each_pixel() {
        let img = blobs(64, 48, (0.0, 0.0));
        let (mut cols, mut rows, mut buf, mut grid) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        // Inside, across each border, and wholly outside (every tap clamped).
        for (x, y) in [(30.3, 20.7), (2.5, 45.2), (61.9, 1.1), (-40.0, 90.0)] {
            taps(x, 0.0, img.width, &mut cols);
            taps(y, 0.0, img.height, &mut rows);
            sample_grid(&img, &cols, &rows, &mut buf, &mut grid);
            assert_eq!(grid.len(), cols.len() * rows.len());
            for (r, &row) in rows.iter().enumerate() {
                for (c, &col) in cols.iter().enumerate() {
                    assert_eq!(
                        grid[r * cols.len() + c],
                        sample(&img, col, row),
                        "({x}, {y}) r {r} c {c}"
                    );
                }
            }
        }
    }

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
