//! What PPO trains: any [`ActorCritic`] with a state-independent diagonal
//! Gaussian policy; [`MlpPolicy`] is a ready one, and the building blocks
//! ([`seeded_linear`], [`Activation`], the Gaussian log-density and
//! entropy) serve other networks.

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{Linear, VarBuilder, VarMap};
use learn_core::BoxSpace;
use rand::SeedableRng;
use rand::rngs::SmallRng;
use serde::{Deserialize, Serialize};

use crate::error::{PpoError, Result};

/// An actor-critic network with a diagonal Gaussian policy whose log
/// standard deviation does not depend on the observation.
///
/// PPO calls [`ActorCritic::input`] on raw observations, then
/// [`ActorCritic::forward`] on what it returns (also on stored inputs
/// during the update), and [`ActorCritic::observe`] on every batch of raw
/// observations it meets (normalising models update their statistics
/// there; the default does nothing).
pub trait ActorCritic {
    /// Floats per observation.
    fn obs_dim(&self) -> usize;
    /// Floats per action.
    fn action_dim(&self) -> usize;
    /// The device its tensors live on.
    fn device(&self) -> &Device;
    /// All trainable variables, in a fixed order (sums over them, such as
    /// the gradient-norm clip, then run the same way on every run).
    fn vars(&self) -> Vec<Var>;
    /// The network input `[B, obs_dim]` for raw observations `[B × obs_dim]`
    /// (normalised, if the model normalises).
    fn input(&self, obs: &[f32]) -> Result<Tensor>;
    /// Sees a batch of raw observations (default: ignores it).
    fn observe(&mut self, obs: &[f32]) {
        let _ = obs;
    }
    /// Action means `[B, action_dim]` and values `[B]` for inputs from
    /// [`ActorCritic::input`].
    fn forward(&self, input: &Tensor) -> Result<(Tensor, Tensor)>;
    /// The learned log standard deviation `[action_dim]`.
    fn log_std(&self) -> &Tensor;
}

/// Deterministic actions of `model` for raw observations: the mean, clamped
/// into `space` (the env's action space); writes `[B × action_dim]`.
pub fn act_deterministic(
    model: &impl ActorCritic,
    obs: &[f32],
    space: &BoxSpace,
    actions: &mut [f32],
) -> Result<()> {
    let (mean, _) = model.forward(&model.input(obs)?)?;
    let m: Vec<f32> = mean.flatten_all()?.to_vec1()?;
    if actions.len() != m.len() {
        return Err(PpoError::Shape {
            what: "actions",
            expected: m.len(),
            got: actions.len(),
        });
    }
    actions.copy_from_slice(&m);
    space.clamp(actions);
    Ok(())
}

/// Log-density of `actions` `[B, A]` under `N(mean, diag(exp(2·log_std)))`,
/// summed over the action dimensions: `[B]`.
pub fn gaussian_log_prob(mean: &Tensor, log_std: &Tensor, actions: &Tensor) -> Result<Tensor> {
    let log_std = log_std.unsqueeze(0)?;
    let inv_var = (log_std.clone() * -2.0)?.exp()?;
    let z2 = (actions - mean)?.sqr()?.broadcast_mul(&inv_var)?;
    let per_dim =
        ((z2 * -0.5)?.broadcast_sub(&log_std)? - 0.5 * (2.0 * std::f64::consts::PI).ln())?;
    Ok(per_dim.sum(1)?)
}

/// Entropy of a diagonal Gaussian with log standard deviation `log_std`
/// `[A]` (a scalar).
pub fn gaussian_entropy(log_std: &Tensor) -> Result<Tensor> {
    let a = log_std.elem_count() as f64;
    Ok((log_std.sum_all()? + a * 0.5 * (1.0 + (2.0 * std::f64::consts::PI).ln()))?)
}

/// Hidden-layer activation.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum Activation {
    /// max(0, x) (default: cheap on CPU).
    #[default]
    Relu,
    /// x for x > 0, 0.01·x otherwise.
    LeakyRelu,
    /// tanh (slow in candle's CPU backend).
    Tanh,
}

impl Activation {
    /// Applies the activation.
    pub fn apply(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        match self {
            Activation::Relu => x.relu(),
            Activation::LeakyRelu => candle_nn::ops::leaky_relu(x, 0.01),
            Activation::Tanh => x.tanh(),
        }
    }
}

