//! Rewards: the progress term is positive flying toward the target gate and
//! negative flying away from it; the perception term is largest with the
//! gate centred in the image and zero with the gate behind the camera; the
//! crash penalty and gate bonus appear exactly on those events; the
//! perception-scaled progress pays forward progress by how central the gate
//! is in the image.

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
        ..RewardConfig::default()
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
fn reference_progress_follows_the_reference_path_not_the_gate_centres() {
    let cfg = RewardConfig {
        progress_mode: ProgressMode::Reference,
        progress: 1.0,
        perception: 0.0,
        body_rate: 0.0,
        crash: 0.0,
        gate: 0.0,
        ..RewardConfig::default()
    };
    // Without a path the env refuses the mode, naming the field.
    let track = env_with(RewardConfig::default()).config().track.clone();
    let mut bad = EnvConfig::for_track(track.clone());
    bad.reward = cfg;
    let e = RaceVecEnv::new(bad.clone(), 1, 0).unwrap_err().to_string();
    assert!(e.contains("reference_path_m"), "{e}");
    // A path that swings 2 m to the side between the start and gate 0
    // (through (0, 2, 2)) and then runs straight through both gates.
    let mut path = Vec::new();
    for k in 0..=50 {
        let x = -5.0 + 10.0 * k as f32 / 50.0;
        let y = 2.0 * (1.0 - (x / 5.0).powi(2)).max(0.0);
        path.push([x, y, 2.0]);
    }
    for k in 1..=50 {
        path.push([5.0 + 5.0 * k as f32 / 50.0, 0.0, 2.0]);
    }
    bad.reference_path_m = path;
    let mut env = RaceVecEnv::new(bad, 1, 0).expect("env with a reference path");
    let step_from = |env: &mut RaceVecEnv, p: DVec3, v: DVec3| {
        let mut st = env.model().hover_state(p, 0.0);
        st.vel_world = v;
        env.set_state(0, st).expect("test step");
        let hover = env.action_mapping().to_action(9.81, [0.0; 3]);
        let mut out = StepBuffers::new(1, env.obs_dim());
        env.step(&hover, &mut out).expect("test step");
        out.rewards[0]
    };
    // On the swing's crest, moving along it (+x) earns ≈ its speed × dt;
    // moving straight at gate 0's centre from there earns less than that.
    let along = step_from(
        &mut env,
        DVec3::new(0.0, 2.0, 2.0),
        DVec3::new(3.0, 0.0, 0.0),
    );
    assert!((along - 0.06).abs() < 0.006, "along the path: {along}");
    let d = DVec3::new(5.0, -2.0, 0.0).normalize() * 3.0;
    let at_gate = step_from(&mut env, DVec3::new(0.0, 2.0, 2.0), d);
    assert!(
        at_gate < 0.95 * along,
        "straight at the gate {at_gate} vs along {along}"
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
fn perception_velocity_scales_the_image_motion_penalty() {
    let cfg = |k| RewardConfig {
        progress: 0.0,
        perception: 1.0,
        perception_velocity: k,
        body_rate: 0.0,
        crash: 0.0,
        gate: 0.0,
        ..RewardConfig::default()
    };
    // Six steps facing the gate while commanding a yaw rate: the last
    // step's reward, with the gate's image moving (or not) between steps.
    let last_reward = |k, yaw_rate: f32| {
        let mut env = env_with(cfg(k));
        let st = env.model().hover_state(DVec3::new(-2.0, 0.0, 2.0), 0.0);
        env.set_state(0, st).expect("test step");
        let a = env.action_mapping().to_action(9.81, [0.0, 0.0, yaw_rate]);
        let mut out = StepBuffers::new(1, env.obs_dim());
        for _ in 0..6 {
            env.step(&a, &mut out).expect("test step");
        }
        out.rewards[0]
    };
    let (still0, still1) = (last_reward(0.0, 0.0), last_reward(1.0, 0.0));
    let (turn0, turn1) = (last_reward(0.0, 3.0), last_reward(1.0, 3.0));
    assert!(still1 > 0.3, "hovering, facing the gate: {still1}");
    assert!(
        still1 > 0.95 * still0,
        "a still image is barely penalised: k = 1 {still1} vs k = 0 {still0}"
    );
    assert!(
        turn0 > 0.3,
        "k = 0 rewards the image position alone: {turn0}"
    );
    assert!(
        turn1 < 0.5 * turn0,
        "turning, the image moves: k = 1 {turn1} vs k = 0 {turn0}"
    );
    // A negative or NaN coefficient is refused, naming the field.
    for k in [-1.0, f32::NAN] {
        let mut bad =
            EnvConfig::for_track(env_with(RewardConfig::default()).config().track.clone());
        bad.reward.perception_velocity = k;
        let err = RaceVecEnv::new(bad, 1, 0).expect_err("bad coefficient");
        assert!(err.to_string().contains("perception_velocity"), "{err}");
    }
}

#[test]
fn perception_progress_pays_forward_progress_for_a_gate_in_view() {
    let cfg = |beta| RewardConfig {
        progress: 1.0,
        perception: 0.0,
        perception_progress: beta,
        body_rate: 0.0,
        crash: 0.0,
        gate: 0.0,
        ..RewardConfig::default()
    };
    let mut paper = env_with(cfg(0.0));
    let mut gated = env_with(cfg(1.0));
    let mut half = env_with(cfg(0.5));
    let pi = std::f64::consts::PI;
    // 3 m/s toward the gate: ≈ 0.06 m of progress, facing it or not.
    let (toward_facing, toward_away) = (
        reward_moving(&mut paper, 3.0, 0.0),
        reward_moving(&mut paper, 3.0, pi),
    );
    assert!((toward_facing - 0.06).abs() < 0.005, "{toward_facing}");
    assert!(
        (toward_away - toward_facing).abs() < 1e-6,
        "β = 0 ignores the camera"
    );
    // β = 1: paid by how central the gate is, nothing with it behind.
    let facing = reward_moving(&mut gated, 3.0, 0.0);
    assert!(
        facing > 0.5 * toward_facing && facing < toward_facing,
        "facing: {facing}"
    );
    assert_eq!(
        reward_moving(&mut gated, 3.0, pi),
        0.0,
        "gate behind the camera"
    );
    // β = 0.5: half of it is paid regardless.
    let away = reward_moving(&mut half, 3.0, pi);
    assert!((away - 0.5 * toward_facing).abs() < 1e-4, "half: {away}");
    // Backward progress is not scaled: looking away does not make it cheaper.
    let back_paper = reward_moving(&mut paper, -3.0, pi);
    let back_gated = reward_moving(&mut gated, -3.0, pi);
    assert!(
        back_paper < -0.05 && (back_gated - back_paper).abs() < 1e-6,
        "{back_gated} vs {back_paper}"
    );
    // Out of [0, 1] is refused, naming the field.
    for beta in [-0.1, 1.5, f32::NAN] {
        let mut bad = paper.config().clone();
        bad.reward.perception_progress = beta;
        let err = RaceVecEnv::new(bad, 1, 0).expect_err("bad share");
        assert!(err.to_string().contains("perception_progress"), "{err}");
    }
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
