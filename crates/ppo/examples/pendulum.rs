//! PPO on the classic pendulum swing-up (gymnasium's `Pendulum-v1`,
//! re-implemented against `ppo::VecEnv`), with the settings of
//! `crates/ppo/compare/sb3_pendulum.py` so the two can be run side by side.
//!
//! `cargo run --release -p ppo --example pendulum -- [--seed 0] [--steps 200000] [--out result.json]`
//!
//! Dynamics as gymnasium 1.x: θ̈ = 3g/(2l)·sin θ + 3/(ml²)·u, g = 10, m = l = 1,
//! dt = 0.05, |θ̇| ≤ 8, |u| ≤ 2; observation (cos θ, sin θ, θ̇); reward
//! −(θ² + 0.1·θ̇² + 0.001·u²) with θ wrapped to [−π, π); 200-step episodes
//! (truncated) from θ ~ U(−π, π), θ̇ ~ U(−1, 1). After training, the mean
//! policy flies 20 evaluation episodes from seeds the training never used.

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::convert::Infallible;
use std::time::Instant;

use clap::Parser;
use ppo::{
    Activation, BoxSpace, Control, EpisodeStats, LrSchedule, MlpPolicy, MlpPolicyConfig, Ppo,
    PpoConfig, StepBuffers, VecEnv, act_deterministic,
};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

const MAX_SPEED: f32 = 8.0;
const MAX_TORQUE: f32 = 2.0;
const DT: f32 = 0.05;
const G: f32 = 10.0;
const EPISODE_STEPS: u32 = 200;

/// `n` pendulums, each with its own seeded generator.
struct Pendulum {
    theta: Vec<f32>,
    theta_dot: Vec<f32>,
    t: Vec<u32>,
    ret: Vec<f32>,
    rng: Vec<SmallRng>,
}

impl Pendulum {
    fn new(n: usize, seed: u64) -> Self {
        Self {
            theta: vec![0.0; n],
            theta_dot: vec![0.0; n],
            t: vec![0; n],
            ret: vec![0.0; n],
            rng: (0..n)
                .map(|i| SmallRng::seed_from_u64(seed.wrapping_mul(1_000_003) + i as u64))
                .collect(),
        }
    }

    fn reset_one(&mut self, i: usize) {
        let r = &mut self.rng[i];
        self.theta[i] = r.random_range(-std::f32::consts::PI..std::f32::consts::PI);
        self.theta_dot[i] = r.random_range(-1.0..1.0);
        self.t[i] = 0;
        self.ret[i] = 0.0;
    }

    fn write_obs(&self, i: usize, o: &mut [f32]) {
        o[0] = self.theta[i].cos();
        o[1] = self.theta[i].sin();
        o[2] = self.theta_dot[i];
    }
}

fn angle_normalize(x: f32) -> f32 {
    (x + std::f32::consts::PI).rem_euclid(std::f32::consts::TAU) - std::f32::consts::PI
}

impl VecEnv for Pendulum {
    type Episode = EpisodeStats;
    type Error = Infallible;

    fn num_envs(&self) -> usize {
        self.theta.len()
    }

    fn observation_space(&self) -> BoxSpace {
        BoxSpace::new(vec![-1.0, -1.0, -MAX_SPEED], vec![1.0, 1.0, MAX_SPEED])
            .expect("valid bounds")
    }

    fn action_space(&self) -> BoxSpace {
        BoxSpace::uniform(1, -MAX_TORQUE, MAX_TORQUE)
    }

    fn reset(&mut self, obs: &mut [f32]) -> Result<(), Infallible> {
        for i in 0..self.num_envs() {
            self.reset_one(i);
            self.write_obs(i, &mut obs[3 * i..3 * i + 3]);
        }
        Ok(())
    }

    fn step(&mut self, actions: &[f32], out: &mut StepBuffers) -> Result<(), Infallible> {
        out.episodes.clear();
        for i in 0..self.num_envs() {
            let u = actions[i].clamp(-MAX_TORQUE, MAX_TORQUE);
            let (th, thd) = (self.theta[i], self.theta_dot[i]);
            let cost = angle_normalize(th).powi(2) + 0.1 * thd * thd + 0.001 * u * u;
            let new_thd =
                (thd + (3.0 * G / 2.0 * th.sin() + 3.0 * u) * DT).clamp(-MAX_SPEED, MAX_SPEED);
            self.theta[i] = th + new_thd * DT;
            self.theta_dot[i] = new_thd;
            self.t[i] += 1;
            self.ret[i] -= cost;
            out.rewards[i] = -cost;
            out.terminated[i] = false;
            out.truncated[i] = self.t[i] >= EPISODE_STEPS;
            if out.truncated[i] {
                self.write_obs(i, &mut out.final_obs[3 * i..3 * i + 3]);
                out.episodes.push(EpisodeStats {
                    env: i,
                    ret: self.ret[i],
                    length: self.t[i],
                });
                self.reset_one(i);
            }
            self.write_obs(i, &mut out.obs[3 * i..3 * i + 3]);
        }
        Ok(())
    }
}

