//! Image disturbances act in the shader exactly as specified: brightness
//! 0.5 halves the mean intensity (up to 8-bit rounding); a hue shift of 0.5
//! turns the blue gate's hue by half the wheel and leaves every pixel's HSV
//! value unchanged; distractor counts change the image but never the gates
//! (positions and ground truth of the gates stay the same).

#![cfg(feature = "gpu")]

mod common;
use common::*;
use gate_render::{DistractorConfig, RenderSettings, Scene};
use glam::Vec3;

fn scene_and_pose(r: &gate_render::Renderer) -> (Scene, gate_render::Pose) {
    let body = level_camera_pose(r, Vec3::new(-3.0, 0.0, 2.0));
    let e = eye(r, &body);
    (
        Scene::new(vec![
            gate(e + Vec3::new(4.0, 0.0, 0.0), 0.0),
            gate(e + Vec3::new(9.0, 2.5, 0.5), 0.3),
        ]),
        body,
    )
}

#[test]
fn brightness_half_halves_mean_intensity() {
    let mut r = renderer();
    let (scene, body) = scene_and_pose(&r);
    r.set_scene(&scene).unwrap();
    let clean = r.render(&[body], &RenderSettings::default()).unwrap();
    for b in [0.5f32, 0.8] {
        let dim = r
            .render(
                &[body],
                &RenderSettings {
                    brightness: b,
                    ..Default::default()
                },
            )
            .unwrap();
        let ratio = dim.mean_intensity(0) / clean.mean_intensity(0);
        assert!(
            (ratio - b as f64).abs() < 0.01,
            "brightness {b}: ratio {ratio}"
        );
    }
}

#[test]
fn hue_shift_moves_hue_and_keeps_value() {
    let mut r = renderer();
    let (scene, body) = scene_and_pose(&r);
    r.set_scene(&scene).unwrap();
    let clean = r.render(&[body], &RenderSettings::default()).unwrap();
    for shift in [0.5f32, -0.5, 0.25] {
        let img = r
            .render(
                &[body],
                &RenderSettings {
                    hue_shift: shift,
                    ..Default::default()
                },
            )
            .unwrap();
        let (mut blue, mut moved) = (0, 0);
        for y in 0..64 {
            for x in 0..64 {
                let (a, b) = (clean.pixel(0, x, y), img.pixel(0, x, y));
                let (ha, sa, va) = hsv(a);
                let (hb, _, vb) = hsv(b);
                assert!(
                    (va - vb).abs() <= 2.5 / 255.0,
                    "value changed at ({x},{y}): {a:?} -> {b:?}"
                );
                if is_blue(a) && sa > 0.5 {
                    blue += 1;
                    let d = (hb - ha - shift).rem_euclid(1.0);
                    let d = d.min(1.0 - d);
                    if d < 0.03 {
                        moved += 1;
                    }
                }
            }
        }
        assert!(blue > 50, "{blue} saturated blue pixels");
        assert!(
            moved as f64 > 0.95 * blue as f64,
            "shift {shift}: {moved}/{blue} moved by the shift"
        );
        assert_ne!(img.data, clean.data);
    }
}

#[test]
fn distractors_change_the_image_but_never_the_gates() {
    let mut r = renderer();
    let (scene, body) = scene_and_pose(&r);
    r.set_scene(&scene).unwrap();
    let clean = r.render(&[body], &RenderSettings::default()).unwrap();
    let truth = scene.ground_truth(r.camera(), &body);
    for (boxes, objects) in [(10, 0), (0, 10), (60, 60)] {
        let cfg = DistractorConfig {
            blue_boxes: boxes,
            random_objects: objects,
            seed: 7,
        };
        let busy = scene.clone().with_distractors(&cfg);
        assert_eq!(busy.gates, scene.gates, "distractors moved a gate");
        assert_eq!(busy.distractors.len(), boxes + objects);
        // Look around: at least one of several headings must show a distractor.
        let poses: Vec<_> = (0..8)
            .map(|k| {
                gate_render::Pose::new(
                    body.position,
                    glam::Quat::from_rotation_z(k as f32 * 0.785) * body.rotation,
                )
            })
            .collect();
        r.set_scene(&scene).unwrap();
        let a = r.render(&poses, &RenderSettings::default()).unwrap();
        r.set_scene(&busy).unwrap();
        let b = r.render(&poses, &RenderSettings::default()).unwrap();
        assert_ne!(
            a.data, b.data,
            "{boxes} boxes / {objects} objects drew nothing"
        );
        for (t0, t1) in truth.iter().zip(busy.ground_truth(r.camera(), &body)) {
            assert_eq!(t0.corners_px, t1.corners_px);
            assert_eq!(t0.bbox_px, t1.bbox_px);
        }
    }
    r.set_scene(&scene).unwrap();
    assert_eq!(
        r.render(&[body], &RenderSettings::default()).unwrap(),
        clean
    );
}

/// Random room colours (domain randomisation of the background) recolour
/// the warehouse and nothing else: the gates' ground truth is the same,
/// `RoomColors::WAREHOUSE` set explicitly renders the default scene bit for bit,
/// every seed draws other colours, and a colour out of [0, 1] is refused.
#[test]
fn room_colours_recolour_the_warehouse_only() {
    use gate_render::RoomColors;
    let mut r = renderer();
    let (scene, body) = scene_and_pose(&r);
    r.set_scene(&scene).unwrap();
    let clean = r.render(&[body], &RenderSettings::default()).unwrap();
    let same = Scene {
        room_colors: RoomColors::WAREHOUSE,
        ..scene.clone()
    };
    r.set_scene(&same).unwrap();
    assert_eq!(
        r.render(&[body], &RenderSettings::default()).unwrap().data,
        clean.data
    );
    let a = RoomColors::random(1);
    assert_eq!(a, RoomColors::random(1));
    assert_ne!(a, RoomColors::random(2));
    let recoloured = scene.clone().with_room_colors(1);
    assert_eq!(recoloured.gates, scene.gates);
    r.set_scene(&recoloured).unwrap();
    let img = r.render(&[body], &RenderSettings::default()).unwrap();
    assert_ne!(img.data, clean.data);
    for (t0, t1) in scene
        .ground_truth(r.camera(), &body)
        .iter()
        .zip(recoloured.ground_truth(r.camera(), &body))
    {
        assert_eq!(t0.bbox_px, t1.bbox_px);
        assert_eq!(t0.visible_fraction, t1.visible_fraction);
    }
    // The gates' own pixels keep their colour: the pixel at the centre of
    // the near gate's left bar is the same blue in both images.
    let t = &scene.ground_truth(r.camera(), &body)[0];
    let [x0, y0, _x1, y1] = t.bbox_px;
    let (px, py) = ((x0 + 1.0) as usize, (0.5 * (y0 + y1)) as usize);
    let w = r.camera().width as usize;
    let at = |d: &[u8]| d[(py * w + px) * 3..][..3].to_vec();
    assert_eq!(at(&img.data), at(&clean.data), "a gate pixel changed");
    let mut bad = scene.clone();
    bad.room_colors = RoomColors {
        floor: [f32::NAN, 0.0, 0.0],
        ..RoomColors::WAREHOUSE
    };
    let e = r.set_scene(&bad).unwrap_err().to_string();
    assert!(e.contains("room_colors"), "{e}");
}
