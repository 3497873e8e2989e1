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

#[test]
fn an_outline_faces_one_way_and_a_crossing_one_is_refused() {
    let with = |points: &str| {
        GOOD.replace(
            "[robot]",
            &format!("[[outlines]]\npoints = {points}\nmaterial = \"concrete\"\n\n[robot]"),
        )
    };
    let w = parse_world(&with("[[0, 3], [6, 3]]"), "o.toml").expect("valid");
    let s = crate::surfaces::Surfaces::of(&w);
    let faces: Vec<_> = s.faces.iter().filter(|f| f.a.y == 3.0).collect();
    // Solid on the left of travel (+x): the one face looks down, towards the robot.
    assert_eq!(faces.len(), 1);
    assert_eq!(faces[0].normal, glam::DVec2::new(0.0, -1.0));
    let e = parse_world(&with("[[0, 3], [6, 3], [6, 4], [3, 2]]"), "o.toml").expect_err("crosses");
    assert_eq!(e.field, "outlines[0].points");
    assert!(e.message.contains("the outline crosses itself"), "{e}");
}

#[test]
fn a_map_table_imports_its_map_and_names_a_bad_setting_by_line() {
    // A 2 × 1.5 m room at 5 cm: a wall two cells thick around free cells.
    let dir = std::env::temp_dir().join(format!("bindsim-map-table-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let (w, h) = (44, 34);
    let mut pgm = format!("P5\n{w} {h}\n255\n").into_bytes();
    for j in 0..h {
        for i in 0..w {
            let wall = i < 2 || j < 2 || i >= w - 2 || j >= h - 2;
            pgm.push(if wall { 0 } else { 254 });
        }
    }
    std::fs::write(dir.join("room.pgm"), pgm).expect("write");
    std::fs::write(
        dir.join("room.yaml"),
        "image: room.pgm\nresolution: 0.05\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n\
         occupied_thresh: 0.65\nfree_thresh: 0.196\n",
    )
    .expect("write");
    let file = dir.join("w.toml").display().to_string();
    let with = |extra: &str| format!("name = \"room\"\n\n[map]\nyaml = \"room.yaml\"\n{extra}");
    let w = parse_world(&with(""), &file).expect("valid");
    assert!(
        w.obstacles
            .iter()
            .all(|o| o.label.starts_with("map.outlines["))
    );
    assert!(matches!(
        w.robot.trajectory,
        crate::world::Trajectory::Explore { .. }
    ));
    let e = parse_world(&with("material = \"brick\"\nunknown = \"castle\"\n"), &file)
        .expect_err("bad unknown");
    assert_eq!((e.field.as_str(), e.line), ("map.unknown", 6), "{e}");
    let e = parse_world(&with("material_values = { 0 = \"glass\" }\n"), &file)
        .expect_err("values without an image");
    assert_eq!(e.field, "map.material_values", "{e}");
    let e = parse_world(&with("tolerance_m = 3\n"), &file).expect_err("tolerance");
    assert_eq!((e.field.as_str(), e.line), ("map.tolerance_m", 5), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}
