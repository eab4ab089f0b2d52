//! Model cards: what a checkpoint is, what trained it, and how it did.
//!
//! [`ModelCard`] is the one card type of the pipeline, with one writer
//! ([`ModelCard::to_json`], which the trainers embed in the checkpoint)
//! and one reader ([`ModelCard::read`] / [`ModelCard::from_json`]). The
//! reader also accepts the three card shapes written before this type
//! (the teacher, student and encoder manifests), converting them: their
//! settings are kept as recorded, and `recipe` is `None` (they predate
//! recipe files; the recipe files of the shipped models are tested
//! against their recorded settings instead).

use std::path::Path;

use byol_encoder::{DatasetManifest, DetectionMetrics, EncoderConfig, TrainConfig};
use policy_tcn::{DaggerConfig, MlpConfig, RoundStats, TcnConfig};
use ppo::PpoConfig;
use race_env::{EnvConfig, EvalReport};
use serde::{Deserialize, Serialize};

use crate::recipe::{EncoderRecipe, StudentRecipe, TeacherRecipe};
pub use crate::registry::ModelKind;

/// The card format [`ModelCard::to_json`] writes. Cards without a
/// `schema_version` are the older manifests (read as version 1).
pub const CARD_SCHEMA_VERSION: u32 = 2;

/// The models a checkpoint was made from.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Parents {
    /// The teacher a student was distilled from.
    pub teacher: Option<String>,
    /// The frozen encoder a student sees through.
    pub encoder: Option<String>,
    /// The checkpoint training started from (fine-tuning, continuation).
    pub init: Option<String>,
}

/// Where a checkpoint came from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Provenance {
    /// The command line of the run.
    pub command: String,
    /// The run's seed.
    pub seed: u64,
    /// The git revision the binary was built from (`-dirty` with local changes).
    pub git_revision: String,
    /// The rendering device of runs that render (`None`: none, or not recorded).
    pub renderer: Option<String>,
    /// Wall time of the run until this checkpoint was written (s).
    pub wall_time_s: f64,
}

/// The recipe a run was started with, by kind.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
// One per model card, read once: the student's larger variant costs
// nothing worth a box and the indirection it would add at every match.
#[allow(clippy::large_enum_variant)]
pub enum CardRecipe {
    /// A teacher's.
    Teacher(TeacherRecipe),
    /// A student's.
    Student(StudentRecipe),
    /// An encoder's.
    Encoder(EncoderRecipe),
}

impl CardRecipe {
    /// The kind of model the recipe trains.
    pub fn kind(&self) -> ModelKind {
        match self {
            CardRecipe::Teacher(_) => ModelKind::Teacher,
            CardRecipe::Student(_) => ModelKind::Student,
            CardRecipe::Encoder(_) => ModelKind::Encoder,
        }
    }
}

/// What a teacher run recorded.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TeacherDetails {
    /// Env steps run when the checkpoint was written.
    pub env_steps: u64,
    /// Env steps at the best evaluation (the checkpoint).
    pub best_at_env_steps: u64,
    /// The PPO settings.
    pub ppo: PpoConfig,
    /// The network.
    pub model: MlpConfig,
    /// The training env (reward, starts, margins).
    pub env: EnvConfig,
    /// The baseline controller's lap on the track, for comparison.
    pub baseline_lap_time_s: Option<f64>,
}

/// What a student run recorded.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudentDetails {
    /// Rounds run when the checkpoint was written.
    pub rounds_done: usize,
    /// The kept round.
    pub best_round: usize,
    /// How the kept round was chosen (`robust` or `clean`).
    pub select: String,
    /// The DAgger settings (randomisation, augmentation, schedule).
    pub dagger: DaggerConfig,
    /// The TCN.
    pub student: TcnConfig,
    /// Per-round metrics.
    pub rounds: Vec<RoundStats>,
    /// The rounds whose weights were averaged into this checkpoint
    /// (`average_rounds`); empty for a kept round's own weights.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub averaged_rounds: Vec<usize>,
}

