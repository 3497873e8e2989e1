//! Loop closure: a node matched by branch and bound against the finished submaps near it
//! that it was not inserted into; a good match becomes a Huber-robust constraint of the pose
//! graph (for a coarse scan, once a second closure agrees with it). Only new nodes are
//! searched, and the trajectory follows its submaps rigidly (Cartographer also searches older
//! nodes against a newly finished submap, and reads the trajectory from optimised node poses).

use super::{Ambiguity, Confirmation, Slam, adaptive_filter};
use crate::slam::pose_graph::{Constraint, PoseGraph};
use crate::slam::probability_grid::ProbabilityGrid;
use crate::slam::refinement::{self, MatchWeights};
use crate::slam::search::{self, Window};
use glam::DVec2;
use rayon::prelude::*;
use sim::Pose2;
use sim::pose::wrap_angle;

impl Slam {
    /// Matches node `j` against the finished submaps near it.
    pub(super) fn close_loops(&mut self, j: usize) {
        let node = &self.nodes[j];
        let profile = self.options.profile(node.kind);
        let registration = self.options.registration(node.kind);
        let global = &self.options.global;
        let min_score = profile.loop_min_score;
        // A scan registered by its surfaces is closed by its surfaces too.
        let free = MatchWeights {
            surfaces_only: registration.fit_surfaces,
            function_tolerance: profile.refine_function_tolerance,
            ..MatchWeights::WITHOUT_PRIOR
        };
        // Drift grows with the path since a loop last closed: past `widen_after_m`, the
        // search reaches twice as far.
        let widen = if self.path_since_closure_m > global.widen_after_m {
            2.0
        } else {
            1.0
        };
        let window = Window {
            linear_m: registration.loop_window_m * widen,
            angular_rad: profile.loop_window_deg.to_radians(),
        };
        let points = adaptive_filter(&node.points, &profile.loop_points);
        let candidates = self.loop_candidates(j);
        let attempt = |&(k, guess): &(usize, Pose2)| -> Option<Constraint> {
            let s = &self.submaps[k];
            let m = search::search(s.precomputed.as_ref()?, &points, guess, window, min_score)?;
            let refined = refinement::refine(&s.grid, &points, m.pose, m.pose, free);
            if refined.score < min_score
                || (profile.reject_ambiguous_closures
                    && is_ambiguous(&s.grid, &points, refined, free, &self.options.ambiguity))
            {
                return None;
            }
            Some(Constraint {
                submap: k,
                node: j,
                relative: s.local.inverse() * refined.pose,
                translation_weight: global.loop_translation_weight,
                rotation_weight: global.loop_rotation_weight,
                huber: Some(global.loop_huber),
            })
        };
        // Each search only reads the map: on rayon's pool, collected in the candidates' order,
        // the result is one thread's to the bit.
        let found: Vec<Constraint> = (candidates.par_iter().with_max_len(1))
            .filter_map(attempt)
            .collect();
        let found = if profile.confirm_closures {
            self.confirmed(j, found)
        } else {
            found
        };
        if !found.is_empty() {
            self.path_since_closure_m = 0.0;
        }
        self.loop_closures += found.len();
        self.graph.constraints.extend(found);
    }
    /// The nearest finished submaps to node `j` that it was not inserted into (at most
    /// [`GlobalOptions::max_submaps`](super::GlobalOptions::max_submaps) within
    /// `max_distance_m`), in submap order, each with the node's pose guessed in that submap's
    /// grid (local) coordinates.
    fn loop_candidates(&self, j: usize) -> Vec<(usize, Pose2)> {
        let node_global = self.graph.nodes[j];
        let global = &self.options.global;
        let mut near: Vec<(f64, usize)> = self
            .submaps
            .iter()
            .enumerate()
            .filter(|(k, s)| s.precomputed.is_some() && !self.nodes[j].submaps.contains(k))
            .map(|(k, _)| {
                let distance_m = self.graph.submaps[k]
                    .translation()
                    .distance(node_global.translation());
                (distance_m, k)
            })
            .filter(|&(distance_m, _)| distance_m <= global.max_distance_m)
            .collect();
        near.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        near.truncate(global.max_submaps);
        near.sort_by_key(|&(_, k)| k);
        near.into_iter()
            .map(|(_, k)| {
                let submap_global = self.graph.submaps[k];
                (
                    k,
                    self.submaps[k].local * (submap_global.inverse() * node_global),
                )
            })
            .collect()
    }

    /// Of node `j`'s closures `found` and the recent unconfirmed ones, those that another
    /// closure of the last [`Confirmation::window_nodes`] nodes agrees with
    /// ([`agree`]), each once; the rest wait for a partner until they fall out of the window.
    fn confirmed(&mut self, j: usize, found: Vec<Constraint>) -> Vec<Constraint> {
        let confirmation = &self.options.global.confirmation;
        let horizon = j.saturating_sub(confirmation.window_nodes);
        self.recent_closures.retain(|(c, _)| c.node >= horizon);
        let first_new = self.recent_closures.len();
        self.recent_closures
            .extend(found.into_iter().map(|c| (c, false)));
        let recent = &self.recent_closures;
        let agreeing: Vec<usize> = (first_new..recent.len())
            .flat_map(|a| (0..recent.len()).map(move |b| (a, b)))
            .filter(|&(a, b)| {
                a != b && agree(&self.graph, &recent[a].0, &recent[b].0, confirmation)
            })
            .flat_map(|(a, b)| [a, b])
            .collect();
        let mut confirmed = Vec::new();
        for k in agreeing {
            let (c, accepted) = &mut self.recent_closures[k];
            if !*accepted {
                *accepted = true;
                confirmed.push(*c);
            }
        }
        confirmed
    }
}

