//! Thrust-to-weight of each preset: four rotors at their maximum thrust
//! divided by the weight must match the airframe's documented figure
//! (agile_flight ≈ 4.6 from 4·8.5 N / (0.752 kg·g); cpc 3.3 from
//! 4·6.88 N / (0.85 kg·g); flightmare ≈ 6.27 from its thrust curve at
//! 2000 rad/s), and the collective-thrust range the env maps actions onto
//! must be `[4·T_min, 4·T_max]/m`.

use quad_dynamics::{GRAVITY_M_S2, QuadModel, QuadParams};

#[test]
fn presets_have_their_documented_thrust_to_weight() {
    let cases = [
        ("agile_flight", 4.61, 0.01),
        ("cpc", 3.30, 0.005),
        ("flightmare", 6.27, 0.01),
    ];
    for (name, twr, tol) in cases {
        let p = QuadParams::preset(name).unwrap();
        assert!(
            (p.thrust_to_weight() - twr).abs() < tol,
            "{name}: {}",
            p.thrust_to_weight()
        );
        let m = QuadModel::new(p.clone()).unwrap();
        let (_, hi) = m.collective_thrust_range_m_s2();
        assert!((hi / GRAVITY_M_S2 - p.thrust_to_weight()).abs() < 1e-12);
    }
}