/// What an encoder run recorded.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EncoderDetails {
    /// The dataset directory.
    pub dataset_dir: String,
    /// The dataset's own manifest (its command, sources, distractors).
    pub dataset: DatasetManifest,
    /// Images trained on.
    pub train_images: usize,
    /// Held-out images.
    pub heldout_images: usize,
    /// Epochs run.
    pub epochs_done: usize,
    /// Optimiser steps run.
    pub steps: usize,
    /// The network.
    pub encoder: EncoderConfig,
    /// The training settings.
    pub training: TrainConfig,
    /// Detection on the dataset's held-out images.
    pub heldout: DetectionMetrics,
}

/// The kind-specific part of a card (cards are read once per load, so
/// the size difference of the variants does not matter).
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CardDetails {
    /// A teacher's.
    Teacher(TeacherDetails),
    /// A student's.
    Student(StudentDetails),
    /// An encoder's.
    Encoder(EncoderDetails),
}

impl CardDetails {
    /// The kind of model the details describe.
    pub fn kind(&self) -> ModelKind {
        match self {
            CardDetails::Teacher(_) => ModelKind::Teacher,
            CardDetails::Student(_) => ModelKind::Student,
            CardDetails::Encoder(_) => ModelKind::Encoder,
        }
    }
}

/// The model card of one checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelCard {
    /// [`CARD_SCHEMA_VERSION`] for cards this type wrote; 1 for the older
    /// manifests it converted.
    pub schema_version: u32,
    /// What the model is.
    pub kind: ModelKind,
    /// The track it was trained on (teachers and students).
    pub track: Option<String>,
    /// The models it was made from.
    pub parents: Parents,
    /// The recipe of the run (`None` for cards older than recipe files).
    pub recipe: Option<CardRecipe>,
    /// Where it came from.
    pub provenance: Provenance,
    /// The evaluation that selected the checkpoint (teachers, students).
    pub evaluation: Option<EvalReport>,
    /// Robustness probes of the kept round (students with `select = robust`).
    pub probes: Vec<EvalReport>,
    /// The kind-specific record.
    pub details: CardDetails,
}

/// What is wrong with a card.
#[derive(Debug, thiserror::Error)]
pub enum CardError {
    /// The checkpoint or its card copy could not be read.
    #[error("reading the model card of {path}: {message}")]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// The cause.
        message: String,
    },
    /// The checkpoint has no card (none embedded, no `-manifest.json`).
    #[error("{path} has no model card (none embedded, no `{copy}`)")]
    Missing {
        /// The checkpoint.
        path: std::path::PathBuf,
        /// Where the copy was looked for.
        copy: String,
    },
    /// The card is not one of the known shapes.
    #[error("the model card of {path} is not a model card: {message}")]
    Parse {
        /// The checkpoint.
        path: std::path::PathBuf,
        /// Why (each shape's parser's message).
        message: String,
    },
    /// The card contradicts itself.
    #[error("the model card of {path}: {message}")]
    Invalid {
        /// The checkpoint.
        path: std::path::PathBuf,
        /// What contradicts what.
        message: String,
    },
}

// The three shapes written before `ModelCard`.

#[derive(Deserialize)]
struct TeacherManifestV1 {
    command: String,
    seed: u64,
    git_revision: String,
    track: String,
    #[serde(rename = "perception_reward")]
    _perception_reward: bool,
    #[serde(default)]
    init: Option<String>,
    env_steps: u64,
    best_at_env_steps: u64,
    wall_time_s: f64,
    ppo: PpoConfig,
    model: MlpConfig,
    env: EnvConfig,
    evaluation: EvalReport,
    baseline_lap_time_s: Option<f64>,
}

#[derive(Deserialize)]
struct StudentManifestV1 {
    command: String,
    seed: u64,
    git_revision: String,
    #[serde(default)]
    renderer: Option<String>,
    track: String,
    teacher: String,
    encoder: String,
    #[serde(default)]
    init: Option<String>,
    rounds_done: usize,
    best_round: usize,
    wall_time_s: f64,
    dagger: DaggerConfig,
    student: TcnConfig,
    rounds: Vec<RoundStats>,
    evaluation: EvalReport,
    #[serde(default = "clean")]
    select: String,
    #[serde(default)]
    probes: Vec<EvalReport>,
}

