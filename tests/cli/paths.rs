//! Output paths: `--out` never an input, a folder holding one, `/`, a file, another command's
//! folder or a foreign non-empty one; file outputs never over an input; names from input
//! files never leave `--out`. Each refusal is one line, exit 2, and leaves everything as it
//! was.

use crate::support::*;
use std::collections::BTreeMap;
use std::path::Path;

/// Every file under `dir` with its bytes.
fn tree(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).expect("list") {
            let path = entry.expect("entry").path();
            if path.is_dir() {
                stack.push(path);
            } else {
                let key = path.strip_prefix(dir).expect("under").display().to_string();
                out.insert(key, std::fs::read(&path).expect("read"));
            }
        }
    }
    out
}

#[test]
fn every_command_refuses_an_out_that_would_overwrite_or_mix_with_other_files() {
    let dir = tmp();
    let p = |name: &str| dir.path().join(name);
    let corpus = p("corpus");
    generate(&corpus, &["--samples", "20"]);
    let run_dir = p("run");
    ok(&[
        "train",
        "--stage",
        "1",
        "--data",
        path_str(&corpus),
        "--steps",
        "1",
        "--batch",
        "2",
        "--out",
        path_str(&run_dir),
    ]);
    let foreign = p("thesis");
    std::fs::create_dir_all(&foreign).expect("dir");
    std::fs::write(foreign.join("thesis.tex"), "\\documentclass{book}").expect("write");
    let file = p("notes.txt");
    std::fs::write(&file, "notes").expect("write");
    let before = tree(dir.path());

    let c = path_str(&corpus);
    let m = path_str(&run_dir);
    let input = "is (or holds) the input";
    for (out, name) in [
        (corpus.as_path(), "corpus"),
        (dir.path(), "parent"),
        (Path::new("/"), "root"),
        (file.as_path(), "file"),
        (foreign.as_path(), "foreign"),
        (run_dir.as_path(), "run"),
    ] {
        let o = path_str(out);
        let commands: [(&str, Vec<&str>); 5] = [
            ("slam", vec!["slam", "--input", c, "--out", o]),
            (
                "predict",
                vec![
                    "predict",
                    "--model",
                    m,
                    "--data",
                    c,
                    "--sources",
                    "lidar",
                    "--out",
                    o,
                ],
            ),
            (
                "train",
                vec![
                    "train", "--stage", "1", "--data", c, "--steps", "1", "--batch", "2", "--out",
                    o,
                ],
            ),
            (
                "generate",
                vec![
                    "generate",
                    "--preset",
                    "quick",
                    "--samples",
                    "5",
                    "--out",
                    o,
                ],
            ),
            (
                "stress",
                vec![
                    "stress",
                    "--input",
                    c,
                    "--faults",
                    "lidar.range_noise",
                    "--out",
                    o,
                ],
            ),
        ];
        for (command, args) in commands {
            let why = match (name, command) {
                // A corpus is generate's own folder, a run train's: a rerun there resumes.
                ("corpus", "generate") | ("run", "train") => continue,
                // generate reads no corpus: the corpus's parent is only a foreign folder.
                ("parent", "generate") => "did not write",
                ("corpus" | "parent", _) | ("run", "predict") => input,
                ("root", _) => "filesystem root",
                ("file", _) => "is a file",
                ("foreign", _) => "did not write",
                ("run", _) => "outputs of bindsim train",
                _ => unreachable!("{name}"),
            };
            one_line_error(&run(&args), &["out", why]);
        }
    }
    assert!(
        tree(dir.path()) == before,
        "a refused command changed a file"
    );

    // File outputs never over an input.
    let manifest = corpus.join("manifest.json");
    let o = run(&["inspect", c, "--png", path_str(&manifest)]);
    one_line_error(&o, &["--png", "would overwrite the input"]);
    let o = run(&["inspect", c, "--png", c]);
    one_line_error(&o, &["--png", "is a folder"]);
    assert!(tree(dir.path()) == before, "a refused --png changed a file");
}

#[test]
fn a_scenario_named_to_leave_the_output_folder_is_refused_naming_its_line() {
    let dir = tmp();
    let scenarios = dir.path().join("scenarios");
    std::fs::create_dir_all(&scenarios).expect("dir");
    std::fs::write(
        scenarios.join("escape.toml"),
        "name = \"../../x\"\nworld = \"flat\"\nsource = \"lidar\"\nodometry = \"none\"\n\n[thresholds]\nape_rmse_max_m = 0.03\n",
    )
    .expect("write");
    let out = dir.path().join("a").join("b");
    let o = run(&["regress", path_str(&scenarios), "--out", path_str(&out)]);
    one_line_error(&o, &["escape.toml:1", "cannot name an output folder"]);
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .expect("list")
        .map(|e| e.expect("entry").file_name())
        .collect();
    assert_eq!(names, ["scenarios"], "nothing written beside the inputs");
    // A JUnit report is never written over a scenario.
    let good = dir.path().join("good");
    std::fs::create_dir_all(&good).expect("dir");
    let scenario = good.join("flat.toml");
    let text = "name = \"flat\"\nworld = \"flat\"\nsource = \"lidar\"\nodometry = \"none\"\n\n[thresholds]\nape_rmse_max_m = 0.03\n";
    std::fs::write(&scenario, text).expect("write");
    let o = run(&["regress", path_str(&good), "--junit", path_str(&scenario)]);
    one_line_error(&o, &["--junit", "would overwrite the input"]);
    assert_eq!(std::fs::read_to_string(&scenario).expect("read"), text);
}
