//! Detection targets, loss, decoding and metrics (anchor-free, one cell per
//! gate).
//!
//! A gate is a *positive* when it is in the image, not occluded, at least
//! `min_visible_fraction` of its frame is visible and its box is at least
//! `min_box_px` on each side; other gates in the image are *ignored*
//! (neither a miss nor, when detected, a false positive). Each positive is
//! assigned to the scale whose nominal size (twice its stride: 16, 32, 64 px
//! at 64×64) is nearest its larger box side in log space, and to the cell
//! holding its box centre; if two gates share a cell the larger one wins.
//! With `center_radius` r > 0 the neighbouring cells whose centres lie
//! within r strides of the box centre on both axes (and inside the box) are
//! positives of that gate too, as YOLOv5 and FCOS's centre sampling assign
//! several cells per object: more positives per gate, and a gate whose
//! centre sits near a cell border no longer has a near-identical negative
//! beside it.
//!
//! Per cell the head predicts an objectness logit, the box as
//! `(dx, dy, ln w/s, ln h/s)` — centre offsets from the cell centre and log
//! size in units of the stride `s` — and the four opening corners as
//! offsets from the cell centre in units of `4 s`.
//!
//! The loss is the objectness BCE summed over cells and averaged over
//! images, plus `box_weight` times the box loss and `corner_weight`
//! times the corner smooth-L1, both averaged over positives (corners only
//! where all four are in front of the camera). The box loss is the
//! smooth-L1 of the four box outputs ([`BoxLoss::SmoothL1`], the default)
//! or 1 − GIoU of the decoded box against the gate's
//! ([`BoxLoss::Giou`], Rezatofighi et al. 2019, as YOLOv5's CIoU and
//! YOLOv8's are IoU losses): the smooth-L1's gradient vanishes for small
//! errors, while on a 10 px gate a box 2 px off on both axes — 0.25 of the
//! stride-8 cell, a smooth-L1 of 0.03 per offset — overlaps it at IoU
//! 0.47, a miss at AP50.

use candle_core::Tensor;
use gate_render::GateTruth;
use serde::{Deserialize, Serialize};

use crate::encoder::{EncoderConfig, HEAD_CHANNELS, HeadOutputs, LEVELS, STRIDES};
use crate::error::{EncoderError, Result};

/// Settings of the detection targets, loss and decoding.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DetectionConfig {
    /// A gate smaller than this (px, either side) is ignored (default: 3).
    pub min_box_px: f32,
    /// A gate with less of its frame visible is ignored (default: 0.25).
    pub min_visible_fraction: f32,
    /// Weight of the box regression (default: 2.0).
    pub box_weight: f32,
    /// Weight of the corner regression (default: 1.0).
    pub corner_weight: f32,
    /// Score above which a cell is a detection for precision and recall
    /// (default: 0.5).
    pub conf_threshold: f32,
    /// Non-maximum suppression IoU (default: 0.5).
    pub nms_iou: f32,
    /// Centre sampling: cells whose centres lie within this many strides of
    /// a gate's box centre on both axes, and inside its box, are positives
    /// too; 0 assigns the centre cell only (default: 0).
    pub center_radius: f32,
    /// The box regression's loss (default: smooth-L1).
    pub box_loss: BoxLoss,
    /// IoU-aware objectness: a positive cell's objectness target is the
    /// IoU of its predicted box with the gate's (held constant), not 1, as
    /// YOLOv5's is, so that the score ranks detections by how well they
    /// place the box — AP ranks by the score, and non-maximum suppression
    /// keeps the best-scored box (default: false).
    pub iou_objectness: bool,
    /// IoU a detection needs with a gate to match it in the metrics
    /// (default: 0.5, AP50; a lower value separates finding a gate from
    /// placing its box).
    pub match_iou: f32,
}

/// The loss of the box regression.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BoxLoss {
    /// Smooth-L1 (β = 1) of `(dx, dy, ln w/s, ln h/s)` against the targets.
    #[default]
    SmoothL1,
    /// 1 − GIoU of the decoded box against the gate's box.
    Giou,
}

impl BoxLoss {
    /// The spelling of recipes and flags (`smooth-l1`, `giou`).
    pub fn label(self) -> &'static str {
        match self {
            BoxLoss::SmoothL1 => "smooth-l1",
            BoxLoss::Giou => "giou",
        }
    }
}

