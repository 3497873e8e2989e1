//! The SLAM: local scan-to-submap matching and a global pose graph with loop closure, in
//! the manner of Cartographer's 2D SLAM (Hess et al., "Real-time loop closure in 2D LIDAR
//! SLAM", ICRA 2016). Every setting is a field of [`SlamOptions`].
//!
//! Local SLAM, per scan ([`Slam::add_scan`]):
//! 1. **preprocess**: returns beyond the range dropped; the scan is *dense* (a LiDAR's),
//!    *coarse* (an older laser's 0.5° or 1° over 180°) or *sparse* (a heatmap's per-column
//!    peaks) ([`ScanKind`]), and handled by that [`ScanProfile`];
//! 2. **predict**: from the odometry increment, or at constant velocity
//!    (`motion.rs`);
//! 3. **register**: refinement against the older of the two active submaps
//!    ([`crate::slam::refinement`]) with the prediction as prior, rescued by a branch-and-bound search
//!    when it fits poorly ([`Rescue`]). A coarse scan's odometry prediction is first moved to
//!    the best pose of a correlative search around it ([`OdometrySearch`]); a sparse scan
//!    without odometry is registered by its surfaces instead (`surfaces.rs`);
//! 4. **update the motion** the next prediction is made from (`motion.rs`);
//! 5. **maybe insert a node**: when the scan moved or turned enough, or enough time passed
//!    ([`MotionFilter`]), it is inserted into both active submaps (`submaps.rs`).
//!
//! Global SLAM (`loop_closure.rs`): every few nodes are matched by branch and bound against
//! the finished submaps near them; good matches become loop-closure constraints of the pose
//! graph ([`crate::slam::pose_graph`]), optimised every few nodes and at the end. Every scan's
//! pose is then its submap's global pose times its pose in that submap.

pub mod moving_objects;
pub mod pose_graph;
pub mod probability_grid;
pub mod refinement;
pub mod scan_to_scan;
pub mod search;

mod block_cholesky;
mod loop_closure;
mod motion;
mod options;
mod submaps;
mod surfaces;

pub use options::{
    Ambiguity, Confirmation, Densify, GlobalOptions, MotionFilter, OdometryFallback, OdometryMode,
    OdometrySearch, PoseSearch, PriorWeights, Registration, Rescue, ScanKind, ScanProfile,
    SlamOptions, VoxelFilter,
};

use crate::io::trajectory::{Stamped, Trajectory};
use crate::scan::{Scan, bearing_span_rad, densify, median_bearing_step_rad, voxel_filter};
use crate::slam::moving_objects::RecentScans;
use crate::slam::pose_graph::{Constraint, PoseGraph};
use crate::slam::probability_grid::ProbabilityGrid;
use crate::slam::scan_to_scan::ScanToScan;
use glam::DVec2;
use motion::{LastScan, Motion, Prediction};
use refinement::MatchWeights;
use search::{Precomputed, Window};
use sim::Pose2;
use submaps::{Node, Submap};

/// The result of a run.
#[derive(Debug, Clone)]
pub struct SlamResult {
    /// The sensor's trajectory, one pose per scan, in the map frame.
    pub trajectory: Trajectory,
    /// The map, every node re-inserted at its optimised pose.
    pub map: ProbabilityGrid,
    /// Loop closures found.
    pub loop_closures: usize,
    /// Nodes (scans inserted into submaps).
    pub nodes: usize,
    /// Submaps made.
    pub submaps: usize,
}

/// A scan's pose as the local SLAM found it: in the frame of the submap it was matched
/// against.
#[derive(Debug, Clone, Copy)]
struct ScanPose {
    t_ns: i64,
    submap: usize,
    local: Pose2,
}

/// A registered scan.
struct Registered {
    /// The submap it was matched against.
    submap: usize,
    pose: Pose2,
    score: f64,
    /// The returns it was registered with (sensor frame).
    points: Vec<DVec2>,
    /// Its node's points, when registration already made them.
    node_points: Option<Vec<DVec2>>,
}

/// The precomputed grids of the submap the last rescue searched, while it has not changed.
struct RescueGrids {
    submap: usize,
    nodes: usize,
    grids: Precomputed,
}

/// A running SLAM.
pub struct Slam {
    options: SlamOptions,
    submaps: Vec<Submap>,
    nodes: Vec<Node>,
    graph: PoseGraph,
    scans: Vec<ScanPose>,
    motion: Motion,
    last_node: Option<motion::Timed>,
    loop_closures: usize,
    /// Metres the nodes' global estimates travelled since a loop last closed.
    path_since_closure_m: f64,
    /// The closures of the last nodes and whether each is confirmed (and in the graph), for
    /// a profile with [`ScanProfile::confirm_closures`].
    recent_closures: Vec<(Constraint, bool)>,
    /// The node at which the graph is next optimised.
    next_optimization_node: usize,
    rescue_grids: Option<RescueGrids>,
    /// Where the sensor sits on the base (for the unicycle prediction).
    robot_from_sensor: Pose2,
    /// The last scans, for the moving-object test (registration by surfaces).
    recent_scans: RecentScans,
    /// The last scans as references for the scan-to-scan prediction (registration by
    /// surfaces).
    scan_to_scan: ScanToScan,
}

