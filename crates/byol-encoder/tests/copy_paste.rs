//! Copy-paste of other views (`AugmentConfig::paste_prob`): off, the
//! labelled views are the plain ones bit for bit; on, every label that was
//! not in the view's own truth is a whole gate of another image of the
//! batch whose pixels were pasted with it, every own gate that disappeared
//! was covered, and the views do not depend on the thread count.

mod common;

use byol_encoder::{AugmentConfig, augment_batch, augment_batch_labelled};
use gate_render::GateTruth;

const S: usize = 64;

fn pixels(img: &[f32], b: [f32; 4]) -> Vec<f32> {
    let (x0, y0, x1, y1) = (b[0] as usize, b[1] as usize, b[2] as usize, b[3] as usize);
    let mut out = Vec::new();
    for y in y0..y1 {
        out.extend_from_slice(&img[(y * S + x0) * 3..(y * S + x1) * 3]);
    }
    out
}

fn interior(g: &GateTruth) -> bool {
    let [x0, y0, x1, y1] = g.bbox_px;
    x0 > 0.0 && y0 > 0.0 && x1 < S as f32 && y1 < S as f32
}

fn paste_only() -> AugmentConfig {
    AugmentConfig {
        random_conv_prob: 0.0,
        cutout_prob: 0.0,
        paste_prob: 1.0,
        ..Default::default()
    }
}

#[test]
fn without_pastes_the_labelled_views_are_the_plain_views() {
    let n = 8;
    let (images, truth) = common::synthetic(n, 3);
    let cfg = AugmentConfig::default();
    assert_eq!(cfg.paste_prob, 0.0, "pasting is off by default");
    for seed in [0, 7, 99] {
        let (v, t) = augment_batch_labelled(&images, &truth, n, S, S, &cfg, seed);
        assert_eq!(v, augment_batch(&images, n, S, S, &cfg, seed));
        assert_eq!(t, truth);
    }
}

#[test]
fn a_whole_image_paste_carries_the_source_gates() {
    let n = 2;
    let (images, truth) = common::synthetic(n, 11);
    let cfg = AugmentConfig {
        max_pastes: 1,
        min_paste_px: S,
        max_paste_px: S,
        ..paste_only()
    };
    let (v, t) = augment_batch_labelled(&images, &truth, n, S, S, &cfg, 5);
    assert!(
        truth.iter().flatten().any(interior),
        "the batch has a gate to carry"
    );
    for i in 0..n {
        let j = 1 - i;
        assert_eq!(
            &v[i * S * S * 3..][..S * S * 3],
            &images[j * S * S * 3..][..S * S * 3]
        );
        let expected: Vec<GateTruth> = truth[j].iter().copied().filter(interior).collect();
        assert_eq!(t[i], expected, "view {i}");
    }
}

#[test]
fn pasted_gates_sit_on_their_pixels_and_lost_gates_were_covered() {
    let n = 8;
    // One paste per view: a later paste could cover part of a pasted gate.
    let cfg = AugmentConfig {
        max_pastes: 1,
        min_paste_px: 8,
        max_paste_px: 48,
        ..paste_only()
    };
    let (mut moved, mut lost, mut occluded) = (0, 0, 0);
    for seed in 0..20u64 {
        let (images, truth) = common::synthetic(n, 100 + seed);
        let (v, t) = augment_batch_labelled(&images, &truth, n, S, S, &cfg, seed);
        let len = S * S * 3;
        for i in 0..n {
            let view = &v[i * len..][..len];
            for m in &t[i] {
                if let Some(own) = truth[i].iter().find(|g| g.bbox_px == m.bbox_px) {
                    occluded += usize::from(m.occluded && !own.occluded);
                    continue;
                }
                moved += 1;
                let here = pixels(view, m.bbox_px);
                let found = (0..n).filter(|&j| j != i).any(|j| {
                    truth[j].iter().any(|g| {
                        let (w, h) = (g.bbox_px[2] - g.bbox_px[0], g.bbox_px[3] - g.bbox_px[1]);
                        w == m.bbox_px[2] - m.bbox_px[0]
                            && h == m.bbox_px[3] - m.bbox_px[1]
                            && interior(g)
                            && pixels(&images[j * len..][..len], g.bbox_px) == here
                    })
                });
                assert!(
                    found,
                    "seed {seed} view {i}: label {m:?} is on no pasted gate"
                );
            }
            for g in &truth[i] {
                if !t[i].iter().any(|m| m.bbox_px == g.bbox_px) {
                    lost += 1;
                    assert_ne!(
                        pixels(view, g.bbox_px),
                        pixels(&images[i * len..][..len], g.bbox_px),
                        "seed {seed} view {i}: a gate lost its label but not its pixels"
                    );
                }
            }
        }
    }
    assert!(
        moved > 0 && lost > 0 && occluded > 0,
        "20 batches should move, cover and half-cover some gates: {moved} / {lost} / {occluded}"
    );
}

#[test]
fn labelled_views_are_seeded_and_thread_count_independent() {
    let n = 8;
    let (images, truth) = common::synthetic(n, 21);
    let cfg = AugmentConfig {
        paste_prob: 0.7,
        ..Default::default()
    };
    let a = augment_batch_labelled(&images, &truth, n, S, S, &cfg, 42);
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    let b = one.install(|| augment_batch_labelled(&images, &truth, n, S, S, &cfg, 42));
    assert_eq!(a, b);
    assert_ne!(
        a.0,
        augment_batch_labelled(&images, &truth, n, S, S, &cfg, 43).0
    );
}