impl std::fmt::Display for BoxLoss {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.label())
    }
}

impl std::str::FromStr for BoxLoss {
    type Err = EncoderError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "smooth-l1" => Ok(BoxLoss::SmoothL1),
            "giou" => Ok(BoxLoss::Giou),
            other => Err(EncoderError::Config {
                field: "box_loss",
                reason: format!("must be `smooth-l1` or `giou`, got `{other}`"),
            }),
        }
    }
}

impl Default for DetectionConfig {
    fn default() -> Self {
        Self {
            min_box_px: 3.0,
            min_visible_fraction: 0.25,
            box_weight: 2.0,
            corner_weight: 1.0,
            conf_threshold: 0.5,
            nms_iou: 0.5,
            center_radius: 0.0,
            box_loss: BoxLoss::SmoothL1,
            iou_objectness: false,
            match_iou: 0.5,
        }
    }
}

/// What a ground-truth gate counts as.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GateRole {
    /// Must be detected.
    Positive,
    /// In the image but too small, hidden or occluded: neither a miss nor
    /// a false positive.
    Ignored,
    /// Not in the image.
    Absent,
}

impl DetectionConfig {
    /// The role of one gate's ground truth.
    pub fn role(&self, t: &GateTruth) -> GateRole {
        if !t.in_frame {
            return GateRole::Absent;
        }
        let [x0, y0, x1, y1] = t.bbox_px;
        if !t.occluded
            && t.visible_fraction >= self.min_visible_fraction
            && x1 - x0 >= self.min_box_px
            && y1 - y0 >= self.min_box_px
        {
            GateRole::Positive
        } else {
            GateRole::Ignored
        }
    }
}

/// Scale a box of larger side `side_px` is assigned to.
pub fn level_for(side_px: f32) -> usize {
    let mut best = 0;
    let mut best_d = f32::INFINITY;
    for (l, s) in STRIDES.iter().enumerate() {
        let d = (side_px / (2.0 * *s as f32)).ln().abs();
        if d < best_d {
            best_d = d;
            best = l;
        }
    }
    best
}

/// Per-cell targets of one batch, flat per scale.
#[derive(Clone, Debug, Default)]
pub struct Targets {
    /// Objectness (0/1), `[N·h·w]` per scale.
    pub obj: [Vec<f32>; LEVELS],
    /// Box targets, `[N·h·w·4]`.
    pub boxes: [Vec<f32>; LEVELS],
    /// Corner targets, `[N·h·w·8]`.
    pub corners: [Vec<f32>; LEVELS],
    /// 1 where the corner targets are valid.
    pub corner_mask: [Vec<f32>; LEVELS],
    /// Number of images.
    pub n: usize,
    /// Number of positive cells (one per positive gate unless centre
    /// sampling assigns several).
    pub positives: usize,
}

