//! Scenarios: a world, a drive, a sensor source, an odometry mode, and the thresholds a run
//! must meet — the unit of `bindsim regress`.
//!
//! ```toml
//! name = "loop-lidar-none"
//! description = "Two laps of the loop on raw LiDAR without odometry"
//! world = "loop"          # shipped name, procedural:KIND:SEED, or a file relative to this one
//! source = "lidar"        # lidar, lidar-heatmap, radar, sonar
//! odometry = "none"       # none, weighted, full
//! seed = 0                # optional; also seeds the faults' draws
//! faults = ["lidar.dropout=3", "odometry.slip=2@bursts:0.5"]  # optional (`bindsim faults list`)
//!
//! [thresholds]
//! ape_rmse_max_m = 0.03
//! map_iou_min = 0.5       # optional
//! ```
//!
//! Another SLAM instead of the built-in one (optional):
//!
//! ```toml
//! [slam]
//! command = "python3 {dir}/dead_reckoning.py {corpus} {out}/trajectory.tum"
//! timeout_s = 60                        # optional, default 600
//! trajectory = "{out}/trajectory.tum"   # optional: the TUM file it writes (robot base)
//! map = "{out}/map.yaml"                # optional: a ROS map it writes, scored by IoU
//! ```
//!
//! Placeholders: `{corpus}` (the scenario's drive, recorded as a bindsim corpus), `{bag}` (the
//! same drive as a ROS 2 bag, written only when used), `{out}` (the scenario's output
//! folder), `{dir}` (the folder of the scenario file), `{world}` (the world as the scenario
//! names it), each shell-quoted when substituted.

use crate::io::input::Source;
use crate::slam::OdometryMode;
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// A scenario, validated.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// The file it came from.
    pub file: PathBuf,
    /// Unique name.
    pub name: String,
    /// What it checks.
    pub description: String,
    /// The world spec (shipped name, procedural name or resolved path).
    pub world: String,
    /// Scan source.
    pub source: Source,
    /// Odometry mode.
    pub odometry: OdometryMode,
    /// Seed of the drive.
    pub seed: u64,
    /// Faults injected into the drive's scans, odometry and stamps (empty: none).
    pub faults: sensors::faults::FaultSpec,
    /// Largest acceptable APE RMSE, metres.
    pub ape_rmse_max_m: f64,
    /// Smallest acceptable map IoU, if checked.
    pub map_iou_min: Option<f64>,
    /// Another SLAM to run instead of the built-in one.
    pub external: Option<External>,
}

/// An external SLAM command of a scenario (module docs), placeholders unexpanded.
#[derive(Debug, Clone, PartialEq)]
pub struct External {
    /// The shell command.
    pub command: String,
    /// Longest run allowed, seconds.
    pub timeout_s: f64,
    /// The TUM trajectory it writes.
    pub trajectory: String,
    /// The ROS map it writes, if any.
    pub map: Option<String>,
}

/// The placeholders an external command may use.
pub const PLACEHOLDERS: [&str; 5] = ["corpus", "bag", "out", "dir", "world"];

impl External {
    /// `text` with every placeholder replaced by `value(name)` (the caller quotes).
    pub fn expand(text: &str, value: &dyn Fn(&str) -> String) -> String {
        let mut out = String::new();
        let mut rest = text;
        while let Some(open) = rest.find('{') {
            out.push_str(&rest[..open]);
            match rest[open..].find('}') {
                Some(close) => {
                    out.push_str(&value(&rest[open + 1..open + close]));
                    rest = &rest[open + close + 1..];
                }
                None => {
                    out.push_str(&rest[open..]);
                    rest = "";
                }
            }
        }
        out.push_str(rest);
        out
    }