/// A linear layer `prefix.weight` `[d_out, d_in]`, `prefix.bias` `[d_out]`
/// in `varmap`, initialised from `rng` (candle's own initialisers are not
/// seeded): He-normal weights (std √(2/d_in), by Box–Muller from `rng`) and
/// uniform biases in ±1/√d_in.
pub fn seeded_linear(
    varmap: &VarMap,
    d_in: usize,
    d_out: usize,
    prefix: &str,
    rng: &mut SmallRng,
) -> Result<Linear> {
    use rand::Rng;
    let vb = VarBuilder::from_varmap(varmap, DType::F32, &Device::Cpu);
    let w_name = format!("{prefix}.weight");
    let b_name = format!("{prefix}.bias");
    vb.get_with_hints((d_out, d_in), &w_name, candle_nn::Init::Const(0.0))?;
    vb.get_with_hints(d_out, &b_name, candle_nn::Init::Const(0.0))?;
    let std = (2.0 / d_in as f64).sqrt();
    let bound = 1.0 / (d_in as f64).sqrt();
    // Box–Muller, kept over rand_distr so that initial weights (and with
    // them recorded training runs) stay what they were.
    let w: Vec<f32> = (0..d_in * d_out)
        .map(|_| {
            let u1: f64 = rng.random::<f64>().max(f64::MIN_POSITIVE);
            let u2: f64 = rng.random();
            (std * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
        })
        .collect();
    let b: Vec<f32> = (0..d_out)
        .map(|_| rng.random_range(-bound..bound) as f32)
        .collect();
    let (wv, bv) = (named_var(varmap, &w_name)?, named_var(varmap, &b_name)?);
    wv.set(&Tensor::from_vec(w, (d_out, d_in), &Device::Cpu)?)?;
    bv.set(&Tensor::from_vec(b, d_out, &Device::Cpu)?)?;
    Ok(Linear::new(
        wv.as_tensor().clone(),
        Some(bv.as_tensor().clone()),
    ))
}

/// The variable `name` of `varmap`.
pub fn named_var(varmap: &VarMap, name: &str) -> Result<Var> {
    varmap
        .data()
        .lock()
        .map_err(|_| PpoError::Config("var map lock poisoned".into()))?
        .get(name)
        .cloned()
        .ok_or_else(|| PpoError::Config(format!("variable {name} missing")))
}

/// Hidden layers `prefix.0`, `prefix.1`, … of sizes `hidden` on an input
/// of `input` floats, each from [`seeded_linear`].
pub fn seeded_trunk(
    varmap: &VarMap,
    prefix: &str,
    input: usize,
    hidden: &[usize],
    rng: &mut SmallRng,
) -> Result<Vec<Linear>> {
    let mut layers = Vec::new();
    let mut d = input;
    for (i, &h) in hidden.iter().enumerate() {
        layers.push(seeded_linear(varmap, d, h, &format!("{prefix}.{i}"), rng)?);
        d = h;
    }
    Ok(layers)
}

/// `x` through `layers`, each followed by `act` (a trunk's forward pass;
/// ReLU layers run the fused [`crate::fused::linear`]).
pub fn trunk_forward(layers: &[Linear], act: Activation, x: &Tensor) -> Result<Tensor> {
    let mut h = x.clone();
    for l in layers {
        h = crate::fused::linear(l, Some(act), &h)?;
    }
    Ok(h)
}

/// All variables of `varmap` sorted by name.
pub fn sorted_vars(varmap: &VarMap) -> Vec<Var> {
    match varmap.data().lock() {
        Ok(data) => {
            let mut named: Vec<(&String, &Var)> = data.iter().collect();
            named.sort_by(|a, b| a.0.cmp(b.0));
            named.into_iter().map(|(_, v)| v.clone()).collect()
        }
        Err(_) => varmap.all_vars(),
    }
}

/// Configuration of [`MlpPolicy`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MlpPolicyConfig {
    /// Observation size (required: default 0 is rejected).
    pub obs_dim: usize,
    /// Action size (required: default 0 is rejected).
    pub action_dim: usize,
    /// Hidden sizes of both the actor and the critic trunk (default: [64, 64]).
    pub hidden: Vec<usize>,
    /// Activation (default: tanh, as Stable-Baselines3's `MlpPolicy`).
    pub activation: Activation,
    /// Initial log standard deviation (default: 0).
    pub init_log_std: f32,
    /// Seed of the weight initialisation (default: 0).
    pub init_seed: u64,
}

