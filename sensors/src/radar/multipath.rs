//! Multipath by the image method.
//!
//! A scatterer P reached via a planar face W is reached along the straight line to its image
//! P′ (P mirrored across W), bouncing at the point where that line crosses W (Allen & Berkley,
//! "Image method for efficiently simulating small-room acoustics", JASA 65(4), 1979 — the
//! same geometry holds for mmWave specular reflection). Each scatterer thus has *legs*
//! between it and the sensor: the direct one, and one per face that mirrors it with both
//! segments of the bounce unobstructed. A path pairs a departure leg with an arrival leg:
//!
//! - direct + direct: the target itself;
//! - direct + via W, via W + direct: the first-order paths (sensor → wall → target → sensor
//!   and sensor → target → wall → sensor);
//! - via W + via W: the second-order path with two bounces on W — a ghost at the mirror
//!   position; via W₁ + via W₂: two bounces on two faces.
//!
//! The ghost appears at half the total path length, departing and arriving along its legs'
//! directions, with amplitude ρ · Γ_dep Γ_arr · G(θ_dep) G(θ_arr) / (L_dep L_arr) — the radar
//! equation with each leg's spreading. Specular reflection uses the face material's normal
//! incidence |Γ| at every angle (Fresnel's angle dependence is left out).

use super::scatter::Scatterer;
use super::signal::Path;
use glam::DVec2;
use sim::RayCaster;
use sim::surfaces::{Face, Surfaces};

/// One way between the sensor and a scatterer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Leg {
    /// Length, metres.
    pub length_m: f64,
    /// Unit direction of the leg at the sensor (world frame).
    pub dir: DVec2,
    /// Product of the reflection coefficients along the leg (1 for the direct leg).
    pub gain: f64,
    /// Cosine of the leg's incidence on the scatterer's surface.
    pub cos_incidence: f64,
}

/// Whether the ray `from`→`to` reaches `to` (nothing hit more than `slack_m` before it).
fn clear(scene: &dyn RayCaster, from: DVec2, to: DVec2, slack_m: f64, rays: &mut u64) -> bool {
    let d = to - from;
    let len = d.length();
    if len < 1e-6 {
        return true;
    }
    *rays += 1;
    match scene.cast_ray(from, d / len, len) {
        Some(hit) => hit.range_m >= len - slack_m,
        None => true,
    }
}

/// The faces of `surfaces` that can mirror a leg from `sensor`, in their order: those that
/// face it ([`legs`] asks that first) and that it sees. A leg's bounce must be seen from the
/// sensor (its first segment is checked clear, to 1 cm), so it lies on a face some line of
/// sight reaches ([`Surfaces::faces_in_sight`]; a 5 cm slack covers the clear test's
/// 1 cm and the colliders' f32). Where the view is still open at the 64 m cap, the faces
/// beyond it are in too.
pub fn mirrors(surfaces: &Surfaces, sensor: DVec2) -> Vec<&Face> {
    let mut faces = surfaces
        .faces_in_sight(sensor, SIGHT_CAP_M, SIGHT_SLACK_M)
        .unwrap_or_else(|| surfaces.faces.iter().collect());
    faces.retain(|f| f.side(sensor) > FACING_M);
    faces
}

/// How far in front of a face the sensor must be for it to mirror, metres.
const FACING_M: f64 = 1e-3;

/// Farthest sight [`mirrors`] resolves, metres: faces reaching beyond it count as seen.
const SIGHT_CAP_M: f64 = 64.0;

/// Margin past where a line of sight ends, metres.
const SIGHT_SLACK_M: f64 = 0.05;

/// The direct leg and every single-bounce leg between `sensor` and `p`, by the faces
/// `mirrors` (of `surfaces`, in their order).
pub fn legs(
    scene: &dyn RayCaster,
    surfaces: &Surfaces,
    mirrors: &[&Face],
    sensor: DVec2,
    p: &Scatterer,
    rays: &mut u64,
) -> Vec<Leg> {
    let to_p = p.point - sensor;
    let r = to_p.length().max(1e-6);
    let mut out = vec![Leg {
        length_m: r,
        dir: to_p / r,
        gain: 1.0,
        cos_incidence: (-(to_p / r).dot(p.normal)).abs(),
    }];
    for &face in mirrors {
        // Both the sensor and the scatterer in front of the face, the scatterer not on it.
        let (ds, dp) = (face.side(sensor), face.side(p.point));
        if ds <= FACING_M || dp <= 0.01 {
            continue;
        }
        let image = face.mirror(p.point);
        let Some(bounce) = face.crossing(sensor, image) else {
            continue;
        };
        let out_dir = (p.point - bounce).normalize();
        let eps = face.normal * 1e-3;
        if !clear(scene, sensor, bounce, 0.01, rays)
            || !clear(scene, bounce + eps, p.point, 0.02, rays)
        {
            continue;
        }
        let length_m = sensor.distance(bounce) + bounce.distance(p.point);
        out.push(Leg {
            length_m,
            dir: (bounce - sensor) / sensor.distance(bounce).max(1e-9),
            gain: face_gain(face.material, surfaces),
            cos_incidence: out_dir.dot(p.normal).abs(),
        });
    }
    out
}

fn face_gain(material: sim::MaterialId, surfaces: &Surfaces) -> f64 {
    surfaces.materials.get(material).radar.reflectance
}

/// All paths of scatterer `p` from its legs, in the sensor frame.
///
/// `gain` is the one-way antenna amplitude pattern over the sensor-frame bearing;
/// `sensor_velocity` (world frame) gives each leg's length rate.
pub fn paths(
    p: &Scatterer,
    legs: &[Leg],
    world_from_sensor: sim::Pose2,
    sensor_velocity: DVec2,
    gain: impl Fn(f64) -> f64,
    out: &mut Vec<Path>,
) {
    let sensor_from_world = world_from_sensor.inverse();
    let bearing = |d: DVec2| {
        let s = sensor_from_world.transform_vector(d);
        s.y.atan2(s.x)
    };
    let info: Vec<(f64, f64, f64)> = legs
        .iter()
        .map(|l| {
            let b = bearing(l.dir);
            (b.sin(), gain(b), -sensor_velocity.dot(l.dir))
        })
        .collect();
    // legs[0] is the direct leg (`legs`), every other one bounces once.
    let bounces = |k: usize| u8::from(k > 0);
    for (kd, (d, di)) in legs.iter().zip(&info).enumerate() {
        for (ka, (a, ai)) in legs.iter().zip(&info).enumerate() {
            let amplitude = p.reflectivity(0.5 * (d.cos_incidence + a.cos_incidence))
                * d.gain
                * a.gain
                * di.1
                * ai.1
                / (d.length_m * a.length_m);
            if amplitude <= 0.0 {
                continue;
            }
            out.push(Path {
                length_m: d.length_m + a.length_m,
                sin_dep: di.0,
                sin_arr: ai.0,
                amplitude,
                phase_rad: p.phase_rad,
                length_rate_mps: di.2 + ai.2,
                bounces: bounces(kd) + bounces(ka),
            });
        }
    }
}
