//! Pinhole camera mounted on the drone body, and projection of world points.
//!
//! Frames: world z-up; body x forward, y left, z up; the camera looks along
//! body x tilted **up** by `uptilt_deg` about body y. Image coordinates:
//! pixel `(u, v)` with `u` to the right and `v` down, `(0, 0)` the top-left
//! corner of the top-left pixel, so pixel `(i, j)` has its centre at
//! `(i + 0.5, j + 0.5)`. Normalised coordinates are `((u − W/2)/(W/2),
//! (v − H/2)/(H/2))`: `[−1, 1]²` covers the frame, `(0, 0)` is its centre.
//!
//! # Defaults, and why
//!
//! 64×64 pixels, 90° horizontal field of view, 30° up-tilt. A racing drone
//! accelerates by pitching forward (often 40–60° at speed); with a level
//! camera the image would fill with floor exactly when the next gate matters
//! most. FPV racers tilt their cameras up by 20–40° for this reason; 30° keeps
//! the gate ahead near the image centre in fast forward flight while a
//! hovering drone still sees gates 15° below its horizon (the frame spans
//! ±45° vertically at 1:1 aspect). 90° is wide enough to see the next gate
//! during turns without shrinking a gate 5 m away below a few pixels at 64 px.

use glam::{Mat4, Quat, Vec2, Vec3};
use serde::{Deserialize, Serialize};

use crate::error::{RenderError, Result};

/// Largest accepted image side (pixels).
pub const MAX_RESOLUTION: u32 = 4096;

/// A rigid pose: rotation from the local frame to the world, and position.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position of the frame's origin in the world (m).
    pub position: Vec3,
    /// Rotation world-from-local (unit quaternion).
    pub rotation: Quat,
}

impl Default for Pose {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Pose {
    /// The identity pose at the origin.
    pub const IDENTITY: Self = Self {
        position: Vec3::ZERO,
        rotation: Quat::IDENTITY,
    };

    /// A pose from position and rotation.
    pub fn new(position: Vec3, rotation: Quat) -> Self {
        Self { position, rotation }
    }

    /// An upright pose at `position` with heading `yaw_rad` about world z.
    pub fn from_yaw(position: Vec3, yaw_rad: f32) -> Self {
        Self {
            position,
            rotation: Quat::from_rotation_z(yaw_rad),
        }
    }

    /// Maps a point from the local frame to the world.
    pub fn transform_point(&self, p_local: Vec3) -> Vec3 {
        self.position + self.rotation * p_local
    }

    /// Maps a world point into the local frame.
    pub fn inverse_transform_point(&self, p_world: Vec3) -> Vec3 {
        self.rotation.inverse() * (p_world - self.position)
    }

    /// Whether position and rotation are finite and the rotation is a unit
    /// quaternion (to within 1e-3).
    pub fn is_valid(&self) -> bool {
        self.position.is_finite()
            && self.rotation.is_finite()
            && (self.rotation.length() - 1.0).abs() < 1e-3
    }
}

/// Intrinsics and body mount of the camera.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraConfig {
    /// Image width in pixels (default: 64).
    pub width: u32,
    /// Image height in pixels (default: 64).
    pub height: u32,
    /// Horizontal field of view in degrees, in (0, 180) (default: 90).
    pub hfov_deg: f32,
    /// Up-tilt of the optical axis above body x, in degrees (default: 30).
    pub uptilt_deg: f32,
    /// Camera position in the body frame (m) (default: [0.1, 0, 0.03]).
    pub mount_offset_m: [f32; 3],
    /// Near clipping distance (m) (default: 0.05).
    pub near_m: f32,
    /// Far clipping distance (m) (default: 60).
    pub far_m: f32,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            width: 64,
            height: 64,
            hfov_deg: 90.0,
            uptilt_deg: 30.0,
            mount_offset_m: [0.1, 0.0, 0.03],
            near_m: 0.05,
            far_m: 60.0,
        }
    }
}

/// Where a world point lands in the image.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Projection {
    /// Pixel coordinates `(u, v)` (meaningful only when `in_front`; always
    /// finite, far outside the image for a point in the camera plane).
    pub pixel: Vec2,
    /// Normalised image coordinates, `[−1, 1]²` inside the frame.
    pub normalized: Vec2,
    /// Distance along the optical axis (m); negative behind the camera.
    pub depth_m: f32,
    /// The point is in front of the camera (beyond the near plane).
    pub in_front: bool,
    /// The point is in front and inside the image.
    pub in_frame: bool,
}

