//! The evaluation refuses a renderer whose camera is not the env's: a
//! vision policy would otherwise fly on images of another camera than the
//! one its observations assume.

#![cfg(feature = "render")]

use gate_render::{CameraConfig, Renderer, RendererConfig};
use race_env::{EvalConfig, Policy, PolicyInput, RaceError, Track, evaluate_with_renderer};

/// Hovers, and asks for images.
struct Looks;

impl Policy for Looks {
    fn name(&self) -> String {
        "looks".into()
    }
    fn needs_images(&self) -> bool {
        true
    }
    fn act(&mut self, input: &PolicyInput<'_>, actions: &mut [f32]) -> race_env::Result<()> {
        assert!(input.images.is_some(), "images were asked for");
        actions.fill(0.0);
        Ok(())
    }
}

#[test]
fn a_renderer_with_another_camera_is_an_error() {
    let mut cfg = EvalConfig::for_track(Track::circle());
    cfg.episodes = 1;
    cfg.env.max_episode_s = 0.1;
    let other = CameraConfig {
        width: cfg.env.camera.width / 2,
        height: cfg.env.camera.height / 2,
        ..cfg.env.camera
    };
    let mut renderer = Renderer::new(RendererConfig {
        camera: other,
        ..Default::default()
    })
    .expect("renderer");
    let err = evaluate_with_renderer(&mut Looks, &cfg, Some(&mut renderer))
        .expect_err("another camera accepted");
    assert!(
        matches!(&err, RaceError::InvalidConfig { field, .. } if field == "renderer.camera"),
        "{err}"
    );
    // The env's own camera flies.
    let mut renderer = Renderer::new(RendererConfig {
        camera: cfg.env.camera,
        ..Default::default()
    })
    .expect("renderer");
    let report =
        evaluate_with_renderer(&mut Looks, &cfg, Some(&mut renderer)).expect("same camera");
    assert_eq!(report.episodes, 1);
}
