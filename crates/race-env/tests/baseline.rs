//! The baseline controller completes every built-in track under the
//! evaluation protocol (start jittered by ±0.1 m), which proves the tracks
//! are flyable with this airframe, the gate-passing logic accepts a real
//! flight, and collisions do not fire spuriously.

use race_env::{BaselinePolicy, EvalConfig, Track, evaluate};

#[test]
fn baseline_completes_every_built_in_track() {
    for name in Track::BUILT_IN {
        let track = Track::built_in(name).unwrap();
        let mut cfg = EvalConfig::for_track(track.clone());
        cfg.episodes = 10;
        let mut policy =
            BaselinePolicy::new(&track, &cfg.env.airframe, Default::default()).unwrap();
        let report = evaluate(&mut policy, &cfg).unwrap();
        eprintln!("{}", report.markdown_row());
        assert_eq!(report.successes, 10, "{name}: {:?}", report.failures);
        let lap = report.lap_time_mean_s.unwrap();
        assert!(lap > 3.0 && lap < 60.0, "{name}: lap {lap}");
    }
}
