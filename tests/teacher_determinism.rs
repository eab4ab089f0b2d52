//! A fixed-seed teacher training run (PPO on the racing env, the
//! `train_teacher` set-up in miniature) is bit-identical whatever the
//! rayon thread count and from run to run: the MLP's initial weights come
//! from its `init_seed` (candle's own initialisation is unseeded) and the
//! optimiser sees its variables in name order (a hash map's order changed
//! the gradient-clipping sum). Logs are compared without their timing
//! columns; weights bit for bit.

use policy_tcn::{MlpActorCritic, MlpConfig};
use ppo::{Control, Ppo, PpoConfig};
use race_env::{EnvConfig, RaceVecEnv, Track};

/// The run's logs (as `Debug` text: an iteration without finished episodes
/// logs NaN, which `==` would never match) and its weights' bits.
fn train(threads: usize) -> (String, Vec<u32>) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("a rayon pool");
    pool.install(|| {
        let mut cfg = EnvConfig::for_track(Track::circle());
        cfg.max_episode_s = 3.0;
        let mut env = RaceVecEnv::new(cfg, 16, 5).expect("the circle env");
        let model = MlpActorCritic::new(MlpConfig {
            hidden: vec![32, 32],
            init_seed: 3,
            ..Default::default()
        })
        .expect("an MLP");
        let ppo_cfg = PpoConfig {
            rollout_steps: 32,
            minibatch: 128,
            epochs: 2,
            ..Default::default()
        };
        let mut ppo = Ppo::new(model, ppo_cfg, 9).expect("a PPO trainer");
        let mut logs = ppo
            .train(&mut env, 16 * 32 * 3, None, |_, _| Ok(Control::Continue))
            .expect("training runs");
        for l in &mut logs {
            l.env_steps_per_s = 0.0;
            l.update_samples_per_s = 0.0;
        }
        let mut bits = Vec::new();
        for v in ppo.model.vars() {
            let t = v.as_tensor().flatten_all().expect("a tensor");
            bits.extend(
                t.to_vec1::<f32>()
                    .expect("f32 weights")
                    .iter()
                    .map(|x| x.to_bits()),
            );
        }
        (format!("{logs:?}"), bits)
    })
}

#[test]
fn fixed_seed_teacher_training_is_bit_identical_on_one_and_two_threads() {
    let (logs1, w1) = train(1);
    let (logs2, w2) = train(2);
    let (logs3, w3) = train(2);
    assert_eq!(logs1.matches("IterationLog").count(), 3);
    assert_eq!(logs1, logs2, "1 vs 2 threads");
    assert_eq!(logs2, logs3, "run to run");
    assert_eq!(w1, w2, "weights, 1 vs 2 threads");
    assert_eq!(w2, w3, "weights, run to run");
}

#[test]
fn the_init_seed_sets_the_initial_weights() {
    let weights = |seed| {
        let m = MlpActorCritic::new(MlpConfig {
            hidden: vec![8],
            init_seed: seed,
            ..Default::default()
        })
        .unwrap();
        m.vars()
            .iter()
            .flat_map(|v| {
                v.as_tensor()
                    .flatten_all()
                    .unwrap()
                    .to_vec1::<f32>()
                    .unwrap()
            })
            .map(f32::to_bits)
            .collect::<Vec<_>>()
    };
    assert_eq!(weights(1), weights(1));
    assert_ne!(weights(1), weights(2));
}
