//! DAgger-style distillation of the state-based teacher into the vision
//! student.
//!
//! Each round rolls out `envs` environments for `steps_per_round` control
//! steps with the camera rendered every step. The action executed in an
//! env is the teacher's with probability β and the student's otherwise (β
//! falls linearly from `beta_start` to 0 over `beta_rounds` rounds, then
//! the student flies alone). Every visited step is labelled with the
//! teacher's action (clamped to [−1, 1], as the env applies it) and latent
//! ē_t, appended to the aggregated dataset, and
//! the student is retrained on all of it for `updates` minibatches (a
//! fixed count per round, so rounds do not slow down as the data grows)
//! with `L = L_A + λ·L_E`. Images are embedded once, when rendered, by the
//! frozen encoder; the dataset stores the per-step features `[z_t, s̄_t]`
//! and a link to the previous step of the same episode, and windows are
//! rebuilt from the links at training time.
//!
//! Optionally ([`DaggerConfig::takeover`]) the teacher also takes over any
//! step where the student's action is further than a threshold from its
//! own, as in SafeDAgger (Zhang & Cho 2017) with the teacher itself as the
//! safety oracle: the student still flies wherever it imitates well, its
//! mistakes are recorded and labelled, but they no longer end the
//! episode in a crash, so the rollouts cover the whole lap instead of
//! piling up crash-recovery states from its first hard segment.
//!
//! Optionally ([`DaggerConfig::scene`], [`DaggerConfig::state_noise_prob`])
//! the rollouts are domain-randomised: every `period_steps` steps the
//! rendered scene is redrawn, with random blue boxes, random objects,
//! brightness and hue, and a share of the episodes feed the student a
//! state with Gaussian noise of a per-episode std. The labels stay the
//! teacher's clean ones, so the student learns to act as the teacher would
//! whatever it sees.

use candle_core::Tensor;
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use gate_render::{DistractorConfig, ImageBatch, RenderSettings, Renderer};
use race_env::{ACTION_DIM, ClosedLoop, EnvConfig, RaceVecEnv, STUDENT_STATE_DIM, VecEnv};
use rand::rngs::SmallRng;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::error::{PolicyError, Result};
use crate::mlp::MlpActorCritic;
use crate::student::VisionStudent;
use crate::tcn::{imitation_grads, imitation_loss};

/// Settings of the distillation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DaggerConfig {
    /// Parallel envs in the rollouts (default: 32).
    pub envs: usize,
    /// Control steps per env per round (default: 300).
    pub steps_per_round: usize,
    /// Probability of executing the teacher's action in round 0 (default: 1).
    pub beta_start: f64,
    /// Rounds over which β falls to 0 (default: 4).
    pub beta_rounds: usize,
    /// Minibatch updates on the aggregated data per round, drawn from
    /// reshuffled passes over it (default: 800).
    pub updates: usize,
    /// Minibatch size (default: 256).
    pub batch: usize,
    /// AdamW learning rate (default: 1e-3).
    pub lr: f64,
    /// Weight λ of the latent loss L_E (default: 0.1; 0 is the ablation).
    /// The teacher's latent has a larger scale than its actions (L_E ≈ 0.3
    /// against L_A ≈ 0.02 late in training on circle), so 0.1 keeps the
    /// action loss from being drowned out.
    pub lambda: f64,
    /// Largest aggregated dataset; the oldest steps are dropped beyond it
    /// (default: 400 000).
    pub max_samples: usize,
    /// Share of rollout episodes whose frames the student sees through the
    /// encoder's training augmentations (random convolution,
    /// cutout-color), one fixed draw per episode (default: 0).
    pub augment_prob: f64,
    /// The augmentations used for those episodes.
    pub augment: byol_encoder::AugmentConfig,
    /// When above 0, an augmented episode keeps its random convolution but
    /// redraws its cutout-color rectangles every this many control steps,
    /// so the student sees occluders that appear, move and vanish rather
    /// than the same rectangles stuck on the lens for the whole episode
    /// (default: 0, one draw of both per episode).
    pub cutout_period_steps: usize,
    /// Teacher takeover threshold: on a step where the L2 distance between
    /// the student's (clamped) action and the teacher's exceeds it, the
    /// teacher's action is executed, whatever β (default: 0, off).
    pub takeover: f64,
    /// Learning rate at the end of each round's updates: the rate falls
    /// from `lr` to `lr_final` along a cosine over the round and restarts
    /// at `lr` in the next (default: `None`, constant `lr`).
    pub lr_final: Option<f64>,
    /// Visual domain randomisation of the rollouts (default: off).
    pub scene: SceneRandomization,
    /// Share of rollout episodes in which the student's sensed state gets
    /// Gaussian noise (all components but the previous action, as
    /// `race_env::Disturbances::state_noise_std`), with a std drawn per
    /// episode uniformly in `[0, state_noise_max]` (default: 0, off).
    pub state_noise_prob: f64,
    /// Largest per-episode noise std of those episodes (default: 0.25).
    pub state_noise_max: f32,
    /// Patch mixing of augmented episodes (default: off).
    pub patch_mix: PatchMix,
    /// Embedding mixing of augmented episodes (default: off).
    pub embedding_mix: EmbeddingMix,
    /// Slices of each minibatch whose gradients are computed side by side
    /// ([`crate::imitation_grads`]; default: 1, candle's own backward). 2
    /// made DAgger rounds about 1.5 times faster on two cores (the crate's
    /// README); the run then differs from a one-slice run's in rounding,
    /// and from then on in its bits, but not with the number of threads.
    #[serde(skip_serializing_if = "is_one")]
    pub grad_shards: usize,
}

fn is_one(v: &usize) -> bool {
    *v == 1
}

/// Embedding mixing, mixup (Zhang et al. 2018) of the image embedding
/// across the rollout batch: in an augmented episode drawn for it, in a
/// share of its periods of [`DaggerConfig::cutout_period_steps`] steps
/// (10 when that is 0), the student's embedding z is replaced by
/// `normalise((1 − α)·z + α·z_j)`, with `z_j` the embedding of another
/// env's frame of the same step and `α` uniform in `[0, max_weight]`,
/// both drawn per period. The teacher's label is unchanged.
///
/// Nothing is rendered and no pixel changes: the student is shown an
/// image signal that is partly wrong — detections of gates where the
/// drone's own flight puts none — and is taught to fly its teacher's
/// line anyway, leaning on its state and history where the embedding
/// disagrees with them. Chosen with the distractors' failure in mind
/// (blue boxes make the detector see gates that are not there), and
/// labelled so in the model cards.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EmbeddingMix {
    /// Probability that an augmented episode gets mixing (default: 0,
    /// off).
    pub prob: f64,
    /// Share of such an episode's periods that are mixed (default: 0.5).
    pub period_share: f64,
    /// Largest weight α of the other env's embedding (default: 0.5).
    pub max_weight: f64,
}

