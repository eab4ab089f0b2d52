//! The teacher: an MLP actor-critic with a Gaussian policy head.
//!
//! ```text
//! x̂ = clip((x − μ)/σ, ±10)                  running observation normalisation
//! ē = φ(W_k … φ(W_1 x̂))                      actor trunk; ē is the teacher latent
//! a ~ N(W_μ ē, diag(exp(2·log_std)))          log_std state-independent, learned
//! V = w_vᵀ φ(U_k … φ(U_1 x̂))                 separate critic trunk
//! ```
//!
//! Shapes: observations `[B, obs_dim]`, mean `[B, action_dim]`, value `[B]`,
//! latent `[B, hidden.last()]`. Tensor names (stable in checkpoints):
//! `actor.{i}.weight|bias`, `actor.mean.weight|bias`, `log_std`,
//! `critic.{i}.weight|bias`, `critic.value.weight|bias`, and
//! `obs_norm.mean|var|count`.

use std::path::Path;

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{Linear, VarBuilder, VarMap};
use serde::{Deserialize, Serialize};

use crate::error::{PolicyError, Result};
use crate::normalizer::RunningNorm;

pub use ppo::Activation;

/// Configuration of [`MlpActorCritic`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MlpConfig {
    /// Observation size (default: the teacher observation, 43).
    pub obs_dim: usize,
    /// Action size (default: 4).
    pub action_dim: usize,
    /// Hidden sizes of both trunks (default: [128, 128]).
    pub hidden: Vec<usize>,
    /// Activation (default: ReLU).
    pub activation: Activation,
    /// Initial log standard deviation of the policy (default: −0.5).
    pub init_log_std: f32,
    /// Per-dimension initial log standard deviation, overriding
    /// `init_log_std` (default: None).
    pub init_log_std_per_dim: Option<Vec<f32>>,
    /// Initial bias of the mean head, e.g. the hover action so the untrained
    /// policy neither climbs nor falls; `None` means zeros (default: None).
    pub init_action_bias: Option<Vec<f32>>,
    /// Seed of the weight initialisation: the same seed gives the same
    /// initial weights on every run (default: 0).
    pub init_seed: u64,
}

impl Default for MlpConfig {
    fn default() -> Self {
        Self {
            obs_dim: race_env::TEACHER_OBS_DIM,
            action_dim: race_env::ACTION_DIM,
            hidden: vec![128, 128],
            activation: Activation::Relu,
            init_log_std: -0.5,
            init_log_std_per_dim: None,
            init_action_bias: None,
            init_seed: 0,
        }
    }
}

/// What one forward pass gives.
#[derive(Clone, Debug)]
pub struct ActorCriticOutput {
    /// Policy mean `[B, action_dim]`.
    pub mean: Tensor,
    /// Value `[B]`.
    pub value: Tensor,
    /// The actor's last hidden layer `[B, hidden.last()]` (teacher latent ē).
    pub latent: Tensor,
}

/// The MLP actor-critic (see the module docs).
pub struct MlpActorCritic {
    cfg: MlpConfig,
    varmap: VarMap,
    actor: Vec<Linear>,
    mean_head: Linear,
    critic: Vec<Linear>,
    value_head: Linear,
    log_std: Var,
    /// Running observation statistics, part of the model.
    pub norm: RunningNorm,
    device: Device,
}

impl std::fmt::Debug for MlpActorCritic {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MlpActorCritic")
            .field("cfg", &self.cfg)
            .finish_non_exhaustive()
    }
}

