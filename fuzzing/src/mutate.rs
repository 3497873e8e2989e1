//! Mutations of a seed input: AFL's havoc stage (byte flips, interesting values, block
//! deletion, duplication and splicing; Zalewski, "american fuzzy lop" technical details,
//! 2014) plus, for text formats, token-aware ones that swap a number or a quoted string for
//! an extreme one and delete or repeat whole lines — where a parser's limits are.

use rand::{Rng, RngExt};

/// Bytes that mean something to the text formats read here (TOML, JSON, YAML, CARMEN, TUM).
const INTERESTING_BYTES: &[u8] = b"\0\xff\x7f\x80\n\r\t \"'[]{}=,:#-+.0123456789eE";

/// Numbers at the edges of what a parser or an allocation can take.
const INTERESTING_NUMBERS: &[&str] = &[
    "0",
    "-0",
    "-1",
    "1e9",
    "-1e9",
    "1e308",
    "-1e308",
    "1e999",
    "5e-324",
    "nan",
    "inf",
    "-inf",
    "NaN",
    "4294967296",
    "18446744073709551616",
    "9223372036854775807",
    "-9223372036854775808",
    "100000000",
    "0.0000001",
    "65536",
];

/// Strings a path or name field should survive.
const INTERESTING_STRINGS: &[&str] = &[
    "",
    "../../x",
    "/",
    "/dev/zero",
    "\u{202e}é\u{0}",
    "nul\u{0}byte",
    "drywall",
    "explore",
];

/// Whether to use the text-aware mutations as well as the byte-level ones.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Text,
    Binary,
}

/// One to eight stacked mutations of `seed`, `other` the source of splices; the result is at
/// most `max_len` bytes.
pub fn mutate(
    seed: &[u8],
    other: &[u8],
    format: Format,
    max_len: usize,
    rng: &mut impl Rng,
) -> Vec<u8> {
    let mut data = seed.to_vec();
    let rounds = 1 << rng.random_range(0..4u32);
    for _ in 0..rounds {
        let kinds = if format == Format::Text { 10 } else { 7 };
        match rng.random_range(0..kinds) {
            0 => flip_bit(&mut data, rng),
            1 => set_interesting_byte(&mut data, rng),
            2 => delete_block(&mut data, rng),
            3 => duplicate_block(&mut data, rng),
            4 => truncate(&mut data, rng),
            5 => splice(&mut data, other, rng),
            6 => insert_random(&mut data, rng),
            7 => replace_number(&mut data, rng),
            8 => replace_string(&mut data, rng),
            _ => edit_lines(&mut data, rng),
        }
    }
    data.truncate(max_len);
    data
}

fn flip_bit(data: &mut [u8], rng: &mut impl Rng) {
    if !data.is_empty() {
        let i = rng.random_range(0..data.len());
        data[i] ^= 1 << rng.random_range(0..8);
    }
}

fn set_interesting_byte(data: &mut [u8], rng: &mut impl Rng) {
    if !data.is_empty() {
        let i = rng.random_range(0..data.len());
        data[i] = INTERESTING_BYTES[rng.random_range(0..INTERESTING_BYTES.len())];
    }
}

/// A block length: mostly short, sometimes up to a quarter of the input.
fn block_len(len: usize, rng: &mut impl Rng) -> usize {
    let cap = if rng.random_bool(0.8) { 16 } else { len / 4 };
    rng.random_range(1..=cap.clamp(1, len.max(1)))
}

fn delete_block(data: &mut Vec<u8>, rng: &mut impl Rng) {
    if data.len() > 1 {
        let n = block_len(data.len(), rng);
        let at = rng.random_range(0..=data.len() - n);
        data.drain(at..at + n);
    }
}

fn duplicate_block(data: &mut Vec<u8>, rng: &mut impl Rng) {
    if !data.is_empty() {
        let n = block_len(data.len(), rng);
        let from = rng.random_range(0..=data.len() - n);
        let block = data[from..from + n].to_vec();
        let at = rng.random_range(0..=data.len());
        data.splice(at..at, block);
    }
}

fn truncate(data: &mut Vec<u8>, rng: &mut impl Rng) {
    let at = rng.random_range(0..=data.len());
    data.truncate(at);
}