    /// The first `{name}` of `text` that is not a placeholder.
    fn unknown_placeholder(text: &str) -> Option<String> {
        let found = std::cell::RefCell::new(None);
        External::expand(text, &|name| {
            let mut found = found.borrow_mut();
            if found.is_none() && !PLACEHOLDERS.contains(&name) {
                *found = Some(name.to_string());
            }
            String::new()
        });
        found.into_inner()
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Spec {
    name: String,
    #[serde(default)]
    description: String,
    world: String,
    source: String,
    odometry: String,
    #[serde(default)]
    seed: u64,
    #[serde(default)]
    faults: Vec<String>,
    thresholds: Thresholds,
    slam: Option<SlamSpec>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SlamSpec {
    command: String,
    timeout_s: Option<f64>,
    trajectory: Option<String>,
    map: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Thresholds {
    ape_rmse_max_m: f64,
    map_iou_min: Option<f64>,
}

/// A scenario file that cannot be used: `file:line: message`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{file}:{line}: {message}")]
pub struct ScenarioError {
    /// The file.
    pub file: String,
    /// 1-based line (0: the file as a whole).
    pub line: usize,
    /// What is wrong.
    pub message: String,
}

fn line_of(text: &str, key: &str) -> usize {
    text.lines()
        .position(|l| l.trim_start().starts_with(key))
        .map(|i| i + 1)
        .unwrap_or(0)
}

/// Parses a scenario; `path` names it and anchors relative world paths.
pub fn parse_scenario(text: &str, path: &Path) -> Result<Scenario, ScenarioError> {
    let file = path.display().to_string();
    let err = |line: usize, message: String| ScenarioError {
        file: file.clone(),
        line,
        message,
    };
    let spec: Spec = toml::from_str(text).map_err(|e| {
        let line = e
            .span()
            .map(|s| {
                text.as_bytes()[..s.start.min(text.len())]
                    .iter()
                    .filter(|&&b| b == b'\n')
                    .count()
                    + 1
            })
            .unwrap_or(0);
        err(line, e.message().trim().replace('\n', " "))
    })?;
    // The name names the scenario's output folder (`regress --out DIR/NAME`).
    sim::files::check_file_name(&spec.name)
        .map_err(|e| err(line_of(text, "name"), format!("name {e}")))?;
    let source: Source = spec
        .source
        .parse()
        .map_err(|e: sim::field::UnknownName| err(line_of(text, "source"), e.to_string()))?;
    let odometry: OdometryMode = spec
        .odometry
        .parse()
        .map_err(|e: sim::field::UnknownName| err(line_of(text, "odometry"), e.to_string()))?;
    let faults = sensors::faults::FaultSpec::parse(&spec.faults.join(","))
        .map_err(|e| err(line_of(text, "faults"), format!("faults: {e}")))?;
    let t = &spec.thresholds;
    if !(t.ape_rmse_max_m.is_finite() && t.ape_rmse_max_m > 0.0) {
        return Err(err(
            line_of(text, "ape_rmse_max_m"),
            format!("ape_rmse_max_m must be positive, got {}", t.ape_rmse_max_m),
        ));
    }
    if let Some(v) = t.map_iou_min
        && !(0.0..=1.0).contains(&v)
    {
        return Err(err(
            line_of(text, "map_iou_min"),
            format!("map_iou_min must be in [0, 1], got {v}"),
        ));
    }
    // A world that is neither shipped nor procedural is a file next to the scenario.
    let world =
        if sim::shipped::source(&spec.world).is_some() || spec.world.starts_with("procedural:") {
            spec.world.clone()
        } else {
            path.parent()
                .unwrap_or(Path::new("."))
                .join(&spec.world)
                .display()
                .to_string()
        };
    sim::world_file::load_world(&world).map_err(|e| err(line_of(text, "world"), e.to_string()))?;
    let external = match spec.slam {
        None => None,
        Some(slam) => {
            let timeout_s = slam.timeout_s.unwrap_or(600.0);
            if !(timeout_s.is_finite() && timeout_s > 0.0 && timeout_s <= 86_400.0) {
                return Err(err(
                    line_of(text, "timeout_s"),
                    format!("slam.timeout_s must be in (0, 86400], got {timeout_s}"),
                ));
            }
            let trajectory = slam
                .trajectory
                .unwrap_or_else(|| "{out}/trajectory.tum".into());
            for (key, value) in [
                ("command", Some(&slam.command)),
                ("trajectory", Some(&trajectory)),
                ("map", slam.map.as_ref()),
            ] {
                if let Some(name) = value.and_then(|v| External::unknown_placeholder(v)) {
                    let line = if key == "trajectory" && line_of(text, key) == 0 {
                        line_of(text, "[slam]")
                    } else {
                        line_of(text, key)
                    };
                    return Err(err(
                        line,
                        format!(
                            "slam.{key}: unknown placeholder {{{name}}} (known: {})",
                            PLACEHOLDERS.map(|p| format!("{{{p}}}")).join(", ")
                        ),
                    ));
                }
            }
            Some(External {
                command: slam.command,
                timeout_s,
                trajectory,
                map: slam.map,
            })
        }
    };
    Ok(Scenario {
        file: path.to_path_buf(),
        name: spec.name,
        description: spec.description,
        world,
        source,
        odometry,
        seed: spec.seed,
        faults,
        ape_rmse_max_m: t.ape_rmse_max_m,
        map_iou_min: t.map_iou_min,
        external,
    })
}

/// Reads every `*.toml` of `dir`, sorted by file name.
pub fn read_scenarios(dir: &Path) -> Result<Vec<Scenario>, ScenarioError> {
    let fail = |message: String| ScenarioError {
        file: dir.display().to_string(),
        line: 0,
        message,
    };
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| fail(format!("cannot read the folder: {e}")))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(fail("no *.toml scenario files".into()));
    }
    let mut out: Vec<Scenario> = Vec::new();
    for f in files {
        let text = sim::files::read_text(&f).map_err(|e| ScenarioError {
            file: f.display().to_string(),
            line: 0,
            message: format!("cannot read: {e}"),
        })?;
        let s = parse_scenario(&text, &f)?;
        if let Some(dup) = out.iter().find(|o| o.name == s.name) {
            return Err(ScenarioError {
                file: f.display().to_string(),
                line: line_of(&text, "name"),
                message: format!("name \"{}\" is also used by {}", s.name, dup.file.display()),
            });
        }
        out.push(s);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = "name = \"t\"\nworld = \"office\"\nsource = \"lidar\"\nodometry = \"none\"\n\n[thresholds]\nape_rmse_max_m = 0.03\n";

    #[test]
    fn a_scenario_parses() {
        let s = parse_scenario(GOOD, Path::new("s.toml")).expect("valid");
        assert_eq!(
            (s.world.as_str(), s.odometry, s.seed),
            ("office", OdometryMode::None, 0)
        );
        assert_eq!(s.map_iou_min, None);
        assert!(s.faults.is_empty());
        let s = parse_scenario(
            &GOOD.replace(
                "[thresholds]",
                "faults = [\"lidar.dropout=3\"]\n[thresholds]",
            ),
            Path::new("s.toml"),
        )
        .expect("valid");
        assert_eq!(s.faults.to_string(), "lidar.dropout=3");
    }

    #[test]
    fn malformed_scenarios_name_file_and_line() {
        let e = parse_scenario(
            &GOOD.replace("odometry = \"none\"", "odometry = \"some\""),
            Path::new("s.toml"),
        )
        .expect_err("mode");
        assert_eq!((e.line, e.file.as_str()), (4, "s.toml"));
        let e = parse_scenario(
            &GOOD.replace("ape_rmse_max_m = 0.03", "ape_rmse_max_m = -1"),
            Path::new("s.toml"),
        )
        .expect_err("threshold");
        assert_eq!(e.line, 7);
        let e = parse_scenario(
            &GOOD.replace("world = \"office\"", "world = \"nowhere.toml\""),
            Path::new("s.toml"),
        )
        .expect_err("world");
        assert_eq!(e.line, 2);
        let e = parse_scenario(
            &GOOD.replace(
                "[thresholds]",
                "faults = [\"lidar.dropuot=2\"]\n[thresholds]",
            ),
            Path::new("s.toml"),
        )
        .expect_err("fault");
        assert_eq!(e.line, 6);
        assert!(e.message.contains("unknown fault \"lidar.dropuot\""), "{e}");
        let e = parse_scenario(&format!("{GOOD}colour = 1\n"), Path::new("s.toml"))
            .expect_err("unknown");
        assert!(e.message.contains("colour"), "{e}");
        // A name that would put the scenario's outputs outside `--out`.
        for bad in ["../../x", "a/b", "..", ""] {
            let text = GOOD.replace("name = \"t\"", &format!("name = \"{bad}\""));
            let e = parse_scenario(&text, Path::new("s.toml")).expect_err(bad);
            assert_eq!(e.line, 1, "{bad}: {e}");
            assert!(e.message.contains("cannot name an output folder"), "{e}");
        }
    }
}
