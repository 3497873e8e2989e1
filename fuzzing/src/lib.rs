//! Fuzzing on stable Rust: each target's seeds (real files, shipped files) are mutated by a
//! seeded generator ([`mutate`]), every input goes through the target's reader, and each
//! must come back `Ok` or an error with a message. A panic is caught and recorded; an input
//! that runs past the time limit, or a process past the memory limit, stops the run with the
//! input written out. Input `k` of a target is a pure function of the run's seed, so any
//! finding replays from `(seed, target, k)` alone.

pub mod mutate;

pub use mutate::Format;

use rand::{RngExt, SeedableRng};
use std::cell::RefCell;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// What a target's reader says of one input: `Err` carries the message a user would see.
pub type Check = dyn Fn(&[u8]) -> Result<(), String> + Send + Sync;

/// One reader under test.
pub struct Target {
    /// Short name (`world`, `carmen`, …).
    pub name: &'static str,
    pub format: Format,
    /// Inputs the mutations start from; each is also tried as it is.
    pub seeds: Vec<Vec<u8>>,
    /// Longest input generated, bytes.
    pub max_len: usize,
    pub check: Box<Check>,
}

impl std::fmt::Debug for Target {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Target")
            .field("name", &self.name)
            .field("seeds", &self.seeds.len())
            .finish_non_exhaustive()
    }
}

/// When to stop: after `inputs` inputs or `seconds` of wall time, whichever comes first.
#[derive(Debug, Clone, Copy)]
pub struct Budget {
    pub inputs: Option<u64>,
    pub seconds: Option<f64>,
}

/// Bounds on one input's run.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    /// Longest an input may take before it counts as a hang.
    pub per_input: Duration,
    /// Largest resident memory of the process, bytes.
    pub rss_bytes: u64,
}

/// What went wrong with an input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FindingKind {
    Panic,
    Hang,
    Memory,
    /// An error without a message.
    SilentError,
}

impl FindingKind {
    pub fn name(self) -> &'static str {
        match self {
            FindingKind::Panic => "panic",
            FindingKind::Hang => "hang",
            FindingKind::Memory => "memory",
            FindingKind::SilentError => "silent-error",
        }
    }
}

/// A defect found: which input, what happened.
#[derive(Debug, Clone)]
pub struct Finding {
    pub target: &'static str,
    pub index: u64,
    pub kind: FindingKind,
    pub message: String,
    pub input: Vec<u8>,
}

/// One target's tally.
#[derive(Debug, Clone, Default)]
pub struct TargetStats {
    pub name: &'static str,
    pub inputs: u64,
    pub ok: u64,
    pub errors: u64,
    /// Seeds (unmutated) the reader accepted, of how many.
    pub seeds_ok: u64,
    pub seeds: u64,
    /// The slowest input, seconds, and its index.
    pub slowest_s: f64,
    pub slowest_index: u64,
}

/// A run's outcome.
#[derive(Debug, Clone)]
pub struct Report {
    pub seed: u64,
    pub inputs: u64,
    pub wall_s: f64,
    /// Peak resident memory of the process, bytes (`None` off Linux).
    pub peak_rss_bytes: Option<u64>,
    pub targets: Vec<TargetStats>,
    pub findings: Vec<Finding>,
}

