//! Command-line flags. Parsed into raw values here; each command validates them and builds
//! the typed configuration of the crate it calls.

use clap::{Args, Parser, Subcommand};
use sim::field::FieldError;
use std::path::PathBuf;

/// bindsim: simulation-backed dataset generator and closed-loop SLAM testbed for cross-modal
/// sensor translation (LiDAR-BIND-T).
#[derive(Debug, Parser)]
#[command(name = "bindsim", version, about, long_about = None, propagate_version = true)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Generate a corpus: MCAP shards + manifest (deterministic, resumable, shardable).
    Generate(GenerateArgs),
    /// Show what a corpus holds and verify every shard against its manifest.
    Inspect(InspectArgs),
    /// List, describe and draw worlds.
    Worlds {
        #[command(subcommand)]
        command: WorldsCommand,
    },
    /// Run the scan-matching SLAM on a corpus, a CARMEN log or a world; report APE and IoU.
    Slam(SlamArgs),
    /// Compare predicted and reference heatmap sequences: PSNR, peak distance, FVMD (JSON).
    Metrics(MetricsArgs),
    /// Export a corpus for training elsewhere: per shard a safetensors file of u8 heatmaps,
    /// poses, times, sequence ids and pairing, with a JSON index.
    Export(ExportArgs),
    /// APE of any trajectory against a reference (TUM files), with evo's conventions (JSON).
    Ape(ApeArgs),
    /// IoU of any ROS map (map.yaml + image) with a world's surfaces or another map (JSON).
    MapIou(MapIouArgs),
    /// Run every scenario of a folder, print a table, write JUnit XML; exit 1 on a regression.
    Regress(RegressArgs),
    /// Train a LiDAR-BIND-T stage (1 L2L, 2 R2L/S2L, 3 temporal fusion) or the U-Net baseline.
    Train(TrainArgs),
    /// Translate radar/sonar heatmaps into LiDAR heatmaps with trained runs; writes a corpus.
    Predict(PredictArgs),
    /// Reproduce the paper's Table II end to end: corpora, every training, predictions of the
    /// eval worlds, SLAM with and without odometry; cached and resumable.
    Reproduce(ReproduceArgs),
    /// Robustness under injected faults: every fault × severity × seed through the SLAM, with
    /// a report (JSON, Markdown, HTML) and degradation curves; cached, resumable, shardable.
    Stress(StressArgs),
    /// The sensor faults bindsim injects (`--faults` on `slam`), with units and severities.
    Faults {
        #[command(subcommand)]
        command: FaultsCommand,
    },
    /// Benchmarks that report throughput and memory.
    Bench {
        #[command(subcommand)]
        command: BenchCommand,
    },
    /// Feed every file reader seeded mutations of real inputs (worlds, scenarios, logs, maps,
    /// corpora, checkpoints); report panics, hangs and memory. Exit 1 on a finding.
    Fuzz(FuzzArgs),
}

