use super::*;

/// A sparse scan's weights without odometry (`sparse.registration.prior_weight` = 1).
const SPARSE_WITHOUT_ODOMETRY: crate::slam::refinement::MatchWeights =
    crate::slam::refinement::MatchWeights {
        occupied: 1.0,
        translation: 1.0,
        rotation: 1.0,
        degeneracy_ratio: 0.0,
        surfaces_only: true,
        function_tolerance: 0.0,
    };

/// Where `points` fit `grid`'s surfaces best near the origin, refined without a prior.
fn optimum_of(grid: &ProbabilityGrid, points: &[DVec2]) -> Pose2 {
    let free = crate::slam::refinement::MatchWeights {
        surfaces_only: true,
        ..crate::slam::refinement::MatchWeights::WITHOUT_PRIOR
    };
    crate::slam::refinement::refine(grid, points, Pose2::IDENTITY, Pose2::IDENTITY, free).pose
}

#[test]
fn the_rotation_search_finds_a_turn_that_the_prior_holds_refinement_from() {
    let (g, pts) = crate::slam::refinement::tests::room();
    let w = SPARSE_WITHOUT_ODOMETRY;
    // The sensor is really at the origin; the prediction missed an 8° turn. Refined from
    // it, with the prior there, the scan stops short of the turn.
    let predicted = Pose2::new(0.0, 0.0, 8f64.to_radians());
    let refined = crate::slam::refinement::refine(&g, &pts, predicted, predicted, w);
    assert!(
        refined.pose.theta_rad > 0.5f64.to_radians(),
        "{:?}",
        refined.pose
    );
    // The search lands within the walls' cells (where every rotation fits the surfaces
    // alike), and refinement from there, the prior with it, reaches the turn.
    let found = best_rotation(
        &g,
        &pts,
        predicted,
        10f64.to_radians(),
        0.25f64.to_radians(),
    );
    assert!(found.theta_rad.abs() < 1f64.to_radians(), "{:?}", found);
    assert_eq!(found.translation(), predicted.translation());
    let refined = crate::slam::refinement::refine(&g, &pts, found, found, w);
    assert!(
        refined.pose.theta_rad.abs() < 0.3f64.to_radians(),
        "{:?}",
        refined.pose
    );
    // A prediction at the map's optimum is kept.
    let optimum = optimum_of(&g, &pts);
    let kept = best_rotation(&g, &pts, optimum, 10f64.to_radians(), 0.25f64.to_radians());
    assert_eq!(kept, optimum);
    assert_eq!(best_rotation(&g, &[], predicted, 0.1, 0.01), predicted);
}

#[test]
fn of_rotations_that_fit_alike_the_search_keeps_the_prediction() {
    // A ring of wall around the sensor fits every rotation alike (up to the cells' grain).
    let ring: Vec<DVec2> = (0..360)
        .map(|i| DVec2::from_angle((i as f64).to_radians()) * 2.0)
        .collect();
    let mut g = ProbabilityGrid::new(0.05, DVec2::ZERO);
    for _ in 0..30 {
        g.insert(DVec2::ZERO, &ring);
    }
    let scan: Vec<DVec2> = ring.iter().step_by(3).copied().collect();
    let predicted = Pose2::new(0.0, 0.0, 0.3);
    let found = best_rotation(
        &g,
        &scan,
        predicted,
        5f64.to_radians(),
        0.25f64.to_radians(),
    );
    // Within the grain (taking the best score outright picks 2.25° away).
    assert_eq!(found.translation(), predicted.translation());
    assert!(
        (found.theta_rad - predicted.theta_rad).abs() <= 0.6f64.to_radians(),
        "{:?}",
        found
    );
}