impl Default for EmbeddingMix {
    fn default() -> Self {
        Self {
            prob: 0.0,
            period_share: 0.5,
            max_weight: 0.5,
        }
    }
}

impl EmbeddingMix {
    /// Checks the ranges; the error names the field.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("prob", self.prob),
            ("period_share", self.period_share),
            ("max_weight", self.max_weight),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(PolicyError::Config(format!(
                    "DaggerConfig: embedding_mix.{name} must be in [0, 1], got {v}"
                )));
            }
        }
        Ok(())
    }

    /// Whether the augmented episode of seed `seed` gets mixing: a draw of
    /// its own, so the trainer's random stream is the same with mixing on
    /// or off.
    fn applies(&self, seed: u64) -> bool {
        self.prob > 0.0
            && SmallRng::seed_from_u64(seed ^ 0x51e7_0c2b_88d4_a6f3).random::<f64>() < self.prob
    }

    /// Mixes the embeddings (the first `d` of each row's `c` floats) of a
    /// step's features in place, per env's episode seed (`None`: clean
    /// episode, untouched); `period_index` numbers the episode's period.
    /// Donors are read from the unmixed rows.
    fn mix(
        &self,
        feats: &mut [f32],
        (d, c): (usize, usize),
        aug: &[Option<u64>],
        period_index: usize,
    ) -> usize {
        let n = aug.len();
        if self.prob == 0.0 || n < 2 {
            return 0;
        }
        let clean: Vec<f32> = feats.to_vec();
        let mut mixed = 0;
        for (i, seed) in aug.iter().enumerate() {
            let Some(seed) = *seed else { continue };
            if !self.applies(seed) {
                continue;
            }
            let mut rng = SmallRng::seed_from_u64(
                seed ^ 0x7f4a_7c15_9e37_79b9
                    ^ (period_index as u64 + 1).wrapping_mul(0xC2B2_AE3D_27D4_EB4F),
            );
            if rng.random::<f64>() >= self.period_share {
                continue;
            }
            let j = (i + 1 + rng.random_range(0..n - 1)) % n;
            let a = (self.max_weight * rng.random::<f64>()) as f32;
            let (zi, zj) = (&clean[i * c..i * c + d], &clean[j * c..j * c + d]);
            let out = &mut feats[i * c..i * c + d];
            for ((o, &x), &y) in out.iter_mut().zip(zi).zip(zj) {
                *o = (1.0 - a) * x + a * y;
            }
            let norm = out.iter().map(|v| v * v).sum::<f32>().sqrt().max(1e-12);
            out.iter_mut().for_each(|v| *v /= norm);
            mixed += 1;
        }
        mixed
    }
}

/// Patch mixing, CutMix (Yun et al. 2019) across the rollout batch: in an
/// augmented episode drawn for it, rectangles copied from other envs'
/// frames of the same control step are pasted at random places of the
/// student's frame, before its random convolution and cutouts. The
/// rectangles' places are redrawn every
/// [`DaggerConfig::cutout_period_steps`] steps (once per episode at 0);
/// their content follows the source env's flight step by step.
///
/// Nothing is rendered for it: the patches come from the rollout's own
/// clean images. They may hold pieces of gates where the scene has none,
/// so the student learns that a gate-like patch out of place is not
/// where to fly.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PatchMix {
    /// Probability that an augmented episode gets pasted patches
    /// (default: 0, off).
    pub prob: f64,
    /// Most patches per frame, at least one (default: 4).
    pub max_patches: usize,
    /// Smallest patch side in pixels (default: 8).
    pub min_px: usize,
    /// Largest patch side in pixels (default: 24).
    pub max_px: usize,
}

impl Default for PatchMix {
    fn default() -> Self {
        Self {
            prob: 0.0,
            max_patches: 4,
            min_px: 8,
            max_px: 24,
        }
    }
}

impl PatchMix {
    /// Checks the ranges; the error names the field.
    pub fn validate(&self) -> Result<()> {
        if !(0.0..=1.0).contains(&self.prob) {
            return Err(PolicyError::Config(format!(
                "DaggerConfig: patch_mix.prob must be in [0, 1], got {}",
                self.prob
            )));
        }
        if self.max_patches == 0 || self.min_px == 0 || self.min_px > self.max_px {
            return Err(PolicyError::Config(format!(
                "DaggerConfig: patch_mix needs max_patches >= 1 and 1 <= min_px <= max_px, got max_patches = {}, min_px = {}, max_px = {}",
                self.max_patches, self.min_px, self.max_px
            )));
        }
        Ok(())
    }

    /// Whether the augmented episode of seed `seed` gets patches: a draw
    /// of its own, so the trainer's random stream is the same with
    /// mixing on or off.
    fn applies(&self, seed: u64) -> bool {
        self.prob > 0.0
            && SmallRng::seed_from_u64(seed ^ 0x9a7c_4d1e_3b58_f260).random::<f64>() < self.prob
    }

    /// Pastes this step's patches into env `i`'s frame `dst` from the
    /// batch's clean frames `src` (`n` frames of `h × w` RGB).
    #[allow(clippy::too_many_arguments)]
    fn paste(
        &self,
        dst: &mut [u8],
        src: &[u8],
        i: usize,
        n: usize,
        (h, w): (usize, usize),
        seed: u64,
        period_index: usize,
    ) {
        let mut rng = SmallRng::seed_from_u64(
            seed ^ 0x3c6e_f372_fe94_f82b
                ^ (period_index as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15),
        );
        let len = h * w * 3;
        let hi = self.max_px.min(h).min(w);
        let lo = self.min_px.min(hi);
        for _ in 0..rng.random_range(1..=self.max_patches) {
            let (ph, pw) = (rng.random_range(lo..=hi), rng.random_range(lo..=hi));
            // Another env's frame (the env's own with a batch of one).
            let j = if n > 1 {
                (i + 1 + rng.random_range(0..n - 1)) % n
            } else {
                i
            };
            let (sy, sx) = (rng.random_range(0..=h - ph), rng.random_range(0..=w - pw));
            let (dy, dx) = (rng.random_range(0..=h - ph), rng.random_range(0..=w - pw));
            let frame = &src[j * len..(j + 1) * len];
            for r in 0..ph {
                let from = ((sy + r) * w + sx) * 3;
                let to = ((dy + r) * w + dx) * 3;
                dst[to..to + pw * 3].copy_from_slice(&frame[from..from + pw * 3]);
            }
        }
    }
}

