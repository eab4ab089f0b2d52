//! The encoder's inference path: one image per thread, no graph.
//!
//! [`GateEncoder::forward`] runs each layer over the whole batch as candle
//! ops: every convolution is one large GEMM split across the threads, and
//! every bias add and ReLU is a pass over the batch in memory. At the
//! student's batch sizes (64 images of 64 × 64) that is bound by
//! synchronisation and memory traffic, not arithmetic: twice the channels
//! (four times the multiply-adds) cost only 1.7 × the time, and a profile
//! put the GEMM microkernel at under a fifth of it. Here the batch is
//! split over rayon's threads instead, and each thread runs whole images
//! through the network: im2col of one image (in cache), one
//! single-threaded GEMM per layer (the `gemm` crate candle itself calls),
//! bias and ReLU in the same pass over the output.
//!
//! The arithmetic is the graph's: the same standardisation (as candle
//! ops), the same GEMM kernels with the depth summed in the same blocks
//! as gemm sums candle's product over the whole batch (its dot-product
//! kernel for tiny products, blocks of 512 for small ones, ⌈k / 512⌉
//! equal blocks otherwise), bias added after the product, the same
//! pooling. The results are the graph's
//! to the bit for any batch size wherever gemm blocks as assumed (x86 CPUs
//! with a 32 KiB 8-way L1, this project's machines; the tests check it),
//! equal to float rounding elsewhere, and — one image per thread — do not
//! depend on the thread count.

use candle_core::Tensor;
use gemm::Parallelism;
use rayon::prelude::*;

use crate::conv::{ConvGeometry, ConvNhwc, im2col_image};
use crate::encoder::{GateEncoder, HEAD_CHANNELS, HeadOutputs, LEVELS};
use crate::error::Result;

/// The largest block of the GEMM's depth summed in one pass (gemm's
/// default block on x86 CPUs with a 32 KiB 8-way L1).
const MAX_DEPTH_BLOCK: usize = 512;

/// One convolution's weights as plain rows: `w` as stored, `[c_out,
/// k·k·c_in]` (what gemm's dot-product kernel reads, as from candle), and
/// `wt` its transpose, `[k·k·c_in, c_out]`, with which gemm takes its
/// general (packed) path whatever the size of one image's product.
struct ConvPlan {
    w: Vec<f32>,
    wt: Vec<f32>,
    bias: Vec<f32>,
    c_in: usize,
    c_out: usize,
    k: usize,
    stride: usize,
}

impl ConvPlan {
    fn new(conv: &ConvNhwc) -> Result<Self> {
        let lin = conv.linear();
        let w = lin.weight().flatten_all()?.to_vec1::<f32>()?;
        let kk = conv.k * conv.k * conv.c_in;
        let mut wt = vec![0f32; w.len()];
        for o in 0..conv.c_out {
            for i in 0..kk {
                wt[i * conv.c_out + o] = w[o * kk + i];
            }
        }
        let bias = match lin.bias() {
            Some(b) => b.to_vec1::<f32>()?,
            None => vec![0.0; conv.c_out],
        };
        Ok(Self {
            w,
            wt,
            bias,
            c_in: conv.c_in,
            c_out: conv.c_out,
            k: conv.k,
            stride: conv.stride,
        })
    }

    /// `x` is one image `[h, w, c_in]`; returns `[oh, ow, c_out]` in `out`
    /// and the output side lengths. `cols` is scratch for the patch rows.
    /// `batch` is the number of images of the graph's forward pass whose
    /// rounding this reproduces (see [`ConvPlan::product`]).
    fn run(
        &self,
        x: &[f32],
        (h, w): (usize, usize),
        relu: bool,
        batch: usize,
        s: &mut Vec<f32>,
        out: &mut Vec<f32>,
    ) -> (usize, usize) {
        let g = ConvGeometry {
            n: 1,
            h,
            w,
            c: self.c_in,
            k: self.k,
            stride: self.stride,
            pad: self.k / 2,
        };
        let (oh, ow, kk) = (g.out_h(), g.out_w(), g.patch_len());
        let m = oh * ow;
        let lhs: &[f32] = if self.k == 1 && self.stride == 1 {
            x
        } else {
            s.clear();
            s.resize(m * kk, 0.0);
            im2col_image(&g, x, s);
            s
        };
        out.clear();
        out.resize(m * self.c_out, 0.0);
        self.product(lhs, m, kk, batch * m, out);
        for row in out.chunks_exact_mut(self.c_out) {
            for (v, b) in row.iter_mut().zip(&self.bias) {
                *v += b;
                if relu {
                    *v = v.max(0.0);
                }
            }
        }
        (oh, ow)
    }

