//! The SLAM's tests, and worlds and scans other modules' tests use.

use super::loop_closure::is_ambiguous;
use super::*;
use crate::eval::ape::ape;
use crate::scan::Scan;

/// Walls of an irregular 12 × 8 m room with two pillars: segments, world frame.
pub(crate) fn room() -> Vec<(DVec2, DVec2)> {
    let ring = |pts: &[(f64, f64)]| -> Vec<(DVec2, DVec2)> {
        (0..pts.len())
            .map(|k| {
                let (a, b) = (pts[k], pts[(k + 1) % pts.len()]);
                (DVec2::new(a.0, a.1), DVec2::new(b.0, b.1))
            })
            .collect()
    };
    let mut walls = ring(&[
        (-6.0, -4.0),
        (6.0, -4.0),
        (6.0, 1.0),
        (4.5, 4.0),
        (-6.0, 4.0),
    ]);
    walls.extend(ring(&[(1.0, 1.0), (1.6, 1.0), (1.6, 1.6), (1.0, 1.6)]));
    walls.extend(ring(&[(-3.0, -2.5), (-2.2, -2.5), (-2.6, -1.8)]));
    walls
}

/// A noiseless 360° scan of `walls` from `world_from_sensor`, one beam per half degree.
pub(crate) fn scan_of(walls: &[(DVec2, DVec2)], world_from_sensor: Pose2) -> Vec<DVec2> {
    let origin = world_from_sensor.translation();
    (0..720)
        .filter_map(|k| {
            let local = DVec2::from_angle((k as f64 * 0.5).to_radians());
            let dir = world_from_sensor.transform_vector(local);
            walls
                .iter()
                .filter_map(|&(a, b)| {
                    // origin + s·dir = a + u·(b − a), s > 0, u ∈ [0, 1].
                    let e = b - a;
                    let denom = dir.perp_dot(e);
                    if denom.abs() < 1e-12 {
                        return None;
                    }
                    let s = (a - origin).perp_dot(e) / denom;
                    let u = (a - origin).perp_dot(dir) / denom;
                    (s > 0.0 && (0.0..=1.0).contains(&u)).then_some(s)
                })
                .min_by(f64::total_cmp)
                .map(|s| local * s)
        })
        .collect()
}

/// A grid of `walls` mapped from `poses`, and the scan (≤ `max_range_m`) from `at`.
fn mapped(
    walls: &[(DVec2, DVec2)],
    poses: &[Pose2],
    at: Pose2,
    max_range_m: f64,
) -> (ProbabilityGrid, Vec<DVec2>) {
    let within = |points: Vec<DVec2>| -> Vec<DVec2> {
        points
            .into_iter()
            .filter(|p| p.length() <= max_range_m)
            .collect()
    };
    let mut grid = ProbabilityGrid::new(0.05, DVec2::ZERO);
    for &pose in poses {
        let world: Vec<DVec2> = within(scan_of(walls, pose))
            .iter()
            .map(|&p| pose.transform_point(p))
            .collect();
        grid.insert(pose.translation(), &world);
    }
    (grid, within(scan_of(walls, at)))
}

#[test]
fn a_match_along_a_featureless_corridor_is_ambiguous_and_one_in_a_room_is_not() {
    let free = MatchWeights::WITHOUT_PRIOR;
    let corridor = [
        (DVec2::new(-12.0, -0.75), DVec2::new(12.0, -0.75)),
        (DVec2::new(-12.0, 0.75), DVec2::new(12.0, 0.75)),
    ];
    let along: Vec<Pose2> = (-8..=8)
        .map(|k| Pose2::new(0.5 * k as f64, 0.0, 0.0))
        .collect();
    let at = Pose2::new(0.1, 0.05, 0.02);
    let (grid, scan) = mapped(&corridor, &along, at, 5.0);
    let matched = refinement::refine(&grid, &scan, at, at, free);
    assert!(
        is_ambiguous(&grid, &scan, matched, free, &Ambiguity::default()),
        "corridor match {matched:?} unique"
    );

    let walls = room();
    let around: Vec<Pose2> = (0..12)
        .map(|k| Pose2::new(-3.0 + 0.5 * k as f64, -1.0 + 0.1 * k as f64, 0.4 * k as f64))
        .collect();
    let at = Pose2::new(0.0, -0.5, 0.3);
    let (grid, scan) = mapped(&walls, &around, at, 5.0);
    let matched = refinement::refine(&grid, &scan, at, at, free);
    assert!(matched.score > 0.6, "{matched:?}");
    assert!(
        !is_ambiguous(&grid, &scan, matched, free, &Ambiguity::default()),
        "room match {matched:?} ambiguous"
    );
}

