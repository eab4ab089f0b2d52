//! Determinism: the same seed gives bit-identical observations, rewards and
//! episode ends on 1 thread and on 2 threads (each env owns its seeded RNG
//! and is stepped by the same code wherever rayon runs it), including
//! auto-resets, start jitter, state noise and drift.

use race_env::{EnvConfig, ObsKind, RaceVecEnv, StepBuffers, Track, VecEnv};

fn run(threads: usize, obs_kind: ObsKind) -> (Vec<u32>, Vec<u32>, usize) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("pool");
    pool.install(|| {
        let mut cfg = EnvConfig::for_track(Track::figure8());
        cfg.obs_kind = obs_kind;
        cfg.init.along_track_prob = 0.5;
        cfg.disturbances.state_noise_std = 0.1;
        cfg.disturbances.position_drift_m_s = 0.2;
        cfg.max_episode_s = 1.0;
        let n = 70;
        let mut env = RaceVecEnv::new(cfg, n, 42).expect("env");
        let mut out = StepBuffers::new(n, env.obs_dim());
        env.reset(&mut out.obs).expect("reset");
        let mut obs_bits = Vec::new();
        let mut reward_bits = Vec::new();
        let mut episodes = 0;
        for k in 0..120 {
            let actions: Vec<f32> = (0..n * 4)
                .map(|j| (((j * 31 + k * 17) % 200) as f32 / 100.0 - 1.0) * 0.6)
                .collect();
            env.step(&actions, &mut out).expect("step");
            obs_bits.extend(out.obs.iter().map(|x| x.to_bits()));
            reward_bits.extend(out.rewards.iter().map(|x| x.to_bits()));
            episodes += out.episodes.len();
        }
        (obs_bits, reward_bits, episodes)
    })
}

#[test]
fn one_and_two_threads_give_identical_bits() {
    for kind in [ObsKind::Teacher, ObsKind::StudentState] {
        let a = run(1, kind);
        let b = run(2, kind);
        assert!(a.2 > 0, "some episodes must end and auto-reset");
        assert_eq!(a, b, "{kind:?}");
    }
}