    /// `out = lhs · wᵀ` for one image's `m` patch rows of depth `kk`,
    /// summed as gemm 0.19 sums candle's product of all `rows` patch rows
    /// of the batch, so that the result is the graph's to the bit:
    /// - `rows · c_out ≤ 256`: gemm's dot-product kernel, fed (like candle)
    ///   the weight's own rows;
    /// - `rows ≤ 64` and `c_out ≤ 64`: depth blocks of 512, then the rest;
    /// - otherwise `⌈kk / 512⌉` equal depth blocks (gemm's cache blocking
    ///   on x86 CPUs with a 32 KiB 8-way L1: blocks of at most 512).
    ///
    /// Each block is one gemm call too small for gemm to split again.
    fn product(&self, lhs: &[f32], m: usize, kk: usize, rows: usize, out: &mut [f32]) {
        debug_assert_eq!(lhs.len(), m * kk);
        debug_assert_eq!(out.len(), m * self.c_out);
        let n = self.c_out;
        if rows * n <= 256 {
            // SAFETY: `out` holds m × n floats (row stride n), `lhs` m × kk
            // (row stride kk), `w` n × kk (row stride kk, read as its
            // transpose); gemm reads and writes only inside them, and `out`
            // aliases neither input. (gemm's entry point takes raw
            // pointers and strides, hence unsafe.)
            #[allow(unsafe_code)]
            unsafe {
                gemm::gemm(
                    m,
                    n,
                    kk,
                    out.as_mut_ptr(),
                    1,
                    n as isize,
                    false,
                    lhs.as_ptr(),
                    1,
                    kk as isize,
                    self.w.as_ptr(),
                    kk as isize,
                    1,
                    0.0,
                    1.0,
                    false,
                    false,
                    false,
                    Parallelism::None,
                );
            }
            return;
        }
        let depth = if rows <= 64 && n <= 64 {
            MAX_DEPTH_BLOCK.min(kk)
        } else {
            kk.div_ceil(kk.div_ceil(MAX_DEPTH_BLOCK))
        };
        for start in (0..kk).step_by(depth) {
            let len = depth.min(kk - start);
            // SAFETY: as above, with `wt` kk × n (row stride n); the block
            // [start, start + len) of the depth lies inside both inputs.
            #[allow(unsafe_code)]
            unsafe {
                gemm::gemm(
                    m,
                    n,
                    len,
                    out.as_mut_ptr(),
                    1,
                    n as isize,
                    start > 0,
                    lhs.as_ptr().add(start),
                    1,
                    kk as isize,
                    self.wt.as_ptr().add(start * n),
                    1,
                    n as isize,
                    1.0,
                    1.0,
                    false,
                    false,
                    false,
                    Parallelism::None,
                );
            }
        }
    }
}

/// The whole network's weights, read once per call from the live
/// variables (so an encoder being trained is always embedded with its
/// current weights).
pub(crate) struct NetPlan {
    backbone: Vec<ConvPlan>,
    lateral: [ConvPlan; 3],
    neck: [ConvPlan; 2],
    neck_more: [Vec<ConvPlan>; 2],
    head: [ConvPlan; 3],
    size: usize,
    /// Which top-down paths the neck has.
    joins: crate::Neck,
}

/// Per-thread buffers, reused from image to image.
#[derive(Default)]
struct Scratch {
    cols: Vec<f32>,
    feats: [Vec<f32>; 5],
    head: Vec<f32>,
    n5: Vec<f32>,
    n5_relu: Vec<f32>,
    n4: Vec<f32>,
    n3: Vec<f32>,
    sum: Vec<f32>,
}

/// `dst[y, x, :] += src[y / 2, x / 2, :]` for `dst` of side `2·side`.
fn add_upsampled(dst: &mut [f32], src: &[f32], side: usize, c: usize) {
    for y in 0..2 * side {
        for x in 0..2 * side {
            let s = ((y / 2) * side + x / 2) * c;
            let d = (y * 2 * side + x) * c;
            for (o, v) in dst[d..d + c].iter_mut().zip(&src[s..s + c]) {
                *o += v;
            }
        }
    }
}

