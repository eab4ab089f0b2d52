//! # vision-racing
//!
//! The umbrella package of the workspace: it holds the user-facing programs
//! in `examples/` and the end-to-end tests in `tests/`, and this small
//! library of helpers they share (plots, command-line flags, result files).
//! The reusable pieces live in the crates: [`quad_dynamics`] (physics) and,
//! as they land, `gate-render`, `race-env`, `byol-encoder`, `policy-tcn` and
//! `ppo`.

pub mod cli;
pub mod plot;

pub use quad_dynamics;