#[test]
fn the_translation_search_puts_returns_back_on_surfaces_beyond_refinements_reach() {
    let (g, pts) = crate::slam::refinement::tests::room();
    let w = SPARSE_WITHOUT_ODOMETRY;
    // The sensor is really at the origin; the prediction is 15 cm off, three cells, where
    // no surface pulls the returns: refined from it, with the prior there, the scan stays.
    let predicted = Pose2::new(0.12, -0.09, 0.0);
    let refined = crate::slam::refinement::refine(&g, &pts, predicted, predicted, w);
    assert!(
        refined.pose.translation().length() > 0.1,
        "{:?}",
        refined.pose
    );
    // The search lands within a cell of the truth, and refinement from there, the prior
    // with it, reaches the map's optimum (within half a cell of the truth: the returns
    // sit at cell centres).
    let optimum = optimum_of(&g, &pts);
    let found = best_translation(&g, &pts, predicted, 0.15, 0.025, None);
    assert!(found.translation().length() < 0.03, "{:?}", found);
    assert_eq!(found.theta_rad, predicted.theta_rad);
    let refined = crate::slam::refinement::refine(&g, &pts, found, found, w);
    assert!(
        (optimum.inverse() * refined.pose).translation().length() < 0.01,
        "{:?} against {:?}",
        refined.pose,
        optimum
    );
    // A prediction at the map's optimum is kept; beyond the radius nothing is found.
    assert_eq!(
        best_translation(&g, &pts, optimum, 0.15, 0.025, None),
        optimum
    );
    let far = Pose2::new(0.3, 0.0, 0.0);
    let found = best_translation(&g, &pts, far, 0.15, 0.025, None);
    assert!(found.x_m >= 0.15 - 1e-9, "{:?}", found);
    assert_eq!(
        best_translation(&g, &[], predicted, 0.15, 0.025, None),
        predicted
    );
}

#[test]
fn along_a_corridor_the_translation_search_keeps_the_prediction() {
    // Two walls, slightly slanted so that their cells step from row to row: along them
    // every offset fits alike, up to the cells' grain; across them one offset fits.
    let wall = |y0: f64| {
        (0..300).map(move |i| {
            let x = -6.0 + i as f64 * 0.04;
            DVec2::new(x, y0 + 0.006 * x)
        })
    };
    let walls: Vec<DVec2> = wall(1.0).chain(wall(-1.0)).collect();
    let mut g = ProbabilityGrid::new(0.05, DVec2::ZERO);
    for _ in 0..30 {
        g.insert(DVec2::ZERO, &walls);
    }
    let scan: Vec<DVec2> = walls
        .iter()
        .filter(|p| (-2.0..4.0).contains(&p.x))
        .step_by(3)
        .copied()
        .collect();
    let predicted = Pose2::new(0.1, 0.06, 0.0);
    let found = best_translation(&g, &scan, predicted, 0.15, 0.025, None);
    assert!(found.y_m.abs() <= 0.02, "{:?}", found);
    assert!((found.x_m - predicted.x_m).abs() <= 0.03, "{:?}", found);
}

#[test]
fn searched_across_a_corridor_the_translation_search_ignores_the_walls_grain() {
    // A corridor whose walls the map holds as a comb (hit for 0.25 m, unhit for the next
    // 0.25 m: a young map's grain), and a scan from the origin whose returns lie on
    // 0.1–0.35 m of every 0.5 m, 40 % of them in the comb's gaps.
    let walls = |keep: &dyn Fn(f64) -> bool| -> Vec<DVec2> {
        (0..300)
            .map(|i| -6.0 + i as f64 * 0.04)
            .filter(|&x| keep(x.rem_euclid(0.5)))
            .flat_map(|x| [DVec2::new(x, 1.025), DVec2::new(x, -1.025)])
            .collect()
    };
    let map = walls(&|phase| phase < 0.25);
    let mut g = ProbabilityGrid::new(0.05, DVec2::ZERO);
    for _ in 0..30 {
        g.insert(DVec2::ZERO, &map);
    }
    let scan: Vec<DVec2> = walls(&|phase| (0.1..0.35).contains(&phase))
        .into_iter()
        .filter(|p| (-2.0..4.0).contains(&p.x))
        .collect();
    // The prediction is a cell off across the corridor and right along it. Over the disc
    // the search moves the scan 0.1 m along the walls, onto the comb's teeth.
    let predicted = Pose2::new(0.0, 0.05, 0.0);
    let disc = best_translation(&g, &scan, predicted, 0.15, 0.025, None);
    assert!(disc.x_m < -0.07, "{disc:?}");
    // Across the corridor only, it keeps the way along and finds the walls.
    let line = Line {
        direction: DVec2::Y,
        margin: f64::INFINITY,
    };
    let across = best_translation(&g, &scan, predicted, 0.15, 0.025, Some(line));
    assert_eq!(across.x_m, predicted.x_m);
    assert!(across.y_m.abs() < 0.013, "{across:?}");
    assert_eq!(across.theta_rad, predicted.theta_rad);
}

