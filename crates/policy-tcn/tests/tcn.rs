//! The TCN student: causal (features at step t ignore inputs after t), its
//! receptive field is what the configuration says, histories zero-pad and
//! reset, the imitation loss matches a hand computation, checkpoints round
//! trip and mismatched ones are typed errors, and it can fit a target.

use candle_core::{Device, Tensor};
use candle_nn::Optimizer;
use policy_tcn::{PolicyError, StepHistory, StudentOutput, TcnConfig, TcnStudent, imitation_loss};

fn small() -> TcnConfig {
    TcnConfig {
        embedding_dim: 5,
        state_dim: 3,
        history: 20,
        channels: 8,
        kernel_size: 3,
        dilations: vec![1, 2],
        latent_dim: 6,
        head_hidden: vec![16],
        action_dim: 4,
        min_input_std: 1.0,
    }
}

fn input(cfg: &TcnConfig, seed: u64) -> Vec<f32> {
    (0..cfg.history * cfg.input_dim())
        .map(|i| (((i as u64 * 2654435761 + seed) % 1000) as f32 / 500.0) - 1.0)
        .collect()
}

fn run(net: &TcnStudent, x: &[f32]) -> (Vec<f32>, Vec<Vec<Vec<f32>>>) {
    let cfg = net.config();
    let t = Tensor::from_slice(x, (1, cfg.history, cfg.input_dim()), &Device::Cpu).expect("tensor");
    let (out, feats) = net.forward_all(&t).expect("forward");
    (
        out.action.flatten_all().expect("f").to_vec1().expect("v"),
        feats.to_vec3().expect("features"),
    )
}

#[test]
fn causal_and_receptive_field_as_configured() {
    let cfg = small();
    assert_eq!(cfg.receptive_field(), 13);
    let net = TcnStudent::new(cfg.clone(), 1).expect("net");
    let c = cfg.input_dim();
    let x = input(&cfg, 0);
    let (a0, f0) = run(&net, &x);
    // Change step 10: features before it are untouched, from it on they move.
    let mut x10 = x.clone();
    for v in &mut x10[10 * c..11 * c] {
        *v += 1.5;
    }
    let (_, f10) = run(&net, &x10);
    let ch = cfg.channels;
    for t in 0..cfg.history {
        let same = (0..ch).all(|k| f0[0][k][t] == f10[0][k][t]);
        if t < 10 {
            assert!(same, "step {t} saw the future");
        }
        if t == 10 {
            assert!(!same, "step 10 ignored its own input");
        }
    }
    // The last output sees the last 13 steps (7..19) and nothing before.
    let h = cfg.history;
    let mut inside = x.clone();
    for v in &mut inside[(h - 13) * c..(h - 12) * c] {
        *v += 1.5;
    }
    let mut outside = x.clone();
    for v in &mut outside[(h - 14) * c..(h - 13) * c] {
        *v += 1.5;
    }
    let (a_in, _) = run(&net, &inside);
    let (a_out, _) = run(&net, &outside);
    assert_ne!(a0, a_in, "step h-13 is inside the receptive field");
    assert_eq!(a0, a_out, "step h-14 is outside the receptive field");
}

#[test]
fn history_zero_pads_and_resets() {
    let mut h = StepHistory::new(2, 3, 2);
    h.push(0, &[1.0, 2.0]);
    h.push(1, &[9.0, 9.0]);
    let mut w = vec![7.0; 6];
    h.window_into(0, &mut w);
    assert_eq!(w, [0.0, 0.0, 0.0, 0.0, 1.0, 2.0]);
    for k in 0..4 {
        h.push(0, &[k as f32, 0.0]);
    }
    h.window_into(0, &mut w);
    assert_eq!(
        w,
        [1.0, 0.0, 2.0, 0.0, 3.0, 0.0],
        "keeps the newest three, oldest first"
    );
    h.reset(0);
    assert_eq!(h.held(0), 0);
    h.window_into(0, &mut w);
    assert_eq!(w, [0.0; 6]);
    assert_eq!(h.held(1), 1, "resetting env 0 leaves env 1 alone");
    assert_eq!(h.windows().len(), 12);
}