impl std::fmt::Debug for Slam {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Slam")
            .field("scans", &self.scans.len())
            .field("nodes", &self.nodes.len())
            .field("submaps", &self.submaps.len())
            .finish_non_exhaustive()
    }
}

/// Cartographer's adaptive voxel filter: the coarsest voxel (≤ `max_voxel_m`) keeping at
/// least `min_points`, found by bisection.
fn adaptive_filter(points: &[DVec2], filter: &VoxelFilter) -> Vec<DVec2> {
    let fine = voxel_filter(points, filter.voxel_m);
    if fine.len() <= filter.min_points {
        return fine;
    }
    let (mut lo, mut hi) = (filter.voxel_m, filter.max_voxel_m);
    let coarse = voxel_filter(&fine, hi);
    if coarse.len() >= filter.min_points {
        return coarse;
    }
    let mut best = fine;
    for _ in 0..8 {
        let mid = 0.5 * (lo + hi);
        let f = voxel_filter(&best, mid);
        if f.len() >= filter.min_points {
            best = f;
            lo = mid;
        } else {
            hi = mid;
        }
    }
    best
}

impl Slam {
    /// A SLAM with `options`.
    pub fn new(options: SlamOptions) -> Self {
        let next_optimization_node = options.global.optimize_every_nodes;
        Slam {
            motion: Motion::new(options.velocity_window, options.score_smoothing),
            options,
            submaps: Vec::new(),
            nodes: Vec::new(),
            graph: PoseGraph::default(),
            scans: Vec::new(),
            last_node: None,
            loop_closures: 0,
            path_since_closure_m: 0.0,
            recent_closures: Vec::new(),
            next_optimization_node,
            rescue_grids: None,
            robot_from_sensor: Pose2::IDENTITY,
            recent_scans: RecentScans::default(),
            scan_to_scan: ScanToScan::default(),
        }
    }

    /// The sensor's mount on the base, when known (the identity otherwise: the sensor is
    /// taken to sit at the base's turning centre).
    pub fn with_robot_from_sensor(mut self, robot_from_sensor: Pose2) -> Self {
        self.robot_from_sensor = robot_from_sensor;
        self
    }

    /// Processes one scan.
    pub fn add_scan(&mut self, scan: &Scan) {
        let (points, kind) = self.preprocess(scan);
        let Some(last) = self.motion.last() else {
            self.start(scan, points, kind);
            return;
        };
        let registered = if self.registers_by_surfaces(kind) {
            self.register_by_surfaces(scan.t_s(), last, points, kind)
        } else {
            self.register(scan, last, points, kind)
        };
        let pose = registered.pose;
        self.motion
            .record(scan.t_s(), pose, scan.odometry, registered.score);
        self.scans.push(ScanPose {
            t_ns: scan.t_ns,
            submap: registered.submap,
            local: pose,
        });
        if self.moved_enough(scan.t_s(), pose, kind) {
            let points = registered
                .node_points
                .unwrap_or_else(|| self.node_points(&registered.points, kind));
            self.insert_node(scan.t_s(), pose, points, kind);
        }
    }

    /// The scan's returns within range, and its kind.
    fn preprocess(&self, scan: &Scan) -> (Vec<DVec2>, ScanKind) {
        let points: Vec<DVec2> = scan
            .points
            .iter()
            .copied()
            .filter(|p| p.length() <= self.options.max_range_m)
            .collect();
        let kind = self
            .options
            .kind(median_bearing_step_rad(&points), bearing_span_rad(&points));
        (points, kind)
    }

    /// The first scan defines the local frame.
    fn start(&mut self, scan: &Scan, points: Vec<DVec2>, kind: ScanKind) {
        self.submaps
            .push(Submap::new(Pose2::IDENTITY, self.options.resolution_m));
        self.graph.submaps.push(Pose2::IDENTITY);
        let node_points = self.node_points(&points, kind);
        self.insert_node(scan.t_s(), Pose2::IDENTITY, node_points, kind);
        if self.registers_by_surfaces(kind) {
            self.recent_scans.push(scan.t_s(), Pose2::IDENTITY, &points);
        }
        self.scans.push(ScanPose {
            t_ns: scan.t_ns,
            submap: 0,
            local: Pose2::IDENTITY,
        });
        self.motion.start(scan.t_s(), scan.odometry);
    }

