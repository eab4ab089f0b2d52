//! The PPO trainer over any [`VecEnv`], training an [`MlpActorCritic`].

use std::io::Write;
use std::time::Instant;

use candle_core::Tensor;
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use policy_tcn::MlpActorCritic;
use race_env::{EpisodeEnd, StepBuffers, VecEnv};
use rand::rngs::SmallRng;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::error::{PpoError, Result};
use crate::gae::{explained_variance, gae};

/// Learning-rate schedule over the run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum LrSchedule {
    /// Constant.
    Constant,
    /// Linear decay to 10 % of the initial rate at the end (default).
    #[default]
    Linear,
}

/// PPO hyper-parameters (serde, TOML).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PpoConfig {
    /// Steps per env per rollout (default: 64).
    pub rollout_steps: usize,
    /// Discount γ (default: 0.99).
    pub gamma: f32,
    /// GAE λ (default: 0.95).
    pub gae_lambda: f32,
    /// Clip range ε of the surrogate (default: 0.2).
    pub clip: f32,
    /// Clip range of the value update around the old value; `None`
    /// disables it (default: None).
    pub value_clip: Option<f32>,
    /// Value-loss coefficient (default: 0.5).
    pub vf_coef: f32,
    /// Entropy bonus coefficient (default: 0.0).
    pub ent_coef: f32,
    /// Optimisation epochs per rollout (default: 5).
    pub epochs: usize,
    /// Minibatch size in samples (default: 4096).
    pub minibatch: usize,
    /// Initial Adam learning rate (default: 3e-4).
    pub lr: f64,
    /// Learning-rate schedule (default: linear).
    pub lr_schedule: LrSchedule,
    /// Global gradient-norm clip (default: 0.5).
    pub max_grad_norm: f32,
    /// Stop an update's epochs early when the approximate KL exceeds this;
    /// `None` never stops (default: Some(0.05)).
    pub target_kl: Option<f32>,
    /// Normalise advantages per minibatch (default: true).
    pub normalize_advantages: bool,
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            rollout_steps: 64,
            gamma: 0.99,
            gae_lambda: 0.95,
            clip: 0.2,
            value_clip: None,
            vf_coef: 0.5,
            ent_coef: 0.0,
            epochs: 5,
            minibatch: 4096,
            lr: 3e-4,
            lr_schedule: LrSchedule::Linear,
            max_grad_norm: 0.5,
            target_kl: Some(0.05),
            normalize_advantages: true,
        }
    }
}

impl PpoConfig {
    /// Checks ranges; the error names the field.
    pub fn validate(&self) -> Result<()> {
        let bad = |f: &str| Err(PpoError::Config(format!("`{f}` out of range in {self:?}")));
        if self.rollout_steps == 0 {
            return bad("rollout_steps");
        }
        if !(0.0..=1.0).contains(&self.gamma) {
            return bad("gamma");
        }
        if !(0.0..=1.0).contains(&self.gae_lambda) {
            return bad("gae_lambda");
        }
        if self.clip.is_nan() || self.clip <= 0.0 {
            return bad("clip");
        }
        if self.epochs == 0 || self.minibatch == 0 {
            return bad("epochs/minibatch");
        }
        if !(self.lr > 0.0 && self.lr.is_finite()) {
            return bad("lr");
        }
        if self.max_grad_norm.is_nan() || self.max_grad_norm <= 0.0 {
            return bad("max_grad_norm");
        }
        Ok(())
    }
}

