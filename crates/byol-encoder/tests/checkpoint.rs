//! Save/load round trip gives identical embeddings; a checkpoint whose
//! shapes disagree with the configuration is a typed error naming the
//! tensor, and a missing file names the path.

use byol_encoder::{Encoder, EncoderConfig, EncoderError};
use gate_render::ImageBatch;

#[test]
fn round_trip_and_mismatch() {
    let dir = std::env::temp_dir().join(format!("byol-ckpt-{}", std::process::id()));
    let path = dir.join("enc.safetensors");
    let enc = Encoder::new(EncoderConfig::default(), 11).expect("encoder");
    enc.save(&path).expect("save");
    let back = Encoder::load(&path).expect("load");
    assert_eq!(back.config(), enc.config());
    let data = (0..4 * 64 * 64 * 3)
        .map(|i| ((i * 13) % 256) as u8)
        .collect();
    let x = ImageBatch::from_raw(4, 64, 64, data).expect("batch");
    assert_eq!(
        enc.embed_vec(&x).expect("a"),
        back.embed_vec(&x).expect("b")
    );

    // The same tensors, with a configuration of a wider neck embedded.
    let wide = EncoderConfig {
        neck_channels: 48,
        ..Default::default()
    };
    let tensors =
        candle_core::safetensors::load(&path, &candle_core::Device::Cpu).expect("tensors");
    byol_encoder::checkpoint::save_set(
        &path,
        &tensors,
        &serde_json::to_string(&wide).expect("json"),
        None,
    )
    .expect("rewrite");
    match Encoder::load(&path) {
        Err(EncoderError::TensorShape { name, .. }) => {
            assert!(
                name.starts_with("head.")
                    || name.starts_with("lateral.")
                    || name.starts_with("neck."),
                "{name}"
            )
        }
        other => panic!("mismatch accepted: {other:?}"),
    }
    match Encoder::load(dir.join("missing.safetensors")) {
        Err(EncoderError::Io { path, .. }) => assert!(path.contains("missing"), "{path}"),
        other => panic!("{other:?}"),
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// The temporary files left in `dir` by checkpoint writes.
fn leftovers(dir: &std::path::Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .expect("dir")
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".tmp"))
        .collect()
}

#[test]
fn a_checkpoint_is_one_unit_and_nan_weights_do_not_load() {
    let dir = std::env::temp_dir().join(format!("byol-unit-{}", std::process::id()));
    let path = dir.join("enc.safetensors");
    let enc = Encoder::new(EncoderConfig::default(), 3).expect("encoder");
    enc.save_with_card(&path, Some(r#"{"kind": "encoder"}"#))
        .expect("save");
    // An interrupt after the weights were written used to leave a 0-byte
    // configuration and card beside them: the weights carry both.
    std::fs::write(path.with_extension("json"), b"").expect("truncate");
    std::fs::write(dir.join("enc-manifest.json"), b"").expect("truncate");
    let back = Encoder::load(&path).expect("loads from the weights file alone");
    assert_eq!(back.config(), enc.config());
    let card = byol_encoder::checkpoint::read_card_text(&path).expect("card");
    assert_eq!(card.as_deref(), Some(r#"{"kind": "encoder"}"#));
    assert!(leftovers(&dir).is_empty(), "{:?}", leftovers(&dir));

    // NaN weights do not load; the error names the tensor and the file.
    let mut tensors =
        candle_core::safetensors::load(&path, &candle_core::Device::Cpu).expect("tensors");
    let name = tensors.keys().min().expect("a tensor").clone();
    let t = &tensors[&name];
    let nan = (t * f64::NAN).expect("nan");
    tensors.insert(name.clone(), nan);
    let bad = dir.join("nan.safetensors");
    byol_encoder::checkpoint::save_set(
        &bad,
        &tensors,
        &serde_json::to_string(enc.config()).expect("json"),
        None,
    )
    .expect("write the poisoned file");
    match Encoder::load(&bad) {
        Err(EncoderError::NonFiniteTensor { name: n, path, .. }) => {
            assert_eq!(n, name);
            assert!(path.contains("nan.safetensors"), "{path}");
        }
        other => panic!("NaN weights loaded: {:?}", other.map(|_| ())),
    }
    std::fs::remove_dir_all(&dir).ok();
}