/// Visual domain randomisation of the DAgger rollouts: every
/// `period_steps` control steps the scene all envs are rendered in is
/// redrawn. With probability `prob` the new period is disturbed, and then
/// each of four disturbances is present independently: blue boxes with
/// probability `blue_box_prob` (count uniform in
/// `min_blue_boxes..=max_blue_boxes`), and with probability 1/2 each
/// random objects (`1..=max_random_objects`), a brightness scale (uniform
/// in `brightness`) and a hue shift (uniform in ±`max_hue_shift`).
/// Placements are seeded from the trainer's generator, so runs are
/// reproducible.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SceneRandomization {
    /// Probability that a period is disturbed (default: 0, off).
    pub prob: f64,
    /// Control steps between redraws (default: 100).
    pub period_steps: usize,
    /// Most blue boxes in a disturbed period (default: 60).
    pub max_blue_boxes: usize,
    /// Fewest blue boxes in a disturbed period that has them (default: 1).
    pub min_blue_boxes: usize,
    /// Probability that a disturbed period has blue boxes (default: 0.5;
    /// at 0.5 the draw is the fair coin of the other disturbances, so runs
    /// made before this setting existed reproduce).
    pub blue_box_prob: f64,
    /// Most random objects in a disturbed period (default: 60).
    pub max_random_objects: usize,
    /// Range of the brightness scale (default: [0.4, 1.2]).
    pub brightness: [f32; 2],
    /// Largest absolute hue shift, as a fraction of the wheel (default: 0.5).
    pub max_hue_shift: f32,
}

impl Default for SceneRandomization {
    fn default() -> Self {
        Self {
            prob: 0.0,
            period_steps: 100,
            max_blue_boxes: 60,
            min_blue_boxes: 1,
            blue_box_prob: 0.5,
            max_random_objects: 60,
            brightness: [0.4, 1.2],
            max_hue_shift: 0.5,
        }
    }
}

impl SceneRandomization {
    fn validate(&self) -> Result<()> {
        let bad = |what: &str, v: String| {
            Err(PolicyError::Config(format!(
                "SceneRandomization: {what}, got {v}"
            )))
        };
        if !(0.0..=1.0).contains(&self.prob) {
            return bad("prob must be in [0, 1]", format!("{}", self.prob));
        }
        if self.period_steps == 0 {
            return bad("period_steps must be > 0", "0".into());
        }
        if !(0.0..=1.0).contains(&self.blue_box_prob) {
            return bad(
                "blue_box_prob must be in [0, 1]",
                format!("{}", self.blue_box_prob),
            );
        }
        if self.max_blue_boxes > 0 && !(1..=self.max_blue_boxes).contains(&self.min_blue_boxes) {
            return bad(
                "min_blue_boxes must be in 1..=max_blue_boxes",
                format!(
                    "min {} with max {}",
                    self.min_blue_boxes, self.max_blue_boxes
                ),
            );
        }
        let [lo, hi] = self.brightness;
        if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo <= hi) {
            return bad(
                "brightness must be a finite range [lo, hi] with 0 <= lo <= hi",
                format!("{:?}", self.brightness),
            );
        }
        if !(self.max_hue_shift.is_finite() && self.max_hue_shift >= 0.0) {
            return bad(
                "max_hue_shift must be finite and >= 0",
                format!("{}", self.max_hue_shift),
            );
        }
        Ok(())
    }
}

impl Default for DaggerConfig {
    fn default() -> Self {
        Self {
            envs: 32,
            steps_per_round: 300,
            beta_start: 1.0,
            beta_rounds: 4,
            updates: 800,
            batch: 256,
            lr: 1e-3,
            lambda: 0.1,
            max_samples: 400_000,
            augment_prob: 0.0,
            augment: byol_encoder::AugmentConfig::default(),
            cutout_period_steps: 0,
            takeover: 0.0,
            lr_final: None,
            scene: SceneRandomization::default(),
            state_noise_prob: 0.0,
            state_noise_max: 0.25,
            patch_mix: PatchMix::default(),
            embedding_mix: EmbeddingMix::default(),
            grad_shards: 1,
        }
    }
}

/// Metrics of one round.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RoundStats {
    /// Round index.
    pub round: usize,
    /// β used in the rollouts.
    pub beta: f64,
    /// Steps in the aggregated dataset after the round.
    pub samples: usize,
    /// Mean action loss L_A over the last quarter of the round's updates.
    pub action_loss: f32,
    /// Mean latent loss L_E over the last quarter of the round's updates.
    pub latent_loss: f32,
    /// Action loss of the student on this round's fresh steps, before
    /// training on them (how well it imitates where it actually flies).
    pub fresh_action_loss: f32,
    /// Episodes that ended in the rollouts.
    pub episodes: usize,
    /// Of those, finished ones.
    pub finished: usize,
    /// Env steps per second of the rollouts (render + encode + TCN +
    /// teacher + physics).
    pub rollout_steps_per_s: f64,
    /// Wall time of the round's rollouts, s (the steps of
    /// [`RoundStats::rollout_steps_per_s`]).
    #[serde(default)]
    pub rollout_s: f64,
    /// Wall time of the round's retraining, s: the fresh steps' loss, the
    /// normalisation update and the [`DaggerConfig::updates`] minibatch
    /// steps (gathering windows, gradients, optimiser).
    #[serde(default)]
    pub fit_s: f64,
    /// Share of the round's steps on which the teacher's action was
    /// executed (β mixing and takeovers).
    #[serde(default)]
    pub teacher_share: f64,
    /// Share of the round's steps taken over because the student strayed
    /// beyond [`DaggerConfig::takeover`] (0 with takeover off).
    #[serde(default)]
    pub takeover_share: f64,
    /// Share of the round's steps rendered in a disturbed scene
    /// ([`DaggerConfig::scene`]).
    #[serde(default)]
    pub disturbed_share: f64,
    /// Share of the round's steps on which the student's state was noised
    /// ([`DaggerConfig::state_noise_prob`]).
    #[serde(default)]
    pub noisy_share: f64,
    /// Share of the round's steps on which the student's embedding was
    /// mixed ([`DaggerConfig::embedding_mix`]).
    #[serde(default)]
    pub mixed_share: f64,
}