    /// Whether a scan of `kind` is registered by its surfaces (`surfaces.rs`): only without
    /// odometry.
    fn registers_by_surfaces(&self, kind: ScanKind) -> bool {
        self.options.odometry == OdometryMode::None && self.options.registration(kind).fit_surfaces
    }

    /// Registers a scan from its odometry or constant-velocity prediction.
    fn register(
        &mut self,
        scan: &Scan,
        last: LastScan,
        points: Vec<DVec2>,
        kind: ScanKind,
    ) -> Registered {
        let uses_odometry = self.options.odometry != OdometryMode::None;
        let prediction = self
            .motion
            .predict(scan.t_s(), scan.odometry, uses_odometry, last);
        let filtered = adaptive_filter(&points, &self.options.voxel_filter);
        let target = self.matching_submap();
        let best = match prediction {
            Prediction::Odometry(predicted) => {
                let w = self.odometry_weights(kind);
                let matched = if self.options.odometry == OdometryMode::Weighted
                    && self.options.profile(kind).search_near_odometry
                {
                    self.match_near_odometry(target, &filtered, last.pose, predicted, w)
                } else {
                    self.match_scan(target, &filtered, predicted, w, kind)
                };
                self.odometry_fallback(target, &filtered, predicted, w, kind, matched)
            }
            Prediction::ConstantVelocity { moving, standing } => {
                let w = self.velocity_weights(kind);
                let moving = self.match_scan(target, &filtered, moving, w, kind);
                match standing {
                    Some(standing) => {
                        let standing = self.match_scan(target, &filtered, standing, w, kind);
                        if standing.score >= moving.score {
                            standing
                        } else {
                            moving
                        }
                    }
                    None => moving,
                }
            }
        };
        Registered {
            submap: target,
            pose: best.pose,
            score: best.score,
            points,
            node_points: None,
        }
    }

    /// The prior of an odometry prediction for a scan of `kind` (made only in `weighted` and
    /// `full` mode: the `none` arm is never reached).
    fn odometry_weights(&self, kind: ScanKind) -> MatchWeights {
        let prior = &self.options.prior;
        let profile = self.options.profile(kind);
        match self.options.odometry {
            OdometryMode::Full => MatchWeights {
                translation: prior.full,
                rotation: prior.full,
                function_tolerance: profile.refine_function_tolerance,
                ..Default::default()
            },
            OdometryMode::Weighted | OdometryMode::None => MatchWeights {
                translation: prior.weighted,
                rotation: prior.weighted,
                degeneracy_ratio: profile.weighted_degeneracy_ratio,
                function_tolerance: profile.refine_function_tolerance,
                ..Default::default()
            },
        }
    }

    /// The prior of a prediction without odometry, for a scan of `kind`.
    fn velocity_weights(&self, kind: ScanKind) -> MatchWeights {
        let registration = self.options.registration(kind);
        MatchWeights {
            translation: registration.prior_weight,
            rotation: registration.prior_weight,
            surfaces_only: registration.fit_surfaces,
            function_tolerance: self.options.profile(kind).refine_function_tolerance,
            ..Default::default()
        }
    }

    /// `matched`, or in `weighted` mode, for a profile with [`ScanProfile::odometry_fallback`],
    /// when it fits poorly and worse than the recent scans, the scan refined again from
    /// `predicted` with the prior [`OdometryFallback::gain`] times stronger.
    fn odometry_fallback(
        &self,
        target: usize,
        points: &[DVec2],
        predicted: Pose2,
        w: MatchWeights,
        kind: ScanKind,
        matched: refinement::Refined,
    ) -> refinement::Refined {
        let fallback = &self.options.odometry_fallback;
        let applies = self.options.odometry == OdometryMode::Weighted
            && self.options.profile(kind).odometry_fallback
            && matched.score < fallback.score
            && matched.score < self.motion.recent_score() - fallback.drop;
        if !applies {
            return matched;
        }
        let held = MatchWeights {
            translation: w.translation * fallback.gain,
            rotation: w.rotation * fallback.gain,
            ..w
        };
        refinement::refine(
            &self.submaps[target].grid,
            points,
            predicted,
            predicted,
            held,
        )
    }

    /// Refines `predicted` against submap `target`, with a branch-and-bound rescue when the
    /// fit is poor (except in `full` mode, which trusts the prediction).
    fn match_scan(
        &mut self,
        target: usize,
        points: &[DVec2],
        predicted: Pose2,
        w: MatchWeights,
        kind: ScanKind,
    ) -> refinement::Refined {
        let grid = &self.submaps[target].grid;
        let mut best = refinement::refine(grid, points, predicted, predicted, w);
        let rescue = self.options.rescue;
        let window = Window {
            linear_m: self.options.registration(kind).rescue_window_m,
            angular_rad: rescue.window_deg.to_radians(),
        };
        if best.score < rescue.poor_score
            && self.options.odometry != OdometryMode::Full
            && let Some(seed) = self.rescue(target, points, predicted, window)
        {
            let grid = &self.submaps[target].grid;
            let again = refinement::refine(grid, points, seed, seed, w);
            if again.score > best.score + rescue.margin {
                best = again;
            }
        }
        best
    }

