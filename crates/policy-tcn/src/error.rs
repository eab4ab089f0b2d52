//! The error type of `policy-tcn`.

/// Everything that can go wrong in `policy-tcn`.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// A candle operation failed.
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
    /// A building block from `ppo` failed.
    #[error("ppo: {0}")]
    Ppo(#[from] ppo::PpoError),
    /// A bad configuration.
    #[error("invalid configuration: {0}")]
    Config(String),
    /// An input of the wrong size.
    #[error("{what}: expected {expected}, got {got}")]
    Shape {
        /// Which input.
        what: String,
        /// What was expected.
        expected: String,
        /// What was given.
        got: String,
    },
    /// A tensor holds NaN or an infinite value (or a normaliser variance is
    /// negative): loading or saving it would fly a broken model.
    #[error("tensor `{name}` of `{path}` {what}")]
    NonFiniteTensor {
        /// Tensor name.
        name: String,
        /// The file.
        path: String,
        /// What is wrong (e.g. `holds 3 non-finite values`).
        what: String,
    },
    /// A checkpoint lacks a tensor the model needs.
    #[error("checkpoint `{path}` has no tensor `{name}`")]
    MissingTensor {
        /// Tensor name.
        name: String,
        /// The file.
        path: String,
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
    /// Two parts that must agree do not (a student checkpoint and its
    /// encoder or env).
    #[error("incompatible {what}: student has {student}, but {other}")]
    Incompatible {
        /// What disagrees.
        what: String,
        /// The student's side.
        student: String,
        /// The other side.
        other: String,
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

/// `Result` with [`PolicyError`].
pub type Result<T, E = PolicyError> = std::result::Result<T, E>;