/// The aggregated dataset.
#[derive(Clone, Debug, Default)]
struct Samples {
    feats: Vec<f32>,
    actions: Vec<f32>,
    latents: Vec<f32>,
    /// Index of the previous step of the same episode (usize::MAX: none).
    prev: Vec<usize>,
}

/// DAgger trainer state.
pub struct Dagger {
    cfg: DaggerConfig,
    env: RaceVecEnv,
    data: Samples,
    opt: AdamW,
    rng: SmallRng,
    round: usize,
    render: RenderSettings,
}

impl std::fmt::Debug for Dagger {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Dagger")
            .field("cfg", &self.cfg)
            .field("round", &self.round)
            .finish_non_exhaustive()
    }
}

impl DaggerConfig {
    /// Checks every field's range; the error names the field. [`Dagger::new`]
    /// calls it; front-ends call it before any work starts.
    pub fn validate(&self) -> Result<()> {
        if !(self.lambda.is_finite() && self.lambda >= 0.0) {
            return Err(PolicyError::Config(format!(
                "DaggerConfig: lambda must be finite and >= 0, got {}",
                self.lambda
            )));
        }
        if !(0.0..=1.0).contains(&self.beta_start) {
            return Err(PolicyError::Config(format!(
                "DaggerConfig: beta_start must be in [0, 1], got {}",
                self.beta_start
            )));
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return Err(PolicyError::Config(format!(
                "DaggerConfig: lr must be finite and > 0, got {}",
                self.lr
            )));
        }
        if self.envs == 0 || self.steps_per_round == 0 || self.batch == 0 || self.updates == 0 {
            return Err(PolicyError::Config(
                "DaggerConfig: envs, steps_per_round, batch and updates must be > 0".into(),
            ));
        }
        if self.grad_shards == 0 || self.grad_shards > self.batch {
            return Err(PolicyError::Config(format!(
                "DaggerConfig: grad_shards must be in 1..=batch ({}), got {}",
                self.batch, self.grad_shards
            )));
        }
        if !(self.takeover.is_finite() && self.takeover >= 0.0) {
            return Err(PolicyError::Config(format!(
                "DaggerConfig: takeover must be finite and >= 0, got {}",
                self.takeover
            )));
        }
        if let Some(f) = self.lr_final
            && !(f.is_finite() && f >= 0.0 && f <= self.lr)
        {
            return Err(PolicyError::Config(format!(
                "DaggerConfig: lr_final must be in [0, lr = {}], got {f}",
                self.lr
            )));
        }
        if !(0.0..=1.0).contains(&self.augment_prob) {
            return Err(PolicyError::Config(format!(
                "DaggerConfig: augment_prob must be in [0, 1], got {}",
                self.augment_prob
            )));
        }
        for (name, p) in [
            ("augment.random_conv_prob", self.augment.random_conv_prob),
            ("augment.cutout_prob", self.augment.cutout_prob),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(PolicyError::Config(format!(
                    "DaggerConfig: {name} must be in [0, 1], got {p}"
                )));
            }
        }
        if self.augment.max_cutouts == 0 || self.augment.min_cutout_px > self.augment.max_cutout_px
        {
            return Err(PolicyError::Config(format!(
                "DaggerConfig: augment needs max_cutouts >= 1 and min_cutout_px <= max_cutout_px, got max_cutouts = {}, min_cutout_px = {}, max_cutout_px = {}",
                self.augment.max_cutouts, self.augment.min_cutout_px, self.augment.max_cutout_px
            )));
        }
        self.scene.validate()?;
        self.patch_mix.validate()?;
        self.embedding_mix.validate()?;
        if !(0.0..=1.0).contains(&self.state_noise_prob) {
            return Err(PolicyError::Config(format!(
                "DaggerConfig: state_noise_prob must be in [0, 1], got {}",
                self.state_noise_prob
            )));
        }
        if !(self.state_noise_max.is_finite() && self.state_noise_max >= 0.0) {
            return Err(PolicyError::Config(format!(
                "DaggerConfig: state_noise_max must be finite and >= 0, got {}",
                self.state_noise_max
            )));
        }
        Ok(())
    }
}

impl DaggerConfig {
    /// What the student sees of one rollout step's frames, in place: env
    /// `i`'s frame through its episode's augmentation when
    /// `episode_seeds[i]` is `Some` (patches of the other frames pasted
    /// per [`DaggerConfig::patch_mix`], then random convolution and
    /// cutout-color per [`DaggerConfig::augment`], the rectangles redrawn
    /// per [`DaggerConfig::cutout_period_steps`]), untouched when `None`.
    /// The same seed and step give the same view.
    pub fn augment_frames(
        &self,
        images: &mut ImageBatch,
        episode_seeds: &[Option<u64>],
        step: usize,
    ) -> Result<()> {
        if episode_seeds.len() != images.n
            || images.data.len() != images.n * images.height * images.width * 3
        {
            return Err(PolicyError::Config(format!(
                "augment_frames: {} episode seeds for a batch of {} frames of {} × {} ({} bytes)",
                episode_seeds.len(),
                images.n,
                images.height,
                images.width,
                images.data.len()
            )));
        }
        augment_images(self, images, episode_seeds, step);
        Ok(())
    }
}

impl Dagger {
    /// A trainer for `student` over envs built from `env_cfg`, seeded.
    pub fn new(
        student: &VisionStudent,
        cfg: DaggerConfig,
        env_cfg: EnvConfig,
        seed: u64,
    ) -> Result<Self> {
        cfg.validate()?;
        let env = RaceVecEnv::new(env_cfg, cfg.envs, seed)
            .map_err(|e| PolicyError::Config(e.to_string()))?;
        let opt = AdamW::new(
            student.tcn.vars(),
            ParamsAdamW {
                lr: cfg.lr,
                weight_decay: 1e-4,
                ..Default::default()
            },
        )?;
        Ok(Self {
            cfg,
            env,
            data: Samples::default(),
            opt,
            rng: SmallRng::seed_from_u64(seed ^ 0xDA66),
            round: 0,
            render: RenderSettings::default(),
        })
    }

    /// Steps in the aggregated dataset.
    pub fn samples(&self) -> usize {
        self.data.prev.len()
    }

    /// Mean `(L_A, L_E)` of `student` over the whole aggregated dataset
    /// (how closely it imitates the teacher on every recorded step).
    pub fn aggregate_loss(&self, student: &VisionStudent) -> Result<(f32, f32)> {
        let idx: Vec<usize> = (0..self.samples()).collect();
        self.eval_loss(student, &idx)
    }