impl Default for MlpPolicyConfig {
    fn default() -> Self {
        Self {
            obs_dim: 0,
            action_dim: 0,
            hidden: vec![64, 64],
            activation: Activation::Tanh,
            init_log_std: 0.0,
            init_seed: 0,
        }
    }
}

/// A plain MLP actor-critic on raw observations: separate actor and critic
/// trunks, a zero-initialised mean head (the untrained policy's mean is 0)
/// and a learned state-independent log standard deviation. Tensor names:
/// `actor.{i}.*`, `actor.mean.*`, `critic.{i}.*`, `critic.value.*`,
/// `log_std`.
pub struct MlpPolicy {
    cfg: MlpPolicyConfig,
    varmap: VarMap,
    actor: Vec<Linear>,
    mean_head: Linear,
    critic: Vec<Linear>,
    value_head: Linear,
    log_std: Var,
    device: Device,
}

impl std::fmt::Debug for MlpPolicy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MlpPolicy")
            .field("cfg", &self.cfg)
            .finish_non_exhaustive()
    }
}

impl MlpPolicy {
    /// A freshly initialised network; errors on a zero dimension.
    pub fn new(cfg: MlpPolicyConfig) -> Result<Self> {
        if cfg.obs_dim == 0
            || cfg.action_dim == 0
            || cfg.hidden.is_empty()
            || cfg.hidden.contains(&0)
        {
            return Err(PpoError::Config(format!(
                "MlpPolicyConfig: obs_dim, action_dim and every hidden size must be positive, got {cfg:?}"
            )));
        }
        let varmap = VarMap::new();
        let mut rng = SmallRng::seed_from_u64(cfg.init_seed);
        let last = cfg.hidden[cfg.hidden.len() - 1];
        let actor = seeded_trunk(&varmap, "actor", cfg.obs_dim, &cfg.hidden, &mut rng)?;
        let mean_head = seeded_linear(&varmap, last, cfg.action_dim, "actor.mean", &mut rng)?;
        for name in ["actor.mean.weight", "actor.mean.bias"] {
            let v = named_var(&varmap, name)?;
            v.set(&v.as_tensor().zeros_like()?)?;
        }
        let critic = seeded_trunk(&varmap, "critic", cfg.obs_dim, &cfg.hidden, &mut rng)?;
        let value_head = seeded_linear(&varmap, last, 1, "critic.value", &mut rng)?;
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        vb.get_with_hints(
            cfg.action_dim,
            "log_std",
            candle_nn::Init::Const(cfg.init_log_std as f64),
        )?;
        let log_std = named_var(&varmap, "log_std")?;
        Ok(Self {
            cfg,
            varmap,
            actor,
            mean_head,
            critic,
            value_head,
            log_std,
            device: Device::Cpu,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &MlpPolicyConfig {
        &self.cfg
    }

    /// The variables by name (to save them with `candle_nn::VarMap::save`).
    pub fn varmap(&self) -> &VarMap {
        &self.varmap
    }
}

impl ActorCritic for MlpPolicy {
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
        sorted_vars(&self.varmap)
    }

    fn input(&self, obs: &[f32]) -> Result<Tensor> {
        let d = self.cfg.obs_dim;
        if obs.is_empty() || !obs.len().is_multiple_of(d) {
            return Err(PpoError::Shape {
                what: "observations (a multiple of obs_dim)",
                expected: d,
                got: obs.len(),
            });
        }
        Ok(Tensor::from_slice(obs, (obs.len() / d, d), &self.device)?)
    }

    fn forward(&self, x: &Tensor) -> Result<(Tensor, Tensor)> {
        let h = trunk_forward(&self.actor, self.cfg.activation, x)?;
        let v = trunk_forward(&self.critic, self.cfg.activation, x)?;
        Ok((
            crate::fused::linear(&self.mean_head, None, &h)?,
            crate::fused::linear(&self.value_head, None, &v)?.squeeze(1)?,
        ))
    }

    fn log_std(&self) -> &Tensor {
        self.log_std.as_tensor()
    }
}
