//! Checkpoint files written as one unit, shared by this crate's encoder
//! and `policy-tcn`'s teacher and student.
//!
//! A checkpoint is one safetensors file: the tensors, and in its header's
//! `__metadata__` the model's configuration ([`CONFIG_KEY`]) and, when the
//! trainer gives one, its model card ([`CARD_KEY`]). The file is written
//! to a temporary sibling, synced and renamed over `path`
//! ([`write_atomic`]), so an interrupt or a full disk leaves either the old
//! checkpoint or the new one, never a mix, and no temporary file (it is
//! removed when the write fails). The `path.json` configuration and
//! `<stem>-manifest.json` card beside it are readable copies; loaders take
//! what the weights file embeds and fall back to the copies only for
//! checkpoints written before the embedding.

use std::collections::HashMap;
use std::io::{Read, Write};
use std::path::Path;

use candle_core::Tensor;

/// Metadata key of the embedded configuration (JSON).
pub const CONFIG_KEY: &str = "config";
/// Metadata key of the embedded model card (JSON).
pub const CARD_KEY: &str = "card";

/// Writes `bytes` to `path` as one unit: a temporary file in the same
/// directory (created if missing), synced, then renamed over `path`. On an
/// error nothing at `path` changes and the temporary file is removed.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = match path.parent().filter(|d| !d.as_os_str().is_empty()) {
        Some(d) => d,
        None => Path::new("."),
    };
    std::fs::create_dir_all(dir)?;
    let mut builder = tempfile::Builder::new();
    builder.prefix(".ckpt-").suffix(".tmp");
    // The mode of a file `std::fs::write` would create (0o666 less the
    // umask), not the temporary file's private 0o600.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o666));
    }
    let mut tmp = builder.tempfile_in(dir)?;
    tmp.write_all(bytes)?;
    tmp.as_file().sync_all()?;
    tmp.persist(path).map_err(|e| e.error)?;
    Ok(())
}

/// Serialises `tensors` with `metadata` in the safetensors header and
/// writes the file with [`write_atomic`].
pub fn save_tensors(
    path: &Path,
    tensors: &HashMap<String, Tensor>,
    metadata: HashMap<String, String>,
) -> std::io::Result<()> {
    let bytes = safetensors::serialize(tensors.iter(), Some(metadata))
        .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e.to_string()))?;
    write_atomic(path, &bytes)
}

/// The safetensors header metadata of the file at `path` (empty when it
/// has none); reads the header only.
pub fn read_metadata(path: &Path) -> std::io::Result<HashMap<String, String>> {
    let bad = |why: String| std::io::Error::new(std::io::ErrorKind::InvalidData, why);
    let mut f = std::fs::File::open(path)?;
    let mut n = [0u8; 8];
    f.read_exact(&mut n)?;
    let n = u64::from_le_bytes(n);
    let file_len = f.metadata()?.len();
    if n > 100_000_000 || n + 8 > file_len {
        return Err(bad(format!(
            "not a safetensors file: header of {n} bytes in a file of {file_len}"
        )));
    }
    let mut header = vec![0u8; n as usize];
    f.read_exact(&mut header)?;
    let json: serde_json::Value = serde_json::from_slice(&header)
        .map_err(|e| bad(format!("not a safetensors header: {e}")))?;
    let mut out = HashMap::new();
    if let Some(meta) = json.get("__metadata__").and_then(|m| m.as_object()) {
        for (k, v) in meta {
            if let Some(s) = v.as_str() {
                out.insert(k.clone(), s.to_string());
            }
        }
    }
    Ok(out)
}

/// The copy of a checkpoint's configuration beside it: `path` with
/// extension `json`.
pub fn config_copy_path(path: &Path) -> std::path::PathBuf {
    path.with_extension("json")
}

/// The copy of a checkpoint's model card beside it:
/// `<stem>-manifest.json`.
pub fn card_copy_path(path: &Path) -> std::path::PathBuf {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!("{stem}-manifest.json"))
}

/// The configuration JSON of the checkpoint at `path`: the embedded one,
/// else (older checkpoints) the `path.json` copy.
pub fn read_config_text(path: &Path) -> Result<String, (std::path::PathBuf, std::io::Error)> {
    let meta = read_metadata(path).map_err(|e| (path.to_path_buf(), e))?;
    if let Some(c) = meta.get(CONFIG_KEY) {
        return Ok(c.clone());
    }
    let copy = config_copy_path(path);
    std::fs::read_to_string(&copy).map_err(|e| (copy, e))
}

/// The model card JSON of the checkpoint at `path`: the embedded one, else
/// (older checkpoints) the `<stem>-manifest.json` copy; `None` when neither
/// exists. A missing weights file falls back to the copy too (the card
/// then describes weights that are not there; loading them will say so).
pub fn read_card_text(path: &Path) -> Result<Option<String>, (std::path::PathBuf, std::io::Error)> {
    match read_metadata(path) {
        Ok(meta) => {
            if let Some(c) = meta.get(CARD_KEY) {
                return Ok(Some(c.clone()));
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err((path.to_path_buf(), e)),
    }
    let copy = card_copy_path(path);
    match std::fs::read_to_string(&copy) {
        Ok(t) => Ok(Some(t)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err((copy, e)),
    }
}

/// Saves a checkpoint set: `tensors` with `config_json` (and `card_json`)
/// embedded, written as one unit; then the readable copies beside it, each
/// written atomically too.
pub fn save_set(
    path: &Path,
    tensors: &HashMap<String, Tensor>,
    config_json: &str,
    card_json: Option<&str>,
) -> Result<(), (std::path::PathBuf, std::io::Error)> {
    let mut meta = HashMap::new();
    meta.insert(CONFIG_KEY.to_string(), config_json.to_string());
    if let Some(c) = card_json {
        meta.insert(CARD_KEY.to_string(), c.to_string());
    }
    save_tensors(path, tensors, meta).map_err(|e| (path.to_path_buf(), e))?;
    let copy = config_copy_path(path);
    write_atomic(&copy, config_json.as_bytes()).map_err(|e| (copy, e))?;
    if let Some(c) = card_json {
        let copy = card_copy_path(path);
        write_atomic(&copy, c.as_bytes()).map_err(|e| (copy, e))?;
    }
    Ok(())
}
