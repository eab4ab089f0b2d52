//! Joint training: detection on two augmented views plus BYOL between them.
//!
//! Each step draws two views `v = t(o)`, `v' = t'(o)` of a batch
//! ([`crate::augment`]), runs the online detector on both (one forward
//! pass of `2B` images), and minimises
//!
//! `L = L_det(v) + L_det(v') (averaged) + byol_weight · ½ [ℓ(q(g(f(v))), g_ξ(f_ξ(v'))) + ℓ(q(g(f(v'))), g_ξ(f_ξ(v)))]`
//!
//! with `f` the detector's embedding, `g` the projector, `q` the predictor,
//! `ξ` the target network (an EMA of `f` and `g`) and `ℓ = 2 − 2 cos`. The
//! detection labels are the renderer's ground truth, which neither of the
//! paper's augmentations moves (the optional copy-paste of other views,
//! `AugmentConfig::paste_prob`, moves them with the pasted pixels).
//!
//! Defaults and why: `byol_weight = 1` (the BYOL loss lives in [0, 4] and
//! the detection loss is of the same order after the first epoch, so
//! neither swamps the other); EMA `τ` from 0.99 to 1 on BYOL's cosine
//! schedule (0.996 is BYOL's base for hundreds of epochs; our runs are a
//! few thousand steps, where a slower target would lag far behind);
//! AdamW at 5·10⁻³ with weight decay 10⁻⁴, cosine-decayed to 5 %.

use candle_core::{DType, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW, VarBuilder, VarMap};
use gate_render::GateTruth;
use learn_core::LrSchedule;
use serde::{Deserialize, Serialize};

use crate::augment::{AugmentConfig, augment_batch_labelled};
use crate::byol::{Mlp, byol_loss, ema_tau, ema_update};
use crate::detect::{
    DetectionConfig, DetectionMetrics, LossScale, MetricsAccumulator, Targets, decode,
    detection_loss_scaled,
};
use crate::encoder::{Encoder, EncoderConfig, GateEncoder};
use crate::error::{EncoderError, Result};

/// Training settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Images per step (each gives two views) (default: 64).
    pub batch: usize,
    /// Peak learning rate (default: 5e-3).
    pub lr: f64,
    /// Learning-rate schedule over the planned steps (default: cosine).
    pub lr_schedule: LrSchedule,
    /// The last step's learning rate as a fraction of `lr` (default: 0.05).
    pub lr_final_fraction: f64,
    /// AdamW weight decay (default: 1e-4).
    pub weight_decay: f64,
    /// Weight of the BYOL loss; 0 trains detection only (default: 1.0).
    pub byol_weight: f64,
    /// Base EMA coefficient of the target network (default: 0.99).
    pub ema_base: f64,
    /// Hidden width of the projector and predictor (default: 256).
    pub projector_hidden: usize,
    /// Output size of the projector and predictor (default: 64).
    pub projection_dim: usize,
    /// Augmentations.
    pub augment: AugmentConfig,
    /// Detection targets and loss.
    pub detection: DetectionConfig,
    /// Slices of each batch whose gradients are computed side by side
    /// (default: 1, candle's backward of the whole batch). Each slice holds
    /// both views of its images, its loss is scaled by the whole batch's
    /// counts ([`LossScale`]) and the slices' gradients are summed: the
    /// step equals the one-slice step up to rounding, whatever the number
    /// of threads. candle's CPU convolutions run on one thread here, so 2
    /// slices make a step about 1.7 times faster on two cores (the crate's
    /// README).
    #[serde(skip_serializing_if = "is_one")]
    pub grad_shards: usize,
}

fn is_one(v: &usize) -> bool {
    *v == 1
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            batch: 64,
            lr: 5e-3,
            lr_schedule: LrSchedule::Cosine,
            lr_final_fraction: 0.05,
            weight_decay: 1e-4,
            byol_weight: 1.0,
            ema_base: 0.99,
            projector_hidden: 256,
            projection_dim: 64,
            augment: AugmentConfig::default(),
            detection: DetectionConfig::default(),
            grad_shards: 1,
        }
    }
}

/// Losses of one step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StepLosses {
    /// Total loss.
    pub total: f32,
    /// Detection loss (weighted sum of the terms below).
    pub detection: f32,
    /// Objectness BCE per image.
    pub objectness: f32,
    /// Box regression.
    pub boxes: f32,
    /// Corner regression.
    pub corners: f32,
    /// BYOL loss (0 when off).
    pub byol: f32,
    /// EMA coefficient used after the step.
    pub tau: f64,
}

