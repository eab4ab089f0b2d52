//! Rendering throughput: views/s for batches of 256 drone poses around the
//! demo circle track, at 64×64 and 96×96, on whatever adapter wgpu picks
//! (lavapipe on a machine without GPU). Includes the readback and the
//! RGBA → `[N, H, W, 3]` unpacking.
//!
//! `cargo bench -p gate-render --bench render`

// criterion_group! generates an undocumented public function.
#![allow(missing_docs)]

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use gate_render::{
    CameraConfig, ImageBatch, Pose, RenderSettings, Renderer, RendererConfig, Scene,
};
use glam::{Quat, Vec3};

fn poses(n: usize) -> Vec<Pose> {
    (0..n)
        .map(|i| {
            let t = i as f32 / n as f32 * std::f32::consts::TAU;
            let yaw = t + std::f32::consts::FRAC_PI_2;
            Pose::new(
                Vec3::new(6.0 * t.cos(), 6.0 * t.sin(), 2.5),
                Quat::from_rotation_z(yaw) * Quat::from_rotation_y(0.5),
            )
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("render_batch_256");
    g.sample_size(10);
    let n = 256;
    g.throughput(Throughput::Elements(n as u64));
    for side in [64u32, 96] {
        let camera = CameraConfig {
            width: side,
            height: side,
            ..Default::default()
        };
        let mut r = Renderer::new(RendererConfig {
            camera,
            ..Default::default()
        })
        .expect("adapter");
        r.set_scene(&Scene::demo_circle()).expect("scene");
        let p = poses(n);
        let mut out = ImageBatch::default();
        let s = RenderSettings::default();
        g.bench_function(format!("{side}x{side}"), |b| {
            b.iter(|| r.render_into(&p, &s, &mut out).expect("render"))
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
