//! The error type of `race-planner`.

/// Everything that can go wrong while planning; each variant names what was
/// at fault.
#[derive(Debug, thiserror::Error)]
pub enum PlannerError {
    /// A planner setting is out of range.
    #[error("invalid planner setting `{field}`: {reason}")]
    InvalidConfig {
        /// The field of [`crate::PlannerConfig`].
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// The limits leave nothing to fly in (e.g. a world box narrower than
    /// the drone and its margin).
    #[error("infeasible limits on track `{track}`: {reason}")]
    InfeasibleLimits {
        /// The track's name.
        track: String,
        /// Why.
        reason: String,
    },
    /// A gate cannot be reached: its opening, shrunk by the drone radius,
    /// is empty, or it lies outside the flyable volume.
    #[error("gate {gate} of track `{track}` cannot be passed: {reason}")]
    UnreachableGate {
        /// The track's name.
        track: String,
        /// Index of the gate.
        gate: usize,
        /// Why.
        reason: String,
    },
    /// The convex sub-problem of an iteration failed in the solver.
    #[error("{model} sub-problem at iteration {iteration}: Clarabel returned {status}")]
    Solver {
        /// Which model was being planned (`point-mass` or `quadrotor`).
        model: &'static str,
        /// Sequential-convex iteration.
        iteration: usize,
        /// Clarabel's status.
        status: String,
    },
    /// The iterations ran out before the dynamics were satisfied.
    #[error(
        "{model} plan did not converge in {iterations} iterations: largest dynamics defect {defect:.3e} (tolerance {tolerance:.1e})"
    )]
    NotConverged {
        /// Which model.
        model: &'static str,
        /// Iterations run.
        iterations: usize,
        /// Largest scaled dynamics defect left.
        defect: f64,
        /// The tolerance asked for.
        tolerance: f64,
    },
    /// The converged plan still touches a frame or the world box after the
    /// allowed keep-out refinements.
    #[error("plan still collides after {rounds} keep-out rounds: {what}")]
    Collision {
        /// Refinement rounds run.
        rounds: usize,
        /// What it touches.
        what: String,
    },
    /// The airframe was rejected by `quad-dynamics`.
    #[error(transparent)]
    Dynamics(#[from] quad_dynamics::QuadError),
    /// The track was rejected by `race-env`.
    #[error(transparent)]
    Track(#[from] race_env::RaceError),
}

/// Result alias of `race-planner`.
pub type Result<T> = std::result::Result<T, PlannerError>;
