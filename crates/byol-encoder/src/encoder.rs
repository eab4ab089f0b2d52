//! The gate-detector network and its embedding.
//!
//! ```text
//! image [N, S, S, 3] u8 → f32 in [0, 1] → per-image standardisation
//! backbone: five 3×3 stride-2 convolutions (ReLU) → C3 (S/8), C4 (S/16), C5 (S/32)
//! neck (top-down, FPN-like): N5 = 1×1(C5); N4 = 3×3(1×1(C4) + up(N5)); N3 = 3×3(1×1(C3) + up(N4))
//!       (`neck = lateral`: N4 = 3×3(1×1(C4)), N3 = 3×3(1×1(C3)), no path between scales;
//!       `neck = top-down-16`: N4 = 3×3(1×1(C4)), N3 as top-down, no path from stride 32;
//!       `neck_depth = d`: N3 and N4 each through d 3×3 convolutions instead of one)
//! head: one 1×1 convolution per scale → [N, h, w, 13]
//!       (objectness logit, box dx dy ln w ln h, four corners' dx dy)
//! embedding z: each head output (objectness as a probability) average-pooled to a grid
//!       (2×2 at every scale by default; `pooling = gated`: box and corner
//!       channels weighted by the cell's objectness first), concatenated,
//!       l2-normalised: D = 13 · (4 + 4 + 4) = 156 by default
//! ```
//!
//! The paper average-pools the head outputs "to downsample" them; pooling
//! to a grid rather than a single value keeps where in the image the gate
//! is, which a single global average of cell-relative box offsets would
//! lose. Finer grids are configurable (`pool_grids`); with the shipped
//! weights a 4×4 grid at stride 8 linearly decoded the gate's position
//! worse than 2×2 (`encoder_report`'s probe: R² 0.08 vs 0.68). Per-image standardisation of the input (zero mean, unit variance
//! over all pixels and channels) makes the network blind to a global
//! intensity scale by construction; it is an architectural choice, not a
//! training augmentation.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use gate_render::ImageBatch;
use serde::{Deserialize, Serialize};

use crate::conv::{ConvNhwc, upsample2x};
use crate::error::{EncoderError, Result};

/// Channels of each detection-head output: objectness logit, box (4),
/// opening corners (8).
pub const HEAD_CHANNELS: usize = 13;
/// Detection scales (strides 8, 16 and 32).
pub const LEVELS: usize = 3;
/// Stride of each detection scale in pixels.
pub const STRIDES: [usize; LEVELS] = [8, 16, 32];

/// Architecture of a [`GateEncoder`].
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EncoderConfig {
    /// Side of the square input image in pixels; a multiple of 32 and at
    /// least 32 (default: 64, the renderer's default).
    pub image_size: usize,
    /// Output channels of the five stride-2 backbone convolutions
    /// (default: 8, 16, 32, 64, 64).
    pub backbone_channels: [usize; 5],
    /// Channels of the neck (default: 32).
    pub neck_channels: usize,
    /// 3×3 convolutions (each with its ReLU) of the neck at strides 8 and
    /// 16, at least 1 (default: 1). The first of each is `neck.{3,4}`, the
    /// further ones `neck.{3,4}_{1..}`.
    pub neck_depth: usize,
    /// Side of the grid each head output (strides 8, 16, 32) is
    /// average-pooled to for the embedding, at most its scale's grid
    /// (`image_size / stride`); one that does not divide it is pooled in
    /// overlapping adaptive bins ([`adaptive_bin`]) (default: 2, 2, 2).
    pub pool_grids: [usize; LEVELS],
    /// How the head outputs are pooled into the embedding (default:
    /// [`Pooling::Mean`], the shipped encoders' read-out).
    pub pooling: Pooling,
    /// How the scales' features are joined before the heads (default:
    /// [`Neck::TopDown`], the shipped encoders' FPN-like neck).
    pub neck: Neck,
}

