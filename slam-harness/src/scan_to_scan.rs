//! Scan-to-scan motion: the prediction for a sparse scan without odometry, from the scan
//! itself matched against the one [`REFERENCE_AGE_SCANS`] before it, both ways.
//!
//! Without odometry the constant-velocity prediction is made of matched poses, so a bias
//! of the map match in a weakly seen direction feeds back: where a 100°/5 m view fixes
//! little along the path (the hallway's first metres, where only two doorway edges do; lab
//! after the stop for the person crossing, with one wall in view), each scan landed ~1 cm
//! behind its prediction, the velocity estimate took that in, and within a second the
//! estimate stood still while the robot drove on (hallway seed 0 lost 0.41 m in its first
//! 2 s, lab seed 0 0.5 m after its stop). Matching the scan against an earlier scan gives
//! the motion without the map, and so without the map's bias fed back through the
//! velocity.
//!
//! Two things make that motion unbiased enough to predict with:
//! - the match runs both ways, and the two estimates are averaged: the scan into the
//!   reference's grid overestimates the motion (heatmap, seed 0, per quarter second, on
//!   the straights: +1.4 to +2.5 mm of ~125 mm on hallway, loop, office and lab), the
//!   reference into the scan's grid underestimates it (−2.7 to −10 mm); one way alone, the
//!   hallway run ran away forwards (APE 12.4 → 38 cm) or the others backwards (loop 3.3 →
//!   28 cm);
//! - each way uses only the points that fall [`OVERLAP_MARGIN_M`] inside the other scan's
//!   view (its range and its bearing span, the farthest and widest seen so far): a point
//!   near the edge of the other's view fits best pulled inside it.
//!
//! Heatmap APE with `--odometry none` summed over the five shipped worlds (cm; the plain
//! constant-velocity model → this): seeds 0–5 219.2 → 200.2, seeds 6–11 242.3 → 187.8;
//! over the twelve seeds hallway 100.8 → 46.5, flat 80.0 → 68.9, loop 68.7 → 51.2, office
//! 35.3 → 52.7 (every run ≤ 7.4), lab 176.7 → 168.7; runs at or under 8 cm 39 → 48 of 60,
//! and 47 of the 48 outside lab. Without the overlap test both ways gave 286.0 (seeds 0–5),
//! with margins 0.1 / 0.2 m 202.3 / 196.5 (0.2 m, seeds 6–11: 218.4); a reference 4, 15 or
//! 20 scans back 290.8 / 219.8 / 309.9 (4 and 20 without the overlap test); the prior
//! weight of the scan-to-scan match 0.1 / 0.3 / 2 (1 here): 481.9 / 415.4 / 424.8 over the
//! seeds measured.

use crate::grid::ProbabilityGrid;
use crate::matcher::{self, MatchWeights};
use glam::DVec2;
use sim::Pose2;
use std::collections::VecDeque;

/// How many scans back the reference is (a quarter second at 40 Hz, as the velocity
/// window): far enough for the motion to stand out of the noise of one match, near enough
/// that the two views still overlap in a fast turn.
pub const REFERENCE_AGE_SCANS: usize = 10;

/// How far inside the other scan's view a point must lie to be matched.
pub const OVERLAP_MARGIN_M: f64 = 0.3;

/// One earlier scan: its matched pose, its points and its grid (its own frame).
#[derive(Debug)]
struct Reference {
    world_from_sensor: Pose2,
    points: Vec<DVec2>,
    grid: ProbabilityGrid,
}

/// The extent of the views seen so far (sensor frame): bearings and farthest range.
#[derive(Debug, Default, Clone, Copy)]
struct View {
    min_bearing_rad: f64,
    max_bearing_rad: f64,
    max_range_m: f64,
}

impl View {
    fn widen(&mut self, points: &[DVec2]) {
        for p in points {
            let bearing = p.y.atan2(p.x);
            self.min_bearing_rad = self.min_bearing_rad.min(bearing);
            self.max_bearing_rad = self.max_bearing_rad.max(bearing);
            self.max_range_m = self.max_range_m.max(p.length());
        }
    }

    /// Whether `q` (sensor frame) lies at least `margin_m` inside the view: that far short
    /// of its range and that far from the rays along its edges.
    fn holds(&self, q: DVec2, margin_m: f64) -> bool {
        let range_m = q.length();
        let bearing = q.y.atan2(q.x);
        let from_edge = (bearing - self.min_bearing_rad).min(self.max_bearing_rad - bearing);
        range_m <= self.max_range_m - margin_m
            && from_edge > 0.0
            && range_m * from_edge.min(std::f64::consts::FRAC_PI_2).sin() >= margin_m
    }
}

/// The recent scans a sparse scan without odometry is matched against.
#[derive(Debug, Default)]
pub struct ScanToScan {
    references: VecDeque<Reference>,
    view: View,
}

impl ScanToScan {
    /// The pose of a scan of `points` (sensor frame; `grid` holds them, in that frame), from
    /// `predicted` (its constant-velocity prediction): the reference's pose times the
    /// motion matched both ways from there, with `w` (the prior holds the prediction where
    /// the scans fix nothing). `predicted` itself while there is no reference yet.
    pub fn predict(
        &mut self,
        predicted: Pose2,
        points: &[DVec2],
        grid: &ProbabilityGrid,
        w: MatchWeights,
    ) -> Pose2 {
        self.view.widen(points);
        if self.references.len() < REFERENCE_AGE_SCANS {
            return predicted;
        }
        let reference = &self.references[0];
        let reference_from_scan = reference.world_from_sensor.inverse() * predicted;
        let scan_from_reference = reference_from_scan.inverse();
        let inside = |points: &[DVec2], other_from_own: Pose2| -> Vec<DVec2> {
            points
                .iter()
                .copied()
                .filter(|&p| {
                    self.view
                        .holds(other_from_own.transform_point(p), OVERLAP_MARGIN_M)
                })
                .collect()
        };
        let forward = {
            let seen = inside(points, reference_from_scan);
            matcher::refine(
                &reference.grid,
                &seen,
                reference_from_scan,
                reference_from_scan,
                w,
            )
            .pose
        };
        let backward = {
            let seen = inside(&reference.points, scan_from_reference);
            matcher::refine(grid, &seen, scan_from_reference, scan_from_reference, w)
                .pose
                .inverse()
        };
        let motion = Pose2::new(
            0.5 * (forward.x_m + backward.x_m),
            0.5 * (forward.y_m + backward.y_m),
            forward.theta_rad + 0.5 * sim::pose::wrap_angle(backward.theta_rad - forward.theta_rad),
        );
        reference.world_from_sensor * motion
    }

    /// Keeps the scan of `points` and `grid` (as given to [`Self::predict`]), matched at
    /// `world_from_sensor`, as a later scan's reference.
    pub fn push(&mut self, world_from_sensor: Pose2, points: Vec<DVec2>, grid: ProbabilityGrid) {
        self.references.push_back(Reference {
            world_from_sensor,
            points,
            grid,
        });
        if self.references.len() > REFERENCE_AGE_SCANS {
            self.references.pop_front();
        }
    }
}
