//! Airframe parameters: [`QuadParams`], its named presets and its validation.
//!
//! Rotor `i` sits at `rotor_xy_m[i]` in the body frame (x forward, y left,
//! z up) and produces a thrust `T_i` along body +z and a reaction torque
//! `spin[i] · κ · T_i` about body +z. Thrust follows the quadratic curve
//! `T(ω) = c2·ω² + c1·ω + c0` of the motor speed `ω`, which follows its
//! command with a first-order lag of time constant `motor_tau_s`
//! (`0` means no lag: the speed jumps to its command).

use serde::{Deserialize, Serialize};

use crate::error::{QuadError, Result};

/// Standard gravity used by the whole workspace [m/s²] (world −z).
pub const GRAVITY_M_S2: f64 = 9.81;

/// Physical parameters of a quadrotor airframe and its low-level controller.
///
/// All fields are public and documented with their default (the
/// [`QuadParams::agile_flight`] preset). Load from TOML with
/// [`QuadParams::from_toml_str`] / [`QuadParams::from_toml_file`]; check with
/// [`QuadParams::validate`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct QuadParams {
    /// Name of the airframe (default: `"agile_flight"`).
    pub name: String,
    /// Total mass (kg) (default: 0.752).
    pub mass_kg: f64,
    /// Diagonal of the inertia tensor about the centre of mass [kg·m²]
    /// (default: [0.0025, 0.0021, 0.0043]).
    pub inertia_diag_kg_m2: [f64; 3],
    /// Rotor positions (x, y) in the body frame (m)
    /// (default: front-right, rear-left, front-left, rear-right at
    /// x = ±0.075, y = ±0.10).
    pub rotor_xy_m: [[f64; 2]; 4],
    /// Sign of each rotor's reaction torque about body +z: +1 or −1,
    /// alternating between diagonals (default: [−1, −1, +1, +1]).
    pub rotor_spin: [f64; 4],
    /// Thrust curve coefficients `[c2, c1, c0]` of `T(ω) = c2·ω² + c1·ω + c0`
    /// [N/(rad/s)², N/(rad/s), N] (default: [1.562522e-6, 0, 0]).
    pub thrust_coeffs: [f64; 3],
    /// Minimum motor speed [rad/s] (default: 150).
    pub motor_omega_min_rad_s: f64,
    /// Maximum motor speed [rad/s] (default: 2800).
    pub motor_omega_max_rad_s: f64,
    /// Per-rotor thrust cap (N), applied on top of the thrust curve
    /// (default: 8.5).
    pub rotor_thrust_max_n: f64,
    /// Yaw torque per unit of thrust κ (m) (default: 0.022).
    pub kappa_m: f64,
    /// First-order motor time constant (s); 0 means thrust is commanded
    /// directly with no lag. The lag is integrated in closed form, so any
    /// value is stable and exact whatever the sub-step (default: 0.033).
    pub motor_tau_s: f64,
    /// Body-rate command limits (roll, pitch, yaw) [rad/s]
    /// (default: [10, 10, 4]).
    pub body_rate_max_rad_s: [f64; 3],
    /// Linear drag coefficients in the body frame, `F_body = −D·v_body`
    /// [N·s/m] (default: [0.26, 0.26, 0.30]).
    pub drag_n_s_m: [f64; 3],
    /// Proportional gain of the body-rate controller (diagonal) [1/s]
    /// (default: [20, 20, 40]).
    pub rate_gain: [f64; 3],
    /// Largest integration sub-step (s) inside one control step
    /// (default: 0.0025).
    pub max_substep_s: f64,
}

impl Default for QuadParams {
    fn default() -> Self {
        Self::agile_flight()
    }
}