impl Default for EncoderConfig {
    fn default() -> Self {
        Self {
            image_size: 64,
            backbone_channels: [8, 16, 32, 64, 64],
            neck_channels: 32,
            neck_depth: 1,
            pool_grids: [2, 2, 2],
            pooling: Pooling::Mean,
            neck: Neck::TopDown,
        }
    }
}

/// How [`GateEncoder`] joins its backbone's scales before the heads; all
/// three have the same tensors (`lateral.*`, `neck.*`), so the same
/// parameter count and checkpoint layout.
///
/// With [`Neck::TopDown`] every scale's head also sees the stride-32
/// features, upsampled: at 64 px each of their cells covers the whole
/// image but a border, so a change almost anywhere (e.g. many blue boxes)
/// reaches every cell. With [`Neck::Lateral`] a head sees only its own
/// scale's receptive field (at 64 px: 31 px at stride 8, 63 px at stride
/// 16, each about twice the gates assigned to it), as SSD's heads do,
/// without FPN's top-down path. [`Neck::TopDown16`] keeps the path from
/// stride 16 to stride 8 and drops the one from stride 32.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Neck {
    /// `N5 = 1×1(C5)`, `N4 = 3×3(1×1(C4) + up(N5))`,
    /// `N3 = 3×3(1×1(C3) + up(N4))` (FPN, Lin et al. 2017).
    #[default]
    TopDown,
    /// `N5 = 1×1(C5)`, `N4 = 3×3(1×1(C4))`, `N3 = 3×3(1×1(C3))`.
    Lateral,
    /// `N5 = 1×1(C5)`, `N4 = 3×3(1×1(C4))`, `N3 = 3×3(1×1(C3) + up(N4))`.
    #[serde(rename = "top-down-16")]
    TopDown16,
}

impl Neck {
    /// Whether N4 adds the upsampled N5.
    pub fn from_stride_32(self) -> bool {
        self == Neck::TopDown
    }

    /// Whether N3 adds the upsampled N4.
    pub fn from_stride_16(self) -> bool {
        self != Neck::Lateral
    }
}

impl std::fmt::Display for Neck {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Neck::TopDown => "top-down",
            Neck::Lateral => "lateral",
            Neck::TopDown16 => "top-down-16",
        })
    }
}

impl std::str::FromStr for Neck {
    type Err = EncoderError;

    fn from_str(s: &str) -> Result<Self> {
        match s {
            "top-down" => Ok(Neck::TopDown),
            "lateral" => Ok(Neck::Lateral),
            "top-down-16" => Ok(Neck::TopDown16),
            other => Err(EncoderError::Config {
                field: "neck",
                reason: format!("expected `top-down`, `lateral` or `top-down-16`, got `{other}`"),
            }),
        }
    }
}

/// How [`GateEncoder::embedding`] pools a scale's head outputs over the
/// cells of each pooling-grid square.
///
/// The box and corner channels are trained only in the cells that hold a
/// gate; elsewhere they are whatever the network outputs, and an image
/// change far from any gate moves them. `Gated` weights them by the
/// cell's objectness before pooling, so the embedding carries what the
/// detector sees where it sees a gate and next to nothing from the
/// empty cells. Measured on the shipped encoders, it does not keep
/// distractors out of z: blue boxes shift the gated embedding as far as
/// the mean one (`encoder_report --pooling gated`; the project's
/// `docs/results.md`, "Objectness-gated pooling").
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Pooling {
    /// Every channel (objectness as a probability) averaged over the
    /// cells.
    #[default]
    Mean,
    /// Objectness averaged; every box and corner channel multiplied by
    /// its cell's objectness probability, then averaged.
    Gated,
}

impl std::fmt::Display for Pooling {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Pooling::Mean => "mean",
            Pooling::Gated => "gated",
        })
    }
}

impl std::str::FromStr for Pooling {
    type Err = EncoderError;

    fn from_str(s: &str) -> Result<Self> {
        match s {
            "mean" => Ok(Pooling::Mean),
            "gated" => Ok(Pooling::Gated),
            other => Err(EncoderError::Config {
                field: "pooling",
                reason: format!("expected `mean` or `gated`, got `{other}`"),
            }),
        }
    }
}

