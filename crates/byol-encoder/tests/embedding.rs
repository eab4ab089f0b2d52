//! The embedding has the documented size `13·Σ g²`, unit l2 norm per row,
//! and bad images or configurations are typed errors naming what is wrong.

use byol_encoder::{Encoder, EncoderConfig, EncoderError};
use gate_render::ImageBatch;

fn batch(n: usize, side: usize) -> ImageBatch {
    let data = (0..n * side * side * 3)
        .map(|i| ((i * 31) % 256) as u8)
        .collect();
    ImageBatch::from_raw(n, side, side, data).expect("batch")
}

#[test]
fn embedding_shape_and_unit_norm() {
    let cfg = EncoderConfig::default();
    assert_eq!(cfg.embedding_dim(), 156);
    let enc = Encoder::new(cfg.clone(), 3).expect("encoder");
    let z = enc.embed(&batch(5, 64)).expect("embed");
    assert_eq!(z.dims(), &[5, 156]);
    let rows = z.to_vec2::<f32>().expect("rows");
    for r in rows {
        let norm: f32 = r.iter().map(|v| v * v).sum::<f32>().sqrt();
        assert!((norm - 1.0).abs() < 1e-4, "norm {norm}");
    }
    // A 128-pixel encoder pooled to 4×4 at every scale: 3·13·16.
    let big = EncoderConfig {
        image_size: 128,
        pool_grids: [4, 4, 4],
        ..Default::default()
    };
    assert_eq!(big.embedding_dim(), 624);
    let enc = Encoder::new(big, 0).expect("encoder");
    assert_eq!(enc.embed(&batch(2, 128)).expect("embed").dims(), &[2, 624]);
}

/// At 96 px the stride-32 scale has 3 × 3 cells: the default 2 × 2 grid
/// pools it in overlapping adaptive bins (cells 0–1 and 1–2), the other
/// scales (12 and 6 cells) in disjoint ones, and the embedding keeps its
/// 156 values.
#[test]
fn a_grid_that_does_not_divide_its_scale_pools_in_adaptive_bins() {
    use byol_encoder::{HEAD_CHANNELS, adaptive_bin, images_to_tensor};
    assert_eq!(
        (adaptive_bin(0, 2, 3), adaptive_bin(1, 2, 3)),
        ((0, 2), (1, 3))
    );
    assert_eq!(
        (adaptive_bin(0, 2, 6), adaptive_bin(1, 2, 6)),
        ((0, 3), (3, 6))
    );
    let cfg = EncoderConfig {
        image_size: 96,
        ..Default::default()
    };
    assert_eq!(cfg.grid_sizes(), [12, 6, 3]);
    let enc = Encoder::new(cfg, 4).expect("encoder");
    let imgs = batch(2, 96);
    let x = images_to_tensor(&imgs, enc.config(), enc.device()).expect("tensor");
    let heads = enc.net().forward(&x).expect("forward");
    let z = enc.net().embedding(&heads).expect("embedding");
    assert_eq!(z.dims(), &[2, 156]);
    let z = z.to_vec2::<f32>().expect("rows");
    let c = HEAD_CHANNELS;
    for (img, row) in z.iter().enumerate() {
        let mut expect = Vec::new();
        for t in &heads.levels {
            let (_, h, w, _) = t.dims4().expect("dims");
            let v = t.get(img).expect("image").to_vec3::<f32>().expect("cells");
            for gy in 0..2 {
                let (y0, y1) = adaptive_bin(gy, 2, h);
                for gx in 0..2 {
                    let (x0, x1) = adaptive_bin(gx, 2, w);
                    let mut acc = vec![0f64; c];
                    for row in &v[y0..y1] {
                        for cell in &row[x0..x1] {
                            acc[0] += 1.0 / (1.0 + (-cell[0] as f64).exp());
                            for k in 1..c {
                                acc[k] += cell[k] as f64;
                            }
                        }
                    }
                    let cells = ((y1 - y0) * (x1 - x0)) as f64;
                    expect.extend(acc.iter().map(|a| a / cells));
                }
            }
        }
        let norm = expect.iter().map(|v| v * v).sum::<f64>().sqrt();
        for (k, (&a, b)) in row.iter().zip(&expect).enumerate() {
            assert!(
                (a as f64 - b / norm).abs() < 1e-5,
                "image {img}, dim {k}: {a} vs {}",
                b / norm
            );
        }
    }
    // The per-image inference path gives the same embedding.
    let fast = enc.embed_vec(&imgs).expect("embed");
    for (a, b) in fast.iter().zip(z.concat()) {
        assert!((a - b).abs() < 1e-4, "{a} vs {b}");
    }
}