/// One row of the training log (one PPO iteration).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct IterationLog {
    /// Iteration index.
    pub iteration: usize,
    /// Env steps so far.
    pub env_steps: u64,
    /// Episodes finished in this iteration.
    pub episodes: usize,
    /// Mean undiscounted return of those episodes (NaN if none).
    pub mean_return: f32,
    /// Mean length of those episodes (steps).
    pub mean_episode_len: f32,
    /// Fraction that finished every lap.
    pub success_rate: f32,
    /// Mean lap time of the successful ones (s; NaN if none). With starts
    /// spread along the track these include partial laps; the evaluation
    /// protocol's lap times do not.
    pub lap_time_s: f32,
    /// Mean policy (surrogate) loss.
    pub policy_loss: f32,
    /// Mean value loss.
    pub value_loss: f32,
    /// Policy entropy.
    pub entropy: f32,
    /// Mean approximate KL(old ‖ new).
    pub approx_kl: f32,
    /// Fraction of samples whose ratio was clipped.
    pub clip_fraction: f32,
    /// Explained variance of the value function on the rollout.
    pub explained_variance: f32,
    /// Env steps per second during the rollout (policy inference included).
    pub env_steps_per_s: f32,
    /// Samples per second during the update (all epochs).
    pub update_samples_per_s: f32,
    /// Learning rate used.
    pub lr: f64,
    /// How the iteration's episodes ended: counts of finished, gate
    /// collision, floor, out of bounds, missed gate, wrong direction, time
    /// limit, numerical.
    pub ends: [usize; 8],
}

impl IterationLog {
    /// CSV header matching [`IterationLog::csv_row`].
    pub const CSV_HEADER: &'static str = "iteration,env_steps,episodes,mean_return,mean_episode_len,success_rate,lap_time_s,policy_loss,value_loss,entropy,approx_kl,clip_fraction,explained_variance,env_steps_per_s,update_samples_per_s,lr,finished,gate_collision,floor,out_of_bounds,missed_gate,wrong_direction,time_limit,numerical";

    /// One CSV row.
    pub fn csv_row(&self) -> String {
        format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            self.iteration,
            self.env_steps,
            self.episodes,
            self.mean_return,
            self.mean_episode_len,
            self.success_rate,
            self.lap_time_s,
            self.policy_loss,
            self.value_loss,
            self.entropy,
            self.approx_kl,
            self.clip_fraction,
            self.explained_variance,
            self.env_steps_per_s,
            self.update_samples_per_s,
            self.lr,
            self.ends.map(|c| c.to_string()).join(",")
        )
    }
}

/// What the per-iteration callback asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Control {
    /// Go on.
    Continue,
    /// Stop training now.
    Stop,
}

/// PPO with its own optimiser state and seeded sampling RNG.
pub struct Ppo {
    /// Hyper-parameters.
    pub cfg: PpoConfig,
    /// The model being trained.
    pub model: MlpActorCritic,
    opt: AdamW,
    rng: SmallRng,
}

impl std::fmt::Debug for Ppo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ppo")
            .field("cfg", &self.cfg)
            .field("model", &self.model)
            .finish_non_exhaustive()
    }
}

impl Ppo {
    /// A trainer for `model`; `seed` drives action sampling and shuffling.
    pub fn new(model: MlpActorCritic, cfg: PpoConfig, seed: u64) -> Result<Self> {
        cfg.validate()?;
        let opt = AdamW::new(
            model.vars(),
            ParamsAdamW {
                lr: cfg.lr,
                weight_decay: 0.0,
                ..Default::default()
            },
        )?;
        Ok(Self {
            cfg,
            model,
            opt,
            rng: SmallRng::seed_from_u64(seed),
        })
    }