impl EncoderConfig {
    /// Checks every field, naming the first bad one.
    pub fn validate(&self) -> Result<()> {
        if self.image_size < 32 || !self.image_size.is_multiple_of(32) {
            return Err(EncoderError::Config {
                field: "image_size",
                reason: format!(
                    "must be a multiple of 32 and >= 32, got {}",
                    self.image_size
                ),
            });
        }
        if self.backbone_channels.contains(&0) {
            return Err(EncoderError::Config {
                field: "backbone_channels",
                reason: format!("must all be > 0, got {:?}", self.backbone_channels),
            });
        }
        if self.neck_channels == 0 {
            return Err(EncoderError::Config {
                field: "neck_channels",
                reason: "must be > 0".into(),
            });
        }
        if !(1..=8).contains(&self.neck_depth) {
            return Err(EncoderError::Config {
                field: "neck_depth",
                reason: format!("must be in 1..=8, got {}", self.neck_depth),
            });
        }
        for (l, (&g, &cells)) in self
            .pool_grids
            .iter()
            .zip(self.grid_sizes().iter())
            .enumerate()
        {
            if g == 0 || g > cells {
                return Err(EncoderError::Config {
                    field: "pool_grids",
                    reason: format!(
                        "each must be in 1..=its scale's grid; scale {l} (stride {}) has {cells}×{cells} cells, got {g}",
                        STRIDES[l]
                    ),
                });
            }
        }
        Ok(())
    }

    /// Size D of the embedding: `13 · Σ_l pool_grids[l]²` (whatever the
    /// image size: a grid that does not divide its scale's cells is pooled
    /// in overlapping adaptive bins, [`adaptive_bin`]).
    pub fn embedding_dim(&self) -> usize {
        HEAD_CHANNELS * self.pool_grids.iter().map(|g| g * g).sum::<usize>()
    }

    /// The same network with every backbone and neck channel count
    /// multiplied by `width` (rounded, at least 1); the embedding's size
    /// does not change. `width = 2` gives backbone 16-32-64-128-128 and
    /// neck 64 from the default.
    ///
    /// ```
    /// let wide = byol_encoder::EncoderConfig::default().scaled(2.0);
    /// assert_eq!(wide.backbone_channels, [16, 32, 64, 128, 128]);
    /// assert_eq!(wide.neck_channels, 64);
    /// ```
    pub fn scaled(&self, width: f64) -> Self {
        let scale = |c: usize| ((c as f64 * width).round() as usize).max(1);
        Self {
            backbone_channels: self.backbone_channels.map(scale),
            neck_channels: scale(self.neck_channels),
            ..self.clone()
        }
    }

    /// Side of the cell grid of each detection scale.
    pub fn grid_sizes(&self) -> [usize; LEVELS] {
        STRIDES.map(|s| self.image_size / s)
    }
}

/// Raw detection-head outputs, one `[N, h, w, 13]` tensor per scale
/// (strides 8, 16, 32).
#[derive(Clone, Debug)]
pub struct HeadOutputs {
    /// Per scale, finest first.
    pub levels: [Tensor; LEVELS],
}

/// The detector network (a candle module; weights live in the caller's
/// [`VarBuilder`]). Stable tensor names: `backbone.{0..4}`, `lateral.{3,4,5}`,
/// `neck.{3,4}` (and `neck.{3,4}_{k}` for `k` in `1..neck_depth`),
/// `head.{3,4,5}`, each with `.weight` and `.bias`.
#[derive(Clone, Debug)]
pub struct GateEncoder {
    cfg: EncoderConfig,
    backbone: Vec<ConvNhwc>,
    lateral: [ConvNhwc; 3],
    neck: [ConvNhwc; 2],
    /// The further 3×3 convolutions at strides 8 and 16 (`neck_depth − 1`
    /// each).
    neck_more: [Vec<ConvNhwc>; 2],
    head: [ConvNhwc; 3],
}

