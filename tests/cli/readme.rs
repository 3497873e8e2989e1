//! The README's command blocks, run as a reader runs them, so the README cannot drift from the
//! CLI.
//!
//! Every fenced `sh` block runs, in README order, in one temporary folder holding copies of the
//! files a reader's checkout has (`configs/`, `worlds/`), with `bindsim` on `PATH`. Commands are
//! run as written except:
//!
//! - `cargo run --release -- ARGS` is `bindsim ARGS` (the binary under test);
//! - other `cargo …` lines and `.ci/run` build and test this checkout: this test is part of
//!   them, so they are skipped;
//! - sizes shrink where a flag allows: `generate` gets `--samples 120`, `train` `--steps 2
//!   --batch 4`;
//! - cluster paths (`/shared/…`) become relative, and a Slurm script runs as array task 0.
//!
//! `python` blocks run when python3 has the `mcap` reader (required with
//! `BINDSIM_REQUIRE_PYTHON=1`, as in CI); `toml` blocks are world files and must load. Blocks in
//! any other language fail the test until they are run here or listed in [`NOT_RUN`].
#![cfg(unix)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Samples per generated corpus: enough for every stage to find a training window.
const SMALL_SAMPLES: &str = "120";
/// Fence languages shown but not run, and why.
const NOT_RUN: [(&str, &str); 2] = [
    ("", "diagrams and file listings"),
    ("yaml", "a Kubernetes manifest: needs a cluster"),
];
/// Absolute paths of the cluster examples, run relative to the temporary folder instead.
const CLUSTER_PREFIXES: [&str; 1] = ["/shared/"];
/// Top-level folders of the repository: a README path starting with one must exist.
const REPO_FOLDERS: [&str; 10] = [
    ".ci/",
    "configs/",
    "docs/",
    "model/",
    "sensors/",
    "sim/",
    "slam-harness/",
    "src/",
    "tests/",
    "worlds/",
];

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A fenced block: its language tag, the README line of its first content line, its text.
#[derive(Debug)]
struct Block {
    lang: String,
    line: usize,
    text: String,
}

fn blocks(readme: &str) -> Vec<Block> {
    let mut out = Vec::new();
    let mut open: Option<Block> = None;
    for (i, line) in readme.lines().enumerate() {
        let fence = line.trim_start().strip_prefix("```");
        match (fence, open.take()) {
            (Some(_), Some(block)) => out.push(block),
            (Some(lang), None) => {
                open = Some(Block {
                    lang: lang.trim().to_string(),
                    line: i + 2,
                    text: String::new(),
                })
            }
            (None, Some(mut block)) => {
                block.text.push_str(line);
                block.text.push('\n');
                open = Some(block);
            }
            (None, None) => {}
        }
    }
    assert!(open.is_none(), "README.md: a code fence is never closed");
    out
}

/// The shell commands of a block with their README lines: `\` continuations joined, comment
/// lines and trailing comments dropped.
fn commands(block: &Block) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    let mut pending: Option<(usize, String)> = None;
    for (i, raw) in block.text.lines().enumerate() {
        let line = match raw.find(" #") {
            Some(at) => &raw[..at],
            None => raw,
        };
        let line = line.trim();
        if pending.is_none() && (line.is_empty() || line.starts_with('#')) {
            continue;
        }
        let (start, mut text) = pending.take().unwrap_or((block.line + i, String::new()));
        match line.strip_suffix('\\') {
            Some(head) => {
                text.push_str(head.trim());
                text.push(' ');
                pending = Some((start, text));
            }
            None => {
                text.push_str(line);
                out.push((start, text));
            }
        }
    }
    out.extend(pending);
    out
}

/// What the test does with one README command.
#[derive(Debug, PartialEq)]
enum Plan {
    Run(String),
    Skip(&'static str),
}

fn plan(command: &str) -> Plan {
    let command = match command.strip_prefix("cargo run --release -- ") {
        Some(args) => format!("bindsim {args}"),
        None => command.to_string(),
    };
    if command.starts_with("cargo ") || command.starts_with(".ci/run") {
        return Plan::Skip("builds or tests this checkout, which is what runs this test");
    }
    let mut words: Vec<String> = command
        .split_whitespace()
        .map(|w| {
            CLUSTER_PREFIXES
                .iter()
                .find_map(|p| w.strip_prefix(p).map(|rest| format!("{}{rest}", &p[1..])))
                .unwrap_or_else(|| w.to_string())
        })
        .collect();
    match words.get(..2).map(|w| w[1].as_str()) {
        Some("generate") if words[0] == "bindsim" => {
            set_flag(&mut words, "--samples", SMALL_SAMPLES)
        }
        Some("train") if words[0] == "bindsim" => {
            set_flag(&mut words, "--steps", "2");
            set_flag(&mut words, "--batch", "4");
        }
        _ => {}
    }
    Plan::Run(words.join(" "))
}

/// Sets `flag`'s value, replacing the one given or appending it.
fn set_flag(words: &mut Vec<String>, flag: &str, value: &str) {
    match words.iter().position(|w| w == flag) {
        Some(at) if at + 1 < words.len() => words[at + 1] = value.to_string(),
        _ => words.extend([flag.to_string(), value.to_string()]),
    }
}

fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).expect("create folder");
    for entry in std::fs::read_dir(from).expect("read folder") {
        let path = entry.expect("entry").path();
        let target = to.join(path.file_name().expect("name"));
        if path.is_dir() {
            copy_tree(&path, &target);
        } else {
            std::fs::copy(&path, &target).expect("copy file");
        }
    }
}

