//! `bindsim export`: tensors for training elsewhere, round-tripped against the corpus, read by
//! numpy and the shipped PyTorch example, and its bad input.

use crate::support::*;
use sensors::corpus::CorpusReader;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A safetensors file's tensors: name → (dtype, shape, bytes).
fn read_safetensors(path: &Path) -> BTreeMap<String, (String, Vec<usize>, Vec<u8>)> {
    let bytes = std::fs::read(path).expect("read");
    let n = u64::from_le_bytes(bytes[..8].try_into().expect("len")) as usize;
    let header: serde_json::Map<String, serde_json::Value> =
        serde_json::from_slice(&bytes[8..8 + n]).expect("header");
    let data = &bytes[8 + n..];
    header
        .into_iter()
        .filter(|(k, _)| k != "__metadata__")
        .map(|(k, v)| {
            let [a, b] = [0, 1].map(|i| v["data_offsets"][i].as_u64().expect("offset") as usize);
            let shape = v["shape"]
                .as_array()
                .expect("shape")
                .iter()
                .map(|d| d.as_u64().expect("dim") as usize)
                .collect();
            let dtype = v["dtype"].as_str().expect("dtype").to_string();
            (k, (dtype, shape, data[a..b].to_vec()))
        })
        .collect()
}

fn i64s(bytes: &[u8]) -> Vec<i64> {
    bytes
        .chunks(8)
        .map(|c| i64::from_le_bytes(c.try_into().expect("8")))
        .collect()
}

/// A `quick-paired` corpus of `samples` samples in `dir/paired`, exported `--to format` into
/// `dir/FORMAT`: the two folders.
fn exported(dir: &Path, samples: &str, format: &str) -> (PathBuf, PathBuf) {
    let corpus = dir.join("paired");
    generate_preset("quick-paired", &corpus, &["--samples", samples]);
    let out = dir.join(format);
    ok(&["export", "--to", format, path_str(&corpus), path_str(&out)]);
    (corpus, out)
}

#[test]
fn an_exported_corpus_holds_every_heatmap_as_recorded_and_its_pairing() {
    let dir = tmp();
    let (corpus, out) = exported(dir.path(), "500", "safetensors");
    let reader = CorpusReader::open(&corpus).expect("corpus");
    let index: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("index.json")).expect("index"))
            .expect("json");
    assert_eq!(index["format"], "bindsim-tensors/1");
    assert_eq!(
        index["shards"].as_array().expect("shards").len(),
        reader.manifest().shards.len()
    );
    let cells = reader.grid().len();
    let mut compared = 0;
    for shard in &reader.manifest().shards {
        let file = out.join(format!("shard-{:05}.safetensors", shard.index));
        let tensors = read_safetensors(&file);
        for (name, topic) in [
            ("lidar", "/lidar/heatmap"),
            ("radar", "/radar/heatmap"),
            ("sonar", "/sonar/heatmap"),
        ] {
            let (dtype, shape, images) = &tensors[&format!("{name}.heatmaps")];
            assert_eq!(dtype, "U8");
            let t_ns = i64s(&tensors[&format!("{name}.t_ns")].2);
            let sequence = i64s(&tensors[&format!("{name}.sequence")].2);
            assert_eq!(shape[0], t_ns.len());
            assert_eq!(shape[1] * shape[2], cells);
            // Every heatmap of every sequence, byte for byte, at its time and sequence.
            let mut k = 0;
            for q in &shard.sequences {
                for (t, h) in reader.heatmaps(q.index, topic).expect("heatmaps") {
                    assert_eq!(t_ns[k], t as i64, "{name} frame {k}");
                    assert_eq!(sequence[k], q.index as i64);
                    assert!(
                        images[k * cells..(k + 1) * cells] == h.to_u8()[..],
                        "{name} frame {k} of {}",
                        shard.file
                    );
                    k += 1;
                    compared += 1;
                }
            }
            assert_eq!(k, t_ns.len(), "{name}: frames beyond the corpus's");
        }
        // The pairing points at frames whose times are the samples' member times.
        let pairs = i64s(&tensors["pairing.radar"].2);
        let radar_t = i64s(&tensors["radar.t_ns"].2);
        let sonar_t = i64s(&tensors["sonar.t_ns"].2);
        let anchor_t = i64s(&tensors["pairing.t_ns"].2);
        let sonar = i64s(&tensors["pairing.sonar"].2);
        assert_eq!(pairs.len() as u64, shard.samples);
        for (i, (&r, &s)) in pairs.iter().zip(&sonar).enumerate() {
            assert!(r >= 0 && (r as usize) < radar_t.len(), "sample {i}");
            // quick-paired anchors on sonar: the anchor's time is its sonar frame's.
            assert_eq!(sonar_t[s as usize], anchor_t[i], "sample {i}");
        }
    }
    assert!(compared >= 1500, "{compared} frames compared");

    // A rerun into its own folder replaces it; the corpus itself and foreign folders are
    // refused; an unknown format and a folder that is no corpus are one-line errors.
    ok(&[
        "export",
        "--to",
        "safetensors",
        path_str(&corpus),
        path_str(&out),
    ]);
    let foreign = dir.path().join("foreign");
    std::fs::create_dir_all(&foreign).expect("dir");
    std::fs::write(foreign.join("notes.txt"), "x").expect("write");
    let c = path_str(&corpus);
    for (args, needles) in [
        (
            vec!["export", "--to", "ros1", c, path_str(&out)],
            vec!["--to", "ros1", "safetensors, npz"],
        ),
        (
            vec!["export", "--to", "safetensors", c, c],
            vec!["--out", "input"],
        ),
        (
            vec!["export", "--to", "safetensors", c, path_str(&foreign)],
            vec!["did not write"],
        ),
        (
            vec![
                "export",
                "--to",
                "safetensors",
                path_str(&foreign),
                path_str(&out),
            ],
            vec!["not a corpus"],
        ),
    ] {
        one_line_error(&run(&args), &needles);
    }
    // A corpus whose manifest lists no heatmap topic has nothing to export: one line, and
    // nothing written.
    let mut manifest = manifest_json(&corpus);
    let object = manifest.as_object_mut().expect("object");
    object.remove("sealed_sha256");
    let topics = object["topics"].as_array_mut().expect("topics");
    topics.retain(|t| !t["topic"].as_str().is_some_and(|n| n.ends_with("/heatmap")));
    std::fs::write(
        corpus.join("manifest.json"),
        serde_json::to_string_pretty(&manifest).expect("json"),
    )
    .expect("write");
    let empty = dir.path().join("empty");
    let o = run(&["export", "--to", "npz", c, path_str(&empty)]);
    one_line_error(&o, &["paired", "no heatmap topic to export"]);
    assert!(!empty.join("index.json").exists());
}

