//! The quadrotor model: state, commands, the pure state derivative, the
//! body-rate controller with its saturating mixer, and stepping.
//!
//! # Equations
//!
//! With `R` the rotation world-from-body, `T_i` the rotor thrusts, `D` the
//! diagonal body drag and `J` the inertia:
//!
//! ```text
//! ṗ = v
//! v̇ = R·([0, 0, ΣT_i] − D·Rᵀv)/m + g          g = [0, 0, −9.81]
//! q̇ = ½ q ⊗ (0, ω)
//! ω̇ = J⁻¹(τ − ω × Jω)                          τ = [Σ y_i T_i, −Σ x_i T_i, κ Σ s_i T_i]
//! Ω̇_i = (Ω_cmd,i − Ω_i)/τ_m                    T_i = clamp(c2 Ω_i² + c1 Ω_i + c0)
//! ```
//!
//! # Body-rate controller
//!
//! Run at every integration sub-step: `τ_cmd = J·K·(ω_cmd − ω) + ω × Jω`,
//! then rotor thrusts from the inverse allocation matrix. When the rotors
//! saturate, **yaw torque gives way first** (scaled down until the thrusts
//! fit), **then collective thrust** (moved as little as possible), **then
//! roll/pitch torque** (scaled down). Attitude control is what keeps a racing
//! drone alive, so it is the last to be sacrificed.

use glam::{DQuat, DVec3};
use nalgebra::{Matrix4, SVector, Vector4};
use serde::{Deserialize, Serialize};

use crate::error::{QuadError, Result};
use crate::integrator::Integrator;
use crate::params::{GRAVITY_M_S2, QuadParams};

/// Most integration sub-steps one call to [`QuadModel::step`] takes
/// (100 000: 250 s of flight at the default 2.5 ms sub-step); a longer step
/// is a [`QuadError::TooManySubsteps`], not a hang.
pub const MAX_SUBSTEPS: usize = 100_000;

/// Length of the flat state vector used by the integrators.
pub const STATE_DIM: usize = 17;

/// The flat state vector: `[p(3), q(w, x, y, z), v(3), ω(3), Ω(4)]`.
pub type StateVector = SVector<f64, STATE_DIM>;

/// Full state of one quadrotor.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct QuadState {
    /// Position of the centre of mass in the world frame (m).
    pub pos_world: DVec3,
    /// Attitude: rotation from body to world (unit quaternion).
    pub quat_world_from_body: DQuat,
    /// Velocity in the world frame [m/s].
    pub vel_world: DVec3,
    /// Angular velocity in the body frame [rad/s].
    pub body_rates_rad_s: DVec3,
    /// Motor speeds [rad/s]. For airframes without motor lag
    /// (`motor_tau_s = 0`) this is the speed that produces the commanded
    /// thrust on the thrust curve.
    pub rotor_speed_rad_s: [f64; 4],
}

impl QuadState {
    /// Packs into the flat vector used by the integrators.
    pub fn to_vector(&self) -> StateVector {
        let p = self.pos_world;
        let q = self.quat_world_from_body;
        let v = self.vel_world;
        let w = self.body_rates_rad_s;
        let r = self.rotor_speed_rad_s;
        StateVector::from_column_slice(&[
            p.x, p.y, p.z, q.w, q.x, q.y, q.z, v.x, v.y, v.z, w.x, w.y, w.z, r[0], r[1], r[2], r[3],
        ])
    }

    /// Unpacks from the flat vector (the quaternion is taken as is).
    pub fn from_vector(x: &StateVector) -> Self {
        Self {
            pos_world: DVec3::new(x[0], x[1], x[2]),
            quat_world_from_body: DQuat::from_xyzw(x[4], x[5], x[6], x[3]),
            vel_world: DVec3::new(x[7], x[8], x[9]),
            body_rates_rad_s: DVec3::new(x[10], x[11], x[12]),
            rotor_speed_rad_s: [x[13], x[14], x[15], x[16]],
        }
    }

    /// Name of the first non-finite part of the state, if any.
    pub fn first_non_finite(&self) -> Option<&'static str> {
        if !self.pos_world.is_finite() {
            Some("pos_world")
        } else if !self.quat_world_from_body.is_finite() {
            Some("quat_world_from_body")
        } else if !self.vel_world.is_finite() {
            Some("vel_world")
        } else if !self.body_rates_rad_s.is_finite() {
            Some("body_rates_rad_s")
        } else if self.rotor_speed_rad_s.iter().any(|w| !w.is_finite()) {
            Some("rotor_speed_rad_s")
        } else {
            None
        }
    }
}

