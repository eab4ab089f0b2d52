//! The minimum-time lap of a track: problem set-up, the point-mass
//! relaxation and initial guess, the full quadrotor solve, frame keep-outs
//! checked between the nodes, and the validation replay through
//! `quad-dynamics` judged by `race-env`'s own rules.

use std::time::Instant;

use glam::{DQuat, DVec3};
use quad_dynamics::{Command, QuadModel, QuadParams, QuadState, StateVector};
use race_env::collision::frame_distance_m;
use race_env::{DRONE_RADIUS_M, EpisodeEnd, Track, judge_segment};
use serde::{Deserialize, Serialize};

use crate::error::{PlannerError, Result};
use crate::model::{PointMassModel, QuadrotorModel};
use crate::scp::{
    self, GateConstraint, KeepOut, ScpReport, ScpSettings, ShootingProblem, Trajectory,
};

/// How the quadrotor's initial guess is made from the point-mass solution.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Initialisation {
    /// Attitude from the point mass's thrust direction, heading along its
    /// velocity, its timing (default).
    #[default]
    VelocityHeading,
    /// Attitude from the thrust direction at the start's fixed heading, and
    /// every interval 15 % longer than the point mass's.
    FixedHeadingSlower,
}

/// Settings of the planner.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlannerConfig {
    /// Shooting intervals per metre of the gate-to-gate straight line
    /// (default: 1.5).
    pub intervals_per_m: f64,
    /// Fewest intervals in a segment (default: 8).
    pub min_segment_intervals: usize,
    /// Model the first-order motor lag (default: true; the env has it).
    pub motor_lag: bool,
    /// Bound the body rates by the airframe's command limits
    /// (default: true; the env clamps its commands to them).
    pub body_rate_limits: bool,
    /// Extra room kept beyond the drone radius to frames, the world box
    /// and the opening's edge (m) (default: 0.02).
    pub margin_m: f64,
    /// Smallest speed through a gate along its traversal direction (m/s)
    /// (default: 0.5).
    pub gate_min_speed_m_s: f64,
    /// Bounds on a segment's interval duration (s) (default: 0.005, 0.15).
    pub dt_bounds_s: (f64, f64),
    /// Frame keep-out refinement rounds before giving up (default: 8).
    pub max_keep_out_rounds: usize,
    /// The quadrotor's initial guess (default: velocity heading).
    pub initialisation: Initialisation,
    /// The sequential convex programme's settings.
    pub scp: ScpSettings,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self {
            intervals_per_m: 1.5,
            min_segment_intervals: 8,
            motor_lag: true,
            body_rate_limits: true,
            margin_m: 0.02,
            gate_min_speed_m_s: 0.5,
            dt_bounds_s: (0.005, 0.15),
            max_keep_out_rounds: 8,
            initialisation: Initialisation::VelocityHeading,
            scp: ScpSettings::default(),
        }
    }
}

impl PlannerConfig {
    /// Checks every setting; the error names the field.
    pub fn validate(&self) -> Result<()> {
        let bad = |field, reason: &str| {
            Err(PlannerError::InvalidConfig {
                field,
                reason: reason.into(),
            })
        };
        if !(self.intervals_per_m.is_finite()
            && self.intervals_per_m > 0.0
            && self.intervals_per_m <= 50.0)
        {
            return bad("intervals_per_m", "must be in (0, 50]");
        }
        if self.min_segment_intervals == 0 || self.min_segment_intervals > 1000 {
            return bad("min_segment_intervals", "must be in 1..=1000");
        }
        if !(self.margin_m.is_finite() && (0.0..1.0).contains(&self.margin_m)) {
            return bad("margin_m", "must be in [0, 1) m");
        }
        if !(self.gate_min_speed_m_s.is_finite() && self.gate_min_speed_m_s >= 0.0) {
            return bad("gate_min_speed_m_s", "must be finite and non-negative");
        }
        let (lo, hi) = self.dt_bounds_s;
        if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && hi > lo && hi <= 1.0) {
            return bad("dt_bounds_s", "must satisfy 0 < lo < hi <= 1 s");
        }
        if self.scp.max_iterations == 0 {
            return bad("scp.max_iterations", "must be at least 1");
        }
        if !(self.scp.defect_tol.is_finite() && self.scp.defect_tol > 0.0) {
            return bad("scp.defect_tol", "must be positive");
        }
        if !(self.scp.defect_weight.is_finite() && self.scp.defect_weight > 0.0) {
            return bad("scp.defect_weight", "must be positive");
        }
        Ok(())
    }
}

