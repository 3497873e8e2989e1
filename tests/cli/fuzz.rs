//! `bindsim fuzz`: every reader fed mutations, counted, reproducible.

use crate::support::*;

const TARGETS: [&str; 12] = [
    "world",
    "scenario",
    "config",
    "faults",
    "carmen",
    "tum",
    "map-yaml",
    "image",
    "manifest",
    "shard",
    "checkpoint",
    "weights",
];

fn report(args: &[&str]) -> serde_json::Value {
    let out = ok(args);
    serde_json::from_slice::<serde_json::Value>(&out.stdout).expect("json")["fuzz"].clone()
}

#[test]
fn every_reader_takes_its_turn_and_the_same_seed_gives_the_same_run() {
    let args = [
        "fuzz",
        "--inputs",
        "1200",
        "--seed",
        "3",
        "--real",
        "/nonexistent",
    ];
    let a = report(&args);
    assert_eq!(a["inputs"], 1200);
    assert_eq!(a["panics"], 0, "{a}");
    assert_eq!(a["findings"].as_array().map(Vec::len), Some(0), "{a}");
    for name in TARGETS {
        let t = &a["targets"][name];
        assert_eq!(t["inputs"], 100, "{name}: {t}");
        // Its seeds are real inputs the reader accepts, and most mutations it refuses.
        assert!(
            t["seeds_ok"].as_u64().expect("seeds_ok") >= 1,
            "{name}: {t}"
        );
        let (ok, errors) = (
            t["ok"].as_u64().expect("ok"),
            t["errors"].as_u64().expect("errors"),
        );
        assert_eq!(ok + errors, 100, "{name}: {t}");
        assert!(errors > 0, "{name}: no mutation was refused: {t}");
    }
    let b = report(&args);
    for name in TARGETS {
        assert_eq!(a["targets"][name]["ok"], b["targets"][name]["ok"], "{name}");
    }
    let c = report(&[
        "fuzz",
        "--inputs",
        "1200",
        "--seed",
        "4",
        "--real",
        "/nonexistent",
    ]);
    assert!(
        TARGETS
            .iter()
            .any(|n| a["targets"][n]["ok"] != c["targets"][n]["ok"]),
        "another seed, other inputs"
    );
}

#[test]
fn a_replayed_input_runs_alone_and_bad_flags_are_one_line() {
    let dir = tmp();
    let out = ok(&[
        "fuzz",
        "--target",
        "tum",
        "--replay",
        "0",
        "--out",
        path_str(dir.path()),
    ]);
    let line = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(line.starts_with("tum input 0 ("), "{line}");
    assert!(
        line.trim_end().ends_with(": ok"),
        "input 0 is the seed itself: {line}"
    );
    let saved = std::fs::read(dir.path().join("tum-0.bin")).expect("saved input");
    assert!(
        saved.starts_with(b"# timestamp"),
        "{}",
        String::from_utf8_lossy(&saved)
    );
    // A mutated one gives a verdict too.
    let out = ok(&["fuzz", "--target", "world", "--replay", "77"]);
    let line = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        line.contains(": ok") || line.contains(": error: "),
        "{line}"
    );

    one_line_error(&run(&["fuzz"]), &["--inputs", "--seconds"]);
    one_line_error(
        &run(&["fuzz", "--inputs", "5", "--target", "png"]),
        &["png", "targets:"],
    );
    one_line_error(&run(&["fuzz", "--replay", "3"]), &["--replay", "--target"]);
    one_line_error(&run(&["fuzz", "--seconds=-1"]), &["--seconds"]);
}