/// A control command, held constant over one control step.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Command {
    /// Mass-normalised collective thrust [m/s²] and body rates [rad/s],
    /// tracked by the built-in body-rate controller (the paper's action).
    CollectiveThrustBodyRates {
        /// Collective thrust divided by mass [m/s²].
        thrust_m_s2: f32,
        /// Desired body rates (roll, pitch, yaw) [rad/s].
        body_rates_rad_s: [f32; 3],
    },
    /// Thrust of each rotor (N), applied directly.
    RotorThrusts([f32; 4]),
}

impl Command {
    /// Errors if any component is NaN or infinite.
    pub fn check_finite(&self) -> Result<()> {
        match self {
            Command::CollectiveThrustBodyRates {
                thrust_m_s2,
                body_rates_rad_s,
            } => {
                if !thrust_m_s2.is_finite() {
                    return Err(QuadError::NonFiniteCommand {
                        field: "thrust_m_s2".into(),
                        value: *thrust_m_s2,
                    });
                }
                for (i, r) in body_rates_rad_s.iter().enumerate() {
                    if !r.is_finite() {
                        return Err(QuadError::NonFiniteCommand {
                            field: format!("body_rates_rad_s[{i}]"),
                            value: *r,
                        });
                    }
                }
            }
            Command::RotorThrusts(t) => {
                for (i, f) in t.iter().enumerate() {
                    if !f.is_finite() {
                        return Err(QuadError::NonFiniteCommand {
                            field: format!("rotor_thrusts[{i}]"),
                            value: *f,
                        });
                    }
                }
            }
        }
        Ok(())
    }
}

/// What one control step actually applied, and the IMU-like outputs at its
/// end.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StepOutput {
    /// The command after clamping to the airframe's limits.
    pub applied: Option<Command>,
    /// Whether clamping changed the command.
    pub clamped: bool,
    /// Rotor thrust commands of the last sub-step (N) (after the mixer).
    pub rotor_thrust_cmd_n: [f64; 4],
    /// Rotor thrusts at the end of the step (N).
    pub rotor_thrust_n: [f64; 4],
    /// Accelerometer output: specific force in the body frame [m/s²]
    /// (`Rᵀ(a − g)`; reads `[0, 0, 9.81]` in hover).
    pub specific_force_body_m_s2: DVec3,
    /// Acceleration of the centre of mass in the world frame [m/s²].
    pub accel_world_m_s2: DVec3,
}

/// An airframe with its derived constants, ready to simulate.
///
/// Immutable and `Sync`: one model steps any number of [`QuadState`]s, on
/// any number of threads.
#[derive(Clone, Debug)]
pub struct QuadModel {
    params: QuadParams,
    /// The integrator used by [`QuadModel::step`] (default: RK4).
    pub integrator: Integrator,
    inertia: DVec3,
    inertia_inv: DVec3,
    alloc_inv: Matrix4<f64>,
    /// Per-rotor thrust of one newton of collective thrust.
    collective_unit: [f64; 4],
    thrust_min_n: f64,
    thrust_max_n: f64,
    omega_min: f64,
    omega_max: f64,
    gravity: DVec3,
    inv_mass: f64,
    inv_tau_m: f64,
    drag: DVec3,
}

