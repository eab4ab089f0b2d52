//! The PPO trainer over any [`VecEnv`], training any [`ActorCritic`].

use std::io::Write;
use std::time::Instant;

use candle_core::Tensor;
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use learn_core::{Episode, LrSchedule, StepBuffers, VecEnv};
use rand::rngs::SmallRng;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::error::{PpoError, Result};
use crate::gae::{explained_variance, gae};
use crate::loss::{clipped_surrogate_loss, normalize_advantages, value_loss};
use crate::policy::{ActorCritic, gaussian_entropy, gaussian_log_prob};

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
    /// Learning-rate schedule over the iterations (default: linear).
    pub lr_schedule: LrSchedule,
    /// The last iteration's learning rate as a fraction of `lr` (default:
    /// 0.1; ignored by a constant schedule).
    pub lr_final_fraction: f64,
    /// Global gradient-norm clip (default: 0.5).
    pub max_grad_norm: f32,
    /// Stop an update's epochs early when the approximate KL exceeds this;
    /// `None` never stops (default: Some(0.05)).
    pub target_kl: Option<f32>,
    /// Normalise advantages per minibatch (default: true).
    pub normalize_advantages: bool,
    /// Slices of each minibatch whose gradients run side by side on rayon's
    /// pool (default: 1, candle's backward of the whole minibatch). The
    /// update equals one slice's up to rounding and does not depend on the
    /// thread count; on two cores 2 slices speed the update up
    /// (`IterationLog::update_samples_per_s` measures it).
    pub grad_shards: usize,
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
            lr_final_fraction: 0.1,
            max_grad_norm: 0.5,
            target_kl: Some(0.05),
            normalize_advantages: true,
            grad_shards: 1,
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
        if self.grad_shards == 0 || self.grad_shards > self.minibatch {
            return bad("grad_shards (1 ..= minibatch)");
        }
        if !(self.lr > 0.0 && self.lr.is_finite()) {
            return bad("lr");
        }
        if !(0.0..=1.0).contains(&self.lr_final_fraction) {
            return bad("lr_final_fraction");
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
    /// The environment's own summary of the iteration's episodes
    /// ([`Episode::summarize`]), by column name: for the racing env the
    /// success rate, lap time and how episodes ended.
    pub env_summary: Vec<(String, f64)>,
}

/// The generic columns of [`IterationLog::csv_row`].
const CSV_COLUMNS: &str = "iteration,env_steps,episodes,mean_return,mean_episode_len,policy_loss,value_loss,entropy,approx_kl,clip_fraction,explained_variance,env_steps_per_s,update_samples_per_s,lr";

impl IterationLog {
    /// CSV header matching [`IterationLog::csv_row`] for an environment
    /// whose episodes are `E`: the generic columns, then `E`'s summary.
    pub fn csv_header<E: Episode>() -> String {
        std::iter::once(CSV_COLUMNS)
            .chain(E::summary_columns().iter().copied())
            .collect::<Vec<_>>()
            .join(",")
    }

    /// One CSV row.
    pub fn csv_row(&self) -> String {
        let mut row = format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            self.iteration,
            self.env_steps,
            self.episodes,
            self.mean_return,
            self.mean_episode_len,
            self.policy_loss,
            self.value_loss,
            self.entropy,
            self.approx_kl,
            self.clip_fraction,
            self.explained_variance,
            self.env_steps_per_s,
            self.update_samples_per_s,
            self.lr,
        );
        for (_, v) in &self.env_summary {
            row.push(',');
            row.push_str(&v.to_string());
        }
        row
    }

    /// The environment summary's value named `column` (NaN when absent).
    pub fn summary(&self, column: &str) -> f64 {
        self.env_summary
            .iter()
            .find(|(c, _)| c == column)
            .map_or(f64::NAN, |(_, v)| *v)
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

/// PPO with its own optimiser state and seeded sampling RNG, training an
/// actor-critic `A`.
pub struct Ppo<A: ActorCritic> {
    /// Hyper-parameters.
    pub cfg: PpoConfig,
    /// The model being trained.
    pub model: A,
    opt: AdamW,
    rng: SmallRng,
}

impl<A: ActorCritic + std::fmt::Debug> std::fmt::Debug for Ppo<A> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ppo")
            .field("cfg", &self.cfg)
            .field("model", &self.model)
            .finish_non_exhaustive()
    }
}

