//! Known-answer tests of the sonar: specular walls, corners, posts, range law, and the
//! point-spread synthesis against the full chain.

use super::*;
use glam::DVec2;
use rand::SeedableRng;
use sim::raycast::SegmentScene;

fn quiet(grid: Grid) -> Sonar {
    Sonar::new(
        SonarConfig {
            noise: false,
            ..SonarConfig::default()
        },
        grid,
    )
}

fn wall(center: DVec2, half_length: f64, angle_rad: f64) -> SegmentScene {
    let d = DVec2::from_angle(angle_rad) * half_length;
    SegmentScene::new().with_segment(center - d, center + d, "drywall")
}

fn frame(sonar: &Sonar, scene: &SegmentScene, pose: Pose2, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    sonar
        .measure(scene, &scene.surfaces(), &[], pose, &mut rng)
        .energy
}

fn argmax(v: &[f64], cols: usize) -> (usize, usize) {
    let k = (0..v.len())
        .max_by(|&a, &b| v[a].total_cmp(&v[b]))
        .expect("cells");
    (k / cols, k % cols)
}

fn db(x: f64) -> f64 {
    20.0 * x.max(1e-300).log10()
}

#[test]
fn a_wall_at_normal_incidence_is_the_strongest_return() {
    let grid = Grid::default();
    let sonar = Sonar::new(SonarConfig::default(), grid);
    let scene = wall(DVec2::new(2.0, 0.0), 2.0, std::f64::consts::FRAC_PI_2);
    let e = frame(&sonar, &scene, Pose2::IDENTITY, 1);
    let (i, j) = argmax(&e, grid.azimuth_bins as usize);
    assert_eq!(i, grid.range_bin(2.0).expect("inside"));
    assert!(
        (j as i64 - grid.azimuth_bin(0.0).expect("inside") as i64).abs() <= 1,
        "{j}"
    );
}

#[test]
fn the_same_wall_turned_45_degrees_returns_nothing_above_the_noise() {
    let grid = Grid::default();
    let sonar = Sonar::new(SonarConfig::default(), grid);
    let turned = wall(
        DVec2::new(2.0, 0.0),
        1.0,
        std::f64::consts::FRAC_PI_2 + std::f64::consts::FRAC_PI_4,
    );
    let empty = SegmentScene::new();
    let max = |v: Vec<f64>| v.into_iter().fold(0.0, f64::max);
    let turned_max = max(frame(&sonar, &turned, Pose2::IDENTITY, 7));
    // The largest of 16,384 noise cells, over a few noise-only frames.
    let noise_max = (0..4)
        .map(|s| max(frame(&sonar, &empty, Pose2::IDENTITY, 100 + s)))
        .fold(0.0, f64::max);
    assert!(
        db(turned_max) - db(noise_max) < 1.0,
        "turned wall peaks {:.1} dB over the noise maximum",
        db(turned_max) - db(noise_max)
    );
    // Its only echoes are its two ends, diffracting 45 dB below a plane at their range.
    let mut rays = 0;
    let echoes = sonar.echoes(&turned, &turned.surfaces(), &[], Pose2::IDENTITY, &mut rays);
    assert_eq!(echoes.len(), 2, "{echoes:?}");
    for e in &echoes {
        let plane = 1.0 / (2.0 * e.outbound_m) * e.azimuth_rad().cos().powi(2);
        assert!((db(e.amplitude) - db(plane) - echoes::EDGE_DIFFRACTION_DB).abs() < 1e-6);
    }
    // The same wall facing the sensor stands far above the noise.
    let facing = wall(DVec2::new(2.0, 0.0), 1.0, std::f64::consts::FRAC_PI_2);
    assert!(db(max(frame(&sonar, &facing, Pose2::IDENTITY, 7))) - db(noise_max) > 25.0);
}

/// Two 2 m walls meeting at `corner` at 90°, opening towards −x.
fn corner_scene(corner: DVec2) -> SegmentScene {
    let a = corner + DVec2::from_angle(std::f64::consts::FRAC_PI_4 * 3.0) * 2.0;
    let b = corner + DVec2::from_angle(-std::f64::consts::FRAC_PI_4 * 3.0) * 2.0;
    SegmentScene::new()
        .with_segment(a, corner, "drywall")
        .with_segment(corner, b, "drywall")
}