/// One sample of the planned flight.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// Time from the start (s).
    pub t_s: f64,
    /// Position (m).
    pub pos_m: [f64; 3],
    /// Velocity (m/s).
    pub vel_m_s: [f64; 3],
    /// Speed (m/s).
    pub speed_m_s: f64,
    /// Attitude world-from-body `[w, x, y, z]`.
    pub quat_wxyz: [f64; 4],
    /// Body rates (rad/s).
    pub body_rates_rad_s: [f64; 3],
    /// Rotor thrust commands of the interval (N).
    pub rotor_thrust_cmd_n: [f64; 4],
}

/// The replay of the planned controls, open loop, through
/// [`quad_dynamics::QuadModel::step`] with [`Command::RotorThrusts`],
/// judged segment by segment by [`race_env::judge_segment`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Validation {
    /// Largest distance between the replayed and the planned position (m).
    pub max_position_error_m: f64,
    /// Gates the replay passed by the env's rules.
    pub gates_passed: usize,
    /// How the replay ended by the env's rules (`finished` on success).
    pub end: String,
    /// Time of the judged segment that completed the lap (s), `None` if it
    /// did not finish.
    pub judged_lap_time_s: Option<f64>,
    /// Smallest distance between the drone's centre and any frame, minus
    /// the drone radius (m), over the replay.
    pub closest_frame_m: f64,
    /// Smallest room to an opening's edge at a crossing (m).
    pub min_gate_clearance_m: Option<f64>,
}

impl Validation {
    /// Whether the replay flew the whole lap with no crash.
    pub fn passed(&self) -> bool {
        self.end == "finished"
    }
}

/// A minimum-time lap and how it was found.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TimeOptimalPlan {
    /// The track's name.
    pub track: String,
    /// The airframe's name.
    pub airframe: String,
    /// Minimum lap time: from hover at the start to the last gate's plane (s).
    pub lap_time_s: f64,
    /// Highest speed of the lap (m/s).
    pub max_speed_m_s: f64,
    /// The point-mass relaxation's lap time (s): the lower bound.
    pub point_mass_bound_s: f64,
    /// `converged` when the quadrotor solve met its tolerances.
    pub solver_status: String,
    /// Sequential-convex iterations of the quadrotor solve (all keep-out
    /// rounds).
    pub iterations: usize,
    /// Clarabel interior-point iterations of the quadrotor solve.
    pub solver_iterations: u64,
    /// The point-mass solve.
    pub point_mass_report: ScpReport,
    /// The last quadrotor solve.
    pub report: ScpReport,
    /// Keep-out refinement rounds that added constraints.
    pub keep_out_rounds: usize,
    /// Keep-out half-spaces in the final problem.
    pub keep_outs: usize,
    /// Shooting intervals of each segment.
    pub segment_intervals: Vec<usize>,
    /// Wall time of the whole plan (s).
    pub wall_time_s: f64,
    /// The settings used.
    pub config: PlannerConfig,
    /// The validation replay.
    pub validation: Validation,
    /// The flight sampled at the integrator's sub-steps.
    pub samples: Vec<Sample>,
    /// The optimal nodes, inputs and interval durations.
    pub trajectory: Trajectory,
}

