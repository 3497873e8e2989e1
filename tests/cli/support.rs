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

/// Headless Chromium on the PATH, or `None` with a note on stderr. With
/// `BINDSIM_REQUIRE_CHROMIUM=1` (CI installs it and sets that) its absence fails the test.
pub fn chromium() -> Option<std::path::PathBuf> {
    let found = ["chromium", "chromium-browser", "google-chrome"]
        .iter()
        .find_map(|name| {
            let ok = Command::new(name)
                .arg("--version")
                .output()
                .is_ok_and(|o| o.status.success());
            ok.then(|| std::path::PathBuf::from(name))
        });
    if found.is_none() {
        assert!(
            std::env::var_os("BINDSIM_REQUIRE_CHROMIUM").is_none(),
            "BINDSIM_REQUIRE_CHROMIUM is set but no chromium is on the PATH"
        );
        eprintln!("skipped: no headless Chromium on the PATH");
    }
    found
}

/// `page` rendered by headless Chromium: the DOM it parsed, and a 1200 px wide screenshot.
pub fn render(chromium: &Path, page: &Path) -> (String, tiny_skia::Pixmap) {
    let url = format!("file://{}", page.canonicalize().expect("page").display());
    let dom = chromium_run(chromium, &["--dump-dom", &url]);
    let shot = page.with_extension("png");
    chromium_run(
        chromium,
        &[
            "--window-size=1200,1400",
            &format!("--screenshot={}", shot.display()),
            &url,
        ],
    );
    let png = std::fs::read(&shot).expect("screenshot");
    (
        String::from_utf8(dom.stdout).expect("utf8"),
        tiny_skia::Pixmap::decode_png(&png).expect("a PNG"),
    )
}

/// Headless Chromium with `args`, in a profile of its own (so runs beside each other share
/// no state). A browser that crashes is run once more: under the load of the whole suite
/// Chromium has crashed while the page was sound, and a second crash fails the test.
fn chromium_run(chromium: &Path, args: &[&str]) -> Output {
    let mut failures = Vec::new();
    for _ in 0..2 {
        let profile = tmp();
        let o = Command::new(chromium)
            .args([
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--hide-scrollbars",
                "--disable-dev-shm-usage",
            ])
            .arg(format!("--user-data-dir={}", profile.path().display()))
            .args(args)
            .output()
            .expect("chromium runs");
        if o.status.success() {
            return o;
        }
        failures.push(format!("{}: {}", o.status, stderr(&o)));
    }
    panic!(
        "chromium {args:?} failed twice:\n{}",
        failures.join("\n---\n")
    );
}

/// python3 run with `args` (a script and its arguments, or `-c` and code); it must succeed.
pub fn python(args: &[&dyn AsRef<std::ffi::OsStr>]) -> Output {
    let o = Command::new("python3")
        .args(args.iter().map(|a| a.as_ref()))
        .output()
        .expect("python3 runs");
    assert!(o.status.success(), "{}", stderr(&o));
    o
}

/// `bindsim inspect DIR --json`.
pub fn inspect_json(corpus: &Path) -> serde_json::Value {
    serde_json::from_slice(&ok(&["inspect", path_str(corpus), "--json"]).stdout).expect("json")
}

/// Whether python3 can import every module of `modules`; if not, a note on stderr, and with
/// `BINDSIM_REQUIRE_PYTHON=1` (CI sets it) a failed test instead.
pub fn python_has(modules: &[&str]) -> bool {
    let available = std::process::Command::new("python3")
        .args(["-c", &format!("import {}", modules.join(", "))])
        .output()
        .is_ok_and(|o| o.status.success());
    if !available {
        assert!(
            std::env::var_os("BINDSIM_REQUIRE_PYTHON").is_none(),
            "BINDSIM_REQUIRE_PYTHON is set but python3 cannot import {}",
            modules.join(", ")
        );
        eprintln!("skipped: python3 cannot import {}", modules.join(", "));
    }
    available
}
