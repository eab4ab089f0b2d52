//! The vectorised racing environment.
//!
//! # Observations
//!
//! Teacher (privileged), [`TEACHER_OBS_DIM`] = 43 floats per env, slices
//! named in [`TEACHER_LAYOUT`]:
//!
//! | slice | size | content |
//! |---|---|---|
//! | `rotation` | 9 | world-from-body rotation matrix, row-major |
//! | `velocity` | 3 | world velocity (m/s) |
//! | `body_rates` | 3 | body rates (rad/s) |
//! | `next_gate` | 12 | the target gate's four opening corners minus the drone position, in the body frame (m) |
//! | `gate_after` | 12 | the following gate's corners minus the target gate's corners, in the body frame (m) |
//! | `prev_action` | 4 | the previous normalised action |
//!
//! The position used for `next_gate` is the *estimated* one: the truth plus
//! the simulated VIO drift when [`Disturbances::position_drift_m_s`] > 0.
//!
//! Student state s̄, [`STUDENT_STATE_DIM`] = 22 floats (no position, no
//! gates), slices in [`STUDENT_LAYOUT`]: `rotation` (9), `velocity` (3),
//! `body_rates` (3, the gyro), `specific_force` (3, the accelerometer in
//! the body frame, m/s²), each with optional Gaussian noise
//! ([`Disturbances::state_noise_std`]), and `prev_action` (4, the command
//! the drone last executed, as the teacher sees it; known exactly, so
//! never noised).
//!
//! # Actions
//!
//! Four floats in [−1, 1]: collective thrust mapped linearly onto the
//! airframe's range, and body rates scaled by its rate limits
//! ([`ActionMapping`]). Values outside are clamped; NaN is an error.
//!
//! # Rewards
//!
//! Per step, each term kept separately in [`RewardTerms`]:
//! `progress·Δs + perception·exp(−‖p_c‖ − ‖ṗ_c‖) − body_rate·‖ω‖² −
//! crash·[crashed] + gate·[passed]` (optionally with the forward progress
//! scaled by how central the gate is in the image,
//! [`RewardConfig::perception_progress`]), with `s` the projection of the
//! position on the line from the previous gate's centre (the start, for the
//! first gate) to the target gate's, capped at the target gate (overshooting
//! a gate without passing it earns nothing; [`ProgressMode::GateDistance`]
//! uses minus the distance to the target gate's centre instead,
//! [`ProgressMode::Reference`] the arc length along a reference path such as
//! the minimum-time lap), and `p_c` the target gate's centre in
//! normalised image coordinates (`r_p = 0` when it is behind the camera).

use std::sync::Arc;

use gate_render::{CameraConfig, Gate, Pose};
use glam::{DVec3, Mat3, Vec2, Vec3};
use learn_core::{BoxSpace, VecEnv};
use quad_dynamics::{Command, QuadModel, QuadParams, QuadState};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::collision::{judge_segment, touches_frame};
use crate::error::{RaceError, Result};
use crate::track::{DRONE_RADIUS_M, Track};

/// Floats in one teacher observation.
pub const TEACHER_OBS_DIM: usize = 43;
/// Floats in one student state s̄.
pub const STUDENT_STATE_DIM: usize = 22;
/// Floats in one action.
pub const ACTION_DIM: usize = 4;

/// Named slices of the teacher observation.
pub const TEACHER_LAYOUT: [(&str, std::ops::Range<usize>); 6] = [
    ("rotation", 0..9),
    ("velocity", 9..12),
    ("body_rates", 12..15),
    ("next_gate", 15..27),
    ("gate_after", 27..39),
    ("prev_action", 39..43),
];

/// Named slices of the student state.
pub const STUDENT_LAYOUT: [(&str, std::ops::Range<usize>); 5] = [
    ("rotation", 0..9),
    ("velocity", 9..12),
    ("body_rates", 12..15),
    ("specific_force", 15..18),
    ("prev_action", 18..22),
];

/// Which observation [`RaceVecEnv`] writes through the [`VecEnv`] trait.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum ObsKind {
    /// The privileged teacher observation (default).
    #[default]
    Teacher,
    /// The student's partial state s̄ (images come from the renderer).
    StudentState,
}

/// How the progress term measures advance towards the target gate.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ProgressMode {
    /// Projection on the line from the previous gate's centre to the
    /// target's, capped at the target gate (the paper's reward, after Song
    /// et al. 2021). Flying past a gate's centre line without passing the
    /// gate earns nothing more, and nothing less.
    #[default]
    CenterLine,
    /// Decrease of the distance to the target gate's centre, `d_{t−1} − d_t`
    /// (Kaufmann et al. 2023). Equal to the centre-line progress on the
    /// line, but it still points at the gate after an overshoot, which
    /// tracks with gates at an angle to their segment (Figure8, Split-S)
    /// need for PPO to recover.
    GateDistance,
    /// Arc length along a reference path ([`EnvConfig::reference_path_m`],
    /// e.g. the minimum-time lap of `race-planner`), projected within the
    /// stretch of the path between the previous gate and the target gate,
    /// minus the distance from the path:
    /// the racing line passes gates off-centre and at an angle, which the
    /// two modes above (aimed at gate centres) do not reward. The stretch
    /// from the last gate back to the first (a second lap) falls back to
    /// the centre line.
    Reference,
}

