//! Recipes: every setting of a training run, as a TOML file.
//!
//! A recipe file (`configs/recipes/*.toml`) is the one source of truth of
//! the model it trains: [`TeacherRecipe`], [`StudentRecipe`] and
//! [`EncoderRecipe`] list every field (no field is silently defaulted
//! except the optional ones), unknown fields are errors, and
//! [`Recipe::validate`] checks ranges with errors naming the field. The
//! training examples take `--recipe FILE` (or a registered model's name)
//! and, for every field, an optional command-line override (the
//! `…Overrides` types, all `Option`s): given flags replace the file's
//! values, nothing else does.
//!
//! ```
//! use race_pipeline::recipe::{Recipe, TeacherOverrides, TeacherRecipe};
//! let file = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
//!     .join("../../configs/recipes/teacher-circle.toml");
//! let over = TeacherOverrides { steps: Some(1000), ..Default::default() };
//! let r: TeacherRecipe = race_pipeline::recipe::load(&file, &over).unwrap();
//! assert_eq!((r.track.as_str(), r.steps), ("circle", 1000));
//! ```

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize, de::DeserializeOwned};

/// What is wrong with a recipe.
#[derive(Debug, thiserror::Error)]
pub enum RecipeError {
    /// The file could not be read.
    #[error("reading recipe {path}: {source}")]
    Io {
        /// The recipe file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is not valid TOML, misses a field, or has an unknown one.
    #[error("recipe {path}: {message}")]
    Parse {
        /// The recipe file.
        path: PathBuf,
        /// The parser's message, naming the field.
        message: String,
    },
    /// A field's value is out of range.
    #[error("recipe field `{field}`: {reason}")]
    Invalid {
        /// The field.
        field: &'static str,
        /// Why the value is rejected.
        reason: String,
    },
}

/// A recipe type: a complete, validated set of training settings.
pub trait Recipe: Serialize + DeserializeOwned + Clone {
    /// Checks every field's range; the error names the field.
    fn validate(&self) -> Result<(), RecipeError>;
}

fn check(
    ok: bool,
    field: &'static str,
    reason: impl FnOnce() -> String,
) -> Result<(), RecipeError> {
    if ok {
        Ok(())
    } else {
        Err(RecipeError::Invalid {
            field,
            reason: reason(),
        })
    }
}

fn probability(field: &'static str, p: f64) -> Result<(), RecipeError> {
    check((0.0..=1.0).contains(&p), field, || {
        format!("must be a probability in [0, 1], got {p}")
    })
}

fn positive(field: &'static str, x: f64) -> Result<(), RecipeError> {
    check(x.is_finite() && x > 0.0, field, || {
        format!("must be finite and > 0, got {x}")
    })
}

fn non_negative(field: &'static str, x: f64) -> Result<(), RecipeError> {
    check(x.is_finite() && x >= 0.0, field, || {
        format!("must be finite and >= 0, got {x}")
    })
}

/// Reads the recipe file at `path`, replaces the fields `overrides` sets
/// (a struct of `Option`s whose field names are the recipe's), and
/// validates the result.
pub fn load<R: Recipe, O: Serialize>(path: &Path, overrides: &O) -> Result<R, RecipeError> {
    let text = std::fs::read_to_string(path).map_err(|source| RecipeError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    from_str(&text, overrides).map_err(|e| match e {
        RecipeError::Parse { message, .. } => RecipeError::Parse {
            path: path.to_path_buf(),
            message,
        },
        other => other,
    })
}

/// [`load`] from the recipe's text.
pub fn from_str<R: Recipe, O: Serialize>(text: &str, overrides: &O) -> Result<R, RecipeError> {
    let parse = |message: String| RecipeError::Parse {
        path: PathBuf::from("<text>"),
        message,
    };
    let mut table: toml::Table = toml::from_str(text).map_err(|e| parse(e.to_string()))?;
    // `None` fields serialise to nothing: only the given flags overlay.
    let over = toml::Table::try_from(overrides).map_err(|e| parse(e.to_string()))?;
    table.extend(over);
    let recipe = R::deserialize(toml::Value::Table(table)).map_err(|e| parse(e.to_string()))?;
    recipe.validate()?;
    Ok(recipe)
}

/// Writes `recipe` as TOML (the form [`load`] reads).
pub fn to_toml<R: Recipe>(recipe: &R) -> String {
    toml::to_string(recipe).expect("recipes are plain tables of TOML values")
}

/// How the teacher's reward measures progress (`race_env::ProgressMode`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Progress {
    /// Progress along the centre line between gate centres.
    CenterLine,
    /// Decrease of the distance to the target gate.
    GateDistance,
    /// Arc length along the track's minimum-time lap (`race_planner`,
    /// `results/time-optimal-<track>.json`, planned when missing).
    Reference,
}

impl From<Progress> for race_env::ProgressMode {
    fn from(p: Progress) -> Self {
        match p {
            Progress::CenterLine => race_env::ProgressMode::CenterLine,
            Progress::GateDistance => race_env::ProgressMode::GateDistance,
            Progress::Reference => race_env::ProgressMode::Reference,
        }
    }
}

/// How a student run keeps its best round.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Select {
    /// Most clean successes, then most probe successes, then the lap.
    Robust,
    /// Most clean successes, then the fastest clean lap.
    Clean,
    /// Most clean successes, then most successes on augmented views (the
    /// training augmentations, random convolution and cutout-color, over
    /// 30 more episodes at held-out seeds), then the lap: no test
    /// disturbance takes part, as the paper's protocol asks.
    Augmented,
}

