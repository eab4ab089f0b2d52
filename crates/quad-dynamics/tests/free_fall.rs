//! Free fall: with zero rotor thrust and no drag, the height follows
//! `z(t) = z0 − ½gt²` (RK4 is exact on this quadratic); with linear drag the
//! vertical speed follows `v(t) = −(mg/d)(1 − e^{−d t/m})` and tends to the
//! terminal velocity `−mg/d`.

use glam::DVec3;
use quad_dynamics::{Command, GRAVITY_M_S2, QuadModel, QuadParams};

#[test]
fn zero_thrust_falls_as_half_g_t_squared() {
    // The CPC airframe's rotors can produce exactly zero thrust and it has no drag.
    let model = QuadModel::new(QuadParams::cpc()).unwrap();
    let mut s = model.hover_state(DVec3::new(0.0, 0.0, 100.0), 0.0);
    let cmd = Command::RotorThrusts([0.0; 4]);
    let dt = 0.02;
    for k in 1..=100 {
        model.step(&mut s, &cmd, dt).unwrap();
        let t = k as f64 * dt;
        let expected = 100.0 - 0.5 * GRAVITY_M_S2 * t * t;
        assert!(
            (s.pos_world.z - expected).abs() < 1e-9,
            "t={t}: z={} expected {expected}",
            s.pos_world.z
        );
        assert!((s.vel_world.z + GRAVITY_M_S2 * t).abs() < 1e-9);
    }
}

#[test]
fn drag_gives_the_exponential_approach_to_terminal_velocity() {
    let mut p = QuadParams::agile_flight();
    p.motor_omega_min_rad_s = 0.0; // allow zero thrust
    let (m, d) = (p.mass_kg, p.drag_n_s_m[2]);
    let model = QuadModel::new(p).unwrap();
    let mut s = model.hover_state(DVec3::new(0.0, 0.0, 1000.0), 0.0);
    s.rotor_speed_rad_s = [0.0; 4];
    let cmd = Command::RotorThrusts([0.0; 4]);
    let v_term = -m * GRAVITY_M_S2 / d;
    let dt = 0.02;
    for k in 1..=1500 {
        model.step(&mut s, &cmd, dt).unwrap();
        let t = k as f64 * dt;
        let expected = v_term * (1.0 - (-d * t / m).exp());
        assert!(
            (s.vel_world.z - expected).abs() < 1e-6,
            "t={t}: v={} expected {expected}",
            s.vel_world.z
        );
    }
    assert!((s.vel_world.z - v_term).abs() < 1e-3 * v_term.abs());
}
