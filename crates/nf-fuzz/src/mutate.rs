//! The mutators and the derivation of an execution's input from the seeds.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Boundary values written in place of a numeric token of a text format.
const NUMBERS: &[&[u8]] = &[
    b"0",
    b"-0",
    b"1",
    b"-1",
    b"2",
    b"3",
    b"255",
    b"256",
    b"65535",
    b"65536",
    b"2147483647",
    b"2147483648",
    b"-2147483649",
    b"4294967295",
    b"4294967296",
    b"9223372036854775807",
    b"18446744073709551615",
    b"18446744073709551616",
    b"100000000000",
    b"4611686018427387904",
    b"1e308",
    b"-1e308",
    b"1e309",
    b"1e-308",
    b"5e-324",
    b"NaN",
    b"nan",
    b"inf",
    b"-inf",
    b"0.5",
    b"1e11",
];

/// Boundary values written over binary integers (little- or big-endian, 1, 2, 4 or 8 bytes).
const INTEGERS: &[u64] = &[
    0,
    1,
    2,
    3,
    0x7f,
    0x80,
    0xff,
    0x7fff,
    0xffff,
    0x7fff_ffff,
    0x8000_0000,
    0xffff_ffff,
    0x1_0000_0000,
    0x7fff_ffff_ffff_ffff,
    u64::MAX,
    0x7fc0_0000,           // f32 NaN
    0x7f80_0000,           // f32 inf
    0x7ff8_0000_0000_0000, // f64 NaN
    0x7ff0_0000_0000_0000, // f64 inf
];

/// The largest input the mutators produce (bytes).
const MAX_LEN: usize = 1 << 20;

/// The input of execution `index`: a seed chosen and mutated (1 to 8 stacked mutations) by a
/// `ChaCha8Rng` seeded with `seed` on stream `index`. Index 0 to `seeds.len() - 1` are the seeds
/// themselves, unmutated.
pub fn input(seeds: &[Vec<u8>], dictionary: &[&[u8]], seed: u64, index: u64) -> Vec<u8> {
    if seeds.is_empty() {
        return Vec::new();
    }
    if (index as usize) < seeds.len() {
        return seeds[index as usize].clone();
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index);
    let mut data = seeds[rng.random_range(0..seeds.len())].clone();
    let stacked = 1 << rng.random_range(0..4u32);
    for _ in 0..rng.random_range(1..=stacked) {
        mutate(&mut rng, &mut data, seeds, dictionary);
    }
    data
}

/// Byte ranges of ASCII numeric tokens (`-12`, `3.5e-7`, `0x1f`, …) in `data`.
fn numeric_tokens(data: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < data.len() {
        let starts = data[i].is_ascii_digit()
            || ((data[i] == b'-' || data[i] == b'+')
                && data.get(i + 1).is_some_and(u8::is_ascii_digit));
        let boundary = i == 0 || !data[i - 1].is_ascii_alphanumeric();
        if starts && boundary {
            let s = i;
            i += 1;
            while i < data.len()
                && (data[i].is_ascii_alphanumeric()
                    || data[i] == b'.'
                    || ((data[i] == b'-' || data[i] == b'+') && matches!(data[i - 1], b'e' | b'E')))
            {
                i += 1;
            }
            out.push((s, i));
        } else {
            i += 1;
        }
    }
    out
}

/// Line ranges (without the newline) of `data`.
fn lines(data: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut s = 0;
    for (i, &b) in data.iter().enumerate() {
        if b == b'\n' {
            out.push((s, i));
            s = i + 1;
        }
    }
    if s < data.len() {
        out.push((s, data.len()));
    }
    out
}

