//! Specular acoustics: which echoes an in-air sonar receives, from where, how strong.
//!
//! At 20–80 kHz (λ = 4–17 mm) walls, glass and furniture are acoustic mirrors
//! (`sensor-reference.md` §5.2), so echoes come from few points, found by geometry rather than
//! by dense ray casts (Kuc & Siegel, "Physically based simulation model for acoustic sensor
//! robot navigation", IEEE T-PAMI 9(6), 1987):
//!
//! - **Faces** (image source): a plane echoes from the foot of the perpendicular from the
//!   sensor, amplitude R / 2d (spherical spreading to the image 2d away). Where that foot lies
//!   off the face, the face's point nearest to it echoes, weighted by the material's specular
//!   lobe g(2i) = exp(−(2i)² / 2w²) at that point's incidence i — so a wall turned away by more
//!   than a lobe width goes silent.
//! - **Posts**: a cylinder echoes from its normal-incidence point; its curvature spreads the
//!   reflected wave in the horizontal plane (convex mirror, focal length a/2), amplitude
//!   R/ρ · √(1/2) · √(q/(q+ρ)) with q = aρ/(a+2ρ), ρ the range to the surface — the ray-tube
//!   form of geometrical acoustics, reducing to R/2ρ for a plane.
//! - **Two bounces** (second-order images of the sensor over every ordered pair of faces): a
//!   90° corner retro-reflects from its corner point for any view inside it; other pairs give
//!   multi-bounce phantoms, e.g. across a corridor.
//! - **Edges** diffract weakly: a convex corner echoes omnidirectionally at a fixed
//!   [`EDGE_DIFFRACTION_DB`] below a plane at the same range.
//!
//! Every leg is checked for occlusion with a ray cast. The emitter and microphones are taken
//! as omnidirectional in azimuth apart from a cos θ factor each way (their patterns are not
//! in the reference sheet).

use glam::DVec2;
use sim::surfaces::{Face, Surfaces};
use sim::{Pose2, RayCaster};

/// Edge diffraction below a plane at the same range, dB: SonoTraceUE's default diffraction
/// strength (0.025–0.05) against its specular strength (8–10), `sensor-reference.md` §5.2.
pub const EDGE_DIFFRACTION_DB: f64 = -45.0;

/// One echo, in the sensor frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Echo {
    /// Path from the emitter to the last reflection point, metres.
    pub outbound_m: f64,
    /// The last reflection point (sensor frame, in the array's plane), metres.
    pub point: DVec2,
    /// Pressure amplitude at the array (re 1 m from the emitter), before air absorption.
    pub amplitude: f64,
}

impl Echo {
    /// Total path emitter → … → array centre, metres.
    pub fn path_m(&self) -> f64 {
        self.outbound_m + self.point.length()
    }

    /// Arrival azimuth, radians.
    pub fn azimuth_rad(&self) -> f64 {
        self.point.y.atan2(self.point.x)
    }
}

/// A moving disc (a person) at its position now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Disc {
    /// Centre, world frame, metres.
    pub center: DVec2,
    /// Radius, metres.
    pub radius_m: f64,
    /// Pressure reflection coefficient.
    pub reflectance: f64,
}

fn lobe(two_i_rad: f64, width_deg: f64) -> f64 {
    let w = width_deg.to_radians().max(1e-3);
    (-(two_i_rad * two_i_rad) / (2.0 * w * w)).exp()
}

/// One-way directivity over the sensor-frame bearing.
fn directivity(bearing: f64) -> f64 {
    bearing.cos().max(0.0)
}

fn visible(scene: &dyn RayCaster, from: DVec2, to: DVec2, slack_m: f64, rays: &mut u64) -> bool {
    let d = to - from;
    let len = d.length();
    if len < 1e-6 {
        return true;
    }
    *rays += 1;
    scene
        .cast_ray(from, d / len, len)
        .is_none_or(|hit| hit.range_m >= len - slack_m)
}

/// How much farther than the range a face may lie and still be searched, metres: a double
/// bounce's points lie on their faces to within [`crossing`]'s 5 mm.
const REACH_SLACK_M: f64 = 0.01;

/// Margin past where a line of sight ends within which a face counts as seen, metres: an
/// echo's points are checked visible to 1 cm, 1 mm off their face, and lie on it to within
/// [`crossing`]'s 5 mm; the rest covers the colliders' f32.
const SIGHT_SLACK_M: f64 = 0.05;

/// Every echo of the scene from the sensor pose, within `max_range_m` (half the path).
///
/// Only faces within `max_range_m` of the sensor can echo: a single bounce's path is twice
/// the range to its point, and a double bounce's (s → b₁ → b₂ → s) is at least twice the
/// range to either point (the triangle inequality). And only faces the sensor sees: every
/// point an echo bounces off must be visible from it. So the other faces are left out
/// before the faces are paired, and the echoes are those of all faces, in the same order.
pub fn echoes(
    scene: &dyn RayCaster,
    surfaces: &Surfaces,
    discs: &[Disc],
    world_from_sensor: Pose2,
    max_range_m: f64,
    rays: &mut u64,
) -> Vec<Echo> {
    let near = surfaces.faces_in_sight_within(
        world_from_sensor.translation(),
        max_range_m + REACH_SLACK_M,
        SIGHT_SLACK_M,
    );
    echoes_among(
        scene,
        surfaces,
        &near,
        discs,
        world_from_sensor,
        max_range_m,
        rays,
    )
}

