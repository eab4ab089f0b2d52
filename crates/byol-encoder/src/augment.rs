//! The paper's training augmentations, on f32 NHWC images in [0, 1].
//!
//! - **Random convolution** (Lee et al. 2020): a fresh random `k×k` kernel
//!   `3 → 3` (k ∈ {1, 3}, weights `N(0, 1/(3k²))`), applied to the whole
//!   image with zero padding, each output channel min–max rescaled to
//!   [0, 1], then blended with the original by a random `α ∈ [0, 1)`:
//!   colours, contrast and edges change, geometry does not.
//! - **Random cutout-color**: 1 to `max_cutouts` axis-aligned rectangles
//!   (sides between `min_cutout_px` and `max_cutout_px`) filled with a
//!   random colour each.
//!
//! Neither is one of the test-time disturbances (hue shift, brightness,
//! blue boxes, random objects); those are never used for training.

use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Settings of the two augmentations.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AugmentConfig {
    /// Probability that a view gets the random convolution (default: 0.8).
    pub random_conv_prob: f32,
    /// Probability that a view gets cutout-color (default: 0.5).
    pub cutout_prob: f32,
    /// Most rectangles per view (default: 3).
    pub max_cutouts: usize,
    /// Smallest rectangle side in pixels (default: 4).
    pub min_cutout_px: usize,
    /// Largest rectangle side in pixels (default: 20).
    pub max_cutout_px: usize,
}

impl Default for AugmentConfig {
    fn default() -> Self {
        Self {
            random_conv_prob: 0.8,
            cutout_prob: 0.5,
            max_cutouts: 3,
            min_cutout_px: 4,
            max_cutout_px: 20,
        }
    }
}

/// Applies a random `k×k` convolution to one `h×w×3` image in place
/// (see the module docs).
pub fn random_convolution(img: &mut [f32], h: usize, w: usize, rng: &mut SmallRng) {
    let k: usize = if rng.random::<bool>() { 1 } else { 3 };
    let std = (1.0 / (3.0 * (k * k) as f32)).sqrt();
    let normal = Normal::new(0.0f32, std).unwrap_or_else(|_| unreachable!("std > 0"));
    let kernel: Vec<f32> = (0..k * k * 3 * 3).map(|_| normal.sample(rng)).collect();
    let alpha: f32 = rng.random_range(0.0..1.0);
    let r = (k / 2) as isize;
    let mut out = vec![0f32; h * w * 3];
    for y in 0..h {
        for x in 0..w {
            let mut acc = [0f32; 3];
            for ky in 0..k {
                let iy = y as isize + ky as isize - r;
                if iy < 0 || iy >= h as isize {
                    continue;
                }
                for kx in 0..k {
                    let ix = x as isize + kx as isize - r;
                    if ix < 0 || ix >= w as isize {
                        continue;
                    }
                    let p = &img[(iy as usize * w + ix as usize) * 3..][..3];
                    let kk = &kernel[(ky * k + kx) * 9..][..9];
                    for co in 0..3 {
                        acc[co] +=
                            kk[co * 3] * p[0] + kk[co * 3 + 1] * p[1] + kk[co * 3 + 2] * p[2];
                    }
                }
            }
            out[(y * w + x) * 3..][..3].copy_from_slice(&acc);
        }
    }
    for c in 0..3 {
        let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
        for px in out.chunks_exact(3) {
            lo = lo.min(px[c]);
            hi = hi.max(px[c]);
        }
        let scale = if hi - lo > 1e-6 { 1.0 / (hi - lo) } else { 0.0 };
        for (o, i) in out.chunks_exact(3).zip(img.chunks_exact_mut(3)) {
            let v = (o[c] - lo) * scale;
            i[c] = alpha * i[c] + (1.0 - alpha) * v;
        }
    }
}

/// Fills 1 to `cfg.max_cutouts` random rectangles of one `h×w×3` image
/// with random colours, in place.
pub fn cutout_color(img: &mut [f32], h: usize, w: usize, cfg: &AugmentConfig, rng: &mut SmallRng) {
    let n = rng.random_range(1..=cfg.max_cutouts.max(1));
    let lo = cfg.min_cutout_px.max(1);
    let hi = cfg.max_cutout_px.max(lo);
    for _ in 0..n {
        let rw = rng.random_range(lo..=hi).min(w);
        let rh = rng.random_range(lo..=hi).min(h);
        let x0 = rng.random_range(0..=w - rw);
        let y0 = rng.random_range(0..=h - rh);
        let color: [f32; 3] = [rng.random(), rng.random(), rng.random()];
        for y in y0..y0 + rh {
            for x in x0..x0 + rw {
                img[(y * w + x) * 3..][..3].copy_from_slice(&color);
            }
        }
    }
}

/// One augmented view of every image of an `[n, h, w, 3]` batch; image `i`
/// draws from a generator seeded by `(seed, i)`, so the result does not
/// depend on the thread count.
pub fn augment_batch(
    images: &[f32],
    n: usize,
    h: usize,
    w: usize,
    cfg: &AugmentConfig,
    seed: u64,
) -> Vec<f32> {
    let mut out = images.to_vec();
    let len = h * w * 3;
    out.par_chunks_mut(len)
        .take(n)
        .enumerate()
        .for_each(|(i, img)| {
            let mut rng =
                SmallRng::seed_from_u64(seed ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
            if rng.random::<f32>() < cfg.random_conv_prob {
                random_convolution(img, h, w, &mut rng);
            }
            if rng.random::<f32>() < cfg.cutout_prob {
                cutout_color(img, h, w, cfg, &mut rng);
            }
        });
    out
}
