//! Evaluating anyone's output: `bindsim ape` against evo itself.

use crate::support::*;
use std::path::Path;

/// Whether python3 can import evo; without it (and without `BINDSIM_REQUIRE_PYTHON`), a
/// note on stderr.
fn have_evo() -> bool {
    let evo = std::process::Command::new("python3")
        .args(["-c", "import evo"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !evo {
        assert!(
            std::env::var_os("BINDSIM_REQUIRE_PYTHON").is_none(),
            "BINDSIM_REQUIRE_PYTHON is set but python3 cannot import evo"
        );
        eprintln!("skipped: python3 with evo is not installed");
    }
    evo
}

/// `bindsim ape` and evo on the same files, for every alignment: every statistic within
/// 1e-6 m, the same pair count.
fn agrees_with_evo(reference: &Path, estimate: &Path) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/evo_ape.py");
    for align in ["none", "se2", "se2-scale"] {
        let ours = ok(&[
            "ape",
            "--ref",
            path_str(reference),
            "--est",
            path_str(estimate),
            "--align",
            align,
        ]);
        let ours: serde_json::Value = serde_json::from_slice(&ours.stdout).expect("json");
        let e = std::process::Command::new("python3")
            .arg(&script)
            .args([reference, estimate])
            .args([align, "0.01"])
            .output()
            .expect("python3 runs");
        assert!(e.status.success(), "{}", stderr(&e));
        let evo: serde_json::Value = serde_json::from_slice(&e.stdout).expect("json");
        assert_eq!(ours["pairs"], evo["pairs"], "{align}: {ours} vs {evo}");
        for stat in ["rmse_m", "mean_m", "median_m", "std_m", "min_m", "max_m"] {
            let (a, b) = (ours[stat].as_f64(), evo[stat].as_f64());
            let (Some(a), Some(b)) = (a, b) else {
                panic!("{align} {stat}: {ours} vs {evo}");
            };
            assert!(
                (a - b).abs() <= 1e-6,
                "{align} {stat}: bindsim {a}, evo {b}"
            );
        }
    }
}

#[test]
fn ape_equals_evo_on_a_simulated_run_and_on_the_csail_reference() {
    if !have_evo() {
        return;
    }
    let dir = tmp();
    let out = dir.path().join("flat");
    ok(&[
        "slam",
        "--input",
        "flat",
        "--odometry",
        "weighted",
        "--faults",
        "odometry.noise=3",
        "--out",
        path_str(&out),
    ]);
    agrees_with_evo(&out.join("ground_truth.tum"), &out.join("trajectory.tum"));
    let Some(real) = shared_data() else {
        return;
    };
    let out = dir.path().join("csail");
    ok(&[
        "slam",
        "--input",
        path_str(&real.join("mit-csail.clf")),
        "--odometry",
        "weighted",
        "--out",
        path_str(&out),
    ]);
    agrees_with_evo(
        &real.join("mit-csail-gmapping-reference.tum"),
        &out.join("trajectory.tum"),
    );
}

#[test]
fn bad_ape_input_is_a_one_line_error() {
    let dir = tmp();
    let good = dir.path().join("a.tum");
    std::fs::write(&good, "1.0 0 0 0 0 0 0 1\n2.0 1 0 0 0 0 0 1\n").expect("write");
    let bad = dir.path().join("bad.tum");
    std::fs::write(&bad, "1.0 0 0 0 0 0 0 1\n2.0 x 0 0 0 0 0 1\n").expect("write");
    let late = dir.path().join("late.tum");
    std::fs::write(&late, "100.0 0 0 0 0 0 0 1\n").expect("write");
    let g = path_str(&good);
    for (args, needles) in [
        (
            vec!["ape", "--ref", g, "--est", g, "--align", "sim3"],
            vec!["--align", "sim3", "se2-scale"],
        ),
        (
            vec!["ape", "--ref", g, "--est", path_str(&bad)],
            vec!["bad.tum:2"],
        ),
        (
            vec!["ape", "--ref", g, "--est", path_str(&late)],
            vec!["no poses within 0.01 s"],
        ),
        (
            vec!["ape", "--ref", g, "--est", g, "--t-max-diff=-1"],
            vec!["--t-max-diff"],
        ),
        (
            vec!["ape", "--ref", "missing.tum", "--est", g],
            vec!["missing.tum"],
        ),
    ] {
        one_line_error(&run(&args), &needles);
    }
    // The same trajectory: zero error, every pose paired.
    let same: serde_json::Value =
        serde_json::from_slice(&ok(&["ape", "--ref", g, "--est", g]).stdout).expect("json");
    assert_eq!(same["pairs"], 2);
    assert_eq!(same["rmse_m"], 0.0);
}