impl GateEncoder {
    /// Builds the network with weights from `vb`.
    pub fn new(cfg: EncoderConfig, vb: VarBuilder) -> Result<Self> {
        cfg.validate()?;
        let ch = cfg.backbone_channels;
        let nc = cfg.neck_channels;
        let mut backbone = Vec::with_capacity(5);
        let mut c_in = 3;
        for (i, &c) in ch.iter().enumerate() {
            backbone.push(ConvNhwc::new(
                c_in,
                c,
                3,
                2,
                vb.pp(format!("backbone.{i}")),
            )?);
            c_in = c;
        }
        let lateral = [
            ConvNhwc::new(ch[2], nc, 1, 1, vb.pp("lateral.3"))?,
            ConvNhwc::new(ch[3], nc, 1, 1, vb.pp("lateral.4"))?,
            ConvNhwc::new(ch[4], nc, 1, 1, vb.pp("lateral.5"))?,
        ];
        let neck = [
            ConvNhwc::new(nc, nc, 3, 1, vb.pp("neck.3"))?,
            ConvNhwc::new(nc, nc, 3, 1, vb.pp("neck.4"))?,
        ];
        let more = |l: usize| -> Result<Vec<ConvNhwc>> {
            (1..cfg.neck_depth)
                .map(|k| Ok(ConvNhwc::new(nc, nc, 3, 1, vb.pp(format!("neck.{l}_{k}")))?))
                .collect()
        };
        let neck_more = [more(3)?, more(4)?];
        let head = [
            ConvNhwc::new(nc, HEAD_CHANNELS, 1, 1, vb.pp("head.3"))?,
            ConvNhwc::new(nc, HEAD_CHANNELS, 1, 1, vb.pp("head.4"))?,
            ConvNhwc::new(nc, HEAD_CHANNELS, 1, 1, vb.pp("head.5"))?,
        ];
        Ok(Self {
            cfg,
            backbone,
            lateral,
            neck,
            neck_more,
            head,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &EncoderConfig {
        &self.cfg
    }

    /// The dimensions `[N, S, S, 3]` of an input batch, or
    /// [`EncoderError::Images`] naming the shape it has instead.
    pub fn check_input(&self, x: &Tensor) -> Result<(usize, usize, usize, usize)> {
        let s = self.cfg.image_size;
        match x.dims() {
            &[n, h, w, 3] if h == s && w == s => Ok((n, h, w, 3)),
            dims => Err(EncoderError::Images {
                expected: format!("[N, {s}, {s}, 3]"),
                got: format!("{dims:?}"),
            }),
        }
    }

    /// Per-image standardisation of `x`, `[N, S, S, 3]` floats in [0, 1]:
    /// zero mean and unit variance over all pixels and channels (the
    /// network's first step). Refuses any other shape.
    pub fn standardise(&self, x: &Tensor) -> Result<Tensor> {
        let (n, h, w, c) = self.check_input(x)?;
        let flat = x.reshape((n, h * w * c))?;
        let mean = flat.mean_keepdim(1)?;
        let centred = flat.broadcast_sub(&mean)?;
        let std = (centred.sqr()?.mean_keepdim(1)? + 1e-4)?.sqrt()?;
        Ok(centred.broadcast_div(&std)?.reshape((n, h, w, c))?)
    }

    /// The layers: backbone, lateral, neck and head convolutions.
    pub(crate) fn parts(&self) -> (&[ConvNhwc], &[ConvNhwc; 3], &[ConvNhwc; 2], &[ConvNhwc; 3]) {
        (&self.backbone, &self.lateral, &self.neck, &self.head)
    }

    /// The neck's further 3×3 convolutions at strides 8 and 16.
    pub(crate) fn neck_more(&self) -> &[Vec<ConvNhwc>; 2] {
        &self.neck_more
    }

    /// Runs the detector on `x`, `[N, S, S, 3]` floats in [0, 1], as candle
    /// ops over the whole batch (differentiable; for training). Inference
    /// goes through [`crate::infer::forward_per_image`], which gives the
    /// same numbers faster.
    pub fn forward(&self, x: &Tensor) -> Result<HeadOutputs> {
        self.forward_standardised(&self.standardise(x)?)
    }

    /// Runs the detector on an input already standardised, `[N, S, S, 3]`
    /// — [`GateEncoder::forward`] without its first step, to study the
    /// input normalisation (e.g. an image standardised with another
    /// image's statistics). Refuses any other shape.
    pub fn forward_standardised(&self, y: &Tensor) -> Result<HeadOutputs> {
        self.check_input(y)?;
        let mut y = y.clone();
        let mut feats = Vec::with_capacity(5);
        for conv in &self.backbone {
            y = conv.forward(&y)?.relu()?;
            feats.push(y.clone());
        }
        let neck = self.cfg.neck;
        let n5 = self.lateral[2].forward(&feats[4])?;
        let mut n4 = self.lateral[1].forward(&feats[3])?;
        if neck.from_stride_32() {
            n4 = (n4 + upsample2x(&n5)?)?;
        }
        let mut n4 = self.neck[1].forward(&n4)?.relu()?;
        for conv in &self.neck_more[1] {
            n4 = conv.forward(&n4)?.relu()?;
        }
        let mut n3 = self.lateral[0].forward(&feats[2])?;
        if neck.from_stride_16() {
            n3 = (n3 + upsample2x(&n4)?)?;
        }
        let mut n3 = self.neck[0].forward(&n3)?.relu()?;
        for conv in &self.neck_more[0] {
            n3 = conv.forward(&n3)?.relu()?;
        }
        Ok(HeadOutputs {
            levels: [
                self.head[0].forward(&n3)?,
                self.head[1].forward(&n4)?,
                self.head[2].forward(&n5.relu()?)?,
            ],
        })
    }

    /// The embedding z of head outputs: each scale (objectness through the
    /// sigmoid; with [`Pooling::Gated`] the other channels multiplied by
    /// it) average-pooled to its `pool_grids` grid, concatenated,
    /// l2-normalised,
    /// `[N, D]`.
    pub fn embedding(&self, heads: &HeadOutputs) -> Result<Tensor> {
        let mut parts = Vec::with_capacity(LEVELS);
        for (t, &g) in heads.levels.iter().zip(&self.cfg.pool_grids) {
            let (n, h, w, c) = t.dims4()?;
            // Objectness as a probability (as YOLO's detect layer does):
            // the logits of the many empty cells sit near the prior's −4.6
            // and would otherwise dominate the direction of z.
            let obj = candle_nn::ops::sigmoid(&t.narrow(3, 0, 1)?)?;
            let rest = t.narrow(3, 1, c - 1)?;
            let rest = match self.cfg.pooling {
                Pooling::Mean => rest,
                Pooling::Gated => rest.broadcast_mul(&obj)?,
            };
            let t = Tensor::cat(&[obj, rest], 3)?;
            let pooled = if h.is_multiple_of(g) && w.is_multiple_of(g) {
                t.reshape((n, g, h / g, g, w / g, c))?
                    .mean(4)?
                    .mean(2)?
                    .reshape((n, g * g * c))?
            } else {
                // Adaptive bins (as PyTorch's `AdaptiveAvgPool2d`): bin i
                // of g covers cells ⌊i·h/g⌋ ..< ⌈(i+1)·h/g⌉, so neighbouring
                // bins share a cell where g does not divide the grid.
                let mut bins = Vec::with_capacity(g * g);
                for gy in 0..g {
                    let (y0, y1) = adaptive_bin(gy, g, h);
                    let row = t.narrow(1, y0, y1 - y0)?;
                    for gx in 0..g {
                        let (x0, x1) = adaptive_bin(gx, g, w);
                        bins.push(row.narrow(2, x0, x1 - x0)?.mean(2)?.mean(1)?);
                    }
                }
                Tensor::stack(&bins, 1)?.reshape((n, g * g * c))?
            };
            parts.push(pooled);
        }
        let z = Tensor::cat(&parts, 1)?;
        let norm = (z.sqr()?.sum_keepdim(1)? + 1e-12)?.sqrt()?;
        Ok(z.broadcast_div(&norm)?)
    }
}

/// Cells `start..end` of bin `i` when `cells` cells are pooled into `g`
/// bins: `⌊i·cells/g⌋ ..< ⌈(i+1)·cells/g⌉`.
pub fn adaptive_bin(i: usize, g: usize, cells: usize) -> (usize, usize) {
    (i * cells / g, ((i + 1) * cells).div_ceil(g))
}

/// Converts a `gate-render` batch `[N, H, W, 3]` of `u8` into an f32
/// tensor in [0, 1] on `device`, checking it against `cfg`.
pub fn images_to_tensor(
    images: &ImageBatch,
    cfg: &EncoderConfig,
    device: &Device,
) -> Result<Tensor> {
    let s = cfg.image_size;
    if images.n == 0 {
        return Err(EncoderError::Images {
            expected: "at least one image".into(),
            got: "an empty batch".into(),
        });
    }
    if images.height != s || images.width != s {
        return Err(EncoderError::Images {
            expected: format!("{s}×{s} RGB"),
            got: format!("{}×{}", images.width, images.height),
        });
    }
    if images.data.len() != images.n * s * s * 3 {
        return Err(EncoderError::Images {
            expected: format!(
                "{} bytes ({} images of {s}×{s}×3)",
                images.n * s * s * 3,
                images.n
            ),
            got: format!("{} bytes", images.data.len()),
        });
    }
    let data: Vec<f32> = images.data.iter().map(|&b| b as f32 / 255.0).collect();
    Ok(Tensor::from_vec(data, (images.n, s, s, 3), device)?)
}

/// Images per chunk of [`Encoder::embed`].
pub const EMBED_CHUNK: usize = 64;

/// A [`GateEncoder`] with its own weights: build, embed, save and load.
pub struct Encoder {
    net: GateEncoder,
    varmap: VarMap,
    device: Device,
}

impl std::fmt::Debug for Encoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Encoder")
            .field("cfg", &self.net.cfg)
            .finish()
    }
}

impl Encoder {
    /// A freshly initialised encoder on the CPU, weights drawn from `seed`.
    pub fn new(cfg: EncoderConfig, seed: u64) -> Result<Self> {
        let device = Device::Cpu;
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &device);
        let net = GateEncoder::new(cfg, vb)?;
        seeded_init(&varmap, seed)?;
        set_objectness_prior(&varmap, OBJECTNESS_PRIOR)?;
        Ok(Self {
            net,
            varmap,
            device,
        })
    }

