//! The vision student: a temporal convolutional network (Bai et al. 2018)
//! over the last `history` steps of `[z_t, s̄_t]`, and an MLP head.
//!
//! ```text
//! [z_t, s̄_t] (embedding ⊕ partial state), normalised (running mean/std)
//!   → H×C window, zero before the episode start
//!   → residual blocks, one per dilation d:
//!        relu(causal_conv_k,d) → relu(causal_conv_k,d) → + (1×1 projection of) the input → relu
//!   → last time step → linear → e_t  (size of the teacher's latent ē_t)
//!   → MLP head → action (the teacher's normalised action)
//! ```
//!
//! Causal convolutions pad `(k − 1)·d` zeros on the past side only, so the
//! output at step t depends on inputs at steps ≤ t. The receptive field is
//! `1 + 2·(k − 1)·Σd` steps ([`TcnConfig::receptive_field`]).

use std::path::Path;

#[cfg(test)]
use candle_core::{CpuStorage, CustomOp1, Layout, Shape};
use candle_core::{DType, Device, Module, Tensor, Var};
use candle_nn::{Linear, VarBuilder, VarMap};
use serde::{Deserialize, Serialize};

use crate::conv_op::CausalConvOp;
use crate::error::{PolicyError, Result};
use crate::normalizer::RunningNorm;

/// Architecture of a [`TcnStudent`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TcnConfig {
    /// Size of the image embedding z (default: 156, `byol_encoder`'s).
    pub embedding_dim: usize,
    /// Size of the partial state s̄ (default: `race_env::STUDENT_STATE_DIM`, 22).
    pub state_dim: usize,
    /// Steps of history the network reads (default: 16).
    pub history: usize,
    /// Channels of the residual blocks (default: 64).
    pub channels: usize,
    /// Kernel size of the causal convolutions (default: 3).
    pub kernel_size: usize,
    /// Dilation of each residual block (default: 1, 2, 4).
    pub dilations: Vec<usize>,
    /// Size of the TCN output e_t, the teacher's latent size (default: 128).
    pub latent_dim: usize,
    /// Hidden layers of the action head (default: one of 128).
    pub head_hidden: Vec<usize>,
    /// Action size (default: 4).
    pub action_dim: usize,
    /// Smallest standard deviation the input normalisation divides by
    /// (default: 1, so inputs are centred and only ever scaled down).
    /// The l2-normalised embedding's dimensions vary by a few hundredths;
    /// scaled up to unit variance their noise swamped the state:
    /// `student_probe` on circle (9 600 teacher steps, 800 updates)
    /// measured a held-out action error of 0.044 with z + s̄ at floor 0
    /// (0.018 at 0.1), 0.0058 at 1, against 0.0095 with s̄ alone (at
    /// floor 0).
    pub min_input_std: f64,
}

impl Default for TcnConfig {
    fn default() -> Self {
        Self {
            embedding_dim: 156,
            state_dim: race_env::STUDENT_STATE_DIM,
            history: 16,
            channels: 64,
            kernel_size: 3,
            dilations: vec![1, 2, 4],
            latent_dim: 128,
            head_hidden: vec![128],
            action_dim: 4,
            min_input_std: 1.0,
        }
    }
}

impl TcnConfig {
    /// Floats per time step, `embedding_dim + state_dim`.
    pub fn input_dim(&self) -> usize {
        self.embedding_dim + self.state_dim
    }

    /// Steps of the past that can affect the output: `1 + 2(k − 1)Σd`.
    pub fn receptive_field(&self) -> usize {
        1 + 2 * (self.kernel_size.saturating_sub(1)) * self.dilations.iter().sum::<usize>()
    }

    /// Checks every field, naming the first bad one.
    pub fn validate(&self) -> Result<()> {
        let bad = |f: &str, r: String| Err(PolicyError::Config(format!("TcnConfig.{f}: {r}")));
        if self.embedding_dim + self.state_dim == 0 {
            return bad(
                "embedding_dim",
                "embedding_dim + state_dim must be > 0".into(),
            );
        }
        if self.history == 0 {
            return bad("history", "must be > 0".into());
        }
        if self.channels == 0 || self.latent_dim == 0 || self.action_dim == 0 {
            return bad(
                "channels",
                "channels, latent_dim and action_dim must be > 0".into(),
            );
        }
        if self.kernel_size == 0 {
            return bad("kernel_size", "must be > 0".into());
        }
        if !(self.min_input_std.is_finite() && self.min_input_std >= 0.0) {
            return bad(
                "min_input_std",
                format!("must be finite and >= 0, got {}", self.min_input_std),
            );
        }
        if self.dilations.is_empty() || self.dilations.contains(&0) {
            return bad(
                "dilations",
                format!("need at least one, all > 0, got {:?}", self.dilations),
            );
        }
        if self.head_hidden.contains(&0) {
            return bad(
                "head_hidden",
                format!("sizes must be > 0, got {:?}", self.head_hidden),
            );
        }
        Ok(())
    }
}

/// A causal dilated 1-D convolution over time-major `[T, B, C]` inputs.
///
/// The weight keeps candle's `conv1d` layout `[C_out, C_in, k]` (so
/// checkpoints are unchanged) and the same cross-correlation semantics,
/// `y[t] = b + Σ_j W[:, :, j] · x[t − (k − 1 − j)·d]` with zeros before the
/// first step, but is computed as `k` matrix products of time-shifted
/// views: with time as the outer dimension every view is a contiguous
/// slice, so no im2col copy is needed. One training step of the default
/// student (batch 256, system allocator) fell from 218 ms with candle's
/// CPU `conv1d` to 139 ms (`cargo bench -p policy-tcn --bench tcn`), and
/// candle 0.11.1's `conv1d` weight gradients were wrong (see the tests).
/// The products run inside one op with its own backward
/// ([`CausalConvOp`]), equal to the same products composed of candle ops
/// value for value, without their copies.
#[derive(Clone, Debug)]
struct CausalConv {
    weight: Tensor,
    bias: Tensor,
    dilation: usize,
    k: usize,
}

