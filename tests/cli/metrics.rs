//! `bindsim metrics`: heatmap metrics between corpora.

use crate::support::*;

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
