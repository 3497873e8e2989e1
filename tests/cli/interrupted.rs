//! Interrupted runs: SIGKILL at seeded random points of `slam`, `train`, `predict`, `regress`,
//! `metrics` and `stress` (and of a resumed run) leaves the inputs untouched and nothing that
//! looks complete, or the complete output; a rerun then writes what an uninterrupted run
//! writes. Every run of a case uses the same relative paths from a folder of its own, so the
//! outputs of different runs can be compared byte for byte (timings aside).

use crate::support::*;
use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// JSON members that hold timings (or a seal over them), which no two runs share.
const TIMING_MEMBERS: [&str; 9] = [
    "step_seconds",
    "total_seconds",
    "run_seconds",
    "scans_per_s",
    "samples_per_s",
    "frames_per_s",
    "seconds",
    "setup_s",
    "sealed_sha256",
];

/// One command under test.
struct Case {
    /// Its arguments, paths relative to the case's folder.
    args: Vec<String>,
    /// The folder (or file) it writes, relative to the case's folder.
    out: &'static str,
    /// Whether what is at `out` looks like a finished run.
    complete: fn(&Path) -> bool,
    /// Whether its stdout is the same on every run (it prints no timings).
    same_stdout: bool,
}

/// `bindsim ARGS` run in `cwd` to its end: stdout, and how long it took.
fn finish(cwd: &Path, args: &[String]) -> (Vec<u8>, Duration) {
    let start = Instant::now();
    let o = Command::new(env!("CARGO_BIN_EXE_bindsim"))
        .args(args)
        .current_dir(cwd)
        .output()
        .expect("spawn bindsim");
    assert!(
        o.status.success(),
        "bindsim {args:?} in {}: {}",
        cwd.display(),
        String::from_utf8_lossy(&o.stderr)
    );
    (o.stdout, start.elapsed())
}

/// `bindsim ARGS` in `cwd`, killed with SIGKILL after `after` unless it ends first; whether it
/// was killed.
fn kill_after(cwd: &Path, args: &[String], after: Duration) -> bool {
    let mut child = Command::new(env!("CARGO_BIN_EXE_bindsim"))
        .args(args)
        .current_dir(cwd)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn bindsim");
    let deadline = Instant::now() + after;
    while Instant::now() < deadline {
        if child.try_wait().expect("wait").is_some() {
            return false;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().expect("SIGKILL"); // Child::kill sends SIGKILL on Unix
    child.wait().expect("reap");
    true
}

/// Every file under `root` (marks and temporaries aside), by relative path, with timings
/// taken out of JSON, CSV and JUnit files.
fn outputs(root: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            if dir.is_file() {
                out.insert(String::new(), normalised(&dir));
            }
            continue;
        };
        for entry in entries {
            let path = entry.expect("entry").path();
            let name = path
                .file_name()
                .expect("name")
                .to_string_lossy()
                .to_string();
            if path.is_dir() {
                stack.push(path);
            } else if name != ".bindsim" && !name.ends_with(".partial") {
                let key = path.strip_prefix(root).expect("under root");
                out.insert(key.display().to_string(), normalised(&path));
            }
        }
    }
    out
}

/// A file's bytes with its timings removed.
fn normalised(path: &Path) -> Vec<u8> {
    let bytes = std::fs::read(path).expect("read");
    let name = path.to_string_lossy();
    if name.ends_with(".json") {
        let Ok(mut value) = serde_json::from_slice::<serde_json::Value>(&bytes) else {
            return bytes;
        };
        strip_timings(&mut value);
        return serde_json::to_vec_pretty(&value).expect("json");
    }
    if name.ends_with("metrics.csv") {
        return drop_csv_column(&String::from_utf8_lossy(&bytes), "samples_per_s").into_bytes();
    }
    if name.ends_with(".xml") {
        let text = String::from_utf8_lossy(&bytes);
        let mut kept = String::new();
        for (i, part) in text.split(" time=\"").enumerate() {
            match (i, part.split_once('"')) {
                (0, _) | (_, None) => kept.push_str(part),
                (_, Some((_, rest))) => kept.push_str(rest),
            }
        }
        return kept.into_bytes();
    }
    bytes
}

fn strip_timings(value: &mut serde_json::Value) {
    match value {
        serde_json::Value::Object(map) => {
            map.retain(|k, _| !TIMING_MEMBERS.contains(&k.as_str()));
            map.values_mut().for_each(strip_timings);
        }
        serde_json::Value::Array(items) => items.iter_mut().for_each(strip_timings),
        _ => {}
    }
}

