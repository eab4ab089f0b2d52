#![doc = include_str!("../README.md")]

pub mod error;
pub mod mlp;
pub mod normalizer;
pub mod tcn;

pub use error::{PolicyError, Result};
pub use mlp::{Activation, ActorCriticOutput, MlpActorCritic, MlpConfig};
pub use normalizer::RunningNorm;
pub use tcn::{StepHistory, StudentOutput, TcnConfig, TcnStudent, imitation_loss};
