//! A non-learned baseline: a gate-to-gate path-following controller.
//!
//! The path is a polyline through, for each gate, a pre-gate waypoint
//! `lead` metres before it along its axis, its centre, and a post-gate
//! waypoint `lead` metres after it. A reference point moves along the path
//! at the cruise speed (slowing down before sharp corners), never more than
//! a short distance ahead of the drone's projection on the path; the
//! geometric position controller of `quad-dynamics` tracks it (position and
//! velocity feedback, velocity feed-forward) and outputs collective thrust
//! and body rates, which are normalised like any policy's action. It proves
//! the tracks are flyable and is the reference the learned teacher must
//! beat; it is deliberately cautious, not fast.

use glam::{DVec3, Vec3};
use quad_dynamics::{
    Command, PositionController, PositionControllerConfig, QuadModel, QuadParams, Reference,
};
use serde::{Deserialize, Serialize};

use crate::env::{ACTION_DIM, ActionMapping};
use crate::error::{RaceError, Result};
use crate::policy::{Policy, PolicyInput};
use crate::track::Track;

/// Settings of [`BaselinePolicy`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct BaselineConfig {
    /// Speed of the reference on straight segments (m/s) (default: 3.0).
    pub cruise_speed_m_s: f64,
    /// Lateral acceleration allowed in corners, which sets the corner speed
    /// `sqrt(a·r)` (m/s²) (default: 4.0).
    pub corner_accel_m_s2: f64,
    /// Distance of the pre- and post-gate waypoints from the gate (m)
    /// (default: 1.5).
    pub gate_lead_m: f64,
    /// How far the reference may run ahead of the drone along the path (m)
    /// (default: 0.6).
    pub max_lead_m: f64,
    /// Gains of the position controller.
    pub controller: PositionControllerConfig,
    /// Control period the policy is called at (s) (default: 0.02).
    pub control_dt_s: f64,
}

impl Default for BaselineConfig {
    fn default() -> Self {
        Self {
            cruise_speed_m_s: 3.0,
            corner_accel_m_s2: 4.0,
            gate_lead_m: 1.5,
            max_lead_m: 0.6,
            controller: PositionControllerConfig::default(),
            control_dt_s: 0.02,
        }
    }
}

/// The path-following baseline (see the module docs).
#[derive(Clone, Debug)]
pub struct BaselinePolicy {
    cfg: BaselineConfig,
    points: Vec<DVec3>,
    /// Cumulative length at each point.
    lengths: Vec<f64>,
    /// Speed limit at each point (from the turn angle there).
    speed: Vec<f64>,
    ctrl: PositionController,
    mapping: ActionMapping,
    /// Path parameter of each env's reference (m along the path).
    s: Vec<f64>,
}

impl BaselinePolicy {
    /// The baseline for `track` flown by `airframe`.
    pub fn new(track: &Track, airframe: &QuadParams, cfg: BaselineConfig) -> Result<Self> {
        track.validate()?;
        let model = QuadModel::new(airframe.clone())?;
        let mut points = vec![Vec3::from_array(track.start.position_m).as_dvec3()];
        for _ in 0..track.laps {
            for g in &track.gates {
                let pose = g.pose();
                let c = pose.position.as_dvec3();
                let x = (pose.rotation * Vec3::X).as_dvec3();
                points.extend([c - x * cfg.gate_lead_m, c, c + x * cfg.gate_lead_m]);
            }
        }
        let mut lengths = vec![0.0];
        for w in points.windows(2) {
            let l = lengths.last().copied().unwrap_or(0.0) + w[0].distance(w[1]);
            lengths.push(l);
        }
        // Corner speed from the turn angle θ between segments: a circle
        // through the corner with the lead distance as tangent length has
        // radius lead·tan((π − θ)/2).
        let mut speed = vec![cfg.cruise_speed_m_s; points.len()];
        for i in 1..points.len() - 1 {
            let a = (points[i] - points[i - 1]).normalize_or_zero();
            let b = (points[i + 1] - points[i]).normalize_or_zero();
            let turn = a.dot(b).clamp(-1.0, 1.0).acos();
            if turn > 1e-3 {
                let r = (0.5 * cfg.gate_lead_m) * ((std::f64::consts::PI - turn) / 2.0).tan();
                speed[i] = (cfg.corner_accel_m_s2 * r.max(0.05))
                    .sqrt()
                    .clamp(0.8, cfg.cruise_speed_m_s);
            }
        }
        if cfg.cruise_speed_m_s <= 0.0 || !cfg.cruise_speed_m_s.is_finite() {
            return Err(RaceError::InvalidConfig {
                field: "cruise_speed_m_s".into(),
                reason: "must be positive".into(),
            });
        }
        Ok(Self {
            cfg,
            points,
            lengths,
            speed,
            ctrl: PositionController::new(cfg.controller),
            mapping: ActionMapping::new(&model),
            s: Vec::new(),
        })
    }