impl CausalConv {
    fn new(c_in: usize, c_out: usize, k: usize, dilation: usize, vb: VarBuilder) -> Result<Self> {
        let weight = vb.get((c_out, c_in, k), "weight")?;
        let bias = vb.get(c_out, "bias")?;
        Ok(Self {
            weight,
            bias,
            dilation,
            k,
        })
    }

    /// `[T, B, C_in]` (contiguous) → `[T, B, C_out]`, every step (the
    /// network itself calls [`CausalConv::forward_at`]).
    #[cfg(test)]
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let t = x.dim(0)?;
        let all: Vec<usize> = (0..t).collect();
        self.forward_at(x, &all, &all)
    }

    /// The outputs at the steps `out` only, from an input that holds the
    /// steps `have` (both ascending; `have` must hold every step ≥ 0 that
    /// the outputs read): `[|have|, B, C_in]` → `[|out|, B, C_out]`. Each
    /// tap's rows are one contiguous slice where the steps it reads are
    /// consecutive (always, when `have` and `out` are every step), else a
    /// gather.
    fn forward_at(&self, x: &Tensor, have: &[usize], out: &[usize]) -> Result<Tensor> {
        let op = CausalConvOp::new(have, out, self.k, self.dilation, x.dim(1)?, !x.track_op())?;
        Ok(x.contiguous()?.apply_op3(&self.weight, &self.bias, op)?)
    }

    /// [`CausalConv::forward_at`] composed of candle ops (with candle's
    /// backward), as the network computed it before [`CausalConvOp`]: the
    /// reference the op is checked against.
    #[cfg(test)]
    fn forward_at_composed(&self, x: &Tensor, have: &[usize], out: &[usize]) -> Result<Tensor> {
        let (_, b, c_in) = x.dims3()?;
        let c_out = self.weight.dim(0)?;
        let pad = (self.k - 1) * self.dilation;
        let xp = if pad > 0 {
            x.pad_with_zeros(0, pad, 0)?
        } else {
            x.clone()
        };
        let mut y = self.bias.reshape((1, c_out))?;
        for j in 0..self.k {
            let back = (self.k - 1 - j) * self.dilation;
            let rows = out
                .iter()
                .map(|&t| padded_row(have, pad, t as isize - back as isize))
                .collect::<Result<Vec<_>>>()?;
            let view = gather_rows(&xp, &rows)?.reshape((out.len() * b, c_in))?;
            let wj = self.weight.narrow(2, j, 1)?.squeeze(2)?.t()?;
            let tap = if x.track_op() {
                view.matmul(&wj)?
            } else {
                wj.contiguous()?.apply_op1(ConstLhsMatmul(view))?
            };
            y = tap.broadcast_add(&y)?;
        }
        Ok(y.reshape((out.len(), b, c_out))?)
    }
}

/// `x · W` for an `x` that needs no gradient (the network's input, as a
/// custom op on `W`; the composed convolution's, kept as the reference). Candle's matmul backward computes the gradients of
/// both operands; the input's, thrown away, was a quarter of the
/// multiply-adds of a training step of the default student.
#[cfg(test)]
struct ConstLhsMatmul(Tensor);

#[cfg(test)]
impl CustomOp1 for ConstLhsMatmul {
    fn name(&self) -> &'static str {
        "const-lhs-matmul"
    }

    fn cpu_fwd(
        &self,
        storage: &CpuStorage,
        layout: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let msg = |m: &str| candle_core::Error::Msg(format!("const-lhs-matmul: {m}"));
        let (start, end) = layout
            .contiguous_offsets()
            .ok_or_else(|| msg("the weight must be contiguous"))?;
        let CpuStorage::F32(w) = storage else {
            return Err(msg("the weight must be f32"));
        };
        let w = Tensor::from_slice(&w[start..end], layout.shape(), &Device::Cpu)?;
        let y = self.0.matmul(&w)?;
        let shape = y.shape().clone();
        Ok((CpuStorage::F32(y.flatten_all()?.to_vec1()?), shape))
    }

    fn bwd(
        &self,
        _w: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<Option<Tensor>> {
        Ok(Some(self.0.t()?.matmul(grad)?))
    }
}

/// The row of step `t` in an input holding the steps `have` behind `pad`
/// zero rows: steps before the first are zero rows, `pad + t` (`t` ≥ −pad).
pub(crate) fn padded_row(have: &[usize], pad: usize, t: isize) -> Result<usize> {
    if t < 0 {
        return usize::try_from(pad as isize + t).map_err(|_| {
            PolicyError::Config(format!("causal conv: step {t} before the padding of {pad}"))
        });
    }
    have.binary_search(&(t as usize))
        .map(|i| pad + i)
        .map_err(|_| PolicyError::Config(format!("causal conv: step {t} not among the input's")))
}

/// The rows `rows` of `x` along dimension 0: a slice when they are
/// consecutive, else an `index_select` copy.
fn gather_rows(x: &Tensor, rows: &[usize]) -> Result<Tensor> {
    let first = rows.first().copied().unwrap_or(0);
    if rows.iter().enumerate().all(|(i, &r)| r == first + i) {
        return Ok(x.narrow(0, first, rows.len())?);
    }
    let idx: Vec<u32> = rows.iter().map(|&r| r as u32).collect();
    let idx = Tensor::from_vec(idx, rows.len(), x.device())?;
    Ok(x.index_select(&idx, 0)?.contiguous()?)
}

