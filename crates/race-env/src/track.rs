//! Racing tracks: gates with full poses, a start pose, the world box, laps.
//!
//! Angles in files are degrees; a gate's yaw is the heading of its
//! traversal direction (its local x axis), applied as yaw, then pitch, then
//! roll (Z-Y-X). Tracks load from TOML (`tracks/*.toml` of this crate ships the
//! built-ins) and are checked by [`Track::validate`].

use gate_render::Scene;
use glam::Vec3;
use serde::{Deserialize, Serialize};

use crate::error::{RaceError, Result};

/// Radius of the sphere that stands for the drone in collision checks (m).
pub const DRONE_RADIUS_M: f32 = 0.15;

/// One gate of a track: the renderer's gate type, used as written in the
/// track file (one type for files, physics and rendering).
pub use gate_render::Gate;

/// Where episodes start: hovering at `position_m`, facing `yaw_deg`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartPose {
    /// Start position (m) (required).
    pub position_m: [f32; 3],
    /// Start heading (deg) (default: 0, along +x).
    #[serde(default)]
    pub yaw_deg: f32,
}

/// The flyable volume: the renderer's room, an axis-aligned box whose
/// bottom face is the floor (one type for both).
pub use gate_render::WorldBox;

/// A racing track.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Track {
    /// Name (e.g. `circle`).
    pub name: String,
    /// Gates, flown in order.
    pub gates: Vec<Gate>,
    /// Start pose.
    pub start: StartPose,
    /// The flyable volume (required: `[world_box]` with `min_m` and
    /// `max_m`).
    pub world_box: WorldBox,
    /// Laps to fly; `> 1` loops the track (default: 1).
    #[serde(default = "one")]
    pub laps: u32,
}

fn one() -> u32 {
    1
}

