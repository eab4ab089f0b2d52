//! The error type of `gate-render`.

/// Everything that can go wrong in `gate-render`; each variant names the
/// offending value.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// Image width or height is zero or absurdly large.
    #[error("invalid camera resolution: {field} = {value} (must be 1..={max})")]
    InvalidResolution {
        /// `width` or `height`.
        field: &'static str,
        /// The value given.
        value: u32,
        /// Largest accepted value.
        max: u32,
    },
    /// Horizontal field of view outside (0°, 180°).
    #[error("invalid horizontal field of view {hfov_deg}° (must be in (0, 180))")]
    InvalidFieldOfView {
        /// The value given (degrees).
        hfov_deg: f32,
    },
    /// Some other configuration value is wrong.
    #[error("invalid configuration `{field}`: {reason}")]
    InvalidConfig {
        /// The field.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// A camera pose is non-finite or its rotation is not a unit quaternion.
    #[error("camera pose {index} of the batch is non-finite or not a unit rotation")]
    NonFinitePose {
        /// Index of the pose in the batch.
        index: usize,
    },
    /// A gate pose is non-finite or its rotation is not a unit quaternion.
    #[error("gate {index} has a non-finite pose or a non-unit rotation")]
    NonFiniteGate {
        /// Index of the gate in the scene.
        index: usize,
    },
    /// A render call with no views.
    #[error("empty batch: at least one camera pose is needed")]
    EmptyBatch,
    /// An image buffer does not have the expected size.
    #[error("image buffer size mismatch: expected {expected} bytes ({what}), got {got}")]
    BufferSize {
        /// What the buffer should hold.
        what: String,
        /// Expected length.
        expected: usize,
        /// Actual length.
        got: usize,
    },
    /// No graphics adapter could be found.
    #[error(
        "no graphics adapter found ({details}). On CPU-only machines install Mesa's software \
         Vulkan driver (Debian/Ubuntu: `apt-get install mesa-vulkan-drivers libvulkan1`) or \
         EGL/llvmpipe (`apt-get install libegl-mesa0 libgl1-mesa-dri`)"
    )]
    NoAdapter {
        /// What wgpu reported.
        details: String,
    },
    /// The device could not be created or was lost, or a GPU operation failed.
    #[error("GPU error: {0}")]
    Gpu(String),
    /// Reading or writing a file failed.
    #[error("I/O error on `{path}`: {message}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        message: String,
    },
    /// PNG encoding or decoding failed.
    #[error("PNG error on `{path}`: {message}")]
    Png {
        /// The file.
        path: String,
        /// The codec's message.
        message: String,
    },
}

/// `Result` with [`RenderError`].
pub type Result<T, E = RenderError> = std::result::Result<T, E>;