/// [`echoes`] from the faces `faces` of `surfaces`.
fn echoes_among(
    scene: &dyn RayCaster,
    surfaces: &Surfaces,
    faces: &[&Face],
    discs: &[Disc],
    world_from_sensor: Pose2,
    max_range_m: f64,
    rays: &mut u64,
) -> Vec<Echo> {
    let view = View {
        scene,
        surfaces,
        faces,
        s: world_from_sensor.translation(),
        sensor_from_world: world_from_sensor.inverse(),
        max_range_m,
    };
    let mut out = Vec::new();
    view.faces(&mut out, rays);
    view.cylinders(discs, &mut out, rays);
    view.double_bounces(&mut out, rays);
    view.edges(&mut out, rays);
    merge_coincident(out)
}

/// The scene as the transceiver at `s` sees it.
struct View<'a> {
    scene: &'a dyn RayCaster,
    surfaces: &'a Surfaces,
    /// The faces that can echo.
    faces: &'a [&'a Face],
    /// The transceiver, world frame.
    s: DVec2,
    sensor_from_world: Pose2,
    max_range_m: f64,
}

impl View<'_> {
    /// A world point in the sensor frame.
    fn local(&self, p: DVec2) -> DVec2 {
        self.sensor_from_world.transform_point(p)
    }

    /// The bearing of a world point from the sensor's axis, radians.
    fn bearing(&self, p: DVec2) -> f64 {
        let q = self.local(p);
        q.y.atan2(q.x)
    }

    /// Faces: the image source, or the nearest point weighted by the lobe.
    fn faces(&self, out: &mut Vec<Echo>, rays: &mut u64) {
        let (s, surfaces) = (self.s, self.surfaces);
        for &f in self.faces {
            let d = f.side(s);
            if d <= 0.0 {
                continue;
            }
            let foot = s - f.normal * d;
            let ab = f.b - f.a;
            let t = ((foot - f.a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0);
            let p = f.a + ab * t;
            let range = s.distance(p);
            if range > self.max_range_m || range < 1e-3 {
                continue;
            }
            let m = surfaces.materials.get(f.material).sonar;
            let cos_i = ((s - p).dot(f.normal) / range).clamp(-1.0, 1.0);
            let g = lobe(2.0 * cos_i.acos(), m.lobe_width_deg);
            if g < 1e-6 || !visible(self.scene, s, p + f.normal * 1e-3, 0.01, rays) {
                continue;
            }
            let b = self.bearing(p);
            out.push(Echo {
                outbound_m: range,
                point: self.local(p),
                amplitude: m.reflectance * g / (2.0 * range) * directivity(b).powi(2),
            });
        }
    }

    /// Posts and people: the normal-incidence point of a convex cylinder.
    fn cylinders(&self, discs: &[Disc], out: &mut Vec<Echo>, rays: &mut u64) {
        let (s, surfaces) = (self.s, self.surfaces);
        let posts = surfaces.posts.iter().map(|p| {
            (
                p.center,
                p.radius_m,
                surfaces.materials.get(p.material).sonar.reflectance,
            )
        });
        for (c, a, refl) in posts.chain(discs.iter().map(|d| (d.center, d.radius_m, d.reflectance)))
        {
            let dist = s.distance(c);
            if dist <= a + 1e-3 {
                continue;
            }
            let rho = dist - a;
            if rho > self.max_range_m {
                continue;
            }
            let p = c + (s - c) / dist * a;
            if !visible(self.scene, s, p, 0.01, rays) {
                continue;
            }
            let q = a * rho / (a + 2.0 * rho);
            let amp = refl / rho * std::f64::consts::FRAC_1_SQRT_2 * (q / (q + rho)).sqrt();
            let b = self.bearing(p);
            out.push(Echo {
                outbound_m: rho,
                point: self.local(p),
                amplitude: amp * directivity(b).powi(2),
            });
        }
    }

    /// Two bounces: image of the sensor across face 1, then face 2.
    fn double_bounces(&self, out: &mut Vec<Echo>, rays: &mut u64) {
        let (s, surfaces, scene) = (self.s, self.surfaces, self.scene);
        for (i, &f1) in self.faces.iter().enumerate() {
            if f1.side(s) <= 0.0 {
                continue;
            }
            let s1 = f1.mirror(s);
            for (j, &f2) in self.faces.iter().enumerate() {
                if i == j {
                    continue;
                }
                let s12 = f2.mirror(s1);
                // Arriving at the sensor from the last bounce B2 on face 2, which is seen along
                // the line to S12; B1 on face 1 lies on the line from B2 to S1.
                let Some(b2) = crossing(f2, s, s12) else {
                    continue;
                };
                let Some(b1) = crossing(f1, b2, s1) else {
                    continue;
                };
                if f2.side(s) <= 0.0 || f2.side(b1) < -1e-3 {
                    continue;
                }
                let total = s.distance(s12);
                if 0.5 * total > self.max_range_m {
                    continue;
                }
                let (b1_off, b2_off) = (b1 + f1.normal * 1e-3, b2 + f2.normal * 1e-3);
                if !visible(scene, s, b1_off, 0.01, rays)
                    || !visible(scene, b1_off, b2_off, 0.01, rays)
                    || !visible(scene, s, b2_off, 0.01, rays)
                {
                    continue;
                }
                let m1 = surfaces.materials.get(f1.material).sonar;
                let m2 = surfaces.materials.get(f2.material).sonar;
                out.push(Echo {
                    outbound_m: s.distance(b1) + b1.distance(b2),
                    point: self.local(b2),
                    amplitude: m1.reflectance * m2.reflectance / total
                        * directivity(self.bearing(b1))
                        * directivity(self.bearing(b2)),
                });
            }
        }
    }

    /// Edges diffract, [`EDGE_DIFFRACTION_DB`] below a face's echo at the same range.
    fn edges(&self, out: &mut Vec<Echo>, rays: &mut u64) {
        let s = self.s;
        let k = 10f64.powf(EDGE_DIFFRACTION_DB / 20.0);
        for e in &self.surfaces.edges {
            let range = s.distance(e.point);
            if range > self.max_range_m
                || range < 1e-3
                || !visible(self.scene, s, e.point, 0.02, rays)
            {
                continue;
            }
            let m = self.surfaces.materials.get(e.material).sonar;
            out.push(Echo {
                outbound_m: range,
                point: self.local(e.point),
                amplitude: k * m.reflectance / (2.0 * range)
                    * directivity(self.bearing(e.point)).powi(2),
            });
        }
    }
}

