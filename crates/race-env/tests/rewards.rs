//! Rewards: the progress term is positive flying toward the target gate and
//! negative flying away from it; the perception term is largest with the
//! gate centred in the image and zero with the gate behind the camera; the
//! crash penalty and gate bonus appear exactly on those events.

use glam::DVec3;
use race_env::{
    EnvConfig, Gate, ProgressMode, RaceVecEnv, RewardConfig, StartPose, StepBuffers, Track, VecEnv,
    WorldBox,
};

fn env_with(reward: RewardConfig) -> RaceVecEnv {
    let track = Track {
        name: "pair".into(),
        gates: vec![
            Gate::upright([5.0, 0.0, 2.0], 0.0),
            Gate::upright([10.0, 0.0, 2.0], 0.0),
        ],
        start: StartPose {
            position_m: [-5.0, 0.0, 2.0],
            yaw_deg: 0.0,
        },
        world_box: WorldBox::default(),
        laps: 1,
    };
    let mut cfg = EnvConfig::for_track(track);
    cfg.reward = reward;
    cfg.init.jitter_m = 0.0;
    RaceVecEnv::new(cfg, 1, 0).expect("test step")
}

fn reward_moving(env: &mut RaceVecEnv, vx: f64, yaw: f64) -> f32 {
    let mut st = env.model().hover_state(DVec3::new(-2.0, 0.0, 2.0), yaw);
    st.vel_world = DVec3::new(vx, 0.0, 0.0);
    env.set_state(0, st).expect("test step");
    let hover = env.action_mapping().to_action(9.81, [0.0; 3]);
    let mut out = StepBuffers::new(1, env.obs_dim());
    env.step(&hover, &mut out).expect("test step");
    out.rewards[0]
}

#[test]
fn progress_is_positive_toward_the_gate_and_negative_away() {
    let only_progress = RewardConfig {
        progress: 1.0,
        perception: 0.0,
        body_rate: 0.0,
        crash: 0.0,
        gate: 0.0,
        ..RewardConfig::default()
    };
    let mut env = env_with(only_progress);
    let toward = reward_moving(&mut env, 3.0, 0.0);
    let away = reward_moving(&mut env, -3.0, 0.0);
    // 3 m/s for 0.02 s along the centre line: ≈ 0.06 m of progress.
    assert!((toward - 0.06).abs() < 0.005, "toward {toward}");
    assert!((away + 0.06).abs() < 0.005, "away {away}");
}

#[test]
fn gate_distance_progress_still_points_at_the_gate_after_an_overshoot() {
    let cfg = |mode| RewardConfig {
        progress_mode: mode,
        progress: 1.0,
        perception: 0.0,
        body_rate: 0.0,
        crash: 0.0,
        gate: 0.0,
    };
    // On the centre line both modes agree.
    let mut env = env_with(cfg(ProgressMode::GateDistance));
    let toward = reward_moving(&mut env, 3.0, 0.0);
    assert!((toward - 0.06).abs() < 0.005, "toward {toward}");
    // Beside the gate, level with its plane but 3 m to its side, moving
    // sideways towards its centre: the capped centre line gives nothing,
    // the gate distance rewards the approach.
    let sideways = |env: &mut RaceVecEnv| {
        let mut st = env.model().hover_state(DVec3::new(4.9, 3.0, 2.0), 0.0);
        st.vel_world = DVec3::new(0.0, -3.0, 0.0);
        env.set_state(0, st).expect("test step");
        let hover = env.action_mapping().to_action(9.81, [0.0; 3]);
        let mut out = StepBuffers::new(1, env.obs_dim());
        env.step(&hover, &mut out).expect("test step");
        out.rewards[0]
    };
    let mut line = env_with(cfg(ProgressMode::CenterLine));
    let r_line = sideways(&mut line);
    let r_dist = sideways(&mut env);
    assert!(r_line.abs() < 1e-3, "centre line beside the gate: {r_line}");
    assert!(
        (r_dist - 0.06).abs() < 0.006,
        "gate distance beside the gate: {r_dist}"
    );
}

#[test]
fn perception_term_rewards_looking_at_the_gate() {
    let only_perception = RewardConfig {
        progress: 0.0,
        perception: 1.0,
        body_rate: 0.0,
        crash: 0.0,
        gate: 0.0,
        ..RewardConfig::default()
    };
    let mut env = env_with(only_perception);
    // Warm up the image-velocity estimate with two steps at rest each.
    let facing = {
        reward_moving(&mut env, 0.0, 0.0);
        reward_moving(&mut env, 0.0, 0.0)
    };
    let behind = reward_moving(&mut env, 0.0, std::f64::consts::PI);
    assert!(facing > 0.3 && facing <= 1.0, "facing {facing}");
    assert_eq!(behind, 0.0);
}

#[test]
fn crash_penalty_and_gate_bonus_fire_on_their_events() {
    let events = RewardConfig {
        progress: 0.0,
        perception: 0.0,
        body_rate: 0.0,
        crash: 5.0,
        gate: 2.0,
        ..RewardConfig::default()
    };
    let mut env = env_with(events);
    let hover = env.action_mapping().to_action(9.81, [0.0; 3]);
    let mut out = StepBuffers::new(1, env.obs_dim());
    // Just before gate 0, fast toward it: the next step passes it.
    let mut st = env.model().hover_state(DVec3::new(4.95, 0.0, 2.0), 0.0);
    st.vel_world = DVec3::new(5.0, 0.0, 0.0);
    env.set_state(0, st).expect("test step");
    env.step(&hover, &mut out).expect("test step");
    assert_eq!(out.rewards[0], 2.0);
    // Into the floor.
    let mut st = env.model().hover_state(DVec3::new(7.0, 0.0, 0.2), 0.0);
    st.vel_world = DVec3::new(0.0, 0.0, -5.0);
    env.set_state(0, st).expect("test step");
    env.step(&hover, &mut out).expect("test step");
    assert_eq!(out.rewards[0], -5.0);
    assert!(out.terminated[0] && !out.truncated[0]);
    assert_eq!(out.episodes.len(), 1);
}
