//! Seeded sensor faults, injected between a sensor and its consumer (`DESIGN.md` § Faults).
//!
//! A [`FaultSpec`] names faults with a severity 1–5 and, optionally, a time process
//! (`lidar.dropout=3,odometry.slip=2@bursts:0.5,lidar.blocked_sector=4@10+5`); the
//! [`catalogue`] gives each fault's physical parameter per severity and its source. [`inject`]
//! applies a spec to a recorded sequence of scans — returns in the sensor frame, the odometry
//! reading with each, their stamps — and reports which fault touched which frame and return
//! ([`Touch`]): the ground-truth mask a fault detector is scored against.
//!
//! Each fault draws from its own stream, seeded by the run's seed and the fault's name, so
//! adding a fault never reshuffles another's draws; an empty spec returns the frames as they
//! were, bit for bit.
//!
//! Order of injection, as the physics happens: the mount (where the sensor really is), the
//! LiDAR's beams (motion skew, smoke, crosstalk, dropout, blocked sector, range noise), the
//! driver (stale scans), the odometry, then the stamps and delivery (clock offset, drift,
//! jitter, drops, reordering).
//!
//! The radar's and the sonar's faults act inside their measurement rather than on finished
//! frames ([`radar`]: on the propagation paths and the IF samples, before the FFTs; [`sonar`]:
//! on the echoes, the microphones and the noise), one frame at a time ([`FrameFaults`]).

pub mod catalogue;
pub mod glass;
mod lidar;
mod odometry;
pub mod process;
pub mod radar;
pub mod sonar;
mod spec;
mod stream;
mod timing;

pub use catalogue::{CATALOGUE, Fault, FaultId, Layer};
pub use process::Process;
pub use spec::{FaultSpec, SpecEntry, SpecError};
pub use stream::FrameFaults;

use glam::DVec2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sim::Pose2;

/// One scan as a consumer receives it.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Stamp, nanoseconds.
    pub t_ns: i64,
    /// Returns in the sensor frame, metres, in beam order.
    pub points: Vec<DVec2>,
    /// The odometry reading delivered with the scan (`odom_from_sensor`), if any.
    pub odometry: Option<Pose2>,
}

/// What is known about the sequence besides its frames.
#[derive(Debug, Clone, Copy, Default)]
pub struct Context<'a> {
    /// The sensor's true poses at the frames' capture times (for motion skew); without them
    /// the odometry readings stand in.
    pub truth: Option<&'a [Pose2]>,
    /// The LiDAR's shortest and longest range, metres (crosstalk's range interval).
    pub range_m: (f64, f64),
}

/// What a fault did to one frame (indices are of the frame's returns as recorded, before any
/// fault).
#[derive(Debug, Clone, PartialEq)]
pub struct Touch {
    pub fault: FaultId,
    /// The frame's index in the recorded sequence.
    pub frame: usize,
    pub what: Touched,
}

/// What was touched.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "what", rename_all = "snake_case")]
pub enum Touched {
    /// Returns moved (`changed`), lost (`removed`) or new (`added` of them).
    Returns {
        #[serde(default, skip_serializing_if = "Vec::is_empty")]
        changed: Vec<u32>,
        #[serde(default, skip_serializing_if = "Vec::is_empty")]
        removed: Vec<u32>,
        #[serde(default, skip_serializing_if = "is_zero")]
        added: u32,
    },
    /// The whole scan (stale: a copy of the previous one).
    Scan,
    /// The odometry reading.
    Odometry,
    /// The stamp, moved by this much.
    Stamp { by_ns: i64 },
    /// Never delivered.
    Dropped,
    /// Delivered after its successor.
    Reordered,
    /// Elements of the array: the radar's virtual channels (TX1 × RX1–4 as 0–3, TX3 × RX1–4
    /// as 4–7), the sonar's microphones (0–31, `sonar::array`).
    Elements { elements: Vec<u8> },
    /// A region of the range-azimuth image, sensor frame: ranges and bearings (radians,
    /// counter-clockwise from boresight), each as [low, high].
    Region {
        range_m: [f64; 2],
        bearing_rad: [f64; 2],
    },
    /// The whole frame: its noise floor raised (positive) or its signal lowered (negative), dB.
    Level { db: f64 },
    /// I or Q values of IF samples the ADC clipped.
    Clipped { values: u32 },
    /// Propagation paths (radar) or echoes (sonar) changed.
    Paths { changed: u32 },
}

fn is_zero(x: &u32) -> bool {
    *x == 0
}

/// A frame's returns with an id each: the recorded index for a recorded return, `recorded`
/// and up for one a fault made.
#[derive(Debug, Clone)]
pub(crate) struct Returns {
    pub points: Vec<DVec2>,
    pub origin: Vec<u32>,
    /// Returns the frame was recorded with.
    pub recorded: u32,
    /// The id the next added return gets.
    pub next_added: u32,
}

