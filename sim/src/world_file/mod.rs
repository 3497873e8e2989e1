//! The TOML world format: parsing, and errors that name file, line and field.
//!
//! ```toml
//! name = "corridor"
//! description = "A straight corridor"
//!
//! [materials.painted_steel]             # add a material or override a built-in one
//! lidar = { reflectivity = 0.6 }
//!
//! [[walls]]                             # a polyline (centre line) with a thickness
//! points = [[0, 0], [10, 0]]
//! material = "drywall"
//! thickness_m = 0.1                     # optional (default 0.1)
//!
//! [[boxes]]
//! center = [3, 0.5]
//! size_m = [1.2, 0.6]
//! angle_deg = 0                         # optional
//! material = "wood"
//!
//! [[circles]]
//! center = [5, 1.5]
//! radius_m = 0.15
//! material = "metal"
//!
//! [[polygons]]
//! points = [[7, 0.2], [8, 0.2], [7.5, 0.8]]
//! material = "plastic"
//!
//! [[outlines]]                          # one-sided: solid on the left of travel, open on
//! points = [[9, 0], [9, 2], [10, 2]]    # the right; no thickness (closed if it ends where
//! material = "concrete"                 # it starts)
//!
//! [[actors]]                            # a person walking a path
//! path = [[1, 1.5], [8, 1.5]]
//! speed_mps = 1.0
//! motion = "ping-pong"                  # or "loop"; optional
//!
//! [map]                                 # optional: walls from a ROS map_server map
//! yaml = "lab/map.yaml"                 # relative to this file
//! material = "drywall"                  # optional (default drywall)
//! tolerance_m = 0.05                    # optional simplification (default one cell)
//! material_image = "lab/materials.pgm"  # optional, the map image's size: grey value ...
//! material_values = { 0 = "concrete", 128 = "glass" }  # ... → material
//! unknown = "wall"                      # optional: unknown cells solid (default), or "open"
//!
//! [robot]                               # optional with a [map]: explore from its clearest cell
//! start = [1, 1]
//! heading_deg = 0
//!
//! [robot.trajectory]
//! kind = "waypoints"                    # or "explore" with duration_s
//! waypoints = [[9, 1]]
//! speed_mps = 0.5
//! laps = 1                              # optional
//! ```

use crate::material::{LidarProperties, RadarProperties, SonarProperties};
use crate::world::World;
use serde::Deserialize;
use serde_spanned::Spanned;
use std::collections::BTreeMap;
use std::ops::Range;
use std::path::Path;

/// Default wall thickness, metres.
pub const DEFAULT_WALL_THICKNESS_M: f64 = 0.1;
/// Default actor radius, metres (a pair of legs at LiDAR height).
pub const DEFAULT_ACTOR_RADIUS_M: f64 = 0.2;

/// A world file that cannot be used, with where and why.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{}", self.one_line())]
pub struct WorldFileError {
    /// The file as the user named it.
    pub file: String,
    /// 1-based line of the offending field.
    pub line: usize,
    /// The field path (`polygons[0].points`), or the key found on that line.
    pub field: String,
    /// What is wrong.
    pub message: String,
}

impl WorldFileError {
    fn one_line(&self) -> String {
        if self.line == 0 {
            format!("{}: {}: {}", self.file, self.field, self.message)
        } else {
            format!(
                "{}:{}: {}: {}",
                self.file, self.line, self.field, self.message
            )
        }
    }
}

/// Resolves a world named on a command line: a shipped name (`hallway`), a procedural name
/// (`procedural:office:7`), the path of a world file, or the path of a map_server map
/// (`.yaml`, see [`crate::occupancy_map`]).
pub fn load_world(spec: &str) -> Result<World, WorldFileError> {
    let fail = |field: &str, message: String| WorldFileError {
        file: spec.to_string(),
        line: 0,
        field: field.to_string(),
        message,
    };
    if let Some(result) = crate::shipped::load(spec) {
        return result;
    }
    if let Some(parsed) = crate::procedural::parse_name(spec) {
        let (kind, seed) = parsed.map_err(|e| fail("(name)", e.to_string()))?;
        return crate::procedural::generate(kind, seed).map_err(|e| fail("(name)", e.to_string()));
    }
    let path = Path::new(spec);
    let map_server = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("yaml") || e.eq_ignore_ascii_case("yml"));
    if map_server && path.exists() {
        return crate::occupancy_map::read_map_world(path);
    }
    if !path.exists() {
        return Err(fail(
            "(file)",
            format!(
                "no such file, and not a shipped world ({}) or procedural:KIND:SEED",
                crate::shipped::names().join(", ")
            ),
        ));
    }
    read_world_file(path)
}

/// Reads and validates a world file.
pub fn read_world_file(path: &Path) -> Result<World, WorldFileError> {
    let file = path.display().to_string();
    let text = crate::files::read_text(path).map_err(|e| WorldFileError {
        file: file.clone(),
        line: 0,
        field: "(file)".into(),
        message: format!("cannot read: {e}"),
    })?;
    parse_world(&text, &file)
}