impl Targets {
    /// Targets for `truth[i]`, the ground truth of image `i`.
    pub fn build(truth: &[Vec<GateTruth>], enc: &EncoderConfig, det: &DetectionConfig) -> Self {
        let n = truth.len();
        let grids = enc.grid_sizes();
        let mut t = Targets {
            n,
            ..Default::default()
        };
        for l in 0..LEVELS {
            let cells = n * grids[l] * grids[l];
            t.obj[l] = vec![0.0; cells];
            t.boxes[l] = vec![0.0; cells * 4];
            t.corners[l] = vec![0.0; cells * 8];
            t.corner_mask[l] = vec![0.0; cells];
        }
        // Size of the gate currently owning each cell.
        let mut owner: [Vec<f32>; LEVELS] = grids.map(|g| vec![0.0; n * g * g]);
        let r = det.center_radius.max(0.0);
        // Pass 0 assigns every gate's centre cell (the larger gate wins a
        // shared cell); pass 1 gives centre sampling's neighbours to the
        // cells no gate's centre claimed.
        for pass in 0..if r > 0.0 { 2 } else { 1 } {
            for (i, gates) in truth.iter().enumerate() {
                for g in gates {
                    if det.role(g) != GateRole::Positive {
                        continue;
                    }
                    let [x0, y0, x1, y1] = g.bbox_px;
                    let (bw, bh) = (x1 - x0, y1 - y0);
                    let l = level_for(bw.max(bh));
                    let s = STRIDES[l] as f32;
                    let gs = grids[l];
                    let (cx, cy) = (0.5 * (x0 + x1) / s, 0.5 * (y0 + y1) / s);
                    let col = (cx as usize).min(gs - 1);
                    let row = (cy as usize).min(gs - 1);
                    let reach = if pass == 0 { 0 } else { r.ceil() as usize };
                    for rr in row.saturating_sub(reach)..(row + reach + 1).min(gs) {
                        for cc in col.saturating_sub(reach)..(col + reach + 1).min(gs) {
                            let (ccx, ccy) = (cc as f32 + 0.5, rr as f32 + 0.5);
                            let cell = (i * gs + rr) * gs + cc;
                            let take = if pass == 0 {
                                owner[l][cell] < bw * bh
                            } else {
                                owner[l][cell] == 0.0
                                    && (cx - ccx).abs() < r
                                    && (cy - ccy).abs() < r
                                    && (x0..=x1).contains(&(ccx * s))
                                    && (y0..=y1).contains(&(ccy * s))
                            };
                            if !take {
                                continue;
                            }
                            if owner[l][cell] == 0.0 {
                                t.positives += 1;
                            }
                            owner[l][cell] = bw * bh;
                            t.obj[l][cell] = 1.0;
                            t.boxes[l][cell * 4..cell * 4 + 4].copy_from_slice(&[
                                cx - ccx,
                                cy - ccy,
                                (bw / s).ln(),
                                (bh / s).ln(),
                            ]);
                            t.corner_mask[l][cell] = 0.0;
                            if g.corners_in_front {
                                for (k, c) in g.corners_px.iter().enumerate() {
                                    t.corners[l][cell * 8 + 2 * k] = (c.x / s - ccx) / 4.0;
                                    t.corners[l][cell * 8 + 2 * k + 1] = (c.y / s - ccy) / 4.0;
                                }
                                t.corner_mask[l][cell] = 1.0;
                            }
                        }
                    }
                }
            }
        }
        t
    }
}

/// The detection loss of one batch, term by term (each a scalar tensor).
#[derive(Clone, Debug)]
pub struct DetectionLoss {
    /// Weighted sum of the terms.
    pub total: Tensor,
    /// Objectness BCE summed over cells, per image.
    pub objectness: Tensor,
    /// Box smooth-L1 per positive.
    pub boxes: Tensor,
    /// Corner smooth-L1 per positive with valid corners.
    pub corners: Tensor,
}

fn smooth_l1(d: &Tensor) -> candle_core::Result<Tensor> {
    let a = d.abs()?;
    let m = a.minimum(1.0)?;
    (m.sqr()? * 0.5)? + (a - m)?
}

/// GIoU, `[m]`, of boxes given as `(dx, dy, ln w, ln h)` rows `[m, 4]`
/// (centre offset and log size in one unit, as the head predicts them)
/// against target rows of the same form. The predicted log sizes are
/// clamped to ±10, as [`decode`] clamps them, so no row overflows.
pub fn giou(pred: &Tensor, target: &Tensor) -> candle_core::Result<Tensor> {
    Ok(box_overlap(pred, target)?.1)
}

/// IoU and GIoU, each `[m]`, of [`giou`]'s rows.
fn box_overlap(pred: &Tensor, target: &Tensor) -> candle_core::Result<(Tensor, Tensor)> {
    let corners = |b: &Tensor, clamp: bool| -> candle_core::Result<(Tensor, Tensor, Tensor)> {
        let c = b.narrow(1, 0, 2)?;
        let ls = b.narrow(1, 2, 2)?;
        let ls = if clamp { ls.clamp(-10f32, 10f32)? } else { ls };
        let half = (ls.exp()? * 0.5)?;
        Ok(((&c - &half)?, (&c + &half)?, (&half * 2.0)?))
    };
    let (p0, p1, ps) = corners(pred, true)?;
    let (t0, t1, ts) = corners(target, false)?;
    let area =
        |s: &Tensor| -> candle_core::Result<Tensor> { s.narrow(1, 0, 1)?.mul(&s.narrow(1, 1, 1)?) };
    let inter_wh = (p1.minimum(&t1)? - p0.maximum(&t0)?)?.relu()?;
    let inter = area(&inter_wh)?;
    let union = ((area(&ps)? + area(&ts)?)? - &inter)?;
    let hull = area(&(p1.maximum(&t1)? - p0.minimum(&t0)?)?)?;
    let iou = inter.div(&union)?;
    let m = pred.dim(0)?;
    let giou = (&iou - ((&hull - &union)?.div(&hull)?))?.reshape(m)?;
    Ok((iou.reshape(m)?, giou))
}

