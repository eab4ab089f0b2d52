//! # race-pipeline
//!
//! The umbrella package of the workspace: it holds the user-facing programs
//! in `examples/` and the end-to-end tests in `tests/`, and this small
//! library of helpers they share (plots, command-line flags, result files).
//! The reusable pieces live in the crates: `quad-dynamics` (physics),
//! `gate-render` (camera), `race-env` (tracks, rules, evaluation),
//! `byol-encoder` (image encoder), `policy-tcn` (networks) and `ppo`.

pub mod card;
pub mod cli;
pub mod encoder_report;
pub mod flight;

/// The global allocator for the examples. candle allocates a fresh buffer
/// for every tensor op; with glibc's malloc, large buffers are mmapped and
/// unmapped each time, and the resulting TLB shootdowns cost 3× in PPO
/// update throughput on this 2-core machine. mimalloc reuses them.
pub type ExampleAllocator = mimalloc::MiMalloc;
pub mod manifest;
pub mod models;
pub mod optimal;
pub mod plot;
pub mod probe;
pub mod race;
pub mod recipe;
pub mod registry;
pub mod rollout;
pub mod tables;
pub mod train;

pub use quad_dynamics;