/// Input `index` of `target` in a run seeded `seed`: the seeds themselves first, then
/// mutations of them.
pub fn input(target: &Target, seed: u64, index: u64) -> Vec<u8> {
    let n = target.seeds.len() as u64;
    if n == 0 {
        return Vec::new();
    }
    if index < n {
        return target.seeds[index as usize].clone();
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(mix(seed, target.name, index));
    let base = &target.seeds[rng.random_range(0..target.seeds.len())];
    let other = &target.seeds[rng.random_range(0..target.seeds.len())];
    mutate::mutate(base, other, target.format, target.max_len, &mut rng)
}

/// A 64-bit seed from the run's seed, the target's name and the input's index (FNV-1a,
/// then SplitMix64's finaliser).
fn mix(seed: u64, name: &str, index: u64) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in name
        .bytes()
        .chain(seed.to_le_bytes())
        .chain(index.to_le_bytes())
    {
        h = (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3);
    }
    h = (h ^ (h >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    h = (h ^ (h >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    h ^ (h >> 31)
}

thread_local! {
    /// The message of the last panic on this thread, for the report.
    static PANIC: RefCell<Option<String>> = const { RefCell::new(None) };
}

/// Held for the whole of a [`run`]: a run swaps the process's panic hook for its own and
/// puts the previous one back at the end, so two at once (tests on parallel threads) would
/// restore each other's hooks and lose their panics' messages. They take turns.
static ONE_RUN_AT_A_TIME: Mutex<()> = Mutex::new(());

/// Runs `targets` in turn, one input each, until the budget is spent.
///
/// On a hang the watchdog calls `on_stop` with the finding (to write the input out) and
/// ends the process with exit code 1: a hung reader cannot be interrupted in-process.
pub fn run(
    targets: &[Target],
    budget: Budget,
    limits: Limits,
    seed: u64,
    on_stop: &(dyn Fn(&Finding) + Sync),
) -> Report {
    let _turn = lock(&ONE_RUN_AT_A_TIME);
    let started = Instant::now();
    let mut stats: Vec<TargetStats> = targets
        .iter()
        .map(|t| TargetStats {
            name: t.name,
            seeds: t.seeds.len() as u64,
            ..TargetStats::default()
        })
        .collect();
    let mut findings = Vec::new();
    let current: Mutex<Option<(usize, u64, Instant)>> = Mutex::new(None);
    let done = AtomicBool::new(false);
    let previous_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|info| {
        let at = info
            .location()
            .map(|l| format!(" at {}:{}", l.file(), l.line()))
            .unwrap_or_default();
        let msg = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_default();
        PANIC.with(|p| *p.borrow_mut() = Some(format!("{msg}{at}")));
    }));
    let mut inputs = 0u64;
    std::thread::scope(|scope| {
        scope.spawn(|| watchdog(targets, &current, &done, limits.per_input, seed, on_stop));
        let n = targets.len() as u64;
        while !targets.is_empty() {
            if budget.inputs.is_some_and(|max| inputs >= max)
                || budget
                    .seconds
                    .is_some_and(|s| started.elapsed().as_secs_f64() >= s)
            {
                break;
            }
            let k = (inputs % n) as usize;
            let index = inputs / n;
            let target = &targets[k];
            let data = input(target, seed, index);
            let t0 = Instant::now();
            *lock(&current) = Some((k, index, t0));
            let outcome = catch_unwind(AssertUnwindSafe(|| (target.check)(&data)));
            *lock(&current) = None;
            let took = t0.elapsed().as_secs_f64();
            inputs += 1;
            let s = &mut stats[k];
            s.inputs += 1;
            if took > s.slowest_s {
                s.slowest_s = took;
                s.slowest_index = index;
            }
            let finding = |kind, message| Finding {
                target: target.name,
                index,
                kind,
                message,
                input: data.clone(),
            };
            match outcome {
                Ok(Ok(())) => {
                    s.ok += 1;
                    if index < s.seeds {
                        s.seeds_ok += 1;
                    }
                }
                Ok(Err(message)) if message.trim().is_empty() => {
                    findings.push(finding(FindingKind::SilentError, String::new()));
                }
                Ok(Err(_)) => s.errors += 1,
                Err(_) => {
                    let message = PANIC.with(|p| p.borrow_mut().take()).unwrap_or_default();
                    findings.push(finding(FindingKind::Panic, message));
                }
            }
            if let Some(rss) = resident_bytes()
                && rss > limits.rss_bytes
            {
                let message = format!(
                    "resident memory {} MiB after this input, limit {} MiB",
                    rss >> 20,
                    limits.rss_bytes >> 20
                );
                findings.push(finding(FindingKind::Memory, message));
                break;
            }
        }
        done.store(true, Ordering::Relaxed);
    });
    std::panic::set_hook(previous_hook);
    Report {
        seed,
        inputs,
        wall_s: started.elapsed().as_secs_f64(),
        peak_rss_bytes: peak_resident_bytes(),
        targets: stats,
        findings,
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Ends the process when one input has run past `limit`.
fn watchdog(
    targets: &[Target],
    current: &Mutex<Option<(usize, u64, Instant)>>,
    done: &AtomicBool,
    limit: Duration,
    seed: u64,
    on_stop: &(dyn Fn(&Finding) + Sync),
) {
    while !done.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(20));
        let Some((k, index, since)) = *lock(current) else {
            continue;
        };
        if since.elapsed() > limit {
            let target = &targets[k];
            on_stop(&Finding {
                target: target.name,
                index,
                kind: FindingKind::Hang,
                message: format!("still running after {:.1} s", limit.as_secs_f64()),
                input: input(target, seed, index),
            });
            std::process::exit(1);
        }
    }
}

/// Resident memory now, bytes (Linux: `/proc/self/statm`, pages of 4 KiB).
fn resident_bytes() -> Option<u64> {
    let statm = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = statm.split_whitespace().nth(1)?.parse().ok()?;
    Some(pages * 4096)
}

/// Peak resident memory, bytes (Linux: `VmHWM` of `/proc/self/status`).
fn peak_resident_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn target(name: &'static str, check: Box<Check>) -> Target {
        Target {
            name,
            format: Format::Text,
            seeds: vec![b"a = 1\n".to_vec(), b"b = [2, 3]\n".to_vec()],
            max_len: 1024,
            check,
        }
    }

    fn limits() -> Limits {
        Limits {
            per_input: Duration::from_secs(30),
            rss_bytes: 64 << 30,
        }
    }

    #[test]
    fn panics_are_caught_counted_and_replayable() {
        // A reader that panics on any input holding a `9`.
        let targets = [
            target(
                "picky",
                Box::new(|d: &[u8]| {
                    assert!(!d.contains(&b'9'), "a nine");
                    if d.starts_with(b"a") {
                        Ok(())
                    } else {
                        Err("not an a".into())
                    }
                }),
            ),
            target("calm", Box::new(|_: &[u8]| Ok(()))),
        ];
        let budget = Budget {
            inputs: Some(2_000),
            seconds: None,
        };
        let report = run(&targets, budget, limits(), 7, &|_| {});
        assert_eq!(report.inputs, 2_000);
        let (picky, calm) = (&report.targets[0], &report.targets[1]);
        assert_eq!((picky.inputs, calm.inputs), (1_000, 1_000));
        assert_eq!((picky.seeds, picky.seeds_ok), (2, 1));
        assert_eq!(calm.ok, 1_000);
        let panics: Vec<&Finding> = report
            .findings
            .iter()
            .filter(|f| f.kind == FindingKind::Panic)
            .collect();
        assert!(!panics.is_empty());
        assert_eq!(
            picky.ok + picky.errors + panics.len() as u64,
            picky.inputs,
            "every input is one of ok, error, panic"
        );
        for f in panics {
            assert_eq!(f.target, "picky");
            assert!(f.input.contains(&b'9'));
            assert!(f.message.starts_with("a nine at "), "{}", f.message);
            assert_eq!(input(&targets[0], 7, f.index), f.input, "replays");
        }
        // The same seed, the same run.
        let again = run(&targets, budget, limits(), 7, &|_| {});
        assert_eq!(again.findings.len(), report.findings.len());
        assert_eq!(again.targets[0].errors, picky.errors);
    }

    #[test]
    fn an_error_without_a_message_is_a_finding_and_memory_is_bounded() {
        let targets = [target("mute", Box::new(|_: &[u8]| Err(" ".into())))];
        let budget = Budget {
            inputs: Some(10),
            seconds: None,
        };
        let report = run(&targets, budget, limits(), 1, &|_| {});
        assert_eq!(report.findings.len(), 10);
        assert!(
            report
                .findings
                .iter()
                .all(|f| f.kind == FindingKind::SilentError)
        );
        // A memory limit below what the process holds stops the run at the first input.
        let tight = Limits {
            rss_bytes: 1,
            ..limits()
        };
        let calm = [target("calm", Box::new(|_: &[u8]| Ok(())))];
        let report = run(&calm, budget, tight, 1, &|_| {});
        assert_eq!(report.inputs, 1);
        assert_eq!(report.findings[0].kind, FindingKind::Memory);
    }
}