impl QuadParams {
    /// The racing quadrotor of the agile_flight simulator (the default):
    /// 0.752 kg, thrust-to-weight ≈ 4.6, 33 ms motor lag, linear drag.
    pub fn agile_flight() -> Self {
        Self {
            name: "agile_flight".into(),
            mass_kg: 0.752,
            inertia_diag_kg_m2: [0.0025, 0.0021, 0.0043],
            rotor_xy_m: [
                [0.075, -0.10],
                [-0.075, 0.10],
                [0.075, 0.10],
                [-0.075, -0.10],
            ],
            rotor_spin: [-1.0, -1.0, 1.0, 1.0],
            thrust_coeffs: [1.562522e-6, 0.0, 0.0],
            motor_omega_min_rad_s: 150.0,
            motor_omega_max_rad_s: 2800.0,
            rotor_thrust_max_n: 8.5,
            kappa_m: 0.022,
            motor_tau_s: 0.033,
            body_rate_max_rad_s: [10.0, 10.0, 4.0],
            drag_n_s_m: [0.26, 0.26, 0.30],
            rate_gain: [20.0, 20.0, 40.0],
            max_substep_s: 0.0025,
        }
    }

    /// Flightmare's default quadrotor: 0.73 kg, 0.17 m arms in X
    /// configuration, affine-quadratic thrust curve, almost no motor lag,
    /// no drag.
    pub fn flightmare() -> Self {
        let mass_kg = 0.73;
        let arm_m: f64 = 0.17;
        let l = arm_m / 2f64.sqrt();
        let base = mass_kg / 12.0 * arm_m * arm_m;
        Self {
            name: "flightmare".into(),
            mass_kg,
            inertia_diag_kg_m2: [base * 4.5, base * 4.5, base * 7.0],
            rotor_xy_m: [[l, -l], [-l, l], [l, l], [-l, -l]],
            rotor_spin: [-1.0, -1.0, 1.0, 1.0],
            thrust_coeffs: [1.3298e-6, 0.0038361, -1.769],
            motor_omega_min_rad_s: 150.0,
            motor_omega_max_rad_s: 2000.0,
            rotor_thrust_max_n: f64::INFINITY,
            kappa_m: 0.016,
            motor_tau_s: 0.0001,
            body_rate_max_rad_s: [6.0, 6.0, 6.0],
            drag_n_s_m: [0.0, 0.0, 0.0],
            rate_gain: [16.6, 16.6, 5.0],
            max_substep_s: 0.0025,
        }
    }

    /// The quadrotor of the time-optimal planning paper (CPC): 0.85 kg,
    /// 0.15 m arms, thrust-to-weight 3.3 with per-rotor thrust 0–6.88 N
    /// commanded directly (no motor lag), no drag.
    ///
    /// The thrust curve is a pure quadratic whose speed range maps exactly
    /// onto 0–6.88 N; with `motor_tau_s = 0` the motor speed is only an
    /// internal parametrisation of the commanded thrust. The rate gain,
    /// which the paper does not state, is our choice (20, 20, 10).
    pub fn cpc() -> Self {
        let arm_m: f64 = 0.15;
        let l = arm_m / 2f64.sqrt();
        let c2 = 1.562522e-6;
        Self {
            name: "cpc".into(),
            mass_kg: 0.85,
            inertia_diag_kg_m2: [0.001, 0.001, 0.0017],
            rotor_xy_m: [[l, -l], [-l, l], [l, l], [-l, -l]],
            rotor_spin: [-1.0, -1.0, 1.0, 1.0],
            thrust_coeffs: [c2, 0.0, 0.0],
            motor_omega_min_rad_s: 0.0,
            motor_omega_max_rad_s: (6.88f64 / c2).sqrt(),
            rotor_thrust_max_n: 6.88,
            kappa_m: 0.05,
            motor_tau_s: 0.0,
            body_rate_max_rad_s: [15.0, 15.0, 0.3],
            drag_n_s_m: [0.0, 0.0, 0.0],
            rate_gain: [20.0, 20.0, 10.0],
            max_substep_s: 0.0025,
        }
    }

    /// A preset by name: `agile_flight`, `flightmare` or `cpc`.
    pub fn preset(name: &str) -> Result<Self> {
        match name {
            "agile_flight" => Ok(Self::agile_flight()),
            "flightmare" => Ok(Self::flightmare()),
            "cpc" => Ok(Self::cpc()),
            other => Err(QuadError::UnknownPreset {
                name: other.to_string(),
            }),
        }
    }

