//! End to end: the teachers registered in `models/index.toml` (trained by
//! the `train_teacher` example) load, and race their tracks under the
//! evaluation protocol with every episode successful and a lap time at
//! least 30 % below the baseline controller's, as their manifests claim.

use policy_tcn::MlpActorCritic;
use race_env::{BaselinePolicy, EvalConfig, Track, evaluate};
use race_pipeline::registry::{ModelKind, Registry};

/// Every registered teacher of the track: the one the student was
/// distilled from and the one it was fine-tuned from.
fn check(track: Track) {
    let registry = Registry::shipped().expect("models/index.toml");
    let teachers: Vec<_> = registry
        .entries()
        .iter()
        .filter(|e| e.kind == ModelKind::Teacher && e.track.as_deref() == Some(&track.name))
        .collect();
    assert!(
        !teachers.is_empty(),
        "no teacher registered for {}",
        track.name
    );
    for e in teachers {
        check_one(&track, &registry.weights(e).display().to_string());
    }
}

fn check_one(track: &Track, path: &str) {
    let mut teacher = MlpActorCritic::load(path).expect("shipped teacher loads");
    let mut cfg = EvalConfig::for_track(track.clone());
    cfg.episodes = 5;
    cfg.seed = 11;
    let report = evaluate(&mut teacher, &cfg).expect("evaluation runs");
    assert_eq!(report.successes, 5, "{path}: {:?}", report.failures);
    let mut baseline =
        BaselinePolicy::new(track, &cfg.env.airframe, Default::default()).expect("baseline");
    let base = evaluate(&mut baseline, &cfg).expect("baseline evaluation");
    let (t, b) = (
        report.lap_time_mean_s.expect("lap time"),
        base.lap_time_mean_s.expect("baseline lap"),
    );
    assert!(
        t < 0.7 * b,
        "{path}: teacher lap {t:.2} s is not 30 % below the baseline's {b:.2} s"
    );
}

#[test]
fn shipped_circle_teacher_completes_every_lap_faster_than_the_baseline() {
    check(Track::circle());
}

#[test]
fn shipped_figure8_teacher_completes_every_lap_faster_than_the_baseline() {
    check(Track::figure8());
}

#[test]
fn shipped_splits_teacher_completes_every_lap_faster_than_the_baseline() {
    check(Track::splits());
}
