//! Rendering does not grow the process's memory: lavapipe (Mesa 22.3)
//! leaked about 0.5 MB of host memory per render call with the hue branch
//! in the lighting shader (12 GB over a Split-S student training); the
//! renderer now keeps two fragment entry points and leaks nothing. Linux
//! only (reads `VmRSS` from `/proc/self/status`); elsewhere it only renders.

#![cfg(feature = "gpu")]

mod common;
use common::*;
use gate_render::{DistractorConfig, RenderSettings};
use glam::Vec3;

fn rss_kb() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

#[test]
fn rendering_does_not_leak_host_memory() {
    let mut r = renderer();
    let gates = vec![
        gate(Vec3::new(4.0, 0.0, 2.0), 0.0),
        gate(Vec3::new(9.0, 3.0, 2.5), 0.6),
    ];
    let scene = gate_render::Scene::new(gates).with_distractors(&DistractorConfig {
        blue_boxes: 10,
        random_objects: 10,
        seed: 1,
    });
    r.set_scene(&scene).expect("scene");
    let poses: Vec<_> = (0..16)
        .map(|k| level_camera_pose(&r, Vec3::new(-2.0 + 0.2 * k as f32, 0.0, 1.5)))
        .collect();
    let settings = [
        RenderSettings::default(),
        RenderSettings {
            brightness: 0.8,
            hue_shift: 0.5,
        },
    ];
    let mut out = gate_render::ImageBatch::default();
    let mut render = |calls: usize| {
        for k in 0..calls {
            r.render_into(&poses, &settings[k % 2], &mut out)
                .expect("render");
        }
    };
    // Warm up: the first calls size the atlas, readback and allocator pools.
    render(100);
    let Some(before) = rss_kb() else { return };
    let calls = 600;
    render(calls);
    let after = rss_kb().expect("VmRSS");
    let grown_mb = after.saturating_sub(before) as f64 / 1024.0;
    // The leak grew 0.5 MB per call (300 MB here); allow for allocator noise.
    assert!(
        grown_mb < 40.0,
        "resident memory grew {grown_mb:.0} MB over {calls} render calls"
    );
}
