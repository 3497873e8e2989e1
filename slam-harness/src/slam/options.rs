//! Every setting of the SLAM, in one typed value: the five a user picks ([`SlamOptions`]'s
//! first fields) and the tuned values of each stage below them, grouped as Cartographer's
//! `trajectory_builder_2d` and `pose_graph` options are. `report.json` holds the whole value,
//! so the settings that produced a result are beside it. How each tuned value was chosen,
//! with the runs that chose it: `docs/tuning-history.md`.

use serde::{Deserialize, Serialize};
use sim::field::FieldError;

/// How much the SLAM relies on odometry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OdometryMode {
    /// Scan matching is the only source of motion (the paper's "no odom").
    None,
    /// Odometry predicts each pose; scan matching corrects it.
    Weighted,
    /// Odometry dominates; scan matching only nudges.
    Full,
}

impl std::str::FromStr for OdometryMode {
    type Err = sim::field::UnknownName;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "none" => Ok(OdometryMode::None),
            "weighted" => Ok(OdometryMode::Weighted),
            "full" => Ok(OdometryMode::Full),
            other => Err(sim::field::UnknownName {
                what: "odometry mode",
                name: other.to_string(),
                known: "none, weighted, full",
            }),
        }
    }
}

/// The SLAM's settings. Defaults work on every shipped world and on the MIT CSAIL log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SlamOptions {
    /// Submap cell size, metres. (default: 0.05)
    pub resolution_m: f64,
    /// Nodes per submap; a new submap starts when the newest is half full, so each node
    /// lands in two. (default: 90, Cartographer's `num_range_data`)
    pub nodes_per_submap: usize,
    /// A submap also ends when its nodes have moved this far from one to the next, metres:
    /// a log whose scans lie a metre apart would otherwise put 90 m of path, and its drift,
    /// into one rigid submap. (default: 18, Cartographer's 90 nodes at its motion filter's
    /// 0.2 m)
    pub submap_path_m: f64,
    /// Returns farther than this are dropped, metres. (default: 25)
    pub max_range_m: f64,
    /// Odometry reliance. (default: none)
    pub odometry: OdometryMode,
    /// Whether loop closure runs. (default: true)
    pub loop_closure: bool,
    /// Cartographer's adaptive voxel filter, applied before matching.
    pub voxel_filter: VoxelFilter,
    /// When a scan becomes a node.
    pub motion_filter: MotionFilter,
    /// The prediction's prior in the refinement, per odometry mode.
    pub prior: PriorWeights,
    /// The branch-and-bound search that rescues a poorly fitting scan.
    pub rescue: Rescue,
    /// The correlative search around each odometry prediction in `weighted` mode.
    pub odometry_search: OdometrySearch,
    /// Matched poses the constant-velocity prediction averages over (a quarter second at
    /// 40 Hz: differencing consecutive noisy poses feeds their noise back). (default: 10)
    pub velocity_window: usize,
    /// Weight of the newest score in the running mean of match scores (a ten-scan memory).
    /// (default: 0.1)
    pub score_smoothing: f64,
    /// Scans whose returns are at least this far apart in bearing (median) are coarse or
    /// sparse; a 0.25° LiDAR is dense, degrees. (default: 0.4)
    pub sparse_step_deg: f64,
    /// Of those, the ones whose returns span at most this much bearing are sparse, as a
    /// heatmap's per-column peaks over its 100° are; the wider ones (a 0.5° or 1° laser's
    /// 180°) are coarse, degrees. (default: 135)
    pub sparse_max_fov_deg: f64,
    /// How dense scans are handled.
    pub dense: ScanProfile,
    /// How coarse scans are handled.
    pub coarse: ScanProfile,
    /// How sparse scans are handled.
    pub sparse: ScanProfile,
    /// The sparse profile's joining of returns along surfaces ([`ScanProfile::join_surfaces`]).
    pub densify: Densify,
    /// The sparse profile's test for ambiguous loop closures
    /// ([`ScanProfile::reject_ambiguous_closures`]).
    pub ambiguity: Ambiguity,
    /// The sparse profile's stronger odometry prior in `weighted` mode
    /// ([`ScanProfile::odometry_fallback`]).
    pub odometry_fallback: OdometryFallback,
    /// The pose search before refinement of a scan registered with
    /// [`Registration::fit_surfaces`].
    pub pose_search: PoseSearch,
    /// Loop closure and the pose graph.
    pub global: GlobalOptions,
}

