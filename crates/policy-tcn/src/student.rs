//! The vision student as a [`race_env::Policy`]: frozen image encoder →
//! per-env history of `[z_t, s̄_t]` → TCN → action.

use byol_encoder::{AugmentConfig, Encoder};
use gate_render::ImageBatch;
use race_env::{Policy, PolicyInput, RaceError, STUDENT_STATE_DIM};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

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
        check_pair(&tcn, &encoder)?;
        let cfg = tcn.config();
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
        step_features(&self.encoder, images, student_state)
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

/// Checks that `tcn` reads `encoder`'s embedding size and the env's
/// student-state layout; a mismatch is [`PolicyError::Incompatible`]
/// naming both sides.
pub(crate) fn check_pair(tcn: &TcnStudent, encoder: &Encoder) -> Result<()> {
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
    Ok(())
}

/// The per-step inputs `[z_t, s̄_t]` of a batch (`n × (d + state)`):
/// `encoder`'s embedding of each image beside its student state.
pub(crate) fn step_features(
    encoder: &Encoder,
    images: &ImageBatch,
    student_state: &[f32],
) -> Result<Vec<f32>> {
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
    let z = encoder
        .embed_vec(images)
        .map_err(|e| PolicyError::Config(format!("encoder: {e}")))?;
    let d = encoder.config().embedding_dim();
    let mut out = Vec::with_capacity(n * (d + STUDENT_STATE_DIM));
    for i in 0..n {
        out.extend_from_slice(&z[i * d..(i + 1) * d]);
        out.extend_from_slice(&student_state[i * STUDENT_STATE_DIM..(i + 1) * STUDENT_STATE_DIM]);
    }
    Ok(out)
}

/// One step of a vision policy's `race_env::Policy::act`: `step` on the
/// camera images of `input`, an error reported as `policy`'s (also when the
/// images are missing).
pub(crate) fn vision_act(
    policy: &str,
    input: &PolicyInput<'_>,
    step: impl FnOnce(&ImageBatch) -> Result<()>,
) -> race_env::Result<()> {
    let fail = |message: String| RaceError::Policy {
        policy: policy.into(),
        message,
    };
    let images = input
        .images
        .ok_or_else(|| fail("needs camera images".into()))?;
    step(images).map_err(|e| fail(e.to_string()))
}

impl Policy for VisionStudent {
    fn name(&self) -> String {
        self.name.clone()
    }

    fn needs_images(&self) -> bool {
        true
    }

    fn act(&mut self, input: &PolicyInput<'_>, actions: &mut [f32]) -> race_env::Result<()> {
        self.ensure_envs(input.n);
        vision_act("student", input, |images| {
            let f = self.step_features(images, input.student_state)?;
            self.push(&f);
            self.act_from_history(actions)
        })
    }

    fn reset(&mut self, env: usize) {
        self.reset_env(env);
    }
}

/// A [`VisionStudent`] that sees every frame through the encoder's
/// training augmentations (random convolution, cutout-color), one draw per
/// episode as in DAgger's augmented rollouts
/// ([`crate::DaggerConfig::augment_prob`]): with `cutout_period_steps > 0`
/// the random convolution is fixed for the episode and the rectangles are
/// redrawn every that many control steps.
///
/// Flown through `race_env::evaluate`, it scores a student on views it was
/// trained to tolerate and not on any test disturbance (blue boxes, random
/// objects, brightness, hue), so it can select among training rounds
/// without looking at the test set. Seeded: each episode's draw comes from
/// `seed` and the order of the episodes' resets.
pub struct AugmentedViews<'a> {
    student: &'a mut VisionStudent,
    augment: AugmentConfig,
    cutout_period_steps: usize,
    rng: SmallRng,
    /// Per env: its episode's augmentation seed and control step.
    episodes: Vec<(u64, usize)>,
    images: ImageBatch,
}

impl std::fmt::Debug for AugmentedViews<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AugmentedViews")
            .field("augment", &self.augment)
            .field("cutout_period_steps", &self.cutout_period_steps)
            .finish_non_exhaustive()
    }
}