impl Returns {
    fn of(points: &[DVec2]) -> Self {
        let n = points.len() as u32;
        Returns {
            points: points.to_vec(),
            origin: (0..n).collect(),
            recorded: n,
            next_added: n,
        }
    }

    /// A frame whose returns are all copies (a stale scan).
    fn stale(previous: &[DVec2], recorded: u32) -> Self {
        let n = previous.len() as u32;
        Returns {
            points: previous.to_vec(),
            origin: (recorded..recorded + n).collect(),
            recorded,
            next_added: recorded + n,
        }
    }

    fn is_recorded(&self, id: u32) -> bool {
        id < self.recorded
    }
}

/// One fault as it runs: its entry, its stream and its level per frame.
pub(crate) struct Active<'s> {
    pub entry: &'s SpecEntry,
    /// The stream's seed: per-return and per-frame draws are keyed by it ([`draw`]).
    pub seed: u64,
    /// The stream the time process and once-per-run draws take.
    pub rng: ChaCha8Rng,
    pub levels: Vec<f64>,
    /// A value drawn once per run (the blocked sector's place).
    pub memo: Option<f64>,
}

impl Active<'_> {
    /// The fault's parameter at its severity.
    pub fn parameter(&self) -> f64 {
        self.entry.fault.parameter_at(self.entry.severity)
    }

    /// Whether a share-of-frames fault (stale, stuck, drops) takes frame `k`, where its level
    /// is on: every frame of a burst, whose duty is the share; under another process, each
    /// frame with the share's probability.
    pub fn takes_frame(&self, k: usize) -> bool {
        matches!(self.entry.process, Process::Bursts { .. })
            || draw(self.seed, k, WHOLE_FRAME, 0) < self.parameter() / 100.0
    }
}

/// The factor a process's `level` puts on a fault's parameter: signed for the faults whose
/// parameter has a direction (a mount's turn or shift, a clock's offset or rate, a heading
/// drift), its size for the others (a Gauss–Markov level below zero is no negative smoke).
pub(crate) fn signed_level(id: FaultId, level: f64) -> f64 {
    match id {
        FaultId::MountingYaw
        | FaultId::MountingOffset
        | FaultId::TimingClockOffset
        | FaultId::TimingClockDrift
        | FaultId::OdometryHeadingDrift
        | FaultId::SonarSpeedOfSound => level,
        _ => level.abs(),
    }
}

/// The key of a draw about a whole frame rather than one of its returns.
pub(crate) const WHOLE_FRAME: u32 = u32::MAX;

fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_4476_D1CE_4E5B);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Uniform in [0, 1): draw `k` of stream `seed` about return `id` (its recorded index, or
/// [`WHOLE_FRAME`]) of frame `frame`. Keyed rather than sequential, so what one fault does
/// to a frame's returns never changes which numbers another fault draws for them.
pub(crate) fn draw(seed: u64, frame: usize, id: u32, k: u32) -> f64 {
    let h = splitmix(splitmix(splitmix(seed ^ frame as u64) ^ u64::from(id)) ^ u64::from(k));
    (h >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A standard normal draw keyed as [`draw`] (Box–Muller on draws 2k and 2k + 1).
pub(crate) fn normal(seed: u64, frame: usize, id: u32, k: u32) -> f64 {
    let u1 = 1.0 - draw(seed, frame, id, 2 * k);
    let u2 = draw(seed, frame, id, 2 * k + 1);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// The seed of `fault`'s stream in a run seeded `seed`.
pub fn stream_seed(seed: u64, fault: &Fault) -> u64 {
    sim::seed::mix(seed, 0, fault.name.as_bytes())
}

/// Applies `spec` to `frames` (in recorded order), seeded `seed`: returns the frames as
/// delivered (drops removed, reordered ones swapped) and what each fault touched, by frame.
pub fn inject(
    spec: &FaultSpec,
    seed: u64,
    frames: &[Frame],
    context: &Context<'_>,
) -> (Vec<Frame>, Vec<Touch>) {
    let t0 = frames.first().map_or(0, |f| f.t_ns);
    let times_s: Vec<f64> = frames.iter().map(|f| (f.t_ns - t0) as f64 * 1e-9).collect();
    let mut active: Vec<Active<'_>> = spec
        .entries()
        .iter()
        .map(|entry| {
            let stream = stream_seed(seed, entry.fault);
            let mut rng = ChaCha8Rng::seed_from_u64(stream);
            let levels = entry.process.levels(&times_s, &mut rng);
            Active {
                entry,
                seed: stream,
                rng,
                levels,
                memo: None,
            }
        })
        .collect();
    active.sort_by_key(|a| a.entry.fault.id);
    let mut touches = Vec::new();
    let mut out: Vec<Frame> = frames.to_vec();
    lidar::apply(&mut active, &mut out, context, &mut touches);
    odometry::apply(&mut active, &mut out, &mut touches);
    let delivered = timing::apply(&mut active, out, &mut touches);
    touches.sort_by_key(|t| (t.frame, t.fault));
    (delivered, touches)
}

#[cfg(test)]
mod tests;