/// This input's head and `other`'s tail.
fn splice(data: &mut Vec<u8>, other: &[u8], rng: &mut impl Rng) {
    let at = rng.random_range(0..=data.len());
    let from = rng.random_range(0..=other.len());
    data.truncate(at);
    data.extend_from_slice(&other[from..]);
}

fn insert_random(data: &mut Vec<u8>, rng: &mut impl Rng) {
    let at = rng.random_range(0..=data.len());
    let n = rng.random_range(1..=16);
    let bytes: Vec<u8> = (0..n).map(|_| rng.random()).collect();
    data.splice(at..at, bytes);
}

/// The byte ranges of the tokens `is_token` accepts (maximal runs).
fn tokens(data: &[u8], is_token: impl Fn(u8) -> bool) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut start = None;
    for (i, &b) in data.iter().enumerate() {
        match (is_token(b), start) {
            (true, None) => start = Some(i),
            (false, Some(s)) => {
                out.push((s, i));
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        out.push((s, data.len()));
    }
    out
}

fn replace_number(data: &mut Vec<u8>, rng: &mut impl Rng) {
    let numbers = tokens(data, |b| b.is_ascii_digit() || b == b'.' || b == b'-');
    if numbers.is_empty() {
        return;
    }
    let (a, b) = numbers[rng.random_range(0..numbers.len())];
    let by = INTERESTING_NUMBERS[rng.random_range(0..INTERESTING_NUMBERS.len())];
    data.splice(a..b, by.bytes());
}

fn replace_string(data: &mut Vec<u8>, rng: &mut impl Rng) {
    let quotes: Vec<usize> = data
        .iter()
        .enumerate()
        .filter(|&(_, &b)| b == b'"')
        .map(|(i, _)| i)
        .collect();
    if quotes.len() < 2 {
        return;
    }
    let k = rng.random_range(0..quotes.len() - 1);
    let (a, b) = (quotes[k] + 1, quotes[k + 1]);
    let by = if rng.random_bool(0.2) {
        "x".repeat(rng.random_range(1..5000))
    } else {
        INTERESTING_STRINGS[rng.random_range(0..INTERESTING_STRINGS.len())].to_owned()
    };
    data.splice(a..b, by.bytes());
}

/// Deletes, repeats or moves one line.
fn edit_lines(data: &mut Vec<u8>, rng: &mut impl Rng) {
    let lines = tokens(data, |b| b != b'\n');
    if lines.is_empty() {
        return;
    }
    let (a, b) = lines[rng.random_range(0..lines.len())];
    let end = (b + 1).min(data.len());
    let line = data[a..end].to_vec();
    match rng.random_range(0..3) {
        0 => {
            data.drain(a..end);
        }
        1 => {
            let times = if rng.random_bool(0.1) { 1000 } else { 1 };
            let repeated: Vec<u8> = line
                .iter()
                .copied()
                .cycle()
                .take(line.len() * times)
                .collect();
            data.splice(end..end, repeated);
        }
        _ => {
            data.drain(a..end);
            let (c, _) = lines[rng.random_range(0..lines.len())];
            let at = c.min(data.len());
            data.splice(at..at, line);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn mutations_are_seeded_bounded_and_change_the_input() {
        let seed = b"[robot]\nstart = [1.5, 2]\nname = \"lab\"\n".to_vec();
        let other = b"x = 3\n".to_vec();
        let run = |s: u64| {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(s);
            (0..500)
                .map(|_| mutate(&seed, &other, Format::Text, 4096, &mut rng))
                .collect::<Vec<_>>()
        };
        let (a, b) = (run(1), run(1));
        assert_eq!(a, b, "the same seed gives the same inputs");
        assert_ne!(a, run(2));
        assert!(a.iter().all(|m| m.len() <= 4096));
        let changed = a.iter().filter(|m| **m != seed).count();
        assert!(changed > 450, "{changed} of 500 changed");
        // The token-aware mutations reach their extremes.
        assert!(a.iter().any(|m| m.windows(5).any(|w| w == b"1e308")));
        assert!(a.iter().any(|m| m.windows(7).any(|w| w == b"../../x")));
    }

    #[test]
    fn tokens_are_maximal_runs() {
        assert_eq!(
            tokens(b"a 12 -3.5", |b| b.is_ascii_digit()
                || b == b'.'
                || b == b'-'),
            vec![(2, 4), (5, 9)]
        );
        assert_eq!(tokens(b"", |_| true), vec![]);
    }
}
