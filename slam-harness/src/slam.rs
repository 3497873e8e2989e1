//! The SLAM: local scan-to-submap matching and a global pose graph with loop closure, in
//! the manner of Cartographer's 2D SLAM (Hess et al., "Real-time loop closure in 2D LIDAR
//! SLAM", ICRA 2016).
//!
//! Local SLAM, per scan:
//! 1. adaptive voxel filter (at least 200 points with the coarsest voxel ≤ 0.5 m);
//! 2. prediction — `none`: constant velocity over the last ten matched poses (for a sparse
//!    scan, a unicycle arc of the base: see `SPARSE_MOTION_TIME_S`); `weighted` and `full`:
//!    the odometry increment since the last scan;
//!    a sparse scan without odometry then drops its returns on moving objects
//!    ([`crate::moving`]: where a scan 0.25–0.5 s earlier saw through) and is placed by a
//!    match against the scan ten before it, both ways ([`crate::scan_to_scan`]);
//! 3. refinement against the older of the two active submaps ([`crate::matcher`]), with the
//!    prediction as prior (weights 10 / 40; `full`: 1000 / 1000); a sparse scan without
//!    odometry is first turned to the rotation within ±5° of its prediction that fits the
//!    submap best ([`correlative::best_rotation`]), then moved to the translation within
//!    0.2 m that does ([`correlative::best_translation`]; a scan whose surfaces fix one
//!    direction only keeps to the line through its prediction along that direction unless
//!    leaving it fits better by 0.01, and in the map's first six nodes keeps to it always).
//!    If the result fits poorly (mean
//!    probability < 0.35, as after a large unpredicted motion), a branch-and-bound
//!    search (±0.5 m, ±20°; ±0.15 m for a sparse scan without odometry) seeds a second
//!    refinement, kept if it fits clearly better (+0.1).
//!    In `weighted` mode a sparse scan still fitting poorly (< 0.45, and 0.1 under the
//!    running mean of recent scores) is refined again with the odometry prior ten times
//!    stronger;
//! 4. motion filter: the scan becomes a node and is inserted into both active submaps when it
//!    moved 0.2 m or turned 1° since the last node, or 5 s passed (0.5 s for a sparse scan
//!    without odometry, which is also matched against the map's surfaces alone). A submap
//!    takes 90 nodes and a new one starts when the newest is half full, so each node lands in
//!    two. A sparse scan's returns (≥ 0.5° apart, as a heatmap's) are first joined along each
//!    surface ([`densify`]) so they mark whole walls.
//!
//! Global SLAM: every third node is matched by branch and bound (±2 m, ±25°; ±0.5 m for a
//! sparse scan without odometry) against every
//! finished submap within 10 m that it was not inserted into; a match scoring ≥ 0.55 (0.65
//! for a sparse scan) becomes a loop-closure constraint (Huber-robust) unless, for a sparse
//! scan, the fit is ambiguous (a pose ≥ 0.25 m away fits within 0.05 as well, as anywhere
//! along a featureless corridor). The graph ([`crate::pose_graph`]) is optimised every 30
//! nodes and at the end; every scan's pose is then its submap's global pose times its pose
//! in that submap.

use crate::correlative::{self, Line, Precomputed, Window};
use crate::grid::ProbabilityGrid;
use crate::matcher::{self, MatchWeights};
use crate::moving::RecentScans;
use crate::pose_graph::{Constraint, PoseGraph};
use crate::scan::{Scan, densify, fixed_direction, median_bearing_step_rad, voxel_filter};
use crate::scan_to_scan::ScanToScan;
use crate::trajectory::{Stamped, Trajectory};
use glam::DVec2;
use serde::{Deserialize, Serialize};
use sim::Pose2;
use std::collections::BTreeMap;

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
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "none" => Ok(OdometryMode::None),
            "weighted" => Ok(OdometryMode::Weighted),
            "full" => Ok(OdometryMode::Full),
            other => Err(format!(
                "unknown odometry mode \"{other}\" (none, weighted, full)"
            )),
        }
    }
}

/// SLAM settings: few, with defaults that work on every shipped world.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SlamConfig {
    /// Submap cell size, metres. (default: 0.05)
    pub resolution_m: f64,
    /// Nodes per submap. (default: 90, Cartographer's `num_range_data`; at 120 the heatmap
    /// without odometry did better on lab, 168.7 → 137.1 cm over seeds 0–11, but flat seed 2
    /// went 7.7 → 36.0: its first submap finished after the turn that closures against it
    /// mend.)
    pub nodes_per_submap: usize,
    /// Returns farther than this are dropped, metres. (default: 25)
    pub max_range_m: f64,
    /// Odometry reliance. (default: none)
    pub odometry: OdometryMode,
    /// Whether loop closure runs. (default: true)
    pub loop_closure: bool,
}

impl Default for SlamConfig {
    fn default() -> Self {
        SlamConfig {
            resolution_m: 0.05,
            nodes_per_submap: 90,
            max_range_m: 25.0,
            odometry: OdometryMode::None,
            loop_closure: true,
        }
    }
}

