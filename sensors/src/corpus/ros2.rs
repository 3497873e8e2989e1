//! ROS 2 bags: a corpus as a rosbag2 folder (MCAP storage, one file per corpus shard, CDR
//! messages with their `ros2msg` schemas, and `metadata.yaml`), for `ros2 bag play` and any
//! ROS 2 tool.
//!
//! | topic | type | from |
//! |---|---|---|
//! | `/scan` | `sensor_msgs/msg/LaserScan` (frame `lidar`) | `/lidar/scan`, ranges as float32 |
//! | `/lidar/heatmap`, `/radar/heatmap`, `/sonar/heatmap` | `sensor_msgs/msg/Image` (mono8) | the heatmaps |
//! | `/odom` | `nav_msgs/msg/Odometry` (`odom` → `base_link`) | `/odometry/pose` |
//! | `/tf` | `tf2_msgs/msg/TFMessage` | `odom` → `base_link` at each odometry pose (REP 105) |
//! | `/tf_static` | `tf2_msgs/msg/TFMessage` | `base_link` → each sensor, at each sequence start |
//! | `/ground_truth/pose` | `geometry_msgs/msg/PoseStamped` (frame `world`) | `/ground_truth/pose` |
//! | `/clock` | `rosgraph_msgs/msg/Clock` | each odometry time |
//!
//! CDR: the XCDR1 little-endian encapsulation (`00 01 00 00`), each primitive aligned to its
//! size from the end of that header, strings as a u32 length counting a closing NUL.

use super::CorpusError;
use super::config::CorpusConfig;
use super::export::ExportReport;
use super::reader::CorpusReader;
use crate::record::RecordError;
use crate::record::reader::decode;
use foxglove::messages::{FrameTransform, LaserScan, PoseInFrame, RawImage};
use std::collections::BTreeMap;
use std::path::Path;

/// A CDR message being written.
struct Cdr(Vec<u8>);

impl Cdr {
    fn new() -> Self {
        Cdr(vec![0x00, 0x01, 0x00, 0x00])
    }
    fn align(&mut self, n: usize) {
        while !(self.0.len() - 4).is_multiple_of(n) {
            self.0.push(0);
        }
    }
    fn u8(&mut self, v: u8) {
        self.0.push(v);
    }
    fn u32(&mut self, v: u32) {
        self.align(4);
        self.0.extend(v.to_le_bytes());
    }
    fn i32(&mut self, v: i32) {
        self.align(4);
        self.0.extend(v.to_le_bytes());
    }
    fn f32(&mut self, v: f32) {
        self.align(4);
        self.0.extend(v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.align(8);
        self.0.extend(v.to_le_bytes());
    }
    fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.0.extend(s.as_bytes());
        self.0.push(0);
    }
    /// `builtin_interfaces/Time` of `t_ns`.
    fn time(&mut self, t_ns: u64) {
        self.i32((t_ns / 1_000_000_000) as i32);
        self.u32((t_ns % 1_000_000_000) as u32);
    }
    /// `std_msgs/Header`.
    fn header(&mut self, t_ns: u64, frame: &str) {
        self.time(t_ns);
        self.string(frame);
    }
    /// `geometry_msgs/Pose` (or a `Transform`'s translation + rotation) of a planar pose.
    fn pose(&mut self, x: f64, y: f64, yaw: f64) {
        for v in [x, y, 0.0, 0.0, 0.0, (yaw / 2.0).sin(), (yaw / 2.0).cos()] {
            self.f64(v);
        }
    }
}

/// `ros2msg` definitions (with their dependencies, as rosbag2 stores them).
mod schemas {
    const SEP: &str =
        "\n================================================================================\n";
    const TIME: &str = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec";
    const HEADER: &str = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id";
    const VECTOR3: &str = "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z";
    const POINT: &str = "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z";
    const QUATERNION: &str =
        "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1";
    const POSE: &str = "MSG: geometry_msgs/Pose\nPoint position\nQuaternion orientation";

    fn join(main: &str, deps: &[&str]) -> String {
        let mut s = main.to_string();
        for d in deps {
            s.push_str(SEP);
            s.push_str(d);
        }
        s.push('\n');
        s
    }

    pub fn laser_scan() -> String {
        join(
            "std_msgs/Header header\nfloat32 angle_min\nfloat32 angle_max\nfloat32 angle_increment\nfloat32 time_increment\nfloat32 scan_time\nfloat32 range_min\nfloat32 range_max\nfloat32[] ranges\nfloat32[] intensities",
            &[HEADER, TIME],
        )
    }

    pub fn image() -> String {
        join(
            "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data",
            &[HEADER, TIME],
        )
    }

