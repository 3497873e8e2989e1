use super::*;

fn wall_world(start: Pose2) -> World {
    let materials = MaterialTable::builtin();
    let concrete = materials.id("concrete").expect("builtin");
    World {
        name: "t".into(),
        description: String::new(),
        materials,
        obstacles: vec![Obstacle {
            label: "walls[0]".into(),
            shape: Shape::Wall {
                points: vec![DVec2::new(0.0, 0.0), DVec2::new(4.0, 0.0)],
                thickness_m: 0.1,
            },
            material: concrete,
        }],
        actors: vec![],
        robot: RobotTask {
            start,
            trajectory: Trajectory::Explore {
                duration_s: 10.0,
                speed_mps: 0.5,
            },
        },
    }
}

#[test]
fn robot_spawned_in_a_wall_is_reported() {
    let issues = wall_world(Pose2::new(2.0, 0.05, 0.0)).validate();
    assert_eq!(issues.len(), 1, "{issues:?}");
    assert_eq!(issues[0].field, "robot.start");
    assert!(issues[0].message.contains("walls[0]"));
    assert!(wall_world(Pose2::new(2.0, 1.0, 0.0)).validate().is_empty());
}

#[test]
fn shape_distances() {
    let wall = Shape::Wall {
        points: vec![DVec2::ZERO, DVec2::new(4.0, 0.0)],
        thickness_m: 0.2,
    };
    assert!((wall.distance(DVec2::new(2.0, 1.0)) - 0.9).abs() < 1e-12);
    let b = Shape::Box {
        center: DVec2::ZERO,
        size_m: DVec2::new(2.0, 2.0),
        angle_rad: 0.0,
    };
    assert_eq!(b.distance(DVec2::new(0.5, 0.5)), 0.0);
    assert!((b.distance(DVec2::new(3.0, 0.0)) - 2.0).abs() < 1e-12);
}

#[test]
fn ping_pong_actor_turns_at_the_end() {
    let a = Actor {
        label: "actors[0]".into(),
        path: vec![DVec2::ZERO, DVec2::new(2.0, 0.0)],
        speed_mps: 1.0,
        radius_m: 0.2,
        material: MaterialId(0),
        motion: ActorMotion::PingPong,
        start_offset_m: 0.0,
    };
    assert!((a.position_at(1.5).x - 1.5).abs() < 1e-12);
    assert!((a.position_at(3.0).x - 1.0).abs() < 1e-12);
    assert!((a.position_at(4.0).x).abs() < 1e-12);
}

#[test]
fn absurd_sizes_are_refused_naming_the_field_and_the_limit() {
    let start = Pose2::new(2.0, 1.0, 0.0);
    // Points past the limit: refused at the obstacle that passes it, before its geometry is
    // checked (a pairwise crossing test of ten million points would not end).
    let mut w = wall_world(start);
    let zigzag = |k: usize| DVec2::new(k as f64 * 1e-3, 5.0 + (k % 2) as f64 * 1e-3);
    w.obstacles.push(Obstacle {
        label: "walls[1]".into(),
        shape: Shape::Wall {
            points: (0..MAX_WORLD_POINTS - 2).map(zigzag).collect(),
            thickness_m: 0.1,
        },
        material: w.obstacles[0].material,
    });
    assert!(w.too_many_points().is_none(), "exactly at the limit");
    w.obstacles.push(Obstacle {
        label: "walls[2]".into(),
        shape: Shape::Wall {
            points: vec![DVec2::new(0.0, 9.0), DVec2::new(1.0, 9.0)],
            thickness_m: 0.1,
        },
        material: w.obstacles[0].material,
    });
    let issues = w.validate();
    assert_eq!(issues.len(), 1, "{issues:?}");
    assert_eq!(issues[0].field, "walls[2].points");
    assert!(
        issues[0].message.contains("10000000 points"),
        "{}",
        issues[0].message
    );
    drop(w);
    // A drive of more than a day, and more laps than the limit.
    let mut w = wall_world(start);
    w.robot.trajectory = Trajectory::Explore {
        duration_s: 1e9,
        speed_mps: 0.5,
    };
    let issues = w.validate();
    assert_eq!(issues[0].field, "robot.trajectory.duration_s");
    assert!(issues[0].message.contains("86400"), "{}", issues[0].message);
    w.robot.trajectory = Trajectory::Waypoints {
        points: vec![DVec2::new(3.0, 1.0)],
        speed_mps: 0.5,
        laps: MAX_LAPS + 1,
    };
    let issues = w.validate();
    assert_eq!(issues[0].field, "robot.trajectory.laps");
    assert!(
        issues[0].message.contains("1..=10000"),
        "{}",
        issues[0].message
    );
}