    /// Refines `predicted`, which moved from `last` (both in submap `target`'s frame), and
    /// the best pose a correlative search finds in the window around it ([`OdometrySearch`]),
    /// both with the prediction as prior, and keeps the prediction's unless the other fits
    /// better by [`OdometrySearch::margin`].
    fn match_near_odometry(
        &self,
        target: usize,
        points: &[DVec2],
        last: Pose2,
        predicted: Pose2,
        w: MatchWeights,
    ) -> refinement::Refined {
        let o = self.options.odometry_search;
        let window = o.window_for(last.inverse() * predicted);
        let penalty = search::Penalty {
            translation_per_m: o.translation_cost,
            rotation_per_rad: o.rotation_cost,
        };
        let grid = &self.submaps[target].grid;
        // The prediction's refinement and the search with its own are independent: on
        // rayon's pool side by side (a thread spawned per scan would cost a fifth of the work).
        let (kept, moved) = rayon::join(
            || refinement::refine(grid, points, predicted, predicted, w),
            || {
                let grids = Precomputed::for_search(grid, o.depth, points, predicted, window);
                search::search_near(&grids, points, predicted, window, 0.0, penalty)
                    .map(|found| refinement::refine(grid, points, found.pose, predicted, w))
            },
        );
        match moved {
            Some(moved) if moved.score > kept.score + o.margin => moved,
            _ => kept,
        }
    }

    /// A branch-and-bound seed within `window` of `predicted` for a poorly fitting scan.
    fn rescue(
        &mut self,
        target: usize,
        points: &[DVec2],
        predicted: Pose2,
        window: Window,
    ) -> Option<Pose2> {
        let nodes = self.submaps[target].nodes;
        let fresh = matches!(&self.rescue_grids, Some(r) if r.submap == target && r.nodes == nodes);
        if !fresh {
            self.rescue_grids = Some(RescueGrids {
                submap: target,
                nodes,
                grids: Precomputed::new(&self.submaps[target].grid, self.options.rescue.depth),
            });
        }
        let grids = &self.rescue_grids.as_ref()?.grids;
        search::search(
            grids,
            points,
            predicted,
            window,
            self.options.rescue.min_score,
        )
        .map(|m| m.pose)
    }

    /// Whether a scan at `t_s` matched at `pose` is far enough from the last node to become
    /// one.
    fn moved_enough(&self, t_s: f64, pose: Pose2, kind: ScanKind) -> bool {
        let Some(last) = self.last_node else {
            return true;
        };
        let filter = &self.options.motion_filter;
        let d = last.pose.inverse() * pose;
        d.translation().length() > filter.distance_m
            || d.theta_rad.abs() > filter.angle_deg.to_radians()
            || t_s - last.t_s > self.options.registration(kind).node_every_s
    }

    /// A node's points from a scan's returns: thinned, and for a profile with
    /// [`ScanProfile::join_surfaces`] first joined along each surface.
    fn node_points(&self, points: &[DVec2], kind: ScanKind) -> Vec<DVec2> {
        let voxel_m = self.options.voxel_filter.voxel_m;
        if self.options.profile(kind).join_surfaces {
            let densify_options = &self.options.densify;
            let joined = densify(
                points,
                densify_options.max_gap_m,
                densify_options.min_angle_deg.to_radians(),
                voxel_m,
            );
            voxel_filter(&joined, voxel_m)
        } else {
            voxel_filter(points, voxel_m)
        }
    }

    /// Optimises once more and returns the trajectory and the map.
    pub fn finish(mut self) -> SlamResult {
        if self.options.loop_closure {
            self.graph.optimize(self.options.global.final_iterations);
        }
        let trajectory = Trajectory {
            poses: self
                .scans
                .iter()
                .map(|s| Stamped {
                    t_ns: s.t_ns,
                    pose: self.graph.submaps[s.submap]
                        * (self.submaps[s.submap].local.inverse() * s.local),
                })
                .collect(),
        };
        let mut map = ProbabilityGrid::new(self.options.resolution_m, DVec2::ZERO);
        for (node, global) in self.nodes.iter().zip(&self.graph.nodes) {
            let world: Vec<DVec2> = node
                .points
                .iter()
                .map(|&p| global.transform_point(p))
                .collect();
            map.insert(global.translation(), &world);
        }
        SlamResult {
            trajectory,
            map,
            loop_closures: self.loop_closures,
            nodes: self.nodes.len(),
            submaps: self.submaps.len(),
        }
    }
}

#[cfg(test)]
pub(crate) mod tests;
