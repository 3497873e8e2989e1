//! Damaged corpora: a bit flip in every kind of MCAP record of a shard, in the manifest, and a
//! truncated shard are refused by every reader (`inspect`, `slam`, `train`, `predict`,
//! `metrics`) with one line naming the file, before any output that looks complete.

use crate::support::*;
use std::path::{Path, PathBuf};

/// `(offset, opcode)` of every record of an MCAP file, after the 8-byte magic: each record
/// is an opcode byte, a little-endian u64 length and that many bytes
/// (<https://mcap.dev/spec#records>).
fn mcap_records(bytes: &[u8]) -> Vec<(usize, u8)> {
    let mut out = Vec::new();
    let mut at = 8;
    while at + 9 <= bytes.len() - 8 {
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().expect("length")) as usize;
        out.push((at, bytes[at]));
        at += 9 + len;
    }
    out
}

/// Every reader of the corpus `data`, as `(what, arguments)`; outputs go under `scratch`.
fn readers(data: &Path, model: &Path, scratch: &Path) -> Vec<(&'static str, Vec<String>)> {
    let s = |p: &Path| p.display().to_string();
    let out = |name: &str| s(&scratch.join(name));
    vec![
        ("inspect", vec!["inspect".into(), s(data)]),
        (
            "slam",
            vec![
                "slam".into(),
                "--input".into(),
                s(data),
                "--out".into(),
                out("slam"),
            ],
        ),
        (
            "train",
            vec![
                "train".into(),
                "--stage".into(),
                "1".into(),
                "--data".into(),
                s(data),
                "--steps".into(),
                "1".into(),
                "--batch".into(),
                "2".into(),
                "--out".into(),
                out("train"),
            ],
        ),
        (
            "predict",
            vec![
                "predict".into(),
                "--model".into(),
                s(model),
                "--data".into(),
                s(data),
                "--sources".into(),
                "lidar".into(),
                "--out".into(),
                out("predict"),
            ],
        ),
        (
            "metrics",
            vec![
                "metrics".into(),
                "--pred".into(),
                s(data),
                "--pred-topic".into(),
                "/lidar/heatmap".into(),
                "--ref".into(),
                s(data),
            ],
        ),
    ]
}

/// Runs every reader on `data` and checks each refuses it in one line naming `file`, leaves
/// nothing that looks complete, and leaves `data` as it was.
fn every_reader_refuses(data: &Path, model: &Path, scratch: &Path, file: &str, case: &str) {
    let before = shard_hashes(data);
    for (what, args) in readers(data, model, scratch) {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = run(&args);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{what} on {case}: {err}");
        assert_eq!(err.lines().count(), 1, "{what} on {case}: {err}");
        assert!(err.contains(file), "{what} on {case}: {err}");
    }
    for done in [
        "slam/report.json",
        "predict/manifest.json",
        "predict/predict.json",
    ] {
        assert!(!scratch.join(done).exists(), "{done} after {case}");
    }
    if let Ok(text) = std::fs::read_to_string(scratch.join("train/checkpoint.json")) {
        panic!("train wrote a checkpoint from {case}: {text}");
    }
    assert_eq!(shard_hashes(data), before, "{case} changed the corpus");
}

#[test]
fn a_bit_flip_in_any_record_of_a_shard_or_in_the_manifest_is_refused_by_every_reader() {
    let dir = tmp();
    let p = |name: &str| dir.path().join(name);
    let data = p("paired");
    generate_preset("quick-paired", &data, &["--samples", "12"]);
    let model = p("s1");
    ok(&[
        "train",
        "--stage",
        "1",
        "--data",
        path_str(&data),
        "--steps",
        "1",
        "--batch",
        "2",
        "--out",
        path_str(&model),
    ]);
    let scratch = |case: &str| -> PathBuf {
        let d = p("out").join(case);
        std::fs::create_dir_all(&d).expect("scratch");
        d
    };

    let shard = data.join("shard-00000.mcap");
    let intact = std::fs::read(&shard).expect("shard");
    let records = mcap_records(&intact);
    // One record of each kind (header, schema, channel, chunk, message index, chunk index,
    // statistics, summary offset, data end, footer), flipped in the middle of its body, and the
    // magic at both ends.
    let mut kinds = std::collections::BTreeMap::new();
    for (at, op) in &records {
        kinds.entry(*op).or_insert(*at);
    }
    assert!(kinds.len() >= 8, "record kinds {kinds:?}");
    let mut flips: Vec<(String, usize)> = kinds
        .iter()
        .map(|(op, at)| {
            let len = u64::from_le_bytes(intact[at + 1..at + 9].try_into().expect("len")) as usize;
            (format!("record 0x{op:02x}"), at + 9 + len / 2)
        })
        .collect();
    flips.push(("leading magic".into(), 3));
    flips.push(("trailing magic".into(), intact.len() - 2));
    for (case, at) in &flips {
        let mut damaged = intact.clone();
        damaged[*at] ^= 0x10;
        std::fs::write(&shard, &damaged).expect("damage");
        every_reader_refuses(&data, &model, &scratch(case), "shard-00000.mcap", case);
    }
    std::fs::write(&shard, &intact[..intact.len() * 2 / 3]).expect("truncate");
    every_reader_refuses(
        &data,
        &model,
        &scratch("truncated"),
        "shard-00000.mcap",
        "truncated",
    );
    std::fs::write(&shard, &intact).expect("restore");

    // The manifest: a digit of a shard's sample count, a letter of the grid, the seal.
    let manifest = data.join("manifest.json");
    let text = std::fs::read_to_string(&manifest).expect("manifest");
    for needle in ["\"samples\": ", "\"range_bins\": ", "\"sealed_sha256\": \""] {
        let at = text.find(needle).expect(needle) + needle.len();
        let mut damaged = text.clone().into_bytes();
        damaged[at] ^= 0x01;
        std::fs::write(&manifest, &damaged).expect("damage");
        every_reader_refuses(&data, &model, &scratch(needle), "manifest.json", needle);
    }
    std::fs::write(&manifest, &text).expect("restore");
    ok(&["inspect", path_str(&data)]);

    // A damaged checkpoint, for `predict` and for `train --from` (every byte of either file
    // is covered by the model crate's tests; here the commands' answer).
    for file in ["model.safetensors", "checkpoint.json"] {
        let path = model.join(file);
        let intact = std::fs::read(&path).expect("run file");
        let mut damaged = intact.clone();
        let at = damaged.len() / 2;
        damaged[at] ^= 0x04;
        std::fs::write(&path, &damaged).expect("damage");
        let out = scratch(file);
        let predict = run(&[
            "predict",
            "--model",
            path_str(&model),
            "--data",
            path_str(&data),
            "--sources",
            "lidar",
            "--out",
            path_str(&out.join("predict")),
        ]);
        one_line_error(&predict, &[file]);
        let stage2 = run(&[
            "train",
            "--stage",
            "2",
            "--modality",
            "radar",
            "--from",
            path_str(&model),
            "--data",
            path_str(&data),
            "--steps",
            "1",
            "--batch",
            "2",
            "--out",
            path_str(&out.join("train")),
        ]);
        one_line_error(&stage2, &[file]);
        assert!(!out.join("predict/manifest.json").exists());
        assert!(!out.join("train/checkpoint.json").exists());
        std::fs::write(&path, &intact).expect("restore");
    }
}
