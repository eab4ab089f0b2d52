//! The registry of shipped models: `models/index.toml`.
//!
//! The index names every model the examples load by default, its kind, its
//! track, its weights file and the recipe file that trains it. Paths in the
//! index are relative to the index file itself, so the registry resolves
//! the same files whatever the working directory. [`Registry::shipped`]
//! opens the repository's index (or the one `RACE_MODELS_INDEX` names);
//! [`Registry::open`] any other.
//!
//! ```
//! let registry = race_pipeline::registry::Registry::shipped().unwrap();
//! let student = registry.student_for("circle").unwrap();
//! assert!(registry.weights(student).exists());
//! ```

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// The index format this code reads.
pub const INDEX_SCHEMA_VERSION: u32 = 1;

/// The environment variable that points [`Registry::shipped`] at another
/// index file.
pub const INDEX_ENV: &str = "RACE_MODELS_INDEX";

/// What a model is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ModelKind {
    /// A state-based PPO teacher (`policy_tcn::MlpActorCritic`).
    Teacher,
    /// A vision student (`policy_tcn::TcnStudent` on a frozen encoder).
    Student,
    /// An image encoder (`byol_encoder::Encoder`).
    Encoder,
}

impl std::fmt::Display for ModelKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            ModelKind::Teacher => "teacher",
            ModelKind::Student => "student",
            ModelKind::Encoder => "encoder",
        })
    }
}

/// One registered model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Entry {
    /// Unique name, e.g. `student-circle`.
    pub name: String,
    /// What it is.
    pub kind: ModelKind,
    /// The track it flies (teachers and students).
    #[serde(default)]
    pub track: Option<String>,
    /// The weights file, relative to the index file.
    pub weights: String,
    /// The recipe file that trains it, relative to the index file.
    pub recipe: String,
    /// One line on what it is for.
    pub description: String,
}

/// Which of a track's shipped students: what it saw of the tables' test
/// disturbances in training.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum StudentSet {
    /// The paper's protocol, the default: no blue boxes, random objects,
    /// brightness or hue change in training or model selection
    /// (`tracks.<t>.student`).
    #[default]
    Unseen,
    /// Domain-randomised training with the test disturbances' kinds at other
    /// placements and levels (`tracks.<t>.student_seen`).
    Seen,
}

impl StudentSet {
    /// `unseen` or `seen`, as files and tables name the set.
    pub fn label(self) -> &'static str {
        match self {
            StudentSet::Unseen => "unseen",
            StudentSet::Seen => "seen",
        }
    }
}

/// The default models of one track.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackModels {
    /// The vision student `race` flies and `reproduce` tables by default:
    /// trained under the paper's protocol, no test disturbance seen.
    #[serde(default)]
    pub student: Option<String>,
    /// The student trained with the test disturbances' kinds in its
    /// rollouts ("disturbances seen"), tabled apart (`reproduce --seen`).
    #[serde(default)]
    pub student_seen: Option<String>,
    /// The teacher `race --policy teacher` flies and the track's other
    /// programs use.
    #[serde(default)]
    pub teacher: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct IndexFile {
    schema_version: u32,
    #[serde(default)]
    model: Vec<Entry>,
    #[serde(default)]
    tracks: BTreeMap<String, TrackModels>,
}

/// What is wrong with an index file.
#[derive(Debug, thiserror::Error)]
pub enum RegistryError {
    /// The index file could not be read.
    #[error("reading the model index {path}: {source}")]
    Io {
        /// The index file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The index is not valid TOML of the expected shape.
    #[error("parsing the model index {path}: {message}")]
    Parse {
        /// The index file.
        path: PathBuf,
        /// The parser's message (names the field).
        message: String,
    },
    /// The index is valid TOML but inconsistent.
    #[error("model index {path}: {message}")]
    Invalid {
        /// The index file.
        path: PathBuf,
        /// What is inconsistent, naming the entry and field.
        message: String,
    },
    /// A model was asked for by a name the index does not hold.
    #[error("no model named `{name}` in {path} (registered: {known})")]
    Unknown {
        /// The name asked for.
        name: String,
        /// The index file.
        path: PathBuf,
        /// The registered names.
        known: String,
    },
}

/// The models named by one index file.
#[derive(Clone, Debug)]
pub struct Registry {
    index: PathBuf,
    root: PathBuf,
    entries: Vec<Entry>,
    tracks: BTreeMap<String, TrackModels>,
}

impl Registry {
    /// The repository's index: `$RACE_MODELS_INDEX` when set, else
    /// `models/index.toml` of the source tree this crate was built from
    /// (found from the crate's own location, not the working directory).
    pub fn shipped() -> Result<Self, RegistryError> {
        Self::open(Self::shipped_index_path())
    }

