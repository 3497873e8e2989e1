//! The shared range-azimuth grid every modality is rendered on, and heatmaps on it.
//!
//! One polar grid in the sensor frame (DESIGN.md): azimuth −fov/2..+fov/2 (default ±50°),
//! range 0..range_max (default 5 m), `range_bins × azimuth_bins` cells (default 128 × 128).
//! Values are in [0, 1]; shards store them as `u8 = round(255 v)`.
//!
//! Layout: row-major `[range][azimuth]`; row 0 is the nearest range bin; column 0 is the most
//! negative azimuth (the sensor's right), azimuth growing counter-clockwise (to the left).

use serde::{Deserialize, Serialize};

/// How heatmap values are stored, written into every manifest.
pub const HEATMAP_ENCODING: &str = "mono8: u8 = round(255 * v), v in [0, 1]; row-major \
[range][azimuth]; row 0 = nearest range bin; column 0 = azimuth -fov/2 (sensor's right), \
azimuth increasing counter-clockwise";

/// The range-azimuth grid.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Grid {
    /// Number of azimuth bins (image columns). (default: 128)
    pub azimuth_bins: u32,
    /// Number of range bins (image rows). (default: 128)
    pub range_bins: u32,
    /// Full azimuth field of view, degrees, centred on the sensor's x axis. (default: 100)
    pub fov_deg: f64,
    /// Far edge of the last range bin, metres. (default: 5.0)
    pub range_max_m: f64,
}

impl Default for Grid {
    fn default() -> Self {
        Grid {
            azimuth_bins: 128,
            range_bins: 128,
            fov_deg: 100.0,
            range_max_m: 5.0,
        }
    }
}

impl Grid {
    /// The 64 × 64 grid of quick runs.
    pub fn quick() -> Self {
        Grid {
            azimuth_bins: 64,
            range_bins: 64,
            ..Grid::default()
        }
    }

    /// Checks the grid is usable; the error names the bad field.
    pub fn validate(&self) -> Result<(), sim::field::FieldError> {
        if !(8..=1024).contains(&self.azimuth_bins) {
            return Err(sim::field::FieldError::new(
                "grid.azimuth_bins",
                format!("must be in 8..=1024, got {}", self.azimuth_bins),
            ));
        }
        if !(8..=1024).contains(&self.range_bins) {
            return Err(sim::field::FieldError::new(
                "grid.range_bins",
                format!("must be in 8..=1024, got {}", self.range_bins),
            ));
        }
        if !(self.fov_deg > 0.0 && self.fov_deg <= 360.0) {
            return Err(sim::field::FieldError::new(
                "grid.fov_deg",
                format!("must be in (0, 360], got {}", self.fov_deg),
            ));
        }
        if !(self.range_max_m > 0.0 && self.range_max_m <= 100.0) {
            return Err(sim::field::FieldError::new(
                "grid.range_max_m",
                format!("must be in (0, 100], got {}", self.range_max_m),
            ));
        }
        Ok(())
    }

    /// Azimuth of the grid's right edge, radians.
    pub fn azimuth_min_rad(&self) -> f64 {
        -0.5 * self.fov_deg.to_radians()
    }

    /// Width of one azimuth bin, radians.
    pub fn azimuth_step_rad(&self) -> f64 {
        self.fov_deg.to_radians() / self.azimuth_bins as f64
    }

    /// Depth of one range bin, metres.
    pub fn range_step_m(&self) -> f64 {
        self.range_max_m / self.range_bins as f64
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.azimuth_bins as usize * self.range_bins as usize
    }

    /// Whether the grid has no cells (never, for a validated grid).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Centre azimuth of column `j`, radians.
    pub fn azimuth_of(&self, j: usize) -> f64 {
        self.azimuth_min_rad() + (j as f64 + 0.5) * self.azimuth_step_rad()
    }

    /// Centre range of row `i`, metres.
    pub fn range_of(&self, i: usize) -> f64 {
        (i as f64 + 0.5) * self.range_step_m()
    }

    /// The column holding azimuth `az_rad`, if inside the field of view.
    pub fn azimuth_bin(&self, az_rad: f64) -> Option<usize> {
        let u = (az_rad - self.azimuth_min_rad()) / self.azimuth_step_rad();
        (u >= 0.0 && u < self.azimuth_bins as f64).then_some(u as usize)
    }

    /// The row holding range `range_m`, if inside the grid.
    pub fn range_bin(&self, range_m: f64) -> Option<usize> {
        let u = range_m / self.range_step_m();
        (u >= 0.0 && u < self.range_bins as f64).then_some(u as usize)
    }
}

