//! Checkpoint files shared by the teacher and the student: weights,
//! normalisation statistics, the configuration and (from a trainer) the
//! model card in one `X.safetensors` written as one unit
//! ([`byol_encoder::checkpoint`]), with readable copies of the
//! configuration (`X.json`) and card (`X-manifest.json`) beside it;
//! loading checks every variable's name, shape and finiteness.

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

/// Writes `varmap`, `norm`, `cfg` and `card_json` to `path` as one unit,
/// then the readable copies; a model with a non-finite weight or statistic
/// is an error and nothing is written.
pub(crate) fn save(
    path: &Path,
    varmap: &VarMap,
    norm: &RunningNorm,
    cfg: &impl Serialize,
    device: &Device,
    card_json: Option<&str>,
) -> Result<()> {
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
    let json = serde_json::to_string_pretty(cfg).map_err(|e| PolicyError::Config(e.to_string()))?;
    byol_encoder::checkpoint::save_set(path, &tensors, &json, card_json).map_err(|(p, e)| io(&p, e))
}

/// Reads the configuration of the checkpoint at `path` (embedded; for
/// older checkpoints the `path.json` copy).
pub(crate) fn read_config<C: DeserializeOwned>(path: &Path) -> Result<C> {
    let text = byol_encoder::checkpoint::read_config_text(path).map_err(|(p, e)| io(&p, e))?;
    serde_json::from_str(&text)
        .map_err(|e| PolicyError::Config(format!("configuration of {}: {e}", path.display())))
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
