//! The causal convolution as one candle op with its own backward.
//!
//! Composed of candle ops ([`crate::tcn`]'s convolution before this op),
//! a convolution over time-major `[T, B, C]` rows was, per tap, a padded
//! copy of the input, a shifted view, a matrix product and a broadcast add
//! of the bias; its backward, per tap, a product for the weight, one for
//! the input, a zero tensor of the padded input's size with the view's
//! gradient pasted in, an add of that into the input's gradient, and a
//! strided sum of the output gradient for the bias. At the student's sizes
//! those copies, adds and sums cost about as much as the products (a
//! profile of one training step put the GEMM kernel at 43 % of it).
//!
//! Here the forward accumulates every tap's product into one output that
//! starts as the bias, and the backward writes each tap's input gradient
//! straight into one buffer and sums the bias gradient row by row. The
//! products are the same gemm calls candle made — same operands, strides
//! and depth — and every sum is taken in the same order, so outputs and
//! gradients equal the composed ops' (the tests compare them), and the
//! gradient of an input that needs none (the network's input windows) is
//! not computed.

use candle_core::{CpuStorage, CustomOp3, Layout, Shape, Storage, Tensor};
use gemm::Parallelism;

/// The causal convolution `y[o] = b + Σ_j W[:, :, j] · x[step(o) − (k−1−j)·d]`
/// between the steps `have` of an input `[|have|, B, C_in]` and the steps
/// `out` of its output `[|out|, B, C_out]`, zero for steps before the
/// first; as a candle op on `(x, weight [C_out, C_in, k], bias [C_out])`.
pub(crate) struct CausalConvOp {
    /// `rows[j][o]`: the row of tap `j` for output `o` in the input with
    /// `pad` zero steps in front (a row `< pad` is one of those zeros).
    rows: Vec<Vec<usize>>,
    /// Zero steps in front of the input, `(k − 1)·d`.
    pad: usize,
    /// Steps of the input.
    have: usize,
    /// Sequences per step.
    batch: usize,
    /// Whether the forward reads each tap's weights from a contiguous copy
    /// `[C_in, C_out]` (as the composed ops did for an input that needs no
    /// gradient) rather than in place from the weight: gemm takes another
    /// path for some layouts, and the products are to be the same calls.
    copy_weights: bool,
}

/// Where a tap reads: one run of consecutive padded rows, or rows gathered.
enum Source {
    Run(usize),
    Gather,
}

impl CausalConvOp {
    /// The op for inputs at the steps `have` and outputs at the steps `out`
    /// (both ascending; `have` holds every step ≥ 0 an output reads), `k`
    /// taps `d` steps apart, over `batch` sequences; errors name a step an
    /// output reads that the input lacks.
    pub(crate) fn new(
        have: &[usize],
        out: &[usize],
        k: usize,
        d: usize,
        batch: usize,
        copy_weights: bool,
    ) -> crate::error::Result<Self> {
        let pad = (k - 1) * d;
        let rows = (0..k)
            .map(|j| {
                let back = (k - 1 - j) * d;
                out.iter()
                    .map(|&t| crate::tcn::padded_row(have, pad, t as isize - back as isize))
                    .collect::<crate::error::Result<Vec<_>>>()
            })
            .collect::<crate::error::Result<Vec<_>>>()?;
        Ok(Self {
            rows,
            pad,
            have: have.len(),
            batch,
            copy_weights,
        })
    }

    fn source(&self, j: usize) -> Source {
        let r = &self.rows[j];
        let first = r.first().copied().unwrap_or(0);
        if r.iter().enumerate().all(|(i, &v)| v == first + i) {
            Source::Run(first)
        } else {
            Source::Gather
        }
    }

    /// Whether some tap reads one of the zero steps in front.
    fn reads_padding(&self) -> bool {
        self.rows.iter().flatten().any(|&r| r < self.pad)
    }

    /// The input with its `pad` zero steps in front, as the composed ops
    /// built it (borrowed when no tap reads the padding).
    fn padded<'a>(&self, x: &'a [f32], c_in: usize) -> std::borrow::Cow<'a, [f32]> {
        if self.pad == 0 || !self.reads_padding() {
            return std::borrow::Cow::Borrowed(x);
        }
        let row = self.batch * c_in;
        let mut xp = vec![0f32; self.pad * row + x.len()];
        xp[self.pad * row..].copy_from_slice(x);
        std::borrow::Cow::Owned(xp)
    }

    /// Tap `j`'s view of the padded input `xp` (rows of `B·C_in`), as the
    /// composed ops' matrix product read it: a slice for a run (offset by
    /// `shift` rows when `xp` is the unpadded input), else a gathered copy.
    fn view<'a>(
        &self,
        j: usize,
        xp: &'a [f32],
        shift: usize,
        c_in: usize,
    ) -> std::borrow::Cow<'a, [f32]> {
        let row = self.batch * c_in;
        let n = self.rows[j].len();
        match self.source(j) {
            Source::Run(first) => {
                let s = (first - shift) * row;
                std::borrow::Cow::Borrowed(&xp[s..s + n * row])
            }
            Source::Gather => {
                let mut v = vec![0f32; n * row];
                for (o, &r) in self.rows[j].iter().enumerate() {
                    if r >= shift {
                        v[o * row..(o + 1) * row]
                            .copy_from_slice(&xp[(r - shift) * row..(r - shift + 1) * row]);
                    }
                }
                std::borrow::Cow::Owned(v)
            }
        }
    }
}

