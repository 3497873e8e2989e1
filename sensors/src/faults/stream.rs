//! Faults on a sensor that measures frame by frame (radar, sonar), injected inside the
//! measurement: a corpus's length is not known in advance, so each fault's level follows its
//! process one frame at a time ([`super::process::Stepper`]).

use super::process::Stepper;
use super::{FaultId, FaultSpec, Layer, SpecEntry, Touch, Touched, draw, signed_level};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The frame key of a draw made once per run (which channels are dead, where the
/// interferer is): the same in every frame.
pub(crate) const RUN: usize = usize::MAX;

/// One fault as it runs.
#[derive(Debug, Clone)]
pub(crate) struct Live {
    pub entry: SpecEntry,
    /// The stream's seed (keyed draws, [`draw`]).
    pub seed: u64,
    rng: ChaCha8Rng,
    stepper: Option<Stepper>,
    /// The level at the current frame (0: off).
    pub level: f64,
}

impl Live {
    /// The fault's parameter at the current frame: its severity's value scaled by the level
    /// (0 where the process has it off).
    pub fn parameter(&self) -> f64 {
        self.entry.fault.parameter_at(self.entry.severity)
            * signed_level(self.entry.fault.id, self.level)
    }

    /// Uniform in [0, 1): draw `k` about element or item `id` of the current frame `frame`.
    pub fn draw(&self, frame: usize, id: u32, k: u32) -> f64 {
        draw(self.seed, frame, id, k)
    }

    /// A standard normal keyed as [`Live::draw`].
    pub fn normal(&self, frame: usize, id: u32, k: u32) -> f64 {
        super::normal(self.seed, frame, id, k)
    }
}

/// The faults of one layer on one sensor's frames.
#[derive(Debug, Clone)]
pub struct FrameFaults {
    pub(crate) live: Vec<Live>,
    /// The current frame's index (frames begun minus one).
    pub(crate) frame: usize,
    started: bool,
}

impl FrameFaults {
    /// The entries of `spec` on `layer`, each on its own stream of a run seeded `seed`.
    pub fn new(spec: &FaultSpec, layer: Layer, seed: u64) -> Self {
        let mut live: Vec<Live> = spec
            .entries()
            .iter()
            .filter(|e| e.fault.layer == layer)
            .map(|entry| {
                let seed = super::stream_seed(seed, entry.fault);
                Live {
                    entry: entry.clone(),
                    seed,
                    rng: ChaCha8Rng::seed_from_u64(seed),
                    stepper: None,
                    level: 0.0,
                }
            })
            .collect();
        live.sort_by_key(|l| l.entry.fault.id);
        FrameFaults {
            live,
            frame: 0,
            started: false,
        }
    }

    /// Whether no fault is on this layer.
    pub fn is_empty(&self) -> bool {
        self.live.is_empty()
    }

    /// Starts the next frame, captured `t_s` seconds into the run: every fault's level moves on.
    pub fn begin(&mut self, t_s: f64) {
        if self.started {
            self.frame += 1;
        }
        self.started = true;
        for l in &mut self.live {
            let process = l.entry.process;
            let stepper = l
                .stepper
                .get_or_insert_with(|| process.stepper(t_s, &mut l.rng));
            l.level = stepper.next(t_s, &mut l.rng);
        }
    }

    /// The current frame's index.
    pub fn frame(&self) -> usize {
        self.frame
    }

    /// The fault `id`, where it is on at this frame.
    pub(crate) fn on(&self, id: FaultId) -> Option<&Live> {
        self.live
            .iter()
            .find(|l| l.entry.fault.id == id && l.parameter() != 0.0)
    }

    /// A touch of the current frame.
    pub(crate) fn touch(&self, fault: FaultId, what: Touched) -> Touch {
        Touch {
            fault,
            frame: self.frame,
            what,
        }
    }
}

/// `count` distinct indices of `0..n`, a seeded shuffle's first ones (Fisher–Yates on keyed
/// draws made once per run).
pub(crate) fn pick(live: &Live, n: usize, count: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        let j = (live.draw(RUN, i as u32, 0) * (i + 1) as f64) as usize;
        order.swap(i, j.min(i));
    }
    order.truncate(count.min(n));
    order.sort_unstable();
    order
}

/// Lets a sensor's fault set (a struct with a `faults: FrameFaults` field) be used as its
/// [`FrameFaults`]: `is_empty`, `begin`, `frame`.
macro_rules! frame_faults {
    ($t:ty) => {
        impl std::ops::Deref for $t {
            type Target = FrameFaults;

            fn deref(&self) -> &FrameFaults {
                &self.faults
            }
        }

        impl std::ops::DerefMut for $t {
            fn deref_mut(&mut self) -> &mut FrameFaults {
                &mut self.faults
            }
        }
    };
}
pub(crate) use frame_faults;
