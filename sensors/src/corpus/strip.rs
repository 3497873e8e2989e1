//! `bindsim inspect DIR --png FILE`: a strip of consecutive samples, one row per sample and
//! one panel per modality (LiDAR | radar | sonar), with the ground-truth geometry overlaid.
//!
//! Each panel is the heatmap as stored: range grows upwards from the sensor at the bottom
//! edge, azimuth runs from +fov/2 (the sensor's left) on the left to −fov/2 on the right, so
//! it reads like a view from above. The overlay (red) is the first surface of the true world
//! along each grid azimuth from the sensor's true pose — glass included — so ghosts show up
//! as energy beyond the red line and silent oblique walls as red with nothing under it.

use super::CorpusError;
use super::reader::{CorpusReader, SequenceRef, nearest_in_time};
use crate::grid::{Grid, Heatmap};
use crate::record::manifest::SequenceRecord;
use crate::record::messages::{Pairing, pose2};
use crate::record::reader::decode;
use crate::record::{TOPIC_GROUND_TRUTH, TOPIC_PAIRING};
use foxglove::messages::PoseInFrame;
use glam::DVec2;
use sim::{Pose2, RayCaster};
use std::collections::BTreeMap;
use std::path::Path;

const PANEL_PX: u32 = 256;
const GAP_PX: u32 = 6;

/// What was drawn.
#[derive(Debug, Clone, PartialEq)]
pub struct Strip {
    /// PNG bytes.
    pub png: Vec<u8>,
    /// Modalities, left to right.
    pub columns: Vec<String>,
    /// The sequence the samples come from.
    pub sequence: SequenceRecord,
    /// Samples drawn (rows).
    pub rows: usize,
    /// Whether the ground truth could be overlaid (the world could be loaded).
    pub overlay: bool,
}

/// Draws `count` consecutive samples starting at corpus sample `first`.
pub fn render_strip(dir: &Path, first: u64, count: usize) -> Result<Strip, CorpusError> {
    let corpus = CorpusReader::open(dir)?;
    let grid = *corpus.grid();
    let (found, offset) = locate(&corpus, first).ok_or_else(|| {
        CorpusError::Config(format!(
            "{}: sample {first} is past the corpus's {} samples",
            dir.display(),
            corpus.manifest().samples
        ))
    })?;
    let sequence = found.record.clone();
    let data = StripData::read(&corpus, found)?;
    let columns: Vec<&str> = crate::record::heatmap_topics()
        .map(|(_, column)| column)
        .filter(|m| data.images.contains_key(m))
        .collect();
    let rows = data.rows(&columns, offset as usize, count);
    let world = sim::world_file::load_world(&sequence.world).ok();
    let simulator = world.map(|w| sim::Simulator::new(w, sim::SimConfig::default(), 0));
    let robot_from_sensor = sim::SimConfig::default().robot.robot_from_sensor;

    let cols = columns.len().max(1) as u32;
    let width = cols * PANEL_PX + (cols + 1) * GAP_PX;
    let height = rows.len().max(1) as u32 * (PANEL_PX + GAP_PX) + GAP_PX;
    let mut canvas = Canvas::new(width, height);
    for (r, row) in rows.iter().enumerate() {
        for (c, m) in columns.iter().enumerate() {
            let Some(&t) = row.get(m) else { continue };
            let Some(h) = data.images.get(m).and_then(|i| i.get(&t)) else {
                continue;
            };
            let x0 = GAP_PX + c as u32 * (PANEL_PX + GAP_PX);
            let y0 = GAP_PX + r as u32 * (PANEL_PX + GAP_PX);
            canvas.panel(x0, y0, h);
            let poses = &data.poses;
            if let (Some(sim), Some(pose)) = (
                &simulator,
                nearest_in_time(poses, t).and_then(|k| poses.get(&k)),
            ) {
                let truth = true_ranges(&sim.scene(), *pose * robot_from_sensor, &grid);
                canvas.overlay(x0, y0, &grid, &truth);
            }
        }
    }
    Ok(Strip {
        png: canvas.png().map_err(CorpusError::Config)?,
        columns: columns.iter().map(|s| s.to_string()).collect(),
        sequence,
        rows: rows.len(),
        overlay: simulator.is_some(),
    })
}

/// The sequence holding corpus sample `first`, and the sample's position in it.
fn locate(corpus: &CorpusReader, first: u64) -> Option<(SequenceRef<'_>, u64)> {
    let mut seen = 0;
    for q in corpus.sequences() {
        if first < seen + q.record.samples {
            return Some((q, first - seen));
        }
        seen += q.record.samples;
    }
    None
}

/// What a strip is drawn from: one sequence's heatmaps per column, true poses and pairings.
struct StripData {
    /// Heatmaps per column name, by log time.
    images: BTreeMap<&'static str, BTreeMap<u64, Heatmap>>,
    /// True robot poses by log time.
    poses: BTreeMap<u64, Pose2>,
    /// The `/pairing` records, if the corpus is paired.
    pairings: Vec<Pairing>,
}

