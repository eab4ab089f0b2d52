//! Training curricula: `after_gate_prob = 1` starts every episode just
//! past a gate (0.3–1.5 m along its axis), flying on along it, with the
//! next gate as the target; the probabilities are validated; evaluation
//! ignores them.

use race_env::{EnvConfig, EvalConfig, RaceVecEnv, Track, VecEnv, evaluate};

#[test]
fn after_gate_starts_fly_on_past_a_gate() {
    let track = Track::splits();
    let mut cfg = EnvConfig::for_track(track.clone());
    cfg.init.after_gate_prob = 1.0;
    cfg.init.jitter_m = 0.0;
    let n = 64;
    let mut env = RaceVecEnv::new(cfg.clone(), n, 3).expect("env");
    let mut obs = vec![0.0; n * env.obs_dim()];
    env.reset(&mut obs).expect("reset");
    let mut targets = std::collections::BTreeSet::new();
    for i in 0..n {
        let target = env.target_gate(i);
        assert!(
            target >= 1,
            "env {i}: target {target} has no gate before it"
        );
        targets.insert(target);
        let g = &track.gates[target - 1];
        let axis = g.pose().rotation * glam::Vec3::X;
        let p = env.state(i).pos_world.as_vec3();
        let along = (p - glam::Vec3::from_array(g.position_m)).dot(axis);
        assert!(
            (0.29..=1.51).contains(&along),
            "env {i}: {along} m past gate {}",
            target - 1
        );
        let v = env.state(i).vel_world.as_vec3();
        assert!(
            v.length() < 4.0 + 1e-3 && v.dot(axis) >= -1e-6,
            "env {i}: velocity {v}"
        );
    }
    assert!(targets.len() > 3, "targets drawn: {targets:?}");

    cfg.init.along_track_prob = 0.5;
    cfg.init.after_gate_prob = 0.6;
    assert!(
        RaceVecEnv::new(cfg.clone(), 1, 0).is_err(),
        "probabilities summing past 1 accepted"
    );

    // Evaluation starts at the start whatever the curriculum says.
    let mut eval = EvalConfig::for_track(track.clone());
    eval.env.init.after_gate_prob = 1.0;
    eval.episodes = 2;
    let mut baseline =
        race_env::BaselinePolicy::new(&track, &eval.env.airframe, Default::default())
            .expect("baseline");
    let r = evaluate(&mut baseline, &eval).expect("evaluate");
    assert_eq!(r.successes, 2, "{:?}", r.failures);
}