/// Whether closures `a` and `b` agree: the motion between their nodes that they imply (each
/// node placed where its closure's submap puts it) equals the current estimate's within
/// the tolerance; for two closures of one node, they place it alike. A true closure's error
/// is the drift since the map was made, which the local SLAM carries almost rigidly over a
/// few metres; a false one (a look-alike corridor or room) rarely repeats the same offset.
fn agree(graph: &PoseGraph, a: &Constraint, b: &Constraint, tolerance: &Confirmation) -> bool {
    let placed = |c: &Constraint| graph.submaps[c.submap] * c.relative;
    let implied = placed(a).inverse() * placed(b);
    let estimated = graph.nodes[a.node].inverse() * graph.nodes[b.node];
    let disagreement = implied.inverse() * estimated;
    disagreement.translation().length() <= tolerance.translation_m
        && wrap_angle(disagreement.theta_rad).abs() <= tolerance.rotation_deg.to_radians()
}

/// Whether some pose at least [`Ambiguity::min_shift_m`] from `matched` fits `points`
/// within [`Ambiguity::margin`] of it: a uniqueness test in the manner of a ratio test in
/// place recognition. Seeds 0.5 and 1 m from the match in eight directions are refined
/// without a prior; in a room a seed either slides back onto the match or stays in a poor
/// fit, along a corridor it stays where it was put and fits as well.
pub(super) fn is_ambiguous(
    grid: &ProbabilityGrid,
    points: &[DVec2],
    matched: refinement::Refined,
    free: MatchWeights,
    ambiguity: &Ambiguity,
) -> bool {
    let mut seeds = [0.5, 1.0].into_iter().flat_map(|d| {
        (0..8).map(move |k| DVec2::from_angle(k as f64 * std::f64::consts::FRAC_PI_4) * d)
    });
    seeds.any(|offset| {
        let seed = Pose2::new(
            matched.pose.x_m + offset.x,
            matched.pose.y_m + offset.y,
            matched.pose.theta_rad,
        );
        let r = refinement::refine(grid, points, seed, seed, free);
        let shift_m = r.pose.translation().distance(matched.pose.translation());
        shift_m >= ambiguity.min_shift_m && r.score >= matched.score - ambiguity.margin
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::slam::options::SlamOptions;

    /// A closure of `node` to submap 0 (at the origin) that places the node at `placed`.
    fn closure(node: usize, placed: Pose2) -> Constraint {
        Constraint {
            submap: 0,
            node,
            relative: placed,
            translation_weight: 1.0,
            rotation_weight: 1.0,
            huber: None,
        }
    }

    /// A SLAM whose graph holds submap 0 at the origin and nodes 1 m apart along x.
    fn slam_with_nodes(n: usize) -> Slam {
        let mut slam = Slam::new(SlamOptions::default());
        slam.graph.submaps.push(Pose2::IDENTITY);
        slam.graph.nodes = (0..n).map(|k| Pose2::new(k as f64, 0.0, 0.0)).collect();
        slam
    }

    #[test]
    fn closures_agree_when_they_imply_the_same_drift() {
        let slam = slam_with_nodes(10);
        let tolerance = Confirmation::default();
        // The map says the robot is 0.5 m left of and 2° turned from where it thinks.
        let drift = Pose2::new(0.0, 0.5, 2f64.to_radians());
        let a = closure(3, drift * slam.graph.nodes[3]);
        let b = closure(6, drift * slam.graph.nodes[6]);
        assert!(agree(&slam.graph, &a, &b, &tolerance));
        assert!(agree(&slam.graph, &b, &a, &tolerance));
        // A look-alike place a metre further on.
        let c = closure(6, Pose2::new(1.0, 0.0, 0.0) * drift * slam.graph.nodes[6]);
        assert!(!agree(&slam.graph, &a, &c, &tolerance));
        // Turned 5° more than the others: at 3 m the motion between them bends too.
        let d = closure(
            6,
            Pose2::new(0.0, 0.5, 7f64.to_radians()) * slam.graph.nodes[6],
        );
        assert!(!agree(&slam.graph, &a, &d, &tolerance));
        // Two closures of one node agree when they place it alike.
        let e = closure(3, Pose2::new(0.1, 0.0, 0.0) * drift * slam.graph.nodes[3]);
        assert!(agree(&slam.graph, &a, &e, &tolerance));
        let f = closure(3, Pose2::new(0.5, 0.0, 0.0) * drift * slam.graph.nodes[3]);
        assert!(!agree(&slam.graph, &a, &f, &tolerance));
    }

    #[test]
    fn a_closure_waits_for_a_partner_within_the_window() {
        let mut slam = slam_with_nodes(100);
        let drift = Pose2::new(0.3, -0.2, 1f64.to_radians());
        let at = |slam: &Slam, j: usize| closure(j, drift * slam.graph.nodes[j]);
        let a = at(&slam, 3);
        assert_eq!(slam.confirmed(3, vec![a]), vec![]);
        // A look-alike confirms nothing.
        let wrong = closure(6, Pose2::new(0.0, 1.0, 0.0) * drift * slam.graph.nodes[6]);
        assert_eq!(slam.confirmed(6, vec![wrong]), vec![]);
        // A partner confirms both, each once.
        let b = at(&slam, 9);
        assert_eq!(slam.confirmed(9, vec![b]), vec![b, a]);
        let c = at(&slam, 12);
        assert_eq!(slam.confirmed(12, vec![c]), vec![c]);
        // Past the window a lone closure has no one left to agree with.
        let window = slam.options.global.confirmation.window_nodes;
        let late = at(&slam, 12 + window + 1);
        assert_eq!(slam.confirmed(12 + window + 1, vec![late]), vec![]);
    }
}
