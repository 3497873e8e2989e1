//! From the parsed file to a [`World`]: every number checked finite, every material known,
//! each field's span recorded for the error that names it.

use super::{
    DEFAULT_ACTOR_RADIUS_M, DEFAULT_WALL_THICKNESS_M, MapSpec, Point, Spans, TrajectorySpec,
    WorldSpec,
};
use crate::material::{LidarProperties, Material, MaterialTable, RadarProperties, SonarProperties};
use crate::occupancy_map::{self, OccupancyMap, WallSpec, map_server};
use crate::pose::Pose2;
use crate::world::{Actor, ActorMotion, Obstacle, RobotTask, Shape, Trajectory, World};
use glam::DVec2;
use serde_spanned::Spanned;
use std::collections::BTreeMap;
use std::path::Path;

/// A field path and what is wrong with it.
pub(super) type FieldError = (String, String);

fn finite_f(spans: &mut Spans, field: &str, v: &Spanned<f64>) -> Result<f64, FieldError> {
    spans.put(field, v);
    let x = *v.get_ref();
    if x.is_finite() {
        Ok(x)
    } else {
        Err((
            field.to_string(),
            format!("must be a finite number, got {x}"),
        ))
    }
}

fn finite_point(spans: &mut Spans, field: &str, v: &Spanned<Point>) -> Result<DVec2, FieldError> {
    spans.put(field, v);
    let [x, y] = *v.get_ref();
    if x.is_finite() && y.is_finite() {
        Ok(DVec2::new(x, y))
    } else {
        Err((field.to_string(), format!("must be finite, got [{x}, {y}]")))
    }
}

fn finite_points(
    spans: &mut Spans,
    field: &str,
    v: &Spanned<Vec<Point>>,
) -> Result<Vec<DVec2>, FieldError> {
    spans.put(field, v);
    v.get_ref()
        .iter()
        .enumerate()
        .map(|(i, &[x, y])| {
            if x.is_finite() && y.is_finite() {
                Ok(DVec2::new(x, y))
            } else {
                Err((
                    field.to_string(),
                    format!("point {i} must be finite, got [{x}, {y}]"),
                ))
            }
        })
        .collect()
}

fn material_id(
    spans: &mut Spans,
    table: &MaterialTable,
    field: &str,
    name: &Spanned<String>,
) -> Result<crate::material::MaterialId, FieldError> {
    spans.put(field, name);
    table.id(name.get_ref()).ok_or_else(|| {
        (
            field.to_string(),
            format!(
                "unknown material \"{}\" (known: {}; add it under [materials.{}])",
                name.get_ref(),
                table.names().join(", "),
                name.get_ref()
            ),
        )
    })
}

impl WorldSpec {
    /// The world; `folder` anchors the relative paths of a `[map]`.
    pub(super) fn into_world(self, spans: &mut Spans, folder: &Path) -> Result<World, FieldError> {
        spans.put("name", &self.name);
        let materials = self.materials(spans);
        let mut obstacles = self.obstacles(spans, &materials)?;
        let mut map = None;
        if let Some(spec) = &self.map {
            spans.put("map", spec);
            let (m, walls) = map_walls(spec.get_ref(), spans, &materials, folder)?;
            obstacles.extend(walls);
            map = Some(m);
        }
        let actors = self.actors(spans, &materials)?;
        let robot = match (&self.robot, &map) {
            (Some(_), _) => self.robot(spans)?,
            (None, Some(m)) => {
                let (start, _) = m.clearest_free_point().ok_or_else(|| {
                    (
                        "map".to_string(),
                        "no free cell to start the robot on".to_string(),
                    )
                })?;
                RobotTask {
                    start: Pose2::new(start.x, start.y, 0.0),
                    trajectory: Trajectory::Explore {
                        duration_s: occupancy_map::DEFAULT_EXPLORE_S,
                        speed_mps: occupancy_map::DEFAULT_EXPLORE_MPS,
                    },
                }
            }
            (None, None) => {
                return Err((
                    "robot".into(),
                    "missing: a world needs a [robot] table (optional only with a [map])".into(),
                ));
            }
        };
        Ok(World {
            name: self.name.into_inner(),
            description: self.description,
            materials,
            obstacles,
            actors,
            robot,
        })
    }

