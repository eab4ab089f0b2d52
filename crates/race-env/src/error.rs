//! The error type of `race-env`.

/// Everything that can go wrong in `race-env`; each variant names the env,
/// gate or field at fault.
#[derive(Debug, thiserror::Error)]
pub enum RaceError {
    /// A track failed [`crate::Track::validate`].
    #[error("invalid track `{track}`: `{field}` {reason}")]
    InvalidTrack {
        /// The track's name.
        track: String,
        /// The offending field (e.g. `gates[3]`, `start`).
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// No built-in track has this name.
    #[error("unknown track `{name}` (built-in: circle, figure8, splits; or a path to a TOML file)")]
    UnknownTrack {
        /// The name asked for.
        name: String,
    },
    /// A configuration value is wrong.
    #[error("invalid configuration `{field}`: {reason}")]
    InvalidConfig {
        /// The field.
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// A buffer handed to the env has the wrong length.
    #[error("buffer `{what}` has length {got}, expected {expected}")]
    BufferLength {
        /// Which buffer.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Actual length.
        got: usize,
    },
    /// An action holds NaN or an infinite value; no env was stepped.
    #[error("non-finite action for env {env}: component {component} = {value}")]
    NonFiniteAction {
        /// The env.
        env: usize,
        /// Index of the action component (0 thrust, 1–3 body rates).
        component: usize,
        /// The value.
        value: f32,
    },
    /// The physics failed.
    #[error("dynamics: {0}")]
    Dynamics(#[from] quad_dynamics::QuadError),
    /// The renderer failed.
    #[error("renderer: {0}")]
    Render(#[from] gate_render::RenderError),
    /// A policy failed to produce actions.
    #[error("policy `{policy}`: {message}")]
    Policy {
        /// The policy's name.
        policy: String,
        /// What went wrong.
        message: String,
    },
    /// A file could not be read or written.
    #[error("I/O error on `{path}`: {message}")]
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

/// `Result` with [`RaceError`].
pub type Result<T, E = RaceError> = std::result::Result<T, E>;
