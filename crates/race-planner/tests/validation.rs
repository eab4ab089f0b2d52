//! The time-optimal planner's validations:
//!
//! 1. the optimal rotor commands, replayed open loop through
//!    `quad_dynamics::QuadModel::step`, stay on the planned path and fly the
//!    lap by `race_env`'s own rules (every gate passed, no collision);
//! 2. the lap is no faster than the point-mass relaxation (thrust-norm
//!    bound, drag) and within 10 % of it;
//! 3. refining the time grid changes the lap time by less than 1 %;
//! 4. on a straight two-gate track the point mass matches the bang-bang
//!    closed form, and the quadrotor is a little slower (it must first tilt);
//!
//! and two initialisations converge to the same lap within 1 %.

use quad_dynamics::QuadParams;
use race_env::{Gate, StartPose, Track, WorldBox};
use race_planner::analytic::straight_line_min_time_s;
use race_planner::{Initialisation, PlannerConfig, PointMassModel, plan, point_mass_lap};

fn coarse() -> PlannerConfig {
    PlannerConfig {
        intervals_per_m: 1.0,
        ..Default::default()
    }
}

#[test]
fn circle_lap_replays_and_is_bounded_by_the_point_mass() {
    let track = Track::circle();
    let p = plan(&track, &QuadParams::agile_flight(), &coarse()).unwrap();
    assert_eq!(p.solver_status, "converged");
    let v = &p.validation;
    assert!(v.passed(), "replay ended with {}", v.end);
    assert_eq!(v.gates_passed, track.gates.len());
    assert!(
        v.max_position_error_m < 0.03,
        "replay drifted {} m",
        v.max_position_error_m
    );
    assert!(
        v.closest_frame_m > 0.0,
        "touched a frame: {}",
        v.closest_frame_m
    );
    let judged = v.judged_lap_time_s.unwrap();
    assert!(
        (judged - p.lap_time_s).abs() < 0.01,
        "judged {judged} vs planned {}",
        p.lap_time_s
    );
    assert!(
        p.lap_time_s >= p.point_mass_bound_s,
        "{} < bound {}",
        p.lap_time_s,
        p.point_mass_bound_s
    );
    assert!(
        p.lap_time_s <= 1.10 * p.point_mass_bound_s,
        "{} more than 10 % above the bound {}",
        p.lap_time_s,
        p.point_mass_bound_s
    );
}

#[test]
fn refining_the_grid_changes_the_lap_by_less_than_one_percent() {
    let track = Track::circle();
    let params = QuadParams::agile_flight();
    let a = plan(&track, &params, &coarse()).unwrap();
    let fine = PlannerConfig {
        intervals_per_m: 2.0,
        ..Default::default()
    };
    let b = plan(&track, &params, &fine).unwrap();
    assert!(b.segment_intervals.iter().sum::<usize>() > a.segment_intervals.iter().sum::<usize>());
    let rel = (a.lap_time_s - b.lap_time_s).abs() / b.lap_time_s;
    assert!(
        rel < 0.01,
        "coarse {} vs fine {} ({:.2} %)",
        a.lap_time_s,
        b.lap_time_s,
        100.0 * rel
    );
}

#[test]
fn two_initialisations_reach_the_same_lap() {
    let track = Track::circle();
    let params = QuadParams::agile_flight();
    let a = plan(&track, &params, &coarse()).unwrap();
    let other = PlannerConfig {
        initialisation: Initialisation::FixedHeadingSlower,
        ..coarse()
    };
    let b = plan(&track, &params, &other).unwrap();
    assert!(b.validation.passed());
    let rel = (a.lap_time_s - b.lap_time_s).abs() / a.lap_time_s;
    assert!(
        rel < 0.01,
        "{} vs {} ({:.2} %)",
        a.lap_time_s,
        b.lap_time_s,
        100.0 * rel
    );
}

