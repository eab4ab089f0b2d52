//! Loading models: the shipped ones through the registry
//! ([`crate::registry`]), others from a checkpoint path, with the parents
//! their model cards ([`crate::card`]) name.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use byol_encoder::Encoder;
use policy_tcn::{MlpActorCritic, TcnStudent, VisionStudent};

use crate::card::ModelCard;
use crate::registry::{Registry, StudentSet};

/// A loaded vision student and where it came from.
pub struct LoadedStudent {
    /// The student, with its encoder.
    pub student: VisionStudent,
    /// The student checkpoint.
    pub path: PathBuf,
    /// The encoder checkpoint its card names.
    pub encoder_path: PathBuf,
    /// Its card.
    pub card: ModelCard,
}

impl LoadedStudent {
    /// One line saying what was loaded.
    pub fn describe(&self) -> String {
        format!(
            "vision student from {} (encoder {})",
            self.path.display(),
            self.encoder_path.display()
        )
    }

    /// What the student saw in training ([`ModelCard::training_exposure`]),
    /// with what its frozen encoder saw beyond the paper's augmentations
    /// when its card says so (rectangles of other views pasted in,
    /// `byol_encoder::AugmentConfig::paste_prob`).
    pub fn exposure(&self) -> String {
        let own = self.card.training_exposure();
        match encoder_paste_prob(&self.encoder_path) {
            Some(p) => format!(
                "{own}; its encoder trained with rectangles of other views pasted in (p = {p})"
            ),
            None => own,
        }
    }
}

/// The copy-paste probability the encoder at `path` was trained with, if
/// its card records one above 0.
fn encoder_paste_prob(path: &Path) -> Option<f32> {
    let card = ModelCard::read(path).ok()?;
    match card.details {
        crate::card::CardDetails::Encoder(d) if d.training.augment.paste_prob > 0.0 => {
            Some(d.training.augment.paste_prob)
        }
        _ => None,
    }
}

/// The weights of the shipped student of `track`, if one is registered.
pub fn shipped_student_path(registry: &Registry, track: &str) -> Option<PathBuf> {
    registry.student_for(track).map(|e| registry.weights(e))
}

/// The weights of the shipped teacher of `track`, if one is registered.
pub fn shipped_teacher_path(registry: &Registry, track: &str) -> Option<PathBuf> {
    registry.teacher_for(track).map(|e| registry.weights(e))
}

/// The parent (`teacher` or `encoder`) that the card of the student at
/// `path` names, resolved through the registry (a registered name, or a
/// path recorded before the registry). A missing or unreadable card, or
/// one without that parent, is an error naming the checkpoint: a student
/// is never paired with a guessed parent.
pub fn parent_of(registry: &Registry, path: &Path, field: &str) -> Result<PathBuf> {
    let card = ModelCard::read(path)?;
    let parent = card.parent(field, path)?;
    Ok(registry.resolve(parent))
}

/// The vision student at `path` with the encoder its card names.
pub fn student_from(registry: &Registry, path: &Path) -> Result<LoadedStudent> {
    let card = ModelCard::read(path)?;
    let encoder_path = registry.resolve(card.parent("encoder", path)?);
    let tcn = TcnStudent::load(path).with_context(|| format!("loading {}", path.display()))?;
    let encoder = Encoder::load(&encoder_path).with_context(|| {
        format!(
            "loading {}, the encoder of {}",
            encoder_path.display(),
            path.display()
        )
    })?;
    Ok(LoadedStudent {
        student: VisionStudent::new(tcn, encoder)?,
        path: path.to_path_buf(),
        encoder_path,
        card,
    })
}

/// The shipped default student of `track` (the paper's protocol,
/// [`student_from`]), `None` when none is registered.
pub fn shipped_student(registry: &Registry, track: &str) -> Result<Option<LoadedStudent>> {
    shipped_student_of(registry, track, StudentSet::Unseen)
}

/// The shipped student of `track` in `set` ([`student_from`]), `None` when
/// none is registered.
pub fn shipped_student_of(
    registry: &Registry,
    track: &str,
    set: StudentSet,
) -> Result<Option<LoadedStudent>> {
    match registry.student_of(track, set) {
        Some(e) => student_from(registry, &registry.weights(e)).map(Some),
        None => Ok(None),
    }
}