    pub fn odometry() -> String {
        join(
            "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist",
            &[
                HEADER,
                TIME,
                "MSG: geometry_msgs/PoseWithCovariance\nPose pose\nfloat64[36] covariance",
                POSE,
                POINT,
                QUATERNION,
                "MSG: geometry_msgs/TwistWithCovariance\nTwist twist\nfloat64[36] covariance",
                "MSG: geometry_msgs/Twist\nVector3 linear\nVector3 angular",
                VECTOR3,
            ],
        )
    }

    pub fn tf_message() -> String {
        join(
            "geometry_msgs/TransformStamped[] transforms",
            &[
                "MSG: geometry_msgs/TransformStamped\nstd_msgs/Header header\nstring child_frame_id\nTransform transform",
                HEADER,
                TIME,
                "MSG: geometry_msgs/Transform\nVector3 translation\nQuaternion rotation",
                VECTOR3,
                QUATERNION,
            ],
        )
    }

    pub fn pose_stamped() -> String {
        join(
            "std_msgs/Header header\nPose pose",
            &[HEADER, TIME, POSE, POINT, QUATERNION],
        )
    }

    pub fn clock() -> String {
        join("builtin_interfaces/Time clock", &[TIME])
    }
}

/// One bag file being written: its channels by topic, and counts.
struct BagFile {
    mcap: mcap::Writer<std::io::BufWriter<std::fs::File>>,
    channels: BTreeMap<&'static str, u16>,
    counts: BTreeMap<&'static str, u64>,
    first_ns: u64,
    last_ns: u64,
}

impl BagFile {
    fn write(&mut self, topic: &'static str, t_ns: u64, cdr: Cdr) -> Result<(), mcap::McapError> {
        let Some(&channel_id) = self.channels.get(topic) else {
            return Ok(());
        };
        let n = self.counts.entry(topic).or_default();
        self.mcap.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id,
                sequence: *n as u32,
                log_time: t_ns,
                publish_time: t_ns,
            },
            &cdr.0,
        )?;
        *n += 1;
        self.first_ns = self.first_ns.min(t_ns);
        self.last_ns = self.last_ns.max(t_ns);
        Ok(())
    }
}

/// The topics of a bag: (topic, type, schema).
fn topics() -> Vec<(&'static str, &'static str, String)> {
    vec![
        ("/scan", "sensor_msgs/msg/LaserScan", schemas::laser_scan()),
        ("/lidar/heatmap", "sensor_msgs/msg/Image", schemas::image()),
        ("/radar/heatmap", "sensor_msgs/msg/Image", schemas::image()),
        ("/sonar/heatmap", "sensor_msgs/msg/Image", schemas::image()),
        ("/odom", "nav_msgs/msg/Odometry", schemas::odometry()),
        ("/tf", "tf2_msgs/msg/TFMessage", schemas::tf_message()),
        (
            "/tf_static",
            "tf2_msgs/msg/TFMessage",
            schemas::tf_message(),
        ),
        (
            "/ground_truth/pose",
            "geometry_msgs/msg/PoseStamped",
            schemas::pose_stamped(),
        ),
        ("/clock", "rosgraph_msgs/msg/Clock", schemas::clock()),
    ]
}