impl CameraConfig {
    /// The default camera (field of view, tilt, mount, clip distances) at
    /// `side × side` pixels: a gate spans `side / 64` times the pixels it
    /// spans in the default 64 × 64 image.
    ///
    /// ```
    /// let c = gate_render::CameraConfig::square(96);
    /// assert_eq!((c.width, c.height, c.hfov_deg), (96, 96, 90.0));
    /// ```
    pub fn square(side: u32) -> Self {
        Self {
            width: side,
            height: side,
            ..Self::default()
        }
    }

    /// Checks resolution, field of view, tilt, mount and clip distances.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [("width", self.width), ("height", self.height)] {
            if v == 0 || v > MAX_RESOLUTION {
                return Err(RenderError::InvalidResolution {
                    field: name,
                    value: v,
                    max: MAX_RESOLUTION,
                });
            }
        }
        if !(self.hfov_deg.is_finite() && self.hfov_deg > 0.0 && self.hfov_deg < 180.0) {
            return Err(RenderError::InvalidFieldOfView {
                hfov_deg: self.hfov_deg,
            });
        }
        let vfov = self.vfov_rad().to_degrees();
        if !(vfov > 0.0 && vfov < 179.0) {
            return Err(RenderError::InvalidConfig {
                field: "height",
                reason: format!(
                    "vertical field of view {vfov:.1}° from this aspect ratio is not below 179°"
                ),
            });
        }
        if !(self.uptilt_deg.is_finite() && self.uptilt_deg.abs() <= 90.0) {
            return Err(RenderError::InvalidConfig {
                field: "uptilt_deg",
                reason: format!("must be finite within ±90°, got {}", self.uptilt_deg),
            });
        }
        if self.mount_offset_m.iter().any(|v| !v.is_finite()) {
            return Err(RenderError::InvalidConfig {
                field: "mount_offset_m",
                reason: format!("must be finite, got {:?}", self.mount_offset_m),
            });
        }
        if !(self.near_m.is_finite()
            && self.near_m > 0.0
            && self.far_m.is_finite()
            && self.far_m > self.near_m)
        {
            return Err(RenderError::InvalidConfig {
                field: "near_m",
                reason: format!(
                    "need 0 < near_m < far_m < inf, got near {} far {}",
                    self.near_m, self.far_m
                ),
            });
        }
        Ok(())
    }

    /// Focal length in pixels (square pixels).
    pub fn focal_px(&self) -> f32 {
        0.5 * self.width as f32 / (0.5 * self.hfov_deg.to_radians()).tan()
    }

    /// Vertical field of view (rad) implied by the aspect ratio.
    pub fn vfov_rad(&self) -> f32 {
        2.0 * (0.5 * self.height as f32 / self.focal_px()).atan()
    }

    /// Rotation body-from-camera, where the camera frame is OpenGL-like:
    /// x right, y up, −z along the optical axis.
    pub fn body_from_camera(&self) -> Quat {
        // Optical axis along body x, tilted up about body y (−tilt, since a
        // positive rotation about y pitches x toward −z).
        let tilt = Quat::from_rotation_y(-self.uptilt_deg.to_radians());
        // Camera (x right, y up, z back) → body: x_c = −y_b, y_c = z_b, z_c = −x_b.
        let axes = Quat::from_mat3(&glam::Mat3::from_cols(
            Vec3::new(0.0, -1.0, 0.0),
            Vec3::new(0.0, 0.0, 1.0),
            Vec3::new(-1.0, 0.0, 0.0),
        ));
        tilt * axes
    }

    /// World pose of the camera (OpenGL-like axes) for a drone body pose.
    pub fn camera_pose(&self, world_from_body: &Pose) -> Pose {
        Pose {
            position: world_from_body.transform_point(Vec3::from_array(self.mount_offset_m)),
            rotation: world_from_body.rotation * self.body_from_camera(),
        }
    }

    /// View matrix (world → camera) for a body pose.
    pub fn view_matrix(&self, world_from_body: &Pose) -> Mat4 {
        let cam = self.camera_pose(world_from_body);
        Mat4::from_rotation_translation(cam.rotation, cam.position).inverse()
    }

    /// Projection matrix with depth in [0, 1] (wgpu convention).
    pub fn projection_matrix(&self) -> Mat4 {
        // Right-handed, camera looks along −z, depth 0 at near and 1 at far.
        let f = 1.0 / (0.5 * self.vfov_rad()).tan();
        let aspect = self.width as f32 / self.height as f32;
        let r = self.far_m / (self.near_m - self.far_m);
        Mat4::from_cols(
            glam::Vec4::new(f / aspect, 0.0, 0.0, 0.0),
            glam::Vec4::new(0.0, f, 0.0, 0.0),
            glam::Vec4::new(0.0, 0.0, r, -1.0),
            glam::Vec4::new(0.0, 0.0, r * self.near_m, 0.0),
        )
    }

    /// Projects a world point seen from a drone at `world_from_body`.
    pub fn project(&self, world_from_body: &Pose, point_world: Vec3) -> Projection {
        let cam = self.camera_pose(world_from_body);
        let p = cam.inverse_transform_point(point_world);
        self.project_camera_point(p)
    }

    /// Projects a point given in the camera frame (x right, y up, −z ahead).
    pub fn project_camera_point(&self, p_cam: Vec3) -> Projection {
        let depth = -p_cam.z;
        let f = self.focal_px();
        let (w, h) = (self.width as f32, self.height as f32);
        let in_front = depth > self.near_m;
        // A point in the camera's plane (depth 0) projects to infinity: it
        // is projected from a depth of 1 µm on its side instead, so pixels
        // stay finite (far outside the image, `in_front` false) and never
        // turn labels or losses into NaN.
        let d = if depth.abs() >= 1e-6 {
            depth
        } else if depth < 0.0 {
            -1e-6
        } else {
            1e-6
        };
        let u = 0.5 * w + f * p_cam.x / d;
        let v = 0.5 * h - f * p_cam.y / d;
        let pixel = Vec2::new(u, v);
        let normalized = Vec2::new((u - 0.5 * w) / (0.5 * w), (v - 0.5 * h) / (0.5 * h));
        let in_frame = in_front && normalized.x.abs() <= 1.0 && normalized.y.abs() <= 1.0;
        Projection {
            pixel,
            normalized,
            depth_m: depth,
            in_front,
            in_frame,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn point_on_the_optical_axis_projects_to_the_centre() {
        let cam = CameraConfig::default();
        let body = Pose::from_yaw(Vec3::new(1.0, 2.0, 3.0), 0.7);
        let c = cam.camera_pose(&body);
        let ahead = c.transform_point(Vec3::new(0.0, 0.0, -5.0));
        let p = cam.project(&body, ahead);
        assert!(
            p.in_frame && (p.pixel - Vec2::splat(32.0)).length() < 1e-3,
            "{p:?}"
        );
        assert!((p.depth_m - 5.0).abs() < 1e-4);
    }

    #[test]
    fn uptilt_raises_the_view_and_left_is_left() {
        let cam = CameraConfig::default();
        let body = Pose::IDENTITY;
        // A point straight ahead at camera height appears below the centre
        // because the camera looks 30° up.
        let p = cam.project(&body, Vec3::new(10.0, 0.0, 0.03));
        assert!(p.normalized.y > 0.3, "{p:?}");
        // A point to the left (body +y) appears on the left of the image.
        let p = cam.project(&body, Vec3::new(10.0, 3.0, 5.8));
        assert!(p.normalized.x < -0.2, "{p:?}");
        // Behind the camera: not in front, not in frame.
        let p = cam.project(&body, Vec3::new(-5.0, 0.0, 0.0));
        assert!(!p.in_front && !p.in_frame);
    }

    #[test]
    fn projection_matrix_agrees_with_project() {
        let cam = CameraConfig {
            width: 96,
            height: 64,
            ..Default::default()
        };
        let body = Pose::new(
            Vec3::new(0.5, -1.0, 2.0),
            Quat::from_euler(glam::EulerRot::ZYX, 0.3, 0.4, -0.2),
        );
        let vp = cam.projection_matrix() * cam.view_matrix(&body);
        let pt = Vec3::new(6.0, 1.0, 4.0);
        let p = cam.project(&body, pt);
        let clip = vp * pt.extend(1.0);
        let ndc = clip.truncate() / clip.w;
        let u = (ndc.x + 1.0) * 0.5 * 96.0;
        let v = (1.0 - ndc.y) * 0.5 * 64.0;
        assert!(
            (u - p.pixel.x).abs() < 1e-2 && (v - p.pixel.y).abs() < 1e-2,
            "{u},{v} vs {:?}",
            p.pixel
        );
    }
}
