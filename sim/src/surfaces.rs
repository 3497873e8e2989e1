//! The planar faces and convex edges of a world's static geometry.
//!
//! Radar multipath and sonar echoes need more than first hits: the image method mirrors
//! scatterers and the sensor across planar reflectors, and sonar diffracts off convex edges.
//! [`Surfaces`] lists them once per world: every face of every wall (both sides, offset by
//! half the thickness), box and polygon, the convex corners where an edge can diffract, and
//! the circular posts.

use crate::geometry::{point_segment_distance, polygon_area, rectangle_corners};
use crate::material::{MaterialId, MaterialTable};
use crate::sight::FaceGrid;
use crate::world::{Shape, World};
use glam::DVec2;

/// One planar face: the segment `a`→`b`, reflecting on the side `normal` points to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Face {
    /// First end, metres.
    pub a: DVec2,
    /// Second end, metres.
    pub b: DVec2,
    /// Unit outward normal.
    pub normal: DVec2,
    /// Its material.
    pub material: MaterialId,
}

/// A convex corner of an obstacle (a wall end, a box corner), where waves diffract.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Edge {
    /// Position, metres.
    pub point: DVec2,
    /// Its material.
    pub material: MaterialId,
}

/// A circular post.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Post {
    /// Centre, metres.
    pub center: DVec2,
    /// Radius, metres.
    pub radius_m: f64,
    /// Its material.
    pub material: MaterialId,
}

/// The faces, edges and posts of a world's static geometry.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Surfaces {
    /// Planar faces.
    pub faces: Vec<Face>,
    /// Convex edges.
    pub edges: Vec<Edge>,
    /// Circular posts.
    pub posts: Vec<Post>,
    /// The materials the ids refer to.
    pub materials: MaterialTable,
    /// The faces' grid, for [`Surfaces::faces_within`] and [`Surfaces::faces_in_sight`]; built
    /// by [`Surfaces::indexed`] (a grid over other faces than `faces` is not used).
    pub grid: FaceGrid,
}

impl Face {
    /// Mirrors `p` across the face's line.
    pub fn mirror(&self, p: DVec2) -> DVec2 {
        p - 2.0 * (p - self.a).dot(self.normal) * self.normal
    }

    /// Signed distance of `p` from the face's line, positive on the normal's side.
    pub fn side(&self, p: DVec2) -> f64 {
        (p - self.a).dot(self.normal)
    }

    /// Where the segment `p`→`q` crosses the face, if it does (strictly inside the face).
    pub fn crossing(&self, p: DVec2, q: DVec2) -> Option<DVec2> {
        let (dp, dq) = (self.side(p), self.side(q));
        if dp * dq >= 0.0 {
            return None;
        }
        let x = p + (q - p) * (dp / (dp - dq));
        let t = (x - self.a).dot(self.b - self.a) / (self.b - self.a).length_squared();
        (t > 0.0 && t < 1.0).then_some(x)
    }

    /// Length, metres.
    pub fn length(&self) -> f64 {
        self.a.distance(self.b)
    }
}

fn faces_of_ring(points: &[DVec2], material: MaterialId, out: &mut Vec<Face>) {
    // Outward normals: for a counter-clockwise ring, the right-hand perpendicular.
    let ccw = polygon_area(points) > 0.0;
    let n = points.len();
    for i in 0..n {
        let (a, b) = (points[i], points[(i + 1) % n]);
        if a == b {
            continue;
        }
        let t = (b - a).normalize();
        let right = DVec2::new(t.y, -t.x);
        out.push(Face {
            a,
            b,
            normal: if ccw { right } else { -right },
            material,
        });
    }
}

fn convex_corners(points: &[DVec2], material: MaterialId, out: &mut Vec<Edge>) {
    let ccw = polygon_area(points) > 0.0;
    let n = points.len();
    for i in 0..n {
        let (p, c, q) = (points[(i + n - 1) % n], points[i], points[(i + 1) % n]);
        let turn = (c - p).perp_dot(q - c);
        if (turn > 0.0) == ccw {
            out.push(Edge { point: c, material });
        }
    }
}

impl Surfaces {
    /// The faces some point of which lies within `radius_m` of `p`, in their order here: all
    /// that a sensor at `p` whose every echo path stays within that reach can use.
    pub fn faces_within(&self, p: DVec2, radius_m: f64) -> Vec<&Face> {
        crate::sight::faces_within(&self.grid, &self.faces, p, radius_m)
            .into_iter()
            .map(|i| &self.faces[i])
            .collect()
    }

    /// The faces that a line of sight from `p` may reach within `slack_m` of where it ends, in
    /// their order here: those nearest along some bearing closed within `cap_m`, and where the
    /// view is open at `cap_m` every face reaching beyond it; `None` when the grid is not
    /// built. Only faces stop sight here: posts and people only hide more.
    pub fn faces_in_sight(&self, p: DVec2, cap_m: f64, slack_m: f64) -> Option<Vec<&Face>> {
        let seen = crate::sight::in_sight(&self.grid, &self.faces, p, cap_m, slack_m)?;
        Some(seen.into_iter().map(|i| &self.faces[i]).collect())
    }

