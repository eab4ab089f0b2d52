//! Bitwise determinism: stepping a batch on 1 thread and on 2 threads gives
//! identical states, bit for bit (`f64::to_bits`), because each quadrotor is
//! stepped by the same sequential code wherever rayon schedules it.

use glam::DVec3;
use quad_dynamics::{Command, QuadModel, QuadParams, QuadState, StepOutput};

fn run(threads: usize) -> Vec<QuadState> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("test setup");
    pool.install(|| {
        let model = QuadModel::new(QuadParams::agile_flight()).expect("test setup");
        let n = 300;
        let mut states: Vec<QuadState> = (0..n)
            .map(|i| model.hover_state(DVec3::new(i as f64, 0.0, 5.0), 0.01 * i as f64))
            .collect();
        let mut out = vec![StepOutput::default(); n];
        for k in 0..100 {
            let cmds: Vec<Command> = (0..n)
                .map(|i| {
                    let a = (i * 7 + k) as f32 * 0.1;
                    Command::CollectiveThrustBodyRates {
                        thrust_m_s2: 9.0 + 3.0 * a.sin(),
                        body_rates_rad_s: [a.cos(), (2.0 * a).sin(), 0.5 * a.cos()],
                    }
                })
                .collect();
            model
                .step_batch(&mut states, &cmds, 0.02, &mut out)
                .expect("test setup");
        }
        states
    })
}

#[test]
fn one_thread_and_two_threads_give_identical_bits() {
    let a = run(1);
    let b = run(2);
    for (i, (x, y)) in a.iter().zip(&b).enumerate() {
        let (xv, yv) = (x.to_vector(), y.to_vector());
        for k in 0..xv.len() {
            assert_eq!(xv[k].to_bits(), yv[k].to_bits(), "quad {i} component {k}");
        }
    }
}
