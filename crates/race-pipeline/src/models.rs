//! Loading the weights shipped in `models/`.

use anyhow::{Context, Result};
use byol_encoder::Encoder;
use policy_tcn::{TcnStudent, VisionStudent};
use race_env::Track;

/// The shipped vision student of `track` (`models/student-<track>.safetensors`)
/// with the encoder its manifest names (`models/encoder.safetensors` when
/// the manifest says nothing), or `None` when no student is shipped. Also
/// returns a description of what was loaded.
pub fn shipped_student(track: &Track) -> Result<Option<(VisionStudent, String)>> {
    let path = shipped_student_path(track);
    if !std::path::Path::new(&path).exists() {
        return Ok(None);
    }
    student_from(&path).map(Some)
}

/// Where the shipped vision student of `track` lives:
/// `models/student-<track>.safetensors`.
pub fn shipped_student_path(track: &Track) -> String {
    format!("models/student-{}.safetensors", track.name)
}

/// Where the teacher of `track` trained by `train_teacher` with its
/// defaults lives: `models/teacher-<track>.safetensors`.
pub fn shipped_teacher_path(track: &Track) -> String {
    format!("models/teacher-{}.safetensors", track.name)
}

/// The model card of the checkpoint at `path` (embedded in the weights
/// file; for older checkpoints the `<path stem>-manifest.json` copy) and its
/// parsed JSON, `None` when there is none or it is unreadable.
fn manifest_of(path: &str) -> (String, Option<serde_json::Value>) {
    let manifest = path.replace(".safetensors", "-manifest.json");
    let json = byol_encoder::checkpoint::read_card_text(std::path::Path::new(path))
        .ok()
        .flatten()
        .and_then(|t| serde_json::from_str(&t).ok());
    (manifest, json)
}

/// The parent `field` (`encoder`, `teacher`) that the manifest of the
/// student checkpoint at `path` names. A checkpoint whose path does not end
/// in `.safetensors`, a manifest that is missing, unreadable, not a JSON
/// object, or without that field is an error naming the manifest: a
/// student is never paired with a guessed parent.
pub fn parent_of(path: &str, field: &str) -> Result<String> {
    anyhow::ensure!(
        path.ends_with(".safetensors"),
        "student checkpoint `{path}` does not end in `.safetensors`: its manifest (which names its {field}) cannot be found"
    );
    let manifest = path.replace(".safetensors", "-manifest.json");
    let text = byol_encoder::checkpoint::read_card_text(std::path::Path::new(path))
        .map_err(|(p, e)| anyhow::anyhow!("{}: {e}", p.display()))
        .with_context(|| {
            format!(
                "reading the model card of student `{path}` (embedded or `{manifest}`; it names the student's {field})"
            )
        })?
        .with_context(|| {
            format!(
                "student `{path}` has no model card (none embedded, no `{manifest}`): its {field} is unknown"
            )
        })?;
    let json: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("the model card of `{path}` (`{manifest}`) is not valid JSON"))?;
    json.get(field)
        .and_then(|v| v.as_str())
        .map(String::from)
        .with_context(|| format!("the model card of `{path}` (`{manifest}`) names no `{field}` (a string): the student's {field} is unknown"))
}

/// The vision student checkpoint at `path` with the encoder its manifest
/// (`<path stem>-manifest.json`) names, and a description of what was
/// loaded. The manifest must name the encoder ([`parent_of`]).
pub fn student_from(path: &str) -> Result<(VisionStudent, String)> {
    let enc_path = parent_of(path, "encoder")?;
    let tcn = TcnStudent::load(path).with_context(|| format!("loading {path}"))?;
    let encoder = Encoder::load(&enc_path).with_context(|| format!("loading {enc_path}"))?;
    let what = format!("vision student from {path} (encoder {enc_path})");
    Ok((VisionStudent::new(tcn, encoder)?, what))
}

/// The teacher the student at `path` was distilled from, as its manifest
/// names it ([`parent_of`]); an error when the manifest does not.
pub fn teacher_of(path: &str) -> Result<String> {
    parent_of(path, "teacher")
}

/// The teacher the student at `path` was distilled from ([`teacher_of`]),
/// loaded: a teacher that is named but does not load is an error naming
/// both, never "no teacher".
pub fn teacher_model_of(path: &str) -> Result<(String, policy_tcn::MlpActorCritic)> {
    let tpath = teacher_of(path)?;
    let t = policy_tcn::MlpActorCritic::load(&tpath)
        .with_context(|| format!("loading {tpath}, the teacher of {path}"))?;
    Ok((tpath, t))
}