    /// [`Surfaces::faces_within`] `radius_m` that are also [in sight](Surfaces::faces_in_sight)
    /// with the cap at `radius_m`, in their order here.
    pub fn faces_in_sight_within(&self, p: DVec2, radius_m: f64, slack_m: f64) -> Vec<&Face> {
        match crate::sight::in_sight(&self.grid, &self.faces, p, radius_m, slack_m) {
            Some(seen) => seen
                .into_iter()
                .map(|i| &self.faces[i])
                .filter(|f| point_segment_distance(p, f.a, f.b) <= radius_m)
                .collect(),
            None => self.faces_within(p, radius_m),
        }
    }

    /// Builds the faces' grid (after the faces change).
    pub fn indexed(mut self) -> Self {
        self.grid = FaceGrid::new(&self.faces);
        self
    }

    /// The faces, edges and posts of `world`'s static obstacles.
    pub fn of(world: &World) -> Self {
        let mut s = Surfaces {
            materials: world.materials.clone(),
            ..Surfaces::default()
        };
        for o in &world.obstacles {
            match &o.shape {
                Shape::Wall {
                    points,
                    thickness_m,
                } => {
                    let closed = points.len() > 3 && points[0] == points[points.len() - 1];
                    let h = 0.5 * thickness_m;
                    for (k, w) in points.windows(2).enumerate() {
                        let t = (w[1] - w[0]).normalize();
                        let n = t.perp();
                        // Extend each face by half the thickness, as the colliders are.
                        let (a, b) = (w[0] - t * h, w[1] + t * h);
                        for side in [1.0, -1.0] {
                            s.faces.push(Face {
                                a: a + n * h * side,
                                b: b + n * h * side,
                                normal: n * side,
                                material: o.material,
                            });
                        }
                        let first = k == 0 && !closed;
                        let last = k == points.len() - 2 && !closed;
                        for (end, tip) in [(first, a), (last, b)] {
                            if end {
                                for side in [1.0, -1.0] {
                                    s.edges.push(Edge {
                                        point: tip + n * h * side,
                                        material: o.material,
                                    });
                                }
                            }
                        }
                    }
                }
                Shape::Box {
                    center,
                    size_m,
                    angle_rad,
                } => {
                    let corners = rectangle_corners(*center, *size_m, *angle_rad);
                    faces_of_ring(&corners, o.material, &mut s.faces);
                    convex_corners(&corners, o.material, &mut s.edges);
                }
                Shape::Polygon { points } => {
                    faces_of_ring(points, o.material, &mut s.faces);
                    convex_corners(points, o.material, &mut s.edges);
                }
                // One face per segment, on the open (right) side; its corners are a raster's
                // steps as often as a building's, so none diffracts.
                Shape::Outline { points } => {
                    for w in points.windows(2) {
                        let t = (w[1] - w[0]).normalize();
                        s.faces.push(Face {
                            a: w[0],
                            b: w[1],
                            normal: DVec2::new(t.y, -t.x),
                            material: o.material,
                        });
                    }
                }
                Shape::Circle { center, radius_m } => s.posts.push(Post {
                    center: *center,
                    radius_m: *radius_m,
                    material: o.material,
                }),
            }
        }
        s.indexed()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::MaterialTable;
    use crate::world::{Obstacle, RobotTask, Trajectory};

    fn world_with(shape: Shape) -> World {
        World {
            name: "t".into(),
            description: String::new(),
            materials: MaterialTable::builtin(),
            obstacles: vec![Obstacle {
                label: "x".into(),
                shape,
                material: MaterialId(0),
            }],
            actors: vec![],
            robot: RobotTask {
                start: crate::Pose2::IDENTITY,
                trajectory: Trajectory::Explore {
                    duration_s: 1.0,
                    speed_mps: 0.5,
                },
            },
        }
    }

    #[test]
    fn box_faces_point_outwards_and_corners_are_convex() {
        let s = Surfaces::of(&world_with(Shape::Box {
            center: DVec2::ZERO,
            size_m: DVec2::new(2.0, 1.0),
            angle_rad: 0.0,
        }));
        assert_eq!(s.faces.len(), 4);
        assert_eq!(s.edges.len(), 4);
        for f in &s.faces {
            let mid = (f.a + f.b) * 0.5;
            assert!(mid.dot(f.normal) > 0.0, "{f:?} points inwards");
        }
    }

    #[test]
    fn wall_has_two_faces_and_free_ends_diffract() {
        let s = Surfaces::of(&world_with(Shape::Wall {
            points: vec![DVec2::ZERO, DVec2::new(4.0, 0.0)],
            thickness_m: 0.2,
        }));
        assert_eq!(s.faces.len(), 2);
        assert_eq!(s.edges.len(), 4);
        let top = s
            .faces
            .iter()
            .find(|f| f.normal.y > 0.5)
            .expect("upper face");
        assert!((top.a.y - 0.1).abs() < 1e-12);
        // Mirror and crossing.
        let p = DVec2::new(1.0, 1.1);
        assert!((top.mirror(p) - DVec2::new(1.0, -0.9)).length() < 1e-12);
        let x = top
            .crossing(DVec2::new(0.0, 1.0), DVec2::new(2.0, -1.0))
            .expect("crosses");
        assert!((x - DVec2::new(0.9, 0.1)).length() < 1e-12);
    }
}
