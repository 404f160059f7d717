//! Fuzzing of every decoder of untrusted input (issue #19): each wire message, each reply
//! encoding, the scenario YAML and gt.json, under a seeded mutation fuzzer on stable Rust
//! with a counting allocator. `fuzz/README.md` has the commands and the figures' file.
//!
//! # Layout
//! - [`targets`]: one target per decoder, `Decoder::check(&[u8])`, decoding arbitrary bytes
//!   and checking a property of what it accepts (the same functions the libFuzzer targets of
//!   `fuzz/libfuzzer/` call).
//! - [`corpus`]: the seeds, valid encodings built from realistic values and the shipped files.
//! - [`mutate`]: the mutator.
//! - [`alloc`]: the counting global allocator and [`alloc::measure`].
//! - [`campaign`]: one decoder's run (panics caught, inputs saved, allocation bounded).
//! - [`report`]: the table, as text and as Markdown.

pub mod alloc;
pub mod campaign;
pub mod corpus;
pub mod mutate;
pub mod report;
pub mod targets;

pub use campaign::{Config, Report, allocation_bound, run};
pub use targets::{Decoder, Verdict};
