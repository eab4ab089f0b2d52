//! BYOL pieces: the projector and predictor MLPs, the loss and the EMA
//! update of the target network (Grill et al. 2020).

use candle_core::{Module, Tensor};
use candle_nn::{Linear, VarBuilder, VarMap};

use crate::error::{EncoderError, Result};

/// A two-layer MLP `in → hidden → out` with ReLU (BYOL's projector and
/// predictor, without batch norm). Names `fc1`, `fc2`.
#[derive(Clone, Debug)]
pub struct Mlp {
    fc1: Linear,
    fc2: Linear,
}

impl Mlp {
    /// Builds the MLP with weights from `vb`.
    pub fn new(input: usize, hidden: usize, output: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            fc1: candle_nn::linear(input, hidden, vb.pp("fc1"))?,
            fc2: candle_nn::linear(hidden, output, vb.pp("fc2"))?,
        })
    }

    /// Applies it to `[N, in]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        Ok(self.fc2.forward(&self.fc1.forward(x)?.relu()?)?)
    }
}

/// BYOL's regression loss, `mean_i (2 − 2 cos(p_i, z_i))`, over rows of
/// `[N, d]` tensors: 0 for aligned rows, 4 for opposite ones. `z` is the
/// target side and gets no gradient.
pub fn byol_loss(p: &Tensor, z: &Tensor) -> Result<Tensor> {
    if p.dims() != z.dims() || p.rank() != 2 {
        return Err(EncoderError::Shape {
            what: "BYOL prediction and target".into(),
            expected: format!("two equal [N, d] shapes, prediction {:?}", p.dims()),
            got: format!("target {:?}", z.dims()),
        });
    }
    let z = z.detach();
    let unit = |t: &Tensor| -> candle_core::Result<Tensor> {
        let norm = (t.sqr()?.sum_keepdim(1)? + 1e-12)?.sqrt()?;
        t.broadcast_div(&norm)
    };
    let cos = (unit(p)? * unit(&z)?)?.sum(1)?;
    Ok(((cos * -2.0)? + 2.0)?.mean_all()?)
}

/// EMA coefficient τ at `step` of `total`: BYOL's cosine schedule from
/// `base` up to 1, `1 − (1 − base)(cos(π k/K) + 1)/2`.
pub fn ema_tau(base: f64, step: usize, total: usize) -> f64 {
    let f = if total == 0 {
        1.0
    } else {
        (step as f64 / total as f64).min(1.0)
    };
    1.0 - (1.0 - base) * ((std::f64::consts::PI * f).cos() + 1.0) / 2.0
}

/// `target ← τ·target + (1 − τ)·online`, variable by variable (same names
/// in both maps; a name missing from `online` is an error).
pub fn ema_update(target: &VarMap, online: &VarMap, tau: f64) -> Result<()> {
    let lock_err = || EncoderError::Config {
        field: "varmap",
        reason: "lock poisoned".into(),
    };
    let on = online.data().lock().map_err(|_| lock_err())?;
    let tg = target.data().lock().map_err(|_| lock_err())?;
    for (name, t) in tg.iter() {
        let o = on.get(name).ok_or_else(|| EncoderError::MissingTensor {
            name: name.clone(),
            path: "<online network>".into(),
        })?;
        let new = ((t.as_tensor() * tau)? + (o.as_tensor() * (1.0 - tau))?)?;
        t.set(&new)?;
    }
    Ok(())
}
