//! Evaluating anyone's output: `bindsim ape` against evo itself.

use crate::support::*;
use std::path::Path;

/// `bindsim ape` and evo on the same files, for every alignment: every statistic within
/// 1e-6 m, the same pair count.
fn agrees_with_evo(reference: &Path, estimate: &Path) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/evo_ape.py");
    for align in ["none", "se2", "se2-scale"] {
        let ours = ok(&[
            "ape",
            "--ref",
            path_str(reference),
            "--est",
            path_str(estimate),
            "--align",
            align,
        ]);
        let ours: serde_json::Value = serde_json::from_slice(&ours.stdout).expect("json");
        let e = python(&[&script, &reference, &estimate, &align, &"0.01"]);
        let evo: serde_json::Value = serde_json::from_slice(&e.stdout).expect("json");
        assert_eq!(ours["pairs"], evo["pairs"], "{align}: {ours} vs {evo}");
        for stat in ["rmse_m", "mean_m", "median_m", "std_m", "min_m", "max_m"] {
            let (a, b) = (ours[stat].as_f64(), evo[stat].as_f64());
            let (Some(a), Some(b)) = (a, b) else {
                panic!("{align} {stat}: {ours} vs {evo}");
            };
            assert!(
                (a - b).abs() <= 1e-6,
                "{align} {stat}: bindsim {a}, evo {b}"
            );
        }
    }
}

#[test]
fn ape_equals_evo_on_a_simulated_run_and_on_the_csail_reference() {
    if !python_has(&["evo"]) {
        return;
    }
    let dir = tmp();
    let out = dir.path().join("flat");
    ok(&[
        "slam",
        "--input",
        "flat",
        "--odometry",
        "weighted",
        "--faults",
        "odometry.noise=3",
        "--out",
        path_str(&out),
    ]);
    agrees_with_evo(&out.join("ground_truth.tum"), &out.join("trajectory.tum"));
    let Some(real) = shared_data() else {
        return;
    };
    let out = dir.path().join("csail");
    ok(&[
        "slam",
        "--input",
        path_str(&real.join("mit-csail.clf")),
        "--odometry",
        "weighted",
        "--out",
        path_str(&out),
    ]);
    agrees_with_evo(
        &real.join("mit-csail-gmapping-reference.tum"),
        &out.join("trajectory.tum"),
    );
}

#[test]
fn bad_ape_input_is_a_one_line_error() {
    let dir = tmp();
    let good = dir.path().join("a.tum");
    std::fs::write(&good, "1.0 0 0 0 0 0 0 1\n2.0 1 0 0 0 0 0 1\n").expect("write");
    let bad = dir.path().join("bad.tum");
    std::fs::write(&bad, "1.0 0 0 0 0 0 0 1\n2.0 x 0 0 0 0 0 1\n").expect("write");
    let late = dir.path().join("late.tum");
    std::fs::write(&late, "100.0 0 0 0 0 0 0 1\n").expect("write");
    let g = path_str(&good);
    for (args, needles) in [
        (
            vec!["ape", "--ref", g, "--est", g, "--align", "sim3"],
            vec!["--align", "sim3", "se2-scale"],
        ),
        (
            vec!["ape", "--ref", g, "--est", path_str(&bad)],
            vec!["bad.tum:2"],
        ),
        (
            vec!["ape", "--ref", g, "--est", path_str(&late)],
            vec!["no poses within 0.01 s"],
        ),
        (
            vec!["ape", "--ref", g, "--est", g, "--t-max-diff=-1"],
            vec!["--t-max-diff"],
        ),
        (
            vec!["ape", "--ref", "missing.tum", "--est", g],
            vec!["missing.tum"],
        ),
    ] {
        one_line_error(&run(&args), &needles);
    }
    // The same trajectory: zero error, every pose paired.
    let same: serde_json::Value =
        serde_json::from_slice(&ok(&["ape", "--ref", g, "--est", g]).stdout).expect("json");
    assert_eq!(same["pairs"], 2);
    assert_eq!(same["rmse_m"], 0.0);
}