impl Default for SlamOptions {
    fn default() -> Self {
        SlamOptions {
            resolution_m: 0.05,
            nodes_per_submap: 90,
            submap_path_m: 18.0,
            max_range_m: 25.0,
            odometry: OdometryMode::None,
            loop_closure: true,
            voxel_filter: VoxelFilter::default(),
            motion_filter: MotionFilter::default(),
            prior: PriorWeights::default(),
            rescue: Rescue::default(),
            odometry_search: OdometrySearch::default(),
            velocity_window: 10,
            score_smoothing: 0.1,
            sparse_step_deg: 0.4,
            sparse_max_fov_deg: 135.0,
            dense: ScanProfile::DENSE,
            coarse: ScanProfile::COARSE,
            sparse: ScanProfile::SPARSE,
            densify: Densify::default(),
            ambiguity: Ambiguity::default(),
            odometry_fallback: OdometryFallback::default(),
            pose_search: PoseSearch::default(),
            global: GlobalOptions::default(),
        }
    }
}

impl SlamOptions {
    /// These options with `KEY=VALUE` assignments applied in order (`bindsim slam --set`,
    /// e.g. `resolution_m=0.1`, `sparse.registration.prior_weight=3`), validated.
    pub fn with_overrides(&self, assignments: &[String]) -> Result<SlamOptions, FieldError> {
        let options = sim::field::with_overrides(self, assignments)?;
        options.validate()?;
        Ok(options)
    }

    /// Checks that every setting is usable: every number finite and not negative (each is a
    /// length, angle, weight, score or count), the grid, step and count settings positive,
    /// and the searches bounded (a grid finer than 5 mm, or a pose search of more than
    /// 10,000 offsets per axis, would take the machine's memory or time, not give a result).
    pub fn validate(&self) -> Result<(), FieldError> {
        let tree = serde_json::to_value(self)
            .unwrap_or_else(|e| unreachable!("the options serialise: {e}"));
        non_negative_numbers(&tree, "")?;
        FieldError::first_failed(&[
            (
                self.resolution_m >= 0.005,
                "resolution_m",
                "must be at least 0.005 m",
            ),
            (
                self.nodes_per_submap >= 2,
                "nodes_per_submap",
                "must be at least 2",
            ),
            (self.max_range_m > 0.0, "max_range_m", "must be positive"),
            (
                self.submap_path_m > 0.0,
                "submap_path_m",
                "must be positive",
            ),
            (
                self.velocity_window >= 1,
                "velocity_window",
                "must be at least 1",
            ),
            (
                self.score_smoothing > 0.0 && self.score_smoothing <= 1.0,
                "score_smoothing",
                "must be in (0, 1]",
            ),
            (
                self.voxel_filter.voxel_m > 0.0,
                "voxel_filter.voxel_m",
                "must be positive",
            ),
            (
                self.voxel_filter.max_voxel_m >= self.voxel_filter.voxel_m,
                "voxel_filter.max_voxel_m",
                "must be at least voxel_filter.voxel_m",
            ),
        ])?;
        self.validate_searches_and_graph()
    }

    /// [`SlamOptions::validate`]'s checks of the searches' settings and the pose graph's.
    fn validate_searches_and_graph(&self) -> Result<(), FieldError> {
        let p = &self.pose_search;
        let g = &self.global;
        let steps = |half: f64, step: f64| half / step <= 10_000.0;
        let bad_loop_depth = [
            ("dense.loop_depth", &self.dense),
            ("coarse.loop_depth", &self.coarse),
            ("sparse.loop_depth", &self.sparse),
        ]
        .into_iter()
        .find(|(_, p)| !(1..=12).contains(&p.loop_depth))
        .map(|(field, _)| field);
        FieldError::first_failed(&[
            (
                (1..=12).contains(&self.rescue.depth),
                "rescue.depth",
                "must be 1 to 12",
            ),
            (
                (1..=12).contains(&self.odometry_search.depth),
                "odometry_search.depth",
                "must be 1 to 12",
            ),
            (
                bad_loop_depth.is_none(),
                bad_loop_depth.unwrap_or("loop_depth"),
                "must be 1 to 12",
            ),
            (
                p.rotation_step_deg > 0.0 && steps(p.rotation_deg, p.rotation_step_deg),
                "pose_search.rotation_step_deg",
                "must be positive and at most 10,000 steps across pose_search.rotation_deg",
            ),
            (
                p.translation_step_m > 0.0 && steps(p.translation_m, p.translation_step_m),
                "pose_search.translation_step_m",
                "must be positive and at most 10,000 steps across pose_search.translation_m",
            ),
            (
                g.closure_every_nodes >= 1,
                "global.closure_every_nodes",
                "must be at least 1",
            ),
            (
                g.optimize_every_nodes >= 1,
                "global.optimize_every_nodes",
                "must be at least 1",
            ),
            (
                g.optimize_work_per_interval >= 1,
                "global.optimize_work_per_interval",
                "must be at least 1",
            ),
        ])
    }

    /// The kind of a scan whose returns lie `step_rad` apart in bearing (median) over
    /// `fov_rad`.
    pub fn kind(&self, step_rad: f64, fov_rad: f64) -> ScanKind {
        if step_rad < self.sparse_step_deg.to_radians() {
            ScanKind::Dense
        } else if fov_rad > self.sparse_max_fov_deg.to_radians() {
            ScanKind::Coarse
        } else {
            ScanKind::Sparse
        }
    }

