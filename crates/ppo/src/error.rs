//! The error type of `ppo`.

/// Everything that can go wrong while training.
#[derive(Debug, thiserror::Error)]
pub enum PpoError {
    /// A candle operation failed.
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
    /// The model failed.
    #[error("model: {0}")]
    Model(#[from] policy_tcn::PolicyError),
    /// The environment failed.
    #[error("environment: {0}")]
    Env(#[from] race_env::RaceError),
    /// A bad configuration.
    #[error("invalid configuration: {0}")]
    Config(String),
    /// The loss became NaN or infinite; training stopped.
    #[error(
        "non-finite loss {value} at iteration {iteration}; training stopped (keep the last good checkpoint)"
    )]
    NonFiniteLoss {
        /// The iteration.
        iteration: usize,
        /// The loss value.
        value: f32,
    },
    /// Writing the log failed.
    #[error("log I/O: {0}")]
    Io(String),
}

/// `Result` with [`PpoError`].
pub type Result<T, E = PpoError> = std::result::Result<T, E>;
