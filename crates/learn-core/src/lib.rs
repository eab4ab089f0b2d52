#![doc = include_str!("../README.md")]

pub mod env;
pub mod schedule;

pub use env::{BoxSpace, Episode, EpisodeStats, SpaceError, StepBuffers, VecEnv};
pub use schedule::LrSchedule;
