//! Checkpoint files shared by the teacher and the student: weights plus
//! normalisation statistics in `X.safetensors`, the configuration in
//! `X.json`; loading checks every variable's name and shape.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor};
use candle_nn::VarMap;
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::error::{PolicyError, Result};
use crate::normalizer::RunningNorm;

fn io(p: &Path, e: impl std::fmt::Display) -> PolicyError {
    PolicyError::Io {
        path: p.display().to_string(),
        message: e.to_string(),
    }
}

/// Errors when `t` holds a non-finite value (or, with `non_negative`, a
/// negative one).
pub(crate) fn check_finite(t: &Tensor, name: &str, path: &Path, non_negative: bool) -> Result<()> {
    let v = t.flatten_all()?.to_dtype(DType::F64)?.to_vec1::<f64>()?;
    let bad = v.iter().filter(|x| !x.is_finite()).count();
    if bad > 0 {
        return Err(PolicyError::NonFiniteTensor {
            name: name.into(),
            path: path.display().to_string(),
            what: format!("holds {bad} non-finite values"),
        });
    }
    if non_negative && let Some(x) = v.iter().find(|x| **x < 0.0) {
        return Err(PolicyError::NonFiniteTensor {
            name: name.into(),
            path: path.display().to_string(),
            what: format!("holds a negative variance ({x})"),
        });
    }
    Ok(())
}

/// Writes `varmap` and `norm` to `path` and `cfg` to `path.json`; a model
/// with a non-finite weight or statistic is an error and nothing is
/// written.
pub(crate) fn save(
    path: &Path,
    varmap: &VarMap,
    norm: &RunningNorm,
    cfg: &impl Serialize,
    device: &Device,
) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    }
    let mut tensors: HashMap<String, Tensor> = HashMap::new();
    for (name, var) in varmap
        .data()
        .lock()
        .map_err(|_| PolicyError::Config("var map lock poisoned".into()))?
        .iter()
    {
        tensors.insert(name.clone(), var.as_tensor().clone());
    }
    for (name, t) in norm.to_tensors(device)? {
        tensors.insert(name, t);
    }
    let mut names: Vec<&String> = tensors.keys().collect();
    names.sort();
    for name in names {
        check_finite(&tensors[name], name, path, name == "obs_norm.var")?;
    }
    candle_core::safetensors::save(&tensors, path)?;
    let json = serde_json::to_string_pretty(cfg).map_err(|e| PolicyError::Config(e.to_string()))?;
    let cfg_path = path.with_extension("json");
    std::fs::write(&cfg_path, json).map_err(|e| io(&cfg_path, e))?;
    Ok(())
}

/// Reads the configuration beside `path` (`path.json`).
pub(crate) fn read_config<C: DeserializeOwned>(path: &Path) -> Result<C> {
    let cfg_path = path.with_extension("json");
    let text = std::fs::read_to_string(&cfg_path).map_err(|e| io(&cfg_path, e))?;
    serde_json::from_str(&text)
        .map_err(|e| PolicyError::Config(format!("{}: {e}", cfg_path.display())))
}

/// Sets every variable of `varmap` from the tensors in `path` (a missing
/// tensor or a shape mismatch is a typed error naming it) and reads the
/// normalisation statistics of `norm_dim` dimensions.
pub(crate) fn load_into(
    path: &Path,
    varmap: &VarMap,
    norm_dim: usize,
    device: &Device,
) -> Result<RunningNorm> {
    let tensors = candle_core::safetensors::load(path, device).map_err(|e| io(path, e))?;
    {
        let data = varmap
            .data()
            .lock()
            .map_err(|_| PolicyError::Config("var map lock poisoned".into()))?;
        for (name, var) in data.iter() {
            let t = tensors
                .get(name)
                .ok_or_else(|| PolicyError::MissingTensor {
                    name: name.clone(),
                    path: path.display().to_string(),
                })?;
            if t.dims() != var.dims() {
                return Err(PolicyError::TensorShape {
                    name: name.clone(),
                    expected: var.dims().to_vec(),
                    got: t.dims().to_vec(),
                });
            }
            check_finite(t, name, path, false)?;
            var.set(&t.to_dtype(DType::F32)?)?;
        }
    }
    for (name, non_negative) in [
        ("obs_norm.mean", false),
        ("obs_norm.var", true),
        ("obs_norm.count", true),
    ] {
        if let Some(t) = tensors.get(name) {
            check_finite(t, name, path, non_negative)?;
        }
    }
    RunningNorm::from_tensors(&tensors, norm_dim, path)
}