    fn total(&self) -> f64 {
        self.lengths.last().copied().unwrap_or(0.0)
    }

    fn segment_at(&self, s: f64) -> usize {
        let i = self.lengths.partition_point(|&l| l <= s);
        i.saturating_sub(1).min(self.points.len() - 2)
    }

    /// Point and unit tangent at path parameter `s`.
    fn at(&self, s: f64) -> (DVec3, DVec3) {
        let s = s.clamp(0.0, self.total());
        let i = self.segment_at(s);
        let (a, b) = (self.points[i], self.points[i + 1]);
        let l = (self.lengths[i + 1] - self.lengths[i]).max(1e-9);
        let f = ((s - self.lengths[i]) / l).clamp(0.0, 1.0);
        (a.lerp(b, f), (b - a).normalize_or_zero())
    }

    /// Speed limit at `s`: the smaller of the limits of the next corners,
    /// reachable by braking at the corner acceleration.
    fn speed_at(&self, s: f64) -> f64 {
        let i = self.segment_at(s);
        let mut v = self.cfg.cruise_speed_m_s;
        for k in i + 1..self.points.len().min(i + 4) {
            let d = (self.lengths[k] - s).max(0.0);
            v = v
                .min((self.speed[k] * self.speed[k] + 2.0 * self.cfg.corner_accel_m_s2 * d).sqrt());
        }
        v
    }

    /// Projection of `p` on the path, searched from `s0` to `s0 + 3 m`.
    fn project(&self, p: DVec3, s0: f64) -> f64 {
        let mut best = (f64::INFINITY, s0);
        let end = (s0 + 3.0).min(self.total());
        let mut s = s0;
        while s <= end {
            let (q, _) = self.at(s);
            let d = q.distance_squared(p);
            if d < best.0 {
                best = (d, s);
            }
            s += 0.05;
        }
        best.1
    }

    /// The command for one drone, advancing its reference parameter.
    pub fn command(
        &self,
        s_ref: &mut f64,
        pos: DVec3,
        state: &quad_dynamics::QuadState,
        dt_s: f64,
    ) -> Command {
        let proj = self.project(pos, (*s_ref - self.cfg.max_lead_m).max(0.0));
        let v = self.speed_at(*s_ref);
        *s_ref = (*s_ref + v * dt_s)
            .min(proj + self.cfg.max_lead_m)
            .max(proj);
        // Past the end: keep going straight out of the last gate.
        let (p, t) = self.at(*s_ref);
        let overrun = (*s_ref + self.cfg.max_lead_m - self.total()).max(0.0);
        let reference = Reference {
            pos_world: p + t * overrun,
            vel_world: t * v,
            acc_world: DVec3::ZERO,
            yaw_rad: t.y.atan2(t.x),
        };
        self.ctrl.command(state, &reference)
    }
}

impl Policy for BaselinePolicy {
    fn name(&self) -> String {
        "baseline".into()
    }

    fn act(&mut self, input: &PolicyInput<'_>, actions: &mut [f32]) -> Result<()> {
        if actions.len() != input.n * ACTION_DIM || input.privileged.len() != input.n {
            return Err(RaceError::BufferLength {
                what: "actions",
                expected: input.n * ACTION_DIM,
                got: actions.len(),
            });
        }
        if self.s.len() != input.n {
            self.s = vec![0.0; input.n];
        }
        for (i, a) in actions.chunks_exact_mut(ACTION_DIM).enumerate() {
            let st = &input.privileged[i].state;
            let mut s = self.s[i];
            let cmd = self.command(&mut s, st.pos_world, st, self.cfg.control_dt_s);
            self.s[i] = s;
            let act = match cmd {
                Command::CollectiveThrustBodyRates {
                    thrust_m_s2,
                    body_rates_rad_s,
                } => self.mapping.to_action(thrust_m_s2, body_rates_rad_s),
                Command::RotorThrusts(_) => [0.0; 4],
            };
            a.copy_from_slice(&act);
        }
        Ok(())
    }

    fn reset(&mut self, env: usize) {
        if let Some(s) = self.s.get_mut(env) {
            *s = 0.0;
        }
    }
}
