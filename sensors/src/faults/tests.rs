//! Known-answer tests: each fault's measured effect against its nominal parameter, its mask
//! against what changed, and severity 0 against the clean frames.

use super::*;
use std::f64::consts::PI;

const BEAMS: usize = 1081;
const FOV_RAD: f64 = 1.5 * PI;
const RATE_HZ: f64 = 40.0;

/// `n` scans at 40 Hz of a sensor driving straight along x at `speed` m/s, each seeing a
/// circle of radius `radius` m around it (1081 beams over 270°); odometry equals the truth.
fn drive(n: usize, speed: f64, radius: f64) -> (Vec<Frame>, Vec<Pose2>) {
    let truth: Vec<Pose2> = (0..n)
        .map(|k| Pose2::new(speed * k as f64 / RATE_HZ, 0.0, 0.0))
        .collect();
    let frames = truth
        .iter()
        .enumerate()
        .map(|(k, p)| Frame {
            t_ns: 1_000_000_000 + (k as f64 * 1e9 / RATE_HZ).round() as i64,
            points: (0..BEAMS)
                .map(|j| {
                    let b = -FOV_RAD / 2.0 + FOV_RAD * j as f64 / (BEAMS - 1) as f64;
                    DVec2::from_angle(b) * radius
                })
                .collect(),
            odometry: Some(*p),
        })
        .collect();
    (frames, truth)
}

fn context(truth: &[Pose2]) -> Context<'_> {
    Context {
        truth: Some(truth),
        range_m: (0.06, 20.0),
    }
}

fn run(spec: &str, frames: &[Frame], truth: &[Pose2]) -> (Vec<Frame>, Vec<Touch>) {
    let spec = FaultSpec::parse(spec).expect("a valid spec");
    inject(&spec, 7, frames, &context(truth))
}

/// A long drive (2,000 s) with a few returns per scan, for the share-of-frames faults, whose
/// bursts need hundreds of cycles to average out.
fn long_drive() -> (Vec<Frame>, Vec<Pose2>) {
    let (frames, truth) = drive(80_000, 0.5, 3.0);
    let frames = frames
        .into_iter()
        .enumerate()
        .map(|(k, mut f)| {
            f.points.truncate(4);
            f.points[0].x += k as f64 * 1e-6; // each scan distinct
            f
        })
        .collect();
    (frames, truth)
}

fn returns(frames: &[Frame]) -> usize {
    frames.iter().map(|f| f.points.len()).sum()
}

#[test]
fn severity_zero_and_an_empty_spec_change_nothing() {
    let (frames, truth) = drive(50, 0.5, 3.0);
    for spec in [
        "",
        "lidar.dropout=0",
        "lidar.dropout=0,timing.clock_offset=0",
    ] {
        let (out, touches) = run(spec, &frames, &truth);
        assert_eq!(out, frames, "{spec}");
        assert!(touches.is_empty(), "{spec}");
    }
}

#[test]
fn dropout_loses_its_share_and_the_mask_names_each_lost_return() {
    let (frames, truth) = drive(100, 0.5, 3.0);
    let (out, touches) = run("lidar.dropout=3", &frames, &truth); // 20 %
    let lost = 1.0 - returns(&out) as f64 / returns(&frames) as f64;
    assert!((lost - 0.20).abs() < 0.005, "lost {lost}");
    for (k, f) in out.iter().enumerate() {
        let removed: Vec<u32> = touches
            .iter()
            .filter(|t| t.frame == k)
            .flat_map(|t| match &t.what {
                Touched::Returns { removed, .. } => removed.clone(),
                _ => vec![],
            })
            .collect();
        let kept: Vec<DVec2> = frames[k]
            .points
            .iter()
            .enumerate()
            .filter(|(i, _)| !removed.contains(&(*i as u32)))
            .map(|(_, p)| *p)
            .collect();
        assert_eq!(kept, f.points, "frame {k}");
    }
}

#[test]
fn a_blocked_sector_removes_exactly_its_width_in_one_place() {
    let (frames, truth) = drive(20, 0.5, 3.0);
    let (out, _) = run("lidar.blocked_sector=3", &frames, &truth); // 40°
    let step_deg = FOV_RAD.to_degrees() / (BEAMS - 1) as f64;
    for f in &out {
        let lost = BEAMS - f.points.len();
        assert!(
            (lost as f64 * step_deg - 40.0).abs() <= step_deg,
            "{lost} beams lost"
        );
        assert_eq!(f.points.len(), out[0].points.len());
    }
    assert_eq!(out[0].points, out[19].points, "the dirt stays put");
}

