//! `bindsim faults list`, `slam --faults` and `bindsim stress`: the catalogue, faulted runs
//! with their masks, the robustness report, resuming, and bad input.

use crate::support::*;

#[test]
fn the_catalogue_lists_every_fault_with_unit_severities_and_source() {
    let o = ok(&["faults", "list", "--json"]);
    let list: Vec<serde_json::Value> = serde_json::from_slice(&o.stdout).expect("json");
    assert_eq!(list.len(), sensors::faults::CATALOGUE.len());
    assert!(list.len() >= 24);
    for f in &list {
        assert!(f["unit"].as_str().is_some_and(|u| !u.is_empty()), "{f}");
        assert_eq!(f["severities"].as_array().map(Vec::len), Some(5), "{f}");
        assert!(f["source"].as_str().is_some_and(|s| s.len() > 10), "{f}");
    }
    let table = String::from_utf8(ok(&["faults", "list"]).stdout).expect("utf8");
    for f in &list {
        assert!(table.contains(f["name"].as_str().expect("name")), "{table}");
    }
}

#[test]
fn a_faulted_slam_run_writes_its_masks_and_severity_zero_is_the_clean_run() {
    let dir = tmp();
    let clean = dir.path().join("clean");
    ok(&["slam", "--input", "flat", "--out", path_str(&clean)]);
    let corpus = clean.join("corpus");
    let zero = dir.path().join("zero");
    ok(&[
        "slam",
        "--input",
        path_str(&corpus),
        "--out",
        path_str(&zero),
        "--faults",
        "lidar.dropout=0",
    ]);
    let read = |d: &std::path::Path, f: &str| std::fs::read(d.join(f)).expect(f);
    assert_eq!(
        read(&clean, "trajectory.tum"),
        read(&zero, "trajectory.tum")
    );
    let faulted = dir.path().join("faulted");
    let o = ok(&[
        "slam",
        "--input",
        path_str(&corpus),
        "--out",
        path_str(&faulted),
        "--faults",
        "lidar.dropout=3,timing.frame_drops=2",
        "--seed",
        "4",
    ]);
    assert!(stderr(&o).contains("note: faults"), "{}", stderr(&o));
    let record: serde_json::Value =
        serde_json::from_slice(&read(&faulted, "faults.json")).expect("json");
    let recorded = record["scans_recorded"].as_u64().expect("recorded");
    let delivered = record["scans_delivered"].as_u64().expect("delivered");
    let dropped = record["masks"]
        .as_array()
        .expect("masks")
        .iter()
        .flat_map(|m| m["touched"].as_array().expect("touched").iter())
        .filter(|t| t["what"] == "dropped")
        .count() as u64;
    assert!(
        dropped > 0 && recorded - delivered == dropped,
        "{recorded} {delivered} {dropped}"
    );
    let dropout = &record["faults"][0];
    assert_eq!(dropout["fault"], "lidar.dropout");
    let removed = dropout["returns_removed"].as_u64().expect("removed") as f64;
    let report: serde_json::Value =
        serde_json::from_slice(&read(&faulted, "report.json")).expect("json");
    assert_eq!(report["scans"].as_u64(), Some(delivered));
    // Severity 3 loses 20 % of the returns of every scan (the flat's scans hold ~1,000).
    let per_scan = removed / recorded as f64;
    assert!(
        (150.0..260.0).contains(&per_scan),
        "{per_scan} returns removed per scan"
    );
}

