//! Conversions between bindsim's types and the Foxglove protobuf messages.

use crate::grid::{Grid, Heatmap};
use crate::lidar::LaserScan;
use foxglove::bytes::{BufMut, Bytes};
use foxglove::messages::{
    FrameTransform, LaserScan as FgLaserScan, Pose, PoseInFrame, Quaternion, RawImage, Timestamp,
    Vector3,
};
use sim::Pose2;

/// One paired sample: when each member frame was captured and how far from the anchor.
///
/// Recorded on `/pairing` as JSON (schema `bindsim.Pairing`, JSON Schema) at the anchor's log
/// time; every member frame sits on its own topic at its own capture time.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Pairing {
    /// The anchor modality (`sonar`, `radar` or `lidar`).
    pub anchor: String,
    /// Index of the sample within its sequence.
    pub sample: u64,
    /// Capture log time of each member frame, ns since the Unix epoch.
    pub frames_ns: std::collections::BTreeMap<String, u64>,
    /// Capture time minus anchor time per member, ns.
    pub skew_ns: std::collections::BTreeMap<String, i64>,
}

const PAIRING_SCHEMA: &str = r#"{"title":"bindsim.Pairing","type":"object","properties":{"anchor":{"type":"string"},"sample":{"type":"integer"},"frames_ns":{"type":"object","additionalProperties":{"type":"integer"}},"skew_ns":{"type":"object","additionalProperties":{"type":"integer"}}},"required":["anchor","sample","frames_ns","skew_ns"]}"#;

/// A bindsim message recorded as JSON with a JSON Schema: `json_message!(Type, "bindsim.Name",
/// SCHEMA)`.
macro_rules! json_message {
    ($t:ty, $name:literal, $schema:expr) => {
        impl foxglove::Encode for $t {
            type Error = serde_json::Error;

            fn get_schema() -> Option<foxglove::Schema> {
                Some(foxglove::Schema::new(
                    $name,
                    "jsonschema",
                    $schema.as_bytes(),
                ))
            }

            fn get_message_encoding() -> String {
                "json".to_string()
            }

            fn encode(&self, buf: &mut impl BufMut) -> Result<(), Self::Error> {
                buf.put_slice(&serde_json::to_vec(self)?);
                Ok(())
            }
        }
    };
}

json_message!(Pairing, "bindsim.Pairing", PAIRING_SCHEMA);

/// What the injected faults touched in one frame (`/faults/radar`, `/faults/sonar`): schema
/// `bindsim.FaultMask`, JSON, at the frame's log time. An empty `touched` is a clean frame.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FaultMask {
    /// The frame's index among its sensor's frames in the sequence.
    pub frame: u64,
    /// One entry per fault that acted on the frame.
    pub touched: Vec<FaultTouch>,
}

/// One fault's touch of a frame.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FaultTouch {
    /// The fault's name (`radar.interference`).
    pub fault: String,
    /// What it touched, tagged by `what` (`sensors::faults::Touched`).
    #[serde(flatten)]
    pub what: crate::faults::Touched,
}

impl FaultMask {
    /// The mask of frame `frame` from its touches.
    pub fn of(frame: u64, touches: &[crate::faults::Touch]) -> Self {
        FaultMask {
            frame,
            touched: touches
                .iter()
                .map(|t| FaultTouch {
                    fault: crate::faults::catalogue::fault(t.fault).name.to_string(),
                    what: t.what.clone(),
                })
                .collect(),
        }
    }
}

const FAULT_MASK_SCHEMA: &str = r#"{"title":"bindsim.FaultMask","type":"object","properties":{"frame":{"type":"integer"},"touched":{"type":"array","items":{"type":"object","properties":{"fault":{"type":"string"},"what":{"type":"string","enum":["returns","scan","odometry","stamp","dropped","reordered","elements","region","level","clipped","paths"]}},"required":["fault","what"]}}},"required":["frame","touched"]}"#;

json_message!(FaultMask, "bindsim.FaultMask", FAULT_MASK_SCHEMA);

/// A Foxglove timestamp from nanoseconds since the Unix epoch.
pub fn timestamp(log_time_ns: u64) -> Timestamp {
    Timestamp::new(
        (log_time_ns / 1_000_000_000) as u32,
        (log_time_ns % 1_000_000_000) as u32,
    )
}

/// A planar pose as a Foxglove pose (z = 0, rotation about z).
pub fn pose(p: Pose2) -> Pose {
    let half = 0.5 * p.theta_rad;
    Pose {
        position: Some(Vector3 {
            x: p.x_m,
            y: p.y_m,
            z: 0.0,
        }),
        orientation: Some(Quaternion {
            x: 0.0,
            y: 0.0,
            z: half.sin(),
            w: half.cos(),
        }),
    }
}

/// The planar part of a Foxglove pose (yaw of its rotation).
pub fn pose2(p: &Pose) -> Pose2 {
    let t = p.position.unwrap_or_default();
    let q = p.orientation.unwrap_or(Quaternion {
        x: 0.0,
        y: 0.0,
        z: 0.0,
        w: 1.0,
    });
    let yaw = (2.0 * (q.w * q.z + q.x * q.y)).atan2(1.0 - 2.0 * (q.y * q.y + q.z * q.z));
    Pose2::new(t.x, t.y, yaw)
}