    /// The profile of a scan of `kind`.
    pub fn profile(&self, kind: ScanKind) -> &ScanProfile {
        match kind {
            ScanKind::Dense => &self.dense,
            ScanKind::Coarse => &self.coarse,
            ScanKind::Sparse => &self.sparse,
        }
    }

    /// How a scan of `kind` is registered: its profile's way without odometry, the dense
    /// profile's with it (the odometry then does the sparse way's work).
    pub fn registration(&self, kind: ScanKind) -> &Registration {
        match self.odometry {
            OdometryMode::None => &self.profile(kind).registration,
            OdometryMode::Weighted | OdometryMode::Full => &self.dense.registration,
        }
    }
}

/// The first number under `tree` that is negative or not finite, named by its path.
fn non_negative_numbers(tree: &serde_json::Value, path: &str) -> Result<(), FieldError> {
    match tree {
        serde_json::Value::Object(fields) => fields.iter().try_for_each(|(name, v)| {
            let at = if path.is_empty() {
                name.clone()
            } else {
                format!("{path}.{name}")
            };
            non_negative_numbers(v, &at)
        }),
        serde_json::Value::Number(n) => match n.as_f64() {
            Some(x) if x >= 0.0 && x.is_finite() => Ok(()),
            _ => Err(FieldError::new(path, "must be a finite number ≥ 0")),
        },
        _ => Ok(()),
    }
}

/// What a scan is, from its returns alone ([`SlamOptions::kind`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScanKind {
    /// A LiDAR's, finer than [`SlamOptions::sparse_step_deg`].
    Dense,
    /// A coarser laser's over a wide field of view: the 0.5° and 1° scans of the classic
    /// real logs.
    Coarse,
    /// A heatmap's per-column peaks: a hundred returns over its 100°.
    Sparse,
}

/// What differs between dense scans (a LiDAR's), coarse ones (an older laser's) and sparse
/// ones (a heatmap's hundred peaks).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScanProfile {
    /// Join returns along each surface before insertion ([`crate::scan::densify`]), so one
    /// return per column marks a whole wall. Dense scans already do; joining their
    /// long-range returns would fill doorways.
    pub join_surfaces: bool,
    /// Least score (mean probability, 0–1) of a loop closure: Cartographer's 0.55; sparse
    /// scans alias at that (identical desk clusters) and need 0.65.
    pub loop_min_score: f64,
    /// Half-width of the loop-closure search in rotation, degrees (Cartographer: 30). The
    /// search's cost is linear in it. On Intel and ACES every closure found at 25° lies
    /// within 15° (CSAIL keeps all but 3 of 307); a heatmap's closures on the lab world fit
    /// better at 25°.
    pub loop_window_deg: f64,
    /// Drop a loop closure when a pose [`Ambiguity::min_shift_m`] away fits nearly as well
    /// (along a featureless corridor). Dense scans' 30 m reach rarely aliases.
    pub reject_ambiguous_closures: bool,
    /// In `weighted` mode, refine a poorly fitting scan again with a stronger odometry prior
    /// ([`OdometryFallback`]). Off for dense scans: real odometry stalls and jumps.
    pub odometry_fallback: bool,
    /// In `weighted` mode, place the scan by a correlative search around its odometry
    /// prediction before refinement ([`OdometrySearch`]). A coarse laser's logs need it: their
    /// odometry errs by degrees over a turn. A heatmap's hundred returns alias in the window,
    /// and a dense LiDAR's refinement already holds its pose on the shipped worlds.
    pub search_near_odometry: bool,
    /// In `weighted` mode, directions the scan constrains less than this fraction of its
    /// best keep the odometry's value ([`crate::slam::refinement::MatchWeights::degeneracy_ratio`];
    /// 0: off). A heatmap's 100°/5 m view of a corridor fixes nothing along it, and the
    /// odometry is the better estimate there. A coarse laser's 180° and 25 m rarely leave a
    /// direction free, and the test, in mixed units (m, m, rad), holds its well-constrained
    /// shifts at a 5 %-noisy odometry: off for coarse scans (docs/slam.md, § Real logs).
    pub weighted_degeneracy_ratio: f64,
    /// A loop closure enters the graph only once another closure of a nearby node agrees
    /// with it ([`Confirmation`]).
    pub confirm_closures: bool,
    /// The node's points a loop-closure search scores and refines (Cartographer's
    /// `loop_closure_adaptive_voxel_filter`).
    pub loop_points: VoxelFilter,
    /// Levels of the precomputed grids of a finished submap of these scans, which its
    /// loop-closure searches read. The search's best score is the same at any depth, but
    /// not its speed: a level's bound prunes only where its cells are small beside the
    /// window, and every level is built and kept for each finished submap. For coarse scans
    /// 5 (the coarsest cells 16 × 5 cm against the window's ±2 m) ran the real logs 1.04–1.26×
    /// as fast as 8 (two sets of side-by-side runs), and 1.1–1.2× as fast as 4. Dense and sparse scans keep 8: of poses
    /// that score exactly alike, the search keeps the first it reaches, which depends on the
    /// depth, and 5 moved six shipped scenarios by up to 0.3 mm (docs/slam.md,
    /// § Throughput on two cores).
    pub loop_depth: usize,
    /// The refinement of these scans ends once a step lowers its cost by at most this
    /// fraction ([`crate::slam::refinement::MatchWeights::function_tolerance`]; 0: by step
    /// size alone). Coarse scans: 1e-5; the real logs' refinements ran 28 of their 30
    /// iterations without one. Ceres Solver's default, 1e-6, measured the same on the seed
    /// sets, but its one MIT CSAIL raw run came to 0.159 m, over the 0.15 m its test holds
    /// (that run moves between 0.10 and 0.22 m with the tolerance). Dense and sparse scans
    /// keep 0: a sparse scan's flat fit stops early, and four heatmap scenarios moved by up
    /// to 4.5 cm (docs/slam.md, § Throughput on two cores).
    pub refine_function_tolerance: f64,
    /// How scans of this kind are registered without odometry (see
    /// [`SlamOptions::registration`]).
    pub registration: Registration,
}