/// The last lines of a failed command's output, for the failure message.
fn tail(out: &Output) -> String {
    let text = String::from_utf8_lossy(&out.stderr);
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(5)..].join(" | ")
}

#[test]
fn every_command_block_of_the_readme_runs() {
    let readme = std::fs::read_to_string(repo().join("README.md")).expect("README.md");
    let work = tempfile::tempdir().expect("temp dir");
    for folder in ["configs", "worlds"] {
        copy_tree(&repo().join(folder), &work.path().join(folder));
    }
    let bin = tempfile::tempdir().expect("temp dir");
    std::os::unix::fs::symlink(env!("CARGO_BIN_EXE_bindsim"), bin.path().join("bindsim"))
        .expect("link bindsim");
    let path = std::env::join_paths(std::iter::once(bin.path().to_path_buf()).chain(
        std::env::split_paths(&std::env::var_os("PATH").unwrap_or_default()),
    ))
    .expect("PATH");
    let python = crate::support::python_has(&["mcap", "mcap_protobuf"]);

    let mut failures = Vec::new();
    let mut unknown = Vec::new();
    let mut ran = 0;
    let mut check = |line: usize, what: &str, out: std::io::Result<Output>| match out {
        Ok(o) if o.status.success() => ran += 1,
        Ok(o) => failures.push(format!("README.md:{line}: `{what}` failed: {}", tail(&o))),
        Err(e) => failures.push(format!("README.md:{line}: `{what}` did not start: {e}")),
    };
    for block in blocks(&readme) {
        match block.lang.as_str() {
            "sh" => {
                let commands = commands(&block);
                assert!(
                    !commands.is_empty(),
                    "README.md:{}: an empty sh block",
                    block.line
                );
                for (line, command) in commands {
                    let Plan::Run(command) = plan(&command) else {
                        continue;
                    };
                    let out = Command::new("sh")
                        .args(["-c", &command])
                        .current_dir(work.path())
                        .env("PATH", &path)
                        .env("SLURM_ARRAY_TASK_ID", "0")
                        .env("SLURM_CPUS_PER_TASK", "2")
                        .output();
                    check(line, &command, out);
                }
            }
            "python" if python => {
                let out = Command::new("python3")
                    .args(["-c", &block.text])
                    .current_dir(work.path())
                    .output();
                check(block.line, "python block", out);
            }
            "python" => eprintln!("skipped README.md:{}: python3 has no mcap", block.line),
            "toml" => {
                let file = work.path().join(format!("readme-{}.toml", block.line));
                std::fs::write(&file, &block.text).expect("write world");
                let out = Command::new(env!("CARGO_BIN_EXE_bindsim"))
                    .args(["worlds", "show"])
                    .arg(&file)
                    .output();
                check(block.line, "bindsim worlds show (the toml block)", out);
            }
            lang if NOT_RUN.iter().any(|(l, _)| *l == lang) => {}
            lang => unknown.push(format!(
                "README.md:{}: a ```{lang} block: run it in this test or list it in NOT_RUN",
                block.line
            )),
        }
    }
    assert!(unknown.is_empty(), "{}", unknown.join("\n"));
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    assert!(
        ran >= 10,
        "only {ran} README commands ran: is the parser still finding them?"
    );
}

#[test]
fn every_repository_path_the_readme_names_exists() {
    let readme = std::fs::read_to_string(repo().join("README.md")).expect("README.md");
    let mut missing = Vec::new();
    let mut named = 0;
    for (i, line) in readme.lines().enumerate() {
        // Words of the line, cut at the characters that end a path in Markdown.
        for word in line.split(|c: char| c.is_whitespace() || "`()[]<>,;\"'".contains(c)) {
            let word = word.trim_end_matches([':', '.']);
            if !REPO_FOLDERS.iter().any(|f| word.starts_with(f)) || word.contains('*') {
                continue;
            }
            named += 1;
            if !repo().join(word).exists() {
                missing.push(format!("README.md:{}: {word}", i + 1));
            }
        }
    }
    assert!(
        missing.is_empty(),
        "named but not shipped:\n{}",
        missing.join("\n")
    );
    assert!(
        named > 0,
        "the README names no repository path: is the scan still working?"
    );
}

#[test]
fn readme_commands_are_planned_as_documented() {
    let block = Block {
        lang: "sh".into(),
        line: 10,
        text: "# a comment\ncargo run --release -- generate --preset pretrain --out c   # note\n\
               cargo test --workspace\nbindsim generate --preset eval --samples 3000 \\\n    \
               --out /shared/eval\nbindsim train --stage 1 --data q --out r\n"
            .into(),
    };
    let planned: Vec<(usize, Plan)> = commands(&block)
        .into_iter()
        .map(|(line, c)| (line, plan(&c)))
        .collect();
    assert_eq!(
        planned,
        [
            (
                11,
                Plan::Run("bindsim generate --preset pretrain --out c --samples 120".into())
            ),
            (
                12,
                Plan::Skip("builds or tests this checkout, which is what runs this test")
            ),
            (
                13,
                Plan::Run("bindsim generate --preset eval --samples 120 --out shared/eval".into())
            ),
            (
                15,
                Plan::Run("bindsim train --stage 1 --data q --out r --steps 2 --batch 4".into())
            ),
        ]
    );
}
