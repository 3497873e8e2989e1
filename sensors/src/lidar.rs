//! Hokuyo UST-20LX 2D LiDAR.
//!
//! Constants (`shared/reference/sensor-reference.md` §3): 905 nm; 270° scanned in 0.25° steps
//! (1081 beams); 25 ms per scan (40 Hz); 0.06–20 m; accuracy ±40 mm, read here as 3σ, so
//! σ = 13 mm. Ranges are reported in whole millimetres, as the sensor's SCIP protocol does.
//!
//! Per beam:
//! 1. Cast the ray (sensor frame → world frame). A transparent surface (clear glass at
//!    905 nm) passes the beam with probability equal to its transparency; the ray goes on.
//! 2. Return power of an extended Lambertian target, P ∝ ρ cos θ / r² (the LiDAR equation
//!    for a target larger than the spot). The detection threshold sits where a 10 %
//!    reflectance target at normal incidence fades out at 8 m — Hokuyo's usual
//!    "guaranteed range at 10 % reflectance" figure for this class; the reference sheet marks
//!    the exact UST-20LX value as not found, so this is the documented assumption. Absorbers
//!    (black foam, ρ ≈ 0.02) therefore drop out beyond ≈ 3.6 m. With noise on, detection is
//!    a logistic function of SNR in dB (1.5 dB scale) rather than a hard step.
//! 3. Grazing incidence: the spot smears along the surface and the echo pulse stretches; the
//!    UST's detector loses it. Modelled as a detection probability falling linearly from 1 at
//!    75° to 0 at 88° incidence (an assumption in the spirit of the helios++ model).
//! 4. Range noise N(0, σ²·(1 + 1/SNR)): noisier near the detection limit.
//! 5. Mixed pixels: where neighbouring beams differ in range by more than 10 cm, the beam's
//!    footprint (3 mrad divergence, the helios++ assumption for the UST family) is sampled by
//!    four sub-rays; if it straddles the edge, the reported range is the power-weighted mean
//!    of the two surfaces — the classic "veiling" points between foreground and background
//!    (Hebert & Krotkov, "3D measurements from imaging laser radars", IVC 10(3), 1992).

use crate::faults::Touch;
use crate::faults::glass::{LidarFaults, Mirror};
use crate::grid::{Grid, Heatmap};
use glam::DVec2;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use sim::field::FieldError;
use sim::{Pose2, RayCaster};

/// UST-20LX parameters. Defaults are the datasheet values cited in the module docs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LidarConfig {
    /// Scanned field of view, degrees. (default: 270)
    pub fov_deg: f64,
    /// Angular step between beams, degrees. (default: 0.25)
    pub step_deg: f64,
    /// Scan rate, Hz. (default: 40)
    pub rate_hz: f64,
    /// Shortest reported range, metres. (default: 0.06)
    pub range_min_m: f64,
    /// Longest reported range, metres. (default: 20)
    pub range_max_m: f64,
    /// 1σ range noise at high SNR, metres. (default: 0.013)
    pub range_sigma_m: f64,
    /// Whether noise, random dropouts and random glass pass-through are on. Off gives the
    /// exact geometry (for known-answer tests): detections by hard threshold. (default: true)
    pub noise: bool,
}

impl Default for LidarConfig {
    fn default() -> Self {
        LidarConfig {
            fov_deg: 270.0,
            step_deg: 0.25,
            rate_hz: 40.0,
            range_min_m: 0.06,
            range_max_m: 20.0,
            range_sigma_m: 0.013,
            noise: true,
        }
    }
}

/// Reflectance at which the detection threshold is set, and the range at which such a target
/// fades out at normal incidence (module docs, step 2).
pub(crate) const THRESHOLD_REFLECTANCE: f64 = 0.10;
pub(crate) const THRESHOLD_RANGE_M: f64 = 8.0;
/// Grazing-incidence dropout ramp, degrees (module docs, step 3).
const GRAZING_START_DEG: f64 = 75.0;
const GRAZING_END_DEG: f64 = 88.0;
/// Beam divergence, radians (module docs, step 5).
const DIVERGENCE_RAD: f64 = 0.003;
/// Depth step between neighbouring beams that marks an edge, metres.
const EDGE_STEP_M: f64 = 0.10;
/// Most transparent surfaces one beam passes through.
const MAX_PASSES: usize = 8;

