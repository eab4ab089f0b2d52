//! A track a user brings (`tests/data/kidney.toml`: 10 gates, ~79 m, its
//! own world box, not a built-in layout) loads by path, gets time limits
//! derived from its length (longer than the built-in tracks' 60 s / 10 s
//! where it is long enough), and the baseline controller flies it 10/10
//! under the evaluation protocol — also three laps of it (~240 m, ~80 s),
//! which the fixed 60 s limit failed; an evaluation that finishes no lap
//! ranks checkpoints by the gates they pass.

use race_env::{BaselinePolicy, EvalConfig, EvalReport, Track, evaluate};

fn kidney() -> Track {
    Track::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/kidney.toml"
    ))
    .expect("the user track loads")
}

#[test]
fn a_user_track_gets_its_own_time_limits_and_the_baseline_flies_it() {
    let track = kidney();
    assert_eq!(track.gates.len(), 10);
    let len = track.path_length_m();
    assert!((70.0..100.0).contains(&len), "{len}");
    // Built-in tracks keep the shipped protocol's limits.
    for t in Track::BUILT_IN {
        let b = Track::load(t).expect("built-in");
        assert_eq!(b.eval_time_limit_s(), 60.0, "{t}");
        assert_eq!(b.train_episode_s(), 10.0, "{t}");
    }
    assert!(track.train_episode_s() > 10.0);
    let cfg = EvalConfig::for_track(track.clone());
    assert_eq!(cfg.env.max_episode_s, track.eval_time_limit_s());
    let mut baseline =
        BaselinePolicy::new(&track, &cfg.env.airframe, Default::default()).expect("baseline");
    let report = evaluate(&mut baseline, &cfg).expect("evaluation");
    assert_eq!(report.successes, 10, "{:?}", report.failures);
    assert!(report.mean_gates_passed >= 10.0);

    let long = Track { laps: 3, ..track };
    assert!(long.eval_time_limit_s() > 60.0);
    let mut cfg = EvalConfig::for_track(long.clone());
    let mut baseline =
        BaselinePolicy::new(&long, &cfg.env.airframe, Default::default()).expect("baseline");
    let report = evaluate(&mut baseline, &cfg).expect("evaluation");
    assert_eq!(report.successes, 10, "{:?}", report.failures);
    // The old fixed 60 s limit stops every one of these flights.
    cfg.env.max_episode_s = 60.0;
    let report = evaluate(&mut baseline, &cfg).expect("evaluation");
    assert_eq!(report.successes, 0);
}

#[test]
fn without_any_lap_the_checkpoint_that_passes_more_gates_is_better() {
    let track = kidney();
    let mut cfg = EvalConfig::for_track(track.clone());
    cfg.episodes = 2;
    let mut baseline =
        BaselinePolicy::new(&track, &cfg.env.airframe, Default::default()).expect("baseline");
    // Cut short at 8 s and 16 s: no lap either way, more gates in 16 s.
    cfg.env.max_episode_s = 8.0;
    let short: EvalReport = evaluate(&mut baseline, &cfg).expect("short");
    cfg.env.max_episode_s = 16.0;
    let longer = evaluate(&mut baseline, &cfg).expect("longer");
    assert_eq!((short.successes, longer.successes), (0, 0));
    assert!(longer.mean_gates_passed > short.mean_gates_passed);
    assert!(longer.better_than(Some(&short)));
    assert!(!short.better_than(Some(&longer)));
}
