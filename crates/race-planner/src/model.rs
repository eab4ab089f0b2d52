//! Shooting models: the discrete dynamics `x_{k+1} = F(x_k, u_k, Δt)` the
//! sequential convex programme linearises, with their input sets and state
//! bounds.
//!
//! * [`PointMassModel`]: position and velocity, thrust acceleration `a` with
//!   `‖a‖ ≤ a_max` (a second-order cone), gravity and linear drag, integrated
//!   in closed form. It is the relaxation behind the lower bound and the
//!   initial guess.
//! * [`QuadrotorModel`]: the full rigid body of `quad-dynamics`
//!   (position, attitude, velocity, body rates, motor speeds), single-rotor
//!   thrust commands within the rotor limits, body drag and the first-order
//!   motor lag, shot with [`quad_dynamics::QuadModel::step_rotor_thrusts`] —
//!   the very integration the environment steps with.

use quad_dynamics::{GRAVITY_M_S2, QuadModel, QuadParams, StateVector};

use crate::error::Result;

/// The set the inputs of one interval must lie in.
#[derive(Clone, Debug, PartialEq)]
pub enum InputSet {
    /// Componentwise bounds `lo ≤ u ≤ hi`.
    Box {
        /// Lower bounds.
        lo: Vec<f64>,
        /// Upper bounds.
        hi: Vec<f64>,
    },
    /// A Euclidean ball `‖u‖ ≤ radius` (a second-order cone).
    Ball {
        /// The radius.
        radius: f64,
    },
}

/// Discrete dynamics for multiple shooting.
pub trait ShootingModel: Sync {
    /// Short name for reports and errors.
    fn name(&self) -> &'static str;
    /// State dimension; the state starts with position (3) and the velocity
    /// sits at [`ShootingModel::vel_index`].
    fn nx(&self) -> usize;
    /// Input dimension.
    fn nu(&self) -> usize;
    /// Index of the world velocity's x component in the state.
    fn vel_index(&self) -> usize;
    /// `F(x, u, dt_s)`, written into `out`.
    fn step(&self, x: &[f64], u: &[f64], dt_s: f64, out: &mut [f64]) -> Result<()>;
    /// Where the inputs must lie.
    fn input_set(&self) -> InputSet;
    /// Bounds on state components: `(index, lo, hi)`.
    fn state_bounds(&self) -> Vec<(usize, f64, f64)>;
    /// Typical magnitude of each state component (scales defects and
    /// steps).
    fn state_scale(&self) -> Vec<f64>;
    /// Typical magnitude of each input component.
    fn input_scale(&self) -> Vec<f64>;
    /// Sign of the finite-difference step for state component `i` at value
    /// `v` (`-1` where the component sits at a clamp above it).
    fn fd_sign_state(&self, _i: usize, _v: f64) -> f64 {
        1.0
    }
}

/// Point mass with a thrust-acceleration ball, gravity and isotropic linear
/// drag `−k·v`, integrated exactly for a piecewise-constant input.
#[derive(Clone, Debug, PartialEq)]
pub struct PointMassModel {
    /// Largest thrust acceleration (m/s²).
    pub accel_max_m_s2: f64,
    /// Drag rate `k` (1/s): drag acceleration `−k·v`.
    pub drag_per_s: f64,
}

impl PointMassModel {
    /// The relaxation of an airframe: all four rotors at their thrust limit
    /// in any direction (`a_max = 4·T_max/m`), with the smallest of the body
    /// drag coefficients acting on the whole velocity (`k = min(D)/m`).
    pub fn relaxation_of(params: &QuadParams) -> Self {
        let d_min = params
            .drag_n_s_m
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min);
        Self {
            accel_max_m_s2: 4.0 * params.rotor_thrust_limit_n() / params.mass_kg,
            drag_per_s: d_min.max(0.0) / params.mass_kg,
        }
    }

    /// Exact state after `t` seconds from `(p, v)` under thrust acceleration
    /// `a` (gravity and drag included).
    pub fn propagate(&self, p: [f64; 3], v: [f64; 3], a: [f64; 3], t: f64) -> ([f64; 3], [f64; 3]) {
        let k = self.drag_per_s;
        let g = [0.0, 0.0, -GRAVITY_M_S2];
        // φ1 = (1 − e^{−kt})/k, φ2 = (t − φ1)/k, with the k → 0 limits.
        let (e, phi1, phi2) = if k * t < 1e-6 {
            (
                1.0 - k * t,
                t - 0.5 * k * t * t,
                0.5 * t * t - k * t * t * t / 6.0,
            )
        } else {
            let e = (-k * t).exp();
            let phi1 = (1.0 - e) / k;
            (e, phi1, (t - phi1) / k)
        };
        let mut p1 = [0.0; 3];
        let mut v1 = [0.0; 3];
        for i in 0..3 {
            let w = a[i] + g[i];
            v1[i] = v[i] * e + w * phi1;
            p1[i] = p[i] + v[i] * phi1 + w * phi2;
        }
        (p1, v1)
    }
}