/// Parses and validates world TOML; `file` names the source in errors.
pub fn parse_world(text: &str, file: &str) -> Result<World, WorldFileError> {
    let spec: WorldSpec = toml::from_str(text).map_err(|e| {
        let message = e.message().trim().replace('\n', " ");
        let (line, field) =
            locate_toml_error(text, e.span().map(|s| s.start).unwrap_or(0), &message);
        WorldFileError {
            file: file.to_string(),
            line,
            field,
            message,
        }
    })?;
    let mut spans = Spans::default();
    let folder = Path::new(file).parent().unwrap_or(Path::new(""));
    let world = spec
        .into_world(&mut spans, folder)
        .map_err(|(field, message)| {
            let span = spans.find(&field);
            WorldFileError {
                file: file.to_string(),
                line: line_of(text, span.start),
                field,
                message,
            }
        })?;
    if let Some(issue) = world.validate().into_iter().next() {
        let span = spans.find(&issue.field);
        return Err(WorldFileError {
            file: file.to_string(),
            line: line_of(text, span.start),
            field: issue.field,
            message: issue.message,
        });
    }
    Ok(world)
}

fn line_of(text: &str, byte: usize) -> usize {
    let byte = byte.min(text.len());
    text.as_bytes()[..byte]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

/// The line and field of a TOML/serde error at byte `at`.
///
/// The field is a backticked name in the message (unknown or missing fields, qualified by the
/// enclosing table for a missing one), else the key of the statement being parsed. A syntax
/// error noticed at the start of a line (an unclosed array) belongs to the statement before.
fn locate_toml_error(text: &str, at: usize, message: &str) -> (usize, String) {
    let mut at = at.min(text.len());
    let line_start = |b: usize| text[..b].rfind('\n').map(|i| i + 1).unwrap_or(0);
    let about_a_field = message.contains("field `") || message.contains("key");
    if !about_a_field && text[line_start(at)..at].trim().is_empty() {
        // Step back over blank lines to the end of the previous statement.
        let before = text[..line_start(at)].trim_end();
        if !before.is_empty() {
            at = before.len();
        }
    }
    let start = line_start(at);
    let line_text = text[start..].lines().next().unwrap_or("").trim();
    let table = line_text
        .strip_prefix('[')
        .map(|l| l.trim_matches(|c| c == '[' || c == ']').trim().to_string());
    let field = if let Some(rest) = message.split_once("field `").map(|(_, r)| r)
        && let Some((name, _)) = rest.split_once('`')
    {
        match (&table, message.starts_with("missing field")) {
            (Some(t), true) => format!("{t}.{name}"),
            _ => name.to_string(),
        }
    } else if let Some((key, _)) = line_text.split_once('=') {
        key.trim().to_string()
    } else {
        table.unwrap_or_else(|| "(document)".into())
    };
    (line_of(text, at), field)
}

#[derive(Default)]
struct Spans(BTreeMap<String, Range<usize>>);

impl Spans {
    fn put<T>(&mut self, field: &str, spanned: &Spanned<T>) {
        self.0.insert(field.to_string(), spanned.span());
    }

    /// The span of `field`, or of the nearest enclosing field that has one.
    fn find(&self, field: &str) -> Range<usize> {
        let mut f = field;
        loop {
            if let Some(s) = self.0.get(f) {
                return s.clone();
            }
            match f.rfind(['.', '[']) {
                Some(i) => f = &f[..i],
                None => return 0..0,
            }
        }
    }
}

type Point = [f64; 2];

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct WorldSpec {
    name: Spanned<String>,
    #[serde(default)]
    description: String,
    #[serde(default)]
    materials: BTreeMap<String, Spanned<MaterialSpec>>,
    #[serde(default)]
    walls: Vec<Spanned<WallSpec>>,
    #[serde(default)]
    boxes: Vec<Spanned<BoxSpec>>,
    #[serde(default)]
    circles: Vec<Spanned<CircleSpec>>,
    #[serde(default)]
    polygons: Vec<Spanned<PolygonSpec>>,
    #[serde(default)]
    outlines: Vec<Spanned<PolygonSpec>>,
    #[serde(default)]
    actors: Vec<Spanned<ActorSpec>>,
    map: Option<Spanned<MapSpec>>,
    robot: Option<Spanned<RobotSpec>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MapSpec {
    yaml: Spanned<String>,
    material: Option<Spanned<String>>,
    tolerance_m: Option<Spanned<f64>>,
    material_image: Option<Spanned<String>>,
    #[serde(default)]
    material_values: BTreeMap<String, Spanned<String>>,
    unknown: Option<Spanned<String>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MaterialSpec {
    lidar: Option<LidarProperties>,
    radar: Option<RadarProperties>,
    sonar: Option<SonarProperties>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct WallSpec {
    points: Spanned<Vec<Point>>,
    material: Spanned<String>,
    thickness_m: Option<Spanned<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct BoxSpec {
    center: Spanned<Point>,
    size_m: Spanned<Point>,
    angle_deg: Option<Spanned<f64>>,
    material: Spanned<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CircleSpec {
    center: Spanned<Point>,
    radius_m: Spanned<f64>,
    material: Spanned<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PolygonSpec {
    points: Spanned<Vec<Point>>,
    material: Spanned<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ActorSpec {
    path: Spanned<Vec<Point>>,
    speed_mps: Spanned<f64>,
    radius_m: Option<Spanned<f64>>,
    material: Option<Spanned<String>>,
    motion: Option<Spanned<String>>,
    start_offset_m: Option<Spanned<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RobotSpec {
    start: Spanned<Point>,
    #[serde(default)]
    heading_deg: Option<Spanned<f64>>,
    trajectory: Spanned<TrajectorySpec>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TrajectorySpec {
    kind: Spanned<String>,
    waypoints: Option<Spanned<Vec<Point>>>,
    speed_mps: Spanned<f64>,
    laps: Option<Spanned<u32>>,
    duration_s: Option<Spanned<f64>>,
}

mod convert;

#[cfg(test)]
mod tests;
