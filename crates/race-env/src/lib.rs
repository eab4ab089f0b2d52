#![doc = include_str!("../README.md")]

/// The math types of this crate's API (`Vec3`, `Quat`, …), re-exported so a
/// project need not depend on the same `glam` version to use them.
pub use glam;

pub mod baseline;
pub mod collision;
pub mod env;
pub mod error;
pub mod eval;
pub mod policy;
pub mod track;

pub use baseline::{BaselineConfig, BaselinePolicy};
pub use collision::{StepJudgement, judge_segment};
pub use env::{
    ACTION_DIM, ActionMapping, Disturbances, EnvConfig, EpisodeEnd, EpisodeStats, InitConfig,
    ObsKind, ProgressMode, RaceVecEnv, RewardConfig, RewardTerms, STUDENT_LAYOUT,
    STUDENT_STATE_DIM, StepBuffers, TEACHER_LAYOUT, TEACHER_OBS_DIM, student_slice, teacher_slice,
};
pub use error::{RaceError, Result};
pub use eval::{
    ClosedLoop, DisturbanceReport, EvalConfig, EvalReport, Failure, evaluate, wilson_interval,
};
#[cfg(feature = "render")]
pub use eval::{evaluate_in_scene, evaluate_with_renderer};
pub use learn_core::{self, BoxSpace, VecEnv};
pub use policy::{Policy, PolicyInput, Privileged};
pub use track::{DRONE_RADIUS_M, Gate, StartPose, Track, WorldBox};
