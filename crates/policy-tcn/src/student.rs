//! The vision student as a [`race_env::Policy`]: frozen image encoder →
//! per-env history of `[z_t, s̄_t]` → TCN → action.

use byol_encoder::Encoder;
use gate_render::ImageBatch;
use race_env::{Policy, PolicyInput, RaceError, STUDENT_STATE_DIM};

use crate::error::{PolicyError, Result};
use crate::tcn::{StepHistory, TcnStudent};

/// A TCN student with its frozen encoder and per-env histories.
pub struct VisionStudent {
    /// The network.
    pub tcn: TcnStudent,
    /// The frozen image encoder.
    pub encoder: Encoder,
    history: StepHistory,
    name: String,
}

impl std::fmt::Debug for VisionStudent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VisionStudent")
            .field("tcn", &self.tcn)
            .finish_non_exhaustive()
    }
}

impl VisionStudent {
    /// Pairs a student with an encoder, checking that the student reads the
    /// encoder's embedding size and the env's student-state layout; a
    /// mismatch is [`PolicyError::Incompatible`] naming both sides.
    pub fn new(tcn: TcnStudent, encoder: Encoder) -> Result<Self> {
        let cfg = tcn.config();
        let d = encoder.config().embedding_dim();
        if cfg.embedding_dim != d {
            return Err(PolicyError::Incompatible {
                what: "embedding size".into(),
                student: format!("{} (student checkpoint)", cfg.embedding_dim),
                other: format!(
                    "{d} (encoder, image_size {}, pool_grids {:?})",
                    encoder.config().image_size,
                    encoder.config().pool_grids
                ),
            });
        }
        if cfg.state_dim != STUDENT_STATE_DIM {
            return Err(PolicyError::Incompatible {
                what: "student state size".into(),
                student: format!("{} (student checkpoint)", cfg.state_dim),
                other: format!("{STUDENT_STATE_DIM} (race_env::STUDENT_LAYOUT)"),
            });
        }
        let history = StepHistory::new(0, cfg.history, cfg.input_dim());
        Ok(Self {
            tcn,
            encoder,
            history,
            name: "student".into(),
        })
    }

    /// Sets the name used in reports (default `student`).
    pub fn with_name(mut self, name: impl Into<String>) -> Self {
        self.name = name.into();
        self
    }

    fn ensure_envs(&mut self, n: usize) {
        if self.history.len() != n {
            let cfg = self.tcn.config();
            self.history = StepHistory::new(n, cfg.history, cfg.input_dim());
        }
    }

    /// The per-step inputs `[z_t, s̄_t]` of a batch (`n × input_dim`): the
    /// frozen encoder's embedding of each image beside its student state.
    pub fn step_features(&self, images: &ImageBatch, student_state: &[f32]) -> Result<Vec<f32>> {
        let n = images.n;
        if student_state.len() != n * STUDENT_STATE_DIM {
            return Err(PolicyError::Shape {
                what: "student states".into(),
                expected: format!(
                    "{} floats ({n} envs × {STUDENT_STATE_DIM})",
                    n * STUDENT_STATE_DIM
                ),
                got: format!("{}", student_state.len()),
            });
        }
        let z = self
            .encoder
            .embed_vec(images)
            .map_err(|e| PolicyError::Config(format!("encoder: {e}")))?;
        let d = self.tcn.config().embedding_dim;
        let mut out = Vec::with_capacity(n * (d + STUDENT_STATE_DIM));
        for i in 0..n {
            out.extend_from_slice(&z[i * d..(i + 1) * d]);
            out.extend_from_slice(
                &student_state[i * STUDENT_STATE_DIM..(i + 1) * STUDENT_STATE_DIM],
            );
        }
        Ok(out)
    }

    /// Appends one step of features (`n × input_dim`) to the histories.
    pub fn push(&mut self, features: &[f32]) {
        let c = self.tcn.config().input_dim();
        let n = features.len() / c;
        self.ensure_envs(n);
        for i in 0..n {
            self.history.push(i, &features[i * c..(i + 1) * c]);
        }
    }

    /// The current windows of every env, `[n × history × input_dim]`.
    pub fn windows(&self) -> Vec<f32> {
        self.history.windows()
    }

    /// Actions (`n × 4`) from the current histories.
    pub fn act_from_history(&self, actions: &mut [f32]) -> Result<()> {
        let x = self.tcn.normalized_windows(&self.history.windows())?;
        let a: Vec<f32> = self.tcn.forward(&x)?.action.flatten_all()?.to_vec1()?;
        if a.len() != actions.len() {
            return Err(PolicyError::Shape {
                what: "action buffer".into(),
                expected: format!("{}", a.len()),
                got: format!("{}", actions.len()),
            });
        }
        actions.copy_from_slice(&a);
        Ok(())
    }

    /// Forgets env `i`'s past.
    pub fn reset_env(&mut self, i: usize) {
        if i < self.history.len() {
            self.history.reset(i);
        }
    }
}

impl Policy for VisionStudent {
    fn name(&self) -> String {
        self.name.clone()
    }

    fn needs_images(&self) -> bool {
        true
    }

    fn act(&mut self, input: &PolicyInput<'_>, actions: &mut [f32]) -> race_env::Result<()> {
        let err = |e: PolicyError| RaceError::Policy {
            policy: "student".into(),
            message: e.to_string(),
        };
        let images = input.images.ok_or_else(|| RaceError::Policy {
            policy: "student".into(),
            message: "needs camera images".into(),
        })?;
        self.ensure_envs(input.n);
        let f = self
            .step_features(images, input.student_state)
            .map_err(err)?;
        self.push(&f);
        self.act_from_history(actions).map_err(err)
    }

    fn reset(&mut self, env: usize) {
        self.reset_env(env);
    }
}