impl ScanProfile {
    /// Dense scans: Cartographer's way.
    pub const DENSE: ScanProfile = ScanProfile {
        join_surfaces: false,
        loop_min_score: 0.55,
        loop_window_deg: 15.0,
        reject_ambiguous_closures: false,
        odometry_fallback: false,
        search_near_odometry: false,
        weighted_degeneracy_ratio: 0.1,
        confirm_closures: false,
        loop_points: VoxelFilter::LOOP_CLOSURE,
        loop_depth: 8,
        refine_function_tolerance: 0.0,
        registration: Registration {
            fit_surfaces: false,
            prior_weight: 0.3,
            rescue_window_m: 0.5,
            node_every_s: 5.0,
            loop_window_m: 2.0,
        },
    };

    /// Coarse scans: Cartographer's way, with the returns joined along surfaces (at 1° and
    /// 10 m they lie 17 cm apart), the search around each odometry prediction, and a lower
    /// loop score: a submap of scans a metre apart sees each wall cell a few times, so its
    /// probabilities stay lower than a dense LiDAR's, and at 0.55 most true closures on the
    /// real logs were refused (measured in docs/slam.md, § Real logs).
    pub const COARSE: ScanProfile = ScanProfile {
        join_surfaces: true,
        search_near_odometry: true,
        weighted_degeneracy_ratio: 0.0,
        confirm_closures: true,
        loop_min_score: 0.5,
        loop_depth: 5,
        refine_function_tolerance: 1e-5,
        ..ScanProfile::DENSE
    };

    /// Sparse scans.
    pub const SPARSE: ScanProfile = ScanProfile {
        join_surfaces: true,
        loop_min_score: 0.65,
        loop_window_deg: 25.0,
        reject_ambiguous_closures: true,
        odometry_fallback: true,
        search_near_odometry: false,
        weighted_degeneracy_ratio: 0.1,
        confirm_closures: false,
        loop_points: VoxelFilter::LOCAL,
        loop_depth: 8,
        refine_function_tolerance: 0.0,
        registration: Registration {
            fit_surfaces: true,
            prior_weight: 1.0,
            rescue_window_m: 0.15,
            node_every_s: 0.5,
            loop_window_m: 0.5,
        },
    };
}

/// How a scan is placed in the map when no new odometry reading predicts it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Registration {
    /// The sparse way: the prediction is a unicycle arc of the base corrected by a
    /// scan-to-scan match ([`crate::slam::scan_to_scan`]), returns on moving objects are left out
    /// ([`crate::slam::moving_objects`]), a rotation and a translation search ([`PoseSearch`]) precede the
    /// refinement, and the refinement (and loop closure) fits the map's surfaces
    /// ([`crate::slam::refinement::MatchWeights::surfaces_only`]). Otherwise: a constant-velocity
    /// prediction refined against the probabilities.
    pub fit_surfaces: bool,
    /// Prior weight of the prediction, translation and rotation alike: the sparse way's
    /// hundred returns jump by centimetres where the view changes fast, and the unicycle
    /// prediction is the steadier of the two.
    pub prior_weight: f64,
    /// How far the rescue search reaches from the prediction, metres; a sparse scan running
    /// into new ground fits poorly at the right pose and a wide search slides it back.
    pub rescue_window_m: f64,
    /// A scan becomes a node after this long even if it seems not to move, seconds; a
    /// sparse one often enough that a robot starting down a corridor is not held at the
    /// start by a map that never grows.
    pub node_every_s: f64,
    /// Half-width of the loop-closure search, metres (Cartographer: 7; the shipped office's
    /// identical desk clusters alias at that, and a sparse view of one wall at more than
    /// half a metre).
    pub loop_window_m: f64,
}

