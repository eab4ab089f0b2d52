//! The evaluation protocol of the paper: N episodes (default 10) from the
//! start pose jittered uniformly by ±0.1 m per axis, seeded; lap time
//! (mean ± std over successful episodes), success rate, and the reason of
//! every failure, optionally under disturbances.

use gate_render::{DistractorConfig, ImageBatch, RenderSettings};
use serde::{Deserialize, Serialize};

use crate::env::{
    ACTION_DIM, EnvConfig, EpisodeEnd, RaceVecEnv, STUDENT_STATE_DIM, TEACHER_OBS_DIM,
};
use crate::error::{RaceError, Result};
use crate::policy::{Policy, PolicyInput};

/// What to evaluate and under which disturbances.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EvalConfig {
    /// The environment (track, airframe, camera, state noise, drift). Its
    /// `init.jitter_m` is the start jitter (default: 0.1 m);
    /// `init.along_track_prob` and `init.after_gate_prob` are ignored
    /// (episodes start at the start).
    pub env: EnvConfig,
    /// Number of episodes (default: 10).
    pub episodes: usize,
    /// Seed of the start jitter and the disturbances (default: 0).
    pub seed: u64,
    /// Image disturbances (for policies that see images).
    pub render: RenderSettings,
    /// Distractors in the scene (for policies that see images).
    pub distractors: DistractorConfig,
    /// Keep every episode's positions (for plots) (default: false).
    pub record_trajectories: bool,
}

impl Default for EvalConfig {
    fn default() -> Self {
        let mut env = EnvConfig {
            max_episode_s: 60.0,
            ..Default::default()
        };
        env.init.jitter_m = 0.1;
        Self {
            env,
            episodes: 10,
            seed: 0,
            render: RenderSettings::default(),
            distractors: DistractorConfig::default(),
            record_trajectories: false,
        }
    }
}

impl EvalConfig {
    /// The default protocol on a track; episodes end at the track's
    /// [`crate::Track::eval_time_limit_s`] (60 s on the built-in tracks).
    pub fn for_track(track: crate::Track) -> Self {
        let mut c = Self::default();
        c.env.max_episode_s = track.eval_time_limit_s();
        c.env.track = track;
        c
    }
}

/// One failed episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Failure {
    /// Episode index.
    pub episode: usize,
    /// Why it failed (e.g. `collision with gate 3`, `time limit`).
    pub reason: String,
    /// The gate it was flying to.
    pub gate_index: usize,
    /// When it ended (s).
    pub time_s: f64,
    /// Where it ended (m).
    pub position_m: [f32; 3],
}

/// The disturbance settings of an evaluation, as reported.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DisturbanceReport {
    /// Brightness scale of the images.
    pub brightness: f32,
    /// Hue shift of the images.
    pub hue_shift: f32,
    /// Blue-box distractors.
    pub blue_boxes: usize,
    /// Random-object distractors.
    pub random_objects: usize,
    /// Std of the student-state noise.
    pub state_noise_std: f32,
    /// Position drift rate (m/s).
    pub position_drift_m_s: f32,
}

impl DisturbanceReport {
    /// The disturbance settings of `cfg`.
    pub fn of(cfg: &EvalConfig) -> Self {
        Self {
            brightness: cfg.render.brightness,
            hue_shift: cfg.render.hue_shift,
            blue_boxes: cfg.distractors.blue_boxes,
            random_objects: cfg.distractors.random_objects,
            state_noise_std: cfg.env.disturbances.state_noise_std,
            position_drift_m_s: cfg.env.disturbances.position_drift_m_s,
        }
    }

