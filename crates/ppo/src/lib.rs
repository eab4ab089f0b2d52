#![doc = include_str!("../README.md")]

pub mod error;
pub mod gae;
pub mod trainer;

pub use error::{PpoError, Result};
pub use gae::{clipped_surrogate_loss, explained_variance, gae};
pub use trainer::{Control, IterationLog, LrSchedule, Ppo, PpoConfig, clip_grad_norm};
