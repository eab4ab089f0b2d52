//! The first-order motor lag is integrated in closed form: after one control
//! step the motor speeds are `Ω_cmd + (Ω₀ − Ω_cmd)·e^(−t/τ)` for any time
//! constant, including those an explicit integrator gets wrong or diverges on
//! (sub-step/τ between 1 and 4 at the default 2.5 ms sub-step), and the
//! rigid body flies as it does with a sub-step a hundred times finer.

use glam::DVec3;
use quad_dynamics::{Command, QuadModel, QuadParams, QuadState};

/// Rotor thrust commands well inside the range (a climb with some torque).
const CMD_N: [f32; 4] = [6.0, 5.0, 5.5, 4.5];

fn model(tau_s: f64, substep_s: f64) -> QuadModel {
    let mut p = QuadParams::agile_flight();
    p.motor_tau_s = tau_s;
    p.max_substep_s = substep_s;
    QuadModel::new(p).expect("valid parameters")
}

fn fly(m: &QuadModel, dt_s: f64, steps: usize) -> QuadState {
    let mut s = m.hover_state(DVec3::new(0.0, 0.0, 5.0), 0.0);
    for _ in 0..steps {
        m.step(&mut s, &Command::RotorThrusts(CMD_N), dt_s)
            .expect("a climb within the limits steps");
    }
    s
}

#[test]
fn motor_speeds_follow_the_closed_form_for_every_lag() {
    let h = 0.0025;
    for k in 0..=24 {
        // τ from 0.5 ms to 2 ms: sub-step/τ from 5 down to 1.25.
        let tau = 0.0005 + 0.0015 * k as f64 / 24.0;
        let m = model(tau, h);
        let s0 = m.hover_state(DVec3::new(0.0, 0.0, 5.0), 0.0);
        for (dt, steps) in [(0.0025, 1), (0.01, 1), (0.02, 3)] {
            let s = fly(&m, dt, steps);
            let t = dt * steps as f64;
            for i in 0..4 {
                let cmd = m.thrust_to_speed(CMD_N[i] as f64);
                let want = cmd + (s0.rotor_speed_rad_s[i] - cmd) * (-t / tau).exp();
                let got = s.rotor_speed_rad_s[i];
                assert!(
                    (got - want).abs() < 1e-9 * want.abs(),
                    "tau {tau} s, dt {dt} s x {steps}, rotor {i}: {got} rad/s, closed form {want}"
                );
            }
        }
    }
}

#[test]
fn the_body_flies_as_with_a_hundred_times_finer_substep() {
    for tau in [0.0005, 0.00065, 0.0009, 0.001, 0.0015, 0.033] {
        let coarse = fly(&model(tau, 0.0025), 0.01, 20);
        let fine = fly(&model(tau, 0.000025), 0.01, 20);
        let dv = (coarse.vel_world - fine.vel_world).length();
        let dp = (coarse.pos_world - fine.pos_world).length();
        let dw = (coarse.body_rates_rad_s - fine.body_rates_rad_s).length();
        assert!(
            dv < 1e-3 && dp < 1e-4 && dw < 1e-3,
            "tau {tau} s: |dv| {dv:e} m/s, |dp| {dp:e} m, |dw| {dw:e} rad/s"
        );
        assert!(coarse.vel_world.z > 1.0, "the climb is flown: {coarse:?}");
    }
}