impl QuadModel {
    /// Validates the parameters and precomputes the derived constants
    /// (inverse inertia, inverse allocation, thrust and speed limits).
    pub fn new(params: QuadParams) -> Result<Self> {
        params.validate()?;
        let alloc_inv =
            params
                .allocation()
                .try_inverse()
                .ok_or_else(|| QuadError::InvalidParams {
                    field: "rotor_xy_m",
                    reason: "allocation matrix is singular".into(),
                })?;
        let unit = alloc_inv * Vector4::new(1.0, 0.0, 0.0, 0.0);
        let collective_unit = [unit[0], unit[1], unit[2], unit[3]];
        if collective_unit.iter().any(|u| *u <= 0.0) {
            return Err(QuadError::InvalidParams {
                field: "rotor_xy_m",
                reason: "centre of mass is outside the rotor polygon: some rotor must push down to hover".into(),
            });
        }
        let inertia = DVec3::from_array(params.inertia_diag_kg_m2);
        let thrust_min_n = params.rotor_thrust_min_n();
        let thrust_max_n = params.rotor_thrust_limit_n();
        let omega_min = params.motor_omega_min_rad_s;
        let omega_max =
            speed_for_thrust(&params.thrust_coeffs, thrust_max_n).min(params.motor_omega_max_rad_s);
        // The rotor thrust limit may cap the speed below the motor's idle
        // speed: then no speed range is left to command.
        if omega_max.is_nan() || omega_max <= omega_min {
            return Err(QuadError::InvalidParams {
                field: "rotor_thrust_max_n",
                reason: format!(
                    "the rotor thrust limit ({thrust_max_n} N) is reached at {omega_max} rad/s, not above motor_omega_min_rad_s ({omega_min} rad/s)"
                ),
            });
        }
        Ok(Self {
            integrator: Integrator::Rk4,
            inertia,
            inertia_inv: inertia.recip(),
            alloc_inv,
            collective_unit,
            thrust_min_n,
            thrust_max_n,
            omega_min,
            omega_max,
            gravity: DVec3::new(0.0, 0.0, -GRAVITY_M_S2),
            inv_mass: 1.0 / params.mass_kg,
            inv_tau_m: if params.motor_tau_s > 0.0 {
                1.0 / params.motor_tau_s
            } else {
                0.0
            },
            drag: DVec3::from_array(params.drag_n_s_m),
            params,
        })
    }

    /// The airframe parameters.
    pub fn params(&self) -> &QuadParams {
        &self.params
    }

    /// Smallest and largest thrust of one rotor (N).
    pub fn rotor_thrust_range_n(&self) -> (f64, f64) {
        (self.thrust_min_n, self.thrust_max_n)
    }

    /// Smallest and largest mass-normalised collective thrust [m/s²].
    pub fn collective_thrust_range_m_s2(&self) -> (f64, f64) {
        let m = self.params.mass_kg;
        (4.0 * self.thrust_min_n / m, 4.0 * self.thrust_max_n / m)
    }

    /// The command that holds a level hover: thrust `g`, zero rates.
    pub fn hover_command(&self) -> Command {
        Command::CollectiveThrustBodyRates {
            thrust_m_s2: GRAVITY_M_S2 as f32,
            body_rates_rad_s: [0.0; 3],
        }
    }

    /// A level, motionless state at `pos_world` with the motors at hover
    /// speed, facing `yaw_rad` (heading of body x about world z).
    pub fn hover_state(&self, pos_world: DVec3, yaw_rad: f64) -> QuadState {
        let hover_n = self.params.mass_kg * GRAVITY_M_S2;
        let mut rotor_speed_rad_s = [0.0; 4];
        for (w, u) in rotor_speed_rad_s.iter_mut().zip(self.collective_unit) {
            *w = self.thrust_to_speed(hover_n * u);
        }
        QuadState {
            pos_world,
            quat_world_from_body: DQuat::from_rotation_z(yaw_rad),
            vel_world: DVec3::ZERO,
            body_rates_rad_s: DVec3::ZERO,
            rotor_speed_rad_s,
        }
    }

    /// Motor speed that produces `thrust_n` on the thrust curve, clamped to
    /// the motor's speed range.
    pub fn thrust_to_speed(&self, thrust_n: f64) -> f64 {
        speed_for_thrust(&self.params.thrust_coeffs, thrust_n).clamp(self.omega_min, self.omega_max)
    }

    /// Thrust of one rotor at speed `omega_rad_s`, clamped to the rotor's
    /// thrust range (N).
    #[inline]
    pub fn speed_to_thrust(&self, omega_rad_s: f64) -> f64 {
        self.params
            .thrust_curve_n(omega_rad_s)
            .clamp(self.thrust_min_n, self.thrust_max_n)
    }

