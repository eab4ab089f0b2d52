//! Convolutions as im2col + GEMM on channels-last (NHWC) tensors.
//!
//! candle 0.11's CPU `conv2d` works on NCHW and its backward pass runs a
//! transposed convolution and a convolution with the batch as channels,
//! which measured ~340 images/s forward+backward for a small CNN on this
//! 2-core machine. Here a convolution is an explicit [`Im2Col`] custom op
//! (a plain gather, parallel over images, with a scatter-add backward)
//! followed by a [`candle_nn::Linear`] over the patch rows, so the heavy
//! work — forward and backward — is candle's GEMM, and activations stay in
//! NHWC, `[N·H·W, C]` as a matrix, with no layout copies between layers.

use candle_core::{CpuStorage, CustomOp1, Layout, Module, Shape, Tensor};
use candle_nn::{Linear, VarBuilder};
use rayon::prelude::*;

/// Geometry of a square convolution over an NHWC tensor.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvGeometry {
    /// Batch size.
    pub n: usize,
    /// Input height.
    pub h: usize,
    /// Input width.
    pub w: usize,
    /// Input channels.
    pub c: usize,
    /// Kernel side.
    pub k: usize,
    /// Stride.
    pub stride: usize,
    /// Zero padding on each side.
    pub pad: usize,
}

impl ConvGeometry {
    /// Output height.
    pub fn out_h(&self) -> usize {
        (self.h + 2 * self.pad - self.k) / self.stride + 1
    }
    /// Output width.
    pub fn out_w(&self) -> usize {
        (self.w + 2 * self.pad - self.k) / self.stride + 1
    }
    /// Floats in one patch row (`k·k·c`).
    pub fn patch_len(&self) -> usize {
        self.k * self.k * self.c
    }
}

/// Gathers the `k×k×c` patch of every output position of an NHWC tensor
/// into a row: `[N, H, W, C]` → `[N·OH·OW, k·k·C]` (patch order ky, kx, c;
/// zero outside the image). Its backward is the scatter-add [`Col2Im`].
#[derive(Clone, Copy, Debug)]
pub struct Im2Col(pub ConvGeometry);

/// The adjoint of [`Im2Col`]: sums patch rows back onto the NHWC image.
#[derive(Clone, Copy, Debug)]
pub struct Col2Im(pub ConvGeometry);

fn contiguous<'a>(
    storage: &'a CpuStorage,
    layout: &Layout,
    name: &str,
) -> candle_core::Result<&'a [f32]> {
    let data = storage.as_slice::<f32>()?;
    match layout.contiguous_offsets() {
        Some((a, b)) => Ok(&data[a..b]),
        None => candle_core::bail!("{name}: input must be contiguous"),
    }
}

/// The [`Im2Col`] gather of one image: `img` is `[H, W, C]` of `g`, `dst`
/// (`OH·OW·k·k·C` floats, zeroed by the caller) receives its patch rows.
pub(crate) fn im2col_image(g: &ConvGeometry, img: &[f32], dst: &mut [f32]) {
    let (ow, pl) = (g.out_w(), g.patch_len());
    let (k, c, pad) = (g.k as isize, g.c, g.pad as isize);
    for oy in 0..g.out_h() {
        for ox in 0..ow {
            let row = &mut dst[(oy * ow + ox) * pl..(oy * ow + ox + 1) * pl];
            // The kernel's columns inside the image, [kx0, kx1): their
            // pixels are adjacent in both the image row and the patch row,
            // so each kernel row is one copy of (kx1 − kx0)·c floats.
            let x0 = (ox * g.stride) as isize - pad;
            let kx0 = (-x0).clamp(0, k);
            let kx1 = (g.w as isize - x0).clamp(kx0, k);
            if kx0 == kx1 {
                continue;
            }
            let len = (kx1 - kx0) as usize * c;
            for ky in 0..g.k {
                let iy = (oy * g.stride + ky) as isize - pad;
                if iy < 0 || iy >= g.h as isize {
                    continue;
                }
                let src = (iy as usize * g.w + (x0 + kx0) as usize) * c;
                let d = (ky * g.k + kx0 as usize) * c;
                row[d..d + len].copy_from_slice(&img[src..src + len]);
            }
        }
    }
}

impl CustomOp1 for Im2Col {
    fn name(&self) -> &'static str {
        "im2col-nhwc"
    }

    fn cpu_fwd(
        &self,
        storage: &CpuStorage,
        layout: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let g = self.0;
        let x = contiguous(storage, layout, self.name())?;
        if x.len() != g.n * g.h * g.w * g.c {
            candle_core::bail!(
                "im2col: input has {} floats, geometry {:?} needs {}",
                x.len(),
                g,
                g.n * g.h * g.w * g.c
            );
        }
        let (oh, ow, pl) = (g.out_h(), g.out_w(), g.patch_len());
        let per_image = oh * ow * pl;
        let mut out = vec![0f32; g.n * per_image];
        let image = g.h * g.w * g.c;
        out.par_chunks_mut(per_image)
            .enumerate()
            .for_each(|(n, dst)| im2col_image(&g, &x[n * image..(n + 1) * image], dst));
        Ok((CpuStorage::F32(out), Shape::from((g.n * oh * ow, pl))))
    }

    fn bwd(
        &self,
        _arg: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> candle_core::Result<Option<Tensor>> {
        Ok(Some(
            grad_res.contiguous()?.apply_op1_no_bwd(&Col2Im(self.0))?,
        ))
    }
}

