//! The mutator: each input is a pool entry (a seed, or an earlier input the decoder accepted)
//! under 1 to 8 stacked mutations, or now and then pure random bytes. Mutations are the
//! classic ones (bit flips, byte insert, delete, overwrite, truncation, splicing) plus the
//! ones that reach a decoder's limits: big integers as fixed-width and as postcard varints
//! (length prefixes that lie), and, for text, numbers swapped for extreme ones and tokens of
//! the syntax.

use rand::{Rng, RngCore};
use rand_chacha::ChaCha8Rng;

/// Integers at the edges of the widths a decoder reads.
const EDGES: [u64; 16] = [
    0,
    1,
    0x7f,
    0x80,
    0xff,
    0x7fff,
    0xffff,
    0x1_0000,
    0x7fff_ffff,
    0xffff_ffff,
    0x1_0000_0000,
    1 << 53,
    0x7fff_ffff_ffff_ffff,
    0x8000_0000_0000_0000,
    u64::MAX,
    1 << 20,
];

/// Numbers a text decoder should refuse or bound: overflow, non-finite, negative, huge.
const NUMBERS: [&str; 20] = [
    "0",
    "-1",
    "-0",
    "1e308",
    "-1e308",
    "1e400",
    "1e-400",
    ".nan",
    ".inf",
    "-.inf",
    "NaN",
    "4294967296",
    "9223372036854775807",
    "9223372036854775808",
    "18446744073709551615",
    "18446744073709551616",
    "340282366920938463463374607431768211456",
    "0x7fffffff",
    "1000000",
    "10001",
];

/// Pieces of YAML and JSON syntax.
const TOKENS: [&str; 34] = [
    ": ",
    "- ",
    "\n",
    "\n  ",
    "  ",
    "[",
    "]",
    "{",
    "}",
    ",",
    "\"",
    "'",
    "#",
    "&a ",
    "*a",
    "<<: *a",
    "!!str ",
    "!box ",
    "~",
    "null",
    "true",
    "? ",
    "|\n",
    "---\n",
    "...\n",
    "\\u0000",
    "[[0, 0, 0]]",
    "{}",
    "[]",
    "count: ",
    "n_com: ",
    "columns: ",
    "communicating: ",
    "size: ",
];

/// Inputs are cut to this length: longer than the largest seed (an observation, 9.3 kB; the
/// largest shipped scenario) by enough to let insertions grow it.
pub const MAX_LEN: usize = 64 * 1024;

pub struct Mutator {
    rng: ChaCha8Rng,
    text: bool,
}

impl Mutator {
    pub fn new(rng: ChaCha8Rng, text: bool) -> Self {
        Self { rng, text }
    }

    /// The next input, from `pool` (not empty).
    pub fn next(&mut self, pool: &[Vec<u8>]) -> Vec<u8> {
        if pool.is_empty() || self.rng.random_ratio(1, 32) {
            let len = self.rng.random_range(0..=512);
            let mut data = vec![0u8; len];
            self.rng.fill_bytes(&mut data);
            return data;
        }
        let mut data = pool[self.rng.random_range(..pool.len())].clone();
        // Text breaks under many mutations at once: there, 1 or 2 keep most of the file valid,
        // so a mutation reaches validation rather than the parser's first error.
        let depth = if self.text { 2 } else { 4 };
        for _ in 0..1 << self.rng.random_range(0..depth) {
            self.mutate(&mut data, pool);
        }
        data.truncate(MAX_LEN);
        data
    }

    fn pos(&mut self, data: &[u8]) -> usize {
        self.rng.random_range(0..=data.len())
    }

    /// Half the time within the first 64 bytes, where a message's header and first length
    /// prefix are.
    fn header_pos(&mut self, data: &[u8]) -> usize {
        if self.rng.random() {
            self.rng.random_range(0..=data.len().min(64))
        } else {
            self.pos(data)
        }
    }

