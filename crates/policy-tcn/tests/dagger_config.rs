//! DAgger settings out of range are typed errors naming the field, before
//! any rollout: a negative or NaN λ, a β outside [0, 1], a zero learning
//! rate (the defaults validate).

use policy_tcn::{DaggerConfig, PolicyError};

#[test]
fn out_of_range_settings_are_errors_naming_the_field() {
    assert!(DaggerConfig::default().validate().is_ok());
    for (cfg, field) in [
        (
            DaggerConfig {
                lambda: -1.0,
                ..Default::default()
            },
            "lambda",
        ),
        (
            DaggerConfig {
                lambda: f64::NAN,
                ..Default::default()
            },
            "lambda",
        ),
        (
            DaggerConfig {
                beta_start: 2.0,
                ..Default::default()
            },
            "beta_start",
        ),
        (
            DaggerConfig {
                lr: 0.0,
                lr_final: None,
                ..Default::default()
            },
            "lr",
        ),
        (
            DaggerConfig {
                steps_per_round: 0,
                ..Default::default()
            },
            "steps_per_round",
        ),
        (
            DaggerConfig {
                grad_shards: 0,
                ..Default::default()
            },
            "grad_shards",
        ),
        (
            DaggerConfig {
                batch: 8,
                grad_shards: 9,
                ..Default::default()
            },
            "grad_shards",
        ),
    ] {
        match cfg.validate() {
            Err(PolicyError::Config(m)) => assert!(m.contains(field), "{field}: {m}"),
            other => panic!("{field}: accepted ({other:?})"),
        }
    }
}