fn clean() -> String {
    "clean".into()
}

#[derive(Deserialize)]
struct EncoderManifestV1 {
    command: String,
    seed: u64,
    git_revision: String,
    dataset_dir: String,
    dataset: DatasetManifest,
    train_images: usize,
    heldout_images: usize,
    epochs_done: usize,
    steps: usize,
    wall_time_s: f64,
    encoder: EncoderConfig,
    training: TrainConfig,
    heldout_clean: DetectionMetrics,
}

impl From<TeacherManifestV1> for ModelCard {
    fn from(m: TeacherManifestV1) -> Self {
        ModelCard {
            schema_version: 1,
            kind: ModelKind::Teacher,
            track: Some(m.track),
            parents: Parents {
                init: m.init,
                ..Default::default()
            },
            recipe: None,
            provenance: Provenance {
                command: m.command,
                seed: m.seed,
                git_revision: m.git_revision,
                renderer: None,
                wall_time_s: m.wall_time_s,
            },
            evaluation: Some(m.evaluation),
            probes: Vec::new(),
            details: CardDetails::Teacher(TeacherDetails {
                env_steps: m.env_steps,
                best_at_env_steps: m.best_at_env_steps,
                ppo: m.ppo,
                model: m.model,
                env: m.env,
                baseline_lap_time_s: m.baseline_lap_time_s,
            }),
        }
    }
}

impl From<StudentManifestV1> for ModelCard {
    fn from(m: StudentManifestV1) -> Self {
        ModelCard {
            schema_version: 1,
            kind: ModelKind::Student,
            track: Some(m.track),
            parents: Parents {
                teacher: Some(m.teacher),
                encoder: Some(m.encoder),
                init: m.init,
            },
            recipe: None,
            provenance: Provenance {
                command: m.command,
                seed: m.seed,
                git_revision: m.git_revision,
                renderer: m.renderer,
                wall_time_s: m.wall_time_s,
            },
            evaluation: Some(m.evaluation),
            probes: m.probes,
            details: CardDetails::Student(StudentDetails {
                rounds_done: m.rounds_done,
                best_round: m.best_round,
                select: m.select,
                dagger: m.dagger,
                student: m.student,
                rounds: m.rounds,
                averaged_rounds: Vec::new(),
            }),
        }
    }
}

impl From<EncoderManifestV1> for ModelCard {
    fn from(m: EncoderManifestV1) -> Self {
        ModelCard {
            schema_version: 1,
            kind: ModelKind::Encoder,
            track: None,
            parents: Parents::default(),
            recipe: None,
            provenance: Provenance {
                command: m.command,
                seed: m.seed,
                git_revision: m.git_revision,
                renderer: None,
                wall_time_s: m.wall_time_s,
            },
            evaluation: None,
            probes: Vec::new(),
            details: CardDetails::Encoder(EncoderDetails {
                dataset_dir: m.dataset_dir,
                dataset: m.dataset,
                train_images: m.train_images,
                heldout_images: m.heldout_images,
                epochs_done: m.epochs_done,
                steps: m.steps,
                encoder: m.encoder,
                training: m.training,
                heldout: m.heldout_clean,
            }),
        }
    }
}

