//! PPO learns a tiny task defined here: a 1-D point mass (x, v) pushed by
//! the action (force in [−1, 1]) must reach x = 1 from x = 0 and stay; the
//! reward is −|x − 1| per step. A random policy earns about −1 per step;
//! a trained one far more. Seeded, a few seconds on two cores.

use std::convert::Infallible;

use ppo::{
    Activation, ActorCritic, BoxSpace, Control, EpisodeStats, MlpPolicy, MlpPolicyConfig, Ppo,
    PpoConfig, StepBuffers, VecEnv,
};

fn mlp(obs_dim: usize, action_dim: usize, hidden: Vec<usize>) -> MlpPolicy {
    MlpPolicy::new(MlpPolicyConfig {
        obs_dim,
        action_dim,
        hidden,
        activation: Activation::Relu,
        init_log_std: -0.5,
        init_seed: 0,
    })
    .expect("a valid MLP configuration")
}

struct PointMass {
    x: Vec<f32>,
    v: Vec<f32>,
    t: Vec<u32>,
    ret: Vec<f32>,
}

impl PointMass {
    fn new(n: usize) -> Self {
        Self {
            x: vec![0.0; n],
            v: vec![0.0; n],
            t: vec![0; n],
            ret: vec![0.0; n],
        }
    }
}

impl VecEnv for PointMass {
    type Episode = EpisodeStats;
    type Error = Infallible;
    fn num_envs(&self) -> usize {
        self.x.len()
    }
    fn observation_space(&self) -> BoxSpace {
        BoxSpace::unbounded(2)
    }
    fn action_space(&self) -> BoxSpace {
        BoxSpace::uniform(1, -1.0, 1.0)
    }
    fn reset(&mut self, obs: &mut [f32]) -> Result<(), Infallible> {
        for i in 0..self.x.len() {
            self.x[i] = 0.0;
            self.v[i] = 0.0;
            self.t[i] = 0;
            obs[2 * i] = 0.0;
            obs[2 * i + 1] = 0.0;
        }
        Ok(())
    }
    fn step(&mut self, actions: &[f32], out: &mut StepBuffers) -> Result<(), Infallible> {
        out.episodes.clear();
        for i in 0..self.x.len() {
            // PPO clamps into the action space before stepping.
            assert!(
                actions[i].abs() <= 1.0,
                "action {} outside [-1, 1]",
                actions[i]
            );
            let a = actions[i];
            self.v[i] = 0.9 * self.v[i] + 0.1 * a;
            self.x[i] += 0.1 * self.v[i] * 5.0;
            self.t[i] += 1;
            let r = -(self.x[i] - 1.0).abs();
            self.ret[i] += r;
            out.rewards[i] = r;
            out.terminated[i] = false;
            out.truncated[i] = self.t[i] >= 50;
            if out.truncated[i] {
                out.final_obs[2 * i] = self.x[i];
                out.final_obs[2 * i + 1] = self.v[i];
                out.episodes.push(EpisodeStats {
                    env: i,
                    ret: self.ret[i],
                    length: 50,
                });
                self.x[i] = 0.0;
                self.v[i] = 0.0;
                self.t[i] = 0;
                self.ret[i] = 0.0;
            }
            out.obs[2 * i] = self.x[i];
            out.obs[2 * i + 1] = self.v[i];
        }
        Ok(())
    }
}

#[test]
fn ppo_raises_the_return_on_a_point_mass() {
    let mut env = PointMass::new(32);
    let model = mlp(2, 1, vec![32, 32]);
    let cfg = PpoConfig {
        rollout_steps: 50,
        minibatch: 400,
        epochs: 8,
        lr: 3e-3,
        target_kl: None,
        ..Default::default()
    };
    let mut ppo = Ppo::new(model, cfg, 7).unwrap();
    let logs = ppo
        .train(&mut env, 32 * 50 * 30, None, |_, _| Ok(Control::Continue))
        .unwrap();
    let first = logs[0].mean_return;
    let last = logs
        .iter()
        .rev()
        .take(3)
        .map(|l| l.mean_return)
        .sum::<f32>()
        / 3.0;
    eprintln!("return {first:.2} -> {last:.2}");
    assert!(first < -30.0, "random start should be poor: {first}");
    assert!(
        last > first + 15.0,
        "return did not rise enough: {first} -> {last}"
    );
    assert!(
        logs.iter()
            .all(|l| l.policy_loss.is_finite() && l.value_loss.is_finite())
    );
    // The linear schedule starts at lr and ends exactly at 10 % of it.
    assert_eq!(logs[0].lr, 3e-3);
    assert_eq!(logs[logs.len() - 1].lr, 3e-3 * 0.1);
}

#[test]
fn zero_total_steps_is_an_error_not_one_iteration() {
    let mut env = PointMass::new(4);
    let model = mlp(2, 1, vec![8]);
    let mut ppo = Ppo::new(model, PpoConfig::default(), 1).unwrap();
    let mut iterations = 0;
    let r = ppo.train(&mut env, 0, None, |_, _| {
        iterations += 1;
        Ok(Control::Continue)
    });
    assert!(matches!(&r, Err(ppo::PpoError::Config(m)) if m.contains("total_steps")));
    assert_eq!(iterations, 0);
}

