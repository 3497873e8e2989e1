//! `bindsim slam --rerun FILE.rrd`: a SLAM run over time as a Rerun recording.
//!
//! Entities (2D, metres; the estimate carried into the reference frame by the APE alignment
//! when the truth is known, so both trajectories overlay):
//! - `world/reference_map` (static): the reference map's occupied points, if computed;
//! - `world/map` (static): the SLAM's final map, occupied cells;
//! - `world/estimate/path`, `world/truth/path` (static): the whole trajectories;
//! - on the `time` timeline, per scan: `world/scan` (the scan at its optimised pose),
//!   `world/estimate/pose` and `world/truth/pose` (position and heading), and
//!   `ape/error_m` (the aligned position error).

use anyhow::Context;
use glam::DVec2;
use sim::Pose2;
use slam_harness::eval::occupancy;
use slam_harness::eval::run::Run;
use slam_harness::io::input::Input;
use std::path::Path;

const ESTIMATE: rerun::datatypes::Rgba32 = rerun::datatypes::Rgba32::from_rgb(230, 120, 20);
const TRUTH: rerun::datatypes::Rgba32 = rerun::datatypes::Rgba32::from_rgb(60, 110, 230);
const SCAN: rerun::datatypes::Rgba32 = rerun::datatypes::Rgba32::from_rgb(200, 30, 30);
const MAP: rerun::datatypes::Rgba32 = rerun::datatypes::Rgba32::from_rgb(40, 40, 40);
const REFERENCE: rerun::datatypes::Rgba32 = rerun::datatypes::Rgba32::from_rgb(170, 170, 170);
/// Length of the heading arrows, metres.
const HEADING_M: f64 = 0.3;

fn xy(p: DVec2) -> [f32; 2] {
    [p.x as f32, p.y as f32]
}

fn pose_arrow(pose: Pose2, colour: rerun::datatypes::Rgba32) -> rerun::Arrows2D {
    rerun::Arrows2D::from_vectors([xy(pose.heading() * HEADING_M)])
        .with_origins([xy(pose.translation())])
        .with_colors([colour])
}

/// A recording being written, each failure naming the file and the entity.
struct Recording<'a> {
    rec: rerun::RecordingStream,
    path: &'a Path,
}

impl Recording<'_> {
    fn log(&self, entity: &str, what: &impl rerun::AsComponents) -> anyhow::Result<()> {
        self.rec
            .log(entity, what)
            .map_err(|e| anyhow::anyhow!("{}: {entity}: {e}", self.path.display()))
    }

    fn log_static(&self, entity: &str, what: &impl rerun::AsComponents) -> anyhow::Result<()> {
        self.rec
            .log_static(entity, what)
            .map_err(|e| anyhow::anyhow!("{}: {entity}: {e}", self.path.display()))
    }
}

/// Writes `run` (of `input`) to `path`.
pub fn write(path: &Path, input: &Input, run: &Run) -> anyhow::Result<()> {
    let rec = rerun::RecordingStreamBuilder::new("bindsim_slam")
        .save(path)
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let recording = Recording { rec, path };
    // reference_from_map: the APE alignment of base poses, which carries the map frame into
    // the reference frame up to the lever arm.
    let reference_from_map = run
        .report
        .ape
        .as_ref()
        .map_or(Pose2::IDENTITY, |a| a.alignment);
    let estimate: Vec<Pose2> = run
        .estimate
        .poses
        .iter()
        .map(|s| reference_from_map * s.pose)
        .collect();
    write_static(&recording, run, reference_from_map, &estimate)?;
    write_timeline(&recording, input, run, reference_from_map, &estimate)?;
    recording
        .rec
        .flush_blocking()
        .with_context(|| format!("{}: flushing the recording", path.display()))?;
    Ok(())
}

/// The reference map, the SLAM's map and both whole trajectories.
fn write_static(
    recording: &Recording<'_>,
    run: &Run,
    reference_from_map: Pose2,
    estimate: &[Pose2],
) -> anyhow::Result<()> {
    if !run.reference_map.is_empty() {
        recording.log_static(
            "world/reference_map",
            &rerun::Points2D::new(run.reference_map.iter().map(|&p| xy(p)))
                .with_radii([0.02])
                .with_colors([REFERENCE]),
        )?;
    }
    let half_cell = (0.5 * run.slam.map.resolution_m()) as f32;
    recording.log_static(
        "world/map",
        &rerun::Points2D::new(
            occupancy::occupied_points(&run.slam.map)
                .into_iter()
                .map(|p| xy(reference_from_map.transform_point(p))),
        )
        .with_radii([half_cell])
        .with_colors([MAP]),
    )?;
    recording.log_static(
        "world/estimate/path",
        &rerun::LineStrips2D::new([estimate.iter().map(|p| xy(p.translation()))])
            .with_colors([ESTIMATE]),
    )?;
    if let Some(truth) = &run.ground_truth {
        recording.log_static(
            "world/truth/path",
            &rerun::LineStrips2D::new([truth.poses.iter().map(|s| xy(s.pose.translation()))])
                .with_colors([TRUTH]),
        )?;
    }
    Ok(())
}

/// Per scan on the `time` timeline: the scan at its optimised pose, the estimated and true
/// poses, and the aligned position error.
fn write_timeline(
    recording: &Recording<'_>,
    input: &Input,
    run: &Run,
    reference_from_map: Pose2,
    estimate: &[Pose2],
) -> anyhow::Result<()> {
    let max_dt_ns = slam_harness::eval::run::MAX_DT_NS;
    let mut truth_at = run.ground_truth.as_ref().map(|t| t.poses.iter().peekable());
    for ((scan, sensor), base) in input
        .scans
        .iter()
        .zip(&run.slam.trajectory.poses)
        .zip(estimate)
    {
        recording.rec.set_duration_secs("time", scan.t_s());
        let world_from_sensor = reference_from_map * sensor.pose;
        recording.log(
            "world/scan",
            &rerun::Points2D::new(
                scan.points
                    .iter()
                    .map(|&p| xy(world_from_sensor.transform_point(p))),
            )
            .with_radii([0.02])
            .with_colors([SCAN]),
        )?;
        recording.log("world/estimate/pose", &pose_arrow(*base, ESTIMATE))?;
        // The truth pose recorded at this scan's time (poses are in time order).
        let truth = truth_at.as_mut().and_then(|it| {
            while let Some(next) = it.peek() {
                if next.t_ns < scan.t_ns.saturating_sub(max_dt_ns) {
                    it.next();
                } else {
                    break;
                }
            }
            it.peek()
                .filter(|s| s.t_ns.abs_diff(scan.t_ns) <= max_dt_ns.unsigned_abs())
                .map(|s| s.pose)
        });
        if let Some(truth) = truth {
            recording.log("world/truth/pose", &pose_arrow(truth, TRUTH))?;
            recording.log(
                "ape/error_m",
                &rerun::Scalars::new([base.translation().distance(truth.translation())]),
            )?;
        }
    }
    Ok(())
}
