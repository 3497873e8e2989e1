//! End-to-end tests: the `bindsim` binary driven as a user drives it, in temporary folders.

use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn bindsim() -> Command {
    Command::new(env!("CARGO_BIN_EXE_bindsim"))
}

fn run(args: &[&str]) -> Output {
    bindsim().args(args).output().expect("bindsim runs")
}

fn ok(args: &[&str]) -> Output {
    let out = run(args);
    assert!(
        out.status.success(),
        "bindsim {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// SHA-256 of every shard and record file, by name.
fn shard_hashes(dir: &Path) -> BTreeMap<String, String> {
    let mut map = BTreeMap::new();
    for entry in std::fs::read_dir(dir).expect("corpus folder") {
        let path = entry.expect("entry").path();
        let name = path
            .file_name()
            .expect("name")
            .to_string_lossy()
            .into_owned();
        if name.starts_with("shard-") {
            let bytes = std::fs::read(&path).expect("readable");
            let digest = Sha256::digest(&bytes);
            map.insert(name, digest.iter().map(|b| format!("{b:02x}")).collect());
        }
    }
    map
}

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().expect("temp dir")
}

fn path_str(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}

fn generate(dir: &Path, extra: &[&str]) -> Output {
    generate_preset("quick", dir, extra)
}

fn generate_preset(preset: &str, dir: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "generate",
        "--preset",
        preset,
        "--out",
        path_str(dir),
        "--quiet",
    ];
    args.extend_from_slice(extra);
    ok(&args)
}

fn manifest_json(dir: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(dir.join("manifest.json")).expect("manifest"))
        .expect("json")
}

#[test]
fn same_seed_gives_identical_shards_whatever_the_thread_count() {
    let (a, b) = (tmp(), tmp());
    generate(a.path(), &["--samples", "1000", "--threads", "1"]);
    generate(b.path(), &["--samples", "1000", "--threads", "2"]);
    let (ha, hb) = (shard_hashes(a.path()), shard_hashes(b.path()));
    assert_eq!(ha.len(), 4, "two shards and their records: {ha:?}");
    assert_eq!(ha, hb);
    let manifest = |d: &Path| std::fs::read(d.join("manifest.json")).expect("manifest");
    assert_eq!(manifest(a.path()), manifest(b.path()));
    // A different seed is a different corpus.
    let c = tmp();
    generate(c.path(), &["--samples", "1000", "--seed", "1"]);
    assert_ne!(shard_hashes(c.path()), ha);
}

#[test]
fn paired_corpora_are_deterministic_whatever_the_thread_count() {
    let (a, b) = (tmp(), tmp());
    generate_preset(
        "quick-paired",
        a.path(),
        &["--samples", "900", "--threads", "1"],
    );
    generate_preset(
        "quick-paired",
        b.path(),
        &["--samples", "900", "--threads", "2"],
    );
    let ha = shard_hashes(a.path());
    assert_eq!(ha.len(), 4, "{ha:?}");
    assert_eq!(ha, shard_hashes(b.path()));
    let m = manifest_json(a.path());
    assert_eq!(m["samples"], 900);
    let topics: Vec<&str> = m["topics"]
        .as_array()
        .expect("topics")
        .iter()
        .map(|t| t["topic"].as_str().expect("name"))
        .collect();
    for t in [
        "/lidar/heatmap",
        "/radar/heatmap",
        "/sonar/heatmap",
        "/pairing",
    ] {
        assert!(topics.contains(&t), "{t} missing: {topics:?}");
    }
    // Every sample pairs the three sensors within half their periods.
    for shard in m["shards"].as_array().expect("shards") {
        for q in shard["sequences"].as_array().expect("sequences") {
            let skew = &q["max_skew_ns"];
            assert_eq!(skew["sonar"], 0);
            assert!(skew["lidar"].as_i64().expect("lidar") <= 12_500_000);
            assert!(skew["radar"].as_i64().expect("radar") <= 16_666_667);
            assert_eq!(q["frames"]["radar"], q["samples"]);
        }
    }
}