impl Track {
    /// Names of the built-in tracks.
    pub const BUILT_IN: [&'static str; 3] = ["circle", "figure8", "splits"];

    /// A built-in track by name.
    pub fn built_in(name: &str) -> Result<Self> {
        match name {
            "circle" => Ok(Self::circle()),
            "figure8" => Ok(Self::figure8()),
            "splits" => Ok(Self::splits()),
            other => Err(RaceError::UnknownTrack {
                name: other.to_string(),
            }),
        }
    }

    /// Six gates on a circle of radius 6 m at 2.5 m, flown counter-clockwise.
    pub fn circle() -> Self {
        let gates = (0..6)
            .map(|k| {
                let th = -90.0f32 + 60.0 * k as f32;
                let r = th.to_radians();
                Gate::upright([6.0 * r.cos(), 6.0 * r.sin(), 2.5], th + 90.0)
            })
            .collect();
        Self {
            name: "circle".into(),
            gates,
            start: StartPose {
                position_m: [-4.0, -6.0, 2.5],
                yaw_deg: 0.0,
            },
            world_box: WorldBox::default(),
            laps: 1,
        }
    }

    /// Eight gates on a figure eight, `x = 8 sin t, y = 8 sin t cos t,
    /// z = 2.5 + 0.75 cos t`, at `t = π/8 + kπ/4`; the two crossings of the
    /// middle are at different heights.
    pub fn figure8() -> Self {
        let gates = (0..8)
            .map(|k| {
                let t = std::f32::consts::PI / 8.0 + k as f32 * std::f32::consts::PI / 4.0;
                let (x, y, z) = (8.0 * t.sin(), 8.0 * t.sin() * t.cos(), 2.5 + 0.75 * t.cos());
                let (dx, dy) = (8.0 * t.cos(), 8.0 * (2.0 * t).cos());
                Gate::upright([x, y, z], dy.atan2(dx).to_degrees())
            })
            .collect();
        Self {
            name: "figure8".into(),
            gates,
            start: StartPose {
                position_m: [0.0, 0.0, 3.25],
                yaw_deg: 45.0,
            },
            world_box: WorldBox::default(),
            laps: 1,
        }
    }

    /// The Split-S track of the time-optimal planning literature; gates 4
    /// and 5 are stacked (the split-S).
    pub fn splits() -> Self {
        let g = [
            ([-1.1, -1.6, 3.6], 0.0),
            ([9.2, 6.6, 1.0], -20.0),
            ([9.2, -4.0, 1.2], -130.0),
            ([-4.5, -6.0, 3.5], 180.0),
            ([-4.5, -6.0, 1.05], 0.0),
            ([4.75, -0.9, 1.2], 70.0),
            ([-2.8, 6.8, 1.2], 200.0),
        ];
        let gates: Vec<Gate> = g.iter().map(|&(p, y)| Gate::upright(p, y)).collect();
        let start = [-5.0f32, 4.5, 1.2];
        let first = gates[0].position_m;
        let yaw = (first[1] - start[1])
            .atan2(first[0] - start[0])
            .to_degrees();
        Self {
            name: "splits".into(),
            gates,
            start: StartPose {
                position_m: start,
                yaw_deg: yaw,
            },
            world_box: WorldBox::default(),
            laps: 1,
        }
    }

    /// Checks the track; the error names the gate or field.
    ///
    /// Fails on fewer than two gates, non-finite numbers, non-positive gate
    /// sizes or laps, a gate whose frame leaves the world box, and a start
    /// outside the world box or touching a gate frame.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: String, reason: String| {
            Err(RaceError::InvalidTrack {
                track: self.name.clone(),
                field,
                reason,
            })
        };
        if self.gates.len() < 2 {
            return bad(
                "gates".into(),
                format!("need at least 2 gates, got {}", self.gates.len()),
            );
        }
        if self.laps == 0 {
            return bad("laps".into(), "must be at least 1".into());
        }
        let wb = &self.world_box;
        if wb.min_m.iter().chain(&wb.max_m).any(|v| !v.is_finite())
            || (0..3).any(|k| wb.max_m[k] <= wb.min_m[k])
        {
            return bad(
                "world_box".into(),
                format!(
                    "needs finite min < max, got {:?} .. {:?}",
                    wb.min_m, wb.max_m
                ),
            );
        }
        for (i, g) in self.gates.iter().enumerate() {
            if !g.is_finite() {
                return bad(format!("gates[{i}]"), "has a non-finite number".into());
            }
            if g.opening_m <= 0.0 || g.frame_width_m <= 0.0 || g.depth_m <= 0.0 {
                return bad(
                    format!("gates[{i}]"),
                    "opening_m, frame_width_m and depth_m must be positive".into(),
                );
            }
            for b in g.frame_boxes() {
                let h = b.half_extents;
                for sx in [-1.0, 1.0] {
                    for sy in [-1.0, 1.0] {
                        for sz in [-1.0, 1.0] {
                            let c = b
                                .pose
                                .transform_point(Vec3::new(sx * h.x, sy * h.y, sz * h.z));
                            if !wb.contains(c, 0.0) {
                                return bad(
                                    format!("gates[{i}]"),
                                    format!("frame corner {c:?} is outside the world box"),
                                );
                            }
                        }
                    }
                }
            }
        }
        let s = &self.start;
        if s.position_m.iter().any(|v| !v.is_finite()) || !s.yaw_deg.is_finite() {
            return bad("start".into(), "has a non-finite number".into());
        }
        let p = Vec3::from_array(s.position_m);
        if !wb.contains(p, DRONE_RADIUS_M) {
            return bad(
                "start".into(),
                format!("{p:?} is outside the world box (or within the drone radius of a face)"),
            );
        }
        for (i, g) in self.gates.iter().enumerate() {
            if crate::collision::touches_frame(g, p, DRONE_RADIUS_M) {
                return bad(
                    "start".into(),
                    format!("{p:?} touches the frame of gate {i}"),
                );
            }
        }
        Ok(())
    }

    /// Parses and validates TOML.
    pub fn from_toml_str(text: &str) -> Result<Self> {
        let t: Self = toml::from_str(text).map_err(|e| RaceError::Toml {
            path: None,
            message: e.to_string(),
        })?;
        t.validate()?;
        Ok(t)
    }

    /// Reads and validates a TOML track file.
    pub fn from_toml_file(path: impl AsRef<std::path::Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| RaceError::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        let t: Self = toml::from_str(&text).map_err(|e| RaceError::Toml {
            path: Some(path.display().to_string()),
            message: e.to_string(),
        })?;
        t.validate()?;
        Ok(t)
    }

    /// A built-in name or a path to a TOML file.
    pub fn load(name_or_path: &str) -> Result<Self> {
        if Self::BUILT_IN.contains(&name_or_path) {
            Self::built_in(name_or_path)
        } else if !name_or_path.ends_with(".toml") && !std::path::Path::new(name_or_path).exists() {
            // Neither a built-in name nor a file: say which names exist.
            Err(RaceError::UnknownTrack {
                name: name_or_path.to_string(),
            })
        } else {
            Self::from_toml_file(name_or_path)
        }
    }

    /// Serialises to TOML.
    pub fn to_toml_string(&self) -> Result<String> {
        toml::to_string(self).map_err(|e| RaceError::Toml {
            path: None,
            message: e.to_string(),
        })
    }

    /// Length of the straight-line path from the start through every
    /// gate's centre, all laps (m): a lower bound of any lap's path and the
    /// scale the time limits are derived from.
    pub fn path_length_m(&self) -> f64 {
        let mut p = glam::DVec3::from_array(self.start.position_m.map(f64::from));
        let mut len = 0.0;
        for _ in 0..self.laps.max(1) {
            for g in &self.gates {
                let q = glam::DVec3::from_array(g.position_m.map(f64::from));
                len += (q - p).length();
                p = q;
            }
        }
        len
    }

    /// The time limit of an evaluation episode on this track: 60 s, or the
    /// time to fly [`Track::path_length_m`] at 2 m/s when longer (60 s
    /// covers the built-in tracks, up to 120 m). On a long track a policy
    /// that averages under 2 m/s fails by the time limit.
    pub fn eval_time_limit_s(&self) -> f64 {
        60f64.max(self.path_length_m() / 2.0)
    }

    /// The episode length for training a racing policy on this track: 10 s,
    /// or the time to fly [`Track::path_length_m`] at 7 m/s when longer, so
    /// an episode started at the start can finish a lap (10 s covers the
    /// built-in tracks, up to 70 m).
    pub fn train_episode_s(&self) -> f64 {
        10f64.max(self.path_length_m() / 7.0)
    }

    /// The renderer's scene: these gates in a warehouse matching the world box.
    pub fn scene(&self) -> Scene {
        Scene {
            gates: self.gates.clone(),
            room: self.world_box,
            distractors: Vec::new(),
            room_colors: gate_render::RoomColors::WAREHOUSE,
        }
    }

    /// Total number of gates to pass for all laps.
    pub fn gates_to_pass(&self) -> usize {
        self.gates.len() * self.laps as usize
    }
}