/// Cartographer's adaptive voxel filter: the coarsest voxel up to `max_voxel_m` that keeps
/// at least `min_points` points.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VoxelFilter {
    /// The finest voxel, also the voxel of a node's points and the spacing of joined
    /// returns, metres. (default: 0.025)
    pub voxel_m: f64,
    /// Points to keep at least. (default: 200, Cartographer's `min_num_points`)
    pub min_points: usize,
    /// The coarsest voxel, metres. (default: 0.5, Cartographer's `max_length`)
    pub max_voxel_m: f64,
}

impl VoxelFilter {
    /// Local SLAM's (the default).
    pub const LOCAL: VoxelFilter = VoxelFilter {
        voxel_m: 0.025,
        min_points: 200,
        max_voxel_m: 0.5,
    };

    /// Cartographer's `loop_closure_adaptive_voxel_filter`: half the points, so half the
    /// search, of [`VoxelFilter::LOCAL`]. A heatmap's node (its peaks joined along
    /// surfaces) keeps local SLAM's: thinned to a hundred, its loop closures on the shipped
    /// worlds err more (lab, weighted: 5.2 → 6.8 cm APE).
    pub const LOOP_CLOSURE: VoxelFilter = VoxelFilter {
        voxel_m: 0.025,
        min_points: 100,
        max_voxel_m: 0.9,
    };
}

impl Default for VoxelFilter {
    fn default() -> Self {
        VoxelFilter::LOCAL
    }
}

/// A scan becomes a node when it moved or turned this much since the last node, or
/// [`Registration::node_every_s`] passed (Cartographer's `motion_filter`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotionFilter {
    /// Metres. (default: 0.2, Cartographer's `max_distance_meters`)
    pub distance_m: f64,
    /// Degrees. (default: 1, Cartographer's `max_angle_radians`)
    pub angle_deg: f64,
}

impl Default for MotionFilter {
    fn default() -> Self {
        MotionFilter {
            distance_m: 0.2,
            angle_deg: 1.0,
        }
    }
}

/// Prior weights of an odometry prediction, translation and rotation alike (without
/// odometry: [`Registration::prior_weight`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PriorWeights {
    /// `weighted`: odometry leads, scans decide. (default: 1)
    pub weighted: f64,
    /// `full`: odometry dominates. (default: 1000)
    pub full: f64,
}

impl Default for PriorWeights {
    fn default() -> Self {
        PriorWeights {
            weighted: 1.0,
            full: 1000.0,
        }
    }
}

/// A scan that fits poorly after refinement (as after a large unpredicted motion) seeds a
/// second refinement from a branch-and-bound search around its prediction (radius:
/// [`Registration::rescue_window_m`]); not in `full` mode, which trusts the prediction.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rescue {
    /// A fit below this (mean probability) is poor. (default: 0.35)
    pub poor_score: f64,
    /// The rescued fit replaces the first only when better by this: in corridors a shifted
    /// pose fits almost as well. (default: 0.1)
    pub margin: f64,
    /// Half-width of the search in rotation, degrees. (default: 20)
    pub window_deg: f64,
    /// Least score of the search's answer. (default: 0.3)
    pub min_score: f64,
    /// Levels of the search's precomputed grids. (default: 4)
    pub depth: usize,
}

impl Default for Rescue {
    fn default() -> Self {
        Rescue {
            poor_score: 0.35,
            margin: 0.1,
            window_deg: 20.0,
            min_score: 0.3,
            depth: 4,
        }
    }
}

