//! Moving objects: the returns of a scan that lie where a recent scan saw through.
//!
//! A static surface cannot appear in space that a beam crossed a moment ago; a person can.
//! A return is taken to be on a moving object when, placed at the predicted pose, it lies
//! at least [`MARGIN_M`] short of what a scan [`MIN_AGE_S`]–[`MAX_AGE_S`] earlier saw on
//! both sides of its bearing (within [`BEARING_TOLERANCE_DEG`]). The test only looks back,
//! so the scan can be matched and inserted at once.
//!
//! Three guards keep static surfaces out:
//! - the return's surface, from its neighbours in the scan, must face the earlier beam at
//!   least [`GRAZING_DEG`]: at grazing incidence a heatmap column spans tens of centimetres
//!   of range along a wall, and its peak wanders within them;
//! - earlier returns within [`FAR_EDGE_M`] of the farthest range seen are no evidence: a
//!   wall just beyond a heatmap's range shows in its last bin, nearer than it is;
//! - only runs of at least [`MIN_RUN`] consecutive flagged returns count: a person at 2–4 m
//!   spans five to ten 0.8° columns, a stray misfit one or two.
//!
//! A scan looking through the gap a person left sees what they hid, beyond: never flagged.
//! So a person walking away is not caught, but their copy in the map is cleared by the
//! next node's beams unless they turn and walk back, hiding it — and then their returns,
//! now in seen-through space, are flagged, and nothing is left to pull towards the copy.
//!
//! Used for sparse scans without odometry (see `slam::surfaces`), where nothing else holds the
//! estimate (history: docs/tuning-history.md#moving-objects).

use glam::DVec2;
use sim::Pose2;
use std::collections::VecDeque;

/// Youngest earlier scan tested against: a person walking at 0.5 m/s covers [`MARGIN_M`]
/// in 0.2 s.
pub const MIN_AGE_S: f64 = 0.25;
/// Oldest earlier scan tested against: the older, the more the pose error since then
/// shows as motion.
pub const MAX_AGE_S: f64 = 0.5;
/// How far short of an earlier beam's return a return must lie.
pub const MARGIN_M: f64 = 0.1;
/// How close in bearing the earlier returns on each side must be (two 0.8° heatmap
/// columns).
pub const BEARING_TOLERANCE_DEG: f64 = 1.5;
/// Least angle between a return's surface and the earlier beam.
pub const GRAZING_DEG: f64 = 30.0;
/// Earlier returns this close to the farthest range seen are taken as clipped.
pub const FAR_EDGE_M: f64 = 0.1;
/// Least number of consecutive flagged returns that make a moving object.
pub const MIN_RUN: usize = 3;
/// Neighbouring returns closer than this lie on one surface (as in the SLAM's joining of a
/// sparse scan's returns).
pub const NEIGHBOUR_GAP_M: f64 = 0.3;

/// One earlier scan: its pose and its returns as (bearing, range), by bearing.
#[derive(Debug)]
struct Polar {
    t_s: f64,
    sensor_from_world: Pose2,
    origin: DVec2,
    returns: Vec<(f64, f64)>,
}

/// The last [`MAX_AGE_S`] of scans, each at its matched pose.
#[derive(Debug, Default)]
pub struct RecentScans {
    scans: VecDeque<Polar>,
    farthest_m: f64,
}

impl RecentScans {
    /// Keeps the scan of `points` (sensor frame) at `t_s`, matched at `world_from_sensor`.
    pub fn push(&mut self, t_s: f64, world_from_sensor: Pose2, points: &[DVec2]) {
        let mut returns: Vec<(f64, f64)> = points
            .iter()
            .map(|p| (p.y.atan2(p.x), p.length()))
            .collect();
        returns.sort_by(|a, b| a.0.total_cmp(&b.0));
        self.farthest_m = returns.iter().fold(self.farthest_m, |m, r| m.max(r.1));
        self.scans.push_back(Polar {
            t_s,
            sensor_from_world: world_from_sensor.inverse(),
            origin: world_from_sensor.translation(),
            returns,
        });
        while self.scans.front().is_some_and(|s| t_s - s.t_s > MAX_AGE_S) {
            self.scans.pop_front();
        }
    }

