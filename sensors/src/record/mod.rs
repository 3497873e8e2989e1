//! The corpus format: MCAP shards of Foxglove well-known schemas, and the manifest.
//!
//! A corpus is a folder:
//!
//! ```text
//! manifest.json          effective config, grid, seed, tool version, every shard's record
//! shard-00000.mcap       MCAP, zstd chunks, protobuf messages (topics below)
//! shard-00000.json       the shard's record (samples, bytes, sha256, sequences): written
//!                        only after the shard is complete, so its presence marks completion
//! ```
//!
//! Topics (each frame at its capture time, with the ground-truth and odometry poses then):
//!
//! | topic | schema | frame |
//! |---|---|---|
//! | `/lidar/scan` | `foxglove.LaserScan` | `lidar` |
//! | `/lidar/heatmap` | `foxglove.RawImage` (mono8) | `lidar` |
//! | `/radar/heatmap` | `foxglove.RawImage` (mono8) | `radar` |
//! | `/sonar/heatmap` | `foxglove.RawImage` (mono8) | `sonar` |
//! | `/pairing` | `bindsim.Pairing` (JSON) | — |
//! | `/ground_truth/pose` | `foxglove.PoseInFrame` (base_link in world) | `world` |
//! | `/odometry/pose` | `foxglove.PoseInFrame` (base_link in odom) | `odom` |
//! | `/tf` | `foxglove.FrameTransform` (world→base_link at every capture; base_link→sensor once per sequence) | — |
//!
//! Time: sequence `s` of a corpus starts at [`SEQUENCE_EPOCH_S`] + `s` × [`SEQUENCE_STRIDE_S`]
//! seconds (Unix time), so sequences never overlap in time and a reader ordering by log time
//! sees them one after another.

use crate::Modality;

pub mod manifest;

pub mod messages;
pub mod reader;
pub mod seal;
pub mod writer;

/// Unix time of sequence 0's start: 2025-01-01T00:00:00Z.
pub const SEQUENCE_EPOCH_S: u64 = 1_735_689_600;
/// Time between sequence starts, seconds (one hour; sequences are capped far below it).
pub const SEQUENCE_STRIDE_S: u64 = 3_600;

/// Topic of raw LiDAR scans.
pub const TOPIC_LIDAR_SCAN: &str = "/lidar/scan";
/// Topic of LiDAR heatmaps on the shared grid.
pub const TOPIC_LIDAR_HEATMAP: &str = "/lidar/heatmap";
/// Topic of radar heatmaps on the shared grid.
pub const TOPIC_RADAR_HEATMAP: &str = "/radar/heatmap";
/// Topic of sonar heatmaps on the shared grid.
pub const TOPIC_SONAR_HEATMAP: &str = "/sonar/heatmap";
/// LiDAR heatmaps predicted from other modalities (`bindsim predict`).
pub const TOPIC_PREDICTED_HEATMAP: &str = "/predicted/heatmap";
/// Topic of pairing records.
pub const TOPIC_PAIRING: &str = "/pairing";
/// Topic of ground-truth base poses.
pub const TOPIC_GROUND_TRUTH: &str = "/ground_truth/pose";
/// Topic of wheel-odometry base poses.
pub const TOPIC_ODOMETRY: &str = "/odometry/pose";
/// Topic of frame transforms.
pub const TOPIC_TF: &str = "/tf";
/// What the injected faults touched in each LiDAR scan (`messages::FaultMask`).
pub const TOPIC_FAULTS_LIDAR: &str = "/faults/lidar";
/// What the injected faults touched in each radar frame.
pub const TOPIC_FAULTS_RADAR: &str = "/faults/radar";
/// What the injected faults touched in each sonar frame.
pub const TOPIC_FAULTS_SONAR: &str = "/faults/sonar";

/// When a corpus holds a topic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Recorded {
    /// Every generated corpus.
    Always,
    /// Corpora that record this modality.
    With(Modality),
    /// Paired corpora of more than one modality.
    Paired,
    /// Only corpora written by `bindsim predict`.
    Predicted,
    /// Corpora with faults injected into this modality's measurements.
    Faulted(Modality),
}

/// A topic: its schema, its manifest description, when a corpus holds it, and for a frame
/// topic the manifest's frame-count key its message count must equal (also the column name of
/// a heatmap in `inspect --png`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TopicInfo {
    /// The topic name.
    pub topic: &'static str,
    /// Its message schema.
    pub schema: &'static str,
    /// What the manifest says it holds.
    pub description: &'static str,
    /// When a corpus holds it.
    pub recorded: Recorded,
    /// Its frame-count key in the manifest, for frame topics.
    pub frames: Option<&'static str>,
}

/// The heatmap topics of [`TOPICS`], each with its modality (its frame-count key), in
/// manifest order.
pub fn heatmap_topics() -> impl Iterator<Item = (&'static str, &'static str)> {
    TOPICS
        .iter()
        .filter(|t| t.schema == "foxglove.RawImage")
        .filter_map(|t| Some((t.topic, t.frames?)))
}

