//! Loading models: the shipped ones through the registry
//! ([`crate::registry`]), others from a checkpoint path, with the parents
//! their model cards ([`crate::card`]) name.
//!
//! A student path is a checkpoint (`.safetensors`) or an ensemble file
//! (`.toml`, [`EnsembleFile`]): students of one teacher, each on the
//! encoder its card names, flown as one policy with their mean action
//! ([`policy_tcn::StudentEnsemble`]).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use byol_encoder::Encoder;
use policy_tcn::{MlpActorCritic, StudentEnsemble, TcnStudent, VisionStudent};
use race_env::{Policy, PolicyInput};
use serde::Deserialize;

use crate::card::ModelCard;
use crate::registry::{Registry, StudentSet};

/// An ensemble file: vision students flown together with their mean
/// action. TOML, member paths relative to the file:
///
/// ```toml
/// members = ["student-s0.safetensors", "student-s1.safetensors", "student-s2.safetensors"]
/// ```
///
/// Every member's card must name the same teacher; members may read
/// different encoders (each encoder then embeds every image once).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnsembleFile {
    /// The member checkpoints.
    pub members: Vec<PathBuf>,
}

/// Whether `path` names an ensemble file (extension `toml`) rather than
/// a checkpoint.
pub fn is_ensemble(path: &Path) -> bool {
    path.extension().is_some_and(|e| e == "toml")
}

/// The student checkpoints behind a student path: the path itself for a
/// checkpoint, the members (resolved against the file's directory) for an
/// ensemble file. An unreadable or empty ensemble, or one whose member is
/// itself an ensemble file, is an error naming the file.
pub fn student_members(path: &Path) -> Result<Vec<PathBuf>> {
    if !is_ensemble(path) {
        return Ok(vec![path.to_path_buf()]);
    }
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading the ensemble file {}", path.display()))?;
    let file: EnsembleFile = toml::from_str(&text)
        .with_context(|| format!("parsing the ensemble file {}", path.display()))?;
    if file.members.is_empty() {
        bail!("ensemble file {}: `members` is empty", path.display());
    }
    let dir = path.parent().unwrap_or(Path::new("."));
    let mut out = Vec::with_capacity(file.members.len());
    for m in file.members {
        if is_ensemble(&m) {
            bail!(
                "ensemble file {}: member {} is itself an ensemble file",
                path.display(),
                m.display()
            );
        }
        out.push(if m.is_absolute() { m } else { dir.join(m) });
    }
    Ok(out)
}

/// Makes `renderer` render with `camera`: replaces it with a new renderer
/// (default backend) when it renders with another camera, e.g. a student
/// whose encoder reads another image size than the renderer's.
pub fn ensure_camera(
    renderer: &mut gate_render::Renderer,
    camera: &gate_render::CameraConfig,
) -> Result<()> {
    if renderer.camera() != camera {
        *renderer = gate_render::Renderer::new(gate_render::RendererConfig {
            camera: *camera,
            ..Default::default()
        })?;
    }
    Ok(())
}

/// A vision student as loaded: one network, or an ensemble of them.
pub enum StudentPolicy {
    /// One student checkpoint.
    Single(Box<VisionStudent>),
    /// An ensemble file's members on their encoders.
    Ensemble(Box<StudentEnsemble>),
}

impl StudentPolicy {
    /// The camera the student's encoder reads: the default camera at the
    /// encoder's image size ([`gate_render::CameraConfig::square`]). Render
    /// its images with it, and set it as the evaluation env's camera.
    pub fn camera(&self) -> gate_render::CameraConfig {
        let side = match self {
            Self::Single(s) => s.encoder.config().image_size,
            Self::Ensemble(e) => e.image_size(),
        };
        gate_render::CameraConfig::square(side as u32)
    }

    fn inner(&mut self) -> &mut dyn Policy {
        match self {
            Self::Single(s) => s.as_mut(),
            Self::Ensemble(e) => e.as_mut(),
        }
    }
}

impl Policy for StudentPolicy {
    fn name(&self) -> String {
        match self {
            Self::Single(s) => s.name(),
            Self::Ensemble(e) => e.name(),
        }
    }

    fn needs_images(&self) -> bool {
        true
    }

    fn act(&mut self, input: &PolicyInput<'_>, actions: &mut [f32]) -> race_env::Result<()> {
        self.inner().act(input, actions)
    }

    fn reset(&mut self, env: usize) {
        self.inner().reset(env)
    }
}