    /// For each of `points` (sensor frame, in beam order, a scan at `t_s` predicted at
    /// `world_from_sensor`): whether it lies on a moving object.
    pub fn moving(&self, t_s: f64, world_from_sensor: Pose2, points: &[DVec2]) -> Vec<bool> {
        let earlier: Vec<&Polar> = self
            .scans
            .iter()
            .filter(|s| (MIN_AGE_S..=MAX_AGE_S).contains(&(t_s - s.t_s)))
            .collect();
        let far_m = points
            .iter()
            .fold(self.farthest_m, |m, p| m.max(p.length()))
            - FAR_EDGE_M;
        let tolerance_rad = BEARING_TOLERANCE_DEG.to_radians();
        let min_sin = GRAZING_DEG.to_radians().sin();
        let mut flags: Vec<bool> = (0..points.len())
            .map(|i| {
                let Some(tangent) = surface_direction(points, i) else {
                    return false;
                };
                let tangent = world_from_sensor.transform_vector(tangent);
                let q = world_from_sensor.transform_point(points[i]);
                earlier.iter().any(|s| {
                    let beam = (q - s.origin).normalize_or_zero();
                    if tangent.perp_dot(beam).abs() < min_sin {
                        return false;
                    }
                    let u = s.sensor_from_world.transform_point(q);
                    let (bearing, range_m) = (u.y.atan2(u.x), u.length());
                    let k = s.returns.partition_point(|r| r.0 < bearing);
                    let left = k.checked_sub(1).map(|j| s.returns[j]);
                    let right = s.returns.get(k).copied();
                    let beyond = |r: Option<(f64, f64)>| {
                        r.is_some_and(|(b, r)| {
                            (b - bearing).abs() <= tolerance_rad
                                && r > range_m + MARGIN_M
                                && r < far_m
                        })
                    };
                    beyond(left) && beyond(right)
                })
            })
            .collect();
        // Short runs are misfits, not objects.
        let mut start = 0;
        while start < flags.len() {
            let end = start + flags[start..].iter().take_while(|&&f| f).count();
            if end - start < MIN_RUN {
                flags[start..end].fill(false);
            }
            start = end + 1;
        }
        flags
    }
}