/// Exports the corpus in `corpus` to the rosbag2 folder `out` (which must exist and be the
/// caller's to fill).
pub fn export_ros2(corpus: &Path, out: &Path) -> Result<ExportReport, CorpusError> {
    let reader = CorpusReader::open(corpus)?;
    let config: CorpusConfig = serde_json::from_value(reader.manifest().config.clone())
        .map_err(|e| RecordError::corrupt(corpus, format!("manifest config: {e}")))?;
    let present: Vec<(&'static str, &'static str, String)> = topics()
        .into_iter()
        .filter(|(topic, _, _)| match *topic {
            "/scan" => reader.has_topic(crate::record::TOPIC_LIDAR_SCAN),
            "/odom" | "/tf" | "/clock" => reader.has_topic(crate::record::TOPIC_ODOMETRY),
            "/tf_static" => reader.has_topic(crate::record::TOPIC_TF),
            t => reader.has_topic(t),
        })
        .collect();
    if !present
        .iter()
        .any(|(t, _, _)| *t == "/scan" || t.ends_with("/heatmap"))
    {
        return Err(
            RecordError::corrupt(corpus, "no scan or heatmap topic to put in a bag").into(),
        );
    }
    let mut files = Vec::new();
    let mut totals: BTreeMap<&'static str, u64> = BTreeMap::new();
    let mut report = ExportReport::default();
    for shard in &reader.manifest().shards {
        let name = format!("shard-{:05}.mcap", shard.index);
        let path = out.join(&name);
        let partial = sim::files::partial_path(&path);
        let corrupt = |e: mcap::McapError| RecordError::corrupt(&partial, e);
        let file = std::fs::File::create(&partial).map_err(|e| RecordError::io(&partial, e))?;
        let mut mcap = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("ros2")
            .library("bindsim export")
            .create(std::io::BufWriter::with_capacity(1 << 20, file))
            .map_err(corrupt)?;
        let mut channels = BTreeMap::new();
        for (topic, ty, schema) in &present {
            let schema_id = mcap
                .add_schema(ty, "ros2msg", schema.as_bytes())
                .map_err(corrupt)?;
            // As rosbag2 records it, and as metadata.yaml says (readers match the two).
            let metadata = BTreeMap::from([("offered_qos_profiles".to_string(), qos(topic))]);
            let channel = mcap
                .add_channel(schema_id, topic, "cdr", &metadata)
                .map_err(corrupt)?;
            channels.insert(*topic, channel);
        }
        let mut bag = BagFile {
            mcap,
            channels,
            counts: BTreeMap::new(),
            first_ns: u64::MAX,
            last_ns: 0,
        };
        reader.for_each_shard_message(shard, |path, msg| {
            for (topic, cdr) in bag_messages(path, &msg, &config)? {
                bag.write(topic, msg.log_time_ns, cdr)
                    .map_err(|e| RecordError::corrupt(path, e))?;
            }
            Ok::<(), RecordError>(())
        })?;
        bag.mcap.finish().map_err(corrupt)?;
        let written = bag.mcap.into_inner();
        let file = written
            .into_inner()
            .map_err(|e| RecordError::io(&partial, e.into_error()))?;
        file.sync_all().map_err(|e| RecordError::io(&partial, e))?;
        drop(file);
        std::fs::rename(&partial, &path).map_err(|e| RecordError::io(&path, e))?;
        let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
        let messages: u64 = bag.counts.values().sum();
        for (topic, n) in &bag.counts {
            *totals.entry(topic).or_default() += n;
        }
        report.files += 1;
        report.bytes += bytes;
        report.frames += bag
            .counts
            .iter()
            .filter(|(t, _)| **t == "/scan" || t.ends_with("/heatmap"))
            .map(|(_, n)| n)
            .sum::<u64>();
        files.push((name, bag.first_ns, bag.last_ns, messages));
    }
    write_metadata(out, &present, &totals, &files)?;
    Ok(report)
}

/// The bag messages (topic, CDR) of one corpus message `msg` of the shard at `path`; none for
/// a topic a bag does not carry. A topic without a channel in the bag is dropped on writing.
fn bag_messages(
    path: &Path,
    msg: &crate::record::reader::RawMessage<'_>,
    config: &CorpusConfig,
) -> Result<Vec<(&'static str, Cdr)>, RecordError> {
    let t = msg.log_time_ns;
    let scan_time = (1.0 / config.lidar.rate_hz) as f32;
    let mut out = Vec::new();
    match msg.topic.as_str() {
        crate::record::TOPIC_LIDAR_SCAN => {
            let s: LaserScan = decode(path, msg)?;
            let n = s.ranges.len();
            let step = if n > 1 {
                (s.end_angle - s.start_angle) / (n - 1) as f64
            } else {
                0.0
            };
            let mut c = Cdr::new();
            c.header(t, "lidar");
            for v in [s.start_angle, s.end_angle, step] {
                c.f32(v as f32);
            }
            c.f32(0.0);
            c.f32(scan_time);
            c.f32(config.lidar.range_min_m as f32);
            c.f32(config.lidar.range_max_m as f32);
            c.u32(n as u32);
            for &r in &s.ranges {
                c.f32(r as f32);
            }
            c.u32(s.intensities.len() as u32);
            for &i in &s.intensities {
                c.f32(i as f32);
            }
            out.push(("/scan", c));
        }
        topic @ ("/lidar/heatmap" | "/radar/heatmap" | "/sonar/heatmap") => {
            let image: RawImage = decode(path, msg)?;
            let mut c = Cdr::new();
            c.header(t, &image.frame_id);
            c.u32(image.height);
            c.u32(image.width);
            c.string(&image.encoding);
            c.u8(0);
            c.u32(image.step);
            c.u32(image.data.len() as u32);
            c.0.extend_from_slice(&image.data);
            let topic = match topic {
                "/lidar/heatmap" => "/lidar/heatmap",
                "/radar/heatmap" => "/radar/heatmap",
                _ => "/sonar/heatmap",
            };
            out.push((topic, c));
        }
        crate::record::TOPIC_ODOMETRY => {
            let p: PoseInFrame = decode(path, msg)?;
            let Some(pose) = &p.pose else { return Ok(out) };
            let q = crate::record::messages::pose2(pose);
            let mut c = Cdr::new();
            c.header(t, "odom");
            c.string("base_link");
            c.pose(q.x_m, q.y_m, q.theta_rad);
            for _ in 0..36 {
                c.f64(0.0);
            }
            for _ in 0..6 + 36 {
                c.f64(0.0);
            }
            out.push(("/odom", c));
            let mut tf = Cdr::new();
            tf.u32(1);
            tf.header(t, "odom");
            tf.string("base_link");
            tf.pose(q.x_m, q.y_m, q.theta_rad);
            out.push(("/tf", tf));
            let mut clock = Cdr::new();
            clock.time(t);
            out.push(("/clock", clock));
        }
        crate::record::TOPIC_GROUND_TRUTH => {
            let p: PoseInFrame = decode(path, msg)?;
            let Some(pose) = &p.pose else { return Ok(out) };
            let q = crate::record::messages::pose2(pose);
            let mut c = Cdr::new();
            c.header(t, "world");
            c.pose(q.x_m, q.y_m, q.theta_rad);
            out.push(("/ground_truth/pose", c));
        }
        crate::record::TOPIC_TF => {
            let f: FrameTransform = decode(path, msg)?;
            // The mounts only: world → base_link moves, and is /ground_truth/pose.
            if f.parent_frame_id != "base_link" {
                return Ok(out);
            }
            let (tr, rot) = (
                f.translation.unwrap_or_default(),
                f.rotation.unwrap_or_default(),
            );
            let mut c = Cdr::new();
            c.u32(1);
            c.header(t, "base_link");
            c.string(&f.child_frame_id);
            for v in [tr.x, tr.y, tr.z, rot.x, rot.y, rot.z, rot.w] {
                c.f64(v);
            }
            out.push(("/tf_static", c));
        }
        _ => {}
    }
    Ok(out)
}