#[test]
fn stress_writes_its_report_resumes_and_skips_what_is_done() {
    let dir = tmp();
    let out = dir.path().join("stress");
    let args = [
        "stress",
        "--world",
        "flat",
        "--faults",
        "lidar.range_noise,odometry.scale",
        "--severities",
        "2,5",
        "--seeds",
        "1",
        "--out",
        path_str(&out),
    ];
    let o = ok(&args);
    for f in ["report.json", "report.md", "report.html", "curves.png"] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).expect("report"))
            .expect("json");
    // Without odometry, its faults cannot change a run: listed, not run.
    assert_eq!(report["runs"], 3, "{report}");
    assert_eq!(report["crashed"], 0);
    assert!(
        report["not_applicable"][0]
            .as_str()
            .is_some_and(|s| s.starts_with("odometry.scale"))
    );
    let cells = report["faults"][0]["cells"].as_array().expect("cells");
    let ape = |c: &serde_json::Value| c["ape_mean_m"].as_f64().expect("ape");
    // 100 mm of extra range noise costs more than 20 mm does.
    assert!(ape(&cells[1]) > ape(&cells[0]), "{cells:?}");
    let html = std::fs::read_to_string(out.join("report.html")).expect("html");
    assert!(html.contains("<svg") && html.contains("lidar.range_noise"));
    if let Some(chromium) = chromium() {
        // It renders: Chromium parses the curves and the table, and paints them.
        let (dom, shot) = render(&chromium, &out.join("report.html"));
        assert!(dom.contains("<svg") && dom.contains("<polyline"), "{dom}");
        assert!(dom.contains("<td>lidar.range_noise</td>"), "{dom}");
        let pixels = shot.pixels();
        let inked = pixels
            .iter()
            .filter(|p| p.red() < 128 || p.green() < 128 || p.blue() < 128)
            .count();
        // A curve's colour (not grey): red, green and blue far apart.
        let coloured = pixels
            .iter()
            .filter(|p| {
                let (r, g, b) = (
                    i32::from(p.red()),
                    i32::from(p.green()),
                    i32::from(p.blue()),
                );
                (r - g).abs().max((g - b).abs()).max((r - b).abs()) > 80
            })
            .count();
        assert_eq!(shot.width(), 1200);
        assert!(inked > pixels.len() / 200, "{inked} dark pixels");
        assert!(coloured > 100, "{coloured} coloured pixels");
    }
    let stdout = String::from_utf8(o.stdout).expect("utf8");
    assert!(stdout.contains("| lidar.range_noise | mm |"), "{stdout}");
    // A rerun finds every run done and writes the same report.
    let first = std::fs::read(out.join("report.json")).expect("report");
    let o = ok(&args);
    assert!(stderr(&o).contains("(0 here)"), "{}", stderr(&o));
    assert_eq!(
        std::fs::read(out.join("report.json")).expect("report"),
        first
    );
}

#[test]
fn stress_over_scenarios_sweeps_each_and_writes_an_index() {
    let dir = tmp();
    let scenarios = dir.path().join("scenarios");
    std::fs::create_dir(&scenarios).expect("dir");
    std::fs::write(
        scenarios.join("flat.toml"),
        "name = \"flat-none\"\nworld = \"flat\"\nsource = \"lidar\"\nodometry = \"none\"\n\n[thresholds]\nape_rmse_max_m = 0.03\n",
    )
    .expect("write");
    let out = dir.path().join("stress");
    ok(&[
        "stress",
        "--scenarios",
        path_str(&scenarios),
        "--faults",
        "lidar.dropout",
        "--severities",
        "5",
        "--seeds",
        "1",
        "--out",
        path_str(&out),
    ]);
    let index = std::fs::read_to_string(out.join("index.md")).expect("index");
    assert!(
        index.contains("| flat-none | flat | lidar | none |"),
        "{index}"
    );
    assert!(out.join("flat-none").join("report.json").exists());
}

#[test]
fn bad_fault_specs_and_stress_flags_are_one_line_errors() {
    let dir = tmp();
    let d = path_str(dir.path());
    for (args, needles) in [
        (
            vec![
                "slam",
                "--input",
                "flat",
                "--out",
                d,
                "--faults",
                "lidar.dropuot=2",
            ],
            vec!["--faults lidar.dropuot=2", "unknown fault"],
        ),
        (
            vec![
                "slam",
                "--input",
                "flat",
                "--out",
                d,
                "--faults",
                "lidar.dropout=9",
            ],
            vec!["--faults lidar.dropout=9", "0–5"],
        ),
        (
            vec![
                "slam",
                "--input",
                "flat",
                "--out",
                d,
                "--faults",
                "nothere.toml",
            ],
            vec!["--faults nothere.toml"],
        ),
        (
            vec![
                "stress",
                "--world",
                "flat",
                "--out",
                d,
                "--severities",
                "0..9",
            ],
            vec!["--severities 0..9"],
        ),
        (
            vec![
                "stress",
                "--world",
                "flat",
                "--out",
                d,
                "--faults",
                "lidar.fog",
            ],
            vec!["unknown fault \"lidar.fog\""],
        ),
        (
            vec!["stress", "--world", "flat", "--out", d, "--seeds", "0"],
            vec!["--seeds"],
        ),
        (
            vec![
                "stress",
                "--world",
                "flat",
                "--out",
                d,
                "--baseline",
                "none.json",
            ],
            vec!["--baseline none.json"],
        ),
    ] {
        one_line_error(&run(&args), &needles);
    }
}