    /// The network.
    pub fn net(&self) -> &GateEncoder {
        &self.net
    }

    /// The configuration.
    pub fn config(&self) -> &EncoderConfig {
        &self.net.cfg
    }

    /// The same weights read out with another [`Pooling`]: the detector
    /// is unchanged, only the embedding (and so its consumers) differs.
    ///
    /// ```
    /// use byol_encoder::{Encoder, EncoderConfig, Pooling};
    /// let enc = Encoder::new(EncoderConfig::default(), 0).unwrap().with_pooling(Pooling::Gated);
    /// assert_eq!(enc.config().pooling, Pooling::Gated);
    /// ```
    pub fn with_pooling(mut self, pooling: Pooling) -> Self {
        self.net.cfg.pooling = pooling;
        self
    }

    /// The weights (for optimisers and EMA updates).
    pub fn varmap(&self) -> &VarMap {
        &self.varmap
    }

    /// The device the weights live on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Embeddings `[N, D]` (l2-normalised) of a `gate-render` batch,
    /// through the per-image inference path
    /// ([`crate::infer::forward_per_image`]), in chunks of
    /// [`EMBED_CHUNK`] images: the numbers of the graph run on each chunk
    /// (the graph path ran in such chunks, for speed; the embeddings the
    /// shipped students were trained on are these).
    pub fn embed(&self, images: &ImageBatch) -> Result<Tensor> {
        let x = images_to_tensor(images, &self.net.cfg, &self.device)?;
        let n = images.n;
        let plan = crate::infer::NetPlan::new(&self.net)?;
        let mut parts = Vec::with_capacity(n.div_ceil(EMBED_CHUNK));
        for start in (0..n).step_by(EMBED_CHUNK) {
            let xs = x.narrow(0, start, EMBED_CHUNK.min(n - start))?;
            let heads = crate::infer::forward_with(&plan, &self.net, &xs)?;
            parts.push(self.net.embedding(&heads)?);
        }
        if parts.len() == 1 {
            return Ok(parts.pop().expect("one part"));
        }
        Ok(Tensor::cat(&parts, 0)?)
    }

