//! A tiny seeded training run on synthetic gate images reduces the
//! detection loss and reaches a useful AP, with and without BYOL; the same
//! seed gives the same losses; a non-finite batch stops training with a
//! typed error and leaves the weights untouched, as does a diverging run.

mod common;

use byol_encoder::{
    DetectionConfig, EncoderConfig, EncoderError, TrainConfig, Trainer, evaluate_detection,
};
use gate_render::ImageBatch;

fn run(byol: f64, steps: usize) -> (Vec<f32>, Trainer) {
    run_with(byol, steps, DetectionConfig::default())
}

fn run_with(byol: f64, steps: usize, detection: DetectionConfig) -> (Vec<f32>, Trainer) {
    let cfg = TrainConfig {
        batch: 16,
        byol_weight: byol,
        lr: 1e-2,
        detection,
        ..Default::default()
    };
    let mut tr = Trainer::new(EncoderConfig::default(), cfg, steps, 5).expect("trainer");
    let mut losses = Vec::new();
    for k in 0..steps {
        let (x, t) = common::synthetic(16, 100 + k as u64);
        losses.push(tr.step(&x, &t).expect("step").detection);
    }
    (losses, tr)
}

fn mean(v: &[f32]) -> f32 {
    v.iter().sum::<f32>() / v.len() as f32
}

#[test]
fn detection_loss_falls_and_ap_rises() {
    let (x, t) = common::synthetic(64, 999);
    let bytes: Vec<u8> = x.iter().map(|v| (v * 255.0).round() as u8).collect();
    let fresh = byol_encoder::Encoder::new(EncoderConfig::default(), 5).expect("encoder");
    let untrained =
        evaluate_detection(&fresh, &bytes, &t, &DetectionConfig::default(), 32).expect("eval");
    for byol in [1.0, 0.0] {
        let (losses, tr) = run(byol, 150);
        let first = mean(&losses[..5]);
        let last = mean(&losses[losses.len() - 5..]);
        assert!(last < 0.5 * first, "byol {byol}: loss {first} -> {last}");
        let m = evaluate_detection(tr.encoder(), &bytes, &t, &DetectionConfig::default(), 32)
            .expect("eval");
        assert!(
            m.ap50 > 0.15 && m.ap50 > 5.0 * untrained.ap50,
            "byol {byol}: AP50 {} on held-out synthetic gates (untrained {})",
            m.ap50,
            untrained.ap50
        );
    }
}

/// The GIoU box loss with IoU-aware objectness learns too: the loss falls
/// and the boxes it places match the synthetic gates at IoU 0.5.
#[test]
fn giou_with_iou_objectness_learns() {
    let det = DetectionConfig {
        box_loss: byol_encoder::BoxLoss::Giou,
        iou_objectness: true,
        ..Default::default()
    };
    let (x, t) = common::synthetic(64, 999);
    let bytes: Vec<u8> = x.iter().map(|v| (v * 255.0).round() as u8).collect();
    let (losses, tr) = run_with(0.0, 150, det);
    let first = mean(&losses[..5]);
    let last = mean(&losses[losses.len() - 5..]);
    assert!(last < 0.5 * first, "loss {first} -> {last}");
    let m = evaluate_detection(tr.encoder(), &bytes, &t, &det, 32).expect("eval");
    assert!(m.ap50 > 0.15, "AP50 {} on held-out synthetic gates", m.ap50);
}

#[test]
fn same_seed_same_losses() {
    let (a, _) = run(1.0, 3);
    let (b, _) = run(1.0, 3);
    assert_eq!(a, b);
}

#[test]
fn non_finite_pixels_are_refused() {
    let (_, mut tr) = run(1.0, 1);
    let (mut x, t) = common::synthetic(16, 1);
    x[64 * 64 * 3 * 2 + 5] = f32::NAN;
    match tr.step(&x, &t) {
        Err(EncoderError::Images { got, .. }) => assert!(got.contains("image 2"), "{got}"),
        other => panic!("NaN pixel accepted: {other:?}"),
    }
    assert!(tr.step(&x[..10], &t).is_err(), "short batch accepted");
    assert_eq!(tr.steps(), 1);
}