/// In `weighted` mode each scan is first placed by a correlative search (branch and bound on
/// the matching submap, [`crate::slam::search::search_near`]) in a window around its
/// odometry prediction, then refined from there: Cartographer's
/// `use_online_correlative_scan_matching`, with the window sized from an assumed odometry
/// error per step rather than fixed. A real log's odometry errs by degrees over a turn, which
/// at 10 m puts the returns tens of centimetres off, far beyond the few cells within which
/// refinement on the bicubic grid converges. The assumed error is the benchmark recipe's
/// (Kümmerle et al., "On measuring the accuracy of SLAM algorithms", Auton. Robots 2009: 5 %
/// of distance, 5 % of rotation + 0.01 rad/m of heading, 1σ), looser than most wheel
/// odometry.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OdometrySearch {
    /// Assumed translation error per metre travelled, 1σ. (default: 0.05)
    pub translation_share: f64,
    /// Assumed rotation error per radian turned, 1σ. (default: 0.05)
    pub rotation_share: f64,
    /// Assumed heading error per metre travelled, 1σ, rad/m. (default: 0.01)
    pub heading_rad_per_m: f64,
    /// Half-width of the window in σ. (default: 4)
    pub sigmas: f64,
    /// The least half-width in translation, metres. (default: 0.1, Cartographer's
    /// `linear_search_window`)
    pub min_linear_m: f64,
    /// The least half-width in rotation, degrees. (default: 2)
    pub min_angular_deg: f64,
    /// Cartographer's `translation_delta_cost_weight`, 1/m. (default: 0.1)
    pub translation_cost: f64,
    /// Cartographer's `rotation_delta_cost_weight`, 1/rad. (default: 0.1)
    pub rotation_cost: f64,
    /// The searched pose, refined, replaces the refined prediction only when it fits better
    /// (mean probability) by this. (default: 0: the better fit wins)
    pub margin: f64,
    /// Levels of the search's precomputed grids (the answer is the same at any depth; this
    /// one is the fastest on the shipped logs). (default: 2)
    pub depth: usize,
}

impl Default for OdometrySearch {
    fn default() -> Self {
        OdometrySearch {
            translation_share: 0.05,
            rotation_share: 0.05,
            heading_rad_per_m: 0.01,
            sigmas: 4.0,
            min_linear_m: 0.1,
            min_angular_deg: 2.0,
            translation_cost: 0.1,
            rotation_cost: 0.1,
            margin: 0.0,
            depth: 2,
        }
    }
}

impl OdometrySearch {
    /// The window around a prediction `increment` (sensor frame) from the last scan.
    pub fn window_for(&self, increment: sim::Pose2) -> crate::slam::search::Window {
        let distance_m = increment.translation().length();
        let linear_m = self.sigmas * self.translation_share * distance_m;
        let angular_rad = self.sigmas
            * (self.rotation_share * increment.theta_rad.abs()
                + self.heading_rad_per_m * distance_m);
        crate::slam::search::Window {
            linear_m: linear_m.max(self.min_linear_m),
            angular_rad: angular_rad.max(self.min_angular_deg.to_radians()),
        }
    }
}

/// The sparse profile's returns are joined along a surface when closer than this, so a
/// heatmap's one return per column marks the whole wall (at 5 m and grazing incidence a
/// 128-column, 100° heatmap's returns are ~0.25–0.3 m apart).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Densify {
    /// Metres. (default: 0.3)
    pub max_gap_m: f64,
    /// Segments closer to the beam than this are depth jumps, not surfaces, degrees.
    /// (default: 8)
    pub min_angle_deg: f64,
}

impl Default for Densify {
    fn default() -> Self {
        Densify {
            max_gap_m: 0.3,
            min_angle_deg: 8.0,
        }
    }
}

/// A loop closure is ambiguous when a pose at least `min_shift_m` from the match fits within
/// `margin` of it: a ratio test, as in place recognition.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ambiguity {
    /// Metres. (default: 0.25)
    pub min_shift_m: f64,
    /// Mean probability, 0–1. (default: 0.05)
    pub margin: f64,
}

impl Default for Ambiguity {
    fn default() -> Self {
        Ambiguity {
            min_shift_m: 0.25,
            margin: 0.05,
        }
    }
}

/// In `weighted` mode a sparse scan that fits poorly and clearly worse than the recent ones
/// is refined again with the odometry prior `gain` times stronger: its pull is then not to be
/// trusted, and odometry's short-term increment is good to a few per cent.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OdometryFallback {
    /// Poorly: below this score. (default: 0.45)
    pub score: f64,
    /// Clearly worse: this far under the running mean of scores. (default: 0.1)
    pub drop: f64,
    /// (default: 10)
    pub gain: f64,
}

impl Default for OdometryFallback {
    fn default() -> Self {
        OdometryFallback {
            score: 0.45,
            drop: 0.1,
            gain: 10.0,
        }
    }
}

/// For a scan registered with [`Registration::fit_surfaces`]: the rotation within
/// `rotation_deg` of its prediction that fits the submap's surfaces best
/// ([`crate::slam::search::best_rotation`]), then the translation within `translation_m` of
/// that ([`crate::slam::search::best_translation`]), then refinement from there. A scan
/// whose surfaces fix one direction only (a corridor's walls) keeps to the line through its
/// prediction along that direction — always while the map is young, and later unless
/// leaving it fits better by `line_margin`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseSearch {
    /// Degrees. (default: 5)
    pub rotation_deg: f64,
    /// Degrees. (default: 0.25)
    pub rotation_step_deg: f64,
    /// Metres. (default: 0.2)
    pub translation_m: f64,
    /// Metres. (default: 0.025)
    pub translation_step_m: f64,
    /// A scan fixes one direction only when its weaker direction is fixed less than this
    /// fraction as well as the other ([`crate::scan::fixed_direction`]). (default: 0.04)
    pub line_ratio: f64,
    /// The map is young while it holds fewer nodes than this (its first ~3 s): a map of a
    /// few scans holds its walls as a comb of hit and missed cells, and along walls that fix
    /// nothing the search would pick an offset by that grain. (default: 6)
    pub line_only_nodes: usize,
    /// Mean fit, 0–1. (default: 0.01)
    pub line_margin: f64,
}