/// Reward weights (per step).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardConfig {
    /// How progress is measured (default: [`ProgressMode::CenterLine`]).
    pub progress_mode: ProgressMode,
    /// Weight of the progress along the gate-to-gate centre line, per metre
    /// (default: 1.0).
    pub progress: f32,
    /// Weight of the perception-aware term `exp(−‖p_c‖ − ‖ṗ_c‖)` per step;
    /// 0 switches it off (default: 0.005; at 0.02, hovering in front of a gate and looking at it out-earned racing through it in PPO training).
    pub perception: f32,
    /// Coefficient `k` of the image velocity in the perception term's
    /// exponent, `exp(−‖p_c‖ − k·‖ṗ_c‖)`: 1 is the paper's form; at racing
    /// speed the gate's image moves fast enough to drive it to 0, so 0
    /// rewards where the gate is in the image alone (default: 1.0).
    pub perception_velocity: f32,
    /// Share `β` of the forward progress paid in proportion to how central
    /// the target gate is in the image: a step's positive progress reward
    /// is multiplied by `1 − β + β·exp(−‖p_c‖)` (`exp(−‖p_c‖) = 0` when
    /// the gate is behind the camera); negative progress is not scaled.
    /// Unlike the additive term, it pays nothing while the drone does not
    /// move, so it cannot make hovering in front of a gate pay, and it is
    /// of the progress's scale, so it is not traded for lap time at a
    /// percent of the reward. 0 is the paper's reward (default: 0.0).
    pub perception_progress: f32,
    /// Weight of the body-rate penalty `‖ω‖²` per step (default: 0.0005).
    pub body_rate: f32,
    /// Penalty for a crash (default: 5.0).
    pub crash: f32,
    /// Bonus for passing a gate (default: 1.0).
    pub gate: f32,
}

impl Default for RewardConfig {
    fn default() -> Self {
        Self {
            progress_mode: ProgressMode::CenterLine,
            progress: 1.0,
            perception: 0.005,
            perception_velocity: 1.0,
            perception_progress: 0.0,
            body_rate: 0.0005,
            crash: 5.0,
            gate: 1.0,
        }
    }
}

/// The reward of one step (or an episode's sum), term by term; the reward
/// is `total()`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RewardTerms {
    /// Weighted progress.
    pub progress: f32,
    /// Weighted perception-aware term.
    pub perception: f32,
    /// Weighted body-rate penalty (≤ 0).
    pub body_rate: f32,
    /// Crash penalty (≤ 0).
    pub crash: f32,
    /// Gate bonus.
    pub gate: f32,
}

impl RewardTerms {
    /// Sum of the terms.
    pub fn total(&self) -> f32 {
        self.progress + self.perception + self.body_rate + self.crash + self.gate
    }

    fn add(&mut self, o: &Self) {
        self.progress += o.progress;
        self.perception += o.perception;
        self.body_rate += o.body_rate;
        self.crash += o.crash;
        self.gate += o.gate;
    }
}

/// Disturbances of the observations (the paper's robustness experiments).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Disturbances {
    /// Std of the Gaussian noise added to every sensed component of the
    /// student state, all but `prev_action` (default: 0; the paper tests
    /// 0.04–0.28).
    pub state_noise_std: f32,
    /// Rate at which the position the teacher observes drifts from the truth
    /// (m/s), in a random direction drawn per episode (default: 0).
    pub position_drift_m_s: f32,
}

/// How episodes start.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InitConfig {
    /// Uniform jitter of the start position per axis (m) (default: 0.1).
    pub jitter_m: f32,
    /// Probability of starting instead at a random point on a random
    /// gate-to-gate segment, hovering and facing the next gate (training
    /// curriculum; default: 0).
    pub along_track_prob: f32,
    /// Probability of starting instead just after a random gate (0.3–1.5 m
    /// past it, on its traversal axis), flying on through it at 0–4 m/s,
    /// with the next gate as the target (training curriculum for tracks
    /// whose hard part is what follows a gate, like Split-S; default: 0).
    pub after_gate_prob: f32,
}

impl Default for InitConfig {
    fn default() -> Self {
        Self {
            jitter_m: 0.1,
            along_track_prob: 0.0,
            after_gate_prob: 0.0,
        }
    }
}

/// Everything that defines a [`RaceVecEnv`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnvConfig {
    /// The track (default: `circle`).
    pub track: Track,
    /// The airframe (default: agile_flight).
    pub airframe: QuadParams,
    /// The camera for the perception-aware reward and rendering.
    pub camera: CameraConfig,
    /// Reward weights.
    pub reward: RewardConfig,
    /// Start distribution.
    pub init: InitConfig,
    /// Observation disturbances.
    pub disturbances: Disturbances,
    /// Control period (s) (default: 0.02, 50 Hz).
    pub dt_s: f64,
    /// Episode time limit (s); reaching it truncates (default: 20).
    pub max_episode_s: f64,
    /// Crossing a target gate's plane this far outside its frame counts as
    /// a miss (m); farther crossings are ignored (default: 4.0; with 1.5 m, PPO learned to overshoot a gate beside it and then hover, stuck behind it).
    pub miss_margin_m: f32,
    /// Clearance (m) added to the drone's radius when checking gate-frame
    /// collisions (default: 0). A teacher trained with a margin > 0 learns
    /// to pass the gates with that much room to spare, which a student
    /// imitating it under disturbances needs; evaluation keeps 0.
    pub collision_margin_m: f32,
    /// Observation written through [`VecEnv`] (default: teacher).
    pub obs_kind: ObsKind,
    /// The path [`ProgressMode::Reference`] measures progress along (m,
    /// world frame, from the start through every gate in order); empty
    /// otherwise (default).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub reference_path_m: Vec<[f32; 3]>,
}

impl Default for EnvConfig {
    fn default() -> Self {
        Self {
            track: Track::circle(),
            airframe: QuadParams::agile_flight(),
            camera: CameraConfig::default(),
            reward: RewardConfig::default(),
            init: InitConfig::default(),
            disturbances: Disturbances::default(),
            dt_s: 0.02,
            max_episode_s: 20.0,
            miss_margin_m: 4.0,
            collision_margin_m: 0.0,
            obs_kind: ObsKind::Teacher,
            reference_path_m: Vec::new(),
        }
    }
}

impl EnvConfig {
    /// The default configuration on `track`.
    pub fn for_track(track: Track) -> Self {
        Self {
            track,
            ..Default::default()
        }
    }