    /// Names of all presets, in the order of [`QuadParams::preset`].
    pub const PRESETS: [&'static str; 3] = ["agile_flight", "flightmare", "cpc"];

    /// Thrust of one rotor at motor speed `omega_rad_s` (N), from the thrust
    /// curve only (no clamping).
    pub fn thrust_curve_n(&self, omega_rad_s: f64) -> f64 {
        let [c2, c1, c0] = self.thrust_coeffs;
        (c2 * omega_rad_s + c1) * omega_rad_s + c0
    }

    /// Smallest thrust one rotor can produce (N) (at the minimum speed,
    /// never negative).
    pub fn rotor_thrust_min_n(&self) -> f64 {
        self.thrust_curve_n(self.motor_omega_min_rad_s).max(0.0)
    }

    /// Largest thrust one rotor can produce (N): the thrust curve at the
    /// maximum speed, capped by `rotor_thrust_max_n`.
    pub fn rotor_thrust_limit_n(&self) -> f64 {
        self.thrust_curve_n(self.motor_omega_max_rad_s)
            .min(self.rotor_thrust_max_n)
    }

    /// Thrust-to-weight ratio with all rotors at their maximum thrust.
    pub fn thrust_to_weight(&self) -> f64 {
        4.0 * self.rotor_thrust_limit_n() / (self.mass_kg * GRAVITY_M_S2)
    }

    /// Checks every field; the error names the first field that is wrong.
    pub fn validate(&self) -> Result<()> {
        let bad =
            |field: &'static str, reason: String| Err(QuadError::InvalidParams { field, reason });
        if !(self.mass_kg.is_finite() && self.mass_kg > 0.0) {
            return bad(
                "mass_kg",
                format!("must be positive and finite, got {}", self.mass_kg),
            );
        }
        if self
            .inertia_diag_kg_m2
            .iter()
            .any(|j| !(j.is_finite() && *j > 0.0))
        {
            return bad(
                "inertia_diag_kg_m2",
                format!(
                    "must be positive and finite, got {:?}",
                    self.inertia_diag_kg_m2
                ),
            );
        }
        if self.rotor_xy_m.iter().flatten().any(|v| !v.is_finite()) {
            return bad(
                "rotor_xy_m",
                format!("must be finite, got {:?}", self.rotor_xy_m),
            );
        }
        if self.rotor_spin.iter().any(|s| *s != 1.0 && *s != -1.0) {
            return bad(
                "rotor_spin",
                format!("each must be +1 or -1, got {:?}", self.rotor_spin),
            );
        }
        if self.thrust_coeffs.iter().any(|c| !c.is_finite()) || self.thrust_coeffs[0] <= 0.0 {
            return bad(
                "thrust_coeffs",
                format!("must be finite with c2 > 0, got {:?}", self.thrust_coeffs),
            );
        }
        if !(self.motor_omega_min_rad_s.is_finite() && self.motor_omega_min_rad_s >= 0.0) {
            return bad(
                "motor_omega_min_rad_s",
                format!(
                    "must be finite and >= 0, got {}",
                    self.motor_omega_min_rad_s
                ),
            );
        }
        if !(self.motor_omega_max_rad_s.is_finite()
            && self.motor_omega_max_rad_s > self.motor_omega_min_rad_s)
        {
            return bad(
                "motor_omega_max_rad_s",
                format!(
                    "must be finite and above motor_omega_min_rad_s ({}), got {}",
                    self.motor_omega_min_rad_s, self.motor_omega_max_rad_s
                ),
            );
        }
        // The thrust curve must increase over the speed range, or the speed
        // command cannot be recovered from a thrust command.
        let [c2, c1, _] = self.thrust_coeffs;
        if 2.0 * c2 * self.motor_omega_min_rad_s + c1 < 0.0 {
            return bad(
                "thrust_coeffs",
                "thrust curve decreases at motor_omega_min_rad_s".to_string(),
            );
        }
        if self.rotor_thrust_max_n.is_nan() || self.rotor_thrust_max_n <= 0.0 {
            return bad(
                "rotor_thrust_max_n",
                format!("must be positive, got {}", self.rotor_thrust_max_n),
            );
        }
        if self.rotor_thrust_limit_n() <= self.rotor_thrust_min_n() {
            return bad(
                "rotor_thrust_max_n",
                format!(
                    "thrust range is empty: min {} N, max {} N",
                    self.rotor_thrust_min_n(),
                    self.rotor_thrust_limit_n()
                ),
            );
        }
        if self.thrust_to_weight() <= 1.0 {
            return bad(
                "rotor_thrust_max_n",
                format!(
                    "thrust-to-weight {:.3} cannot hover",
                    self.thrust_to_weight()
                ),
            );
        }
        if 4.0 * self.rotor_thrust_min_n() >= self.mass_kg * GRAVITY_M_S2 {
            return bad(
                "motor_omega_min_rad_s",
                "minimum thrust exceeds the weight: the airframe cannot hover".to_string(),
            );
        }
        if !(self.kappa_m.is_finite() && self.kappa_m > 0.0) {
            return bad(
                "kappa_m",
                format!("must be positive and finite, got {}", self.kappa_m),
            );
        }
        if !(self.motor_tau_s.is_finite() && self.motor_tau_s >= 0.0) {
            return bad(
                "motor_tau_s",
                format!("must be finite and >= 0, got {}", self.motor_tau_s),
            );
        }
        if self
            .body_rate_max_rad_s
            .iter()
            .any(|r| !(r.is_finite() && *r > 0.0))
        {
            return bad(
                "body_rate_max_rad_s",
                format!(
                    "must be positive and finite, got {:?}",
                    self.body_rate_max_rad_s
                ),
            );
        }
        if self
            .drag_n_s_m
            .iter()
            .any(|d| !(d.is_finite() && *d >= 0.0))
        {
            return bad(
                "drag_n_s_m",
                format!("must be finite and >= 0, got {:?}", self.drag_n_s_m),
            );
        }
        if self.rate_gain.iter().any(|k| !(k.is_finite() && *k > 0.0)) {
            return bad(
                "rate_gain",
                format!("must be positive and finite, got {:?}", self.rate_gain),
            );
        }
        if !(self.max_substep_s.is_finite() && (1e-5..=0.1).contains(&self.max_substep_s)) {
            return Err(QuadError::InvalidParams {
                field: "max_substep_s",
                reason: format!(
                    "must be between 1e-5 and 0.1 s (RK4 sub-step), got {}",
                    self.max_substep_s
                ),
            });
        }
        let det = self.allocation().determinant();
        let scale = self.kappa_m
            * self
                .rotor_xy_m
                .iter()
                .flatten()
                .map(|v| v.abs())
                .fold(0.0, f64::max)
                .powi(2);
        if !det.is_finite() || det.abs() <= 1e-9 * scale {
            return bad(
                "rotor_xy_m",
                format!(
                    "allocation matrix is singular (det {det:e}): check rotor positions and spins"
                ),
            );
        }
        Ok(())
    }

    /// Allocation matrix `A` with `[ΣT, τx, τy, τz]ᵀ = A·[T0, T1, T2, T3]ᵀ`.
    pub fn allocation(&self) -> nalgebra::Matrix4<f64> {
        let mut a = nalgebra::Matrix4::zeros();
        for i in 0..4 {
            let [x, y] = self.rotor_xy_m[i];
            a[(0, i)] = 1.0;
            a[(1, i)] = y;
            a[(2, i)] = -x;
            a[(3, i)] = self.kappa_m * self.rotor_spin[i];
        }
        a
    }

    /// Parses TOML; missing fields take the default preset's value.
    pub fn from_toml_str(text: &str) -> Result<Self> {
        let params: Self = toml::from_str(text).map_err(|e| QuadError::Toml {
            path: None,
            message: e.to_string(),
        })?;
        params.validate()?;
        Ok(params)
    }

    /// Reads and validates a TOML airframe file.
    pub fn from_toml_file(path: impl AsRef<std::path::Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| QuadError::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        let params: Self = toml::from_str(&text).map_err(|e| QuadError::Toml {
            path: Some(path.display().to_string()),
            message: e.to_string(),
        })?;
        params.validate()?;
        Ok(params)
    }

    /// Serialises to TOML.
    pub fn to_toml_string(&self) -> Result<String> {
        toml::to_string(self).map_err(|e| QuadError::Toml {
            path: None,
            message: e.to_string(),
        })
    }
}
