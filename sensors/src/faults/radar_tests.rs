//! Known-answer tests of the radar's faults: each measured effect against its nominal
//! parameter, on synthetic paths through the real signal chain.

use super::*;
use crate::radar::signal::RangeAngleMap;
use crate::radar::{Radar, Window};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sim::raycast::SegmentScene;

/// Noise-free, no leakage: amplitudes are exact.
fn quiet() -> RadarConfig {
    RadarConfig {
        noise: false,
        multipath: false,
        leakage_db: -300.0,
        range_window: Window::Rectangular,
        ..RadarConfig::default()
    }
}

/// Thermal noise only.
fn noisy() -> RadarConfig {
    RadarConfig {
        multipath: false,
        leakage_db: -300.0,
        range_window: Window::Rectangular,
        ..RadarConfig::default()
    }
}

/// A boresight point target at 3 m: every virtual channel sees the same tone.
fn boresight() -> Path {
    Path {
        length_m: 6.0,
        sin_dep: 0.0,
        sin_arr: 0.0,
        amplitude: 1.0 / 9.0,
        phase_rad: 0.3,
        length_rate_mps: 0.0,
        bounces: 0,
    }
}

fn faults(spec: &str, seed: u64) -> RadarFaults {
    let mut f = RadarFaults::new(&FaultSpec::parse(spec).expect("spec"), seed);
    f.begin(0.0);
    f
}

/// The map of `paths` under `spec` (noise seeded 7), and the touches.
fn map(config: RadarConfig, paths: &[Path], spec: &str, seed: u64) -> (RangeAngleMap, Vec<Touch>) {
    let radar = Radar::new(config);
    let f = faults(spec, seed);
    let mut paths = paths.to_vec();
    let mut touches = Vec::new();
    f.on_paths(&mut paths, &mut touches);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let m = radar.frame_faulted(&paths, &mut rng, Some(&f), &mut touches);
    (m, touches)
}

fn mean_power(m: &RangeAngleMap) -> f64 {
    m.power.iter().map(|&p| f64::from(p)).sum::<f64>() / m.power.len() as f64
}

fn db(ratio: f64) -> f64 {
    10.0 * ratio.log10()
}

/// (range bin, angle column) of the strongest cell.
fn peak(m: &RangeAngleMap) -> (usize, usize) {
    let best = (0..m.power.len())
        .max_by(|&a, &b| m.power[a].total_cmp(&m.power[b]))
        .expect("cells");
    (best / m.angle_bins, best % m.angle_bins)
}

#[test]
fn no_radar_fault_measures_bit_for_bit_as_clean() {
    let scene = SegmentScene::new().with_segment(
        glam::DVec2::new(2.0, -1.0),
        glam::DVec2::new(2.0, 1.0),
        "drywall",
    );
    let radar = Radar::new(RadarConfig::default());
    let pose = sim::Pose2::IDENTITY;
    let clean = radar.measure(
        &scene,
        &scene.surfaces(),
        pose,
        glam::DVec2::ZERO,
        &mut ChaCha8Rng::seed_from_u64(3),
    );
    // Severity 0 is off, and another layer's faults are not the radar's.
    for spec in ["", "radar.interference=0", "sonar.noise=4,lidar.dropout=2"] {
        let f = faults(spec, 1);
        assert!(f.is_empty(), "{spec}");
        let (faulted, touches) = radar.measure_faulted(
            &scene,
            &scene.surfaces(),
            pose,
            glam::DVec2::ZERO,
            &mut ChaCha8Rng::seed_from_u64(3),
            &f,
        );
        assert_eq!(faulted, clean, "{spec}");
        assert!(touches.is_empty());
    }
}

#[test]
fn a_raised_noise_figure_raises_the_floor_by_its_db() {
    let (clean, _) = map(noisy(), &[], "", 1);
    for (severity, nominal_db) in [(2, 3.0), (4, 10.0)] {
        let (faulted, touches) = map(noisy(), &[], &format!("radar.noise_figure={severity}"), 1);
        let rise = db(mean_power(&faulted) / mean_power(&clean));
        assert!(
            (rise - nominal_db).abs() < 0.2,
            "{rise} dB for {nominal_db}"
        );
        assert_eq!(touches[0].what, Touched::Level { db: nominal_db });
    }
}

