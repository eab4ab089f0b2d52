//! Shared helpers: synthetic gate images with exact ground truth.
#![allow(dead_code)]

use gate_render::GateTruth;
use glam::Vec2;
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

/// Ground truth of a square gate with outer box `[x0, y0, x1, y1]`.
pub fn gate(x0: f32, y0: f32, x1: f32, y1: f32) -> GateTruth {
    let m = 0.15 * (x1 - x0);
    GateTruth {
        gate: 0,
        corners_px: [
            Vec2::new(x0 + m, y0 + m),
            Vec2::new(x1 - m, y0 + m),
            Vec2::new(x1 - m, y1 - m),
            Vec2::new(x0 + m, y1 - m),
        ],
        corners_in_front: true,
        bbox_px: [x0, y0, x1, y1],
        in_frame: true,
        occluded: false,
        visible_fraction: 1.0,
        center_normalized: Vec2::ZERO,
        depth_m: 3.0,
    }
}

/// `n` 64×64 images (floats in [0, 1]) of one blue square frame on a grey
/// background at a random place and size, with their ground truth.
pub fn synthetic(n: usize, seed: u64) -> (Vec<f32>, Vec<Vec<GateTruth>>) {
    let s = 64usize;
    let mut rng = SmallRng::seed_from_u64(seed);
    let mut images = Vec::with_capacity(n * s * s * 3);
    let mut truth = Vec::with_capacity(n);
    for _ in 0..n {
        let side = rng.random_range(10..40usize);
        let x0 = rng.random_range(0..s - side);
        let y0 = rng.random_range(0..s - side);
        let bar = (side / 6).max(2);
        let bg = rng.random_range(0.3..0.6f32);
        for y in 0..s {
            for x in 0..s {
                let inside = x >= x0 && x < x0 + side && y >= y0 && y < y0 + side;
                let opening =
                    x >= x0 + bar && x < x0 + side - bar && y >= y0 + bar && y < y0 + side - bar;
                let c = if inside && !opening {
                    [0.1, 0.2, 0.9]
                } else {
                    [bg, bg, bg * 0.9]
                };
                images.extend_from_slice(&c);
            }
        }
        truth.push(vec![gate(
            x0 as f32,
            y0 as f32,
            (x0 + side) as f32,
            (y0 + side) as f32,
        )]);
    }
    (images, truth)
}
