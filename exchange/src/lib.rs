//! `mate-exchange`: every rule of the trajectory exchange, once, as pure functions free of
//! Zenoh, the forecaster and the simulator. The vehicle (`mate_agent::vehicle`, so the agent
//! process and the in-process run), the evaluation engine, its closed loop, its liars and the
//! benchmarks all call these, so a change to a rule is one change.
//!
//! # Layout
//! - [`delivery`]: whether a reply reaches the ego by its deadline: the radio range, the
//!   link's fate and the answering vehicle's send budget.
//! - [`receipt`]: a reply as the ego takes it in: decoded from the run's encoding, checked
//!   against the query, its entropy widened by the pose uncertainty the fusion knows.
//! - [`choice`]: what the ego does with what it has: the fusion rule with its ε, tolerance and
//!   robust parameters, and a driver's preference for its route among near ties.
//! - [`lie`]: lying peers for measurement: who lies, what each lie sends, a replaying liar's
//!   memory.

pub mod choice;
pub mod delivery;
pub mod lie;
pub mod receipt;

pub use choice::FusionSpec;
pub use delivery::{Delivery, SendQueue};
pub use receipt::{Receipt, Received};
