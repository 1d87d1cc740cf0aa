//! Structure-aware mutation fuzzing of every reader of outside data in the workspace.
//!
//! The principal items are [`Reader`] (one fuzz target per reader), [`Target`] (a reader with its
//! seeds and a scratch folder, ready to execute inputs) and [`input`], which derives the input of
//! execution `index` from the seeds: a pure function of (reader, seed, index), so that a finding
//! can be regenerated from its index alone, even after the process that found it aborted.
//!
//! No coverage feedback is available on the stable toolchain (cargo-fuzz needs nightly), so the
//! inputs come from structure-aware mutations of valid files: bit flips, byte inserts, deletes,
//! duplications and splices, numeric tokens replaced by boundary values (0, -1, 2^31, 2^32, 2^64,
//! 1e308, NaN, inf, …), binary integers overwritten with boundary values, and header fields
//! edited with each format's own keywords ([`Reader::dictionary`]).
//!
//! This library executes inputs and catches panics ([`Target::execute`]); the bounds that need a
//! process of their own (the allocation bound, the hang watchdog, restarts after an abort) live
//! in the `nf-fuzz` binary, which `cargo xtask fuzz` runs.

mod mutate;
mod seeds;
mod target;

pub use crate::mutate::{input, mutate};
pub use crate::target::{Execution, Reader, Target};
