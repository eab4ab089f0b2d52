//! The [`Policy`] trait: anything that maps a batch of observations to
//! normalised actions.

use gate_render::ImageBatch;
use quad_dynamics::QuadState;

use crate::error::Result;

/// Ground truth about one env, for scripted controllers (the baseline). A
/// learned student must not read it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Privileged {
    /// The true simulator state.
    pub state: QuadState,
    /// Index of the target gate.
    pub target_gate: usize,
    /// Gates passed in this episode.
    pub gates_passed: usize,
    /// Time since the episode started (s).
    pub time_s: f64,
}

/// What a policy sees for a batch of `n` envs.
#[derive(Clone, Copy, Debug)]
pub struct PolicyInput<'a> {
    /// Number of envs.
    pub n: usize,
    /// Teacher observations, `[n × TEACHER_OBS_DIM]`.
    pub teacher_obs: &'a [f32],
    /// Student states s̄, `[n × STUDENT_STATE_DIM]`.
    pub student_state: &'a [f32],
    /// Camera images `[n, H, W, 3]`, when the policy asked for them.
    pub images: Option<&'a ImageBatch>,
    /// Ground truth, for scripted controllers only.
    pub privileged: &'a [Privileged],
}

/// A batched policy. `act` writes `[n × 4]` normalised actions.
pub trait Policy {
    /// A name for reports.
    fn name(&self) -> String;
    /// Whether `act` needs camera images (the evaluation renders them only
    /// then).
    fn needs_images(&self) -> bool {
        false
    }
    /// Actions for every env of the batch.
    fn act(&mut self, input: &PolicyInput<'_>, actions: &mut [f32]) -> Result<()>;
    /// Env `env` started a new episode (clear its memory, if any).
    fn reset(&mut self, env: usize) {
        let _ = env;
    }
}