    /// Where [`Registry::shipped`] looks for the index.
    pub fn shipped_index_path() -> PathBuf {
        match std::env::var_os(INDEX_ENV) {
            Some(p) if !p.is_empty() => PathBuf::from(p),
            _ => Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/index.toml"),
        }
    }

    /// Opens and checks the index file at `index`: unique names, a weights
    /// file and a recipe file present for every entry, track defaults that
    /// name registered models of the right kind.
    pub fn open(index: impl AsRef<Path>) -> Result<Self, RegistryError> {
        let index = index.as_ref().to_path_buf();
        let text = std::fs::read_to_string(&index).map_err(|source| RegistryError::Io {
            path: index.clone(),
            source,
        })?;
        let file: IndexFile = toml::from_str(&text).map_err(|e| RegistryError::Parse {
            path: index.clone(),
            message: e.to_string(),
        })?;
        let invalid = |message: String| RegistryError::Invalid {
            path: index.clone(),
            message,
        };
        if file.schema_version != INDEX_SCHEMA_VERSION {
            return Err(invalid(format!(
                "schema_version {} is not the supported {INDEX_SCHEMA_VERSION}",
                file.schema_version
            )));
        }
        let parent = index
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        // Canonical, so resolved paths read `…/models/x`, not `…/a/../models/x`.
        let root = std::fs::canonicalize(parent).unwrap_or_else(|_| parent.to_path_buf());
        for (i, e) in file.model.iter().enumerate() {
            if file.model[..i].iter().any(|o| o.name == e.name) {
                return Err(invalid(format!("model `{}` is listed twice", e.name)));
            }
            if e.kind != ModelKind::Encoder && e.track.is_none() {
                return Err(invalid(format!(
                    "model `{}` ({}) has no `track`",
                    e.name, e.kind
                )));
            }
            for (field, rel) in [("weights", &e.weights), ("recipe", &e.recipe)] {
                let p = root.join(rel);
                if !p.is_file() {
                    return Err(invalid(format!(
                        "model `{}`: {field} `{rel}` ({}) does not exist",
                        e.name,
                        p.display()
                    )));
                }
            }
            // A student ensemble's weights are an ensemble file: its members too.
            let w = root.join(&e.weights);
            if crate::models::is_ensemble(&w) {
                if e.kind != ModelKind::Student {
                    return Err(invalid(format!(
                        "model `{}`: an ensemble file is a student's weights, not a {}'s",
                        e.name, e.kind
                    )));
                }
                let members = crate::models::student_members(&w)
                    .map_err(|err| invalid(format!("model `{}`: {err:#}", e.name)))?;
                if let Some(m) = members.iter().find(|m| !m.is_file()) {
                    return Err(invalid(format!(
                        "model `{}`: ensemble member {} does not exist",
                        e.name,
                        m.display()
                    )));
                }
            }
        }
        for (track, m) in &file.tracks {
            for (field, name, kind) in [
                ("student", &m.student, ModelKind::Student),
                ("student_seen", &m.student_seen, ModelKind::Student),
                ("teacher", &m.teacher, ModelKind::Teacher),
            ] {
                let Some(name) = name else { continue };
                match file.model.iter().find(|e| &e.name == name) {
                    None => {
                        return Err(invalid(format!(
                            "tracks.{track}.{field} names `{name}`, which is not registered"
                        )));
                    }
                    Some(e) if e.kind != kind || e.track.as_deref() != Some(track) => {
                        return Err(invalid(format!(
                            "tracks.{track}.{field} names `{name}`, a {} of track {:?}",
                            e.kind, e.track
                        )));
                    }
                    Some(_) => {}
                }
            }
        }
        Ok(Self {
            index,
            root,
            entries: file.model,
            tracks: file.tracks,
        })
    }