    /// Checks the track, airframe, camera and the numbers.
    pub fn validate(&self) -> Result<()> {
        self.track.validate()?;
        self.airframe.validate()?;
        self.camera.validate()?;
        let bad = |field: &str, reason: String| {
            Err(RaceError::InvalidConfig {
                field: field.into(),
                reason,
            })
        };
        if !(self.dt_s.is_finite() && self.dt_s > 0.0) {
            return bad("dt_s", format!("must be positive, got {}", self.dt_s));
        }
        if !(self.max_episode_s.is_finite() && self.max_episode_s > self.dt_s) {
            return bad(
                "max_episode_s",
                format!("must exceed dt_s, got {}", self.max_episode_s),
            );
        }
        let r = &self.reward;
        if [r.progress, r.perception, r.body_rate, r.crash, r.gate]
            .iter()
            .any(|v| !v.is_finite())
        {
            return bad("reward", "weights must be finite".into());
        }
        if !(r.perception_velocity.is_finite() && r.perception_velocity >= 0.0) {
            return bad(
                "reward.perception_velocity",
                format!("must be finite and >= 0, got {}", r.perception_velocity),
            );
        }
        if !(0.0..=1.0).contains(&r.perception_progress) {
            return bad(
                "reward.perception_progress",
                format!("must be in [0, 1], got {}", r.perception_progress),
            );
        }
        let d = &self.disturbances;
        if !(d.state_noise_std.is_finite()
            && d.state_noise_std >= 0.0
            && d.position_drift_m_s.is_finite()
            && d.position_drift_m_s >= 0.0)
        {
            return bad(
                "disturbances",
                format!("must be finite and >= 0, got {d:?}"),
            );
        }
        if !(self.init.jitter_m.is_finite()
            && self.init.jitter_m >= 0.0
            && (0.0..=1.0).contains(&self.init.along_track_prob)
            && (0.0..=1.0).contains(&self.init.after_gate_prob)
            && self.init.along_track_prob + self.init.after_gate_prob <= 1.0)
        {
            return bad(
                "init",
                format!(
                    "jitter_m >= 0, along_track_prob and after_gate_prob in [0, 1] with a sum <= 1, got {:?}",
                    self.init
                ),
            );
        }
        if self.reward.progress_mode == ProgressMode::Reference
            && (self.reference_path_m.len() < 2
                || self
                    .reference_path_m
                    .iter()
                    .flatten()
                    .any(|v| !v.is_finite()))
        {
            return bad(
                "reference_path_m",
                format!(
                    "progress_mode = reference needs a path of at least 2 finite points, got {} points",
                    self.reference_path_m.len()
                ),
            );
        }
        if !(self.miss_margin_m.is_finite() && self.miss_margin_m >= 0.0) {
            return bad(
                "miss_margin_m",
                format!("must be >= 0, got {}", self.miss_margin_m),
            );
        }
        let narrowest = self
            .track
            .gates
            .iter()
            .map(|g| 0.5 * g.opening_m)
            .fold(f32::INFINITY, f32::min);
        if !(self.collision_margin_m.is_finite()
            && self.collision_margin_m >= 0.0
            && DRONE_RADIUS_M + self.collision_margin_m < narrowest)
        {
            return bad(
                "collision_margin_m",
                format!(
                    "must be >= 0 and leave room in the narrowest gate (half opening {narrowest} m, drone radius {DRONE_RADIUS_M} m), got {}",
                    self.collision_margin_m
                ),
            );
        }
        Ok(())
    }
}

/// Maps normalised actions to commands and back.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ActionMapping {
    /// Collective thrust range (m/s²).
    pub thrust_range_m_s2: (f32, f32),
    /// Body-rate limits (rad/s).
    pub rate_limits_rad_s: [f32; 3],
}

impl ActionMapping {
    /// The mapping for an airframe model.
    pub fn new(model: &QuadModel) -> Self {
        let (lo, hi) = model.collective_thrust_range_m_s2();
        let r = model.params().body_rate_max_rad_s;
        Self {
            thrust_range_m_s2: (lo as f32, hi as f32),
            rate_limits_rad_s: [r[0] as f32, r[1] as f32, r[2] as f32],
        }
    }

    /// Command for a normalised action (clamped to [−1, 1]).
    pub fn to_command(&self, a: &[f32]) -> Command {
        let c = |x: f32| x.clamp(-1.0, 1.0);
        let (lo, hi) = self.thrust_range_m_s2;
        Command::CollectiveThrustBodyRates {
            thrust_m_s2: lo + 0.5 * (c(a[0]) + 1.0) * (hi - lo),
            body_rates_rad_s: [
                c(a[1]) * self.rate_limits_rad_s[0],
                c(a[2]) * self.rate_limits_rad_s[1],
                c(a[3]) * self.rate_limits_rad_s[2],
            ],
        }
    }

    /// Normalised action for a thrust and body rates (clamped to [−1, 1]).
    pub fn to_action(&self, thrust_m_s2: f32, rates_rad_s: [f32; 3]) -> [f32; 4] {
        let (lo, hi) = self.thrust_range_m_s2;
        let t = (2.0 * (thrust_m_s2 - lo) / (hi - lo) - 1.0).clamp(-1.0, 1.0);
        let r = |k: usize| (rates_rad_s[k] / self.rate_limits_rad_s[k]).clamp(-1.0, 1.0);
        [t, r(0), r(1), r(2)]
    }
}

/// Why an episode ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum EpisodeEnd {
    /// All laps flown.
    Finished,
    /// Touched a gate frame (index of the gate).
    GateCollision(usize),
    /// Touched the floor.
    Floor,
    /// Left the world box (walls or ceiling).
    OutOfBounds,
    /// Crossed the target gate's plane outside its frame.
    MissedGate,
    /// Flew through the target gate against its direction.
    WrongDirection,
    /// The physics produced a non-finite state.
    Numerical,
    /// The time limit was reached (truncation, not termination).
    TimeLimit,
}

impl EpisodeEnd {
    /// Whether this end is a crash (a failure that terminates).
    pub fn is_crash(&self) -> bool {
        !matches!(self, EpisodeEnd::Finished | EpisodeEnd::TimeLimit)
    }