#[test]
fn the_pytorch_example_loads_an_export_and_iterates_a_batch() {
    if !python_has(&["numpy", "safetensors"]) {
        return;
    }
    let dir = tmp();
    let (corpus, out) = exported(dir.path(), "60", "safetensors");
    let example = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/torch_dataset.py");
    let o = python(&[&example, &out]);
    let text = String::from_utf8_lossy(&o.stdout);
    // The example prints the dataset's length and a batch's shapes.
    assert!(text.contains("60 samples"), "{text}");
    assert!(text.contains("lidar (8, 64, 64)"), "{text}");
    assert!(text.contains("radar (8, 64, 64)"), "{text}");

    // The .npz export holds the same arrays, and numpy's own zip reader checks every CRC.
    let npz = dir.path().join("npz");
    ok(&["export", "--to", "npz", path_str(&corpus), path_str(&npz)]);
    let check = "import sys, zipfile, numpy as np\n\
        from safetensors.numpy import load_file\n\
        a, b = np.load(sys.argv[1]), load_file(sys.argv[2])\n\
        assert zipfile.ZipFile(sys.argv[1]).testzip() is None\n\
        assert sorted(a.files) == sorted(b), (a.files, list(b))\n\
        for k in b:\n\
        \x20   assert a[k].dtype == b[k].dtype and np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind == 'f'), k\n\
        print(len(b), 'arrays equal')\n";
    let o = python(&[
        &"-c",
        &check,
        &npz.join("shard-00000.npz"),
        &out.join("shard-00000.safetensors"),
    ]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("arrays equal"));
}

#[test]
fn a_ros2_bag_of_a_corpus_reads_in_rosbags_with_inspects_counts_and_the_raw_ranges() {
    if !python_has(&["rosbags", "mcap", "mcap_protobuf"]) {
        return;
    }
    let dir = tmp();
    let (corpus, bag) = exported(dir.path(), "500", "ros2");
    let bag_topics = check_bag(
        &bag,
        &corpus,
        &["/lidar/heatmap", "/radar/heatmap", "/sonar/heatmap"],
    );
    // The shipped Foxglove layout shows what the corpus and its bag hold, and nothing else.
    let inspect = inspect_json(&corpus);
    let corpus_topics: Vec<String> = inspect["topics"]
        .as_object()
        .expect("topics")
        .keys()
        .cloned()
        .collect();
    let shown = layout_topics();
    for topic in &shown {
        assert!(
            corpus_topics.contains(topic) || bag_topics.contains(topic),
            "the layout shows {topic}, which neither the corpus nor its bag holds"
        );
    }
    let heatmaps = corpus_topics
        .iter()
        .map(String::as_str)
        .filter(|t| t.ends_with("/heatmap"));
    for topic in [
        "/lidar/scan",
        "/scan",
        "/ground_truth/pose",
        "/odometry/pose",
        "/odom",
    ]
    .into_iter()
    .chain(heatmaps)
    {
        assert!(
            shown.iter().any(|s| s == topic),
            "the layout does not show {topic}"
        );
    }
}

