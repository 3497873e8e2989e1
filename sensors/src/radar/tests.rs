//! Known-answer tests of the radar: resolution, sidelobes, ghosts, speckle.

use super::signal::{self, C_MPS, CHANNELS, Path};
use super::*;
use fft::Complex32;
use rand::SeedableRng;
use sim::raycast::SegmentScene;

fn quiet(window: Window) -> RadarConfig {
    RadarConfig {
        noise: false,
        multipath: false,
        leakage_db: -300.0,
        range_window: window,
        ..RadarConfig::default()
    }
}

fn target(range_m: f64, bearing_rad: f64, phase_rad: f64) -> Path {
    Path {
        length_m: 2.0 * range_m,
        sin_dep: bearing_rad.sin(),
        sin_arr: bearing_rad.sin(),
        amplitude: 1.0,
        phase_rad,
        length_rate_mps: 0.0,
        bounces: 0,
    }
}

/// Power of channel 0's range spectrum on a fine grid, and that grid's spacing (metres).
fn fine_profile(config: &RadarConfig, paths: &[Path]) -> (Vec<f64>, f64) {
    let n_fft = 16384;
    let x = signal::if_samples(config, paths, None);
    let spec = signal::range_spectrum(config, &x[..config.adc_samples], n_fft);
    let step = config.range_bin_m() * config.range_fft_size as f64 / n_fft as f64;
    (spec.iter().map(|c| c.norm_sqr() as f64).collect(), step)
}

fn db(x: f64) -> f64 {
    10.0 * x.max(1e-300).log10()
}

#[test]
fn derived_quantities_match_the_reference_sheet() {
    let c = RadarConfig::default();
    assert!((c.bandwidth_hz() - 3.440e9).abs() < 0.002e9);
    assert!((c.range_resolution_m() - 0.0436).abs() < 0.0002);
    assert!((c.range_bin_m() - 0.0409).abs() < 0.0001);
    assert!((c.range_bin_m() * 256.0 - 10.46).abs() < 0.01);
    assert_eq!(c.period_ns(), 33_333_333);
}

#[test]
fn minus_3_db_width_of_a_target_matches_the_window() {
    // −3 dB main-lobe widths in DFT bins: rectangular 0.886, Hann 1.44 (Harris, "On the use of
    // windows for harmonic analysis with the DFT", Proc. IEEE 66(1), 1978, Table I).
    for (window, bins) in [(Window::Rectangular, 0.886), (Window::Hann, 1.44)] {
        let config = quiet(window);
        let (p, step) = fine_profile(&config, &[target(3.0, 0.0, 0.0)]);
        let peak = (0..p.len())
            .max_by(|&a, &b| p[a].total_cmp(&p[b]))
            .expect("non-empty");
        let half = p[peak] / 2.0;
        let mut lo = peak;
        while p[lo] > half {
            lo -= 1;
        }
        let mut hi = peak;
        while p[hi] > half {
            hi += 1;
        }
        let width_m = (hi - lo) as f64 * step;
        let predicted = bins * config.range_resolution_m();
        eprintln!(
            "radar -3 dB range width {window:?}: {:.2} cm, window-predicted {:.2} cm",
            width_m * 100.0,
            predicted * 100.0
        );
        assert!(
            (width_m / predicted - 1.0).abs() < 0.15,
            "{window:?}: {width_m} vs {predicted}"
        );
        assert!(
            (peak as f64 * step - 3.0).abs() < 0.01,
            "peak at {}",
            peak as f64 * step
        );
    }
}

