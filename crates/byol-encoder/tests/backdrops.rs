//! Backdrops behind the gates (`AugmentConfig::backdrop_prob`): off, the
//! labelled views are the plain ones; on, only the pixels inside a gate's
//! opening change, and they are another view's, from one place of it;
//! gates seen through the opening lose their label, whole gates of the
//! source that land inside it gain one, and a nearer gate in front of the
//! opening is never painted over.

mod common;

use byol_encoder::{AugmentConfig, augment_batch, augment_batch_labelled};
use gate_render::GateTruth;
use glam::Vec2;

const S: usize = 64;
const LEN: usize = S * S * 3;

fn backdrops_only() -> AugmentConfig {
    AugmentConfig {
        random_conv_prob: 0.0,
        cutout_prob: 0.0,
        backdrop_prob: 1.0,
        ..Default::default()
    }
}

/// A grey image whose pixel values also encode their place (so a copied
/// block is found at exactly one offset of its source).
fn textured(seed: f32) -> Vec<f32> {
    let mut img = Vec::with_capacity(LEN);
    for y in 0..S {
        for x in 0..S {
            let v = ((x * 7 + y * 13) % 64) as f32 / 64.0;
            img.extend_from_slice(&[v, (v + seed).fract(), 0.5]);
        }
    }
    img
}

/// Draws a blue square frame with outer box `(x0, y0)`–`(x0 + side)` and
/// returns its truth (opening corners 0.15 of the side inside it).
fn frame(img: &mut [f32], x0: usize, y0: usize, side: usize, depth_m: f32) -> GateTruth {
    let bar = (side * 15).div_ceil(100);
    for y in y0..y0 + side {
        for x in x0..x0 + side {
            let opening =
                x >= x0 + bar && x < x0 + side - bar && y >= y0 + bar && y < y0 + side - bar;
            if !opening {
                img[(y * S + x) * 3..][..3].copy_from_slice(&[0.1, 0.2, 0.9]);
            }
        }
    }
    let mut g = common::gate(x0 as f32, y0 as f32, (x0 + side) as f32, (y0 + side) as f32);
    g.depth_m = depth_m;
    g
}

fn inside_opening(g: &GateTruth, x: usize, y: usize) -> bool {
    let p = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
    let q = g.corners_px;
    (0..4).all(|k| (q[(k + 1) % 4] - q[k]).perp_dot(p - q[k]) >= 0.0)
}

fn block(img: &[f32], x0: usize, y0: usize, w: usize, h: usize) -> Vec<f32> {
    let mut out = Vec::new();
    for y in y0..y0 + h {
        out.extend_from_slice(&img[(y * S + x0) * 3..(y * S + x0 + w) * 3]);
    }
    out
}

#[test]
fn without_backdrops_the_labelled_views_are_the_plain_views() {
    let n = 6;
    let (images, truth) = common::synthetic(n, 4);
    let cfg = AugmentConfig::default();
    assert_eq!(cfg.backdrop_prob, 0.0, "backdrops are off by default");
    let (v, t) = augment_batch_labelled(&images, &truth, n, S, S, &cfg, 3);
    assert_eq!(v, augment_batch(&images, n, S, S, &cfg, 3));
    assert_eq!(t, truth);
    let bad = AugmentConfig {
        backdrop_prob: 1.5,
        ..Default::default()
    };
    let err = bad
        .validate()
        .expect_err("1.5 is no probability")
        .to_string();
    assert!(err.contains("backdrop_prob"), "{err}");
}