#[test]
fn range_noise_has_its_sigma() {
    let (frames, truth) = drive(50, 0.5, 3.0);
    let (out, _) = run("lidar.range_noise=4", &frames, &truth); // 70 mm
    let errors: Vec<f64> = out
        .iter()
        .flat_map(|f| f.points.iter().map(|p| p.length() - 3.0))
        .collect();
    let n = errors.len() as f64;
    let mean = errors.iter().sum::<f64>() / n;
    let sigma = (errors.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / n).sqrt();
    assert!(mean.abs() < 0.002, "mean {mean}");
    assert!((sigma - 0.070).abs() < 0.0015, "σ {sigma}");
}

#[test]
fn crosstalk_replaces_its_share_at_uniform_ranges() {
    let (frames, truth) = drive(200, 0.5, 3.0);
    let (out, touches) = run("lidar.crosstalk=5", &frames, &truth); // 8 %
    let foreign: Vec<f64> = out
        .iter()
        .flat_map(|f| f.points.iter().map(|p| p.length()))
        .filter(|r| (r - 3.0).abs() > 1e-9)
        .collect();
    let share = foreign.len() as f64 / returns(&frames) as f64;
    assert!((share - 0.08).abs() < 0.003, "share {share}");
    let mean = foreign.iter().sum::<f64>() / foreign.len() as f64;
    assert!((mean - 10.03).abs() < 0.2, "mean range {mean}");
    let added: u32 = touches
        .iter()
        .map(|t| match t.what {
            Touched::Returns { added, .. } => added,
            _ => 0,
        })
        .sum();
    assert_eq!(added as usize, foreign.len());
}

#[test]
fn smoke_cuts_the_range_where_transmission_eats_the_margin() {
    // α = 0.2 /m: a painted wall's margin 5·(8/r)² times e^{−0.4 r} falls below 1 at
    // r ≈ 6.0 m (solved below); backscatter takes 1 − e^{−0.4} ≈ 33 % of the beams.
    let alpha = 0.2;
    let cut = (1..100_000)
        .map(|i| i as f64 * 1e-4)
        .find(|r| 5.0 * (8.0 / r).powi(2) * (-2.0 * alpha * r).exp() < 1.0)
        .expect("a cut-off");
    for (radius, survives) in [(cut - 0.05, true), (cut + 0.05, false)] {
        let (frames, truth) = drive(40, 0.5, radius);
        let (out, _) = run("lidar.smoke=4", &frames, &truth);
        let wall = out
            .iter()
            .flat_map(|f| &f.points)
            .filter(|p| (p.length() - radius).abs() < 1e-9)
            .count() as f64
            / returns(&frames) as f64;
        let near = out
            .iter()
            .flat_map(|f| &f.points)
            .filter(|p| p.length() <= 1.0)
            .count() as f64
            / returns(&frames) as f64;
        let backscatter = 1.0 - (-2.0 * alpha).exp();
        assert!((near - backscatter).abs() < 0.01, "backscatter {near}");
        let expected = if survives { 1.0 - backscatter } else { 0.0 };
        assert!((wall - expected).abs() < 0.01, "r {radius}: wall {wall}");
    }
}

#[test]
fn stale_scans_repeat_the_last_one_at_their_share() {
    let (frames, truth) = long_drive();
    let (out, touches) = run("lidar.stale=4", &frames, &truth); // 20 %, bursts
    let stale: std::collections::HashSet<usize> = touches.iter().map(|t| t.frame).collect();
    let share = stale.len() as f64 / frames.len() as f64;
    assert!((share - 0.20).abs() < 0.04, "share {share}");
    for k in 1..out.len() {
        assert_eq!(
            out[k].points == out[k - 1].points,
            stale.contains(&k),
            "{k}"
        );
    }
}

