//! Encoder throughput: `embed` (inference, the student's per-frame cost)
//! on batches of 64×64 images, and one training step (two augmented views,
//! detection + BYOL, backward, AdamW, EMA).
//!
//! `cargo bench -p byol-encoder --bench encoder` (the default network, and
//! `embed` at twice its channels; `graph_*`: the same embeddings through
//! the differentiable candle graph instead of the per-image path;
//! `train_step_*`: at 64 and 96 px; `*_2_slices`: the training step's
//! gradients in two slices side by side, `TrainConfig::grad_shards`)

// criterion_group! generates an undocumented public function.
#![allow(missing_docs)]

// As in the examples: candle allocates fresh buffers for every op, and with
// the system allocator their page faults dominate (the graph path's
// width-2 batch measured 21 to 48 ms from run to run without it).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use byol_encoder::{Encoder, EncoderConfig, TrainConfig, Trainer, images_to_tensor};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use gate_render::{GateTruth, ImageBatch};
use glam::Vec2;

fn images(n: usize) -> ImageBatch {
    let data = (0..n * 64 * 64 * 3)
        .map(|i| ((i * 7919) % 251) as u8)
        .collect();
    ImageBatch::from_raw(n, 64, 64, data).expect("batch")
}

fn truth(n: usize) -> Vec<Vec<GateTruth>> {
    let g = GateTruth {
        gate: 0,
        corners_px: [
            Vec2::new(20.0, 20.0),
            Vec2::new(40.0, 20.0),
            Vec2::new(40.0, 40.0),
            Vec2::new(20.0, 40.0),
        ],
        corners_in_front: true,
        bbox_px: [16.0, 16.0, 44.0, 44.0],
        in_frame: true,
        occluded: false,
        visible_fraction: 1.0,
        center_normalized: Vec2::ZERO,
        depth_m: 4.0,
    };
    vec![vec![g]; n]
}

fn bench(c: &mut Criterion) {
    let enc = Encoder::new(EncoderConfig::default(), 0).expect("encoder");
    let mut g = c.benchmark_group("embed_64x64");
    for n in [64usize, 256] {
        let b = images(n);
        g.throughput(Throughput::Elements(n as u64));
        g.bench_function(format!("batch_{n}"), |bch| {
            bch.iter(|| enc.embed(&b).expect("embed"))
        });
    }
    // Twice the channels (a recipe's `width = 2`).
    let wide = Encoder::new(EncoderConfig::default().scaled(2.0), 0).expect("encoder");
    let b = images(64);
    g.throughput(Throughput::Elements(64));
    g.bench_function("width_2_batch_64", |bch| {
        bch.iter(|| wide.embed(&b).expect("embed"))
    });
    // The same embeddings through the differentiable candle graph (the
    // path `embed` took before the per-image one).
    for (name, e) in [("graph_batch_64", &enc), ("graph_width_2_batch_64", &wide)] {
        g.bench_function(name, |bch| {
            bch.iter(|| {
                let x = images_to_tensor(&b, e.config(), e.device()).expect("tensor");
                e.net()
                    .embedding(&e.net().forward(&x).expect("forward"))
                    .expect("embedding")
            })
        });
    }
    g.finish();
    // Training steps at the default 64 px and at the shipped encoders'
    // 96 px; `*_2_slices`: the gradients in two slices side by side.
    for size in [64usize, 96] {
        let mut g = c.benchmark_group(format!("train_step_{size}x{size}"));
        g.sample_size(10);
        for (name, byol, shards) in [
            ("detection_byol_batch_64", true, 1),
            ("detection_only_batch_64", false, 1),
            ("detection_byol_batch_64_2_slices", true, 2),
        ] {
            let cfg = TrainConfig {
                byol_weight: if byol { 1.0 } else { 0.0 },
                grad_shards: shards,
                ..Default::default()
            };
            let n = cfg.batch;
            let enc = EncoderConfig {
                image_size: size,
                ..Default::default()
            };
            let mut tr = Trainer::new(enc, cfg, 1000, 0).expect("trainer");
            let x: Vec<f32> = (0..n * size * size * 3)
                .map(|i| ((i * 7919) % 251) as f32 / 255.0)
                .collect();
            let t = truth(n);
            g.throughput(Throughput::Elements(n as u64));
            g.bench_function(name, |bch| bch.iter(|| tr.step(&x, &t).expect("step")));
        }
        g.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