impl CustomOp1 for Col2Im {
    fn name(&self) -> &'static str {
        "col2im-nhwc"
    }

    fn cpu_fwd(
        &self,
        storage: &CpuStorage,
        layout: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let g = self.0;
        let cols = contiguous(storage, layout, self.name())?;
        let (oh, ow, pl) = (g.out_h(), g.out_w(), g.patch_len());
        if cols.len() != g.n * oh * ow * pl {
            candle_core::bail!(
                "col2im: input has {} floats, geometry {:?} needs {}",
                cols.len(),
                g,
                g.n * oh * ow * pl
            );
        }
        let per_image = g.h * g.w * g.c;
        let mut out = vec![0f32; g.n * per_image];
        out.par_chunks_mut(per_image)
            .enumerate()
            .for_each(|(n, img)| {
                let src_img = &cols[n * oh * ow * pl..(n + 1) * oh * ow * pl];
                for oy in 0..oh {
                    for ox in 0..ow {
                        let row = &src_img[(oy * ow + ox) * pl..(oy * ow + ox + 1) * pl];
                        for ky in 0..g.k {
                            let iy = (oy * g.stride + ky) as isize - g.pad as isize;
                            if iy < 0 || iy >= g.h as isize {
                                continue;
                            }
                            for kx in 0..g.k {
                                let ix = (ox * g.stride + kx) as isize - g.pad as isize;
                                if ix < 0 || ix >= g.w as isize {
                                    continue;
                                }
                                let dst = (iy as usize * g.w + ix as usize) * g.c;
                                let s = (ky * g.k + kx) * g.c;
                                for (o, v) in img[dst..dst + g.c].iter_mut().zip(&row[s..s + g.c]) {
                                    *o += v;
                                }
                            }
                        }
                    }
                }
            });
        Ok((CpuStorage::F32(out), Shape::from((g.n, g.h, g.w, g.c))))
    }
}

/// A square convolution with bias on NHWC tensors: [`Im2Col`] then a
/// linear layer with weight `[c_out, k·k·c_in]` (names `weight`, `bias`).
#[derive(Clone, Debug)]
pub struct ConvNhwc {
    linear: Linear,
    /// Input channels.
    pub c_in: usize,
    /// Output channels.
    pub c_out: usize,
    /// Kernel side.
    pub k: usize,
    /// Stride.
    pub stride: usize,
}

impl ConvNhwc {
    /// A `k×k` convolution `c_in → c_out` with the given stride and "same"
    /// padding `k / 2`, weights from `vb` (Kaiming-normal initialisation).
    pub fn new(
        c_in: usize,
        c_out: usize,
        k: usize,
        stride: usize,
        vb: VarBuilder,
    ) -> candle_core::Result<Self> {
        let linear = candle_nn::linear(k * k * c_in, c_out, vb)?;
        Ok(Self {
            linear,
            c_in,
            c_out,
            k,
            stride,
        })
    }

    /// The linear layer over the patch rows (weight `[c_out, k·k·c_in]`).
    pub fn linear(&self) -> &Linear {
        &self.linear
    }

    /// Applies the convolution to `x` of shape `[N, H, W, c_in]`, giving
    /// `[N, OH, OW, c_out]`.
    pub fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let (n, h, w, c) = x.dims4()?;
        if c != self.c_in {
            candle_core::bail!(
                "conv: input has {c} channels, the layer expects {}",
                self.c_in
            );
        }
        let g = ConvGeometry {
            n,
            h,
            w,
            c,
            k: self.k,
            stride: self.stride,
            pad: self.k / 2,
        };
        let rows = if self.k == 1 && self.stride == 1 {
            x.reshape((n * h * w, c))?
        } else {
            x.contiguous()?.apply_op1(Im2Col(g))?
        };
        self.linear
            .forward(&rows)?
            .reshape((n, g.out_h(), g.out_w(), self.c_out))
    }
}

/// Nearest-neighbour ×2 upsampling of an NHWC tensor (a broadcast, whose
/// backward candle sums).
pub fn upsample2x(x: &Tensor) -> candle_core::Result<Tensor> {
    let (n, h, w, c) = x.dims4()?;
    x.reshape((n, h, 1, w, 1, c))?
        .broadcast_as((n, h, 2, w, 2, c))?
        .reshape((n, 2 * h, 2 * w, c))
}