#[test]
fn paired_shards_of_a_split_run_are_the_shards_of_the_unsharded_run() {
    let (whole, split) = (tmp(), tmp());
    generate_preset("quick-paired", whole.path(), &["--samples", "1000"]);
    generate_preset(
        "quick-paired",
        split.path(),
        &["--samples", "1000", "--shard", "1", "--of", "2"],
    );
    generate_preset(
        "quick-paired",
        split.path(),
        &["--samples", "1000", "--shard", "0", "--of", "2"],
    );
    assert_eq!(shard_hashes(whole.path()), shard_hashes(split.path()));
    assert_eq!(manifest_json(whole.path()), manifest_json(split.path()));
}

#[test]
fn shards_of_a_split_run_are_the_shards_of_the_unsharded_run() {
    let (whole, split) = (tmp(), tmp());
    generate(whole.path(), &["--samples", "1200"]);
    let first = generate(
        split.path(),
        &["--samples", "1200", "--shard", "0", "--of", "2"],
    );
    assert!(stderr(&first).contains("incomplete"), "{}", stderr(&first));
    // Job 0 made only even shards.
    assert!(split.path().join("shard-00000.mcap").exists());
    assert!(!split.path().join("shard-00001.mcap").exists());
    let second = generate(
        split.path(),
        &["--samples", "1200", "--shard", "1", "--of", "2"],
    );
    assert!(
        stderr(&second).contains("corpus complete"),
        "{}",
        stderr(&second)
    );
    assert_eq!(shard_hashes(whole.path()), shard_hashes(split.path()));
    let manifest = |d: &Path| std::fs::read(d.join("manifest.json")).expect("manifest");
    assert_eq!(manifest(whole.path()), manifest(split.path()));
}

#[test]
fn a_run_killed_mid_way_and_rerun_finishes_with_identical_shards() {
    killed_and_rerun("quick", "3200", 4);
}

#[test]
fn a_paired_run_killed_mid_way_and_rerun_finishes_with_identical_shards() {
    killed_and_rerun("quick-paired", "2250", 3);
}

