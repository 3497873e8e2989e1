//! Ray casting: the seam between the simulated world and the sensor models.
//!
//! Sensors see the world only through [`RayCaster`]: one required method that returns the
//! first surface along a ray. [`RapierScene`] answers it from the rapier2d broad phase of a
//! running [`crate::Simulator`]; [`SegmentScene`] is an exact in-memory implementation for
//! tests.

use crate::material::{Material, MaterialId, MaterialTable};
use glam::DVec2;
use rapier2d::prelude::*;

/// The first surface a ray meets.
#[derive(Debug, Clone, Copy)]
pub struct RayHit<'a> {
    /// Distance from the ray origin, metres.
    pub range_m: f64,
    /// Unit surface normal at the hit, world frame, pointing back towards the ray origin.
    pub normal: DVec2,
    /// The surface's material.
    pub material: &'a Material,
}

/// Anything a sensor can cast rays into.
pub trait RayCaster {
    /// The first surface along the ray from `origin` in unit direction `dir`, within
    /// `max_range_m`. Rays starting inside a shape see its boundary from the inside.
    fn cast_ray(&self, origin: DVec2, dir: DVec2, max_range_m: f64) -> Option<RayHit<'_>>;
}

/// Packs a material id into a collider's `user_data`.
pub(crate) fn user_data_of(material: MaterialId) -> u128 {
    material.0 as u128
}

/// Ray casts against a simulator's colliders (static obstacles and actors), skipping the robot.
pub struct RapierScene<'a> {
    pipeline: QueryPipeline<'a>,
    colliders: &'a ColliderSet,
    materials: &'a MaterialTable,
}

impl std::fmt::Debug for RapierScene<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RapierScene")
            .field("colliders", &self.colliders.len())
            .finish_non_exhaustive()
    }
}

impl<'a> RapierScene<'a> {
    pub(crate) fn new(
        physics: &'a PhysicsWorld,
        robot: RigidBodyHandle,
        materials: &'a MaterialTable,
    ) -> Self {
        let filter = QueryFilter::default().exclude_rigid_body(robot);
        RapierScene {
            pipeline: physics.query_pipeline_with_filter(filter),
            colliders: &physics.colliders,
            materials,
        }
    }
}

impl RayCaster for RapierScene<'_> {
    fn cast_ray(&self, origin: DVec2, dir: DVec2, max_range_m: f64) -> Option<RayHit<'_>> {
        let ray = Ray::new(
            Vector::new(origin.x as f32, origin.y as f32),
            Vector::new(dir.x as f32, dir.y as f32),
        );
        let (handle, hit) =
            self.pipeline
                .cast_ray_and_get_normal(&ray, max_range_m as f32, false)?;
        let material = MaterialId(self.colliders.get(handle)?.user_data as u16);
        let mut normal = DVec2::new(hit.normal.x as f64, hit.normal.y as f64);
        if normal.dot(dir) > 0.0 {
            normal = -normal;
        }
        Some(RayHit {
            range_m: hit.time_of_impact as f64,
            normal,
            material: self.materials.get(material),
        })
    }
}

/// An exact in-memory scene of line segments, for tests of sensor models.
#[derive(Debug, Clone)]
pub struct SegmentScene {
    /// Segments (a, b) and their materials.
    pub segments: Vec<(DVec2, DVec2, MaterialId)>,
    /// The materials the segments use.
    pub materials: MaterialTable,
}

impl SegmentScene {
    /// An empty scene with the built-in materials.
    pub fn new() -> Self {
        SegmentScene {
            segments: Vec::new(),
            materials: MaterialTable::builtin(),
        }
    }

    /// Adds a segment of a built-in material; panics on an unknown name (test helper).
    pub fn with_segment(mut self, a: DVec2, b: DVec2, material: &str) -> Self {
        let id = self
            .materials
            .id(material)
            .unwrap_or_else(|| panic!("unknown material {material}"));
        self.segments.push((a, b, id));
        self
    }
}

impl SegmentScene {
    /// Faces (both sides of every segment) and edges (every end) for the radar and sonar
    /// image methods.
    pub fn surfaces(&self) -> crate::surfaces::Surfaces {
        let mut s = crate::surfaces::Surfaces {
            materials: self.materials.clone(),
            ..Default::default()
        };
        for &(a, b, material) in &self.segments {
            let n = (b - a).normalize().perp();
            for side in [1.0, -1.0] {
                s.faces.push(crate::surfaces::Face {
                    a,
                    b,
                    normal: n * side,
                    material,
                });
            }
            for point in [a, b] {
                s.edges.push(crate::surfaces::Edge { point, material });
            }
        }
        s.indexed()
    }
}

impl Default for SegmentScene {
    fn default() -> Self {
        Self::new()
    }
}

impl RayCaster for SegmentScene {
    fn cast_ray(&self, origin: DVec2, dir: DVec2, max_range_m: f64) -> Option<RayHit<'_>> {
        let mut best: Option<(f64, DVec2, MaterialId)> = None;
        for &(a, b, m) in &self.segments {
            let e = b - a;
            let denom = dir.perp_dot(e);
            if denom.abs() < 1e-15 {
                continue;
            }
            let w = a - origin;
            let t = w.perp_dot(e) / denom;
            let s = w.perp_dot(dir) / denom;
            if t >= 0.0
                && t <= max_range_m
                && (0.0..=1.0).contains(&s)
                && best.is_none_or(|b| t < b.0)
            {
                let mut n = e.perp().normalize();
                if n.dot(dir) > 0.0 {
                    n = -n;
                }
                best = Some((t, n, m));
            }
        }
        best.map(|(t, n, m)| RayHit {
            range_m: t,
            normal: n,
            material: self.materials.get(m),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segment_scene_hits_nearest_segment_with_facing_normal() {
        let scene = SegmentScene::new()
            .with_segment(DVec2::new(3.0, -1.0), DVec2::new(3.0, 1.0), "concrete")
            .with_segment(DVec2::new(2.0, -1.0), DVec2::new(2.0, 1.0), "glass");
        let hit = scene
            .cast_ray(DVec2::ZERO, DVec2::X, 10.0)
            .expect("hits the glass");
        assert!((hit.range_m - 2.0).abs() < 1e-12);
        assert_eq!(hit.material.name, "glass");
        assert!((hit.normal - DVec2::new(-1.0, 0.0)).length() < 1e-12);
        assert!(scene.cast_ray(DVec2::ZERO, -DVec2::X, 10.0).is_none());
    }
}
