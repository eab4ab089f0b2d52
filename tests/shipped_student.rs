//! End to end, vision in the loop: the default students shipped in
//! `models/` (the paper's protocol, trained by the `train_student` example
//! from `configs/recipes/student-<track>-unseen[-96].toml`, or an ensemble
//! of its seeds from `student-<track>-unseen[-96]-ensemble.toml` where the
//! registry names one) load with the encoder their manifests name and race
//! their tracks from the camera (at that encoder's image size) and partial state
//! under the evaluation protocol (start jitter ±0.1 m, lavapipe rendering
//! every control step) with a lap time within 3 % of their teacher's (the
//! one their manifest names): circle in every one of 5 episodes, figure8 and Split-S
//! in at least 9 of 10 (`race -- --track <t>` measured 10/10 on each).

use gate_render::{Renderer, RendererConfig};
use race_env::{EvalConfig, Track, evaluate, evaluate_with_renderer};
use race_pipeline::models::{shipped_student, teacher_model_of};
use race_pipeline::registry::Registry;

fn check(track: Track, episodes: usize, min_successes: usize) {
    // Resolved through the registry, whatever the working directory.
    let registry = Registry::shipped().expect("models/index.toml");
    let loaded = shipped_student(&registry, &track.name)
        .expect("shipped student loads")
        .unwrap_or_else(|| panic!("no student shipped for {}", track.name));
    let what = loaded.describe();
    let spath = loaded.path.clone();
    let mut student = loaded.student;
    let mut cfg = EvalConfig::for_track(track.clone());
    cfg.episodes = episodes;
    // At the camera of the student's encoder (figure8's reads 96 × 96 px).
    cfg.env.camera = student.camera();
    let mut renderer = Renderer::new(RendererConfig {
        camera: cfg.env.camera,
        ..Default::default()
    })
    .expect("renderer (lavapipe)");
    let report = evaluate_with_renderer(&mut student, &cfg, Some(&mut renderer)).expect("student");
    assert!(
        report.successes >= min_successes,
        "{}: {what}: {}/{episodes} successes, want >= {min_successes}: {:?}",
        track.name,
        report.successes,
        report.failures
    );
    // The teacher it was distilled from, as its manifest names it.
    let (tpath, mut teacher) =
        teacher_model_of(&registry, &spath).expect("the shipped student's card names its teacher");
    let tpath = tpath.display();
    let t = evaluate(&mut teacher, &cfg).expect("teacher");
    let (s, t) = (
        report.lap_time_mean_s.expect("student lap"),
        t.lap_time_mean_s.expect("teacher lap"),
    );
    assert!(
        s < 1.03 * t,
        "{}: student lap {s:.2} s vs teacher ({tpath}) {t:.2} s",
        track.name
    );
}

#[test]
fn shipped_circle_student_races_from_images() {
    check(Track::circle(), 5, 5);
}

#[test]
fn shipped_figure8_student_races_from_images() {
    check(Track::figure8(), 10, 9);
}

#[test]
fn shipped_splits_student_races_from_images() {
    check(Track::splits(), 10, 9);
}
