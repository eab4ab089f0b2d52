//! The training loops of the pipeline, each driven by a recipe
//! ([`crate::recipe`]) and writing a checkpoint with its
//! [`ModelCard`](crate::card::ModelCard): the PPO teacher, the encoder's
//! dataset and training, and the DAgger student.

pub mod dataset;
pub mod encoder;
pub mod student;
pub mod teacher;

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

/// Where a run writes by default: `runs/<recipe stem>.safetensors` (with
/// `-<track>` when the track was overridden), so that no run overwrites a
/// shipped model unless asked to.
pub fn default_out(recipe_file: &Path, track_override: Option<&str>) -> PathBuf {
    let stem = recipe_file
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "model".into());
    let name = match track_override {
        Some(t) => {
            let t = Path::new(t)
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| t.to_string());
            format!("{stem}-{t}")
        }
        None => stem,
    };
    PathBuf::from("runs").join(format!("{name}.safetensors"))
}

/// The training log beside a checkpoint: `<stem>-train.csv`.
pub fn log_path(out: &Path) -> PathBuf {
    let stem = out
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    out.with_file_name(format!("{stem}-train.csv"))
}

/// Creates the training log at `path` (and its directory), with an error
/// naming it.
pub fn create_log(path: &Path) -> Result<std::io::BufWriter<std::fs::File>> {
    if let Some(d) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    let f = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    Ok(std::io::BufWriter::new(f))
}