/// A linear layer `d_in → d_out` named `prefix`, initialised from `rng` as
/// `candle_nn::linear` does (weights Kaiming-normal for ReLU, std
/// `√(2/d_in)`; biases uniform in `±1/√d_in`), but reproducibly: candle's
/// own initialisation draws from an unseeded generator.
impl MlpActorCritic {
    /// A freshly initialised model on the CPU.
    pub fn new(cfg: MlpConfig) -> Result<Self> {
        if cfg.obs_dim == 0
            || cfg.action_dim == 0
            || cfg.hidden.is_empty()
            || cfg.hidden.contains(&0)
        {
            return Err(PolicyError::Config(format!(
                "obs_dim, action_dim and every hidden size must be positive, got {cfg:?}"
            )));
        }
        let device = Device::Cpu;
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &device);
        let last = *cfg.hidden.last().unwrap_or(&1);
        let mut rng = <rand::rngs::SmallRng as rand::SeedableRng>::seed_from_u64(cfg.init_seed);
        let actor = ppo::seeded_trunk(&varmap, "actor", cfg.obs_dim, &cfg.hidden, &mut rng)?;
        // A zero-initialised mean head makes the untrained policy output
        // exactly its bias (e.g. the hover action) whatever the input; ReLU
        // features of normalised observations are O(10), so even a 0.01-std
        // head would start with random actions of order 1.
        let mean_head = {
            let w = vb.get_with_hints(
                (cfg.action_dim, last),
                "actor.mean.weight",
                candle_nn::Init::Const(0.0),
            )?;
            let b = vb.get_with_hints(
                cfg.action_dim,
                "actor.mean.bias",
                candle_nn::Init::Const(0.0),
            )?;
            let b = match &cfg.init_action_bias {
                None => b,
                Some(bias) if bias.len() == cfg.action_dim => {
                    Tensor::from_slice(bias, cfg.action_dim, &device)?
                }
                Some(bias) => {
                    return Err(PolicyError::Config(format!(
                        "init_action_bias has {} values, action_dim is {}",
                        bias.len(),
                        cfg.action_dim
                    )));
                }
            };
            // Keep the variable and the layer on the same storage.
            let b = {
                let data = varmap
                    .data()
                    .lock()
                    .map_err(|_| PolicyError::Config("var map lock poisoned".into()))?;
                let var = data
                    .get("actor.mean.bias")
                    .ok_or_else(|| PolicyError::Config("actor.mean.bias missing".into()))?;
                if cfg.init_action_bias.is_some() {
                    var.set(&b)?;
                }
                var.as_tensor().clone()
            };
            Linear::new(w, Some(b))
        };
        let critic = ppo::seeded_trunk(&varmap, "critic", cfg.obs_dim, &cfg.hidden, &mut rng)?;
        let value_head = ppo::seeded_linear(&varmap, last, 1, "critic.value", &mut rng)?;
        let log_std_t = vb.get_with_hints(
            cfg.action_dim,
            "log_std",
            candle_nn::Init::Const(cfg.init_log_std as f64),
        )?;
        let log_std = varmap
            .data()
            .lock()
            .map_err(|_| PolicyError::Config("var map lock poisoned".into()))?
            .get("log_std")
            .cloned()
            .ok_or_else(|| PolicyError::Config("log_std missing".into()))?;
        drop(log_std_t);
        if let Some(per_dim) = &cfg.init_log_std_per_dim {
            if per_dim.len() != cfg.action_dim {
                return Err(PolicyError::Config(format!(
                    "init_log_std_per_dim has {} values, action_dim is {}",
                    per_dim.len(),
                    cfg.action_dim
                )));
            }
            log_std.set(&Tensor::from_slice(per_dim, cfg.action_dim, &device)?)?;
        }
        let norm = RunningNorm::new(cfg.obs_dim);
        Ok(Self {
            cfg,
            varmap,
            actor,
            mean_head,
            critic,
            value_head,
            log_std,
            norm,
            device,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &MlpConfig {
        &self.cfg
    }

    /// The device (CPU).
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// All trainable variables (for an optimiser), sorted by name so that
    /// sums over them (the gradient-norm clip) run in the same order on
    /// every run.
    pub fn vars(&self) -> Vec<Var> {
        ppo::sorted_vars(&self.varmap)
    }

    /// The learned log standard deviation `[action_dim]`.
    pub fn log_std(&self) -> &Tensor {
        self.log_std.as_tensor()
    }

    /// Size of the teacher latent ē.
    pub fn latent_dim(&self) -> usize {
        *self.cfg.hidden.last().unwrap_or(&0)
    }

    /// Normalises a flat batch of raw observations into a `[B, obs_dim]`
    /// tensor (statistics are not updated).
    pub fn normalized_input(&self, obs: &[f32]) -> Result<Tensor> {
        let d = self.cfg.obs_dim;
        if obs.is_empty() || !obs.len().is_multiple_of(d) {
            return Err(PolicyError::Shape {
                what: "observations".into(),
                expected: format!("a multiple of {d} floats"),
                got: format!("{}", obs.len()),
            });
        }
        let x = self.norm.normalize(obs);
        Ok(Tensor::from_vec(x, (obs.len() / d, d), &self.device)?)
    }

    /// Imitation labels of raw observations `[n × obs_dim]`: the mean
    /// action clamped to [−1, 1] (as the env applies it; beyond, only the
    /// sign acts) and the latent ē, as flat rows.
    pub fn labels(&self, obs: &[f32]) -> Result<(Vec<f32>, Vec<f32>)> {
        let out = self.forward(&self.normalized_input(obs)?)?;
        let actions = out
            .mean
            .flatten_all()?
            .to_vec1::<f32>()?
            .into_iter()
            .map(|v| v.clamp(-1.0, 1.0))
            .collect();
        Ok((actions, out.latent.flatten_all()?.to_vec1()?))
    }

    /// Forward pass on normalised inputs `[B, obs_dim]`.
    pub fn forward(&self, x: &Tensor) -> Result<ActorCriticOutput> {
        let h = ppo::trunk_forward(&self.actor, self.cfg.activation, x)?;
        let mean = ppo::fused::linear(&self.mean_head, None, &h)?;
        let v = ppo::trunk_forward(&self.critic, self.cfg.activation, x)?;
        let value = ppo::fused::linear(&self.value_head, None, &v)?.squeeze(1)?;
        Ok(ActorCriticOutput {
            mean,
            value,
            latent: h,
        })
    }

    /// Gaussian log-density of `actions` `[B, A]` under `mean` `[B, A]`
    /// and the model's log-std, summed over action dimensions: `[B]`.
    pub fn log_prob(&self, mean: &Tensor, actions: &Tensor) -> Result<Tensor> {
        Ok(ppo::gaussian_log_prob(
            mean,
            self.log_std.as_tensor(),
            actions,
        )?)
    }

    /// Entropy of the Gaussian policy (scalar; state-independent).
    pub fn entropy(&self) -> Result<Tensor> {
        Ok(ppo::gaussian_entropy(self.log_std.as_tensor())?)
    }

    /// Deterministic actions (the mean, clipped to [−1, 1]) for raw
    /// observations; writes `[B × action_dim]`.
    pub fn act_deterministic(&self, obs: &[f32], actions: &mut [f32]) -> Result<()> {
        let x = self.normalized_input(obs)?;
        let out = self.forward(&x)?;
        let m: Vec<f32> = out.mean.flatten_all()?.to_vec1()?;
        if actions.len() != m.len() {
            return Err(PolicyError::Shape {
                what: "actions".into(),
                expected: format!("{}", m.len()),
                got: format!("{}", actions.len()),
            });
        }
        for (a, v) in actions.iter_mut().zip(m) {
            *a = v.clamp(-1.0, 1.0);
        }
        Ok(())
    }

    /// Saves the model to `path` as one unit (weights, normalisation and
    /// configuration in one safetensors file, see
    /// [`byol_encoder::checkpoint`]) and a readable copy of the
    /// configuration to `path` with extension `json`.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        self.save_with_card(path, None)
    }

    /// [`MlpActorCritic::save`] with a model card (JSON) embedded in the same file
    /// and copied to `<stem>-manifest.json`.
    pub fn save_with_card(&self, path: impl AsRef<Path>, card_json: Option<&str>) -> Result<()> {
        crate::checkpoint::save(
            path.as_ref(),
            &self.varmap,
            &self.norm,
            &self.cfg,
            &self.device,
            card_json,
        )
    }

    /// Loads a model saved by [`MlpActorCritic::save`]. A missing tensor or
    /// one whose shape disagrees with the JSON config is a typed error
    /// naming the tensor.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        Self::load_with_config(path, crate::checkpoint::read_config(path)?)
    }

