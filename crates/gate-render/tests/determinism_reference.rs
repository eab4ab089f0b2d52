//! Rendering is deterministic and stable: the same inputs give the same
//! bytes twice in a row; a batch split over several atlases (a small atlas
//! limit) gives the same images as one atlas (up to one level on a few edge
//! pixels, from the rasteriser's snapping to the viewport origin); and a fixed reference scene
//! stays within tolerance of the PNG stored in `tests/data/` (mean absolute
//! difference below 3 levels, 99th percentile below 48, so a different
//! software rasteriser's edge rounding passes and a broken pipeline fails).
//! Set `GATE_RENDER_BLESS=1` to rewrite the reference.

#![cfg(feature = "gpu")]

mod common;
use common::*;
use gate_render::image::{read_png, write_png};
use gate_render::{DistractorConfig, Pose, RenderSettings, Renderer, RendererConfig, Scene};
use glam::{Quat, Vec3};

fn reference_scene() -> (Scene, Vec<Pose>) {
    let gates = vec![
        gate(Vec3::new(4.0, 0.0, 2.0), 0.0),
        gate(Vec3::new(9.0, 3.0, 2.5), 0.6),
        gate(Vec3::new(2.0, -5.0, 1.5), -1.2),
    ];
    let scene = Scene::new(gates).with_distractors(&DistractorConfig {
        blue_boxes: 5,
        random_objects: 5,
        seed: 3,
    });
    let poses = (0..12)
        .map(|k| {
            Pose::new(
                Vec3::new(-2.0 + 0.3 * k as f32, 0.2 * k as f32, 1.5 + 0.1 * k as f32),
                Quat::from_euler(
                    glam::EulerRot::ZYX,
                    -0.3 + 0.15 * k as f32,
                    0.3,
                    0.05 * k as f32,
                ),
            )
        })
        .collect();
    (scene, poses)
}

#[test]
fn same_inputs_same_bytes_and_atlas_split_is_invisible() {
    let (scene, poses) = reference_scene();
    let mut r = renderer();
    r.set_scene(&scene).unwrap();
    let a = r.render(&poses, &RenderSettings::default()).unwrap();
    let b = r.render(&poses, &RenderSettings::default()).unwrap();
    assert_eq!(a, b);
    assert_eq!(
        (a.n, a.height, a.width, a.data.len()),
        (12, 64, 64, 12 * 64 * 64 * 3)
    );
    // 128-px atlases hold 4 views: 12 views need 3 atlases in one submission.
    let mut small = Renderer::new(RendererConfig {
        max_atlas_side: Some(128),
        ..Default::default()
    })
    .unwrap();
    small.set_scene(&scene).unwrap();
    let c = small.render(&poses, &RenderSettings::default()).unwrap();
    // The rasteriser snaps to the viewport origin, so a view drawn at another
    // atlas cell may differ by one level on a few edge pixels, never more.
    assert_eq!((c.n, c.height, c.width), (a.n, a.height, a.width));
    let diffs: Vec<u8> = a
        .data
        .iter()
        .zip(&c.data)
        .map(|(x, y)| x.abs_diff(*y))
        .collect();
    let changed = diffs.iter().filter(|&&d| d > 0).count();
    assert!(
        diffs.iter().all(|&d| d <= 1),
        "max diff {:?}",
        diffs.iter().max()
    );
    assert!(
        changed * 1000 < diffs.len(),
        "{changed} of {} bytes differ",
        diffs.len()
    );
}

#[test]
fn reference_image_stays_within_tolerance() {
    let (scene, poses) = reference_scene();
    let mut r = renderer();
    r.set_scene(&scene).unwrap();
    let img = r.render(&poses, &RenderSettings::default()).unwrap();
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/reference_grid.png");
    let tmp = std::env::temp_dir().join(format!("gate_render_grid_{}.png", std::process::id()));
    img.save_grid_png(&(0..12).collect::<Vec<_>>(), 4, &tmp)
        .unwrap();
    let (w, h, got) = read_png(&tmp).unwrap();
    if std::env::var("GATE_RENDER_BLESS").is_ok() {
        write_png(&path, w, h, &got).unwrap();
    }
    let (rw, rh, want) =
        read_png(&path).expect("reference PNG (run with GATE_RENDER_BLESS=1 to create it)");
    assert_eq!((w, h), (rw, rh));
    let mut diffs: Vec<u8> = got.iter().zip(&want).map(|(a, b)| a.abs_diff(*b)).collect();
    let mean = diffs.iter().map(|&d| d as f64).sum::<f64>() / diffs.len() as f64;
    diffs.sort_unstable();
    let p99 = diffs[diffs.len() * 99 / 100];
    assert!(mean < 3.0 && p99 < 48, "mean diff {mean:.2}, p99 {p99}");
}

#[test]
fn batches_beyond_the_readback_limit_are_split_not_a_panic() {
    let (scene, poses) = reference_scene();
    let mut r = renderer();
    // The device's own limit is what bounds the buffer by default.
    assert!(r.max_readback_bytes() > 0);
    let mut capped = Renderer::new(RendererConfig {
        max_readback_bytes: Some(r.max_readback_bytes() * 2),
        ..Default::default()
    })
    .unwrap();
    assert_eq!(capped.max_readback_bytes(), r.max_readback_bytes());
    // 128-px atlases of 4 views and a buffer of one atlas (128 x 128 RGBA):
    // 12 views need 3 atlases, read back one per submission, as the same
    // images as one 3-atlas readback.
    let mut one_atlas = Renderer::new(RendererConfig {
        max_atlas_side: Some(128),
        max_readback_bytes: Some(128 * 128 * 4),
        ..Default::default()
    })
    .unwrap();
    let mut three_atlases = Renderer::new(RendererConfig {
        max_atlas_side: Some(128),
        ..Default::default()
    })
    .unwrap();
    // Half an atlas: the atlas shrinks to 2 views (one row of 128 px).
    let mut half_atlas = Renderer::new(RendererConfig {
        max_atlas_side: Some(128),
        max_readback_bytes: Some(128 * 64 * 4),
        ..Default::default()
    })
    .unwrap();
    for x in [
        &mut r,
        &mut capped,
        &mut one_atlas,
        &mut three_atlases,
        &mut half_atlas,
    ] {
        x.set_scene(&scene).unwrap();
    }
    let s = RenderSettings::default();
    let a = three_atlases.render(&poses, &s).unwrap();
    assert_eq!(one_atlas.render(&poses, &s).unwrap(), a);
    let h = half_atlas.render(&poses, &s).unwrap();
    assert_eq!((h.n, h.height, h.width), (12, 64, 64));
    let full = r.render(&poses, &s).unwrap();
    // Other atlas layouts snap edge pixels by at most one level.
    for img in [&h, &capped.render(&poses, &s).unwrap()] {
        assert!(
            full.data
                .iter()
                .zip(&img.data)
                .all(|(x, y)| x.abs_diff(*y) <= 1),
            "split readback changed the images"
        );
    }
    // A buffer limit below one view is a typed error.
    let e = Renderer::new(RendererConfig {
        max_readback_bytes: Some(1000),
        ..Default::default()
    })
    .unwrap_err();
    assert!(e.to_string().contains("max_readback_bytes"), "{e}");
}