impl ModelCard {
    /// The card as JSON: the one form cards are written in.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("model cards are plain JSON data")
    }

    /// Reads a card from JSON: the current shape, or one of the three
    /// older manifests (converted). `path` names the checkpoint in errors.
    pub fn from_json(text: &str, path: &Path) -> Result<Self, CardError> {
        let parse = |message: String| CardError::Parse {
            path: path.to_path_buf(),
            message,
        };
        #[derive(Deserialize)]
        struct Probe {
            schema_version: Option<u32>,
            dagger: Option<serde::de::IgnoredAny>,
            ppo: Option<serde::de::IgnoredAny>,
            dataset: Option<serde::de::IgnoredAny>,
        }
        let probe: Probe = serde_json::from_str(text).map_err(|e| parse(e.to_string()))?;
        let card: ModelCard = match probe {
            Probe {
                schema_version: Some(_),
                ..
            } => serde_json::from_str(text).map_err(|e| parse(e.to_string()))?,
            Probe {
                dagger: Some(_), ..
            } => serde_json::from_str::<StudentManifestV1>(text)
                .map_err(|e| parse(format!("(a student manifest) {e}")))?
                .into(),
            Probe { ppo: Some(_), .. } => serde_json::from_str::<TeacherManifestV1>(text)
                .map_err(|e| parse(format!("(a teacher manifest) {e}")))?
                .into(),
            Probe {
                dataset: Some(_), ..
            } => serde_json::from_str::<EncoderManifestV1>(text)
                .map_err(|e| parse(format!("(an encoder manifest) {e}")))?
                .into(),
            _ => {
                return Err(parse(
                    "neither a card (`schema_version`) nor a teacher (`ppo`), student (`dagger`) or encoder (`dataset`) manifest".into(),
                ));
            }
        };
        card.check(path)?;
        Ok(card)
    }

    /// The card of the checkpoint at `path` (embedded in the weights file,
    /// or for older checkpoints the `<stem>-manifest.json` beside it).
    pub fn read(path: impl AsRef<Path>) -> Result<Self, CardError> {
        let path = path.as_ref();
        let text = byol_encoder::checkpoint::read_card_text(path)
            .map_err(|(p, e)| CardError::Io {
                path: p,
                message: e.to_string(),
            })?
            .ok_or_else(|| CardError::Missing {
                path: path.to_path_buf(),
                copy: byol_encoder::checkpoint::card_copy_path(path)
                    .display()
                    .to_string(),
            })?;
        Self::from_json(&text, path)
    }

    fn check(&self, path: &Path) -> Result<(), CardError> {
        let invalid = |message: String| {
            Err(CardError::Invalid {
                path: path.to_path_buf(),
                message,
            })
        };
        let details_kind = self.details.kind();
        if details_kind != self.kind {
            return invalid(format!(
                "kind `{}` but details of a {details_kind}",
                self.kind
            ));
        }
        if let Some(r) = &self.recipe {
            let recipe_kind = r.kind();
            if recipe_kind != self.kind {
                return invalid(format!(
                    "kind `{}` but the recipe of a {recipe_kind}",
                    self.kind
                ));
            }
        }
        if self.kind == ModelKind::Student
            && (self.parents.teacher.is_none() || self.parents.encoder.is_none())
        {
            return invalid("a student card must name its teacher and its encoder".into());
        }
        Ok(())
    }

    /// The parent of `field` a student card names, or an error naming
    /// the checkpoint: a student is never paired with a guessed parent.
    pub fn parent(&self, field: &str, path: &Path) -> Result<&str, CardError> {
        let p = match field {
            "teacher" => self.parents.teacher.as_deref(),
            "encoder" => self.parents.encoder.as_deref(),
            "init" => self.parents.init.as_deref(),
            _ => None,
        };
        p.ok_or_else(|| CardError::Invalid {
            path: path.to_path_buf(),
            message: format!("the card names no `{field}`"),
        })
    }

    /// What the model saw in training of the disturbances the tables test
    /// (students): the paper's disturbances are "not experienced during
    /// training"; scene randomisation shows blue boxes, random objects,
    /// brightness and hue changes (at other placements and levels), and
    /// robust selection picks the kept round with distractor probes.
    pub fn training_exposure(&self) -> String {
        let CardDetails::Student(s) = &self.details else {
            return "not a student: no images seen".into();
        };
        let fixed_noise = match &self.recipe {
            Some(CardRecipe::Student(r)) => r.state_noise > 0.0,
            _ => legacy_fixed_noise(&self.provenance.command),
        };
        let visual = if s.dagger.scene.prob > 0.0 {
            format!(
                "visual disturbances seen in training (scene randomisation p = {})",
                s.dagger.scene.prob
            )
        } else if s.dagger.patch_mix.prob > 0.0 || s.dagger.embedding_mix.prob > 0.0 {
            let mut parts = Vec::new();
            if s.dagger.patch_mix.prob > 0.0 {
                parts.push(format!(
                    "patches of other rollout frames pasted in (p = {})",
                    s.dagger.patch_mix.prob
                ));
            }
            if s.dagger.embedding_mix.prob > 0.0 {
                parts.push(format!(
                    "their image embedding mixed with other rollout frames' (p = {}, weight ≤ {})",
                    s.dagger.embedding_mix.prob, s.dagger.embedding_mix.max_weight
                ));
            }
            format!(
                "visual disturbances unseen in training; augmented episodes had {}",
                parts.join(" and ")
            )
        } else {
            "visual disturbances unseen in training, as in the paper".to_string()
        };
        let noise = if s.dagger.state_noise_prob > 0.0 || fixed_noise {
            "state noise seen in training"
        } else {
            "state noise unseen"
        };
        let hue = self.probes.iter().any(|p| p.disturbances.hue_shift != 0.0);
        let select = match (s.averaged_rounds.first(), s.averaged_rounds.last()) {
            (Some(a), Some(b)) => format!("weights averaged over rounds {a}–{b}"),
            _ => String::new(),
        };
        let kept = match (s.select.as_str(), hue) {
            ("robust", true) => "round kept with distractor, noise and hue probes",
            ("robust", false) => "round kept with distractor and noise probes",
            ("augmented", _) => "round kept by clean laps, then laps on augmented views",
            _ => "round kept by clean laps",
        };
        if select.is_empty() {
            format!("{visual}; {noise}; {kept}")
        } else {
            format!("{visual}; {noise}; {select}")
        }
    }
}