const MOTION_DISTANCE_M: f64 = 0.2;
const MOTION_ANGLE_RAD: f64 = 1.0 * std::f64::consts::PI / 180.0;
const MOTION_TIME_S: f64 = 5.0;
const POOR_MATCH: f64 = 0.35;
const RESCUE_MARGIN: f64 = 0.1;
/// How far the rescue search reaches from the prediction, metres.
const RESCUE_WINDOW_M: f64 = 0.5;
/// The rescue's reach for a sparse scan without odometry: the constant-velocity prediction
/// is off by what the robot did in a few scans, mostly an unpredicted turn, never by half a
/// metre. A scan running into new ground (5 m range, the map behind it) scores poorly at the
/// right pose, and a wide search finds a better fit by sliding back along the walls into the
/// mapped part; the velocity then carries the jump on. On lab without its people, heatmap,
/// seed 5: a 0.5 m jump back at t = 4.4 s, the estimate ran backwards for 2.5 s, APE 162 →
/// 7.0 cm; with the people, seed 0: 30.4 → 23.5 cm. On the other shipped worlds no such scan
/// triggers a rescue.
const RESCUE_WINDOW_SPARSE_M: f64 = 0.15;
/// In `weighted` mode a sparse scan that fits poorly (below this) and clearly worse than the
/// recent ones (by [`ODOMETRY_FALLBACK_DROP`] under their running mean) is refined again with
/// the odometry prior [`ODOMETRY_FALLBACK_GAIN`] times stronger: its pull is then not to be
/// trusted, and the odometry's short-term increment is good to a few per cent. On the shipped
/// `lab` a person hides the room at arm's length and the robot then turns at ~145°/s into
/// it; the scans, matched against a submap that barely holds that room, under-rotated ~9°
/// over the turn. Heatmap APE on lab 10.5 → 5.2 cm (seeds 1 / 2: 12.0 → 6.2, 18.3 → 9.5);
/// the other worlds never trigger it. It is near a cliff: at 0.5 it also fires at lab's
/// first turn, when the first submap is young and every score is low, and APE is 155 cm; at
/// 0.4 it is 7.0 cm. Dense scans are left alone: on the MIT CSAIL log, whose odometry stalls
/// and jumps, it made APE 0.30 → 2.35 m.
const ODOMETRY_FALLBACK_SCORE: f64 = 0.45;
const ODOMETRY_FALLBACK_DROP: f64 = 0.1;
const ODOMETRY_FALLBACK_GAIN: f64 = 10.0;
/// Weight of the newest score in the running mean of match scores (a ten-scan memory).
const SCORE_SMOOTHING: f64 = 0.1;
/// Prior weight of the constant-velocity prediction when there is no odometry.
const PRIOR_NONE: f64 = 0.3;
/// ... and for a sparse scan, fitted to the map's surfaces (see [`SPARSE_MOTION_TIME_S`]):
/// the fit of its hundred returns jumps by centimetres from scan to scan where the view
/// changes fast (an in-place turn, a corner), and the unicycle prediction, which cannot
/// slide sideways, is the steadier of the two.
/// Heatmap APE with `--odometry none` summed over the five shipped worlds and seeds 0–2
/// (measured before points on unknown ground were left out): 197 cm at 0.3, 173 at 0.6, 116
/// at 1, 414 at 2 (at 2 the lab run diverges: a person walking towards the robot is
/// followed). Tried and not kept: a Kalman-style prior, its information (P + I)⁻¹ with P the
/// last match's posterior (prior + the fit's JᵀJ)⁻¹, so a direction that stays weakly fixed
/// (lab's restart after its stop) loosens. Seeds 0–5: lab 95.0 → 70.4 cm, but hallway,
/// office, flat and loop 105.2 → 175.9: along a corridor the fit is as weak, and biased.
const PRIOR_NONE_SPARSE: f64 = 1.0;
/// Prior weight of the odometry prediction in `weighted` mode: odometry leads, scans decide.
const PRIOR_WEIGHTED: f64 = 1.0;
/// In `weighted` mode, directions the scan constrains less than this fraction of its best
/// keep the odometry's value (see [`matcher::MatchWeights::degeneracy_ratio`]). On the
/// 100°/5 m heatmaps of the shipped worlds it lowered APE by 1.1–2.5× (hallway 9.1 → 5.7 cm,
/// office 35.7 → 14.1) when it came in; with only a constant-velocity prediction to fall
/// back on (`none`) it diverges, so it is off there.
const DEGENERACY_RATIO: f64 = 0.1;
/// Matched poses the constant-velocity prediction averages over (a quarter second at 40 Hz):
/// differencing consecutive noisy poses would feed their noise back into the prediction. Tried for
/// sparse scans without odometry and not kept (heatmap APE with `--odometry none` over the five
/// worlds, seeds 0–23, 120 runs, summed as printed to 0.1 cm; with this, before
/// [`LINE_SEARCH_NODES`]: 487.6 cm, 114 runs within 8 cm): twenty poses, 510.4 cm and 114 (lab's
/// misses 3 → 0, office's 0 → 4, hallway's 3 → 2); the unicycle's speed and turn rate fitted by
/// least squares to all ten poses instead of from the first and the last (which halves the share of
/// the newest pose's error in the velocity), 511.3 cm and 111; the unicycle's speed limited to
/// change by at most 1 m/s² (a small base; the simulated one is capped at 0.8), 503.5 cm and 111
/// (five of this one's six misses within 8 cm, lab seed 21 16.2 → 4.1, but office 94.6 → 102.5 cm
/// with three misses, hallway 126.2 → 145.8 with three).
const VELOCITY_WINDOW: usize = 10;
/// With no odometry, a sparse scan (a 100° / 5 m heatmap's hundred returns) sees one wall or
/// a corridor often enough that the prediction alone fixes the pose along it, and is handled
/// four ways:
/// - the prediction is a unicycle arc of the base ([`unicycle_prediction`]): a wheeled base
///   does not slip sideways, so a sideways slide the matcher made along a single wall is not
///   fed back into the next prediction, as a free constant-velocity model does;
/// - the refinement fits the map's surfaces ([`MatchWeights::surfaces_only`]): along a
///   corridor or a wall that a turn is revealing, the newly seen part is less certain than
///   the old and the frontier is near, and both pulled every scan back towards where the map
///   was built (the estimates of hallway, office, loop and lab came out 5–9 % short); free
///   and unknown ground read alike and flat, so a person's old place, cleared by one miss,
///   does not pull, and points on unknown ground are left out (and [`PRIOR_NONE_SPARSE`]
///   holds the prediction more);
/// - a scan becomes a node after [`SPARSE_MOTION_TIME_S`] even if it seems not to move, so a
///   robot starting down a corridor (where a once-seen wall is barely above unknown) is not
///   held at the start by a map that never grows;
/// - the constant-velocity prediction is replaced by the scan's motion from the scan ten
///   before, matched both ways ([`crate::scan_to_scan`]), so a bias of the map match is not
///   fed back through the velocity estimate.
///
/// Heatmap APE with `--odometry none`, seeds 0 / 1 / 2, the plain model → this (cm): hallway
/// 51 / 28 / 49 → 10 / 5 / 6, office 53 / 50 / 50 → 5 / 2 / 2, flat 12 / 9 / 10 → 6 / 3 / 4,
/// loop 44 / 65 / 37 → 3 / 17 / 6, lab 56 / 64 / 30 → 24 / 18 / 18 (with
/// [`RESCUE_WINDOW_SPARSE_M`]; 14 / 16 / 15 with moving objects left out, [`crate::moving`],
/// which moved hallway to 12.4 / 8.5 / 6.5 and loop seed 1 to 3.3): four times better
/// overall, but lab (people walking beside and towards the robot) stays short of the 8 cm
/// that weighted odometry reaches, and runs are chaotic — one can swing by a factor of two
/// with any small change. Dense scans keep the plain model: on raw LiDAR the first three
/// made APE worse (hallway 0.73 → 2.2, loop 1.3 → 2.8 cm), and in `weighted` mode the
/// odometry already does their work (heatmap APE with the surface fit there: flat 2.7 →
/// 5.5, lab 5.2 → 7.0 cm). The scan-to-scan prediction, last, made seeds 0 / 1 / 2: hallway
/// 6.1 / 4.7 / 3.0, office 2.4 / 4.9 / 1.1, flat 4.3 / 5.8 / 7.7, loop 2.9 / 4.1 / 2.8, lab
/// 23.2 / 9.2 / 18.7 (sums over seeds 0–11 in [`crate::scan_to_scan`]); the rotation search
/// ([`ROTATION_SEARCH_DEG`]) and the closure window after it: hallway 6.1 / 3.0 / 3.2, office
/// 3.6 / 4.1 / 3.7, flat 2.5 / 2.9 / 2.8, loop 6.8 / 4.5 / 19.4, lab 4.3 / 13.3 / 8.1.
///
/// What limited the hallway before [`LINE_SEARCH_NODES`]: its start. In 16 of 24 drives
/// (seeds 0–23) the estimate
/// falls 18–61 cm behind along the corridor, most of it by t = 1.5 s, and keeps that offset
/// (seed 0: it ran back from 25 to 12 cm travelled over t = 0.8–1.4 s while the robot went
/// from 28 to 56 cm); those drives have APE 3.6–9.5 cm and include all three above 8 cm,
/// the other eight 2.8–4.7 cm. Only the two doorway edges, seen at grazing incidence 3–4 m
/// ahead, fix the way there. Tried and not kept, on twenty drives (hallway seeds 0, 19, 20,
/// 21, 23; office 0, 5, 13, 18, 22; flat 0, 1, 7, 12; lab 0, 1, 6, 16; loop 0, 1): a node
/// every 0.25 s, hallway 40.3 → 17.9 cm (every drive ≤ 5.3) but lab 22.9 → 53.1; 0.25 s only
/// for the first ten nodes, hallway 25.5, but lab seeds 1 and 6 6.1 / 6.3 → 16.1 / 17.3 cm:
/// over t = 1.8–2.8 s both estimates ran ~1.4 m while the robot drove 0.5 m, as lab seed 21
/// does here (traced there to following the person who walks the same way beside the
/// start; not traced for these two). On all 48 hallway and lab drives, 0.25 s for the first
/// ten nodes: hallway 126.0 → 111.4 cm (21 of 24 within 8 cm, as before), lab 137.1 → 178.0
/// (21 → 18). The start's mechanism, and what took most of it away, is at
/// [`LINE_SEARCH_NODES`].
const SPARSE_MOTION_TIME_S: f64 = 0.5;
/// Returns of one surface closer than this are joined before insertion ([`densify`]), so a
/// heatmap's one-return-per-column scans mark whole walls (at 5 m and grazing incidence the
/// returns of a 128-column, 100° heatmap are ~0.25–0.3 m apart).
const DENSIFY_MAX_GAP_M: f64 = 0.3;
/// Scans whose returns are at least this far apart in bearing are joined; denser scans (a
/// 0.25° LiDAR) already mark their walls, and joining their long-range returns fills
/// doorways (raw-LiDAR APE on flat 0.77 → 1.2 cm with it).
const SPARSE_STEP_DEG: f64 = 0.5;
/// Segments closer to the beam than this are depth jumps, not surfaces.
const DENSIFY_MIN_ANGLE_DEG: f64 = 8.0;
/// Cartographer's constraint builder accepts 0.55.
const LOOP_MIN_SCORE: f64 = 0.55;
/// A sparse scan (a 100° / 5 m heatmap's hundred returns) aliases at 0.55 — the shipped
/// office's identical desk clusters — so its closures need 0.65 (weighted-odometry heatmap
/// APE on office 11.8 → 3.8 cm). Dense scans keep 0.55: at 0.65 the MIT CSAIL log loses
/// closures (APE 0.30 → 0.47 m).
const LOOP_MIN_SCORE_SPARSE: f64 = 0.65;
/// A sparse scan's loop closure is dropped when a pose at least this far from the match fits
/// nearly as well (see [`is_ambiguous`]).
const AMBIGUITY_MIN_SHIFT_M: f64 = 0.25;
/// "Nearly as well": within this much of the match's score. On the 100°/5 m heatmaps of the
/// shipped `loop` world, a quarter of the closures that pass the score threshold are
/// 0.3–2.7 m off along a corridor (scoring up to 0.95); with this test weighted-odometry APE
/// is 14.3 → 7.9 cm (office 3.8 → 2.6, flat 3.4 → 2.7, lab 11.2 → 10.5). A margin of 0.1
/// rejects more and is no better overall. Dense scans skip the test: their 30 m reach
/// rarely aliases, and on the MIT CSAIL log the test cost correct corridor closures (APE
/// 0.30 → 0.34 m).
const AMBIGUITY_MARGIN: f64 = 0.05;
const LOOP_MAX_DISTANCE_M: f64 = 10.0;
/// Loop-closure search window around the current estimate. Cartographer searches 7 m and
/// 30°; the shipped office, a grid of identical desk clusters, aliases at that width.
const LOOP_WINDOW_M: f64 = 2.0;
const LOOP_WINDOW_DEG: f64 = 25.0;
/// ... and for a sparse scan without odometry. Its 100°/5 m view, mostly one wall along the
/// way, aliases a metre or more along that wall where an old submap holds only part of what
/// it sees: on lab, heatmap seed 0, 24 of the 127 closures passing the score and the
/// uniqueness test were 0.7–1.6 m off (against the true pose of the node in its submap's
/// frame), and the optimised poses were up to 0.74 m off over t = 27–54 s, where the local
/// estimate was within 0.18 m; on flat seed 2, eleven were 1.2–1.3 m off. The cost: a drift
/// larger than this is no longer closed (see [`ROTATION_SEARCH_DEG`] for what the two did
/// together).
const LOOP_WINDOW_SPARSE_M: f64 = 0.5;
/// A sparse scan without odometry is first turned to the rotation within this of its
/// prediction that fits its submap's surfaces best ([`correlative::best_rotation`]), at
/// [`ROTATION_SEARCH_STEP_DEG`] steps, then refined from there. On flat, heatmap seed 2, the
/// robot starts a 180° turn within 0.1 s (8° in two scans); the prediction from the poses
/// before had no turn in it, refinement, held by its prior there, went only 0.5–0.75° past
/// it per scan, and the scans stayed 7–16° behind through the turn (APE 7.7 cm, held there
/// only by loop closures 1.2 m off; with the search and [`LOOP_WINDOW_SPARSE_M`] 2.8 cm).
/// Heatmap APE with `--odometry none`, summed over the five worlds (cm; main → the window
/// alone → with the search too): seeds 0–5 200.2 → 177.9 → 165.8, seeds 6–11 187.8 → 174.3
/// → 146.2; lab over the twelve seeds 168.7 → 121.1; runs at or under 8 cm 48 → 52 of 60
/// (lab 1 → 5 of 12; loop seed 2 went 2.8 → 19.4). Taking the best-scoring rotation outright,
/// without [`correlative::best_rotation`]'s preference for the prediction among equals:
/// 159.8 / 134.6, but 49 runs within 8 cm; that search without the window: 188.2 (seeds 0–5);
/// a translation search of ±0.05 m with it, best cell taken outright: 501.6 (along a
/// corridor's walls the best cell is arbitrary, and the prior then holds the scan there; with
/// the preference for the prediction, see [`TRANSLATION_SEARCH_M`]).
const ROTATION_SEARCH_DEG: f64 = 5.0;
const ROTATION_SEARCH_STEP_DEG: f64 = 0.25;
/// ... and then moved to the translation within this of the turned prediction that fits
/// best ([`correlative::best_translation`]), on a grid of [`TRANSLATION_SEARCH_STEP_M`],
/// then refined from there. On lab, heatmap seed 11, the robot stands for the person
/// crossing its path (t ≈ 54.7–55.3 s), then drives off west along the north wall; its view
/// holds the wall, two or three returns on the machine's slanted face and the bench's corner.
/// Each scan landed 0–2.3 cm past its prediction along the wall, where those few returns lie
/// off their surfaces (a cell or more) or on unknown ground, the constant-velocity model
/// carried each kick on, and the estimate went 0.36 m east while the robot went 0.44 m west
/// (refinement moved no scan more than 2.3 cm from its prediction: it had nothing to pull).
/// Heatmap APE with `--odometry none` over the five worlds, seeds 0–23 (120 runs, cm; the
/// rotation search alone → with this): 629.7 → 487.5, runs at or under 8 cm 102 → 114 (lab
/// 9 → 21 of 24, loop 22 → 24, hallway 23 → 21, flat and office 24 both); lab seed 11 21.9 →
/// 7.2. Radius 0.15 m: 509.2, 113 within 8 cm; that with a tie of 0.025 instead of 0.02:
/// 523.9, 110. Radius 0.1 m, seeds 0–11: ties 0.015 / 0.02 / 0.025 gave 55 / 58 / 55 of 60
/// within 8 cm, and 0.01 made hallway and office worse (seeds 0–5: 50.2 and 43.1 against
/// 22.5 and 24.5); a 0.05 m step there: 260.3 against 254.1.
const TRANSLATION_SEARCH_M: f64 = 0.2;
const TRANSLATION_SEARCH_STEP_M: f64 = 0.025;
/// While the map holds fewer nodes than this (its first ~3 s), a sparse scan that fixes one
/// direction less than [`LINE_SEARCH_RATIO`] as well as the other
/// ([`crate::scan::fixed_direction`]: a corridor's walls, and no surface across them) is
/// searched for its translation only along the direction it fixes.
/// On hallway, heatmap seed 19, the estimate kept pace with the robot to t = 0.8 s (28 cm),
/// then the disc search moved two scans 0.8 and 5.5 cm back along the corridor: a map of
/// two scans holds its walls as a comb of hit and missed cells (one hit and one miss put a
/// cell below a surface, [`crate::grid::P_OCCUPIED`]), and along walls that fix nothing the
/// search picks an offset by that grain (backwards: the newest part of a wall, at its
/// frontier, is the most holed). The velocity estimate took the kicks in, and the estimate
/// stayed at 15–22 cm travelled over t = 0.84–1.7 s while the robot drove from 26 to 68 cm;
/// from there the two doorway edges fix the way (3–4 m ahead, the heatmap places them only
/// to the ~0.2 m between its columns), and the 0.5 m offset stayed: APE 9.5 cm. With this
/// 5.2 cm, the estimate within 11 cm of the robot along the corridor over its first 2 s.
/// The ratio of that drive's scans is 0.0002–0.045 over its first 1.5 s and 0.043–0.13 over
/// t = 1.6–2 s.
/// Heatmap APE with `--odometry none`, seeds 0–23, 120 runs (cm, before → with this; sums
/// of runs to 0.01 cm, 487.6 of runs to 0.1 cm): 487.6 → 474.9, within 8 cm 114 → 115:
/// hallway 126.0 → 107.8, 21 → 23 of 24 (its one miss seed 21 at 8.7 cm); lab 137.1 →
/// 142.9, 21 → 20 (misses seeds 9, 13, 18, 21 at 9.6, 8.6, 8.5, 16.2); office, flat and
/// loop the same to 0.1 cm; with ten nodes, all 120 runs the same as with six. Tried and
/// not kept, hallway and lab only (263.1 cm before, 42 of 48 within 8 cm): the line search
/// at any map age, ratio 0.04 / 0.02 / 0.01: 293.4 / 267.4 / 271.4 cm, 41 / 41 / 39 within
/// 8 cm (0.04: hallway 105.7 cm, but lab 187.6, its seed 17 6.4 → 45.3: in lab's aisles the
/// few returns on benches and machines across the walls fix the way along them, as on lab
/// seed 11 at [`TRANSLATION_SEARCH_M`], and their faces are too short to count here);
/// returns too sparse to make a surface counted as fixing both directions (½ I) rather than
/// none, ratio 0.03, at any age: hallway 159.5 cm (a wall's far half, 3–5 m ahead, counted
/// as clutter). Also not kept: holding the refinement to the line too, in the young map
/// (its move along the unfixed direction dropped). On hallway seed 45 the estimate stood at
/// 0.15–0.22 m over t = 0.6–2.4 s while the robot drove from 0.19 to 1.04 m: the scan-to-scan
/// prediction saw no motion along the walls either, refinement pulled one scan back 2 cm at
/// t = 0.67 s, and the velocity fell to nothing (APE 13.4 cm; 3.9 with the hold, hallway seed
/// 21 8.9 → 3.9). But over seeds 0–23 (with [`LINE_MARGIN`]): 451.9 → 454.8 cm, 117 → 115
/// within 8 cm (hallway seeds 3 and 20 7.1 / 5.3 → 9.0 / 9.6, lab seed 9 4.7 → 9.3).
const LINE_SEARCH_NODES: usize = 6;
const LINE_SEARCH_RATIO: f64 = 0.04;
/// In an older map, a scan that fixes one direction only ([`LINE_SEARCH_RATIO`]) takes a
/// translation off the line through its prediction along that direction only when it fits
/// the surfaces better by more than this (mean fit, 0–1) than the best on the line.
/// On lab, heatmap seed 13, the robot drives off west along the north wall after standing
/// for the person crossing its path. At t = 56.1 s its view holds the wall at grazing
/// incidence, three returns on the bench's face across the aisle, parallel to it, and one on
/// the machine's corner, leaving the view. The disc search moved that scan 10.5 cm ahead
/// along the wall, for a fit of 0.906 against 0.897 at the best on the line (there, the
/// prediction itself); the velocity estimate carried the kick on, and the estimate ran 30 cm
/// ahead of the robot by t = 56.7 s (APE 8.6 cm; 3.7 with this). In lab's aisles, a few
/// returns on benches across the walls fix the way along them by more than this: the line
/// search alone at any map age took lab seed 17 from 6.4 to 45.3 cm
/// ([`LINE_SEARCH_NODES`]).
/// Heatmap APE with `--odometry none`, summed, before → with this (cm; runs within 8 cm):
/// seeds 0–23 (120 runs) 474.9 → 451.9 (115 → 117; lab 142.9 → 126.0, 20 → 22 of 24; loop
/// 74.9 → 73.5; flat 54.7 → 49.8; hallway 107.8 → 108.0; office 94.6 both); seeds 24–47,
/// not used in choosing it, 509.6 → 491.3 (110 → 115; lab 151.2 → 128.5, 18 → 24 of 24;
/// loop 72.4 → 78.4, 24 → 23; hallway 126.6 → 125.8, flat 49.2 → 48.4, office 110.2 both).
/// The margin is not a smooth optimum (seeds 0–23): 0.005 gave 473.7 cm (115), 0.015 499.0
/// (114: loop seed 14 at 14.7 cm), 0.02 482.0 (115).
const LINE_MARGIN: f64 = 0.01;
const OPTIMIZE_EVERY: usize = 30;
/// Constraint weights of Cartographer's 2D optimisation problem (`matcher_*` for
/// intra-submap, `loop_closure_*` for loop closures, Huber scale 1e1).
const INTRA_TRANSLATION_WEIGHT: f64 = 5e2;
const INTRA_ROTATION_WEIGHT: f64 = 1.6e3;
/// The loop-closure translation weight. Tried and not kept: a sparse scan's loop closure
/// weighted less along the direction its surfaces fix least (the translation weight times
/// √(λ_min / λ_max) of Σ n nᵀ there, see [`crate::scan::fixed_direction`]), so that a view of
/// one wall could not pull a submap along it. Heatmap with `--odometry none`, seeds 0–23: 451.9
/// → 458.8 cm, 117 → 116 of 120 within 8 cm (lab seed 18 8.51 → 8.40). Zero weight along it
/// only where the scan fixes one direction (ratio under 0.04) moved none of ten drives checked
/// by more than 0.24 cm. The closures do matter there: without them lab seed 18 is 15.90 cm and
/// loop seed 37 20.55 (8.51, 9.03 with them).
const LOOP_TRANSLATION_WEIGHT: f64 = 1.1e4;
const LOOP_ROTATION_WEIGHT: f64 = 1e5;
const LOOP_HUBER: f64 = 10.0;

