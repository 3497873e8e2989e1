//! One SLAM run end to end: scans in; trajectory, map, metrics and files out.

use crate::eval::ape::{Ape, Rpe, ape, rpe};
use crate::eval::occupancy::{self, Iou};
use crate::io::input::Input;
use crate::io::trajectory::{Stamped, Trajectory};
use crate::slam::probability_grid::ProbabilityGrid;
use crate::slam::{Slam, SlamOptions, SlamResult};
use glam::DVec2;
use serde::Serialize;
use sim::Pose2;
use std::path::Path;
use std::time::Instant;

/// Pose pairs further apart in time than this are not associated, nanoseconds (evo's default
/// of 0.01 s).
pub const MAX_DT_NS: i64 = 10_000_000;

/// What a run measured.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// The input.
    pub input: String,
    /// The scan source.
    pub source: String,
    /// Every setting the SLAM ran with.
    pub options: SlamOptions,
    /// Scans processed.
    pub scans: usize,
    /// Scans per second of SLAM processing (one core).
    pub scans_per_s: f64,
    /// Nodes (scans inserted into submaps).
    pub nodes: usize,
    /// Submaps made.
    pub submaps: usize,
    /// Loop-closure constraints found.
    pub loop_closures: usize,
    /// APE of the estimate after SE(2) alignment, if the truth is known.
    pub ape: Option<Ape>,
    /// APE of the raw odometry, if both are known.
    pub ape_odometry: Option<Ape>,
    /// RPE per metre of path.
    pub rpe: Option<Rpe>,
    /// IoU of the map's occupied cells with the reference map, if the world is known.
    pub map_iou: Option<f64>,
    /// Notes.
    pub notes: Vec<String>,
}

/// Everything a run produced.
#[derive(Debug, Clone)]
pub struct Run {
    /// The measurements.
    pub report: Report,
    /// The estimated trajectory (robot base if the extrinsic is known, else sensor).
    pub estimate: Trajectory,
    /// The true trajectory in the same frame, if known.
    pub ground_truth: Option<Trajectory>,
    /// The SLAM's output.
    pub slam: SlamResult,
    /// Reference map points (world frame), if computed.
    pub reference_map: Vec<DVec2>,
    /// The map IoU alignment.
    pub map_alignment: Option<Iou>,
}

/// APE as every report gives it: poses within [`MAX_DT_NS`] associated, the estimate
/// aligned to the truth (SE(2)).
pub fn reported_ape(estimate: &Trajectory, truth: &Trajectory) -> Ape {
    ape(estimate, truth, MAX_DT_NS, true)
}

/// `t` (sensor poses) as robot base poses, given the mount.
pub fn to_base(t: &Trajectory, robot_from_sensor: Option<Pose2>) -> Trajectory {
    match robot_from_sensor {
        None => t.clone(),
        Some(r) => {
            let sensor_from_robot = r.inverse();
            Trajectory {
                poses: t
                    .poses
                    .iter()
                    .map(|s| Stamped {
                        t_ns: s.t_ns,
                        pose: s.pose * sensor_from_robot,
                    })
                    .collect(),
            }
        }
    }
}

/// The scans the SLAM takes, in stamp order as Cartographer's collator takes them (a sensor or
/// a log may deliver some after their successors), leaving out a scan whose every return
/// equals the one before's: a repeated reading (a driver re-sending its last scan), since a
/// real sensor's noise never repeats a scan to the last bit, moving or still, and matched it
/// would say the robot had not moved. With the counts of late and of repeated scans.
pub(crate) fn delivery_order(
    scans: &[crate::scan::Scan],
) -> (Vec<&crate::scan::Scan>, usize, usize) {
    let mut sorted: Vec<&crate::scan::Scan> = scans.iter().collect();
    let late = sorted.windows(2).filter(|w| w[1].t_ns < w[0].t_ns).count();
    sorted.sort_by_key(|s| s.t_ns);
    let mut kept: Vec<&crate::scan::Scan> = Vec::with_capacity(sorted.len());
    for s in sorted {
        if kept
            .last()
            .is_some_and(|l| !s.points.is_empty() && s.points == l.points)
        {
            continue;
        }
        kept.push(s);
    }
    let repeated = scans.len() - kept.len();
    (kept, late, repeated)
}

