//! Stepping many quadrotors at once with rayon.
//!
//! Each quadrotor is stepped by the same sequential code whatever thread it
//! lands on, so results are bit-for-bit identical for any thread count.

use rayon::prelude::*;

use crate::error::{QuadError, Result};
use crate::model::{Command, QuadModel, QuadState, StepOutput};

/// Work items handed to one rayon task; large enough to amortise scheduling.
const MIN_CHUNK: usize = 32;

impl QuadModel {
    /// Steps every `states[i]` under `cmds[i]` for `dt_s`, writing
    /// `outputs[i]`, in parallel.
    ///
    /// Commands are checked first: if any is non-finite, the error names its
    /// index and **no** state is stepped. If a step produces a non-finite
    /// state, that quadrotor keeps its previous state, the others are
    /// stepped, and the error names the lowest failing index.
    pub fn step_batch(
        &self,
        states: &mut [QuadState],
        cmds: &[Command],
        dt_s: f64,
        outputs: &mut [StepOutput],
    ) -> Result<()> {
        let n = states.len();
        if cmds.len() != n {
            return Err(QuadError::BatchLength {
                what: "cmds",
                expected: n,
                got: cmds.len(),
            });
        }
        if outputs.len() != n {
            return Err(QuadError::BatchLength {
                what: "outputs",
                expected: n,
                got: outputs.len(),
            });
        }
        for (index, c) in cmds.iter().enumerate() {
            c.check_finite().map_err(|e| QuadError::InBatch {
                index,
                source: Box::new(e),
            })?;
        }
        let first_err = states
            .par_iter_mut()
            .zip(cmds.par_iter())
            .zip(outputs.par_iter_mut())
            .with_min_len(MIN_CHUNK)
            .enumerate()
            .filter_map(|(index, ((s, c), o))| match self.step(s, c, dt_s) {
                Ok(out) => {
                    *o = out;
                    None
                }
                Err(e) => Some(QuadError::InBatch {
                    index,
                    source: Box::new(e),
                }),
            })
            .min_by_key(|e| match e {
                QuadError::InBatch { index, .. } => *index,
                _ => usize::MAX,
            });
        match first_err {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }
}