/// What the student at `path` saw in training of the disturbances the
/// tables test, read from its manifest (`<path stem>-manifest.json`): the
/// paper's disturbances are "not experienced during training", while
/// `train_student`'s default domain randomisation shows the student blue
/// boxes, random objects, brightness and hue changes (other placements
/// and levels than the tables') and state noise, and `--select robust`
/// picks the kept round with distractor probes (and a hue probe with
/// `--hue-probe`). A checkpoint without a
/// manifest is described as such.
pub fn training_exposure(path: &str) -> String {
    let (manifest, json) = manifest_of(path);
    let Some(v) = json else {
        return format!("no manifest ({manifest}): unknown");
    };
    let dagger = &v["dagger"];
    let scene = dagger["scene"]["prob"].as_f64().unwrap_or(0.0);
    // `--state-noise S` (fixed std in every episode) predates the manifest field.
    let fixed_noise = v["command"].as_str().is_some_and(|c| {
        let mut words = c.split_whitespace();
        words.any(|w| w == "--state-noise")
            && words
                .next()
                .and_then(|x| x.parse::<f64>().ok())
                .is_some_and(|x| x > 0.0)
    });
    let noise = dagger["state_noise_prob"].as_f64().unwrap_or(0.0) > 0.0 || fixed_noise;
    let select = v["select"].as_str().unwrap_or("clean");
    let visual = if scene > 0.0 {
        format!("visual disturbances seen in training (scene randomisation p = {scene})")
    } else {
        "visual disturbances unseen in training, as in the paper".to_string()
    };
    let noise = if noise {
        "state noise seen in training".to_string()
    } else {
        "state noise unseen".to_string()
    };
    let hue_probe = v["command"]
        .as_str()
        .is_some_and(|c| c.split_whitespace().any(|w| w == "--hue-probe"));
    let select = if select == "robust" && hue_probe {
        "round kept with distractor, noise and hue probes"
    } else if select == "robust" {
        "round kept with distractor and noise probes"
    } else {
        "round kept by clean laps"
    };
    format!("{visual}; {noise}; {select}")
}

#[cfg(test)]
mod tests {
    use super::{student_from, teacher_model_of, teacher_of, training_exposure};

    fn with_manifest(name: &str, json: &str) -> String {
        let dir = std::env::temp_dir().join(format!("vr-exposure-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        std::fs::write(dir.join(format!("{name}-manifest.json")), json).expect("manifest");
        dir.join(format!("{name}.safetensors"))
            .to_string_lossy()
            .into_owned()
    }

    #[test]
    fn the_manifest_tells_what_the_student_saw() {
        let seen = with_manifest(
            "seen",
            r#"{"command": "train_student", "select": "robust",
                "dagger": {"scene": {"prob": 0.5}, "state_noise_prob": 0.5}}"#,
        );
        let e = training_exposure(&seen);
        assert!(e.starts_with("visual disturbances seen"), "{e}");
        assert!(
            e.contains("state noise seen") && e.contains("probes"),
            "{e}"
        );
        // Manifests from before the randomisation have no scene field.
        let old = with_manifest(
            "old",
            r#"{"command": "train_student -- --track circle", "dagger": {}}"#,
        );
        let e = training_exposure(&old);
        assert!(e.starts_with("visual disturbances unseen"), "{e}");
        assert!(
            e.contains("state noise unseen") && e.contains("clean laps"),
            "{e}"
        );
        let hued = with_manifest(
            "hued",
            r#"{"command": "train_student -- --hue-probe 0.5", "select": "robust",
                "dagger": {"scene": {"prob": 0.3}}}"#,
        );
        assert!(training_exposure(&hued).contains("noise and hue probes"));
        let fixed = with_manifest(
            "fixed",
            r#"{"command": "train_student -- --state-noise 0.1", "dagger": {}}"#,
        );
        assert!(training_exposure(&fixed).contains("state noise seen"));
        assert!(training_exposure("/nonexistent/x.safetensors").contains("unknown"));
    }

    #[test]
    fn the_manifest_names_the_students_teacher() {
        let named = with_manifest("named", r#"{"teacher": "models/teacher-x.safetensors"}"#);
        assert_eq!(teacher_of(&named).unwrap(), "models/teacher-x.safetensors");
        // A named teacher that does not load is an error naming it.
        let e = teacher_model_of(&named).unwrap_err();
        let msg = format!("{e:#}");
        assert!(msg.contains("models/teacher-x.safetensors"), "{msg}");
        assert!(msg.contains(&named), "{msg}");
    }

    #[test]
    fn a_student_without_a_usable_manifest_is_an_error_not_a_guess() {
        // Missing manifest.
        let e = teacher_of("/nonexistent/x.safetensors").unwrap_err();
        assert!(format!("{e:#}").contains("x-manifest.json"), "{e:#}");
        let e = student_from("/nonexistent/x.safetensors").err().unwrap();
        assert!(format!("{e:#}").contains("x-manifest.json"), "{e:#}");
        // `null`, unreadable JSON, or no field.
        for (name, json) in [("null", "null"), ("garbage", "{not json"), ("empty", "{}")] {
            let p = with_manifest(name, json);
            let e = teacher_of(&p).unwrap_err();
            assert!(
                format!("{e:#}").contains(&format!("{name}-manifest.json")),
                "{e:#}"
            );
            let e = student_from(&p).err().unwrap();
            assert!(
                format!("{e:#}").contains(&format!("{name}-manifest.json")),
                "{e:#}"
            );
        }
        // A path that does not end in `.safetensors`.
        let e = student_from("models/student-circle").err().unwrap();
        assert!(format!("{e:#}").contains(".safetensors"), "{e:#}");
    }
}
