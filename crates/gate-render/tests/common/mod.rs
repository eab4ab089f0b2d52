//! Shared helpers of the rendering tests (not a test itself).
#![allow(dead_code, clippy::unwrap_used)]

use gate_render::{Gate, Pose, Renderer, RendererConfig};
use glam::{Quat, Vec3};

/// A renderer with the default 64×64 camera.
pub fn renderer() -> Renderer {
    Renderer::new(RendererConfig::default())
        .expect("a wgpu adapter (install mesa-vulkan-drivers libvulkan1)")
}

/// A body pose at `pos` pitched nose-down by the camera's up-tilt, so the
/// optical axis is level and points along +x.
pub fn level_camera_pose(renderer: &Renderer, pos: Vec3) -> Pose {
    Pose::new(
        pos,
        Quat::from_rotation_y(renderer.camera().uptilt_deg.to_radians()),
    )
}

/// Where the camera of `body` is in the world.
pub fn eye(renderer: &Renderer, body: &Pose) -> Vec3 {
    renderer.camera().camera_pose(body).position
}

/// A gate facing the traversal direction `yaw` (rad) at `pos`.
pub fn gate(pos: Vec3, yaw: f32) -> Gate {
    Gate::upright(pos.to_array(), yaw.to_degrees())
}

/// Whether an RGB pixel is "gate blue".
pub fn is_blue(p: [u8; 3]) -> bool {
    let [r, g, b] = p.map(|c| c as f32);
    b > 60.0 && b > 1.6 * r && b > 1.3 * g
}

/// HSV of an RGB pixel, each in [0, 1].
pub fn hsv(p: [u8; 3]) -> (f32, f32, f32) {
    let [r, g, b] = p.map(|c| c as f32 / 255.0);
    let mx = r.max(g).max(b);
    let mn = r.min(g).min(b);
    let d = mx - mn;
    let h = if d < 1e-6 {
        0.0
    } else if mx == r {
        ((g - b) / d).rem_euclid(6.0) / 6.0
    } else if mx == g {
        ((b - r) / d + 2.0) / 6.0
    } else {
        ((r - g) / d + 4.0) / 6.0
    };
    let s = if mx > 1e-6 { d / mx } else { 0.0 };
    (h, s, mx)
}