    /// The built-in materials with this file's additions and overrides.
    fn materials(&self, spans: &mut Spans) -> MaterialTable {
        let mut materials = MaterialTable::builtin();
        for (name, spec) in &self.materials {
            let field = format!("materials.{name}");
            spans.put(&field, spec);
            let base = materials
                .id(name)
                .map(|id| materials.get(id).clone())
                .unwrap_or(Material {
                    name: name.clone(),
                    lidar: LidarProperties::default(),
                    radar: RadarProperties::default(),
                    sonar: SonarProperties::default(),
                });
            let spec = spec.get_ref();
            materials.insert(Material {
                name: name.clone(),
                lidar: spec.lidar.unwrap_or(base.lidar),
                radar: spec.radar.unwrap_or(base.radar),
                sonar: spec.sonar.unwrap_or(base.sonar),
            });
        }
        materials
    }

    /// Walls, boxes, circles and polygons, labelled by their place in the file.
    fn obstacles(
        &self,
        spans: &mut Spans,
        materials: &MaterialTable,
    ) -> Result<Vec<Obstacle>, FieldError> {
        let mut obstacles = Vec::new();
        for (i, w) in self.walls.iter().enumerate() {
            let label = format!("walls[{i}]");
            spans.put(&label, w);
            let w = w.get_ref();
            let thickness_m = match &w.thickness_m {
                Some(t) => finite_f(spans, &format!("{label}.thickness_m"), t)?,
                None => DEFAULT_WALL_THICKNESS_M,
            };
            obstacles.push(Obstacle {
                shape: Shape::Wall {
                    points: finite_points(spans, &format!("{label}.points"), &w.points)?,
                    thickness_m,
                },
                material: material_id(spans, materials, &format!("{label}.material"), &w.material)?,
                label,
            });
        }
        for (i, b) in self.boxes.iter().enumerate() {
            let label = format!("boxes[{i}]");
            spans.put(&label, b);
            let b = b.get_ref();
            let angle_deg = match &b.angle_deg {
                Some(a) => finite_f(spans, &format!("{label}.angle_deg"), a)?,
                None => 0.0,
            };
            obstacles.push(Obstacle {
                shape: Shape::Box {
                    center: finite_point(spans, &format!("{label}.center"), &b.center)?,
                    size_m: finite_point(spans, &format!("{label}.size_m"), &b.size_m)?,
                    angle_rad: angle_deg.to_radians(),
                },
                material: material_id(spans, materials, &format!("{label}.material"), &b.material)?,
                label,
            });
        }
        for (i, c) in self.circles.iter().enumerate() {
            let label = format!("circles[{i}]");
            spans.put(&label, c);
            let c = c.get_ref();
            obstacles.push(Obstacle {
                shape: Shape::Circle {
                    center: finite_point(spans, &format!("{label}.center"), &c.center)?,
                    radius_m: finite_f(spans, &format!("{label}.radius_m"), &c.radius_m)?,
                },
                material: material_id(spans, materials, &format!("{label}.material"), &c.material)?,
                label,
            });
        }
        for (i, p) in self.polygons.iter().enumerate() {
            let label = format!("polygons[{i}]");
            spans.put(&label, p);
            let p = p.get_ref();
            obstacles.push(Obstacle {
                shape: Shape::Polygon {
                    points: finite_points(spans, &format!("{label}.points"), &p.points)?,
                },
                material: material_id(spans, materials, &format!("{label}.material"), &p.material)?,
                label,
            });
        }
        for (i, p) in self.outlines.iter().enumerate() {
            let label = format!("outlines[{i}]");
            spans.put(&label, p);
            let p = p.get_ref();
            obstacles.push(Obstacle {
                shape: Shape::Outline {
                    points: finite_points(spans, &format!("{label}.points"), &p.points)?,
                },
                material: material_id(spans, materials, &format!("{label}.material"), &p.material)?,
                label,
            });
        }
        Ok(obstacles)
    }

