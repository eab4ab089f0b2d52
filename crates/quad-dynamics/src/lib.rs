#![doc = include_str!("../README.md")]

/// The math types of this crate's API (`Vec3`, `Quat`, …), re-exported so a
/// project need not depend on the same `glam` version to use them.
pub use glam;

pub mod batch;
pub mod controller;
pub mod error;
pub mod integrator;
pub mod model;
pub mod params;

pub use controller::{PositionController, PositionControllerConfig, Reference};
pub use error::{QuadError, Result};
pub use integrator::Integrator;
pub use model::{Command, MAX_SUBSTEPS, QuadModel, QuadState, STATE_DIM, StateVector, StepOutput};
pub use params::{GRAVITY_M_S2, QuadParams};

/// A quadrotor: a shared model and its own state. The convenient handle for
/// single-vehicle use; batches use [`QuadModel::step_batch`] directly.
#[derive(Clone, Debug)]
pub struct Quadrotor {
    /// The airframe model (shared, immutable).
    pub model: std::sync::Arc<QuadModel>,
    /// The current state.
    pub state: QuadState,
    /// Simulated time since creation (s).
    pub time_s: f64,
}

impl Quadrotor {
    /// A quadrotor hovering at `pos_world` facing `yaw_rad`.
    pub fn hovering(params: QuadParams, pos_world: glam::DVec3, yaw_rad: f64) -> Result<Self> {
        let model = QuadModel::new(params)?;
        let state = model.hover_state(pos_world, yaw_rad);
        Ok(Self {
            model: std::sync::Arc::new(model),
            state,
            time_s: 0.0,
        })
    }

    /// Advances by one control step; see [`QuadModel::step`].
    pub fn step(&mut self, cmd: &Command, dt_s: f64) -> Result<StepOutput> {
        let out = self.model.step(&mut self.state, cmd, dt_s)?;
        self.time_s += dt_s;
        Ok(out)
    }
}