impl Default for PoseSearch {
    fn default() -> Self {
        PoseSearch {
            rotation_deg: 5.0,
            rotation_step_deg: 0.25,
            translation_m: 0.2,
            translation_step_m: 0.025,
            line_ratio: 0.04,
            line_only_nodes: 6,
            line_margin: 0.01,
        }
    }
}

/// Global SLAM: loop closure by branch and bound against finished submaps, and the sparse
/// pose graph (Cartographer's `pose_graph` options).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GlobalOptions {
    /// Every this many nodes is searched for loop closures. (default: 3)
    pub closure_every_nodes: usize,
    /// Finished submaps farther than this from the node are not searched, metres.
    /// (default: 10)
    pub max_distance_m: f64,
    /// Of those, only the nearest this many are searched for a node: a drive that comes
    /// back adds submaps over the places it passed, and the search must not grow with
    /// them. (default: 8)
    pub max_submaps: usize,
    /// After this much path without a loop closure, metres, the loop search's window
    /// doubles in translation until one closes: the drift a first loop must absorb grows
    /// with the path before it (ACES with noisy odometry: three seeds of ten missed theirs at
    /// 2 m). (default: 60)
    pub widen_after_m: f64,
    /// The graph is optimised every this many nodes. (default: 30)
    pub optimize_every_nodes: usize,
    /// Block updates one factorisation of the graph may make at that interval: past it the
    /// interval grows in proportion (an optimisation 4 times the work waits 4 times as many
    /// nodes), so the optimisation's cost per node stays bounded where a drive revisits a
    /// building over and over and its submaps fill the factor in. Far above any single pass
    /// of the real logs (Intel's largest is 5,461; ACES, CSAIL and MIT raw stay under
    /// 1,000), near Intel's third pass over itself. (default: 200000)
    pub optimize_work_per_interval: usize,
    /// Gauss–Newton iterations then. (default: 10)
    pub iterations: usize,
    /// ... and at the end of the run. (default: 30)
    pub final_iterations: usize,
    /// A node's constraint to the submaps it was inserted into (Cartographer's
    /// `matcher_translation_weight`). (default: 500)
    pub intra_translation_weight: f64,
    /// (Cartographer's `matcher_rotation_weight`.) (default: 1600)
    pub intra_rotation_weight: f64,
    /// A loop closure's (Cartographer's `loop_closure_translation_weight`).
    /// (default: 11000)
    pub loop_translation_weight: f64,
    /// (Cartographer's `loop_closure_rotation_weight`.) (default: 100000)
    pub loop_rotation_weight: f64,
    /// Huber scale of loop-closure residuals. (default: 10, Cartographer's)
    pub loop_huber: f64,
    /// When two loop closures agree ([`ScanProfile::confirm_closures`]).
    pub confirmation: Confirmation,
}

/// Two loop closures agree when the motion between their nodes that they imply differs from
/// the current estimate's by at most this much, and are looked for among the closures of
/// the last `window_nodes` nodes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Confirmation {
    /// Nodes back that a closure waits for, or looks for, a partner. (default: 30)
    pub window_nodes: usize,
    /// Translation tolerance, metres. (default: 0.3)
    pub translation_m: f64,
    /// Rotation tolerance, degrees. (default: 3)
    pub rotation_deg: f64,
}

impl Default for Confirmation {
    fn default() -> Self {
        Confirmation {
            window_nodes: 30,
            translation_m: 0.3,
            rotation_deg: 3.0,
        }
    }
}

impl GlobalOptions {
    /// Nodes until the next optimisation after one whose factorisation made `work` block
    /// updates: `optimize_every_nodes`, stretched by `work / optimize_work_per_interval`
    /// (rounded up) past the budget.
    pub fn optimization_interval(&self, work: usize) -> usize {
        let scaled = (self.optimize_every_nodes as u128 * work as u128)
            .div_ceil(self.optimize_work_per_interval.max(1) as u128);
        self.optimize_every_nodes
            .max(usize::try_from(scaled).unwrap_or(usize::MAX))
    }
}