    /// The moving people and objects (material `person` unless named).
    fn actors(
        &self,
        spans: &mut Spans,
        materials: &MaterialTable,
    ) -> Result<Vec<Actor>, FieldError> {
        let person = materials.id("person").ok_or_else(|| {
            (
                "materials".to_string(),
                "built-in \"person\" missing".to_string(),
            )
        })?;
        let mut actors = Vec::new();
        for (i, a) in self.actors.iter().enumerate() {
            let label = format!("actors[{i}]");
            spans.put(&label, a);
            let a = a.get_ref();
            let motion = match &a.motion {
                None => ActorMotion::PingPong,
                Some(m) => {
                    spans.put(&format!("{label}.motion"), m);
                    match m.get_ref().as_str() {
                        "ping-pong" => ActorMotion::PingPong,
                        "loop" => ActorMotion::Loop,
                        other => {
                            return Err((
                                format!("{label}.motion"),
                                format!("must be \"ping-pong\" or \"loop\", got \"{other}\""),
                            ));
                        }
                    }
                }
            };
            actors.push(Actor {
                path: finite_points(spans, &format!("{label}.path"), &a.path)?,
                speed_mps: finite_f(spans, &format!("{label}.speed_mps"), &a.speed_mps)?,
                radius_m: match &a.radius_m {
                    Some(r) => finite_f(spans, &format!("{label}.radius_m"), r)?,
                    None => DEFAULT_ACTOR_RADIUS_M,
                },
                material: match &a.material {
                    Some(m) => material_id(spans, materials, &format!("{label}.material"), m)?,
                    None => person,
                },
                motion,
                start_offset_m: match &a.start_offset_m {
                    Some(s) => finite_f(spans, &format!("{label}.start_offset_m"), s)?,
                    None => 0.0,
                },
                label,
            });
        }
        Ok(actors)
    }

    /// The robot's start and what it drives.
    fn robot(&self, spans: &mut Spans) -> Result<RobotTask, FieldError> {
        let Some(robot) = &self.robot else {
            return Err(("robot".into(), "missing".into()));
        };
        spans.put("robot", robot);
        let robot = robot.get_ref();
        let start = finite_point(spans, "robot.start", &robot.start)?;
        let heading_deg = match &robot.heading_deg {
            Some(h) => finite_f(spans, "robot.heading_deg", h)?,
            None => 0.0,
        };
        spans.put("robot.trajectory", &robot.trajectory);
        let t = robot.trajectory.get_ref();
        spans.put("robot.trajectory.kind", &t.kind);
        let speed_mps = finite_f(spans, "robot.trajectory.speed_mps", &t.speed_mps)?;
        Ok(RobotTask {
            start: Pose2::new(start.x, start.y, heading_deg.to_radians()),
            trajectory: trajectory_of(t, speed_mps, spans)?,
        })
    }
}