/// The threads gemm may split one product over: candle's own choice for
/// its CPU matmul (so the products are candle's calls).
fn parallelism() -> Parallelism {
    match candle_core::utils::get_num_threads() {
        n if n > 1 => Parallelism::Rayon(n),
        _ => Parallelism::None,
    }
}

/// One matrix of a product: its elements and their row and column strides.
#[derive(Clone, Copy)]
struct Mat<'a> {
    data: &'a [f32],
    rs: usize,
    cs: usize,
}

impl Mat<'_> {
    /// Checks that an `r × c` matrix of these strides lies inside `data`.
    fn fits(&self, r: usize, c: usize) -> bool {
        r == 0 || c == 0 || (r - 1) * self.rs + (c - 1) * self.cs < self.data.len()
    }
}

/// `dst (+)= lhs · rhs` for `lhs` `m × k` and `rhs` `k × n`, `dst` `m × n`
/// contiguous (row stride `n`), through gemm as candle calls it; `add`
/// keeps what `dst` holds and adds the product to it.
fn product(m: usize, n: usize, k: usize, dst: &mut [f32], add: bool, lhs: Mat<'_>, rhs: Mat<'_>) {
    assert!(
        dst.len() >= m * n && lhs.fits(m, k) && rhs.fits(k, n),
        "causal conv: product operands out of bounds"
    );
    if m == 0 || n == 0 {
        return;
    }
    // SAFETY: the assertion above keeps every element gemm reads or writes
    // (`m × n` of `dst` at row stride `n`, `m × k` of `lhs` and `k × n` of
    // `rhs` at their strides) inside its slice, and `dst`, borrowed
    // mutably, aliases neither input. (gemm's entry point takes raw
    // pointers and strides, hence unsafe.)
    #[allow(unsafe_code)]
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            add,
            lhs.data.as_ptr(),
            lhs.cs as isize,
            lhs.rs as isize,
            rhs.data.as_ptr(),
            rhs.cs as isize,
            rhs.rs as isize,
            if add { 1.0 } else { 0.0 },
            1.0,
            false,
            false,
            false,
            parallelism(),
        );
    }
}

fn msg(m: impl std::fmt::Display) -> candle_core::Error {
    candle_core::Error::Msg(format!("causal conv: {m}"))
}

/// The contiguous f32 elements of a CPU storage under `layout`.
fn f32s<'a>(s: &'a CpuStorage, layout: &Layout, what: &str) -> candle_core::Result<&'a [f32]> {
    let CpuStorage::F32(v) = s else {
        return Err(msg(format!("{what} must be f32")));
    };
    let (a, b) = layout
        .contiguous_offsets()
        .ok_or_else(|| msg(format!("{what} must be contiguous")))?;
    Ok(&v[a..b])
}

/// The contiguous f32 elements of a tensor's storage (`t` contiguous).
fn elements<'a>(s: &'a Storage, l: &Layout, what: &str) -> candle_core::Result<&'a [f32]> {
    match s {
        Storage::Cpu(c) => f32s(c, l, what),
        _ => Err(msg(format!("{what} must be on the CPU"))),
    }
}