    /// The index file.
    pub fn index_path(&self) -> &Path {
        &self.index
    }

    /// The directory the index's paths are relative to.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Every registered model.
    pub fn entries(&self) -> &[Entry] {
        &self.entries
    }

    /// The model named `name`, or an error listing the registered names.
    pub fn get(&self, name: &str) -> Result<&Entry, RegistryError> {
        self.entries
            .iter()
            .find(|e| e.name == name)
            .ok_or_else(|| RegistryError::Unknown {
                name: name.to_string(),
                path: self.index.clone(),
                known: self
                    .entries
                    .iter()
                    .map(|e| e.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }

    /// The weights file of `entry`.
    pub fn weights(&self, entry: &Entry) -> PathBuf {
        normalize(&self.root.join(&entry.weights))
    }

    /// The recipe file of `entry`.
    pub fn recipe(&self, entry: &Entry) -> PathBuf {
        normalize(&self.root.join(&entry.recipe))
    }

    /// The default student of `track` (the paper's protocol), if one is
    /// shipped.
    pub fn student_for(&self, track: &str) -> Option<&Entry> {
        self.student_of(track, StudentSet::Unseen)
    }

    /// The student of `track` in `set`, if one is shipped.
    pub fn student_of(&self, track: &str, set: StudentSet) -> Option<&Entry> {
        let m = self.tracks.get(track)?;
        let name = match set {
            StudentSet::Unseen => m.student.as_deref(),
            StudentSet::Seen => m.student_seen.as_deref(),
        }?;
        self.entries.iter().find(|e| e.name == name)
    }

    /// The default teacher of `track`, if one is shipped.
    pub fn teacher_for(&self, track: &str) -> Option<&Entry> {
        let name = self.tracks.get(track)?.teacher.as_deref()?;
        self.entries.iter().find(|e| e.name == name)
    }

    /// The registered model a reference names: a registered name
    /// (`teacher-circle`), or the form model cards recorded before the
    /// registry (`models/<name>.safetensors`, relative to the repository).
    pub fn find(&self, reference: &str) -> Option<&Entry> {
        let name = reference
            .strip_prefix("models/")
            .and_then(|r| r.strip_suffix(".safetensors"))
            .unwrap_or(reference);
        self.entries.iter().find(|e| e.name == name)
    }

    /// The weights a reference names: a registered model ([`Registry::find`])
    /// resolves to its weights file; anything else is taken as a path.
    pub fn resolve(&self, reference: &str) -> PathBuf {
        match self.find(reference) {
            Some(e) => self.weights(e),
            None => PathBuf::from(reference),
        }
    }
}

/// `path` with its `..` components folded into their parents (lexically;
/// the index's own directory is canonical already).
fn normalize(path: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for c in path.components() {
        match c {
            std::path::Component::ParentDir if out.file_name().is_some() => {
                out.pop();
            }
            std::path::Component::CurDir => {}
            other => out.push(other),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn index_in(dir: &Path, text: &str) -> PathBuf {
        std::fs::create_dir_all(dir).unwrap();
        let p = dir.join("index.toml");
        std::fs::write(&p, text).unwrap();
        p
    }

    fn scratch(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!("vr-registry-{name}-{}", std::process::id()))
    }

    #[test]
    fn the_shipped_index_resolves_every_track_default() {
        let r = Registry::shipped().unwrap();
        for track in ["circle", "figure8", "splits"] {
            for set in [StudentSet::Unseen, StudentSet::Seen] {
                let s = r.student_of(track, set).unwrap();
                assert_eq!(s.kind, ModelKind::Student);
                assert_eq!(s.track.as_deref(), Some(track));
                assert!(r.weights(s).is_file());
            }
            assert_ne!(
                r.student_of(track, StudentSet::Unseen),
                r.student_of(track, StudentSet::Seen)
            );
            let t = r.teacher_for(track).unwrap();
            assert_eq!(t.track.as_deref(), Some(track));
            assert!(r.recipe(t).is_file());
        }
        // Legacy references resolve to the registered files.
        let e = r.find("models/encoder.safetensors").unwrap();
        assert_eq!(e.kind, ModelKind::Encoder);
        assert_eq!(r.resolve("encoder"), r.weights(e));
        assert_eq!(
            r.resolve("elsewhere/x.safetensors"),
            PathBuf::from("elsewhere/x.safetensors")
        );
    }

    #[test]
    fn paths_are_relative_to_the_index_not_the_working_directory() {
        let dir = scratch("rel");
        std::fs::create_dir_all(dir.join("w")).unwrap();
        std::fs::write(dir.join("w/e.safetensors"), b"x").unwrap();
        std::fs::write(dir.join("e.toml"), b"").unwrap();
        let p = index_in(
            &dir,
            r#"schema_version = 1
[[model]]
name = "e"
kind = "encoder"
weights = "w/e.safetensors"
recipe = "e.toml"
description = "test"
"#,
        );
        let r = Registry::open(&p).unwrap();
        assert_eq!(
            r.resolve("e"),
            std::fs::canonicalize(&dir).unwrap().join("w/e.safetensors")
        );
        let err = r.get("nope").unwrap_err().to_string();
        assert!(
            err.contains("`nope`") && err.contains("registered: e"),
            "{err}"
        );
    }

    #[test]
    fn a_bad_index_is_an_error_naming_what_is_wrong() {
        let dir = scratch("bad");
        let cases = [
            ("schema_version = 2\n", "schema_version 2"),
            ("schema_version = 1\nfoo = 1\n", "foo"),
            (
                "schema_version = 1\n[[model]]\nname = \"t\"\nkind = \"teacher\"\nweights = \"t.safetensors\"\nrecipe = \"t.toml\"\ndescription = \"\"\n",
                "no `track`",
            ),
            (
                "schema_version = 1\n[[model]]\nname = \"t\"\nkind = \"encoder\"\nweights = \"missing.safetensors\"\nrecipe = \"t.toml\"\ndescription = \"\"\n",
                "weights `missing.safetensors`",
            ),
            (
                "schema_version = 1\n[tracks.circle]\nstudent = \"ghost\"\n",
                "tracks.circle.student names `ghost`",
            ),
            (
                "schema_version = 1\n[tracks.circle]\nstudent_seen = \"ghost\"\n",
                "tracks.circle.student_seen names `ghost`",
            ),
        ];
        for (text, needle) in cases {
            let p = index_in(&dir, text);
            let e = Registry::open(&p).unwrap_err().to_string();
            assert!(e.contains(needle), "{text}: {e}");
            assert!(e.contains("index.toml"), "{e}");
        }
    }

    #[test]
    fn an_ensemble_entry_needs_every_member() {
        let dir = scratch("ensemble");
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("r.toml"), "").unwrap();
        std::fs::write(dir.join("a.safetensors"), "").unwrap();
        std::fs::write(
            dir.join("e.toml"),
            "members = [\"a.safetensors\", \"b.safetensors\"]\n",
        )
        .unwrap();
        let entry = |kind: &str| {
            format!(
                "schema_version = 1\n[[model]]\nname = \"e\"\nkind = \"{kind}\"\ntrack = \"circle\"\nweights = \"e.toml\"\nrecipe = \"r.toml\"\ndescription = \"\"\n"
            )
        };
        let e = Registry::open(index_in(&dir, &entry("student")))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("b.safetensors") && e.contains("does not exist"),
            "{e}"
        );
        let e = Registry::open(index_in(&dir, &entry("teacher")))
            .unwrap_err()
            .to_string();
        assert!(e.contains("student's weights"), "{e}");
        std::fs::write(dir.join("b.safetensors"), "").unwrap();
        let r = Registry::open(index_in(&dir, &entry("student"))).unwrap();
        assert!(r.weights(r.get("e").unwrap()).is_file());
    }
}
