"""Stable-Baselines3 PPO on Pendulum-v1 with the settings of
`cargo run --release -p ppo --example pendulum`, for a side-by-side run.

    python crates/ppo/compare/sb3_pendulum.py --seed 0 [--steps 200000] [--out result.json]

Needs `pip install stable-baselines3 gymnasium` (torch). Same network
(separate 64-64 tanh actor and critic, state-independent log-std starting
at 0), same PPO settings (SB3's value loss is twice ours, so its vf_coef
is half of ours), 8 envs; evaluation: the mean action over 20 episodes
from held-out seeds. TORCH_THREADS sets torch's thread count (default 2).
"""
import argparse
import json
import time

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

p = argparse.ArgumentParser()
p.add_argument("--seed", type=int, default=0)
p.add_argument("--steps", type=int, default=200_000)
p.add_argument("--envs", type=int, default=8)
p.add_argument("--out")
a = p.parse_args()
torch.set_num_threads(int(__import__("os").environ.get("TORCH_THREADS", "2")))

env = make_vec_env("Pendulum-v1", n_envs=a.envs, seed=a.seed)
model = PPO(
    "MlpPolicy",
    env,
    n_steps=256,
    batch_size=256,
    n_epochs=10,
    gamma=0.9,
    gae_lambda=0.95,
    clip_range=0.2,
    vf_coef=0.25,  # SB3 weighs mean((V - R)^2); ours 0.5 x that: our vf_coef 0.5 is SB3 0.25
    ent_coef=0.0,
    max_grad_norm=0.5,
    learning_rate=1e-3,
    target_kl=None,
    normalize_advantage=True,
    policy_kwargs=dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=torch.nn.Tanh, log_std_init=0.0),
    seed=a.seed,
    device="cpu",
    verbose=0,
)
t0 = time.time()
model.learn(total_timesteps=a.steps)
train_s = time.time() - t0

returns = []
ev = gym.make("Pendulum-v1")
for k in range(20):
    obs, _ = ev.reset(seed=10_000 + 100 * a.seed + k)
    done, ret = False, 0.0
    while not done:
        act, _ = model.predict(obs, deterministic=True)
        obs, r, term, trunc, _ = ev.step(act)
        ret += r
        done = term or trunc
    returns.append(ret)
mean, std = float(np.mean(returns)), float(np.std(returns))
print(f"seed {a.seed}: {a.steps} steps in {train_s:.1f} s ({a.steps / train_s:.0f} steps/s); "
      f"evaluation over 20 episodes: return {mean:.1f} ± {std:.1f}")
if a.out:
    with open(a.out, "w") as f:
        json.dump(dict(implementation=f"stable-baselines3 {__import__('stable_baselines3').__version__}",
                       seed=a.seed, env_steps=a.steps, train_wall_s=train_s, eval_episodes=20,
                       eval_return_mean=mean, eval_return_std=std), f, indent=2)