/// Whether a pre-recipe student command set `--state-noise S > 0` (fixed
/// state noise in every episode), which its card's settings did not
/// record. Only cards older than recipes need this.
fn legacy_fixed_noise(command: &str) -> bool {
    let mut words = command.split_whitespace();
    words.any(|w| w == "--state-noise")
        && words
            .next()
            .and_then(|x| x.parse::<f64>().ok())
            .is_some_and(|x| x > 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::registry::{Registry, StudentSet};

    #[test]
    fn every_registered_card_reads_and_round_trips() {
        let r = Registry::shipped().unwrap();
        for e in r.entries() {
            // An ensemble's cards are its members'.
            for path in crate::models::student_members(&r.weights(e)).unwrap() {
                let card = ModelCard::read(&path).unwrap_or_else(|err| panic!("{err}"));
                assert_eq!(card.kind, e.kind, "{}", e.name);
                assert_eq!(card.track, e.track, "{}", e.name);
                let again = ModelCard::from_json(&card.to_json(), &path).unwrap();
                assert_eq!(again, card, "{}", e.name);
            }
        }
    }

    #[test]
    fn students_say_what_they_saw() {
        let r = Registry::shipped().unwrap();
        let s = r.student_of("splits", StudentSet::Seen).unwrap();
        let card = ModelCard::read(r.weights(s)).unwrap();
        let e = card.training_exposure();
        assert!(e.starts_with("visual disturbances seen"), "{e}");
        assert!(e.contains("hue probes"), "{e}");
        // The default, the paper's protocol, saw none and was kept by clean
        // laps (every member of an ensemble).
        let s = r.student_for("splits").unwrap();
        for m in crate::models::student_members(&r.weights(s)).unwrap() {
            let e = ModelCard::read(&m).unwrap().training_exposure();
            assert!(e.starts_with("visual disturbances unseen"), "{e}");
            assert!(e.contains("kept by clean laps"), "{e}");
        }
        assert!(legacy_fixed_noise("x -- --state-noise 0.1"));
        assert!(!legacy_fixed_noise("x -- --state-noise 0 --seed 1"));
    }

    #[test]
    fn a_card_of_no_known_shape_is_an_error_naming_the_checkpoint() {
        let p = Path::new("/x/student.safetensors");
        for text in ["{}", "null", "{not json", r#"{"dagger": {}}"#] {
            let e = ModelCard::from_json(text, p).unwrap_err().to_string();
            assert!(e.contains("/x/student.safetensors"), "{text}: {e}");
        }
        let e = ModelCard::read("/nonexistent/s.safetensors")
            .unwrap_err()
            .to_string();
        assert!(e.contains("s-manifest.json"), "{e}");
    }
}