/// The `[map]` table's occupancy map and its outlines (labelled `map.outlines[k]`).
fn map_walls(
    spec: &MapSpec,
    spans: &mut Spans,
    materials: &MaterialTable,
    folder: &Path,
) -> Result<(OccupancyMap, Vec<Obstacle>), FieldError> {
    let file_error =
        |field: &str, e: crate::world_file::WorldFileError| (field.to_string(), e.to_string());
    spans.put("map.yaml", &spec.yaml);
    let map = map_server::read_map(&folder.join(spec.yaml.get_ref()))
        .map_err(|e| file_error("map.yaml", e))?;
    let material = match &spec.material {
        Some(m) => material_id(spans, materials, "map.material", m)?,
        None => materials
            .id(occupancy_map::DEFAULT_MAP_MATERIAL)
            .ok_or_else(|| {
                (
                    "map.material".to_string(),
                    "no built-in drywall".to_string(),
                )
            })?,
    };
    let tolerance_m = match &spec.tolerance_m {
        Some(t) => {
            let t = finite_f(spans, "map.tolerance_m", t)?;
            if !(0.0..=1.0).contains(&t) {
                return Err((
                    "map.tolerance_m".into(),
                    format!("must be in [0, 1] m, got {t}"),
                ));
            }
            Some(t)
        }
        None => None,
    };
    let material_image = match &spec.material_image {
        None if !spec.material_values.is_empty() => {
            return Err((
                "map.material_values".into(),
                "needs a material_image to look the values up in".into(),
            ));
        }
        None => None,
        Some(path) => {
            spans.put("map.material_image", path);
            let image = map_server::read_grey_image(&folder.join(path.get_ref()))
                .map_err(|e| file_error("map.material_image", e))?;
            if (image.width, image.height) != (map.width, map.height) {
                return Err((
                    "map.material_image".into(),
                    format!(
                        "is {} × {} pixels, the map {} × {}",
                        image.width, image.height, map.width, map.height
                    ),
                ));
            }
            let mut values = BTreeMap::new();
            for (grey, name) in &spec.material_values {
                let field = format!("map.material_values.{grey}");
                spans.put(&field, name);
                let grey: u8 = grey.parse().map_err(|_| {
                    (
                        field.clone(),
                        format!("\"{grey}\" is not a grey value 0-255"),
                    )
                })?;
                values.insert(grey, material_id(spans, materials, &field, name)?);
            }
            Some((image, values))
        }
    };
    if let Some(u) = &spec.unknown {
        spans.put("map.unknown", u);
    }
    let unknown = match spec.unknown.as_ref().map(|u| u.get_ref().as_str()) {
        None | Some("wall") => occupancy_map::Unknown::Wall,
        Some("open") => occupancy_map::Unknown::Open,
        Some(other) => {
            return Err((
                "map.unknown".into(),
                format!("\"{other}\": expected \"wall\" or \"open\""),
            ));
        }
    };
    let walls = map.walls(
        &WallSpec {
            material,
            tolerance_m,
            material_image,
            unknown,
        },
        "map.outlines",
    );
    Ok((map, walls))
}

/// A `[robot.trajectory]` table of kind `waypoints` or `explore`.
fn trajectory_of(
    t: &TrajectorySpec,
    speed_mps: f64,
    spans: &mut Spans,
) -> Result<Trajectory, FieldError> {
    Ok(match t.kind.get_ref().as_str() {
        "waypoints" => {
            let points = t.waypoints.as_ref().ok_or_else(|| {
                (
                    "robot.trajectory.waypoints".to_string(),
                    "kind = \"waypoints\" needs a waypoints list".to_string(),
                )
            })?;
            if let Some(d) = &t.duration_s {
                spans.put("robot.trajectory.duration_s", d);
                return Err((
                    "robot.trajectory.duration_s".into(),
                    "only kind = \"explore\" takes a duration".into(),
                ));
            }
            Trajectory::Waypoints {
                points: finite_points(spans, "robot.trajectory.waypoints", points)?,
                speed_mps,
                laps: match &t.laps {
                    Some(l) => {
                        spans.put("robot.trajectory.laps", l);
                        *l.get_ref()
                    }
                    None => 1,
                },
            }
        }
        "explore" => {
            let d = t.duration_s.as_ref().ok_or_else(|| {
                (
                    "robot.trajectory.duration_s".to_string(),
                    "kind = \"explore\" needs duration_s".to_string(),
                )
            })?;
            if let Some(w) = &t.waypoints {
                spans.put("robot.trajectory.waypoints", w);
                return Err((
                    "robot.trajectory.waypoints".into(),
                    "kind = \"explore\" takes no waypoints".into(),
                ));
            }
            Trajectory::Explore {
                duration_s: finite_f(spans, "robot.trajectory.duration_s", d)?,
                speed_mps,
            }
        }
        other => {
            return Err((
                "robot.trajectory.kind".into(),
                format!("must be \"waypoints\" or \"explore\", got \"{other}\""),
            ));
        }
    })
}