impl NetPlan {
    /// Reads the weights of `net`.
    pub(crate) fn new(net: &GateEncoder) -> Result<Self> {
        let plan = |c: &ConvNhwc| ConvPlan::new(c);
        let parts = net.parts();
        Ok(Self {
            backbone: parts.0.iter().map(plan).collect::<Result<_>>()?,
            lateral: [plan(&parts.1[0])?, plan(&parts.1[1])?, plan(&parts.1[2])?],
            neck: [plan(&parts.2[0])?, plan(&parts.2[1])?],
            neck_more: [
                net.neck_more()[0].iter().map(plan).collect::<Result<_>>()?,
                net.neck_more()[1].iter().map(plan).collect::<Result<_>>()?,
            ],
            head: [plan(&parts.3[0])?, plan(&parts.3[1])?, plan(&parts.3[2])?],
            size: net.config().image_size,
            joins: net.config().neck,
        })
    }

    /// One standardised image `[S, S, 3]` → the three head outputs,
    /// appended to `heads`, rounded as in a graph pass over `batch` images.
    fn image(&self, x: &[f32], batch: usize, s: &mut Scratch, heads: &mut [Vec<f32>; LEVELS]) {
        let mut side = self.size;
        let mut sides = [0usize; 5];
        for (i, conv) in self.backbone.iter().enumerate() {
            let (done, rest) = s.feats.split_at_mut(i);
            let input: &[f32] = if i == 0 { x } else { &done[i - 1] };
            side = conv
                .run(input, (side, side), true, batch, &mut s.cols, &mut rest[0])
                .0;
            sides[i] = side;
        }
        let c = self.lateral[0].c_out;
        // N5 = 1×1(C5).
        let (s5, s4, s3) = (sides[4], sides[3], sides[2]);
        self.lateral[2].run(&s.feats[4], (s5, s5), false, batch, &mut s.cols, &mut s.n5);
        // N4 = 3×3(1×1(C4) + up(N5)), ReLU (`+ up(N5)` only for
        // `Neck::TopDown`).
        self.lateral[1].run(&s.feats[3], (s4, s4), false, batch, &mut s.cols, &mut s.sum);
        if self.joins.from_stride_32() {
            add_upsampled(&mut s.sum, &s.n5, s5, c);
        }
        self.neck[1].run(&s.sum, (s4, s4), true, batch, &mut s.cols, &mut s.n4);
        for conv in &self.neck_more[1] {
            conv.run(&s.n4, (s4, s4), true, batch, &mut s.cols, &mut s.sum);
            std::mem::swap(&mut s.n4, &mut s.sum);
        }
        // N3 = 3×3(1×1(C3) + up(N4)), ReLU (without `+ up(N4)` for
        // `Neck::Lateral`).
        self.lateral[0].run(&s.feats[2], (s3, s3), false, batch, &mut s.cols, &mut s.sum);
        if self.joins.from_stride_16() {
            add_upsampled(&mut s.sum, &s.n4, s4, c);
        }
        self.neck[0].run(&s.sum, (s3, s3), true, batch, &mut s.cols, &mut s.n3);
        for conv in &self.neck_more[0] {
            conv.run(&s.n3, (s3, s3), true, batch, &mut s.cols, &mut s.sum);
            std::mem::swap(&mut s.n3, &mut s.sum);
        }
        // Heads on N3, N4 and ReLU(N5).
        s.n5_relu.clear();
        s.n5_relu.extend(s.n5.iter().map(|v| v.max(0.0)));
        let inputs: [(&[f32], usize); LEVELS] = [(&s.n3, s3), (&s.n4, s4), (&s.n5_relu, s5)];
        for ((head, (inp, side)), dst) in self.head.iter().zip(inputs).zip(heads.iter_mut()) {
            head.run(inp, (side, side), false, batch, &mut s.cols, &mut s.head);
            dst.extend_from_slice(&s.head);
        }
    }
}

/// The head outputs of `x`, `[N, S, S, 3]` floats in [0, 1], computed one
/// image per thread (see the module documentation); equal to
/// [`GateEncoder::forward`].
pub fn forward_per_image(net: &GateEncoder, x: &Tensor) -> Result<HeadOutputs> {
    forward_with(&NetPlan::new(net)?, net, x)
}