/// The shooting problem of a track (either model: `x_start` is set by the
/// caller).
fn problem_of(track: &Track, cfg: &PlannerConfig) -> Result<(ShootingProblem, Vec<DVec3>)> {
    let r = DRONE_RADIUS_M as f64 + cfg.margin_m;
    let specs = track.gates.as_slice();
    let mut gates = Vec::new();
    let mut points = vec![DVec3::from_array(track.start.position_m.map(f64::from))];
    for lap in 0..track.laps as usize {
        for (i, g) in specs.iter().enumerate() {
            let half = 0.5 * g.opening_m as f64 - r;
            if half <= 0.0 {
                return Err(PlannerError::UnreachableGate {
                    track: track.name.clone(),
                    gate: i,
                    reason: format!(
                        "its opening of {} m leaves no room for the drone's {:.2} m diameter and the {:.2} m margin",
                        g.opening_m,
                        2.0 * DRONE_RADIUS_M,
                        cfg.margin_m
                    ),
                });
            }
            let pose = g.pose();
            let rot = pose.rotation.as_dquat();
            let c = pose.position.as_dvec3();
            if lap == 0 && !track.world_box.contains(g.position(), r as f32) {
                return Err(PlannerError::UnreachableGate {
                    track: track.name.clone(),
                    gate: i,
                    reason: "its centre is not inside the world box by the drone radius".into(),
                });
            }
            gates.push(GateConstraint {
                center_m: c.to_array(),
                normal: (rot * DVec3::X).to_array(),
                axis_y: (rot * DVec3::Y).to_array(),
                axis_z: (rot * DVec3::Z).to_array(),
                half_m: half,
                min_speed_m_s: cfg.gate_min_speed_m_s,
            });
            points.push(c);
        }
    }
    let segment_intervals = points
        .windows(2)
        .map(|w| {
            ((w[1] - w[0]).length() * cfg.intervals_per_m)
                .ceil()
                .max(cfg.min_segment_intervals as f64) as usize
        })
        .collect();
    let lo = DVec3::from_array(track.world_box.min_m.map(f64::from)) + r;
    let hi = DVec3::from_array(track.world_box.max_m.map(f64::from)) - r;
    if lo.cmpge(hi).any() {
        return Err(PlannerError::InfeasibleLimits {
            track: track.name.clone(),
            reason: format!(
                "the world box shrunk by the drone radius and the {:.2} m margin is empty",
                cfg.margin_m
            ),
        });
    }
    Ok((
        ShootingProblem {
            x_start: Vec::new(),
            segment_intervals,
            gates,
            pos_lo_m: lo.to_array(),
            pos_hi_m: hi.to_array(),
            dt_bounds_s: cfg.dt_bounds_s,
            keep_out: Vec::new(),
        },
        points,
    ))
}

/// Straight lines through the gate centres at `speed`, hovering thrust.
fn point_mass_guess(problem: &ShootingProblem, points: &[DVec3], speed: f64) -> Trajectory {
    let mut x = vec![problem.x_start.clone()];
    let mut u = Vec::new();
    let mut dt_s = Vec::new();
    for (j, &nj) in problem.segment_intervals.iter().enumerate() {
        let (a, b) = (points[j], points[j + 1]);
        let len = (b - a).length();
        let dir = (b - a) / len.max(1e-9);
        dt_s.push((len / (nj as f64 * speed)).clamp(problem.dt_bounds_s.0, problem.dt_bounds_s.1));
        for i in 1..=nj {
            let p = a + (b - a) * (i as f64 / nj as f64);
            let v = dir * speed;
            x.push(vec![p.x, p.y, p.z, v.x, v.y, v.z]);
            u.push(vec![0.0, 0.0, quad_dynamics::GRAVITY_M_S2]);
        }
    }
    Trajectory { x, u, dt_s }
}