/// The steps `[t − m·d, m < k]` ≥ 0 that a causal convolution's outputs at
/// `out` read, ascending, merged with `keep`.
fn read_steps(out: &[usize], k: usize, d: usize, keep: &[usize]) -> Vec<usize> {
    let mut s: Vec<usize> = out
        .iter()
        .flat_map(|&t| (0..k).filter_map(move |m| t.checked_sub(m * d)))
        .chain(keep.iter().copied())
        .collect();
    s.sort_unstable();
    s.dedup();
    s
}

#[derive(Clone, Debug)]
struct Block {
    conv1: CausalConv,
    conv2: CausalConv,
    proj: Option<CausalConv>,
}

/// Output of the student network for a batch.
#[derive(Clone, Debug)]
pub struct StudentOutput {
    /// TCN output e_t, `[B, latent_dim]` (matched to the teacher's ē_t).
    pub latent: Tensor,
    /// Action, `[B, action_dim]`.
    pub action: Tensor,
}

/// The student network with its weights and input normalisation.
pub struct TcnStudent {
    cfg: TcnConfig,
    varmap: VarMap,
    blocks: Vec<Block>,
    to_latent: Linear,
    head: Vec<Linear>,
    head_out: Linear,
    /// Running statistics of the per-step inputs `[z, s̄]`, part of the model.
    pub norm: RunningNorm,
    device: Device,
}

impl std::fmt::Debug for TcnStudent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TcnStudent")
            .field("cfg", &self.cfg)
            .finish_non_exhaustive()
    }
}

