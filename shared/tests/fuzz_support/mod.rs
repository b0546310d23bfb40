//! What the stable fuzz tests of every crate share: hostile inputs (random bytes, mutations of a valid document)
//! as proptest strategies, the check every parser must pass, and a per-thread allocation meter.
//!
//! `shared/tests/fuzz.rs`, `server/pipeline/tests/fuzz.rs` and `client/tests/fuzz_assets.rs` include this file
//! with `#[path]`, so the three test binaries mutate and judge inputs the same way.

#![allow(dead_code, unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::fmt::Display;

use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

/// Longest error message a parser may return (chars): long enough for the detail and the hint, short enough
/// that an attacker cannot fill a log or a response body with their own bytes.
pub(crate) const MAX_MESSAGE_CHARS: usize = 2000;

/// The fixed seed of every fuzz test, so CI runs the same cases every time.
const SEED: u64 = 0x6a7e_5c1d_0017;

/// A proptest configuration with `cases` cases and the fixed seed; failures are stored as regression files
/// (`proptest-regressions/` beside the test file) and replayed first on the next run.
pub(crate) fn config(cases: u32) -> Config {
    Config { cases, rng_seed: RngSeed::Fixed(SEED), max_shrink_iters: 2048, ..Config::default() }
}

/// Checks what a parser returned for hostile input: `Ok`, or an error whose message is not empty and at most
/// [`MAX_MESSAGE_CHARS`] long. Returns the message of an error, for assertions on it.
pub(crate) fn check_outcome<T, E: Display>(parser: &str, result: Result<T, E>) -> Option<String> {
    match result {
        Ok(_) => None,
        Err(e) => {
            let message = e.to_string();
            let n_chars = message.chars().count();
            assert!(!message.trim().is_empty(), "{parser}: empty error message");
            assert!(n_chars <= MAX_MESSAGE_CHARS, "{parser}: error message of {n_chars} chars: {:.300}...", message);
            Some(message)
        }
    }
}

/// Writes `bytes` as the seed `name` of the cargo-fuzz target `target` when `GAZESKIN_FUZZ_SEEDS` names a
/// folder (`fuzz/README.md`: the seeds are the valid documents these tests mutate).
pub(crate) fn write_seed(target: &str, name: &str, bytes: &[u8]) {
    if let Some(dir) = std::env::var_os("GAZESKIN_FUZZ_SEEDS") {
        let dir = std::path::Path::new(&dir).join(target);
        std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("cannot create {}: {e}", dir.display()));
        std::fs::write(dir.join(name), bytes)
            .unwrap_or_else(|e| panic!("cannot write a seed in {}: {e}", dir.display()));
    }
}

// ---------------------------------------------------------------------------------------------------------------
// Allocation meter
// ---------------------------------------------------------------------------------------------------------------

thread_local! {
    /// Largest single allocation (bytes) on this thread since the last [`largest_allocation`] began.
    static LARGEST: Cell<usize> = const { Cell::new(0) };
}

/// The system allocator, remembering per thread the largest block asked for (tests run on several threads).
struct Meter;

// SAFETY: every call is forwarded unchanged to `System`; the thread-local cell is const-initialised, so
// touching it never allocates.
unsafe impl GlobalAlloc for Meter {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        // SAFETY: forwarded with the caller's layout.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        // SAFETY: forwarded with the caller's layout.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note(new_size);
        // SAFETY: forwarded with the caller's pointer, layout and size.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded with the caller's pointer and layout.
        unsafe { System.dealloc(ptr, layout) }
    }
}

fn note(size: usize) {
    // `try_with`: the cell is gone while the thread is being torn down.
    let _ = LARGEST.try_with(|c| c.set(c.get().max(size)));
}

#[global_allocator]
static METER: Meter = Meter;

/// Runs `f` and returns its value and the largest single allocation it made on this thread (bytes).
pub(crate) fn largest_allocation<R>(f: impl FnOnce() -> R) -> (R, usize) {
    let before = LARGEST.with(|c| c.replace(0));
    let value = f();
    let largest = LARGEST.with(|c| c.replace(before.max(c.get())));
    (value, largest)
}

