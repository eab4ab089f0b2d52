#![doc = include_str!("../README.md")]

pub mod camera;
pub mod error;
pub mod image;
pub mod renderer;
pub mod scene;

pub use camera::{CameraConfig, Pose, Projection};
pub use error::{RenderError, Result};
pub use image::ImageBatch;
pub use renderer::{BackendPreference, RenderSettings, Renderer, RendererConfig};
pub use scene::{DistractorConfig, GATE_BLUE, GateSpec, GateTruth, OrientedBox, RoomSpec, Scene};