struct Submap {
    /// Local pose of the submap's origin (its first node).
    local: Pose2,
    grid: ProbabilityGrid,
    nodes: usize,
    finished: bool,
    precomputed: Option<Precomputed>,
}

struct Node {
    points: Vec<DVec2>,
    submaps: Vec<usize>,
    /// Made from a sparse scan (see [`SPARSE_STEP_DEG`]).
    sparse: bool,
}

/// The result of a run.
#[derive(Debug, Clone)]
pub struct SlamResult {
    /// The sensor's trajectory, one pose per scan, in the map frame.
    pub trajectory: Trajectory,
    /// The map, every node re-inserted at its optimised pose.
    pub map: ProbabilityGrid,
    /// Loop closures found.
    pub loop_closures: usize,
    /// Nodes and submaps.
    pub nodes: usize,
    /// Submaps made.
    pub submaps: usize,
}

/// A running SLAM.
pub struct Slam {
    config: SlamConfig,
    submaps: Vec<Submap>,
    nodes: Vec<Node>,
    graph: PoseGraph,
    /// Per scan: time, the submap it was matched against, its local pose.
    scans: Vec<(f64, usize, Pose2)>,
    last: Option<(f64, Pose2, Option<Pose2>)>,
    /// Matched pose and odometry of the last scan whose odometry reading was new: after a
    /// stretch of repeated readings the next new one is applied from here.
    odometry_anchor: Option<(Pose2, Pose2)>,
    /// Recent matched poses, oldest first, for the velocity estimate.
    recent: std::collections::VecDeque<(f64, Pose2)>,
    last_node: Option<(f64, Pose2)>,
    loop_closures: usize,
    rescue_cache: BTreeMap<usize, (usize, Precomputed)>,
    /// Running mean of the match scores (see [`SCORE_SMOOTHING`]).
    recent_score: f64,
    /// Where the sensor sits on the base (for [`unicycle_prediction`]).
    robot_from_sensor: Pose2,
    /// The last half second of scans, for the moving-object test (sparse scans without
    /// odometry).
    recent_scans: RecentScans,
    /// The last scans as references for the scan-to-scan prediction (sparse scans without
    /// odometry).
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

/// Cartographer's adaptive voxel filter: the coarsest voxel (≤ 0.5 m) keeping ≥ 200 points.
fn adaptive_filter(points: &[DVec2]) -> Vec<DVec2> {
    let fine = voxel_filter(points, 0.025);
    if fine.len() <= 200 {
        return fine;
    }
    let (mut lo, mut hi) = (0.025, 0.5);
    let coarse = voxel_filter(&fine, hi);
    if coarse.len() >= 200 {
        return coarse;
    }
    let mut best = fine;
    for _ in 0..8 {
        let mid = 0.5 * (lo + hi);
        let f = voxel_filter(&best, mid);
        if f.len() >= 200 {
            best = f;
            lo = mid;
        } else {
            hi = mid;
        }
    }
    best
}

/// Whether some pose at least [`AMBIGUITY_MIN_SHIFT_M`] from `matched` fits `points` within
/// [`AMBIGUITY_MARGIN`] of it: a uniqueness test in the manner of a ratio test in place
/// recognition. Seeds 0.5 and 1 m from the match in eight directions are refined without a
/// prior; in a room a seed either slides back onto the match or stays in a poor fit, along a
/// corridor it stays where it was put and fits as well.
fn is_ambiguous(
    grid: &ProbabilityGrid,
    points: &[DVec2],
    matched: matcher::Refined,
    free: MatchWeights,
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
        let r = matcher::refine(grid, points, seed, seed, free);
        let shift_m = r.pose.translation().distance(matched.pose.translation());
        shift_m >= AMBIGUITY_MIN_SHIFT_M && r.score >= matched.score - AMBIGUITY_MARGIN
    })
}