    /// β of round `r`.
    pub fn beta(&self, r: usize) -> f64 {
        if self.cfg.beta_rounds == 0 {
            return 0.0;
        }
        (self.cfg.beta_start * (1.0 - r as f64 / self.cfg.beta_rounds as f64)).max(0.0)
    }

    fn window(&self, idx: usize, h: usize, c: usize, out: &mut [f32]) {
        out.fill(0.0);
        let mut k = idx;
        for t in (0..h).rev() {
            out[t * c..(t + 1) * c].copy_from_slice(&self.data.feats[k * c..(k + 1) * c]);
            k = self.data.prev[k];
            if k == usize::MAX {
                break;
            }
        }
    }

    /// Mean `(L_A, L_E)` of `student` over the samples `idx`.
    fn eval_loss(&self, student: &VisionStudent, idx: &[usize]) -> Result<(f32, f32)> {
        let tc = student.tcn.config();
        let (h, c, l) = (tc.history, tc.input_dim(), tc.latent_dim);
        let mut sum = (0.0f64, 0.0f64);
        let mut n = 0usize;
        for chunk in idx.chunks(self.cfg.batch) {
            let (x, ya, yl) = self.batch(chunk, h, c, l)?;
            let xt = student.tcn.normalized_windows(&x)?;
            let out = student.tcn.forward(&xt)?;
            let dev = student.tcn.device();
            let (_, la, le) = imitation_loss(
                &out,
                &Tensor::from_vec(ya, (chunk.len(), ACTION_DIM), dev)?,
                &Tensor::from_vec(yl, (chunk.len(), l), dev)?,
                self.cfg.lambda,
            )?;
            sum.0 += la.to_scalar::<f32>()? as f64 * chunk.len() as f64;
            sum.1 += le.to_scalar::<f32>()? as f64 * chunk.len() as f64;
            n += chunk.len();
        }
        Ok((
            (sum.0 / n.max(1) as f64) as f32,
            (sum.1 / n.max(1) as f64) as f32,
        ))
    }

    fn batch(
        &self,
        idx: &[usize],
        h: usize,
        c: usize,
        l: usize,
    ) -> Result<(Vec<f32>, Vec<f32>, Vec<f32>)> {
        let mut x = vec![0f32; idx.len() * h * c];
        let mut ya = Vec::with_capacity(idx.len() * ACTION_DIM);
        let mut yl = Vec::with_capacity(idx.len() * l);
        for (k, &i) in idx.iter().enumerate() {
            self.window(i, h, c, &mut x[k * h * c..(k + 1) * h * c]);
            ya.extend_from_slice(&self.data.actions[i * ACTION_DIM..(i + 1) * ACTION_DIM]);
            yl.extend_from_slice(&self.data.latents[i * l..(i + 1) * l]);
        }
        Ok((x, ya, yl))
    }

    /// One DAgger round: roll out (rendering every step), label with the
    /// teacher, aggregate, retrain the student.
    pub fn round(
        &mut self,
        student: &mut VisionStudent,
        teacher: &MlpActorCritic,
        renderer: &mut Renderer,
    ) -> Result<RoundStats> {
        let tc = student.tcn.config().clone();
        let (c, l) = (tc.input_dim(), tc.latent_dim);
        if teacher.latent_dim() != l {
            return Err(PolicyError::Incompatible {
                what: "latent size".into(),
                student: format!("{l}"),
                other: format!("the teacher's latent has {}", teacher.latent_dim()),
            });
        }
        let n = self.cfg.envs;
        let beta = self.beta(self.round);
        let rerr = |e: race_env::RaceError| PolicyError::Config(e.to_string());
        let gerr = |e: gate_render::RenderError| PolicyError::Config(format!("renderer: {e}"));
        let base_scene = self.env.config().track.scene();
        renderer.set_scene(&base_scene).map_err(gerr)?;
        if renderer.camera() != &self.env.config().camera {
            return Err(PolicyError::Config(format!(
                "the renderer's camera {:?} differs from the env's {:?}: the student would see images of another camera than the one its observations assume",
                renderer.camera(),
                self.env.config().camera
            )));
        }
        let mut disturbed = false;
        let mut obs = vec![0f32; n * self.env.obs_dim()];
        self.env.reset(&mut obs).map_err(rerr)?;
        for i in 0..n {
            student.reset_env(i);
        }
        let mut episode = Episodes {
            last: vec![usize::MAX; n],
            aug: (0..n).map(|_| self.draw_augment()).collect(),
            noise: (0..n).map(|_| self.draw_noise()).collect(),
        };
        let mut scratch = Scratch::default();
        let mut disturbed_steps = 0usize;
        let first_new = self.samples();
        let (mut episodes, mut finished) = (0usize, 0usize);
        // The evaluation's closed loop: render, act, step; envs restart here.
        let mut lp = ClosedLoop::new(n);
        let none_done = vec![false; n];
        let t0 = std::time::Instant::now();
        for step in 0..self.cfg.steps_per_round {
            if self.cfg.scene.prob > 0.0 && step % self.cfg.scene.period_steps == 0 {
                let (scene, settings, d) = self.draw_scene(&base_scene);
                if d || disturbed {
                    renderer.set_scene(&scene).map_err(gerr)?;
                }
                self.render = settings;
                disturbed = d;
            }
            disturbed_steps += usize::from(disturbed) * n;
            let mut pilot = RolloutPilot {
                student,
                teacher,
                cfg: &self.cfg,
                data: &mut self.data,
                rng: &mut self.rng,
                episode: &mut episode,
                scratch: &mut scratch,
                step,
                beta,
            };
            let ends = lp
                .step(
                    &mut self.env,
                    &mut pilot,
                    Some(&mut *renderer),
                    &self.render,
                    &none_done,
                )
                .map_err(|e| scratch.error.take().unwrap_or_else(|| rerr(e)))?;
            for (i, end) in ends.iter().enumerate() {
                let Some(e) = end else { continue };
                episodes += 1;
                if e.end == race_env::EpisodeEnd::Finished {
                    finished += 1;
                }
                self.env.reset_env(i);
                student.reset_env(i);
                episode.last[i] = usize::MAX;
                episode.aug[i] = self.draw_augment();
                episode.noise[i] = self.draw_noise();
            }
        }
        let Scratch {
            teacher_steps,
            takeovers,
            noisy_steps,
            mixed_steps,
            ..
        } = scratch;
        let rollout_s = t0.elapsed().as_secs_f64();
        let rollout_sps = (n * self.cfg.steps_per_round) as f64 / rollout_s;
        let t_fit = std::time::Instant::now();
        // The next round (and any caller's renderer use) starts clean.
        if disturbed {
            renderer.set_scene(&base_scene).map_err(gerr)?;
        }
        self.render = RenderSettings::default();
        // How the student does on where it flew, before training on it.
        let fresh: Vec<usize> = (first_new..self.samples()).collect();
        let (fresh_la, _) = self.eval_loss(student, &fresh)?;
        // Normalisation statistics from the new steps.
        student.tcn.norm.update(&self.data.feats[first_new * c..]);
        self.trim();
        // Retrain on everything.
        let (h, dev) = (tc.history, student.tcn.device().clone());
        let mut idx: Vec<usize> = (0..self.samples()).collect();
        idx.shuffle(&mut self.rng);
        let mut pos = 0;
        let tail = self.cfg.updates - self.cfg.updates / 4;
        let (mut sa, mut se, mut k) = (0.0f64, 0.0f64, 0usize);
        for u in 0..self.cfg.updates {
            if let Some(lr_final) = self.cfg.lr_final {
                self.opt.set_learning_rate(ppo::LrSchedule::Cosine.at(
                    self.cfg.lr,
                    lr_final,
                    u,
                    self.cfg.updates,
                ));
            }
            if pos + self.cfg.batch > idx.len() {
                idx.shuffle(&mut self.rng);
                pos = 0;
            }
            let chunk = &idx[pos..(pos + self.cfg.batch).min(idx.len())];
            pos += chunk.len();
            let (x, ya, yl) = self.batch(chunk, h, c, l)?;
            let xt = student.tcn.normalized_windows(&x)?;
            let step = imitation_grads(
                &student.tcn,
                &xt,
                &Tensor::from_vec(ya, (chunk.len(), ACTION_DIM), &dev)?,
                &Tensor::from_vec(yl, (chunk.len(), l), &dev)?,
                self.cfg.lambda,
                self.cfg.grad_shards,
            )?;
            let v = step.loss;
            if !v.is_finite() {
                return Err(PolicyError::Config(format!(
                    "non-finite imitation loss {v} in round {}",
                    self.round
                )));
            }
            self.opt.step(&step.grads)?;
            if u >= tail {
                sa += step.action_loss as f64;
                se += step.latent_loss as f64;
                k += 1;
            }
        }
        let last_la = (sa / k.max(1) as f64) as f32;
        let last_le = (se / k.max(1) as f64) as f32;
        let fit_s = t_fit.elapsed().as_secs_f64();
        let stats = RoundStats {
            round: self.round,
            beta,
            samples: self.samples(),
            action_loss: last_la,
            latent_loss: last_le,
            fresh_action_loss: fresh_la,
            episodes,
            finished,
            rollout_steps_per_s: rollout_sps,
            rollout_s,
            fit_s,
            teacher_share: teacher_steps as f64 / (n * self.cfg.steps_per_round) as f64,
            takeover_share: takeovers as f64 / (n * self.cfg.steps_per_round) as f64,
            disturbed_share: disturbed_steps as f64 / (n * self.cfg.steps_per_round) as f64,
            noisy_share: noisy_steps as f64 / (n * self.cfg.steps_per_round) as f64,
            mixed_share: mixed_steps as f64 / (n * self.cfg.steps_per_round) as f64,
        };
        self.round += 1;
        Ok(stats)
    }