/// The quadrotor's guess from the point-mass solution (differential
/// flatness: the body z axis along the thrust, a heading, rates from
/// consecutive attitudes, equal rotor thrusts).
fn quad_guess(
    quad: &QuadModel,
    problem: &ShootingProblem,
    pm: &Trajectory,
    start_yaw_rad: f64,
    init: Initialisation,
) -> Trajectory {
    let params = quad.params();
    let m = params.mass_kg;
    let (t_lo, t_hi) = quad.rotor_thrust_range_n();
    let seg_of = problem.segment_of();
    let n = seg_of.len();
    let time_scale = match init {
        Initialisation::VelocityHeading => 1.0,
        Initialisation::FixedHeadingSlower => 1.15,
    };
    let thrust_of = |k: usize| -> DVec3 {
        let u = &pm.u[k.min(n - 1)];
        DVec3::new(u[0], u[1], u[2]) / (time_scale * time_scale)
    };
    let mut yaw = start_yaw_rad;
    let mut quats = Vec::with_capacity(n + 1);
    for k in 0..=n {
        let v = DVec3::new(pm.x[k][3], pm.x[k][4], pm.x[k][5]);
        if init == Initialisation::VelocityHeading && v.truncate().length() > 0.5 {
            yaw = v.y.atan2(v.x);
        }
        let a = thrust_of(k);
        let zb = if a.length() > 1e-6 {
            a.normalize()
        } else {
            DVec3::Z
        };
        let xc = DVec3::new(yaw.cos(), yaw.sin(), 0.0);
        let yb = zb.cross(xc).try_normalize().unwrap_or(DVec3::Y);
        let xb = yb.cross(zb);
        let q = DQuat::from_mat3(&glam::DMat3::from_cols(xb, yb, zb)).normalize();
        // Keep the quaternion's sign continuous.
        let q = match quats.last() {
            Some(prev) if q.dot(*prev) < 0.0 => -q,
            _ => q,
        };
        quats.push(q);
    }
    let mut x = Vec::with_capacity(n + 1);
    for k in 0..=n {
        let dt = pm.dt_s[seg_of[k.min(n - 1)]] * time_scale;
        let q = quats[k];
        let w = if k < n {
            let dq = (q.inverse() * quats[k + 1]).normalize();
            let dq = if dq.w < 0.0 { -dq } else { dq };
            // ω ≈ 2·atan2(|v|, w)·v/|v| / Δt for dq = (w, v).
            let v = DVec3::new(dq.x, dq.y, dq.z);
            let s = v.length();
            if s > 1e-12 {
                v * (2.0 * s.atan2(dq.w) / (s * dt))
            } else {
                DVec3::ZERO
            }
        } else {
            DVec3::ZERO
        };
        let per_rotor = (m * thrust_of(k).length() / 4.0).clamp(t_lo, t_hi);
        let omega = quad.thrust_to_speed(per_rotor);
        let v = DVec3::new(pm.x[k][3], pm.x[k][4], pm.x[k][5]) / time_scale;
        x.push(vec![
            pm.x[k][0], pm.x[k][1], pm.x[k][2], q.w, q.x, q.y, q.z, v.x, v.y, v.z, w.x, w.y, w.z,
            omega, omega, omega, omega,
        ]);
    }
    x[0] = problem.x_start.clone();
    let u = (0..n)
        .map(|k| vec![(m * thrust_of(k).length() / 4.0).clamp(t_lo, t_hi); 4])
        .collect();
    let dt_s = pm
        .dt_s
        .iter()
        .map(|d| (d * time_scale).clamp(problem.dt_bounds_s.0, problem.dt_bounds_s.1))
        .collect();
    Trajectory { x, u, dt_s }
}

/// Sub-steps per interval for sampling and checking between the nodes.
fn pieces(quad: &QuadModel, dt: f64) -> usize {
    (dt / quad.params().max_substep_s).ceil().max(1.0) as usize
}