    /// Clamps a command to the airframe's limits; returns it and whether it
    /// changed.
    pub fn clamp_command(&self, cmd: &Command) -> (Command, bool) {
        match *cmd {
            Command::CollectiveThrustBodyRates {
                thrust_m_s2,
                body_rates_rad_s,
            } => {
                let (lo, hi) = self.collective_thrust_range_m_s2();
                let t = thrust_m_s2.clamp(lo as f32, hi as f32);
                let mut r = body_rates_rad_s;
                for (ri, lim) in r.iter_mut().zip(self.params.body_rate_max_rad_s) {
                    *ri = ri.clamp(-lim as f32, lim as f32);
                }
                let changed = t != thrust_m_s2 || r != body_rates_rad_s;
                (
                    Command::CollectiveThrustBodyRates {
                        thrust_m_s2: t,
                        body_rates_rad_s: r,
                    },
                    changed,
                )
            }
            Command::RotorThrusts(f) => {
                let mut g = f;
                for gi in &mut g {
                    *gi = gi.clamp(self.thrust_min_n as f32, self.thrust_max_n as f32);
                }
                (Command::RotorThrusts(g), g != f)
            }
        }
    }

    /// The body-rate controller and mixer: rotor thrust commands (N) that
    /// track `rates_cmd` with collective thrust `thrust_n`, given the current
    /// body rates. See the module docs for what gives way at saturation.
    pub fn rate_controller(&self, thrust_n: f64, rates_cmd: DVec3, rates: DVec3) -> [f64; 4] {
        let k = DVec3::from_array(self.params.rate_gain);
        let j = self.inertia;
        let tau = j * k * (rates_cmd - rates) + rates.cross(j * rates);
        self.mix(thrust_n, tau)
    }

    /// Rotor thrusts (N) for collective thrust `thrust_n` and body torque
    /// `tau_nm`, within the rotor limits (yaw gives way first, then
    /// collective thrust, then roll/pitch).
    pub fn mix(&self, thrust_n: f64, tau_nm: DVec3) -> [f64; 4] {
        let (lo, hi) = (self.thrust_min_n, self.thrust_max_n);
        let a = &self.alloc_inv;
        let mut rp = [0.0; 4];
        let mut yaw = [0.0; 4];
        let mut base = [0.0; 4];
        for i in 0..4 {
            rp[i] = a[(i, 1)] * tau_nm.x + a[(i, 2)] * tau_nm.y;
            yaw[i] = a[(i, 3)] * tau_nm.z;
            base[i] = self.collective_unit[i] * thrust_n + rp[i];
        }
        let fits = |t: &[f64; 4]| t.iter().all(|x| *x >= lo && *x <= hi);
        let full = [
            base[0] + yaw[0],
            base[1] + yaw[1],
            base[2] + yaw[2],
            base[3] + yaw[3],
        ];
        if fits(&full) {
            return full;
        }
        if fits(&base) {
            // Largest fraction of the yaw torque that fits.
            let mut alpha: f64 = 1.0;
            for i in 0..4 {
                if yaw[i] > 0.0 {
                    alpha = alpha.min((hi - base[i]) / yaw[i]);
                } else if yaw[i] < 0.0 {
                    alpha = alpha.min((lo - base[i]) / yaw[i]);
                }
            }
            let alpha = alpha.clamp(0.0, 1.0);
            let mut t = [0.0; 4];
            for i in 0..4 {
                t[i] = (base[i] + alpha * yaw[i]).clamp(lo, hi);
            }
            return t;
        }
        // No yaw. Move the collective thrust as little as possible; if even
        // that cannot fit roll/pitch, scale roll/pitch down (bisection).
        let interval = |beta: f64| {
            let mut f_lo = f64::NEG_INFINITY;
            let mut f_hi = f64::INFINITY;
            for i in 0..4 {
                let u = self.collective_unit[i];
                f_lo = f_lo.max((lo - beta * rp[i]) / u);
                f_hi = f_hi.min((hi - beta * rp[i]) / u);
            }
            (f_lo, f_hi)
        };
        let mut beta = 1.0;
        let (mut f_lo, mut f_hi) = interval(beta);
        if f_lo > f_hi {
            let (mut b_ok, mut b_bad) = (0.0, 1.0);
            for _ in 0..30 {
                let mid = 0.5 * (b_ok + b_bad);
                let (l, h) = interval(mid);
                if l <= h {
                    b_ok = mid;
                } else {
                    b_bad = mid;
                }
            }
            beta = b_ok;
            (f_lo, f_hi) = interval(beta);
        }
        let f = thrust_n.clamp(f_lo, f_hi.max(f_lo));
        let mut t = [0.0; 4];
        for i in 0..4 {
            t[i] = (self.collective_unit[i] * f + beta * rp[i]).clamp(lo, hi);
        }
        t
    }