#[test]
fn crossing_interference_raises_the_floor_by_its_db_in_a_streak_at_its_bearing() {
    let (clean, _) = map(noisy(), &[], "", 2);
    for severity in [1, 5] {
        let spec = format!("radar.interference={severity}");
        let (faulted, touches) = map(noisy(), &[], &spec, 2);
        // Parseval: the map's mean power is proportional to the IF energy, which the glitch
        // raises by the fault's dB.
        let nominal = [4.0, 10.0, 14.0, 20.0, 24.0][severity - 1];
        let rise = db(mean_power(&faulted) / mean_power(&clean));
        assert!((rise - nominal).abs() < 0.3, "{rise} dB for {nominal}");
        let Touched::Region { bearing_rad, .. } = touches[0].what else {
            panic!("a region: {:?}", touches[0].what);
        };
        let bearing = 0.5 * (bearing_rad[0] + bearing_rad[1]);
        // The streak: the column with the most power summed over range.
        let column_power = |j: usize| -> f64 {
            (0..faulted.range_bins)
                .map(|k| f64::from(faulted.at(k, j)))
                .sum()
        };
        let best = (0..faulted.angle_bins)
            .max_by(|&a, &b| column_power(a).total_cmp(&column_power(b)))
            .expect("columns");
        if severity == 5 {
            let want = faulted.angle_column(bearing.sin()) as i64;
            assert!(
                (best as i64 - want).abs() <= 2,
                "streak at {best}, bearing at {want}"
            );
        }
    }
}

#[test]
fn a_parallel_interferer_makes_a_ghost_at_its_range_and_level() {
    let config = noisy();
    let (m, touches) = map(config, &[], "radar.ghosts=5", 3);
    let Touched::Region {
        range_m,
        bearing_rad,
    } = touches[0].what
    else {
        panic!("a region");
    };
    let (k, j) = peak(&m);
    let range = 0.5 * (range_m[0] + range_m[1]);
    assert!(
        (k as f64 * m.range_bin_m - range).abs() <= m.range_bin_m,
        "ghost at bin {k}, placed at {range} m"
    );
    // Each TX's four channels are coherent at the bearing; the unrelated phase between the two
    // halves can split the peak, but not beyond the 4-element beam (Δ sin θ = 1/2, 16 of the
    // 64 columns, wide).
    let bearing = 0.5 * (bearing_rad[0] + bearing_rad[1]);
    let want = m.angle_column(bearing.sin()) as i64;
    assert!(
        (j as i64 - want).abs() <= 8,
        "ghost at column {j}, bearing at {want}"
    );
    // 30 dB were TX1 and TX3 coherent; their unrelated phase costs up to 6 dB.
    let level = db(f64::from(m.at(k, j)) / f64::from(m.noise_power));
    assert!(
        (23.5..31.0).contains(&level),
        "ghost {level} dB above the floor"
    );
}

#[test]
fn a_dead_channel_leaves_the_array_factor_of_seven_elements() {
    let (clean, _) = map(quiet(), &[boresight()], "", 4);
    let (faulted, touches) = map(quiet(), &[boresight()], "radar.dead_channel=1", 4);
    let Touched::Elements { elements } = &touches[0].what else {
        panic!("elements");
    };
    assert_eq!(elements.len(), 1);
    let dead = usize::from(elements[0]);
    let (k, j0) = peak(&clean);
    let na = clean.angle_bins;
    let per_channel = f64::from(clean.at(k, j0)) / 64.0;
    for j in 0..na {
        // Column j holds FFT bin m = (na/2 − j) mod na (`signal::range_angle_map`).
        let m = (na / 2 + na - j) % na;
        let af: fft::Complex64 = (0..CHANNELS)
            .filter(|&v| v != dead)
            .map(|v| fft::Complex64::from_polar(1.0, -TAU * (m * v) as f64 / na as f64))
            .sum();
        let want = per_channel * af.norm_sqr();
        let got = f64::from(faulted.at(k, j));
        assert!(
            (got - want).abs() <= 1e-3 * per_channel * 64.0,
            "column {j}: {got} vs {want}"
        );
    }
    let ratio = f64::from(faulted.at(k, j0)) / f64::from(clean.at(k, j0));
    assert!((ratio - 49.0 / 64.0).abs() < 1e-4, "{ratio}");
}