/// A loaded vision student and where it came from.
pub struct LoadedStudent {
    /// The student (or ensemble), with its encoder.
    pub student: StudentPolicy,
    /// The student checkpoint or ensemble file.
    pub path: PathBuf,
    /// The encoder checkpoint its card names (an ensemble's first
    /// member's).
    pub encoder_path: PathBuf,
    /// Every encoder the student reads, in the order of the members that
    /// first name them (one for a checkpoint).
    pub encoder_paths: Vec<PathBuf>,
    /// Its card (an ensemble's first member's).
    pub card: ModelCard,
    /// The member checkpoints of an ensemble (empty for one checkpoint).
    pub members: Vec<PathBuf>,
}

impl LoadedStudent {
    /// One line saying what was loaded.
    pub fn describe(&self) -> String {
        if self.members.is_empty() {
            format!(
                "vision student from {} (encoder {})",
                self.path.display(),
                self.encoder_path.display()
            )
        } else {
            let encoders: Vec<String> = self
                .encoder_paths
                .iter()
                .map(|p| p.display().to_string())
                .collect();
            format!(
                "ensemble of {} vision students from {} (mean action; encoder{} {})",
                self.members.len(),
                self.path.display(),
                if encoders.len() == 1 { "" } else { "s" },
                encoders.join(", ")
            )
        }
    }

    /// What the student saw in training ([`ModelCard::training_exposure`]),
    /// with what its frozen encoder saw beyond the paper's augmentations
    /// when its card says so ([`encoder_extras`]: random warehouse colours
    /// in its dataset, rectangles of other views pasted in, BYOL's colour
    /// jitter, grayscale).
    pub fn exposure(&self) -> String {
        let own = if self.members.is_empty() {
            self.card.training_exposure()
        } else {
            ensemble_exposure(&self.members)
        };
        let extras: Vec<String> = self
            .encoder_paths
            .iter()
            .filter_map(|e| encoder_extras(e).map(|x| (e, x)))
            .map(|(e, x)| {
                if self.encoder_paths.len() == 1 {
                    x
                } else {
                    format!("{}: {x}", e.display())
                }
            })
            .collect();
        if extras.is_empty() {
            own
        } else if self.encoder_paths.len() == 1 {
            format!("{own}; its encoder trained with {}", extras[0])
        } else {
            format!("{own}; encoders trained with {}", extras.join("; "))
        }
    }
}

/// What the encoder at `path` saw in training beyond the paper's
/// augmentations, as its card records it (its dataset's `room_color_prob`
/// and `byol_encoder::AugmentConfig`'s `paste_prob`, `backdrop_prob`, `color_jitter_prob`,
/// `grayscale_prob`, `cutout_pixel_color_prob` above 0, and cutout-color
/// settings other than the default), e.g.
/// "rectangles of other views pasted in (p = 0.5)"; `None` when nothing
/// else or no card.
pub fn encoder_extras(path: &Path) -> Option<String> {
    let card = ModelCard::read(path).ok()?;
    let crate::card::CardDetails::Encoder(d) = card.details else {
        return None;
    };
    let a = &d.training.augment;
    let mut parts = Vec::new();
    if d.dataset.room_color_prob > 0.0 {
        parts.push(format!(
            "the warehouse's surfaces in random colours in a share {} of its dataset",
            d.dataset.room_color_prob
        ));
    }
    if a.paste_prob > 0.0 {
        parts.push(format!(
            "rectangles of other views pasted in (p = {})",
            a.paste_prob
        ));
    }
    if a.backdrop_prob > 0.0 {
        parts.push(format!(
            "other views behind the gates' openings (p = {} a gate)",
            a.backdrop_prob
        ));
    }
    let defaults = byol_encoder::AugmentConfig::default();
    if (
        a.cutout_prob,
        a.max_cutouts,
        a.min_cutout_px,
        a.max_cutout_px,
    ) != (
        defaults.cutout_prob,
        defaults.max_cutouts,
        defaults.min_cutout_px,
        defaults.max_cutout_px,
    ) {
        parts.push(format!(
            "cutout-color at p = {}, up to {} rectangles of {}–{} px (default: p = {}, up to {} of {}–{} px)",
            a.cutout_prob,
            a.max_cutouts,
            a.min_cutout_px,
            a.max_cutout_px,
            defaults.cutout_prob,
            defaults.max_cutouts,
            defaults.min_cutout_px,
            defaults.max_cutout_px
        ));
    }
    if a.cutout_pixel_color_prob > 0.0 {
        parts.push(format!(
            "a share {} of the cutouts in the colour of a random pixel of the view",
            a.cutout_pixel_color_prob
        ));
    }
    if a.color_jitter_prob > 0.0 {
        parts.push(format!(
            "colour jitter of the whole image (p = {}; brightness ±{}, contrast ±{}, saturation ±{}, hue ±{} of the wheel)",
            a.color_jitter_prob, a.jitter_brightness, a.jitter_contrast, a.jitter_saturation, a.jitter_hue
        ));
    }
    if a.grayscale_prob > 0.0 {
        parts.push(format!("grayscale views (p = {})", a.grayscale_prob));
    }
    (!parts.is_empty()).then(|| parts.join(", "))
}

