//! How far a visual disturbance moves a vision student's action, step by
//! step along its own clean flight.
//!
//! The student flies the evaluation's episodes on clean images. At every
//! step the same poses are also rendered under the disturbance (image
//! settings, distractors) and fed to a second copy of the student — its
//! "shadow", with its own history, which never acts — so the shadow's
//! action is what the student would do at that state had it seen the
//! disturbed images all along. The step's *deviation* is the L2 distance
//! between the two actions; beside it the student's clean imitation error
//! against the teacher at the same state (the scale of what the student
//! gets wrong anyway). Where along the flight the deviation peaks says
//! where a disturbance decides an episode, without the drift of the
//! disturbed flight itself mixing in.

use anyhow::{Result, bail};
use gate_render::{ImageBatch, RenderSettings, Renderer, Scene};
use race_env::{
    ACTION_DIM, EvalConfig, Policy, PolicyInput, RaceVecEnv, STUDENT_STATE_DIM, TEACHER_OBS_DIM,
};
use serde::Serialize;

/// One control step of one episode.
#[derive(Clone, Debug, Serialize)]
pub struct SensitivityStep {
    /// Time since the episode start (s).
    pub t_s: f64,
    /// Gates passed before this step.
    pub gates_passed: usize,
    /// ‖a(disturbed) − a(clean)‖ of the student's normalised actions.
    pub deviation: f32,
    /// ‖a(clean) − a(teacher)‖: the clean imitation error at this state.
    pub imitation_error: f32,
}

/// One episode's steps and how its clean flight ended.
#[derive(Clone, Debug, Serialize)]
pub struct SensitivityEpisode {
    /// Its steps, in order.
    pub steps: Vec<SensitivityStep>,
    /// How the clean flight ended (`Debug` of the env's end).
    pub end: String,
}

/// The L2 distance of two actions.
fn dist(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f32>()
        .sqrt()
}

/// Flies `eval.episodes` clean episodes of `student` (the evaluation's
/// env, seed and start jitter; no disturbance) while `shadow`, a second
/// copy of the same student, sees the same poses rendered with
/// `disturbed`'s image settings and distractors, and `teacher` acts on the
/// privileged observation; at most `max_steps` steps. `clean_renderer` and
/// `disturbed_renderer` must render the env's camera; their scenes are set
/// here.
#[allow(clippy::too_many_arguments)]
pub fn along_clean_flight(
    student: &mut dyn Policy,
    shadow: &mut dyn Policy,
    teacher: &mut dyn Policy,
    eval: &EvalConfig,
    disturbed: &EvalConfig,
    clean_renderer: &mut Renderer,
    disturbed_renderer: &mut Renderer,
    max_steps: usize,
) -> Result<Vec<SensitivityEpisode>> {
    disturbed.distractors.validate()?;
    let scene = eval
        .env
        .track
        .scene()
        .with_distractors(&disturbed.distractors);
    along_clean_flight_in_scene(
        student,
        shadow,
        teacher,
        eval,
        &disturbed.render,
        &scene,
        clean_renderer,
        disturbed_renderer,
        max_steps,
    )
}

/// [`along_clean_flight`] with the shadow's images rendered with
/// `disturbed_render` in `disturbed_scene` (e.g. a placement with some of
/// its distractors taken out) instead of a distractor config's placement.
#[allow(clippy::too_many_arguments)]
pub fn along_clean_flight_in_scene(
    student: &mut dyn Policy,
    shadow: &mut dyn Policy,
    teacher: &mut dyn Policy,
    eval: &EvalConfig,
    disturbed_render: &RenderSettings,
    disturbed_scene: &Scene,
    clean_renderer: &mut Renderer,
    disturbed_renderer: &mut Renderer,
    max_steps: usize,
) -> Result<Vec<SensitivityEpisode>> {
    if !student.needs_images() || !shadow.needs_images() {
        bail!("the student and its shadow must be vision policies");
    }
    disturbed_render.validate()?;
    if disturbed_scene.gates != eval.env.track.scene().gates {
        bail!(
            "the disturbed scene's {} gates are not track `{}`'s",
            disturbed_scene.gates.len(),
            eval.env.track.name
        );
    }
    let n = eval.episodes;
    if n == 0 {
        bail!("need at least one episode");
    }
    let mut cfg = eval.env.clone();
    cfg.init.along_track_prob = 0.0;
    cfg.init.after_gate_prob = 0.0;
    let mut env = RaceVecEnv::new(cfg.clone(), n, eval.seed)?;
    clean_renderer.set_scene(&cfg.track.scene())?;
    disturbed_renderer.set_scene(disturbed_scene)?;
    for i in 0..n {
        student.reset(i);
        shadow.reset(i);
        teacher.reset(i);
    }
    let mut teacher_obs = vec![0.0; n * TEACHER_OBS_DIM];
    let mut state = vec![0.0; n * STUDENT_STATE_DIM];
    let (mut clean_img, mut dist_img) = (ImageBatch::default(), ImageBatch::default());
    let mut a = vec![0.0; n * ACTION_DIM];
    let mut a_shadow = vec![0.0; n * ACTION_DIM];
    let mut a_teacher = vec![0.0; n * ACTION_DIM];
    let mut rewards = vec![0.0; n];
    let mut done = vec![false; n];
    let mut out: Vec<SensitivityEpisode> = (0..n)
        .map(|_| SensitivityEpisode {
            steps: Vec::new(),
            end: "time limit of the diagnostic".into(),
        })
        .collect();
    for _ in 0..max_steps {
        env.write_teacher_obs(&mut teacher_obs)?;
        env.write_student_state(&mut state)?;
        let privileged = env.privileged();
        let poses = env.body_poses();
        clean_renderer.render_into(&poses, &eval.render, &mut clean_img)?;
        disturbed_renderer.render_into(&poses, disturbed_render, &mut dist_img)?;
        let input = |images| PolicyInput {
            n,
            teacher_obs: &teacher_obs,
            student_state: &state,
            images,
            privileged: &privileged,
        };
        student.act(&input(Some(&clean_img)), &mut a)?;
        shadow.act(&input(Some(&dist_img)), &mut a_shadow)?;
        teacher.act(&input(None), &mut a_teacher)?;
        for i in (0..n).filter(|&i| !done[i]) {
            let r = i * ACTION_DIM..(i + 1) * ACTION_DIM;
            out[i].steps.push(SensitivityStep {
                t_s: env.episode_time_s(i),
                gates_passed: env.gates_passed(i),
                deviation: dist(&a[r.clone()], &a_shadow[r.clone()]),
                imitation_error: dist(&a[r.clone()], &a_teacher[r]),
            });
        }
        for (i, d) in done.iter().enumerate() {
            if *d {
                a[i * ACTION_DIM..(i + 1) * ACTION_DIM].fill(0.0);
            }
        }
        let ends = env.step_no_reset(&a, &done, &mut rewards)?;
        for (i, e) in ends.into_iter().enumerate() {
            if let Some(stats) = e {
                done[i] = true;
                out[i].end = format!("{:?}", stats.end);
            }
        }
        if done.iter().all(|d| *d) {
            break;
        }
    }
    Ok(out)
}