#[derive(Debug, Args)]
#[command(group(clap::ArgGroup::new("source").required(true).args(["preset", "world"])))]
pub struct GenerateArgs {
    /// Corpus preset: pretrain, quick, paired, paired-radar, paired-sonar, quick-paired, eval.
    #[arg(long, value_name = "NAME")]
    pub preset: Option<String>,
    /// One world instead of a preset: a shipped name, procedural:KIND:SEED, a TOML file, or a
    /// map_server map.yaml.
    #[arg(long, value_name = "FILE_OR_NAME")]
    pub world: Option<String>,
    /// Output folder (created if missing; a rerun resumes it).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Root seed of everything random.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Worker threads (default: all cores).
    #[arg(long, value_name = "N")]
    pub threads: Option<usize>,
    /// Make only shards with index ≡ K (mod N): this job's index (with --of).
    #[arg(long, value_name = "K", requires = "of")]
    pub shard: Option<u64>,
    /// Number of jobs the corpus is split across (with --shard).
    #[arg(long, value_name = "N", requires = "shard")]
    pub of: Option<u64>,
    /// Cap the corpus at N samples (the last sequence is cut short); for presets that run
    /// each sequence to the end of its route (eval, --world), cap every sequence at N.
    #[arg(long, value_name = "N")]
    pub samples: Option<u64>,
    /// TOML overrides of the grid, LiDAR and simulator settings (tables grid, lidar, sim).
    #[arg(long, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
    /// Faults injected inside the measurements (radar.*, sonar.*, lidar.glass), recorded per
    /// frame on /faults/lidar, /faults/radar, /faults/sonar: `radar.interference=3,sonar.wind=2`,
    /// or `FILE.toml[:SCENARIO]` (`bindsim faults list`).
    #[arg(long, value_name = "SPEC")]
    pub faults: Option<String>,
    /// Also write the corpus as a ROS 2 bag: `ros2` puts a rosbag2 folder (MCAP, CDR; as
    /// `export --to ros2`) at DIR/ros2 once the corpus is complete; `mcap` (the default)
    /// writes the corpus alone.
    #[arg(long, value_name = "mcap|ros2", default_value = "mcap")]
    pub format: String,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

#[derive(Debug, Args)]
pub struct SlamArgs {
    /// A corpus folder, a CARMEN log (.clf, .log, .log.gz), or a world (shipped name,
    /// procedural:KIND:SEED, a TOML file or a map_server map.yaml) to simulate on the fly.
    #[arg(long, value_name = "CORPUS_OR_LOG")]
    pub input: String,
    /// Output folder: trajectory.tum, ground_truth.tum, map.pgm/.yaml/.png, report.json.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Scans from: lidar, lidar-heatmap, radar, sonar, or a heatmap topic (/predicted/heatmap).
    #[arg(long, default_value = "lidar")]
    pub source: String,
    /// Odometry reliance: none (scan matching only), weighted, full.
    #[arg(long, default_value = "none")]
    pub odometry: String,
    /// Sequence of a corpus to run.
    #[arg(long, default_value_t = 0)]
    pub sequence: u64,
    /// Reference for a CARMEN log: `log` (its scan poses, for corrected logs) or a TUM file.
    #[arg(long, value_name = "log|FILE.tum")]
    pub reference: Option<String>,
    /// Seed of a simulated world's drive, and of the faults' draws.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// No loop closure (local SLAM only).
    #[arg(long)]
    pub no_loop_closure: bool,
    /// Also write the run over time as a Rerun recording (scans, poses, map, both
    /// trajectories); open it with a Rerun viewer 0.36.
    #[arg(long, value_name = "FILE.rrd")]
    pub rerun: Option<PathBuf>,
    /// Sets one SLAM setting (report.json's `options`, docs/slam.md), after the other flags;
    /// repeatable: `--set resolution_m=0.1 --set sparse.registration.prior_weight=3`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Sensor faults on the input, seeded by `--seed` (`bindsim faults list`):
    /// `lidar.dropout=3,odometry.slip=2@bursts:0.5`, or `FILE.toml[:SCENARIO]`. Writes
    /// `DIR/faults.json`: what each fault touched, scan by scan.
    #[arg(long, value_name = "SPEC")]
    pub faults: Option<String>,
}

#[derive(Debug, Args)]
pub struct ExportArgs {
    /// The format: safetensors, npz (numpy's `savez`), or ros2 (a rosbag2 folder: MCAP, CDR).
    #[arg(long = "to", value_name = "safetensors|npz|ros2")]
    pub to: String,
    /// The corpus.
    #[arg(value_name = "CORPUS")]
    pub corpus: PathBuf,
    /// Output folder (created; a rerun replaces what it wrote).
    #[arg(value_name = "OUT")]
    pub out: PathBuf,
    /// Worker threads (default: every core).
    #[arg(long)]
    pub threads: Option<usize>,
}

#[derive(Debug, Args)]
pub struct ApeArgs {
    /// The reference trajectory (TUM: stamp x y z qx qy qz qw).
    #[arg(long = "ref", value_name = "FILE.tum")]
    pub reference: PathBuf,
    /// The estimated trajectory (TUM).
    #[arg(long = "est", value_name = "FILE.tum")]
    pub estimate: PathBuf,
    /// Alignment before the errors: none (evo_ape's default), se2 (evo's --align), se2-scale
    /// (evo's --align --correct_scale).
    #[arg(long, default_value = "se2", value_name = "none|se2|se2-scale")]
    pub align: String,
    /// Largest time difference of an associated pair, seconds (evo's --t_max_diff).
    #[arg(long, default_value_t = 0.01, value_name = "S")]
    pub t_max_diff: f64,
}

#[derive(Debug, Args)]
#[command(group(clap::ArgGroup::new("against").required(true).args(["world", "reference"])))]
pub struct MapIouArgs {
    /// The map to score: a ROS map_server YAML and the image it names.
    #[arg(long, value_name = "MAP.yaml")]
    pub map: PathBuf,
    /// Score it against this world's static surfaces seen from its own route (a shipped name,
    /// procedural:KIND:SEED, or a world file).
    #[arg(long, value_name = "WORLD")]
    pub world: Option<String>,
    /// Score it against another ROS map.
    #[arg(long = "ref", value_name = "MAP.yaml")]
    pub reference: Option<PathBuf>,
    /// Where the map's frame sits in the reference's, `X,Y,DEG` (default: the world's start
    /// pose, where a SLAM's map frame begins; with --ref, the same frame). The IoU is the best
    /// within ±2° and ±0.25 m of it.
    #[arg(long, value_name = "X,Y,DEG", allow_hyphen_values = true)]
    pub initial: Option<String>,
    /// With --world: see its surfaces from the poses of this trajectory (TUM, every half
    /// second; e.g. the run's ground truth) instead of from the world's own route.
    #[arg(long, value_name = "FILE.tum")]
    pub route: Option<PathBuf>,
    /// Seed of the world's drive (worlds with moving actors or exploration).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

#[derive(Debug, Args)]
pub struct MetricsArgs {
    /// Corpus holding the predicted heatmaps.
    #[arg(long, value_name = "DIR")]
    pub pred: PathBuf,
    /// Corpus holding the reference heatmaps.
    #[arg(long = "ref", value_name = "DIR")]
    pub reference: PathBuf,
    /// Topic of the predictions (default: /predicted/heatmap if present, else /lidar/heatmap).
    #[arg(long, value_name = "TOPIC")]
    pub pred_topic: Option<String>,
    /// Topic of the reference.
    #[arg(long, value_name = "TOPIC", default_value = "/lidar/heatmap")]
    pub ref_topic: String,
    /// Sequence compared (the same index in both corpora).
    #[arg(long, default_value_t = 0)]
    pub sequence: u64,
}

#[derive(Debug, Args)]
pub struct RegressArgs {
    /// Folder of scenario files (*.toml).
    pub dir: PathBuf,
    /// Write a JUnit XML report here.
    #[arg(long, value_name = "FILE")]
    pub junit: Option<PathBuf>,
    /// Keep each scenario's SLAM outputs under this folder.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Scenarios run at once (default: one per core); the table keeps the scenario order.
    #[arg(long, value_name = "N")]
    pub jobs: Option<usize>,
}

#[derive(Debug, Args)]
pub struct StressArgs {
    /// A world (shipped name, procedural:KIND:SEED, TOML file, map.yaml) driven once per seed, or a
    /// corpus folder or CARMEN log (with --reference), the same scans under every seed.
    #[arg(
        long,
        alias = "world",
        value_name = "WORLD_CORPUS_OR_LOG",
        required_unless_present = "scenarios",
        conflicts_with = "scenarios"
    )]
    pub input: Option<String>,
    /// A folder of regression scenarios instead: each one's world, source and odometry mode
    /// swept alike, into DIR/SCENARIO/, with DIR/index.md summarising them.
    #[arg(long, value_name = "DIR")]
    pub scenarios: Option<PathBuf>,
    /// Scans from: lidar, lidar-heatmap, radar, sonar, or a heatmap topic.
    #[arg(long, default_value = "lidar")]
    pub source: String,
    /// Odometry reliance: none, weighted, full.
    #[arg(long, default_value = "none")]
    pub odometry: String,
    /// A CARMEN log's reference: `log` or a TUM file.
    #[arg(long, value_name = "log|FILE.tum")]
    pub reference: Option<String>,
    /// `all`, or fault names separated by commas (`bindsim faults list`); `LAYER.*` names every
    /// fault of a layer (`radar.*`).
    #[arg(long, default_value = "all")]
    pub faults: String,
    /// Severities: `1..5`, or a list such as `1,3,5`.
    #[arg(long, default_value = "1..5")]
    pub severities: String,
    /// Seeds 0..N (each a drive through a world, and the faults' draws).
    #[arg(long, default_value_t = 3)]
    pub seeds: u64,
    /// Runs at once (default: one per core).
    #[arg(long, value_name = "N")]
    pub jobs: Option<usize>,
    /// Another stress run's report.json: adds CE, relative CE and their means against it.
    #[arg(long, value_name = "REPORT.json")]
    pub baseline: Option<PathBuf>,
    /// Output folder: report.json, report.md, report.html, curves.png, runs/ (a rerun resumes).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// This process's share of the runs: runs with index ≡ K (mod N); with --of.
    #[arg(long, value_name = "K", requires = "of")]
    pub shard: Option<usize>,
    /// Number of shards.
    #[arg(long, value_name = "N", requires = "shard")]
    pub of: Option<usize>,
    /// Trained run folders: the SLAM reads the model's LiDAR heatmaps translated from the
    /// --source sensor (from radar and sonar with --fusion), and the report adds the model's
    /// cosine and anomaly flags per fault. Needs a world.
    #[arg(long, value_name = "RUN", num_args = 1..)]
    pub model: Vec<PathBuf>,
    /// With --model: apply each source's temporal module (stage-3 runs).
    #[arg(long, requires = "model")]
    pub temporal: bool,
    /// With --model: translate radar and sonar and fuse them, flagging anomalous ones.
    #[arg(long, requires = "model")]
    pub fusion: bool,
    /// With --model --fusion: angle beyond which a modality's embedding is flagged, degrees.
    #[arg(long, default_value_t = model::fusion::DEFAULT_ANOMALY_DEG)]
    pub anomaly_deg: f64,
    /// With --model: compute device.
    #[arg(long, default_value = "cpu")]
    pub device: String,
}