impl Select {
    /// The recipe's spelling (`robust`, `clean`, `augmented`).
    pub fn label(self) -> &'static str {
        match self {
            Select::Robust => "robust",
            Select::Clean => "clean",
            Select::Augmented => "augmented",
        }
    }
}

/// Declares a recipe struct (serde, every field required unless listed as
/// optional) and its overrides struct (clap flags, every field an
/// `Option`), from one field list, so the two cannot drift apart.
macro_rules! recipe {
    (
        $(#[doc = $sdoc:literal])*
        $name:ident / $over:ident {
            $( $(#[doc = $doc:literal])* $field:ident : $ty:ty, )*
        }
        optional {
            $( $(#[doc = $odoc:literal])* $ofield:ident : $oty:ty, )*
        }
    ) => {
        $(#[doc = $sdoc])*
        #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
        #[serde(deny_unknown_fields)]
        pub struct $name {
            $( $(#[doc = $doc])* pub $field: $ty, )*
            $( $(#[doc = $odoc])* #[serde(default, skip_serializing_if = "Option::is_none")] pub $ofield: Option<$oty>, )*
        }

        #[doc = concat!("Command-line overrides of a [`", stringify!($name), "`]: each flag given replaces the recipe file's value.")]
        #[derive(Clone, Debug, Default, PartialEq, Serialize, clap::Args)]
        #[command(next_help_heading = "Recipe overrides (each defaults to the recipe file's value)")]
        pub struct $over {
            $( $(#[doc = $doc])* #[arg(long)] #[serde(skip_serializing_if = "Option::is_none")] pub $field: Option<$ty>, )*
            $( $(#[doc = $odoc])* #[arg(long)] #[serde(skip_serializing_if = "Option::is_none")] pub $ofield: Option<$oty>, )*
        }
    };
}

recipe! {
    /// The settings of a PPO teacher run (`train_teacher`).
    TeacherRecipe / TeacherOverrides {
        /// Track: a built-in name (circle, figure8, splits) or a TOML file.
        track: String,
        /// Environment steps to train for (the learning rate anneals over them).
        steps: u64,
        /// Seed of the initial weights, the envs and the sampling.
        seed: u64,
        /// Parallel environments.
        envs: usize,
        /// Evaluate (10 episodes) every this many PPO iterations.
        eval_every: usize,
        /// Weight of the perception-aware reward term per step (0: the ablation without it).
        perception_weight: f32,
        /// How the reward measures progress.
        progress: Progress,
        /// Share of episodes started along the track (the rest start at the start).
        along_track_prob: f32,
        /// Share of episodes started just after a random gate, flying on.
        after_gate_prob: f32,
        /// Passing within this many metres of a frame counts as a crash (training and checkpoint evaluation).
        collision_margin: f32,
        /// Stop once 10/10 and this many evaluations in a row did not better the best (0: run all steps).
        patience: usize,
        /// PPO rollout length per env and iteration.
        rollout_steps: usize,
        /// PPO minibatch size.
        minibatch: usize,
        /// PPO optimisation epochs per rollout.
        epochs: usize,
        /// PPO learning rate at the start (it anneals linearly to a tenth).
        lr: f64,
    }
    optional {
        /// Fine-tune this teacher (a registered name or a checkpoint path) instead of starting fresh.
        init: String,
        /// Training episode length in seconds (default: from the track, `Track::train_episode_s`).
        episode_s: f64,
        /// Evaluation episode limit in seconds (default: from the track, `Track::eval_time_limit_s`).
        time_limit: f64,
        /// Coefficient of the gate's image velocity in the perception term's exponent (default 1, the paper's form; 0: the image position alone).
        perception_velocity: f32,
        /// Share of the forward progress paid in proportion to how central the next gate is in the image, in [0, 1] (default 0, the paper's reward; `race_env::RewardConfig::perception_progress`).
        perception_progress: f32,
        /// Slices of each PPO minibatch whose gradients run side by side (`ppo::PpoConfig::grad_shards`; default 1, candle's backward; each update equal up to rounding, so a run in slices is a different run of the same recipe).
        grad_shards: usize,
    }
}

impl Recipe for TeacherRecipe {
    fn validate(&self) -> Result<(), RecipeError> {
        check(self.steps >= 1, "steps", || "must be at least 1".into())?;
        check(self.envs >= 1, "envs", || "must be at least 1".into())?;
        check(self.eval_every >= 1, "eval_every", || {
            "must be at least 1".into()
        })?;
        non_negative("perception_weight", self.perception_weight.into())?;
        if let Some(k) = self.perception_velocity {
            non_negative("perception_velocity", k.into())?;
        }
        if let Some(b) = self.perception_progress {
            probability("perception_progress", b.into())?;
        }
        probability("along_track_prob", self.along_track_prob.into())?;
        probability("after_gate_prob", self.after_gate_prob.into())?;
        check(
            self.along_track_prob + self.after_gate_prob <= 1.0,
            "after_gate_prob",
            || {
                format!(
                    "along_track_prob + after_gate_prob must be at most 1, got {} + {}",
                    self.along_track_prob, self.after_gate_prob
                )
            },
        )?;
        non_negative("collision_margin", self.collision_margin.into())?;
        check(self.rollout_steps >= 1, "rollout_steps", || {
            "must be at least 1".into()
        })?;
        check(self.minibatch >= 1, "minibatch", || {
            "must be at least 1".into()
        })?;
        if let Some(k) = self.grad_shards {
            check((1..=self.minibatch).contains(&k), "grad_shards", || {
                format!("must be in 1 ..= minibatch ({}), got {k}", self.minibatch)
            })?;
        }
        if let Some(s) = self.episode_s {
            positive("episode_s", s)?;
        }
        if let Some(s) = self.time_limit {
            positive("time_limit", s)?;
        }
        Ok(())
    }
}

recipe! {
    /// The settings of a DAgger student run (`train_student`).
    StudentRecipe / StudentOverrides {
        /// Track: a built-in name or a TOML file.
        track: String,
        /// The teacher to distil (a registered name or a checkpoint path).
        teacher: String,
        /// The frozen image encoder (a registered name or a checkpoint path).
        encoder: String,
        /// DAgger rounds.
        rounds: usize,
        /// Seed of the network, the rollouts and the sampling.
        seed: u64,
        /// Parallel rollout environments.
        envs: usize,
        /// Control steps per env and round.
        steps: usize,
        /// Gradient updates per round.
        updates: usize,
        /// Weight λ of the latent-matching loss L_E.
        lambda: f64,
        /// Share of rollout episodes seen through the encoder's training augmentations.
        augment: f64,
        /// Random-convolution probability of an augmented episode.
        random_conv_prob: f32,
        /// Probability of cutout rectangles in an augmented episode.
        cutout_prob: f32,
        /// Most cutout rectangles.
        max_cutouts: usize,
        /// Largest cutout side (px).
        max_cutout_px: usize,
        /// Redraw the cutouts every this many control steps (0: once per episode).
        cutout_period: usize,
        /// Teacher takes over when the student's action is this far off (0: never).
        takeover: f64,
        /// Learning rate at the start of every round.
        lr: f64,
        /// Learning rate at the end of every round (cosine).
        lr_final: f64,
        /// β (share of teacher actions) of the first round.
        beta_start: f64,
        /// Rounds over which β falls to 0.
        beta_rounds: usize,
        /// TCN channels (ignored with `init`).
        channels: usize,
        /// TCN history length (ignored with `init`).
        history: usize,
        /// Probability that a 100-step period of the scene is disturbed (blue boxes, objects, brightness, hue): 0 keeps the test disturbances unseen.
        scene_prob: f64,
        /// Chance that a disturbed period has blue boxes.
        blue_box_prob: f64,
        /// Fewest blue boxes in a period that has them.
        min_blue_boxes: usize,
        /// Share of episodes with state noise of a per-episode std in [0, noise_max].
        noise_prob: f64,
        /// Largest per-episode state-noise std.
        noise_max: f32,
        /// Fixed state-noise std added in every episode.
        state_noise: f32,
        /// How the kept round is chosen.
        select: Select,
        /// Blue-box probe placements (0: one placement, seed 7).
        box_placements: u64,
    }
    optional {
        /// Continue from this student checkpoint (weights and input statistics).
        init: String,
        /// A fourth probe: the clean scene seen with this hue shift.
        hue_probe: f32,
        /// Share of augmented episodes with patches of other rollout frames pasted in (`policy_tcn::PatchMix`; default 0).
        patch_mix: f64,
        /// Most pasted patches per frame (default 4).
        max_patches: usize,
        /// Largest pasted patch side in px (default 24).
        max_patch_px: usize,
        /// Share of augmented episodes whose image embedding is mixed with other envs' (`policy_tcn::EmbeddingMix`; default 0).
        embedding_mix: f64,
        /// Largest weight of the other env's embedding in a mixed period (default 0.5).
        embedding_mix_weight: f64,
        /// Smallest cutout side in px (default 4, `byol_encoder::AugmentConfig`'s).
        min_cutout_px: usize,
        /// Slices of each minibatch whose gradients run side by side (`policy_tcn::imitation_grads`; default 1, candle's backward; 2 made rounds about 1.5 times faster on two cores, each update equal up to rounding).
        grad_shards: usize,
    }
}

impl Recipe for StudentRecipe {
    fn validate(&self) -> Result<(), RecipeError> {
        check(self.rounds >= 1, "rounds", || "must be at least 1".into())?;
        check(self.envs >= 1, "envs", || "must be at least 1".into())?;
        check(self.steps >= 1, "steps", || "must be at least 1".into())?;
        check(self.updates >= 1, "updates", || "must be at least 1".into())?;
        non_negative("lambda", self.lambda)?;
        probability("augment", self.augment)?;
        probability("random_conv_prob", self.random_conv_prob.into())?;
        probability("cutout_prob", self.cutout_prob.into())?;
        non_negative("takeover", self.takeover)?;
        positive("lr", self.lr)?;
        positive("lr_final", self.lr_final)?;
        probability("beta_start", self.beta_start)?;
        probability("scene_prob", self.scene_prob)?;
        probability("blue_box_prob", self.blue_box_prob)?;
        check(
            (1..=60).contains(&self.min_blue_boxes),
            "min_blue_boxes",
            || {
                format!(
                    "must be in 1..=60 (the fewest blue boxes of a randomised scene), got {}",
                    self.min_blue_boxes
                )
            },
        )?;
        probability("noise_prob", self.noise_prob)?;
        non_negative("noise_max", self.noise_max.into())?;
        non_negative("state_noise", self.state_noise.into())?;
        if let Some(p) = self.patch_mix {
            probability("patch_mix", p)?;
        }
        if let Some(p) = self.embedding_mix {
            probability("embedding_mix", p)?;
        }
        if let Some(w) = self.embedding_mix_weight {
            probability("embedding_mix_weight", w)?;
        }
        check(self.max_patches != Some(0), "max_patches", || {
            "must be at least 1".into()
        })?;
        check(
            self.max_patch_px.is_none_or(|px| px >= 8),
            "max_patch_px",
            || "must be at least 8 (the smallest patch side)".into(),
        )?;
        check(self.grad_shards != Some(0), "grad_shards", || {
            "must be at least 1".into()
        })?;
        if let Some(px) = self.min_cutout_px {
            check(px >= 1 && px <= self.max_cutout_px, "min_cutout_px", || {
                format!(
                    "must be in 1..=max_cutout_px ({}), got {px}",
                    self.max_cutout_px
                )
            })?;
        }
        if let Some(h) = self.hue_probe {
            check(
                h.is_finite() && (-1.0..=1.0).contains(&h),
                "hue_probe",
                || format!("must be a hue shift in [-1, 1] (fraction of the wheel), got {h}"),
            )?;
        }
        check(
            self.select == Select::Robust || (self.hue_probe.is_none() && self.box_placements == 0),
            "select",
            || {
                "hue_probe and box_placements need select = \"robust\" (the probes pick the kept round)".into()
            },
        )?;
        Ok(())
    }
}

recipe! {
    /// The settings of an encoder: its dataset (`encoder_dataset`) and its
    /// training (`train_encoder`).
    EncoderRecipe / EncoderOverrides {
        /// Dataset directory (written by `encoder_dataset`, read by `train_encoder`).
        data: String,
        /// Images in the dataset (an equal share per built-in track).
        images: usize,
        /// Seed of the dataset's rollouts and perturbations.
        dataset_seed: u64,
        /// The teacher flying each built-in track's dataset rollouts, as `track=model` (a registered name or a checkpoint path); a track not listed is flown by the baseline controller.
        flight_teachers: Vec<String>,
        /// Share of 64-image groups rendered among blue boxes and random objects (0: a clean dataset, as in the paper).
        distractor_prob: f32,
        /// Most blue boxes in a distractor group.
        max_blue_boxes: usize,
        /// Most random objects in a distractor group.
        max_random_objects: usize,
        /// Training epochs.
        epochs: usize,
        /// Minibatch size.
        batch: usize,
        /// Seed of the weights and the batches.
        seed: u64,
        /// Train with the BYOL loss beside detection (false: detection only, the ablation).
        byol: bool,
    }
    optional {
        /// Width multiple of the backbone and neck channels (default: 1, channels 8-16-32-64-64 and neck 32).
        width: f64,
        /// How the detector's scales are joined before its heads, `top-down` (FPN-like), `lateral` (each scale on its own) or `top-down-16` (no path from stride 32; default: top-down; `byol_encoder::Neck`).
        neck: byol_encoder::Neck,
        /// 3×3 convolutions of the detector's neck at strides 8 and 16 (default: 1; `byol_encoder::EncoderConfig::neck_depth`).
        neck_depth: usize,
        /// Share of 64-image groups rendered with the warehouse's floor, ceiling and walls in colours drawn uniformly from the RGB cube, the gates unchanged (default: 0, the warehouse's own colours; domain randomisation of the background, `gate_render::RoomColors::random`).
        room_color_prob: f32,
        /// Centre-sampling radius of the detection targets in strides (default: 0, the centre cell only; `byol_encoder::DetectionConfig::center_radius`).
        center_radius: f32,
        /// Probability that a training view gets rectangles of other views of the batch pasted in, labels moved with them (default: 0, as in the paper; `byol_encoder::AugmentConfig::paste_prob`).
        paste_prob: f32,
        /// Probability that a gate whose opening is wholly in a training view gets another view of the batch behind it, the pixels inside its opening replaced, labels covered and carried as by a paste (default: 0, as in the paper; `byol_encoder::AugmentConfig::backdrop_prob`).
        backdrop_prob: f32,
        /// Probability that a training view gets cutout-color rectangles (default: 0.5, `byol_encoder::AugmentConfig::cutout_prob`).
        cutout_prob: f32,
        /// Most cutout-color rectangles per view (default: 3).
        max_cutouts: usize,
        /// Smallest cutout side in px (default: 4).
        min_cutout_px: usize,
        /// Largest cutout side in px (default: 20).
        max_cutout_px: usize,
        /// Share of cutout rectangles in the colour of a random pixel of the view instead of a uniformly random one (default: 0, the paper's; `byol_encoder::AugmentConfig::cutout_pixel_color_prob`).
        cutout_pixel_color_prob: f32,
        /// Probability that a training view gets BYOL's colour jitter of the whole image (brightness, contrast 0.4, saturation 0.2, hue ±0.1 of the wheel; default: 0, as in the paper; `byol_encoder::AugmentConfig::color_jitter_prob`).
        color_jitter_prob: f32,
        /// Probability that a training view is turned to grayscale (default: 0, as in the paper; BYOL's is 0.2; `byol_encoder::AugmentConfig::grayscale_prob`).
        grayscale_prob: f32,
        /// Loss of the box regression, `smooth-l1` or `giou` (default: smooth-l1; `byol_encoder::BoxLoss`).
        box_loss: byol_encoder::BoxLoss,
        /// Objectness target of a positive cell: the IoU of its predicted box instead of 1 (default: false; `byol_encoder::DetectionConfig::iou_objectness`).
        iou_objectness: bool,
        /// Side in pixels of the square camera images the dataset is rendered at, and so of the encoder's input and of every student on it (default: 64, the renderer's default camera; a multiple of 32). The field of view does not change: a gate spans `image_size / 64` times the pixels it spans at 64.
        image_size: usize,
        /// Slices of each batch whose gradients run side by side (`byol_encoder::TrainConfig::grad_shards`; default 1, candle's backward; 2 made steps about 1.65 times faster on two cores, each step equal up to rounding).
        grad_shards: usize,
    }
}

impl Recipe for EncoderRecipe {
    fn validate(&self) -> Result<(), RecipeError> {
        check(self.images >= 64, "images", || {
            format!("must be at least 64, got {}", self.images)
        })?;
        probability("distractor_prob", self.distractor_prob.into())?;
        for t in &self.flight_teachers {
            check(
                t.split_once('=')
                    .is_some_and(|(a, b)| !a.is_empty() && !b.is_empty()),
                "flight_teachers",
                || format!("entries look like `track=model`, got `{t}`"),
            )?;
        }
        check(self.epochs >= 1, "epochs", || "must be at least 1".into())?;
        check(self.batch >= 2, "batch", || "must be at least 2".into())?;
        if let Some(w) = self.width {
            positive("width", w)?;
        }
        if let Some(d) = self.neck_depth {
            check((1..=8).contains(&d), "neck_depth", || {
                format!("must be in 1..=8, got {d}")
            })?;
        }
        if let Some(r) = self.center_radius {
            non_negative("center_radius", r.into())?;
        }
        if let Some(p) = self.paste_prob {
            probability("paste_prob", p.into())?;
        }
        if let Some(p) = self.backdrop_prob {
            probability("backdrop_prob", p.into())?;
        }
        if let Some(p) = self.room_color_prob {
            probability("room_color_prob", p.into())?;
        }
        if let Some(p) = self.cutout_prob {
            probability("cutout_prob", p.into())?;
        }
        if let Some(p) = self.cutout_pixel_color_prob {
            probability("cutout_pixel_color_prob", p.into())?;
        }
        if let Some(n) = self.max_cutouts {
            check(n >= 1, "max_cutouts", || {
                format!("must be at least 1, got {n}")
            })?;
        }
        let default_aug = byol_encoder::AugmentConfig::default();
        let (lo, hi) = (
            self.min_cutout_px.unwrap_or(default_aug.min_cutout_px),
            self.max_cutout_px.unwrap_or(default_aug.max_cutout_px),
        );
        check(lo >= 1, "min_cutout_px", || {
            format!("must be at least 1, got {lo}")
        })?;
        check(hi >= lo, "max_cutout_px", || {
            format!("must be at least min_cutout_px ({lo}), got {hi}")
        })?;
        if let Some(p) = self.color_jitter_prob {
            probability("color_jitter_prob", p.into())?;
        }
        if let Some(p) = self.grayscale_prob {
            probability("grayscale_prob", p.into())?;
        }
        if let Some(s) = self.image_size {
            check(
                (32..=512).contains(&s) && s.is_multiple_of(32),
                "image_size",
                || format!("must be a multiple of 32 in 32..=512, got {s}"),
            )?;
        }
        if let Some(k) = self.grad_shards {
            check((1..=self.batch).contains(&k), "grad_shards", || {
                format!("must be in 1..=batch ({}), got {k}", self.batch)
            })?;
        }
        Ok(())
    }
}

impl EncoderRecipe {
    /// The camera the dataset is rendered with: the renderer's default
    /// camera at `image_size` pixels square.
    pub fn camera(&self) -> gate_render::CameraConfig {
        gate_render::CameraConfig::square(self.image_size.unwrap_or(64) as u32)
    }

    /// The teacher `flight_teachers` names for `track`, if any.
    pub fn flight_teacher(&self, track: &str) -> Option<&str> {
        self.flight_teachers
            .iter()
            .filter_map(|t| t.split_once('='))
            .find(|(a, _)| *a == track)
            .map(|(_, b)| b)
    }
}

/// A student ensemble (`train_student` with this recipe): the member
/// recipe distilled once per DAgger seed, the members flown together with
/// their mean action ([`crate::models::EnsembleFile`]). Further members
/// may come from other recipes (`[[also]]`, e.g. students of another
/// encoder; every member must share the teacher).
///
/// ```toml
/// member_recipe = "student-splits-unseen.toml"   # relative to this file
/// seeds = [0, 1, 2]
///
/// [[also]]                                        # optional, repeatable
/// member_recipe = "student-splits-unseen-giou.toml"
/// seeds = [0]
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnsembleRecipe {
    /// The student recipe every member is trained from, relative to the
    /// ensemble recipe's file.
    pub member_recipe: PathBuf,
    /// One member per DAgger seed (the member recipe's `seed` replaced).
    pub seeds: Vec<u64>,
    /// Members from further recipes, after those of `member_recipe`
    /// (default: none).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub also: Vec<MemberGroup>,
}

/// Members of an [`EnsembleRecipe`] trained from one student recipe.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MemberGroup {
    /// The student recipe, relative to the ensemble recipe's file.
    pub member_recipe: PathBuf,
    /// One member per DAgger seed.
    pub seeds: Vec<u64>,
}

impl MemberGroup {
    /// The member recipe's file, resolved against `path`, the ensemble
    /// recipe's own file.
    pub fn recipe_path(&self, path: &Path) -> PathBuf {
        if self.member_recipe.is_absolute() {
            self.member_recipe.clone()
        } else {
            path.parent()
                .unwrap_or(Path::new("."))
                .join(&self.member_recipe)
        }
    }
}

impl EnsembleRecipe {
    /// Whether the recipe file at `path` is an ensemble recipe (it has a
    /// `seeds` key) rather than a single student's.
    pub fn is_ensemble_file(path: &Path) -> bool {
        std::fs::read_to_string(path)
            .ok()
            .and_then(|t| t.parse::<toml::Table>().ok())
            .is_some_and(|t| t.contains_key("seeds"))
    }

    /// Reads and checks the ensemble recipe at `path`: at least one seed
    /// per member recipe, no seed twice in one, no member recipe twice.
    pub fn load(path: &Path) -> Result<Self, RecipeError> {
        let text = std::fs::read_to_string(path).map_err(|source| RecipeError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let r: Self = toml::from_str(&text).map_err(|e| RecipeError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        let groups = r.groups();
        for g in &groups {
            check(!g.seeds.is_empty(), "seeds", || {
                format!(
                    "must list at least one seed of {}",
                    g.member_recipe.display()
                )
            })?;
            let mut sorted = g.seeds.clone();
            sorted.sort_unstable();
            sorted.dedup();
            check(sorted.len() == g.seeds.len(), "seeds", || {
                format!(
                    "lists a seed of {} twice: {:?}",
                    g.member_recipe.display(),
                    g.seeds
                )
            })?;
        }
        let mut files: Vec<PathBuf> = groups.iter().map(|g| g.recipe_path(path)).collect();
        files.sort();
        files.dedup();
        check(files.len() == groups.len(), "also", || {
            "names a member recipe twice (list its seeds once)".into()
        })?;
        Ok(r)
    }

    /// The member recipe's file, resolved against `path`, the ensemble
    /// recipe's own file.
    pub fn member_recipe_path(&self, path: &Path) -> PathBuf {
        self.groups()[0].recipe_path(path)
    }

    /// Every member recipe with its seeds: `member_recipe` first, then
    /// `also` in order.
    pub fn groups(&self) -> Vec<MemberGroup> {
        let mut out = vec![MemberGroup {
            member_recipe: self.member_recipe.clone(),
            seeds: self.seeds.clone(),
        }];
        out.extend(self.also.iter().cloned());
        out
    }
}

/// The recipe file a `--recipe` argument names: a path to a TOML file, or
/// the name of a registered model (its recipe).
pub fn recipe_path(
    arg: &str,
    registry: &crate::registry::Registry,
) -> Result<PathBuf, crate::registry::RegistryError> {
    if arg.ends_with(".toml") || Path::new(arg).is_file() {
        return Ok(PathBuf::from(arg));
    }
    let entry = registry.get(arg)?;
    Ok(registry.recipe(entry))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn recipes_dir() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/recipes")
    }

    #[test]
    fn a_bad_ensemble_recipe_names_what_is_wrong() {
        let dir = std::env::temp_dir().join(format!("vr-ens-recipe-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let write = |name: &str, text: &str| {
            let p = dir.join(name);
            std::fs::write(&p, text).unwrap();
            p
        };
        let ok = write("ok.toml", "member_recipe = \"m.toml\"\nseeds = [2, 0]\n");
        assert!(EnsembleRecipe::is_ensemble_file(&ok));
        let r = EnsembleRecipe::load(&ok).unwrap();
        assert_eq!(r.seeds, vec![2, 0]);
        assert_eq!(r.member_recipe_path(&ok), dir.join("m.toml"));
        assert_eq!(r.groups().len(), 1);
        // Members of a second recipe come after the first's.
        let two = write(
            "two.toml",
            "member_recipe = \"m.toml\"\nseeds = [0, 1]\n\n[[also]]\nmember_recipe = \"n.toml\"\nseeds = [0]\n",
        );
        let g = EnsembleRecipe::load(&two).unwrap().groups();
        assert_eq!(g.len(), 2);
        assert_eq!(
            (g[0].recipe_path(&two), g[0].seeds.clone()),
            (dir.join("m.toml"), vec![0, 1])
        );
        assert_eq!(
            (g[1].recipe_path(&two), g[1].seeds.clone()),
            (dir.join("n.toml"), vec![0])
        );
        for (name, text, what) in [
            (
                "empty.toml",
                "member_recipe = \"m.toml\"\nseeds = []\n",
                "seeds",
            ),
            (
                "twice.toml",
                "member_recipe = \"m.toml\"\nseeds = [1, 1]\n",
                "twice",
            ),
            (
                "extra.toml",
                "member_recipe = \"m.toml\"\nseeds = [1]\nrounds = 3\n",
                "rounds",
            ),
            ("none.toml", "seeds = [1]\n", "member_recipe"),
            (
                "again.toml",
                "member_recipe = \"m.toml\"\nseeds = [0]\n[[also]]\nmember_recipe = \"m.toml\"\nseeds = [1]\n",
                "twice",
            ),
            (
                "also-empty.toml",
                "member_recipe = \"m.toml\"\nseeds = [0]\n[[also]]\nmember_recipe = \"n.toml\"\nseeds = []\n",
                "n.toml",
            ),
        ] {
            let e = EnsembleRecipe::load(&write(name, text))
                .unwrap_err()
                .to_string();
            assert!(e.contains(what), "{name}: {e}");
        }
        // A single student's recipe is not an ensemble's.
        assert!(!EnsembleRecipe::is_ensemble_file(
            &recipes_dir().join("student-splits-unseen.toml")
        ));
        assert!(EnsembleRecipe::is_ensemble_file(
            &recipes_dir().join("student-splits-unseen-ensemble.toml")
        ));
    }

    #[test]
    fn every_recipe_file_loads_and_round_trips() {
        let mut n = 0;
        for f in std::fs::read_dir(recipes_dir()).unwrap() {
            let p = f.unwrap().path();
            let name = p.file_name().unwrap().to_string_lossy().to_string();
            if name.starts_with("teacher-") {
                let r: TeacherRecipe = load(&p, &TeacherOverrides::default()).unwrap();
                assert_eq!(
                    from_str::<TeacherRecipe, _>(&to_toml(&r), &TeacherOverrides::default())
                        .unwrap(),
                    r
                );
            } else if EnsembleRecipe::is_ensemble_file(&p) {
                // Its member recipe is a student recipe of this directory.
                let e = EnsembleRecipe::load(&p).unwrap();
                for g in e.groups() {
                    let m = g.recipe_path(&p);
                    assert!(m.is_file(), "{name}: {}", m.display());
                    assert!(!EnsembleRecipe::is_ensemble_file(&m), "{name}");
                    let _: StudentRecipe = load(&m, &StudentOverrides::default()).unwrap();
                }
            } else if name.starts_with("student-") {
                let r: StudentRecipe = load(&p, &StudentOverrides::default()).unwrap();
                assert_eq!(
                    from_str::<StudentRecipe, _>(&to_toml(&r), &StudentOverrides::default())
                        .unwrap(),
                    r
                );
            } else {
                let r: EncoderRecipe = load(&p, &EncoderOverrides::default()).unwrap();
                assert_eq!(
                    from_str::<EncoderRecipe, _>(&to_toml(&r), &EncoderOverrides::default())
                        .unwrap(),
                    r
                );
            }
            n += 1;
        }
        assert!(n >= 9, "{n} recipe files");
    }

    #[test]
    fn overrides_replace_only_the_given_fields() {
        let p = recipes_dir().join("student-splits.toml");
        let base: StudentRecipe = load(&p, &StudentOverrides::default()).unwrap();
        let over = StudentOverrides {
            rounds: Some(2),
            select: Some(Select::Clean),
            box_placements: Some(0),
            hue_probe: None,
            ..Default::default()
        };
        // The shipped Split-S recipe has a hue probe, which needs `robust`.
        let e = load::<StudentRecipe, _>(&p, &over).unwrap_err().to_string();
        assert!(e.contains("`select`"), "{e}");
        let over = StudentOverrides {
            rounds: Some(2),
            ..Default::default()
        };
        let r: StudentRecipe = load(&p, &over).unwrap();
        assert_eq!(r.rounds, 2);
        assert_eq!(
            StudentRecipe {
                rounds: base.rounds,
                ..r
            },
            base
        );
    }

    #[test]
    fn a_bad_recipe_is_an_error_naming_the_field() {
        let p = recipes_dir().join("teacher-circle.toml");
        let text = std::fs::read_to_string(&p).unwrap();
        let cases = [
            (text.replace("steps =", "stepz ="), "stepz"),
            (text.replace("seed = 0\n", ""), "missing field `seed`"),
            (
                text.replace("progress = \"center-line\"", "progress = \"sideways\""),
                "sideways",
            ),
            (
                text.replace("after_gate_prob = 0.0", "after_gate_prob = 1.5"),
                "`after_gate_prob`",
            ),
            (text.replace("envs = 128", "envs = 0"), "`envs`"),
        ];
        for (t, needle) in cases {
            assert_ne!(t, text, "case {needle} did not change the text");
            let e = from_str::<TeacherRecipe, _>(&t, &TeacherOverrides::default())
                .unwrap_err()
                .to_string();
            assert!(e.contains(needle), "{needle}: {e}");
        }
        // A scene randomisation without blue boxes is not a recipe error
        // left for training to find.
        let student = std::fs::read_to_string(recipes_dir().join("student-circle.toml")).unwrap();
        let t = student.replace("min_blue_boxes = 1", "min_blue_boxes = 0");
        assert_ne!(t, student);
        let e = from_str::<StudentRecipe, _>(&t, &StudentOverrides::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("`min_blue_boxes`") && e.contains("got 0"), "{e}");
        // Cutouts whose smallest side is 0 or exceeds their largest (20 px).
        for (px, ok) in [(0, false), (2, true), (20, true), (21, false)] {
            let t = format!("{student}min_cutout_px = {px}\n");
            let r = from_str::<StudentRecipe, _>(&t, &StudentOverrides::default());
            match (ok, r) {
                (true, Ok(r)) => assert_eq!(r.min_cutout_px, Some(px)),
                (false, Err(e)) => {
                    let e = e.to_string();
                    assert!(
                        e.contains("`min_cutout_px`") && e.contains(&format!("got {px}")),
                        "{e}"
                    );
                }
                (ok, r) => panic!("min_cutout_px = {px}: expected ok = {ok}, got {r:?}"),
            }
        }
        // An encoder's gradient slices: 1..=batch (64).
        let enc = std::fs::read_to_string(recipes_dir().join("encoder-96-s1.toml")).unwrap();
        for (k, ok) in [(0, false), (1, true), (2, true), (64, true), (65, false)] {
            let t = format!("{enc}grad_shards = {k}\n");
            match (
                ok,
                from_str::<EncoderRecipe, _>(&t, &EncoderOverrides::default()),
            ) {
                (true, Ok(r)) => {
                    assert_eq!(r.grad_shards, Some(k));
                    assert_eq!(crate::train::encoder::configs(&r).0.grad_shards, k);
                }
                (false, Err(e)) => {
                    let e = e.to_string();
                    assert!(
                        e.contains("`grad_shards`") && e.contains(&format!("got {k}")),
                        "{e}"
                    );
                }
                (ok, r) => panic!("grad_shards = {k}: expected ok = {ok}, got {r:?}"),
            }
        }
        // An encoder's cutouts: the sizes in order, at least one rectangle,
        // and the fields reach the training settings.
        for (extra, needle) in [
            ("max_cutout_px = 3\n", Some("`max_cutout_px`")),
            ("min_cutout_px = 0\n", Some("`min_cutout_px`")),
            ("max_cutouts = 0\n", Some("`max_cutouts`")),
            ("neck_depth = 0\n", Some("`neck_depth`")),
            ("neck = \"bottom-up\"\n", Some("neck")),
            ("cutout_prob = 1.5\n", Some("`cutout_prob`")),
            ("backdrop_prob = -0.5\n", Some("`backdrop_prob`")),
            (
                "cutout_pixel_color_prob = -0.1\n",
                Some("`cutout_pixel_color_prob`"),
            ),
            (
                "cutout_prob = 0.8\nmax_cutouts = 8\nmin_cutout_px = 2\nmax_cutout_px = 16\ncutout_pixel_color_prob = 0.5\n",
                None,
            ),
        ] {
            let r = from_str::<EncoderRecipe, _>(
                &format!("{enc}{extra}"),
                &EncoderOverrides::default(),
            );
            match (needle, r) {
                (None, Ok(r)) => {
                    let a = crate::train::encoder::configs(&r).0.augment;
                    assert_eq!(
                        (
                            a.cutout_prob,
                            a.max_cutouts,
                            a.min_cutout_px,
                            a.max_cutout_px,
                            a.cutout_pixel_color_prob
                        ),
                        (0.8, 8, 2, 16, 0.5)
                    );
                }
                (Some(n), Err(e)) => assert!(e.to_string().contains(n), "{n}: {e}"),
                (n, r) => panic!("{extra}: expected an error naming {n:?}, got {r:?}"),
            }
        }
        let e =
            load::<TeacherRecipe, _>(Path::new("/nonexistent.toml"), &TeacherOverrides::default())
                .unwrap_err();
        assert!(e.to_string().contains("/nonexistent.toml"), "{e}");
    }
}
