//! Inputs valid in form but absurd in size, each refused in one line naming the limit, before
//! anything is allocated for it: a file past the read limit (and the variable that raises
//! it), a day-plus drive, a grid of a million bins a side, a scan line of 10⁸ beams, a shard
//! chunk claiming a terabyte decompressed.

use crate::support::*;
use std::path::Path;

#[test]
fn a_file_past_the_read_limit_is_refused_before_it_is_read_and_the_limit_can_be_raised() {
    let dir = tmp();
    // A world file of 5 GiB (sparse: no data is written), as ten billion wall points would be.
    let big = dir.path().join("big.toml");
    std::fs::File::create(&big)
        .and_then(|f| f.set_len(5 << 30))
        .expect("sparse file");
    let o = run(&["worlds", "show", path_str(&big)]);
    one_line_error(
        &o,
        &["big.toml", "4294967296-byte limit", "BINDSIM_MAX_FILE_MIB"],
    );
    // A 2 MiB log under a 1 MiB limit is refused; raised to 4 MiB, it is read.
    let log = dir.path().join("log.clf");
    let line = format!("FLASER 3 1 1 1 0 0 0 0 0 0 {} h 0\n", 1000.0);
    std::fs::write(&log, line.repeat((2 << 20) / line.len() + 1)).expect("write");
    let with_limit = |mib: &str| {
        bindsim()
            .args(["slam", "--input", path_str(&log), "--out"])
            .arg(dir.path().join(format!("out-{mib}")))
            .env("BINDSIM_MAX_FILE_MIB", mib)
            .output()
            .expect("run")
    };
    one_line_error(&with_limit("1"), &["log.clf", "1048576-byte limit"]);
    let raised = with_limit("4");
    assert!(
        !stderr(&raised).contains("limit"),
        "raised: {}",
        stderr(&raised)
    );
}

#[test]
fn a_drive_of_a_billion_seconds_is_refused_naming_the_day_limit() {
    let dir = tmp();
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds/flat.toml");
    let text = std::fs::read_to_string(shipped).expect("flat");
    let at = text.find("[robot.trajectory]").expect("trajectory");
    let world = dir.path().join("forever.toml");
    std::fs::write(
        &world,
        format!(
            "{}[robot.trajectory]\nkind = \"explore\"\nduration_s = 1e9\nspeed_mps = 0.4\n",
            &text[..at]
        ),
    )
    .expect("write");
    let o = run(&["worlds", "show", path_str(&world)]);
    one_line_error(&o, &["forever.toml", "duration_s", "86400"]);
}

#[test]
fn a_grid_of_a_million_bins_a_side_is_refused_naming_the_range() {
    let dir = tmp();
    let config = dir.path().join("huge.toml");
    std::fs::write(&config, "[grid]\nazimuth_bins = 1000000\n").expect("write");
    let out = dir.path().join("corpus");
    let o = run(&[
        "generate",
        "--preset",
        "quick",
        "--config",
        path_str(&config),
        "--out",
        path_str(&out),
    ]);
    one_line_error(&o, &["azimuth_bins", "8..=1024", "1000000"]);
    assert!(!out.exists(), "a refused config wrote {}", out.display());
}

#[test]
fn a_scan_line_of_a_hundred_million_beams_is_refused_before_its_ranges_are_read() {
    let dir = tmp();
    let log = dir.path().join("wide.clf");
    std::fs::write(&log, "FLASER 100000000 1 1 1 0 0 0 0 0 0 1000 h 1000\n").expect("write");
    let o = run(&[
        "slam",
        "--input",
        path_str(&log),
        "--out",
        path_str(&dir.path().join("out")),
    ]);
    one_line_error(&o, &["wide.clf:1", "100000000", "more than 100000"]);
}

#[test]
fn a_shard_chunk_claiming_a_terabyte_decompressed_is_refused_naming_the_chunk_limit() {
    let dir = tmp();
    let corpus = dir.path().join("corpus");
    generate(&corpus, &["--samples", "5"]);
    // Rewrite the first chunk's uncompressed size (after its opcode, length and two u64
    // times; https://mcap.dev/spec#chunk-op0x06) and record the shard in the manifest as it
    // now is, unsealed: a corpus made this way on purpose, not damaged in transit.
    let shard = corpus.join("shard-00000.mcap");
    let mut bytes = std::fs::read(&shard).expect("shard");
    let mut at = 8;
    while bytes[at] != 0x06 {
        at += 9 + u64::from_le_bytes(bytes[at + 1..at + 9].try_into().expect("len")) as usize;
    }
    bytes[at + 25..at + 33].copy_from_slice(&(1u64 << 40).to_le_bytes());
    std::fs::write(&shard, &bytes).expect("write");
    let mut manifest = manifest_json(&corpus);
    manifest
        .as_object_mut()
        .expect("object")
        .remove("sealed_sha256");
    use sha2::Digest;
    let sha: String = sha2::Sha256::digest(&bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    manifest["shards"][0]["sha256"] = sha.into();
    std::fs::write(
        corpus.join("manifest.json"),
        serde_json::to_string_pretty(&manifest).expect("json"),
    )
    .expect("write");
    let o = run(&[
        "slam",
        "--input",
        path_str(&corpus),
        "--out",
        path_str(&dir.path().join("out")),
    ]);
    one_line_error(
        &o,
        &[
            "shard-00000.mcap",
            "1099511627776",
            "256 MiB limit of a chunk",
        ],
    );
}