/// A `foxglove.PoseInFrame`.
pub fn pose_in_frame(frame_id: &str, p: Pose2, log_time_ns: u64) -> PoseInFrame {
    PoseInFrame {
        timestamp: Some(timestamp(log_time_ns)),
        frame_id: frame_id.to_string(),
        pose: Some(pose(p)),
    }
}

/// A `foxglove.FrameTransform` placing `child` in `parent` by `parent_from_child`.
pub fn frame_transform(
    parent: &str,
    child: &str,
    parent_from_child: Pose2,
    log_time_ns: u64,
) -> FrameTransform {
    let p = pose(parent_from_child);
    FrameTransform {
        timestamp: Some(timestamp(log_time_ns)),
        parent_frame_id: parent.to_string(),
        child_frame_id: child.to_string(),
        translation: p.position,
        rotation: p.orientation,
    }
}

/// A `foxglove.LaserScan` in `frame_id`, origin at the frame's origin.
pub fn laser_scan(frame_id: &str, scan: &LaserScan, log_time_ns: u64) -> FgLaserScan {
    let n = scan.ranges_m.len().max(1) - 1;
    FgLaserScan {
        timestamp: Some(timestamp(log_time_ns)),
        frame_id: frame_id.to_string(),
        pose: Some(pose(Pose2::IDENTITY)),
        start_angle: scan.angle_min_rad,
        end_angle: scan.angle_min_rad + n as f64 * scan.angle_step_rad,
        ranges: scan.ranges_m.clone(),
        intensities: scan.intensities.clone(),
    }
}

/// The scan carried by a `foxglove.LaserScan`.
pub fn scan_from(msg: &FgLaserScan) -> LaserScan {
    let n = msg.ranges.len();
    let step = if n > 1 {
        (msg.end_angle - msg.start_angle) / (n - 1) as f64
    } else {
        0.0
    };
    LaserScan {
        angle_min_rad: msg.start_angle,
        angle_step_rad: step,
        ranges_m: msg.ranges.clone(),
        intensities: msg.intensities.clone(),
        rays_cast: 0,
    }
}

/// A heatmap as a mono8 `foxglove.RawImage`: width = azimuth bins, height = range bins.
pub fn heatmap_image(frame_id: &str, heatmap: &Heatmap, log_time_ns: u64) -> RawImage {
    RawImage {
        timestamp: Some(timestamp(log_time_ns)),
        frame_id: frame_id.to_string(),
        width: heatmap.grid.azimuth_bins,
        height: heatmap.grid.range_bins,
        encoding: "mono8".to_string(),
        step: heatmap.grid.azimuth_bins,
        data: Bytes::from(heatmap.to_u8()),
    }
}

/// A heatmap image that does not fit the corpus grid.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum HeatmapMismatch {
    /// Not one byte per cell.
    #[error("heatmap encoding is \"{0}\", expected mono8")]
    Encoding(String),
    /// Another shape.
    #[error("heatmap is {width}x{height} (step {step}), the grid is {grid_width}x{grid_height}")]
    Shape {
        /// Image width, pixels.
        width: u32,
        /// Image height, pixels.
        height: u32,
        /// Bytes per row.
        step: u32,
        /// Grid azimuth bins.
        grid_width: u32,
        /// Grid range bins.
        grid_height: u32,
    },
    /// Too few or too many bytes.
    #[error("heatmap holds {bytes} bytes, the grid has {cells} cells")]
    Bytes {
        /// Bytes held.
        bytes: usize,
        /// Cells of the grid.
        cells: usize,
    },
}

/// The heatmap in a mono8 image, checked against `grid`.
pub fn heatmap_from(image: &RawImage, grid: &Grid) -> Result<Heatmap, HeatmapMismatch> {
    if image.encoding != "mono8" {
        return Err(HeatmapMismatch::Encoding(image.encoding.clone()));
    }
    if image.width != grid.azimuth_bins
        || image.height != grid.range_bins
        || image.step != image.width
    {
        return Err(HeatmapMismatch::Shape {
            width: image.width,
            height: image.height,
            step: image.step,
            grid_width: grid.azimuth_bins,
            grid_height: grid.range_bins,
        });
    }
    Heatmap::from_u8(*grid, &image.data).ok_or(HeatmapMismatch::Bytes {
        bytes: image.data.len(),
        cells: grid.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn poses_round_trip_through_quaternions() {
        for theta in [-3.0, -1.0, 0.0, 0.5, 3.1] {
            let p = Pose2::new(1.5, -2.0, theta);
            let back = pose2(&pose(p));
            assert!((back.theta_rad - p.theta_rad).abs() < 1e-12);
            assert_eq!((back.x_m, back.y_m), (p.x_m, p.y_m));
        }
    }

    #[test]
    fn heatmap_image_round_trips_and_rejects_other_grids() {
        let grid = Grid::quick();
        let mut h = Heatmap::zeros(grid);
        h.values[5] = 1.0;
        let img = heatmap_image("lidar", &h, 7);
        assert_eq!(heatmap_from(&img, &grid).expect("same grid"), h);
        assert!(heatmap_from(&img, &Grid::default()).is_err());
    }
}
