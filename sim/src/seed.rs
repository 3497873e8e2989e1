//! Seed derivation: every random stream of a run is seeded from the run's root seed through
//! [`mix`], so streams are independent of each other and of how the work is split.

/// A 64-bit hash of (seed, index, tag): SplitMix64's finaliser (Steele, Lea & Flood,
/// "Fast splittable pseudorandom number generators", OOPSLA 2014) over the three. `tag` names
/// the stream (`b"sim"`, `b"batch"`), `index` the item (a sequence, a training step).
pub fn mix(seed: u64, index: u64, tag: &[u8]) -> u64 {
    let mut h = seed ^ 0x6A09_E667_F3BC_C908;
    for &b in tag {
        h = splitmix(h ^ b as u64);
    }
    splitmix(splitmix(h) ^ index)
}

/// The seed of layout attempt `attempt` of the procedural world `seed`. Kept apart from
/// [`mix`] because every procedural world (and so every corpus) is a function of it: changing
/// it would change them all.
pub fn procedural_attempt(seed: u64, attempt: u64) -> u64 {
    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ attempt
}

fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_differ_by_seed_index_and_tag_and_are_stable() {
        let base = mix(7, 3, b"sim");
        assert_ne!(base, mix(8, 3, b"sim"));
        assert_ne!(base, mix(7, 4, b"sim"));
        assert_ne!(base, mix(7, 3, b"lidar"));
        assert_eq!(base, mix(7, 3, b"sim"));
        // The derivation is part of every corpus: pinned values (computed independently of
        // this code), so a change to it is caught here rather than as changed corpora.
        assert_eq!(mix(0, 0, b""), 0xc217_ac47_8e5d_0150);
        assert_eq!(mix(42, 7, b"sim"), 0x3b90_9beb_5d8f_1a1d);
    }
}
