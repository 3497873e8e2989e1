//! Per-frame PSNR and the correlation-peak distance.
//!
//! PSNR = 10 log₁₀(1 / MSE) for images in [0, 1]. The correlation peak of two consecutive
//! frames is the shift (dx, dy) maximising their 2D cross-correlation (means removed; computed
//! by FFT, zero-padded so it does not wrap); the peak distance of a prediction is
//! ‖peak(pred_{t−1}, pred_t) − peak(ref_{t−1}, ref_t)‖ in pixels, averaged over t — how far
//! the predicted frame-to-frame motion is from the reference's (the paper's §IV-B).

use super::Image;
use fft::Complex32;

/// PSNR of `pred` against `reference`, dB (∞ for identical images).
pub fn psnr(pred: &Image, reference: &Image) -> f64 {
    let mse = pred
        .pixels
        .iter()
        .zip(&reference.pixels)
        .map(|(a, b)| ((a - b) as f64).powi(2))
        .sum::<f64>()
        / pred.pixels.len().max(1) as f64;
    if mse == 0.0 {
        f64::INFINITY
    } else {
        10.0 * (1.0 / mse).log10()
    }
}

/// The integer shift (dx, dy) of `b` relative to `a` maximising their cross-correlation:
/// b(x + dx, y + dy) ≈ a(x, y).
pub fn correlation_peak(a: &Image, b: &Image) -> (i64, i64) {
    let (w, h) = (a.width, a.height);
    let (pw, ph) = ((2 * w).next_power_of_two(), (2 * h).next_power_of_two());
    let mean = |img: &Image| img.pixels.iter().sum::<f32>() / img.pixels.len().max(1) as f32;
    let pad = |img: &Image, m: f32| {
        let mut out = vec![Complex32::new(0.0, 0.0); pw * ph];
        for y in 0..h {
            for x in 0..w {
                out[y * pw + x] = Complex32::new(img.pixels[y * w + x] - m, 0.0);
            }
        }
        out
    };
    let mut fa = pad(a, mean(a));
    let mut fb = pad(b, mean(b));
    let (row, col) = (fft::forward_f32(pw), fft::forward_f32(ph));
    let (irow, icol) = (fft::inverse_f32(pw), fft::inverse_f32(ph));
    let fft2 = |buf: &mut Vec<Complex32>, row: &dyn fft::Fft<f32>, col: &dyn fft::Fft<f32>| {
        for r in buf.chunks_mut(pw) {
            row.process(r);
        }
        let mut column = vec![Complex32::new(0.0, 0.0); ph];
        for x in 0..pw {
            for y in 0..ph {
                column[y] = buf[y * pw + x];
            }
            col.process(&mut column);
            for y in 0..ph {
                buf[y * pw + x] = column[y];
            }
        }
    };
    fft2(&mut fa, row.as_ref(), col.as_ref());
    fft2(&mut fb, row.as_ref(), col.as_ref());
    // corr(d) = Σ a(x) b(x + d)  ⇔  F⁻¹(conj(A) · B).
    let mut prod: Vec<Complex32> = fa.iter().zip(&fb).map(|(x, y)| x.conj() * y).collect();
    fft2(&mut prod, irow.as_ref(), icol.as_ref());
    let (mut best, mut at) = (f32::NEG_INFINITY, (0i64, 0i64));
    for y in 0..ph {
        for x in 0..pw {
            let v = prod[y * pw + x].re;
            if v > best {
                best = v;
                let dx = if x > pw / 2 {
                    x as i64 - pw as i64
                } else {
                    x as i64
                };
                let dy = if y > ph / 2 {
                    y as i64 - ph as i64
                } else {
                    y as i64
                };
                at = (dx, dy);
            }
        }
    }
    at
}

/// The correlation peak of every consecutive pair of `frames` (time order).
pub fn peak_shifts(frames: &[Image]) -> Vec<(i64, i64)> {
    frames
        .windows(2)
        .map(|w| correlation_peak(&w[0], &w[1]))
        .collect()
}

/// Mean distance between two sequences of frame-to-frame shifts, pixels (0 if empty).
pub fn shift_distance(pred: &[(i64, i64)], reference: &[(i64, i64)]) -> f64 {
    let n = pred.len().min(reference.len());
    if n == 0 {
        return 0.0;
    }
    let total: f64 = pred
        .iter()
        .zip(reference)
        .map(|(p, r)| (((p.0 - r.0) as f64).powi(2) + ((p.1 - r.1) as f64).powi(2)).sqrt())
        .sum();
    total / n as f64
}

/// Fraction of shifts that are not (0, 0): how often the integer peak sees motion at all.
/// Where frames are close in time (30–40 Hz on a 7.8 cm range bin) most shifts are zero, and
/// the peak distance is then mostly the reference's own motion.
pub fn moving_fraction(shifts: &[(i64, i64)]) -> f64 {
    if shifts.is_empty() {
        return 0.0;
    }
    shifts.iter().filter(|&&s| s != (0, 0)).count() as f64 / shifts.len() as f64
}

/// Mean correlation-peak distance of `pred` against `reference`, pixels; both sequences of
/// equal length, frames in time order.
pub fn peak_distance(pred: &[Image], reference: &[Image]) -> f64 {
    let n = pred.len().min(reference.len());
    shift_distance(&peak_shifts(&pred[..n]), &peak_shifts(&reference[..n]))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) fn blobs(w: usize, h: usize, shift: (f64, f64)) -> Image {
        let mut img = Image::zeros(w, h);
        let centres = [
            (20.0, 18.0, 4.0),
            (40.0, 30.0, 3.0),
            (27.0, 45.0, 5.0),
            (50.0, 12.0, 2.5),
        ];
        for y in 0..h {
            for x in 0..w {
                let mut v = 0.0;
                for (cx, cy, s) in centres {
                    let (dx, dy) = (x as f64 - cx - shift.0, y as f64 - cy - shift.1);
                    v += (-(dx * dx + dy * dy) / (2.0 * s * s)).exp();
                }
                img.pixels[y * w + x] = v.min(1.0) as f32;
            }
        }
        img
    }

    #[test]
    fn psnr_of_known_error() {
        let a = Image::zeros(8, 8);
        let mut b = a.clone();
        for v in &mut b.pixels {
            *v = 0.1;
        }
        assert!((psnr(&a, &b) - 20.0).abs() < 1e-4);
        assert!(psnr(&a, &a).is_infinite());
    }

    #[test]
    fn the_correlation_peak_of_a_frame_and_its_3_pixel_shift_is_3() {
        let a = blobs(64, 64, (0.0, 0.0));
        let b = blobs(64, 64, (3.0, 0.0));
        assert_eq!(correlation_peak(&a, &b), (3, 0));
        let c = blobs(64, 64, (-2.0, 5.0));
        assert_eq!(correlation_peak(&a, &c), (-2, 5));
        // A prediction that stands still while the reference moves 3 px per frame is 3 px off.
        let moving: Vec<Image> = (0..4)
            .map(|k| blobs(64, 64, (3.0 * k as f64, 0.0)))
            .collect();
        let still: Vec<Image> = (0..4).map(|_| blobs(64, 64, (0.0, 0.0))).collect();
        assert!((peak_distance(&still, &moving) - 3.0).abs() < 1e-12);
        assert_eq!(peak_distance(&moving, &moving), 0.0);
        assert_eq!(moving_fraction(&peak_shifts(&moving)), 1.0);
        assert_eq!(moving_fraction(&peak_shifts(&still)), 0.0);
    }
}