/// One scan, in the sensor frame.
#[derive(Debug, Clone, PartialEq)]
pub struct LaserScan {
    /// Bearing of the first beam, radians (counter-clockwise from the sensor's x axis).
    pub angle_min_rad: f64,
    /// Angle between beams, radians.
    pub angle_step_rad: f64,
    /// Range per beam, metres, whole millimetres; `f64::INFINITY` for no return.
    pub ranges_m: Vec<f64>,
    /// Intensity per beam (arbitrary units ∝ ρ cos θ / r², whole numbers); 0 for no return.
    pub intensities: Vec<f64>,
    /// Rays cast to make the scan (beams, glass pass-throughs, mixed-pixel sub-rays).
    pub rays_cast: u64,
}

/// The UST-20LX model.
#[derive(Debug, Clone)]
pub struct Lidar {
    config: LidarConfig,
    beams: usize,
}

/// A surface the beam met.
#[derive(Debug, Clone, Copy)]
struct Echo {
    range_m: f64,
    /// Relative return power (ρ cos θ / r²).
    power: f64,
    cos_incidence: f64,
}

impl Lidar {
    /// A LiDAR with `config`, which must pass [`LidarConfig::validate`].
    pub fn new(config: LidarConfig) -> Self {
        let beams = (config.fov_deg / config.step_deg).round() as usize + 1;
        Lidar { config, beams }
    }

    /// The configuration.
    pub fn config(&self) -> &LidarConfig {
        &self.config
    }

    /// Beams per scan (1081 for the UST-20LX).
    pub fn beams(&self) -> usize {
        self.beams
    }

    /// Scan period, nanoseconds (25 ms at 40 Hz).
    pub fn period_ns(&self) -> i64 {
        (1e9 / self.config.rate_hz).round() as i64
    }

    fn angle_min_rad(&self) -> f64 {
        -0.5 * self.config.fov_deg.to_radians()
    }

    /// The first echo strong enough to be seen along `dir`, after transparent surfaces; with
    /// a `mirror` (beam `beam` of a scan under `lidar.glass`), a transparent surface may
    /// reflect the ray instead, which goes on along the mirrored direction, its path length
    /// the range (`mirrored` is then set).
    #[allow(clippy::too_many_arguments)]
    fn trace(
        &self,
        scene: &dyn RayCaster,
        origin: DVec2,
        dir: DVec2,
        rng: &mut ChaCha8Rng,
        rays: &mut u64,
        mirror: Option<(&Mirror, u32)>,
        mirrored: &mut bool,
    ) -> Option<Echo> {
        let mut travelled = 0.0;
        let mut from = origin;
        let mut dir = dir;
        for pass in 0..MAX_PASSES {
            *rays += 1;
            let hit = scene.cast_ray(from, dir, self.config.range_max_m - travelled)?;
            let range_m = travelled + hit.range_m;
            let lidar = hit.material.lidar;
            let passes = if self.config.noise {
                lidar.transparency > 0.0 && rng.random::<f64>() < lidar.transparency
            } else {
                lidar.transparency >= 0.5
            };
            if passes {
                travelled = range_m + 1e-4;
                if let Some((m, beam)) = mirror
                    && m.reflects(beam, pass as u32)
                {
                    // Specular reflection: d' = d − 2 (d·n) n, from the hit point.
                    let at = from + dir * hit.range_m;
                    dir = dir - 2.0 * dir.dot(hit.normal) * hit.normal;
                    from = at + dir * 1e-4;
                    *mirrored = true;
                } else if *mirrored {
                    from += dir * (hit.range_m + 1e-4);
                } else {
                    from = origin + dir * travelled;
                }
                continue;
            }
            let cos_incidence = (-dir.dot(hit.normal)).clamp(0.0, 1.0);
            return Some(Echo {
                range_m,
                power: lidar.reflectivity * cos_incidence / (range_m * range_m).max(1e-6),
                cos_incidence,
            });
        }
        None
    }

    /// Whether an echo is detected, and its SNR (power over threshold power).
    fn detect(&self, echo: &Echo, rng: &mut ChaCha8Rng) -> Option<f64> {
        let threshold = THRESHOLD_REFLECTANCE / (THRESHOLD_RANGE_M * THRESHOLD_RANGE_M);
        let snr = echo.power / threshold;
        let incidence_deg = echo.cos_incidence.acos().to_degrees();
        let graze = ((GRAZING_END_DEG - incidence_deg) / (GRAZING_END_DEG - GRAZING_START_DEG))
            .clamp(0.0, 1.0);
        let in_range = echo.range_m >= self.config.range_min_m;
        if !self.config.noise {
            return (in_range && snr >= 1.0 && graze > 0.0).then_some(snr);
        }
        let snr_db = 10.0 * snr.max(1e-12).log10();
        let p = graze / (1.0 + (-snr_db / 1.5).exp());
        (in_range && rng.random::<f64>() < p).then_some(snr)
    }