/// Values on a grid, `[range][azimuth]` row-major, in [0, 1].
#[derive(Debug, Clone, PartialEq)]
pub struct Heatmap {
    /// The grid the values live on.
    pub grid: Grid,
    /// `range_bins × azimuth_bins` values.
    pub values: Vec<f32>,
}

impl Heatmap {
    /// An all-zero heatmap.
    pub fn zeros(grid: Grid) -> Self {
        Heatmap {
            grid,
            values: vec![0.0; grid.len()],
        }
    }

    /// The value at (range row `i`, azimuth column `j`).
    pub fn at(&self, i: usize, j: usize) -> f32 {
        self.values[i * self.grid.azimuth_bins as usize + j]
    }

    /// Quantises to `u8 = round(255 v)` with v clamped to [0, 1].
    pub fn to_u8(&self) -> Vec<u8> {
        self.values
            .iter()
            .map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
            .collect()
    }

    /// Rebuilds from quantised values; `None` if the length does not match the grid.
    pub fn from_u8(grid: Grid, data: &[u8]) -> Option<Self> {
        (data.len() == grid.len()).then(|| Heatmap {
            grid,
            values: data.iter().map(|&b| b as f32 / 255.0).collect(),
        })
    }

    /// (row, column) of the largest value (the first one on ties).
    pub fn argmax(&self) -> (usize, usize) {
        let (k, _) = self
            .values
            .iter()
            .enumerate()
            .fold(
                (0, f32::NEG_INFINITY),
                |a, (k, &v)| if v > a.1 { (k, v) } else { a },
            );
        let w = self.grid.azimuth_bins as usize;
        (k / w, k % w)
    }

    /// Adds a point return at (`range_m`, `az_rad`) as a separable Gaussian footprint of
    /// `sigma_bins` (range, azimuth), keeping the larger value in each cell.
    pub fn splat_max(&mut self, range_m: f64, az_rad: f64, sigma_bins: (f64, f64), value: f32) {
        let g = self.grid;
        let u = range_m / g.range_step_m() - 0.5;
        let v = (az_rad - g.azimuth_min_rad()) / g.azimuth_step_rad() - 0.5;
        let reach = (3.0 * sigma_bins.0.max(sigma_bins.1)).ceil() as i64;
        let (ui, vi) = (u.round() as i64, v.round() as i64);
        let w = g.azimuth_bins as i64;
        for i in (ui - reach).max(0)..=(ui + reach).min(g.range_bins as i64 - 1) {
            let dr = (i as f64 - u) / sigma_bins.0;
            for j in (vi - reach).max(0)..=(vi + reach).min(w - 1) {
                let da = (j as f64 - v) / sigma_bins.1;
                let x = value * (-0.5 * (dr * dr + da * da)).exp() as f32;
                let cell = &mut self.values[(i * w + j) as usize];
                if x > *cell {
                    *cell = x;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bins_and_centres_agree() {
        let g = Grid::default();
        assert_eq!(g.azimuth_bin(0.0), Some(64));
        assert_eq!(g.azimuth_bin(g.azimuth_of(10)), Some(10));
        assert_eq!(g.range_bin(g.range_of(77)), Some(77));
        assert_eq!(g.azimuth_bin(51f64.to_radians()), None);
        assert_eq!(g.range_bin(5.0), None);
        assert!((g.range_step_m() - 0.0390625).abs() < 1e-12);
    }

    #[test]
    fn splat_peaks_in_the_cell_of_the_return() {
        let g = Grid::default();
        let mut h = Heatmap::zeros(g);
        h.splat_max(2.0, (-20f64).to_radians(), (0.7, 0.7), 1.0);
        assert_eq!(
            h.argmax(),
            (
                g.range_bin(2.0).expect("in"),
                g.azimuth_bin((-20f64).to_radians()).expect("in")
            )
        );
    }

    #[test]
    fn quantisation_round_trips_within_half_a_step() {
        let g = Grid::quick();
        let mut h = Heatmap::zeros(g);
        for (k, v) in h.values.iter_mut().enumerate() {
            *v = (k % 97) as f32 / 96.0;
        }
        let back = Heatmap::from_u8(g, &h.to_u8()).expect("same grid");
        for (a, b) in h.values.iter().zip(&back.values) {
            assert!((a - b).abs() <= 0.5 / 255.0 + 1e-6);
        }
    }
}
