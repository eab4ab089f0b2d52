//! Detection targets, decoding and metrics on hand-built cases: a gate's
//! encoded target decodes back to its box and corners; perfect detections
//! score AP 1, precision 1 and recall 1; a false positive and a miss lower
//! precision and recall as counted by hand; a detection of an ignored
//! (too small) gate is neither.

mod common;

use byol_encoder::{
    DetectionConfig, EncoderConfig, GateRole, HEAD_CHANNELS, HeadOutputs, MetricsAccumulator,
    STRIDES, Targets, decode, detection_loss, iou,
};
use candle_core::{Device, Tensor};
use common::gate;
use gate_render::GateTruth;

/// Head outputs whose every cell says "nothing" except where the targets
/// put a gate: there, a confident logit and the exact regression targets.
fn perfect_heads(t: &Targets, enc: &EncoderConfig) -> HeadOutputs {
    let grids = enc.grid_sizes();
    let levels = [0, 1, 2].map(|l| {
        let g = grids[l];
        let cells = t.n * g * g;
        let mut v = vec![0f32; cells * HEAD_CHANNELS];
        for c in 0..cells {
            let o = &mut v[c * HEAD_CHANNELS..(c + 1) * HEAD_CHANNELS];
            if t.obj[l][c] > 0.5 {
                o[0] = 8.0;
                o[1..5].copy_from_slice(&t.boxes[l][c * 4..c * 4 + 4]);
                o[5..13].copy_from_slice(&t.corners[l][c * 8..c * 8 + 8]);
            } else {
                o[0] = -8.0;
            }
        }
        Tensor::from_vec(v, (t.n, g, g, HEAD_CHANNELS), &Device::Cpu).expect("tensor")
    });
    HeadOutputs { levels }
}

#[test]
fn targets_decode_back_to_the_ground_truth() {
    let enc = EncoderConfig::default();
    let det = DetectionConfig::default();
    // Small (level 0), medium (level 1), large (level 2) gates.
    let truth = vec![
        vec![gate(10.0, 12.0, 24.0, 26.0)],
        vec![gate(20.0, 8.0, 50.0, 38.0)],
        vec![gate(2.0, 1.0, 62.0, 63.0), gate(40.0, 40.0, 52.0, 52.0)],
    ];
    let t = Targets::build(&truth, &enc, &det);
    assert_eq!(t.positives, 4);
    assert_eq!(t.obj[0].iter().sum::<f32>(), 2.0);
    assert_eq!(t.obj[1].iter().sum::<f32>(), 1.0);
    assert_eq!(t.obj[2].iter().sum::<f32>(), 1.0);
    // Gate 0 (centre 17, 19, stride 8) sits in level-0 cell row 2, col 2.
    assert_eq!(t.obj[0][2 * 8 + 2], 1.0);
    let heads = perfect_heads(&t, &enc);
    let dets = decode(&heads, 0.5, &det).expect("decode");
    for (d, gt) in dets.iter().zip(&truth) {
        assert_eq!(d.len(), gt.len());
        for g in gt {
            let best = d
                .iter()
                .map(|x| iou(&x.bbox_px, &g.bbox_px))
                .fold(0.0, f32::max);
            assert!(best > 0.999, "box not recovered: IoU {best}");
        }
    }
    let m = {
        let mut acc = MetricsAccumulator::new(det);
        for (d, gt) in dets.iter().zip(&truth) {
            acc.add(d, gt);
        }
        acc.finish()
    };
    assert_eq!(m.gates, 4);
    assert!(
        (m.ap50 - 1.0).abs() < 1e-9 && m.precision == 1.0 && m.recall == 1.0,
        "{m:?}"
    );
    assert!(m.corner_error_px < 1e-3, "{m:?}");
    // Perfect heads have a lower loss than the same heads with a wrong box.
    let good = detection_loss(&heads, &t, &det)
        .expect("loss")
        .total
        .to_scalar::<f32>()
        .expect("s");
    let mut t_shift = t.clone();
    for b in t_shift.boxes[0].iter_mut() {
        *b += 0.5;
    }
    let bad = detection_loss(&heads, &t_shift, &det)
        .expect("loss")
        .total
        .to_scalar::<f32>()
        .expect("s");
    assert!(bad > good + 0.1, "good {good} bad {bad}");
    assert_eq!(STRIDES, [8, 16, 32]);
}