    /// The state-noise std of a new episode (0: clean).
    fn draw_noise(&mut self) -> f32 {
        if self.cfg.state_noise_prob > 0.0 && self.rng.random::<f64>() < self.cfg.state_noise_prob {
            self.cfg.state_noise_max * self.rng.random::<f32>()
        } else {
            0.0
        }
    }

    /// The scene and image settings of a new period, and whether it is
    /// disturbed ([`SceneRandomization`]).
    fn draw_scene(
        &mut self,
        base: &gate_render::Scene,
    ) -> (gate_render::Scene, RenderSettings, bool) {
        let sr = self.cfg.scene.clone();
        let mut settings = RenderSettings::default();
        if self.rng.random::<f64>() >= sr.prob {
            return (base.clone(), settings, false);
        }
        let pick = |min: usize, max: usize, p: f64, rng: &mut SmallRng| {
            // A fair coin draws one bit as it always did (old seeds
            // reproduce); other probabilities a uniform float.
            let present = if p == 0.5 {
                rng.random::<bool>()
            } else {
                rng.random::<f64>() < p
            };
            if max > 0 && present {
                rng.random_range(min..=max)
            } else {
                0
            }
        };
        let blue_boxes = pick(
            sr.min_blue_boxes,
            sr.max_blue_boxes,
            sr.blue_box_prob,
            &mut self.rng,
        );
        let random_objects = pick(1, sr.max_random_objects, 0.5, &mut self.rng);
        if self.rng.random::<bool>() {
            let [lo, hi] = sr.brightness;
            settings.brightness = lo + (hi - lo) * self.rng.random::<f32>();
        }
        if self.rng.random::<bool>() {
            settings.hue_shift = sr.max_hue_shift * (2.0 * self.rng.random::<f32>() - 1.0);
        }
        let scene = base.clone().with_distractors(&DistractorConfig {
            blue_boxes,
            random_objects,
            seed: self.rng.random(),
        });
        (scene, settings, true)
    }

    fn draw_augment(&mut self) -> Option<u64> {
        (self.cfg.augment_prob > 0.0 && self.rng.random::<f64>() < self.cfg.augment_prob)
            .then(|| self.rng.random())
    }

    /// Drops the oldest steps beyond `max_samples`, re-linking the rest.
    fn trim(&mut self) {
        let n = self.samples();
        if n <= self.cfg.max_samples {
            return;
        }
        let drop = n - self.cfg.max_samples;
        let c = self.data.feats.len() / n;
        let l = self.data.latents.len() / n;
        self.data.feats.drain(..drop * c);
        self.data.actions.drain(..drop * ACTION_DIM);
        self.data.latents.drain(..drop * l);
        self.data.prev.drain(..drop);
        for p in &mut self.data.prev {
            *p = if *p == usize::MAX || *p < drop {
                usize::MAX
            } else {
                *p - drop
            };
        }
    }
}