impl TcnStudent {
    /// A freshly initialised student on the CPU, weights drawn from `seed`.
    pub fn new(cfg: TcnConfig, seed: u64) -> Result<Self> {
        cfg.validate()?;
        let device = Device::Cpu;
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &device);
        let (k, c) = (cfg.kernel_size, cfg.channels);
        let mut blocks = Vec::new();
        let mut c_in = cfg.input_dim();
        for (i, &d) in cfg.dilations.iter().enumerate() {
            let bvb = vb.pp(format!("tcn.{i}"));
            blocks.push(Block {
                conv1: CausalConv::new(c_in, c, k, d, bvb.pp("conv1"))?,
                conv2: CausalConv::new(c, c, k, d, bvb.pp("conv2"))?,
                proj: if c_in != c {
                    Some(CausalConv::new(c_in, c, 1, 1, bvb.pp("proj"))?)
                } else {
                    None
                },
            });
            c_in = c;
        }
        let to_latent = candle_nn::linear(c, cfg.latent_dim, vb.pp("latent"))?;
        let mut head = Vec::new();
        let mut d = cfg.latent_dim;
        for (i, &h) in cfg.head_hidden.iter().enumerate() {
            head.push(candle_nn::linear(d, h, vb.pp(format!("head.{i}")))?);
            d = h;
        }
        let head_out = candle_nn::linear(d, cfg.action_dim, vb.pp("head.out"))?;
        // Seeded weights (candle's CPU initialisers cannot be seeded).
        byol_encoder::encoder::seeded_init(&varmap, seed)
            .map_err(|e| PolicyError::Config(format!("seeded init: {e}")))?;
        let norm = RunningNorm::new(cfg.input_dim());
        Ok(Self {
            cfg,
            varmap,
            blocks,
            to_latent,
            head,
            head_out,
            norm,
            device,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &TcnConfig {
        &self.cfg
    }

    /// The trainable variables.
    pub fn vars(&self) -> Vec<Var> {
        self.varmap.all_vars()
    }

    /// The device.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Normalises raw windows `[B × history × input_dim]` (zero rows, the
    /// padding before an episode start, stay zero) into a `[B, H, C]` tensor.
    pub fn normalized_windows(&self, windows: &[f32]) -> Result<Tensor> {
        let c = self.cfg.input_dim();
        let h = self.cfg.history;
        if windows.is_empty() || !windows.len().is_multiple_of(h * c) {
            return Err(PolicyError::Shape {
                what: "student input windows".into(),
                expected: format!("a non-empty multiple of history × input_dim = {h} × {c}"),
                got: format!("{} floats", windows.len()),
            });
        }
        // The factors once per call, not once per step row.
        let inv = self.norm.inv_std_with_floor(self.cfg.min_input_std);
        let mut out = Vec::with_capacity(windows.len());
        for row in windows.chunks_exact(c) {
            if row.iter().all(|v| *v == 0.0) {
                out.extend_from_slice(row);
            } else {
                self.norm.extend_normalized(row, &inv, &mut out);
            }
        }
        let b = windows.len() / (h * c);
        Ok(Tensor::from_vec(out, (b, h, c), &self.device)?)
    }

    /// Runs the network on normalised windows `[B, H, C]`; also returns the
    /// TCN features of every step `[B, channels, H]` (for tests of causality).
    pub fn forward_all(&self, x: &Tensor) -> Result<(StudentOutput, Tensor)> {
        let h = x.dims3()?.1;
        let all: Vec<usize> = (0..h).collect();
        let (out, y) = self.run(x, &all)?;
        Ok((out, y.permute((1, 2, 0))?))
    }

    /// Runs the network on normalised windows `[B, H, C]`.
    ///
    /// Only the steps the last one reads are computed: with the default
    /// dilations 1, 2, 4 at H = 16 the last block's outputs at 1 step of 16,
    /// its first convolution at 3, the middle block at 4 and 8, the first
    /// block's second convolution at 8; the same action as
    /// [`TcnStudent::forward_all`] for about half the multiply-adds.
    pub fn forward(&self, x: &Tensor) -> Result<StudentOutput> {
        let h = x.dims3()?.1;
        Ok(self.run(x, &[h.saturating_sub(1)])?.0)
    }

    /// The network with the last block's outputs at the steps `wanted`
    /// (ascending, ending at the last step); also returns those features,
    /// `[|wanted|, B, channels]`.
    fn run(&self, x: &Tensor, wanted: &[usize]) -> Result<(StudentOutput, Tensor)> {
        let (_, h, c) = x.dims3()?;
        if h == 0 || c != self.cfg.input_dim() {
            return Err(PolicyError::Shape {
                what: "student input".into(),
                expected: format!(
                    "at least one step of {} floats (embedding {} + state {})",
                    self.cfg.input_dim(),
                    self.cfg.embedding_dim,
                    self.cfg.state_dim
                ),
                got: format!("{h} steps of {c}"),
            });
        }
        // The steps each block's convolutions are computed at, last block
        // first: the second convolution at what the next block reads, the
        // first at what the second reads, the block's input at what the
        // first and the residual read.
        let k = self.cfg.kernel_size;
        let mut plan = Vec::with_capacity(self.blocks.len());
        let mut need = wanted.to_vec();
        for &d in self.cfg.dilations.iter().rev() {
            let mid = read_steps(&need, k, d, &[]);
            let input = read_steps(&mid, k, d, &need);
            plan.push((input.clone(), mid, need));
            need = input;
        }
        plan.reverse();
        // Time-major inside: every causal shift of a full window is a
        // contiguous slice.
        let x = x.transpose(0, 1)?.contiguous()?;
        let mut y = gather_rows(&x, &need)?;
        for (b, (have, mid, out)) in self.blocks.iter().zip(&plan) {
            let r = match &b.proj {
                Some(p) => p.forward_at(&y, have, out)?,
                None => {
                    let rows = out
                        .iter()
                        .map(|&t| padded_row(have, 0, t as isize))
                        .collect::<Result<Vec<_>>>()?;
                    gather_rows(&y, &rows)?
                }
            };
            let z = b.conv1.forward_at(&y, have, mid)?.relu()?;
            let z = b.conv2.forward_at(&z, mid, out)?.relu()?;
            y = (z + r)?.relu()?;
        }
        let last = y.narrow(0, y.dim(0)? - 1, 1)?.squeeze(0)?;
        let latent = self.to_latent.forward(&last)?;
        let mut a = latent.clone();
        for l in &self.head {
            a = l.forward(&a)?.relu()?;
        }
        let action = self.head_out.forward(&a)?;
        Ok((StudentOutput { latent, action }, y))
    }

    /// Saves the model to `path` as one unit (weights, normalisation and
    /// configuration in one safetensors file, see
    /// [`byol_encoder::checkpoint`]) and a readable copy of the
    /// configuration to `path` with extension `json`.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        self.save_with_card(path, None)
    }

    /// [`TcnStudent::save`] with a model card (JSON) embedded in the same file
    /// and copied to `<stem>-manifest.json`.
    pub fn save_with_card(&self, path: impl AsRef<Path>, card_json: Option<&str>) -> Result<()> {
        crate::checkpoint::save(
            path.as_ref(),
            &self.varmap,
            &self.norm,
            &self.cfg,
            &self.device,
            card_json,
        )
    }

    /// The uniform average of `models`' weights (as stochastic weight
    /// averaging, Izmailov et al. 2018, averages checkpoints of one run),
    /// with the input normalisation of the last one — the statistics of the
    /// most samples when the models are successive checkpoints of one run.
    /// Errors when `models` is empty or their configurations differ.
    pub fn average(models: &[&TcnStudent]) -> Result<Self> {
        let (first, last) = match (models.first(), models.last()) {
            (Some(f), Some(l)) => (f, l),
            _ => return Err(PolicyError::Config("average of no students".into())),
        };
        if let Some(m) = models.iter().find(|m| m.cfg != first.cfg) {
            return Err(PolicyError::Config(format!(
                "average of students with different configurations: {:?} and {:?}",
                first.cfg, m.cfg
            )));
        }
        let out = Self::new(first.cfg.clone(), 0)?;
        {
            let data = out
                .varmap
                .data()
                .lock()
                .map_err(|_| PolicyError::Config("var map lock poisoned".into()))?;
            let sources = models
                .iter()
                .map(|m| {
                    m.varmap
                        .data()
                        .lock()
                        .map(|d| d.clone())
                        .map_err(|_| PolicyError::Config("var map lock poisoned".into()))
                })
                .collect::<Result<Vec<_>>>()?;
            for (name, var) in data.iter() {
                let mut sum: Option<Tensor> = None;
                for s in &sources {
                    let t = s
                        .get(name)
                        .ok_or_else(|| PolicyError::Config(format!("a student lacks `{name}`")))?
                        .as_tensor()
                        .clone();
                    sum = Some(match sum {
                        Some(acc) => (acc + t)?,
                        None => t,
                    });
                }
                if let Some(s) = sum {
                    var.set(&(s / models.len() as f64)?)?;
                }
            }
        }
        let mut out = out;
        out.norm = last.norm.clone();
        Ok(out)
    }

    /// Loads a student saved by [`TcnStudent::save`]; a missing tensor or
    /// one whose shape disagrees with the configuration is a typed error
    /// naming it.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let cfg: TcnConfig = crate::checkpoint::read_config(path)?;
        let mut model = Self::new(cfg, 0)?;
        model.norm = crate::checkpoint::load_into(
            path,
            &model.varmap,
            model.cfg.input_dim(),
            &model.device,
        )?;
        Ok(model)
    }
}

/// The imitation loss `L = L_A + λ·L_E`: mean squared error of the action
/// and, weighted by `lambda`, of the TCN output against the teacher's
/// latent. Returns `(L, L_A, L_E)`.
pub fn imitation_loss(
    out: &StudentOutput,
    teacher_action: &Tensor,
    teacher_latent: &Tensor,
    lambda: f64,
) -> Result<(Tensor, Tensor, Tensor)> {
    let la = (&out.action - teacher_action)?.sqr()?.mean_all()?;
    let le = (&out.latent - teacher_latent)?.sqr()?.mean_all()?;
    let total = (&la + (&le * lambda)?)?;
    Ok((total, la, le))
}

