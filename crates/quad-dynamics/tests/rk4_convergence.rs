//! RK4 convergence order: for a smooth right-hand side (constant rotor
//! thrust commands within range, first-order motors, drag, a tumbling
//! attitude) the global error of RK4 scales as h⁴, so halving the sub-step
//! divides the error by ≈ 16; explicit Euler's by ≈ 2. Errors are measured
//! against a run with a 64× finer sub-step.

use glam::DVec3;
use quad_dynamics::{Command, Integrator, QuadModel, QuadParams, QuadState};

fn run(integrator: Integrator, h: f64) -> QuadState {
    let mut p = QuadParams::agile_flight();
    p.max_substep_s = h;
    let mut model = QuadModel::new(p).expect("test setup");
    model.integrator = integrator;
    let mut s = model.hover_state(DVec3::new(0.0, 0.0, 10.0), 0.3);
    s.vel_world = DVec3::new(3.0, -1.0, 0.5);
    s.body_rates_rad_s = DVec3::new(2.0, -1.5, 0.8);
    let cmd = Command::RotorThrusts([2.5, 1.4, 2.0, 1.7]);
    for _ in 0..25 {
        model.step(&mut s, &cmd, 0.04).expect("test setup");
    }
    s
}

fn error(a: &QuadState, b: &QuadState) -> f64 {
    (a.to_vector() - b.to_vector()).norm()
}

#[test]
fn rk4_error_ratio_is_about_16_and_euler_about_2() {
    let h = 0.01;
    for (integrator, expected, tol) in [(Integrator::Rk4, 16.0, 2.5), (Integrator::Euler, 2.0, 0.3)]
    {
        let reference = run(integrator, h / 64.0);
        let e1 = error(&run(integrator, h), &reference);
        let e2 = error(&run(integrator, h / 2.0), &reference);
        let ratio = e1 / e2;
        assert!(
            (ratio - expected).abs() < tol,
            "{integrator:?}: error {e1:e} -> {e2:e}, ratio {ratio}"
        );
    }
}