    /// Measures one scan from the sensor pose `world_from_sensor`.
    pub fn measure(
        &self,
        scene: &dyn RayCaster,
        world_from_sensor: Pose2,
        rng: &mut ChaCha8Rng,
    ) -> LaserScan {
        self.measure_mirrored(scene, world_from_sensor, rng, None).0
    }

    /// [`Lidar::measure`] with `faults` (whose scan the caller has begun): glass may mirror
    /// beams (`faults::glass`). Returns the scan and what the faults touched.
    pub fn measure_faulted(
        &self,
        scene: &dyn RayCaster,
        world_from_sensor: Pose2,
        rng: &mut ChaCha8Rng,
        faults: &LidarFaults,
    ) -> (LaserScan, Vec<Touch>) {
        let (scan, mirrored) =
            self.measure_mirrored(scene, world_from_sensor, rng, faults.mirror());
        (scan, faults.touch(mirrored).into_iter().collect())
    }

    /// One scan, with glass mirroring the beams `mirror` picks; returns the scan and the beams
    /// it mirrored.
    fn measure_mirrored(
        &self,
        scene: &dyn RayCaster,
        world_from_sensor: Pose2,
        rng: &mut ChaCha8Rng,
        mirror: Option<Mirror>,
    ) -> (LaserScan, Vec<u32>) {
        let origin = world_from_sensor.translation();
        let step = self.config.step_deg.to_radians();
        let angle_min = self.angle_min_rad();
        let mut rays = 0u64;
        let dir_of = |a: f64| DVec2::from_angle(world_from_sensor.theta_rad + a);

        let mut mirrored = Vec::new();
        let echoes: Vec<Option<Echo>> = (0..self.beams)
            .map(|k| {
                let mut this = false;
                let echo = self.trace(
                    scene,
                    origin,
                    dir_of(angle_min + k as f64 * step),
                    rng,
                    &mut rays,
                    mirror.as_ref().map(|m| (m, k as u32)),
                    &mut this,
                );
                if this {
                    mirrored.push(k as u32);
                }
                echo
            })
            .collect();

        let mut ranges_m = Vec::with_capacity(self.beams);
        let mut intensities = Vec::with_capacity(self.beams);
        for k in 0..self.beams {
            let Some(mut echo) = echoes[k] else {
                ranges_m.push(f64::INFINITY);
                intensities.push(0.0);
                continue;
            };
            let r = echo.range_m;
            let edge = [k.wrapping_sub(1), k + 1].iter().any(|&n| {
                echoes.get(n).is_some_and(|e| match e {
                    Some(e) => (e.range_m - r).abs() > EDGE_STEP_M,
                    None => true,
                })
            });
            if edge {
                echo = self.mixed_pixel(
                    scene,
                    origin,
                    angle_min + k as f64 * step,
                    &dir_of,
                    echo,
                    rng,
                    &mut rays,
                );
            }
            match self.detect(&echo, rng) {
                Some(snr) => {
                    let mut range = echo.range_m;
                    if self.config.noise {
                        let sigma = self.config.range_sigma_m * (1.0 + 1.0 / snr).sqrt();
                        range += sigma * rng.sample::<f64, _>(StandardNormal);
                    }
                    let range = (range * 1000.0).round() / 1000.0;
                    if range < self.config.range_min_m || range > self.config.range_max_m {
                        ranges_m.push(f64::INFINITY);
                        intensities.push(0.0);
                    } else {
                        ranges_m.push(range);
                        intensities.push((3000.0 * echo.power).round().min(65535.0));
                    }
                }
                None => {
                    ranges_m.push(f64::INFINITY);
                    intensities.push(0.0);
                }
            }
        }
        let scan = LaserScan {
            angle_min_rad: angle_min,
            angle_step_rad: step,
            ranges_m,
            intensities,
            rays_cast: rays,
        };
        (scan, mirrored)
    }

