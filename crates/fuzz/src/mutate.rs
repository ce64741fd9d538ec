//! Byte- and token-level mutations of a seed input (structure-blind, deterministic per seed).

use rand::{Rng, RngCore};

/// Values that break readers: non-finite, huge, negative, tiny, overflowing.
const NUMBERS: &[&str] = &[
    "NaN",
    "nan",
    "inf",
    "-inf",
    "1e308",
    "-1e308",
    "1e999",
    "1e-320",
    "-1",
    "0",
    "-0",
    "18446744073709551615",
    "18446744073709551616",
    "4294967296",
    "9999999999",
    "2147483648",
    "0.0000001",
    "1e9",
    "99",
    "-99",
];

/// JSON and g2o punctuation, and bytes that end or break tokens.
const BYTES: &[u8] = b"{}[]\",:-.e0123456789 \n\r\t\\nulltruefalse\xff\x00#";

/// Applies one to four random mutations to `input`, sometimes splicing in part of `other`.
pub fn mutate(input: &[u8], other: &[u8], rng: &mut impl RngCore) -> Vec<u8> {
    let mut v = input.to_vec();
    for _ in 0..rng.random_range(1..=4) {
        match rng.random_range(0..8) {
            0 if !v.is_empty() => {
                let i = rng.random_range(0..v.len());
                v[i] ^= 1 << rng.random_range(0..8);
            }
            1 if !v.is_empty() => {
                let i = rng.random_range(0..v.len());
                v[i] = BYTES[rng.random_range(0..BYTES.len())];
            }
            2 if !v.is_empty() => {
                let a = rng.random_range(0..v.len());
                let b = (a + rng.random_range(1..=64)).min(v.len());
                v.drain(a..b);
            }
            3 if !v.is_empty() && v.len() < 1 << 22 => {
                let a = rng.random_range(0..v.len());
                let b = (a + rng.random_range(1..=256)).min(v.len());
                let chunk = v[a..b].to_vec();
                let at = rng.random_range(0..=v.len());
                v.splice(at..at, chunk);
            }
            4 if !v.is_empty() => {
                let n = rng.random_range(0..v.len());
                v.truncate(n);
            }
            5 | 6 => replace_number(&mut v, rng),
            7 if !other.is_empty() && !v.is_empty() => {
                let a = rng.random_range(0..other.len());
                let b = (a + rng.random_range(1..=512)).min(other.len());
                let at = rng.random_range(0..v.len());
                let end = (at + rng.random_range(0..=64)).min(v.len());
                v.splice(at..end, other[a..b].iter().copied());
            }
            _ => {}
        }
    }
    v
}

/// Replaces one run of digits (with sign, point and exponent) by an interesting number.
fn replace_number(v: &mut Vec<u8>, rng: &mut impl RngCore) {
    let starts: Vec<usize> = (0..v.len())
        .filter(|&i| v[i].is_ascii_digit() && (i == 0 || !is_number_byte(v[i - 1])))
        .collect();
    if starts.is_empty() {
        return;
    }
    let a = starts[rng.random_range(0..starts.len())];
    let mut b = a;
    while b < v.len() && is_number_byte(v[b]) {
        b += 1;
    }
    let n = NUMBERS[rng.random_range(0..NUMBERS.len())];
    v.splice(a..b, n.bytes());
}

fn is_number_byte(c: u8) -> bool {
    c.is_ascii_digit() || matches!(c, b'.' | b'e' | b'E' | b'-' | b'+')
}
