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