fn killed_and_rerun(preset: &str, samples: &str, shards: usize) {
    let (reference, killed) = (tmp(), tmp());
    let args = ["--samples", samples, "--threads", "1"];
    generate_preset(preset, reference.path(), &args);

    let mut child = bindsim()
        .args([
            "generate",
            "--preset",
            preset,
            "--out",
            path_str(killed.path()),
            "--quiet",
        ])
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn");
    let deadline = Instant::now() + Duration::from_secs(120);
    // Wait for the first shard to be finished, then SIGKILL (Child::kill sends SIGKILL).
    while !killed.path().join("shard-00000.json").exists() {
        assert!(Instant::now() < deadline, "no shard finished in 120 s");
        assert!(
            child.try_wait().expect("poll").is_none(),
            "finished before it could be killed"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
    child.kill().expect("SIGKILL");
    child.wait().expect("reaped");
    let records = (0..shards)
        .filter(|s| killed.path().join(format!("shard-{s:05}.json")).exists())
        .count();
    assert!(records < shards, "the run was not killed mid-way");
    // Nothing unfinished may look finished: every shard file present has its record...
    for s in 0..shards {
        let shard = killed.path().join(format!("shard-{s:05}.mcap"));
        let record = killed.path().join(format!("shard-{s:05}.json"));
        assert!(
            !shard.exists() || record.exists(),
            "{} without a record",
            shard.display()
        );
    }

    let rerun = generate_preset(preset, killed.path(), &args);
    assert!(
        stderr(&rerun).contains("verified and kept"),
        "{}",
        stderr(&rerun)
    );
    let mut expected = shard_hashes(reference.path());
    let mut got = shard_hashes(killed.path());
    // ...and no temporary file survives the rerun.
    got.retain(|name, _| !name.ends_with(".partial"));
    expected.retain(|name, _| !name.ends_with(".partial"));
    assert_eq!(got, expected);
    assert_eq!(
        shard_hashes(killed.path()).len(),
        expected.len(),
        "stray files left"
    );
}

#[test]
fn inspect_verifies_a_good_corpus_and_names_a_corrupt_shard() {
    let dir = tmp();
    generate(dir.path(), &["--samples", "900"]);
    let good = ok(&["inspect", path_str(dir.path())]);
    let text = String::from_utf8_lossy(&good.stdout);
    assert!(text.contains("900 samples"), "{text}");
    assert!(text.contains("foxglove.LaserScan"), "{text}");
    assert!(text.contains("2 of 2 shards verify"), "{text}");

    // Flip one byte in the middle of shard 1.
    let shard = dir.path().join("shard-00001.mcap");
    let mut bytes = std::fs::read(&shard).expect("shard");
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x55;
    std::fs::write(&shard, &bytes).expect("write");
    let bad = run(&["inspect", path_str(dir.path())]);
    assert_eq!(bad.status.code(), Some(2));
    let err = stderr(&bad);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("shard-00001.mcap") && err.contains("sha256"),
        "{err}"
    );

    // A rerun regenerates the corrupt shard rather than trusting it.
    generate(dir.path(), &["--samples", "900"]);
    ok(&["inspect", path_str(dir.path())]);
}

#[test]
fn a_folder_holding_another_corpus_is_refused_and_left_alone() {
    let dir = tmp();
    generate(dir.path(), &["--samples", "300"]);
    let before = shard_hashes(dir.path());
    let out = run(&[
        "generate",
        "--preset",
        "quick",
        "--out",
        path_str(dir.path()),
        "--samples",
        "300",
        "--seed",
        "9",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("other arguments"), "{}", stderr(&out));
    assert_eq!(shard_hashes(dir.path()), before);
}

#[test]
fn the_official_python_reader_reads_every_message() {
    let python = Command::new("python3")
        .args(["-c", "import mcap, mcap_protobuf"])
        .output();
    let available = python.map(|o| o.status.success()).unwrap_or(false);
    if !available {
        assert!(
            std::env::var_os("BINDSIM_REQUIRE_PYTHON").is_none(),
            "BINDSIM_REQUIRE_PYTHON is set but python3 cannot import mcap and mcap_protobuf"
        );
        eprintln!("skipped: python3 with mcap and mcap-protobuf-support is not installed");
        return;
    }
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/python/read_corpus.py");
    let read = |dir: &Path| -> serde_json::Value {
        let out = Command::new("python3")
            .arg(&script)
            .arg(dir)
            .output()
            .expect("python3 runs");
        assert!(out.status.success(), "{}", stderr(&out));
        serde_json::from_slice(&out.stdout).expect("json")
    };
    let dir = tmp();
    generate(dir.path(), &["--samples", "1000"]);
    let report = read(dir.path());
    assert_eq!(report["samples"], 1000);
    assert_eq!(report["messages"]["/lidar/scan"], 1000);
    assert_eq!(report["messages"]["/lidar/heatmap"], 1000);
    let paired = tmp();
    generate_preset("quick-paired", paired.path(), &["--samples", "600"]);
    let report = read(paired.path());
    for topic in [
        "/lidar/heatmap",
        "/radar/heatmap",
        "/sonar/heatmap",
        "/pairing",
    ] {
        assert_eq!(report["messages"][topic], 600, "{topic}");
    }
    let eval = tmp();
    generate_preset("eval", eval.path(), &["--samples", "80"]);
    let report = read(eval.path());
    // Five worlds, 80 LiDAR scans each at 40 Hz, radar at 30 Hz and sonar at 10 Hz beside.
    assert_eq!(report["messages"]["/lidar/scan"], 400);
    let radar = report["messages"]["/radar/heatmap"]
        .as_u64()
        .expect("radar");
    let sonar = report["messages"]["/sonar/heatmap"]
        .as_u64()
        .expect("sonar");
    assert!((295..=305).contains(&radar), "{radar}");
    assert!((95..=105).contains(&sonar), "{sonar}");
}

#[test]
fn eval_holds_the_shipped_worlds_split_eval() {
    let dir = tmp();
    generate_preset("eval", dir.path(), &["--samples", "40"]);
    let m = manifest_json(dir.path());
    let worlds: Vec<&str> = m["shards"]
        .as_array()
        .expect("shards")
        .iter()
        .flat_map(|s| s["sequences"].as_array().expect("sequences"))
        .map(|q| {
            assert_eq!(q["split"], "eval");
            q["world"].as_str().expect("world")
        })
        .collect();
    assert_eq!(worlds, ["hallway", "office", "flat", "loop", "lab"]);
    // And the strip of a paired corpus draws three panels per row with the overlay.
    let png = dir.path().join("strip.png");
    let out = ok(&[
        "inspect",
        path_str(dir.path()),
        "--png",
        path_str(&png),
        "--rows",
        "3",
    ]);
    assert!(
        stderr(&out).contains("lidar | radar | sonar; red: ground-truth geometry"),
        "{}",
        stderr(&out)
    );
    assert_eq!(&std::fs::read(&png).expect("png")[..4], b"\x89PNG");
}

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
fn bad_flags_are_one_line_errors_with_exit_code_2() {
    let dir = tmp();
    let d = path_str(dir.path());
    for args in [
        vec!["generate", "--preset", "nope", "--out", d],
        vec![
            "generate", "--preset", "quick", "--out", d, "--shard", "2", "--of", "2",
        ],
        vec![
            "generate",
            "--preset",
            "quick",
            "--out",
            d,
            "--threads",
            "0",
        ],
        vec![
            "generate",
            "--preset",
            "quick",
            "--out",
            d,
            "--samples",
            "0",
        ],
        vec!["generate", "--world", "no-such-world", "--out", d],
        vec!["generate", "--world", "procedural:castle:1", "--out", d],
        vec!["inspect", d],
        vec![
            "worlds",
            "render",
            "hallway",
            "--out",
            d,
            "--px-per-m",
            "-1",
        ],
    ] {
        let out = run(&args);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
        assert!(err.starts_with("error: "), "{args:?}: {err}");
    }
    // A config file with a typo names the file and line.
    let bad_config = dir.path().join("bad.toml");
    std::fs::write(&bad_config, "[grid]\nazimuth_binz = 96\n").expect("write");
    let out = run(&[
        "generate",
        "--preset",
        "quick",
        "--out",
        d,
        "--config",
        path_str(&bad_config),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("azimuth_binz"), "{}", stderr(&out));
    assert_eq!(stderr(&out).lines().count(), 1);
    // clap's own usage errors also exit with 2.
    assert_eq!(run(&["generate", "--out", d]).status.code(), Some(2));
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
fn a_config_file_overrides_the_grid() {
    let dir = tmp();
    let config = dir.path().join("grid.toml");
    std::fs::write(
        &config,
        "[grid]\nazimuth_bins = 96\nrange_bins = 80\nrange_max_m = 4.0\n",
    )
    .expect("write");
    let corpus = dir.path().join("corpus");
    generate(&corpus, &["--samples", "40", "--config", path_str(&config)]);
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(corpus.join("manifest.json")).expect("manifest"))
            .expect("json");
    assert_eq!(manifest["grid"]["azimuth_bins"], 96);
    assert_eq!(manifest["grid"]["range_bins"], 80);
    assert_eq!(manifest["grid"]["range_max_m"], 4.0);
    ok(&["inspect", path_str(&corpus)]);
}

#[test]
fn a_single_world_runs_to_the_end_of_its_route() {
    let dir = tmp();
    let out = ok(&[
        "generate",
        "--world",
        "flat",
        "--out",
        path_str(dir.path()),
        "--quiet",
    ]);
    assert!(stderr(&out).contains("corpus complete"), "{}", stderr(&out));
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("manifest.json")).expect("manifest"))
            .expect("json");
    let samples = manifest["samples"].as_u64().expect("count");
    // The flat's route is ~12.6 m at 0.4 m/s with turns: 30–80 s of 40 Hz scans.
    assert!((1200..3200).contains(&samples), "{samples}");
    assert_eq!(manifest["shards"][0]["sequences"][0]["world"], "flat");
}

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

#[test]
fn metrics_of_a_corpus_against_itself() {
    let dir = tmp();
    generate(dir.path(), &["--samples", "200"]);
    let o = ok(&[
        "metrics",
        "--pred",
        path_str(dir.path()),
        "--ref",
        path_str(dir.path()),
    ]);
    let m: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
    assert_eq!(m["frames"], 200);
    assert_eq!(m["identical_frames"], 200);
    assert_eq!(m["peak_distance_px"], 0.0);
    let fvmd = m["fvmd"].as_f64().expect("fvmd");
    assert!(fvmd.abs() < 0.03, "{fvmd}");
}

/// Entity path → rows logged, read back with Rerun's own decoder.
#[cfg(feature = "rerun")]
fn rrd_rows(path: &Path) -> BTreeMap<String, usize> {
    let file = std::io::BufReader::new(std::fs::File::open(path).expect("open rrd"));
    let mut rows = BTreeMap::new();
    for msg in re_log_encoding::rrd::DecoderApp::decode_eager(file).expect("an rrd file") {
        if let re_log_types::LogMsg::ArrowMsg(_, arrow) = msg.expect("a message") {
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

#[test]
fn the_mit_csail_log_with_odometry_beats_its_odometry_and_half_a_metre() {
    let real = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/real");
    if !real.exists() {
        eprintln!(
            "skipped: {} is absent (a clone outside the workspace)",
            real.display()
        );
        return;
    }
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
    let odometry = report["ape_odometry"]["stats"]["rmse"]
        .as_f64()
        .expect("odometry ape");
    assert!(
        slam <= 0.5 && slam < odometry,
        "SLAM {slam} m, odometry {odometry} m"
    );
}

/// One line on stderr containing every `needle`, exit code 2.
fn one_line_error(out: &Output, needles: &[&str]) {
    let err = stderr(out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    for n in needles {
        assert!(err.contains(n), "{n:?} not in {err}");
    }
}

#[test]
fn train_and_predict_a_tiny_model_whose_output_slam_and_metrics_read() {
    let dir = tmp();
    let p = |name: &str| dir.path().join(name);
    generate_preset("quick-paired", &p("paired"), &["--samples", "120"]);
    let tiny = ["--steps", "4", "--batch", "4"];
    let train = |args: &[&str]| -> Output {
        let mut all = vec!["train"];
        all.extend_from_slice(args);
        all.extend_from_slice(&tiny);
        run(&all)
    };
    // `bindsim predict --model RUN --data DATA --out OUT [extra]`.
    let predict = |model: &Path, data: &Path, out: &Path, extra: &[&str]| -> Output {
        let mut all = vec![
            "predict",
            "--model",
            path_str(model),
            "--data",
            path_str(data),
            "--out",
            path_str(out),
        ];
        all.extend_from_slice(extra);
        run(&all)
    };
    let s1 = train(&[
        "--stage",
        "1",
        "--data",
        path_str(&p("paired")),
        "--out",
        path_str(&p("s1")),
    ]);
    assert!(s1.status.success(), "{}", stderr(&s1));
    for f in ["checkpoint.json", "model.safetensors", "metrics.csv"] {
        assert!(p("s1").join(f).is_file(), "{f} missing");
    }
    // Stage 2 radar from the stage-1 run.
    let stage2 = |data: &Path, out: &Path| -> Output {
        train(&[
            "--stage",
            "2",
            "--modality",
            "radar",
            "--data",
            path_str(data),
            "--from",
            path_str(&p("s1")),
            "--out",
            path_str(out),
        ])
    };
    let s2 = stage2(&p("paired"), &p("s2"));
    assert!(s2.status.success(), "{}", stderr(&s2));

    // Predicted LiDAR heatmaps are a corpus: inspect verifies it, metrics and slam read it.
    let o = predict(&p("s2"), &p("paired"), &p("pred"), &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
    let cos = report["cosine"]["radar"].as_f64().expect("cosine");
    assert!((-1.0..=1.0).contains(&cos), "{report}");
    ok(&["inspect", path_str(&p("pred"))]);
    let csv = std::fs::read_to_string(p("pred").join("embeddings.csv")).expect("embeddings");
    assert_eq!(
        csv.lines().count(),
        1 + 120,
        "{}",
        &csv[..200.min(csv.len())]
    );
    let m = ok(&[
        "metrics",
        "--pred",
        path_str(&p("pred")),
        "--ref",
        path_str(&p("paired")),
    ]);
    let m: serde_json::Value = serde_json::from_slice(&m.stdout).expect("json");
    assert!(m["frames"].as_u64().expect("frames") > 0, "{m}");
    assert!(m["psnr_db"].as_f64().is_some(), "{m}");
    ok(&[
        "slam",
        "--input",
        path_str(&p("pred")),
        "--source",
        "/predicted/heatmap",
        "--out",
        path_str(&p("slam")),
    ]);
    assert!(p("slam").join("report.json").is_file());

    // A rerun into its own output replaces it; the input corpus and foreign folders are refused.
    let o = predict(&p("s2"), &p("paired"), &p("pred"), &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let before = shard_hashes(&p("paired"));
    for out in [p("paired"), p("s1")] {
        let o = predict(&p("s2"), &p("paired"), &out, &[]);
        one_line_error(&o, &["choose a new"]);
    }
    assert_eq!(shard_hashes(&p("paired")), before);

    // A missing modality: stage 2 radar on a LiDAR-only corpus.
    generate(&p("lidar-only"), &["--samples", "60"]);
    let o = stage2(&p("lidar-only"), &p("s2-bad"));
    one_line_error(&o, &["lidar-only", "radar"]);

    // A corpus on another grid than the model's.
    let grid = p("grid32.toml");
    std::fs::write(&grid, "[grid]\nazimuth_bins = 32\nrange_bins = 32\n").expect("write");
    generate(
        &p("grid32"),
        &["--samples", "60", "--config", path_str(&grid)],
    );
    let o = predict(
        &p("s1"),
        &p("grid32"),
        &p("pred32"),
        &["--sources", "lidar"],
    );
    one_line_error(&o, &["grid32", "grid"]);

    // A stage-1 run cannot seed stage 3 (no radar encoder).
    let o = train(&[
        "--stage",
        "3",
        "--modality",
        "radar",
        "--data",
        path_str(&p("paired")),
        "--from",
        path_str(&p("s1")),
        "--out",
        path_str(&p("s3-bad")),
    ]);
    one_line_error(&o, &["has no radar"]);

    // Corrupt weights and a checkpoint from another grid.
    let bad = p("bad");
    std::fs::create_dir(&bad).expect("dir");
    for f in ["checkpoint.json", "model.safetensors"] {
        std::fs::copy(p("s1").join(f), bad.join(f)).expect("copy");
    }
    let weights = std::fs::read(bad.join("model.safetensors")).expect("read");
    std::fs::write(bad.join("model.safetensors"), &weights[..weights.len() / 2]).expect("write");
    let predict_bad = || predict(&bad, &p("paired"), &p("pred-bad"), &["--sources", "lidar"]);
    one_line_error(&predict_bad(), &["model.safetensors"]);
    std::fs::write(bad.join("model.safetensors"), &weights).expect("write");
    let mut info: serde_json::Value =
        serde_json::from_slice(&std::fs::read(bad.join("checkpoint.json")).expect("read"))
            .expect("json");
    info["grid"]["azimuth_bins"] = 32.into();
    std::fs::write(bad.join("checkpoint.json"), info.to_string()).expect("write");
    one_line_error(&predict_bad(), &["checkpoint.json"]);
}