#[derive(Debug, Args)]
pub struct FuzzArgs {
    /// Stop after N inputs in all (the targets take turns).
    #[arg(long, value_name = "N")]
    pub inputs: Option<u64>,
    /// Stop after S seconds.
    #[arg(long, value_name = "S")]
    pub seconds: Option<f64>,
    /// Only these targets (repeatable): world, scenario, config, faults, carmen, tum,
    /// map-yaml, image, manifest, shard, checkpoint, weights.
    #[arg(long, value_name = "NAME")]
    pub target: Vec<String>,
    /// Seed of the mutations: input K of a target is the same for the same seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Run input K of the one --target alone, as a command would (a panic shows as one).
    #[arg(long, value_name = "K")]
    pub replay: Option<u64>,
    /// Folder to write each finding's input into.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Folder of the real CARMEN and TUM files whose heads join the seeds (default:
    /// ../shared/data/real where it exists).
    #[arg(long, value_name = "DIR")]
    pub real: Option<PathBuf>,
    /// An input running longer than this is a hang, seconds.
    #[arg(long, value_name = "S", default_value_t = 5.0)]
    pub hang_s: f64,
    /// Resident memory above this is a finding, MiB.
    #[arg(long, value_name = "MIB", default_value_t = 2048)]
    pub max_rss_mib: u64,
}