/// A SLAM with `options` for `input`'s sensor mount.
pub(crate) fn slam_for(input: &Input, options: SlamOptions) -> Slam {
    let slam = Slam::new(options);
    match input.robot_from_sensor {
        Some(robot_from_sensor) => slam.with_robot_from_sensor(robot_from_sensor),
        None => slam,
    }
}

/// Runs the SLAM on `input` and measures it; `label` names the input in the report.
pub fn run(input: &Input, options: SlamOptions, label: &str, source: &str) -> Run {
    let start = Instant::now();
    let mut slam = slam_for(input, options.clone());
    let (scans, late, repeated) = delivery_order(&input.scans);
    for s in scans {
        slam.add_scan(s);
    }
    let result = slam.finish();
    let secs = start.elapsed().as_secs_f64();
    let estimate = to_base(&result.trajectory, input.robot_from_sensor);
    let ground_truth = input
        .ground_truth
        .as_ref()
        .map(|g| to_base(g, input.robot_from_sensor));
    let odometry = input
        .odometry
        .as_ref()
        .map(|o| to_base(o, input.robot_from_sensor));
    let ape_est = ground_truth.as_ref().map(|g| reported_ape(&estimate, g));
    let ape_odom = match (&odometry, &ground_truth) {
        (Some(o), Some(g)) => Some(reported_ape(o, g)),
        _ => None,
    };
    let rpe_est = ground_truth
        .as_ref()
        .map(|g| rpe(&estimate, g, MAX_DT_NS, 1.0));

    let mut notes = input.notes.clone();
    if late > 0 {
        notes.push(format!(
            "{late} scan(s) arrived before an earlier-stamped one; taken in stamp order"
        ));
    }
    if repeated > 0 {
        notes.push(format!(
            "{repeated} scan(s) repeated the one before exactly (a stale reading); left out"
        ));
    }
    let (reference_map, map_alignment) = match (&input.world, &input.ground_truth, &ape_est) {
        (Some(world), Some(truth), Some(a)) => {
            match map_quality(world, truth, &result.map, a.alignment, &options) {
                Ok((points, iou)) => (points, Some(iou)),
                Err(e) => {
                    notes.push(format!("no map IoU: {e}"));
                    (Vec::new(), None)
                }
            }
        }
        _ => (Vec::new(), None),
    };
    let report = Report {
        input: label.to_string(),
        source: source.to_string(),
        options,
        scans: input.scans.len(),
        scans_per_s: input.scans.len() as f64 / secs.max(1e-9),
        nodes: result.nodes,
        submaps: result.submaps,
        loop_closures: result.loop_closures,
        ape: ape_est,
        ape_odometry: ape_odom,
        rpe: rpe_est,
        map_iou: map_alignment.map(|m| m.iou),
        notes,
    };
    Run {
        report,
        estimate,
        ground_truth,
        slam: result,
        reference_map,
        map_alignment,
    }
}

/// The reference map of `world` (its static surfaces seen from the true sensor poses
/// `truth`), and its IoU with the occupied cells of `map`, searched around `world_from_map`.
fn map_quality(
    world: &str,
    truth: &Trajectory,
    map: &ProbabilityGrid,
    world_from_map: Pose2,
    options: &SlamOptions,
) -> Result<(Vec<DVec2>, Iou), sim::WorldFileError> {
    let w = sim::world_file::load_world(world)?;
    let poses: Vec<Pose2> = truth.poses.iter().step_by(20).map(|s| s.pose).collect();
    let range_m = options.max_range_m.min(occupancy::REFERENCE_RANGE_M);
    let (reference, _) = occupancy::world_reference(&w, 0, range_m, Some(&poses));
    // The map lives in the SLAM frame of the sensor: the APE alignment (of base poses) carries
    // it into the world up to the lever arm, which the search absorbs.
    let iou = occupancy::iou(
        &occupancy::occupied_points(map),
        &reference,
        options.resolution_m,
        world_from_map,
        2f64.to_radians(),
        0.25,
    );
    Ok((reference, iou))
}

