//! The coordinator's commands: each one's arguments (clap) and what it does with them, calling
//! the library.

pub mod bench;
pub mod eval;
pub mod export;
pub mod record;
pub mod run;