fn drop_csv_column(text: &str, column: &str) -> String {
    let Some(at) = text
        .lines()
        .next()
        .and_then(|h| h.split(',').position(|c| c == column))
    else {
        return text.to_string();
    };
    text.lines()
        .map(|line| {
            let cells: Vec<&str> = line.split(',').collect();
            let kept: Vec<&str> = (0..cells.len())
                .filter(|&i| i != at)
                .map(|i| cells[i])
                .collect();
            kept.join(",") + "\n"
        })
        .collect()
}

/// Kill points, as fractions of an uninterrupted run: seeded (SplitMix64), so a failure
/// replays.
fn kill_fractions(seed: u64) -> [f64; 2] {
    let mut state = seed;
    let mut uniform = || {
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        (z ^ (z >> 31)) as f64 / u64::MAX as f64
    };
    [0.05 + 0.55 * uniform(), 0.05 + 0.85 * uniform()]
}

/// Runs `case` uninterrupted in `root/reference`, then in `root/killed`: killed at a seeded
/// point, killed again while the rerun resumes, then rerun to its end. After each kill the
/// inputs (`inputs`, relative to `root`) are unchanged and the output does not look complete
/// unless it is the whole output; the last rerun's output is the reference's.
fn interrupt(root: &Path, case: &Case, inputs: &[&str], seed: u64) {
    let reference = root.join("reference");
    let killed = root.join("killed");
    for d in [&reference, &killed] {
        std::fs::create_dir_all(d).expect("case dir");
    }
    let hashes = |_: ()| -> BTreeMap<String, BTreeMap<String, Vec<u8>>> {
        inputs
            .iter()
            .map(|i| (i.to_string(), outputs(&root.join(i))))
            .collect()
    };
    let inputs_before = hashes(());
    let (stdout, took) = finish(&reference, &case.args);
    let want = outputs(&reference.join(case.out));
    assert!(
        (case.complete)(&reference.join(case.out)),
        "{:?}",
        case.args
    );
    for fraction in kill_fractions(seed) {
        let after = took.mul_f64(fraction);
        if kill_after(&killed, &case.args, after) {
            let out = killed.join(case.out);
            eprintln!(
                "{} killed after {after:.2?} of {took:.2?}: {} files, {}",
                case.args[0],
                outputs(&out).len(),
                if (case.complete)(&out) {
                    "complete"
                } else {
                    "not complete"
                }
            );
            if (case.complete)(&out) {
                assert!(
                    outputs(&out) == want,
                    "{:?} killed after {after:?} looks complete but differs",
                    case.args
                );
            }
        }
        assert!(
            hashes(()) == inputs_before,
            "{:?} changed its inputs",
            case.args
        );
    }
    let (rerun_stdout, _) = finish(&killed, &case.args);
    let got = outputs(&killed.join(case.out));
    let names = |m: &BTreeMap<String, Vec<u8>>| m.keys().cloned().collect::<Vec<_>>();
    assert_eq!(names(&got), names(&want), "{:?}", case.args);
    for (name, bytes) in &want {
        assert!(
            got[name] == *bytes,
            "{:?}: {name} differs from an uninterrupted run's: {}",
            case.args,
            first_difference(bytes, &got[name])
        );
    }
    if case.same_stdout {
        assert_eq!(
            String::from_utf8_lossy(&rerun_stdout),
            String::from_utf8_lossy(&stdout),
            "{:?}: stdout",
            case.args
        );
    }
}

/// The first line where `a` and `b` differ, both ways.
fn first_difference(a: &[u8], b: &[u8]) -> String {
    let (a, b) = (String::from_utf8_lossy(a), String::from_utf8_lossy(b));
    let line = a.lines().zip(b.lines()).find(|(x, y)| x != y);
    match line {
        Some((x, y)) => format!("uninterrupted `{x}`, rerun `{y}`"),
        None => format!("{} vs {} lines", a.lines().count(), b.lines().count()),
    }
}

fn strings(args: &[&str]) -> Vec<String> {
    args.iter().map(|s| s.to_string()).collect()
}