    /// The disturbances present, as a report names them (`hue +0.5, 60
    /// blue boxes`); `None` when there is none.
    pub fn label(&self) -> Option<String> {
        let mut dist = Vec::new();
        if self.brightness != 1.0 {
            dist.push(format!("brightness {}", self.brightness));
        }
        if self.hue_shift != 0.0 {
            dist.push(format!("hue {:+}", self.hue_shift));
        }
        if self.blue_boxes > 0 {
            dist.push(format!("{} blue boxes", self.blue_boxes));
        }
        if self.random_objects > 0 {
            dist.push(format!("{} random objects", self.random_objects));
        }
        if self.state_noise_std > 0.0 {
            dist.push(format!("state noise {}", self.state_noise_std));
        }
        if self.position_drift_m_s > 0.0 {
            dist.push(format!("drift {} m/s", self.position_drift_m_s));
        }
        (!dist.is_empty()).then(|| dist.join(", "))
    }
}

/// The result of [`evaluate`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    /// Track name.
    pub track: String,
    /// Policy name.
    pub policy: String,
    /// Episodes run.
    pub episodes: usize,
    /// Episodes that completed every lap without crashing.
    pub successes: usize,
    /// `successes / episodes`.
    pub success_rate: f64,
    /// Mean lap time over successful episodes (s); `None` without any.
    pub lap_time_mean_s: Option<f64>,
    /// Standard deviation of the lap time (s).
    pub lap_time_std_s: Option<f64>,
    /// Lap time of each successful episode: time from the start to passing
    /// the last gate of the first lap (s).
    pub lap_times_s: Vec<f64>,
    /// Every failed episode.
    pub failures: Vec<Failure>,
    /// Disturbances in force.
    pub disturbances: DisturbanceReport,
    /// Mean fraction of steps with the target gate's centre in the image.
    pub gate_in_view_fraction: f64,
    /// The closest gate pass of the evaluation: the smallest
    /// [`crate::EpisodeStats::min_gate_clearance_m`] over the episodes (m).
    #[serde(default)]
    pub min_gate_clearance_m: Option<f64>,
    /// The episodes' closest passes, averaged over the episodes that passed
    /// a gate (m).
    #[serde(default)]
    pub mean_min_gate_clearance_m: Option<f64>,
    /// Gates passed per episode, averaged over the episodes: the progress
    /// of a policy that does not finish yet.
    #[serde(default)]
    pub mean_gates_passed: f64,
    /// Positions of each episode (when recorded).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub trajectories: Vec<Vec<[f32; 3]>>,
}