#[test]
fn a_faulted_corpus_records_a_mask_per_frame_and_severity_zero_is_the_clean_corpus() {
    use sensors::corpus::CorpusReader;
    use sensors::record::{TOPIC_FAULTS_RADAR, TOPIC_LIDAR_HEATMAP, TOPIC_RADAR_HEATMAP};
    let dir = tmp();
    let (clean, zero, faulted) = (
        dir.path().join("clean"),
        dir.path().join("zero"),
        dir.path().join("faulted"),
    );
    let samples = ["--samples", "30"];
    generate_preset("quick-paired", &clean, &samples);
    generate_preset(
        "quick-paired",
        &zero,
        &[&samples[..], &["--faults", "radar.interference=0"]].concat(),
    );
    assert_eq!(shard_hashes(&clean), shard_hashes(&zero));
    assert!(manifest_json(&clean)["config"].get("faults").is_none());
    generate_preset(
        "quick-paired",
        &faulted,
        &[
            &samples[..],
            &["--faults", "radar.dead_channel=2,sonar.noise=3"],
        ]
        .concat(),
    );
    ok(&["inspect", path_str(&faulted)]);
    let m = manifest_json(&faulted);
    assert_eq!(m["config"]["faults"], "radar.dead_channel=2,sonar.noise=3");
    let topics: Vec<&str> = m["topics"]
        .as_array()
        .expect("topics")
        .iter()
        .filter_map(|t| t["topic"].as_str())
        .collect();
    assert!(topics.contains(&"/faults/radar") && topics.contains(&"/faults/sonar"));

    let (a, b) = (
        CorpusReader::open(&clean).expect("clean"),
        CorpusReader::open(&faulted).expect("faulted"),
    );
    // The LiDAR is untouched, the radar is not; every radar frame has its mask, naming the
    // same two dead channels throughout the sequence.
    let lidar = |r: &CorpusReader| r.heatmaps(0, TOPIC_LIDAR_HEATMAP).expect("lidar");
    assert_eq!(lidar(&a), lidar(&b));
    let (ra, rb) = (
        a.heatmaps(0, TOPIC_RADAR_HEATMAP).expect("radar"),
        b.heatmaps(0, TOPIC_RADAR_HEATMAP).expect("radar"),
    );
    assert_ne!(ra, rb);
    let masks = b.fault_masks(0, TOPIC_FAULTS_RADAR).expect("masks");
    assert_eq!(masks.len(), rb.len());
    let first = &masks[0].1.touched;
    assert_eq!(first.len(), 1);
    assert_eq!(first[0].fault, "radar.dead_channel");
    let sensors::faults::Touched::Elements { elements } = &first[0].what else {
        panic!("elements: {:?}", first[0].what);
    };
    assert_eq!(elements.len(), 2);
    for ((t_mask, mask), (t_map, _)) in masks.iter().zip(&rb) {
        assert_eq!(t_mask, t_map);
        assert_eq!(&mask.touched, first);
    }
}

#[test]
fn a_corpus_refuses_faults_it_cannot_inject() {
    let dir = tmp();
    let out = dir.path().join("c");
    let generate = |preset: &str, spec: &str| {
        run(&[
            "generate",
            "--preset",
            preset,
            "--samples",
            "10",
            "--quiet",
            "--out",
            path_str(&out),
            "--faults",
            spec,
        ])
    };
    one_line_error(
        &generate("quick-paired", "lidar.dropout=2"),
        &["--faults", "lidar.dropout", "bindsim slam --faults"],
    );
    one_line_error(
        &generate("quick", "sonar.noise=2"),
        &["--faults", "sonar.noise", "does not record the sonar"],
    );
    one_line_error(
        &generate("quick-paired", "radar.bogus=2"),
        &["--faults", "radar.bogus", "unknown fault"],
    );
    assert!(!out.join("manifest.json").exists());
}