#[test]
fn a_short_face_across_a_corridor_takes_the_scan_off_its_line_only_past_the_margin() {
    // Two walls 2.05 m apart and a 0.6 m face across the corridor 3 m ahead; the scan is
    // from the origin, and the prediction 0.1 m ahead along the walls, a cell off across.
    let corridor = |x_range: std::ops::Range<f64>| -> Vec<DVec2> {
        let walls = (0..300)
            .map(|i| -6.0 + i as f64 * 0.04)
            .filter(|x| x_range.contains(x))
            .flat_map(|x| [DVec2::new(x, 1.025), DVec2::new(x, -1.025)]);
        let face = (0..15).map(|i| DVec2::new(3.025, -0.3 + i as f64 * 0.04));
        walls.chain(face).collect()
    };
    let mut g = ProbabilityGrid::new(0.05, DVec2::ZERO);
    for _ in 0..30 {
        g.insert(DVec2::ZERO, &corridor(-6.0..6.0));
    }
    let scan = corridor(-2.0..3.0);
    let predicted = Pose2::new(0.1, 0.05, 0.0);
    let line = |margin| Line {
        direction: DVec2::Y,
        margin,
    };
    // The face's 15 of 265 returns fit 0.1 m back: clearly better than on the line.
    let found = best_translation(&g, &scan, predicted, 0.15, 0.025, Some(line(0.01)));
    assert!(found.x_m.abs() <= 0.025, "{found:?}");
    assert!(found.y_m.abs() <= 0.013, "{found:?}");
    // A margin above that gain keeps the scan on the line, as the line alone does.
    for margin in [0.2, f64::INFINITY] {
        let held = best_translation(&g, &scan, predicted, 0.15, 0.025, Some(line(margin)));
        assert_eq!(held.x_m, predicted.x_m, "margin {margin}");
        assert!(held.y_m.abs() <= 0.013, "margin {margin}: {held:?}");
    }
}

#[test]
fn branch_and_bound_finds_a_large_offset_exhaustive_search_would() {
    let (g, pts) = crate::slam::refinement::tests::room();
    let pre = Precomputed::new(&g, 6);
    // The sensor is really at the origin; we guess 0.6 m and 12° off.
    let guess = Pose2::new(0.45, -0.4, 0.21);
    let m = search(
        &pre,
        &pts,
        guess,
        Window {
            linear_m: 1.0,
            angular_rad: 0.35,
        },
        0.5,
    )
    .expect("found");
    assert!(m.pose.translation().length() < 0.06, "{:?}", m.pose);
    assert!(m.pose.theta_rad.abs() < 0.02, "{:?}", m.pose);
    assert!(m.score > 0.6, "{}", m.score);
    // Nothing that fits exists far away.
    assert!(
        search(
            &pre,
            &pts,
            Pose2::new(30.0, 30.0, 0.0),
            Window {
                linear_m: 0.5,
                angular_rad: 0.1
            },
            0.5
        )
        .is_none()
    );
}

#[test]
fn a_search_on_the_region_it_reads_finds_what_the_whole_grid_finds() {
    // The room, and a second one 20 m away that makes the grid far larger than the scan.
    let (mut g, pts) = crate::slam::refinement::tests::room();
    let far: Vec<DVec2> = pts.iter().map(|&p| p + DVec2::new(20.0, 8.0)).collect();
    for _ in 0..30 {
        g.insert(DVec2::new(20.0, 8.0), &far);
    }
    let window = Window {
        linear_m: 0.3,
        angular_rad: 0.1,
    };
    let penalty = Penalty {
        translation_per_m: 0.1,
        rotation_per_rad: 0.1,
    };
    for depth in 1..=4 {
        for guess in [
            Pose2::new(0.12, -0.08, 0.05),
            Pose2::new(-0.2, 0.25, -0.08),
            Pose2::new(0.0, 0.0, 0.0),
        ] {
            let region = Precomputed::for_search(&g, depth, &pts, guess, window);
            let whole = Precomputed::new(&g, depth);
            assert!(region.width * region.height * 4 < whole.width * whole.height);
            let a = search_near(&region, &pts, guess, window, 0.0, penalty);
            let b = search_near(&whole, &pts, guess, window, 0.0, penalty);
            assert_eq!(a, b, "depth {depth}, guess {guess:?}");
            assert!(a.expect("found").pose.translation().length() < 0.06);
        }
    }
}