/// A standard normal draw (Box–Muller).
fn gauss(rng: &mut SmallRng) -> f32 {
    let u1: f32 = rng.random::<f32>().max(f32::MIN_POSITIVE);
    let u2: f32 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

/// Per-env settings of the current episode of a round's rollouts.
struct Episodes {
    /// Index of the env's previous recorded step (usize::MAX: none yet).
    last: Vec<usize>,
    /// Augmentation seed (None: clean frames).
    aug: Vec<Option<u64>>,
    /// State-noise std (0: clean state).
    noise: Vec<f32>,
}

/// Buffers and counters a round's rollout steps share.
#[derive(Default)]
struct Scratch {
    images: ImageBatch,
    state: Vec<f32>,
    student_actions: Vec<f32>,
    teacher_steps: usize,
    takeovers: usize,
    noisy_steps: usize,
    mixed_steps: usize,
    /// The student's or teacher's own error, when a step failed on it.
    error: Option<PolicyError>,
}

/// One rollout step of a round as a [`race_env::Policy`] for the
/// evaluation's closed loop ([`ClosedLoop`]): embeds the (augmented)
/// frames and the (noised) student state, records the step with the
/// teacher's labels, and returns the executed actions (the teacher's with
/// probability β or on a takeover, the student's otherwise).
struct RolloutPilot<'a> {
    student: &'a mut VisionStudent,
    teacher: &'a MlpActorCritic,
    cfg: &'a DaggerConfig,
    data: &'a mut Samples,
    rng: &'a mut SmallRng,
    episode: &'a mut Episodes,
    scratch: &'a mut Scratch,
    step: usize,
    beta: f64,
}

impl race_env::Policy for RolloutPilot<'_> {
    fn name(&self) -> String {
        "DAgger rollout".into()
    }

    fn needs_images(&self) -> bool {
        true
    }

    fn act(
        &mut self,
        input: &race_env::PolicyInput<'_>,
        actions: &mut [f32],
    ) -> race_env::Result<()> {
        self.label(input, actions).map_err(|e| {
            let message = e.to_string();
            self.scratch.error = Some(e);
            race_env::RaceError::Policy {
                policy: "DAgger rollout".into(),
                message,
            }
        })
    }
}

impl RolloutPilot<'_> {
    fn label(&mut self, input: &race_env::PolicyInput<'_>, actions: &mut [f32]) -> Result<()> {
        let n = input.n;
        let tc = self.student.tcn.config();
        let (c, l) = (tc.input_dim(), tc.latent_dim);
        // Teacher labels (actions clamped as the env applies them).
        let (ta, tl) = self.teacher.labels(input.teacher_obs)?;
        // Student inputs and actions.
        let sc = &mut *self.scratch;
        sc.state.clear();
        sc.state.extend_from_slice(input.student_state);
        for (i, &std) in self.episode.noise.iter().enumerate() {
            if std > 0.0 {
                sc.noisy_steps += 1;
                let row = &mut sc.state[i * STUDENT_STATE_DIM..(i + 1) * STUDENT_STATE_DIM];
                for v in &mut row[..STUDENT_STATE_DIM - ACTION_DIM] {
                    *v += std * gauss(self.rng);
                }
            }
        }
        let frames = input
            .images
            .ok_or_else(|| PolicyError::Config("the rollout rendered no images".into()))?;
        sc.images.clone_from(frames);
        if self.episode.aug.iter().any(Option::is_some) {
            augment_images(self.cfg, &mut sc.images, &self.episode.aug, self.step);
        }
        let mut feats = self.student.step_features(&sc.images, &sc.state)?;
        let period = match self.cfg.cutout_period_steps {
            0 => 10,
            p => p,
        };
        sc.mixed_steps += self.cfg.embedding_mix.mix(
            &mut feats,
            (tc.embedding_dim, c),
            &self.episode.aug,
            self.step / period,
        );
        self.student.push(&feats);
        sc.student_actions.resize(n * ACTION_DIM, 0.0);
        self.student.act_from_history(&mut sc.student_actions)?;
        actions.copy_from_slice(&sc.student_actions);
        for i in 0..n {
            let base = self.data.prev.len();
            self.data
                .feats
                .extend_from_slice(&feats[i * c..(i + 1) * c]);
            self.data
                .actions
                .extend_from_slice(&ta[i * ACTION_DIM..(i + 1) * ACTION_DIM]);
            self.data.latents.extend_from_slice(&tl[i * l..(i + 1) * l]);
            self.data.prev.push(self.episode.last[i]);
            self.episode.last[i] = base;
            let mixed = self.rng.random::<f64>() < self.beta;
            let t = &ta[i * ACTION_DIM..(i + 1) * ACTION_DIM];
            let strayed = self.cfg.takeover > 0.0 && {
                let d2: f32 = sc.student_actions[i * ACTION_DIM..(i + 1) * ACTION_DIM]
                    .iter()
                    .zip(t)
                    .map(|(s, t)| (s.clamp(-1.0, 1.0) - t).powi(2))
                    .sum();
                d2.sqrt() as f64 > self.cfg.takeover
            };
            if mixed || strayed {
                actions[i * ACTION_DIM..(i + 1) * ACTION_DIM].copy_from_slice(t);
                sc.teacher_steps += 1;
                sc.takeovers += usize::from(strayed && !mixed);
            }
        }
        Ok(())
    }
}

/// Applies each env's episode augmentation to its frame of rollout
/// step `step` in place (patches pasted per [`DaggerConfig::patch_mix`],
/// then cutouts redrawn per [`DaggerConfig::cutout_period_steps`]).
fn augment_images(cfg: &DaggerConfig, images: &mut ImageBatch, aug: &[Option<u64>], step: usize) {
    let len = images.height * images.width * 3;
    let (h, w) = (images.height, images.width);
    let mix: Vec<bool> = aug
        .iter()
        .map(|s| s.is_some_and(|s| cfg.patch_mix.applies(s)))
        .collect();
    let clean = mix.contains(&true).then(|| images.data.clone());
    let period_index = step.checked_div(cfg.cutout_period_steps).unwrap_or(0);
    for (i, seed) in aug.iter().enumerate() {
        let Some(seed) = *seed else { continue };
        let px = &mut images.data[i * len..(i + 1) * len];
        if let (true, Some(src)) = (mix[i], &clean) {
            cfg.patch_mix
                .paste(px, src, i, aug.len(), (h, w), seed, period_index);
        }
        augment_frame(&cfg.augment, cfg.cutout_period_steps, px, h, w, seed, step);
    }
}