    /// A short name for reports.
    pub fn reason(&self) -> String {
        match self {
            EpisodeEnd::Finished => "finished".into(),
            EpisodeEnd::GateCollision(g) => format!("collision with gate {g}"),
            EpisodeEnd::Floor => "floor".into(),
            EpisodeEnd::OutOfBounds => "out of bounds".into(),
            EpisodeEnd::MissedGate => "missed gate".into(),
            EpisodeEnd::WrongDirection => "wrong direction".into(),
            EpisodeEnd::Numerical => "numerical".into(),
            EpisodeEnd::TimeLimit => "time limit".into(),
        }
    }
}

/// Statistics of one finished episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeStats {
    /// The env it ran in.
    pub env: usize,
    /// How it ended.
    pub end: EpisodeEnd,
    /// Undiscounted return.
    pub ret: f32,
    /// Return term by term.
    pub terms: RewardTerms,
    /// Control steps.
    pub length: u32,
    /// Duration (s).
    pub time_s: f64,
    /// Gates passed (over all laps).
    pub gates_passed: usize,
    /// Index of the target gate when it ended.
    pub target_gate: usize,
    /// Time at which each lap was completed, from the episode start (s).
    pub lap_times_s: Vec<f64>,
    /// Fraction of steps with the target gate's centre inside the image.
    pub gate_in_view_fraction: f32,
    /// Where the drone was when the episode ended (m).
    pub final_position_m: [f32; 3],
    /// The closest pass: over the gates passed, the smallest room left
    /// between the drone (radius 0.15 m) and the opening's nearest edge
    /// where it crossed the gate's plane (m); `None` before the first gate.
    #[serde(default)]
    pub min_gate_clearance_m: Option<f32>,
}

/// The buffers [`RaceVecEnv`]'s [`VecEnv::step`] writes: the generic
/// [`learn_core::StepBuffers`] with racing episodes. This crate's env sets
/// `terminated` on a crash or a finish and `truncated` at the time limit,
/// never both.
pub type StepBuffers = learn_core::StepBuffers<EpisodeStats>;

/// The columns [`EpisodeStats`] summarises a batch into (training logs).
const SUMMARY_COLUMNS: [&str; 10] = [
    "success_rate",
    "lap_time_s",
    "finished",
    "gate_collision",
    "floor",
    "out_of_bounds",
    "missed_gate",
    "wrong_direction",
    "time_limit",
    "numerical",
];

impl learn_core::Episode for EpisodeStats {
    fn env(&self) -> usize {
        self.env
    }

    fn ret(&self) -> f32 {
        self.ret
    }

    fn length(&self) -> u32 {
        self.length
    }

    fn summary_columns() -> &'static [&'static str] {
        &SUMMARY_COLUMNS
    }

    /// Success rate (episodes that flew every lap), their mean first-lap
    /// time (s; NaN if none: with starts spread along the track these
    /// include partial laps, the evaluation protocol's do not), and how the
    /// episodes ended (counts).
    fn summarize(episodes: &[Self]) -> Vec<f64> {
        let done: Vec<&Self> = episodes
            .iter()
            .filter(|e| e.end == EpisodeEnd::Finished)
            .collect();
        let success = if episodes.is_empty() {
            0.0
        } else {
            done.len() as f64 / episodes.len() as f64
        };
        let lap = if done.is_empty() {
            f64::NAN
        } else {
            done.iter()
                .map(|e| e.lap_times_s.first().copied().unwrap_or(e.time_s))
                .sum::<f64>()
                / done.len() as f64
        };
        let mut ends = [0.0; 8];
        for e in episodes {
            let k = match e.end {
                EpisodeEnd::Finished => 0,
                EpisodeEnd::GateCollision(_) => 1,
                EpisodeEnd::Floor => 2,
                EpisodeEnd::OutOfBounds => 3,
                EpisodeEnd::MissedGate => 4,
                EpisodeEnd::WrongDirection => 5,
                EpisodeEnd::TimeLimit => 6,
                EpisodeEnd::Numerical => 7,
            };
            ends[k] += 1.0;
        }
        let mut v = vec![success, lap];
        v.extend(ends);
        v
    }
}

/// State of one env.
#[derive(Clone, Debug)]
struct Env {
    quad: QuadState,
    rng: SmallRng,
    time_s: f64,
    steps: u32,
    /// Gates passed in this episode (the target is `passed % n_gates`).
    passed: usize,
    /// Projection of the position on the current centre-line segment.
    progress_s: f32,
    prev_pc: Option<Vec2>,
    prev_action: [f32; 4],
    drift: Vec3,
    drift_dir: Vec3,
    specific_force: Vec3,
    ret: f32,
    terms: RewardTerms,
    in_view_steps: u32,
    lap_times: Vec<f64>,
    /// Smallest clearance of the gates passed so far (m).
    min_clearance: f32,
}

/// Shared, immutable data of all envs.
#[derive(Debug)]
struct Shared {
    cfg: EnvConfig,
    model: QuadModel,
    gates: Vec<Gate>,
    mapping: ActionMapping,
    noise: Normal<f32>,
    /// The reference path's points, their cumulative arc length, and the
    /// index of the point nearest each gate (non-decreasing), for
    /// [`ProgressMode::Reference`]; empty otherwise.
    reference: Vec<Vec3>,
    reference_s: Vec<f32>,
    reference_gate: Vec<usize>,
}

/// The points of a reference path, their cumulative arc length, and for
/// each gate the index of the path point nearest it, searched forward from
/// the previous gate's (so a path through every gate in order maps each
/// gate to its own passage).
fn reference_geometry(path: &[[f32; 3]], gates: &[Gate]) -> (Vec<Vec3>, Vec<f32>, Vec<usize>) {
    let pts: Vec<Vec3> = path.iter().map(|p| Vec3::from_array(*p)).collect();
    let mut cum = Vec::with_capacity(pts.len());
    let mut s = 0.0;
    for (k, p) in pts.iter().enumerate() {
        if k > 0 {
            s += (*p - pts[k - 1]).length();
        }
        cum.push(s);
    }
    let mut idx = Vec::with_capacity(gates.len());
    let mut from = 0;
    for g in gates {
        let c = g.position();
        let d = |k: usize| (pts[k] - c).length();
        // The first passage within a metre, at its closest point; a path
        // that crosses itself may come nearer the gate later in the lap.
        let k = match (from..pts.len()).find(|&k| d(k) < 1.0) {
            Some(mut k) => {
                while k + 1 < pts.len() && d(k + 1) < d(k) {
                    k += 1;
                }
                k
            }
            None => (from..pts.len())
                .min_by(|&a, &b| d(a).total_cmp(&d(b)))
                .unwrap_or(from),
        };
        idx.push(k);
        from = k;
    }
    (pts, cum, idx)
}

