//! Body-rate step response. The controller `τ = J·K·(ω_cmd − ω) + ω×Jω`
//! cancels the gyroscopic term, so without motor lag each axis is the
//! first-order system `ω̇ = K(ω_cmd − ω)`, which reaches 90 % of a step in
//! `ln(10)/K`. A first-order motor lag `τ_m` delays the torque; the closed
//! loop `τ_m s² + s + K` then reaches 90 % no later than `ln(10)/K + 3τ_m`
//! (the lag's 95 % time added to the lag-free response). We allow one
//! control step on top for the zero-order hold of the command, and require
//! the rate to settle within 2 % after one second.

use glam::DVec3;
use quad_dynamics::{Command, GRAVITY_M_S2, QuadModel, QuadParams};

#[test]
fn roll_rate_step_reaches_90_percent_within_the_derived_bound_and_settles() {
    for name in QuadParams::PRESETS {
        let p = QuadParams::preset(name).unwrap();
        let k = p.rate_gain[0];
        let dt = 0.005;
        let bound = 10f64.ln() / k + 3.0 * p.motor_tau_s + dt;
        let model = QuadModel::new(p).unwrap();
        let mut s = model.hover_state(DVec3::new(0.0, 0.0, 50.0), 0.0);
        let target = 3.0;
        let cmd = Command::CollectiveThrustBodyRates {
            thrust_m_s2: GRAVITY_M_S2 as f32,
            body_rates_rad_s: [target as f32, 0.0, 0.0],
        };
        let mut t90 = None;
        let mut t = 0.0;
        while t < 1.0 {
            model.step(&mut s, &cmd, dt).unwrap();
            t += dt;
            if t90.is_none() && s.body_rates_rad_s.x >= 0.9 * target {
                t90 = Some(t);
            }
        }
        let t90 = t90.unwrap_or(f64::INFINITY);
        assert!(t90 <= bound, "{name}: 90% at {t90} s, bound {bound} s");
        let err = (s.body_rates_rad_s.x - target).abs();
        assert!(
            err < 0.02 * target,
            "{name}: roll rate {} after 1 s",
            s.body_rates_rad_s.x
        );
        assert!(
            s.body_rates_rad_s.y.abs() < 0.05 && s.body_rates_rad_s.z.abs() < 0.05,
            "{name}: cross-axis {:?}",
            s.body_rates_rad_s
        );
    }
}