impl<A: ActorCritic + Sync> Ppo<A> {
    /// A trainer for `model`; `seed` drives action sampling and shuffling.
    pub fn new(model: A, cfg: PpoConfig, seed: u64) -> Result<Self> {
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
    /// Sampled actions are clamped into the env's action space before they
    /// are applied (their log-probabilities are those of the unclamped
    /// samples, as in Stable-Baselines3). A non-finite loss stops with an
    /// error (the caller keeps its last good checkpoint). `csv`, if given,
    /// receives one row per iteration.
    pub fn train<E: VecEnv>(
        &mut self,
        env: &mut E,
        total_steps: u64,
        mut csv: Option<&mut dyn Write>,
        mut on_iter: impl FnMut(&IterationLog, &A) -> Result<Control>,
    ) -> Result<Vec<IterationLog>> {
        let n = env.num_envs();
        let d = env.obs_dim();
        let a_dim = env.action_dim();
        let action_space = env.action_space();
        if d != self.model.obs_dim() || a_dim != self.model.action_dim() {
            return Err(PpoError::Config(format!(
                "env has obs/action dims {d}/{a_dim}, model {}/{}",
                self.model.obs_dim(),
                self.model.action_dim()
            )));
        }
        if action_space.dim() != a_dim {
            return Err(PpoError::Config(format!(
                "env's action space has {} dimensions, its action_dim is {a_dim}",
                action_space.dim()
            )));
        }
        let env_err = |e: E::Error| PpoError::Env(Box::new(e));
        if total_steps == 0 {
            return Err(PpoError::Config(
                "total_steps must be at least 1 (0 would still train one iteration)".into(),
            ));
        }
        let t_len = self.cfg.rollout_steps;
        let per_iter = (n * t_len) as u64;
        let iterations = total_steps.div_ceil(per_iter) as usize;
        if let Some(w) = csv.as_deref_mut() {
            writeln!(w, "{}", IterationLog::csv_header::<E::Episode>())
                .map_err(|e| PpoError::Io(e.to_string()))?;
        }
        let mut buf: StepBuffers<E::Episode> = StepBuffers::new(n, d);
        env.reset(&mut buf.obs).map_err(env_err)?;
        self.model.observe(&buf.obs);
        let mut logs = Vec::with_capacity(iterations);
        let mut steps_done = 0u64;
        let mut obs_store = vec![0.0f32; t_len * n * d];
        let mut act_store = vec![0.0f32; t_len * n * a_dim];
        let mut logp_store = vec![0.0f32; t_len * n];
        let mut val_store = vec![0.0f32; t_len * n];
        let mut rew_store = vec![0.0f32; t_len * n];
        let mut done_store = vec![false; t_len * n];
        let mut actions = vec![0.0f32; n * a_dim];
        let mut applied = vec![0.0f32; n * a_dim];
        for it in 0..iterations {
            let lr = self.cfg.lr_schedule.at(
                self.cfg.lr,
                self.cfg.lr * self.cfg.lr_final_fraction,
                it,
                iterations,
            );
            self.opt.set_learning_rate(lr);
            // ---- rollout ----
            let t0 = Instant::now();
            let mut finished: Vec<E::Episode> = Vec::new();
            let std: Vec<f32> = self
                .model
                .log_std()
                .to_vec1::<f32>()?
                .iter()
                .map(|l| l.exp())
                .collect();
            for t in 0..t_len {
                let x = self.model.input(&buf.obs)?;
                let (mean, value) = self.model.forward(&x)?;
                let mean: Vec<f32> = mean.flatten_all()?.to_vec1()?;
                let value: Vec<f32> = value.to_vec1()?;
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
                applied.copy_from_slice(&actions);
                action_space.clamp(&mut applied);
                env.step(&applied, &mut buf).map_err(env_err)?;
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
                    let v: Vec<f32> = self.model.forward(&self.model.input(&fo)?)?.1.to_vec1()?;
                    for (k, &i) in trunc.iter().enumerate() {
                        rewards[i] += self.cfg.gamma * v[k];
                    }
                }
                rew_store[t * n..(t + 1) * n].copy_from_slice(&rewards);
                for i in 0..n {
                    done_store[t * n + i] = buf.terminated[i] || buf.truncated[i];
                }
                self.model.observe(&buf.obs);
                finished.append(&mut buf.episodes);
            }
            let last_v: Vec<f32> = self
                .model
                .forward(&self.model.input(&buf.obs)?)?
                .1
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
            let vars = self.model.vars();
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
                        ad = normalize_advantages(&ad)?;
                    }
                    let batch = Minibatch {
                        obs: o,
                        actions: a,
                        old_logp: old_lp,
                        advantages: ad,
                        returns: r,
                        old_values: old_v,
                    };
                    let part = minibatch_grads(&self.model, &self.cfg, &batch)?;
                    if !part.loss.is_finite() {
                        return Err(PpoError::NonFiniteLoss {
                            iteration: it,
                            value: part.loss,
                        });
                    }
                    let mut grads = part.grads;
                    clip_grad_norm(&mut grads, &vars, self.cfg.max_grad_norm)?;
                    self.opt.step(&grads)?;
                    let kl = part.approx_kl;
                    pl_sum += part.policy_loss;
                    vl_sum += part.value_loss;
                    kl_sum += kl;
                    cf_sum += part.clip_fraction;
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
                mean_return: nan_mean(&mut finished.iter().map(|e| e.ret()), finished.len()),
                mean_episode_len: nan_mean(
                    &mut finished.iter().map(|e| e.length() as f32),
                    finished.len(),
                ),
                policy_loss: pl_sum / c,
                value_loss: vl_sum / c,
                entropy: gaussian_entropy(self.model.log_std())?.to_scalar()?,
                approx_kl: kl_sum / c,
                clip_fraction: cf_sum / c,
                explained_variance: explained_variance(&val_store, &ret),
                env_steps_per_s: (per_iter as f64 / rollout_s) as f32,
                update_samples_per_s: (samples as f64 / update_s.max(1e-9)) as f32,
                lr,
                env_summary: E::Episode::summary_columns()
                    .iter()
                    .map(|c| c.to_string())
                    .zip(E::Episode::summarize(&finished))
                    .collect(),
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

/// One minibatch of a PPO update, as tensors whose first dimension is the
/// sample (advantages already normalised, if the config says so).
struct Minibatch {
    obs: Tensor,
    actions: Tensor,
    old_logp: Tensor,
    advantages: Tensor,
    returns: Tensor,
    old_values: Tensor,
}

impl Minibatch {
    fn len(&self) -> Result<usize> {
        Ok(self.obs.dims2()?.0)
    }

    /// Rows `start .. start + len`.
    fn narrow(&self, start: usize, len: usize) -> Result<Self> {
        let n = |t: &Tensor| t.narrow(0, start, len);
        Ok(Self {
            obs: n(&self.obs)?,
            actions: n(&self.actions)?,
            old_logp: n(&self.old_logp)?,
            advantages: n(&self.advantages)?,
            returns: n(&self.returns)?,
            old_values: n(&self.old_values)?,
        })
    }
}

/// The gradients of one minibatch's PPO loss and its diagnostics.
struct MinibatchGrads {
    grads: candle_core::backprop::GradStore,
    loss: f32,
    policy_loss: f32,
    value_loss: f32,
    approx_kl: f32,
    clip_fraction: f32,
}

/// The PPO loss of `batch` and its gradients: with
/// [`PpoConfig::grad_shards`] = 1 candle's backward of the whole
/// minibatch; with `S` > 1 the minibatch cut into `S` even slices
/// ([`learn_core::even_slices`]) whose gradients run side by side on
/// rayon's pool and are summed in slice order, each weighted by its share
/// of the rows. Every term of the loss is a mean over the rows (the
/// entropy a constant of them), so the weighted sum is the whole
/// minibatch's gradient up to rounding; the slices depend on `S` alone,
/// never on the thread count, so seeded runs stay reproducible.
fn minibatch_grads<A: ActorCritic + Sync>(
    model: &A,
    cfg: &PpoConfig,
    batch: &Minibatch,
) -> Result<MinibatchGrads> {
    use rayon::prelude::*;
    let rows = batch.len()?;
    let shards = cfg.grad_shards.clamp(1, rows.max(1));
    if shards == 1 {
        return slice_grads(model, cfg, batch);
    }
    let spans = learn_core::even_slices(rows, shards);
    let parts = spans
        .par_iter()
        .map(|&(start, len)| slice_grads(model, cfg, &batch.narrow(start, len)?))
        .collect::<Result<Vec<_>>>()?;
    let weights: Vec<f32> = spans
        .iter()
        .map(|&(_, len)| len as f32 / rows as f32)
        .collect();
    let mut grads = candle_core::backprop::GradStore::default();
    for var in model.vars() {
        let mut sum: Option<Tensor> = None;
        for (part, &w) in parts.iter().zip(&weights) {
            let Some(g) = part.grads.get(var.as_tensor()) else {
                continue;
            };
            let g = (g * w as f64)?;
            sum = Some(match sum {
                Some(acc) => (acc + g)?,
                None => g,
            });
        }
        if let Some(g) = sum {
            grads.insert(var.as_tensor(), g);
        }
    }
    let mean = |f: fn(&MinibatchGrads) -> f32| -> f32 {
        parts.iter().zip(&weights).map(|(p, w)| w * f(p)).sum()
    };
    Ok(MinibatchGrads {
        loss: mean(|p| p.loss),
        policy_loss: mean(|p| p.policy_loss),
        value_loss: mean(|p| p.value_loss),
        approx_kl: mean(|p| p.approx_kl),
        clip_fraction: mean(|p| p.clip_fraction),
        grads,
    })
}

/// Candle's backward of the PPO loss of all of `batch`.
fn slice_grads<A: ActorCritic>(
    model: &A,
    cfg: &PpoConfig,
    batch: &Minibatch,
) -> Result<MinibatchGrads> {
    let (mean, value) = model.forward(&batch.obs)?;
    let log_std = model.log_std();
    let lp = gaussian_log_prob(&mean, log_std, &batch.actions)?;
    let log_ratio = (&lp - &batch.old_logp)?;
    let (policy_loss, ratio) =
        clipped_surrogate_loss(&lp, &batch.old_logp, &batch.advantages, cfg.clip)?;
    let value_loss = value_loss(&value, &batch.old_values, &batch.returns, cfg.value_clip)?;
    let entropy = gaussian_entropy(log_std)?;
    let loss = ((&policy_loss + (&value_loss * cfg.vf_coef as f64)?)?
        - (&entropy * cfg.ent_coef as f64)?)?;
    let loss_v: f32 = loss.to_scalar()?;
    let grads = loss.backward()?;
    let kl: f32 = ((&ratio - 1.0)? - &log_ratio)?.mean_all()?.to_scalar()?;
    let cf: f32 = (ratio - 1.0)?
        .abs()?
        .gt(cfg.clip as f64)?
        .to_dtype(candle_core::DType::F32)?
        .mean_all()?
        .to_scalar()?;
    Ok(MinibatchGrads {
        grads,
        loss: loss_v,
        policy_loss: policy_loss.to_scalar()?,
        value_loss: value_loss.to_scalar()?,
        approx_kl: kl,
        clip_fraction: cf,
    })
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