/// The denominators of the detection loss's three means: images (of the
/// objectness sum), positive cells (of the box term) and cells with valid
/// corners (of the corner term).
///
/// [`detection_loss`] takes them from its own targets. A batch split into
/// slices whose gradients run apart ([`TrainConfig::grad_shards`]) gives
/// every slice the whole batch's scale ([`detection_loss_scaled`]), so that
/// the slices' losses add up to the whole batch's loss.
///
/// [`TrainConfig::grad_shards`]: crate::TrainConfig::grad_shards
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LossScale {
    /// Images.
    pub images: usize,
    /// Positive cells.
    pub positives: usize,
    /// Cells whose corner targets are valid.
    pub corner_cells: f32,
}

impl LossScale {
    /// The scale of `targets` alone.
    pub fn of(targets: &Targets) -> Self {
        let mut corner_cells = 0f32;
        for mask in &targets.corner_mask {
            corner_cells += mask.iter().sum::<f32>();
        }
        Self {
            images: targets.n,
            positives: targets.positives,
            corner_cells,
        }
    }
}

/// The detection loss of `heads` against `targets`.
pub fn detection_loss(
    heads: &HeadOutputs,
    targets: &Targets,
    det: &DetectionConfig,
) -> Result<DetectionLoss> {
    detection_loss_scaled(heads, targets, det, &LossScale::of(targets))
}

/// The detection loss of `heads` against `targets`, its sums divided by
/// `scale` instead of `targets`' own counts (one slice of a larger batch:
/// the slices' terms add up to the batch's).
pub fn detection_loss_scaled(
    heads: &HeadOutputs,
    targets: &Targets,
    det: &DetectionConfig,
    scale: &LossScale,
) -> Result<DetectionLoss> {
    let dev = heads.levels[0].device().clone();
    let n = targets.n;
    let mut obj_sum: Option<Tensor> = None;
    let mut box_sum: Option<Tensor> = None;
    let mut corner_sum: Option<Tensor> = None;
    for l in 0..LEVELS {
        let out = &heads.levels[l];
        let (bn, h, w, c) = out.dims4()?;
        if bn != n || c != HEAD_CHANNELS || targets.obj[l].len() != n * h * w {
            return Err(EncoderError::Shape {
                what: format!("detection targets at scale {l}"),
                expected: format!("{} cells", bn * h * w),
                got: format!("{} cells for {n} images", targets.obj[l].len()),
            });
        }
        let m = n * h * w;
        let out = out.reshape((m, HEAD_CHANNELS))?;
        let logit = out.narrow(1, 0, 1)?.reshape(m)?;
        let y = Tensor::from_slice(&targets.obj[l], m, &dev)?;
        let tb = Tensor::from_slice(&targets.boxes[l], (m, 4), &dev)?;
        let overlap = match (det.box_loss, det.iou_objectness) {
            (BoxLoss::SmoothL1, false) => None,
            _ => Some(box_overlap(&out.narrow(1, 1, 4)?, &tb)?),
        };
        // The objectness target: 1 at a positive, or with `iou_objectness`
        // the IoU of its predicted box (no gradient through the target).
        let y_obj = match &overlap {
            Some((iou, _)) if det.iou_objectness => (&y * iou.detach().clamp(0f32, 1f32)?)?,
            _ => y.clone(),
        };
        // BCE with logits: softplus(x) − y·x, softplus stable as
        // relu(x) + ln(1 + e^{−|x|}).
        let softplus = (logit.relu()? + (logit.abs()?.neg()?.exp()? + 1.0)?.log()?)?;
        let bce = (softplus - (&y_obj * &logit)?)?.sum_all()?;
        obj_sum = Some(match obj_sum {
            Some(s) => (s + bce)?,
            None => bce,
        });
        let mask = y.reshape((m, 1))?;
        let lb = match (det.box_loss, overlap) {
            (BoxLoss::Giou, Some((_, giou))) => {
                // Per positive 4 · (1 − GIoU), so that the mean over 4 × the
                // positives below is 1 − GIoU per positive.
                ((giou.neg()? + 1.0)? * 4.0)?
                    .reshape((m, 1))?
                    .broadcast_mul(&mask)?
                    .sum_all()?
            }
            _ => {
                let db = (out.narrow(1, 1, 4)? - tb)?;
                // Summed over the four outputs: the mean below divides by 4.
                smooth_l1(&db)?.broadcast_mul(&mask)?.sum_all()?
            }
        };
        box_sum = Some(match box_sum {
            Some(s) => (s + lb)?,
            None => lb,
        });
        let cm = Tensor::from_slice(&targets.corner_mask[l], (m, 1), &dev)?;
        let tc = Tensor::from_slice(&targets.corners[l], (m, 8), &dev)?;
        let dc = (out.narrow(1, 5, 8)? - tc)?;
        let lc = smooth_l1(&dc)?.broadcast_mul(&cm)?.sum_all()?;
        corner_sum = Some(match corner_sum {
            Some(s) => (s + lc)?,
            None => lc,
        });
    }
    let zero = || Tensor::new(0f32, &dev);
    let objectness = (obj_sum.map_or_else(zero, Ok)? / scale.images.max(1) as f64)?;
    let boxes = (box_sum.map_or_else(zero, Ok)? / (4.0 * scale.positives.max(1) as f64))?;
    let corners = (corner_sum.map_or_else(zero, Ok)? / (8.0 * scale.corner_cells.max(1.0) as f64))?;
    let total = ((&objectness + (&boxes * det.box_weight as f64)?)?
        + (&corners * det.corner_weight as f64)?)?;
    Ok(DetectionLoss {
        total,
        objectness,
        boxes,
        corners,
    })
}

