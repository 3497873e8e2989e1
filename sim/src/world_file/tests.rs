use super::*;

const GOOD: &str = r#"
name = "t"

[[walls]]
points = [[0, 0], [6, 0]]
material = "drywall"

[[circles]]
center = [3, 2]
radius_m = 0.2
material = "metal"

[robot]
start = [1, 1]

[robot.trajectory]
kind = "waypoints"
waypoints = [[5, 1]]
speed_mps = 0.5
"#;

#[test]
fn good_world_parses() {
    let w = parse_world(GOOD, "good.toml").expect("valid");
    assert_eq!(w.obstacles.len(), 2);
    assert_eq!(w.robot.start.x_m, 1.0);
}

#[test]
fn negative_radius_names_line_and_field() {
    let bad = GOOD.replace("radius_m = 0.2", "radius_m = -0.2");
    let e = parse_world(&bad, "bad.toml").expect_err("negative radius");
    assert_eq!(e.line, 10);
    assert_eq!(e.field, "circles[0].radius_m");
    assert_eq!(e.to_string().lines().count(), 1);
}

#[test]
fn unknown_field_is_named() {
    let bad = GOOD.replace("radius_m = 0.2", "radius_m = 0.2\ncolour = \"red\"");
    let e = parse_world(&bad, "bad.toml").expect_err("unknown field");
    assert_eq!(e.field, "colour");
    assert_eq!(e.line, 11);
}
