//! Gate visibility and ground truth: a gate straight ahead on the optical
//! axis is drawn as blue pixels centred on the image centre, all inside the
//! ground-truth bounding box of its frame, with the opening (inside the
//! projected opening corners) not blue; a gate behind the camera draws no
//! pixel and is flagged out of frame; a gate hidden behind another is
//! flagged occluded.

#![cfg(feature = "gpu")]

mod common;
use common::*;
use gate_render::{RenderSettings, Scene};
use glam::Vec3;

#[test]
fn gate_ahead_is_blue_around_the_centre_and_inside_its_ground_truth() {
    let mut r = renderer();
    let body = level_camera_pose(&r, Vec3::new(0.0, 0.0, 2.0));
    let e = eye(&r, &body);
    let scene = Scene::new(vec![gate(e + Vec3::new(4.0, 0.0, 0.0), 0.0)]);
    r.set_scene(&scene).unwrap();
    let img = r.render(&[body], &RenderSettings::default()).unwrap();
    let truth = &scene.ground_truth(r.camera(), &body)[0];
    assert!(
        truth.in_frame && !truth.occluded && truth.corners_in_front,
        "{truth:?}"
    );
    assert!(
        truth.center_normalized.length() < 1e-3,
        "{:?}",
        truth.center_normalized
    );
    let [x0, y0, x1, y1] = truth.bbox_px;
    let (mut n, mut sx, mut sy) = (0usize, 0.0f64, 0.0f64);
    for y in 0..64 {
        for x in 0..64 {
            if is_blue(img.pixel(0, x, y)) {
                n += 1;
                sx += x as f64 + 0.5;
                sy += y as f64 + 0.5;
                let (cx, cy) = (x as f32 + 0.5, y as f32 + 0.5);
                assert!(
                    cx >= x0 - 1.0 && cx <= x1 + 1.0 && cy >= y0 - 1.0 && cy <= y1 + 1.0,
                    "blue pixel ({x},{y}) outside bbox {:?}",
                    truth.bbox_px
                );
            }
        }
    }
    assert!(n > 100, "only {n} blue pixels");
    let (mx, my) = (sx / n as f64, sy / n as f64);
    assert!(
        (mx - 32.0).abs() < 1.5 && (my - 32.0).abs() < 1.5,
        "blue centroid ({mx:.1}, {my:.1})"
    );
    // The opening: inside the projected corners (shrunk by 1.5 px) nothing is blue.
    let c = truth.corners_px;
    let (ox0, ox1) = (c[0].x.max(c[3].x) + 1.5, c[1].x.min(c[2].x) - 1.5);
    let (oy0, oy1) = (c[0].y.max(c[1].y) + 1.5, c[2].y.min(c[3].y) - 1.5);
    assert!(
        ox1 - ox0 > 6.0 && oy1 - oy0 > 6.0,
        "opening {ox0}..{ox1} x {oy0}..{oy1}"
    );
    for y in oy0.ceil() as usize..oy1.floor() as usize {
        for x in ox0.ceil() as usize..ox1.floor() as usize {
            assert!(
                !is_blue(img.pixel(0, x, y)),
                "blue inside the opening at ({x},{y})"
            );
        }
    }
}

#[test]
fn gate_behind_the_camera_is_not_drawn_and_not_visible() {
    let mut r = renderer();
    let body = level_camera_pose(&r, Vec3::new(0.0, 0.0, 2.0));
    let e = eye(&r, &body);
    let scene = Scene::new(vec![gate(e - Vec3::new(5.0, 0.0, 0.0), 0.0)]);
    r.set_scene(&scene).unwrap();
    let img = r.render(&[body], &RenderSettings::default()).unwrap();
    let blue = (0..64)
        .flat_map(|y| (0..64).map(move |x| (x, y)))
        .filter(|&(x, y)| is_blue(img.pixel(0, x, y)))
        .count();
    assert_eq!(blue, 0);
    let t = &scene.ground_truth(r.camera(), &body)[0];
    assert!(
        !t.in_frame && !t.corners_in_front && t.visible_fraction == 0.0,
        "{t:?}"
    );
}

#[test]
fn gate_hidden_behind_another_is_flagged_occluded() {
    let r = renderer();
    let body = level_camera_pose(&r, Vec3::new(0.0, 0.0, 2.0));
    let e = eye(&r, &body);
    // A near gate rotated 90° shows its frame side-on... use a stack: the far
    // gate exactly behind the near gate's frame ring.
    let near = gate(e + Vec3::new(4.0, 0.0, 0.0), 0.0);
    let far = gate(e + Vec3::new(8.0, 0.0, 0.0), 0.0);
    let scene = Scene::new(vec![near, far]);
    let t = scene.ground_truth(r.camera(), &body);
    assert!(!t[0].occluded && t[0].visible_fraction == 1.0);
    // The far gate's frame ring is seen through the near gate's opening, so
    // it is not occluded either; move it down so the near frame hides it.
    let far_low = gate(e + Vec3::new(8.0, 0.0, -1.75), 0.0);
    let t = Scene::new(vec![near, far_low]).ground_truth(r.camera(), &body);
    assert!(t[1].in_frame, "{:?}", t[1]);
    assert!(t[1].visible_fraction < 1.0, "{:?}", t[1]);
    // A big box right in front of the far gate hides all of it.
    let mut scene = Scene::new(vec![far]);
    scene.distractors.push(gate_render::scene::Distractor {
        kind: gate_render::scene::ObjectKind::Box,
        pose: gate_render::Pose::from_yaw(e + Vec3::new(6.0, 0.0, 0.0), 0.0),
        half_extents: Vec3::new(0.2, 1.5, 1.5),
        color: [0.5, 0.5, 0.5],
    });
    let t = scene.ground_truth(r.camera(), &body);
    assert!(
        t[0].in_frame && t[0].occluded && t[0].visible_fraction == 0.0,
        "{:?}",
        t[0]
    );
}
