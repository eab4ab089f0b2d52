//! # race-pipeline
//!
//! The top layer of the workspace: the drone-racing pipeline as a library.
//! The programs in the repository's `examples/` are thin front-ends over it.
//!
//! - [`registry`]: the shipped models (`models/index.toml`), resolved
//!   relative to the index file, never the working directory;
//! - [`recipe`]: every training setting as a TOML file
//!   (`configs/recipes/*.toml`) with flag overrides;
//! - [`card`]: the typed model card written into every checkpoint;
//! - [`train`]: the PPO teacher, the encoder's dataset and training, the
//!   DAgger student;
//! - [`tables`]: the paper's evaluation grid (Tables I–III, drift);
//!   [`encoder_report`], [`probe`]: the encoder and student analyses;
//!   [`occlusion`]: how the tables' distractor placements cover the gates;
//!   [`sensitivity`]: how far a disturbance moves the student's action,
//!   step by step along its clean flight; [`attribution`]: which of a
//!   placement's distractors move it;
//!   [`compare`]: two arms of students (one per seed) compared on their
//!   tables, with a permutation test;
//! - [`race`], [`models`], [`flight`], [`plot`], [`optimal`]: loading and
//!   flying policies, GIFs, plots, the minimum-time reference.
//!
//! The reusable pieces live in the crates below: `quad-dynamics`
//! (physics), `gate-render` (camera), `race-env` (tracks, rules,
//! evaluation), `byol-encoder` (image encoder), `policy-tcn` (networks),
//! `ppo`, `race-planner` (time-optimal laps).

pub mod attribution;
pub mod card;
pub mod cli;
pub mod compare;
pub mod encoder_report;
pub mod flight;

/// The global allocator for the examples. candle allocates a fresh buffer
/// for every tensor op; with glibc's malloc, large buffers are mmapped and
/// unmapped each time, and the resulting TLB shootdowns cost 3× in PPO
/// update throughput on this 2-core machine. mimalloc reuses them.
pub type ExampleAllocator = mimalloc::MiMalloc;
pub mod maneuver;
pub mod manifest;
pub mod models;
pub mod occlusion;
pub mod optimal;
pub mod plot;
pub mod probe;
pub mod race;
pub mod recipe;
pub mod registry;
pub mod rollout;
pub mod sensitivity;
pub mod tables;
pub mod train;

pub use quad_dynamics;
