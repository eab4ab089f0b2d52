//! A geometric position controller that outputs the paper's command
//! (mass-normalised collective thrust + body rates).
//!
//! ```text
//! a_des = a_ref + Kp·(p_ref − p) + Kd·(v_ref − v) − g      (tilt-limited)
//! z_des = a_des/|a_des|,  x_c = [cos ψ, sin ψ, 0]
//! y_des = z_des × x_c / |…|,  x_des = y_des × z_des,  R_des = [x_des y_des z_des]
//! e_R   = ½ vee(R_desᵀR − RᵀR_des)
//! ω_cmd = −K_att·e_R,        thrust = a_des · (R e_z)
//! ```
//!
//! It is the low-level half of `race-env`'s baseline racing controller and
//! flies the `maneuver` example; it is not tuned for minimum time.

use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};

use crate::model::{Command, QuadState};
use crate::params::GRAVITY_M_S2;

/// Gains and limits of [`PositionController`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PositionControllerConfig {
    /// Position gain per axis [1/s²] (default: [6, 6, 8]).
    pub kp: [f64; 3],
    /// Velocity gain per axis [1/s] (default: [4, 4, 5]).
    pub kd: [f64; 3],
    /// Attitude gain (roll, pitch, yaw) [1/s] (default: [10, 10, 4]).
    pub k_att: [f64; 3],
    /// Largest tilt of the thrust axis from vertical (rad) (default: 1.2).
    pub max_tilt_rad: f64,
}

impl Default for PositionControllerConfig {
    fn default() -> Self {
        Self {
            kp: [6.0, 6.0, 8.0],
            kd: [4.0, 4.0, 5.0],
            k_att: [10.0, 10.0, 4.0],
            max_tilt_rad: 1.2,
        }
    }
}

/// A reference point for [`PositionController`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Reference {
    /// Desired position (m).
    pub pos_world: DVec3,
    /// Desired velocity [m/s].
    pub vel_world: DVec3,
    /// Feed-forward acceleration [m/s²].
    pub acc_world: DVec3,
    /// Desired heading (rad).
    pub yaw_rad: f64,
}

/// Geometric position/attitude controller; see the module docs.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PositionController {
    /// Its gains.
    pub cfg: PositionControllerConfig,
}

impl PositionController {
    /// A controller with the given gains.
    pub fn new(cfg: PositionControllerConfig) -> Self {
        Self { cfg }
    }

    /// Desired acceleration including gravity compensation, tilt-limited.
    pub fn desired_accel(&self, s: &QuadState, r: &Reference) -> DVec3 {
        let kp = DVec3::from_array(self.cfg.kp);
        let kd = DVec3::from_array(self.cfg.kd);
        let mut a =
            r.acc_world + kp * (r.pos_world - s.pos_world) + kd * (r.vel_world - s.vel_world);
        a.z += GRAVITY_M_S2;
        // Keep some upward thrust and limit the tilt.
        a.z = a.z.max(0.2 * GRAVITY_M_S2);
        let horiz = DVec3::new(a.x, a.y, 0.0);
        let max_h = a.z * self.cfg.max_tilt_rad.tan();
        if horiz.length() > max_h {
            let h = horiz.normalize() * max_h;
            a.x = h.x;
            a.y = h.y;
        }
        a
    }

    /// The command that steers toward `reference` from state `s`.
    pub fn command(&self, s: &QuadState, reference: &Reference) -> Command {
        let a = self.desired_accel(s, reference);
        self.command_from_accel(s, a, reference.yaw_rad)
    }

    /// The command that realises desired acceleration `acc_des` (gravity
    /// compensation included) with heading `yaw_rad`.
    pub fn command_from_accel(&self, s: &QuadState, acc_des: DVec3, yaw_rad: f64) -> Command {
        let r = DMat3::from_quat(s.quat_world_from_body);
        let z_des = acc_des.normalize_or(DVec3::Z);
        let x_c = DVec3::new(yaw_rad.cos(), yaw_rad.sin(), 0.0);
        let y_des = z_des.cross(x_c).normalize_or(r.y_axis);
        let x_des = y_des.cross(z_des);
        let r_des = DMat3::from_cols(x_des, y_des, z_des);
        let e = r_des.transpose() * r - r.transpose() * r_des;
        // vee of a skew-symmetric matrix: (m32, m13, m21); glam is column-major.
        let e_r = 0.5 * DVec3::new(e.y_axis.z, e.z_axis.x, e.x_axis.y);
        let k = DVec3::from_array(self.cfg.k_att);
        let rates = -k * e_r;
        let thrust = acc_des.dot(r.z_axis).max(0.0);
        Command::CollectiveThrustBodyRates {
            thrust_m_s2: thrust as f32,
            body_rates_rad_s: [rates.x as f32, rates.y as f32, rates.z as f32],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{QuadModel, QuadParams};

    #[test]
    fn reaches_a_setpoint_two_metres_away() {
        let model = QuadModel::new(QuadParams::agile_flight()).unwrap();
        let mut s = model.hover_state(DVec3::new(0.0, 0.0, 1.0), 0.0);
        let ctrl = PositionController::default();
        let r = Reference {
            pos_world: DVec3::new(2.0, -1.0, 2.0),
            yaw_rad: 0.5,
            ..Default::default()
        };
        for _ in 0..250 {
            let c = ctrl.command(&s, &r);
            model.step(&mut s, &c, 0.02).unwrap();
        }
        assert!(
            (s.pos_world - r.pos_world).length() < 0.02,
            "{:?}",
            s.pos_world
        );
        let (yaw, _, _) = s.quat_world_from_body.to_euler(glam::EulerRot::ZYX);
        assert!((yaw - 0.5).abs() < 0.02, "yaw {yaw}");
    }
}
