#![doc = include_str!("../README.md")]

mod checkpoint;
mod conv_op;
pub mod dagger;
pub mod ensemble;
pub mod error;
pub mod mlp;
pub mod normalizer;
pub mod student;
pub mod tcn;

pub use dagger::{Dagger, DaggerConfig, EmbeddingMix, PatchMix, RoundStats, SceneRandomization};
pub use ensemble::StudentEnsemble;
pub use error::{PolicyError, Result};
pub use mlp::{Activation, ActorCriticOutput, MlpActorCritic, MlpConfig};
pub use normalizer::RunningNorm;
pub use student::{AugmentedViews, VisionStudent};
pub use tcn::{
    ImitationGrads, StepHistory, StudentOutput, TcnConfig, TcnStudent, imitation_grads,
    imitation_loss,
};
