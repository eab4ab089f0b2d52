//! Running mean/variance of observations (Welford/Chan, in f64), applied as
//! `clip((x − μ)/sqrt(σ² + ε), ±10)` and saved with the model.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{Device, Tensor};

use crate::error::{PolicyError, Result};

/// Running per-dimension observation statistics.
#[derive(Clone, Debug, PartialEq)]
pub struct RunningNorm {
    /// Per-dimension mean.
    pub mean: Vec<f64>,
    /// Per-dimension (population) variance.
    pub var: Vec<f64>,
    /// Number of samples seen (starts at a tiny ε so division is safe).
    pub count: f64,
}

const EPS: f64 = 1e-8;
const CLIP: f32 = 10.0;

impl RunningNorm {
    /// Statistics of `dim` dimensions: mean 0, variance 1, no samples.
    pub fn new(dim: usize) -> Self {
        Self {
            mean: vec![0.0; dim],
            var: vec![1.0; dim],
            count: 1e-4,
        }
    }

    /// Number of dimensions.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Merges a flat batch `[B × dim]` into the statistics (parallel
    /// algorithm of Chan et al.).
    pub fn update(&mut self, batch: &[f32]) {
        let d = self.dim();
        let b = batch.len() / d;
        if b == 0 {
            return;
        }
        let mut m = vec![0.0f64; d];
        for row in batch.chunks_exact(d) {
            for (mi, &x) in m.iter_mut().zip(row) {
                *mi += x as f64;
            }
        }
        for mi in &mut m {
            *mi /= b as f64;
        }
        let mut v = vec![0.0f64; d];
        for row in batch.chunks_exact(d) {
            for k in 0..d {
                let e = row[k] as f64 - m[k];
                v[k] += e * e;
            }
        }
        let bn = b as f64;
        let total = self.count + bn;
        for k in 0..d {
            let delta = m[k] - self.mean[k];
            let m2 = self.var[k] * self.count + v[k] + delta * delta * self.count * bn / total;
            self.mean[k] += delta * bn / total;
            self.var[k] = m2 / total;
        }
        self.count = total;
    }

    /// Normalises a flat batch (statistics unchanged).
    pub fn normalize(&self, batch: &[f32]) -> Vec<f32> {
        self.normalize_with_floor(batch, 0.0)
    }

    /// Normalises a flat batch dividing by at least `min_std`: a dimension
    /// that barely varies in the data seen (an image region that rarely
    /// holds a gate) is not blown up to unit variance.
    pub fn normalize_with_floor(&self, batch: &[f32], min_std: f64) -> Vec<f32> {
        let inv = self.inv_std_with_floor(min_std);
        let mut out = Vec::with_capacity(batch.len());
        for row in batch.chunks(self.dim()) {
            self.extend_normalized(row, &inv, &mut out);
        }
        out
    }

    /// The per-dimension factors [`RunningNorm::normalize_with_floor`]
    /// multiplies by, `1 / max(std, min_std)`: computed once, they
    /// normalise any number of rows ([`RunningNorm::extend_normalized`]).
    pub fn inv_std_with_floor(&self, min_std: f64) -> Vec<f64> {
        self.var
            .iter()
            .map(|v| 1.0 / (v + EPS).sqrt().max(min_std))
            .collect()
    }

    /// Appends `row` (at most [`RunningNorm::dim`] values) normalised with
    /// the factors `inv` of [`RunningNorm::inv_std_with_floor`] to `out`:
    /// the values [`RunningNorm::normalize_with_floor`] gives.
    ///
    /// # Panics
    /// If `row` is longer than [`RunningNorm::dim`] or `inv` is not of that
    /// length: values would be dropped.
    pub fn extend_normalized(&self, row: &[f32], inv: &[f64], out: &mut Vec<f32>) {
        assert!(
            row.len() <= self.dim() && inv.len() == self.dim(),
            "extend_normalized: a row of {} values and {} factors for a normaliser of {} dimensions",
            row.len(),
            inv.len(),
            self.dim()
        );
        out.extend(
            row.iter()
                .zip(&self.mean)
                .zip(inv)
                .map(|((&x, &m), &i)| (((x as f64 - m) * i) as f32).clamp(-CLIP, CLIP)),
        );
    }