    /// Rotor thrusts (N), body torque [N·m] and collective force (N) from
    /// the rotor speeds in the state vector.
    #[inline]
    fn forces(&self, x: &StateVector) -> ([f64; 4], f64, DVec3) {
        let mut t = [0.0; 4];
        let mut total = 0.0;
        let mut tau = DVec3::ZERO;
        let p = &self.params;
        for i in 0..4 {
            let ti = self.speed_to_thrust(x[13 + i]);
            t[i] = ti;
            total += ti;
            let [rx, ry] = p.rotor_xy_m[i];
            tau.x += ry * ti;
            tau.y -= rx * ti;
            tau.z += p.kappa_m * p.rotor_spin[i] * ti;
        }
        (t, total, tau)
    }

    /// The pure state derivative `ẋ = f(x, Ω_cmd)` for motor speed commands
    /// `rotor_speed_cmd_rad_s` held constant (the quaternion need not be
    /// exactly unit).
    pub fn derivative(&self, x: &StateVector, rotor_speed_cmd_rad_s: &[f64; 4]) -> StateVector {
        let q = DQuat::from_xyzw(x[4], x[5], x[6], x[3]);
        let v = DVec3::new(x[7], x[8], x[9]);
        let w = DVec3::new(x[10], x[11], x[12]);
        let (_, total, tau) = self.forces(x);
        let acc = self.linear_accel(q, v, total);
        // q̇ = ½ q ⊗ (0, ω)
        let qd = q * DQuat::from_xyzw(w.x, w.y, w.z, 0.0);
        let j = self.inertia;
        let wd = self.inertia_inv * (tau - w.cross(j * w));
        let mut dx = StateVector::zeros();
        dx[0] = v.x;
        dx[1] = v.y;
        dx[2] = v.z;
        dx[3] = 0.5 * qd.w;
        dx[4] = 0.5 * qd.x;
        dx[5] = 0.5 * qd.y;
        dx[6] = 0.5 * qd.z;
        dx[7] = acc.x;
        dx[8] = acc.y;
        dx[9] = acc.z;
        dx[10] = wd.x;
        dx[11] = wd.y;
        dx[12] = wd.z;
        for i in 0..4 {
            dx[13 + i] = (rotor_speed_cmd_rad_s[i] - x[13 + i]) * self.inv_tau_m;
        }
        dx
    }

    /// World acceleration from attitude, velocity and collective thrust.
    #[inline]
    fn linear_accel(&self, q: DQuat, v_world: DVec3, thrust_n: f64) -> DVec3 {
        // One rotation matrix serves both directions (q is unit up to the
        // integrator's O(h⁵) drift within a sub-step).
        let r = glam::DMat3::from_quat(q);
        let v_body = r.transpose() * v_world;
        let f_body = DVec3::new(0.0, 0.0, thrust_n) - self.drag * v_body;
        r * f_body * self.inv_mass + self.gravity
    }