    /// Trains for `total_steps` env steps (at least 1; rounded up to whole rollouts),
    /// calling `on_iter` after each iteration with its log and the model.
    /// A non-finite loss stops with an error (the caller keeps its last good
    /// checkpoint). `csv`, if given, receives one row per iteration.
    pub fn train<E: VecEnv>(
        &mut self,
        env: &mut E,
        total_steps: u64,
        mut csv: Option<&mut dyn Write>,
        mut on_iter: impl FnMut(&IterationLog, &MlpActorCritic) -> Result<Control>,
    ) -> Result<Vec<IterationLog>> {
        let n = env.num_envs();
        let d = env.obs_dim();
        let a_dim = env.action_dim();
        if d != self.model.config().obs_dim || a_dim != self.model.config().action_dim {
            return Err(PpoError::Config(format!(
                "env has obs/action dims {d}/{a_dim}, model {}/{}",
                self.model.config().obs_dim,
                self.model.config().action_dim
            )));
        }
        if total_steps == 0 {
            return Err(PpoError::Config(
                "total_steps must be at least 1 (0 would still train one iteration)".into(),
            ));
        }
        let t_len = self.cfg.rollout_steps;
        let per_iter = (n * t_len) as u64;
        let iterations = total_steps.div_ceil(per_iter) as usize;
        if let Some(w) = csv.as_deref_mut() {
            writeln!(w, "{}", IterationLog::CSV_HEADER).map_err(|e| PpoError::Io(e.to_string()))?;
        }
        let mut buf = StepBuffers::new(n, d);
        env.reset(&mut buf.obs)?;
        self.model.norm.update(&buf.obs);
        let mut logs = Vec::with_capacity(iterations);
        let mut steps_done = 0u64;
        let mut obs_store = vec![0.0f32; t_len * n * d];
        let mut act_store = vec![0.0f32; t_len * n * a_dim];
        let mut logp_store = vec![0.0f32; t_len * n];
        let mut val_store = vec![0.0f32; t_len * n];
        let mut rew_store = vec![0.0f32; t_len * n];
        let mut done_store = vec![false; t_len * n];
        let mut actions = vec![0.0f32; n * a_dim];
        for it in 0..iterations {
            let frac = it as f64 / iterations as f64;
            let lr = match self.cfg.lr_schedule {
                LrSchedule::Constant => self.cfg.lr,
                LrSchedule::Linear => self.cfg.lr * (1.0 - 0.9 * frac),
            };
            self.opt.set_learning_rate(lr);
            // ---- rollout ----
            let t0 = Instant::now();
            let mut finished: Vec<race_env::EpisodeStats> = Vec::new();
            let std: Vec<f32> = self
                .model
                .log_std()
                .to_vec1::<f32>()?
                .iter()
                .map(|l| l.exp())
                .collect();
            for t in 0..t_len {
                let x = self.model.normalized_input(&buf.obs)?;
                let out = self.model.forward(&x)?;
                let mean: Vec<f32> = out.mean.flatten_all()?.to_vec1()?;
                let value: Vec<f32> = out.value.to_vec1()?;
                obs_store[t * n * d..(t + 1) * n * d]
                    .copy_from_slice(&x.flatten_all()?.to_vec1::<f32>()?);
                for i in 0..n {
                    let mut lp = 0.0f32;
                    for j in 0..a_dim {
                        let eps: f32 = self.rng.sample(StandardNormal);
                        let a = mean[i * a_dim + j] + std[j] * eps;
                        actions[i * a_dim + j] = a;
                        lp += -0.5 * eps * eps
                            - std[j].ln()
                            - 0.5 * (2.0 * std::f32::consts::PI).ln();
                    }
                    logp_store[t * n + i] = lp;
                }
                act_store[t * n * a_dim..(t + 1) * n * a_dim].copy_from_slice(&actions);
                val_store[t * n..(t + 1) * n].copy_from_slice(&value);
                env.step(&actions, &mut buf)?;
                // Truncated episodes: bootstrap from the value of their
                // final observation, unless the step also terminated (a
                // terminal step has no future, whatever the clock says).
                let trunc: Vec<usize> = (0..n)
                    .filter(|&i| buf.truncated[i] && !buf.terminated[i])
                    .collect();
                let mut rewards = buf.rewards.clone();
                if !trunc.is_empty() {
                    let fo: Vec<f32> = trunc
                        .iter()
                        .flat_map(|&i| buf.final_obs[i * d..(i + 1) * d].iter().copied())
                        .collect();
                    let v: Vec<f32> = self
                        .model
                        .forward(&self.model.normalized_input(&fo)?)?
                        .value
                        .to_vec1()?;
                    for (k, &i) in trunc.iter().enumerate() {
                        rewards[i] += self.cfg.gamma * v[k];
                    }
                }
                rew_store[t * n..(t + 1) * n].copy_from_slice(&rewards);
                for i in 0..n {
                    done_store[t * n + i] = buf.terminated[i] || buf.truncated[i];
                }
                self.model.norm.update(&buf.obs);
                finished.append(&mut buf.episodes);
            }
            let last_v: Vec<f32> = self
                .model
                .forward(&self.model.normalized_input(&buf.obs)?)?
                .value
                .to_vec1()?;
            let rollout_s = t0.elapsed().as_secs_f64();
            steps_done += per_iter;
            let (adv, ret) = gae(
                &rew_store,
                &val_store,
                &done_store,
                &last_v,
                n,
                self.cfg.gamma,
                self.cfg.gae_lambda,
            );
            // ---- update ----
            let t1 = Instant::now();
            let s = t_len * n;
            let dev = self.model.device().clone();
            let obs_t = Tensor::from_slice(&obs_store, (s, d), &dev)?;
            let act_t = Tensor::from_slice(&act_store, (s, a_dim), &dev)?;
            let logp_t = Tensor::from_slice(&logp_store, s, &dev)?;
            let adv_t = Tensor::from_slice(&adv, s, &dev)?;
            let ret_t = Tensor::from_slice(&ret, s, &dev)?;
            let val_t = Tensor::from_slice(&val_store, s, &dev)?;
            let mut idx: Vec<u32> = (0..s as u32).collect();
            let mb = self.cfg.minibatch.min(s);
            let (mut pl_sum, mut vl_sum, mut kl_sum, mut cf_sum, mut count) =
                (0.0f32, 0.0f32, 0.0f32, 0.0f32, 0usize);
            let mut samples = 0usize;
            'epochs: for _epoch in 0..self.cfg.epochs {
                idx.shuffle(&mut self.rng);
                let mut epoch_kl = 0.0f32;
                let mut epoch_mb = 0usize;
                for chunk in idx.chunks(mb) {
                    if chunk.len() < mb / 2 {
                        continue;
                    }
                    let ids = Tensor::from_slice(chunk, chunk.len(), &dev)?;
                    let o = obs_t.index_select(&ids, 0)?;
                    let a = act_t.index_select(&ids, 0)?;
                    let old_lp = logp_t.index_select(&ids, 0)?;
                    let mut ad = adv_t.index_select(&ids, 0)?;
                    let r = ret_t.index_select(&ids, 0)?;
                    let old_v = val_t.index_select(&ids, 0)?;
                    if self.cfg.normalize_advantages {
                        let m = ad.mean_all()?;
                        let sd = ad.broadcast_sub(&m)?.sqr()?.mean_all()?.sqrt()?;
                        ad = ad.broadcast_sub(&m)?.broadcast_div(&(sd + 1e-8)?)?;
                    }
                    let out = self.model.forward(&o)?;
                    let lp = self.model.log_prob(&out.mean, &a)?;
                    let log_ratio = (&lp - &old_lp)?;
                    let ratio = log_ratio.exp()?;
                    let s1 = (&ratio * &ad)?;
                    let s2 = (ratio.clamp(1.0 - self.cfg.clip, 1.0 + self.cfg.clip)? * &ad)?;
                    let policy_loss = s1.minimum(&s2)?.mean_all()?.neg()?;
                    let value_loss = match self.cfg.value_clip {
                        None => (&out.value - &r)?.sqr()?.mean_all()?,
                        Some(c) => {
                            let clipped = (&old_v + (&out.value - &old_v)?.clamp(-c, c)?)?;
                            let l1 = (&out.value - &r)?.sqr()?;
                            let l2 = (clipped - &r)?.sqr()?;
                            l1.maximum(&l2)?.mean_all()?
                        }
                    };
                    let value_loss = (value_loss * 0.5)?;
                    let entropy = self.model.entropy()?;
                    let loss = ((&policy_loss + (&value_loss * self.cfg.vf_coef as f64)?)?
                        - (&entropy * self.cfg.ent_coef as f64)?)?;
                    let loss_v: f32 = loss.to_scalar()?;
                    if !loss_v.is_finite() {
                        return Err(PpoError::NonFiniteLoss {
                            iteration: it,
                            value: loss_v,
                        });
                    }
                    let mut grads = loss.backward()?;
                    clip_grad_norm(&mut grads, &self.model.vars(), self.cfg.max_grad_norm)?;
                    self.opt.step(&grads)?;
                    // Diagnostics.
                    let kl: f32 = ((&ratio - 1.0)? - &log_ratio)?.mean_all()?.to_scalar()?;
                    let cf: f32 = (ratio - 1.0)?
                        .abs()?
                        .gt(self.cfg.clip as f64)?
                        .to_dtype(candle_core::DType::F32)?
                        .mean_all()?
                        .to_scalar()?;
                    pl_sum += policy_loss.to_scalar::<f32>()?;
                    vl_sum += value_loss.to_scalar::<f32>()?;
                    kl_sum += kl;
                    cf_sum += cf;
                    count += 1;
                    samples += chunk.len();
                    epoch_kl += kl;
                    epoch_mb += 1;
                }
                if let Some(target) = self.cfg.target_kl
                    && epoch_mb > 0
                    && epoch_kl / epoch_mb as f32 > target
                {
                    break 'epochs;
                }
            }
            let update_s = t1.elapsed().as_secs_f64();
            let c = count.max(1) as f32;
            let succ: Vec<&race_env::EpisodeStats> = finished
                .iter()
                .filter(|e| e.end == EpisodeEnd::Finished)
                .collect();
            let nan_mean = |v: &mut dyn Iterator<Item = f32>, k: usize| {
                if k == 0 {
                    f32::NAN
                } else {
                    v.sum::<f32>() / k as f32
                }
            };
            let log = IterationLog {
                iteration: it,
                env_steps: steps_done,
                episodes: finished.len(),
                mean_return: nan_mean(&mut finished.iter().map(|e| e.ret), finished.len()),
                mean_episode_len: nan_mean(
                    &mut finished.iter().map(|e| e.length as f32),
                    finished.len(),
                ),
                success_rate: if finished.is_empty() {
                    0.0
                } else {
                    succ.len() as f32 / finished.len() as f32
                },
                lap_time_s: nan_mean(
                    &mut succ
                        .iter()
                        .map(|e| e.lap_times_s.first().copied().unwrap_or(e.time_s) as f32),
                    succ.len(),
                ),
                policy_loss: pl_sum / c,
                value_loss: vl_sum / c,
                entropy: self.model.entropy()?.to_scalar()?,
                approx_kl: kl_sum / c,
                clip_fraction: cf_sum / c,
                explained_variance: explained_variance(&val_store, &ret),
                env_steps_per_s: (per_iter as f64 / rollout_s) as f32,
                update_samples_per_s: (samples as f64 / update_s.max(1e-9)) as f32,
                lr,
                ends: {
                    let mut c = [0usize; 8];
                    for e in &finished {
                        let k = match e.end {
                            EpisodeEnd::Finished => 0,
                            EpisodeEnd::GateCollision(_) => 1,
                            EpisodeEnd::Floor => 2,
                            EpisodeEnd::OutOfBounds => 3,
                            EpisodeEnd::MissedGate => 4,
                            EpisodeEnd::WrongDirection => 5,
                            EpisodeEnd::TimeLimit => 6,
                            EpisodeEnd::Numerical => 7,
                        };
                        c[k] += 1;
                    }
                    c
                },
            };
            if let Some(w) = csv.as_deref_mut() {
                writeln!(w, "{}", log.csv_row()).map_err(|e| PpoError::Io(e.to_string()))?;
                w.flush().map_err(|e| PpoError::Io(e.to_string()))?;
            }
            let ctl = on_iter(&log, &self.model)?;
            logs.push(log);
            if ctl == Control::Stop {
                break;
            }
        }
        Ok(logs)
    }
}

/// Scales all gradients so their global l2 norm is at most `max_norm`;
/// returns the norm before scaling.
pub fn clip_grad_norm(
    grads: &mut candle_core::backprop::GradStore,
    vars: &[candle_core::Var],
    max_norm: f32,
) -> Result<f32> {
    let mut sq = 0.0f32;
    for v in vars {
        if let Some(g) = grads.get(v.as_tensor()) {
            sq += g.sqr()?.sum_all()?.to_scalar::<f32>()?;
        }
    }
    let norm = sq.sqrt();
    if norm.is_finite() && norm > max_norm {
        let scale = (max_norm / (norm + 1e-6)) as f64;
        for v in vars {
            if let Some(g) = grads.get(v.as_tensor()) {
                let scaled = (g * scale)?;
                grads.insert(v.as_tensor(), scaled);
            }
        }
    }
    Ok(norm)
}