#[test]
fn same_seed_same_weights_different_seed_different() {
    let a = Encoder::new(EncoderConfig::default(), 7).expect("a");
    let b = Encoder::new(EncoderConfig::default(), 7).expect("b");
    let c = Encoder::new(EncoderConfig::default(), 8).expect("c");
    let x = batch(3, 64);
    let (za, zb, zc) = (
        a.embed_vec(&x).expect("a"),
        b.embed_vec(&x).expect("b"),
        c.embed_vec(&x).expect("c"),
    );
    assert_eq!(za, zb);
    assert_ne!(za, zc);
}

#[test]
fn bad_images_are_typed_errors() {
    let enc = Encoder::new(EncoderConfig::default(), 0).expect("encoder");
    match enc.embed(&batch(2, 32)) {
        Err(EncoderError::Images { expected, got }) => {
            assert!(expected.contains("64×64"), "{expected}");
            assert!(got.contains("32×32"), "{got}");
        }
        other => panic!("wrong size accepted: {other:?}"),
    }
    let empty = ImageBatch::zeros(0, 64, 64);
    assert!(matches!(
        enc.embed(&empty),
        Err(EncoderError::Images { .. })
    ));
    // A batch whose buffer is not N×H×W×3 (e.g. RGBA) is refused.
    let rgba = ImageBatch {
        n: 1,
        height: 64,
        width: 64,
        data: vec![0; 64 * 64 * 4],
    };
    match enc.embed(&rgba) {
        Err(EncoderError::Images { got, .. }) => assert!(got.contains("16384 bytes"), "{got}"),
        other => panic!("RGBA accepted: {other:?}"),
    }
}

#[test]
fn bad_configurations_name_the_field() {
    let bad = [
        (
            EncoderConfig {
                image_size: 48,
                ..Default::default()
            },
            "image_size",
        ),
        (
            EncoderConfig {
                pool_grids: [4, 2, 3],
                ..Default::default()
            },
            "pool_grids",
        ),
        (
            EncoderConfig {
                neck_channels: 0,
                ..Default::default()
            },
            "neck_channels",
        ),
        (
            EncoderConfig {
                neck_depth: 0,
                ..Default::default()
            },
            "neck_depth",
        ),
        (
            EncoderConfig {
                backbone_channels: [8, 0, 32, 64, 64],
                ..Default::default()
            },
            "backbone_channels",
        ),
    ];
    for (cfg, field) in bad {
        match cfg.validate() {
            Err(EncoderError::Config { field: f, .. }) => assert_eq!(f, field),
            other => panic!("{field}: {other:?}"),
        }
        assert!(Encoder::new(cfg, 0).is_err());
    }
}

#[test]
fn chunked_batches_embed_like_small_ones() {
    let enc = Encoder::new(EncoderConfig::default(), 4).expect("encoder");
    let all = batch(70, 64);
    let z = enc.embed_vec(&all).expect("embed 70");
    let d = enc.config().embedding_dim();
    let tail =
        ImageBatch::from_raw(6, 64, 64, all.data[64 * 64 * 64 * 3..].to_vec()).expect("tail");
    let zt = enc.embed_vec(&tail).expect("embed 6");
    assert_eq!(z.len(), 70 * d);
    for (a, b) in z[64 * d..].iter().zip(&zt) {
        assert!((a - b).abs() < 1e-6, "{a} vs {b}");
    }
}