    /// Advances `state` by one control step of `dt_s` seconds under `cmd`,
    /// in sub-steps of at most `max_substep_s`, running the body-rate
    /// controller at every sub-step.
    ///
    /// A non-finite command or state is an error and leaves `state`
    /// untouched; so is a step that would produce a non-finite state.
    pub fn step(&self, state: &mut QuadState, cmd: &Command, dt_s: f64) -> Result<StepOutput> {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return Err(QuadError::InvalidTimeStep { dt_s });
        }
        self.check_substeps(dt_s)?;
        cmd.check_finite()?;
        if let Some(field) = state.first_non_finite() {
            return Err(QuadError::NonFiniteInitialState { field });
        }
        let (applied, clamped) = self.clamp_command(cmd);
        let mut x = state.to_vector();
        let thrust_cmd = self.substeps(&mut x, dt_s, |x| match applied {
            Command::CollectiveThrustBodyRates {
                thrust_m_s2,
                body_rates_rad_s,
            } => {
                let rates = DVec3::new(x[10], x[11], x[12]);
                let rates_cmd = DVec3::new(
                    body_rates_rad_s[0] as f64,
                    body_rates_rad_s[1] as f64,
                    body_rates_rad_s[2] as f64,
                );
                self.rate_controller(thrust_m_s2 as f64 * self.params.mass_kg, rates_cmd, rates)
            }
            Command::RotorThrusts(f) => [f[0] as f64, f[1] as f64, f[2] as f64, f[3] as f64],
        });
        let new_state = QuadState::from_vector(&x);
        if let Some(field) = new_state.first_non_finite() {
            return Err(QuadError::NonFiniteState { field, dt_s });
        }
        let (rotor_thrust_n, total, _) = self.forces(&x);
        let q = new_state.quat_world_from_body;
        let accel_world_m_s2 = self.linear_accel(q, new_state.vel_world, total);
        let specific_force_body_m_s2 = q.inverse() * (accel_world_m_s2 - self.gravity);
        *state = new_state;
        Ok(StepOutput {
            applied: Some(applied),
            clamped,
            rotor_thrust_cmd_n: thrust_cmd,
            rotor_thrust_n,
            specific_force_body_m_s2,
            accel_world_m_s2,
        })
    }

    /// Advances the flat state `x` by `dt_s` under rotor thrust commands
    /// (N, in `f64`, clamped to the rotor range) held over the step: the
    /// same sub-steps, integrator, quaternion renormalisation and motor
    /// clamping as [`QuadModel::step`] with [`Command::RotorThrusts`],
    /// without the `f32` rounding of the command. Trajectory optimisers
    /// (the time-optimal planner) shoot with it.
    ///
    /// Errors on a non-positive or non-finite `dt_s`, a non-finite command or
    /// state, or a step that produces a non-finite state.
    pub fn step_rotor_thrusts(
        &self,
        x: &StateVector,
        rotor_thrust_cmd_n: [f64; 4],
        dt_s: f64,
    ) -> Result<StateVector> {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return Err(QuadError::InvalidTimeStep { dt_s });
        }
        self.check_substeps(dt_s)?;
        for (i, f) in rotor_thrust_cmd_n.iter().enumerate() {
            if !f.is_finite() {
                return Err(QuadError::NonFiniteCommand {
                    field: format!("rotor_thrusts[{i}]"),
                    value: *f as f32,
                });
            }
        }
        if let Some(field) = QuadState::from_vector(x).first_non_finite() {
            return Err(QuadError::NonFiniteInitialState { field });
        }
        let mut cmd = rotor_thrust_cmd_n;
        for c in &mut cmd {
            *c = c.clamp(self.thrust_min_n, self.thrust_max_n);
        }
        let mut y = *x;
        self.substeps(&mut y, dt_s, |_| cmd);
        if let Some(field) = QuadState::from_vector(&y).first_non_finite() {
            return Err(QuadError::NonFiniteState { field, dt_s });
        }
        Ok(y)
    }

    /// Errors when one step of `dt_s` would take more than
    /// [`MAX_SUBSTEPS`] sub-steps (a step of hours, or a runaway time step).
    fn check_substeps(&self, dt_s: f64) -> Result<()> {
        let n = (dt_s / self.params.max_substep_s).ceil();
        if n > MAX_SUBSTEPS as f64 {
            return Err(QuadError::TooManySubsteps {
                dt_s,
                max_substep_s: self.params.max_substep_s,
                limit: MAX_SUBSTEPS,
            });
        }
        Ok(())
    }

    /// Integrates `x` over `dt_s` in sub-steps of at most `max_substep_s`,
    /// asking `thrust_cmd_of` for the rotor thrust commands (N) at the start
    /// of each sub-step; returns the last sub-step's commands.
    fn substeps(
        &self,
        x: &mut StateVector,
        dt_s: f64,
        mut thrust_cmd_of: impl FnMut(&StateVector) -> [f64; 4],
    ) -> [f64; 4] {
        let n_sub = (dt_s / self.params.max_substep_s).ceil().max(1.0) as usize;
        let h = dt_s / n_sub as f64;
        let mut thrust_cmd = [0.0; 4];
        for _ in 0..n_sub {
            thrust_cmd = thrust_cmd_of(x);
            let mut omega_cmd = [0.0; 4];
            for i in 0..4 {
                omega_cmd[i] = self.thrust_to_speed(thrust_cmd[i]);
            }
            // The motor lag is linear, so it is integrated exactly:
            // Ω(t) = Ω_cmd + (Ω₀ − Ω_cmd)·e^(−t/τ), also at the integrator's
            // stage times (explicit integration of the lag diverges once
            // h/τ exceeds ≈ 2.8 and is inaccurate well before). The rigid
            // body sees the motor speeds of the closed form.
            let omega0 = [x[13], x[14], x[15], x[16]];
            // RK4 asks at 0, h/2, h/2 and h: compute those two exponentials
            // once (the same values the general expression gives).
            let (e_half, e_full) = if self.inv_tau_m > 0.0 {
                (
                    (-(0.5 * h) * self.inv_tau_m).exp(),
                    (-h * self.inv_tau_m).exp(),
                )
            } else {
                (0.0, 0.0)
            };
            let motors_at = |t: f64, y: &mut StateVector| {
                let decay = if self.inv_tau_m <= 0.0 {
                    0.0
                } else if t == 0.0 {
                    1.0
                } else if t == 0.5 * h {
                    e_half
                } else if t == h {
                    e_full
                } else {
                    (-t * self.inv_tau_m).exp()
                };
                for i in 0..4 {
                    y[13 + i] = omega_cmd[i] + (omega0[i] - omega_cmd[i]) * decay;
                }
            };
            *x = self.integrator.step_timed(
                |t, y| {
                    let mut z = *y;
                    motors_at(t, &mut z);
                    let mut dz = self.derivative(&z, &omega_cmd);
                    for i in 0..4 {
                        dz[13 + i] = 0.0;
                    }
                    dz
                },
                x,
                h,
            );
            motors_at(h, x);
            // Renormalise the quaternion and keep motor speeds in range.
            let qn = (x[3] * x[3] + x[4] * x[4] + x[5] * x[5] + x[6] * x[6]).sqrt();
            for k in 3..7 {
                x[k] /= qn;
            }
            for i in 0..4 {
                x[13 + i] = x[13 + i].clamp(self.omega_min, self.omega_max);
            }
        }
        thrust_cmd
    }
}

