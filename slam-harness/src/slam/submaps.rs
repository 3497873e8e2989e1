//! Submaps and nodes: a node is a scan kept for the map, inserted into both active submaps;
//! a submap takes [`SlamOptions::nodes_per_submap`](super::SlamOptions::nodes_per_submap)
//! nodes or nodes over [`SlamOptions::submap_path_m`](super::SlamOptions::submap_path_m) of
//! path, whichever comes first, and a new one starts when the newest is half full.

use super::motion::Timed;
use super::{ScanKind, Slam};
use crate::slam::pose_graph::Constraint;
use crate::slam::probability_grid::ProbabilityGrid;
use crate::slam::search::Precomputed;
use glam::DVec2;
use rayon::prelude::*;
use sim::Pose2;

/// A probability grid in the local frame, and what loop closure needs of it once finished.
pub(super) struct Submap {
    /// Local pose of the submap's origin (its first node).
    pub local: Pose2,
    pub grid: ProbabilityGrid,
    pub nodes: usize,
    /// How far its nodes have moved from one to the next, metres.
    pub path_m: f64,
    /// Where its last node was (local frame).
    last_node: Option<DVec2>,
    pub finished: bool,
    /// The branch-and-bound grids, made when it is finished.
    pub precomputed: Option<Precomputed>,
}

impl Submap {
    /// An empty submap whose first node is at `local`.
    pub fn new(local: Pose2, resolution_m: f64) -> Self {
        Submap {
            local,
            grid: ProbabilityGrid::new(resolution_m, local.translation()),
            nodes: 0,
            path_m: 0.0,
            last_node: None,
            finished: false,
            precomputed: None,
        }
    }
}

/// A scan kept for the map.
pub(super) struct Node {
    /// Sensor frame.
    pub points: Vec<DVec2>,
    /// The submaps it was inserted into.
    pub submaps: Vec<usize>,
    /// The kind of scan it was made from.
    pub kind: ScanKind,
}

impl Slam {
    /// The submap scans are matched against: the older active one.
    pub(super) fn matching_submap(&self) -> usize {
        self.active()
            .first()
            .copied()
            .unwrap_or(self.submaps.len() - 1)
    }

    fn active(&self) -> Vec<usize> {
        self.submaps
            .iter()
            .enumerate()
            .filter(|(_, s)| !s.finished)
            .map(|(i, _)| i)
            .collect()
    }

    /// The global-from-local correction of submap `k`.
    fn correction(&self, k: usize) -> Pose2 {
        match self.graph.submaps.get(k) {
            Some(g) => *g * self.submaps[k].local.inverse(),
            None => Pose2::IDENTITY,
        }
    }

    /// Inserts the scan at `t_s` matched at `pose` (local frame) as a node of `points`
    /// (sensor frame), then closes loops and optimises when it is time.
    pub(super) fn insert_node(
        &mut self,
        t_s: f64,
        pose: Pose2,
        points: Vec<DVec2>,
        kind: ScanKind,
    ) {
        let j = self.nodes.len();
        let world: Vec<DVec2> = points.iter().map(|&p| pose.transform_point(p)).collect();
        let per_submap = self.options.nodes_per_submap;
        let global = self.options.global;
        let loop_depth = self.options.profile(kind).loop_depth;
        let path_m = self.options.submap_path_m;
        let half_full = |s: &Submap| s.nodes >= per_submap / 2 || s.path_m >= path_m / 2.0;
        let full = |s: &Submap| s.nodes >= per_submap || s.path_m >= path_m;
        let newest = self.submaps.len() - 1;
        if half_full(&self.submaps[newest]) && self.active().len() < 2 {
            self.submaps
                .push(Submap::new(pose, self.options.resolution_m));
            let correction = self.correction(newest);
            self.graph.submaps.push(correction * pose);
        }
        let correction = self.correction(self.submaps.len() - 1);
        self.graph.nodes.push(correction * pose);
        if let [.., before, now] = self.graph.nodes[..] {
            self.path_since_closure_m += before.translation().distance(now.translation());
        }
        // Each active submap takes the scan on its own.
        let mut grids: Vec<&mut ProbabilityGrid> = (self.submaps.iter_mut())
            .filter(|s| !s.finished)
            .map(|s| &mut s.grid)
            .collect();
        (grids.par_iter_mut().with_max_len(1)).for_each(|g| g.insert(pose.translation(), &world));
        let mut inserted = Vec::new();
        for k in self.active() {
            let s = &mut self.submaps[k];
            s.nodes += 1;
            if let Some(last) = s.last_node {
                s.path_m += last.distance(pose.translation());
            }
            s.last_node = Some(pose.translation());
            inserted.push(k);
            self.graph.constraints.push(Constraint {
                submap: k,
                node: j,
                relative: s.local.inverse() * pose,
                translation_weight: global.intra_translation_weight,
                rotation_weight: global.intra_rotation_weight,
                huber: None,
            });
            if full(s) {
                s.finished = true;
                s.grid.finish_updates();
                // Only the loop search reads a finished submap's precomputed grids; at the
                // default depth they hold several times the submap's own memory.
                if self.options.loop_closure {
                    s.precomputed = Some(Precomputed::of_known(&s.grid, loop_depth));
                }
            }
        }
        self.nodes.push(Node {
            points,
            submaps: inserted,
            kind,
        });
        self.last_node = Some(Timed { t_s, pose });
        if self.options.loop_closure {
            if j.is_multiple_of(global.closure_every_nodes) {
                self.close_loops(j);
            }
            if j == self.next_optimization_node {
                let work = self.graph.optimize(global.iterations).factor_updates;
                self.next_optimization_node = j.saturating_add(global.optimization_interval(work));
            }
        }
    }
}