impl StripData {
    fn read(corpus: &CorpusReader, sequence: SequenceRef<'_>) -> Result<Self, CorpusError> {
        let topics: BTreeMap<&str, &'static str> = crate::record::heatmap_topics().collect();
        let mut data = StripData {
            images: BTreeMap::new(),
            poses: BTreeMap::new(),
            pairings: Vec::new(),
        };
        corpus.for_each_message(sequence, |path, msg| {
            if let Some(&m) = topics.get(msg.topic.as_str()) {
                let h = corpus.heatmap(path, &msg)?;
                data.images.entry(m).or_default().insert(msg.log_time_ns, h);
            } else if msg.topic == TOPIC_GROUND_TRUTH {
                let p: PoseInFrame = decode(path, &msg)?;
                if let Some(pose) = &p.pose {
                    data.poses.insert(msg.log_time_ns, pose2(pose));
                }
            } else if msg.topic == TOPIC_PAIRING {
                let p: Pairing = serde_json::from_slice(&msg.data).map_err(|e| {
                    CorpusError::Config(format!("{}: bad /pairing record: {e}", path.display()))
                })?;
                data.pairings.push(p);
            }
            Ok::<(), CorpusError>(())
        })?;
        Ok(data)
    }

    /// `count` rows from sample `offset`, each the frame time per column: the pairing
    /// records, or else each LiDAR frame with the nearest frame of every other column.
    fn rows<'c>(
        &self,
        columns: &[&'c str],
        offset: usize,
        count: usize,
    ) -> Vec<BTreeMap<&'c str, u64>> {
        if !self.pairings.is_empty() {
            return self
                .pairings
                .iter()
                .skip(offset)
                .take(count)
                .map(|p| {
                    columns
                        .iter()
                        .filter_map(|&m| p.frames_ns.get(m).map(|&t| (m, t)))
                        .collect()
                })
                .collect();
        }
        let lidar: Vec<u64> = self
            .images
            .get("lidar")
            .map(|m| m.keys().copied().collect())
            .unwrap_or_default();
        lidar
            .iter()
            .skip(offset)
            .take(count)
            .map(|&t| {
                columns
                    .iter()
                    .filter_map(|&m| nearest_in_time(self.images.get(m)?, t).map(|n| (m, n)))
                    .collect()
            })
            .collect()
    }
}

/// Range of the first true surface along each grid azimuth, if within the grid.
fn true_ranges(scene: &dyn RayCaster, world_from_sensor: Pose2, grid: &Grid) -> Vec<Option<f64>> {
    (0..grid.azimuth_bins as usize)
        .map(|j| {
            let dir = DVec2::from_angle(world_from_sensor.theta_rad + grid.azimuth_of(j));
            scene
                .cast_ray(world_from_sensor.translation(), dir, grid.range_max_m)
                .map(|h| h.range_m)
        })
        .collect()
}

struct Canvas {
    pixmap: tiny_skia::Pixmap,
}

impl Canvas {
    fn new(w: u32, h: u32) -> Self {
        let mut pixmap =
            tiny_skia::Pixmap::new(w, h).unwrap_or_else(|| unreachable!("positive size"));
        pixmap.fill(tiny_skia::Color::from_rgba8(40, 40, 40, 255));
        Canvas { pixmap }
    }

    fn put(&mut self, x: u32, y: u32, rgb: [u8; 3]) {
        let w = self.pixmap.width();
        if x < w && y < self.pixmap.height() {
            let i = 4 * (y * w + x) as usize;
            self.pixmap.data_mut()[i..i + 4].copy_from_slice(&[rgb[0], rgb[1], rgb[2], 255]);
        }
    }

    /// Cell (range row i, azimuth column j) → panel pixel box: range upwards, left is +az.
    fn cell_box(grid: &Grid, i: usize, j: usize) -> (u32, u32, u32, u32) {
        let (rows, cols) = (grid.range_bins, grid.azimuth_bins);
        let x0 = (cols - 1 - j as u32) * PANEL_PX / cols;
        let x1 = (cols - j as u32) * PANEL_PX / cols;
        let y0 = (rows - 1 - i as u32) * PANEL_PX / rows;
        let y1 = (rows - i as u32) * PANEL_PX / rows;
        (x0, x1, y0, y1)
    }

    fn panel(&mut self, x: u32, y: u32, h: &Heatmap) {
        for i in 0..h.grid.range_bins as usize {
            for j in 0..h.grid.azimuth_bins as usize {
                let v = h.at(i, j).clamp(0.0, 1.0);
                // A dark-to-yellow ramp: black, purple, orange, pale yellow.
                let rgb = [
                    (255.0 * v.powf(0.6)) as u8,
                    (255.0 * v.powf(1.6)) as u8,
                    (255.0 * (0.6 * (v * std::f32::consts::PI).sin() + 0.4 * v.powi(4))) as u8,
                ];
                let (x0, x1, y0, y1) = Self::cell_box(&h.grid, i, j);
                for py in y0..y1 {
                    for px in x0..x1 {
                        self.put(x + px, y + py, rgb);
                    }
                }
            }
        }
    }

    fn overlay(&mut self, x: u32, y: u32, grid: &Grid, truth: &[Option<f64>]) {
        for (j, r) in truth.iter().enumerate() {
            let Some(r) = r else { continue };
            let Some(i) = grid.range_bin(*r) else {
                continue;
            };
            let (x0, x1, y0, y1) = Self::cell_box(grid, i, j);
            let (cx, cy) = ((x0 + x1) / 2, (y0 + y1) / 2);
            for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                self.put(x + cx + dx, y + cy + dy, [255, 40, 40]);
            }
        }
    }

    fn png(&self) -> Result<Vec<u8>, String> {
        self.pixmap.encode_png().map_err(|e| e.to_string())
    }
}