#[test]
fn imitation_loss_by_hand() {
    let dev = Device::Cpu;
    let out = StudentOutput {
        action: Tensor::new(&[[1.0f32, 2.0]], &dev).expect("t"),
        latent: Tensor::new(&[[1.0f32, 1.0]], &dev).expect("t"),
    };
    let ta = Tensor::new(&[[0.0f32, 0.0]], &dev).expect("t");
    let tl = Tensor::new(&[[0.0f32, 3.0]], &dev).expect("t");
    let (l, la, le) = imitation_loss(&out, &ta, &tl, 0.5).expect("loss");
    let s = |t: Tensor| t.to_scalar::<f32>().expect("scalar");
    assert!((s(la) - 2.5).abs() < 1e-6);
    assert!((s(le) - 2.5).abs() < 1e-6);
    assert!((s(l) - 3.75).abs() < 1e-6);
}

#[test]
fn checkpoint_round_trip_and_mismatch() {
    let dir = std::env::temp_dir().join(format!("tcn-ckpt-{}", std::process::id()));
    let path = dir.join("student.safetensors");
    let cfg = small();
    let mut net = TcnStudent::new(cfg.clone(), 3).expect("net");
    net.norm.update(&input(&cfg, 5));
    net.save(&path).expect("save");
    let back = TcnStudent::load(&path).expect("load");
    let x = input(&cfg, 9);
    let wa = net.normalized_windows(&x).expect("w");
    let wb = back.normalized_windows(&x).expect("w");
    let a = net
        .forward(&wa)
        .expect("a")
        .action
        .flatten_all()
        .expect("f")
        .to_vec1::<f32>()
        .expect("v");
    let b = back
        .forward(&wb)
        .expect("b")
        .action
        .flatten_all()
        .expect("f")
        .to_vec1::<f32>()
        .expect("v");
    assert_eq!(a, b);
    let wide = TcnConfig {
        channels: 12,
        ..cfg.clone()
    };
    // The same tensors, saved with the wider configuration embedded.
    let tensors =
        candle_core::safetensors::load(&path, &candle_core::Device::Cpu).expect("tensors");
    byol_encoder::checkpoint::save_set(
        &path,
        &tensors,
        &serde_json::to_string(&wide).expect("json"),
        None,
    )
    .expect("rewrite");
    match TcnStudent::load(&path) {
        // Which tensor is reported first depends on the map's order: one
        // of a different shape, or the residual projection a 12-channel
        // net needs and the 8-channel checkpoint lacks.
        Err(PolicyError::TensorShape { name, .. } | PolicyError::MissingTensor { name, .. }) => {
            assert!(
                name.starts_with("tcn.") || name.starts_with("latent"),
                "{name}"
            )
        }
        other => panic!("mismatch accepted: {other:?}"),
    }
    // Windows of the wrong size are a typed error.
    assert!(matches!(
        net.normalized_windows(&x[..7]),
        Err(PolicyError::Shape { .. })
    ));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn fits_a_temporal_target() {
    // Target action: the mean of the first input feature over the last 4
    // steps, which only a network that looks back can produce.
    let cfg = small();
    let net = TcnStudent::new(cfg.clone(), 4).expect("net");
    let (h, c) = (cfg.history, cfg.input_dim());
    let b = 64;
    let mut xs = Vec::new();
    let mut ys = Vec::new();
    for s in 0..b {
        let x = input(&cfg, 1000 + s as u64 * 7);
        let m: f32 = (h - 4..h).map(|t| x[t * c]).sum::<f32>() / 4.0;
        ys.extend_from_slice(&[m, -m, 0.5 * m, 0.0]);
        xs.extend(x);
    }
    let x = Tensor::from_vec(xs, (b, h, c), &Device::Cpu).expect("x");
    let y = Tensor::from_vec(ys, (b, 4), &Device::Cpu).expect("y");
    let zl = Tensor::zeros((b, cfg.latent_dim), candle_core::DType::F32, &Device::Cpu).expect("z");
    let mut opt = candle_nn::AdamW::new(
        net.vars(),
        candle_nn::ParamsAdamW {
            lr: 3e-3,
            weight_decay: 0.0,
            ..Default::default()
        },
    )
    .expect("opt");
    let loss = |net: &TcnStudent| -> f32 {
        imitation_loss(&net.forward(&x).expect("f"), &y, &zl, 0.0)
            .expect("l")
            .1
            .to_scalar()
            .expect("s")
    };
    let first = loss(&net);
    for _ in 0..150 {
        let (l, _, _) = imitation_loss(&net.forward(&x).expect("f"), &y, &zl, 0.0).expect("l");
        opt.backward_step(&l).expect("step");
    }
    let last = loss(&net);
    assert!(last < 0.2 * first, "action loss {first} -> {last}");
}
