//! The error type of `quad-dynamics`.

/// Everything that can go wrong in `quad-dynamics`. Each variant names the
/// offending field, value or index.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum QuadError {
    /// A parameter failed [`crate::QuadParams::validate`].
    #[error("invalid airframe parameter `{field}`: {reason}")]
    InvalidParams {
        /// Name of the field in [`crate::QuadParams`].
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// No preset has this name.
    #[error("unknown airframe preset `{name}` (expected one of agile_flight, flightmare, cpc)")]
    UnknownPreset {
        /// The name asked for.
        name: String,
    },
    /// A command holds NaN or an infinite value.
    #[error("non-finite command: `{field}` = {value}")]
    NonFiniteCommand {
        /// Which part of the command (e.g. `thrust_m_s2`, `body_rates_rad_s[1]`).
        field: String,
        /// The offending value.
        value: f32,
    },
    /// A state given to the simulator holds NaN or an infinite value.
    #[error("non-finite state: `{field}`")]
    NonFiniteInitialState {
        /// Which part of the state.
        field: &'static str,
    },
    /// Integration produced a non-finite state; the state was left as it
    /// was before the step.
    #[error(
        "integration produced a non-finite state (`{field}`) at control step dt {dt_s} s; state left unchanged"
    )]
    NonFiniteState {
        /// Which part of the state became non-finite.
        field: &'static str,
        /// The control step that was attempted.
        dt_s: f64,
    },
    /// One control step would take more than the sub-step limit.
    #[error(
        "time step {dt_s} s needs more than {limit} sub-steps of {max_substep_s} s: split it into shorter steps"
    )]
    TooManySubsteps {
        /// The time step given.
        dt_s: f64,
        /// The airframe's largest sub-step.
        max_substep_s: f64,
        /// The limit ([`crate::model::MAX_SUBSTEPS`]).
        limit: usize,
    },
    /// The control time step is not positive and finite.
    #[error("invalid time step {dt_s} s: must be positive and finite")]
    InvalidTimeStep {
        /// The time step given.
        dt_s: f64,
    },
    /// The lengths of batch buffers disagree.
    #[error("batch length mismatch: {what} has {got} entries, expected {expected}")]
    BatchLength {
        /// Which buffer.
        what: &'static str,
        /// Expected length (the number of quadrotors).
        expected: usize,
        /// Length given.
        got: usize,
    },
    /// One quadrotor of a batch failed; the others were stepped normally.
    #[error("quadrotor {index} of the batch: {source}")]
    InBatch {
        /// Index of the failing quadrotor.
        index: usize,
        /// Its error.
        #[source]
        source: Box<QuadError>,
    },
    /// A file could not be read.
    #[error("cannot read `{path}`: {message}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        message: String,
    },
    /// TOML could not be parsed or written.
    #[error("TOML error{}: {message}", path.as_ref().map(|p| format!(" in `{p}`")).unwrap_or_default())]
    Toml {
        /// The file, when reading one.
        path: Option<String>,
        /// The parser's message.
        message: String,
    },
}

/// `Result` with [`QuadError`].
pub type Result<T, E = QuadError> = std::result::Result<T, E>;
