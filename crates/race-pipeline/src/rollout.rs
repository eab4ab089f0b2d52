//! Viewpoints along flights of the shipped teacher (or the baseline), for
//! rendering datasets and reports.

use anyhow::{Result, bail};
use gate_render::{Pose, RenderSettings};
use policy_tcn::MlpActorCritic;
use race_env::{
    ACTION_DIM, BaselinePolicy, ClosedLoop, EnvConfig, Policy, PolicyInput, RaceError, RaceVecEnv,
    Track, VecEnv,
};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

/// The pilot of a [`PoseSampler`]: the teacher (the baseline controller
/// when there is none) with per-episode Gaussian action noise, as a
/// [`Policy`] so the evaluation's closed loop ([`ClosedLoop`]) flies it.
struct NoisyPilot {
    teacher: Option<MlpActorCritic>,
    baseline: BaselinePolicy,
    /// The action-noise stds an episode draws from.
    levels: Vec<f32>,
    /// Each env's action-noise std of its current episode.
    noise: Vec<f32>,
    rng: SmallRng,
}

impl Policy for NoisyPilot {
    fn name(&self) -> String {
        match self.teacher {
            Some(_) => "noisy teacher".into(),
            None => "noisy baseline".into(),
        }
    }

    fn act(&mut self, input: &PolicyInput<'_>, actions: &mut [f32]) -> race_env::Result<()> {
        match self.teacher.as_mut() {
            Some(t) => t.act(input, actions)?,
            None => self.baseline.act(input, actions)?,
        }
        for (i, a) in actions.chunks_mut(ACTION_DIM).enumerate() {
            if self.noise[i] > 0.0 {
                let d = Normal::new(0.0, self.noise[i]).map_err(|e| RaceError::Policy {
                    policy: "noisy pilot".into(),
                    message: format!("action noise std {}: {e}", self.noise[i]),
                })?;
                for v in a.iter_mut() {
                    *v = (*v + d.sample(&mut self.rng)).clamp(-1.0, 1.0);
                }
            }
        }
        Ok(())
    }

    /// A new episode of `env`: a new noise level (and a fresh baseline).
    fn reset(&mut self, env: usize) {
        self.noise[env] = self.levels[self.rng.random_range(0..self.levels.len())];
        if self.teacher.is_none() {
            self.baseline.reset(env);
        }
    }
}

/// A batch of envs flown by the shipped teacher `models/teacher-<track>`
/// (the baseline controller when there is none), with per-episode
/// Gaussian action noise drawn from `noise_levels`, through the
/// evaluation's closed loop ([`ClosedLoop`]); a finished episode restarts.
pub struct PoseSampler {
    env: RaceVecEnv,
    pilot: NoisyPilot,
    lp: ClosedLoop,
    /// The closed loop's `done` flags: none (finished envs restart here).
    none_done: Vec<bool>,
    /// Which policy flies ("teacher models/…" or "baseline …").
    pub source: String,
}

impl PoseSampler {
    /// `n` envs on `track` flown by the teacher at `teacher` (the baseline
    /// controller when `None`); `along_track_prob` of the episodes start
    /// spread along the track (the rest at the start, jittered by 0.1 m).
    /// A noise level that is negative or not finite is an error.
    pub fn new(
        track: &Track,
        teacher: Option<&std::path::Path>,
        n: usize,
        seed: u64,
        along_track_prob: f32,
        noise_levels: &[f32],
    ) -> Result<Self> {
        if let Some(bad) = noise_levels.iter().find(|v| !(v.is_finite() && **v >= 0.0)) {
            bail!("action-noise level {bad}: must be finite and >= 0");
        }
        let (teacher, source) = match teacher {
            Some(p) => (
                Some(crate::models::load_teacher(p)?),
                format!("teacher {}", p.display()),
            ),
            None => (None, "baseline controller".to_string()),
        };
        let mut cfg = EnvConfig::for_track(track.clone());
        cfg.init.along_track_prob = along_track_prob;
        cfg.max_episode_s = 20.0;
        let baseline = BaselinePolicy::new(track, &cfg.airframe, Default::default())?;
        let mut env = RaceVecEnv::new(cfg, n, seed)?;
        let mut obs = vec![0.0; n * env.obs_dim()];
        env.reset(&mut obs)?;
        let levels = if noise_levels.is_empty() {
            vec![0.0]
        } else {
            noise_levels.to_vec()
        };
        let mut rng = SmallRng::seed_from_u64(seed ^ 0x5A17);
        let noise = (0..n)
            .map(|_| levels[rng.random_range(0..levels.len())])
            .collect();
        Ok(Self {
            env,
            pilot: NoisyPilot {
                teacher,
                baseline,
                levels,
                noise,
                rng,
            },
            lp: ClosedLoop::new(n),
            none_done: vec![false; n],
            source,
        })
    }

    /// The envs.
    pub fn env(&self) -> &RaceVecEnv {
        &self.env
    }

    /// Current body poses of every env.
    pub fn poses(&self) -> Vec<Pose> {
        self.env.body_poses()
    }

    /// One control step of every env (a finished episode restarts, with a
    /// new noise level); returns which envs ended an episode in it.
    pub fn step(&mut self) -> Result<Vec<bool>> {
        let ends = self.lp.step(
            &mut self.env,
            &mut self.pilot,
            None,
            &RenderSettings::default(),
            &self.none_done,
        )?;
        let ended: Vec<bool> = ends.iter().map(Option::is_some).collect();
        for i in (0..ended.len()).filter(|&i| ended[i]) {
            self.env.reset_env(i);
            self.pilot.reset(i);
        }
        Ok(ended)
    }
}

/// Body poses of one noise-free flight from the start (jittered by the
/// env's default 0.1 m), flown by `teacher` (the baseline controller when
/// `None`), until the first episode ends or `max_steps`: the frames of a lap.
pub fn lap_poses(
    track: &Track,
    teacher: Option<&std::path::Path>,
    max_steps: usize,
) -> Result<Vec<Pose>> {
    let mut s = PoseSampler::new(track, teacher, 1, 0, 0.0, &[0.0])?;
    let mut poses = vec![s.poses()[0]];
    for _ in 0..max_steps {
        if s.step()?[0] {
            break;
        }
        poses.push(s.poses()[0]);
    }
    Ok(poses)
}