/// The next sensor pose of a base driving on a circular arc (a unicycle: forward speed and
/// turn rate, no side slip), the arc fitted to the base's move from `first` to `last`
/// (sensor poses, `robot_from_sensor` apart from the base) and continued for `s` times as
/// long. The chord of an arc through angle Δθ points Δθ/2 off the start heading, so the
/// base's forward progress is the move's component along that direction.
fn unicycle_prediction(first: Pose2, last: Pose2, s: f64, robot_from_sensor: Pose2) -> Pose2 {
    let sensor_from_robot = robot_from_sensor.inverse();
    let (a, b) = (first * sensor_from_robot, last * sensor_from_robot);
    let d = a.inverse() * b;
    let chord_m = d.translation().dot(DVec2::from_angle(0.5 * d.theta_rad)) * s;
    let theta = d.theta_rad * s;
    let step = DVec2::from_angle(0.5 * theta) * chord_m;
    b * Pose2::new(step.x, step.y, theta) * robot_from_sensor
}

/// Pose increment `a⁻¹ b` scaled by `s` (translation and angle linearly).
fn scaled_delta(a: Pose2, b: Pose2, s: f64) -> Pose2 {
    let d = a.inverse() * b;
    Pose2::new(d.x_m * s, d.y_m * s, d.theta_rad * s)
}

