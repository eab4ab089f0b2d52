#![doc = include_str!("../README.md")]

pub mod env;
pub mod schedule;
pub mod slices;

pub use env::{BoxSpace, Episode, EpisodeStats, SpaceError, StepBuffers, VecEnv};
pub use schedule::LrSchedule;
pub use slices::even_slices;
