//! The main job's policy choice: the shipped student, its teacher, the
//! baseline controller, or another checkpoint.

use std::path::{Path, PathBuf};

use anyhow::Result;
use race_env::{BaselinePolicy, EnvConfig, Policy, Track};

use crate::models::{
    load_teacher, parent_of, shipped_student_path, shipped_teacher_path, student_from,
};
use crate::registry::Registry;

/// Which policy to fly.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum PolicyChoice {
    /// The vision student (images + partial state).
    Student,
    /// The state-based teacher (the one the shipped student was distilled from).
    Teacher,
    /// The non-learned gate-to-gate controller.
    Baseline,
}

/// A policy ready to fly, and what it is.
pub struct ChosenPolicy {
    /// The policy.
    pub policy: Box<dyn Policy>,
    /// Lines describing what was loaded (and what it saw in training).
    pub description: Vec<String>,
    /// The camera a vision student's images must be rendered with (its
    /// encoder's image size); `None` for a policy without images. Set it
    /// as the evaluation env's camera and the renderer's.
    pub camera: Option<gate_render::CameraConfig>,
}

/// Loads the policy of `choice` for `track`: `weights` when given (a
/// student or teacher checkpoint), else the registered student, or the
/// teacher its card names (the track's registered teacher when no student
/// is shipped). A track with no shipped student flies the teacher, one with
/// neither the baseline, saying so.
pub fn choose_policy(
    registry: &Registry,
    track: &Track,
    env: &EnvConfig,
    choice: PolicyChoice,
    weights: Option<&Path>,
) -> Result<ChosenPolicy> {
    let baseline = || -> Result<Box<dyn Policy>> {
        Ok(Box::new(BaselinePolicy::new(
            track,
            &env.airframe,
            Default::default(),
        )?))
    };
    let student_path: Option<PathBuf> = match (choice, weights) {
        (PolicyChoice::Student, Some(p)) => Some(p.to_path_buf()),
        _ => shipped_student_path(registry, &track.name),
    };
    let teacher_path: Option<PathBuf> = match (choice, weights) {
        (PolicyChoice::Teacher, Some(p)) => Some(p.to_path_buf()),
        _ => match &student_path {
            Some(s) => Some(parent_of(registry, s, "teacher")?),
            None => shipped_teacher_path(registry, &track.name),
        },
    };
    let teacher = |mut description: Vec<String>| -> Result<ChosenPolicy> {
        match &teacher_path {
            Some(p) => {
                description.push(format!("policy: teacher from {}", p.display()));
                Ok(ChosenPolicy {
                    policy: Box::new(load_teacher(p)?),
                    description,
                    camera: None,
                })
            }
            None => {
                description.push(format!(
                    "no trained teacher shipped for `{}`: flying the baseline controller",
                    track.name
                ));
                Ok(ChosenPolicy {
                    policy: baseline()?,
                    description,
                    camera: None,
                })
            }
        }
    };
    match choice {
        PolicyChoice::Baseline => Ok(ChosenPolicy {
            policy: baseline()?,
            description: vec!["policy: baseline controller".into()],
            camera: None,
        }),
        PolicyChoice::Teacher => teacher(Vec::new()),
        PolicyChoice::Student => match &student_path {
            Some(p) => {
                let s = student_from(registry, p)?;
                let description = vec![
                    format!("policy: {}", s.describe()),
                    format!("trained with: {}", s.exposure()),
                ];
                Ok(ChosenPolicy {
                    camera: Some(s.student.camera()),
                    policy: Box::new(s.student),
                    description,
                })
            }
            None => teacher(vec![format!(
                "no vision student shipped for `{}`: flying the teacher",
                track.name
            )]),
        },
    }
}
