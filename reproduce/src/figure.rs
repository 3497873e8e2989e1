//! `figure.png`: the paper's SLAM figure — per row of Table II, the occupancy map and the
//! true and estimated trajectories on the first eval world without odometry. Panels in the
//! table's row order, left to right, five to a line; occupied cells black, the truth green,
//! the estimate red, all in the world frame (the estimate through its APE alignment).

use crate::evaluate::slug;
use crate::plan::Plan;
use crate::store::write_atomic;
use crate::{ReproduceError, evaluate::Results};
use glam::DVec2;
use serde_json::Value;
use sim::Pose2;
use sim::render::Canvas;
use slam_harness::io::trajectory::Trajectory;
use std::path::Path;

/// Panels per line of the figure.
const COLUMNS: usize = 5;
/// Resolution, pixels per metre of world.
const PX_PER_M: f64 = 40.0;
/// Space between panels, metres.
const GAP_M: f64 = 1.0;

/// What one panel draws, in the world frame.
struct Panel {
    occupied: Vec<DVec2>,
    truth: Vec<DVec2>,
    estimate: Vec<DVec2>,
}

fn panel(run: &Value) -> Option<Panel> {
    let dir = Path::new(run["dir"].as_str()?);
    let a = run["alignment"].as_array()?;
    let world_from_map = Pose2::new(
        a.first()?.as_f64()?,
        a.get(1)?.as_f64()?,
        a.get(2)?.as_f64()?,
    );
    let read = |name: &str| Trajectory::read_tum(&dir.join(name)).ok();
    let positions = |t: &Trajectory, f: &dyn Fn(DVec2) -> DVec2| -> Vec<DVec2> {
        t.poses.iter().map(|s| f(s.pose.translation())).collect()
    };
    let text = std::fs::read_to_string(dir.join("occupied-world.json")).ok()?;
    let raw: Vec<[f64; 2]> = serde_json::from_str(&text).ok()?;
    Some(Panel {
        occupied: raw.into_iter().map(|[x, y]| DVec2::new(x, y)).collect(),
        truth: positions(&read("ground_truth.tum")?, &|p| p),
        estimate: positions(&read("trajectory.tum")?, &|p| {
            world_from_map.transform_point(p)
        }),
    })
}

/// Draws the figure of `plan` into `dir/figure.png`; rows whose first-world run is missing
/// leave their panel empty.
pub(crate) fn write(plan: &Plan, results: &Results, dir: &Path) -> Result<(), ReproduceError> {
    let panels: Vec<Option<Panel>> = plan
        .rows
        .iter()
        .map(|row| {
            let measured = results.by_id.get(&format!("evaluate-{}", slug(row.name)))?;
            let run = measured["slam"]
                .as_array()?
                .iter()
                .find(|r| r["sequence"] == 0 && r["odometry"] == "none")?;
            panel(run)
        })
        .collect();
    // One extent for every panel: the truth's, with room around it.
    let truth: Vec<DVec2> = panels
        .iter()
        .flatten()
        .flat_map(|p| p.truth.clone())
        .collect();
    let (lo, hi) = truth.iter().fold(
        (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY)),
        |(lo, hi), p| (lo.min(*p), hi.max(*p)),
    );
    let (lo, hi) = if truth.is_empty() {
        (DVec2::ZERO, DVec2::ONE)
    } else {
        (lo - 3.0, hi + 3.0)
    };
    let size = hi - lo;
    let lines = plan.rows.len().div_ceil(COLUMNS);
    let step = size + GAP_M;
    let figure_hi = DVec2::new(lo.x + COLUMNS as f64 * step.x - GAP_M, hi.y);
    let figure_lo = DVec2::new(lo.x, hi.y - lines as f64 * step.y + GAP_M);
    let mut canvas = Canvas::new(figure_lo, figure_hi, 0.2, PX_PER_M);
    for (k, p) in panels.iter().enumerate() {
        let offset = DVec2::new(
            (k % COLUMNS) as f64 * step.x,
            -((k / COLUMNS) as f64) * step.y,
        );
        let frame =
            [lo, DVec2::new(hi.x, lo.y), hi, DVec2::new(lo.x, hi.y), lo].map(|c| c + offset);
        canvas.polyline(&frame, 0.04, [180, 180, 180, 255]);
        let Some(p) = p else { continue };
        let inside = |q: &DVec2| q.cmpge(lo).all() && q.cmple(hi).all();
        for q in p.occupied.iter().filter(|q| inside(q)) {
            canvas.fill_circle(*q + offset, 0.04, [0, 0, 0, 255]);
        }
        let clip =
            |v: &[DVec2]| -> Vec<DVec2> { v.iter().map(|q| q.clamp(lo, hi) + offset).collect() };
        canvas.polyline(&clip(&p.truth), 0.06, [40, 160, 60, 255]);
        canvas.polyline(&clip(&p.estimate), 0.06, [220, 40, 40, 255]);
    }
    let png = canvas
        .encode_png()
        .map_err(|e| crate::io_error(&dir.join("figure.png"), e))?;
    write_atomic(&dir.join("figure.png"), &png)
}