/// `Pooling::Gated` by hand: per pooling square, the mean objectness and
/// the mean of each other channel times its cell's objectness, then the
/// l2 norm over the concatenation.
#[test]
fn gated_pooling_weights_box_and_corner_channels_by_objectness() {
    use byol_encoder::{HEAD_CHANNELS, Pooling, images_to_tensor};
    let enc = Encoder::new(EncoderConfig::default(), 5)
        .expect("encoder")
        .with_pooling(Pooling::Gated);
    let imgs = batch(2, 64);
    let x = images_to_tensor(&imgs, enc.config(), enc.device()).expect("tensor");
    let heads = enc.net().forward(&x).expect("forward");
    let z = enc.net().embedding(&heads).expect("embedding");
    let z = z.to_vec2::<f32>().expect("rows");
    let c = HEAD_CHANNELS;
    for (img, row) in z.iter().enumerate() {
        let mut expect = Vec::new();
        for (t, &g) in heads.levels.iter().zip(&enc.config().pool_grids) {
            let (_, h, w, _) = t.dims4().expect("dims");
            let v = t.get(img).expect("image").to_vec3::<f32>().expect("cells");
            for gy in 0..g {
                for gx in 0..g {
                    let mut acc = vec![0f64; c];
                    for y in gy * h / g..(gy + 1) * h / g {
                        for x in gx * w / g..(gx + 1) * w / g {
                            let p = 1.0 / (1.0 + (-v[y][x][0] as f64).exp());
                            acc[0] += p;
                            for k in 1..c {
                                acc[k] += p * v[y][x][k] as f64;
                            }
                        }
                    }
                    let cells = (h / g * (w / g)) as f64;
                    expect.extend(acc.iter().map(|a| a / cells));
                }
            }
        }
        let norm = expect.iter().map(|v| v * v).sum::<f64>().sqrt();
        assert_eq!(row.len(), expect.len());
        for (k, (&a, b)) in row.iter().zip(&expect).enumerate() {
            assert!(
                (a as f64 - b / norm).abs() < 1e-5,
                "dim {k}: {a} vs {}",
                b / norm
            );
        }
    }
    // The mean read-out of the same weights differs.
    let mean = enc.with_pooling(Pooling::Mean);
    assert_ne!(mean.embed_vec(&imgs).expect("mean"), z.concat());
}

/// A configuration written before `pooling` existed reads as `Mean`; the
/// names parse and print back; a wrong name is a typed error naming it.
#[test]
fn pooling_parses_and_defaults_to_mean() {
    use byol_encoder::Pooling;
    let old = r#"{"image_size":64,"backbone_channels":[8,16,32,64,64],"neck_channels":32,"pool_grids":[2,2,2]}"#;
    let cfg: EncoderConfig = serde_json::from_str(old).expect("old config");
    assert_eq!(cfg.pooling, Pooling::Mean);
    for p in [Pooling::Mean, Pooling::Gated] {
        assert_eq!(p.to_string().parse::<Pooling>().expect("parse"), p);
    }
    match "max".parse::<Pooling>() {
        Err(EncoderError::Config { field, reason }) => {
            assert_eq!(field, "pooling");
            assert!(reason.contains("max"), "{reason}");
        }
        other => panic!("`max` accepted: {other:?}"),
    }
}

/// `forward` is its input's standardisation then `forward_standardised`;
/// a standardised input of the wrong shape is refused.
#[test]
fn forward_is_standardise_then_forward_standardised() {
    let enc = Encoder::new(EncoderConfig::default(), 5).expect("encoder");
    let images = batch(2, 64);
    let x = byol_encoder::images_to_tensor(&images, enc.config(), enc.device()).expect("tensor");
    let net = enc.net();
    let a = net.forward(&x).expect("forward");
    let b = net
        .forward_standardised(&net.standardise(&x).expect("standardise"))
        .expect("forward_standardised");
    for (ta, tb) in a.levels.iter().zip(&b.levels) {
        let (va, vb) = (
            ta.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            tb.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
        );
        assert_eq!(va, vb);
    }
    let wrong = candle_core::Tensor::zeros((1, 32, 32, 3), candle_core::DType::F32, enc.device())
        .expect("zeros");
    match net.forward_standardised(&wrong) {
        Err(EncoderError::Images { got, .. }) => assert!(got.contains("32"), "{got}"),
        other => panic!("expected an Images error, got {:?}", other.map(|_| ())),
    }
}

/// A configuration written before `neck` existed reads as `TopDown`; the
/// names parse and print back, as in JSON; a wrong name is a typed error
/// naming it.
#[test]
fn neck_parses_and_defaults_to_top_down() {
    use byol_encoder::Neck;
    let old = r#"{"image_size":64,"backbone_channels":[8,16,32,64,64],"neck_channels":32,"pool_grids":[2,2,2],"pooling":"mean"}"#;
    let cfg: EncoderConfig = serde_json::from_str(old).expect("old config");
    assert_eq!(cfg.neck, Neck::TopDown);
    for n in [Neck::TopDown, Neck::Lateral, Neck::TopDown16] {
        assert_eq!(n.to_string().parse::<Neck>().expect("parse"), n);
        // The configuration files spell it as the command line does.
        assert_eq!(serde_json::to_string(&n).expect("json"), format!("\"{n}\""));
    }
    match "bottom-up".parse::<Neck>() {
        Err(EncoderError::Config { field, reason }) => {
            assert_eq!(field, "neck");
            assert!(reason.contains("bottom-up"), "{reason}");
        }
        other => panic!("`bottom-up` accepted: {other:?}"),
    }
}