/// The flight sampled between the nodes by shooting each interval in
/// sub-steps.
fn sample(quad: &QuadModel, problem: &ShootingProblem, traj: &Trajectory) -> Result<Vec<Sample>> {
    let seg_of = problem.segment_of();
    let mut out = Vec::new();
    let mut t = 0.0;
    let push = |out: &mut Vec<Sample>, t: f64, x: &StateVector, u: &[f64]| {
        let v = [x[7], x[8], x[9]];
        out.push(Sample {
            t_s: t,
            pos_m: [x[0], x[1], x[2]],
            vel_m_s: v,
            speed_m_s: (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt(),
            quat_wxyz: [x[3], x[4], x[5], x[6]],
            body_rates_rad_s: [x[10], x[11], x[12]],
            rotor_thrust_cmd_n: [u[0], u[1], u[2], u[3]],
        });
    };
    for (k, &j) in seg_of.iter().enumerate() {
        let dt = traj.dt_s[j];
        let m = pieces(quad, dt);
        let u = &traj.u[k];
        let mut x = StateVector::from_column_slice(&traj.x[k]);
        for _ in 0..m {
            push(&mut out, t, &x, u);
            x = quad.step_rotor_thrusts(&x, [u[0], u[1], u[2], u[3]], dt / m as f64)?;
            t += dt / m as f64;
        }
    }
    let last = StateVector::from_column_slice(&traj.x[seg_of.len()]);
    let u = traj.u[seg_of.len() - 1].clone();
    push(&mut out, t, &last, &u);
    Ok(out)
}

/// The flight past the last node, holding the last command for 0.1 s: the
/// env judges collisions at the end of the step that crosses the last gate,
/// so the drone must clear its frame's depth too.
fn continuation(quad: &QuadModel, traj: &Trajectory) -> Result<Vec<Sample>> {
    let n = traj.u.len();
    let u = &traj.u[n - 1];
    let h = quad.params().max_substep_s;
    let mut x = StateVector::from_column_slice(&traj.x[n]);
    let mut out = Vec::new();
    for i in 1..=40 {
        x = quad.step_rotor_thrusts(&x, [u[0], u[1], u[2], u[3]], h)?;
        out.push(Sample {
            t_s: i as f64 * h,
            pos_m: [x[0], x[1], x[2]],
            vel_m_s: [x[7], x[8], x[9]],
            speed_m_s: (x[7] * x[7] + x[8] * x[8] + x[9] * x[9]).sqrt(),
            quat_wxyz: [x[3], x[4], x[5], x[6]],
            body_rates_rad_s: [x[10], x[11], x[12]],
            rotor_thrust_cmd_n: [u[0], u[1], u[2], u[3]],
        });
    }
    Ok(out)
}

/// Keep-outs for every sample closer to a frame than the drone radius plus
/// half the margin; an error message when the world box is touched.
fn keep_outs_for(
    track: &Track,
    problem: &ShootingProblem,
    samples: &[Sample],
    traj: &Trajectory,
    quad: &QuadModel,
    cfg: &PlannerConfig,
    round: usize,
) -> Vec<KeepOut> {
    let specs = track.gates.as_slice();
    let r = DRONE_RADIUS_M as f64;
    let _ = round;
    let offset = r + cfg.margin_m;
    let seg_of = problem.segment_of();
    // Sample index → interval.
    let mut interval_of = Vec::with_capacity(samples.len());
    for (k, &j) in seg_of.iter().enumerate() {
        for _ in 0..pieces(quad, traj.dt_s[j]) {
            interval_of.push(k);
        }
    }
    interval_of.push(seg_of.len() - 1);
    let mut out: Vec<KeepOut> = Vec::new();
    let add = |out: &mut Vec<KeepOut>, node: usize, nrm: DVec3, offset_m: f64| {
        if node == 0
            || out
                .iter()
                .any(|o| o.node == node && DVec3::from_array(o.normal).dot(nrm) > 0.95)
        {
            return;
        }
        out.push(KeepOut {
            node,
            normal: nrm.to_array(),
            offset_m,
        });
    };
    let last = seg_of.len() - 1;
    for (i, s) in samples.iter().enumerate() {
        let k = interval_of.get(i).copied().unwrap_or(last);
        let p = DVec3::from_array(s.pos_m);
        for g in specs {
            let (d, q) = frame_distance_m(g, p.as_vec3());
            if (d as f64) >= r + 0.5 * cfg.margin_m {
                continue;
            }
            let pose = g.pose();
            let rot = pose.rotation.as_dquat();
            let c = pose.position.as_dvec3();
            let local = rot.inverse() * (p - c);
            let half_open = 0.5 * g.opening_m as f64;
            let in_slab = local.x.abs() <= 0.5 * g.depth_m as f64 + r + cfg.margin_m;
            // How far the sample is inside the radius plus the margin: each
            // neighbouring node is pushed by at least that much.
            let depth = r + cfg.margin_m - d as f64;
            let node_pos =
                |node: usize| DVec3::new(traj.x[node][0], traj.x[node][1], traj.x[node][2]);
            if in_slab && local.y.abs().max(local.z.abs()) <= g.outer_half_m() as f64 {
                // Clipping the frame while flying through the opening: keep
                // both neighbouring nodes inside the opening's tube along
                // the offending axis, `n·(p − c) ≤ bound`.
                let axis = if local.y.abs() >= local.z.abs() {
                    rot * DVec3::Y * local.y.signum()
                } else {
                    rot * DVec3::Z * local.z.signum()
                };
                for node in [k, k + 1] {
                    let now = axis.dot(node_pos(node) - c);
                    let bound = now.min(half_open - offset) - depth;
                    add(&mut out, node, -axis, -axis.dot(c) - bound);
                }
            } else {
                // Passing beside a frame: a half-space through the nearest
                // surface point, pushed out by the radius and the margin.
                let q = q.as_dvec3();
                let nrm = if d >= 0.0 { p - q } else { q - p }
                    .try_normalize()
                    .unwrap_or(DVec3::Z);
                for node in [k, k + 1] {
                    let now = nrm.dot(node_pos(node));
                    add(&mut out, node, nrm, now.max(nrm.dot(q) + offset) + depth);
                }
            }
        }
    }
    out
}

/// Replays the plan's controls open loop through [`QuadModel::step`] and
/// judges it by the env's rules.
fn validate(
    quad: &QuadModel,
    track: &Track,
    problem: &ShootingProblem,
    traj: &Trajectory,
    planned: &[Sample],
) -> Result<Validation> {
    let specs = track.gates.as_slice();
    let seg_of = problem.segment_of();
    let mut state = QuadState::from_vector(&StateVector::from_column_slice(&traj.x[0]));
    let mut tally = ReplayTally::default();
    let mut t = 0.0;
    let mut max_err: f64 = 0.0;
    let mut closest = f64::INFINITY;
    let mut idx = 0;
    'outer: for (k, &j) in seg_of.iter().enumerate() {
        let dt = traj.dt_s[j];
        let m = pieces(quad, dt);
        let u = &traj.u[k];
        let cmd = Command::RotorThrusts([u[0] as f32, u[1] as f32, u[2] as f32, u[3] as f32]);
        for _ in 0..m {
            let p0 = state.pos_world.as_vec3();
            quad.step(&mut state, &cmd, dt / m as f64)?;
            t += dt / m as f64;
            idx += 1;
            let p1 = state.pos_world;
            if let Some(s) = planned.get(idx) {
                max_err = max_err.max((p1 - DVec3::from_array(s.pos_m)).length());
            }
            for g in specs {
                closest =
                    closest.min(frame_distance_m(g, p1.as_vec3()).0 as f64 - DRONE_RADIUS_M as f64);
            }
            let jd = judge_segment(track, specs, tally.passed, p0, p1.as_vec3(), 4.0, 0.0);
            if tally.record(&jd, t) {
                break 'outer;
            }
        }
    }
    // The last node lies on the last gate's plane: hold the last command a
    // little longer so the judged segment crosses it.
    if tally.end.is_none() {
        let u = &traj.u[seg_of.len() - 1];
        let cmd = Command::RotorThrusts([u[0] as f32, u[1] as f32, u[2] as f32, u[3] as f32]);
        let h = quad.params().max_substep_s;
        for _ in 0..40 {
            let p0 = state.pos_world.as_vec3();
            quad.step(&mut state, &cmd, h)?;
            t += h;
            let p1 = state.pos_world.as_vec3();
            let jd = judge_segment(track, specs, tally.passed, p0, p1, 4.0, 0.0);
            if tally.record(&jd, t) {
                break;
            }
        }
    }
    Ok(Validation {
        max_position_error_m: max_err,
        gates_passed: tally.passed,
        end: tally
            .end
            .map_or_else(|| "did not reach the last gate".into(), |e| e.reason()),
        judged_lap_time_s: tally.lap_time,
        closest_frame_m: closest,
        min_gate_clearance_m: tally.min_clear,
    })
}