#[test]
fn map_iou_scores_any_ros_map_against_a_world_or_another_map() {
    let dir = tmp();
    let out = dir.path().join("flat");
    ok(&["slam", "--input", "flat", "--out", path_str(&out)]);
    let map = out.join("map.yaml");
    let m = path_str(&map);
    let iou = |args: &[&str]| -> serde_json::Value {
        let mut all = vec!["map-iou", "--map", m];
        all.extend_from_slice(args);
        serde_json::from_slice(&ok(&all).stdout).expect("json")
    };
    // A map with itself: 1.
    assert_eq!(iou(&["--ref", m])["iou"], 1.0);
    // Against its world, from the world's own route or the run's true one: what the SLAM's
    // report says, within two hundredths (the report sees the world from the sensor, 10 cm
    // ahead of the base whose poses the trajectories hold).
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).expect("report"))
            .expect("json");
    let reported = report["map_iou"].as_f64().expect("map IoU");
    let truth = out.join("ground_truth.tum");
    for args in [
        vec!["--world", "flat"],
        vec!["--world", "flat", "--route", path_str(&truth)],
    ] {
        let got = iou(&args)["iou"].as_f64().expect("iou");
        assert!(
            (got - reported).abs() <= 0.02,
            "{args:?}: {got} vs reported {reported}"
        );
    }
    // The same map with its origin moved 0.1 m: the search finds the shift, IoU 1.
    let yaml = std::fs::read_to_string(&map).expect("yaml");
    let origin = yaml
        .lines()
        .find(|l| l.starts_with("origin:"))
        .expect("origin");
    let xy: Vec<f64> = origin
        .trim_start_matches("origin: [")
        .trim_end_matches(']')
        .split(',')
        .map(|v| v.trim().parse().expect("number"))
        .collect();
    let moved_yaml = yaml.replace(
        origin,
        &format!("origin: [{}, {}, 0.0]", xy[0] + 0.1, xy[1]),
    );
    let moved = out.join("moved.yaml");
    std::fs::write(&moved, moved_yaml).expect("write");
    let shifted = iou(&["--ref", path_str(&moved)]);
    assert_eq!(shifted["iou"], 1.0, "{shifted}");
    let dx = shifted["reference_from_map"]["x_m"].as_f64().expect("x");
    assert!((dx - 0.1).abs() < 1e-9, "{shifted}");

    // Bad input: one line, exit 2.
    let blank = out.join("blank.yaml");
    std::fs::write(&blank, yaml.replace("map.pgm", "blank.pgm")).expect("write");
    std::fs::write(out.join("blank.pgm"), b"P5\n2 2\n255\n\xfe\xfe\xfe\xfe").expect("write");
    for (args, needles) in [
        (
            vec!["map-iou", "--map", m, "--world", "flat", "--ref", m],
            vec!["--world", "--ref"],
        ),
        (vec!["map-iou", "--map", m], vec!["--world"]),
        (
            vec!["map-iou", "--map", "none.yaml", "--world", "flat"],
            vec!["none.yaml"],
        ),
        (
            vec!["map-iou", "--map", m, "--world", "nowhere"],
            vec!["nowhere"],
        ),
        (
            vec!["map-iou", "--map", m, "--world", "flat", "--initial", "1,2"],
            vec!["--initial 1,2"],
        ),
        (
            vec!["map-iou", "--map", path_str(&blank), "--world", "flat"],
            vec!["blank.yaml", "no occupied cell"],
        ),
        (
            vec!["map-iou", "--map", m, "--ref", m, "--route", m],
            vec!["--route"],
        ),
    ] {
        one_line_error(&run(&args), &needles);
    }
}

