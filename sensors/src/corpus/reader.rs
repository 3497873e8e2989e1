//! Reading a corpus back: its manifest, the topics it holds, a sequence's messages, its
//! heatmaps. Every reader of corpora (the SLAM's input, the model's data, `inspect --png`)
//! goes through here, so a missing topic or sequence reads the same everywhere.

use crate::grid::{Grid, Heatmap};
use crate::record::RecordError;
use crate::record::manifest::{Manifest, SequenceRecord, ShardRecord, read_json};
use crate::record::messages::{FaultMask, heatmap_from};
use crate::record::reader::{RawMessage, ShardReader, decode};
use foxglove::messages::RawImage;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// A corpus folder with its manifest read. Every shard is checked against the manifest's
/// size and SHA-256 the first time this reader opens it, so damaged data is an error before
/// any of it is used.
#[derive(Debug, Clone)]
pub struct CorpusReader {
    dir: PathBuf,
    manifest: Manifest,
    /// Indices of the shards already checked.
    verified: Arc<Mutex<BTreeSet<u64>>>,
}

/// A sequence of the corpus and the shard that holds it.
#[derive(Debug, Clone, Copy)]
pub struct SequenceRef<'a> {
    /// The shard.
    pub shard: &'a ShardRecord,
    /// The sequence.
    pub record: &'a SequenceRecord,
}

impl SequenceRef<'_> {
    /// Whether a message logged at `log_time_ns` belongs to the sequence.
    pub fn holds(&self, log_time_ns: u64) -> bool {
        (self.record.start_ns..=self.record.end_ns).contains(&log_time_ns)
    }
}

impl CorpusReader {
    /// Reads `dir/manifest.json`; a folder without one is not a corpus.
    pub fn open(dir: &Path) -> Result<Self, RecordError> {
        let path = dir.join("manifest.json");
        if !path.exists() {
            return Err(RecordError::corrupt(dir, "not a corpus (no manifest.json)"));
        }
        Ok(CorpusReader {
            dir: dir.to_path_buf(),
            manifest: read_json(&path)?,
            verified: Arc::default(),
        })
    }

    /// The corpus folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The manifest.
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// The grid every heatmap of the corpus lives on.
    pub fn grid(&self) -> &Grid {
        &self.manifest.grid
    }

    /// Whether the corpus has `topic`.
    pub fn has_topic(&self, topic: &str) -> bool {
        self.manifest.topics.iter().any(|t| t.topic == topic)
    }

    /// `Ok` if the corpus has `topic`; the error lists the topics it has.
    pub fn require_topic(&self, topic: &str) -> Result<(), RecordError> {
        if self.has_topic(topic) {
            return Ok(());
        }
        let topics: Vec<&str> = self
            .manifest
            .topics
            .iter()
            .map(|t| t.topic.as_str())
            .collect();
        Err(RecordError::corrupt(
            &self.dir,
            format!("no {topic} topic (topics: {})", topics.join(", ")),
        ))
    }

