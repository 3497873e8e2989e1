//! Fourier transforms for the sensor models and the heatmap metrics: rustfft's plans, made here.
//!
//! rustfft is generic over the float type, so a crate that plans an FFT compiles rustfft's whole
//! algorithm set (scalar, SSE and AVX butterflies: two thirds of the `sensors` crate's LLVM IR
//! when it planned its own) for every float type it plans. Planned here, that code is compiled
//! once for the workspace and not again with every change to a crate that uses it; callers hold
//! the plans as `Arc<dyn Fft<T>>`, which compiles nothing of rustfft's.
//!
//! ```
//! let fft = fft::forward_f64(8);
//! let mut x = vec![fft::Complex64::new(1.0, 0.0); 8];
//! fft.process(&mut x);
//! assert_eq!(x[0], fft::Complex64::new(8.0, 0.0)); // the DC bin of a constant holds its sum
//! ```

pub use rustfft::Fft;
use rustfft::FftPlanner;
pub use rustfft::num_complex::{Complex32, Complex64};
use std::sync::Arc;

/// Forward transform of `len` points, single precision (unnormalised, as rustfft's).
pub fn forward_f32(len: usize) -> Arc<dyn Fft<f32>> {
    FftPlanner::new().plan_fft_forward(len)
}

/// Inverse transform of `len` points, single precision (unnormalised: a round trip scales by
/// `len`).
pub fn inverse_f32(len: usize) -> Arc<dyn Fft<f32>> {
    FftPlanner::new().plan_fft_inverse(len)
}

/// Forward transform of `len` points, double precision (unnormalised).
pub fn forward_f64(len: usize) -> Arc<dyn Fft<f64>> {
    FftPlanner::new().plan_fft_forward(len)
}

/// Inverse transform of `len` points, double precision (unnormalised: a round trip scales by
/// `len`).
pub fn inverse_f64(len: usize) -> Arc<dyn Fft<f64>> {
    FftPlanner::new().plan_fft_inverse(len)
}