impl Default for GlobalOptions {
    fn default() -> Self {
        GlobalOptions {
            closure_every_nodes: 3,
            max_distance_m: 10.0,
            max_submaps: 8,
            widen_after_m: 60.0,
            optimize_every_nodes: 30,
            optimize_work_per_interval: 200_000,
            iterations: 10,
            final_iterations: 30,
            intra_translation_weight: 5e2,
            intra_rotation_weight: 1.6e3,
            loop_translation_weight: 1.1e4,
            loop_rotation_weight: 1e5,
            loop_huber: 10.0,
            confirmation: Confirmation::default(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_optimisation_interval_stretches_with_the_factor_s_work_past_its_budget() {
        let g = GlobalOptions::default();
        let budget = g.optimize_work_per_interval;
        assert_eq!(g.optimization_interval(0), 30);
        assert_eq!(g.optimization_interval(budget), 30);
        assert_eq!(g.optimization_interval(budget + 1), 31);
        assert_eq!(g.optimization_interval(4 * budget), 120);
        // No overflow at the extreme: 30 × work / budget, exactly, in 128 bits.
        let extreme = (30 * usize::MAX as u128).div_ceil(budget as u128);
        assert_eq!(g.optimization_interval(usize::MAX) as u128, extreme);
    }

    #[test]
    fn the_defaults_survive_json() {
        let options = SlamOptions::default();
        let json = serde_json::to_string(&options).expect("ok");
        let back: SlamOptions = serde_json::from_str(&json).expect("ok");
        assert_eq!(back, options);
    }

    #[test]
    fn a_partial_file_takes_defaults_and_an_unknown_field_is_named() {
        let options: SlamOptions =
            serde_json::from_str(r#"{"odometry": "weighted", "nodes_per_submap": 60}"#)
                .expect("ok");
        assert_eq!(options.odometry, OdometryMode::Weighted);
        assert_eq!(options.nodes_per_submap, 60);
        assert_eq!(options.sparse, ScanProfile::SPARSE);
        let err = serde_json::from_str::<SlamOptions>(r#"{"node_per_submap": 60}"#)
            .expect_err("an error");
        assert!(err.to_string().contains("node_per_submap"), "{err}");
    }

    #[test]
    fn overrides_change_the_named_field_and_bad_ones_are_named() {
        let base = SlamOptions::default();
        assert_eq!(base.validate(), Ok(()));
        let set =
            |a: &[&str]| base.with_overrides(&a.iter().map(|s| s.to_string()).collect::<Vec<_>>());
        let changed =
            set(&["resolution_m=0.1", "sparse.registration.prior_weight=3"]).expect("valid");
        assert_eq!(changed.resolution_m, 0.1);
        assert_eq!(changed.sparse.registration.prior_weight, 3.0);
        assert_eq!(changed.dense, base.dense);
        for (assignment, field) in [
            ("resolution_m=0", "resolution_m"),
            ("resolution_m=fine", "resolution_m"),
            ("resolutions_m=0.1", "resolutions_m"),
            ("rescue.poor_score=-1", "rescue.poor_score"),
            ("coarse.loop_depth=40", "coarse.loop_depth"),
            ("dense.loop_depth=0", "dense.loop_depth"),
            (
                "pose_search.translation_step_m=1e-9",
                "pose_search.translation_step_m",
            ),
            ("motion_filter.distance_m.x=1", "motion_filter.distance_m.x"),
            ("velocity_window", "velocity_window"),
        ] {
            let err = set(&[assignment]).expect_err(assignment);
            assert_eq!(err.field, field, "{assignment}: {err}");
        }
    }

    #[test]
    fn with_odometry_a_sparse_scan_is_registered_as_a_dense_one() {
        let mut options = SlamOptions::default();
        assert!(options.registration(ScanKind::Sparse).fit_surfaces);
        assert!(!options.registration(ScanKind::Dense).fit_surfaces);
        assert!(!options.registration(ScanKind::Coarse).fit_surfaces);
        options.odometry = OdometryMode::Weighted;
        assert_eq!(
            *options.registration(ScanKind::Sparse),
            ScanProfile::DENSE.registration
        );
        // ... but keeps the rest of its profile.
        assert_eq!(options.profile(ScanKind::Sparse).loop_min_score, 0.65);
    }

    #[test]
    fn a_scan_is_classified_by_its_bearing_step_and_field_of_view() {
        let options = SlamOptions::default();
        let kind =
            |step_deg: f64, fov_deg: f64| options.kind(step_deg.to_radians(), fov_deg.to_radians());
        // The simulated UST-20LX (0.25° over 270°), the real logs' lasers (0.5° and 1° over
        // 180°), a 128-column and a 64-column heatmap (0.78° and 1.56° over 100°).
        assert_eq!(kind(0.25, 270.0), ScanKind::Dense);
        assert_eq!(kind(0.5, 180.0), ScanKind::Coarse);
        assert_eq!(kind(1.0, 180.0), ScanKind::Coarse);
        assert_eq!(kind(0.78, 100.0), ScanKind::Sparse);
        assert_eq!(kind(1.56, 100.0), ScanKind::Sparse);
    }
}