    /// As tensors `obs_norm.mean`, `obs_norm.var`, `obs_norm.count`.
    pub fn to_tensors(&self, device: &Device) -> Result<Vec<(String, Tensor)>> {
        Ok(vec![
            (
                "obs_norm.mean".into(),
                Tensor::new(self.mean.as_slice(), device)?,
            ),
            (
                "obs_norm.var".into(),
                Tensor::new(self.var.as_slice(), device)?,
            ),
            ("obs_norm.count".into(), Tensor::new(&[self.count], device)?),
        ])
    }

    /// Reads the tensors written by [`RunningNorm::to_tensors`].
    pub fn from_tensors(
        tensors: &HashMap<String, Tensor>,
        dim: usize,
        path: &Path,
    ) -> Result<Self> {
        let get = |name: &str, len: usize| -> Result<Vec<f64>> {
            let t = tensors
                .get(name)
                .ok_or_else(|| PolicyError::MissingTensor {
                    name: name.into(),
                    path: path.display().to_string(),
                })?;
            if t.dims() != [len] {
                return Err(PolicyError::TensorShape {
                    name: name.into(),
                    expected: vec![len],
                    got: t.dims().to_vec(),
                });
            }
            Ok(t.to_dtype(candle_core::DType::F64)?.to_vec1()?)
        };
        let count = get("obs_norm.count", 1)?[0];
        Ok(Self {
            mean: get("obs_norm.mean", dim)?,
            var: get("obs_norm.var", dim)?,
            count,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batched_updates_match_the_whole_sample_statistics() {
        let data: Vec<f32> = (0..600)
            .map(|i| ((i * 37 % 101) as f32) * 0.1 + (i % 3) as f32)
            .collect();
        let mut n = RunningNorm::new(3);
        for chunk in data.chunks(3 * 20) {
            n.update(chunk);
        }
        for k in 0..3 {
            let col: Vec<f64> = data.iter().skip(k).step_by(3).map(|&x| x as f64).collect();
            let m = col.iter().sum::<f64>() / col.len() as f64;
            let v = col.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / col.len() as f64;
            assert!((n.mean[k] - m).abs() < 1e-3, "{k}: {} vs {m}", n.mean[k]);
            assert!((n.var[k] - v).abs() < 1e-2 * v, "{k}: {} vs {v}", n.var[k]);
        }
    }

    /// Row by row with the factors computed once, the values are the
    /// per-element formula's: (x − mean) / max(std, floor), clipped.
    #[test]
    fn normalised_rows_equal_the_elementwise_formula() {
        let data: Vec<f32> = (0..300)
            .map(|i| ((i * 53 % 97) as f32) * 0.3 - 9.0)
            .collect();
        let mut n = RunningNorm::new(5);
        n.update(&data[..150]);
        n.var[4] = 1e-6; // a dimension that barely varies: the floor applies
        let batch: Vec<f32> = data[150..].iter().map(|x| x * 40.0).collect();
        for floor in [0.0, 0.5] {
            let got = n.normalize_with_floor(&batch, floor);
            assert_eq!(got.len(), batch.len());
            for (i, (&g, &x)) in got.iter().zip(&batch).enumerate() {
                let k = i % 5;
                let want = ((x as f64 - n.mean[k]) / (n.var[k] + EPS).sqrt().max(floor)) as f32;
                let want = want.clamp(-CLIP, CLIP);
                assert!(
                    (g - want).abs() <= 1e-6 * want.abs().max(1.0),
                    "{i}: {g} vs {want}"
                );
            }
            let mut rows = Vec::new();
            let inv = n.inv_std_with_floor(floor);
            for row in batch.chunks(5) {
                n.extend_normalized(row, &inv, &mut rows);
            }
            assert_eq!(rows, got);
        }
        assert!(
            n.normalize_with_floor(&batch, 0.0)
                .iter()
                .any(|v| v.abs() == CLIP)
        );
    }
}
