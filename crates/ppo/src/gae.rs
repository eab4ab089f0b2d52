//! Generalised advantage estimation and the explained variance, as pure
//! functions (golden-tested in `tests/golden.rs`).

/// GAE(λ) over a rollout of `t_len` steps × `n` envs, row-major `[t][env]`.
///
/// `rewards` must already include the bootstrap `γ·V(s_final)` at steps
/// where an episode was truncated. `dones[t][i]` marks that the episode of
/// env `i` ended at step `t` (terminated or truncated): no value flows
/// across it. `last_values` are `V(s_T)` for the observation after the last
/// step. Returns `(advantages, returns)` with `returns = advantages + values`.
///
/// ```text
/// δ_t = r_t + γ·V_{t+1}·(1 − d_t) − V_t
/// A_t = δ_t + γλ·(1 − d_t)·A_{t+1}
/// ```
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    dones: &[bool],
    last_values: &[f32],
    n: usize,
    gamma: f32,
    lambda: f32,
) -> (Vec<f32>, Vec<f32>) {
    let t_len = rewards.len() / n.max(1);
    let mut adv = vec![0.0f32; rewards.len()];
    let mut next_adv = vec![0.0f32; n];
    let mut next_value = last_values.to_vec();
    for t in (0..t_len).rev() {
        for i in 0..n {
            let k = t * n + i;
            let not_done = if dones[k] { 0.0 } else { 1.0 };
            let delta = rewards[k] + gamma * next_value[i] * not_done - values[k];
            let a = delta + gamma * lambda * not_done * next_adv[i];
            adv[k] = a;
            next_adv[i] = a;
            next_value[i] = values[k];
        }
    }
    let ret = adv.iter().zip(values).map(|(a, v)| a + v).collect();
    (adv, ret)
}

/// Fraction of the variance of `returns` that `values` explain:
/// `1 − Var(R − V)/Var(R)` (NaN-free: 0 when `Var(R) = 0`).
pub fn explained_variance(values: &[f32], returns: &[f32]) -> f32 {
    let n = returns.len().max(1) as f64;
    let mean = |x: &mut dyn Iterator<Item = f64>| x.sum::<f64>() / n;
    let mr = mean(&mut returns.iter().map(|&r| r as f64));
    let vr = mean(&mut returns.iter().map(|&r| (r as f64 - mr).powi(2)));
    let md = mean(&mut returns.iter().zip(values).map(|(&r, &v)| (r - v) as f64));
    let vd = mean(
        &mut returns
            .iter()
            .zip(values)
            .map(|(&r, &v)| ((r - v) as f64 - md).powi(2)),
    );
    if vr <= 1e-12 {
        0.0
    } else {
        (1.0 - vd / vr) as f32
    }
}
