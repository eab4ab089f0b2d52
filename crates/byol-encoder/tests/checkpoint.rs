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

    // Same file, a configuration with a wider neck.
    let wide = EncoderConfig {
        neck_channels: 48,
        ..Default::default()
    };
    std::fs::write(
        path.with_extension("json"),
        serde_json::to_string(&wide).expect("json"),
    )
    .expect("write");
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