#[test]
fn precision_recall_and_ignored_gates_by_hand() {
    let det = DetectionConfig::default();
    let a = gate(10.0, 10.0, 30.0, 30.0);
    let b = gate(40.0, 40.0, 60.0, 60.0);
    let tiny = gate(2.0, 50.0, 4.0, 52.0);
    assert_eq!(det.role(&tiny), GateRole::Ignored);
    let hit = byol_encoder::Detection {
        score: 0.9,
        bbox_px: [11.0, 10.0, 30.0, 31.0],
        corners_px: [[0.0; 2]; 4],
    };
    let false_pos = byol_encoder::Detection {
        score: 0.8,
        bbox_px: [30.0, 0.0, 40.0, 10.0],
        corners_px: [[0.0; 2]; 4],
    };
    let on_tiny = byol_encoder::Detection {
        score: 0.95,
        bbox_px: [2.0, 50.0, 4.0, 52.0],
        corners_px: [[0.0; 2]; 4],
    };
    let mut acc = MetricsAccumulator::new(det);
    acc.add(&[hit, false_pos, on_tiny], &[a, b, tiny]);
    let m = acc.finish();
    // Two positives, one found; one false positive; the tiny one ignored.
    assert_eq!(m.gates, 2);
    assert!((m.precision - 0.5).abs() < 1e-9, "{m:?}");
    assert!((m.recall - 0.5).abs() < 1e-9, "{m:?}");
    // Ranked: hit (P 1, R 0.5), then the false positive: AP = 0.5.
    assert!((m.ap50 - 0.5).abs() < 1e-9, "{m:?}");
}

/// AP by gate size, as COCO's: a gate outside the range is ignored, and so
/// is an unmatched detection of a size outside it.
#[test]
fn size_ranges_score_only_gates_of_that_size() {
    let det = DetectionConfig::default();
    let small = gate(10.0, 10.0, 16.0, 16.0);
    // Openings 4.2 px and 28 px across (the frame is 15 % on each side).
    let large = gate(40.0, 40.0, 80.0, 80.0);
    assert!((byol_encoder::gate_size_px(&large) - 28.0).abs() < 1e-4);
    assert!((byol_encoder::gate_size_px(&small) - 4.2).abs() < 1e-4);
    let on_large = byol_encoder::Detection {
        score: 0.9,
        bbox_px: [40.0, 40.0, 80.0, 81.0],
        corners_px: [[0.0; 2]; 4],
    };
    let small_fp = byol_encoder::Detection {
        score: 0.95,
        bbox_px: [80.0, 0.0, 85.0, 5.0],
        corners_px: [[0.0; 2]; 4],
    };
    let large_fp = byol_encoder::Detection {
        score: 0.8,
        bbox_px: [0.0, 60.0, 30.0, 90.0],
        corners_px: [[0.0; 2]; 4],
    };
    let dets = [on_large, small_fp, large_fp];
    let truth = [small, large];
    // All sizes: two gates, one found, two false positives above it or not.
    let mut all = MetricsAccumulator::new(det);
    all.add(&dets, &truth);
    assert_eq!(all.finish().gates, 2);
    // Large only: the small gate and the small false positive do not count.
    let mut big = MetricsAccumulator::for_sizes(det, 24.0, f32::INFINITY);
    big.add(&dets, &truth);
    let m = big.finish();
    assert_eq!(m.gates, 1);
    assert!((m.recall - 1.0).abs() < 1e-9, "{m:?}");
    assert!((m.precision - 0.5).abs() < 1e-9, "{m:?}");
    assert!((m.ap50 - 1.0).abs() < 1e-9, "{m:?}");
    // Small only: the one small gate missed, the small false positive counts.
    let mut little = MetricsAccumulator::for_sizes(det, 0.0, 8.0);
    little.add(&dets, &truth);
    let m = little.finish();
    assert_eq!(m.gates, 1);
    assert_eq!(m.ap50, 0.0);
    assert!((m.precision - 0.0).abs() < 1e-9, "{m:?}");
}

