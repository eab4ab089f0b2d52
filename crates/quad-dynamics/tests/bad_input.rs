//! Bad input never reaches the physics: a NaN or infinite command, invalid
//! parameters (non-positive mass, singular allocation, inverted limits), a
//! non-finite initial state, and a step whose result would be non-finite
//! each return a typed error naming the culprit, and leave the state
//! exactly as it was.

use glam::DVec3;
use quad_dynamics::{Command, QuadError, QuadModel, QuadParams, StepOutput};

fn bits(s: &quad_dynamics::QuadState) -> Vec<u64> {
    s.to_vector().iter().map(|x| x.to_bits()).collect()
}

#[test]
fn nan_and_infinite_commands_are_rejected_and_state_untouched() {
    let model = QuadModel::new(QuadParams::agile_flight()).unwrap();
    let mut s = model.hover_state(DVec3::new(0.0, 0.0, 2.0), 0.0);
    let before = bits(&s);
    let cases = [
        (
            Command::CollectiveThrustBodyRates {
                thrust_m_s2: f32::NAN,
                body_rates_rad_s: [0.0; 3],
            },
            "thrust_m_s2",
        ),
        (
            Command::CollectiveThrustBodyRates {
                thrust_m_s2: 9.8,
                body_rates_rad_s: [0.0, f32::INFINITY, 0.0],
            },
            "body_rates_rad_s[1]",
        ),
        (
            Command::RotorThrusts([1.0, 1.0, f32::NEG_INFINITY, 1.0]),
            "rotor_thrusts[2]",
        ),
    ];
    for (cmd, field) in cases {
        match model.step(&mut s, &cmd, 0.02) {
            Err(QuadError::NonFiniteCommand { field: f, .. }) => assert_eq!(f, field),
            other => panic!("expected NonFiniteCommand for {field}, got {other:?}"),
        }
        assert_eq!(bits(&s), before);
    }
}

#[test]
fn invalid_parameters_name_the_field() {
    let mut p = QuadParams::agile_flight();
    p.mass_kg = 0.0;
    assert!(matches!(
        p.validate(),
        Err(QuadError::InvalidParams {
            field: "mass_kg",
            ..
        })
    ));

    let mut p = QuadParams::agile_flight();
    p.rotor_xy_m = [[0.1, 0.1]; 4];
    assert!(matches!(
        QuadModel::new(p),
        Err(QuadError::InvalidParams {
            field: "rotor_xy_m",
            ..
        })
    ));

    let mut p = QuadParams::agile_flight();
    p.motor_omega_max_rad_s = 100.0; // below the minimum of 150
    assert!(matches!(
        p.validate(),
        Err(QuadError::InvalidParams {
            field: "motor_omega_max_rad_s",
            ..
        })
    ));

    // A nearly linear thrust curve (a vanishing quadratic term) is a valid
    // airframe: its speed range and hover speed follow from the line, not
    // from a cancelling quadratic formula (which gave 0 and then panicked).
    let mut p = QuadParams::flightmare();
    p.thrust_coeffs[0] = f64::MIN_POSITIVE;
    let m = QuadModel::new(p.clone()).expect("linear thrust curve");
    let s = m.hover_state(glam::DVec3::ZERO, 0.0);
    let hover_n = p.mass_kg * quad_dynamics::GRAVITY_M_S2 / 4.0;
    for w in s.rotor_speed_rad_s {
        let t = p.thrust_coeffs[1] * w + p.thrust_coeffs[2];
        assert!(
            (t - hover_n).abs() < 0.05 * hover_n,
            "{w} rad/s gives {t} N, want ~{hover_n} N"
        );
    }

    let mut p = QuadParams::agile_flight();
    p.body_rate_max_rad_s = [10.0, -1.0, 4.0];
    assert!(matches!(
        p.validate(),
        Err(QuadError::InvalidParams {
            field: "body_rate_max_rad_s",
            ..
        })
    ));

    let mut p = QuadParams::agile_flight();
    p.inertia_diag_kg_m2[2] = f64::NAN;
    assert!(matches!(
        p.validate(),
        Err(QuadError::InvalidParams {
            field: "inertia_diag_kg_m2",
            ..
        })
    ));

    assert!(matches!(
        QuadParams::preset("crazyflie"),
        Err(QuadError::UnknownPreset { .. })
    ));
}