impl CustomOp3 for CausalConvOp {
    fn name(&self) -> &'static str {
        "causal-conv"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (t, b, c_in) = l1.shape().dims3()?;
        let (c_out, wc_in, k) = l2.shape().dims3()?;
        if t != self.have || b != self.batch || wc_in != c_in || k != self.rows.len() {
            return Err(msg(format!(
                "input {:?} and weight {:?} do not fit a convolution of {} taps over {} steps of {} sequences",
                l1.shape(),
                l2.shape(),
                self.rows.len(),
                self.have,
                self.batch
            )));
        }
        let x = f32s(s1, l1, "the input")?;
        let w = f32s(s2, l2, "the weight")?;
        let bias = f32s(s3, l3, "the bias")?;
        if bias.len() != c_out {
            return Err(msg(format!("bias of {} for {c_out} channels", bias.len())));
        }
        let n_out = self.rows[0].len();
        let m = n_out * b;
        let mut y: Vec<f32> = bias.iter().copied().cycle().take(m * c_out).collect();
        let xp = self.padded(x, c_in);
        let shift = if xp.len() == x.len() { self.pad } else { 0 };
        let mut copy = Vec::new();
        for j in 0..k {
            let view = self.view(j, &xp, shift, c_in);
            // W[:, :, j]ᵀ, `[C_in, C_out]`, in place or copied.
            let wj = if self.copy_weights {
                copy.clear();
                copy.extend(
                    (0..c_in)
                        .flat_map(|ci| (0..c_out).map(move |co| (ci, co)))
                        .map(|(ci, co)| w[(co * c_in + ci) * k + j]),
                );
                Mat {
                    data: &copy,
                    rs: c_out,
                    cs: 1,
                }
            } else {
                Mat {
                    data: &w[j..],
                    rs: k,
                    cs: c_in * k,
                }
            };
            let lhs = Mat {
                data: &view,
                rs: c_in,
                cs: 1,
            };
            product(m, c_out, c_in, &mut y, true, lhs, wj);
        }
        Ok((CpuStorage::F32(y), Shape::from((n_out, b, c_out))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        bias: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (_, b, c_in) = x.dims3()?;
        let (c_out, _, k) = w.dims3()?;
        let (grad, x, w) = (grad.contiguous()?, x.contiguous()?, w.contiguous()?);
        let (gs, gl) = grad.storage_and_layout();
        let g = elements(&gs, gl, "the output gradient")?;
        let m = self.rows[0].len() * b;
        let gm = Mat {
            data: g,
            rs: c_out,
            cs: 1,
        };
        // The bias: the output gradient summed over its rows in order, as
        // candle's sum over the broadcast dimension adds them.
        let db = bias.track_op().then(|| {
            let mut db = vec![0f32; c_out];
            for row in g.chunks_exact(c_out) {
                for (a, v) in db.iter_mut().zip(row) {
                    *a += v;
                }
            }
            db
        });
        let dw = if w.track_op() {
            let (xs, xl) = x.storage_and_layout();
            let xv = elements(&xs, xl, "the input")?;
            let xp = self.padded(xv, c_in);
            let shift = if xp.len() == xv.len() { self.pad } else { 0 };
            let mut dw = vec![0f32; c_out * c_in * k];
            let mut tap = vec![0f32; c_in * c_out];
            for j in 0..k {
                let view = self.view(j, &xp, shift, c_in);
                // viewᵀ · grad, `[C_in, C_out]`, as candle's matmul backward.
                let lhs = Mat {
                    data: &view,
                    rs: 1,
                    cs: c_in,
                };
                product(c_in, c_out, m, &mut tap, false, lhs, gm);
                for ci in 0..c_in {
                    for co in 0..c_out {
                        dw[(co * c_in + ci) * k + j] = tap[ci * c_out + co];
                    }
                }
            }
            Some(dw)
        } else {
            None
        };
        let dx = if x.track_op() {
            let (ws, wl) = w.storage_and_layout();
            let wv = elements(&ws, wl, "the weight")?;
            let row = b * c_in;
            let mut dxp = vec![0f32; (self.pad + self.have) * row];
            let mut tap = Vec::new();
            // Candle's backward visited the composed ops' taps in order.
            for j in 0..k {
                // grad · W[:, :, j], `[M, C_in]`.
                let wj = Mat {
                    data: &wv[j..],
                    rs: c_in * k,
                    cs: k,
                };
                match self.source(j) {
                    Source::Run(first) => {
                        let dst = &mut dxp[first * row..(first * row + m * c_in)];
                        product(m, c_in, c_out, dst, true, gm, wj);
                    }
                    Source::Gather => {
                        tap.resize(m * c_in, 0.0);
                        product(m, c_in, c_out, &mut tap, false, gm, wj);
                        for (o, &r) in self.rows[j].iter().enumerate() {
                            let src = &tap[o * row..(o + 1) * row];
                            for (a, v) in dxp[r * row..(r + 1) * row].iter_mut().zip(src) {
                                *a += v;
                            }
                        }
                    }
                }
            }
            dxp.drain(..self.pad * row);
            Some(dxp)
        } else {
            None
        };
        let dev = x.device();
        Ok((
            dx.map(|v| Tensor::from_vec(v, x.shape(), dev))
                .transpose()?,
            dw.map(|v| Tensor::from_vec(v, w.shape(), dev))
                .transpose()?,
            db.map(|v| Tensor::from_vec(v, bias.shape(), dev))
                .transpose()?,
        ))
    }
}