#[derive(Parser)]
#[command(about = "PPO on the pendulum swing-up (Pendulum-v1), against the trait")]
struct Args {
    /// Seed of the policy initialisation, sampling and training envs.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Environment steps of training.
    #[arg(long, default_value_t = 200_000)]
    steps: u64,
    /// Parallel environments (SB3 `n_envs`).
    #[arg(long, default_value_t = 8)]
    envs: usize,
    /// Write the result as JSON here.
    #[arg(long)]
    out: Option<std::path::PathBuf>,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let mut env = Pendulum::new(args.envs, args.seed);
    let model = MlpPolicy::new(MlpPolicyConfig {
        obs_dim: 3,
        action_dim: 1,
        hidden: vec![64, 64],
        activation: Activation::Tanh,
        init_log_std: 0.0,
        init_seed: args.seed,
    })?;
    // SB3 names: n_steps 256, batch_size 256, n_epochs 10, gamma 0.9,
    // gae_lambda 0.95, clip_range 0.2, vf_coef 0.5, ent_coef 0,
    // max_grad_norm 0.5, learning_rate 1e-3 (constant), target_kl None.
    let cfg = PpoConfig {
        rollout_steps: 256,
        minibatch: 256,
        epochs: 10,
        gamma: 0.9,
        gae_lambda: 0.95,
        clip: 0.2,
        value_clip: None,
        vf_coef: 0.5,
        ent_coef: 0.0,
        lr: 1e-3,
        lr_schedule: LrSchedule::Constant,
        lr_final_fraction: 1.0,
        max_grad_norm: 0.5,
        target_kl: None,
        normalize_advantages: true,
        grad_shards: 1,
    };
    let mut ppo = Ppo::new(model, cfg, args.seed)?;
    let t0 = Instant::now();
    let mut last = Vec::new();
    ppo.train(&mut env, args.steps, None, |log, _| {
        if log.iteration % 10 == 0 {
            eprintln!(
                "{:>7} steps {:>6.1} s: mean return {:>8.1}",
                log.env_steps,
                t0.elapsed().as_secs_f64(),
                log.mean_return
            );
        }
        last.push(log.mean_return);
        Ok(Control::Continue)
    })?;
    let train_s = t0.elapsed().as_secs_f64();
    // Deterministic evaluation from held-out seeds.
    let mut eval = Pendulum::new(20, 10_000 + args.seed);
    let mut obs = vec![0.0; 20 * 3];
    eval.reset(&mut obs)?;
    let mut buf = StepBuffers::new(20, 3);
    let mut actions = vec![0.0; 20];
    let space = eval.action_space();
    let mut returns = Vec::new();
    for _ in 0..EPISODE_STEPS {
        act_deterministic(&ppo.model, &obs, &space, &mut actions)?;
        eval.step(&actions, &mut buf)?;
        obs.copy_from_slice(&buf.obs);
        returns.extend(buf.episodes.iter().map(|e| e.ret as f64));
    }
    let mean = returns.iter().sum::<f64>() / returns.len() as f64;
    let std =
        (returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / returns.len() as f64).sqrt();
    println!(
        "seed {}: {} steps in {train_s:.1} s ({:.0} steps/s); evaluation over {} episodes: return {mean:.1} ± {std:.1}",
        args.seed,
        args.steps,
        args.steps as f64 / train_s,
        returns.len()
    );
    if let Some(path) = args.out {
        let json = serde_json::json!({
            "implementation": "vision-racing ppo",
            "seed": args.seed,
            "env_steps": args.steps,
            "train_wall_s": train_s,
            "eval_episodes": returns.len(),
            "eval_return_mean": mean,
            "eval_return_std": std,
        });
        std::fs::write(path, serde_json::to_string_pretty(&json)?)?;
    }
    Ok(())
}