#[test]
fn a_stalled_odometry_stream_is_not_counted_twice() {
    // The robot drives forward while turning 8° per scan; its odometry is exact but
    // repeats each reading for five scans and then jumps, as the MIT CSAIL log's does.
    let walls = room();
    let truth: Vec<Pose2> = (0..60)
        .map(|k| {
            let theta = (8.0 * k as f64).to_radians();
            Pose2::new(-1.0 + 0.03 * k as f64, -0.5 + 0.01 * k as f64, theta)
        })
        .collect();
    let options = SlamOptions {
        odometry: OdometryMode::Weighted,
        loop_closure: false,
        ..SlamOptions::default()
    };
    let mut slam = Slam::new(options);
    for (k, pose) in truth.iter().enumerate() {
        slam.add_scan(&Scan {
            t_ns: k as i64 * 100_000_000,
            points: scan_of(&walls, *pose),
            odometry: Some(truth[k - k % 6]),
        });
    }
    let reference = Trajectory {
        poses: truth
            .iter()
            .enumerate()
            .map(|(k, &pose)| Stamped {
                t_ns: k as i64 * 100_000_000,
                pose,
            })
            .collect(),
    };
    let result = slam.finish();
    let error = ape(&result.trajectory, &reference, 10_000_000, true);
    assert_eq!(error.pairs, truth.len());
    assert!(error.stats.max < 0.05, "{:?}", error.stats);
}

#[test]
fn a_submap_ends_after_its_path_as_well_as_after_its_nodes() {
    // Twenty scans a metre apart along a 24 m corridor: each one a node.
    let corridor = [
        (DVec2::new(-2.0, -1.0), DVec2::new(22.0, -1.0)),
        (DVec2::new(-2.0, 1.0), DVec2::new(22.0, 1.0)),
    ];
    let submaps_with = |submap_path_m: f64| {
        let mut slam = Slam::new(SlamOptions {
            odometry: OdometryMode::Full,
            loop_closure: false,
            submap_path_m,
            ..SlamOptions::default()
        });
        for k in 0..20 {
            let pose = Pose2::new(k as f64, 0.0, 0.0);
            slam.add_scan(&Scan {
                t_ns: k * 1_000_000_000,
                points: scan_of(&corridor, pose),
                odometry: Some(pose),
            });
        }
        let result = slam.finish();
        assert_eq!(result.nodes, 20);
        result.submaps
    };
    // 18 m: the second submap starts once the first holds 9 m (node 10), the first ends
    // at 18 m (node 18), and the second is not yet half full at the last node.
    assert_eq!(submaps_with(18.0), 2);
    // 4 m: the next one starts once the newest holds 2 m and the older has ended, every
    // third node or so.
    assert_eq!(submaps_with(4.0), 6);
    // Without the cap 20 nodes are one submap, not yet half of 90.
    assert_eq!(submaps_with(1e6), 1);
}

#[test]
fn the_path_since_a_loop_closed_grows_with_the_nodes_and_a_closure_resets_it() {
    // Along a corridor and back: 12 scans out a metre apart, 12 back over the same ground.
    let corridor = [
        (DVec2::new(-2.0, -1.0), DVec2::new(16.0, -1.0)),
        (DVec2::new(-2.0, 1.0), DVec2::new(16.0, 1.0)),
        (DVec2::new(-2.0, -1.0), DVec2::new(-2.0, 1.0)),
        (DVec2::new(6.5, -1.0), DVec2::new(6.5, -0.4)),
        (DVec2::new(3.5, 1.0), DVec2::new(3.5, 0.3)),
    ];
    let run = |loop_closure: bool| {
        let mut slam = Slam::new(SlamOptions {
            odometry: OdometryMode::Full,
            loop_closure,
            submap_path_m: 4.0,
            ..SlamOptions::default()
        });
        let xs = (0..12).chain((0..12).rev());
        for (k, x) in xs.enumerate() {
            let pose = Pose2::new(x as f64, 0.0, 0.0);
            slam.add_scan(&Scan {
                t_ns: k as i64 * 1_000_000_000,
                points: scan_of(&corridor, pose),
                odometry: Some(pose),
            });
        }
        (slam.path_since_closure_m, slam.loop_closures)
    };
    let (path_m, closures) = run(false);
    // 11 m out, 0 at the turn (the same pose twice), 11 m back.
    assert!((path_m - 22.0).abs() < 1e-6, "{path_m}");
    assert_eq!(closures, 0);
    let (path_m, closures) = run(true);
    assert!(closures > 0);
    assert!(path_m < 11.0, "{path_m} m since the last closure");
}

#[test]
fn the_simulated_test_scans_are_coarse_and_the_real_logs_lasers_would_be_too() {
    // `scan_of`'s 0.5° over 360° is a coarse laser's scan, as the MIT CSAIL log's 0.5° over
    // 180° is.
    let points = scan_of(&room(), Pose2::IDENTITY);
    let options = SlamOptions::default();
    let kind = options.kind(
        crate::scan::median_bearing_step_rad(&points),
        crate::scan::bearing_span_rad(&points),
    );
    assert_eq!(kind, ScanKind::Coarse);
    let half: Vec<DVec2> = points.iter().copied().filter(|p| p.x > 0.0).collect();
    assert!((crate::scan::bearing_span_rad(&half) - std::f64::consts::PI).abs() < 0.02);
}
