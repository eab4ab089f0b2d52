#![doc = include_str!("../README.md")]

pub mod analytic;
pub mod error;
pub mod model;
pub mod plan;
pub mod scp;

pub use error::{PlannerError, Result};
pub use model::{InputSet, PointMassModel, QuadrotorModel, ShootingModel};
pub use plan::{
    Initialisation, PlannerConfig, Sample, TimeOptimalPlan, Validation, plan, point_mass_lap,
};
pub use scp::{ScpReport, ScpSettings, Trajectory};
