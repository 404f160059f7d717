//! `mate-coordinator`: runs a MATE experiment from one scenario file — the distributed run
//! (a Zenoh router, `sim-server serve` and one `agent run` process per communicating vehicle,
//! for each n_com of the sweep) or the same pipeline in one process without Zenoh — and turns
//! what they measured into the paper-style table and `summary.json`.
//!
//! # Layout
//! - [`run`]: `coordinator run`, the sweep distributed or in-process, into `summary.json`.
//! - [`summary`]: per-n_com figures (`summary.json` schema) and the printed table.
//! - [`launch`]: one n_com distributed: child processes, start-up, stopping, cleanup, reports.
//! - `coordinator eval` and `coordinator explain` are the `mate-eval` crate's, as is the
//!   in-process reference run (`mate_eval::reference`) that `run --in-process` uses.
//! - [`bench`]: `coordinator bench-exchange`, query → fused ranking latency and bytes per reply
//!   over real Zenoh sessions.
//! - [`router`]: `coordinator router`, the Zenoh router of a run on several hosts (no zenohd).
//! - [`scale`]: `coordinator bench-scale`, one family at several fleet sizes, per-agent costs.
//! - [`clock`]: `coordinator bench-clock`, lockstep against frames on the wall clock at several
//!   real-time factors.

pub mod bench;
pub mod clock;
pub mod flood;
pub mod launch;
pub mod router;
pub mod run;
pub mod scale;
pub mod summary;

pub use summary::{ConfigSummary, Summary};