/// The weights of the shipped student of `track`, if one is registered.
pub fn shipped_student_path(registry: &Registry, track: &str) -> Option<PathBuf> {
    registry.student_for(track).map(|e| registry.weights(e))
}

/// `weights` if given, else the shipped student of `track`; no student
/// shipped for it is an error naming the track.
pub fn student_path_or_shipped(
    registry: &Registry,
    weights: Option<&std::path::Path>,
    track: &str,
) -> Result<PathBuf> {
    match weights {
        Some(p) => Ok(p.to_path_buf()),
        None => shipped_student_path(registry, track)
            .with_context(|| format!("no student shipped for `{track}`")),
    }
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
///
/// For an ensemble file every member's card must name the same parent
/// (after resolution); members that disagree are an error naming two.
pub fn parent_of(registry: &Registry, path: &Path, field: &str) -> Result<PathBuf> {
    let mut found: Option<(PathBuf, PathBuf)> = None;
    for m in student_members(path)? {
        let card = ModelCard::read(&m)?;
        let parent = registry.resolve(card.parent(field, &m)?);
        match &found {
            None => found = Some((parent, m)),
            Some((p, first)) if *p != parent => bail!(
                "ensemble file {}: its members name different {field}s: {} names {}, {} names {}",
                path.display(),
                first.display(),
                p.display(),
                m.display(),
                parent.display()
            ),
            Some(_) => {}
        }
    }
    Ok(found.expect("student_members is never empty").0)
}

/// The vision student at `path` with the encoder its card names; for an
/// ensemble file ([`EnsembleFile`]), its members each on the encoder its
/// card names (every distinct encoder loaded once), with their teacher
/// checked to agree.
pub fn student_from(registry: &Registry, path: &Path) -> Result<LoadedStudent> {
    let members = student_members(path)?;
    let card = ModelCard::read(&members[0])?;
    let load_encoder = |e: &Path| {
        Encoder::load(e)
            .with_context(|| format!("loading {}, the encoder of {}", e.display(), path.display()))
    };
    let load_tcn =
        |m: &Path| TcnStudent::load(m).with_context(|| format!("loading {}", m.display()));
    if !is_ensemble(path) {
        let encoder_path = parent_of(registry, path, "encoder")?;
        return Ok(LoadedStudent {
            student: StudentPolicy::Single(Box::new(VisionStudent::new(
                load_tcn(path)?,
                load_encoder(&encoder_path)?,
            )?)),
            path: path.to_path_buf(),
            encoder_paths: vec![encoder_path.clone()],
            encoder_path,
            card,
            members: Vec::new(),
        });
    }
    // Distilled from one teacher, or Table I's comparison means nothing.
    parent_of(registry, path, "teacher")?;
    let mut encoder_paths: Vec<PathBuf> = Vec::new();
    let mut tcns = Vec::with_capacity(members.len());
    for m in &members {
        let e = parent_of(registry, m, "encoder")?;
        let k = match encoder_paths.iter().position(|p| *p == e) {
            Some(k) => k,
            None => {
                encoder_paths.push(e);
                encoder_paths.len() - 1
            }
        };
        tcns.push((k, load_tcn(m)?));
    }
    let encoders = encoder_paths
        .iter()
        .map(|e| load_encoder(e))
        .collect::<Result<Vec<_>>>()?;
    let ensemble = StudentEnsemble::with_encoders(encoders, tcns)
        .with_context(|| format!("ensemble file {}", path.display()))?;
    Ok(LoadedStudent {
        student: StudentPolicy::Ensemble(Box::new(ensemble)),
        path: path.to_path_buf(),
        encoder_path: encoder_paths[0].clone(),
        encoder_paths,
        card,
        members,
    })
}

/// What an ensemble's members saw in training: one line when they all
/// say the same, else each member's.
fn ensemble_exposure(members: &[PathBuf]) -> String {
    let each: Vec<String> = members.iter().map(|m| training_exposure(m)).collect();
    let k = members.len();
    if each.iter().all(|e| *e == each[0]) {
        format!("mean action of {k} students, each: {}", each[0])
    } else {
        let list: Vec<String> = members
            .iter()
            .zip(&each)
            .map(|(m, e)| format!("{}: {e}", m.display()))
            .collect();
        format!("mean action of {k} students: {}", list.join("; "))
    }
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
    if is_ensemble(path) {
        return match student_members(path) {
            Ok(m) => ensemble_exposure(&m),
            Err(e) => format!("unknown ({e:#})"),
        };
    }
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
            // The default saw no test disturbance: the clean-image encoder
            // at 96 × 96 px.
            let s = shipped_student(&r, track).unwrap().unwrap();
            assert!(s.encoder_path.is_file());
            assert_eq!(
                s.encoder_path,
                r.resolve("encoder-96-s1"),
                "{}",
                s.describe()
            );
            let crate::card::CardDetails::Encoder(d) =
                ModelCard::read(&s.encoder_path).unwrap().details
            else {
                panic!("{}: not an encoder card", s.encoder_path.display())
            };
            assert_eq!(d.dataset.distractor_prob, 0.0, "{}", s.describe());
            let exposure = s.card.training_exposure();
            assert!(
                exposure.contains("visual disturbances unseen"),
                "{exposure}"
            );
            // Its encoder pasted nothing: nothing is added (an ensemble
            // says it is one, and what each member saw).
            if s.members.is_empty() {
                assert_eq!(s.exposure(), exposure);
            } else {
                assert_eq!(s.exposure(), ensemble_exposure(&s.members));
                assert!(s.exposure().ends_with(&exposure), "{}", s.exposure());
            }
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
    fn what_an_encoder_saw_beyond_the_paper_is_named_by_its_card() {
        let r = Registry::shipped().unwrap();
        let shipped = r.resolve("encoder");
        assert_eq!(encoder_extras(&shipped), None);
        let mut card = ModelCard::read(&shipped).unwrap();
        let crate::card::CardDetails::Encoder(d) = &mut card.details else {
            panic!("the shipped encoder's card is an encoder's");
        };
        d.training.augment.paste_prob = 0.5;
        let p = with_card("pasted-encoder", &card.to_json());
        assert_eq!(
            encoder_extras(&p).as_deref(),
            Some("rectangles of other views pasted in (p = 0.5)")
        );
        let crate::card::CardDetails::Encoder(d) = &mut card.details else {
            unreachable!()
        };
        d.training.augment.color_jitter_prob = 0.8;
        d.training.augment.grayscale_prob = 0.2;
        let p = with_card("jittered-encoder", &card.to_json());
        let x = encoder_extras(&p).unwrap();
        assert!(
            x.starts_with("rectangles of other views pasted in (p = 0.5), colour jitter")
                && x.contains("hue ±0.1 of the wheel")
                && x.ends_with("grayscale views (p = 0.2)"),
            "{x}"
        );
        let crate::card::CardDetails::Encoder(d) = &mut card.details else {
            unreachable!()
        };
        d.training.augment.cutout_prob = 0.8;
        d.training.augment.max_cutouts = 8;
        d.training.augment.cutout_pixel_color_prob = 1.0;
        let p = with_card("cutout-encoder", &card.to_json());
        let x = encoder_extras(&p).unwrap();
        assert!(
            x.contains("(p = 0.5), cutout-color at p = 0.8, up to 8 rectangles of 4–20 px (default: p = 0.5, up to 3 of 4–20 px), a share 1 of the cutouts in the colour of a random pixel of the view, colour jitter"),
            "{x}"
        );
        let crate::card::CardDetails::Encoder(d) = &mut card.details else {
            unreachable!()
        };
        d.training.augment.backdrop_prob = 0.5;
        let p = with_card("backdrop-encoder", &card.to_json());
        let x = encoder_extras(&p).unwrap();
        assert!(
            x.contains("pasted in (p = 0.5), other views behind the gates' openings (p = 0.5 a gate), cutout-color"),
            "{x}"
        );
        let crate::card::CardDetails::Encoder(d) = &mut card.details else {
            unreachable!()
        };
        d.dataset.room_color_prob = 0.5;
        let p = with_card("room-encoder", &card.to_json());
        let x = encoder_extras(&p).unwrap();
        assert!(
            x.starts_with("the warehouse's surfaces in random colours in a share 0.5 of its dataset, rectangles"),
            "{x}"
        );
        assert_eq!(
            encoder_extras(Path::new("/nonexistent/e.safetensors")),
            None
        );
    }

    fn ensemble_file(name: &str, members: &[&Path]) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("vr-models-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let list: Vec<String> = members
            .iter()
            .map(|m| format!("{:?}", m.display().to_string()))
            .collect();
        let p = dir.join(format!("{name}.toml"));
        std::fs::write(&p, format!("members = [{}]\n", list.join(", "))).expect("ensemble file");
        p
    }

    #[test]
    fn an_ensemble_file_loads_its_members_on_their_one_encoder() {
        let r = Registry::shipped().unwrap();
        let circle = r.weights(r.get("student-circle-unseen").unwrap());
        let p = ensemble_file("pair", &[&circle, &circle]);
        assert_eq!(
            student_members(&p).unwrap(),
            vec![circle.clone(), circle.clone()]
        );
        let s = student_from(&r, &p).unwrap();
        assert_eq!(s.members.len(), 2);
        assert!(matches!(&s.student, StudentPolicy::Ensemble(e) if e.len() == 2));
        assert_eq!(s.encoder_path, r.resolve("encoder"));
        assert!(s.describe().contains("ensemble of 2"), "{}", s.describe());
        let one = student_from(&r, &circle).unwrap().exposure();
        assert_eq!(
            s.exposure(),
            format!("mean action of 2 students, each: {one}")
        );
        assert_eq!(training_exposure(&p), s.exposure());
        let (t, _) = teacher_model_of(&r, &p).unwrap();
        assert_eq!(t, shipped_teacher_path(&r, "circle").unwrap());
        // A checkpoint path is its own one member.
        assert_eq!(student_members(&circle).unwrap(), vec![circle]);
    }

    #[test]
    fn members_on_different_encoders_load_each_encoder_once() {
        let r = Registry::shipped().unwrap();
        let unseen = r.weights(r.get("student-circle-unseen").unwrap());
        let seen = registry_seen(&r);
        // Same teacher, encoders `encoder` and `encoder-dist`.
        let p = ensemble_file("two-encoders", &[&unseen, &seen, &unseen]);
        let s = student_from(&r, &p).unwrap();
        assert_eq!(
            s.encoder_paths,
            vec![r.resolve("encoder"), r.resolve("encoder-dist")]
        );
        assert_eq!(s.encoder_path, r.resolve("encoder"));
        let StudentPolicy::Ensemble(e) = &s.student else {
            panic!("an ensemble file loads an ensemble");
        };
        assert_eq!((e.len(), e.encoders().len()), (3, 2));
        assert_eq!(
            (0..3).map(|k| e.member_encoder(k)).collect::<Vec<_>>(),
            vec![0, 1, 0]
        );
        assert!(s.describe().contains("encoders"), "{}", s.describe());
        // What each member saw is said member by member: one saw the
        // disturbances, two did not.
        let x = s.exposure();
        assert!(
            x.contains("visual disturbances seen") && x.contains("visual disturbances unseen"),
            "{x}"
        );
    }

    #[test]
    fn a_bad_ensemble_file_is_an_error_naming_it() {
        let r = Registry::shipped().unwrap();
        let unseen = r.weights(r.get("student-circle-unseen").unwrap());
        let figure8 = r.weights(r.get("student-figure8-unseen").unwrap());
        // Students of different teachers are no one student.
        let p = ensemble_file("mixed", &[&unseen, &figure8]);
        let e = format!("{:#}", student_from(&r, &p).err().unwrap());
        assert!(
            e.contains("mixed.toml") && e.contains("different teachers"),
            "{e}"
        );
        let p = ensemble_file("empty", &[]);
        let e = format!("{:#}", student_from(&r, &p).err().unwrap());
        assert!(e.contains("empty.toml") && e.contains("empty"), "{e}");
        let nested = ensemble_file("nested", &[&p]);
        let e = format!("{:#}", student_members(&nested).unwrap_err());
        assert!(e.contains("itself an ensemble"), "{e}");
        let missing = Path::new("/nonexistent/ens.toml");
        let e = format!("{:#}", student_from(&r, missing).err().unwrap());
        assert!(e.contains("ens.toml"), "{e}");
        assert!(training_exposure(missing).starts_with("unknown"));
    }

    fn registry_seen(r: &Registry) -> PathBuf {
        r.weights(r.student_of("circle", StudentSet::Seen).unwrap())
    }
}
