//! Reading corpora back: `bindsim inspect` and the official Python MCAP reader.

use crate::support::*;
use std::path::{Path, PathBuf};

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
fn the_official_python_reader_reads_every_message() {
    if !python_has(&["mcap", "mcap_protobuf"]) {
        return;
    }
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/python/read_corpus.py");
    let read = |dir: &Path| -> serde_json::Value {
        let out = python(&[&script, &dir]);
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
