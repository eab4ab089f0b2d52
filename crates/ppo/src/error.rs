//! The error type of `ppo`.

/// Everything that can go wrong while training.
#[derive(Debug, thiserror::Error)]
pub enum PpoError {
    /// A candle operation failed.
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
    /// The environment failed (its own error type, boxed).
    #[error("environment: {0}")]
    Env(Box<dyn std::error::Error + Send + Sync>),
    /// The model failed (its own error type, boxed).
    #[error("model: {0}")]
    Model(Box<dyn std::error::Error + Send + Sync>),
    /// A bad configuration.
    #[error("invalid configuration: {0}")]
    Config(String),
    /// A buffer of the wrong length.
    #[error("{what}: expected {expected} floats, got {got}")]
    Shape {
        /// What was passed.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Actual length.
        got: usize,
    },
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

impl PpoError {
    /// Wraps a model's own error.
    pub fn model(e: impl std::error::Error + Send + Sync + 'static) -> Self {
        PpoError::Model(Box::new(e))
    }
}

/// `Result` with [`PpoError`].
pub type Result<T, E = PpoError> = std::result::Result<T, E>;