/// Online and target networks with their optimiser.
pub struct Trainer {
    cfg: TrainConfig,
    online: Encoder,
    heads_vm: VarMap,
    projector: Mlp,
    predictor: Mlp,
    target: Encoder,
    target_proj_vm: VarMap,
    target_projector: Mlp,
    opt: AdamW,
    /// The variables `opt` updates, in its order.
    vars: Vec<candle_core::Var>,
    step: usize,
    total_steps: usize,
    seed: u64,
}

impl std::fmt::Debug for Trainer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Trainer")
            .field("cfg", &self.cfg)
            .field("step", &self.step)
            .finish()
    }
}

fn build_projector(
    vm: &VarMap,
    d: usize,
    cfg: &TrainConfig,
    device: &candle_core::Device,
) -> Result<Mlp> {
    let vb = VarBuilder::from_varmap(vm, DType::F32, device);
    Mlp::new(
        d,
        cfg.projector_hidden,
        cfg.projection_dim,
        vb.pp("projector"),
    )
}

impl Trainer {
    /// A trainer for a fresh encoder, planned for `total_steps` steps (for
    /// the learning-rate and EMA schedules), seeded by `seed`.
    pub fn new(
        enc_cfg: EncoderConfig,
        cfg: TrainConfig,
        total_steps: usize,
        seed: u64,
    ) -> Result<Self> {
        if cfg.batch == 0 {
            return Err(EncoderError::Config {
                field: "batch",
                reason: "must be > 0".into(),
            });
        }
        if cfg.grad_shards == 0 || cfg.grad_shards > cfg.batch {
            return Err(EncoderError::Config {
                field: "grad_shards",
                reason: format!(
                    "must be in 1..=batch ({}), got {}",
                    cfg.batch, cfg.grad_shards
                ),
            });
        }
        if !(0.0..=1.0).contains(&cfg.lr_final_fraction) {
            return Err(EncoderError::Config {
                field: "lr_final_fraction",
                reason: format!("must be in [0, 1], got {}", cfg.lr_final_fraction),
            });
        }
        if !(cfg.lr > 0.0 && cfg.lr.is_finite()) {
            return Err(EncoderError::Config {
                field: "lr",
                reason: format!("must be finite and > 0, got {}", cfg.lr),
            });
        }
        if !(0.0..=1.0).contains(&cfg.ema_base) {
            return Err(EncoderError::Config {
                field: "ema_base",
                reason: format!("must be in [0, 1], got {}", cfg.ema_base),
            });
        }
        cfg.augment.validate()?;
        let online = Encoder::new(enc_cfg.clone(), seed)?;
        let device = online.device().clone();
        let d = enc_cfg.embedding_dim();
        let heads_vm = VarMap::new();
        let projector = build_projector(&heads_vm, d, &cfg, &device)?;
        let predictor = {
            let vb = VarBuilder::from_varmap(&heads_vm, DType::F32, &device);
            Mlp::new(
                cfg.projection_dim,
                cfg.projector_hidden,
                cfg.projection_dim,
                vb.pp("predictor"),
            )?
        };
        crate::encoder::seeded_init(&heads_vm, seed ^ 0x5EED)?;
        let target = Encoder::new(enc_cfg, seed)?;
        target.copy_from(online.varmap())?;
        let target_proj_vm = VarMap::new();
        let target_projector = build_projector(&target_proj_vm, d, &cfg, &device)?;
        copy_matching(&target_proj_vm, &heads_vm)?;
        let mut vars = online.varmap().all_vars();
        if cfg.byol_weight > 0.0 {
            vars.extend(heads_vm.all_vars());
        }
        let opt = AdamW::new(
            vars.clone(),
            ParamsAdamW {
                lr: cfg.lr,
                weight_decay: cfg.weight_decay,
                ..Default::default()
            },
        )?;
        Ok(Self {
            cfg,
            online,
            heads_vm,
            projector,
            predictor,
            target,
            target_proj_vm,
            target_projector,
            opt,
            vars,
            step: 0,
            total_steps: total_steps.max(1),
            seed,
        })
    }

    /// The online encoder (the one to ship).
    pub fn encoder(&self) -> &Encoder {
        &self.online
    }

    /// The target encoder (EMA of the online one).
    pub fn target_encoder(&self) -> &Encoder {
        &self.target
    }

    /// The settings.
    pub fn config(&self) -> &TrainConfig {
        &self.cfg
    }