/// Direction of the surface through return `i` (unit, sensor frame), from its neighbours
/// in beam order within [`NEIGHBOUR_GAP_M`] of it; `None` for an isolated return.
fn surface_direction(points: &[DVec2], i: usize) -> Option<DVec2> {
    let p = points[i];
    let near = |j: Option<usize>| {
        j.and_then(|j| points.get(j))
            .copied()
            .filter(|q| q.distance(p) <= NEIGHBOUR_GAP_M)
            .unwrap_or(p)
    };
    let d = near(i.checked_add(1)) - near(i.checked_sub(1));
    (d.length() > 1e-6).then(|| d.normalize())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Returns every 0.8° over ±50° of a scene: a wall at `wall_m` ahead and, in front of
    /// it, a person's front (a segment across bearings `person_deg`) at `person_m`.
    fn scene(wall_m: f64, person_m: f64, person_deg: (f64, f64)) -> Vec<DVec2> {
        (0..126)
            .map(|k| {
                let deg = -50.0 + 0.8 * k as f64;
                let r = if (person_deg.0..=person_deg.1).contains(&deg) {
                    person_m
                } else {
                    wall_m / deg.to_radians().cos()
                };
                DVec2::from_angle(deg.to_radians()) * r
            })
            .collect()
    }

    #[test]
    fn a_person_walking_towards_the_sensor_is_flagged_and_the_room_is_not() {
        let mut recent = RecentScans::default();
        recent.push(0.0, Pose2::IDENTITY, &scene(4.0, 3.0, (-4.0, 4.0)));
        // 0.3 s later the sensor has moved 0.1 m on and the person 0.3 m towards it.
        let at = Pose2::new(0.1, 0.0, 0.0);
        let now = scene(3.9, 2.6, (-4.0, 4.0));
        let flags = recent.moving(0.3, at, &now);
        for (p, f) in now.iter().zip(&flags) {
            let on_person = p.length() < 2.7;
            // The person's outermost returns border the wall: their surface runs along the
            // beam there, and they may go either way.
            if on_person && p.y.abs() < 0.12 {
                assert!(*f, "person return {p} not flagged");
            }
            if !on_person {
                assert!(!*f, "wall return {p} flagged");
            }
        }
        // The same scan compared with itself, or with one too recent, flags nothing.
        assert!(!recent.moving(0.1, at, &now).contains(&true));
    }

    #[test]
    fn a_wall_at_grazing_incidence_whose_returns_wander_is_not_flagged() {
        // Returns every 0.8° from `deg`, each `shift_m` along its beam from `wall(bearing)`.
        let returns = |deg: f64, wall: &dyn Fn(f64) -> f64, shift_m: f64| -> Vec<DVec2> {
            (0..10)
                .map(|k| {
                    let b = (deg + 0.8 * k as f64).to_radians();
                    DVec2::from_angle(b) * (wall(b) + shift_m)
                })
                .collect()
        };
        // A corridor wall 0.9 m to the side seen at 18–25°, its returns 0.15 m beyond it
        // then 0.15 m short of it, as a heatmap column's peak wanders along a wall it sees
        // at grazing incidence.
        let side = |b: f64| 0.9 / b.sin();
        let far = [DVec2::new(0.0, 5.0)];
        let mut recent = RecentScans::default();
        recent.push(0.0, Pose2::IDENTITY, &far);
        recent.push(0.0, Pose2::IDENTITY, &returns(18.0, &side, 0.15));
        let flags = recent.moving(0.3, Pose2::IDENTITY, &returns(18.0, &side, -0.15));
        assert!(!flags.contains(&true), "{flags:?}");
        // The same wander on a wall facing the sensor is a moving object (the sensor has
        // seen farther than the wall).
        let ahead = |b: f64| 3.0 / b.cos();
        let mut recent = RecentScans::default();
        recent.push(0.0, Pose2::IDENTITY, &far);
        recent.push(0.0, Pose2::IDENTITY, &returns(-4.0, &ahead, 0.15));
        let flags = recent.moving(0.3, Pose2::IDENTITY, &returns(-4.0, &ahead, -0.15));
        assert!(flags.iter().filter(|&&f| f).count() >= 8, "{flags:?}");
    }

    #[test]
    fn one_or_two_returns_short_of_the_earlier_scan_are_not_an_object() {
        let mut recent = RecentScans::default();
        recent.push(0.0, Pose2::IDENTITY, &scene(4.0, 4.0, (0.0, 0.0)));
        // Two columns (0.8° apart) now return 0.5 m short: less than a run.
        let now = scene(4.0, 3.5, (-0.5, 1.0));
        assert!(!recent.moving(0.3, Pose2::IDENTITY, &now).contains(&true));
        // Five columns do make one.
        let now = scene(4.0, 3.5, (-2.0, 2.0));
        let flagged = recent.moving(0.3, Pose2::IDENTITY, &now);
        assert!(flagged.iter().filter(|&&f| f).count() >= 3, "{flagged:?}");
    }

    #[test]
    fn returns_at_the_farthest_range_are_no_evidence_of_free_space() {
        // A wall just beyond a 5 m heatmap shows in its last bin; the robot then closes in.
        let clipped: Vec<DVec2> = (0..20)
            .map(|k| DVec2::from_angle((-8.0 + 0.8 * k as f64).to_radians()) * 4.98)
            .collect();
        let mut recent = RecentScans::default();
        recent.push(0.0, Pose2::IDENTITY, &clipped);
        let nearer: Vec<DVec2> = clipped.iter().map(|p| *p * (4.8 / 4.98)).collect();
        assert!(!recent.moving(0.3, Pose2::IDENTITY, &nearer).contains(&true));
        // The same scene well inside the range is flagged.
        let mut recent = RecentScans::default();
        recent.push(0.0, Pose2::IDENTITY, &clipped);
        recent.push(0.01, Pose2::IDENTITY, &[DVec2::new(6.0, 0.0)]);
        assert!(recent.moving(0.3, Pose2::IDENTITY, &nearer).contains(&true));
    }
}