    /// Embeddings as rows of `f32`, `N × D`.
    pub fn embed_vec(&self, images: &ImageBatch) -> Result<Vec<f32>> {
        Ok(self.embed(images)?.flatten_all()?.to_vec1::<f32>()?)
    }

    /// Detection-head outputs of a `gate-render` batch.
    pub fn heads(&self, images: &ImageBatch) -> Result<HeadOutputs> {
        let x = images_to_tensor(images, &self.net.cfg, &self.device)?;
        crate::infer::forward_per_image(&self.net, &x)
    }

    /// Saves the encoder to `path` as one unit (safetensors with the
    /// configuration embedded, see [`crate::checkpoint`]) and a readable
    /// copy of the configuration to `path` with extension `json`.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        self.save_with_card(path, None)
    }

    /// [`Encoder::save`] with a model card (JSON) embedded in the same file
    /// and copied to `<stem>-manifest.json`.
    pub fn save_with_card(&self, path: impl AsRef<Path>, card_json: Option<&str>) -> Result<()> {
        let path = path.as_ref();
        let tensors = var_tensors(&self.varmap)?;
        check_all_finite(&tensors, &path.display().to_string())?;
        let json =
            serde_json::to_string_pretty(&self.net.cfg).map_err(|e| EncoderError::io(path, e))?;
        crate::checkpoint::save_set(path, &tensors, &json, card_json)
            .map_err(|(p, e)| EncoderError::io(p, e))
    }

    /// Loads an encoder saved by [`Encoder::save`]; a missing tensor, or one
    /// whose shape disagrees with the JSON configuration, is a typed error
    /// naming it.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text =
            crate::checkpoint::read_config_text(path).map_err(|(p, e)| EncoderError::io(p, e))?;
        let cfg: EncoderConfig =
            serde_json::from_str(&text).map_err(|e| EncoderError::Dataset {
                path: path.display().to_string(),
                reason: format!("not an encoder configuration: {e}"),
            })?;
        let enc = Self::new(cfg, 0)?;
        let tensors = candle_core::safetensors::load(path, &enc.device)
            .map_err(|e| EncoderError::io(path, e))?;
        load_into(&enc.varmap, &tensors, &path.display().to_string())?;
        Ok(enc)
    }

    /// Copies weights from another var map with the same names (used by
    /// the trainer to export its online network).
    pub fn copy_from(&self, src: &VarMap) -> Result<()> {
        load_into(&self.varmap, &var_tensors(src)?, "<var map>")
    }
}

