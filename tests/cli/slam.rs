//! `bindsim slam` and `bindsim regress`: outputs, accuracy targets, bad input, recordings.

use crate::support::*;
#[cfg(feature = "rerun")]
use std::collections::BTreeMap;
use std::path::Path;

#[test]
fn slam_on_a_shipped_world_writes_its_files_and_meets_the_lidar_target() {
    let dir = tmp();
    let out = dir.path().join("slam");
    let o = ok(&["slam", "--input", "flat", "--out", path_str(&out)]);
    assert!(stderr(&o).contains("APE RMSE"), "{}", stderr(&o));
    for f in [
        "trajectory.tum",
        "ground_truth.tum",
        "map.pgm",
        "map.yaml",
        "map.png",
        "report.json",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).expect("report"))
            .expect("json");
    for key in ["rmse_m", "mean_m", "median_m", "std_m", "max_m"] {
        assert!(report["ape"][key].is_f64(), "ape.{key} missing: {report}");
    }
    assert!(
        report["rpe"].is_object() && report["map_iou"].is_f64() && report["scans_per_s"].is_f64()
    );
    let rmse = report["ape"]["rmse_m"].as_f64().expect("rmse");
    assert!(rmse <= 0.03, "APE RMSE {rmse}");
    // Every setting the SLAM ran with is beside the result, and reads back as the defaults.
    let options: slam_harness::slam::SlamOptions =
        serde_json::from_value(report["options"].clone()).expect("options");
    assert_eq!(options, slam_harness::slam::SlamOptions::default());
    // The TUM files are what evo reads: 8 fields per line.
    let tum = std::fs::read_to_string(out.join("trajectory.tum")).expect("tum");
    assert!(
        tum.lines()
            .skip(1)
            .all(|l| l.split_whitespace().count() == 8)
    );
}

fn scenario(dir: &Path, name: &str, max: f64) {
    std::fs::write(
        dir.join(format!("{name}.toml")),
        format!("name = \"{name}\"\nworld = \"flat\"\nsource = \"lidar\"\nodometry = \"weighted\"\n\n[thresholds]\nape_rmse_max_m = {max}\n"),
    )
    .expect("write");
}

#[test]
fn regress_reports_a_table_and_junit_and_fails_on_a_regression() {
    let dir = tmp();
    let scenarios = dir.path().join("scenarios");
    std::fs::create_dir(&scenarios).expect("dir");
    scenario(&scenarios, "a-passes", 0.03);
    scenario(&scenarios, "b-too-strict", 0.0001);
    let junit = dir.path().join("junit.xml");
    let out = run(&["regress", path_str(&scenarios), "--junit", path_str(&junit)]);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(
        table.contains("a-passes") && table.contains("REGRESSION: APE RMSE"),
        "{table}"
    );
    assert!(table.contains("2 scenarios, 1 regressions"), "{table}");
    let xml = std::fs::read_to_string(&junit).expect("junit");
    assert!(
        xml.contains("tests=\"2\" failures=\"1\"") && xml.contains("<failure message=\"APE RMSE"),
        "{xml}"
    );
    // Only the passing one: exit 0.
    std::fs::remove_file(scenarios.join("b-too-strict.toml")).expect("rm");
    ok(&["regress", path_str(&scenarios)]);
}

