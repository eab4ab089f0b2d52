//! A linear layer's bias and ReLU as one CPU custom op.
//!
//! candle 0.11 runs `relu(x·Wᵀ + b)` as a broadcast add and a ReLU whose
//! backward passes allocate and zero a batch-sized tensor for the broadcast
//! bias, sum it over the batch with a generic strided reduction (one
//! division per element), and build the ReLU mask with a comparison, a
//! dtype conversion and a multiplication. In a PPO update of the 43-128-128
//! teacher those tails took about a third of the time. [`BiasAct`] does the
//! same arithmetic in one pass forward and one backward: the bias gradient
//! is the column sum in row order from 0 and the ReLU mask is `x + b ≥ 0`,
//! as candle's own backward computes them, so the gradients — and with
//! them seeded training runs — are bit-for-bit those of the unfused layer
//! (`fused_layers_match_candle_bit_for_bit` checks it).
//!
//! [`linear`] uses the op for 2-D `f32` inputs on the CPU with a ReLU or no
//! activation and falls back to `candle_nn::Linear` + the activation
//! otherwise.

use candle_core::{CpuStorage, CustomOp2, DType, Device, Layout, Module, Shape, Storage, Tensor};
use candle_nn::Linear;

use crate::policy::Activation;

/// `x + b` (`relu = false`) or `relu(x + b)` (`relu = true`) for `x`
/// `[B, N]` and `b` `[N]`, both contiguous `f32` on the CPU; backward gives
/// the gradients of both.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BiasAct {
    /// Apply a ReLU after the bias.
    pub relu: bool,
}

fn contiguous<'a>(
    storage: &'a CpuStorage,
    layout: &Layout,
    what: &str,
) -> candle_core::Result<&'a [f32]> {
    let data = storage.as_slice::<f32>()?;
    match layout.contiguous_offsets() {
        Some((a, b)) => Ok(&data[a..b]),
        None => candle_core::bail!("bias-act: {what} must be contiguous"),
    }
}

/// Columns of `x` `[B, N]` when `b` is `[N]`, or an error naming the shapes.
fn columns(x: &Shape, b: &Shape) -> candle_core::Result<usize> {
    match (x.dims(), b.dims()) {
        ([_, n], [m]) if n == m => Ok(*n),
        (xd, bd) => {
            candle_core::bail!("bias-act: expects x [B, N] and b [N], got {xd:?} and {bd:?}")
        }
    }
}

impl CustomOp2 for BiasAct {
    fn name(&self) -> &'static str {
        if self.relu { "bias-relu" } else { "bias-add" }
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let n = columns(l1.shape(), l2.shape())?;
        let x = contiguous(s1, l1, "x")?;
        let b = contiguous(s2, l2, "b")?;
        let mut out = Vec::with_capacity(x.len());
        for row in x.chunks_exact(n) {
            if self.relu {
                // `f32::max` as candle's ReLU (NaN → 0).
                out.extend(row.iter().zip(b).map(|(xi, bi)| (xi + bi).max(0.0)));
            } else {
                out.extend(row.iter().zip(b).map(|(xi, bi)| xi + bi));
            }
        }
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        b: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let n = columns(x.shape(), b.shape())?;
        let grad = grad.contiguous()?;
        let (g_storage, g_layout) = grad.storage_and_layout();
        let Storage::Cpu(g_cpu) = &*g_storage else {
            candle_core::bail!("bias-act: the gradient is not on the CPU")
        };
        let g = contiguous(g_cpu, g_layout, "the gradient")?;
        let g_pre: Vec<f32> = if self.relu {
            // Recompute the pre-activation for candle's mask `x + b ≥ 0`.
            let (x_storage, x_layout) = x.storage_and_layout();
            let Storage::Cpu(x_cpu) = &*x_storage else {
                candle_core::bail!("bias-act: x is not on the CPU")
            };
            let xs = contiguous(x_cpu, x_layout, "x")?;
            let bv = b.to_vec1::<f32>()?;
            let mut out = Vec::with_capacity(g.len());
            for (g_row, x_row) in g.chunks_exact(n).zip(xs.chunks_exact(n)) {
                out.extend(
                    g_row
                        .iter()
                        .zip(x_row)
                        .zip(&bv)
                        .map(|((gi, xi), bi)| gi * f32::from(u8::from(xi + bi >= 0.0))),
                );
            }
            out
        } else {
            g.to_vec()
        };
        // Column sums in row order from 0, as candle's reduction over dim 0.
        let mut g_b = vec![0.0f32; n];
        for row in g_pre.chunks_exact(n) {
            for (acc, v) in g_b.iter_mut().zip(row) {
                *acc += v;
            }
        }
        let rows = g_pre.len() / n;
        let dev = x.device();
        Ok((
            Some(Tensor::from_vec(g_pre, (rows, n), dev)?),
            Some(Tensor::from_vec(g_b, n, dev)?),
        ))
    }
}

