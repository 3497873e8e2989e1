//! Corpus generation: determinism, sharding, resuming, presets and single worlds.

use crate::support::*;
use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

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