#[test]
fn malformed_logs_trajectories_and_scenarios_are_one_line_errors() {
    let dir = tmp();
    let log = dir.path().join("bad.clf");
    std::fs::write(
        &log,
        "# a log\nFLASER 3 1.0 2.0 3.0 0 0 0 0 0 0 1 host 1\nFLASER 3 1.0 x 2.0 0 0 0 0 0 0 2 host 2\n",
    )
    .expect("write");
    let out_dir = dir.path().join("out");
    let o = run(&[
        "slam",
        "--input",
        path_str(&log),
        "--out",
        path_str(&out_dir),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("bad.clf:3: FLASER range 2 \"x\""), "{err}");

    let good_log = dir.path().join("good.clf");
    let ranges = vec!["2.0"; 181].join(" ");
    std::fs::write(
        &good_log,
        format!("FLASER 181 {ranges} 0 0 0 0 0 0 1 h 1\nFLASER 181 {ranges} 0 0 0 0 0 0 2 h 2\n"),
    )
    .expect("write");
    let tum = dir.path().join("bad.tum");
    std::fs::write(
        &tum,
        "# t x y z qx qy qz qw\n1 0 0 0 0 0 0 1\n2 0 0 0 0 0 0\n",
    )
    .expect("write");
    let o = run(&[
        "slam",
        "--input",
        path_str(&good_log),
        "--reference",
        path_str(&tum),
        "--out",
        path_str(&out_dir),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("bad.tum:3: expected 8 fields"),
        "{}",
        stderr(&o)
    );

    let scenarios = dir.path().join("scenarios");
    std::fs::create_dir(&scenarios).expect("dir");
    std::fs::write(scenarios.join("x.toml"), "name = \"x\"\nworld = \"flat\"\nsource = \"lidar\"\nodometry = \"sometimes\"\n\n[thresholds]\nape_rmse_max_m = 0.03\n").expect("write");
    let o = run(&["regress", path_str(&scenarios)]);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("x.toml:4: unknown odometry mode"), "{err}");
}

/// Entity path → rows logged, read back with Rerun's own decoder.
#[cfg(feature = "rerun")]
fn rrd_rows(path: &Path) -> BTreeMap<String, usize> {
    let file = std::io::BufReader::new(std::fs::File::open(path).expect("open rrd"));
    let mut rows = BTreeMap::new();
    for msg in re_log_encoding::rrd::DecoderApp::decode_eager(file).expect("an rrd file") {
        if let rerun::external::re_log_types::LogMsg::ArrowMsg(_, arrow) = msg.expect("a message") {
            let schema = arrow.batch.schema();
            if let Some(entity) = schema.metadata().get("rerun:entity_path") {
                *rows.entry(entity.clone()).or_default() += arrow.batch.num_rows();
            }
        }
    }
    rows
}

#[cfg(feature = "rerun")]
#[test]
fn slam_writes_a_rerun_recording_of_the_run() {
    let dir = tmp();
    let out = dir.path().join("slam");
    let rrd = dir.path().join("run.rrd");
    ok(&[
        "slam",
        "--input",
        "flat",
        "--out",
        path_str(&out),
        "--rerun",
        path_str(&rrd),
    ]);
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).expect("report"))
            .expect("json");
    let scans = report["scans"].as_u64().expect("scans") as usize;
    let rows = rrd_rows(&rrd);
    // Static entities once each; every scan's points, both poses and the error over time.
    for entity in [
        "/world/map",
        "/world/reference_map",
        "/world/estimate/path",
        "/world/truth/path",
    ] {
        assert_eq!(rows.get(entity), Some(&1), "{entity}: {rows:?}");
    }
    for entity in [
        "/world/scan",
        "/world/estimate/pose",
        "/world/truth/pose",
        "/ape/error_m",
    ] {
        assert_eq!(rows.get(entity), Some(&scans), "{entity}: {rows:?}");
    }
    // A recording name without .rrd is refused before any work.
    let bad = run(&[
        "slam",
        "--input",
        "flat",
        "--out",
        path_str(&out),
        "--rerun",
        path_str(&dir.path().join("run.txt")),
    ]);
    assert_eq!(bad.status.code(), Some(2));
    assert_eq!(stderr(&bad).lines().count(), 1, "{}", stderr(&bad));
    assert!(stderr(&bad).contains("run.txt"), "{}", stderr(&bad));
}

