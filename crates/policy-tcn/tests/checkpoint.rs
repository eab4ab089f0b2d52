//! Checkpoints: save/load round-trips weights and observation statistics
//! exactly (identical actions and latents); a checkpoint whose shapes do
//! not match the configuration is a typed error naming the tensor; the
//! Gaussian log-density and entropy match their closed forms.

use policy_tcn::{MlpActorCritic, MlpConfig, PolicyError};

#[test]
fn save_load_round_trip_gives_identical_outputs() {
    let mut m = MlpActorCritic::new(MlpConfig::default()).unwrap();
    let obs: Vec<f32> = (0..3 * 43).map(|i| (i as f32 * 0.37).sin() * 3.0).collect();
    m.norm.update(&obs);
    let dir = std::env::temp_dir().join(format!("policy_tcn_ckpt_{}", std::process::id()));
    let path = dir.join("teacher.safetensors");
    m.save(&path).unwrap();
    let back = MlpActorCritic::load(&path).unwrap();
    let (mut a, mut b) = (vec![0.0; 12], vec![0.0; 12]);
    m.act_deterministic(&obs, &mut a).unwrap();
    back.act_deterministic(&obs, &mut b).unwrap();
    assert_eq!(a, b);
    assert_eq!(m.norm, back.norm);
    let la: Vec<f32> = m
        .forward(&m.normalized_input(&obs).unwrap())
        .unwrap()
        .latent
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    let lb: Vec<f32> = back
        .forward(&back.normalized_input(&obs).unwrap())
        .unwrap()
        .latent
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    assert_eq!(la, lb);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn mismatched_checkpoint_names_the_tensor() {
    let m = MlpActorCritic::new(MlpConfig {
        hidden: vec![64, 64],
        ..Default::default()
    })
    .unwrap();
    let dir = std::env::temp_dir().join(format!("policy_tcn_bad_{}", std::process::id()));
    let path = dir.join("small.safetensors");
    m.save(&path).unwrap();
    let err = MlpActorCritic::load_with_config(&path, MlpConfig::default()).unwrap_err();
    match &err {
        PolicyError::TensorShape {
            name,
            expected,
            got,
        } => {
            assert!(
                name.starts_with("actor.") || name.starts_with("critic."),
                "{name}"
            );
            assert_ne!(expected, got);
        }
        other => panic!("expected TensorShape, got {other}"),
    }
    assert!(err.to_string().contains("shape"));
    let err = MlpActorCritic::load(dir.join("missing.safetensors")).unwrap_err();
    assert!(matches!(err, PolicyError::Io { .. }), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn log_prob_and_entropy_match_the_closed_form() {
    let m = MlpActorCritic::new(MlpConfig {
        obs_dim: 2,
        action_dim: 2,
        hidden: vec![8],
        init_log_std: -0.5,
        ..Default::default()
    })
    .unwrap();
    let dev = m.device();
    let mean = candle_core::Tensor::new(&[[0.0f32, 1.0]], dev).unwrap();
    let a = candle_core::Tensor::new(&[[0.5f32, 0.0]], dev).unwrap();
    let lp: Vec<f32> = m.log_prob(&mean, &a).unwrap().to_vec1().unwrap();
    // σ = e^{−0.5}: log N = Σ −½((a−μ)/σ)² − log σ − ½ log 2π.
    let s2 = (-1.0f32).exp();
    let expected = -0.5 * (0.25 / s2 + 1.0 / s2) + 2.0 * 0.5 - (2.0 * std::f32::consts::PI).ln();
    assert!((lp[0] - expected).abs() < 1e-5, "{} vs {expected}", lp[0]);
    let h: f32 = m.entropy().unwrap().to_scalar().unwrap();
    let expected_h = 2.0 * (-0.5 + 0.5 * (1.0 + (2.0 * std::f32::consts::PI).ln()));
    assert!((h - expected_h).abs() < 1e-5);
}

#[test]
fn untrained_policy_outputs_its_initial_bias_and_std() {
    // The teacher starts at the hover action so it neither climbs nor falls.
    let bias = vec![-0.57, 0.0, 0.1, -0.2];
    let m = MlpActorCritic::new(MlpConfig {
        init_action_bias: Some(bias.clone()),
        init_log_std_per_dim: Some(vec![-1.9, -1.2, -1.2, -1.2]),
        ..Default::default()
    })
    .unwrap();
    let obs: Vec<f32> = (0..2 * 43).map(|i| (i as f32 * 0.7).cos() * 5.0).collect();
    let mut a = vec![0.0; 8];
    m.act_deterministic(&obs, &mut a).unwrap();
    assert_eq!(&a[..4], bias.as_slice());
    assert_eq!(&a[4..], bias.as_slice());
    assert_eq!(
        m.log_std().to_vec1::<f32>().unwrap(),
        vec![-1.9, -1.2, -1.2, -1.2]
    );
    let bad = MlpActorCritic::new(MlpConfig {
        init_action_bias: Some(vec![0.0; 3]),
        ..Default::default()
    });
    assert!(matches!(bad, Err(PolicyError::Config(_))));
}

/// Rewrites one tensor of the checkpoint at `path` with `values`.
fn poison(path: &std::path::Path, name: &str, value: f32) {
    use candle_core::{Device, Tensor};
    let mut t = candle_core::safetensors::load(path, &Device::Cpu).expect("a checkpoint to poison");
    let old = &t[name];
    let n = old.elem_count();
    let mut v = vec![0.5f32; n];
    v[n - 1] = value;
    let dtype = old.dtype();
    let new = Tensor::from_vec(v, old.dims(), &Device::Cpu)
        .and_then(|t| t.to_dtype(dtype))
        .expect("a replacement tensor");
    t.insert(name.to_string(), new);
    candle_core::safetensors::save(&t, path).expect("the poisoned checkpoint written");
}

#[test]
fn non_finite_weights_and_negative_variances_do_not_load_or_save() {
    let dir = std::env::temp_dir().join(format!("policy_tcn_nan_{}", std::process::id()));
    let m = MlpActorCritic::new(MlpConfig::default()).unwrap();
    for (name, value, word) in [
        ("actor.0.weight", f32::NAN, "non-finite"),
        ("log_std", f32::INFINITY, "non-finite"),
        ("obs_norm.var", f32::NAN, "non-finite"),
        ("obs_norm.var", -1.0, "negative"),
    ] {
        let path = dir.join("t.safetensors");
        m.save(&path).unwrap();
        poison(&path, name, value);
        let e = MlpActorCritic::load(&path).unwrap_err();
        assert!(
            matches!(&e, PolicyError::NonFiniteTensor { name: n, .. } if n == name),
            "{name}: {e}"
        );
        assert!(e.to_string().contains(word), "{e}");
    }
    // A model whose weights went NaN in training is not saved.
    let bad = MlpActorCritic::new(MlpConfig::default()).unwrap();
    let v = bad.vars()[0].clone();
    v.set(&(v.as_tensor() * f64::NAN).unwrap()).unwrap();
    let path = dir.join("nan.safetensors");
    let e = bad.save(&path).unwrap_err();
    assert!(matches!(e, PolicyError::NonFiniteTensor { .. }), "{e}");
    assert!(!path.exists(), "nothing written");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_checkpoint_is_one_unit_that_survives_its_copies_and_failed_saves() {
    let dir = std::env::temp_dir().join(format!("policy_tcn_unit_{}", std::process::id()));
    let path = dir.join("t.safetensors");
    let first = MlpActorCritic::new(MlpConfig {
        hidden: vec![16],
        init_seed: 1,
        ..Default::default()
    })
    .unwrap();
    first
        .save_with_card(&path, Some(r#"{"round": 1}"#))
        .unwrap();
    let second = MlpActorCritic::new(MlpConfig {
        hidden: vec![16],
        init_seed: 2,
        ..Default::default()
    })
    .unwrap();
    second
        .save_with_card(&path, Some(r#"{"round": 2}"#))
        .unwrap();
    // An interrupt after the weights' rename used to leave a 0-byte
    // configuration (and a stale card) beside new weights: the weights
    // file carries its configuration and card.
    std::fs::write(path.with_extension("json"), b"").unwrap();
    std::fs::write(dir.join("t-manifest.json"), br#"{"round": 1}"#).unwrap();
    let back = MlpActorCritic::load(&path).unwrap();
    let obs = vec![0.3f32; 43];
    let (mut a, mut b) = (vec![0.0; 4], vec![0.0; 4]);
    second.act_deterministic(&obs, &mut a).unwrap();
    back.act_deterministic(&obs, &mut b).unwrap();
    assert_eq!(a, b, "the second save's weights");
    let card = byol_encoder::checkpoint::read_card_text(&path).unwrap();
    assert_eq!(
        card.as_deref(),
        Some(r#"{"round": 2}"#),
        "the second save's card"
    );

    // A save that fails (NaN weights) leaves the previous checkpoint
    // whole and no temporary file behind.
    let bad = MlpActorCritic::new(MlpConfig {
        hidden: vec![16],
        ..Default::default()
    })
    .unwrap();
    let v = bad.vars()[0].clone();
    v.set(&(v.as_tensor() * f64::NAN).unwrap()).unwrap();
    assert!(bad.save_with_card(&path, Some("{}")).is_err());
    let back = MlpActorCritic::load(&path).unwrap();
    back.act_deterministic(&obs, &mut b).unwrap();
    assert_eq!(a, b, "still the second save");
    let tmp: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".tmp"))
        .collect();
    assert!(tmp.is_empty(), "{tmp:?}");
    std::fs::remove_dir_all(&dir).ok();
}