/// One detected gate.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    /// Sigmoid of the objectness.
    pub score: f32,
    /// Box `[x0, y0, x1, y1]` in pixels.
    pub bbox_px: [f32; 4],
    /// Opening corners in pixels (top-left, top-right, bottom-right,
    /// bottom-left).
    pub corners_px: [[f32; 2]; 4],
}

/// Intersection over union of two `[x0, y0, x1, y1]` boxes.
pub fn iou(a: &[f32; 4], b: &[f32; 4]) -> f32 {
    let iw = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let ih = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = iw * ih;
    let area = |r: &[f32; 4]| (r[2] - r[0]).max(0.0) * (r[3] - r[1]).max(0.0);
    let union = area(a) + area(b) - inter;
    if union <= 0.0 { 0.0 } else { inter / union }
}

/// Decodes head outputs into detections per image: cells scoring at least
/// `min_score`, then non-maximum suppression at `det.nms_iou`.
pub fn decode(
    heads: &HeadOutputs,
    min_score: f32,
    det: &DetectionConfig,
) -> Result<Vec<Vec<Detection>>> {
    let n = heads.levels[0].dim(0)?;
    let mut out: Vec<Vec<Detection>> = vec![Vec::new(); n];
    for l in 0..LEVELS {
        let (_, h, w, _) = heads.levels[l].dims4()?;
        let v = heads.levels[l].flatten_all()?.to_vec1::<f32>()?;
        let s = STRIDES[l] as f32;
        for (i, dets) in out.iter_mut().enumerate() {
            for row in 0..h {
                for col in 0..w {
                    let o = &v[((i * h + row) * w + col) * HEAD_CHANNELS..][..HEAD_CHANNELS];
                    let score = 1.0 / (1.0 + (-o[0]).exp());
                    if score < min_score {
                        continue;
                    }
                    let (ccx, ccy) = (col as f32 + 0.5, row as f32 + 0.5);
                    let cx = (ccx + o[1]) * s;
                    let cy = (ccy + o[2]) * s;
                    let bw = o[3].clamp(-10.0, 10.0).exp() * s;
                    let bh = o[4].clamp(-10.0, 10.0).exp() * s;
                    let mut corners = [[0f32; 2]; 4];
                    for (k, c) in corners.iter_mut().enumerate() {
                        *c = [
                            (ccx + 4.0 * o[5 + 2 * k]) * s,
                            (ccy + 4.0 * o[6 + 2 * k]) * s,
                        ];
                    }
                    dets.push(Detection {
                        score,
                        bbox_px: [cx - 0.5 * bw, cy - 0.5 * bh, cx + 0.5 * bw, cy + 0.5 * bh],
                        corners_px: corners,
                    });
                }
            }
        }
    }
    for dets in &mut out {
        dets.sort_by(|a, b| b.score.total_cmp(&a.score));
        let mut kept: Vec<Detection> = Vec::with_capacity(dets.len());
        for d in dets.iter() {
            if kept
                .iter()
                .all(|k| iou(&k.bbox_px, &d.bbox_px) < det.nms_iou)
            {
                kept.push(*d);
            }
        }
        *dets = kept;
    }
    Ok(out)
}