/// The Wilson score interval of a binomial proportion: `successes` out of
/// `trials`, at `z` standard deviations (1.96 for 95 %). Unlike the normal
/// approximation it stays inside [0, 1] and is not empty at 0 or 10 out of
/// 10. `(0, 1)` for zero trials.
pub fn wilson_interval(successes: usize, trials: usize, z: f64) -> (f64, f64) {
    if trials == 0 {
        return (0.0, 1.0);
    }
    let n = trials as f64;
    let p = successes as f64 / n;
    let z2 = z * z;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = z / (1.0 + z2 / n) * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

impl EvalReport {
    /// The 95 % Wilson interval of the success rate.
    pub fn ci95(&self) -> (f64, f64) {
        wilson_interval(self.successes, self.episodes, 1.96)
    }

    /// Whether this report beats `other` (none: always): more successful
    /// episodes first, then a lower mean lap time; when neither finishes a
    /// lap, more gates passed on average. Used to keep the best checkpoint
    /// during training.
    pub fn better_than(&self, other: Option<&EvalReport>) -> bool {
        let Some(b) = other else { return true };
        if self.successes != b.successes {
            return self.successes > b.successes;
        }
        if self.successes == 0 {
            return self.mean_gates_passed > b.mean_gates_passed;
        }
        self.lap_time_mean_s.unwrap_or(f64::INFINITY) < b.lap_time_mean_s.unwrap_or(f64::INFINITY)
    }

    /// The markdown table header matching [`EvalReport::markdown_row`].
    pub fn markdown_header() -> String {
        "| track | policy | success | lap time (s) | disturbance |\n|---|---|---|---|---|".into()
    }

    /// One markdown table row.
    pub fn markdown_row(&self) -> String {
        let lap = match (self.lap_time_mean_s, self.lap_time_std_s) {
            (Some(m), Some(s)) => format!("{m:.2} ± {s:.2}"),
            _ => "–".into(),
        };
        let dist = self
            .disturbances
            .label()
            .unwrap_or_else(|| "none".to_string());
        format!(
            "| {} | {} | {}/{} ({:.0} %) | {} | {} |",
            self.track,
            self.policy,
            self.successes,
            self.episodes,
            100.0 * self.success_rate,
            lap,
            dist
        )
    }
}

/// The renderer the evaluation draws camera images with.
#[cfg(feature = "render")]
type ImageRenderer = gate_render::Renderer;

/// Without the `render` feature there is no renderer: the type has no value.
#[cfg(not(feature = "render"))]
enum ImageRenderer {}

#[cfg(not(feature = "render"))]
impl ImageRenderer {
    fn camera(&self) -> &gate_render::CameraConfig {
        match *self {}
    }

    fn set_scene(&mut self, _: &gate_render::Scene) -> Result<()> {
        match *self {}
    }

    fn render_into(
        &mut self,
        _: &[gate_render::Pose],
        _: &RenderSettings,
        _: &mut ImageBatch,
    ) -> Result<()> {
        match *self {}
    }
}

/// Runs the protocol; renders camera images (one renderer, created here)
/// only if the policy needs them. Built without the `render` feature, a
/// policy that needs images is an error.
pub fn evaluate(policy: &mut dyn Policy, cfg: &EvalConfig) -> Result<EvalReport> {
    #[cfg(feature = "render")]
    {
        let mut renderer = if policy.needs_images() {
            Some(gate_render::Renderer::new(gate_render::RendererConfig {
                camera: cfg.env.camera,
                ..Default::default()
            })?)
        } else {
            None
        };
        run_protocol(policy, cfg, renderer.as_mut(), None)
    }
    #[cfg(not(feature = "render"))]
    {
        run_protocol(policy, cfg, None, None)
    }
}

/// [`evaluate`] with a caller-provided renderer (reused across calls). A
/// renderer whose camera differs from `cfg.env.camera` is an error.
#[cfg(feature = "render")]
pub fn evaluate_with_renderer(
    policy: &mut dyn Policy,
    cfg: &EvalConfig,
    renderer: Option<&mut gate_render::Renderer>,
) -> Result<EvalReport> {
    run_protocol(policy, cfg, renderer, None)
}

/// [`evaluate_with_renderer`] in a given `scene` instead of the one
/// `cfg`'s track and distractor config place (e.g. a placement with some
/// of its distractors taken out): same env, seeds, start jitter, noise and
/// image settings. The report's `disturbances` still describe `cfg`. The
/// scene's gates must be the track's — the env flies through those — and
/// a scene with other gates is an error.
#[cfg(feature = "render")]
pub fn evaluate_in_scene(
    policy: &mut dyn Policy,
    cfg: &EvalConfig,
    renderer: &mut gate_render::Renderer,
    scene: &gate_render::Scene,
) -> Result<EvalReport> {
    if scene.gates != cfg.env.track.scene().gates {
        return Err(RaceError::InvalidConfig {
            field: "scene.gates".into(),
            reason: format!(
                "the scene's {} gates are not track `{}`'s: the policy would see gates the env does not fly through",
                scene.gates.len(),
                cfg.env.track.name
            ),
        });
    }
    run_protocol(policy, cfg, Some(renderer), Some(scene))
}

/// One closed-loop control step of a policy in a vectorised env, shared by
/// the evaluation protocol and flight recording (so a recorded flight is
/// flown exactly as evaluated): write the observations and privileged
/// state, render the camera when a renderer is given, let the policy act,
/// zero the actions of finished envs, and step the env without resets.
#[derive(Debug)]
pub struct ClosedLoop {
    n: usize,
    teacher: Vec<f32>,
    student: Vec<f32>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    images: ImageBatch,
}

impl ClosedLoop {
    /// Buffers for `n` envs.
    pub fn new(n: usize) -> Self {
        Self {
            n,
            teacher: vec![0.0; n * TEACHER_OBS_DIM],
            student: vec![0.0; n * STUDENT_STATE_DIM],
            actions: vec![0.0; n * ACTION_DIM],
            rewards: vec![0.0; n],
            images: ImageBatch::default(),
        }
    }

    /// The camera images of the last step that rendered (one per env, of
    /// the poses before the step).
    pub fn images(&self) -> &ImageBatch {
        &self.images
    }

    /// One step: renders with `renderer` when given (the policy sees the
    /// images then), acts, steps the envs not `done`; returns each env's
    /// statistics when its episode ended in this step.
    #[cfg(feature = "render")]
    pub fn step(
        &mut self,
        env: &mut RaceVecEnv,
        policy: &mut dyn Policy,
        renderer: Option<&mut gate_render::Renderer>,
        render: &RenderSettings,
        done: &[bool],
    ) -> Result<Vec<Option<crate::env::EpisodeStats>>> {
        self.step_inner(env, policy, renderer, render, done)
    }

    fn step_inner(
        &mut self,
        env: &mut RaceVecEnv,
        policy: &mut dyn Policy,
        renderer: Option<&mut ImageRenderer>,
        render: &RenderSettings,
        done: &[bool],
    ) -> Result<Vec<Option<crate::env::EpisodeStats>>> {
        let n = self.n;
        env.write_teacher_obs(&mut self.teacher)?;
        env.write_student_state(&mut self.student)?;
        let privileged = env.privileged();
        let imgs = match renderer {
            Some(r) => {
                r.render_into(&env.body_poses(), render, &mut self.images)?;
                Some(&self.images)
            }
            None => None,
        };
        let input = PolicyInput {
            n,
            teacher_obs: &self.teacher,
            student_state: &self.student,
            images: imgs,
            privileged: &privileged,
        };
        policy.act(&input, &mut self.actions)?;
        // A policy's bad action for a finished env must not stop the others.
        for (i, d) in done.iter().enumerate() {
            if *d {
                self.actions[i * ACTION_DIM..(i + 1) * ACTION_DIM].fill(0.0);
            }
        }
        env.step_no_reset(&self.actions, done, &mut self.rewards)
    }
}

fn run_protocol(
    policy: &mut dyn Policy,
    cfg: &EvalConfig,
    mut renderer: Option<&mut ImageRenderer>,
    scene: Option<&gate_render::Scene>,
) -> Result<EvalReport> {
    if cfg.episodes == 0 {
        return Err(RaceError::InvalidConfig {
            field: "episodes".into(),
            reason: "need at least one episode".into(),
        });
    }
    let mut env_cfg = cfg.env.clone();
    env_cfg.init.along_track_prob = 0.0;
    env_cfg.init.after_gate_prob = 0.0;
    let n = cfg.episodes;
    cfg.distractors.validate()?;
    let mut env = RaceVecEnv::new(env_cfg, n, cfg.seed)?;
    if policy.needs_images() {
        let r = renderer.as_deref_mut().ok_or_else(|| RaceError::Policy {
            policy: policy.name(),
            message: if cfg!(feature = "render") {
                "needs images but no renderer was given".into()
            } else {
                "needs images, but race-env was built without its `render` feature".into()
            },
        })?;
        if r.camera() != &cfg.env.camera {
            return Err(RaceError::InvalidConfig {
                field: "renderer.camera".into(),
                reason: format!(
                    "the renderer's camera {:?} differs from the env's {:?}: the policy would see images of another camera than the one its observations assume",
                    r.camera(),
                    cfg.env.camera
                ),
            });
        }
        match scene {
            Some(s) => r.set_scene(s)?,
            None => r.set_scene(&cfg.env.track.scene().with_distractors(&cfg.distractors))?,
        }
    }
    for i in 0..n {
        policy.reset(i);
    }
    let mut done = vec![false; n];
    let mut ends: Vec<Option<crate::env::EpisodeStats>> = vec![None; n];
    let mut trajectories = vec![Vec::new(); if cfg.record_trajectories { n } else { 0 }];
    let mut lp = ClosedLoop::new(n);
    while done.iter().any(|d| !d) {
        let r = if policy.needs_images() {
            renderer.as_deref_mut()
        } else {
            None
        };
        let finished = lp.step_inner(&mut env, policy, r, &cfg.render, &done)?;
        for (i, f) in finished.into_iter().enumerate() {
            if cfg.record_trajectories && !done[i] {
                trajectories[i].push(env.state(i).pos_world.as_vec3().to_array());
            }
            if let Some(s) = f {
                done[i] = true;
                ends[i] = Some(s);
            }
        }
    }
    let mut lap_times = Vec::new();
    let mut failures = Vec::new();
    let mut in_view = 0.0;
    let mean_gates_passed = ends
        .iter()
        .flatten()
        .map(|s| s.gates_passed as f64)
        .sum::<f64>()
        / n as f64;
    let closest: Vec<f64> = ends
        .iter()
        .flatten()
        .filter_map(|s| s.min_gate_clearance_m.map(f64::from))
        .collect();
    let min_gate_clearance_m = closest.iter().copied().reduce(f64::min);
    let mean_min_gate_clearance_m =
        (!closest.is_empty()).then(|| closest.iter().sum::<f64>() / closest.len() as f64);
    for (i, e) in ends.iter().enumerate() {
        let Some(s) = e else { continue };
        in_view += s.gate_in_view_fraction as f64 / n as f64;
        if s.end == EpisodeEnd::Finished {
            lap_times.push(s.lap_times_s.first().copied().unwrap_or(s.time_s));
        } else {
            failures.push(Failure {
                episode: i,
                reason: s.end.reason(),
                gate_index: s.target_gate,
                time_s: s.time_s,
                position_m: s.final_position_m,
            });
        }
    }
    let successes = lap_times.len();
    let (mean, std) = if successes > 0 {
        let m = lap_times.iter().sum::<f64>() / successes as f64;
        let v = lap_times.iter().map(|t| (t - m) * (t - m)).sum::<f64>() / successes as f64;
        (Some(m), Some(v.sqrt()))
    } else {
        (None, None)
    };
    Ok(EvalReport {
        track: cfg.env.track.name.clone(),
        policy: policy.name(),
        episodes: n,
        successes,
        success_rate: successes as f64 / n as f64,
        lap_time_mean_s: mean,
        lap_time_std_s: std,
        lap_times_s: lap_times,
        failures,
        disturbances: DisturbanceReport::of(cfg),
        gate_in_view_fraction: in_view,
        mean_gates_passed,
        min_gate_clearance_m,
        mean_min_gate_clearance_m,
        trajectories,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reference values from the closed form
    /// `(2np + z² ± z√(z² + 4np(1 − p))) / (2(n + z²))`: 10/10 → [0.7225, 1],
    /// 0/10 → [0, 0.2775], 75/80 → [0.8619, 0.9730], 5/10 → [0.2366, 0.7634].
    #[test]
    fn wilson_intervals_match_reference_values() {
        for (k, n, lo, hi) in [
            (10, 10, 0.7225, 1.0),
            (0, 10, 0.0, 0.2775),
            (75, 80, 0.8619, 0.9730),
            (5, 10, 0.2366, 0.7634),
        ] {
            let (l, h) = wilson_interval(k, n, 1.96);
            assert!(
                (l - lo).abs() < 5e-4 && (h - hi).abs() < 5e-4,
                "{k}/{n}: [{l}, {h}]"
            );
        }
        assert_eq!(wilson_interval(0, 0, 1.96), (0.0, 1.0));
    }
}
