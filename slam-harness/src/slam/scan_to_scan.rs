//! Scan-to-scan motion: the prediction for a sparse scan without odometry, from the scan
//! itself matched against the one [`REFERENCE_AGE_SCANS`] before it, both ways.
//!
//! Without odometry the constant-velocity prediction is made of matched poses, so a bias
//! of the map match in a weakly seen direction (along a corridor, along one wall) feeds
//! back through the velocity estimate. Matching the scan against an earlier scan gives the
//! motion without the map, and so without the map's bias.
//!
//! Two things make that motion unbiased enough to predict with:
//! - the match runs both ways, and the two estimates are averaged: the scan into the
//!   reference's grid overestimates the motion, the reference into the scan's grid
//!   underestimates it;
//! - each way uses only the points that fall [`OVERLAP_MARGIN_M`] inside the other scan's
//!   view (its range and its bearing span, the farthest and widest seen so far): a point
//!   near the edge of the other's view fits best pulled inside it.
//!
//! History: docs/tuning-history.md#scan-to-scan.

use crate::slam::probability_grid::ProbabilityGrid;
use crate::slam::refinement::{self, MatchWeights};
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

    /// Whether `q` (sensor frame) lies at least `margin_m` (> 0) inside the view: that far
    /// short of its range and that far from the rays along its edges (outside them the
    /// sine is negative).
    fn holds(&self, q: DVec2, margin_m: f64) -> bool {
        let range_m = q.length();
        let bearing = q.y.atan2(q.x);
        let from_edge = (bearing - self.min_bearing_rad).min(self.max_bearing_rad - bearing);
        range_m <= self.max_range_m - margin_m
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
    /// `predicted` (its constant-velocity arc): the reference's pose times the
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
            refinement::refine(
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
            refinement::refine(grid, &seen, scan_from_reference, scan_from_reference, w)
                .pose
                .inverse()
        };
        reference.world_from_sensor * forward.lerp(&backward, 0.5)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::slam::tests::{room, scan_of};

    /// A 100° / 5 m view of `walls` from `world_from_sensor`.
    fn view_of(walls: &[(DVec2, DVec2)], world_from_sensor: Pose2) -> Vec<DVec2> {
        scan_of(walls, world_from_sensor)
            .into_iter()
            .filter(|p| p.length() <= 5.0 && p.y.atan2(p.x).abs() <= 50f64.to_radians())
            .collect()
    }

    fn grid_of(points: &[DVec2]) -> ProbabilityGrid {
        let mut grid = ProbabilityGrid::new(0.05, DVec2::ZERO);
        grid.insert(DVec2::ZERO, points);
        grid
    }

    #[test]
    fn the_view_holds_only_points_well_inside_it() {
        let mut view = View::default();
        let fan: Vec<DVec2> = (0..=100)
            .map(|k| DVec2::from_angle((-50.0 + k as f64).to_radians()) * 5.0)
            .collect();
        view.widen(&fan);
        let at = |range_m: f64, deg: f64| DVec2::from_angle(deg.to_radians()) * range_m;
        assert!(view.holds(at(2.0, 0.0), 0.3));
        assert!(view.holds(at(4.6, 30.0), 0.3));
        // Too near the range limit, too near an edge ray (2 m · sin 5° = 0.17 m), outside.
        assert!(!view.holds(at(4.8, 0.0), 0.3));
        assert!(!view.holds(at(2.0, 45.0), 0.3));
        assert!(!view.holds(at(2.0, -60.0), 0.3));
        assert!(view.holds(at(2.0, 35.0), 0.3));
    }

    #[test]
    fn a_scan_is_placed_at_its_motion_from_the_scan_ten_before() {
        let walls = room();
        let weights = MatchWeights {
            translation: 1.0,
            rotation: 1.0,
            surfaces_only: true,
            ..Default::default()
        };
        let pose_at = |k: usize| Pose2::new(3.0 + 0.0125 * k as f64, 0.0, 0.8 + 0.002 * k as f64);
        let mut s2s = ScanToScan::default();
        for k in 0..REFERENCE_AGE_SCANS {
            let points = view_of(&walls, pose_at(k));
            let grid = grid_of(&points);
            let off = Pose2::new(0.5, 0.5, 0.1);
            // No reference yet: the prediction is returned as it is.
            assert_eq!(s2s.predict(off, &points, &grid, weights), off);
            s2s.push(pose_at(k), points, grid);
        }
        let truth = pose_at(REFERENCE_AGE_SCANS);
        let points = view_of(&walls, truth);
        let grid = grid_of(&points);
        let predicted = truth * Pose2::new(-0.04, 0.03, 1.5f64.to_radians());
        // With a faint prior the two matches find the motion itself, to under half a 5 cm
        // cell (each way fits a grid of one scan, its walls rasterised).
        let faint = MatchWeights {
            translation: 0.01,
            rotation: 0.01,
            ..weights
        };
        let d = truth.inverse() * s2s.predict(predicted, &points, &grid, faint);
        assert!(
            d.translation().length() < 0.02 && d.theta_rad.abs() < 0.4f64.to_radians(),
            "placed {d:?} from the truth (predicted 5 cm, 1.5° off)"
        );
        // With the SLAM's prior the prediction is held, and each component moved towards the
        // truth (from 4 cm, 3 cm and 1.5° off).
        let d = truth.inverse() * s2s.predict(predicted, &points, &grid, weights);
        assert!(
            d.x_m.abs() < 0.03 && d.y_m.abs() < 0.02 && d.theta_rad.abs() < 1f64.to_radians(),
            "placed {d:?} from the truth"
        );
    }
}