#[test]
fn non_finite_states_are_reported_never_propagated() {
    let model = QuadModel::new(QuadParams::agile_flight()).unwrap();
    let cmd = model.hover_command();
    let mut s = model.hover_state(DVec3::ZERO, 0.0);
    s.vel_world.y = f64::NAN;
    assert!(matches!(
        model.step(&mut s, &cmd, 0.02),
        Err(QuadError::NonFiniteInitialState { field: "vel_world" })
    ));

    // Finite but absurd: the gyroscopic term ω×Jω overflows within the step.
    let mut s = model.hover_state(DVec3::ZERO, 0.0);
    s.body_rates_rad_s = DVec3::new(1e200, 1e200, 0.0);
    let before = bits(&s);
    assert!(matches!(
        model.step(&mut s, &cmd, 0.02),
        Err(QuadError::NonFiniteState { .. })
    ));
    assert_eq!(bits(&s), before);

    let mut s = model.hover_state(DVec3::ZERO, 0.0);
    assert!(matches!(
        model.step(&mut s, &cmd, 0.0),
        Err(QuadError::InvalidTimeStep { .. })
    ));
    assert!(matches!(
        model.step(&mut s, &cmd, f64::NAN),
        Err(QuadError::InvalidTimeStep { .. })
    ));
}

#[test]
fn batch_rejects_a_bad_command_by_index_and_steps_nobody() {
    let model = QuadModel::new(QuadParams::agile_flight()).unwrap();
    let mut states = vec![model.hover_state(DVec3::ZERO, 0.0); 4];
    let before: Vec<_> = states.iter().map(bits).collect();
    let mut cmds = vec![Command::RotorThrusts([3.0; 4]); 4];
    cmds[2] = Command::RotorThrusts([f32::NAN; 4]);
    let mut out = vec![StepOutput::default(); 4];
    match model.step_batch(&mut states, &cmds, 0.02, &mut out) {
        Err(QuadError::InBatch { index: 2, .. }) => {}
        other => panic!("expected InBatch {{ index: 2 }}, got {other:?}"),
    }
    assert_eq!(states.iter().map(bits).collect::<Vec<_>>(), before);
    let err = model
        .step_batch(&mut states, &cmds[..3], 0.02, &mut out)
        .unwrap_err();
    assert!(matches!(
        err,
        QuadError::BatchLength {
            what: "cmds",
            expected: 4,
            got: 3
        }
    ));
}

#[test]
fn out_of_limit_commands_are_clamped_and_reported() {
    let model = QuadModel::new(QuadParams::agile_flight()).unwrap();
    let mut s = model.hover_state(DVec3::new(0.0, 0.0, 5.0), 0.0);
    let cmd = Command::CollectiveThrustBodyRates {
        thrust_m_s2: 1000.0,
        body_rates_rad_s: [50.0, -50.0, 0.0],
    };
    let out = model.step(&mut s, &cmd, 0.02).unwrap();
    assert!(out.clamped);
    let (_, hi) = model.collective_thrust_range_m_s2();
    match out.applied.unwrap() {
        Command::CollectiveThrustBodyRates {
            thrust_m_s2,
            body_rates_rad_s,
        } => {
            assert_eq!(thrust_m_s2, hi as f32);
            assert_eq!(body_rates_rad_s, [10.0, -10.0, 0.0]);
        }
        other => panic!("{other:?}"),
    }
    let (lo, hi) = model.rotor_thrust_range_n();
    assert!(out.rotor_thrust_cmd_n.iter().all(|t| *t >= lo && *t <= hi));
}

#[test]
fn huge_time_steps_are_a_typed_error_not_a_hang() {
    let model = QuadModel::new(QuadParams::agile_flight()).unwrap();
    let start = model.hover_state(DVec3::new(0.0, 0.0, 5.0), 0.0);
    for dt in [1e7, 1e300] {
        let mut s = start;
        let e = model.step(&mut s, &model.hover_command(), dt).unwrap_err();
        assert!(
            matches!(e, quad_dynamics::QuadError::TooManySubsteps { .. }),
            "{dt}: {e}"
        );
        assert_eq!(s, start, "the state is left untouched");
        let e = model
            .step_rotor_thrusts(&start.to_vector(), [2.0; 4], dt)
            .unwrap_err();
        assert!(matches!(
            e,
            quad_dynamics::QuadError::TooManySubsteps { .. }
        ));
    }
    // The longest step allowed still runs.
    let mut s = start;
    model.step(&mut s, &model.hover_command(), 0.5).unwrap();
}

#[test]
fn a_vanishing_sub_step_is_rejected_by_validation() {
    for bad in [1e-12, 0.0, 0.5, f64::NAN] {
        let p = QuadParams {
            max_substep_s: bad,
            ..QuadParams::agile_flight()
        };
        let e = QuadModel::new(p).unwrap_err();
        assert!(e.to_string().contains("max_substep_s"), "{bad}: {e}");
    }
}