/// Runs a parser on `input` under the allocation meter and checks its outcome ([`check_outcome`]) and that no
/// single allocation exceeded `max_bytes`. Returns the error message, if any.
pub(crate) fn check_parser<T, E: Display>(
    parser: &str,
    input: &[u8],
    max_bytes: usize,
    f: impl FnOnce(&[u8]) -> Result<T, E>,
) -> Option<String> {
    let (result, largest) = largest_allocation(|| f(input));
    assert!(
        largest <= max_bytes,
        "{parser}: a {largest}-byte allocation for a {}-byte input (limit {max_bytes})",
        input.len()
    );
    check_outcome(parser, result)
}

/// The allocation bound for parsers without a configured one: 64 MiB plus 256 bytes per input byte (a parsed
/// document may be a few times larger than its bytes, never thousands of times).
pub(crate) fn default_alloc_limit(input: &[u8]) -> usize {
    (64 << 20) + 256 * input.len()
}

// ---------------------------------------------------------------------------------------------------------------
// Hostile inputs
// ---------------------------------------------------------------------------------------------------------------

/// Byte strings a mutation writes over a position: integer edges in both byte orders, MessagePack markers that
/// declare 4 GiB strings, bins, arrays and maps, and NaN and infinity as MessagePack floats.
const INTERESTING: &[&[u8]] = &[
    &[0x00],
    &[0xff],
    &[0x7f],
    &[0x80],
    &[0xff, 0xff, 0xff, 0xff],
    &[0x7f, 0xff, 0xff, 0xff],
    &[0x00, 0x00, 0x00, 0x80],
    &[0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff],
    &[0xdb, 0xff, 0xff, 0xff, 0xff],
    &[0xc6, 0xff, 0xff, 0xff, 0xff],
    &[0xdd, 0xff, 0xff, 0xff, 0xff],
    &[0xdf, 0xff, 0xff, 0xff, 0xff],
    &[0xce, 0xff, 0xff, 0xff, 0xff],
    &[0xce, 0x40, 0x00, 0x00, 0x00],
    &[0xcf, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff],
    &[0xca, 0x7f, 0xc0, 0x00, 0x00],
    &[0xca, 0x7f, 0x80, 0x00, 0x00],
    &[0xcb, 0x7f, 0xf0, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00],
    &[0x00, 0x00, 0xc0, 0x7f],
    &[0x00, 0x00, 0x80, 0x7f],
    &[0x00, 0x00, 0x80, 0xff],
];

/// Tokens a mutation puts in place of a number of a text document: NaN and infinities in the spellings
/// parsers accept, overflowing floats and integers, negative and fractional counts, and non-numbers.
const TOKENS: &[&str] = &[
    "NaN",
    "nan",
    "inf",
    "-inf",
    "Infinity",
    "1e39",
    "-1e39",
    "1e309",
    "1e-50",
    "-0",
    "-1",
    "0.5",
    "4294967295",
    "4294967296",
    "18446744073709551616",
    "99999999999999999999999999999999",
    "1000000000",
    "0x10",
    "",
    "\"\"",
    "null",
    "[]",
    "{}",
    ",",
    "\n",
    "\"\u{1f600}\"",
];

/// One change to a document. Positions are taken modulo the document's length, so any value applies.
#[derive(Clone, Debug)]
pub(crate) enum Mutation {
    /// Flip one bit.
    FlipBit { at: usize, bit: u8 },
    /// Overwrite one byte.
    SetByte { at: usize, byte: u8 },
    /// Cut the document at a position.
    Truncate { at: usize },
    /// Remove a run of bytes.
    Delete { at: usize, len: usize },
    /// Copy a run of the document to another position (repeats structure: fields, rows, chunks).
    Splice { from: usize, len: usize, to: usize },
    /// Insert bytes.
    Insert { at: usize, bytes: Vec<u8> },
    /// Insert a run of one byte, longer than any error message may be (a name or field an error might quote).
    Repeat { at: usize, byte: u8, len: usize },
    /// Overwrite with one of [`INTERESTING`].
    Interesting { at: usize, which: usize },
    /// Replace the `nth` run of digits (with its sign, point and exponent) with one of [`TOKENS`].
    Token { nth: usize, which: usize },
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<usize>(), 0..8u8).prop_map(|(at, bit)| Mutation::FlipBit { at, bit }),
        (any::<usize>(), any::<u8>()).prop_map(|(at, byte)| Mutation::SetByte { at, byte }),
        any::<usize>().prop_map(|at| Mutation::Truncate { at }),
        (any::<usize>(), 1..64usize).prop_map(|(at, len)| Mutation::Delete { at, len }),
        (any::<usize>(), 1..256usize, any::<usize>()).prop_map(|(from, len, to)| Mutation::Splice { from, len, to }),
        (any::<usize>(), prop::collection::vec(any::<u8>(), 1..16))
            .prop_map(|(at, bytes)| Mutation::Insert { at, bytes }),
        (any::<usize>(), any::<u8>(), 1..6000usize).prop_map(|(at, byte, len)| Mutation::Repeat { at, byte, len }),
        (any::<usize>(), any::<usize>()).prop_map(|(at, which)| Mutation::Interesting { at, which }),
        (any::<usize>(), any::<usize>()).prop_map(|(nth, which)| Mutation::Token { nth, which }),
    ]
}

