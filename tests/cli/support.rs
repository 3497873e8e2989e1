//! Helpers shared by the end-to-end tests.

use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Output};

pub fn bindsim() -> Command {
    Command::new(env!("CARGO_BIN_EXE_bindsim"))
}

pub fn run(args: &[&str]) -> Output {
    bindsim().args(args).output().expect("bindsim runs")
}

pub fn ok(args: &[&str]) -> Output {
    let out = run(args);
    assert!(
        out.status.success(),
        "bindsim {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

pub fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// SHA-256 of every shard and record file, by name.
pub fn shard_hashes(dir: &Path) -> BTreeMap<String, String> {
    let mut map = BTreeMap::new();
    for entry in std::fs::read_dir(dir).expect("corpus folder") {
        let path = entry.expect("entry").path();
        let name = path
            .file_name()
            .expect("name")
            .to_string_lossy()
            .into_owned();
        if name.starts_with("shard-") {
            let bytes = std::fs::read(&path).expect("readable");
            let digest = Sha256::digest(&bytes);
            map.insert(name, digest.iter().map(|b| format!("{b:02x}")).collect());
        }
    }
    map
}

pub fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().expect("temp dir")
}

pub fn path_str(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}

pub fn generate(dir: &Path, extra: &[&str]) -> Output {
    generate_preset("quick", dir, extra)
}

pub fn generate_preset(preset: &str, dir: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "generate",
        "--preset",
        preset,
        "--out",
        path_str(dir),
        "--quiet",
    ];
    args.extend_from_slice(extra);
    ok(&args)
}

pub fn manifest_json(dir: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(dir.join("manifest.json")).expect("manifest"))
        .expect("json")
}

/// One line on stderr containing every `needle`, exit code 2.
pub fn one_line_error(out: &Output, needles: &[&str]) {
    let err = stderr(out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    for n in needles {
        assert!(err.contains(n), "{n:?} not in {err}");
    }
}

/// The real 2D laser logs beside the checkout (`../shared/data/real`), or `None` with a note
/// on stderr when they are absent (a clone of the repository on its own). With
/// `BINDSIM_REQUIRE_SHARED=1` (CI sets it) their absence fails the test instead.
pub fn shared_data() -> Option<std::path::PathBuf> {
    let real = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/real");
    if real.is_dir() {
        return Some(real);
    }
    assert!(
        std::env::var_os("BINDSIM_REQUIRE_SHARED").is_none(),
        "BINDSIM_REQUIRE_SHARED is set but {} is absent",
        real.display()
    );
    eprintln!("skipped: {} is absent (a clone on its own)", real.display());
    None
}
