//! Hover equilibrium: with the motors at hover speed and the hover command
//! (collective thrust = g, zero body rates), thrust balances gravity exactly,
//! so every preset must hold its position within 1 mm over 10 s of
//! simulated time (500 control steps at 50 Hz with RK4 sub-steps), and its
//! accelerometer must read `[0, 0, g]`.

use glam::DVec3;
use quad_dynamics::{GRAVITY_M_S2, QuadModel, QuadParams};

#[test]
fn every_preset_holds_hover_within_1mm_over_10s() {
    for name in QuadParams::PRESETS {
        let model = QuadModel::new(QuadParams::preset(name).unwrap()).unwrap();
        let start = DVec3::new(1.0, -2.0, 3.0);
        let mut s = model.hover_state(start, 0.7);
        let cmd = model.hover_command();
        let mut last = None;
        for _ in 0..500 {
            last = Some(model.step(&mut s, &cmd, 0.02).unwrap());
        }
        let drift = (s.pos_world - start).length();
        assert!(drift < 1e-3, "{name}: drifted {drift} m");
        let f = last.unwrap().specific_force_body_m_s2;
        assert!(
            (f - DVec3::new(0.0, 0.0, GRAVITY_M_S2)).length() < 1e-3,
            "{name}: accelerometer {f:?}"
        );
    }
}