#[test]
fn regress_runs_an_external_slam_beside_the_built_in_one_and_judges_it_alike() {
    if !python_has(&["mcap", "mcap_protobuf"]) {
        return;
    }
    let dir = tmp();
    let examples = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/external-slam");
    let out = dir.path().join("out");
    let junit = dir.path().join("junit.xml");
    let o = ok(&[
        "regress",
        path_str(&examples),
        "--out",
        path_str(&out),
        "--junit",
        path_str(&junit),
    ]);
    let table = String::from_utf8_lossy(&o.stdout).to_string();
    let row = |name: &str| {
        table
            .lines()
            .find(|l| l.starts_with(name))
            .unwrap_or_else(|| panic!("no {name} row: {table}"))
            .to_string()
    };
    assert!(row("flat-dead-reckoning").contains("external"), "{table}");
    assert!(row("flat-builtin").contains("lidar"), "{table}");
    // Dead reckoning is the wheel odometry: its APE is the raw odometry's APE that the
    // built-in run reports on the same drive.
    let report: serde_json::Value = serde_json::from_slice(
        &std::fs::read(out.join("flat-builtin/report.json")).expect("report"),
    )
    .expect("json");
    let odometry = report["ape_odometry"]["rmse_m"]
        .as_f64()
        .expect("odometry APE");
    let external: f64 = row("flat-dead-reckoning")
        .split_whitespace()
        .nth(4)
        .and_then(|v| v.parse().ok())
        .expect("APE column");
    assert!(
        (external - odometry).abs() < 1e-3,
        "{external} vs {odometry}: {table}"
    );
    let xml = std::fs::read_to_string(&junit).expect("junit");
    assert!(
        xml.contains("name=\"flat-dead-reckoning\"") && xml.contains("failures=\"0\""),
        "{xml}"
    );
}

#[test]
fn an_external_slam_that_fails_times_out_or_writes_nothing_is_a_failed_scenario() {
    let dir = tmp();
    let scenarios = dir.path().join("scenarios");
    std::fs::create_dir_all(&scenarios).expect("dir");
    let scenario = |name: &str, slam: &str| {
        std::fs::write(
            scenarios.join(format!("{name}.toml")),
            format!(
                "name = \"{name}\"\nworld = \"flat\"\nsource = \"lidar\"\nodometry = \"none\"\n\n[slam]\n{slam}\n\n[thresholds]\nape_rmse_max_m = 1.0\n"
            ),
        )
        .expect("write");
    };
    scenario("fails", "command = \"echo broken >&2; exit 3\"");
    scenario("hangs", "command = \"sleep 30\"\ntimeout_s = 1");
    scenario("silent", "command = \"true\"");
    // {bag}: the drive as a ROS 2 bag, there when the command runs (exit 4 says it was).
    scenario(
        "bagged",
        "command = \"test -f {bag}/metadata.yaml && test -f {bag}/shard-00000.mcap && exit 4\"",
    );
    let junit = dir.path().join("junit.xml");
    let started = std::time::Instant::now();
    let o = run(&[
        "regress",
        path_str(&scenarios),
        "--junit",
        path_str(&junit),
        "--out",
        path_str(&dir.path().join("out")),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        started.elapsed().as_secs() < 25,
        "the hung command was not killed"
    );
    let table = String::from_utf8_lossy(&o.stdout).to_string();
    for (name, why) in [
        ("fails", "exited with exit status: 3 (last line of"),
        ("hangs", "ran past its 1 s timeout and was killed"),
        ("silent", "wrote no usable trajectory"),
        ("bagged", "exited with exit status: 4"),
    ] {
        let line = table.lines().find(|l| l.starts_with(name)).expect(name);
        assert!(line.contains("REGRESSION") && line.contains(why), "{line}");
    }
    assert!(table.contains("broken"), "the command's last line: {table}");
    let xml = std::fs::read_to_string(&junit).expect("junit");
    assert!(xml.contains("failures=\"4\""), "{xml}");

    // An unknown placeholder is refused before anything runs, naming file and line.
    scenario("misnamed", "command = \"my-slam {rosbag} {out}\"");
    let o = run(&["regress", path_str(&scenarios)]);
    one_line_error(
        &o,
        &["misnamed.toml:7", "unknown placeholder {rosbag}", "{bag}"],
    );
}