    /// Samples the footprint of a beam at a depth edge with four sub-rays and blends the
    /// surfaces it straddles (module docs, step 5).
    #[allow(clippy::too_many_arguments)]
    fn mixed_pixel(
        &self,
        scene: &dyn RayCaster,
        origin: DVec2,
        bearing: f64,
        dir_of: &dyn Fn(f64) -> DVec2,
        centre: Echo,
        rng: &mut ChaCha8Rng,
        rays: &mut u64,
    ) -> Echo {
        let subs: Vec<Echo> = [-0.375, -0.125, 0.125, 0.375]
            .iter()
            .filter_map(|f| {
                self.trace(
                    scene,
                    origin,
                    dir_of(bearing + f * DIVERGENCE_RAD),
                    rng,
                    rays,
                    None,
                    &mut false,
                )
            })
            .collect();
        let near = subs.iter().map(|e| e.range_m).fold(f64::INFINITY, f64::min);
        let far = subs
            .iter()
            .map(|e| e.range_m)
            .fold(f64::NEG_INFINITY, f64::max);
        if subs.len() < 2 || far - near <= EDGE_STEP_M {
            return centre;
        }
        // Each sub-ray carries a quarter of the beam's energy; missing sub-rays return nothing.
        let total: f64 = subs.iter().map(|e| e.power).sum();
        let range_m = subs.iter().map(|e| e.range_m * e.power).sum::<f64>() / total.max(1e-12);
        Echo {
            range_m,
            power: total / 4.0,
            cos_incidence: subs.iter().map(|e| e.cos_incidence).fold(0.0, f64::max),
        }
    }

    /// Renders the scan on `grid`: each return inside the grid's field of view and range
    /// becomes a Gaussian spot (σ = 0.6 bins in range and azimuth, about the 13 mm noise plus
    /// quantisation at the default grid), peak 1, cells keeping the maximum.
    pub fn heatmap(scan: &LaserScan, grid: &Grid) -> Heatmap {
        let mut h = Heatmap::zeros(*grid);
        for (k, &r) in scan.ranges_m.iter().enumerate() {
            if !r.is_finite() {
                continue;
            }
            let az = scan.angle_min_rad + k as f64 * scan.angle_step_rad;
            if grid.azimuth_bin(az).is_some() && grid.range_bin(r).is_some() {
                h.splat_max(r, az, (0.6, 0.6), 1.0);
            }
        }
        h
    }
}