/// A folder with the quick-paired corpus `c` (40 samples) and the stage-1 run `m` trained
/// on it, the inputs of the cases that read a corpus.
fn inputs() -> tempfile::TempDir {
    let dir = tmp();
    generate_preset("quick-paired", &dir.path().join("c"), &["--samples", "40"]);
    let m = dir.path().join("m");
    ok(&[
        "train",
        "--stage",
        "1",
        "--data",
        path_str(&dir.path().join("c")),
        "--steps",
        "2",
        "--batch",
        "2",
        "--out",
        path_str(&m),
    ]);
    dir
}

fn has(file: &'static str) -> impl Fn(&Path) -> bool {
    move |out: &Path| out.join(file).is_file()
}

#[test]
fn a_killed_slam_leaves_no_report_and_its_rerun_writes_an_uninterrupted_runs_files() {
    let root = tmp();
    let case = Case {
        args: strings(&["slam", "--input", "flat", "--out", "out"]),
        out: "out",
        complete: |out| has("report.json")(out),
        same_stdout: false,
    };
    interrupt(root.path(), &case, &[], 11);
}

#[test]
fn a_killed_training_resumes_to_the_weights_of_an_uninterrupted_one() {
    let dir = inputs();
    let case = Case {
        args: strings(&[
            "train",
            "--stage",
            "1",
            "--data",
            "../c",
            "--steps",
            "12",
            "--batch",
            "2",
            "--set",
            "steps_per_epoch=3",
            "--out",
            "run",
        ]),
        out: "run",
        complete: |out| {
            std::fs::read_to_string(out.join("checkpoint.json"))
                .ok()
                .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
                .is_some_and(|v| v["finished"] == true)
        },
        same_stdout: false,
    };
    interrupt(dir.path(), &case, &["c"], 12);
}

#[test]
fn a_killed_prediction_leaves_no_manifest_and_its_rerun_writes_the_same_corpus() {
    let dir = inputs();
    let case = Case {
        args: strings(&[
            "predict",
            "--model",
            "../m",
            "--data",
            "../c",
            "--sources",
            "lidar",
            "--out",
            "pred",
        ]),
        out: "pred",
        complete: |out| has("manifest.json")(out),
        same_stdout: false,
    };
    interrupt(dir.path(), &case, &["c", "m"], 13);
}

#[test]
fn killed_metrics_write_nothing_and_a_rerun_prints_the_same_numbers() {
    let dir = inputs();
    let case = Case {
        args: strings(&[
            "metrics",
            "--pred",
            "../c",
            "--pred-topic",
            "/lidar/heatmap",
            "--ref",
            "../c",
        ]),
        // Nothing but stdout: whatever a kill leaves, the folder stays empty.
        out: "",
        complete: |cwd| std::fs::read_dir(cwd).is_ok_and(|mut d| d.next().is_none()),
        same_stdout: true,
    };
    interrupt(dir.path(), &case, &["c"], 14);
}

#[test]
fn a_killed_regression_run_leaves_no_junit_and_its_rerun_judges_the_same() {
    let root = tmp();
    let scenarios = root.path().join("scenarios");
    std::fs::create_dir_all(&scenarios).expect("dir");
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds/scenarios");
    let file = "flat-lidar-none.toml";
    std::fs::copy(shipped.join(file), scenarios.join(file)).expect("copy");
    let case = Case {
        args: strings(&[
            "regress",
            "../scenarios",
            "--jobs",
            "1",
            "--out",
            "out",
            "--junit",
            "out.xml",
        ]),
        out: "",
        complete: |cwd| has("out.xml")(cwd),
        same_stdout: false,
    };
    interrupt(root.path(), &case, &["scenarios"], 15);
}

#[test]
fn a_killed_stress_sweep_resumes_to_an_uninterrupted_report() {
    let root = tmp();
    let case = Case {
        args: strings(&[
            "stress",
            "--world",
            "flat",
            "--faults",
            "lidar.range_noise",
            "--severities",
            "2,5",
            "--seeds",
            "1",
            "--out",
            "out",
        ]),
        out: "out",
        complete: |out| has("report.json")(out),
        same_stdout: false,
    };
    interrupt(root.path(), &case, &[], 16);
}

#[test]
fn a_killed_reproduction_resumes_to_the_tables_of_an_uninterrupted_one() {
    let root = tmp();
    let case = Case {
        args: strings(&[
            "reproduce",
            "--scale",
            "smoke",
            "--tables",
            "main",
            "--out",
            "out",
        ]),
        out: "out",
        complete: |out| has("reproduce.json")(out),
        same_stdout: false,
    };
    interrupt(root.path(), &case, &[], 17);
}