/// A visibility floor scores only the gates in plain view: a partly hidden
/// positive is ignored, missed or found, and the rest is scored as before.
#[test]
fn a_visibility_floor_ignores_partly_hidden_gates() {
    let det = DetectionConfig::default();
    let plain = gate(0.0, 0.0, 20.0, 20.0);
    let hidden = GateTruth {
        visible_fraction: 0.6,
        ..gate(30.0, 30.0, 50.0, 50.0)
    };
    let on = |g: &GateTruth, score: f32| byol_encoder::Detection {
        score,
        bbox_px: g.bbox_px,
        corners_px: [[0.0; 2]; 4],
    };
    let fp = byol_encoder::Detection {
        score: 0.7,
        bbox_px: [0.0, 40.0, 12.0, 60.0],
        corners_px: [[0.0; 2]; 4],
    };
    // The hidden gate missed: a miss without the floor, nothing with it.
    let dets = [on(&plain, 0.9), fp];
    let truth = [plain, hidden];
    let mut all = MetricsAccumulator::new(det);
    all.add(&dets, &truth);
    let m = all.finish();
    assert_eq!(m.gates, 2);
    assert!((m.recall - 0.5).abs() < 1e-9, "{m:?}");
    let mut visible = MetricsAccumulator::new(det).with_min_visible(1.0);
    visible.add(&dets, &truth);
    let m = visible.finish();
    assert_eq!(m.gates, 1);
    assert!((m.recall - 1.0).abs() < 1e-9, "{m:?}");
    assert!((m.ap50 - 1.0).abs() < 1e-9, "{m:?}");
    // Found, the hidden gate is no false positive under the floor either;
    // the unmatched detection still is.
    let dets = [on(&hidden, 0.95), on(&plain, 0.9), fp];
    let mut visible = MetricsAccumulator::new(det).with_min_visible(1.0);
    visible.add(&dets, &truth);
    let m = visible.finish();
    assert!((m.precision - 0.5).abs() < 1e-9, "{m:?}");
    assert!((m.ap50 - 1.0).abs() < 1e-9, "{m:?}");
}

/// Centre sampling: with `center_radius` 1 a gate owns the cells whose
/// centres lie within one stride of its box centre on both axes (and inside
/// its box), each with the box relative to its own centre, so all decode to
/// the same box; a neighbour never takes another gate's centre cell.
#[test]
fn centre_sampling_assigns_the_neighbouring_cells() {
    let enc = EncoderConfig::default();
    let det = DetectionConfig {
        center_radius: 1.0,
        ..DetectionConfig::default()
    };
    let cell = |col: usize, row: usize| row * 8 + col;
    // Centre (19, 21) at stride 8 is (2.375, 2.625) cells: the cell centres
    // of columns 1, 2 and rows 2, 3 are within one stride, those of
    // column 3 and row 1 are not.
    let a = gate(12.0, 14.0, 26.0, 28.0);
    let t = Targets::build(&[vec![a]], &enc, &det);
    assert_eq!(t.positives, 4);
    for (c, r) in [(1, 2), (2, 2), (1, 3), (2, 3)] {
        assert_eq!(t.obj[0][cell(c, r)], 1.0, "cell ({c}, {r})");
    }
    let heads = perfect_heads(&t, &enc);
    let dets = decode(&heads, 0.5, &det).expect("decode");
    // Four identical boxes, one after non-maximum suppression.
    assert_eq!(dets[0].len(), 1);
    assert!(iou(&dets[0][0].bbox_px, &a.bbox_px) > 0.999);
    // Radius 0.5: the neighbours are 0.875 strides away, so none.
    let half = DetectionConfig {
        center_radius: 0.5,
        ..det
    };
    assert_eq!(Targets::build(&[vec![a]], &enc, &half).positives, 1);
    // A smaller gate centred in one of a's neighbours, (1, 2), keeps it.
    let b = gate(10.0, 16.0, 20.0, 26.0);
    let t = Targets::build(&[vec![a, b]], &enc, &det);
    assert!((t.boxes[0][cell(1, 2) * 4] - (15.0 / 8.0 - 1.5)).abs() < 1e-6);
    assert!((t.boxes[0][cell(2, 2) * 4] - (19.0 / 8.0 - 2.5)).abs() < 1e-6);
    assert_eq!(t.positives, 4);
    // The default keeps one cell per gate.
    let t = Targets::build(&[vec![a, b]], &enc, &DetectionConfig::default());
    assert_eq!(t.positives, 2);
}

