//! The error type of `byol-encoder`.

/// Everything that can go wrong in `byol-encoder`.
#[derive(Debug, thiserror::Error)]
pub enum EncoderError {
    /// A candle operation failed.
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
    /// A bad configuration field.
    #[error("invalid encoder configuration: `{field}` {reason}")]
    Config {
        /// The field.
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// Images that do not match what the encoder was built for.
    #[error("images: expected {expected}, got {got}")]
    Images {
        /// What the encoder expects.
        expected: String,
        /// What it was given.
        got: String,
    },
    /// Inputs of inconsistent sizes (labels vs images, views vs batch…).
    #[error("{what}: expected {expected}, got {got}")]
    Shape {
        /// Which input.
        what: String,
        /// What was expected.
        expected: String,
        /// What was given.
        got: String,
    },
    /// A checkpoint lacks a tensor the model needs.
    #[error("checkpoint `{path}` has no tensor `{name}`")]
    MissingTensor {
        /// Tensor name.
        name: String,
        /// The file.
        path: String,
    },
    /// A weight holds NaN or infinite values (in a checkpoint being loaded,
    /// or in a model being saved: nothing is written then).
    #[error("tensor `{name}` of `{path}` holds {count} non-finite values")]
    NonFiniteTensor {
        /// Tensor name.
        name: String,
        /// The file.
        path: String,
        /// How many values are NaN or infinite.
        count: usize,
    },
    /// A checkpoint tensor has the wrong shape for the configuration.
    #[error("checkpoint tensor `{name}` has shape {got:?}, the configuration expects {expected:?}")]
    TensorShape {
        /// Tensor name.
        name: String,
        /// Shape the configuration implies.
        expected: Vec<usize>,
        /// Shape in the file.
        got: Vec<usize>,
    },
    /// A training loss became NaN or infinite.
    #[error("non-finite {what} loss ({value}) at step {step}; the last good checkpoint is kept")]
    NonFiniteLoss {
        /// Which loss.
        what: &'static str,
        /// Its value.
        value: f32,
        /// Training step.
        step: usize,
    },
    /// A dataset file is missing, truncated or inconsistent.
    #[error("dataset `{path}`: {reason}")]
    Dataset {
        /// The file or directory.
        path: String,
        /// What is wrong.
        reason: String,
    },
    /// A file could not be read or written.
    #[error("I/O error on `{path}`: {message}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        message: String,
    },
}

impl EncoderError {
    /// An [`EncoderError::Io`] for `path`.
    pub fn io(path: impl AsRef<std::path::Path>, e: impl std::fmt::Display) -> Self {
        Self::Io {
            path: path.as_ref().display().to_string(),
            message: e.to_string(),
        }
    }
}

/// `Result` with [`EncoderError`].
pub type Result<T, E = EncoderError> = std::result::Result<T, E>;