    /// Steps taken.
    pub fn steps(&self) -> usize {
        self.step
    }

    /// One optimisation step on `images` (`n × S × S × 3` floats in [0, 1])
    /// with ground truth `truth` (one list per image). A non-finite loss
    /// stops with [`EncoderError::NonFiniteLoss`] before any weight changes.
    pub fn step(&mut self, images: &[f32], truth: &[Vec<GateTruth>]) -> Result<StepLosses> {
        let s = self.online.config().image_size;
        let n = truth.len();
        if n == 0 || images.len() != n * s * s * 3 {
            return Err(EncoderError::Shape {
                what: "training batch".into(),
                expected: format!(
                    "{} floats for {n} images of {s}×{s}×3 (n > 0)",
                    n * s * s * 3
                ),
                got: format!("{} floats", images.len()),
            });
        }
        if let Some(k) = images.iter().position(|v| !v.is_finite()) {
            return Err(EncoderError::Images {
                expected: "finite pixel values".into(),
                got: format!("{} in image {}", images[k], k / (s * s * 3)),
            });
        }
        let step_seed = self.seed.wrapping_mul(0x2545_F491_4F6C_DD1D) ^ (self.step as u64);
        let aug = &self.cfg.augment;
        let (v1, t1) = augment_batch_labelled(images, truth, n, s, s, aug, step_seed);
        let (v2, t2) = augment_batch_labelled(
            images,
            truth,
            n,
            s,
            s,
            aug,
            step_seed ^ 0xA5A5_A5A5_5A5A_5A5A,
        );
        let shards = self.cfg.grad_shards.clamp(1, n);
        self.sliced_step(&v1, &v2, t1, t2, shards)
    }
}

/// The loss terms and gradients of one slice of a batch.
struct SliceGrads {
    grads: candle_core::backprop::GradStore,
    total: f32,
    detection: f32,
    objectness: f32,
    boxes: f32,
    corners: f32,
    byol: f32,
}

impl Trainer {
    /// The learning rate of the coming step.
    fn learning_rate(&self) -> f64 {
        self.cfg.lr_schedule.at(
            self.cfg.lr,
            self.cfg.lr * self.cfg.lr_final_fraction,
            self.step,
            self.total_steps,
        )
    }

    /// The loss of images `start..start + len` of the `n` (both views), as
    /// its share of the whole batch's loss, and its gradients.
    #[allow(clippy::too_many_arguments)]
    fn slice_grads(
        &self,
        v1: &[f32],
        v2: &[f32],
        truth: &[Vec<GateTruth>],
        n: usize,
        start: usize,
        len: usize,
        scale: &LossScale,
    ) -> Result<SliceGrads> {
        let s = self.online.config().image_size;
        let px = s * s * 3;
        let mut x = Vec::with_capacity(2 * len * px);
        x.extend_from_slice(&v1[start * px..(start + len) * px]);
        x.extend_from_slice(&v2[start * px..(start + len) * px]);
        let x = Tensor::from_vec(x, (2 * len, s, s, 3), self.online.device())?;
        let mut gt = truth[start..start + len].to_vec();
        gt.extend_from_slice(&truth[n + start..n + start + len]);
        let targets = Targets::build(&gt, self.online.config(), &self.cfg.detection);
        let net: &GateEncoder = self.online.net();
        let heads = net.forward(&x)?;
        let det = detection_loss_scaled(&heads, &targets, &self.cfg.detection, scale)?;
        let mut total = det.total.clone();
        let mut byol_v = 0f32;
        if self.cfg.byol_weight > 0.0 {
            let z = net.embedding(&heads)?;
            let p = self.predictor.forward(&self.projector.forward(&z)?)?;
            let zt = {
                let tnet = self.target.net();
                let tz = tnet.embedding(&tnet.forward(&x)?)?;
                self.target_projector.forward(&tz)?.detach()
            };
            // byol_loss is a mean over the slice's images: weighted by
            // their share of the batch.
            let l = ((byol_loss(&p.narrow(0, 0, len)?, &zt.narrow(0, len, len)?)?
                + byol_loss(&p.narrow(0, len, len)?, &zt.narrow(0, 0, len)?)?)?
                * (0.5 * len as f64 / n as f64))?;
            byol_v = l.to_scalar::<f32>()?;
            total = (total + (l * self.cfg.byol_weight)?)?;
        }
        Ok(SliceGrads {
            grads: total.backward()?,
            total: total.to_scalar()?,
            detection: det.total.to_scalar()?,
            objectness: det.objectness.to_scalar()?,
            boxes: det.boxes.to_scalar()?,
            corners: det.corners.to_scalar()?,
            byol: byol_v,
        })
    }