/// Whether two equal targets `sep` resolution cells apart show two peaks with a ≥ 1 dB dip,
/// on the phase-averaged (incoherent) profile: 16 evenly spaced relative phases cancel the
/// cross term exactly.
fn resolves(sep: f64) -> bool {
    let config = quiet(Window::Rectangular);
    let r1 = 3.0;
    let r2 = r1 + sep * config.range_resolution_m();
    let mut avg: Vec<f64> = Vec::new();
    for k in 0..16 {
        let phase = std::f64::consts::TAU * k as f64 / 16.0;
        let (p, _) = fine_profile(&config, &[target(r1, 0.0, 0.0), target(r2, 0.0, phase)]);
        if avg.is_empty() {
            avg = vec![0.0; p.len()];
        }
        for (a, v) in avg.iter_mut().zip(p) {
            *a += v / 16.0;
        }
    }
    let (_, step) = fine_profile(&config, &[]);
    let lo = ((r1 - config.range_resolution_m()) / step) as usize;
    let hi = ((r2 + config.range_resolution_m()) / step) as usize;
    let peaks: Vec<usize> = (lo + 1..hi)
        .filter(|&i| avg[i] > avg[i - 1] && avg[i] >= avg[i + 1])
        .collect();
    if peaks.len() < 2 {
        return false;
    }
    let (a, b) = (peaks[0], peaks[peaks.len() - 1]);
    let dip = (a..=b).map(|i| avg[i]).fold(f64::INFINITY, f64::min);
    eprintln!(
        "radar two targets {sep} cells apart: dip {:.2} dB",
        db(avg[a].min(avg[b])) - db(dip)
    );
    db(avg[a].min(avg[b])) - db(dip) >= 1.0
}

#[test]
fn targets_1_2_cells_apart_resolve_and_0_6_cells_apart_do_not() {
    assert!(resolves(1.2));
    assert!(!resolves(0.6));
}

/// Angle spectrum (power over sin θ, ascending) at range bin `k`, zero-padded to `n`.
fn angle_spectrum(config: &RadarConfig, paths: &[Path], k: usize, n: usize) -> Vec<f64> {
    let x = signal::if_samples(config, paths, None);
    let mut buf = vec![Complex32::new(0.0, 0.0); n];
    for (v, b) in buf.iter_mut().take(CHANNELS).enumerate() {
        let spec = signal::range_spectrum(
            config,
            &x[v * config.adc_samples..(v + 1) * config.adc_samples],
            config.range_fft_size,
        );
        *b = spec[k];
    }
    fft::forward_f32(n).process(&mut buf);
    (0..n)
        .map(|j| buf[(n / 2 + n - j) % n].norm_sqr() as f64)
        .collect()
}

#[test]
fn first_angle_sidelobe_and_main_lobe_follow_the_8_element_array_factor() {
    let config = quiet(Window::Rectangular);
    let k = 73;
    let range = k as f64 * config.range_bin_m();
    let n = 4096;
    let p = angle_spectrum(&config, &[target(range, 0.0, 0.0)], k, n);
    let peak = n / 2;
    assert_eq!((0..n).max_by(|&a, &b| p[a].total_cmp(&p[b])), Some(peak));
    let mut null = peak;
    while p[null + 1] < p[null] {
        null += 1;
    }
    let mut side = null;
    while p[side + 1] > p[side] {
        side += 1;
    }
    let measured_db = db(p[side]) - db(p[peak]);
    eprintln!("radar first angle sidelobe {measured_db:.2} dB");
    // The array factor of 8 uniform elements: |sin(Nψ/2) / (N sin(ψ/2))|², first sidelobe
    // found numerically.
    let af = |psi: f64| ((8.0 * psi / 2.0).sin() / (8.0 * (psi / 2.0).sin())).powi(2);
    let predicted_db = (1..2000)
        .map(|i| std::f64::consts::PI * (2.0 / 8.0 + i as f64 * 1e-4))
        .map(|psi| db(af(psi)))
        .fold(f64::NEG_INFINITY, f64::max);
    assert!((predicted_db + 12.8).abs() < 0.2, "{predicted_db}");
    assert!(
        (measured_db - predicted_db).abs() <= 1.5,
        "{measured_db} vs {predicted_db}"
    );
    // Main lobe: peak to first null, in azimuth, ≈ 2/N rad.
    let u_null = 2.0 * (null - peak) as f64 / n as f64;
    let width_rad = u_null.asin();
    eprintln!(
        "radar main lobe peak-to-null {:.2} deg (2/N = {:.2} deg)",
        width_rad.to_degrees(),
        (2.0f64 / 8.0).to_degrees()
    );
    assert!(
        (width_rad / (2.0 / 8.0) - 1.0).abs() < 0.15,
        "{}",
        width_rad.to_degrees()
    );
}