    /// Loads weights from `path` into a model built from `cfg`.
    pub fn load_with_config(path: impl AsRef<Path>, cfg: MlpConfig) -> Result<Self> {
        let path = path.as_ref();
        let mut model = Self::new(cfg)?;
        model.norm =
            crate::checkpoint::load_into(path, &model.varmap, model.cfg.obs_dim, &model.device)?;
        Ok(model)
    }
}

/// PPO trains the teacher: inputs are the running-normalised observations
/// (statistics updated by [`ppo::ActorCritic::observe`]).
impl ppo::ActorCritic for MlpActorCritic {
    fn obs_dim(&self) -> usize {
        self.cfg.obs_dim
    }

    fn action_dim(&self) -> usize {
        self.cfg.action_dim
    }

    fn device(&self) -> &Device {
        &self.device
    }

    fn vars(&self) -> Vec<Var> {
        MlpActorCritic::vars(self)
    }

    fn input(&self, obs: &[f32]) -> ppo::Result<Tensor> {
        self.normalized_input(obs).map_err(ppo::PpoError::model)
    }

    fn observe(&mut self, obs: &[f32]) {
        self.norm.update(obs);
    }

    fn forward(&self, input: &Tensor) -> ppo::Result<(Tensor, Tensor)> {
        let out = MlpActorCritic::forward(self, input).map_err(ppo::PpoError::model)?;
        Ok((out.mean, out.value))
    }

    fn log_std(&self) -> &Tensor {
        self.log_std.as_tensor()
    }
}

impl MlpActorCritic {
    /// [`race_env::Policy::act`] for the teacher: deterministic mean actions
    /// from the teacher observation.
    pub fn act_policy(
        &self,
        input: &race_env::PolicyInput<'_>,
        actions: &mut [f32],
    ) -> race_env::Result<()> {
        self.act_deterministic(input.teacher_obs, actions)
            .map_err(|e| race_env::RaceError::Policy {
                policy: "teacher".into(),
                message: e.to_string(),
            })
    }
}

/// The teacher as a [`race_env::Policy`]: deterministic mean actions from
/// the teacher observation.
impl race_env::Policy for MlpActorCritic {
    fn name(&self) -> String {
        "teacher".into()
    }

    fn act(
        &mut self,
        input: &race_env::PolicyInput<'_>,
        actions: &mut [f32],
    ) -> race_env::Result<()> {
        self.act_policy(input, actions)
    }
}

/// A shared reference flies too, so a model held by a trainer can be
/// evaluated without moving it.
impl race_env::Policy for &MlpActorCritic {
    fn name(&self) -> String {
        "teacher".into()
    }

    fn act(
        &mut self,
        input: &race_env::PolicyInput<'_>,
        actions: &mut [f32],
    ) -> race_env::Result<()> {
        self.act_policy(input, actions)
    }
}
