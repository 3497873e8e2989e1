//! The paper's frame and temporal metrics on heatmap sequences, and their correlations.
//!
//! - [`frames`]: PSNR, and the correlation-peak distance between the frame-to-frame shifts of
//!   a predicted and a reference sequence;
//! - [`lk`]: pyramidal Lucas–Kanade point tracking;
//! - [`fvmd`]: the Fréchet Video Motion Distance with LK tracks in place of PIPs++;
//! - [`correlation`]: Pearson, Spearman and Kendall with p-values;
//! - [`compare`]: all of them for a predicted sequence against its reference.

pub mod compare;
pub mod correlation;
pub mod frames;
pub mod fvmd;
pub mod lk;

/// A grey image, row-major, values in [0, 1].
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// `height × width` values.
    pub pixels: Vec<f32>,
}

impl Image {
    /// An all-zero image.
    pub fn zeros(width: usize, height: usize) -> Self {
        Image {
            width,
            height,
            pixels: vec![0.0; width * height],
        }
    }

    /// The value at (x, y), zero outside.
    pub fn at(&self, x: i64, y: i64) -> f32 {
        if x < 0 || y < 0 || x >= self.width as i64 || y >= self.height as i64 {
            return 0.0;
        }
        self.pixels[y as usize * self.width + x as usize]
    }

    /// Bilinear sample at (x, y), edge values clamped.
    pub fn sample(&self, x: f64, y: f64) -> f64 {
        let xc = x.clamp(0.0, (self.width - 1) as f64);
        let yc = y.clamp(0.0, (self.height - 1) as f64);
        let (x0, y0) = (xc.floor() as i64, yc.floor() as i64);
        let (fx, fy) = (xc - x0 as f64, yc - y0 as f64);
        let (x1, y1) = (
            (x0 + 1).min(self.width as i64 - 1),
            (y0 + 1).min(self.height as i64 - 1),
        );
        let v = |x: i64, y: i64| self.pixels[y as usize * self.width + x as usize] as f64;
        (v(x0, y0) * (1.0 - fx) + v(x1, y0) * fx) * (1.0 - fy)
            + (v(x0, y1) * (1.0 - fx) + v(x1, y1) * fx) * fy
    }
}

impl From<&sensors::grid::Heatmap> for Image {
    fn from(h: &sensors::grid::Heatmap) -> Self {
        Image {
            width: h.grid.azimuth_bins as usize,
            height: h.grid.range_bins as usize,
            pixels: h.values.clone(),
        }
    }
}
