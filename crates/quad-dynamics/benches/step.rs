//! Throughput of the dynamics: one 50 Hz control step (8 RK4 sub-steps with
//! the body-rate controller at each) on one thread, and a batch of 1024
//! quadrotors stepped with rayon on all cores.
//!
//! `cargo bench -p quad-dynamics --bench step`

// criterion_group! generates an undocumented public function.
#![allow(missing_docs)]

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use glam::DVec3;
use quad_dynamics::{Command, QuadModel, QuadParams, StepOutput};
use std::hint::black_box;

fn commands(n: usize) -> Vec<Command> {
    (0..n)
        .map(|i| {
            let a = i as f32 * 0.37;
            Command::CollectiveThrustBodyRates {
                thrust_m_s2: 9.81 + a.sin(),
                body_rates_rad_s: [0.5 * a.cos(), 0.5 * a.sin(), 0.2],
            }
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let model = QuadModel::new(QuadParams::agile_flight()).expect("valid preset");
    let mut g = c.benchmark_group("control_step");
    g.throughput(Throughput::Elements(1));
    let cmd = commands(1)[0];
    let start = model.hover_state(DVec3::new(0.0, 0.0, 100.0), 0.0);
    g.bench_function("single_rk4", |b| {
        let mut s = start;
        b.iter(|| {
            // Reset every 500 steps so the state stays physical.
            if s.pos_world.z < 0.0 || s.pos_world.z > 200.0 {
                s = start;
            }
            black_box(model.step(&mut s, black_box(&cmd), 0.02).expect("finite"))
        })
    });
    let n = 1024;
    g.throughput(Throughput::Elements(n as u64));
    let cmds = commands(n);
    g.bench_function("batch_1024_rayon", |b| {
        let mut states = vec![start; n];
        let mut out = vec![StepOutput::default(); n];
        let mut k = 0;
        b.iter(|| {
            k += 1;
            if k % 200 == 0 {
                states.fill(start);
            }
            model
                .step_batch(&mut states, &cmds, 0.02, &mut out)
                .expect("finite");
            black_box(&out);
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