/// `act(layer(x))` for a `candle_nn::Linear` `layer`: the fused
/// [`BiasAct`] tail for 2-D `f32` CPU inputs with a bias and a ReLU or no
/// activation (`act = None`), the layer's own forward pass and `act`
/// otherwise. Values and gradients are the same either way.
pub fn linear(layer: &Linear, act: Option<Activation>, x: &Tensor) -> candle_core::Result<Tensor> {
    let fusable = x.rank() == 2
        && x.dtype() == DType::F32
        && matches!(x.device(), Device::Cpu)
        && matches!(act, None | Some(Activation::Relu));
    match layer.bias() {
        Some(bias) if fusable => {
            let y = x.matmul(&layer.weight().t()?)?.contiguous()?;
            y.apply_op2(
                &bias.contiguous()?,
                BiasAct {
                    relu: act.is_some(),
                },
            )
        }
        _ => {
            let y = layer.forward(x)?;
            match act {
                Some(a) => a.apply(&y),
                None => Ok(y),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use candle_core::Var;

    use super::*;

    /// A small seeded matrix with negatives, positives and exact zeros.
    fn values(len: usize, seed: u32) -> Vec<f32> {
        (0..len as u32)
            .map(|i| {
                let h = (i.wrapping_mul(2_654_435_761) ^ seed.wrapping_mul(40_503)) % 1000;
                if h.is_multiple_of(17) {
                    0.0
                } else {
                    (h as f32 - 500.0) / 137.0
                }
            })
            .collect()
    }

    /// Loss `Σ (act(x·Wᵀ + b) ⊙ c)` through the fused and the unfused
    /// layer: values and the gradients of W, b and x agree to the bit.
    #[test]
    fn fused_layers_match_candle_bit_for_bit() -> candle_core::Result<()> {
        let dev = Device::Cpu;
        let (bsz, d_in, d_out) = (37, 11, 9);
        for act in [None, Some(Activation::Relu)] {
            let w = Var::from_vec(values(d_out * d_in, 1), (d_out, d_in), &dev)?;
            let b = Var::from_vec(values(d_out, 2), d_out, &dev)?;
            let x = Var::from_vec(values(bsz * d_in, 3), (bsz, d_in), &dev)?;
            let c = Tensor::from_vec(values(bsz * d_out, 4), (bsz, d_out), &dev)?;
            let layer = Linear::new(w.as_tensor().clone(), Some(b.as_tensor().clone()));
            let fused = linear(&layer, act, x.as_tensor())?;
            let mut plain = layer.forward(x.as_tensor())?;
            if act.is_some() {
                plain = plain.relu()?;
            }
            let bits = |t: &Tensor| -> candle_core::Result<Vec<u32>> {
                Ok(t.flatten_all()?
                    .to_vec1::<f32>()?
                    .iter()
                    .map(|v| v.to_bits())
                    .collect())
            };
            assert_eq!(bits(&fused)?, bits(&plain)?, "forward, act {act:?}");
            let gf = (fused * &c)?.sum_all()?.backward()?;
            let gp = (plain * &c)?.sum_all()?.backward()?;
            for (name, v) in [("W", &w), ("b", &b), ("x", &x)] {
                let (f, p) = (gf.get(v).expect("fused grad"), gp.get(v).expect("grad"));
                assert_eq!(bits(f)?, bits(p)?, "gradient of {name}, act {act:?}");
            }
        }
        Ok(())
    }

    #[test]
    fn mismatched_bias_is_an_error_naming_the_shapes() -> candle_core::Result<()> {
        let dev = Device::Cpu;
        let x = Tensor::zeros((4, 3), DType::F32, &dev)?;
        let b = Tensor::zeros(5, DType::F32, &dev)?;
        let err = x
            .apply_op2(&b, BiasAct { relu: true })
            .expect_err("shapes differ");
        assert!(err.to_string().contains("[4, 3]"), "{err}");
        Ok(())
    }
}