/// The racing environment, vectorised over `n` envs with rayon.
///
/// Each env owns a seeded RNG (seed `seed + env index`), so results are
/// identical whatever the number of threads.
#[derive(Debug)]
pub struct RaceVecEnv {
    shared: Arc<Shared>,
    envs: Vec<Env>,
}

/// Per-step outcome of one env (internal).
struct StepResult {
    reward: f32,
    end: Option<EpisodeEnd>,
}

impl Shared {
    fn n_gates(&self) -> usize {
        self.gates.len()
    }

    /// Segment for the centre-line progress: from the previous gate centre
    /// (the start for the very first gate) to the target gate centre.
    fn segment(&self, passed: usize) -> (Vec3, Vec3) {
        let n = self.n_gates();
        let target = self.gates[passed % n].position();
        let from = if passed == 0 {
            Vec3::from_array(self.cfg.track.start.position_m)
        } else {
            self.gates[(passed - 1) % n].position()
        };
        (from, target)
    }

    /// Projection of `p` on the current centre-line segment, capped at the
    /// target gate: flying past (over, beside) a gate without passing it
    /// earns no progress.
    fn progress_of(&self, passed: usize, p: Vec3) -> f32 {
        let (a, b) = self.segment(passed);
        if self.cfg.reward.progress_mode == ProgressMode::GateDistance {
            return -(p - b).length();
        }
        let n = self.n_gates();
        if self.cfg.reward.progress_mode == ProgressMode::Reference
            && (passed == 0 || !passed.is_multiple_of(n))
        {
            let i0 = if passed == 0 {
                0
            } else {
                self.reference_gate[(passed - 1) % n]
            };
            let i1 = self.reference_gate[passed % n];
            return self.reference_progress(i0, i1, p);
        }
        let len = (b - a).length();
        let d = (b - a).normalize_or_zero();
        (p - a).dot(d).min(len)
    }