/// Without the `rerun` feature the flag is refused before any work, naming the feature.
#[cfg(not(feature = "rerun"))]
#[test]
fn slam_rerun_without_the_feature_names_the_feature() {
    let dir = tmp();
    let out = dir.path().join("slam");
    let o = run(&[
        "slam",
        "--input",
        "flat",
        "--out",
        path_str(&out),
        "--rerun",
        path_str(&dir.path().join("x.rrd")),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(stderr(&o).lines().count(), 1, "{}", stderr(&o));
    assert!(stderr(&o).contains("--features rerun"), "{}", stderr(&o));
    assert!(!out.exists(), "the SLAM ran before the flag was refused");
}

#[test]
fn the_mit_csail_log_with_odometry_comes_within_15_cm_of_the_gmapping_reference() {
    let Some(real) = shared_data() else {
        return;
    };
    let dir = tmp();
    let out = dir.path().join("csail");
    ok(&[
        "slam",
        "--input",
        path_str(&real.join("mit-csail.clf")),
        "--reference",
        path_str(&real.join("mit-csail-gmapping-reference.tum")),
        "--odometry",
        "weighted",
        "--out",
        path_str(&out),
    ]);
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).expect("report"))
            .expect("json");
    let slam = report["ape"]["rmse_m"].as_f64().expect("ape");
    let odometry = report["ape_odometry"]["rmse_m"]
        .as_f64()
        .expect("odometry ape");
    // Issue 31's target for this log. Its 1° scans are coarse: holding their weakly
    // constrained directions at the odometry (the heatmap's solution remapping) gave 0.21 m.
    assert!(
        slam <= 0.15 && slam < odometry,
        "SLAM {slam} m, odometry {odometry} m"
    );
}

#[test]
fn evo_scores_a_carmen_run_against_the_logs_own_poses_as_bindsim_does() {
    let Some(real) = shared_data() else {
        return;
    };
    if !python_has(&["evo"]) {
        return;
    }
    // Intel's log has four stamps that step backwards: only they are re-timed, so the
    // trajectory's stamps are the log's and evo associates all but those four.
    let dir = tmp();
    let out = dir.path().join("intel");
    let log = real.join("intel-corrected.log.gz");
    let o = ok(&[
        "slam",
        "--input",
        path_str(&log),
        "--reference",
        "log",
        "--odometry",
        "weighted",
        "--faults",
        "odometry.noise=3",
        "--out",
        path_str(&out),
    ]);
    assert!(
        stderr(&o).contains("4 of 910 scan stamps"),
        "{}",
        stderr(&o)
    );
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).expect("report"))
            .expect("json");
    let ours = report["ape"]["rmse_m"].as_f64().expect("ape");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/evo_ape_carmen.py");
    let e = python(&[&script, &log, &out.join("trajectory.tum")]);
    let evo: serde_json::Value = serde_json::from_slice(&e.stdout).expect("json");
    let theirs = evo["rmse_m"].as_f64().expect("rmse");
    assert_eq!(evo["pairs"], 906, "{evo}");
    // bindsim's reference carries the four repaired stamps too, so it pairs all 910 scans
    // where evo, on the log's raw stamps, pairs 906: within a per cent, not equal. (On the
    // same files, `bindsim ape` equals evo: tests/cli/evaluate.rs.)
    assert_eq!(report["ape"]["pairs"], 910, "{}", report["ape"]);
    assert!(
        (theirs - ours).abs() <= 0.01 * ours,
        "evo {theirs} m, bindsim {ours} m"
    );
}

#[test]
fn bench_slam_drives_a_log_twice_and_times_each_half() {
    let o = run(&["bench", "slam", "--passes", "0"]);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(stderr(&o).lines().count(), 1, "{}", stderr(&o));
    assert!(stderr(&o).contains("--passes"), "{}", stderr(&o));
    let Some(real) = shared_data() else {
        return;
    };
    let log = real.join("aces-corrected.log.gz");
    let one: serde_json::Value = serde_json::from_slice(
        &ok(&["bench", "slam", "--input", path_str(&log), "--passes", "1"]).stdout,
    )
    .expect("json");
    let o = ok(&[
        "bench",
        "slam",
        "--input",
        path_str(&log),
        "--odometry",
        "weighted",
        "--faults",
        "odometry.noise=3",
        "--passes",
        "2",
    ]);
    let two: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
    assert_eq!(two["passes"], 2);
    // The turn at the far end repeats its scan, which the SLAM drops as a repeated reading.
    let (n1, n2) = (
        one["scans"].as_u64().expect("n"),
        two["scans"].as_u64().expect("n"),
    );
    assert_eq!(n2, 2 * n1 - 1, "{n1} scans once, {n2} twice");
    let full = &two["slam"]["with_loop_closure"];
    let halves = full["halves_scans_per_s"].as_array().expect("halves");
    assert_eq!(halves.len(), 2);
    assert!(
        halves.iter().all(|h| h.as_f64().expect("rate") > 0.0),
        "{full}"
    );
    // Driven back over its own map, the SLAM closes loops all the way.
    assert!(
        full["loop_closures"].as_u64().expect("closures") > 100,
        "{full}"
    );
    assert!(two["peak_rss_mib"].as_f64().expect("rss") > 0.0);
}

