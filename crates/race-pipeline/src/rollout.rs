//! Viewpoints along flights of the shipped teacher (or the baseline), for
//! rendering datasets and reports.

use anyhow::{Context, Result};
use gate_render::Pose;
use policy_tcn::MlpActorCritic;
use race_env::{
    ACTION_DIM, BaselinePolicy, EnvConfig, Policy, PolicyInput, Privileged, RaceVecEnv,
    STUDENT_STATE_DIM, StepBuffers, Track, VecEnv,
};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

/// A batch of envs flown by the shipped teacher `models/teacher-<track>`
/// (the baseline controller when there is none), with per-episode
/// Gaussian action noise drawn from `noise_levels`.
pub struct PoseSampler {
    env: RaceVecEnv,
    teacher: Option<MlpActorCritic>,
    baseline: BaselinePolicy,
    noise_levels: Vec<f32>,
    noise: Vec<f32>,
    obs: Vec<f32>,
    buf: StepBuffers,
    actions: Vec<f32>,
    student: Vec<f32>,
    rng: SmallRng,
    /// Which policy flies ("teacher models/…" or "baseline …").
    pub source: String,
}

impl PoseSampler {
    /// `n` envs on `track` flown by the teacher at `teacher` (the baseline
    /// controller when `None`); `along_track_prob` of the episodes start
    /// spread along the track (the rest at the start, jittered by 0.1 m).
    pub fn new(
        track: &Track,
        teacher: Option<&std::path::Path>,
        n: usize,
        seed: u64,
        along_track_prob: f32,
        noise_levels: &[f32],
    ) -> Result<Self> {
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
        let buf = StepBuffers::new(n, env.obs_dim());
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
            teacher,
            baseline,
            noise_levels: levels,
            noise,
            obs,
            buf,
            actions: vec![0.0; n * ACTION_DIM],
            student: vec![0.0; n * STUDENT_STATE_DIM],
            rng,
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

    /// One control step of every env (auto-reset); returns which envs
    /// ended an episode in it.
    pub fn step(&mut self) -> Result<Vec<bool>> {
        let n = self.env.num_envs();
        match self.teacher.as_mut() {
            Some(t) => t.act_deterministic(&self.obs, &mut self.actions)?,
            None => {
                self.env.write_student_state(&mut self.student)?;
                let privileged: Vec<Privileged> = (0..n)
                    .map(|i| Privileged {
                        state: *self.env.state(i),
                        target_gate: self.env.target_gate(i),
                        gates_passed: self.env.gates_passed(i),
                        time_s: self.env.episode_time_s(i),
                    })
                    .collect();
                let input = PolicyInput {
                    n,
                    teacher_obs: &self.obs,
                    student_state: &self.student,
                    images: None,
                    privileged: &privileged,
                };
                self.baseline.act(&input, &mut self.actions)?;
            }
        }
        for (i, a) in self.actions.chunks_mut(ACTION_DIM).enumerate() {
            if self.noise[i] > 0.0 {
                let d = Normal::new(0.0, self.noise[i]).context("action noise")?;
                for v in a.iter_mut() {
                    *v = (*v + d.sample(&mut self.rng)).clamp(-1.0, 1.0);
                }
            }
        }
        self.env.step(&self.actions, &mut self.buf)?;
        self.obs.copy_from_slice(&self.buf.obs);
        let mut ended = vec![false; n];
        for i in 0..n {
            if self.buf.terminated[i] || self.buf.truncated[i] {
                ended[i] = true;
                self.noise[i] =
                    self.noise_levels[self.rng.random_range(0..self.noise_levels.len())];
                if self.teacher.is_none() {
                    self.baseline.reset(i);
                }
            }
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
