//! `evaluate_in_scene` flies the protocol in the scene it is given: the
//! track's own scene with a placement's distractors sees what the
//! distractor config would place, a scene with some of them taken out
//! sees other images, and a scene with other gates than the track's is an
//! error.

#![cfg(feature = "render")]

use gate_render::{DistractorConfig, Renderer, RendererConfig};
use race_env::{
    EvalConfig, Policy, PolicyInput, RaceError, Track, evaluate_in_scene, evaluate_with_renderer,
};

/// Hovers, and sums the bytes of every image it is shown.
#[derive(Default)]
struct Sums(Vec<u64>);

impl Policy for Sums {
    fn name(&self) -> String {
        "sums".into()
    }
    fn needs_images(&self) -> bool {
        true
    }
    fn act(&mut self, input: &PolicyInput<'_>, actions: &mut [f32]) -> race_env::Result<()> {
        let images = input.images.expect("images were asked for");
        self.0
            .push(images.data.iter().map(|&b| u64::from(b)).sum::<u64>());
        actions.fill(0.0);
        Ok(())
    }
}

fn config() -> EvalConfig {
    let mut cfg = EvalConfig::for_track(Track::circle());
    cfg.episodes = 2;
    cfg.env.max_episode_s = 0.1;
    cfg
}

#[test]
fn the_given_scene_is_the_one_rendered() {
    let mut cfg = config();
    let mut renderer = Renderer::new(RendererConfig {
        camera: cfg.env.camera,
        ..Default::default()
    })
    .expect("renderer");
    let placement = DistractorConfig {
        blue_boxes: 60,
        random_objects: 0,
        seed: 3,
    };
    let full = cfg.env.track.scene().with_distractors(&placement);
    let mut in_scene = Sums::default();
    evaluate_in_scene(&mut in_scene, &cfg, &mut renderer, &full).expect("in scene");
    cfg.distractors = placement;
    let mut placed = Sums::default();
    evaluate_with_renderer(&mut placed, &cfg, Some(&mut renderer)).expect("placed");
    assert_eq!(in_scene.0, placed.0, "the same placement, two ways");

    let mut fewer = full.clone();
    fewer.distractors.truncate(10);
    let mut in_fewer = Sums::default();
    evaluate_in_scene(&mut in_fewer, &cfg, &mut renderer, &fewer).expect("fewer");
    assert_eq!(in_fewer.0.len(), placed.0.len());
    assert_ne!(in_fewer.0, placed.0, "50 boxes fewer, same images");
}

#[test]
fn a_scene_with_other_gates_is_an_error() {
    let cfg = config();
    let mut renderer = Renderer::new(RendererConfig {
        camera: cfg.env.camera,
        ..Default::default()
    })
    .expect("renderer");
    let other = Track::figure8().scene();
    let err = evaluate_in_scene(&mut Sums::default(), &cfg, &mut renderer, &other)
        .expect_err("another track's gates accepted");
    assert!(
        matches!(&err, RaceError::InvalidConfig { field, .. } if field == "scene.gates"),
        "{err}"
    );
}