impl LidarConfig {
    /// Checks the configuration; the error names the bad field.
    pub fn validate(&self) -> Result<(), FieldError> {
        let checks = [
            (
                self.fov_deg > 0.0 && self.fov_deg <= 360.0,
                "lidar.fov_deg",
                "must be in (0, 360]",
            ),
            (
                self.step_deg >= 0.01 && self.step_deg <= 10.0,
                "lidar.step_deg",
                "must be in [0.01, 10]",
            ),
            (
                self.rate_hz > 0.0 && self.rate_hz <= 1000.0,
                "lidar.rate_hz",
                "must be in (0, 1000]",
            ),
            (
                self.range_min_m >= 0.0 && self.range_min_m < self.range_max_m,
                "lidar.range_min_m",
                "must be in [0, range_max_m)",
            ),
            (
                self.range_max_m > 0.0 && self.range_max_m <= 200.0,
                "lidar.range_max_m",
                "must be in (0, 200]",
            ),
            (
                self.range_sigma_m >= 0.0 && self.range_sigma_m < 1.0,
                "lidar.range_sigma_m",
                "must be in [0, 1)",
            ),
        ];
        FieldError::first_failed(&checks)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use sim::raycast::SegmentScene;

    fn ideal() -> Lidar {
        Lidar::new(LidarConfig {
            noise: false,
            ..LidarConfig::default()
        })
    }

    fn beam_at(lidar: &Lidar, bearing_deg: f64) -> usize {
        ((bearing_deg + 135.0) / lidar.config().step_deg).round() as usize
    }

    #[test]
    fn ust20lx_has_1081_beams_at_40_hz() {
        let l = Lidar::new(LidarConfig::default());
        assert_eq!(l.beams(), 1081);
        assert_eq!(l.period_ns(), 25_000_000);
    }

    #[test]
    fn wall_at_three_metres_reads_three_metres_without_noise() {
        let scene = SegmentScene::new().with_segment(
            DVec2::new(3.0, -2.0),
            DVec2::new(3.0, 2.0),
            "drywall",
        );
        let lidar = ideal();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let scan = lidar.measure(&scene, Pose2::IDENTITY, &mut rng);
        assert_eq!(scan.ranges_m[beam_at(&lidar, 0.0)], 3.000);
        // 10° off boresight the same wall is 3 / cos 10° away.
        let r10 = scan.ranges_m[beam_at(&lidar, 10.0)];
        assert!(
            (r10 - 3.0 / 10f64.to_radians().cos()).abs() <= 0.0005,
            "{r10}"
        );
        // Behind the sensor there is nothing.
        assert!(scan.ranges_m[0].is_infinite());
    }

    #[test]
    fn glass_is_transparent() {
        let scene = SegmentScene::new()
            .with_segment(DVec2::new(1.5, -1.0), DVec2::new(1.5, 1.0), "glass")
            .with_segment(DVec2::new(4.0, -3.0), DVec2::new(4.0, 3.0), "concrete");
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        for lidar in [ideal(), Lidar::new(LidarConfig::default())] {
            let scan = lidar.measure(&scene, Pose2::IDENTITY, &mut rng);
            let r = scan.ranges_m[beam_at(&lidar, 0.0)];
            assert!((r - 4.0).abs() < 0.08, "glass should pass the beam: {r}");
        }
    }

    #[test]
    fn absorber_drops_out_at_range_but_not_up_close() {
        let lidar = ideal();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let at = |x: f64| {
            SegmentScene::new().with_segment(DVec2::new(x, -1.0), DVec2::new(x, 1.0), "absorber")
        };
        let near = lidar.measure(&at(2.0), Pose2::IDENTITY, &mut rng);
        let far = lidar.measure(&at(4.5), Pose2::IDENTITY, &mut rng);
        assert_eq!(near.ranges_m[beam_at(&lidar, 0.0)], 2.0);
        assert!(far.ranges_m[beam_at(&lidar, 0.0)].is_infinite());
    }

    #[test]
    fn grazing_incidence_drops_out() {
        // A wall along the x axis, 0.2 m to the side: beams near 0° meet it at > 88°.
        let scene = SegmentScene::new().with_segment(
            DVec2::new(0.5, 0.2),
            DVec2::new(19.0, 0.2),
            "drywall",
        );
        let lidar = ideal();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let scan = lidar.measure(&scene, Pose2::IDENTITY, &mut rng);
        // At 20° bearing the incidence is 70°: seen. At 1° it is 89°: lost.
        assert!(scan.ranges_m[beam_at(&lidar, 20.0)].is_finite());
        assert!(scan.ranges_m[beam_at(&lidar, 1.0)].is_infinite());
    }

    #[test]
    fn noise_has_the_datasheet_sigma() {
        let scene = SegmentScene::new().with_segment(
            DVec2::new(3.0, -1.0),
            DVec2::new(3.0, 1.0),
            "drywall",
        );
        let lidar = Lidar::new(LidarConfig::default());
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let k = beam_at(&lidar, 0.0);
        let samples: Vec<f64> = (0..400)
            .map(|_| lidar.measure(&scene, Pose2::IDENTITY, &mut rng).ranges_m[k])
            .collect();
        let mean = samples.iter().sum::<f64>() / samples.len() as f64;
        let sd = (samples.iter().map(|r| (r - mean).powi(2)).sum::<f64>()
            / (samples.len() - 1) as f64)
            .sqrt();
        assert!((mean - 3.0).abs() < 0.003, "{mean}");
        assert!((sd - 0.013).abs() < 0.002, "{sd}");
    }

    #[test]
    fn mixed_pixels_fall_between_foreground_and_background() {
        // A post edge in front of a far wall: some beam straddles it.
        let scene = SegmentScene::new()
            .with_segment(DVec2::new(2.0, 0.0), DVec2::new(2.0, 1.0), "drywall")
            .with_segment(DVec2::new(3.0, -3.0), DVec2::new(3.0, 3.0), "drywall");
        let lidar = ideal();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut between = 0;
        for k in 0..40 {
            let pose = Pose2::new(0.0, -0.001 * k as f64, 0.0);
            let scan = lidar.measure(&scene, pose, &mut rng);
            between += scan
                .ranges_m
                .iter()
                .filter(|r| **r > 2.05 && **r < 2.95)
                .count();
        }
        assert!(between > 0, "no mixed pixels in 40 scans past an edge");
    }

    #[test]
    fn heatmap_peak_lands_in_the_right_bins() {
        let grid = Grid::default();
        // A post at the centre of the cell (range bin 64, azimuth bin 90): 2.52 m, +20.3°.
        let (range, bearing) = (grid.range_of(64), grid.azimuth_of(90));
        let p = DVec2::from_angle(bearing) * range;
        let t = DVec2::from_angle(bearing).perp() * 0.01;
        let scene = SegmentScene::new().with_segment(p - t, p + t, "drywall");
        let lidar = ideal();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let scan = lidar.measure(&scene, Pose2::IDENTITY, &mut rng);
        let h = Lidar::heatmap(&scan, &grid);
        let (i, j) = h.argmax();
        assert_eq!((i, j), (64, 90));
        assert!(h.at(i, j) > 0.9);
    }
}