/// Applies one episode's augmentation (seed `seed`) to its `h × w` RGB
/// frame of control step `step` in place: with `period > 0` the random
/// convolution is fixed for the episode and the cutout-color rectangles are
/// redrawn every `period` steps; with 0 one draw of both per episode.
pub(crate) fn augment_frame(
    augment: &byol_encoder::AugmentConfig,
    period: usize,
    px: &mut [u8],
    h: usize,
    w: usize,
    seed: u64,
    step: usize,
) {
    let f: Vec<f32> = px.iter().map(|&b| b as f32 / 255.0).collect();
    // A fresh, reproducible cutout seed per period of the episode.
    let out = match step.checked_div(period) {
        None => byol_encoder::augment_batch(&f, 1, h, w, augment, seed),
        Some(k) => {
            let conv = byol_encoder::AugmentConfig {
                cutout_prob: 0.0,
                ..*augment
            };
            let cut = byol_encoder::AugmentConfig {
                random_conv_prob: 0.0,
                ..*augment
            };
            let once = byol_encoder::augment_batch(&f, 1, h, w, &conv, seed);
            let period_seed = seed ^ (k as u64 + 1).wrapping_mul(0xD1B5_4A32_D192_ED03);
            byol_encoder::augment_batch(&once, 1, h, w, &cut, period_seed)
        }
    };
    for (d, v) in px.iter_mut().zip(out) {
        *d = (v.clamp(0.0, 1.0) * 255.0).round() as u8;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two 16 × 16 frames: env 0 all 10s, env 1 all 200s.
    fn frames() -> ImageBatch {
        let mut data = vec![10u8; 16 * 16 * 3];
        data.extend(vec![200u8; 16 * 16 * 3]);
        ImageBatch::from_raw(2, 16, 16, data).unwrap()
    }

    fn cfg(prob: f64) -> DaggerConfig {
        DaggerConfig {
            // No random convolution or cutouts: only the pasted patches move pixels.
            augment: byol_encoder::AugmentConfig {
                random_conv_prob: 0.0,
                cutout_prob: 0.0,
                ..Default::default()
            },
            cutout_period_steps: 10,
            patch_mix: PatchMix {
                prob,
                max_patches: 2,
                min_px: 4,
                max_px: 8,
            },
            ..Default::default()
        }
    }

    #[test]
    fn patch_mix_pastes_other_envs_pixels_reproducibly() {
        let aug = [Some(3u64), None];
        let mut a = frames();
        augment_images(&cfg(1.0), &mut a, &aug, 0);
        let (f0, f1) = a.data.split_at(16 * 16 * 3);
        // Env 0 got env 1's pixels somewhere, and nothing else.
        let pasted = f0.iter().filter(|&&v| v == 200).count();
        assert!(pasted >= 4 * 4 * 3, "{pasted} pasted bytes");
        assert!(f0.iter().all(|&v| v == 10 || v == 200));
        // Env 1 is not augmented: untouched.
        assert!(f1.iter().all(|&v| v == 200));
        // Same seed and step: the same patches; the next period: others.
        let mut b = frames();
        augment_images(&cfg(1.0), &mut b, &aug, 9);
        assert_eq!(a.data, b.data);
        let mut c = frames();
        augment_images(&cfg(1.0), &mut c, &aug, 10);
        assert_ne!(a.data, c.data);
    }

    #[test]
    fn patch_mix_off_leaves_frames_alone() {
        let mut a = frames();
        augment_images(&cfg(0.0), &mut a, &[Some(3), Some(4)], 0);
        assert_eq!(a.data, frames().data);
    }

    #[test]
    fn patch_mix_rejects_bad_ranges() {
        for bad in [
            PatchMix {
                prob: 1.5,
                ..Default::default()
            },
            PatchMix {
                max_patches: 0,
                ..Default::default()
            },
            PatchMix {
                min_px: 30,
                ..Default::default()
            },
        ] {
            let c = DaggerConfig {
                patch_mix: bad,
                ..Default::default()
            };
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains("patch_mix"), "{e}");
        }
    }

    /// Three envs, embedding size 2 and one state float per row: env k's
    /// z is the unit vector of axis k % 2, its state 7 + k.
    fn feats3() -> Vec<f32> {
        vec![1.0, 0.0, 7.0, 0.0, 1.0, 8.0, 1.0, 0.0, 9.0]
    }

    #[test]
    fn embedding_mix_blends_other_envs_embeddings_and_renormalises() {
        let m = EmbeddingMix {
            prob: 1.0,
            period_share: 1.0,
            max_weight: 1.0,
        };
        let aug = [Some(5u64), None, Some(6)];
        let mut f = feats3();
        assert_eq!(m.mix(&mut f, (2, 3), &aug, 0), 2);
        for k in 0..3 {
            let z = &f[k * 3..k * 3 + 2];
            assert!((z[0].hypot(z[1]) - 1.0).abs() < 1e-5, "env {k}: {z:?}");
            // The state is never touched.
            assert_eq!(f[k * 3 + 2], 7.0 + k as f32);
        }
        // The clean episode keeps its embedding.
        assert_eq!(&f[3..5], &[0.0, 1.0]);
        // Reproducible within a period; other draws in another period.
        let mut g = feats3();
        m.mix(&mut g, (2, 3), &aug, 0);
        assert_eq!(f, g);
        let mixed_in_some_period = (1..20).any(|p| {
            let mut h = feats3();
            m.mix(&mut h, (2, 3), &aug, p);
            h != f
        });
        assert!(mixed_in_some_period);
        // Env 0 drew a donor among envs 1 and 2: with env 1 (axis 1) its
        // z leaves axis 0 unless α drew 0; with env 2 (axis 0) it stays.
        assert!(f[0] > 0.0 && f[1] >= 0.0);
    }

    #[test]
    fn embedding_mix_off_or_unmixed_periods_leave_features_alone() {
        let aug = [Some(5u64), Some(6), Some(7)];
        let off = EmbeddingMix::default();
        let mut f = feats3();
        assert_eq!(off.mix(&mut f, (2, 3), &aug, 0), 0);
        assert_eq!(f, feats3());
        let never = EmbeddingMix {
            prob: 1.0,
            period_share: 0.0,
            ..Default::default()
        };
        assert_eq!(never.mix(&mut f, (2, 3), &aug, 3), 0);
        assert_eq!(f, feats3());
    }

    #[test]
    fn embedding_mix_rejects_bad_ranges() {
        for bad in [
            EmbeddingMix {
                prob: -0.1,
                ..Default::default()
            },
            EmbeddingMix {
                period_share: 2.0,
                ..Default::default()
            },
            EmbeddingMix {
                max_weight: f64::NAN,
                ..Default::default()
            },
        ] {
            let c = DaggerConfig {
                embedding_mix: bad,
                ..Default::default()
            };
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains("embedding_mix"), "{e}");
        }
    }
}