/// Detection quality on a set of images.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DetectionMetrics {
    /// Images evaluated.
    pub images: usize,
    /// Positive ground-truth gates.
    pub gates: usize,
    /// Average precision at the matching IoU (0.5 by default, AP50;
    /// all-point interpolation).
    pub ap50: f64,
    /// Precision at the confidence threshold.
    pub precision: f64,
    /// Recall at the confidence threshold.
    pub recall: f64,
    /// Mean corner error (px) of true positives at the threshold whose
    /// corners are all in front of the camera.
    pub corner_error_px: f64,
}

/// The larger side (px) of the bounding box of `points`.
fn span_px(points: impl Iterator<Item = [f32; 2]>) -> f32 {
    let (lo, hi) = points.fold(
        ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]),
        |(lo, hi), p| {
            (
                [lo[0].min(p[0]), lo[1].min(p[1])],
                [hi[0].max(p[0]), hi[1].max(p[1])],
            )
        },
    );
    (hi[0] - lo[0]).max(hi[1] - lo[1])
}

/// The larger side (px) of an `[x0, y0, x1, y1]` box.
fn box_side_px([x0, y0, x1, y1]: [f32; 4]) -> f32 {
    (x1 - x0).max(y1 - y0)
}

/// The size of a gate in the image (px): the larger side of its opening's
/// bounding box when all four opening corners are in front of the camera,
/// else the larger side of the frame's clipped box.
pub fn gate_size_px(t: &GateTruth) -> f32 {
    if t.corners_in_front {
        span_px(t.corners_px.iter().map(|c| [c.x, c.y]))
    } else {
        box_side_px(t.bbox_px)
    }
}

/// The size of a detection (px): the larger side of its corners' bounding
/// box, the measure [`gate_size_px`] takes of the truth (of its box when the
/// corners coincide).
fn detection_size_px(d: &Detection) -> f32 {
    let span = span_px(d.corners_px.iter().copied());
    if span > 0.0 {
        span
    } else {
        box_side_px(d.bbox_px)
    }
}

/// Accumulates detections against ground truth, image by image.
///
/// With a size range ([`MetricsAccumulator::for_sizes`]) it scores only
/// gates of that size, as COCO's AP by object size does: a positive gate
/// outside the range counts as ignored, and an unmatched detection whose
/// size is outside the range is not a false positive.
#[derive(Clone, Debug, Default)]
pub struct MetricsAccumulator {
    det: DetectionConfig,
    /// Sizes scored (px, [`gate_size_px`]): `[min, max)`; `None`: all.
    sizes: Option<(f32, f32)>,
    /// Least `visible_fraction` of a scored gate; `None`: any positive.
    min_visible: Option<f32>,
    /// (score, true positive) of every detection that is not ignored.
    scored: Vec<(f32, bool)>,
    gates: usize,
    images: usize,
    tp_at_thr: usize,
    fp_at_thr: usize,
    corner_err_sum: f64,
    corner_err_n: usize,
}

impl MetricsAccumulator {
    /// An empty accumulator.
    pub fn new(det: DetectionConfig) -> Self {
        Self {
            det,
            ..Default::default()
        }
    }

    /// An empty accumulator scoring only gates whose size
    /// ([`gate_size_px`]) is in `[min_px, max_px)`.
    pub fn for_sizes(det: DetectionConfig, min_px: f32, max_px: f32) -> Self {
        Self {
            det,
            sizes: Some((min_px, max_px)),
            ..Default::default()
        }
    }

    /// Scores only the positive gates with at least `fraction` of their
    /// frame in the image and unobstructed (`GateTruth::visible_fraction`;
    /// 1: wholly in view, nothing in front): the other positives count as
    /// ignored, so a detection of one is neither right nor wrong. Beside
    /// the plain AP it separates missing a gate that something partly
    /// hides from missing one in plain view.
    pub fn with_min_visible(mut self, fraction: f32) -> Self {
        self.min_visible = Some(fraction);
        self
    }