#[test]
fn a_target_to_the_left_appears_to_the_left() {
    let config = quiet(Window::Rectangular);
    let radar = Radar::new(config);
    let bearing = 20f64.to_radians();
    let map = radar.frame(
        // A 1 m² target at 3 m: amplitude 1/R², inside the heatmap's 50 dB span.
        &[Path {
            amplitude: 1.0 / 9.0,
            ..target(3.0, bearing, 0.0)
        }],
        &mut ChaCha8Rng::seed_from_u64(0),
    );
    let best = (0..map.power.len())
        .max_by(|&a, &b| map.power[a].total_cmp(&map.power[b]))
        .expect("cells");
    let (k, j) = (best / map.angle_bins, best % map.angle_bins);
    assert!((k as f64 * map.range_bin_m - 3.0).abs() < map.range_bin_m);
    assert!(
        (j as i64 - map.angle_column(bearing.sin()) as i64).abs() <= 1,
        "column {j}"
    );
    let grid = Grid::default();
    let h = Radar::heatmap(&map, &grid);
    let (i, jj) = h.argmax();
    assert_eq!(i, grid.range_bin(3.0).expect("inside"));
    let want = grid.azimuth_bin(bearing).expect("inside") as i64;
    assert!(
        (jj as i64 - want).abs() <= 2,
        "azimuth bin {jj}, want {want}"
    );
}

#[test]
fn a_target_in_front_of_a_wall_has_a_ghost_at_its_mirror_position() {
    let config = RadarConfig {
        multipath: true,
        ..quiet(Window::Rectangular)
    };
    let radar = Radar::new(config);
    let bin = config.range_bin_m();
    // Target at range bin 50, the wall 1 m behind it would put the mirror near bin 100: use
    // exact bins, so no scalloping differs between target and ghost.
    let (r_target, r_wall) = (50.0 * bin, 75.0 * bin);
    let scene = SegmentScene::new().with_segment(
        DVec2::new(r_wall, -3.0),
        DVec2::new(r_wall, 3.0),
        "concrete",
    );
    let surfaces = scene.surfaces();
    let gamma = scene
        .materials
        .get(scene.materials.id("concrete").expect("builtin"))
        .radar
        .reflectance;
    let post = scatter::Scatterer {
        point: DVec2::new(r_target, 0.0),
        normal: DVec2::new(-1.0, 0.0),
        // An isotropic point scatterer: a lobe so wide its reflectivity barely depends on angle.
        material: sim::material::RadarProperties {
            reflectance: 1.0,
            lobe_width_deg: 89.0,
        },
        length_m: 0.01,
        phase_rad: 0.0,
    };
    let mut rays = 0;
    let all: Vec<&sim::surfaces::Face> = surfaces.faces.iter().collect();
    let legs = multipath::legs(&scene, &surfaces, &all, DVec2::ZERO, &post, &mut rays);
    assert_eq!(legs.len(), 2, "direct and via the wall: {legs:?}");
    let mut paths = Vec::new();
    multipath::paths(
        &post,
        &legs,
        Pose2::IDENTITY,
        DVec2::ZERO,
        antenna_gain,
        &mut paths,
    );
    let map = radar.frame(&paths, &mut ChaCha8Rng::seed_from_u64(0));
    let centre = map.angle_column(0.0);
    let target_db = db(map.at(50, centre) as f64);
    // The strongest cell around the mirror position (bin 100, boresight).
    let (mut best, mut at) = (f64::NEG_INFINITY, (0, 0));
    for k in 96..=104 {
        for j in centre - 3..=centre + 3 {
            if db(map.at(k, j) as f64) > best {
                best = db(map.at(k, j) as f64);
                at = (k, j);
            }
        }
    }
    assert!(
        (at.0 as i64 - 100).abs() <= 1 && (at.1 as i64 - centre as i64).abs() <= 1,
        "ghost at {at:?}"
    );
    // Two bounces cost Γ² and the longer legs 1/R'² in amplitude.
    let expected = 20.0 * (gamma * gamma * (r_target / (2.0 * r_wall - r_target)).powi(2)).log10();
    let measured = best - target_db;
    eprintln!("radar ghost at bins {at:?}: {measured:.2} dB vs target, expected {expected:.2} dB");
    assert!(
        (measured - expected).abs() < 1.5,
        "ghost {measured:.1} dB, expected {expected:.1} dB"
    );
    assert!(measured < 0.0);
}