/// Every topic `examples/foxglove-layout.json` names (3D topics, image topics, plot paths),
/// after checking that its panel tree names exactly the configured panels.
fn layout_topics() -> Vec<String> {
    fn leaves(node: &serde_json::Value, out: &mut Vec<String>) {
        match node {
            serde_json::Value::String(id) => out.push(id.clone()),
            other => {
                leaves(&other["first"], out);
                leaves(&other["second"], out);
            }
        }
    }
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/foxglove-layout.json");
    let layout: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&path).expect("layout")).expect("layout json");
    let panels = layout["configById"].as_object().expect("configById");
    let mut ids = Vec::new();
    leaves(&layout["layout"], &mut ids);
    ids.sort();
    let configured: Vec<String> = panels.keys().cloned().collect();
    assert_eq!(ids, configured, "the layout tree and configById disagree");
    let mut topics = Vec::new();
    for config in panels.values() {
        if let Some(t) = config["topics"].as_object() {
            topics.extend(t.keys().cloned());
        }
        if let Some(t) = config["imageMode"]["imageTopic"].as_str() {
            topics.push(t.to_string());
        }
        for p in config["paths"].as_array().into_iter().flatten() {
            let value = p["value"].as_str().expect("plot path");
            topics.push(value.split('.').next().expect("topic").to_string());
        }
    }
    topics.sort();
    topics.dedup();
    topics
}

#[test]
fn generate_format_ros2_writes_an_eval_drive_as_a_bag_that_rosbags_reads() {
    if !python_has(&["rosbags", "mcap", "mcap_protobuf"]) {
        return;
    }
    let dir = tmp();
    let corpus = dir.path().join("eval");
    generate_preset("eval", &corpus, &["--samples", "60", "--format", "ros2"]);
    let inspect = inspect_json(&corpus);
    let heatmaps: Vec<&str> = inspect["topics"]
        .as_object()
        .expect("topics")
        .keys()
        .map(String::as_str)
        .filter(|t| t.ends_with("/heatmap"))
        .collect();
    assert!(heatmaps.len() >= 2, "{heatmaps:?}");
    check_bag(&corpus.join("ros2"), &corpus, &heatmaps);
    // An unknown format is refused before anything is written.
    let o = run(&[
        "generate",
        "--preset",
        "quick",
        "--format",
        "hdf5",
        "--out",
        path_str(&dir.path().join("no")),
    ]);
    one_line_error(&o, &["--format: unknown format \"hdf5\""]);
    assert!(!dir.path().join("no").exists());
}

/// Reads every message of `bag` with rosbags and checks it against `corpus`: the counts
/// `inspect` gives, the frames, the mounts, and the first scan's ranges.
fn check_bag(bag: &Path, corpus: &Path, heatmaps: &[&str]) -> Vec<String> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/read_ros2.py");
    let o = python(&[&script, &bag, &corpus]);
    let read: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
    // Counts as `inspect` gives them for the corpus's topics.
    let inspect = inspect_json(corpus);
    let inspected =
        |topic: &str| -> u64 { inspect["topics"][topic]["messages"].as_u64().expect(topic) };
    let mut pairs = vec![
        ("/scan", "/lidar/scan"),
        ("/odom", "/odometry/pose"),
        ("/tf", "/odometry/pose"),
        ("/clock", "/odometry/pose"),
        ("/ground_truth/pose", "/ground_truth/pose"),
    ];
    pairs.extend(heatmaps.iter().map(|t| (*t, *t)));
    for (bag_topic, corpus_topic) in pairs {
        assert_eq!(
            read["counts"][bag_topic].as_u64(),
            Some(inspected(corpus_topic)),
            "{bag_topic}: {read}"
        );
    }
    // The mounts: one per sensor per sequence.
    let sequences: usize = manifest_json(corpus)["shards"]
        .as_array()
        .expect("shards")
        .iter()
        .map(|s| s["sequences"].as_array().expect("sequences").len())
        .sum();
    assert_eq!(
        read["counts"]["/tf_static"].as_u64(),
        Some(3 * sequences as u64),
        "{read}"
    );
    assert_eq!(
        read["frames"]["/tf_static children"],
        serde_json::json!(["lidar", "radar", "sonar"])
    );
    assert_eq!(read["frames"]["/scan"], "lidar");
    assert_eq!(read["frames"]["/odom"], "odom");
    assert_eq!(read["frames"]["/ground_truth/pose"], "world");
    // The first scan's ranges are the corpus's raw scan (as the official MCAP reader decodes
    // it), to the float32 a LaserScan holds; null where a beam has no return (inf).
    let ranges = |key: &str| -> Vec<Option<f64>> {
        read[key]
            .as_array()
            .expect(key)
            .iter()
            .map(|v| v.as_f64())
            .collect()
    };
    let (bag, raw) = (ranges("first_scan"), ranges("corpus_first_scan"));
    assert_eq!(bag.len(), raw.len());
    assert!(bag.len() > 1000, "{} beams", bag.len());
    // (Compared as float32: serde_json parses decimals to the nearest f64 only within an ULP.)
    for (k, (b, r)) in bag.iter().zip(&raw).enumerate() {
        assert_eq!(b.map(|b| b as f32), r.map(|r| r as f32), "beam {k}");
    }
    read["counts"]
        .as_object()
        .expect("counts")
        .keys()
        .cloned()
        .collect()
}