    /// Arc length of the point of the reference path between points `i0`
    /// and `i1` nearest `p`, minus the distance to it: without the
    /// distance, a point beside the stretch's end (past the gate, beside
    /// it) projects onto the end and earns as much as passing the gate,
    /// and PPO learns to hover there.
    fn reference_progress(&self, i0: usize, i1: usize, p: Vec3) -> f32 {
        let (pts, cum) = (&self.reference, &self.reference_s);
        let mut best = (f32::INFINITY, cum[i0]);
        for k in i0..i1.max(i0 + 1).min(pts.len() - 1) {
            let (a, b) = (pts[k], pts[k + 1]);
            let ab = b - a;
            let len2 = ab.length_squared();
            let t = if len2 > 0.0 {
                ((p - a).dot(ab) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let d2 = (a + ab * t - p).length_squared();
            if d2 < best.0 {
                best = (d2, cum[k] + t * (cum[k + 1] - cum[k]));
            }
        }
        best.1 - best.0.sqrt()
    }

    fn body_pose(q: &QuadState) -> Pose {
        Pose::new(
            q.pos_world.as_vec3(),
            q.quat_world_from_body.as_quat().normalize(),
        )
    }

    fn reset_env(&self, e: &mut Env) {
        let cfg = &self.cfg;
        let n = self.n_gates();
        let j = cfg.init.jitter_m;
        let jitter = |rng: &mut SmallRng| {
            if j > 0.0 {
                rng.random_range(-j..=j)
            } else {
                0.0
            }
        };
        let mut passed = 0usize;
        let mut speed = 0.0f32;
        let u: f32 = if cfg.init.along_track_prob > 0.0 || cfg.init.after_gate_prob > 0.0 {
            e.rng.random()
        } else {
            1.0
        };
        let (pos, yaw) = if u < cfg.init.after_gate_prob && n > 1 {
            // Just through gate k−1, flying on, target gate k (k ≥ 1).
            passed = e.rng.random_range(1..n);
            let g = &self.gates[passed - 1];
            let pose = g.pose();
            let axis = pose.rotation * Vec3::X;
            let p = pose.position + axis * e.rng.random_range(0.3..1.5f32);
            speed = e.rng.random_range(0.0..4.0f32);
            (p, axis.y.atan2(axis.x))
        } else if u < cfg.init.after_gate_prob + cfg.init.along_track_prob {
            // Hover somewhere on a random segment, facing its target gate.
            passed = e.rng.random_range(0..n);
            let (a, b) = self.segment(passed);
            let f = e.rng.random_range(0.1..0.7f32);
            let p = a.lerp(b, f);
            let d = b - p;
            (p, d.y.atan2(d.x))
        } else {
            let s = cfg.track.start;
            (Vec3::from_array(s.position_m), s.yaw_deg.to_radians())
        };
        let mut p = pos + Vec3::new(jitter(&mut e.rng), jitter(&mut e.rng), jitter(&mut e.rng));
        // Never start touching a frame, the floor or a wall.
        if !cfg.track.world_box.contains(p, DRONE_RADIUS_M)
            || self
                .gates
                .iter()
                .any(|g| touches_frame(g, p, DRONE_RADIUS_M + cfg.collision_margin_m))
        {
            p = pos;
        }
        e.quad = self.model.hover_state(p.as_dvec3(), yaw as f64);
        if speed > 0.0 {
            let axis = Vec3::new(yaw.cos(), yaw.sin(), 0.0);
            e.quad.vel_world = (axis * speed).as_dvec3();
        }
        e.time_s = 0.0;
        e.steps = 0;
        e.passed = passed;
        e.progress_s = self.progress_of(passed, p);
        e.prev_pc = None;
        e.prev_action = self
            .mapping
            .to_action(quad_dynamics::GRAVITY_M_S2 as f32, [0.0; 3]);
        e.drift = Vec3::ZERO;
        let dir = Vec3::new(
            e.rng.random_range(-1.0..1.0),
            e.rng.random_range(-1.0..1.0),
            e.rng.random_range(-1.0..1.0),
        );
        e.drift_dir = dir.normalize_or(Vec3::X);
        e.specific_force = Vec3::new(0.0, 0.0, quad_dynamics::GRAVITY_M_S2 as f32);
        e.ret = 0.0;
        e.terms = RewardTerms::default();
        e.in_view_steps = 0;
        e.lap_times.clear();
        e.min_clearance = f32::INFINITY;
    }

    fn step_env(&self, e: &mut Env, action: &[f32]) -> StepResult {
        let cfg = &self.cfg;
        let n = self.n_gates();
        let cmd = self.mapping.to_command(action);
        let p0 = e.quad.pos_world.as_vec3();
        let mut terms = RewardTerms::default();
        let mut end = None;
        match self.model.step(&mut e.quad, &cmd, cfg.dt_s) {
            Ok(out) => e.specific_force = out.specific_force_body_m_s2.as_vec3(),
            Err(_) => end = Some(EpisodeEnd::Numerical),
        }
        e.time_s += cfg.dt_s;
        e.steps += 1;
        e.prev_action.copy_from_slice(&action[..4]);
        for a in &mut e.prev_action {
            *a = a.clamp(-1.0, 1.0);
        }
        e.drift += e.drift_dir * (cfg.disturbances.position_drift_m_s * cfg.dt_s as f32);
        let p1 = e.quad.pos_world.as_vec3();

        if end.is_none() {
            let j = judge_segment(
                &cfg.track,
                &self.gates,
                e.passed,
                p0,
                p1,
                cfg.miss_margin_m,
                cfg.collision_margin_m,
            );
            if j.passed_gate {
                if let Some(c) = j.clearance_m {
                    e.min_clearance = e.min_clearance.min(c);
                }
                e.passed += 1;
                terms.gate = cfg.reward.gate;
                if j.lap_completed {
                    e.lap_times.push(e.time_s);
                }
                // Progress restarts on the new segment.
                e.progress_s = self.progress_of(e.passed, p1);
                e.prev_pc = None;
            }
            end = j.end;
        }
        if end.is_none() {
            let s = self.progress_of(e.passed, p1);
            terms.progress = cfg.reward.progress * (s - e.progress_s);
            e.progress_s = s;
        }
        // Perception-aware term on the target gate's centre.
        if end.is_none() {
            let target = &self.gates[e.passed % n];
            let proj = cfg
                .camera
                .project(&Self::body_pose(&e.quad), target.position());
            if proj.in_frame {
                e.in_view_steps += 1;
            }
            let beta = cfg.reward.perception_progress;
            if beta > 0.0 && terms.progress > 0.0 {
                let centred = if proj.in_front {
                    (-proj.normalized.length()).exp()
                } else {
                    0.0
                };
                terms.progress *= 1.0 - beta + beta * centred;
            }
            if proj.in_front {
                let pc = proj.normalized;
                let vel = e
                    .prev_pc
                    .map_or(Vec2::ZERO, |prev| (pc - prev) / cfg.dt_s as f32);
                if cfg.reward.perception != 0.0 {
                    terms.perception = cfg.reward.perception
                        * (-pc.length() - cfg.reward.perception_velocity * vel.length()).exp();
                }
                e.prev_pc = Some(pc);
            } else {
                e.prev_pc = None;
            }
            let w = e.quad.body_rates_rad_s.as_vec3();
            terms.body_rate = -cfg.reward.body_rate * w.length_squared();
        }
        if end.is_some_and(|x| x.is_crash()) {
            terms.crash = -cfg.reward.crash;
        }
        if end.is_none() && e.time_s >= cfg.max_episode_s - 1e-9 {
            end = Some(EpisodeEnd::TimeLimit);
        }
        let reward = terms.total();
        e.ret += reward;
        e.terms.add(&terms);
        StepResult { reward, end }
    }

    fn write_teacher_obs(&self, e: &Env, out: &mut [f32]) {
        let n = self.n_gates();
        let q = &e.quad;
        let r = Mat3::from_quat(q.quat_world_from_body.as_quat());
        // Row-major rotation matrix.
        let rt = r.transpose().to_cols_array();
        out[0..9].copy_from_slice(&rt);
        out[9..12].copy_from_slice(&q.vel_world.as_vec3().to_array());
        out[12..15].copy_from_slice(&q.body_rates_rad_s.as_vec3().to_array());
        let p_est = q.pos_world.as_vec3() + e.drift;
        let target = e.passed % n;
        let c0 = self.gates[target].opening_corners();
        let c1 = self.gates[(target + 1) % n].opening_corners();
        // Gate vectors in the body frame: the same situation relative to the
        // drone looks the same anywhere on the track.
        let body_from_world = r.transpose();
        for k in 0..4 {
            out[15 + 3 * k..18 + 3 * k]
                .copy_from_slice(&(body_from_world * (c0[k] - p_est)).to_array());
            out[27 + 3 * k..30 + 3 * k]
                .copy_from_slice(&(body_from_world * (c1[k] - c0[k])).to_array());
        }
        out[39..43].copy_from_slice(&e.prev_action);
    }

    fn write_student_state(&self, e: &mut Env, out: &mut [f32]) {
        let q = &e.quad;
        let r = Mat3::from_quat(q.quat_world_from_body.as_quat());
        out[0..9].copy_from_slice(&r.transpose().to_cols_array());
        out[9..12].copy_from_slice(&q.vel_world.as_vec3().to_array());
        out[12..15].copy_from_slice(&q.body_rates_rad_s.as_vec3().to_array());
        out[15..18].copy_from_slice(&e.specific_force.to_array());
        out[18..22].copy_from_slice(&e.prev_action);
        if self.cfg.disturbances.state_noise_std > 0.0 {
            for v in out[..18].iter_mut() {
                *v += self.noise.sample(&mut e.rng);
            }
        }
    }

    fn write_obs(&self, e: &mut Env, out: &mut [f32]) {
        match self.cfg.obs_kind {
            ObsKind::Teacher => self.write_teacher_obs(e, out),
            ObsKind::StudentState => self.write_student_state(e, out),
        }
    }

    fn stats(&self, env: usize, e: &Env, end: EpisodeEnd) -> EpisodeStats {
        EpisodeStats {
            env,
            end,
            ret: e.ret,
            terms: e.terms,
            length: e.steps,
            time_s: e.time_s,
            gates_passed: e.passed,
            target_gate: e.passed % self.n_gates(),
            lap_times_s: e.lap_times.clone(),
            gate_in_view_fraction: e.in_view_steps as f32 / e.steps.max(1) as f32,
            final_position_m: e.quad.pos_world.as_vec3().to_array(),
            min_gate_clearance_m: e.min_clearance.is_finite().then_some(e.min_clearance),
        }
    }
}

/// Envs handed to one rayon task.
const MIN_CHUNK: usize = 16;

impl RaceVecEnv {
    /// `n` envs with configuration `cfg`; env `i` is seeded with `seed + i`.
    pub fn new(cfg: EnvConfig, n: usize, seed: u64) -> Result<Self> {
        cfg.validate()?;
        if n == 0 {
            return Err(RaceError::InvalidConfig {
                field: "n_envs".into(),
                reason: "need at least one env".into(),
            });
        }
        let model = QuadModel::new(cfg.airframe.clone())?;
        let mapping = ActionMapping::new(&model);
        let gates = cfg.track.gates.clone();
        let noise = Normal::new(0.0, cfg.disturbances.state_noise_std.max(0.0)).map_err(|e| {
            RaceError::InvalidConfig {
                field: "disturbances.state_noise_std".into(),
                reason: e.to_string(),
            }
        })?;
        let (reference, reference_s, reference_gate) =
            if cfg.reward.progress_mode == ProgressMode::Reference {
                reference_geometry(&cfg.reference_path_m, &gates)
            } else {
                (Vec::new(), Vec::new(), Vec::new())
            };
        let shared = Arc::new(Shared {
            cfg,
            model,
            gates,
            mapping,
            noise,
            reference,
            reference_s,
            reference_gate,
        });
        let envs = (0..n)
            .map(|i| {
                let mut e = Env {
                    quad: shared.model.hover_state(DVec3::ZERO, 0.0),
                    rng: SmallRng::seed_from_u64(seed.wrapping_add(i as u64)),
                    time_s: 0.0,
                    steps: 0,
                    passed: 0,
                    progress_s: 0.0,
                    prev_pc: None,
                    prev_action: [0.0; 4],
                    drift: Vec3::ZERO,
                    drift_dir: Vec3::X,
                    specific_force: Vec3::ZERO,
                    ret: 0.0,
                    terms: RewardTerms::default(),
                    in_view_steps: 0,
                    lap_times: Vec::new(),
                    min_clearance: f32::INFINITY,
                };
                shared.reset_env(&mut e);
                e
            })
            .collect();
        Ok(Self { shared, envs })
    }

    /// The configuration.
    pub fn config(&self) -> &EnvConfig {
        &self.shared.cfg
    }

    /// The action mapping of the airframe.
    pub fn action_mapping(&self) -> ActionMapping {
        self.shared.mapping
    }

    /// The airframe model.
    pub fn model(&self) -> &QuadModel {
        &self.shared.model
    }

    /// The true simulator state of env `i`.
    pub fn state(&self, i: usize) -> &QuadState {
        &self.envs[i].quad
    }

    /// Index of env `i`'s target gate.
    pub fn target_gate(&self, i: usize) -> usize {
        self.envs[i].passed % self.shared.n_gates()
    }

    /// Gates env `i` has passed in its current episode.
    pub fn gates_passed(&self, i: usize) -> usize {
        self.envs[i].passed
    }

    /// Time since env `i`'s episode started (s).
    pub fn episode_time_s(&self, i: usize) -> f64 {
        self.envs[i].time_s
    }

    /// Every env's ground truth for scripted controllers (state, target
    /// gate, gates passed, episode time).
    pub fn privileged(&self) -> Vec<crate::policy::Privileged> {
        (0..self.envs.len())
            .map(|i| crate::policy::Privileged {
                state: *self.state(i),
                target_gate: self.target_gate(i),
                gates_passed: self.gates_passed(i),
                time_s: self.episode_time_s(i),
            })
            .collect()
    }

    /// Body poses of all envs, for the renderer.
    pub fn body_poses(&self) -> Vec<Pose> {
        self.envs
            .iter()
            .map(|e| Shared::body_pose(&e.quad))
            .collect()
    }

    /// Sets env `i`'s state (for scripted tests and custom starts). The
    /// episode continues with the same target gate; progress restarts from
    /// the new position.
    pub fn set_state(&mut self, i: usize, state: QuadState) -> Result<()> {
        if let Some(field) = state.first_non_finite() {
            return Err(RaceError::InvalidConfig {
                field: format!("state of env {i}"),
                reason: format!("`{field}` is not finite"),
            });
        }
        let e = &mut self.envs[i];
        e.quad = state;
        e.progress_s = self.shared.progress_of(e.passed, state.pos_world.as_vec3());
        e.prev_pc = None;
        Ok(())
    }

    /// Writes every env's teacher observation (`[n × TEACHER_OBS_DIM]`).
    pub fn write_teacher_obs(&self, out: &mut [f32]) -> Result<()> {
        check_len("teacher_obs", out.len(), self.envs.len() * TEACHER_OBS_DIM)?;
        for (e, o) in self.envs.iter().zip(out.chunks_exact_mut(TEACHER_OBS_DIM)) {
            self.shared.write_teacher_obs(e, o);
        }
        Ok(())
    }

    /// Writes every env's student state (`[n × STUDENT_STATE_DIM]`),
    /// including the configured noise (which advances the envs' RNGs).
    pub fn write_student_state(&mut self, out: &mut [f32]) -> Result<()> {
        check_len(
            "student_state",
            out.len(),
            self.envs.len() * STUDENT_STATE_DIM,
        )?;
        let shared = &self.shared;
        for (e, o) in self
            .envs
            .iter_mut()
            .zip(out.chunks_exact_mut(STUDENT_STATE_DIM))
        {
            shared.write_student_state(e, o);
        }
        Ok(())
    }

    /// Resets env `i` to a new episode (without reporting statistics).
    pub fn reset_env(&mut self, i: usize) {
        let shared = &self.shared;
        shared.reset_env(&mut self.envs[i]);
    }

    /// Checks an action buffer: length and finiteness; the error names the
    /// first bad env.
    pub fn check_actions(&self, actions: &[f32]) -> Result<()> {
        check_len("actions", actions.len(), self.envs.len() * ACTION_DIM)?;
        if let Some(k) = actions.iter().position(|a| !a.is_finite()) {
            return Err(RaceError::NonFiniteAction {
                env: k / ACTION_DIM,
                component: k % ACTION_DIM,
                value: actions[k],
            });
        }
        Ok(())
    }

    /// Steps every env without resetting finished ones; returns each env's
    /// end, if it ended. Used by the evaluation, where each env runs one
    /// episode. Envs in `done` are not stepped.
    pub fn step_no_reset(
        &mut self,
        actions: &[f32],
        done: &[bool],
        rewards: &mut [f32],
    ) -> Result<Vec<Option<EpisodeStats>>> {
        self.check_actions(actions)?;
        check_len("done", done.len(), self.envs.len())?;
        check_len("rewards", rewards.len(), self.envs.len())?;
        let shared = &self.shared;
        Ok(self
            .envs
            .par_iter_mut()
            .zip(actions.par_chunks_exact(ACTION_DIM))
            .zip(rewards.par_iter_mut())
            .zip(done.par_iter())
            .with_min_len(MIN_CHUNK)
            .enumerate()
            .map(|(i, (((e, a), r), &d))| {
                if d {
                    *r = 0.0;
                    return None;
                }
                let res = shared.step_env(e, a);
                *r = res.reward;
                res.end.map(|end| shared.stats(i, e, end))
            })
            .collect())
    }
}

fn check_len(what: &'static str, got: usize, expected: usize) -> Result<()> {
    if got != expected {
        Err(RaceError::BufferLength {
            what,
            expected,
            got,
        })
    } else {
        Ok(())
    }
}

/// The racing env as a generic [`VecEnv`]: observations unbounded
/// (teacher or student state, per [`EnvConfig::obs_kind`]), actions
/// normalised to [−1, 1] ([`ActionMapping`]).
impl VecEnv for RaceVecEnv {
    type Episode = EpisodeStats;
    type Error = RaceError;

    fn num_envs(&self) -> usize {
        self.envs.len()
    }

    fn observation_space(&self) -> BoxSpace {
        BoxSpace::unbounded(self.obs_dim())
    }

    fn action_space(&self) -> BoxSpace {
        BoxSpace::uniform(ACTION_DIM, -1.0, 1.0)
    }

    fn obs_dim(&self) -> usize {
        match self.shared.cfg.obs_kind {
            ObsKind::Teacher => TEACHER_OBS_DIM,
            ObsKind::StudentState => STUDENT_STATE_DIM,
        }
    }

    fn action_dim(&self) -> usize {
        ACTION_DIM
    }

    fn reset(&mut self, obs: &mut [f32]) -> Result<()> {
        let d = self.obs_dim();
        check_len("obs", obs.len(), self.envs.len() * d)?;
        let shared = &self.shared;
        self.envs
            .par_iter_mut()
            .zip(obs.par_chunks_exact_mut(d))
            .for_each(|(e, o)| {
                shared.reset_env(e);
                shared.write_obs(e, o);
            });
        Ok(())
    }

    fn step(&mut self, actions: &[f32], out: &mut StepBuffers) -> Result<()> {
        let n = self.envs.len();
        let d = self.obs_dim();
        self.check_actions(actions)?;
        check_len("obs", out.obs.len(), n * d)?;
        check_len("final_obs", out.final_obs.len(), n * d)?;
        check_len("rewards", out.rewards.len(), n)?;
        check_len("terminated", out.terminated.len(), n)?;
        check_len("truncated", out.truncated.len(), n)?;
        let shared = &self.shared;
        let finished: Vec<Option<EpisodeStats>> = self
            .envs
            .par_iter_mut()
            .zip(actions.par_chunks_exact(ACTION_DIM))
            .zip(out.obs.par_chunks_exact_mut(d))
            .zip(out.final_obs.par_chunks_exact_mut(d))
            .zip(out.rewards.par_iter_mut())
            .zip(
                out.terminated
                    .par_iter_mut()
                    .zip(out.truncated.par_iter_mut()),
            )
            .with_min_len(MIN_CHUNK)
            .enumerate()
            .map(|(i, (((((e, a), o), fo), r), (term, trunc)))| {
                let res = shared.step_env(e, a);
                *r = res.reward;
                *term = res.end.is_some_and(|x| x != EpisodeEnd::TimeLimit);
                *trunc = res.end == Some(EpisodeEnd::TimeLimit);
                let stats = res.end.map(|end| {
                    shared.write_obs(e, fo);
                    let s = shared.stats(i, e, end);
                    shared.reset_env(e);
                    s
                });
                shared.write_obs(e, o);
                stats
            })
            .collect();
        out.episodes.clear();
        out.episodes.extend(finished.into_iter().flatten());
        Ok(())
    }
}

/// Teacher-observation helper: the slice named `name` of one observation.
pub fn teacher_slice<'a>(obs: &'a [f32], name: &str) -> Option<&'a [f32]> {
    TEACHER_LAYOUT
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, r)| &obs[r.clone()])
}

/// Student-state helper: the slice named `name` of one student state.
pub fn student_slice<'a>(state: &'a [f32], name: &str) -> Option<&'a [f32]> {
    STUDENT_LAYOUT
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, r)| &state[r.clone()])
}