#[test]
fn motion_skew_turns_each_beam_back_by_the_turn_since_it_was_taken() {
    // Turning on the spot at 1 rad/s, a 25 ms sweep: the first beam was taken 25 ms before
    // the stamp, so it is reported 25 mrad further counter-clockwise; the last not at all.
    let n = 10;
    let truth: Vec<Pose2> = (0..n)
        .map(|k| Pose2::new(0.0, 0.0, k as f64 / RATE_HZ))
        .collect();
    let (frames, _) = drive(n, 0.0, 3.0);
    let (out, _) = run("lidar.motion_skew=3", &frames, &truth);
    let f = &out[5];
    let turn = |i: usize| {
        sim::pose::wrap_angle(
            f.points[i].y.atan2(f.points[i].x) - frames[5].points[i].y.atan2(frames[5].points[i].x),
        )
    };
    assert!((turn(0) - 0.025).abs() < 1e-9, "first beam {}", turn(0));
    assert!(
        turn(BEAMS - 1).abs() < 1e-9,
        "last beam {}",
        turn(BEAMS - 1)
    );
    assert!(
        (turn(BEAMS / 2) - 0.0125).abs() < 1e-5,
        "middle beam {}",
        turn(BEAMS / 2)
    );
}

#[test]
fn a_turned_or_moved_mount_moves_every_return_by_its_inverse() {
    let (frames, truth) = drive(5, 0.5, 3.0);
    let (out, _) = run("mounting.yaw=4", &frames, &truth); // 5°
    for (a, b) in frames[2].points.iter().zip(&out[2].points) {
        let d = sim::pose::wrap_angle(b.y.atan2(b.x) - a.y.atan2(a.x));
        assert!((d + 5f64.to_radians()).abs() < 1e-12, "{d}");
    }
    let (out, _) = run("mounting.offset=3", &frames, &truth); // 5 cm forward
    for (a, b) in frames[2].points.iter().zip(&out[2].points) {
        assert!((*b - (*a - DVec2::new(0.05, 0.0))).length() < 1e-12);
    }
}

#[test]
fn odometry_scale_and_heading_drift_have_their_size() {
    let (frames, truth) = drive(401, 1.0, 3.0); // 10 m straight
    let (out, _) = run("odometry.scale=4", &frames, &truth); // +10 %
    let end = out[400].odometry.expect("odometry");
    assert!(
        (end.x_m - 11.0).abs() < 1e-9 && end.y_m.abs() < 1e-9,
        "{end:?}"
    );
    let (out, _) = run("odometry.heading_drift=3", &frames, &truth); // 2°/m
    let end = out[400].odometry.expect("odometry");
    assert!((end.theta_rad - 20f64.to_radians()).abs() < 1e-9, "{end:?}");
}

#[test]
fn slip_bursts_add_their_spin_over_their_share_of_the_drive() {
    // 2,000 s at 0.5 m/s: bursts a tenth of the time, the wheels spinning 50 % beyond the body.
    let (frames, truth) = long_drive();
    let (out, touches) = run("odometry.slip=3", &frames, &truth);
    let slipping: std::collections::HashSet<usize> = touches.iter().map(|t| t.frame).collect();
    let share = slipping.len() as f64 / frames.len() as f64;
    assert!((share - 0.10).abs() < 0.03, "share {share}");
    // Each slipping step counts 1.5 times its travel, every other step its own.
    let step_m = 0.5 / RATE_HZ;
    for k in 1..out.len() {
        let d = out[k].odometry.expect("o").x_m - out[k - 1].odometry.expect("o").x_m;
        let want = if slipping.contains(&k) {
            1.5 * step_m
        } else {
            step_m
        };
        assert!((d - want).abs() < 1e-9, "{k}: {d}");
    }
}

#[test]
fn odometry_noise_has_its_sigma_per_increment() {
    // 2,000 s at 0.5 m/s, 40 Hz: 12.5 mm steps straight on; at 5 %, σ 0.625 mm in x and y
    // and 0.01 rad/m × 12.5 mm = 0.125 mrad in heading.
    let (frames, truth) = long_drive();
    let (out, _) = run("odometry.noise=3", &frames, &truth);
    let steps: Vec<Pose2> = out
        .windows(2)
        .map(|w| w[0].odometry.expect("o").inverse() * w[1].odometry.expect("o"))
        .collect();
    let sd = |f: &dyn Fn(&Pose2) -> f64, mean: f64| {
        (steps.iter().map(|s| (f(s) - mean).powi(2)).sum::<f64>() / steps.len() as f64).sqrt()
    };
    let step_m = 0.5 / RATE_HZ;
    for (what, got, want) in [
        ("x", sd(&|s| s.x_m, step_m), 0.05 * step_m),
        ("y", sd(&|s| s.y_m, 0.0), 0.05 * step_m),
        ("θ", sd(&|s| s.theta_rad, 0.0), 0.01 * step_m),
    ] {
        assert!(
            (got / want - 1.0).abs() < 0.03,
            "{what}: σ {got} for {want}"
        );
    }
}

