//! BYOL pieces on hand-computed cases: the loss is 0 for identical views,
//! 4 for opposite ones and 2 for orthogonal ones, whatever the scale; the
//! EMA update moves the target by (1 − τ) towards the online weights; τ
//! follows the cosine schedule from its base to 1.

use byol_encoder::{byol_loss, ema_tau, ema_update};
use candle_core::{DType, Device, Tensor};
use candle_nn::{Init, VarMap};

fn t(rows: &[[f32; 3]]) -> Tensor {
    let flat: Vec<f32> = rows.iter().flatten().copied().collect();
    Tensor::from_vec(flat, (rows.len(), 3), &Device::Cpu).expect("tensor")
}

fn scalar(x: Tensor) -> f32 {
    x.to_scalar::<f32>().expect("scalar")
}

#[test]
fn loss_on_hand_computed_cases() {
    let a = t(&[[1.0, 2.0, 3.0], [0.0, -1.0, 0.5]]);
    assert!(scalar(byol_loss(&a, &a).expect("loss")).abs() < 1e-6);
    // Scale does not matter, direction does.
    let scaled = (&a * 3.5).expect("scale");
    assert!(scalar(byol_loss(&a, &scaled).expect("loss")).abs() < 1e-6);
    let opposite = a.neg().expect("neg");
    assert!((scalar(byol_loss(&a, &opposite).expect("loss")) - 4.0).abs() < 1e-5);
    let x = t(&[[1.0, 0.0, 0.0]]);
    let y = t(&[[0.0, 2.0, 0.0]]);
    assert!((scalar(byol_loss(&x, &y).expect("loss")) - 2.0).abs() < 1e-6);
    // Mean over rows: one identical row (0) and one opposite row (4) → 2.
    let mixed = t(&[[1.0, 2.0, 3.0], [0.0, 1.0, -0.5]]);
    assert!((scalar(byol_loss(&a, &mixed).expect("loss")) - 2.0).abs() < 1e-5);
    // Mismatched shapes are an error.
    assert!(byol_loss(&a, &x).is_err());
}

#[test]
fn target_gets_no_gradient() {
    let p = candle_core::Var::new(&[[1.0f32, 0.0, 0.0]], &Device::Cpu).expect("var");
    let z = candle_core::Var::new(&[[0.0f32, 1.0, 0.0]], &Device::Cpu).expect("var");
    let g = byol_loss(p.as_tensor(), z.as_tensor())
        .expect("loss")
        .backward()
        .expect("backward");
    assert!(g.get(p.as_tensor()).is_some());
    assert!(g.get(z.as_tensor()).is_none());
}

#[test]
fn ema_update_moves_target_by_one_minus_tau() {
    let dev = Device::Cpu;
    let online = VarMap::new();
    let target = VarMap::new();
    online
        .get((2, 2), "w", Init::Const(1.0), DType::F32, &dev)
        .expect("online");
    target
        .get((2, 2), "w", Init::Const(0.0), DType::F32, &dev)
        .expect("target");
    ema_update(&target, &online, 0.9).expect("ema");
    let w = target.data().lock().expect("lock")["w"]
        .as_tensor()
        .flatten_all()
        .expect("f")
        .to_vec1::<f32>()
        .expect("v");
    for v in w {
        assert!((v - 0.1).abs() < 1e-6, "{v}");
    }
    ema_update(&target, &online, 0.5).expect("ema");
    let w = target.data().lock().expect("lock")["w"]
        .as_tensor()
        .flatten_all()
        .expect("f")
        .to_vec1::<f32>()
        .expect("v");
    assert!((w[0] - 0.55).abs() < 1e-6, "{}", w[0]);
    // A target variable the online network lacks is an error.
    target
        .get(3, "extra", Init::Const(0.0), DType::F32, &dev)
        .expect("extra");
    assert!(ema_update(&target, &online, 0.9).is_err());
}

#[test]
fn tau_schedule_runs_from_base_to_one() {
    assert!((ema_tau(0.99, 0, 100) - 0.99).abs() < 1e-12);
    assert!((ema_tau(0.99, 50, 100) - 0.995).abs() < 1e-12);
    assert!((ema_tau(0.99, 100, 100) - 1.0).abs() < 1e-12);
    assert!(ema_tau(0.99, 30, 100) < ema_tau(0.99, 60, 100));
}