#[derive(Debug, Args)]
pub struct InspectArgs {
    /// The corpus folder.
    pub dir: PathBuf,
    /// Worker threads for verification (default: all cores).
    #[arg(long, value_name = "N")]
    pub threads: Option<usize>,
    /// Print the report as JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Also draw consecutive samples (LiDAR | radar | sonar, ground truth in red) to a PNG.
    #[arg(long, value_name = "FILE.png")]
    pub png: Option<PathBuf>,
    /// First sample drawn (index into the corpus).
    #[arg(long, value_name = "K", default_value_t = 0, requires = "png")]
    pub from: u64,
    /// Number of samples drawn.
    #[arg(long, value_name = "N", default_value_t = 6, requires = "png")]
    pub rows: usize,
}

#[derive(Debug, Subcommand)]
pub enum FaultsCommand {
    /// Every fault: its parameter and unit, the parameter at severities 1–5, its default time
    /// process and its source.
    List {
        /// Print the catalogue as JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Debug, Subcommand)]
pub enum WorldsCommand {
    /// List the shipped worlds and the procedural generators.
    List,
    /// Describe a world: geometry, materials, actors, the robot's task.
    Show {
        /// Shipped name, procedural:KIND:SEED, a TOML file, or a map_server map.yaml.
        name: String,
        /// Print the world's TOML source instead (shipped worlds and files).
        #[arg(long)]
        toml: bool,
    },
    /// Draw a world and the path the robot drives through it.
    Render {
        /// Shipped name, procedural:KIND:SEED, a TOML file, or a map_server map.yaml.
        name: String,
        /// Output PNG.
        #[arg(long, value_name = "FILE.png")]
        out: PathBuf,
        /// Resolution, pixels per metre.
        #[arg(long, default_value_t = 60.0, allow_negative_numbers = true)]
        px_per_m: f64,
        /// Seed of the drive (slip, exploration).
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
}

#[derive(Debug, Args)]
#[command(group(clap::ArgGroup::new("what").required(true).args(["stage", "baseline"])))]
pub struct TrainArgs {
    /// Stage: 1 (L2L), 2 (R2L/S2L against the frozen LiDAR encoder), 3 (temporal fusion).
    #[arg(long, value_name = "1|2|3")]
    pub stage: Option<u8>,
    /// Train a baseline instead of a stage: unet (R2L-/S2L-BASELINE).
    #[arg(long, value_name = "unet")]
    pub baseline: Option<String>,
    /// Training corpus folder.
    #[arg(long, value_name = "CORPUS")]
    pub data: PathBuf,
    /// Run folder (checkpoint, metrics.csv); an unfinished run there is resumed.
    #[arg(long, value_name = "RUN")]
    pub out: PathBuf,
    /// Modality translated (stages 2, 3, baseline).
    #[arg(long, value_name = "radar|sonar")]
    pub modality: Option<String>,
    /// Run to start from: the stage-1 run for stage 2, the stage-2 run for stage 3.
    #[arg(long, value_name = "RUN")]
    pub from: Option<PathBuf>,
    /// quick: 64x64 corpora cut to a few thousand samples, minutes on a CPU; full: the paper's.
    #[arg(long, default_value = "quick")]
    pub scale: String,
    /// Compute device (cuda and wgpu need the matching cargo feature).
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Variants, comma-separated or repeated (see `--variant help`).
    #[arg(long, value_name = "NAME", value_delimiter = ',')]
    pub variant: Vec<String>,
    /// Optimiser steps (default: the scale's).
    #[arg(long, value_name = "N")]
    pub steps: Option<usize>,
    /// Windows per batch (default: the scale's).
    #[arg(long, value_name = "N")]
    pub batch: Option<usize>,
    /// Seed of initialisation and batch sampling.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Sets one field of the run's configuration (checkpoint.json's `config`), after the other
    /// flags; repeatable: `--set schedule=cosine --set weights.alignment=1 --set
    /// max_samples=null`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

#[derive(Debug, Args)]
pub struct ReproduceArgs {
    /// smoke (a minute, for tests), quick (the README's quick pipeline), standard (a 2-core
    /// CPU in about two hours), full (the paper's scale, for a GPU).
    #[arg(long, default_value = "quick")]
    pub scale: String,
    /// The run folder (rerunning with the same folder resumes).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Which tables: main (Table II), ablations, all.
    #[arg(long, default_value = "main")]
    pub tables: String,
    /// Training and inference device.
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Root seed of the corpora and trainings.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Do only the steps whose index is K modulo N (machines sharing the run folder).
    #[arg(long, value_name = "K")]
    pub shard: Option<usize>,
    /// Number of shards.
    #[arg(long, value_name = "N")]
    pub of: Option<usize>,
}

#[derive(Debug, Args)]
pub struct PredictArgs {
    /// Trained run folders (one per source; stage-3 runs with --temporal).
    #[arg(long, value_name = "RUN", num_args = 1.., required = true)]
    pub model: Vec<PathBuf>,
    /// Input corpus.
    #[arg(long, value_name = "CORPUS")]
    pub data: PathBuf,
    /// Output corpus folder (topic /predicted/heatmap, plus embeddings.csv and predict.json).
    #[arg(long, value_name = "CORPUS")]
    pub out: PathBuf,
    /// Source modalities, comma-separated: radar, sonar (lidar: the L2L reconstruction).
    #[arg(long, value_delimiter = ',', default_value = "radar")]
    pub sources: Vec<String>,
    /// Fuse the last N latents with each source's temporal module (stage-3 runs).
    #[arg(long)]
    pub temporal: bool,
    /// Fuse several sources by adding normalised embeddings, dropping anomalous ones.
    #[arg(long)]
    pub fusion: bool,
    /// Angle beyond which a modality's embedding is flagged anomalous, degrees.
    #[arg(long, default_value_t = model::fusion::DEFAULT_ANOMALY_DEG)]
    pub anomaly_deg: f64,
    /// Only sequences of this split (train, val, eval).
    #[arg(long)]
    pub split: Option<String>,
    /// Compute device.
    #[arg(long, default_value = "cpu")]
    pub device: String,
}

#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Time training: samples/s of every stage and network on a generated quick corpus.
    Train {
        /// Optimiser steps timed per network (after one warm-up step).
        #[arg(long, default_value_t = 5)]
        steps: usize,
        /// Compute device.
        #[arg(long, default_value = "cpu")]
        device: String,
        /// Another `bindsim` binary (an older build) to time side by side: each round runs its
        /// `bench train`, then this one's.
        #[arg(long, value_name = "BINARY")]
        against: Option<PathBuf>,
        /// Rounds; the table gives each network's median.
        #[arg(long, default_value_t = 1, value_name = "N")]
        rounds: usize,
    },
    /// Time the SLAM: local SLAM (scan matching and submaps) and with loop closure, over the
    /// whole run and each half of it, and peak memory.
    Slam {
        /// What the SLAM runs on, as `bindsim slam --input`: a world whose drive is recorded
        /// first (its raw LiDAR) or a log.
        #[arg(long, alias = "world", default_value = "lab")]
        input: String,
        /// Odometry mode: none, weighted or full.
        #[arg(long, default_value = "none")]
        odometry: String,
        /// Faults to inject, as `bindsim slam --faults` (e.g. odometry.noise=3).
        #[arg(long, value_name = "SPEC")]
        faults: Option<String>,
        /// Seed of the faults and of a world's drive.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Drive the scans this many times, every other pass backwards (a long run over a
        /// map that does not grow: the second half should run as fast as the first).
        #[arg(long, default_value_t = 1, value_name = "N")]
        passes: usize,
        /// A SLAM setting, as `bindsim slam --set` (repeatable).
        #[arg(long, value_name = "FIELD=VALUE")]
        set: Vec<String>,
        /// A log's reference, as `bindsim slam --reference` (`log` or a TUM file): the APE
        /// of every configuration over all passes is reported beside its speed (a world's
        /// drive has its ground truth).
        #[arg(long, value_name = "log|FILE.tum")]
        reference: Option<String>,
    },
    /// Time each sensor model alone on one core: frames/s and rays/s per sensor.
    Sensors {
        /// World to drive through (shipped name, procedural:KIND:SEED, a TOML file or a
        /// map.yaml).
        #[arg(long, default_value = "lab")]
        world: String,
        /// Frames per sensor.
        #[arg(long, default_value_t = 300)]
        frames: usize,
        /// Instead of `--world`: time each sensor in a world of N random walls and in one of
        /// 100 at the same density, and print the ratio (how the cost grows with the world).
        #[arg(long, value_name = "N", conflicts_with = "world")]
        walls: Option<usize>,
    },
    /// Time corpus generation: samples/s, rays/s, MB/s, peak RSS.
    Generate {
        /// Preset to generate.
        #[arg(long, default_value = "pretrain")]
        preset: String,
        /// Worker threads (default: all cores).
        #[arg(long, value_name = "N")]
        threads: Option<usize>,
        /// Cap the corpus at N samples.
        #[arg(long, value_name = "N")]
        samples: Option<u64>,
        /// Where to write (default: a temporary folder, deleted afterwards).
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// Root seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Time `export --to safetensors` of a corpus into a temporary folder: MB/s written,
    /// frames/s, peak RSS.
    Export {
        /// The corpus to export.
        #[arg(long, value_name = "CORPUS")]
        data: PathBuf,
        /// Worker threads (default: all cores).
        #[arg(long, value_name = "N")]
        threads: Option<usize>,
    },
}

/// The flag that sets a library field: the command line's one map from the libraries' field
/// names to its flags, for error messages.
fn flag_of(field: &str) -> Option<&'static str> {
    Some(match field {
        "samples" => "--samples",
        "shard" => "--shard/--of",
        "out" => "--out",
        "preset" => "--preset",
        "modality" => "--modality",
        "batch" => "--batch",
        "steps" => "--steps",
        "variant" => "--variant",
        "device" => "--device",
        "scale" => "--scale",
        "tables" => "--tables",
        "models" => "--model",
        "sources" => "--sources",
        "fusion" => "--fusion",
        _ => return None,
    })
}

/// The library setting an error is about, wherever it sits in the chain.
fn field_error(e: &anyhow::Error) -> Option<&FieldError> {
    use model::predict::PredictError;
    use model::train::TrainError;
    use sensors::corpus::CorpusError;
    use slam_harness::io::input::InputError;
    fn of_corpus(c: &CorpusError) -> Option<&FieldError> {
        match c {
            CorpusError::Field(f) => Some(f),
            _ => None,
        }
    }
    e.chain().find_map(|c| {
        c.downcast_ref::<FieldError>()
            .or_else(|| of_corpus(c.downcast_ref::<CorpusError>()?))
            .or_else(|| match c.downcast_ref::<InputError>()? {
                InputError::Simulate(corpus) => of_corpus(corpus),
                _ => None,
            })
            .or_else(|| match c.downcast_ref::<TrainError>()? {
                TrainError::Field(f) => Some(f),
                _ => None,
            })
            .or_else(|| match c.downcast_ref::<PredictError>()? {
                PredictError::Field(f) => Some(f),
                _ => None,
            })
            .or_else(|| match c.downcast_ref::<reproduce::ReproduceError>()? {
                reproduce::ReproduceError::Field(f) => Some(f),
                _ => None,
            })
    })
}

/// An error as one line for a person: the chain of causes, a library field named by the flag
/// that sets it.
pub fn worded(e: &anyhow::Error) -> String {
    let text = format!("{e:#}");
    match field_error(e).and_then(|f| Some((f, flag_of(&f.field)?))) {
        Some((f, flag)) => text.replacen(&f.to_string(), &format!("{flag}: {}", f.message), 1),
        None => text,
    }
}
