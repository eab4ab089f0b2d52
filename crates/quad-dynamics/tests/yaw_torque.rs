//! Yaw-torque sign: a rotor with `rotor_spin = +1` pushes the body's yaw
//! positively (counter-clockwise seen from above, z up), so raising the
//! thrust of the `+1` rotors and lowering the `−1` rotors by the same amount
//! leaves the collective thrust and roll/pitch torque unchanged and makes
//! the yaw rate grow positive; a positive yaw-rate command turns the heading
//! counter-clockwise.

use glam::{DVec3, EulerRot};
use quad_dynamics::{Command, GRAVITY_M_S2, QuadModel, QuadParams};

#[test]
fn differential_thrust_on_positive_spin_rotors_yaws_positive() {
    for name in QuadParams::PRESETS {
        let p = QuadParams::preset(name).unwrap();
        let spin = p.rotor_spin;
        let model = QuadModel::new(p.clone()).unwrap();
        let mut s = model.hover_state(DVec3::new(0.0, 0.0, 10.0), 0.0);
        let hover = (p.mass_kg * GRAVITY_M_S2 / 4.0) as f32;
        let mut f = [hover; 4];
        for i in 0..4 {
            f[i] += 0.1 * spin[i] as f32;
        }
        for _ in 0..5 {
            model.step(&mut s, &Command::RotorThrusts(f), 0.02).unwrap();
        }
        assert!(
            s.body_rates_rad_s.z > 0.0,
            "{name}: yaw rate {}",
            s.body_rates_rad_s.z
        );
        assert!(s.body_rates_rad_s.x.abs() < 1e-9 && s.body_rates_rad_s.y.abs() < 1e-9);
    }
}

#[test]
fn positive_yaw_rate_command_turns_heading_counter_clockwise() {
    let model = QuadModel::new(QuadParams::agile_flight()).unwrap();
    let mut s = model.hover_state(DVec3::new(0.0, 0.0, 10.0), 0.0);
    let cmd = Command::CollectiveThrustBodyRates {
        thrust_m_s2: GRAVITY_M_S2 as f32,
        body_rates_rad_s: [0.0, 0.0, 1.0],
    };
    for _ in 0..25 {
        model.step(&mut s, &cmd, 0.02).unwrap();
    }
    let (yaw, _, _) = s.quat_world_from_body.to_euler(EulerRot::ZYX);
    assert!(yaw > 0.2, "heading {yaw} rad after 0.5 s at +1 rad/s");
}
