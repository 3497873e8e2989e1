//! The model: `bindsim train` and `bindsim predict`, and every bad model input.

use crate::support::*;
use std::path::Path;
use std::process::Output;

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

    // Stress through the model: each drive's radar translated, a radar fault measured inside
    // its own drive, the LiDAR's faults not applicable, the model's cosine per cell.
    ok(&[
        "stress",
        "--world",
        "flat",
        "--source",
        "radar",
        "--model",
        path_str(&p("s2")),
        "--faults",
        "radar.noise_figure,lidar.dropout",
        "--severities",
        "5",
        "--seeds",
        "1",
        "--out",
        path_str(&p("stress")),
    ]);
    let r: serde_json::Value =
        serde_json::from_slice(&std::fs::read(p("stress").join("report.json")).expect("report"))
            .expect("json");
    assert!(r["model"].as_str().is_some_and(|m| m.contains("s2")), "{r}");
    assert_eq!(r["faults"][0]["fault"], "radar.noise_figure");
    let clean_cos = r["clean"]["cosine_mean"].as_f64().expect("clean cosine");
    let faulted_cos = r["faults"][0]["cells"][0]["cosine_mean"]
        .as_f64()
        .expect("faulted cosine");
    assert!((-1.0..=1.0).contains(&clean_cos) && (-1.0..=1.0).contains(&faulted_cos));
    assert_ne!(
        clean_cos, faulted_cos,
        "15 dB more noise changes the radar's embeddings"
    );
    assert!(
        r["not_applicable"][0]
            .as_str()
            .is_some_and(|n| n.contains("lidar.dropout") && n.contains("model")),
        "{r}"
    );
    one_line_error(
        &run(&[
            "stress",
            "--world",
            "flat",
            "--source",
            "lidar",
            "--model",
            path_str(&p("s2")),
            "--out",
            path_str(&p("stress-bad")),
        ]),
        &["--source lidar", "radar or sonar"],
    );
}