/// Applies one mutation, chosen by `rng`, to `data`.
pub fn mutate(rng: &mut ChaCha8Rng, data: &mut Vec<u8>, seeds: &[Vec<u8>], dictionary: &[&[u8]]) {
    let len = data.len();
    let pos = |rng: &mut ChaCha8Rng, n: usize| if n == 0 { 0 } else { rng.random_range(0..n) };
    match rng.random_range(0..13u32) {
        // Bit flip.
        0 if len > 0 => {
            let i = pos(rng, len);
            data[i] ^= 1 << rng.random_range(0..8);
        }
        // An interesting byte.
        1 if len > 0 => {
            let i = pos(rng, len);
            data[i] = *[
                0u8, 0xff, 0x7f, 0x80, b'\n', b' ', b'0', b'-', b'9', b'#', b'{', b'<',
            ]
            .get(rng.random_range(0..12))
            .unwrap_or(&0);
        }
        // Insert random bytes.
        2 => {
            let i = pos(rng, len + 1);
            let n = rng.random_range(1..=16);
            let bytes: Vec<u8> = (0..n).map(|_| rng.random()).collect();
            data.splice(i..i, bytes);
        }
        // Delete a range.
        3 if len > 0 => {
            let i = pos(rng, len);
            let n = rng.random_range(1..=(len - i).min(64));
            data.drain(i..i + n);
        }
        // Duplicate a range.
        4 if len > 0 => {
            let i = pos(rng, len);
            let n = rng.random_range(1..=(len - i).min(256));
            let chunk = data[i..i + n].to_vec();
            let at = pos(rng, len + 1);
            data.splice(at..at, chunk);
        }
        // Splice with another seed: a prefix of this input, a suffix of the other.
        5 if !seeds.is_empty() => {
            let other = &seeds[rng.random_range(0..seeds.len())];
            let cut = pos(rng, len + 1);
            let from = pos(rng, other.len() + 1);
            data.truncate(cut);
            data.extend_from_slice(&other[from..]);
        }
        // A numeric token replaced by a boundary value (header fields, counts, indices, values).
        6 | 7 => {
            let tokens = numeric_tokens(data);
            if tokens.is_empty() {
                return;
            }
            // Header fields come first in every format: favour the first tokens half the time.
            let k = if rng.random_bool(0.5) {
                pos(rng, tokens.len().min(16))
            } else {
                pos(rng, tokens.len())
            };
            let (s, e) = tokens[k];
            let v = NUMBERS[rng.random_range(0..NUMBERS.len())];
            data.splice(s..e, v.iter().copied());
        }
        // A binary integer overwritten with a boundary value.
        8 if len > 0 => {
            let width = [1usize, 2, 4, 8][rng.random_range(0..4)];
            // Binary headers (STL's count at byte 80, safetensors' header length, PNG's size)
            // sit at the start: favour the first 128 bytes half the time.
            let i = if rng.random_bool(0.5) {
                pos(rng, len.min(128))
            } else {
                pos(rng, len)
            };
            let mut v = INTEGERS[rng.random_range(0..INTEGERS.len())];
            if rng.random_bool(0.25) {
                v = v.wrapping_add(rng.random_range(0..3)).wrapping_sub(1);
            }
            let bytes = if rng.random_bool(0.5) {
                v.to_le_bytes()
            } else {
                v.to_be_bytes()
            };
            let bytes = if bytes[0] == 0 && width < 8 && rng.random_bool(0.5) {
                &bytes[8 - width..]
            } else {
                &bytes[..width]
            };
            for (k, b) in bytes.iter().enumerate() {
                if let Some(slot) = data.get_mut(i + k) {
                    *slot = *b;
                }
            }
        }
        // A format keyword inserted (or a word replaced by one).
        9 | 10 if !dictionary.is_empty() => {
            let word = dictionary[rng.random_range(0..dictionary.len())];
            let i = pos(rng, len + 1);
            if rng.random_bool(0.5) {
                let end = data[i..]
                    .iter()
                    .position(|b| b.is_ascii_whitespace())
                    .map_or(len, |e| i + e);
                data.splice(i..end, word.iter().copied());
            } else {
                let mut w = word.to_vec();
                w.push(if rng.random_bool(0.5) { b' ' } else { b'\n' });
                data.splice(i..i, w);
            }
        }
        // Line edits: delete, duplicate or swap lines (header records).
        11 => {
            let ls = lines(data);
            if ls.is_empty() {
                return;
            }
            let a = ls[pos(rng, ls.len().min(32))];
            match rng.random_range(0..3) {
                0 => {
                    data.drain(a.0..(a.1 + 1).min(len));
                }
                1 => {
                    let mut l = data[a.0..a.1].to_vec();
                    l.push(b'\n');
                    data.splice(a.0..a.0, l);
                }
                _ => {
                    let b = ls[pos(rng, ls.len())];
                    let (first, second) = if a.0 <= b.0 { (a, b) } else { (b, a) };
                    if first.1 <= second.0 {
                        let l1 = data[first.0..first.1].to_vec();
                        let l2 = data[second.0..second.1].to_vec();
                        data.splice(second.0..second.1, l1);
                        data.splice(first.0..first.1, l2);
                    }
                }
            }
        }
        // Truncation.
        _ => {
            let cut = pos(rng, len + 1);
            data.truncate(cut);
        }
    }
    data.truncate(MAX_LEN);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numeric_tokens_are_found_whole() {
        let t = b"POINTS 12\nv -1.5e-3 2 x3 0x1f";
        let found: Vec<&[u8]> = numeric_tokens(t).iter().map(|&(s, e)| &t[s..e]).collect();
        assert_eq!(found, vec![&b"12"[..], b"-1.5e-3", b"2", b"0x1f"]);
    }

    #[test]
    fn inputs_are_a_function_of_seed_and_index() {
        let seeds = vec![
            b"solid a\nfacet normal 0 0 1\nendsolid\n".to_vec(),
            vec![0u8; 90],
        ];
        assert_eq!(input(&seeds, &[], 1, 0), seeds[0]);
        for i in 2..200 {
            assert_eq!(
                input(&seeds, &[b"vertex"], 7, i),
                input(&seeds, &[b"vertex"], 7, i)
            );
        }
        let differ = (2..200)
            .filter(|&i| input(&seeds, &[], 7, i) != input(&seeds, &[], 8, i))
            .count();
        assert!(
            differ > 150,
            "{differ} of 198 inputs differ between seeds 7 and 8"
        );
    }
}