    /// Every sequence, in corpus order.
    pub fn sequences(&self) -> impl Iterator<Item = SequenceRef<'_>> {
        self.manifest.shards.iter().flat_map(|shard| {
            shard
                .sequences
                .iter()
                .map(move |record| SequenceRef { shard, record })
        })
    }

    /// Sequence `index`; the error lists the sequences there are.
    pub fn sequence(&self, index: u64) -> Result<SequenceRef<'_>, RecordError> {
        if let Some(found) = self.sequences().find(|s| s.record.index == index) {
            return Ok(found);
        }
        let known: Vec<String> = self
            .sequences()
            .map(|s| s.record.index.to_string())
            .collect();
        let known = if known.is_empty() {
            "none".to_string()
        } else {
            known.join(", ")
        };
        Err(RecordError::corrupt(
            &self.dir,
            format!("no sequence {index} (the corpus has {known})"),
        ))
    }

    /// The path of `shard`.
    pub fn shard_path(&self, shard: &ShardRecord) -> PathBuf {
        self.dir.join(&shard.file)
    }

    /// Calls `f` with every message of `sequence` (its shard's messages in its time range),
    /// in file order, and the shard's path for errors.
    pub fn for_each_message<E: From<RecordError>>(
        &self,
        sequence: SequenceRef<'_>,
        mut f: impl FnMut(&Path, RawMessage<'_>) -> Result<(), E>,
    ) -> Result<(), E> {
        self.for_each_shard_message(sequence.shard, |path, msg| {
            if sequence.holds(msg.log_time_ns) {
                f(path, msg)?;
            }
            Ok(())
        })
    }

    /// `shard` read whole, checked against its record the first time.
    pub fn open_shard(&self, shard: &ShardRecord) -> Result<ShardReader, RecordError> {
        let path = self.shard_path(shard);
        let verified = || self.verified.lock().unwrap_or_else(|p| p.into_inner());
        if verified().contains(&shard.index) {
            return ShardReader::open(&path);
        }
        let reader = ShardReader::open_verified(&path, shard.bytes, &shard.sha256)?;
        verified().insert(shard.index);
        Ok(reader)
    }

    /// Calls `f` with every message of `shard`, in file order, and the shard's path.
    pub fn for_each_shard_message<E: From<RecordError>>(
        &self,
        shard: &ShardRecord,
        mut f: impl FnMut(&Path, RawMessage<'_>) -> Result<(), E>,
    ) -> Result<(), E> {
        let path = self.shard_path(shard);
        let reader = self.open_shard(shard)?;
        for msg in reader.messages()? {
            f(&path, msg?)?;
        }
        Ok(())
    }

    /// The heatmaps of `topic` in sequence `index`, with their log times (ns), in time
    /// order.
    pub fn heatmaps(&self, index: u64, topic: &str) -> Result<Vec<(u64, Heatmap)>, RecordError> {
        self.require_topic(topic)?;
        let sequence = self.sequence(index)?;
        let mut out = Vec::new();
        self.for_each_message(sequence, |path, msg| {
            if msg.topic == topic {
                out.push((msg.log_time_ns, self.heatmap(path, &msg)?));
            }
            Ok::<(), RecordError>(())
        })?;
        out.sort_by_key(|(t, _)| *t);
        Ok(out)
    }

    /// The fault masks of `topic` (`/faults/radar`, `/faults/sonar`) in sequence `index`, with
    /// their log times (ns), in time order.
    pub fn fault_masks(
        &self,
        index: u64,
        topic: &str,
    ) -> Result<Vec<(u64, FaultMask)>, RecordError> {
        self.require_topic(topic)?;
        let sequence = self.sequence(index)?;
        let mut out = Vec::new();
        self.for_each_message(sequence, |path, msg| {
            if msg.topic == topic {
                let mask: FaultMask = serde_json::from_slice(msg.data.as_ref())
                    .map_err(|e| RecordError::corrupt(path, format!("{topic}: {e}")))?;
                out.push((msg.log_time_ns, mask));
            }
            Ok::<(), RecordError>(())
        })?;
        out.sort_by_key(|(t, _)| *t);
        Ok(out)
    }

    /// A heatmap message of the shard at `path` decoded onto the corpus grid.
    pub fn heatmap(&self, path: &Path, msg: &RawMessage<'_>) -> Result<Heatmap, RecordError> {
        let image: RawImage = decode(path, msg)?;
        heatmap_from(&image, &self.manifest.grid)
            .map_err(|e| RecordError::corrupt(path, format!("{}: {e}", msg.topic)))
    }
}

/// The key of `by_time` nearest to `t_ns`, the later of two equally near (as
/// [`nearest_index_from`]); `None` when empty.
pub fn nearest_in_time<V>(by_time: &BTreeMap<u64, V>, t_ns: u64) -> Option<u64> {
    let after = by_time.range(t_ns..).next().map(|(k, _)| *k);
    let before = by_time.range(..t_ns).next_back().map(|(k, _)| *k);
    match (before, after) {
        (Some(b), Some(a)) => Some(if t_ns - b < a - t_ns { b } else { a }),
        (b, a) => b.or(a),
    }
}

/// The index of the time nearest to `t_ns` among `len` times in order (`time(i)`), the later
/// of two equally near, searching forward from `from`: over anchors in time order, pass each
/// answer on as the next `from` and the whole sweep is linear. `None` when `len` is 0.
pub fn nearest_index_from(
    time: impl Fn(usize) -> u64,
    len: usize,
    t_ns: u64,
    from: usize,
) -> Option<usize> {
    let mut k = from.min(len.checked_sub(1)?);
    while k + 1 < len && time(k + 1).abs_diff(t_ns) <= time(k).abs_diff(t_ns) {
        k += 1;
    }
    Some(k)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_in_time_takes_the_closer_and_the_later_on_a_tie() {
        let by_time: BTreeMap<u64, ()> = [(10, ()), (20, ()), (40, ())].into_iter().collect();
        assert_eq!(nearest_in_time(&by_time, 0), Some(10));
        assert_eq!(nearest_in_time(&by_time, 14), Some(10));
        assert_eq!(nearest_in_time(&by_time, 15), Some(20));
        assert_eq!(nearest_in_time(&by_time, 16), Some(20));
        assert_eq!(nearest_in_time(&by_time, 99), Some(40));
        assert_eq!(nearest_in_time(&BTreeMap::<u64, ()>::new(), 5), None);
    }

    #[test]
    fn the_forward_sweep_agrees_with_the_lookup() {
        let times = [10u64, 20, 40, 41, 70];
        let by_time: BTreeMap<u64, ()> = times.iter().map(|&t| (t, ())).collect();
        let mut k = 0;
        for t in 0..90 {
            k = nearest_index_from(|i| times[i], times.len(), t, k).expect("not empty");
            assert_eq!(Some(times[k]), nearest_in_time(&by_time, t), "t = {t}");
        }
        assert_eq!(nearest_index_from(|i| times[i], 0, 5, 0), None);
    }

    #[test]
    fn a_folder_without_a_manifest_is_named() {
        let dir = tempfile::tempdir().expect("ok");
        let err = CorpusReader::open(dir.path())
            .expect_err("an error")
            .to_string();
        assert!(err.contains("not a corpus"), "{err}");
        assert!(err.contains(&dir.path().display().to_string()), "{err}");
    }
}
