//! Registration by surfaces: how a sparse scan (a 100° / 5 m heatmap's hundred returns) is
//! placed without odometry. Such a scan sees one wall or a corridor often enough that a
//! prediction alone fixes the pose along it, so, in order:
//! 1. the prediction is a unicycle arc of the base ([`super::motion::unicycle_prediction`]),
//!    so a sideways slide of the matcher along a wall is not fed back;
//! 2. returns on moving objects are left out ([`crate::slam::moving_objects`]: where a scan 0.25–0.5 s
//!    earlier saw through), from the match and from the map;
//! 3. the prediction is corrected by the scan's motion from the scan ten before it, matched
//!    both ways ([`crate::slam::scan_to_scan`]), so a bias of the map match is not fed back through
//!    the velocity either;
//! 4. the rotation, then the translation that fits the submap's surfaces best is searched
//!    around it ([`PoseSearch`](super::PoseSearch));
//! 5. refinement fits the map's surfaces rather than its probabilities
//!    ([`MatchWeights::surfaces_only`](crate::slam::refinement::MatchWeights::surfaces_only)): free and
//!    unknown ground read alike, so neither the map's frontier nor a person's old place pulls
//!    the scan back to where the map was built.

use super::{LastScan, Registered, ScanKind, Slam};
use crate::scan::fixed_direction;
use crate::slam::probability_grid::ProbabilityGrid;
use crate::slam::search::{self, Line};
use glam::DVec2;
use sim::Pose2;

impl Slam {
    /// Registers a scan at `t_s` of `points` (within range) by its surfaces.
    pub(super) fn register_by_surfaces(
        &mut self,
        t_s: f64,
        last: LastScan,
        points: Vec<DVec2>,
        kind: ScanKind,
    ) -> Registered {
        let arc = self
            .motion
            .velocity_prediction(t_s, Some(self.robot_from_sensor), last);
        let moving = self.recent_scans.moving(t_s, arc, &points);
        let kept: Vec<DVec2> = points
            .iter()
            .zip(&moving)
            .filter(|&(_, &m)| !m)
            .map(|(&p, _)| p)
            .collect();
        let filtered = super::adaptive_filter(&kept, &self.options.voxel_filter);
        // The scan-to-scan match is made in a grid of the scan's own joined returns, which,
        // should it become a node, are its points.
        let joined = self.node_points(&kept, kind);
        let mut own_grid = ProbabilityGrid::new(self.options.resolution_m, DVec2::ZERO);
        own_grid.insert(DVec2::ZERO, &joined);
        let w = self.velocity_weights(kind);
        let predicted = self.scan_to_scan.predict(arc, &filtered, &own_grid, w);
        let target = self.matching_submap();
        let searched = self.search_pose(target, &filtered, predicted);
        let best = self.match_scan(target, &filtered, searched, w, kind);
        // All returns are kept to test the next scans against.
        self.recent_scans.push(t_s, best.pose, &points);
        self.scan_to_scan.push(best.pose, filtered, own_grid);
        Registered {
            submap: target,
            pose: best.pose,
            score: best.score,
            points: kept,
            node_points: Some(joined),
        }
    }

    /// The rotation within reach of `predicted` that fits submap `target`'s surfaces best,
    /// then the translation (along the one direction the scan fixes, when it fixes only one).
    fn search_pose(&self, target: usize, points: &[DVec2], predicted: Pose2) -> Pose2 {
        let search = &self.options.pose_search;
        let grid = &self.submaps[target].grid;
        let turned = search::best_rotation(
            grid,
            points,
            predicted,
            search.rotation_deg.to_radians(),
            search.rotation_step_deg.to_radians(),
        );
        let margin = if self.nodes.len() < search.line_only_nodes {
            f64::INFINITY
        } else {
            search.line_margin
        };
        let line = fixed_direction(points, search.line_ratio).map(|d| Line {
            direction: DVec2::from_angle(turned.theta_rad).rotate(d),
            margin,
        });
        search::best_translation(
            grid,
            points,
            turned,
            search.translation_m,
            search.translation_step_m,
            line,
        )
    }
}