#[test]
fn stuck_odometry_freezes_and_then_jumps_to_the_integrated_reading() {
    let (frames, truth) = long_drive();
    let (out, touches) = run("odometry.stuck=3", &frames, &truth); // 10 %
    let stuck: std::collections::HashSet<usize> = touches.iter().map(|t| t.frame).collect();
    let share = stuck.len() as f64 / frames.len() as f64;
    assert!((share - 0.10).abs() < 0.03, "share {share}");
    for k in 1..out.len() {
        let frozen = out[k].odometry == out[k - 1].odometry;
        assert_eq!(frozen, stuck.contains(&k), "{k}");
        if !frozen {
            let (a, b) = (out[k].odometry.expect("o"), frames[k].odometry.expect("o"));
            assert!(
                (a.x_m - b.x_m).abs() < 1e-9,
                "{k}: jumps back onto the reading"
            );
        }
    }
}

#[test]
fn clock_offset_drift_and_jitter_move_the_stamps_by_their_parameters() {
    let (frames, truth) = drive(400, 0.5, 3.0);
    let (out, _) = run("timing.clock_offset=3", &frames, &truth); // 25 ms
    for (a, b) in frames.iter().zip(&out) {
        assert_eq!(b.t_ns - a.t_ns, 25_000_000);
    }
    // The reading paired with a restamped scan is the odometry at its stamp: 25 ms later,
    // 12.5 mm further (interpolated; held after the last).
    let o = |f: &Frame| f.odometry.expect("o").x_m;
    assert!((o(&out[100]) - o(&frames[100]) - 0.0125).abs() < 1e-9);
    let (out, _) = run("timing.clock_drift=3", &frames, &truth); // 1000 ppm
    for (a, b) in frames.iter().zip(&out) {
        let expected = ((a.t_ns - frames[0].t_ns) as f64 * 1e-3).round() as i64;
        assert_eq!(b.t_ns - a.t_ns, expected);
    }
    let (out, _) = run("timing.stamp_jitter=4", &frames, &truth); // 10 ms
    let e: Vec<f64> = frames
        .iter()
        .zip(&out)
        .map(|(a, b)| (b.t_ns - a.t_ns) as f64 * 1e-6)
        .collect();
    let sigma = (e.iter().map(|x| x * x).sum::<f64>() / e.len() as f64).sqrt();
    assert!((sigma - 10.0).abs() < 1.0, "σ {sigma} ms");
}

#[test]
fn dropped_and_reordered_scans_are_the_ones_the_mask_names() {
    let (frames, truth) = long_drive();
    let (out, touches) = run("timing.frame_drops=3", &frames, &truth); // 10 %
    let dropped: std::collections::HashSet<usize> = touches.iter().map(|t| t.frame).collect();
    let share = dropped.len() as f64 / frames.len() as f64;
    assert!((share - 0.10).abs() < 0.03, "share {share}");
    let delivered: Vec<i64> = out.iter().map(|f| f.t_ns).collect();
    let expected: Vec<i64> = (0..frames.len())
        .filter(|k| !dropped.contains(k))
        .map(|k| frames[k].t_ns)
        .collect();
    assert_eq!(delivered, expected);
    let (out, touches) = run("timing.out_of_order=5", &frames, &truth); // 20 %
    let backwards = out.windows(2).filter(|w| w[1].t_ns < w[0].t_ns).count();
    assert_eq!(backwards, touches.len());
    let share = backwards as f64 / frames.len() as f64;
    assert!((share - 0.2).abs() < 0.02, "share {share}");
}