    /// [`Trainer::step`] with its gradients computed on `shards` slices of
    /// the batch side by side (`TrainConfig::grad_shards`; one slice is
    /// candle's backward of the whole batch).
    fn sliced_step(
        &mut self,
        v1: &[f32],
        v2: &[f32],
        t1: Vec<Vec<GateTruth>>,
        t2: Vec<Vec<GateTruth>>,
        shards: usize,
    ) -> Result<StepLosses> {
        use rayon::prelude::*;
        let n = t1.len();
        let mut truth = t1;
        truth.extend(t2);
        // The whole batch's counts, so that the slices' losses add up to
        // its loss.
        let scale = LossScale::of(&Targets::build(
            &truth,
            self.online.config(),
            &self.cfg.detection,
        ));
        // Slice k holds ⌊n/S⌋ images, one more for the first n mod S.
        let spans = learn_core::even_slices(n, shards);
        let this = &*self;
        let parts = spans
            .par_iter()
            .map(|&(start, len)| this.slice_grads(v1, v2, &truth, n, start, len, &scale))
            .collect::<Result<Vec<_>>>()?;
        let sum = |f: fn(&SliceGrads) -> f32| parts.iter().map(f).sum::<f32>();
        let (total_v, byol_v) = (sum(|p| p.total), sum(|p| p.byol));
        if !total_v.is_finite() {
            return Err(EncoderError::NonFiniteLoss {
                what: if byol_v.is_finite() {
                    "detection"
                } else {
                    "BYOL"
                },
                value: total_v,
                step: self.step,
            });
        }
        let mut grads = candle_core::backprop::GradStore::default();
        for var in &self.vars {
            let mut acc: Option<Tensor> = None;
            for part in &parts {
                if let Some(g) = part.grads.get(var.as_tensor()) {
                    acc = Some(match acc {
                        Some(a) => (a + g)?,
                        None => g.clone(),
                    });
                }
            }
            if let Some(g) = acc {
                grads.insert(var.as_tensor(), g);
            }
        }
        let lr = self.learning_rate();
        self.opt.set_learning_rate(lr);
        self.opt.step(&grads)?;
        self.step += 1;
        let tau = ema_tau(self.cfg.ema_base, self.step, self.total_steps);
        if self.cfg.byol_weight > 0.0 {
            ema_update(self.target.varmap(), self.online.varmap(), tau)?;
            ema_update(&self.target_proj_vm, &self.heads_vm, tau)?;
        }
        Ok(StepLosses {
            total: total_v,
            detection: sum(|p| p.detection),
            objectness: sum(|p| p.objectness),
            boxes: sum(|p| p.boxes),
            corners: sum(|p| p.corners),
            byol: byol_v,
            tau,
        })
    }
}

fn copy_matching(dst: &VarMap, src: &VarMap) -> Result<()> {
    crate::encoder::load_into(
        dst,
        &crate::encoder::var_tensors(src)?,
        "<online projector>",
    )
}

/// Detection metrics of `encoder` on `images` (`n × S × S × 3` bytes) with
/// their ground truth, in batches of `batch`.
pub fn evaluate_detection(
    encoder: &Encoder,
    images: &[u8],
    truth: &[Vec<GateTruth>],
    det: &DetectionConfig,
    batch: usize,
) -> Result<DetectionMetrics> {
    let s = encoder.config().image_size;
    let len = s * s * 3;
    if images.len() != truth.len() * len {
        return Err(EncoderError::Shape {
            what: "evaluation images".into(),
            expected: format!("{} bytes for {} images", truth.len() * len, truth.len()),
            got: format!("{} bytes", images.len()),
        });
    }
    let mut acc = MetricsAccumulator::new(*det);
    for (chunk, gt) in images
        .chunks(batch.max(1) * len)
        .zip(truth.chunks(batch.max(1)))
    {
        let b = gate_render::ImageBatch::from_raw(gt.len(), s, s, chunk.to_vec()).map_err(|e| {
            EncoderError::Images {
                expected: format!("{s}×{s}×3 images"),
                got: e.to_string(),
            }
        })?;
        let heads = encoder.heads(&b)?;
        let dets = decode(&heads, 0.01, det)?;
        for (d, t) in dets.iter().zip(gt) {
            acc.add(d, t);
        }
    }
    Ok(acc.finish())
}
