//! `bindsim fuzz`: every reader of other people's files, fed mutations of real inputs.
//!
//! Each target is the function the commands call on a file's bytes, so what passes here is
//! what a user's file meets: `Ok`, or an error that becomes one line and exit code 2.

use crate::cli::FuzzArgs;
use anyhow::Context;
use fuzzing::{Budget, Finding, Format, Limits, Report, Target};
use model::Device;
use model::checkpoint::{self, Bind, CheckpointInfo, Parts};
use sensors::record::manifest::Manifest;
use sensors::record::reader::ShardReader;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Mutex;
use std::time::Duration;

use sensors::corpus::inspect::with_causes as shown;

/// Every target's name, in the order they take turns.
pub const TARGETS: &[&str] = &[
    "world",
    "scenario",
    "config",
    "faults",
    "carmen",
    "tum",
    "map-yaml",
    "image",
    "manifest",
    "shard",
    "checkpoint",
    "weights",
];

pub fn run(args: &FuzzArgs) -> anyhow::Result<ExitCode> {
    if args.inputs.is_none() && args.seconds.is_none() && args.replay.is_none() {
        anyhow::bail!("give --inputs N or --seconds S (or both: whichever comes first)");
    }
    if args.inputs == Some(0) || args.seconds.is_some_and(|s| s.is_nan() || s <= 0.0) {
        anyhow::bail!("--inputs and --seconds must be positive");
    }
    for name in &args.target {
        if !TARGETS.contains(&name.as_str()) {
            anyhow::bail!(
                "--target {name}: no such target (targets: {})",
                TARGETS.join(", ")
            );
        }
    }
    let seeds_dir = tempfile::tempdir().context("a folder for the seed corpus")?;
    let real = args.real.clone().or_else(default_real);
    let mut targets = targets(seeds_dir.path(), real.as_deref())?;
    if !args.target.is_empty() {
        targets.retain(|t| args.target.iter().any(|n| n == t.name));
    }
    let out = args.out.clone();
    if let Some(dir) = &out {
        std::fs::create_dir_all(dir).with_context(|| format!("{}", dir.display()))?;
    }
    if let Some(k) = args.replay {
        let [target] = targets.as_slice() else {
            anyhow::bail!("--replay needs exactly one --target");
        };
        let input = fuzzing::input(target, args.seed, k);
        if let Some(dir) = &out {
            let path = dir.join(format!("{}-{k}.bin", target.name));
            std::fs::write(&path, &input).with_context(|| format!("{}", path.display()))?;
        }
        // As a command would meet it: a panic goes to the usual hook.
        return Ok(match (target.check)(&input) {
            Ok(()) => {
                println!("{} input {k} ({} bytes): ok", target.name, input.len());
                ExitCode::SUCCESS
            }
            Err(e) => {
                println!(
                    "{} input {k} ({} bytes): error: {e}",
                    target.name,
                    input.len()
                );
                ExitCode::SUCCESS
            }
        });
    }
    let budget = Budget {
        inputs: args.inputs,
        seconds: args.seconds,
    };
    let limits = Limits {
        per_input: Duration::from_secs_f64(args.hang_s),
        rss_bytes: args.max_rss_mib << 20,
    };
    let on_stop = |f: &Finding| {
        let file = out.as_deref().map(|dir| save(dir, f));
        eprintln!("{}", finding_line(f, args.seed, file.as_deref()));
    };
    let report = fuzzing::run(&targets, budget, limits, args.seed, &on_stop);
    let mut files = Vec::new();
    for f in &report.findings {
        let file = out.as_deref().map(|dir| save(dir, f));
        eprintln!("{}", finding_line(f, args.seed, file.as_deref()));
        files.push(file);
    }
    println!(
        "{}",
        serde_json::to_string_pretty(&report_json(&report, &files))?
    );
    Ok(if report.findings.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

/// `../shared/data/real` beside the working folder, where the real logs live in CI.
fn default_real() -> Option<PathBuf> {
    let dir = PathBuf::from("../shared/data/real");
    dir.is_dir().then_some(dir)
}

/// Writes a finding's input into `dir`; its path, or why not.
fn save(dir: &Path, f: &Finding) -> PathBuf {
    let path = dir.join(format!("{}-{}-{}.bin", f.target, f.kind.name(), f.index));
    if let Err(e) = std::fs::write(&path, &f.input) {
        eprintln!("note: cannot write {}: {e}", path.display());
    }
    path
}

fn finding_line(f: &Finding, seed: u64, file: Option<&Path>) -> String {
    format!(
        "fuzz: {} on {} input {} ({} bytes; replay: --target {} --seed {seed} --replay {}){}: {}",
        f.kind.name(),
        f.target,
        f.index,
        f.input.len(),
        f.target,
        f.index,
        file.map(|p| format!(", saved to {}", p.display()))
            .unwrap_or_default(),
        f.message.replace('\n', " ")
    )
}

fn report_json(report: &Report, files: &[Option<PathBuf>]) -> serde_json::Value {
    let targets: serde_json::Map<String, serde_json::Value> = report
        .targets
        .iter()
        .map(|t| {
            (
                t.name.to_string(),
                serde_json::json!({
                    "inputs": t.inputs,
                    "ok": t.ok,
                    "errors": t.errors,
                    "seeds": t.seeds,
                    "seeds_ok": t.seeds_ok,
                    "slowest_ms": (t.slowest_s * 1e3 * 100.0).round() / 100.0,
                    "slowest_input": t.slowest_index,
                }),
            )
        })
        .collect();
    let findings: Vec<serde_json::Value> = report
        .findings
        .iter()
        .zip(files)
        .map(|(f, file)| {
            serde_json::json!({
                "target": f.target,
                "input": f.index,
                "kind": f.kind.name(),
                "message": f.message,
                "file": file.as_ref().map(|p| p.display().to_string()),
            })
        })
        .collect();
    serde_json::json!({
        "fuzz": {
            "seed": report.seed,
            "inputs": report.inputs,
            "wall_s": (report.wall_s * 100.0).round() / 100.0,
            "inputs_per_s": (report.inputs as f64 / report.wall_s.max(1e-9)).round(),
            "peak_rss_mib": report.peak_rss_bytes.map(|b| b >> 20),
            "panics": report.findings.iter().filter(|f| f.kind == fuzzing::FindingKind::Panic).count(),
            "targets": targets,
            "findings": findings,
        }
    })
}

fn text(bytes: &[u8]) -> Result<&str, String> {
    std::str::from_utf8(bytes).map_err(|e| format!("not UTF-8 text: {e}"))
}

/// A target whose reader takes UTF-8 text: as the file readers do, UTF-8 is checked first,
/// and an error reads as its causes on one line.
fn text_target<T, E: std::error::Error>(
    name: &'static str,
    seeds: Vec<Vec<u8>>,
    max_len: usize,
    parse: impl Fn(&str) -> Result<T, E> + Send + Sync + 'static,
) -> Target {
    Target {
        name,
        format: Format::Text,
        seeds,
        max_len,
        check: Box::new(move |d| parse(text(d)?).map(drop).map_err(|e| shown(&e))),
    }
}

/// The first `lines` lines of a file of `dir`, if it is there.
fn head(dir: Option<&Path>, file: &str, lines: usize) -> Option<Vec<u8>> {
    let text = std::fs::read_to_string(dir?.join(file)).ok()?;
    let mut out: String = text.lines().take(lines).collect::<Vec<_>>().join("\n");
    out.push('\n');
    Some(out.into_bytes())
}

/// A small CARMEN log in the formats the reader knows: parameters, odometry, old-style and
/// robot laser lines (CARMEN's `carmen_logfile` documentation).
const CARMEN_SEED: &str = "\
# CARMEN Logfile
PARAM robot_front_laser_max 50.0 nohost 0
ODOM 0.0 0.0 0.0 0.0 0.0 0.0 1000.000 host 0.0
FLASER 5 1.0 1.1 1.2 1.3 1.4 0.0 0.0 0.0 0.0 0.0 0.0 1000.010 host 0.01
ODOM 0.1 0.0 0.01 0.2 0.0 0.0 1000.100 host 0.1
ROBOTLASER1 0 -1.5708 3.1416 0.7854 50.0 0.01 0 5 1.0 1.1 1.2 1.3 1.4 0 0.1 0.0 0.01 0.1 0.0 0.01 0.2 0.0 0.0 0.0 0.0 1000.110 host 0.11
";

const TUM_SEED: &str = "\
# timestamp x y z qx qy qz qw
1000.000000000 0 0 0 0 0 0 1
1000.100000000 0.05 0.001 0 0 0 0.0049999 0.9999875
1000.200000000 0.10 0.003 0 0 0 0.0099998 0.99995
";

const MAP_YAML_SEED: &str = "image: map.pgm\nresolution: 0.05\norigin: [-15.7, -34.85, 0.0]\n\
negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\nmode: trinary\n";

/// The targets, their seeds made or read once: a small corpus and a checkpoint are written
/// into `seeds_dir`; the real logs' heads come from `real` when it is there.
fn targets(seeds_dir: &Path, real: Option<&Path>) -> anyhow::Result<Vec<Target>> {
    let mut out = Vec::new();

    let mut worlds: Vec<Vec<u8>> = sim::shipped::SHIPPED
        .iter()
        .map(|(_, t)| t.as_bytes().to_vec())
        .collect();
    for (_, fixture) in WORLD_FIXTURES {
        worlds.push(fixture.as_bytes().to_vec());
    }
    out.push(text_target("world", worlds, 1 << 16, |t| {
        sim::world_file::parse_world(t, "fuzz.toml")
    }));

    let scenarios = SCENARIOS.iter().map(|s| s.as_bytes().to_vec()).collect();
    out.push(text_target("scenario", scenarios, 1 << 14, |t| {
        slam_harness::eval::scenario::parse_scenario(t, Path::new("fuzz.toml"))
    }));

    out.push(Target {
        name: "config",
        format: Format::Text,
        seeds: vec![
            include_str!("../../configs/grid64.toml")
                .as_bytes()
                .to_vec(),
            b"[grid]\nazimuth_bins = 96\nrange_bins = 96\n[lidar]\nrange_sigma_m = 0.02\n\
              [sim.odometry]\nslip_sigma = 0.02\n"
                .to_vec(),
        ],
        max_len: 1 << 14,
        check: Box::new(|d| {
            let base = sensors::corpus::CorpusConfig::preset("quick", 0).map_err(|e| shown(&e))?;
            sensors::corpus::config_file::apply_config_text(base, text(d)?, "fuzz.toml")
                .map(drop)
                .map_err(|e| shown(&e))
        }),
    });

    out.push(Target {
        name: "faults",
        format: Format::Text,
        seeds: [
            "lidar.dropout=3,odometry.slip=2@bursts",
            "radar.interference=3,sonar.wind=2",
            "odometry.noise=3",
            "lidar.glass=2@bursts:0.5,radar.multipath=4",
        ]
        .iter()
        .map(|s| s.as_bytes().to_vec())
        .collect(),
        max_len: 1 << 10,
        check: Box::new(|d| {
            let spec = text(d)?;
            // A spec naming a file is read from disk: the fuzzer mutates specs, not files.
            if spec.contains(".toml") {
                return Ok(());
            }
            sensors::faults::FaultSpec::parse(spec)
                .map(drop)
                .map_err(|e| shown(&e))
        }),
    });

    let mut carmen = vec![CARMEN_SEED.as_bytes().to_vec()];
    carmen.extend(head(real, "mit-csail.clf", 200));
    out.push(text_target("carmen", carmen, 1 << 18, |t| {
        slam_harness::io::carmen::parse_carmen(t, "fuzz.log")
    }));

    let mut tum = vec![TUM_SEED.as_bytes().to_vec()];
    tum.extend(head(real, "mit-csail-gmapping-reference.tum", 200));
    out.push(text_target("tum", tum, 1 << 16, |t| {
        slam_harness::io::trajectory::Trajectory::parse_tum(t, "fuzz.tum")
    }));

    let yaml = vec![MAP_YAML_SEED.as_bytes().to_vec()];
    out.push(text_target("map-yaml", yaml, 1 << 12, |t| {
        sim::occupancy_map::map_server::parse_map_yaml(t, Path::new("map.yaml"))
    }));

    out.push(Target {
        name: "image",
        format: Format::Binary,
        seeds: image_seeds(),
        max_len: 1 << 16,
        check: Box::new(|d| {
            sim::occupancy_map::map_server::decode_grey_image(d, Path::new("map.pgm"))
                .map(drop)
                .map_err(|e| shown(&e))
        }),
    });

    let (manifest, shard) = corpus_seeds(seeds_dir)?;
    out.push(Target {
        name: "manifest",
        format: Format::Text,
        // Sealed as written, and unsealed so that most mutations reach the parser.
        seeds: vec![manifest.clone(), unsealed(&manifest)?],
        max_len: 1 << 16,
        check: Box::new(|d| {
            let text = std::str::from_utf8(d).map_err(|e| e.to_string())?;
            let text = sensors::record::seal::unseal(text)?;
            serde_json::from_str::<Manifest>(&text)
                .map(drop)
                .map_err(|e| e.to_string())
        }),
    });
    let manifest: Manifest = parse_manifest(&manifest)?;
    let grid = manifest.grid;
    out.push(Target {
        name: "shard",
        format: Format::Binary,
        seeds: vec![shard],
        max_len: 1 << 22,
        check: Box::new(move |d| read_shard(d, &grid)),
    });

    let (info, weights, model) = checkpoint_seeds(seeds_dir)?;
    let seeds = vec![unsealed(&info)?, info];
    out.push(text_target("checkpoint", seeds, 1 << 14, |t| {
        checkpoint::parse_info(t, Path::new("checkpoint.json"))
    }));
    let model = Mutex::new(model);
    out.push(Target {
        name: "weights",
        format: Format::Binary,
        seeds: vec![weights],
        max_len: 1 << 22,
        check: Box::new(move |d| {
            let mut model = model
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            checkpoint::load_weights(
                &mut model,
                d.to_vec(),
                checkpoint::CHECKPOINT_FORMAT,
                Path::new("model.safetensors"),
            )
            .map_err(|e| shown(&e))
        }),
    });
    Ok(out)
}

/// What the corpus readers do with a shard's bytes: the summary's counts and schemas, then
/// every message decoded by its schema.
fn read_shard(bytes: &[u8], grid: &sensors::grid::Grid) -> Result<(), String> {
    let reader = ShardReader::from_bytes(Path::new("shard.mcap"), bytes.to_vec());
    reader.topic_counts().map_err(|e| shown(&e))?;
    reader.topic_schemas().map_err(|e| shown(&e))?;
    reader.check_messages(grid).map(drop).map_err(|e| shown(&e))
}

/// A PGM in both encodings and a PNG, each a small room.
fn image_seeds() -> Vec<Vec<u8>> {
    let (w, h) = (12usize, 8usize);
    let grey = |x: usize, y: usize| {
        if x == 0 || y == 0 || x == w - 1 || y == h - 1 {
            0u8
        } else {
            254
        }
    };
    let mut p5 = format!("P5\n# seed\n{w} {h}\n255\n").into_bytes();
    let mut p2 = format!("P2\n{w} {h}\n255\n");
    for y in 0..h {
        for x in 0..w {
            p5.push(grey(x, y));
            p2.push_str(&format!("{} ", grey(x, y)));
        }
        p2.push('\n');
    }
    let mut seeds = vec![p5, p2.into_bytes()];
    if let Some(mut pixmap) = tiny_skia::Pixmap::new(w as u32, h as u32) {
        for (k, p) in pixmap.pixels_mut().iter_mut().enumerate() {
            let g = grey(k % w, k / w);
            *p = tiny_skia::PremultipliedColorU8::from_rgba(g, g, g, 255).unwrap_or(*p);
        }
        seeds.extend(pixmap.encode_png().ok());
    }
    seeds
}

/// A quick corpus of a few samples, written once: its manifest and its first shard.
fn corpus_seeds(dir: &Path) -> anyhow::Result<(Vec<u8>, Vec<u8>)> {
    let corpus = dir.join("corpus");
    let mut config = super::generate::config_from(Some("quick-paired"), None, 0, Some(6), None)?;
    // Faults, so that the shard holds fault records too.
    config.faults =
        sensors::faults::FaultSpec::parse("radar.interference=2,lidar.glass=2")?.to_string();
    let options = sensors::corpus::GenerateOptions {
        threads: 1,
        shard: None,
    };
    sensors::corpus::generate(&config, &corpus, &options, &|_| {})?;
    let manifest = std::fs::read(corpus.join("manifest.json"))?;
    let parsed = parse_manifest(&manifest)?;
    let first = parsed
        .shards
        .first()
        .context("the seed corpus has no shard")?;
    let shard = std::fs::read(corpus.join(&first.file))?;
    Ok((manifest, shard))
}

/// A small LiDAR run's manifest and weights, and a model of its shape to load them into.
fn checkpoint_seeds(dir: &Path) -> anyhow::Result<(Vec<u8>, Vec<u8>, Bind)> {
    let device = Device::flex();
    let parts = Parts {
        architecture: Some(model::nets::Architecture::Spatial),
        lidar: true,
        decoder: true,
        ..Parts::default()
    };
    let grid = sensors::grid::Grid::quick();
    let side = grid.range_bins as usize;
    let model = Bind::build(&parts, side, &device);
    let info = CheckpointInfo {
        format: checkpoint::CHECKPOINT_FORMAT.to_string(),
        config: model::config::TrainConfig::new(
            model::config::Stage::Lidar,
            None,
            model::config::Scale::Quick,
            1,
        ),
        grid,
        parts: parts.clone(),
        step: 7,
        finished: false,
        data: "corpus".into(),
        from: None,
        metrics: [("train_loss".to_string(), 0.5)].into(),
        weights_sha256: None,
        optimizer_sha256: None,
    };
    let run = dir.join("run");
    checkpoint::save(&run, &model, &info)?;
    let manifest = std::fs::read(run.join(checkpoint::CHECKPOINT_FILE))?;
    let weights = std::fs::read(run.join(checkpoint::WEIGHTS_FILE))?;
    Ok((manifest, weights, Bind::build(&parts, side, &device)))
}

/// The malformed worlds the tests use, as seeds: each is one edit from a valid world.
const WORLD_FIXTURES: &[(&str, &str)] = &[
    (
        "bad_toml",
        include_str!("../../tests/fixtures/worlds/bad_toml.toml"),
    ),
    (
        "missing_trajectory",
        include_str!("../../tests/fixtures/worlds/missing_trajectory.toml"),
    ),
    ("nan", include_str!("../../tests/fixtures/worlds/nan.toml")),
    (
        "negative_radius",
        include_str!("../../tests/fixtures/worlds/negative_radius.toml"),
    ),
    (
        "robot_in_wall",
        include_str!("../../tests/fixtures/worlds/robot_in_wall.toml"),
    ),
    (
        "self_intersecting_polygon",
        include_str!("../../tests/fixtures/worlds/self_intersecting_polygon.toml"),
    ),
    (
        "unknown_field",
        include_str!("../../tests/fixtures/worlds/unknown_field.toml"),
    ),
    (
        "unknown_material",
        include_str!("../../tests/fixtures/worlds/unknown_material.toml"),
    ),
];

/// The shipped regression scenarios that differ most: sources, odometry, faults, thresholds.
const SCENARIOS: &[&str] = &[
    include_str!("../../worlds/scenarios/flat-lidar-clock-offset-weighted.toml"),
    include_str!("../../worlds/scenarios/flat-lidar-full.toml"),
    include_str!("../../worlds/scenarios/flat-lidar-heatmap-none.toml"),
    include_str!("../../worlds/scenarios/hallway-lidar-none.toml"),
    include_str!("../../worlds/scenarios/lab-lidar-heatmap-weighted.toml"),
];

/// A manifest's bytes parsed, its seal checked.
fn parse_manifest(bytes: &[u8]) -> anyhow::Result<Manifest> {
    let text =
        sensors::record::seal::unseal(std::str::from_utf8(bytes)?).map_err(anyhow::Error::msg)?;
    Ok(serde_json::from_str(&text)?)
}

/// A sealed JSON file's bytes without the seal.
fn unsealed(bytes: &[u8]) -> anyhow::Result<Vec<u8>> {
    let text = std::str::from_utf8(bytes)?;
    let text = sensors::record::seal::unseal(text).map_err(anyhow::Error::msg)?;
    Ok(text.into_owned().into_bytes())
}