/// One-step episodes that end terminated and truncated at once (the time
/// limit falls on the terminal step), reward 1, constant observation: the
/// value of the observation is exactly 1 (nothing follows a terminal
/// step). Bootstrapping such a step from its final observation would
/// teach `V = 1 + γV` instead, which grows towards 100.
struct TerminalAtTheLimit {
    n: usize,
}

impl VecEnv for TerminalAtTheLimit {
    type Episode = EpisodeStats;
    type Error = Infallible;
    fn num_envs(&self) -> usize {
        self.n
    }
    fn observation_space(&self) -> BoxSpace {
        BoxSpace::unbounded(2)
    }
    fn action_space(&self) -> BoxSpace {
        BoxSpace::uniform(1, -1.0, 1.0)
    }
    fn reset(&mut self, obs: &mut [f32]) -> Result<(), Infallible> {
        obs.fill(0.5);
        Ok(())
    }
    fn step(&mut self, _actions: &[f32], out: &mut StepBuffers) -> Result<(), Infallible> {
        out.episodes.clear();
        out.obs.fill(0.5);
        out.final_obs.fill(0.5);
        out.rewards.fill(1.0);
        out.terminated.fill(true);
        out.truncated.fill(true);
        Ok(())
    }
}

#[test]
fn a_terminated_step_is_never_bootstrapped_even_when_also_truncated() {
    let mut env = TerminalAtTheLimit { n: 16 };
    let model = mlp(2, 1, vec![16]);
    let cfg = PpoConfig {
        rollout_steps: 16,
        minibatch: 256,
        epochs: 10,
        lr: 3e-3,
        target_kl: None,
        ..Default::default()
    };
    let mut ppo = Ppo::new(model, cfg, 3).unwrap();
    ppo.train(&mut env, 16 * 16 * 60, None, |_, _| Ok(Control::Continue))
        .unwrap();
    let obs = [0.5f32, 0.5];
    let v = ppo
        .model
        .forward(&ppo.model.input(&obs).unwrap())
        .unwrap()
        .1
        .to_vec1::<f32>()
        .unwrap()[0];
    assert!((v - 1.0).abs() < 0.2, "value {v}, expected 1");
}

/// Weights of `model`, variable by variable.
fn weights(model: &MlpPolicy) -> Vec<Vec<f32>> {
    model
        .vars()
        .iter()
        .map(|v| {
            v.as_tensor()
                .flatten_all()
                .and_then(|t| t.to_vec1())
                .expect("f32 weights")
        })
        .collect()
}

/// Two iterations of PPO on the point mass with `shards` gradient slices,
/// on a rayon pool of `threads` threads.
fn two_iterations(shards: usize, threads: usize) -> (Vec<Vec<f32>>, Vec<ppo::IterationLog>) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("a rayon pool");
    pool.install(|| {
        let mut env = PointMass::new(16);
        let cfg = PpoConfig {
            rollout_steps: 25,
            minibatch: 100,
            epochs: 2,
            lr: 3e-3,
            target_kl: None,
            grad_shards: shards,
            ..Default::default()
        };
        let mut ppo = Ppo::new(mlp(2, 1, vec![16, 16]), cfg, 3).expect("a valid config");
        let logs = ppo
            .train(&mut env, 16 * 25 * 2, None, |_, _| Ok(Control::Continue))
            .expect("training runs");
        (weights(&ppo.model), logs)
    })
}

/// A minibatch's gradients computed in slices side by side give the update
/// of candle's backward of the whole minibatch up to rounding, whatever the
/// slices (3 slices of 100 rows are 34, 33, 33: unequal weights).
#[test]
fn sliced_gradients_match_the_whole_minibatch_up_to_rounding() {
    let (whole, logs1) = two_iterations(1, 2);
    for shards in [2, 3] {
        let (sliced, logs) = two_iterations(shards, 2);
        let mut worst = 0.0f32;
        for (a, b) in whole.iter().zip(&sliced) {
            for (x, y) in a.iter().zip(b) {
                worst = worst.max((x - y).abs() / x.abs().max(1e-2));
            }
        }
        // Different weights, so the test can fail: the update moved them.
        assert!(
            whole != weights(&mlp(2, 1, vec![16, 16])),
            "the update moved nothing"
        );
        assert!(worst < 1e-3, "{shards} slices: relative difference {worst}");
        for (l1, l) in logs1.iter().zip(&logs) {
            assert!(
                (l1.policy_loss - l.policy_loss).abs() < 1e-4,
                "{l1:?} vs {l:?}"
            );
            assert!((l1.value_loss - l.value_loss).abs() < 1e-3 * l1.value_loss.abs().max(1.0));
            assert!((l1.approx_kl - l.approx_kl).abs() < 1e-5);
        }
    }
}

/// The slices are fixed by `grad_shards`, not by the pool: one thread and
/// two threads give the same weights bit for bit.
#[test]
fn sliced_gradients_do_not_depend_on_the_thread_count() {
    let (one, _) = two_iterations(2, 1);
    let (two, _) = two_iterations(2, 2);
    assert_eq!(one, two);
}

#[test]
fn zero_gradient_slices_are_refused() {
    let cfg = PpoConfig {
        grad_shards: 0,
        ..Default::default()
    };
    let r = Ppo::new(mlp(2, 1, vec![8]), cfg, 0);
    assert!(matches!(&r, Err(ppo::PpoError::Config(m)) if m.contains("grad_shards")));
}
