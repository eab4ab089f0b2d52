//! Student network throughput: inference on a batch of windows (the
//! per-control-step cost in the loop) and one training step of the
//! imitation loss (forward, backward, AdamW) on a minibatch of 256, the
//! cost that dominates a DAgger round (800 of them with the library's
//! default, 1600 in `train_student`), with candle's backward and with the
//! minibatch's gradients in two slices side by side.
//!
//! `cargo bench -p policy-tcn --bench tcn` (`.cargo/config.toml` sets
//! `CANDLE_NUM_THREADS=1`; add `RAYON_NUM_THREADS=<cores>` for the
//! examples' settings exactly: without it candle reads `/proc/cpuinfo` at
//! every matrix product).

// criterion_group! generates an undocumented public function.
#![allow(missing_docs)]

// As in the examples: candle allocates fresh buffers for every op, and with
// the system allocator their page faults dominate small-batch timings.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use candle_core::Tensor;
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use policy_tcn::{TcnConfig, TcnStudent, imitation_grads, imitation_loss};

fn windows(b: usize, cfg: &TcnConfig) -> Vec<f32> {
    (0..b * cfg.history * cfg.input_dim())
        .map(|i| (((i * 7919) % 251) as f32 / 251.0) - 0.5)
        .collect()
}

fn bench(c: &mut Criterion) {
    let cfg = TcnConfig::default();
    let tcn = TcnStudent::new(cfg.clone(), 0).expect("student");
    let mut g = c.benchmark_group("tcn_forward");
    for n in [64usize, 256] {
        let x = tcn.normalized_windows(&windows(n, &cfg)).expect("windows");
        g.throughput(Throughput::Elements(n as u64));
        g.bench_function(format!("batch_{n}"), |bch| {
            bch.iter(|| tcn.forward(&x).expect("forward"))
        });
    }
    g.finish();
    let mut g = c.benchmark_group("tcn_train_step");
    let n = 256;
    let x = tcn.normalized_windows(&windows(n, &cfg)).expect("windows");
    let dev = tcn.device().clone();
    let ya = Tensor::zeros((n, cfg.action_dim), candle_core::DType::F32, &dev).expect("ya");
    let yl = Tensor::zeros((n, cfg.latent_dim), candle_core::DType::F32, &dev).expect("yl");
    let mut opt = AdamW::new(
        tcn.vars(),
        ParamsAdamW {
            lr: 1e-4,
            ..Default::default()
        },
    )
    .expect("adamw");
    g.throughput(Throughput::Elements(n as u64));
    g.bench_function(format!("batch_{n}"), |bch| {
        bch.iter(|| {
            let out = tcn.forward(&x).expect("forward");
            let (loss, _, _) = imitation_loss(&out, &ya, &yl, 0.1).expect("loss");
            opt.backward_step(&loss).expect("step");
        })
    });
    // The same step with the minibatch's gradients in two slices side by
    // side (`imitation_grads`, DAgger's `grad_shards = 2`).
    g.bench_function(format!("batch_{n}_2_slices"), |bch| {
        bch.iter(|| {
            let step = imitation_grads(&tcn, &x, &ya, &yl, 0.1, 2).expect("grads");
            opt.step(&step.grads).expect("step");
        })
    });
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench
}
criterion_main!(benches);
