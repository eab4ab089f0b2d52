//! The PPO losses on tensors, exactly as training calls them
//! (golden-tested in `tests/golden.rs`).

use candle_core::Tensor;

use crate::error::Result;

/// The clipped surrogate objective as a loss to minimise, averaged over the
/// batch: `−mean(min(ρ·A, clip(ρ, 1 − ε, 1 + ε)·A))` with
/// `ρ = exp(logp − logp_old)`. Returns the loss and the ratios `ρ`
/// (for the KL and clip-fraction diagnostics).
pub fn clipped_surrogate_loss(
    logp: &Tensor,
    logp_old: &Tensor,
    advantages: &Tensor,
    clip: f32,
) -> Result<(Tensor, Tensor)> {
    let ratio = (logp - logp_old)?.exp()?;
    let s1 = (&ratio * advantages)?;
    let s2 = (ratio.clamp(1.0 - clip, 1.0 + clip)? * advantages)?;
    Ok((s1.minimum(&s2)?.mean_all()?.neg()?, ratio))
}

/// The value loss `½·mean((V − R)²)`; with `clip = Some(c)`, the
/// pessimistic `½·mean(max((V − R)², (V_clip − R)²))` where
/// `V_clip = V_old + clip(V − V_old, ±c)` (PPO2's value clipping).
pub fn value_loss(
    value: &Tensor,
    value_old: &Tensor,
    returns: &Tensor,
    clip: Option<f32>,
) -> Result<Tensor> {
    let l = match clip {
        None => (value - returns)?.sqr()?.mean_all()?,
        Some(c) => {
            let clipped = (value_old + (value - value_old)?.clamp(-c, c)?)?;
            let l1 = (value - returns)?.sqr()?;
            let l2 = (clipped - returns)?.sqr()?;
            l1.maximum(&l2)?.mean_all()?
        }
    };
    Ok((l * 0.5)?)
}

/// Advantages normalised to zero mean and unit standard deviation
/// (population, `+1e-8`), as done per minibatch.
pub fn normalize_advantages(adv: &Tensor) -> Result<Tensor> {
    let m = adv.mean_all()?;
    let sd = adv.broadcast_sub(&m)?.sqr()?.mean_all()?.sqrt()?;
    Ok(adv.broadcast_sub(&m)?.broadcast_div(&(sd + 1e-8)?)?)
}
