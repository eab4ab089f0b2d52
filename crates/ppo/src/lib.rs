#![doc = include_str!("../README.md")]

pub mod error;
pub mod fused;
pub mod gae;
pub mod loss;
pub mod policy;
pub mod trainer;

pub use error::{PpoError, Result};
pub use fused::BiasAct;
pub use gae::{explained_variance, gae};
pub use learn_core::{self, BoxSpace, Episode, EpisodeStats, LrSchedule, StepBuffers, VecEnv};
pub use loss::{clipped_surrogate_loss, normalize_advantages, value_loss};
pub use policy::{
    Activation, ActorCritic, MlpPolicy, MlpPolicyConfig, act_deterministic, gaussian_entropy,
    gaussian_log_prob, seeded_linear, seeded_trunk, sorted_vars, trunk_forward,
};
pub use trainer::{Control, IterationLog, Ppo, PpoConfig, clip_grad_norm};