/// Re-initialises every variable of `varmap` from `seed` (candle's CPU
/// initialisers draw from an unseeded generator): `*.weight` of shape
/// `[out, …]` from Kaiming-normal `N(0, 2/fan_in)`, `fan_in` the product of
/// the other dimensions; biases zero.
/// Variables are visited in name order, so the result depends on the seed
/// only.
pub fn seeded_init(varmap: &VarMap, seed: u64) -> Result<()> {
    use rand::SeedableRng;
    use rand_distr::Distribution;
    let data = varmap.data().lock().map_err(|_| EncoderError::Config {
        field: "varmap",
        reason: "lock poisoned".into(),
    })?;
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    let mut rng = rand::rngs::SmallRng::seed_from_u64(seed);
    for name in names {
        let var = &data[name];
        let dims = var.dims().to_vec();
        let count: usize = dims.iter().product();
        let values: Vec<f32> = if name.ends_with("weight") && dims.len() >= 2 {
            let fan_in: usize = dims[1..].iter().product();
            let std = (2.0 / fan_in.max(1) as f32).sqrt();
            let normal =
                rand_distr::Normal::new(0.0f32, std).map_err(|e| EncoderError::Config {
                    field: "init",
                    reason: e.to_string(),
                })?;
            (0..count).map(|_| normal.sample(&mut rng)).collect()
        } else {
            vec![0.0; count]
        };
        var.set(&Tensor::from_vec(values, dims, var.device())?)?;
    }
    Ok(())
}