/// The file whose presence marks a whole run's outputs.
pub const REPORT_FILE: &str = "report.json";

/// Makes `out` stop looking like a finished run before a new one is written there: removes
/// its [`REPORT_FILE`], and `faults.json` (which only a run with faults writes).
pub fn begin_write(out: &Path) -> std::io::Result<()> {
    sim::files::remove_named(out, &[REPORT_FILE, "faults.json"])
}

/// Writes `trajectory.tum`, `ground_truth.tum`, `map.pgm`, `map.yaml`, `map.png` and, last,
/// `report.json` into `out`, each atomically, the old report removed first: a folder with a
/// report holds a whole run. A caller writing files beside them (`faults.json`) calls
/// [`begin_write`] before it does.
pub fn write(run: &Run, out: &Path) -> std::io::Result<()> {
    use sim::files::write_atomic;
    std::fs::create_dir_all(out)?;
    sim::files::remove_named(out, &[REPORT_FILE])?;
    write_atomic(
        &out.join("trajectory.tum"),
        run.estimate.to_tum().as_bytes(),
    )?;
    match &run.ground_truth {
        Some(g) => write_atomic(&out.join("ground_truth.tum"), g.to_tum().as_bytes())?,
        None => sim::files::remove_named(out, &["ground_truth.tum"])?,
    }
    let (pgm, yaml) = occupancy::map_server_files(&run.slam.map, "map.pgm");
    write_atomic(&out.join("map.pgm"), &pgm)?;
    write_atomic(&out.join("map.yaml"), yaml.as_bytes())?;
    let png = map_png(run).map_err(std::io::Error::other)?;
    write_atomic(&out.join("map.png"), &png)?;
    let mut text = serde_json::to_string_pretty(&run.report).map_err(std::io::Error::other)?;
    text.push('\n');
    write_atomic(&out.join(REPORT_FILE), text.as_bytes())
}

/// The map with the estimate (orange) and the aligned ground truth (blue) drawn on it.
fn map_png(run: &Run) -> Result<Vec<u8>, String> {
    let map = &run.slam.map;
    let (w, h) = map.size();
    let lo = map.origin();
    let hi = lo + DVec2::new(w as f64, h as f64) * map.resolution_m();
    let mut canvas = sim::render::Canvas::new(lo, hi, 0.2, 40.0);
    let r = map.resolution_m();
    for (x, y, p) in map.known_cells() {
        let c = map.centre_of(x, y);
        let shade = (255.0 * (1.0 - p)).round() as u8;
        let half = DVec2::splat(0.5 * r);
        canvas.fill_box(c - half, c + half, [shade, shade, shade, 255]);
    }
    // Ground truth into the map frame: the inverse of the APE alignment (of base poses).
    if let (Some(g), Some(a)) = (&run.ground_truth, &run.report.ape) {
        let map_from_world = a.alignment.inverse();
        let pts: Vec<DVec2> = g
            .poses
            .iter()
            .map(|s| map_from_world.transform_point(s.pose.translation()))
            .collect();
        canvas.polyline(&pts, 0.03, [40, 90, 220, 220]);
    }
    let est: Vec<DVec2> = run
        .estimate
        .poses
        .iter()
        .map(|s| s.pose.translation())
        .collect();
    canvas.polyline(&est, 0.03, [230, 120, 0, 255]);
    canvas.encode_png()
}