#[test]
fn of_poses_that_fit_alike_the_penalty_picks_the_nearest() {
    assert_eq!(Penalty::NONE.factor(3.0, 1.0), 1.0);
    let penalty = Penalty {
        translation_per_m: 0.1,
        rotation_per_rad: 0.1,
    };
    assert!(penalty.factor(0.1, 0.0) < 1.0);
    assert!(penalty.factor(0.2, 0.0) < penalty.factor(0.1, 0.0));
    // Two long walls: along them every offset fits alike.
    let wall: Vec<DVec2> = (0..400)
        .flat_map(|i| {
            let x = -10.0 + i as f64 * 0.05;
            [DVec2::new(x, 1.0), DVec2::new(x, -1.0)]
        })
        .collect();
    let mut g = ProbabilityGrid::new(0.05, DVec2::ZERO);
    for _ in 0..30 {
        g.insert(DVec2::ZERO, &wall);
    }
    let scan: Vec<DVec2> = wall.iter().copied().filter(|p| p.x.abs() < 3.0).collect();
    let guess = Pose2::new(0.3, 0.0, 0.0);
    let window = Window {
        linear_m: 0.5,
        angular_rad: 0.02,
    };
    let pre = Precomputed::new(&g, 3);
    let m = search_near(&pre, &scan, guess, window, 0.0, penalty).expect("found");
    assert!((m.pose.x_m - guess.x_m).abs() < 1e-9, "{m:?}");
    assert!(m.pose.y_m.abs() < 0.05, "{m:?}");
}

#[test]
fn the_known_part_of_a_grid_holds_the_whole_grids_levels() {
    // The room, seen again 12 m away: the grid has grown by halves well past both.
    let (mut g, pts) = crate::slam::refinement::tests::room();
    let far: Vec<DVec2> = pts.iter().map(|&p| p + DVec2::new(12.0, 5.0)).collect();
    for _ in 0..30 {
        g.insert(DVec2::new(12.0, 5.0), &far);
    }
    let (w, h) = g.size();
    for depth in [1, 3, 5, 8] {
        let known = Precomputed::of_known(&g, depth);
        let whole = Precomputed::new(&g, depth);
        assert!(known.width * known.height < whole.width * whole.height);
        assert_eq!(known.maxima, whole.maxima);
        let at = |pre: &Precomputed, level: usize, x: i64, y: i64| {
            pre.value(level, x - pre.first_cell.0, y - pre.first_cell.1)
        };
        for level in 0..depth {
            for y in -20..h as i64 + 20 {
                for x in -20..w as i64 + 20 {
                    assert_eq!(
                        at(&known, level, x, y),
                        at(&whole, level, x, y),
                        "depth {depth}, level {level}, cell ({x}, {y})"
                    );
                }
            }
        }
    }
    let empty = ProbabilityGrid::new(0.05, DVec2::ZERO);
    assert_eq!(
        Precomputed::of_known(&empty, 4).maxima,
        Precomputed::new(&empty, 4).maxima
    );
}

#[test]
fn the_quantized_levels_are_the_rounded_max_pool_of_the_grid() {
    let (g, _) = crate::slam::refinement::tests::room();
    let pre = Precomputed::new(&g, 4);
    let (w, h) = g.size();
    for level in 0..4 {
        let reach = (1i64 << level) - 1;
        for y in (0..h as i64).step_by(3) {
            for x in (0..w as i64).step_by(3) {
                let pooled = (x..=x + reach)
                    .flat_map(|wx| (y..=y + reach).map(move |wy| (wx, wy)))
                    .filter(|&(wx, wy)| wx < w as i64 && wy < h as i64)
                    .map(|(wx, wy)| g.probability(wx, wy))
                    .fold(0.0f32, f32::max);
                assert_eq!(
                    pre.value(level, x, y),
                    super::quantized(pooled),
                    "({x}, {y})"
                );
            }
        }
    }
    // A part narrower and lower than the coarsest window.
    let pre = Precomputed::of_cells(&g, 6, (40, 40), (43, 42));
    for level in 0..6 {
        for (x, y) in [(0, 0), (2, 1), (1, 0)] {
            let pooled = (x..3)
                .flat_map(|wx| (y..2).map(move |wy| (wx, wy)))
                .map(|(wx, wy)| g.probability(40 + wx, 40 + wy))
                .fold(0.0f32, f32::max);
            let reach = 1 << level;
            if x + reach >= 3 && y + reach >= 2 {
                assert_eq!(pre.value(level, x, y), super::quantized(pooled), "{level}");
            }
        }
    }
}