/// Each neck keeps a cell to its receptive field. Stride-8 rows 0–2 see
/// the image's top 32 rows through C3 alone, top 48 through N4 and all of
/// it through N5; stride-16 row 1 sees the top 48 rows through C4 and all
/// of it through N5. Replacing the rows from 40 (or 48) down leaves them
/// as they were exactly when the neck has no path that reaches there.
#[test]
fn each_neck_keeps_each_cell_to_its_receptive_field() {
    use byol_encoder::Neck;
    let images = batch(1, 64);
    for neck in [Neck::TopDown, Neck::Lateral, Neck::TopDown16] {
        let cfg = EncoderConfig {
            neck,
            ..EncoderConfig::default()
        };
        let enc = Encoder::new(cfg, 9).expect("encoder");
        let net = enc.net();
        let x = byol_encoder::images_to_tensor(&images, enc.config(), enc.device()).expect("x");
        let y = net.standardise(&x).expect("standardise");
        // (level, its rows, first image row replaced by a bright bar,
        // whether the rows should stay as they were).
        let cases = [
            (0, 0..3, 40, neck == Neck::Lateral),
            (1, 1..2, 48, neck != Neck::TopDown),
        ];
        for (level, rows, from, unchanged) in cases {
            let top = y.narrow(1, 0, from).expect("top");
            let bar = (y
                .narrow(1, from, 64 - from)
                .expect("bottom")
                .ones_like()
                .expect("ones")
                * 3.0)
                .expect("bar");
            let changed = candle_core::Tensor::cat(&[top, bar], 1).expect("cat");
            let read = |h: &byol_encoder::HeadOutputs| {
                h.levels[level]
                    .narrow(1, rows.start, rows.len())
                    .and_then(|t| t.flatten_all())
                    .and_then(|t| t.to_vec1::<f32>())
                    .expect("rows")
            };
            let a = read(&net.forward_standardised(&y).expect("a"));
            let b = read(&net.forward_standardised(&changed).expect("b"));
            assert_eq!(
                a == b,
                unchanged,
                "{neck} neck, level {level} rows {rows:?}, image rows {from}.. replaced: unchanged = {}",
                a == b
            );
        }
    }
}

/// A deeper neck adds `neck.{3,4}_{k}` (3×3, neck channels to neck
/// channels), saves and loads with them, and a file without them is a
/// typed error naming the first one missing.
#[test]
fn a_deeper_neck_has_named_layers_that_round_trip() {
    let cfg = EncoderConfig {
        neck_depth: 3,
        ..EncoderConfig::default()
    };
    let enc = Encoder::new(cfg.clone(), 2).expect("encoder");
    let names: Vec<String> = {
        let data = enc.varmap().data().lock().expect("lock");
        let mut v: Vec<String> = data.keys().cloned().collect();
        v.sort();
        v
    };
    for l in [3, 4] {
        for k in [1, 2] {
            let name = format!("neck.{l}_{k}.weight");
            assert!(names.contains(&name), "{name} missing from {names:?}");
        }
    }
    let shallow = Encoder::new(EncoderConfig::default(), 2).expect("shallow");
    assert_eq!(
        names.len(),
        shallow.varmap().data().lock().expect("lock").len() + 8
    );
    let dir = std::env::temp_dir().join(format!("neck-depth-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let path = dir.join("deep.safetensors");
    enc.save(&path).expect("save");
    let back = Encoder::load(&path).expect("load");
    assert_eq!(back.config(), &cfg);
    let images = batch(3, 64);
    assert_eq!(
        enc.embed_vec(&images).expect("a"),
        back.embed_vec(&images).expect("b")
    );
    // The shallow network's tensors under the deep configuration.
    let tensors = byol_encoder::encoder::var_tensors(shallow.varmap()).expect("shallow tensors");
    byol_encoder::checkpoint::save_set(
        &path,
        &tensors,
        &serde_json::to_string(&cfg).expect("json"),
        None,
    )
    .expect("rewrite");
    match Encoder::load(&path) {
        Err(EncoderError::MissingTensor { name, .. }) => {
            assert!(name.starts_with("neck.") && name.contains('_'), "{name}")
        }
        other => panic!("missing layers accepted: {other:?}"),
    }
    std::fs::remove_dir_all(&dir).ok();
}