    fn mutate(&mut self, data: &mut Vec<u8>, pool: &[Vec<u8>]) {
        let kinds = if self.text { 13 } else { 11 };
        match self.rng.random_range(0..kinds) {
            0 if !data.is_empty() => {
                let i = self.rng.random_range(..data.len());
                data[i] ^= 1 << self.rng.random_range(0..8);
            }
            1 if !data.is_empty() => {
                let i = self.rng.random_range(..data.len());
                data[i] = self.rng.random();
            }
            2 => {
                let i = self.pos(data);
                let n = self.rng.random_range(1..=8);
                let bytes: Vec<u8> = (0..n).map(|_| self.rng.random()).collect();
                data.splice(i..i, bytes);
            }
            3 if !data.is_empty() => {
                let i = self.rng.random_range(..data.len());
                let n = self.rng.random_range(1..=16).min(data.len() - i);
                data.drain(i..i + n);
            }
            4 if !data.is_empty() => {
                // Copy a run of the input over another place of it (repeated structure).
                let from = self.rng.random_range(..data.len());
                let n = self.rng.random_range(1..=32).min(data.len() - from);
                let run = data[from..from + n].to_vec();
                let to = self.pos(data);
                if self.rng.random() {
                    data.splice(to..to, run);
                } else {
                    let end = (to + n).min(data.len());
                    data.splice(to..end, run);
                }
            }
            5 => {
                let n = self.pos(data);
                data.truncate(n);
            }
            6 => {
                // Splice: a prefix of this input and a suffix of another.
                let other = &pool[self.rng.random_range(..pool.len())];
                let (i, j) = (self.pos(data), self.rng.random_range(0..=other.len()));
                data.truncate(i);
                data.extend_from_slice(&other[j..]);
            }
            7 if !data.is_empty() => {
                // A fixed-width edge integer, little-endian, over the input.
                let v = EDGES[self.rng.random_range(..EDGES.len())];
                let width = [1, 2, 4, 8][self.rng.random_range(0..4)];
                let i = self.header_pos(data).min(data.len() - 1);
                for (k, b) in v.to_le_bytes().into_iter().take(width).enumerate() {
                    if let Some(d) = data.get_mut(i + k) {
                        *d = b;
                    }
                }
            }
            8 => {
                // An edge integer as a postcard varint, inserted or written over a varint:
                // the length prefix of a sequence that is not there.
                let v = varint(EDGES[self.rng.random_range(..EDGES.len())]);
                let i = self.header_pos(data);
                if self.rng.random() {
                    data.splice(i..i, v);
                } else {
                    let end = varint_end(data, i);
                    data.splice(i..end, v);
                }
            }
            9 if !data.is_empty() => {
                let i = self.rng.random_range(..data.len());
                let d: i8 = self.rng.random_range(-16..=16);
                data[i] = data[i].wrapping_add_signed(d);
            }
            10 if !data.is_empty() => {
                // A repeated byte run (long runs, compressible bodies).
                let i = self.pos(data);
                let n = self.rng.random_range(1..=256);
                let b = data[self.rng.random_range(..data.len())];
                data.splice(i..i, std::iter::repeat_n(b, n));
            }
            11 => self.replace_number(data),
            12 => {
                let t = TOKENS[self.rng.random_range(..TOKENS.len())].as_bytes();
                let i = self.pos(data);
                data.splice(i..i, t.iter().copied());
            }
            _ => {}
        }
    }

    /// Text: a run of digits (or, if there is none, a random place) becomes an extreme number.
    fn replace_number(&mut self, data: &mut Vec<u8>) {
        // Half the time an edge integer in decimal: the text form of a lying length.
        let n = if self.rng.random() {
            EDGES[self.rng.random_range(..EDGES.len())]
                .to_string()
                .into_bytes()
        } else {
            NUMBERS[self.rng.random_range(..NUMBERS.len())]
                .as_bytes()
                .to_vec()
        };
        let digits: Vec<usize> = (0..data.len())
            .filter(|&i| data[i].is_ascii_digit() && (i == 0 || !data[i - 1].is_ascii_digit()))
            .collect();
        if digits.is_empty() {
            let i = self.pos(data);
            data.splice(i..i, n);
            return;
        }
        let start = digits[self.rng.random_range(..digits.len())];
        let is_number = |b: &u8| b.is_ascii_digit() || *b == b'.' || *b == b'e';
        let len = data[start..].iter().take_while(|b| is_number(b)).count();
        data.splice(start..start + len, n);
    }
}

/// LEB128, as postcard writes lengths and integers.
pub fn varint(mut v: u64) -> Vec<u8> {
    let mut out = Vec::with_capacity(10);
    loop {
        let b = (v & 0x7f) as u8;
        v >>= 7;
        if v == 0 {
            out.push(b);
            return out;
        }
        out.push(b | 0x80);
    }
}

/// Where a varint starting at `i` ends (at most 10 bytes, or the input's end).
fn varint_end(data: &[u8], i: usize) -> usize {
    let mut end = i;
    while end < data.len() && end - i < 10 {
        end += 1;
        if data[end - 1] & 0x80 == 0 {
            break;
        }
    }
    end
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn varints_are_postcards() {
        assert_eq!(varint(0), [0]);
        assert_eq!(varint(300), [0xac, 0x02]);
        assert_eq!(varint(u64::MAX).len(), 10);
        assert_eq!(varint_end(&[0xac, 0x02, 7], 0), 2);
    }

    #[test]
    fn the_same_seed_mutates_alike() {
        let pool = vec![b"count: 3\nname: x\n".to_vec(), vec![1, 2, 3, 4]];
        let run = |seed| {
            let mut m = Mutator::new(ChaCha8Rng::seed_from_u64(seed), true);
            (0..200).map(|_| m.next(&pool)).collect::<Vec<_>>()
        };
        assert_eq!(run(7), run(7));
        assert_ne!(run(7), run(8));
        assert!(run(7).iter().all(|d| d.len() <= MAX_LEN));
    }
}