/// The teacher the student at `path` was distilled from, loaded: a
/// teacher that is named but does not load is an error naming both.
pub fn teacher_model_of(registry: &Registry, path: &Path) -> Result<(PathBuf, MlpActorCritic)> {
    let tpath = parent_of(registry, path, "teacher")?;
    let t = MlpActorCritic::load(&tpath).with_context(|| {
        format!(
            "loading {}, the teacher of {}",
            tpath.display(),
            path.display()
        )
    })?;
    Ok((tpath, t))
}

/// A teacher checkpoint, loaded, with an error naming it.
pub fn load_teacher(path: &Path) -> Result<MlpActorCritic> {
    MlpActorCritic::load(path).with_context(|| format!("loading the teacher {}", path.display()))
}

/// What the student at `path` saw in training of the disturbances the
/// tables test ([`ModelCard::training_exposure`]); a checkpoint without a
/// readable card is described as such.
pub fn training_exposure(path: &Path) -> String {
    match ModelCard::read(path) {
        Ok(card) => card.training_exposure(),
        Err(e) => format!("unknown ({e})"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with_card(name: &str, json: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("vr-models-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        std::fs::write(dir.join(format!("{name}-manifest.json")), json).expect("manifest");
        dir.join(format!("{name}.safetensors"))
    }

    #[test]
    fn the_shipped_students_load_with_their_parents() {
        let r = Registry::shipped().unwrap();
        for track in ["circle", "figure8", "splits"] {
            // The default saw no test disturbance: the clean-image encoder.
            let s = shipped_student(&r, track).unwrap().unwrap();
            assert!(s.encoder_path.is_file());
            assert_eq!(s.encoder_path, r.resolve("encoder"), "{}", s.describe());
            let exposure = s.card.training_exposure();
            assert!(
                exposure.contains("visual disturbances unseen"),
                "{exposure}"
            );
            // Its encoder pasted nothing: nothing is added.
            assert_eq!(s.exposure(), exposure);
            let (t, _) = teacher_model_of(&r, &s.path).unwrap();
            assert_eq!(t, shipped_teacher_path(&r, track).unwrap());
            // The second set saw them and says so.
            let seen = shipped_student_of(&r, track, StudentSet::Seen)
                .unwrap()
                .unwrap();
            let exposure = seen.card.training_exposure();
            assert!(exposure.contains("visual disturbances seen"), "{exposure}");
            let (t, _) = teacher_model_of(&r, &seen.path).unwrap();
            assert_eq!(t, shipped_teacher_path(&r, track).unwrap());
        }
        assert!(shipped_student(&r, "nowhere").unwrap().is_none());
    }

    #[test]
    fn a_student_without_a_usable_card_is_an_error_not_a_guess() {
        let r = Registry::shipped().unwrap();
        let e = student_from(&r, Path::new("/nonexistent/x.safetensors"))
            .err()
            .unwrap();
        assert!(format!("{e:#}").contains("x-manifest.json"), "{e:#}");
        for (name, json) in [("null", "null"), ("garbage", "{not json"), ("empty", "{}")] {
            let p = with_card(name, json);
            let e = parent_of(&r, &p, "teacher").unwrap_err();
            assert!(
                format!("{e:#}").contains(&format!("{name}.safetensors")),
                "{e:#}"
            );
        }
        assert!(training_exposure(Path::new("/nonexistent/x.safetensors")).starts_with("unknown"));
    }

    #[test]
    fn an_encoder_trained_with_pastes_is_named_by_its_card() {
        let r = Registry::shipped().unwrap();
        let shipped = r.resolve("encoder");
        assert_eq!(encoder_paste_prob(&shipped), None);
        let mut card = ModelCard::read(&shipped).unwrap();
        let crate::card::CardDetails::Encoder(d) = &mut card.details else {
            panic!("the shipped encoder's card is an encoder's");
        };
        d.training.augment.paste_prob = 0.5;
        let p = with_card("pasted-encoder", &card.to_json());
        assert_eq!(encoder_paste_prob(&p), Some(0.5));
        assert_eq!(
            encoder_paste_prob(Path::new("/nonexistent/e.safetensors")),
            None
        );
    }
}