/// Byte ranges of the numbers of a text: runs of digits with a leading sign and their point and exponent.
fn number_spans(doc: &[u8]) -> Vec<(usize, usize)> {
    let mut spans = Vec::new();
    let mut i = 0;
    while i < doc.len() {
        if doc[i].is_ascii_digit() {
            let start = if i > 0 && doc[i - 1] == b'-' { i - 1 } else { i };
            let mut end = i;
            while end < doc.len() && (doc[end].is_ascii_digit() || matches!(doc[end], b'.' | b'e' | b'E' | b'+' | b'-'))
            {
                end += 1;
            }
            spans.push((start, end));
            i = end;
        } else {
            i += 1;
        }
    }
    spans
}

/// Applies `mutations` in order to a copy of `doc`.
pub(crate) fn apply(doc: &[u8], mutations: &[Mutation]) -> Vec<u8> {
    let mut d = doc.to_vec();
    for m in mutations {
        let pos = |at: usize, len: usize| if len == 0 { 0 } else { at % len };
        match m {
            Mutation::FlipBit { at, bit } if !d.is_empty() => {
                let i = pos(*at, d.len());
                d[i] ^= 1 << bit;
            }
            Mutation::SetByte { at, byte } if !d.is_empty() => {
                let i = pos(*at, d.len());
                d[i] = *byte;
            }
            Mutation::Truncate { at } => d.truncate(pos(*at, d.len() + 1)),
            Mutation::Delete { at, len } => {
                let start = pos(*at, d.len() + 1);
                let end = (start + len).min(d.len());
                d.drain(start..end);
            }
            Mutation::Splice { from, len, to } if !d.is_empty() => {
                let start = pos(*from, d.len());
                let piece = d[start..(start + len).min(d.len())].to_vec();
                let to = pos(*to, d.len() + 1);
                d.splice(to..to, piece);
            }
            Mutation::Insert { at, bytes } => {
                let at = pos(*at, d.len() + 1);
                d.splice(at..at, bytes.iter().copied());
            }
            Mutation::Repeat { at, byte, len } => {
                let at = pos(*at, d.len() + 1);
                d.splice(at..at, std::iter::repeat_n(*byte, *len));
            }
            Mutation::Interesting { at, which } => {
                let value = INTERESTING[which % INTERESTING.len()];
                let at = pos(*at, d.len() + 1);
                let end = (at + value.len()).min(d.len());
                d.splice(at..end, value.iter().copied());
            }
            Mutation::Token { nth, which } => {
                let spans = number_spans(&d);
                if let Some(&(start, end)) = spans.get(pos(*nth, spans.len())) {
                    d.splice(start..end, TOKENS[which % TOKENS.len()].bytes());
                }
            }
            _ => {}
        }
    }
    d
}

/// Mutations of `seed`: one to seven changes from [`Mutation`].
pub(crate) fn mutated(seed: Vec<u8>) -> impl Strategy<Value = Vec<u8>> {
    prop::collection::vec(mutation(), 1..8).prop_map(move |m| apply(&seed, &m))
}

/// Random bytes, up to 2 KiB.
pub(crate) fn random_bytes() -> impl Strategy<Value = Vec<u8>> {
    prop::collection::vec(any::<u8>(), 0..2048)
}

/// Random printable text with the separators of CSV, JSON and OBJ, up to about 1 KiB.
pub(crate) fn random_text() -> impl Strategy<Value = Vec<u8>> {
    "[ -~\t\n]{0,1024}".prop_map(String::into_bytes)
}

/// Hostile inputs for a parser with valid document `seed`: mostly its mutations, some random bytes and text.
pub(crate) fn hostile(seed: Vec<u8>) -> impl Strategy<Value = Vec<u8>> {
    prop_oneof![6 => mutated(seed), 1 => random_bytes(), 1 => random_text()]
}
