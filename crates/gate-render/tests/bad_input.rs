//! Bad input gets a typed error naming the value: zero or absurd
//! resolution, a field of view outside (0°, 180°), a non-finite or
//! non-unit pose, an empty batch, a non-finite gate, bad disturbances.

#![cfg(feature = "gpu")]

mod common;
use common::*;
use gate_render::{
    CameraConfig, Pose, RenderError, RenderSettings, Renderer, RendererConfig, Scene,
};
use glam::{Quat, Vec3};

fn cfg(camera: CameraConfig) -> RendererConfig {
    RendererConfig {
        camera,
        ..Default::default()
    }
}

#[test]
fn bad_camera_configs_are_rejected_before_touching_the_gpu() {
    let e = Renderer::new(cfg(CameraConfig {
        width: 0,
        ..Default::default()
    }))
    .unwrap_err();
    assert!(
        matches!(
            e,
            RenderError::InvalidResolution {
                field: "width",
                value: 0,
                ..
            }
        ),
        "{e}"
    );
    let e = Renderer::new(cfg(CameraConfig {
        height: 100_000,
        ..Default::default()
    }))
    .unwrap_err();
    assert!(
        matches!(
            e,
            RenderError::InvalidResolution {
                field: "height",
                value: 100_000,
                ..
            }
        ),
        "{e}"
    );
    for fov in [0.0, 180.0, -10.0, f32::NAN, 200.0] {
        let e = Renderer::new(cfg(CameraConfig {
            hfov_deg: fov,
            ..Default::default()
        }))
        .unwrap_err();
        assert!(
            matches!(e, RenderError::InvalidFieldOfView { .. }),
            "{fov}: {e}"
        );
        assert!(e.to_string().contains("field of view"));
    }
}

#[test]
fn bad_poses_batches_and_scenes_are_rejected() {
    let mut r = renderer();
    r.set_scene(&Scene::new(vec![gate(Vec3::new(5.0, 0.0, 2.0), 0.0)]))
        .unwrap();
    let s = RenderSettings::default();
    assert!(matches!(r.render(&[], &s), Err(RenderError::EmptyBatch)));
    let good = Pose::from_yaw(Vec3::new(0.0, 0.0, 2.0), 0.0);
    let nan = Pose::new(Vec3::new(f32::NAN, 0.0, 0.0), Quat::IDENTITY);
    assert!(matches!(
        r.render(&[good, good, nan], &s),
        Err(RenderError::NonFinitePose { index: 2 })
    ));
    let non_unit = Pose::new(Vec3::ZERO, Quat::from_xyzw(0.0, 0.0, 0.0, 2.0));
    assert!(matches!(
        r.render(&[non_unit], &s),
        Err(RenderError::NonFinitePose { index: 0 })
    ));
    let mut bad_gate = gate(Vec3::ZERO, 0.0);
    bad_gate.position_m[2] = f32::INFINITY;
    assert!(matches!(
        r.set_scene(&Scene::new(vec![gate(Vec3::ONE, 0.0), bad_gate])),
        Err(RenderError::NonFiniteGate { index: 1 })
    ));
    let e = r
        .render(
            &[good],
            &RenderSettings {
                brightness: f32::NAN,
                ..Default::default()
            },
        )
        .unwrap_err();
    assert!(matches!(
        e,
        RenderError::InvalidConfig {
            field: "brightness",
            ..
        }
    ));
    // The renderer still works after the errors.
    assert_eq!(r.render(&[good], &s).unwrap().n, 1);
}

#[test]
fn distractor_counts_are_bounded_and_small_rooms_do_not_panic() {
    use gate_render::{DistractorConfig, Scene, WorldBox};
    for (boxes, objects) in [(usize::MAX, 1), (1_000_000_000, 0), (0, 1001)] {
        let cfg = DistractorConfig {
            blue_boxes: boxes,
            random_objects: objects,
            seed: 0,
        };
        let e = cfg.validate().unwrap_err();
        assert!(e.to_string().contains("distractors."), "{e}");
        // Unchecked, the scene caps them rather than wrapping or
        // exhausting memory.
        let scene = Scene::default().with_distractors(&cfg);
        assert!(scene.distractors.len() <= 2 * DistractorConfig::MAX_PER_KIND);
    }
    assert!(
        DistractorConfig {
            blue_boxes: 60,
            random_objects: 60,
            seed: 1
        }
        .validate()
        .is_ok()
    );
    // A room 1.5 m wide: placement falls back to the centre line.
    let scene = Scene {
        room: WorldBox {
            min_m: [-0.75, -0.75, 0.0],
            max_m: [0.75, 0.75, 3.0],
        },
        ..Scene::default()
    };
    let scene = scene.with_distractors(&DistractorConfig {
        blue_boxes: 1,
        random_objects: 1,
        seed: 0,
    });
    assert_eq!(scene.distractors.len(), 2);
}

#[test]
fn ground_truth_with_the_camera_at_a_gate_centre_is_finite() {
    let scene = Scene::demo_circle();
    let camera = CameraConfig {
        mount_offset_m: [0.0; 3],
        ..Default::default()
    };
    let gate = &scene.gates[0];
    // Looking through the gate, along it, up and down: the opening's
    // corners (and, level, its centre) lie in the camera's plane.
    for (yaw, pitch) in [
        (0.0f32, 0.0f32),
        (std::f32::consts::FRAC_PI_2, 0.0),
        (0.3, 0.4),
        (0.0, -std::f32::consts::FRAC_PI_2),
    ] {
        let body = Pose {
            position: gate.pose().position,
            rotation: gate.pose().rotation
                * Quat::from_rotation_z(yaw)
                * Quat::from_rotation_y(pitch),
        };
        for t in scene.ground_truth(&camera, &body) {
            let finite = t.corners_px.iter().all(|c| c.is_finite())
                && t.bbox_px.iter().all(|x| x.is_finite())
                && t.center_normalized.is_finite()
                && t.depth_m.is_finite()
                && t.visible_fraction.is_finite();
            assert!(finite, "yaw {yaw} pitch {pitch}: {t:?}");
        }
    }
}
