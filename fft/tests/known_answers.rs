//! Known answers of the plans. An integration test rather than unit tests: a unit-test build
//! compiles the crate again, and with it all of rustfft's algorithms, which this crate exists to
//! compile once.

use fft::{Complex32, Complex64, forward_f32, forward_f64, inverse_f32, inverse_f64};

#[test]
fn a_round_trip_scales_by_the_length_in_both_precisions() {
    let n = 12;
    let x32: Vec<Complex32> = (0..n)
        .map(|k| Complex32::new(k as f32, -(k as f32)))
        .collect();
    let mut y32 = x32.clone();
    forward_f32(n).process(&mut y32);
    inverse_f32(n).process(&mut y32);
    for (a, b) in x32.iter().zip(&y32) {
        assert!((a * n as f32 - b).norm() < 1e-4, "{a} {b}");
    }
    let x64: Vec<Complex64> = (0..n)
        .map(|k| Complex64::new(0.5 * k as f64, 1.0))
        .collect();
    let mut y64 = x64.clone();
    forward_f64(n).process(&mut y64);
    inverse_f64(n).process(&mut y64);
    for (a, b) in x64.iter().zip(&y64) {
        assert!((a * n as f64 - b).norm() < 1e-12, "{a} {b}");
    }
}

#[test]
fn a_tone_lands_in_its_bin() {
    // e^{2πi·3k/16}: all energy in bin 3 of a forward transform.
    let n = 16;
    let mut x: Vec<Complex64> = (0..n)
        .map(|k| Complex64::from_polar(1.0, std::f64::consts::TAU * 3.0 * k as f64 / n as f64))
        .collect();
    forward_f64(n).process(&mut x);
    for (k, v) in x.iter().enumerate() {
        let expected = if k == 3 { n as f64 } else { 0.0 };
        assert!((v.norm() - expected).abs() < 1e-9, "bin {k}: {v}");
    }
}
