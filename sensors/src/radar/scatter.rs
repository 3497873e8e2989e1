//! Scatterers: dense ray casts over the radar's field of view, each hit a surface patch with
//! an incidence-dependent backscatter coefficient and a random phase.
//!
//! Backscatter per unit area (geometric-optics solution of the Kirchhoff model for a rough
//! surface with Gaussian slopes of rms s; Ulaby, Moore & Fung, *Microwave Remote Sensing*
//! vol. II, §12-4): σ⁰(θ) = |Γ|² exp(−tan²θ / 2s²) / (2 s² cos⁴θ), plus a small diffuse part
//! k_d |Γ|² cos²θ that keeps oblique surfaces faintly visible, as mmWave sees them. The
//! material's lobe width w sets s = tan w. A patch of length ΔL = R Δφ / cos θ (and a unit
//! effective height) returns amplitude ρ = √(σ⁰ ΔL). Its phase is random and tied to the
//! patch's position on the surface (a hash at 1 mm): many patches per resolution cell
//! interfere into Rayleigh speckle, which decorrelates as soon as the robot moves by a
//! fraction of the 3.8 mm wavelength.

use glam::DVec2;
use sim::material::RadarProperties;
use sim::{Pose2, RayCaster};

/// Diffuse backscatter fraction k_d (an assumption; it sets how faint oblique walls are).
pub const DIFFUSE_FRACTION: f64 = 0.05;

/// A scattering surface patch, in the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scatterer {
    /// Position, metres.
    pub point: DVec2,
    /// Unit surface normal facing the sensor.
    pub normal: DVec2,
    /// The surface's radar properties.
    pub material: RadarProperties,
    /// Patch length along the surface, metres.
    pub length_m: f64,
    /// Random phase of the patch, radians.
    pub phase_rad: f64,
}

impl Scatterer {
    /// Backscatter amplitude ρ = √(σ⁰ ΔL) for a wave arriving with incidence cosine `cos_i`.
    pub fn reflectivity(&self, cos_i: f64) -> f64 {
        let c = cos_i.clamp(0.05, 1.0);
        let s = self.material.lobe_width_deg.to_radians().tan().max(1e-3);
        let tan2 = (1.0 - c * c) / (c * c);
        let gamma2 = self.material.reflectance * self.material.reflectance;
        let sigma0 = gamma2
            * ((-tan2 / (2.0 * s * s)).exp() / (2.0 * s * s * c.powi(4))
                + DIFFUSE_FRACTION * c * c);
        (sigma0 * self.length_m).sqrt()
    }
}

/// Phase of a surface point: a hash of its position on a 1 mm lattice, uniform in [0, 2π).
pub fn surface_phase(p: DVec2) -> f64 {
    let qx = (p.x * 1000.0).round() as i64 as u64;
    let qy = (p.y * 1000.0).round() as i64 as u64;
    let mut h = qx.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ qy.wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    h ^= h >> 31;
    h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= h >> 29;
    (h >> 11) as f64 / (1u64 << 53) as f64 * std::f64::consts::TAU
}

/// Casts `count` rays evenly over ±`half_fov_rad` from the sensor and returns the patches hit
/// within `max_range_m`.
pub fn cast(
    scene: &dyn RayCaster,
    world_from_sensor: Pose2,
    half_fov_rad: f64,
    count: usize,
    max_range_m: f64,
    rays: &mut u64,
) -> Vec<Scatterer> {
    let origin = world_from_sensor.translation();
    let step = 2.0 * half_fov_rad / count as f64;
    let mut out = Vec::with_capacity(count);
    for k in 0..count {
        let bearing = -half_fov_rad + (k as f64 + 0.5) * step;
        let dir = DVec2::from_angle(world_from_sensor.theta_rad + bearing);
        *rays += 1;
        let Some(hit) = scene.cast_ray(origin, dir, max_range_m) else {
            continue;
        };
        let cos_i = (-dir.dot(hit.normal)).clamp(0.05, 1.0);
        let point = origin + dir * hit.range_m;
        out.push(Scatterer {
            point,
            normal: hit.normal,
            material: hit.material.radar,
            length_m: hit.range_m * step / cos_i,
            phase_rad: surface_phase(point),
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backscatter_peaks_at_normal_incidence_and_is_faint_when_oblique() {
        let s = Scatterer {
            point: DVec2::ZERO,
            normal: DVec2::X,
            material: RadarProperties {
                reflectance: 0.4,
                lobe_width_deg: 10.0,
            },
            length_m: 1.0,
            phase_rad: 0.0,
        };
        let normal = s.reflectivity(1.0);
        let oblique = s.reflectivity(60f64.to_radians().cos());
        // Normal: |Γ| / (√2 s) = 0.4 / (√2 tan 10°) ≈ 1.60 (plus the small diffuse part).
        assert!(
            (normal
                - (0.4f64.powi(2) * (1.0 / (2.0 * 10f64.to_radians().tan().powi(2)) + 0.05))
                    .sqrt())
            .abs()
                < 1e-9
        );
        assert!(
            20.0 * (normal / oblique).log10() > 20.0,
            "{normal} vs {oblique}"
        );
    }

    #[test]
    fn surface_phases_are_uniform() {
        let n = 20_000;
        let mean: f64 = (0..n)
            .map(|i| surface_phase(DVec2::new(i as f64 * 0.001, 0.37)))
            .sum::<f64>()
            / n as f64;
        assert!((mean - std::f64::consts::PI).abs() < 0.05, "{mean}");
    }
}