/// A CARMEN log of a 2 m corridor, 300 scans of 181 beams 0.1 s apart, the robot moving
/// 5 cm a scan; `edit(k, stamp, ranges)` damages scan k.
fn corridor_log(edit: impl Fn(usize, &mut f64, &mut Vec<String>)) -> String {
    let mut text = String::new();
    for k in 0..300usize {
        let x = 0.05 * k as f64;
        let mut stamp = 1000.0 + 0.1 * k as f64;
        let mut ranges: Vec<String> = (0..181)
            .map(|b| {
                let s = (-90.0 + b as f64).to_radians().sin().abs();
                // A bump in the wall every metre, so consecutive scans differ.
                let wall = 1.0 + 0.2 * f64::from(u8::from((x + 0.3 * s).fract() < 0.2));
                format!("{:.3}", if s > 1e-3 { (wall / s).min(40.0) } else { 40.0 })
            })
            .collect();
        edit(k, &mut stamp, &mut ranges);
        text += &format!("ODOM {x:.3} 0 0 0 0 0 {stamp:.3} h {stamp:.3}\n");
        text += &format!(
            "FLASER {} {} {x:.3} 0 0 {x:.3} 0 0 {stamp:.3} h {stamp:.3}\n",
            ranges.len(),
            ranges.join(" ")
        );
    }
    text
}

#[test]
fn hostile_scans_are_skipped_with_a_note_or_refused_in_one_line() {
    let dir = tmp();
    // Negative ranges, and stamps repeated, going back and jumping a day ahead: the run
    // completes and its report says what was repaired.
    let log = dir.path().join("hostile.clf");
    std::fs::write(
        &log,
        corridor_log(|k, stamp, ranges| {
            if k % 7 == 0 {
                ranges[10] = "-3.0".into();
            }
            match k {
                100 => *stamp -= 0.1,
                150 => *stamp -= 3.0,
                200 => *stamp += 86_400.0,
                _ => {}
            }
        }),
    )
    .expect("write");
    let out = dir.path().join("out");
    let o = run(&[
        "slam",
        "--input",
        path_str(&log),
        "--odometry",
        "weighted",
        "--out",
        path_str(&out),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).expect("report"))
            .expect("json");
    assert_eq!(report["scans"], 300);
    let notes = report["notes"].to_string();
    assert!(notes.contains("re-timed"), "{notes}");
    // NaN and infinite ranges, and a scan with no beams: refused, naming the line.
    for (what, line, needle) in [
        ("nan", 4, "not a finite number"),
        ("inf", 4, "not a finite number"),
        ("none", 4, "no beams"),
    ] {
        let bad = dir.path().join(format!("{what}.clf"));
        std::fs::write(
            &bad,
            corridor_log(|k, _, ranges| {
                if k == 1 {
                    match what {
                        "none" => ranges.clear(),
                        v => ranges[5] = v.into(),
                    }
                }
            }),
        )
        .expect("write");
        let bad_out = dir.path().join(format!("out-{what}"));
        let o = run(&[
            "slam",
            "--input",
            path_str(&bad),
            "--out",
            path_str(&bad_out),
        ]);
        one_line_error(&o, &[&format!("{what}.clf:{line}:"), needle]);
        assert!(
            !bad_out.join("report.json").exists(),
            "{what}: wrote a report"
        );
    }
}
