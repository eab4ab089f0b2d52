//! Gate passing and crashes from scripted straight flights. A drone coasting
//! level at 5 m/s along a gate's axis (thrust = g, zero rates, so it flies a
//! straight line) passes it when aimed at the centre, crashes into the
//! frame when aimed at a side bar, misses when aimed 2 m beside it, and
//! fails when flying through it backwards; a collision margin turns a pass
//! 0.1 m from the bar into a crash. Lap timing: on a two-gate
//! straight track flown at constant speed, the lap time is the distance to
//! the last gate divided by the speed, to within one control step.

use glam::DVec3;
use race_env::{
    EnvConfig, EpisodeEnd, Gate, RaceVecEnv, StartPose, StepBuffers, Track, VecEnv, WorldBox,
};

fn straight_track() -> Track {
    Track {
        name: "straight".into(),
        gates: vec![
            Gate::upright([0.0, 0.0, 2.0], 0.0),
            Gate::upright([6.0, 0.0, 2.0], 0.0),
        ],
        start: StartPose {
            position_m: [-5.0, 0.0, 2.0],
            yaw_deg: 0.0,
        },
        world_box: WorldBox::default(),
        laps: 1,
    }
}

/// Flies from `start` with velocity `vel` under the hover command until the
/// episode ends or 3 s pass; returns how it ended and the gates passed.
fn fly(start: [f64; 3], vel: [f64; 3]) -> (Option<EpisodeEnd>, usize, f64) {
    fly_with_margin(start, vel, 0.0)
}

/// [`fly`] with `collision_margin_m` added to the drone's radius.
fn fly_with_margin(
    start: [f64; 3],
    vel: [f64; 3],
    margin_m: f32,
) -> (Option<EpisodeEnd>, usize, f64) {
    let mut cfg = EnvConfig::for_track(straight_track());
    cfg.collision_margin_m = margin_m;
    cfg.init.jitter_m = 0.0;
    // No drag, so the coast is an exact straight line at constant speed.
    cfg.airframe.drag_n_s_m = [0.0; 3];
    let mut env = RaceVecEnv::new(cfg, 1, 0).expect("test step");
    let mut st = env.model().hover_state(DVec3::from_array(start), 0.0);
    st.vel_world = DVec3::from_array(vel);
    env.set_state(0, st).expect("test step");
    let hover = env.action_mapping().to_action(9.81, [0.0; 3]);
    let mut out = StepBuffers::new(1, env.obs_dim());
    let mut passed = 0;
    for _ in 0..150 {
        passed = env.gates_passed(0);
        env.step(&hover, &mut out).expect("test step");
        if let Some(e) = out.episodes.first() {
            return (Some(e.end), e.gates_passed, e.time_s);
        }
    }
    (None, env.gates_passed(0).max(passed), 3.0)
}

#[test]
fn through_the_centre_passes() {
    let (end, passed, _) = fly([-2.0, 0.0, 2.0], [5.0, 0.0, 0.0]);
    assert!(passed >= 1, "passed {passed}, end {end:?}");
    // It goes on through the second gate too and finishes the lap.
    assert_eq!(end, Some(EpisodeEnd::Finished));
}

#[test]
fn through_the_frame_crashes() {
    let (end, passed, _) = fly([-2.0, 0.875, 2.0], [5.0, 0.0, 0.0]);
    assert_eq!(end, Some(EpisodeEnd::GateCollision(0)));
    assert_eq!(passed, 0);
}

#[test]
fn a_collision_margin_turns_a_close_pass_into_a_crash() {
    // 0.5 m off-centre: the 0.15 m drone clears the bar (inner edge at
    // 0.75 m) by 0.1 m, which a 0.15 m margin does not leave.
    let close = [-2.0, 0.5, 2.0];
    let (end, passed, _) = fly_with_margin(close, [5.0, 0.0, 0.0], 0.0);
    assert_eq!((end, passed), (Some(EpisodeEnd::Finished), 2));
    let (end, passed, _) = fly_with_margin(close, [5.0, 0.0, 0.0], 0.15);
    assert_eq!((end, passed), (Some(EpisodeEnd::GateCollision(0)), 0));
    // Through the centre the margin changes nothing.
    let (end, _, _) = fly_with_margin([-2.0, 0.0, 2.0], [5.0, 0.0, 0.0], 0.15);
    assert_eq!(end, Some(EpisodeEnd::Finished));
}

#[test]
fn the_closest_pass_is_measured_from_the_opening_edge() {
    // A straight flight 0.3 m off-centre through both gates: 0.75 − 0.3 −
    // 0.15 = 0.3 m to spare at each.
    let mut cfg = EnvConfig::for_track(straight_track());
    cfg.init.jitter_m = 0.0;
    cfg.airframe.drag_n_s_m = [0.0; 3];
    let mut env = RaceVecEnv::new(cfg, 1, 0).expect("env");
    let mut st = env.model().hover_state(DVec3::new(-2.0, 0.3, 2.0), 0.0);
    st.vel_world = DVec3::new(5.0, 0.0, 0.0);
    env.set_state(0, st).expect("state");
    let hover = env.action_mapping().to_action(9.81, [0.0; 3]);
    let mut out = StepBuffers::new(1, env.obs_dim());
    for _ in 0..150 {
        env.step(&hover, &mut out).expect("step");
        if let Some(e) = out.episodes.first() {
            assert_eq!(e.end, EpisodeEnd::Finished);
            let c = e.min_gate_clearance_m.expect("gates passed");
            assert!((c - 0.3).abs() < 1e-3, "clearance {c}");
            return;
        }
    }
    panic!("the flight did not finish");
}

#[test]
fn a_margin_that_closes_the_gate_is_refused_by_name() {
    for bad in [-0.1, 0.6, f32::NAN] {
        let mut cfg = EnvConfig::for_track(straight_track());
        cfg.collision_margin_m = bad;
        let err = RaceVecEnv::new(cfg, 1, 0).expect_err("bad margin accepted");
        assert!(
            err.to_string().contains("collision_margin_m"),
            "{bad}: {err}"
        );
    }
}

#[test]
fn beside_the_gate_misses() {
    let (end, passed, _) = fly([-2.0, 2.0, 2.0], [5.0, 0.0, 0.0]);
    assert_eq!(end, Some(EpisodeEnd::MissedGate));
    assert_eq!(passed, 0);
}

#[test]
fn backwards_through_the_gate_fails() {
    let (end, passed, _) = fly([2.0, 0.0, 2.0], [-5.0, 0.0, 0.0]);
    assert_eq!(end, Some(EpisodeEnd::WrongDirection));
    assert_eq!(passed, 0);
}

#[test]
fn lap_time_of_a_scripted_flight() {
    // From x = −2 at 5 m/s, the last gate (x = 6) is reached after 1.6 s.
    let (end, passed, t) = fly([-2.0, 0.0, 2.0], [5.0, 0.0, 0.0]);
    assert_eq!((end, passed), (Some(EpisodeEnd::Finished), 2));
    // Timing resolution is one control step (0.02 s).
    assert!((t - 1.6).abs() <= 0.02 + 1e-9, "lap time {t}");
}