#[test]
fn phase_errors_cost_the_boresight_peak_what_their_phasor_sum_says() {
    let (clean, _) = map(quiet(), &[boresight()], "", 5);
    let spec = "radar.phase_error=4";
    let (faulted, _) = map(quiet(), &[boresight()], spec, 5);
    let f = faults(spec, 5);
    let l = f.faults.on(FaultId::RadarPhaseError).expect("on");
    let sum: fft::Complex64 = (0..CHANNELS)
        .map(|v| fft::Complex64::from_polar(1.0, channel_phase_error(l, v, 40f64.to_radians())))
        .sum();
    let (k, j) = peak(&clean);
    let ratio = f64::from(faulted.at(k, clean.angle_bins / 2)) / f64::from(clean.at(k, j));
    assert_eq!(j, clean.angle_bins / 2);
    assert!((ratio - sum.norm_sqr() / 64.0).abs() < 1e-4, "{ratio}");
    assert!(ratio < 0.95, "40° errors lose more than 5 %: {ratio}");
}

#[test]
fn adc_clipping_clips_the_share_a_gaussian_if_predicts() {
    let n_values = (2 * CHANNELS * noisy().adc_samples) as f64;
    // erfc(10^(headroom/20)) at 3 dB and 0 dB of headroom.
    for (severity, erfc) in [(3, 0.045_756_815), (4, 0.157_299_207)] {
        let (_, touches) = map(noisy(), &[], &format!("radar.adc_clipping={severity}"), 6);
        let Touched::Clipped { values } = touches[0].what else {
            panic!("clipped");
        };
        let share = f64::from(values) / n_values;
        assert!((share - erfc).abs() < 0.25 * erfc, "{share} vs {erfc}");
    }
    let (_, touches) = map(noisy(), &[], "radar.adc_clipping=1", 6);
    assert!(
        touches.is_empty(),
        "9 dB of headroom clips nothing of 3840 values"
    );
}

#[test]
fn a_water_film_costs_its_two_way_transmission() {
    // Born & Wolf's slab with water's n at 77 GHz, computed independently: 0.1 mm → 14.545 dB
    // two-way, 0.3 mm → 26.469 dB.
    for (mm, loss_db) in [(0.1, 14.545), (0.3, 26.469)] {
        let got = -20.0 * radome_two_way_amplitude(mm * 1e-3).log10();
        assert!((got - loss_db).abs() < 0.01, "{mm} mm: {got} dB");
    }
    let (clean, _) = map(quiet(), &[boresight()], "", 7);
    let (wet, touches) = map(quiet(), &[boresight()], "radar.radome_film=3", 7);
    let (k, j) = peak(&clean);
    let drop = db(f64::from(wet.at(k, j)) / f64::from(clean.at(k, j)));
    assert!((drop + 14.545).abs() < 0.01, "{drop} dB");
    let Touched::Level { db: touched_db } = touches[0].what else {
        panic!("a level");
    };
    assert!((touched_db - drop).abs() < 1e-3, "{touched_db} vs {drop}");
}

#[test]
fn extra_multipath_gains_per_bounce() {
    let f = faults("radar.multipath=3", 8);
    let mut paths: Vec<Path> = (0..3)
        .map(|b| Path {
            bounces: b,
            ..boresight()
        })
        .collect();
    let mut touches = Vec::new();
    f.on_paths(&mut paths, &mut touches);
    let gain = 10f64.powf(6.0 / 20.0);
    let want = [1.0 / 9.0, gain / 9.0, gain * gain / 9.0];
    for (p, w) in paths.iter().zip(want) {
        assert!((p.amplitude - w).abs() < 1e-12);
    }
    assert_eq!(touches[0].what, Touched::Paths { changed: 2 });
}

#[test]
fn each_fault_draws_from_its_own_stream() {
    let dead = |spec: &str| {
        let f = faults(spec, 9);
        let mut x = vec![Complex32::new(1.0, 0.0); CHANNELS * quiet().adc_samples];
        let mut touches = Vec::new();
        f.on_if(&quiet(), &mut x, &mut touches);
        touches
            .into_iter()
            .find(|t| t.fault == FaultId::RadarDeadChannel)
            .map(|t| t.what)
    };
    let alone = dead("radar.dead_channel=3");
    assert!(alone.is_some());
    assert_eq!(
        alone,
        dead("radar.dead_channel=3,radar.interference=4,radar.ghosts=2")
    );
}