/// [`forward_per_image`] with the weights already read (`plan` of `net`),
/// for callers that run several batches on the same weights.
pub(crate) fn forward_with(plan: &NetPlan, net: &GateEncoder, x: &Tensor) -> Result<HeadOutputs> {
    let (n, h, w, c) = net.check_input(x)?;
    debug_assert_eq!((h, w, c), (plan.size, plan.size, 3));
    // Contiguous runs of images per task keep the scratch buffers warm.
    let run = n.div_ceil(4 * rayon::current_num_threads().max(1)).max(1);
    let starts: Vec<usize> = (0..n).step_by(run).collect();
    let parts: Vec<[Vec<f32>; LEVELS]> = starts
        .par_iter()
        .map_init(Scratch::default, |s, &start| -> Result<_> {
            let mut heads: [Vec<f32>; LEVELS] = Default::default();
            for i in start..(start + run).min(n) {
                // The standardisation as candle ops on the image alone: a
                // per-row reduction, so the same numbers as on the batch.
                let img = net
                    .standardise(&x.narrow(0, i, 1)?)?
                    .flatten_all()?
                    .to_vec1::<f32>()?;
                plan.image(&img, n, s, &mut heads);
            }
            Ok(heads)
        })
        .collect::<Result<_>>()?;
    let grids = net.config().grid_sizes();
    let device = x.device();
    let levels: Vec<Tensor> = (0..LEVELS)
        .map(|l| {
            let flat: Vec<f32> = parts.iter().flat_map(|p| p[l].iter().copied()).collect();
            Tensor::from_vec(flat, (n, grids[l], grids[l], HEAD_CHANNELS), device)
        })
        .collect::<candle_core::Result<_>>()?;
    let [l3, l4, l5]: [Tensor; LEVELS] = levels.try_into().expect("three levels");
    Ok(HeadOutputs {
        levels: [l3, l4, l5],
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Encoder, EncoderConfig, images_to_tensor};
    use gate_render::ImageBatch;

    /// Structured pseudo-random images (smooth gradients plus noise), so
    /// that the standardisation and every ReLU see varied values.
    fn images(n: usize, seed: u64) -> ImageBatch {
        let mut state = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
        let mut data = Vec::with_capacity(n * 64 * 64 * 3);
        for i in 0..n {
            for y in 0..64 {
                for x in 0..64 {
                    for c in 0..3 {
                        state = state
                            .wrapping_mul(6364136223846793005)
                            .wrapping_add(1442695040888963407);
                        let noise = (state >> 59) as usize;
                        data.push(((x * (c + 1) + y * (i % 3 + 1) + noise * 4) % 256) as u8);
                    }
                }
            }
        }
        ImageBatch::from_raw(n, 64, 64, data).expect("batch")
    }

    fn bits(t: &Tensor) -> Vec<u32> {
        t.flatten_all()
            .and_then(|t| t.to_vec1::<f32>())
            .expect("floats")
            .iter()
            .map(|v| v.to_bits())
            .collect()
    }

    /// The embeddings `Encoder::embed` gave through the graph: chunks of
    /// [`crate::encoder::EMBED_CHUNK`] images, each one graph pass.
    fn graph_embed(enc: &Encoder, imgs: &ImageBatch) -> Tensor {
        let x = images_to_tensor(imgs, enc.config(), enc.device()).expect("tensor");
        let chunk = crate::encoder::EMBED_CHUNK;
        let parts: Vec<Tensor> = (0..imgs.n)
            .step_by(chunk)
            .map(|s| {
                let xs = x.narrow(0, s, chunk.min(imgs.n - s)).expect("narrow");
                let heads = enc.net().forward(&xs).expect("graph");
                enc.net().embedding(&heads).expect("embedding")
            })
            .collect();
        Tensor::cat(&parts, 0).expect("cat")
    }

    /// Whether gemm sums a depth of 576 in two blocks of 288 here, as the
    /// per-image path assumes (x86 CPUs with a 32 KiB 8-way L1): a
    /// 256 × 576 by 576 × 64 product through candle against the two
    /// blocks summed explicitly.
    fn gemm_blocks_like_the_per_image_path() -> bool {
        let dev = candle_core::Device::Cpu;
        let a: Vec<f32> = (0..256 * 576)
            .map(|i| ((i * 37 % 101) as f32 - 50.0) / 7.0)
            .collect();
        let b: Vec<f32> = (0..576 * 64)
            .map(|i| ((i * 53 % 97) as f32 - 48.0) / 11.0)
            .collect();
        let ta = Tensor::from_vec(a.clone(), (256, 576), &dev).expect("a");
        let tb = Tensor::from_vec(b.clone(), (576, 64), &dev).expect("b");
        let full = bits(&ta.matmul(&tb).expect("matmul"));
        let halves: Vec<Tensor> = [0, 288]
            .iter()
            .map(|&s| {
                ta.narrow(1, s, 288)
                    .and_then(|x| x.contiguous())
                    .and_then(|x| x.matmul(&tb.narrow(0, s, 288)?.contiguous()?))
                    .expect("half")
            })
            .collect();
        full == bits(&(&halves[0] + &halves[1]).expect("sum"))
    }

    /// Asserts the two are bit-identical when `exact`, else equal to float
    /// rounding (relative 1e-5).
    fn assert_same(a: &Tensor, b: &Tensor, exact: bool, what: &str) {
        let (a, b) = (bits(a), bits(b));
        assert_eq!(a.len(), b.len(), "{what}: sizes");
        if exact {
            let differ = a.iter().zip(&b).filter(|(p, q)| p != q).count();
            assert_eq!(differ, 0, "{what}: {differ} of {} values differ", a.len());
            return;
        }
        let (mut worst, mut scale) = (0f32, 0f32);
        for (p, q) in a
            .iter()
            .zip(&b)
            .map(|(p, q)| (f32::from_bits(*p), f32::from_bits(*q)))
        {
            assert!(p.is_finite() && q.is_finite(), "{what}: non-finite");
            worst = worst.max((p - q).abs());
            scale = scale.max(p.abs());
        }
        assert!(
            worst <= 1e-5 * scale.max(1.0),
            "{what}: differs by {worst} (largest {scale})"
        );
    }

    /// The batch sizes cover each of gemm's paths: its dot-product kernel
    /// (one image, tiny head products), its small-product blocking and
    /// its cache blocking, and `embed`'s chunks (70 = 64 + 6).
    const BATCHES: [usize; 6] = [1, 3, 10, 17, 40, 70];

    /// With every GEMM depth at most 512 (a layer's k·k·c_in) the blocking
    /// does not depend on the CPU: bit for bit on any machine.
    #[test]
    fn per_image_path_equals_the_graph_bit_for_bit() {
        for neck in [
            crate::Neck::TopDown,
            crate::Neck::Lateral,
            crate::Neck::TopDown16,
        ] {
            per_image_path_equals_the_graph_with(neck);
        }
    }

    fn per_image_path_equals_the_graph_with(neck: crate::Neck) {
        let cfg = EncoderConfig {
            backbone_channels: [8, 16, 32, 48, 56],
            neck,
            // The top-down neck at depth 1, the others at depth 2.
            neck_depth: if neck == crate::Neck::TopDown { 1 } else { 2 },
            ..EncoderConfig::default()
        };
        let enc = Encoder::new(cfg, 3).expect("encoder");
        for n in BATCHES {
            let imgs = images(n, n as u64);
            let x = images_to_tensor(&imgs, enc.config(), enc.device()).expect("tensor");
            let graph = enc.net().forward(&x).expect("graph");
            let fast = forward_per_image(enc.net(), &x).expect("per image");
            for l in 0..LEVELS {
                assert_same(
                    &graph.levels[l],
                    &fast.levels[l],
                    true,
                    &format!("{neck} neck, {n} images, level {l}"),
                );
            }
            let z = enc.embed(&imgs).expect("embed");
            assert_same(
                &graph_embed(&enc, &imgs),
                &z,
                true,
                &format!("{neck} neck, {n} images, embedding"),
            );
        }
    }

    /// The default and the double-width network have depths above 512
    /// (576, 1152), which gemm blocks by the CPU's L1: bit for bit where
    /// gemm blocks as the per-image path assumes (this project's
    /// machines), equal to float rounding elsewhere.
    #[test]
    fn per_image_path_matches_the_graph_at_the_shipped_widths() {
        let exact = gemm_blocks_like_the_per_image_path();
        for width in [1.0, 2.0] {
            let enc = Encoder::new(EncoderConfig::default().scaled(width), 3).expect("encoder");
            for n in BATCHES {
                let imgs = images(n, n as u64 + 7);
                let z = enc.embed(&imgs).expect("embed");
                let what = format!("width {width}, {n} images (exact: {exact})");
                assert_same(&graph_embed(&enc, &imgs), &z, exact, &what);
            }
        }
    }

    #[test]
    fn per_image_path_refuses_a_wrong_image_size() {
        let enc = Encoder::new(EncoderConfig::default(), 0).expect("encoder");
        for shape in [(2, 32, 32, 3), (0, 32, 32, 3), (2, 64, 64, 1)] {
            let x = Tensor::zeros(shape, candle_core::DType::F32, enc.device()).expect("x");
            let err = forward_per_image(enc.net(), &x).expect_err("a wrong shape");
            assert!(
                matches!(err, crate::EncoderError::Images { .. })
                    && err.to_string().contains("64, 64, 3"),
                "{shape:?}: {err}"
            );
        }
    }
}
