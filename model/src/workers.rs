//! Worker pools for independent parts of a computation, each on its own core.
//!
//! The networks are small: most of an operation's time on a CPU is dispatch, allocation and
//! hand-offs between threads, so splitting each operation across the cores (what the backend
//! does alone) leaves them idle much of the time, while independent parts — the parts of a
//! training batch, the chunks of frames an inference encodes — each on a single-threaded pool
//! keep every core busy.

use burn::tensor::Device;
use std::sync::OnceLock;

/// One single-threaded (or, with more cores than parts, few-threaded) pool per part.
pub(crate) struct Workers {
    pools: Vec<rayon::ThreadPool>,
}

impl std::fmt::Debug for Workers {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Workers({})", self.pools.len())
    }
}

impl Workers {
    /// Pools for `parts` parts, the cores shared among them.
    pub(crate) fn new(parts: usize) -> Self {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let threads = (cores / parts.max(1)).max(1);
        Workers {
            pools: (0..parts)
                .map(|k| {
                    rayon::ThreadPoolBuilder::new()
                        .num_threads(threads)
                        .thread_name(move |i| format!("bindsim-worker-{k}.{i}"))
                        .build()
                        .unwrap_or_else(|e| panic!("cannot start worker threads: {e}"))
                })
                .collect(),
        }
    }

    /// Parts the work is split into.
    pub(crate) fn parts(&self) -> usize {
        self.pools.len()
    }

    /// The pools, one per part.
    pub(crate) fn pools(&self) -> &[rayon::ThreadPool] {
        &self.pools
    }
}

/// Parts of an inference: one per core of the two-core machine the defaults are sized for.
const INFERENCE_PARTS: usize = 2;

/// `f` of every chunk `0..chunks`, in order. On the CPU the chunks are split into consecutive
/// runs, one per inference worker; each chunk is computed as it would be alone, so the result
/// does not depend on the split.
pub(crate) fn map_chunks<T: Send>(
    device: &Device,
    chunks: usize,
    f: impl Fn(usize) -> T + Sync,
) -> Vec<T> {
    static POOLS: OnceLock<Workers> = OnceLock::new();
    if chunks < 2 || *device != Device::flex() {
        return (0..chunks).map(f).collect();
    }
    let workers = POOLS.get_or_init(|| Workers::new(INFERENCE_PARTS));
    let parts = workers.parts().min(chunks);
    let (base, extra) = (chunks / parts, chunks % parts);
    let f = &f;
    std::thread::scope(|scope| {
        let mut first = 0;
        let handles: Vec<_> = workers.pools()[..parts]
            .iter()
            .enumerate()
            .map(|(k, pool)| {
                let range = first..first + base + usize::from(k < extra);
                first = range.end;
                scope.spawn(move || pool.install(|| range.map(f).collect::<Vec<T>>()))
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
            .collect()
    })
}
