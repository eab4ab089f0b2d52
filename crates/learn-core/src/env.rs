//! The vectorised-environment interface: [`VecEnv`], its [`BoxSpace`]s, the
//! [`StepBuffers`] a step writes and the [`Episode`] statistics it reports.

use serde::{Deserialize, Serialize};

/// A box of `f32` vectors: `low[i] ≤ x[i] ≤ high[i]` (either bound may be
/// infinite), as gymnasium's `Box` space.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BoxSpace {
    /// Lower bound per dimension.
    pub low: Vec<f32>,
    /// Upper bound per dimension.
    pub high: Vec<f32>,
}

/// A malformed [`BoxSpace`].
#[derive(Clone, Debug, PartialEq)]
pub struct SpaceError(pub String);

impl std::fmt::Display for SpaceError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "invalid space: {}", self.0)
    }
}

impl std::error::Error for SpaceError {}

impl BoxSpace {
    /// A space with the given bounds; errors when their lengths differ, a
    /// bound is NaN or `low[i] > high[i]`.
    pub fn new(low: Vec<f32>, high: Vec<f32>) -> Result<Self, SpaceError> {
        if low.len() != high.len() {
            return Err(SpaceError(format!(
                "low has {} values, high {}",
                low.len(),
                high.len()
            )));
        }
        for (i, (l, h)) in low.iter().zip(&high).enumerate() {
            if l.is_nan() || h.is_nan() || l > h {
                return Err(SpaceError(format!("dimension {i}: low {l} > high {h}")));
            }
        }
        Ok(Self { low, high })
    }

    /// `dim` dimensions, each within `[low, high]` (`low ≤ high`, not NaN).
    pub fn uniform(dim: usize, low: f32, high: f32) -> Self {
        Self {
            low: vec![low; dim],
            high: vec![high; dim],
        }
    }

    /// `dim` unbounded dimensions.
    pub fn unbounded(dim: usize) -> Self {
        Self::uniform(dim, f32::NEG_INFINITY, f32::INFINITY)
    }

    /// Number of dimensions.
    pub fn dim(&self) -> usize {
        self.low.len()
    }

    /// Clamps a batch `[B × dim]` into the box in place.
    pub fn clamp(&self, batch: &mut [f32]) {
        let d = self.dim().max(1);
        for row in batch.chunks_mut(d) {
            for (k, x) in row.iter_mut().enumerate() {
                *x = x.clamp(self.low[k], self.high[k]);
            }
        }
    }
}

/// What every finished episode reports: the env it ran in, its
/// undiscounted return and its length. An environment reports its own
/// type, which may carry more (`race_env::EpisodeStats` adds gates, laps and
/// how the episode ended); [`EpisodeStats`] is the plain one.
pub trait Episode: Clone + std::fmt::Debug + Send {
    /// Index of the env the episode ran in.
    fn env(&self) -> usize;
    /// Undiscounted return.
    fn ret(&self) -> f32;
    /// Length in steps.
    fn length(&self) -> u32;
    /// Names of the environment-specific numbers [`Episode::summarize`]
    /// returns for a batch of episodes (columns of a training log).
    fn summary_columns() -> &'static [&'static str] {
        &[]
    }
    /// Environment-specific summary of a batch of finished episodes, one
    /// number per [`Episode::summary_columns`] entry (e.g. a success rate).
    fn summarize(episodes: &[Self]) -> Vec<f64> {
        let _ = episodes;
        Vec::new()
    }
}

/// The plain episode statistics: env, return, length.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeStats {
    /// Index of the env it ran in.
    pub env: usize,
    /// Undiscounted return.
    pub ret: f32,
    /// Length in steps.
    pub length: u32,
}

impl Episode for EpisodeStats {
    fn env(&self) -> usize {
        self.env
    }
    fn ret(&self) -> f32 {
        self.ret
    }
    fn length(&self) -> u32 {
        self.length
    }
}

/// Buffers that [`VecEnv::step`] writes, preallocated by
/// [`StepBuffers::new`]; `E` is the environment's episode type.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StepBuffers<E = EpisodeStats> {
    /// Observations after the step (of the next episode for envs that were
    /// reset), `[n × obs_dim]`.
    pub obs: Vec<f32>,
    /// Rewards, `[n]`.
    pub rewards: Vec<f32>,
    /// The episode ended in a terminal state (a crash, the goal), `[n]`:
    /// nothing follows it, so its return is never bootstrapped.
    pub terminated: Vec<bool>,
    /// The episode was cut (a time limit), `[n]`: a learner bootstraps it
    /// from the value of `final_obs`, unless `terminated` is set too. Both
    /// may be set at once (the limit fell on a terminal step); terminated
    /// wins.
    pub truncated: Vec<bool>,
    /// For envs whose episode ended: its last observation (the env has
    /// already reset and `obs` holds the next episode's first), `[n ×
    /// obs_dim]`; stale elsewhere.
    pub final_obs: Vec<f32>,
    /// Episodes that ended in this step.
    pub episodes: Vec<E>,
}

impl<E> StepBuffers<E> {
    /// Buffers for `n` envs with observations of `obs_dim` floats.
    pub fn new(n: usize, obs_dim: usize) -> Self {
        Self {
            obs: vec![0.0; n * obs_dim],
            rewards: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            final_obs: vec![0.0; n * obs_dim],
            episodes: Vec::new(),
        }
    }
}

/// A batch of `n` environments stepped together, gym-style with automatic
/// reset: observations and actions are row-major `[n × dim]` `f32`.
pub trait VecEnv {
    /// What a finished episode reports.
    type Episode: Episode;
    /// What can go wrong.
    type Error: std::error::Error + Send + Sync + 'static;
    /// Number of environments.
    fn num_envs(&self) -> usize;
    /// The observation space.
    fn observation_space(&self) -> BoxSpace;
    /// The action space; learners clamp their actions into it.
    fn action_space(&self) -> BoxSpace;
    /// Floats per observation.
    fn obs_dim(&self) -> usize {
        self.observation_space().dim()
    }
    /// Floats per action.
    fn action_dim(&self) -> usize {
        self.action_space().dim()
    }
    /// Resets every env and writes the first observations (`[n × obs_dim]`).
    fn reset(&mut self, obs: &mut [f32]) -> Result<(), Self::Error>;
    /// Steps every env with `actions` (`[n × action_dim]`) and writes `out`;
    /// an env whose episode ended is reset at once, its episode reported in
    /// `out.episodes` (cleared first) and its last observation put in
    /// `out.final_obs`.
    fn step(
        &mut self,
        actions: &[f32],
        out: &mut StepBuffers<Self::Episode>,
    ) -> Result<(), Self::Error>;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spaces_check_their_bounds_and_clamp() {
        assert!(BoxSpace::new(vec![0.0], vec![1.0, 2.0]).is_err());
        assert!(BoxSpace::new(vec![1.0], vec![0.0]).is_err());
        assert!(BoxSpace::new(vec![f32::NAN], vec![0.0]).is_err());
        let s = BoxSpace::new(vec![-2.0, 0.0], vec![2.0, 1.0]).expect("valid");
        let mut b = [-3.0, 0.5, 1.0, 7.0];
        s.clamp(&mut b);
        assert_eq!(b, [-2.0, 0.5, 1.0, 1.0]);
        assert_eq!(BoxSpace::unbounded(3).dim(), 3);
    }
}
