//! Loading the weights shipped in `models/`.

use anyhow::{Context, Result};
use byol_encoder::Encoder;
use policy_tcn::{TcnStudent, VisionStudent};
use race_env::Track;

/// The shipped vision student of `track` (`models/student-<track>.safetensors`)
/// with the encoder its manifest names (`models/encoder.safetensors` when
/// the manifest says nothing), or `None` when no student is shipped. Also
/// returns a description of what was loaded.
pub fn shipped_student(track: &Track) -> Result<Option<(VisionStudent, String)>> {
    let path = format!("models/student-{}.safetensors", track.name);
    if !std::path::Path::new(&path).exists() {
        return Ok(None);
    }
    student_from(&path).map(Some)
}

/// The vision student checkpoint at `path` with the encoder its manifest
/// (`<path stem>-manifest.json`) names (`models/encoder.safetensors` when
/// the manifest says nothing), and a description of what was loaded.
pub fn student_from(path: &str) -> Result<(VisionStudent, String)> {
    let manifest = path.replace(".safetensors", "-manifest.json");
    let enc_path = std::fs::read_to_string(&manifest)
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| v["encoder"].as_str().map(String::from))
        .unwrap_or_else(|| "models/encoder.safetensors".into());
    let tcn = TcnStudent::load(path).with_context(|| format!("loading {path}"))?;
    let encoder = Encoder::load(&enc_path).with_context(|| format!("loading {enc_path}"))?;
    let what = format!("vision student from {path} (encoder {enc_path})");
    Ok((VisionStudent::new(tcn, encoder)?, what))
}