/// Where the segment `p`→`q` crosses the face, the face's ends included to within 5 mm: a
/// point transceiver looking into a 90° corner is reached only by the double bounce through
/// the corner itself (its second-order image is the sensor mirrored through the corner point).
fn crossing(f: &Face, p: DVec2, q: DVec2) -> Option<DVec2> {
    let (dp, dq) = (f.side(p), f.side(q));
    let x = if dp.abs() < 1e-9 {
        // `p` lies on the face's line (the corner point itself).
        p
    } else if dp * dq < 0.0 {
        p + (q - p) * (dp / (dp - dq))
    } else {
        return None;
    };
    let len = f.length();
    let t = (x - f.a).dot(f.b - f.a) / (len * len);
    let tol = 0.005 / len;
    (t > -tol && t < 1.0 + tol).then_some(x)
}

/// Keeps one of echoes that arrive at the same time from the same point: the two orders of a
/// corner's double bounce are two halves of one retro-reflected beam, not two echoes.
fn merge_coincident(mut echoes: Vec<Echo>) -> Vec<Echo> {
    echoes.sort_by(|a, b| a.path_m().total_cmp(&b.path_m()));
    let mut out: Vec<Echo> = Vec::with_capacity(echoes.len());
    for e in echoes {
        if let Some(last) = out.last_mut()
            && (last.path_m() - e.path_m()).abs() < 1e-3
            && last.point.distance(e.point) < 1e-3
        {
            last.amplitude = last.amplitude.max(e.amplitude);
            continue;
        }
        out.push(e);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The echoes from the faces within reach and in sight equal those from every face —
    /// points, amplitudes and order, for no more rays cast — at the views of
    /// [`crate::bench::for_each_test_view`].
    #[test]
    fn leaving_out_the_faces_out_of_reach_or_sight_changes_no_echo() {
        let range_m = crate::sonar::SonarConfig::default().max_range_m;
        let (mut pruned_somewhere, mut hidden_somewhere) = (false, false);
        crate::bench::for_each_test_view(|surfaces, scene, pose| {
            let all: Vec<&Face> = surfaces.faces.iter().collect();
            let (mut rays_near, mut rays_all) = (0, 0);
            let near = echoes(scene, surfaces, &[], pose, range_m, &mut rays_near);
            let every = echoes_among(scene, surfaces, &all, &[], pose, range_m, &mut rays_all);
            assert_eq!(near, every);
            assert!(rays_near <= rays_all);
            let (p, reach_m) = (pose.translation(), range_m + REACH_SLACK_M);
            let within = surfaces.faces_within(p, reach_m).len();
            pruned_somewhere |= within < all.len();
            hidden_somewhere |= surfaces
                .faces_in_sight_within(p, reach_m, SIGHT_SLACK_M)
                .len()
                < within;
        });
        assert!(
            pruned_somewhere && hidden_somewhere,
            "no view left a face out of reach, or none out of sight: the test tests nothing"
        );
    }
}