impl Slam {
    /// A SLAM with `config`.
    pub fn new(config: SlamConfig) -> Self {
        Slam {
            config,
            submaps: Vec::new(),
            nodes: Vec::new(),
            graph: PoseGraph::default(),
            scans: Vec::new(),
            last: None,
            odometry_anchor: None,
            recent: std::collections::VecDeque::new(),
            last_node: None,
            loop_closures: 0,
            rescue_cache: BTreeMap::new(),
            recent_score: 0.5,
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

    fn weights(&self) -> MatchWeights {
        match self.config.odometry {
            OdometryMode::Full => MatchWeights {
                translation: 1000.0,
                rotation: 1000.0,
                ..Default::default()
            },
            OdometryMode::Weighted => MatchWeights {
                translation: PRIOR_WEIGHTED,
                rotation: PRIOR_WEIGHTED,
                degeneracy_ratio: DEGENERACY_RATIO,
                ..Default::default()
            },
            OdometryMode::None => self.velocity_weights(false),
        }
    }

    /// Weights for a constant-velocity prediction (no odometry, or none new) of a scan that
    /// is `sparse` or not.
    fn velocity_weights(&self, sparse: bool) -> MatchWeights {
        let surfaces_only = self.fits_surfaces(sparse);
        let prior = if surfaces_only {
            PRIOR_NONE_SPARSE
        } else {
            PRIOR_NONE
        };
        MatchWeights {
            translation: prior,
            rotation: prior,
            surfaces_only,
            ..Default::default()
        }
    }

    /// Whether a scan that is `sparse` or not is matched against the map's surfaces (sparse
    /// scans without odometry: see `SPARSE_MOTION_TIME_S`).
    fn fits_surfaces(&self, sparse: bool) -> bool {
        sparse && self.config.odometry == OdometryMode::None
    }

    /// The global-from-local correction of submap `k`.
    fn correction(&self, k: usize) -> Pose2 {
        match self.graph.submaps.get(k) {
            Some(g) => *g * self.submaps[k].local.inverse(),
            None => Pose2::IDENTITY,
        }
    }

    /// Processes one scan.
    pub fn add_scan(&mut self, scan: &Scan) {
        let in_range: Vec<DVec2> = scan
            .points
            .iter()
            .copied()
            .filter(|p| p.length() <= self.config.max_range_m)
            .collect();
        let sparse_scan = median_bearing_step_rad(&in_range) >= SPARSE_STEP_DEG.to_radians();
        // A node's points, made only for the scans that become nodes.
        let node_points = |points: &[DVec2]| {
            if sparse_scan {
                let joined = densify(
                    points,
                    DENSIFY_MAX_GAP_M,
                    DENSIFY_MIN_ANGLE_DEG.to_radians(),
                    0.025,
                );
                voxel_filter(&joined, 0.025)
            } else {
                voxel_filter(points, 0.025)
            }
        };
        let t = scan.t_s;
        let odom = scan.odometry;
        let uses_odometry = self.config.odometry != OdometryMode::None;

        let Some((t_last, last, last_odom)) = self.last else {
            // The first scan defines the local frame.
            self.submaps.push(Submap {
                local: Pose2::IDENTITY,
                grid: ProbabilityGrid::new(self.config.resolution_m, DVec2::ZERO),
                nodes: 0,
                finished: false,
                precomputed: None,
            });
            self.graph.submaps.push(Pose2::IDENTITY);
            self.insert_node(t, Pose2::IDENTITY, node_points(&in_range), sparse_scan);
            if self.fits_surfaces(sparse_scan) {
                self.recent_scans.push(t, Pose2::IDENTITY, &in_range);
            }
            self.scans.push((t, 0, Pose2::IDENTITY));
            self.recent.push_back((t, Pose2::IDENTITY));
            self.last = Some((t, Pose2::IDENTITY, odom));
            self.odometry_anchor = odom.map(|o| (Pose2::IDENTITY, o));
            return;
        };
        // A reading equal to the previous one is either a standing robot or a stalled
        // odometry stream (the MIT CSAIL log repeats readings for a second while the robot
        // turns 50°, then jumps): such a scan is matched from both the standing and the
        // constant-velocity prediction, and the next new reading is applied from the last
        // scan that had one.
        let odometry_is_new = odom.is_some() && odom != last_odom;
        let sparse_without_odometry = self.fits_surfaces(sparse_scan);
        let velocity_prediction = match self.recent.front() {
            Some(&(t0, p0)) if t_last > t0 => {
                let s = (t - t_last) / (t_last - t0);
                if sparse_without_odometry {
                    unicycle_prediction(p0, last, s, self.robot_from_sensor)
                } else {
                    last * scaled_delta(p0, last, s)
                }
            }
            _ => last,
        };
        // A sparse scan without odometry leaves out its returns on moving objects
        // ([`crate::moving`]), from the match and from the map; all of them are kept to
        // test the next scans against.
        let (in_range, all_returns) = if sparse_without_odometry {
            let moving = self.recent_scans.moving(t, velocity_prediction, &in_range);
            let kept = in_range
                .iter()
                .zip(&moving)
                .filter(|&(_, &m)| !m)
                .map(|(&p, _)| p)
                .collect();
            (kept, Some(in_range))
        } else {
            (in_range, None)
        };
        let sparse = adaptive_filter(&in_range);
        // ... and is predicted from the scans before it ([`crate::scan_to_scan`]), matched in
        // a grid of its own joined returns (which, should it become a node, are its points).
        let (velocity_prediction, own_grid, joined) = if sparse_without_odometry {
            let joined = node_points(&in_range);
            let mut grid = ProbabilityGrid::new(self.config.resolution_m, DVec2::ZERO);
            grid.insert(DVec2::ZERO, &joined);
            let w = self.velocity_weights(true);
            let predicted = self
                .scan_to_scan
                .predict(velocity_prediction, &sparse, &grid, w);
            (predicted, Some(grid), Some(joined))
        } else {
            (velocity_prediction, None, None)
        };
        let odometry_prediction = match (uses_odometry, odom, self.odometry_anchor) {
            (true, Some(o1), Some((anchor, o0))) if odometry_is_new => {
                Some(anchor * (o0.inverse() * o1))
            }
            _ => None,
        };
        let target = self.matching_submap();
        let best = match odometry_prediction {
            Some(predicted) => {
                let w = self.weights();
                let matched = self.match_scan(target, &sparse, predicted, w);
                if self.config.odometry == OdometryMode::Weighted
                    && sparse_scan
                    && matched.score < ODOMETRY_FALLBACK_SCORE
                    && matched.score < self.recent_score - ODOMETRY_FALLBACK_DROP
                {
                    let grid = &self.submaps[target].grid;
                    let held = MatchWeights {
                        translation: w.translation * ODOMETRY_FALLBACK_GAIN,
                        rotation: w.rotation * ODOMETRY_FALLBACK_GAIN,
                        ..w
                    };
                    matcher::refine(grid, &sparse, predicted, predicted, held)
                } else {
                    matched
                }
            }
            None => {
                let w = self.velocity_weights(sparse_scan);
                // A sparse scan without odometry first takes the rotation, then the
                // translation, that fits best (`ROTATION_SEARCH_DEG`, `TRANSLATION_SEARCH_M`).
                let predicted = if sparse_without_odometry {
                    let grid = &self.submaps[target].grid;
                    let turned = correlative::best_rotation(
                        grid,
                        &sparse,
                        velocity_prediction,
                        ROTATION_SEARCH_DEG.to_radians(),
                        ROTATION_SEARCH_STEP_DEG.to_radians(),
                    );
                    let margin = if self.nodes.len() < LINE_SEARCH_NODES {
                        f64::INFINITY
                    } else {
                        LINE_MARGIN
                    };
                    let line = fixed_direction(&sparse, LINE_SEARCH_RATIO).map(|d| Line {
                        direction: DVec2::from_angle(turned.theta_rad).rotate(d),
                        margin,
                    });
                    correlative::best_translation(
                        grid,
                        &sparse,
                        turned,
                        TRANSLATION_SEARCH_M,
                        TRANSLATION_SEARCH_STEP_M,
                        line,
                    )
                } else {
                    velocity_prediction
                };
                let moving = self.match_scan(target, &sparse, predicted, w);
                if uses_odometry && odom.is_some() {
                    let standing = self.match_scan(target, &sparse, last, w);
                    if standing.score >= moving.score {
                        standing
                    } else {
                        moving
                    }
                } else {
                    moving
                }
            }
        };
        let pose = best.pose;
        self.recent_score += SCORE_SMOOTHING * (best.score - self.recent_score);
        self.scans.push((t, target, pose));
        self.recent.push_back((t, pose));
        if self.recent.len() > VELOCITY_WINDOW {
            self.recent.pop_front();
        }
        self.last = Some((t, pose, odom));
        if let Some(all_returns) = all_returns {
            self.recent_scans.push(t, pose, &all_returns);
        }
        if let Some(grid) = own_grid {
            self.scan_to_scan.push(pose, sparse, grid);
        }
        if odometry_is_new {
            self.odometry_anchor = odom.map(|o| (pose, o));
        }
        let motion_time_s = if sparse_without_odometry {
            SPARSE_MOTION_TIME_S
        } else {
            MOTION_TIME_S
        };
        let moved = match self.last_node {
            Some((tn, pn)) => {
                let d = pn.inverse() * pose;
                d.translation().length() > MOTION_DISTANCE_M
                    || d.theta_rad.abs() > MOTION_ANGLE_RAD
                    || t - tn > motion_time_s
            }
            None => true,
        };
        if moved {
            let points = joined.unwrap_or_else(|| node_points(&in_range));
            self.insert_node(t, pose, points, sparse_scan);
        }
    }

    /// Refines `predicted` against submap `target`, with a branch-and-bound rescue when the
    /// fit is poor (except in `full` mode, which trusts the prediction).
    fn match_scan(
        &mut self,
        target: usize,
        sparse: &[DVec2],
        predicted: Pose2,
        w: MatchWeights,
    ) -> matcher::Refined {
        let grid = &self.submaps[target].grid;
        let mut best = matcher::refine(grid, sparse, predicted, predicted, w);
        // `surfaces_only` marks exactly the sparse scans without odometry (`fits_surfaces`).
        let rescue_window_m = if w.surfaces_only {
            RESCUE_WINDOW_SPARSE_M
        } else {
            RESCUE_WINDOW_M
        };
        if best.score < POOR_MATCH
            && self.config.odometry != OdometryMode::Full
            && let Some(seed) = self.rescue(target, sparse, predicted, rescue_window_m)
        {
            let grid = &self.submaps[target].grid;
            let again = matcher::refine(grid, sparse, seed, seed, w);
            // Only a clearly better fit replaces the prediction's: in corridors a shifted
            // pose can fit almost as well.
            if again.score > best.score + RESCUE_MARGIN {
                best = again;
            }
        }
        best
    }

    fn matching_submap(&self) -> usize {
        self.submaps
            .iter()
            .enumerate()
            .filter(|(_, s)| !s.finished)
            .map(|(i, _)| i)
            .next()
            .unwrap_or(self.submaps.len() - 1)
    }

    /// A branch-and-bound seed around `predicted` for a poorly fitting scan.
    fn rescue(
        &mut self,
        target: usize,
        points: &[DVec2],
        predicted: Pose2,
        linear_m: f64,
    ) -> Option<Pose2> {
        let nodes = self.submaps[target].nodes;
        let fresh = matches!(self.rescue_cache.get(&target), Some((n, _)) if *n == nodes);
        if !fresh {
            let pre = Precomputed::new(&self.submaps[target].grid, 4);
            self.rescue_cache.clear();
            self.rescue_cache.insert(target, (nodes, pre));
        }
        let (_, pre) = self.rescue_cache.get(&target)?;
        let window = Window {
            linear_m,
            angular_rad: 20f64.to_radians(),
        };
        correlative::search(pre, points, predicted, window, 0.3).map(|m| m.pose)
    }

    fn insert_node(&mut self, t: f64, pose: Pose2, points: Vec<DVec2>, sparse: bool) {
        let j = self.nodes.len();
        let world: Vec<DVec2> = points.iter().map(|&p| pose.transform_point(p)).collect();
        // A new submap starts when the newest active one is half full (so two are active).
        let newest = self.submaps.len() - 1;
        if self.submaps[newest].nodes >= self.config.nodes_per_submap / 2 && self.active().len() < 2
        {
            self.submaps.push(Submap {
                local: pose,
                grid: ProbabilityGrid::new(self.config.resolution_m, pose.translation()),
                nodes: 0,
                finished: false,
                precomputed: None,
            });
            let correction = self.correction(newest);
            self.graph.submaps.push(correction * pose);
        }
        let correction = self.correction(self.submaps.len() - 1);
        self.graph.nodes.push(correction * pose);
        let mut inserted = Vec::new();
        for k in self.active() {
            let s = &mut self.submaps[k];
            s.grid.insert(pose.translation(), &world);
            s.nodes += 1;
            inserted.push(k);
            self.graph.constraints.push(Constraint {
                submap: k,
                node: j,
                relative: s.local.inverse() * pose,
                translation_weight: INTRA_TRANSLATION_WEIGHT,
                rotation_weight: INTRA_ROTATION_WEIGHT,
                huber: None,
            });
            if s.nodes >= self.config.nodes_per_submap {
                s.finished = true;
                s.precomputed = Some(Precomputed::new(&s.grid, 8));
            }
        }
        self.nodes.push(Node {
            points,
            submaps: inserted,
            sparse,
        });
        self.last_node = Some((t, pose));
        if self.config.loop_closure {
            if j.is_multiple_of(3) {
                self.close_loops(j);
            }
            if j > 0 && j.is_multiple_of(OPTIMIZE_EVERY) {
                self.graph.optimize(10);
            }
        }
    }

    fn active(&self) -> Vec<usize> {
        self.submaps
            .iter()
            .enumerate()
            .filter(|(_, s)| !s.finished)
            .map(|(i, _)| i)
            .collect()
    }

    /// Matches node `j` against the finished submaps near it (every third node).
    ///
    /// Only new nodes are searched, and the trajectory follows its submaps rigidly. Tried and
    /// not kept: Cartographer also searches the older nodes against a submap when it
    /// finishes, and reads the trajectory from the optimised node poses. Both here (every
    /// third older node not in the finished submap; each scan placed by the corrections of
    /// the nodes before and after it, interpolated in time), heatmap with `--odometry none`,
    /// on the eight drives over 8 cm and two controls (cm; main → older nodes → node poses →
    /// both): hallway seeds 21, 24, 45, 47 unchanged (on seed 45 not one closure was found
    /// either way), lab seed 21 15.79 → 15.70 / 15.87 / 15.79, lab 18 8.51 → 8.66 / 8.42 /
    /// 8.52, office 39 8.88 → 8.72 / 8.85 / 8.69, loop 37 9.03 → 9.01 / 7.49 / 7.80; the
    /// controls lab 9 4.66 → 5.22 / 4.75 / 5.35, lab 13 3.74 → 3.46 / 4.08 / 3.97.
    fn close_loops(&mut self, j: usize) {
        let node_global = self.graph.nodes[j];
        let node = &self.nodes[j];
        let min_score = if node.sparse {
            LOOP_MIN_SCORE_SPARSE
        } else {
            LOOP_MIN_SCORE
        };
        // Sparse scans without odometry fit surfaces here too, as in local matching.
        let surfaces_only = self.fits_surfaces(node.sparse);
        let free = MatchWeights {
            surfaces_only,
            ..MatchWeights::WITHOUT_PRIOR
        };
        let window = Window {
            linear_m: if surfaces_only {
                LOOP_WINDOW_SPARSE_M
            } else {
                LOOP_WINDOW_M
            },
            angular_rad: LOOP_WINDOW_DEG.to_radians(),
        };
        let sparse = adaptive_filter(&node.points);
        let mut found = Vec::new();
        for (k, s) in self.submaps.iter().enumerate() {
            let Some(pre) = &s.precomputed else { continue };
            if node.submaps.contains(&k) {
                continue;
            }
            let submap_global = self.graph.submaps[k];
            if submap_global
                .translation()
                .distance(node_global.translation())
                > LOOP_MAX_DISTANCE_M
            {
                continue;
            }
            // The node's pose guessed in the submap grid's (local) coordinates.
            let guess = s.local * (submap_global.inverse() * node_global);
            let Some(m) = correlative::search(pre, &sparse, guess, window, min_score) else {
                continue;
            };
            let refined = matcher::refine(&s.grid, &sparse, m.pose, m.pose, free);
            if refined.score < min_score
                || (node.sparse && is_ambiguous(&s.grid, &sparse, refined, free))
            {
                continue;
            }
            found.push(Constraint {
                submap: k,
                node: j,
                relative: s.local.inverse() * refined.pose,
                translation_weight: LOOP_TRANSLATION_WEIGHT,
                rotation_weight: LOOP_ROTATION_WEIGHT,
                huber: Some(LOOP_HUBER),
            });
        }
        self.loop_closures += found.len();
        self.graph.constraints.extend(found);
    }

    /// Optimises once more and returns the trajectory and the map.
    pub fn finish(mut self) -> SlamResult {
        if self.config.loop_closure {
            self.graph.optimize(30);
        }
        let trajectory = Trajectory {
            poses: self
                .scans
                .iter()
                .map(|&(t_s, k, local)| Stamped {
                    t_s,
                    pose: self.graph.submaps[k] * (self.submaps[k].local.inverse() * local),
                })
                .collect(),
        };
        let mut map = ProbabilityGrid::new(self.config.resolution_m, DVec2::ZERO);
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
pub(crate) mod tests {
    use super::*;
    use crate::ape::ape;

    /// Walls of an irregular 12 × 8 m room with two pillars: segments, world frame.
    pub(crate) fn room() -> Vec<(DVec2, DVec2)> {
        let ring = |pts: &[(f64, f64)]| -> Vec<(DVec2, DVec2)> {
            (0..pts.len())
                .map(|k| {
                    let (a, b) = (pts[k], pts[(k + 1) % pts.len()]);
                    (DVec2::new(a.0, a.1), DVec2::new(b.0, b.1))
                })
                .collect()
        };
        let mut walls = ring(&[
            (-6.0, -4.0),
            (6.0, -4.0),
            (6.0, 1.0),
            (4.5, 4.0),
            (-6.0, 4.0),
        ]);
        walls.extend(ring(&[(1.0, 1.0), (1.6, 1.0), (1.6, 1.6), (1.0, 1.6)]));
        walls.extend(ring(&[(-3.0, -2.5), (-2.2, -2.5), (-2.6, -1.8)]));
        walls
    }

    /// A noiseless 360° scan of `walls` from `world_from_sensor`, one beam per half degree.
    pub(crate) fn scan_of(walls: &[(DVec2, DVec2)], world_from_sensor: Pose2) -> Vec<DVec2> {
        let origin = world_from_sensor.translation();
        (0..720)
            .filter_map(|k| {
                let local = DVec2::from_angle((k as f64 * 0.5).to_radians());
                let dir = world_from_sensor.transform_vector(local);
                walls
                    .iter()
                    .filter_map(|&(a, b)| {
                        // origin + s·dir = a + u·(b − a), s > 0, u ∈ [0, 1].
                        let e = b - a;
                        let denom = dir.perp_dot(e);
                        if denom.abs() < 1e-12 {
                            return None;
                        }
                        let s = (a - origin).perp_dot(e) / denom;
                        let u = (a - origin).perp_dot(dir) / denom;
                        (s > 0.0 && (0.0..=1.0).contains(&u)).then_some(s)
                    })
                    .min_by(f64::total_cmp)
                    .map(|s| local * s)
            })
            .collect()
    }

    /// A grid of `walls` mapped from `poses`, and the scan (≤ `max_range_m`) from `at`.
    fn mapped(
        walls: &[(DVec2, DVec2)],
        poses: &[Pose2],
        at: Pose2,
        max_range_m: f64,
    ) -> (ProbabilityGrid, Vec<DVec2>) {
        let within = |points: Vec<DVec2>| -> Vec<DVec2> {
            points
                .into_iter()
                .filter(|p| p.length() <= max_range_m)
                .collect()
        };
        let mut grid = ProbabilityGrid::new(0.05, DVec2::ZERO);
        for &pose in poses {
            let world: Vec<DVec2> = within(scan_of(walls, pose))
                .iter()
                .map(|&p| pose.transform_point(p))
                .collect();
            grid.insert(pose.translation(), &world);
        }
        (grid, within(scan_of(walls, at)))
    }

    #[test]
    fn a_match_along_a_featureless_corridor_is_ambiguous_and_one_in_a_room_is_not() {
        let free = MatchWeights::WITHOUT_PRIOR;
        let corridor = [
            (DVec2::new(-12.0, -0.75), DVec2::new(12.0, -0.75)),
            (DVec2::new(-12.0, 0.75), DVec2::new(12.0, 0.75)),
        ];
        let along: Vec<Pose2> = (-8..=8)
            .map(|k| Pose2::new(0.5 * k as f64, 0.0, 0.0))
            .collect();
        let at = Pose2::new(0.1, 0.05, 0.02);
        let (grid, scan) = mapped(&corridor, &along, at, 5.0);
        let matched = matcher::refine(&grid, &scan, at, at, free);
        assert!(
            is_ambiguous(&grid, &scan, matched, free),
            "corridor match {matched:?} unique"
        );

        let walls = room();
        let around: Vec<Pose2> = (0..12)
            .map(|k| Pose2::new(-3.0 + 0.5 * k as f64, -1.0 + 0.1 * k as f64, 0.4 * k as f64))
            .collect();
        let at = Pose2::new(0.0, -0.5, 0.3);
        let (grid, scan) = mapped(&walls, &around, at, 5.0);
        let matched = matcher::refine(&grid, &scan, at, at, free);
        assert!(matched.score > 0.6, "{matched:?}");
        assert!(
            !is_ambiguous(&grid, &scan, matched, free),
            "room match {matched:?} ambiguous"
        );
    }

    #[test]
    fn the_unicycle_prediction_follows_an_arc_and_drops_a_sideways_slide() {
        // A base on a circle (0.5 m/s, 40°/s, one pose per 25 ms), its sensor 10 cm ahead.
        let robot_from_sensor = Pose2::new(0.1, 0.0, 0.0);
        let base = |k: f64| {
            let theta = (40.0f64 * 0.025 * k).to_radians();
            let r = 0.5 / 40f64.to_radians();
            Pose2::new(r * theta.sin(), r * (1.0 - theta.cos()), theta)
        };
        let sensor = |k: f64| base(k) * robot_from_sensor;
        let next = unicycle_prediction(sensor(0.0), sensor(9.0), 1.0 / 9.0, robot_from_sensor);
        let error = next.inverse() * sensor(10.0);
        assert!(
            error.translation().length() < 1e-3 && error.theta_rad.abs() < 1e-6,
            "{error:?}"
        );
        // Matched poses that slid sideways (1 cm per scan along a wall, heading unchanged)
        // while the base drove 1.25 cm per scan: the unicycle keeps the forward progress
        // and drops the slide, which the free constant-velocity model carries on.
        let slid = |k: f64| Pose2::new(0.0125 * k, 0.01 * k, 0.0);
        let unicycle = unicycle_prediction(slid(0.0), slid(9.0), 1.0 / 9.0, Pose2::IDENTITY);
        let free = slid(9.0) * scaled_delta(slid(0.0), slid(9.0), 1.0 / 9.0);
        assert!((unicycle.x_m - 0.125).abs() < 1e-9 && (unicycle.y_m - 0.09).abs() < 1e-9);
        assert!((free.y_m - 0.10).abs() < 1e-9);
    }

    #[test]
    fn a_stalled_odometry_stream_is_not_counted_twice() {
        // The robot drives forward while turning 8° per scan; its odometry is exact but
        // repeats each reading for five scans and then jumps, as the MIT CSAIL log's does.
        let walls = room();
        let truth: Vec<Pose2> = (0..60)
            .map(|k| {
                let theta = (8.0 * k as f64).to_radians();
                Pose2::new(-1.0 + 0.03 * k as f64, -0.5 + 0.01 * k as f64, theta)
            })
            .collect();
        let config = SlamConfig {
            odometry: OdometryMode::Weighted,
            loop_closure: false,
            ..SlamConfig::default()
        };
        let mut slam = Slam::new(config);
        for (k, pose) in truth.iter().enumerate() {
            slam.add_scan(&Scan {
                t_s: 0.1 * k as f64,
                points: scan_of(&walls, *pose),
                odometry: Some(truth[k - k % 6]),
            });
        }
        let reference = Trajectory {
            poses: truth
                .iter()
                .enumerate()
                .map(|(k, &pose)| Stamped {
                    t_s: 0.1 * k as f64,
                    pose,
                })
                .collect(),
        };
        let result = slam.finish();
        let error = ape(&result.trajectory, &reference, 0.01, true);
        assert_eq!(error.pairs, truth.len());
        assert!(error.stats.max < 0.05, "{:?}", error.stats);
    }
}