/// What the replay has seen so far, judged step by step by the env's rules.
#[derive(Default)]
struct ReplayTally {
    passed: usize,
    min_clear: Option<f64>,
    end: Option<EpisodeEnd>,
    lap_time: Option<f64>,
}

impl ReplayTally {
    /// Records one judged step at time `t`; true when the flight ended.
    fn record(&mut self, jd: &race_env::StepJudgement, t: f64) -> bool {
        if jd.passed_gate {
            self.passed += 1;
            if let Some(c) = jd.clearance_m {
                let c = c as f64;
                self.min_clear = Some(self.min_clear.map_or(c, |m| m.min(c)));
            }
        }
        if let Some(e) = jd.end {
            if e == EpisodeEnd::Finished {
                self.lap_time = Some(t);
            }
            self.end = Some(e);
            return true;
        }
        false
    }
}

/// The point-mass relaxation's minimum lap of `track` for `params`:
/// returns the problem, its solution and report.
pub fn point_mass_lap(
    track: &Track,
    params: &QuadParams,
    cfg: &PlannerConfig,
) -> Result<(ShootingProblem, Trajectory, ScpReport)> {
    cfg.validate()?;
    track.validate()?;
    params.validate()?;
    let pm_model = PointMassModel::relaxation_of(params);
    let (mut problem, points) = problem_of(track, cfg)?;
    let s = DVec3::from_array(track.start.position_m.map(f64::from));
    problem.x_start = vec![s.x, s.y, s.z, 0.0, 0.0, 0.0];
    let guess = point_mass_guess(&problem, &points, 6.0);
    let (traj, report) = scp::solve(&pm_model, &problem, &guess, &cfg.scp)?;
    Ok((problem, traj, report))
}