/// GIoU against values worked by hand, and the GIoU box loss: zero for the
/// exact box, larger the further the box is off.
#[test]
fn giou_by_hand_and_as_the_box_loss() {
    let rows =
        |v: &[[f32; 4]]| Tensor::from_vec(v.concat(), (v.len(), 4), &Device::Cpu).expect("tensor");
    // (dx, dy, ln w, ln h): a unit box at the origin against itself, one
    // shifted by half its width (IoU 1/3, hull = union: GIoU 1/3), and one
    // of side 1 two units away (IoU 0, hull 3 × 1, union 2: GIoU −1/3).
    let target = rows(&[[0.0; 4], [0.0; 4], [0.0; 4]]);
    let pred = rows(&[[0.0; 4], [0.5, 0.0, 0.0, 0.0], [2.0, 0.0, 0.0, 0.0]]);
    let g = byol_encoder::giou(&pred, &target)
        .expect("giou")
        .to_vec1::<f32>()
        .expect("v");
    for (got, want) in g.iter().zip([1.0, 1.0 / 3.0, -1.0 / 3.0]) {
        assert!((got - want).abs() < 1e-6, "{g:?}");
    }
    // A box twice as wide: IoU 1/2, hull = union.
    let wide = rows(&[[0.0, 0.0, 2f32.ln(), 0.0]]);
    let g = byol_encoder::giou(&wide, &rows(&[[0.0; 4]])).expect("giou");
    assert!((g.to_vec1::<f32>().expect("v")[0] - 0.5).abs() < 1e-6);

    let enc = EncoderConfig::default();
    let det = DetectionConfig {
        box_loss: byol_encoder::BoxLoss::Giou,
        ..Default::default()
    };
    let truth = vec![vec![gate(10.0, 12.0, 30.0, 28.0)]];
    let t = Targets::build(&truth, &enc, &det);
    let heads = perfect_heads(&t, &enc);
    let boxes = |t: &Targets| {
        detection_loss(&heads, t, &det)
            .expect("loss")
            .boxes
            .to_scalar::<f32>()
            .expect("s")
    };
    assert!(boxes(&t).abs() < 1e-6, "exact box: {}", boxes(&t));
    let shifted = |by: f32| {
        let mut s = t.clone();
        for l in 0..3 {
            for (c, o) in s.obj[l].iter().enumerate() {
                if *o > 0.5 {
                    s.boxes[l][c * 4] += by;
                }
            }
        }
        s
    };
    let (near, far) = (boxes(&shifted(0.1)), boxes(&shifted(0.4)));
    assert!(near > 0.01 && far > 2.0 * near, "near {near} far {far}");
    // IoU-aware objectness: the exact box keeps the objectness target 1;
    // a box off by 0.4 of a stride lowers it, and the confident logit of
    // the perfect heads then costs more.
    let iou_obj = DetectionConfig {
        iou_objectness: true,
        ..det
    };
    let objectness = |d: &DetectionConfig, t: &Targets| {
        detection_loss(&heads, t, d)
            .expect("loss")
            .objectness
            .to_scalar::<f32>()
            .expect("s")
    };
    let exact = objectness(&det, &t);
    assert!((objectness(&iou_obj, &t) - exact).abs() < 1e-5);
    assert!(objectness(&iou_obj, &shifted(0.4)) > exact + 0.5);
    assert!((objectness(&det, &shifted(0.4)) - exact).abs() < 1e-5);
    // The spelling of recipes and flags.
    assert_eq!(
        "giou".parse::<byol_encoder::BoxLoss>().expect("parse"),
        det.box_loss
    );
    let e = "iou".parse::<byol_encoder::BoxLoss>().expect_err("unknown");
    assert!(e.to_string().contains("box_loss"), "{e}");
}

/// `match_iou` moves the IoU a detection needs to match a gate.
#[test]
fn match_iou_sets_the_matching_threshold() {
    let a = gate(10.0, 10.0, 30.0, 30.0);
    // A 20 × 16 box overlapping the 20 × 20 gate by 20 × 10: IoU 200 / 520.
    let loose = byol_encoder::Detection {
        score: 0.9,
        bbox_px: [10.0, 20.0, 30.0, 36.0],
        corners_px: [[0.0; 2]; 4],
    };
    let v = iou(&loose.bbox_px, &a.bbox_px);
    assert!(v > 0.3 && v < 0.5, "IoU {v}");
    let ap = |match_iou: f32| {
        let mut acc = MetricsAccumulator::new(DetectionConfig {
            match_iou,
            ..Default::default()
        });
        acc.add(&[loose], &[a]);
        acc.finish().ap50
    };
    assert_eq!(ap(0.5), 0.0);
    assert!((ap(0.3) - 1.0).abs() < 1e-9);
}