/// The amplitude of the wall's boresight cell over `frames` frames, the sensor sliding along
/// the wall by up to ±`slide_m` (and ±1 mm towards it) between frames.
fn wall_cell_amplitudes(frames: usize, slide_m: f64) -> Vec<f64> {
    let config = RadarConfig {
        noise: false,
        multipath: false,
        leakage_db: -300.0,
        ..RadarConfig::default()
    };
    let radar = Radar::new(config);
    let scene =
        SegmentScene::new().with_segment(DVec2::new(3.0, -2.0), DVec2::new(3.0, 2.0), "concrete");
    let surfaces = scene.surfaces();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let k = (3.0 / config.range_bin_m()).round() as usize;
    (0..frames)
        .map(|_| {
            let towards = 0.001f64.min(slide_m);
            let dx: f64 = rand::RngExt::random_range(&mut rng, -towards..=towards);
            let dy: f64 = rand::RngExt::random_range(&mut rng, -slide_m..=slide_m);
            let pose = Pose2::new(dx, dy, 0.0);
            let frame = radar.measure(&scene, &surfaces, pose, DVec2::ZERO, &mut rng);
            (frame.map.at(k, frame.map.angle_column(0.0)) as f64).sqrt()
        })
        .collect()
}

#[test]
fn speckle_of_a_rough_wall_is_rayleigh_distributed() {
    let a = wall_cell_amplitudes(400, 0.05);
    let n = a.len() as f64;
    let sigma2 = a.iter().map(|x| x * x).sum::<f64>() / (2.0 * n);
    let mut sorted = a.clone();
    sorted.sort_by(f64::total_cmp);
    // Kolmogorov–Smirnov distance to the fitted Rayleigh CDF 1 − exp(−a²/2σ²).
    let d = sorted
        .iter()
        .enumerate()
        .map(|(i, x)| {
            let f = 1.0 - (-x * x / (2.0 * sigma2)).exp();
            (f - i as f64 / n).abs().max((f - (i + 1) as f64 / n).abs())
        })
        .fold(0.0, f64::max);
    // Lilliefors-type 5 % critical value for a fitted scale is below the KS 1.36/√n = 0.068.
    assert!(d < 0.068, "KS distance {d:.3}");
    // Rayleigh: E[a]² / E[a²] = π/4.
    let mean = a.iter().sum::<f64>() / n;
    let ratio = mean * mean / (2.0 * sigma2);
    eprintln!("speckle: KS distance {d:.3}, E[a]^2/E[a^2] = {ratio:.3} (Rayleigh: pi/4 = 0.785)");
    assert!(
        (ratio - std::f64::consts::FRAC_PI_4).abs() < 0.04,
        "{ratio}"
    );
}

#[test]
fn speckle_is_frozen_for_a_still_sensor_and_decorrelates_when_it_moves() {
    let still = wall_cell_amplitudes(3, 0.0);
    assert_eq!(still[0], still[1]);
    assert_eq!(still[1], still[2]);
    let moving = wall_cell_amplitudes(200, 0.02);
    let pairs: Vec<(f64, f64)> = moving.windows(2).map(|w| (w[0], w[1])).collect();
    let mx = pairs.iter().map(|p| p.0).sum::<f64>() / pairs.len() as f64;
    let my = pairs.iter().map(|p| p.1).sum::<f64>() / pairs.len() as f64;
    let cov: f64 = pairs.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let vx: f64 = pairs.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let vy: f64 = pairs.iter().map(|p| (p.1 - my).powi(2)).sum();
    let r = cov / (vx * vy).sqrt();
    assert!(r.abs() < 0.3, "frame-to-frame correlation {r}");
}