impl ShootingModel for PointMassModel {
    fn name(&self) -> &'static str {
        "point-mass"
    }
    fn nx(&self) -> usize {
        6
    }
    fn nu(&self) -> usize {
        3
    }
    fn vel_index(&self) -> usize {
        3
    }
    fn step(&self, x: &[f64], u: &[f64], dt_s: f64, out: &mut [f64]) -> Result<()> {
        let (p, v) = self.propagate(
            [x[0], x[1], x[2]],
            [x[3], x[4], x[5]],
            [u[0], u[1], u[2]],
            dt_s,
        );
        out[..3].copy_from_slice(&p);
        out[3..6].copy_from_slice(&v);
        Ok(())
    }
    fn input_set(&self) -> InputSet {
        InputSet::Ball {
            radius: self.accel_max_m_s2,
        }
    }
    fn state_bounds(&self) -> Vec<(usize, f64, f64)> {
        Vec::new()
    }
    fn state_scale(&self) -> Vec<f64> {
        vec![1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
    }
    fn input_scale(&self) -> Vec<f64> {
        vec![self.accel_max_m_s2 * 0.1; 3]
    }
}

/// The full quadrotor of `quad-dynamics`, commanded by single-rotor thrusts.
#[derive(Clone, Debug)]
pub struct QuadrotorModel {
    /// The airframe model the environment uses (its motor lag set to zero
    /// when [`QuadrotorModel::new`] was asked to drop it).
    pub model: QuadModel,
    /// Body-rate bounds (roll, pitch, yaw) (rad/s), or `None`.
    pub body_rate_max_rad_s: Option<[f64; 3]>,
}

impl QuadrotorModel {
    /// The airframe `params`, with its motor lag when `motor_lag` and its
    /// body-rate limits as state bounds when `body_rate_limits`.
    pub fn new(params: &QuadParams, motor_lag: bool, body_rate_limits: bool) -> Result<Self> {
        let mut p = params.clone();
        if !motor_lag {
            p.motor_tau_s = 0.0;
        }
        Ok(Self {
            model: QuadModel::new(p)?,
            body_rate_max_rad_s: body_rate_limits.then_some(params.body_rate_max_rad_s),
        })
    }
}

impl ShootingModel for QuadrotorModel {
    fn name(&self) -> &'static str {
        "quadrotor"
    }
    fn nx(&self) -> usize {
        quad_dynamics::STATE_DIM
    }
    fn nu(&self) -> usize {
        4
    }
    fn vel_index(&self) -> usize {
        7
    }
    fn step(&self, x: &[f64], u: &[f64], dt_s: f64, out: &mut [f64]) -> Result<()> {
        let xv = StateVector::from_column_slice(x);
        let y = self
            .model
            .step_rotor_thrusts(&xv, [u[0], u[1], u[2], u[3]], dt_s)?;
        out.copy_from_slice(y.as_slice());
        Ok(())
    }
    fn input_set(&self) -> InputSet {
        let (lo, hi) = self.model.rotor_thrust_range_n();
        InputSet::Box {
            lo: vec![lo; 4],
            hi: vec![hi; 4],
        }
    }
    fn state_bounds(&self) -> Vec<(usize, f64, f64)> {
        match self.body_rate_max_rad_s {
            Some(w) => (0..3).map(|i| (10 + i, -w[i], w[i])).collect(),
            None => Vec::new(),
        }
    }
    fn state_scale(&self) -> Vec<f64> {
        let mut s = vec![1.0; 17];
        for q in &mut s[3..7] {
            *q = 0.1;
        }
        for w in &mut s[13..17] {
            *w = 100.0;
        }
        s
    }
    fn input_scale(&self) -> Vec<f64> {
        vec![0.5; 4]
    }
    fn fd_sign_state(&self, i: usize, _v: f64) -> f64 {
        // Motor speeds are clamped to their upper limit after each
        // sub-step: difference downwards.
        if i >= 13 { -1.0 } else { 1.0 }
    }
}
