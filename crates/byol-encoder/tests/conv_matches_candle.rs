//! The im2col + GEMM convolution on NHWC tensors computes the same values
//! and the same gradients (input, weight, bias) as candle's own NCHW
//! `conv2d`, for 1×1 and 3×3 kernels, strides 1 and 2.

use byol_encoder::conv::ConvNhwc;
use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};

fn max_abs_diff(a: &Tensor, b: &Tensor) -> f32 {
    (a - b)
        .expect("same shape")
        .abs()
        .expect("abs")
        .flatten_all()
        .expect("flatten")
        .max(0)
        .expect("max")
        .to_scalar::<f32>()
        .expect("scalar")
}

fn check(k: usize, stride: usize) {
    let dev = Device::Cpu;
    let (n, h, w, c_in, c_out) = (2, 10, 8, 3, 5);
    let vm = VarMap::new();
    let conv = ConvNhwc::new(
        c_in,
        c_out,
        k,
        stride,
        VarBuilder::from_varmap(&vm, DType::F32, &dev).pp("c"),
    )
    .expect("conv");
    let x_nhwc = Var::from_tensor(&Tensor::randn(0f32, 1.0, (n, h, w, c_in), &dev).expect("randn"))
        .expect("var");
    let y = conv.forward(x_nhwc.as_tensor()).expect("forward");
    // The same weights as an NCHW kernel [c_out, c_in, k, k].
    let data = vm.data().lock().expect("lock");
    let wv = data.get("c.weight").expect("weight").clone();
    let bv = data.get("c.bias").expect("bias").clone();
    drop(data);
    let kernel = wv
        .as_tensor()
        .reshape((c_out, k, k, c_in))
        .expect("reshape")
        .permute((0, 3, 1, 2))
        .expect("permute")
        .contiguous()
        .expect("contiguous");
    let kvar = Var::from_tensor(&kernel).expect("var");
    let x_nchw = Var::from_tensor(
        &x_nhwc
            .as_tensor()
            .permute((0, 3, 1, 2))
            .expect("p")
            .contiguous()
            .expect("c"),
    )
    .expect("var");
    let bvar = Var::from_tensor(bv.as_tensor()).expect("var");
    let y_ref = x_nchw
        .as_tensor()
        .conv2d(kvar.as_tensor(), k / 2, stride, 1, 1)
        .expect("conv2d")
        .broadcast_add(&bvar.as_tensor().reshape((1, c_out, 1, 1)).expect("r"))
        .expect("bias")
        .permute((0, 2, 3, 1))
        .expect("permute");
    assert_eq!(y.dims(), y_ref.dims(), "k {k} stride {stride}");
    assert!(
        max_abs_diff(&y, &y_ref) < 1e-4,
        "forward differs, k {k} stride {stride}"
    );

    // Gradients of a non-trivial scalar.
    let probe = Tensor::randn(0f32, 1.0, y.dims(), &dev).expect("probe");
    let g = (&y * &probe)
        .expect("mul")
        .sum_all()
        .expect("sum")
        .backward()
        .expect("backward");
    let g_ref = (&y_ref * &probe)
        .expect("mul")
        .sum_all()
        .expect("sum")
        .backward()
        .expect("backward");
    let gx = g.get(x_nhwc.as_tensor()).expect("grad x");
    let gx_ref = g_ref
        .get(x_nchw.as_tensor())
        .expect("grad x ref")
        .permute((0, 2, 3, 1))
        .expect("p");
    assert!(
        max_abs_diff(gx, &gx_ref) < 1e-4,
        "input gradient differs, k {k} stride {stride}"
    );
    let gw = g
        .get(wv.as_tensor())
        .expect("grad w")
        .reshape((c_out, k, k, c_in))
        .expect("r");
    let gw_ref = g_ref
        .get(kvar.as_tensor())
        .expect("grad w ref")
        .permute((0, 2, 3, 1))
        .expect("p");
    assert!(
        max_abs_diff(&gw, &gw_ref) < 1e-3,
        "weight gradient differs, k {k} stride {stride}"
    );
    let gb = g.get(bv.as_tensor()).expect("grad b");
    let gb_ref = g_ref.get(bvar.as_tensor()).expect("grad b ref");
    assert!(max_abs_diff(gb, gb_ref) < 1e-3, "bias gradient differs");
}

#[test]
fn three_by_three_stride_two() {
    check(3, 2);
}

#[test]
fn three_by_three_stride_one() {
    check(3, 1);
}

#[test]
fn one_by_one() {
    check(1, 1);
}