/// The mean of `f` over the episodes' steps in bins of `bin_s` seconds
/// from the start: `(bin centre, mean)` for every bin with a step.
pub fn binned_mean(
    episodes: &[SensitivityEpisode],
    bin_s: f64,
    f: impl Fn(&SensitivityStep) -> f32,
) -> Vec<(f64, f64)> {
    let mut bins: Vec<(f64, usize)> = Vec::new();
    for s in episodes.iter().flat_map(|e| &e.steps) {
        let k = (s.t_s / bin_s).floor().max(0.0) as usize;
        if bins.len() <= k {
            bins.resize(k + 1, (0.0, 0));
        }
        bins[k].0 += f(s) as f64;
        bins[k].1 += 1;
    }
    bins.iter()
        .enumerate()
        .filter(|(_, (_, c))| *c > 0)
        .map(|(k, (sum, c))| ((k as f64 + 0.5) * bin_s, sum / *c as f64))
        .collect()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use gate_render::RendererConfig;
    use policy_tcn::{MlpActorCritic, MlpConfig, TcnConfig, TcnStudent, VisionStudent};
    use race_env::Track;

    /// A tiny untrained vision student (a seeded encoder and TCN).
    pub(crate) fn student() -> VisionStudent {
        let encoder =
            byol_encoder::Encoder::new(byol_encoder::EncoderConfig::default(), 0).unwrap();
        let cfg = TcnConfig {
            embedding_dim: encoder.config().embedding_dim(),
            channels: 8,
            history: 4,
            ..Default::default()
        };
        VisionStudent::new(TcnStudent::new(cfg, 0).unwrap(), encoder).unwrap()
    }

    /// No disturbance: the shadow sees what the student sees and acts
    /// alike at every step; a hue shift moves it.
    #[test]
    fn the_shadow_deviates_only_under_a_disturbance() {
        let mut eval = EvalConfig::for_track(Track::circle());
        eval.episodes = 2;
        let mut teacher = MlpActorCritic::new(MlpConfig::default()).unwrap();
        let mut r1 = Renderer::new(RendererConfig::default()).unwrap();
        let mut r2 = Renderer::new(RendererConfig::default()).unwrap();
        let (mut s, mut shadow) = (student(), student());
        let same = along_clean_flight(
            &mut s,
            &mut shadow,
            &mut teacher,
            &eval,
            &eval,
            &mut r1,
            &mut r2,
            12,
        )
        .unwrap();
        assert_eq!(same.len(), 2);
        assert!(same.iter().all(|e| !e.steps.is_empty()));
        assert!(
            same.iter()
                .flat_map(|e| &e.steps)
                .all(|s| s.deviation == 0.0)
        );
        let mut hue = eval.clone();
        hue.render.hue_shift = 0.5;
        let moved = along_clean_flight(
            &mut s,
            &mut shadow,
            &mut teacher,
            &eval,
            &hue,
            &mut r1,
            &mut r2,
            12,
        )
        .unwrap();
        let max = moved
            .iter()
            .flat_map(|e| &e.steps)
            .map(|s| s.deviation)
            .fold(0.0f32, f32::max);
        assert!(max > 0.0, "a hue shift left every action unchanged");
        let bins = binned_mean(&moved, 0.1, |s| s.deviation);
        assert!(!bins.is_empty() && bins[0].0 == 0.05, "{bins:?}");
    }
}