/// The imitation loss of one minibatch with its gradients
/// ([`imitation_grads`]).
#[derive(Debug)]
pub struct ImitationGrads {
    /// The gradient of the batch's `L` with respect to every variable of
    /// the student ([`TcnStudent::vars`]), for `Optimizer::step`.
    pub grads: candle_core::backprop::GradStore,
    /// `L = L_A + λ·L_E` of the batch.
    pub loss: f32,
    /// `L_A` of the batch.
    pub action_loss: f32,
    /// `L_E` of the batch.
    pub latent_loss: f32,
}

/// The imitation loss of the minibatch `x` (normalised windows
/// `[B, H, C]`, [`TcnStudent::normalized_windows`]) against the teacher's
/// actions `[B, A]` and latents `[B, L]`, with its gradients, computed on
/// `shards` contiguous slices of the batch at once (rayon) and combined
/// into the batch's: `L = Σ_s (B_s / B)·L_s` and likewise the gradients,
/// summed in slice order.
///
/// With `shards = 1` this is candle's `loss.backward()` of
/// [`imitation_loss`], bit for bit. The student's small matrix products
/// keep two cores busy poorly: a training step of the default student on
/// a minibatch of 256 took 25.9 ms in one slice and 15.3 ms in two side
/// by side on the 2-vCPU machine of the crate's README
/// (`CANDLE_NUM_THREADS=1 RAYON_NUM_THREADS=2 cargo bench -p policy-tcn
/// --bench tcn`, the examples' thread settings; with candle's own
/// elementwise thread pool, `CANDLE_NUM_THREADS` unset, some runs were
/// 2.5 times slower, both slices spinning on it at once, which the
/// examples never start). The result differs from one slice's in rounding only
/// (on that batch the largest difference was 5e-7 of the largest
/// gradient) and does not depend on the number of threads: each slice's
/// arithmetic is the same whichever thread runs it.
pub fn imitation_grads(
    tcn: &TcnStudent,
    x: &Tensor,
    teacher_action: &Tensor,
    teacher_latent: &Tensor,
    lambda: f64,
    shards: usize,
) -> Result<ImitationGrads> {
    use rayon::prelude::*;
    let b = x.dims3()?.0;
    if shards == 0 {
        return Err(PolicyError::Config(
            "imitation_grads: shards must be at least 1".into(),
        ));
    }
    let one = |x: &Tensor, ya: &Tensor, yl: &Tensor| -> Result<ImitationGrads> {
        let out = tcn.forward(x)?;
        let (loss, la, le) = imitation_loss(&out, ya, yl, lambda)?;
        Ok(ImitationGrads {
            grads: loss.backward()?,
            loss: loss.to_scalar::<f32>()?,
            action_loss: la.to_scalar::<f32>()?,
            latent_loss: le.to_scalar::<f32>()?,
        })
    };
    let shards = shards.min(b.max(1));
    if shards == 1 {
        return one(x, teacher_action, teacher_latent);
    }
    // Slice s holds ⌊B/S⌋ rows, one more for the first B mod S slices.
    let spans = learn_core::even_slices(b, shards);
    let parts = spans
        .par_iter()
        .map(|&(start, len)| {
            one(
                &x.narrow(0, start, len)?,
                &teacher_action.narrow(0, start, len)?,
                &teacher_latent.narrow(0, start, len)?,
            )
        })
        .collect::<Result<Vec<_>>>()?;
    let weights: Vec<f64> = spans
        .iter()
        .map(|&(_, len)| len as f64 / b as f64)
        .collect();
    let mut grads = candle_core::backprop::GradStore::default();
    for var in tcn.vars() {
        let mut sum: Option<Tensor> = None;
        for (part, &w) in parts.iter().zip(&weights) {
            let Some(g) = part.grads.get(var.as_tensor()) else {
                continue;
            };
            let g = (g * w)?;
            sum = Some(match sum {
                Some(acc) => (acc + g)?,
                None => g,
            });
        }
        if let Some(g) = sum {
            grads.insert(var.as_tensor(), g);
        }
    }
    let mean = |f: fn(&ImitationGrads) -> f32| {
        parts
            .iter()
            .zip(&weights)
            .map(|(p, &w)| f(p) as f64 * w)
            .sum::<f64>() as f32
    };
    Ok(ImitationGrads {
        loss: mean(|p| p.loss),
        action_loss: mean(|p| p.action_loss),
        latent_loss: mean(|p| p.latent_loss),
        grads,
    })
}

/// Per-env histories of `[z, s̄]` steps, oldest first, at most `history`
/// long; windows are zero-padded before the episode start.
#[derive(Clone, Debug)]
pub struct StepHistory {
    history: usize,
    dim: usize,
    steps: Vec<std::collections::VecDeque<Vec<f32>>>,
}

impl StepHistory {
    /// Empty histories for `n` envs.
    pub fn new(n: usize, history: usize, dim: usize) -> Self {
        Self {
            history,
            dim,
            steps: vec![std::collections::VecDeque::with_capacity(history); n],
        }
    }

    /// Number of envs.
    pub fn len(&self) -> usize {
        self.steps.len()
    }

    /// No envs.
    pub fn is_empty(&self) -> bool {
        self.steps.is_empty()
    }

    /// Steps currently held for env `i`.
    pub fn held(&self, i: usize) -> usize {
        self.steps[i].len()
    }

    /// Forgets env `i`'s past (a new episode).
    pub fn reset(&mut self, i: usize) {
        self.steps[i].clear();
    }

