//! `record_flight` flies under the evaluation's disturbances: the frames
//! change with the image settings and distractors, the flight of a policy
//! that does not look at images does not.

use gate_render::{Renderer, RendererConfig};
use race_env::{BaselinePolicy, EvalConfig, Track};
use race_pipeline::flight::record_flight;

fn fly(cfg: &EvalConfig, renderer: &mut Renderer) -> race_pipeline::flight::Flight {
    let track = &cfg.env.track;
    let mut policy =
        BaselinePolicy::new(track, &cfg.env.airframe, Default::default()).expect("baseline");
    record_flight(&mut policy, cfg, renderer, 40).expect("flight records")
}

fn mean_byte(frames: &[Vec<u8>]) -> f64 {
    let n: usize = frames.iter().map(Vec::len).sum();
    frames.iter().flatten().map(|&b| b as f64).sum::<f64>() / n as f64
}

#[test]
fn recorded_flight_honours_image_settings_and_distractors() {
    let mut renderer = Renderer::new(RendererConfig::default()).expect("renderer");
    let clean = EvalConfig::for_track(Track::load("circle").expect("circle"));
    let base = fly(&clean, &mut renderer);
    assert_eq!(base.frames.len(), 40);
    assert_eq!(base.positions.len(), 40);

    let mut dark = clean.clone();
    dark.render.brightness = 0.5;
    let d = fly(&dark, &mut renderer);
    assert_eq!(d.positions, base.positions, "brightness moved the drone");
    let (b0, b1) = (mean_byte(&base.frames), mean_byte(&d.frames));
    assert!(
        b1 < 0.7 * b0,
        "brightness 0.5 should darken the frames: mean byte {b1:.1} vs {b0:.1}"
    );

    let mut boxes = clean.clone();
    boxes.distractors.blue_boxes = 60;
    let x = fly(&boxes, &mut renderer);
    assert_eq!(x.positions, base.positions, "distractors moved the drone");
    let changed = x
        .frames
        .iter()
        .zip(&base.frames)
        .filter(|(a, b)| a != b)
        .count();
    assert!(
        changed > 20,
        "60 blue boxes changed only {changed} of 40 frames"
    );

    // A new seed: another start jitter, another flight.
    let mut other = clean.clone();
    other.seed = 1;
    assert_ne!(fly(&other, &mut renderer).positions, base.positions);
}
