#![doc = include_str!("../README.md")]

/// The math types of this crate's API (`Vec3`, `Quat`, …), re-exported so a
/// project need not depend on the same `glam` version to use them.
pub use glam;

pub mod camera;
pub mod error;
pub mod image;
#[cfg(feature = "gpu")]
pub mod renderer;
pub mod scene;
pub mod settings;

pub use camera::{CameraConfig, Pose, Projection};
pub use error::{RenderError, Result};
pub use image::ImageBatch;
#[cfg(feature = "gpu")]
pub use renderer::Renderer;
pub use scene::{
    DistractorConfig, GATE_BLUE, Gate, GateTruth, OrientedBox, RoomColors, Scene, WorldBox,
};
pub use settings::{BackendPreference, RenderSettings, RendererConfig};