#[test]
fn leakage_sits_at_near_range_above_the_noise_floor() {
    let config = RadarConfig {
        noise: false,
        ..RadarConfig::default()
    };
    let radar = Radar::new(config);
    let scene = SegmentScene::new();
    let frame = radar.measure(
        &scene,
        &scene.surfaces(),
        Pose2::IDENTITY,
        DVec2::ZERO,
        &mut ChaCha8Rng::seed_from_u64(1),
    );
    let centre = frame.map.angle_column(0.0);
    let k = (LEAKAGE_RANGE_M / config.range_bin_m()).round() as usize;
    let level = db(frame.map.at(k, centre) as f64) - db(frame.map.noise_power as f64);
    // 30 dB, less the scalloping of a 4 cm range between bins.
    assert!(level > 26.0 && level < 30.5, "{level}");
}

#[test]
fn noise_alone_maps_to_a_dark_heatmap_and_a_wall_to_a_bright_band() {
    let radar = Radar::new(RadarConfig {
        leakage_db: -300.0,
        ..RadarConfig::default()
    });
    let grid = Grid::default();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let empty = SegmentScene::new();
    let f = radar.measure(
        &empty,
        &empty.surfaces(),
        Pose2::IDENTITY,
        DVec2::ZERO,
        &mut rng,
    );
    let h = Radar::heatmap(&f.map, &grid);
    let mean = h.values.iter().sum::<f32>() / h.values.len() as f32;
    assert!(mean < 0.03, "{mean}");
    let wall =
        SegmentScene::new().with_segment(DVec2::new(3.0, -3.0), DVec2::new(3.0, 3.0), "drywall");
    let f = radar.measure(
        &wall,
        &wall.surfaces(),
        Pose2::IDENTITY,
        DVec2::ZERO,
        &mut rng,
    );
    let h = Radar::heatmap(&f.map, &grid);
    let i = grid.range_bin(3.0).expect("inside");
    let band = (i - 1..=i + 1).map(|r| h.at(r, 64)).fold(0.0f32, f32::max);
    assert!(band > 0.5, "{band}");
    let _ = C_MPS;
}

/// The legs by the faces in sight equal those by every face — order, lengths, gains — with
/// no more rays cast, for every seventh scatterer at the views of
/// [`crate::bench::for_each_test_view`].
#[test]
fn leaving_out_the_faces_out_of_sight_changes_no_leg() {
    let config = RadarConfig::default();
    let mut pruned_somewhere = false;
    crate::bench::for_each_test_view(|surfaces, scene, pose| {
        let all: Vec<&sim::surfaces::Face> = surfaces.faces.iter().collect();
        let origin = pose.translation();
        let mirrors = multipath::mirrors(surfaces, origin);
        let facing = all.iter().filter(|f| f.side(origin) > 1e-3).count();
        pruned_somewhere |= mirrors.len() < facing;
        let mut rays = 0;
        let scatterers = scatter::cast(
            scene,
            pose,
            std::f64::consts::FRAC_PI_2,
            config.rays,
            config.max_range_m,
            &mut rays,
        );
        for s in scatterers.iter().step_by(7) {
            let (mut rays_mirrors, mut rays_all) = (0, 0);
            let by_mirrors =
                multipath::legs(scene, surfaces, &mirrors, origin, s, &mut rays_mirrors);
            let by_all = multipath::legs(scene, surfaces, &all, origin, s, &mut rays_all);
            assert_eq!(by_mirrors, by_all);
            assert!(rays_mirrors <= rays_all);
        }
    });
    assert!(
        pruned_somewhere,
        "no view left a face out: the test tests nothing"
    );
}