#[test]
fn a_corner_returns_from_its_corner_point_at_any_view_within_40_degrees() {
    let grid = Grid::default();
    let sonar = quiet(grid);
    let corner = DVec2::new(3.0, 0.0);
    let scene = corner_scene(corner);
    let range = 2.5;
    for beta_deg in [-40.0, -25.0, -10.0, 0.0, 10.0, 25.0, 40.0f64] {
        // The sensor 2.5 m from the corner, `beta` off the corner's bisector, facing it.
        let dir = DVec2::from_angle(std::f64::consts::PI + beta_deg.to_radians());
        let p = corner + dir * range;
        let pose = Pose2::new(p.x, p.y, (-dir).y.atan2((-dir).x));
        let e = frame(&sonar, &scene, pose, 0);
        let (i0, j0) = (
            grid.range_bin(range).expect("inside"),
            grid.azimuth_bin(0.0).expect("inside"),
        );
        let cols = grid.azimuth_bins as usize;
        let near = (i0 - 1..=i0 + 1)
            .flat_map(|i| (j0 - 1..=j0 + 1).map(move |j| (i, j)))
            .map(|(i, j)| e[i * cols + j])
            .fold(0.0, f64::max);
        let predicted = 1.0 / (2.0 * range) * sonar.acoustics().absorption_gain(2.0 * range);
        assert!(
            (db(near) - db(predicted)).abs() < 3.0,
            "view {beta_deg}°: corner cell {:.1} dB, expected {:.1} dB",
            db(near),
            db(predicted)
        );
        // ...and it is the corner's double bounce that puts it there (a wall's own echo can
        // come close when the view grazes it), at the corner point and its path.
        let mut rays = 0;
        let echoes = sonar.echoes(&scene, &scene.surfaces(), &[], pose, &mut rays);
        let local_corner = pose.inverse().transform_point(corner);
        let bounce = echoes
            .iter()
            .find(|e| {
                e.point.distance(local_corner) < 0.01 && (e.path_m() - 2.0 * range).abs() < 0.002
            })
            .unwrap_or_else(|| {
                panic!("view {beta_deg}°: no echo from the corner point: {echoes:?}")
            });
        assert!(
            (bounce.amplitude - 1.0 / (2.0 * range)).abs() < 1e-9,
            "{bounce:?}"
        );
    }
}

#[test]
fn amplitude_follows_spreading_and_iso_9613_absorption() {
    // The prediction from the reference sheet's table (α at 20…80 kHz, §4), interpolated
    // linearly and weighted by the call's power spectrum — independent of the formula the
    // sonar evaluates.
    let table = [
        (20e3, 0.524),
        (25e3, 0.732),
        (30e3, 0.937),
        (40e3, 1.318),
        (50e3, 1.661),
        (60e3, 1.980),
        (70e3, 2.291),
        (80e3, 2.606),
    ];
    let alpha = |f: f64| {
        let k = table
            .windows(2)
            .position(|w| f <= w[1].0)
            .unwrap_or(table.len() - 2);
        let ((f0, a0), (f1, a1)) = (table[k], table[k + 1]);
        a0 + (a1 - a0) * (f - f0) / (f1 - f0)
    };
    let grid = Grid::default();
    let sonar = quiet(grid);
    let ac = sonar.acoustics();
    let df = ac.sample_rate_hz / psf::N_FFT as f64;
    let total: f64 = ac.band_power.iter().map(|b| b.1).sum();
    for d in [0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 4.9] {
        let scene = wall(DVec2::new(d, 0.0), 3.0, std::f64::consts::FRAC_PI_2);
        let e = frame(&sonar, &scene, Pose2::IDENTITY, 0);
        let measured = e[grid.range_bin(d).expect("inside") * grid.azimuth_bins as usize
            + grid.azimuth_bin(0.0).expect("inside")];
        let absorbed: f64 = ac
            .band_power
            .iter()
            .map(|&(k, p)| p * 10f64.powf(-alpha(k as f64 * df) * 2.0 * d / 20.0))
            .sum::<f64>()
            / total;
        let predicted = 1.0 / (2.0 * d) * absorbed;
        eprintln!(
            "range law at {d} m: {:.2} dB measured, {:.2} dB predicted",
            db(measured),
            db(predicted)
        );
        assert!(
            (db(measured) - db(predicted)).abs() < 1.0,
            "{d} m: {:.2} dB vs {:.2} dB",
            db(measured),
            db(predicted)
        );
    }
}