/// Two small gates on the x axis at the start's height: the lap is a dash
/// from hover to x = 8 m with a free final velocity.
fn straight() -> Track {
    let gate = |x: f32| Gate {
        opening_m: 0.5,
        ..Gate::upright([x, 0.0, 2.5], 0.0)
    };
    Track {
        name: "straight".into(),
        gates: vec![gate(4.0), gate(8.0)],
        start: StartPose {
            position_m: [0.0, 0.0, 2.5],
            yaw_deg: 0.0,
        },
        world_box: WorldBox {
            min_m: [-2.0, -3.0, 0.0],
            max_m: [12.0, 3.0, 6.0],
        },
        laps: 1,
    }
}

#[test]
fn straight_track_matches_the_bang_bang_solution() {
    let params = QuadParams::agile_flight();
    let pm = PointMassModel::relaxation_of(&params);
    let analytic = straight_line_min_time_s(8.0, pm.accel_max_m_s2, pm.drag_per_s).unwrap();
    let cfg = PlannerConfig {
        intervals_per_m: 3.0,
        ..Default::default()
    };
    let (problem, traj, report) = point_mass_lap(&straight(), &params, &cfg).unwrap();
    assert_eq!(report.status, "converged");
    let t_pm = traj.duration_s(&problem);
    assert!(
        (t_pm - analytic).abs() / analytic < 0.01,
        "point mass {t_pm} vs bang-bang {analytic}"
    );
    let p = plan(&straight(), &params, &cfg).unwrap();
    assert!(p.validation.passed(), "{}", p.validation.end);
    assert!(
        p.lap_time_s >= analytic * 0.999,
        "{} beats the bang-bang {analytic}",
        p.lap_time_s
    );
    // The quadrotor starts level: it loses at most the time to tilt its
    // thrust to the bang-bang direction at the body-rate limit, plus the
    // motor lag twice over.
    let tilt_rad = (quad_dynamics::GRAVITY_M_S2 / pm.accel_max_m_s2).acos();
    let overhead_s = tilt_rad / params.body_rate_max_rad_s[1] + 2.0 * params.motor_tau_s;
    assert!(
        p.lap_time_s <= analytic + overhead_s,
        "{} vs bang-bang {analytic} + tilt {overhead_s}",
        p.lap_time_s
    );
}

#[test]
fn closed_form_matches_its_no_drag_limit() {
    let t = straight_line_min_time_s(10.0, 20.0, 0.0).unwrap();
    let ah = (400.0f64 - 9.81 * 9.81).sqrt();
    assert!((t - (20.0 / ah).sqrt()).abs() < 1e-12);
    let t_drag = straight_line_min_time_s(10.0, 20.0, 1e-9).unwrap();
    assert!((t_drag - t).abs() < 1e-6);
    assert!(straight_line_min_time_s(10.0, 9.0, 0.1).is_none());
}

#[test]
fn a_gate_too_small_for_the_drone_is_a_typed_error() {
    let mut track = Track::circle();
    track.gates[2].opening_m = 0.3;
    let err = plan(&track, &QuadParams::agile_flight(), &coarse()).unwrap_err();
    assert!(
        matches!(
            err,
            race_planner::PlannerError::UnreachableGate { gate: 2, .. }
        ),
        "{err}"
    );
}

#[test]
fn an_airframe_that_cannot_hover_is_rejected() {
    let mut params = QuadParams::agile_flight();
    params.rotor_thrust_max_n = 1.5;
    let err = plan(&Track::circle(), &params, &coarse()).unwrap_err();
    assert!(
        matches!(err, race_planner::PlannerError::Dynamics(_)),
        "{err}"
    );
}

#[test]
fn bad_settings_name_their_field() {
    let cfg = PlannerConfig {
        dt_bounds_s: (0.1, 0.05),
        ..Default::default()
    };
    let err = plan(&Track::circle(), &QuadParams::agile_flight(), &cfg).unwrap_err();
    assert!(err.to_string().contains("dt_bounds_s"), "{err}");
}