/// Initial objectness probability of every cell: most cells hold no gate,
/// and starting the logits at 0 (p = 0.5) makes the first steps' loss (and
/// gradients) a hundred times that of the boxes (focal-loss prior, Lin et
/// al. 2017).
pub const OBJECTNESS_PRIOR: f32 = 0.01;

/// Sets the objectness bias of the three head convolutions to the logit of
/// `prior`.
pub fn set_objectness_prior(varmap: &VarMap, prior: f32) -> Result<()> {
    let data = varmap.data().lock().map_err(|_| EncoderError::Config {
        field: "varmap",
        reason: "lock poisoned".into(),
    })?;
    let logit = (prior / (1.0 - prior)).ln();
    for l in [3, 4, 5] {
        if let Some(b) = data.get(&format!("head.{l}.bias")) {
            let mut v = vec![0f32; HEAD_CHANNELS];
            v[0] = logit;
            b.set(&Tensor::from_vec(v, HEAD_CHANNELS, b.device())?)?;
        }
    }
    Ok(())
}

/// The tensors of a var map by name.
pub fn var_tensors(varmap: &VarMap) -> Result<HashMap<String, Tensor>> {
    let data = varmap.data().lock().map_err(|_| EncoderError::Config {
        field: "varmap",
        reason: "lock poisoned".into(),
    })?;
    let mut out = HashMap::with_capacity(data.len());
    for (k, v) in data.iter() {
        out.insert(k.clone(), v.as_tensor().copy()?);
    }
    Ok(out)
}

/// Errors with [`EncoderError::NonFiniteTensor`] (first name in order)
/// when a tensor of `tensors` holds a NaN or infinite value.
pub fn check_all_finite(tensors: &HashMap<String, Tensor>, source: &str) -> Result<()> {
    let mut names: Vec<&String> = tensors.keys().collect();
    names.sort();
    for name in names {
        let v = tensors[name]
            .flatten_all()?
            .to_dtype(DType::F32)?
            .to_vec1::<f32>()?;
        let count = v.iter().filter(|x| !x.is_finite()).count();
        if count > 0 {
            return Err(EncoderError::NonFiniteTensor {
                name: name.clone(),
                path: source.to_string(),
                count,
            });
        }
    }
    Ok(())
}

/// Sets every variable of `varmap` from `tensors`, checking names, shapes
/// and that every value is finite.
pub fn load_into(varmap: &VarMap, tensors: &HashMap<String, Tensor>, source: &str) -> Result<()> {
    check_all_finite(tensors, source)?;
    let data = varmap.data().lock().map_err(|_| EncoderError::Config {
        field: "varmap",
        reason: "lock poisoned".into(),
    })?;
    for (name, var) in data.iter() {
        let t = tensors
            .get(name)
            .ok_or_else(|| EncoderError::MissingTensor {
                name: name.clone(),
                path: source.to_string(),
            })?;
        if t.dims() != var.dims() {
            return Err(EncoderError::TensorShape {
                name: name.clone(),
                expected: var.dims().to_vec(),
                got: t.dims().to_vec(),
            });
        }
        var.set(&t.to_dtype(DType::F32)?)?;
    }
    Ok(())
}