#[test]
fn a_post_echoes_from_its_normal_incidence_point() {
    let grid = Grid::default();
    let sonar = quiet(grid);
    let scene = SegmentScene::new();
    let mut surfaces = scene.surfaces();
    let centre = DVec2::new(2.0, 1.0);
    surfaces.posts.push(sim::surfaces::Post {
        center: centre,
        radius_m: 0.15,
        material: surfaces.materials.id("metal").expect("builtin"),
    });
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let f = sonar.measure(&scene, &surfaces, &[], Pose2::IDENTITY, &mut rng);
    let (i, j) = argmax(&f.energy, grid.azimuth_bins as usize);
    assert_eq!(i, grid.range_bin(centre.length() - 0.15).expect("inside"));
    let want = grid.azimuth_bin(centre.y.atan2(centre.x)).expect("inside") as i64;
    assert!((j as i64 - want).abs() <= 1, "{j} vs {want}");
}

/// Peak cell and level of an energyscape, and its dB image clamped 40 dB below the peak.
fn summary(e: &[f64], cols: usize) -> ((usize, usize), f64, Vec<f64>) {
    let (i, j) = argmax(e, cols);
    let peak = db(e[i * cols + j]);
    (
        (i, j),
        peak,
        e.iter().map(|&x| db(x).max(peak - 40.0)).collect(),
    )
}

fn correlation(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = a.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = b.iter().map(|y| (y - mb).powi(2)).sum();
    cov / (va * vb).sqrt()
}

#[test]
fn point_spread_synthesis_matches_the_full_chain() {
    let grid = Grid {
        azimuth_bins: 64,
        ..Grid::default()
    };
    let sonar = quiet(grid);
    let post_scene = SegmentScene::new();
    let mut post_surfaces = post_scene.surfaces();
    post_surfaces.posts.push(sim::surfaces::Post {
        center: DVec2::new(2.0, 0.8),
        radius_m: 0.1,
        material: post_surfaces.materials.id("metal").expect("builtin"),
    });
    let wall_scene = wall(
        DVec2::new(2.0, 0.3),
        2.0,
        std::f64::consts::FRAC_PI_2 + 0.15,
    );
    let corner = corner_scene(DVec2::new(3.0, 0.4));
    let cases: [(&str, &SegmentScene, sim::surfaces::Surfaces); 3] = [
        ("post", &post_scene, post_surfaces.clone()),
        ("wall", &wall_scene, wall_scene.surfaces()),
        ("corner", &corner, corner.surfaces()),
    ];
    let cols = grid.azimuth_bins as usize;
    for (name, scene, surfaces) in cases {
        let mut rays = 0;
        let echoes = sonar.echoes(scene, &surfaces, &[], Pose2::IDENTITY, &mut rays);
        assert!(!echoes.is_empty(), "{name}");
        let fast = psf::synthesize(sonar.acoustics(), sonar.table(), &grid, &echoes);
        let full = chain::energyscape(sonar.acoustics(), sonar.table(), &grid, &echoes);
        let (pf, lf, imf) = summary(&fast, cols);
        let (pc, lc, imc) = summary(&full, cols);
        assert!(
            (pf.0 as i64 - pc.0 as i64).abs() <= 1 && (pf.1 as i64 - pc.1 as i64).abs() <= 1,
            "{name}: peaks {pf:?} vs {pc:?}"
        );
        assert!(
            (lf - lc).abs() < 1.0,
            "{name}: peak {lf:.2} dB vs {lc:.2} dB"
        );
        let r = correlation(&imf, &imc);
        eprintln!(
            "psf vs full chain, {name}: peak {pf:?} vs {pc:?}, {lf:.2} vs {lc:.2} dB, image correlation {r:.3}"
        );
        assert!(r > 0.9, "{name}: image correlation {r:.3}");
    }
}
