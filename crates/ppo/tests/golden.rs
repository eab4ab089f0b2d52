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
//! Clipped surrogate with ε = 0.2 on three samples:
//!   ρ = e^{0.5} ≈ 1.6487, A = +1 → min(1.6487, 1.2)  =  1.2
//!   ρ = e^{−0.5} ≈ 0.6065, A = +1 → min(0.6065, 0.8) =  0.6065
//!   ρ = e^{0.5},           A = −2 → min(−3.2974, −2.4) = −3.2974
//!   loss = −(1.2 + 0.6065 − 3.2974)/3 = 0.49697

use ppo::{clipped_surrogate_loss, explained_variance, gae};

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

#[test]
fn clipped_loss_matches_the_hand_computation() {
    let l = clipped_surrogate_loss(&[0.5, -0.5, 0.5], &[0.0, 0.0, 0.0], &[1.0, 1.0, -2.0], 0.2);
    assert!((l - 0.49697).abs() < 1e-4, "{l}");
    // ρ = 1 everywhere: the loss is −mean(A).
    assert_eq!(
        clipped_surrogate_loss(&[0.3; 2], &[0.3; 2], &[1.0, 3.0], 0.2),
        -2.0
    );
}

#[test]
fn explained_variance_is_one_for_a_perfect_critic_and_zero_for_a_constant() {
    assert!((explained_variance(&[1.0, 2.0, 3.0], &[1.0, 2.0, 3.0]) - 1.0).abs() < 1e-6);
    assert!(explained_variance(&[2.0, 2.0, 2.0], &[1.0, 2.0, 3.0]).abs() < 1e-6);
}