    /// Appends one step for env `i`.
    pub fn push(&mut self, i: usize, step: &[f32]) {
        let q = &mut self.steps[i];
        if q.len() == self.history {
            q.pop_front();
        }
        q.push_back(step.to_vec());
    }

    /// Writes env `i`'s window (`history × dim`, zeros first) into `out`.
    pub fn window_into(&self, i: usize, out: &mut [f32]) {
        let q = &self.steps[i];
        let pad = self.history - q.len();
        out[..pad * self.dim].fill(0.0);
        for (k, s) in q.iter().enumerate() {
            out[(pad + k) * self.dim..(pad + k + 1) * self.dim].copy_from_slice(s);
        }
    }

    /// All windows, `[n × history × dim]`.
    pub fn windows(&self) -> Vec<f32> {
        let w = self.history * self.dim;
        let mut out = vec![0.0; self.len() * w];
        for i in 0..self.len() {
            self.window_into(i, &mut out[i * w..(i + 1) * w]);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> TcnConfig {
        TcnConfig {
            embedding_dim: 6,
            state_dim: 3,
            history: 4,
            channels: 5,
            latent_dim: 4,
            head_hidden: vec![4],
            ..TcnConfig::default()
        }
    }

    fn values(m: &TcnStudent, name: &str) -> Vec<f32> {
        let data = m.varmap.data().lock().expect("lock");
        data[name]
            .as_tensor()
            .flatten_all()
            .and_then(|t| t.to_vec1())
            .expect("values")
    }

    fn grads_of(m: &TcnStudent, g: &ImitationGrads) -> Vec<Vec<f32>> {
        m.vars()
            .iter()
            .map(|v| {
                g.grads
                    .get(v.as_tensor())
                    .expect("every variable has a gradient")
                    .flatten_all()
                    .and_then(|t| t.to_vec1())
                    .expect("values")
            })
            .collect()
    }

    /// Sliced gradients are the whole batch's up to rounding (uneven
    /// slices weighted by their size), one slice is candle's backward bit
    /// for bit, and the result is the same on one thread as on two.
    #[test]
    fn sliced_gradients_match_the_whole_batch() {
        let cfg = small();
        let m = TcnStudent::new(cfg.clone(), 3).expect("student");
        let b = 7;
        let n = b * cfg.history * cfg.input_dim();
        let x: Vec<f32> = (0..n)
            .map(|i| ((i * 37 % 101) as f32 / 50.0) - 1.0)
            .collect();
        let x = Tensor::from_vec(x, (b, cfg.history, cfg.input_dim()), &Device::Cpu).expect("x");
        let ya = Tensor::from_vec(
            (0..b * 4).map(|i| (i as f32 * 0.3).sin()).collect(),
            (b, 4),
            &Device::Cpu,
        )
        .expect("ya");
        let yl = Tensor::from_vec(
            (0..b * 4).map(|i| (i as f32 * 0.7).cos()).collect(),
            (b, 4),
            &Device::Cpu,
        )
        .expect("yl");
        let whole = imitation_grads(&m, &x, &ya, &yl, 0.1, 1).expect("whole");
        let out = m.forward(&x).expect("forward");
        let (loss, _, _) = imitation_loss(&out, &ya, &yl, 0.1).expect("loss");
        let reference = loss.backward().expect("backward");
        for v in m.vars() {
            let a = whole.grads.get(v.as_tensor()).expect("grad");
            let r = reference.get(v.as_tensor()).expect("grad");
            let (a, r): (Vec<f32>, Vec<f32>) = (
                a.flatten_all().and_then(|t| t.to_vec1()).expect("a"),
                r.flatten_all().and_then(|t| t.to_vec1()).expect("r"),
            );
            assert_eq!(a, r, "one slice is candle's backward");
        }
        assert_eq!(whole.loss, loss.to_scalar::<f32>().expect("loss"));
        let g_whole = grads_of(&m, &whole);
        for shards in [2, 3, 7, 50] {
            let sliced = imitation_grads(&m, &x, &ya, &yl, 0.1, shards).expect("sliced");
            let close = |a: f32, b: f32| (a - b).abs() <= 1e-6 * b.abs().max(1.0);
            assert!(close(sliced.loss, whole.loss), "{shards}: L");
            assert!(
                close(sliced.action_loss, whole.action_loss),
                "{shards}: L_A"
            );
            assert!(
                close(sliced.latent_loss, whole.latent_loss),
                "{shards}: L_E"
            );
            let g = grads_of(&m, &sliced);
            let scale = g_whole.iter().flatten().fold(0f32, |a, v| a.max(v.abs()));
            assert!(scale > 0.0, "the gradients are not all zero");
            for (gv, wv) in g.iter().zip(&g_whole) {
                for (a, r) in gv.iter().zip(wv) {
                    assert!((a - r).abs() <= 1e-5 * scale, "{shards} slices: {a} vs {r}");
                }
            }
            let on = |threads: usize| {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .expect("pool");
                let g = pool.install(|| imitation_grads(&m, &x, &ya, &yl, 0.1, shards));
                grads_of(&m, &g.expect("grads"))
            };
            assert_eq!(on(1), on(2), "{shards} slices: 1 thread vs 2");
        }
        assert!(imitation_grads(&m, &x, &ya, &yl, 0.1, 0).is_err());
    }

    /// Every weight of the average is the mean of the models' weights; the
    /// normalisation is the last model's; mismatched or no models are errors.
    #[test]
    fn average_is_the_elementwise_mean() {
        let a = TcnStudent::new(small(), 1).expect("a");
        let mut b = TcnStudent::new(small(), 2).expect("b");
        b.norm.update(&[1.0; 9 * 4]);
        let avg = TcnStudent::average(&[&a, &b]).expect("average");
        let names: Vec<String> = a
            .varmap
            .data()
            .lock()
            .expect("lock")
            .keys()
            .cloned()
            .collect();
        assert!(names.len() > 4);
        let mut differing = 0;
        for name in &names {
            let (va, vb, vm) = (values(&a, name), values(&b, name), values(&avg, name));
            differing += usize::from(va != vb);
            for ((x, y), m) in va.iter().zip(&vb).zip(&vm) {
                assert!((0.5 * (x + y) - m).abs() < 1e-6, "{name}: {x}, {y} -> {m}");
            }
        }
        let weights = names.iter().filter(|n| n.ends_with("weight")).count();
        assert!(
            weights > 0 && differing >= weights,
            "seeds 1 and 2 drew the same weights: {differing} differ of {names:?}"
        );
        assert_eq!(avg.norm, b.norm);
        let same = TcnStudent::average(&[&a]).expect("one");
        assert_eq!(values(&same, &names[0]), values(&a, &names[0]));
        let other = TcnStudent::new(
            TcnConfig {
                channels: 6,
                ..small()
            },
            1,
        )
        .expect("other");
        assert!(TcnStudent::average(&[&a, &other]).is_err());
        assert!(TcnStudent::average(&[]).is_err());
    }

    /// The forward pass that computes only the steps the last one reads
    /// gives the action, latent and weight gradients of the full pass at
    /// the last step, for dilations whose reads leave steps out, fill every
    /// step, and reach before the window.
    #[test]
    fn pruned_forward_matches_the_full_pass() {
        for (dilations, history) in [
            (vec![1, 2, 4], 16),
            (vec![1, 2, 4], 5),
            (vec![2, 3], 9),
            (vec![1], 1),
        ] {
            let cfg = TcnConfig {
                dilations: dilations.clone(),
                history,
                ..small()
            };
            let m = TcnStudent::new(cfg.clone(), 3).expect("student");
            let x = ramp((2, history, cfg.input_dim()));
            let (full, features) = m.forward_all(&x).expect("full");
            assert_eq!(features.dims(), &[2, cfg.channels, history]);
            let pruned = m.forward(&x).expect("pruned");
            let max_diff = |a: &Tensor, b: &Tensor| -> f32 {
                (a - b)
                    .and_then(|e| e.abs())
                    .and_then(|e| e.max_all())
                    .and_then(|e| e.to_scalar::<f32>())
                    .expect("diff")
            };
            for (name, a, b) in [
                ("action", &full.action, &pruned.action),
                ("latent", &full.latent, &pruned.latent),
            ] {
                let d = max_diff(a, b);
                assert!(
                    d < 1e-6,
                    "{dilations:?}, H {history}: {name} differs by {d}"
                );
            }
            let loss = |o: &StudentOutput| {
                (o.action.sqr().and_then(|a| a.sum_all()))
                    .and_then(|a| a + o.latent.sqr()?.sum_all()?)
                    .expect("loss")
            };
            let (gf, gp) = (
                loss(&full).backward().expect("full grads"),
                loss(&pruned).backward().expect("pruned grads"),
            );
            let mut compared = 0;
            for v in m.vars() {
                let (a, b) = (
                    gf.get(v.as_tensor()).expect("full grad"),
                    gp.get(v.as_tensor()).expect("pruned grad"),
                );
                let scale = a
                    .abs()
                    .and_then(|e| e.max_all())
                    .and_then(|e| e.to_scalar::<f32>())
                    .expect("scale");
                let d = max_diff(a, b);
                assert!(
                    d <= 1e-5 * (1.0 + scale),
                    "{dilations:?}, H {history}: a gradient differs by {d} (scale {scale})"
                );
                compared += 1;
            }
            assert_eq!(compared, m.vars().len());
        }
    }

    /// The steps a causal convolution reads: dilated taps back from each
    /// output, none before the window, merged with the kept steps.
    #[test]
    fn read_steps_are_the_dilated_taps() {
        assert_eq!(read_steps(&[15], 3, 4, &[]), vec![7, 11, 15]);
        assert_eq!(read_steps(&[7, 11, 15], 3, 4, &[15]), vec![3, 7, 11, 15]);
        assert_eq!(read_steps(&[1, 3], 3, 2, &[]), vec![1, 3]);
        assert_eq!(read_steps(&[4], 3, 2, &[]), vec![0, 2, 4]);
        assert_eq!(read_steps(&[2], 2, 1, &[0]), vec![0, 1, 2]);
    }

    /// A convolution with weights drawn from a fixed seed.
    fn seeded_conv(c_in: usize, c_out: usize, k: usize, d: usize) -> CausalConv {
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        let conv = CausalConv::new(c_in, c_out, k, d, vb).expect("conv");
        byol_encoder::encoder::seeded_init(&varmap, 7).expect("init");
        conv
    }

    /// A deterministic input in [−1, 1) of the given shape.
    fn ramp(shape: (usize, usize, usize)) -> Tensor {
        let n = shape.0 * shape.1 * shape.2;
        let xs: Vec<f32> = (0..n)
            .map(|i| ((i * 37 % 101) as f32 / 50.0) - 1.0)
            .collect();
        Tensor::from_vec(xs, shape, &Device::Cpu).expect("input")
    }

    /// The shifted-views convolution equals candle's `conv1d` on the same
    /// weights with the causal (left) padding, for several dilations.
    #[test]
    fn causal_conv_matches_candle_conv1d() {
        let (b, t, c_in, c_out, k) = (3, 11, 5, 4, 3);
        for d in [1usize, 2, 4] {
            let conv = seeded_conv(c_in, c_out, k, d);
            let x = ramp((b, t, c_in));
            let ours = x
                .transpose(0, 1)
                .and_then(|x| x.contiguous())
                .map(|x| conv.forward(&x).expect("ours"))
                .and_then(|y| y.transpose(0, 1))
                .expect("ours");
            let reference = x
                .transpose(1, 2)
                .and_then(|x| x.pad_with_zeros(2, (k - 1) * d, 0))
                .and_then(|x| x.conv1d(&conv.weight, 0, 1, d, 1))
                .and_then(|y| y.broadcast_add(&conv.bias.reshape((1, c_out, 1))?))
                .and_then(|y| y.transpose(1, 2))
                .expect("reference");
            let diff = (ours - reference)
                .and_then(|e| e.abs())
                .and_then(|e| e.max_all())
                .and_then(|e| e.to_scalar::<f32>())
                .expect("diff");
            assert!(diff < 1e-5, "dilation {d}: max difference {diff}");
        }
    }

    /// The convolution op equals the composed candle ops it replaced —
    /// outputs and the gradients of input, weight and bias, value for
    /// value — on full and pruned steps (runs of rows and gathered rows),
    /// inputs that need a gradient and inputs that do not, batches of one
    /// and many, the first block's 178 input channels among them.
    #[test]
    fn causal_conv_op_equals_the_composed_ops() {
        let all: Vec<usize> = (0..16).collect();
        let odd: Vec<usize> = (1..16).step_by(2).collect();
        // (batch, C_in, C_out, k, d, input steps, output steps)
        type Case<'a> = (usize, usize, usize, usize, usize, &'a [usize], &'a [usize]);
        let cases: [Case; 7] = [
            (1, 5, 4, 3, 1, &all, &all),
            (3, 5, 4, 3, 1, &all, &odd),
            (128, 178, 64, 3, 1, &all, &all),
            (128, 64, 64, 3, 1, &all, &odd),
            (4, 6, 5, 3, 2, &odd, &[3, 7, 11, 15]),
            (2, 7, 7, 3, 4, &[3, 7, 11, 15], &[15]),
            (3, 6, 4, 1, 1, &all, &odd),
        ];
        for (b, c_in, c_out, k, d, have, out) in cases {
            let conv = seeded_conv(c_in, c_out, k, d);
            let x = ramp((have.len(), b, c_in));
            let r = ramp((out.len(), b, c_out));
            for track in [false, true] {
                let xv = Var::from_tensor(&x).expect("var");
                let xin = if track {
                    xv.as_tensor().clone()
                } else {
                    x.clone()
                };
                let run = |y: Tensor| {
                    let loss = (y.relu().expect("relu") * &r)
                        .and_then(|l| l.sum_all())
                        .expect("loss");
                    let g = loss.backward().expect("backward");
                    let get = |t: &Tensor| -> Option<Vec<f32>> {
                        g.get(t)
                            .map(|g| g.flatten_all().and_then(|g| g.to_vec1()).expect("grad"))
                    };
                    let y = y.flatten_all().and_then(|y| y.to_vec1::<f32>()).expect("y");
                    (y, get(&xin), get(&conv.weight), get(&conv.bias))
                };
                let ours = run(conv.forward_at(&xin, have, out).expect("op"));
                let reference = run(conv.forward_at_composed(&xin, have, out).expect("composed"));
                let case = format!(
                    "b {b}, {c_in} → {c_out}, k {k}, d {d}, {} → {} steps, input tracked {track}",
                    have.len(),
                    out.len()
                );
                assert_eq!(ours.0, reference.0, "output, {case}");
                assert_eq!(ours.1.is_some(), track, "input gradient present, {case}");
                assert_eq!(ours.1, reference.1, "input gradient, {case}");
                assert_eq!(ours.2, reference.2, "weight gradient, {case}");
                assert_eq!(ours.3, reference.3, "bias gradient, {case}");
            }
        }
    }

    /// Autograd through the shifted-views convolution matches central
    /// finite differences for every weight. (Candle 0.11.1's own `conv1d`
    /// backward did not: on a case of this size its weight gradient was off by
    /// up to 6.5 at dilation 1 and 11.6 at dilation 2 against entries of
    /// size ≈ 15, which is why the TCN no longer uses it.)
    #[test]
    fn causal_conv_weight_gradient_matches_finite_differences() {
        let dev = Device::Cpu;
        let (b, t, c_in, c_out, k) = (2, 9, 3, 2, 3);
        for d in [1usize, 2, 4] {
            let conv = seeded_conv(c_in, c_out, k, d);
            let x = ramp((t, b, c_in));
            let objective = |c: &CausalConv| -> Tensor {
                c.forward(&x)
                    .and_then(|y| Ok(y.sqr()?.sum_all()?))
                    .expect("forward")
            };
            let grads = objective(&conv).backward().expect("backward");
            let g: Vec<f32> = grads
                .get(&conv.weight)
                .expect("weight gradient")
                .flatten_all()
                .and_then(|g| g.to_vec1())
                .expect("to vec");
            let w0: Vec<f32> = conv
                .weight
                .flatten_all()
                .and_then(|w| w.to_vec1())
                .expect("weights");
            for i in 0..w0.len() {
                let at = |delta: f32| {
                    let mut w = w0.clone();
                    w[i] += delta;
                    let shifted = CausalConv {
                        weight: Tensor::from_vec(w, (c_out, c_in, k), &dev).expect("w"),
                        ..conv.clone()
                    };
                    objective(&shifted).to_scalar::<f32>().expect("scalar") as f64
                };
                let fd = (at(1e-2) - at(-1e-2)) / 2e-2;
                assert!(
                    (fd - g[i] as f64).abs() < 1e-2 * (1.0 + fd.abs()),
                    "dilation {d}, weight {i}: autograd {} vs finite difference {fd}",
                    g[i]
                );
            }
        }
    }
}
