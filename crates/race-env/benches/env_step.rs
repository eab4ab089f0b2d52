//! Environment throughput: 256 envs on the Split-S track stepped with
//! teacher observations, all reward terms (perception-aware included),
//! gate-crossing and parry3d collision checks and auto-resets, on all cores.
//! Throughput is env steps per second.
//!
//! `cargo bench -p race-env --bench env_step`

// criterion_group! generates an undocumented public function.
#![allow(missing_docs)]

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use race_env::{EnvConfig, RaceVecEnv, StepBuffers, Track, VecEnv};

fn bench(c: &mut Criterion) {
    let n = 256;
    let mut cfg = EnvConfig::for_track(Track::splits());
    cfg.init.along_track_prob = 0.5;
    let mut env = RaceVecEnv::new(cfg, n, 0).expect("env");
    let mut out = StepBuffers::new(n, env.obs_dim());
    env.reset(&mut out.obs).expect("reset");
    let hover = env.action_mapping().to_action(9.81, [0.0; 3]);
    let mut g = c.benchmark_group("env_step");
    g.throughput(Throughput::Elements(n as u64));
    let mut k = 0usize;
    g.bench_function("splits_256_envs_teacher_obs", |b| {
        b.iter(|| {
            k += 1;
            let actions: Vec<f32> = (0..n * 4)
                .map(|j| hover[j % 4] + 0.3 * (((j * 7 + k * 13) % 17) as f32 / 8.5 - 1.0))
                .collect();
            env.step(&actions, &mut out).expect("step");
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