#[test]
fn each_fault_draws_from_its_own_stream() {
    let (frames, truth) = drive(30, 0.5, 3.0);
    let removed = |touches: &[Touch]| -> Vec<(usize, Vec<u32>)> {
        touches
            .iter()
            .filter(|t| t.fault == FaultId::LidarDropout)
            .map(|t| match &t.what {
                Touched::Returns { removed, .. } => (t.frame, removed.clone()),
                _ => (t.frame, vec![]),
            })
            .collect()
    };
    let (_, alone) = run("lidar.dropout=2", &frames, &truth);
    let (_, with) = run(
        "lidar.dropout=2,lidar.range_noise=2,timing.stamp_jitter=1",
        &frames,
        &truth,
    );
    assert_eq!(removed(&alone), removed(&with));
    // Upstream too: dropout acts after crosstalk and smoke, range noise after dropout, and
    // each keeps its draws for the returns it sees.
    let (_, with_upstream) = run(
        "lidar.crosstalk=3,lidar.smoke=2,lidar.dropout=2",
        &frames,
        &truth,
    );
    let recorded_removed = |touches: &[Touch]| -> Vec<(usize, Vec<u32>)> {
        removed(touches)
            .into_iter()
            .map(|(k, ids)| {
                (
                    k,
                    ids.into_iter().filter(|&i| (i as usize) < BEAMS).collect(),
                )
            })
            .collect()
    };
    let alone_ids = recorded_removed(&alone);
    for (k, ids) in recorded_removed(&with_upstream) {
        let before: Vec<u32> = alone_ids
            .iter()
            .find(|(j, _)| *j == k)
            .map(|(_, v)| v.clone())
            .unwrap_or_default();
        assert!(ids.iter().all(|i| before.contains(i)), "frame {k}: {ids:?}");
    }
    let (noisy, _) = run("lidar.range_noise=3", &frames, &truth);
    let (both, touches) = run("lidar.dropout=3,lidar.range_noise=3", &frames, &truth);
    for (k, f) in both.iter().enumerate() {
        let lost: Vec<u32> = removed(&touches)
            .into_iter()
            .filter(|(j, _)| *j == k)
            .flat_map(|(_, v)| v)
            .collect();
        let kept: Vec<DVec2> = noisy[k]
            .points
            .iter()
            .enumerate()
            .filter(|(i, _)| !lost.contains(&(*i as u32)))
            .map(|(_, p)| *p)
            .collect();
        assert_eq!(
            kept, f.points,
            "frame {k}: the noise on what dropout left is unchanged"
        );
    }
    let (a, _) = run("lidar.dropout=2", &frames, &truth);
    let (b, _) = run("lidar.dropout=2", &frames, &truth);
    assert_eq!(a, b, "seeded");
}

#[test]
fn a_bad_spec_names_the_item_and_why() {
    for (spec, what, why) in [
        ("lidar.dropuot=2", "lidar.dropuot=2", "unknown fault"),
        ("lidar.dropout=6", "lidar.dropout=6", "0–5"),
        ("lidar.dropout", "lidar.dropout", "NAME=SEVERITY"),
        (
            "lidar.dropout=2@sometimes",
            "lidar.dropout=2@sometimes",
            "unknown process",
        ),
        ("lidar.dropout=2@5+0", "lidar.dropout=2@5+0", "DURATION > 0"),
        (
            "lidar.dropout=1,lidar.dropout=2",
            "lidar.dropout=2",
            "twice",
        ),
        ("no/such/file.toml", "no/such/file.toml", ""),
    ] {
        let err = FaultSpec::parse(spec).expect_err(spec);
        assert_eq!(err.what, what, "{spec}: {err}");
        assert!(err.why.contains(why), "{spec}: {err}");
    }
}

#[test]
fn a_toml_file_names_its_scenarios() {
    let dir = std::env::temp_dir().join(format!("bindsim-faults-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let file = dir.join("days.toml");
    std::fs::write(
        &file,
        "[wet-day]\nfaults = [\"lidar.smoke=2\", \"odometry.slip=2@bursts:0.5\"]\n\
         [dusty]\nfaults = [\"lidar.smoke=4\"]\n",
    )
    .expect("write");
    let f = file.display().to_string();
    let spec = FaultSpec::parse(&format!("{f}:wet-day")).expect("valid");
    assert_eq!(spec.to_string(), "lidar.smoke=2,odometry.slip=2@bursts:0.5");
    let err = FaultSpec::parse(&f).expect_err("two scenarios");
    assert!(
        err.why.contains("wet-day, dusty") || err.why.contains("dusty, wet-day"),
        "{err}"
    );
    let err = FaultSpec::parse(&format!("{f}:sunny")).expect_err("no such");
    assert!(err.why.contains("no scenario [sunny]"), "{err}");
    std::fs::write(&file, "[x]\nfaults = [\"lidar.smoke=9\"]\n").expect("write");
    let err = FaultSpec::parse(&f).expect_err("bad severity");
    assert!(err.what.ends_with("[x]: lidar.smoke=9"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}