impl<'a> AugmentedViews<'a> {
    /// Wraps `student`; every episode is augmented with `augment`.
    pub fn new(
        student: &'a mut VisionStudent,
        augment: AugmentConfig,
        cutout_period_steps: usize,
        seed: u64,
    ) -> Self {
        Self {
            student,
            augment,
            cutout_period_steps,
            rng: SmallRng::seed_from_u64(seed ^ 0xa06_7e57_5eed),
            episodes: Vec::new(),
            images: ImageBatch::default(),
        }
    }

    fn ensure_envs(&mut self, n: usize) {
        while self.episodes.len() < n {
            let seed = self.rng.random();
            self.episodes.push((seed, 0));
        }
    }
}

impl Policy for AugmentedViews<'_> {
    fn name(&self) -> String {
        format!("{} (augmented views)", self.student.name())
    }

    fn needs_images(&self) -> bool {
        true
    }

    fn act(&mut self, input: &PolicyInput<'_>, actions: &mut [f32]) -> race_env::Result<()> {
        let images = input.images.ok_or_else(|| RaceError::Policy {
            policy: self.name(),
            message: "needs camera images".into(),
        })?;
        self.ensure_envs(input.n);
        self.images.clone_from(images);
        let (h, w) = (images.height, images.width);
        let len = h * w * 3;
        for (i, (seed, step)) in self.episodes.iter_mut().take(input.n).enumerate() {
            let px = &mut self.images.data[i * len..(i + 1) * len];
            crate::dagger::augment_frame(
                &self.augment,
                self.cutout_period_steps,
                px,
                h,
                w,
                *seed,
                *step,
            );
            *step += 1;
        }
        let seen = PolicyInput {
            images: Some(&self.images),
            ..*input
        };
        self.student.act(&seen, actions)
    }

    fn reset(&mut self, env: usize) {
        self.ensure_envs(env + 1);
        self.episodes[env] = (self.rng.random(), 0);
        self.student.reset_env(env);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TcnConfig;
    use byol_encoder::EncoderConfig;
    use race_env::TEACHER_OBS_DIM;

    fn student() -> VisionStudent {
        let encoder = Encoder::new(EncoderConfig::default(), 0).unwrap();
        let tcn = TcnStudent::new(
            TcnConfig {
                embedding_dim: encoder.config().embedding_dim(),
                state_dim: STUDENT_STATE_DIM,
                ..Default::default()
            },
            0,
        )
        .unwrap();
        VisionStudent::new(tcn, encoder).unwrap()
    }

    /// Actions of one step from a fresh history, for two envs seeing a
    /// textured frame each.
    fn act(policy: &mut dyn Policy) -> Vec<f32> {
        let s = EncoderConfig::default().image_size;
        let mut images = ImageBatch::zeros(2, s, s);
        for (k, p) in images.data.iter_mut().enumerate() {
            *p = ((k * 37) % 251) as u8;
        }
        let teacher = vec![0.0; 2 * TEACHER_OBS_DIM];
        let state = vec![0.1; 2 * STUDENT_STATE_DIM];
        let input = PolicyInput {
            n: 2,
            teacher_obs: &teacher,
            student_state: &state,
            images: Some(&images),
            privileged: &[],
        };
        let mut a = vec![0.0; 8];
        policy.reset(0);
        policy.reset(1);
        policy.act(&input, &mut a).unwrap();
        a
    }

    #[test]
    fn augmented_views_change_what_the_student_sees_reproducibly() {
        let always = AugmentConfig {
            random_conv_prob: 1.0,
            cutout_prob: 1.0,
            ..Default::default()
        };
        let mut plain = student();
        let clean = act(&mut plain);
        let mut s = student();
        let first = act(&mut AugmentedViews::new(&mut s, always, 10, 3));
        let mut s = student();
        let again = act(&mut AugmentedViews::new(&mut s, always, 10, 3));
        let mut s = student();
        let other = act(&mut AugmentedViews::new(&mut s, always, 10, 4));
        assert_eq!(first, again, "same seed, same views");
        assert_ne!(first, clean, "the views are augmented");
        assert_ne!(first, other, "another seed, other views");
        // Nothing to draw: the student sees the clean frames.
        let never = AugmentConfig {
            random_conv_prob: 0.0,
            cutout_prob: 0.0,
            ..Default::default()
        };
        let mut s = student();
        assert_eq!(act(&mut AugmentedViews::new(&mut s, never, 10, 3)), clean);
    }
}