/// Plans the minimum-time lap of `track` for the airframe `params`.
pub fn plan(track: &Track, params: &QuadParams, cfg: &PlannerConfig) -> Result<TimeOptimalPlan> {
    let t0 = Instant::now();
    let (pm_problem, pm, pm_report) = point_mass_lap(track, params, cfg)?;
    let qm = QuadrotorModel::new(params, cfg.motor_lag, cfg.body_rate_limits)?;
    let quad = qm.model.clone();
    let mut problem = pm_problem.clone();
    let yaw = (track.start.yaw_deg as f64).to_radians();
    let start = quad.hover_state(
        DVec3::from_array(track.start.position_m.map(f64::from)),
        yaw,
    );
    problem.x_start = start.to_vector().as_slice().to_vec();
    let mut traj = quad_guess(&quad, &problem, &pm, yaw, cfg.initialisation);
    let mut iterations = 0;
    let mut solver_iterations = 0;
    let mut rounds = 0;
    let mut report;
    loop {
        let (t, r) = scp::solve(&qm, &problem, &traj, &cfg.scp)?;
        iterations += r.iterations;
        solver_iterations += r.solver_iterations;
        traj = t;
        report = r;
        let mut samples = sample(&quad, &problem, &traj)?;
        samples.extend(continuation(&quad, &traj)?);
        let extra = keep_outs_for(track, &problem, &samples, &traj, &quad, cfg, rounds);
        if std::env::var_os("RACE_PLANNER_TRACE").is_some() {
            eprintln!(
                "keep-out round {rounds}: lap {:.4} s, {} new keep-outs at nodes {:?}",
                traj.duration_s(&problem),
                extra.len(),
                extra.iter().map(|k| k.node).collect::<Vec<_>>()
            );
        }
        if extra.is_empty() {
            break;
        }
        if rounds >= cfg.max_keep_out_rounds {
            return Err(PlannerError::Collision {
                rounds,
                what: format!("{} samples near a frame", extra.len()),
            });
        }
        rounds += 1;
        problem.keep_out.extend(extra);
    }
    let samples = sample(&quad, &problem, &traj)?;
    let validation = validate(&quad, track, &problem, &traj, &samples)?;
    let lap_time_s = traj.duration_s(&problem);
    Ok(TimeOptimalPlan {
        track: track.name.clone(),
        airframe: params.name.clone(),
        lap_time_s,
        max_speed_m_s: samples.iter().map(|s| s.speed_m_s).fold(0.0, f64::max),
        point_mass_bound_s: pm.duration_s(&pm_problem),
        solver_status: report.status.clone(),
        iterations,
        solver_iterations,
        point_mass_report: pm_report,
        report,
        keep_out_rounds: rounds,
        keep_outs: problem.keep_out.len(),
        segment_intervals: problem.segment_intervals.clone(),
        wall_time_s: t0.elapsed().as_secs_f64(),
        config: cfg.clone(),
        validation,
        samples,
        trajectory: traj,
    })
}
