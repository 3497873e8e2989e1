//! Known-answer tests of the sonar's faults through the real point-spread synthesis.

use super::*;
use crate::grid::Grid;
use crate::sonar::SonarConfig;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sim::Pose2;
use sim::raycast::SegmentScene;

fn sonar(noise: bool) -> Sonar {
    Sonar::new(
        SonarConfig {
            noise,
            ..SonarConfig::default()
        },
        Grid::default(),
    )
}

/// A drywall facing the sensor at `range_m`.
fn wall(range_m: f64) -> SegmentScene {
    SegmentScene::new().with_segment(
        glam::DVec2::new(range_m, -1.5),
        glam::DVec2::new(range_m, 1.5),
        "drywall",
    )
}

fn faults(spec: &str, seed: u64) -> SonarFaults {
    let mut f = SonarFaults::new(&FaultSpec::parse(spec).expect("spec"), seed);
    f.begin(0.0);
    f
}

/// The energyscape of `scene` under `spec` (noise seeded 11), and the touches.
fn frame(sonar: &Sonar, scene: &SegmentScene, spec: &str, seed: u64) -> (Vec<f64>, Vec<Touch>) {
    let (f, t) = sonar.measure_faulted(
        scene,
        &scene.surfaces(),
        &[],
        Pose2::IDENTITY,
        &mut ChaCha8Rng::seed_from_u64(11),
        &faults(spec, seed),
    );
    (f.energy, t)
}

fn peak(e: &[f64], cols: usize) -> (usize, usize, f64) {
    let k = (0..e.len())
        .max_by(|&a, &b| e[a].total_cmp(&e[b]))
        .expect("cells");
    (k / cols, k % cols, e[k])
}

#[test]
fn no_sonar_fault_measures_bit_for_bit_as_clean() {
    let s = sonar(true);
    let scene = wall(2.0);
    let clean = s.measure(
        &scene,
        &scene.surfaces(),
        &[],
        Pose2::IDENTITY,
        &mut ChaCha8Rng::seed_from_u64(11),
    );
    for spec in ["", "sonar.wind=0", "radar.ghosts=3"] {
        assert!(faults(spec, 1).is_empty());
        let (energy, touches) = frame(&s, &scene, spec, 1);
        assert_eq!(energy, clean.energy, "{spec}");
        assert!(touches.is_empty());
    }
}

#[test]
fn broadband_noise_raises_every_empty_cell_by_its_db() {
    let s = sonar(true);
    let empty = SegmentScene::new();
    let (clean, _) = frame(&s, &empty, "", 2);
    let (noisy, touches) = frame(&s, &empty, "sonar.noise=3", 2);
    // The same draws, scaled: exact.
    let gain = 10f64.powf(10.0 / 20.0);
    for (a, b) in clean.iter().zip(&noisy) {
        assert!((b - a * gain).abs() <= 1e-12 * b.abs().max(1e-30));
    }
    assert_eq!(touches[0].what, Touched::Level { db: 10.0 });
}

#[test]
fn dead_microphones_cost_the_peak_live_over_32() {
    let s = sonar(false);
    let scene = wall(2.0);
    let cols = s.grid().azimuth_bins as usize;
    let (clean, _) = frame(&s, &scene, "", 3);
    let (i, j, p) = peak(&clean, cols);
    for (severity, dead) in [(1, 1.0), (4, 8.0)] {
        let (faulted, touches) = frame(&s, &scene, &format!("sonar.dead_mics={severity}"), 3);
        let Touched::Elements { elements } = &touches[0].what else {
            panic!("elements");
        };
        assert_eq!(elements.len() as f64, dead);
        let ratio = faulted[i * cols + j] / p;
        let want = (32.0 - dead) / 32.0;
        assert!((ratio - want).abs() < 2e-3, "{ratio} vs {want}");
    }
}

#[test]
fn wind_scintillates_each_echo_by_its_sigma_in_db() {
    let s = sonar(false);
    let mut f = SonarFaults::new(&FaultSpec::parse("sonar.wind=4").expect("spec"), 4);
    let echo = Echo {
        outbound_m: 2.0,
        point: glam::DVec2::new(2.0, 0.0),
        amplitude: 0.1,
    };
    let mut levels = Vec::new();
    for k in 0..2000 {
        f.begin(k as f64 * 0.1);
        let mut echoes = vec![echo];
        f.on_echoes(&s, &mut echoes, &mut Vec::new());
        levels.push(20.0 * (echoes[0].amplitude / echo.amplitude).log10());
    }
    let n = levels.len() as f64;
    let mean = levels.iter().sum::<f64>() / n;
    let sd = (levels.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / n).sqrt();
    assert!(mean.abs() < 0.3, "mean {mean} dB");
    assert!((sd - 5.0).abs() < 0.25, "σ {sd} dB for 5 dB");
}

#[test]
fn warm_air_reads_ranges_and_bearings_short_by_the_speed_ratio() {
    // 20 °C configured, 30 °C true: c_assumed / c_true = √(293.15 / 303.15).
    let scale = range_scale(20.0, 10.0);
    assert!((scale - (293.15f64 / 303.15).sqrt()).abs() < 1e-12);
    let s = sonar(false);
    let echo = Echo {
        outbound_m: 3.0,
        point: glam::DVec2::from_angle(30f64.to_radians()) * 3.0,
        amplitude: 0.1,
    };
    let f = faults("sonar.speed_of_sound=3", 5);
    let mut echoes = vec![echo];
    f.on_echoes(&s, &mut echoes, &mut Vec::new());
    let e = echoes[0];
    assert!((e.path_m() - 6.0 * scale).abs() < 1e-9);
    assert!((e.azimuth_rad().sin() - 0.5 * scale).abs() < 1e-9);
    // Through the chain: the wall's peak row moves in by that much.
    let cols = s.grid().azimuth_bins as usize;
    let scene = wall(3.0);
    let (clean, _) = frame(&s, &scene, "", 5);
    let (warm, _) = frame(&s, &scene, "sonar.speed_of_sound=3", 5);
    let step = s.grid().range_step_m();
    let shift_m = (peak(&clean, cols).0 as f64 - peak(&warm, cols).0 as f64) * step;
    let want_m = 3.0 * (1.0 - scale);
    assert!(
        (shift_m - want_m).abs() <= step,
        "{shift_m} m for {want_m} m"
    );
}

#[test]
fn a_foreign_emitter_lands_at_its_level_in_its_region() {
    let s = sonar(true);
    let empty = SegmentScene::new();
    let cols = s.grid().azimuth_bins as usize;
    let (e, touches) = frame(&s, &empty, "sonar.foreign_emitter=4", 6);
    let Touched::Region {
        range_m,
        bearing_rad,
    } = touches[0].what
    else {
        panic!("a region");
    };
    let (i, j, p) = peak(&e, cols);
    let grid = s.grid();
    assert!((range_m[0]..=range_m[1]).contains(&grid.range_of(i)));
    let az = grid.azimuth_of(j);
    assert!(
        (bearing_rad[0] - grid.azimuth_step_rad()..=bearing_rad[1] + grid.azimuth_step_rad())
            .contains(&az)
    );
    // 30 dB above the noise amplitude, less at most a column's offset from its bearing.
    let level = 20.0 * (p / s.noise_amplitude()).log10();
    assert!((27.0..31.0).contains(&level), "{level} dB");
}