#[test]
fn diverging_training_stops_with_a_typed_error_before_the_bad_update() {
    // An absurd learning rate blows the weights up within a few steps.
    let cfg = TrainConfig {
        batch: 8,
        lr: 1e9,
        ..Default::default()
    };
    let mut tr = Trainer::new(EncoderConfig::default(), cfg, 50, 0).expect("trainer");
    let probe = ImageBatch::from_raw(1, 64, 64, vec![90; 64 * 64 * 3]).expect("probe");
    for k in 0..50 {
        let (x, t) = common::synthetic(8, k);
        let before = tr.encoder().embed_vec(&probe).expect("embed");
        match tr.step(&x, &t) {
            Ok(_) => {}
            Err(EncoderError::NonFiniteLoss { step, .. }) => {
                assert_eq!(step, k as usize);
                let after = tr.encoder().embed_vec(&probe).expect("embed");
                assert_eq!(
                    before.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                    after.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
                );
                return;
            }
            Err(e) => panic!("unexpected error {e}"),
        }
    }
    panic!("lr 1e9 never produced a non-finite loss");
}

/// Gradients computed on slices of the batch (`grad_shards`) give the
/// one-slice run's losses and weights up to rounding, and the same bits
/// whatever the number of threads.
#[test]
fn sliced_gradients_match_the_whole_batch() {
    let train = |shards: usize| {
        let cfg = TrainConfig {
            batch: 16,
            lr: 1e-2,
            grad_shards: shards,
            detection: DetectionConfig {
                center_radius: 1.5,
                ..Default::default()
            },
            ..Default::default()
        };
        let mut tr = Trainer::new(EncoderConfig::default(), cfg, 10, 5).expect("trainer");
        let before = byol_encoder::encoder::var_tensors(tr.encoder().varmap()).expect("weights");
        let mut losses = Vec::new();
        for k in 0..3 {
            let (x, t) = common::synthetic(16, 200 + k);
            losses.push(tr.step(&x, &t).expect("step"));
        }
        let after = byol_encoder::encoder::var_tensors(tr.encoder().varmap()).expect("weights");
        let flat = |m: &std::collections::HashMap<String, candle_core::Tensor>| {
            let mut names: Vec<_> = m.keys().cloned().collect();
            names.sort();
            names
                .iter()
                .flat_map(|n| m[n].flatten_all().unwrap().to_vec1::<f32>().unwrap())
                .collect::<Vec<f32>>()
        };
        (losses, flat(&before), flat(&after))
    };
    let (l1, w0, w1) = train(1);
    // Three uneven slices (6 + 5 + 5 images).
    let (l3, _, w3) = train(3);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    let (l3_one_thread, _, w3_one_thread) = pool.install(|| train(3));
    for (a, b) in l1.iter().zip(&l3) {
        for (x, y) in [
            (a.total, b.total),
            (a.objectness, b.objectness),
            (a.boxes, b.boxes),
            (a.corners, b.corners),
            (a.byol, b.byol),
        ] {
            assert!((x - y).abs() <= 1e-4 * x.abs().max(1e-3), "{a:?} vs {b:?}");
        }
    }
    let moved = w0
        .iter()
        .zip(&w1)
        .map(|(a, b)| (a - b).abs())
        .fold(0f32, f32::max);
    let off = w1
        .iter()
        .zip(&w3)
        .map(|(a, b)| (a - b).abs())
        .fold(0f32, f32::max);
    eprintln!("sliced weights off by {off}, moved by {moved}");
    assert!(moved > 1e-3, "training did not move the weights ({moved})");
    assert!(
        off <= 1e-2 * moved,
        "sliced weights differ by {off}, steps moved them by {moved}"
    );
    assert_eq!(l3, l3_one_thread);
    assert_eq!(
        w3.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
        w3_one_thread
            .iter()
            .map(|v| v.to_bits())
            .collect::<Vec<_>>()
    );
}

#[test]
fn grad_shards_beyond_the_batch_are_refused() {
    for shards in [0, 17] {
        let cfg = TrainConfig {
            batch: 16,
            grad_shards: shards,
            ..Default::default()
        };
        match Trainer::new(EncoderConfig::default(), cfg, 10, 0) {
            Err(EncoderError::Config { field, .. }) => assert_eq!(field, "grad_shards"),
            other => panic!("grad_shards {shards} accepted: {other:?}"),
        }
    }
}