/// A topic's offered QoS profiles as rosbag2 writes them (YAML): `/tf_static` transient local,
/// as ROS 2 publishes it, so a late subscriber gets the mounts; the others volatile.
fn qos(topic: &str) -> String {
    let durability = if topic == "/tf_static" { 1 } else { 2 };
    let forever = "\n    sec: 2147483647\n    nsec: 4294967295";
    format!(
        "- history: 1\n  depth: 1\n  reliability: 1\n  durability: {durability}\n  deadline:{forever}\n  lifespan:{forever}\n  liveliness: 1\n  liveliness_lease_duration:{forever}\n  avoid_ros_namespace_conventions: false"
    )
}

/// `metadata.yaml` (rosbag2 format version 5).
fn write_metadata(
    out: &Path,
    topics: &[(&'static str, &'static str, String)],
    counts: &BTreeMap<&'static str, u64>,
    files: &[(String, u64, u64, u64)],
) -> Result<(), RecordError> {
    let start = files.iter().map(|f| f.1).min().unwrap_or(0);
    let end = files.iter().map(|f| f.2).max().unwrap_or(0);
    let total: u64 = counts.values().sum();
    let mut y =
        String::from("rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n");
    y += &format!(
        "  duration:\n    nanoseconds: {}\n",
        end.saturating_sub(start)
    );
    y += &format!("  starting_time:\n    nanoseconds_since_epoch: {start}\n");
    y += &format!("  message_count: {total}\n  topics_with_message_count:\n");
    for (topic, ty, _) in topics {
        // /tf_static as ROS 2 publishes it: transient local, so late subscribers get it.
        let qos = format!("{:?}", qos(topic));
        y += &format!(
            "    - topic_metadata:\n        name: {topic}\n        type: {ty}\n        serialization_format: cdr\n        offered_qos_profiles: {qos}\n      message_count: {}\n",
            counts.get(topic).copied().unwrap_or(0)
        );
    }
    y += "  compression_format: \"\"\n  compression_mode: \"\"\n  relative_file_paths:\n";
    for f in files {
        y += &format!("    - {}\n", f.0);
    }
    y += "  files:\n";
    for (name, first, last, n) in files {
        y += &format!(
            "    - path: {name}\n      starting_time:\n        nanoseconds_since_epoch: {}\n      duration:\n        nanoseconds: {}\n      message_count: {n}\n",
            if *n == 0 { 0 } else { *first },
            last.saturating_sub(*first)
        );
    }
    let path = out.join("metadata.yaml");
    sim::files::write_atomic(&path, y.as_bytes()).map_err(|e| RecordError::io(&path, e))
}
