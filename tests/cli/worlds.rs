//! World files, `bindsim worlds`, and how the sensors' cost grows with a world.

use crate::support::*;
use std::path::PathBuf;

#[test]
fn malformed_worlds_give_one_line_naming_file_line_and_field() {
    let fixtures = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/worlds");
    let cases = [
        ("bad_toml.toml", 4, "points"),
        ("unknown_material.toml", 10, "boxes[0].material"),
        ("self_intersecting_polygon.toml", 8, "polygons[0].points"),
        ("robot_in_wall.toml", 8, "robot.start"),
        ("negative_radius.toml", 9, "circles[0].radius_m"),
        ("nan.toml", 8, "boxes[0].center"),
        ("unknown_field.toml", 11, "colour"),
        ("missing_trajectory.toml", 7, "robot.trajectory"),
    ];
    for (file, line, field) in cases {
        let path = fixtures.join(file);
        let out_dir = tmp();
        for args in [
            vec!["worlds", "show", path_str(&path)],
            vec![
                "generate",
                "--world",
                path_str(&path),
                "--out",
                path_str(out_dir.path()),
            ],
        ] {
            let out = run(&args);
            let err = stderr(&out);
            assert_eq!(out.status.code(), Some(2), "{file}: {err}");
            assert_eq!(err.lines().count(), 1, "{file}: {err}");
            let want = format!("{file}:{line}: {field}: ");
            assert!(err.contains(&want), "{file}: expected `{want}` in `{err}`");
            assert!(!err.contains("panicked"), "{err}");
        }
        assert!(
            std::fs::read_dir(out_dir.path())
                .expect("dir")
                .next()
                .is_none(),
            "{file}: wrote data"
        );
    }
}

#[test]
fn worlds_are_listed_shown_and_rendered() {
    let list = String::from_utf8_lossy(&ok(&["worlds", "list"]).stdout).into_owned();
    for name in [
        "hallway",
        "office",
        "flat",
        "loop",
        "lab",
        "procedural:office:SEED",
    ] {
        assert!(list.contains(name), "{name} missing from {list}");
    }
    let show = String::from_utf8_lossy(&ok(&["worlds", "show", "lab"]).stdout).into_owned();
    assert!(show.contains("actors       3"), "{show}");
    let toml =
        String::from_utf8_lossy(&ok(&["worlds", "show", "loop", "--toml"]).stdout).into_owned();
    assert!(toml.contains("laps = 2"));
    let dir = tmp();
    let png = dir.path().join("office.png");
    ok(&[
        "worlds",
        "render",
        "procedural:office:3",
        "--out",
        path_str(&png),
    ]);
    let bytes = std::fs::read(&png).expect("png written");
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
}

#[test]
fn bench_sensors_walls_times_both_worlds_and_prints_the_ratio() {
    one_line_error(&run(&["bench", "sensors", "--walls", "0"]), &["--walls"]);
    let o = run(&["bench", "sensors", "--walls", "300", "--world", "lab"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let report: serde_json::Value = serde_json::from_slice(
        &ok(&["bench", "sensors", "--walls", "300", "--frames", "2"]).stdout,
    )
    .expect("json");
    assert_eq!(report["small"]["world"], "scattered-walls:100:0");
    assert_eq!(report["large"]["world"], "scattered-walls:300:0");
    for model in ["lidar", "radar", "sonar"] {
        let (small, large) = (
            report["small"]["sensors"][model]["ms_per_frame"]
                .as_f64()
                .expect("small"),
            report["large"]["sensors"][model]["ms_per_frame"]
                .as_f64()
                .expect("large"),
        );
        let ratio = report["ratio"][model].as_f64().expect("ratio");
        assert!(small > 0.0 && large > 0.0, "{model}");
        assert!(
            (ratio - large / small).abs() <= 0.01 + 0.01 * ratio,
            "{model}: {ratio}"
        );
    }
}

#[test]
fn a_ros_map_is_shown_and_generates_and_a_bad_one_is_one_line() {
    // A 4 m × 3 m room at 5 cm a cell: a wall two cells thick all round, a free floor, and
    // one square pillar; 0 is occupied (negate 0), 254 free.
    let dir = tmp();
    let (w, h) = (80usize, 60usize);
    let mut pgm = format!("P5\n{w} {h}\n255\n").into_bytes();
    for y in 0..h {
        for x in 0..w {
            let wall = x < 2 || y < 2 || x >= w - 2 || y >= h - 2;
            let pillar = (30..36).contains(&x) && (20..26).contains(&y);
            pgm.push(if wall || pillar { 0 } else { 254 });
        }
    }
    std::fs::write(dir.path().join("room.pgm"), &pgm).expect("pgm");
    let yaml = "image: room.pgm\nresolution: 0.05\norigin: [-2.0, -1.5, 0.0]\n\
                negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n";
    let map = dir.path().join("map.yaml");
    std::fs::write(&map, yaml).expect("yaml");

    let shown =
        String::from_utf8_lossy(&ok(&["worlds", "show", path_str(&map)]).stdout).into_owned();
    // The image, plus the half cell by which the solid beyond its edge reaches in.
    assert!(shown.contains("extent       4.1 x 3.1 m"), "{shown}");
    assert!(shown.contains("explore for"), "{shown}");
    // At least the room's four walls and the pillar's four sides.
    let faces: usize = shown
        .lines()
        .find_map(|l| l.strip_prefix("surfaces"))
        .and_then(|l| l.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .expect("a surfaces line");
    assert!((8..=16).contains(&faces), "{shown}");

    let out = dir.path().join("corpus");
    ok(&[
        "generate",
        "--world",
        path_str(&map),
        "--samples",
        "20",
        "--out",
        path_str(&out),
        "--quiet",
    ]);
    assert_eq!(manifest_json(&out)["samples"], 20);

    // Malformed: one line naming the file and the field, exit 2, nothing written.
    for (name, text, needle) in [
        (
            "bad_resolution.yaml",
            yaml.replace("0.05", "-1"),
            "resolution",
        ),
        (
            "no_image.yaml",
            yaml.replace("room.pgm", "absent.pgm"),
            "absent.pgm",
        ),
        (
            "not_yaml.yaml",
            "image: [room.pgm\n".to_owned(),
            "not_yaml.yaml",
        ),
    ] {
        let bad = dir.path().join(name);
        std::fs::write(&bad, text).expect("write");
        let bad_out = dir.path().join(format!("out-{name}"));
        for args in [
            vec!["worlds", "show", path_str(&bad)],
            vec![
                "generate",
                "--world",
                path_str(&bad),
                "--out",
                path_str(&bad_out),
            ],
        ] {
            one_line_error(&run(&args), &[name, needle]);
        }
        assert!(
            !bad_out.join("manifest.json").exists(),
            "{name}: wrote a manifest"
        );
    }
}
