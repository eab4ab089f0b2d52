//! Golden values for the learning maths, checked by hand:
//!
//! GAE with γ = 0.9, λ = 0.8, one env, rewards [1, 2, 3], values
//! [0.5, 1.0, 1.5], last value 2.0, no episode end:
//!   δ2 = 3 + 0.9·2.0 − 1.5 = 3.3            A2 = 3.3
//!   δ1 = 2 + 0.9·1.5 − 1.0 = 2.35           A1 = 2.35 + 0.72·3.3  = 4.726
//!   δ0 = 1 + 0.9·1.0 − 0.5 = 1.4            A0 = 1.4  + 0.72·4.726 = 4.80272
//! and with the episode ending at step 1 (no value flows across it):
//!   δ1 = 2 − 1.0 = 1.0                      A1 = 1.0
//!   A0 = 1.4 + 0.72·1.0 = 2.12              A2 = 3.3 (new episode)
//!
//! Clipped surrogate with ε = 0.2 on three samples (the tensor function
//! training calls):
//!   ρ = e^{0.5} ≈ 1.6487, A = +1 → min(1.6487, 1.2)  =  1.2
//!   ρ = e^{−0.5} ≈ 0.6065, A = +1 → min(0.6065, 0.8) =  0.6065
//!   ρ = e^{0.5},           A = −2 → min(−3.2974, −2.4) = −3.2974
//!   loss = −(1.2 + 0.6065 − 3.2974)/3 = 0.49697

use candle_core::{Device, Tensor};
use ppo::{
    clipped_surrogate_loss, explained_variance, gae, gaussian_entropy, gaussian_log_prob,
    value_loss,
};

#[test]
fn gae_matches_the_hand_computation() {
    let (adv, ret) = gae(
        &[1.0, 2.0, 3.0],
        &[0.5, 1.0, 1.5],
        &[false, false, false],
        &[2.0],
        1,
        0.9,
        0.8,
    );
    for (a, e) in adv.iter().zip([4.80272, 4.726, 3.3]) {
        assert!((a - e).abs() < 1e-5, "{adv:?}");
    }
    assert!((ret[0] - 5.30272).abs() < 1e-5);
    let (adv, _) = gae(
        &[1.0, 2.0, 3.0],
        &[0.5, 1.0, 1.5],
        &[false, true, false],
        &[2.0],
        1,
        0.9,
        0.8,
    );
    for (a, e) in adv.iter().zip([2.12, 1.0, 3.3]) {
        assert!((a - e).abs() < 1e-5, "{adv:?}");
    }
}

#[test]
fn gae_keeps_envs_separate() {
    // Two envs interleaved [t][env]: each must equal its own one-env result.
    let (a, _) = gae(
        &[1.0, 5.0, 2.0, 6.0, 3.0, 7.0],
        &[0.5, 0.0, 1.0, 0.0, 1.5, 0.0],
        &[false; 6],
        &[2.0, 0.0],
        2,
        0.9,
        0.8,
    );
    let (b, _) = gae(
        &[1.0, 2.0, 3.0],
        &[0.5, 1.0, 1.5],
        &[false; 3],
        &[2.0],
        1,
        0.9,
        0.8,
    );
    assert_eq!([a[0], a[2], a[4]], [b[0], b[1], b[2]]);
}

fn t(v: &[f32]) -> Tensor {
    Tensor::from_slice(v, v.len(), &Device::Cpu).expect("a 1-D tensor")
}

fn scalar(x: Tensor) -> f32 {
    x.to_scalar::<f32>().expect("a scalar")
}

#[test]
fn clipped_loss_matches_the_hand_computation() {
    let (l, ratio) = clipped_surrogate_loss(
        &t(&[0.5, -0.5, 0.5]),
        &t(&[0.0; 3]),
        &t(&[1.0, 1.0, -2.0]),
        0.2,
    )
    .unwrap();
    let l = scalar(l);
    assert!((l - 0.49697).abs() < 1e-4, "{l}");
    let r: Vec<f32> = ratio.to_vec1().unwrap();
    assert!(
        (r[0] - 1.64872).abs() < 1e-4 && (r[1] - 0.60653).abs() < 1e-4,
        "{r:?}"
    );
    // ρ = 1 everywhere: the loss is −mean(A).
    let (l, _) =
        clipped_surrogate_loss(&t(&[0.3; 2]), &t(&[0.3; 2]), &t(&[1.0, 3.0]), 0.2).unwrap();
    assert_eq!(scalar(l), -2.0);
}

/// Value loss, V = [1, 2], R = [0, 0]: unclipped ½·mean(1, 4) = 1.25; with
/// V_old = [1.5, 2.5] and c = 0.2, V_clip = [1.3, 2.3], squared errors
/// [1.69, 5.29] beat [1, 4]: ½·3.49 = 1.745.
#[test]
fn value_loss_matches_the_hand_computation() {
    let (v, r) = (t(&[1.0, 2.0]), t(&[0.0, 0.0]));
    let old = t(&[1.5, 2.5]);
    assert!((scalar(value_loss(&v, &old, &r, None).unwrap()) - 1.25).abs() < 1e-6);
    assert!((scalar(value_loss(&v, &old, &r, Some(0.2)).unwrap()) - 1.745).abs() < 1e-5);
}

/// N(0, 1) at 1 in each of two dimensions: 2·(−½ − ½ln 2π) = −2.837877;
/// N(0, 2²) at 2: −½ − ln 2 − ½ln 2π = −2.112086. Entropy of N(0, 1):
/// ½(1 + ln 2π) = 1.418939 per dimension.
#[test]
fn gaussian_log_density_and_entropy_match_the_closed_forms() {
    let mean = Tensor::zeros((1, 2), candle_core::DType::F32, &Device::Cpu).unwrap();
    let a = Tensor::from_slice(&[1.0f32, 1.0], (1, 2), &Device::Cpu).unwrap();
    let lp: Vec<f32> = gaussian_log_prob(&mean, &t(&[0.0, 0.0]), &a)
        .unwrap()
        .to_vec1()
        .unwrap();
    assert!((lp[0] + 2.837877).abs() < 1e-5, "{lp:?}");
    let a = Tensor::from_slice(&[2.0f32], (1, 1), &Device::Cpu).unwrap();
    let mean = Tensor::zeros((1, 1), candle_core::DType::F32, &Device::Cpu).unwrap();
    let lp: Vec<f32> = gaussian_log_prob(&mean, &t(&[2f32.ln()]), &a)
        .unwrap()
        .to_vec1()
        .unwrap();
    assert!((lp[0] + 2.112086).abs() < 1e-5, "{lp:?}");
    let h = scalar(gaussian_entropy(&t(&[0.0, 0.0, 0.0])).unwrap());
    assert!((h - 3.0 * 1.418939).abs() < 1e-5, "{h}");
}

#[test]
fn explained_variance_is_one_for_a_perfect_critic_and_zero_for_a_constant() {
    assert!((explained_variance(&[1.0, 2.0, 3.0], &[1.0, 2.0, 3.0]) - 1.0).abs() < 1e-6);
    assert!(explained_variance(&[2.0, 2.0, 2.0], &[1.0, 2.0, 3.0]).abs() < 1e-6);
}