/// Inverse of the thrust curve: the non-negative speed with
/// `c2 ω² + c1 ω + c0 = T` (0 when even ω = 0 gives more thrust).
fn speed_for_thrust(coeffs: &[f64; 3], thrust_n: f64) -> f64 {
    let [c2, c1, c0] = *coeffs;
    let disc = c1 * c1 - 4.0 * c2 * (c0 - thrust_n);
    if disc <= 0.0 {
        return 0.0;
    }
    let w = if c1 > 0.0 {
        // The same root, rationalised: `−c1 + √disc` cancels when c2 is
        // tiny against c1 (a nearly linear curve) and would give 0.
        2.0 * (thrust_n - c0) / (c1 + disc.sqrt())
    } else {
        (-c1 + disc.sqrt()) / (2.0 * c2)
    };
    w.max(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thrust_speed_inverse_round_trips() {
        for p in [
            QuadParams::agile_flight(),
            QuadParams::flightmare(),
            QuadParams::cpc(),
        ] {
            let m = QuadModel::new(p).unwrap();
            let (lo, hi) = m.rotor_thrust_range_n();
            for k in 0..=10 {
                let t = lo + (hi - lo) * k as f64 / 10.0;
                let w = m.thrust_to_speed(t);
                assert!(
                    (m.speed_to_thrust(w) - t).abs() < 1e-9 * hi.max(1.0),
                    "{t} -> {w}"
                );
            }
        }
    }

    #[test]
    fn mixer_prioritises_roll_pitch_over_yaw() {
        let m = QuadModel::new(QuadParams::agile_flight()).unwrap();
        let (lo, hi) = m.rotor_thrust_range_n();
        // Hover thrust with a huge yaw torque: the mixer must keep collective
        // thrust and drop yaw until the thrusts fit.
        let hover = 0.752 * GRAVITY_M_S2;
        let t = m.mix(hover, DVec3::new(0.0, 0.0, 10.0));
        assert!(t.iter().all(|x| *x >= lo - 1e-12 && *x <= hi + 1e-12));
        assert!((t.iter().sum::<f64>() - hover).abs() < 1e-9);
        // Full thrust with a roll torque: collective gives way, roll stays.
        let tau_x = 0.3;
        let t = m.mix(4.0 * hi, DVec3::new(tau_x, 0.0, 0.0));
        let a = m.params().allocation() * Vector4::new(t[0], t[1], t[2], t[3]);
        assert!((a[1] - tau_x).abs() < 1e-9, "roll torque kept: {}", a[1]);
        assert!(a[0] < 4.0 * hi);
    }
}