#[test]
fn only_the_opening_changes_and_it_shows_another_view() {
    let n = 4;
    let mut images = Vec::new();
    let mut truth = Vec::new();
    for k in 0..n {
        let mut img = textured(0.1 * k as f32);
        truth.push(vec![frame(&mut img, 4 + 3 * k, 6 + 2 * k, 30 + 4 * k, 3.0)]);
        images.extend(img);
    }
    let cfg = backdrops_only();
    for seed in 0..5u64 {
        let (v, t) = augment_batch_labelled(&images, &truth, n, S, S, &cfg, seed);
        assert_eq!(
            t, truth,
            "one gate per view, nothing behind it: the labels stay"
        );
        for i in 0..n {
            let (orig, view) = (&images[i * LEN..][..LEN], &v[i * LEN..][..LEN]);
            let g = &truth[i][0];
            let mut changed = 0;
            let mut cells = Vec::new();
            for y in 0..S {
                for x in 0..S {
                    let (a, b) = (&orig[(y * S + x) * 3..][..3], &view[(y * S + x) * 3..][..3]);
                    if inside_opening(g, x, y) {
                        changed += usize::from(a != b);
                        cells.push((x, y, [b[0], b[1], b[2]]));
                    } else {
                        assert_eq!(
                            a, b,
                            "seed {seed} view {i}: pixel ({x}, {y}) outside the opening changed"
                        );
                    }
                }
            }
            assert!(
                changed > 0,
                "seed {seed} view {i}: the opening did not change"
            );
            // One other view, one offset, explains every pixel of the opening.
            let (bx0, by0) = (
                g.corners_px[0].x.floor() as usize,
                g.corners_px[0].y.floor() as usize,
            );
            let explained = (0..n).filter(|&j| j != i).any(|j| {
                let src = &images[j * LEN..][..LEN];
                (0..S).any(|sy| {
                    (0..S).any(|sx| {
                        cells.iter().all(|&(x, y, c)| {
                            let (u, w) = (sx + x - bx0, sy + y - by0);
                            u < S && w < S && src[(w * S + u) * 3..][..3] == c
                        })
                    })
                })
            });
            assert!(
                explained,
                "seed {seed} view {i}: the opening is no block of another view"
            );
        }
    }
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    let a = augment_batch_labelled(&images, &truth, n, S, S, &cfg, 9);
    let b = one.install(|| augment_batch_labelled(&images, &truth, n, S, S, &cfg, 9));
    assert_eq!(a, b, "backdrops do not depend on the thread count");
}

#[test]
fn gates_behind_the_opening_are_covered_and_source_gates_carried() {
    // View 0: a large near gate with a small far one seen through it.
    // View 1: a small gate, which lands inside view 0's opening from
    // every place the backdrop can be taken.
    let mut v0 = textured(0.0);
    let near = frame(&mut v0, 2, 2, 60, 2.0);
    let far = frame(&mut v0, 26, 26, 10, 8.0);
    let mut v1 = textured(0.5);
    let small = frame(&mut v1, 30, 28, 8, 5.0);
    let images = [v0.clone(), v1.clone()].concat();
    let truth = vec![vec![near, far], vec![small]];
    let cfg = backdrops_only();
    let mut far_filled = 0;
    for seed in 0..40u64 {
        let (v, t) = augment_batch_labelled(&images, &truth, 2, S, S, &cfg, seed);
        assert!(
            t[0].contains(&near),
            "seed {seed}: the near gate keeps its label"
        );
        assert!(
            !t[0].contains(&far),
            "seed {seed}: the far gate was painted over and kept its label"
        );
        let carried: Vec<&GateTruth> = t[0].iter().filter(|m| **m != near).collect();
        assert_eq!(
            carried.len(),
            1,
            "seed {seed}: the small gate is carried once"
        );
        for m in carried {
            let [x0, y0, x1, y1] = m.bbox_px.map(|c| c as usize);
            assert_eq!(
                block(&v[..LEN], x0, y0, x1 - x0, y1 - y0),
                block(&v1, 30, 28, 8, 8),
                "seed {seed}: a carried label sits on the source gate's pixels"
            );
        }
        // View 1's gate is not covered by anything nearer: its own opening
        // (about 6 × 6 px) is filled from view 0.
        far_filled += usize::from(v[LEN..] != v1[..]);
    }
    assert!(far_filled > 0, "view 1's opening was never filled");
}

#[test]
fn a_nearer_gate_in_front_of_the_opening_is_never_painted_over() {
    let mut v0 = textured(0.0);
    let far = frame(&mut v0, 2, 2, 60, 8.0);
    // A small gate nearer to the camera, in front of the far gate's opening.
    let near = frame(&mut v0, 26, 26, 10, 1.0);
    let v1 = textured(0.5);
    let images = [v0.clone(), v1].concat();
    let truth = vec![vec![far, near], vec![]];
    let cfg = backdrops_only();
    let mut near_filled = 0;
    for seed in 0..10u64 {
        let (v, t) = augment_batch_labelled(&images, &truth, 2, S, S, &cfg, seed);
        assert_eq!(t[0], truth[0], "seed {seed}");
        for y in 0..S {
            for x in 0..S {
                let same = v[(y * S + x) * 3..][..3] == v0[(y * S + x) * 3..][..3];
                if !inside_opening(&near, x, y) {
                    assert!(
                        same,
                        "seed {seed}: pixel ({x}, {y}) changed outside the near gate's opening"
                    );
                } else {
                    near_filled += usize::from(!same);
                }
            }
        }
    }
    assert!(
        near_filled > 0,
        "the near gate's own opening was never filled"
    );
}