    fn in_range(&self, size_px: f32) -> bool {
        self.sizes
            .is_none_or(|(lo, hi)| size_px >= lo && size_px < hi)
    }

    /// Adds one image: its detections (any score, after NMS) and its ground
    /// truth.
    pub fn add(&mut self, dets: &[Detection], truth: &[GateTruth]) {
        self.images += 1;
        let roles: Vec<GateRole> = truth
            .iter()
            .map(|t| match self.det.role(t) {
                GateRole::Positive
                    if !self.in_range(gate_size_px(t))
                        || self.min_visible.is_some_and(|v| t.visible_fraction < v) =>
                {
                    GateRole::Ignored
                }
                r => r,
            })
            .collect();
        self.gates += roles.iter().filter(|r| **r == GateRole::Positive).count();
        let mut matched = vec![false; truth.len()];
        let mut sorted: Vec<&Detection> = dets.iter().collect();
        sorted.sort_by(|a, b| b.score.total_cmp(&a.score));
        for d in sorted {
            // Best unmatched positive, else any ignored gate it overlaps.
            let mut best = None;
            let mut best_iou = self.det.match_iou;
            for (k, t) in truth.iter().enumerate() {
                if roles[k] == GateRole::Positive && !matched[k] {
                    let v = iou(&d.bbox_px, &t.bbox_px);
                    if v >= best_iou {
                        best_iou = v;
                        best = Some(k);
                    }
                }
            }
            let above = d.score >= self.det.conf_threshold;
            if let Some(k) = best {
                matched[k] = true;
                self.scored.push((d.score, true));
                if above {
                    self.tp_at_thr += 1;
                    if truth[k].corners_in_front {
                        let e: f32 = d
                            .corners_px
                            .iter()
                            .zip(&truth[k].corners_px)
                            .map(|(p, q)| ((p[0] - q.x).powi(2) + (p[1] - q.y).powi(2)).sqrt())
                            .sum::<f32>()
                            / 4.0;
                        self.corner_err_sum += e as f64;
                        self.corner_err_n += 1;
                    }
                }
            } else if truth.iter().zip(&roles).any(|(t, r)| {
                *r == GateRole::Ignored && iou(&d.bbox_px, &t.bbox_px) >= self.det.match_iou
            }) || !self.in_range(detection_size_px(d))
            {
                // Detecting an ignored gate is neither right nor wrong, nor
                // is a detection of a size not scored.
            } else {
                self.scored.push((d.score, false));
                if above {
                    self.fp_at_thr += 1;
                }
            }
        }
    }

    /// The metrics so far.
    pub fn finish(&self) -> DetectionMetrics {
        let mut s = self.scored.clone();
        s.sort_by(|a, b| b.0.total_cmp(&a.0));
        let (mut tp, mut fp) = (0usize, 0usize);
        let mut pr: Vec<(f64, f64)> = Vec::with_capacity(s.len());
        for (_, is_tp) in &s {
            if *is_tp {
                tp += 1;
            } else {
                fp += 1;
            }
            let recall = if self.gates == 0 {
                0.0
            } else {
                tp as f64 / self.gates as f64
            };
            pr.push((recall, tp as f64 / (tp + fp) as f64));
        }
        // All-point interpolation: precision made monotone from the right.
        for k in (0..pr.len().saturating_sub(1)).rev() {
            pr[k].1 = pr[k].1.max(pr[k + 1].1);
        }
        let mut ap = 0.0;
        let mut prev_r = 0.0;
        for (r, p) in &pr {
            ap += (r - prev_r) * p;
            prev_r = *r;
        }
        let found = self.tp_at_thr + self.fp_at_thr;
        DetectionMetrics {
            images: self.images,
            gates: self.gates,
            ap50: ap,
            precision: if found == 0 {
                0.0
            } else {
                self.tp_at_thr as f64 / found as f64
            },
            recall: if self.gates == 0 {
                0.0
            } else {
                self.tp_at_thr as f64 / self.gates as f64
            },
            corner_error_px: if self.corner_err_n == 0 {
                f64::NAN
            } else {
                self.corner_err_sum / self.corner_err_n as f64
            },
        }
    }
}
