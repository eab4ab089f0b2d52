//! Plain renderer settings (no GPU needed to hold or serialise them): the
//! backend choice, the renderer set-up and the per-batch image settings.

use serde::{Deserialize, Serialize};

use crate::camera::CameraConfig;
use crate::error::{RenderError, Result};

/// Which graphics backend to use.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum BackendPreference {
    /// A real GPU if there is one, otherwise Vulkan (lavapipe), otherwise
    /// GL/EGL (llvmpipe). Overridden by the environment variable
    /// `GATE_RENDER_BACKEND=vulkan|gl` (default).
    #[default]
    Auto,
    /// Vulkan only.
    Vulkan,
    /// OpenGL ES / EGL only.
    Gl,
}

/// Renderer set-up.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RendererConfig {
    /// The camera (resolution, field of view, mount).
    pub camera: CameraConfig,
    /// Backend choice (default: `Auto`).
    pub backend: BackendPreference,
    /// Cap on the atlas side in pixels, below the device limit; `None`
    /// uses the device limit (default: `None`). Mostly for tests of atlas
    /// splitting.
    pub max_atlas_side: Option<u32>,
    /// Cap on the readback buffer in bytes, below the device's
    /// `max_buffer_size`; `None` uses the device limit (default: `None`). A
    /// batch whose atlases exceed it is read back in several submissions.
    /// Mostly for tests of readback splitting.
    pub max_readback_bytes: Option<u64>,
}

/// Image disturbances applied in the fragment shader.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RenderSettings {
    /// Brightness scale: 1 leaves the image unchanged; the paper tests 0.5
    /// and 0.8 (default: 1).
    pub brightness: f32,
    /// Hue shift as a fraction of the hue wheel: 0 leaves the image
    /// unchanged, ±0.5 is half the wheel (default: 0).
    pub hue_shift: f32,
}

impl Default for RenderSettings {
    fn default() -> Self {
        Self {
            brightness: 1.0,
            hue_shift: 0.0,
        }
    }
}

impl RenderSettings {
    /// Errors on non-finite or negative brightness, or a non-finite hue.
    pub fn validate(&self) -> Result<()> {
        if !(self.brightness.is_finite() && self.brightness >= 0.0) {
            return Err(RenderError::InvalidConfig {
                field: "brightness",
                reason: format!("must be finite and >= 0, got {}", self.brightness),
            });
        }
        if !self.hue_shift.is_finite() {
            return Err(RenderError::InvalidConfig {
                field: "hue_shift",
                reason: format!("must be finite, got {}", self.hue_shift),
            });
        }
        Ok(())
    }
}