/// Every topic a corpus can hold, in manifest order.
pub const TOPICS: &[TopicInfo] = &[
    TopicInfo {
        topic: TOPIC_LIDAR_SCAN,
        schema: "foxglove.LaserScan",
        description: "raw UST-20LX scans (1081 beams, ranges in m, inf = no return)",
        recorded: Recorded::Always,
        frames: Some("lidar"),
    },
    TopicInfo {
        topic: TOPIC_LIDAR_HEATMAP,
        schema: "foxglove.RawImage",
        description: "LiDAR range-azimuth heatmap on the shared grid (mono8)",
        recorded: Recorded::Always,
        frames: Some("lidar"),
    },
    TopicInfo {
        topic: TOPIC_RADAR_HEATMAP,
        schema: "foxglove.RawImage",
        description: "IWR1443 range-azimuth heatmap on the shared grid (mono8, dB above noise)",
        recorded: Recorded::With(Modality::Radar),
        frames: Some("radar"),
    },
    TopicInfo {
        topic: TOPIC_SONAR_HEATMAP,
        schema: "foxglove.RawImage",
        description: "eRTIS energyscape on the shared grid (mono8, dB above noise)",
        recorded: Recorded::With(Modality::Sonar),
        frames: Some("sonar"),
    },
    TopicInfo {
        topic: TOPIC_PREDICTED_HEATMAP,
        schema: "foxglove.RawImage",
        description: "LiDAR heatmaps predicted by `bindsim predict`",
        recorded: Recorded::Predicted,
        frames: Some("predicted"),
    },
    TopicInfo {
        topic: TOPIC_PAIRING,
        schema: "bindsim.Pairing",
        description: "per paired sample: capture time and skew of each member frame (JSON)",
        recorded: Recorded::Paired,
        frames: None,
    },
    TopicInfo {
        topic: TOPIC_GROUND_TRUTH,
        schema: "foxglove.PoseInFrame",
        description: "ground-truth pose of base_link in world at every capture",
        recorded: Recorded::Always,
        frames: None,
    },
    TopicInfo {
        topic: TOPIC_ODOMETRY,
        schema: "foxglove.PoseInFrame",
        description: "wheel-odometry pose of base_link in odom at every capture",
        recorded: Recorded::Always,
        frames: None,
    },
    TopicInfo {
        topic: TOPIC_TF,
        schema: "foxglove.FrameTransform",
        description: "world->base_link at every capture, base_link->sensors per sequence",
        recorded: Recorded::Always,
        frames: None,
    },
    TopicInfo {
        topic: TOPIC_FAULTS_LIDAR,
        schema: "bindsim.FaultMask",
        description: "per LiDAR scan, at its log time: which injected fault touched which beams (lidar.glass: the beams it mirrored); an empty list for a clean scan (JSON)",
        recorded: Recorded::Faulted(Modality::Lidar),
        frames: Some("lidar"),
    },
    TopicInfo {
        topic: TOPIC_FAULTS_RADAR,
        schema: "bindsim.FaultMask",
        description: "per radar frame, at its log time: which injected fault touched what (channels, a range-azimuth region, the floor in dB); an empty list for a clean frame (JSON)",
        recorded: Recorded::Faulted(Modality::Radar),
        frames: Some("radar"),
    },
    TopicInfo {
        topic: TOPIC_FAULTS_SONAR,
        schema: "bindsim.FaultMask",
        description: "per sonar frame, at its log time: which injected fault touched what (microphones, a range-azimuth region, echoes, the floor in dB); an empty list for a clean frame (JSON)",
        recorded: Recorded::Faulted(Modality::Sonar),
        frames: Some("sonar"),
    },
];

/// The entry of `topic` in [`TOPICS`].
pub fn topic_info(topic: &str) -> Option<&'static TopicInfo> {
    TOPICS.iter().find(|t| t.topic == topic)
}

/// Log time of `t_ns` into sequence `sequence`, nanoseconds since the Unix epoch.
pub fn log_time_ns(sequence: u64, t_ns: i64) -> u64 {
    (SEQUENCE_EPOCH_S + sequence * SEQUENCE_STRIDE_S) * 1_000_000_000 + t_ns.max(0) as u64
}

/// The sequence a log time belongs to, and the time into it.
pub fn split_log_time(log_time_ns: u64) -> (u64, i64) {
    let since = log_time_ns.saturating_sub(SEQUENCE_EPOCH_S * 1_000_000_000);
    let stride = SEQUENCE_STRIDE_S * 1_000_000_000;
    (since / stride, (since % stride) as i64)
}

/// Errors reading or writing corpus files; each names the file.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// A file could not be read or written.
    #[error("{path}")]
    Io {
        /// The file.
        path: String,
        /// What the OS said (the error's source: printed after it in a chain).
        #[source]
        source: std::io::Error,
    },
    /// A file is not valid MCAP, or a message does not decode.
    #[error("{path}: {message}")]
    Corrupt {
        /// The file.
        path: String,
        /// What is wrong.
        message: String,
    },
}

impl RecordError {
    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        RecordError::Io {
            path: path.display().to_string(),
            source,
        }
    }

    pub(crate) fn corrupt(path: &std::path::Path, message: impl std::fmt::Display) -> Self {
        RecordError::Corrupt {
            path: path.display().to_string(),
            message: message.to_string(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_times_split_back_into_sequence_and_offset() {
        let t = log_time_ns(17, 1_234_567_890);
        assert_eq!(split_log_time(t), (17, 1_234_567_890));
    }
}
