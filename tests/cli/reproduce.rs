//! `bindsim reproduce`: the smoke scale end to end, its resumption, and its bad input.

use crate::support::*;

#[test]
fn a_smoke_reproduction_in_two_shards_writes_every_artefact_and_a_rerun_gives_the_same_table() {
    let dir = tmp();
    let out = dir.path().join("run");
    let args = |extra: &[&'static str]| -> Vec<String> {
        let mut a: Vec<String> = ["reproduce", "--scale", "smoke", "--tables", "main", "--out"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        a.push(path_str(&out).to_string());
        a.extend(extra.iter().map(|s| s.to_string()));
        a
    };
    let run_with = |extra: &[&'static str]| {
        let a = args(extra);
        ok(&a.iter().map(String::as_str).collect::<Vec<_>>())
    };
    // Two shards sharing the folder, in waves, as two machines of an array job would run;
    // each wave does the steps whose inputs are done.
    let first_wave = stderr(&run_with(&["--shard", "0", "--of", "2"]));
    assert!(
        first_wave.contains("left to other shards") && !out.join("table2.md").exists(),
        "{first_wave}"
    );
    let mut waves = 0;
    while !out.join("table2.md").exists() {
        waves += 1;
        assert!(waves <= 12, "no progress after {waves} waves");
        run_with(&["--shard", "1", "--of", "2"]);
        run_with(&["--shard", "0", "--of", "2"]);
    }
    for name in [
        "table2.md",
        "table2.csv",
        "table2.json",
        "correlations.json",
        "figure.png",
        "reproduce.json",
    ] {
        assert!(out.join(name).is_file(), "no {name}");
    }
    let png = std::fs::read(out.join("figure.png")).expect("figure");
    assert!(png.starts_with(b"\x89PNG"), "figure.png is not a PNG");
    let table: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("table2.json")).expect("table"))
            .expect("json");
    let lines = table["lines"].as_array().expect("lines");
    let names: Vec<&str> = lines.iter().filter_map(|l| l["name"].as_str()).collect();
    assert_eq!(
        names,
        [
            "LiDAR",
            "L2L",
            "R2L",
            "S2L",
            "Fusion",
            "R2L-BASELINE",
            "S2L-BASELINE",
            "R2L-T",
            "S2L-T",
            "Temporal Fusion"
        ]
    );
    // Every row has both SLAM configurations; every predicted row its heatmap metrics; the
    // real LiDAR maps the hallway to within centimetres.
    for l in lines {
        for mode in ["no_odom", "odom"] {
            assert!(
                l[mode]["ape_mean_m"].as_f64().is_some(),
                "{}: {mode}",
                l["name"]
            );
        }
        if l["name"] != "LiDAR" {
            assert!(l["psnr_db"].as_f64().is_some(), "{}: PSNR", l["name"]);
        }
        assert!(l["paper"]["name"] == l["name"], "{}: paper row", l["name"]);
    }
    let lidar = lines[0]["no_odom"]["ape_mean_m"].as_f64().expect("ape");
    assert!(lidar < 0.05, "real LiDAR APE {lidar} m");
    assert_eq!(
        lines[1]["cosine"].as_f64(),
        Some(1.0),
        "L2L is its own reference"
    );
    // The ablations (14 trainings more) are left to the plan's test and `--tables all` runs:
    // here they would triple the test's time.
    assert_eq!(table["ablations"].as_array().map(Vec::len), Some(0));
    assert!(!out.join("ablations.md").exists());

    // A rerun finds every step done and writes the same table.
    let table_text = || std::fs::read_to_string(out.join("table2.json")).expect("table");
    let first = table_text();
    let again = run_with(&[]);
    assert!(!stderr(&again).contains("] step "), "{}", stderr(&again));
    assert!(
        table_text() == first,
        "another table:\n{}\nvs\n{first}",
        table_text()
    );

    // A step whose marker is gone is redone, the rest kept.
    std::fs::remove_file(out.join("steps/evaluate-r2l-t.json")).expect("marker");
    let redo = run_with(&[]);
    let log = stderr(&redo);
    assert!(
        log.contains("evaluate-r2l-t") && !log.contains("train-s1"),
        "{log}"
    );
    assert!(
        table_text() == first,
        "another table:\n{}\nvs\n{first}",
        table_text()
    );

    // Another scale's folder is refused.
    let other = run(&["reproduce", "--scale", "quick", "--out", path_str(&out)]);
    one_line_error(&other, &["--out", "another reproduction", "smoke"]);
}

#[test]
fn bad_reproduce_flags_are_one_line_errors() {
    let dir = tmp();
    let out = dir.path().join("run");
    let scale = run(&["reproduce", "--scale", "medium", "--out", path_str(&out)]);
    one_line_error(&scale, &["--scale", "medium", "standard"]);
    let tables = run(&["reproduce", "--tables", "some", "--out", path_str(&out)]);
    one_line_error(&tables, &["--tables", "some", "ablations"]);
    let shard = run(&[
        "reproduce",
        "--shard",
        "2",
        "--of",
        "2",
        "--out",
        path_str(&out),
    ]);
    one_line_error(&shard, &["--shard", "2 of 2"]);
    let device = run(&["reproduce", "--device", "tpu", "--out", path_str(&out)]);
    one_line_error(&device, &["--device", "tpu"]);
    std::fs::create_dir_all(&out).expect("dir");
    std::fs::write(out.join("notes.txt"), "mine").expect("file");
    let foreign = run(&["reproduce", "--scale", "smoke", "--out", path_str(&out)]);
    one_line_error(&foreign, &["--out", "did not write"]);
    assert_eq!(
        std::fs::read_to_string(out.join("notes.txt")).expect("kept"),
        "mine"
    );
}
