//! Quaternion norm: the attitude quaternion is renormalised after every
//! sub-step, so after 20 s of aggressive tumbling at the rate limits its
//! norm stays 1 to within 1e-12, and its rotation matrix stays orthonormal.

use glam::{DMat3, DVec3};
use quad_dynamics::{Command, QuadModel, QuadParams};

#[test]
fn quaternion_stays_unit_under_tumbling() {
    let model = QuadModel::new(QuadParams::agile_flight()).unwrap();
    let mut s = model.hover_state(DVec3::new(0.0, 0.0, 1000.0), 0.0);
    for k in 0..1000 {
        let phase = k as f32 * 0.05;
        let cmd = Command::CollectiveThrustBodyRates {
            thrust_m_s2: 15.0,
            body_rates_rad_s: [
                10.0 * phase.sin(),
                -10.0 * (1.3 * phase).cos(),
                4.0 * (0.7 * phase).sin(),
            ],
        };
        model.step(&mut s, &cmd, 0.02).unwrap();
        let n = s.quat_world_from_body.length();
        assert!((n - 1.0).abs() < 1e-12, "step {k}: |q| = {n}");
    }
    let r = DMat3::from_quat(s.quat_world_from_body);
    let err = (r.transpose() * r - DMat3::IDENTITY)
        .to_cols_array()
        .iter()
        .map(|x| x.abs())
        .fold(0.0, f64::max);
    assert!(err < 1e-12);
}
