//! Scene description: racing gates, the warehouse and random distractors;
//! triangle meshes for the renderer; ground-truth gate projections.

use glam::{Quat, Vec2, Vec3};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::camera::{CameraConfig, Pose};
use crate::error::{RenderError, Result};

/// The gates' blue (linear RGB in [0, 1]).
pub const GATE_BLUE: [f32; 3] = [0.10, 0.25, 0.85];

/// A square racing gate, as tracks write it: the centre of its opening and
/// the heading, pitch and roll of its traversal direction (degrees, applied
/// as yaw, then pitch, then roll: Z-Y-X), and its sizes. Its local frame
/// ([`Gate::pose`]): x is the direction of traversal (the gate's normal), y
/// and z span the opening, origin at the centre. This one type serves the
/// renderer, the environment's physics and the track files.
///
/// In a file `position_m` is required (a gate without one is an error
/// naming it); every other field has its default.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gate {
    /// Centre of the opening (m) (required).
    pub position_m: [f32; 3],
    /// Heading of the traversal direction (deg) (default: 0, along +x).
    #[serde(default)]
    pub yaw_deg: f32,
    /// Pitch of the traversal direction (deg) (default: 0, upright).
    #[serde(default)]
    pub pitch_deg: f32,
    /// Roll about the traversal direction (deg) (default: 0).
    #[serde(default)]
    pub roll_deg: f32,
    /// Side of the square opening (m) (default: 1.5).
    #[serde(default = "default_opening_m")]
    pub opening_m: f32,
    /// Width of the frame around the opening (m) (default: 0.25).
    #[serde(default = "default_frame_width_m")]
    pub frame_width_m: f32,
    /// Thickness of the frame along the traversal axis (m) (default: 0.2).
    #[serde(default = "default_depth_m")]
    pub depth_m: f32,
}

fn default_opening_m() -> f32 {
    1.5
}

fn default_frame_width_m() -> f32 {
    0.25
}

fn default_depth_m() -> f32 {
    0.2
}

impl Default for Gate {
    fn default() -> Self {
        Self {
            position_m: [0.0; 3],
            yaw_deg: 0.0,
            pitch_deg: 0.0,
            roll_deg: 0.0,
            opening_m: default_opening_m(),
            frame_width_m: default_frame_width_m(),
            depth_m: default_depth_m(),
        }
    }
}

/// An oriented box: centre, rotation and half extents.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct OrientedBox {
    /// World pose of the box centre.
    pub pose: Pose,
    /// Half extents along the box's local axes (m).
    pub half_extents: Vec3,
}

impl OrientedBox {
    /// Whether the segment `a → b` passes through the box, ignoring the
    /// last `end_margin` fraction of the segment (slab test).
    pub fn blocks_segment(&self, a: Vec3, b: Vec3, end_margin: f32) -> bool {
        let la = self.pose.inverse_transform_point(a);
        let lb = self.pose.inverse_transform_point(b);
        let d = lb - la;
        let (mut t0, mut t1) = (0.0f32, 1.0 - end_margin);
        for k in 0..3 {
            let (o, dk, h) = (la[k], d[k], self.half_extents[k]);
            if dk.abs() < 1e-9 {
                if o.abs() > h {
                    return false;
                }
            } else {
                let (mut ta, mut tb) = ((-h - o) / dk, (h - o) / dk);
                if ta > tb {
                    std::mem::swap(&mut ta, &mut tb);
                }
                t0 = t0.max(ta);
                t1 = t1.min(tb);
                if t0 > t1 {
                    return false;
                }
            }
        }
        true
    }
}

impl Gate {
    /// An upright gate at `position_m` whose traversal direction has heading
    /// `yaw_deg`, with the default sizes.
    pub fn upright(position_m: [f32; 3], yaw_deg: f32) -> Self {
        Self {
            position_m,
            yaw_deg,
            ..Default::default()
        }
    }

    /// Centre of the opening (m).
    pub fn position(&self) -> Vec3 {
        Vec3::from_array(self.position_m)
    }

    /// World pose of the gate (x = traversal direction).
    pub fn pose(&self) -> Pose {
        Pose::new(
            self.position(),
            Quat::from_euler(
                glam::EulerRot::ZYX,
                self.yaw_deg.to_radians(),
                self.pitch_deg.to_radians(),
                self.roll_deg.to_radians(),
            ),
        )
    }

    /// Whether every number is finite.
    pub fn is_finite(&self) -> bool {
        self.position_m.iter().all(|v| v.is_finite())
            && [
                self.yaw_deg,
                self.pitch_deg,
                self.roll_deg,
                self.opening_m,
                self.frame_width_m,
                self.depth_m,
            ]
            .iter()
            .all(|v| v.is_finite())
    }

    /// Half of the outer side of the frame (m).
    pub fn outer_half_m(&self) -> f32 {
        0.5 * self.opening_m + self.frame_width_m
    }

    /// The four boxes of the frame (top, bottom, left, right) in the world.
    pub fn frame_boxes(&self) -> [OrientedBox; 4] {
        let o = 0.5 * self.opening_m;
        let w = self.frame_width_m;
        let d = 0.5 * self.depth_m;
        let outer = o + w;
        let local = [
            (
                Vec3::new(0.0, 0.0, o + 0.5 * w),
                Vec3::new(d, outer, 0.5 * w),
            ),
            (
                Vec3::new(0.0, 0.0, -o - 0.5 * w),
                Vec3::new(d, outer, 0.5 * w),
            ),
            (Vec3::new(0.0, o + 0.5 * w, 0.0), Vec3::new(d, 0.5 * w, o)),
            (Vec3::new(0.0, -o - 0.5 * w, 0.0), Vec3::new(d, 0.5 * w, o)),
        ];
        let pose = self.pose();
        local.map(|(c, h)| OrientedBox {
            pose: Pose::new(pose.transform_point(c), pose.rotation),
            half_extents: h,
        })
    }

    /// Corners of the opening in the world, in image order seen from the
    /// approach side: top-left, top-right, bottom-right, bottom-left.
    pub fn opening_corners(&self) -> [Vec3; 4] {
        let o = 0.5 * self.opening_m;
        let pose = self.pose();
        [
            Vec3::new(0.0, o, o),
            Vec3::new(0.0, -o, o),
            Vec3::new(0.0, -o, -o),
            Vec3::new(0.0, o, -o),
        ]
        .map(|c| pose.transform_point(c))
    }

    /// Outer corners of the frame in the world (same order).
    pub fn outer_corners(&self) -> [Vec3; 4] {
        let o = self.outer_half_m();
        let pose = self.pose();
        [
            Vec3::new(0.0, o, o),
            Vec3::new(0.0, -o, o),
            Vec3::new(0.0, -o, -o),
            Vec3::new(0.0, o, -o),
        ]
        .map(|c| pose.transform_point(c))
    }

    fn validate(&self, index: usize) -> Result<()> {
        if !self.is_finite() {
            return Err(RenderError::NonFiniteGate { index });
        }
        for (field, v) in [
            ("opening_m", self.opening_m),
            ("frame_width_m", self.frame_width_m),
            ("depth_m", self.depth_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(RenderError::InvalidConfig {
                    field,
                    reason: format!("gate {index}: must be positive and finite, got {v}"),
                });
            }
        }
        Ok(())
    }
}

/// The room: an axis-aligned box whose bottom face is the floor. It is the
/// rendered warehouse and, in `race-env`, the flyable volume (a track's
/// `[world_box]`).
///
/// In a file both corners are required.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldBox {
    /// Lowest corner (m) (`Default`: [−15, −10, 0]).
    pub min_m: [f32; 3],
    /// Highest corner (m) (`Default`: [15, 10, 8]).
    pub max_m: [f32; 3],
}

impl Default for WorldBox {
    fn default() -> Self {
        Self {
            min_m: [-15.0, -10.0, 0.0],
            max_m: [15.0, 10.0, 8.0],
        }
    }
}

impl WorldBox {
    /// Lowest and highest corner.
    pub fn bounds(&self) -> (Vec3, Vec3) {
        (Vec3::from_array(self.min_m), Vec3::from_array(self.max_m))
    }

    /// Size along x, y, z (m).
    pub fn size_m(&self) -> [f32; 3] {
        let (lo, hi) = self.bounds();
        (hi - lo).to_array()
    }

    /// Whether `p` is inside, at least `margin` from every face.
    pub fn contains(&self, p: Vec3, margin: f32) -> bool {
        let (lo, hi) = self.bounds();
        p.cmpge(lo + margin).all() && p.cmple(hi - margin).all()
    }
}

/// Counts and seed of the visual distractors.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct DistractorConfig {
    /// Number of blue boxes similar in colour and size to the gates
    /// (default: 0; the paper tests 10 and 60).
    pub blue_boxes: usize,
    /// Number of random objects of irregular shape (default: 0; the paper
    /// tests 10 and 60).
    pub random_objects: usize,
    /// Seed of their placement (default: 0).
    pub seed: u64,
}

impl DistractorConfig {
    /// The most distractors of each kind a scene takes (1000; the paper's
    /// hardest cells have 60).
    pub const MAX_PER_KIND: usize = 1000;

    /// Errors when either count exceeds [`DistractorConfig::MAX_PER_KIND`]
    /// (a count near `usize::MAX` would wrap or exhaust memory).
    pub fn validate(&self) -> Result<()> {
        for (field, n) in [
            ("distractors.blue_boxes", self.blue_boxes),
            ("distractors.random_objects", self.random_objects),
        ] {
            if n > Self::MAX_PER_KIND {
                return Err(RenderError::InvalidConfig {
                    field,
                    reason: format!("at most {} per scene, got {n}", Self::MAX_PER_KIND),
                });
            }
        }
        Ok(())
    }
}

/// Kinds of random distractor objects.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum ObjectKind {
    /// A box.
    Box,
    /// A 12-sided cylinder.
    Cylinder,
    /// A 12-sided cone.
    Cone,
    /// A low-poly sphere.
    Sphere,
    /// A four-sided pyramid.
    Pyramid,
}

/// One placed distractor.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Distractor {
    /// Its shape.
    pub kind: ObjectKind,
    /// World pose of its centre.
    pub pose: Pose,
    /// Half extents of its bounding box (m).
    pub half_extents: Vec3,
    /// Colour (linear RGB).
    pub color: [f32; 3],
}

/// Everything the camera can see.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    /// The racing gates.
    pub gates: Vec<Gate>,
    /// The warehouse.
    pub room: WorldBox,
    /// Distractors, placed by [`Scene::with_distractors`].
    pub distractors: Vec<Distractor>,
    /// Base colours of the warehouse's surfaces (default, and in scenes
    /// serialised before the field existed: [`RoomColors::WAREHOUSE`]).
    /// Drawn at random by [`Scene::with_room_colors`].
    #[serde(default)]
    pub room_colors: RoomColors,
}

/// Base colours (linear RGB in [0, 1]) of the warehouse's surfaces, under
/// their procedural textures (tiles, panels, beams) and the lighting.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RoomColors {
    /// The floor.
    pub floor: [f32; 3],
    /// The ceiling.
    pub ceiling: [f32; 3],
    /// The four walls: at min x, at max x, at min y, at max y.
    pub walls: [[f32; 3]; 4],
}

impl RoomColors {
    /// The warehouse's own colours: greys and beiges.
    pub const WAREHOUSE: RoomColors = RoomColors {
        floor: [0.55, 0.53, 0.50],
        ceiling: [0.70, 0.70, 0.72],
        walls: [
            [0.62, 0.58, 0.52],
            [0.60, 0.60, 0.56],
            [0.66, 0.60, 0.50],
            [0.58, 0.60, 0.62],
        ],
    };

    /// Every surface a colour drawn uniformly from the RGB cube (seeded):
    /// domain randomisation of the background (Tobin et al. 2017). The
    /// gates keep their blue.
    pub fn random(seed: u64) -> Self {
        let mut rng = SmallRng::seed_from_u64(seed ^ 0x900d_c010_0125_7a11);
        let mut c = || -> [f32; 3] { [rng.random(), rng.random(), rng.random()] };
        RoomColors {
            floor: c(),
            ceiling: c(),
            walls: [c(), c(), c(), c()],
        }
    }
}

impl Default for RoomColors {
    fn default() -> Self {
        Self::WAREHOUSE
    }
}

/// Material ids understood by the shader.
pub(crate) mod material {
    pub const PLAIN: u32 = 0;
    pub const FLOOR: u32 = 1;
    pub const WALL: u32 = 2;
    pub const CEILING: u32 = 3;
}

/// One vertex of the scene mesh (world space).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Vertex {
    /// Position (m).
    pub position: [f32; 3],
    /// Unit normal.
    pub normal: [f32; 3],
    /// Base colour (linear RGB).
    pub color: [f32; 3],
    /// Material id (plain, floor, wall, ceiling).
    pub material: u32,
}

/// A contiguous index range of [`Mesh::indices`] drawing one object, with
/// its bounding sphere for view-frustum culling.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeshObject {
    /// First index.
    pub first_index: u32,
    /// Number of indices.
    pub index_count: u32,
    /// Bounding-sphere centre (world, m).
    pub center: Vec3,
    /// Bounding-sphere radius (m); infinite for the room (never culled).
    pub radius: f32,
}

/// The scene as an indexed triangle list, split into cullable objects.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mesh {
    /// Vertices (world space).
    pub vertices: Vec<Vertex>,
    /// Triangle indices into `vertices`.
    pub indices: Vec<u32>,
    /// Objects: the room first, then gates, then distractors.
    pub objects: Vec<MeshObject>,
}

impl Mesh {
    fn begin(&self) -> u32 {
        self.indices.len() as u32
    }

    /// Closes an object: orients its triangles counter-clockwise seen from
    /// outside (away from `center`; toward it for the room, whose faces
    /// point inward) so back faces can be culled, and records its range.
    fn end(&mut self, first_index: u32, center: Vec3, radius: f32) {
        let inward = !radius.is_finite();
        let end = self.indices.len();
        for t in (first_index as usize..end).step_by(3) {
            let [a, b, c] = [self.indices[t], self.indices[t + 1], self.indices[t + 2]];
            let p = |i: u32| Vec3::from_array(self.vertices[i as usize].position);
            let n = (p(b) - p(a)).cross(p(c) - p(a));
            let outward = n.dot((p(a) + p(b) + p(c)) / 3.0 - center) >= 0.0;
            if outward == inward {
                self.indices.swap(t + 1, t + 2);
            }
            let n = (p(self.indices[t + 1]) - p(a))
                .cross(p(self.indices[t + 2]) - p(a))
                .normalize_or_zero();
            for k in 0..3 {
                self.vertices[self.indices[t + k] as usize].normal = n.to_array();
            }
        }
        self.objects.push(MeshObject {
            first_index,
            index_count: self.indices.len() as u32 - first_index,
            center,
            radius,
        });
    }
}

/// Ground truth for one gate in one view.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GateTruth {
    /// Index of the gate in [`Scene::gates`].
    pub gate: usize,
    /// Opening corners in pixels: top-left, top-right, bottom-right,
    /// bottom-left (as seen from the approach side).
    pub corners_px: [Vec2; 4],
    /// All four opening corners are in front of the camera.
    pub corners_in_front: bool,
    /// Bounding box of the outer frame in pixels `[x0, y0, x1, y1]`,
    /// clipped to the image (all zero when nothing is in view).
    pub bbox_px: [f32; 4],
    /// Some of the frame is inside the image and in front of the camera.
    pub in_frame: bool,
    /// More than half of the frame's in-frame sample points are hidden
    /// behind another gate or a box-like distractor.
    pub occluded: bool,
    /// Fraction of the frame's sample points that are in the image and
    /// unobstructed.
    pub visible_fraction: f32,
    /// The gate centre in normalised image coordinates.
    pub center_normalized: Vec2,
    /// Distance of the gate centre along the optical axis (m).
    pub depth_m: f32,
}

impl Scene {
    /// A demo layout for examples and benchmarks: six gates on a circle of
    /// radius 6 m at 2.5 m height, flown counter-clockwise (the layout of
    /// `race-env`'s `circle` track).
    pub fn demo_circle() -> Self {
        let gates = (0..6)
            .map(|k| {
                let th_deg = -90.0f32 + 60.0 * k as f32;
                let th = th_deg.to_radians();
                Gate::upright([6.0 * th.cos(), 6.0 * th.sin(), 2.5], th_deg + 90.0)
            })
            .collect();
        Self::new(gates)
    }

    /// A scene of these gates in the default warehouse, no distractors.
    pub fn new(gates: Vec<Gate>) -> Self {
        Self {
            gates,
            room: WorldBox::default(),
            distractors: Vec::new(),
            room_colors: RoomColors::WAREHOUSE,
        }
    }

    /// Checks every gate pose and size and the room.
    pub fn validate(&self) -> Result<()> {
        for (i, g) in self.gates.iter().enumerate() {
            g.validate(i)?;
        }
        let size = self.room.size_m();
        if size.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(RenderError::InvalidConfig {
                field: "room",
                reason: format!(
                    "max_m must exceed min_m on every axis, both finite, got {:?} .. {:?}",
                    self.room.min_m, self.room.max_m
                ),
            });
        }
        let c = &self.room_colors;
        let all = [
            c.floor, c.ceiling, c.walls[0], c.walls[1], c.walls[2], c.walls[3],
        ];
        if let Some(bad) = all
            .iter()
            .find(|rgb| rgb.iter().any(|v| !(0.0..=1.0).contains(v)))
        {
            return Err(RenderError::InvalidConfig {
                field: "room_colors",
                reason: format!("every channel must be in [0, 1], got {bad:?}"),
            });
        }
        Ok(())
    }

    /// The same scene with its warehouse's surfaces in colours drawn by
    /// [`RoomColors::random`]`(seed)`; gates and distractors unchanged.
    pub fn with_room_colors(mut self, seed: u64) -> Self {
        self.room_colors = RoomColors::random(seed);
        self
    }

    /// Replaces the distractors by `cfg.blue_boxes` blue boxes and
    /// `cfg.random_objects` random objects, placed uniformly (seeded) in the
    /// room at least 1.5 m from every gate centre. Gates are never moved.
    ///
    /// Counts beyond [`DistractorConfig::MAX_PER_KIND`] are capped there
    /// (check them with [`DistractorConfig::validate`] first to get an
    /// error instead).
    pub fn with_distractors(mut self, cfg: &DistractorConfig) -> Self {
        let cfg = &DistractorConfig {
            blue_boxes: cfg.blue_boxes.min(DistractorConfig::MAX_PER_KIND),
            random_objects: cfg.random_objects.min(DistractorConfig::MAX_PER_KIND),
            seed: cfg.seed,
        };
        let mut rng = SmallRng::seed_from_u64(cfg.seed ^ 0x5eed_d157_7ac7_0125);
        let (lo, hi) = self.room.bounds();
        let mut out = Vec::with_capacity(cfg.blue_boxes + cfg.random_objects);
        let kinds = [
            ObjectKind::Box,
            ObjectKind::Cylinder,
            ObjectKind::Cone,
            ObjectKind::Sphere,
            ObjectKind::Pyramid,
        ];
        for k in 0..cfg.blue_boxes + cfg.random_objects {
            let blue = k < cfg.blue_boxes;
            let (kind, half, color) = if blue {
                // Gate-sized slabs and bars in the gates' blue.
                let long = rng.random_range(0.5..1.1f32);
                let short = rng.random_range(0.1..0.3f32);
                let mid = rng.random_range(0.1..1.0f32);
                let jitter = rng.random_range(-0.05..0.05f32);
                (
                    ObjectKind::Box,
                    Vec3::new(short, long, mid),
                    [GATE_BLUE[0] + jitter, GATE_BLUE[1] + jitter, GATE_BLUE[2]],
                )
            } else {
                let kind = kinds[rng.random_range(0..kinds.len())];
                let s = rng.random_range(0.15..0.8f32);
                let half = Vec3::new(
                    s * rng.random_range(0.5..1.5),
                    s * rng.random_range(0.5..1.5),
                    s * rng.random_range(0.5..1.5),
                );
                let color = [
                    rng.random::<f32>(),
                    rng.random::<f32>(),
                    rng.random::<f32>(),
                ];
                (kind, half, color)
            };
            let mut pos = Vec3::ZERO;
            for _attempt in 0..50 {
                // A room under 2 m across leaves no 1 m band from the walls:
                // place on its centre line there instead of panicking.
                let mut across = |a: f32, b: f32| {
                    if b - a > 2.0 {
                        rng.random_range(a + 1.0..b - 1.0)
                    } else {
                        0.5 * (a + b)
                    }
                };
                let (x, y) = (across(lo.x, hi.x), across(lo.y, hi.y));
                pos = Vec3::new(
                    x,
                    y,
                    rng.random_range(half.z..(hi.z - 1.0).max(half.z + 0.1)),
                );
                if self
                    .gates
                    .iter()
                    .all(|g| g.position().distance(pos) > 1.5 + half.max_element())
                {
                    break;
                }
            }
            let rotation = Quat::from_euler(
                glam::EulerRot::ZYX,
                rng.random_range(0.0..std::f32::consts::TAU),
                rng.random_range(-0.4..0.4f32),
                rng.random_range(-0.4..0.4f32),
            );
            out.push(Distractor {
                kind,
                pose: Pose::new(pos, rotation),
                half_extents: half,
                color,
            });
        }
        self.distractors = out;
        self
    }

    /// The whole scene as an indexed mesh in world coordinates, one object
    /// per gate and per distractor.
    pub fn mesh(&self) -> Mesh {
        let mut v = Mesh::default();
        let first = v.begin();
        room_mesh(&self.room, &self.room_colors, &mut v);
        let (lo, hi) = self.room.bounds();
        v.end(first, 0.5 * (lo + hi), f32::INFINITY);
        for g in &self.gates {
            let first = v.begin();
            for b in g.frame_boxes() {
                box_mesh(&b, GATE_BLUE, &mut v);
            }
            let r = Vec3::new(0.5 * g.depth_m, g.outer_half_m(), g.outer_half_m()).length();
            v.end(first, g.position(), r);
        }
        for d in &self.distractors {
            let b = OrientedBox {
                pose: d.pose,
                half_extents: d.half_extents,
            };
            let first = v.begin();
            match d.kind {
                ObjectKind::Box => box_mesh(&b, d.color, &mut v),
                ObjectKind::Cylinder => revolve_mesh(&b, d.color, 12, 1.0, &mut v),
                ObjectKind::Cone => revolve_mesh(&b, d.color, 12, 0.0, &mut v),
                ObjectKind::Pyramid => revolve_mesh(&b, d.color, 4, 0.0, &mut v),
                ObjectKind::Sphere => sphere_mesh(&b, d.color, 6, 10, &mut v),
            }
            v.end(first, d.pose.position, d.half_extents.length());
        }
        v
    }

    /// Boxes that can hide a gate: the other gates' frames and the
    /// distractors' bounding boxes.
    fn occluders(&self, skip_gate: usize) -> Vec<OrientedBox> {
        let mut out = Vec::new();
        for (i, g) in self.gates.iter().enumerate() {
            if i != skip_gate {
                out.extend(g.frame_boxes());
            }
        }
        for d in &self.distractors {
            // Shrink round shapes' boxes so corners do not over-occlude.
            let shrink = if d.kind == ObjectKind::Box { 1.0 } else { 0.8 };
            out.push(OrientedBox {
                pose: d.pose,
                half_extents: d.half_extents * shrink,
            });
        }
        out
    }

    /// Ground truth of every gate seen by `camera` from body pose
    /// `world_from_body`.
    pub fn ground_truth(&self, camera: &CameraConfig, world_from_body: &Pose) -> Vec<GateTruth> {
        let eye = camera.camera_pose(world_from_body).position;
        let (w, h) = (camera.width as f32, camera.height as f32);
        self.gates
            .iter()
            .enumerate()
            .map(|(gi, g)| {
                let corners = g
                    .opening_corners()
                    .map(|c| camera.project(world_from_body, c));
                let pose = g.pose();
                let center = camera.project(world_from_body, pose.position);
                // Sample points along the frame's centre line (16 of them).
                let r = 0.5 * g.opening_m + 0.5 * g.frame_width_m;
                let mut samples = Vec::with_capacity(16);
                for k in 0..16 {
                    let t = k as f32 / 16.0 * 4.0;
                    let side = t.floor() as i32;
                    let f = (t - side as f32) * 2.0 - 1.0;
                    let (y, z) = match side {
                        0 => (f * r, r),
                        1 => (r, -f * r),
                        2 => (-f * r, -r),
                        _ => (-r, f * r),
                    };
                    samples.push(pose.transform_point(Vec3::new(0.0, y, z)));
                }
                let occluders = self.occluders(gi);
                let mut in_frame_n = 0;
                let mut visible_n = 0;
                for s in &samples {
                    let p = camera.project(world_from_body, *s);
                    if p.in_frame {
                        in_frame_n += 1;
                        let blocked = occluders.iter().any(|b| b.blocks_segment(eye, *s, 0.02));
                        if !blocked {
                            visible_n += 1;
                        }
                    }
                }
                // Bounding box of the outer frame, from its 8 corners (both
                // faces), clipped to the near plane by dropping points behind.
                let mut bb = [
                    f32::INFINITY,
                    f32::INFINITY,
                    f32::NEG_INFINITY,
                    f32::NEG_INFINITY,
                ];
                let mut any_front = false;
                for c in g.outer_corners() {
                    for dx in [-0.5 * g.depth_m, 0.5 * g.depth_m] {
                        let p = camera
                            .project(world_from_body, c + pose.rotation * Vec3::new(dx, 0.0, 0.0));
                        if p.in_front {
                            any_front = true;
                            bb[0] = bb[0].min(p.pixel.x);
                            bb[1] = bb[1].min(p.pixel.y);
                            bb[2] = bb[2].max(p.pixel.x);
                            bb[3] = bb[3].max(p.pixel.y);
                        }
                    }
                }
                let mut bbox_px = [
                    bb[0].clamp(0.0, w),
                    bb[1].clamp(0.0, h),
                    bb[2].clamp(0.0, w),
                    bb[3].clamp(0.0, h),
                ];
                let overlaps = any_front && bbox_px[2] > bbox_px[0] && bbox_px[3] > bbox_px[1];
                if !overlaps {
                    bbox_px = [0.0; 4];
                }
                let in_frame = overlaps && (in_frame_n > 0 || center.in_frame);
                GateTruth {
                    gate: gi,
                    corners_px: corners.map(|p| p.pixel),
                    corners_in_front: corners.iter().all(|p| p.in_front),
                    bbox_px,
                    in_frame,
                    occluded: in_frame_n > 0 && 2 * visible_n < in_frame_n,
                    visible_fraction: visible_n as f32 / samples.len() as f32,
                    center_normalized: center.normalized,
                    depth_m: center.depth_m,
                }
            })
            .collect()
    }
}

fn push_tri(out: &mut Mesh, a: Vec3, b: Vec3, c: Vec3, color: [f32; 3], material: u32) {
    let n = (b - a).cross(c - a).normalize_or_zero();
    let base = out.vertices.len() as u32;
    for p in [a, b, c] {
        out.vertices.push(Vertex {
            position: p.to_array(),
            normal: n.to_array(),
            color,
            material,
        });
    }
    out.indices.extend([base, base + 1, base + 2]);
}

/// A planar quad: four shared vertices, two triangles.
fn push_quad(out: &mut Mesh, q: [Vec3; 4], color: [f32; 3], material: u32) {
    let n = (q[1] - q[0]).cross(q[2] - q[0]).normalize_or_zero();
    let base = out.vertices.len() as u32;
    for p in q {
        out.vertices.push(Vertex {
            position: p.to_array(),
            normal: n.to_array(),
            color,
            material,
        });
    }
    out.indices
        .extend([base, base + 1, base + 2, base, base + 2, base + 3]);
}

fn box_mesh(b: &OrientedBox, color: [f32; 3], out: &mut Mesh) {
    let h = b.half_extents;
    let c = |x: f32, y: f32, z: f32| b.pose.transform_point(Vec3::new(x * h.x, y * h.y, z * h.z));
    // Counter-clockwise seen from outside.
    let faces = [
        [
            c(1., -1., -1.),
            c(1., 1., -1.),
            c(1., 1., 1.),
            c(1., -1., 1.),
        ],
        [
            c(-1., 1., -1.),
            c(-1., -1., -1.),
            c(-1., -1., 1.),
            c(-1., 1., 1.),
        ],
        [
            c(1., 1., -1.),
            c(-1., 1., -1.),
            c(-1., 1., 1.),
            c(1., 1., 1.),
        ],
        [
            c(-1., -1., -1.),
            c(1., -1., -1.),
            c(1., -1., 1.),
            c(-1., -1., 1.),
        ],
        [
            c(-1., -1., 1.),
            c(1., -1., 1.),
            c(1., 1., 1.),
            c(-1., 1., 1.),
        ],
        [
            c(-1., 1., -1.),
            c(1., 1., -1.),
            c(1., -1., -1.),
            c(-1., -1., -1.),
        ],
    ];
    for f in faces {
        push_quad(out, f, color, material::PLAIN);
    }
}

/// A prism (`top_scale = 1`) or pyramid/cone (`top_scale = 0`) with `n`
/// sides inscribed in the box, axis along local z.
fn revolve_mesh(b: &OrientedBox, color: [f32; 3], n: usize, top_scale: f32, out: &mut Mesh) {
    let h = b.half_extents;
    let p = |ang: f32, z: f32, s: f32| {
        b.pose
            .transform_point(Vec3::new(s * h.x * ang.cos(), s * h.y * ang.sin(), z * h.z))
    };
    let top = b.pose.transform_point(Vec3::new(0.0, 0.0, h.z));
    let bottom = b.pose.transform_point(Vec3::new(0.0, 0.0, -h.z));
    for i in 0..n {
        let a0 = i as f32 / n as f32 * std::f32::consts::TAU;
        let a1 = (i + 1) as f32 / n as f32 * std::f32::consts::TAU;
        let (b0, b1) = (p(a0, -1.0, 1.0), p(a1, -1.0, 1.0));
        push_tri(out, bottom, b1, b0, color, material::PLAIN);
        if top_scale > 0.0 {
            let (t0, t1) = (p(a0, 1.0, top_scale), p(a1, 1.0, top_scale));
            push_quad(out, [b0, b1, t1, t0], color, material::PLAIN);
            push_tri(out, top, t0, t1, color, material::PLAIN);
        } else {
            push_tri(out, b0, b1, top, color, material::PLAIN);
        }
    }
}

fn sphere_mesh(b: &OrientedBox, color: [f32; 3], rings: usize, segments: usize, out: &mut Mesh) {
    let h = b.half_extents;
    let p = |i: usize, j: usize| {
        let th = i as f32 / rings as f32 * std::f32::consts::PI;
        let ph = j as f32 / segments as f32 * std::f32::consts::TAU;
        b.pose.transform_point(Vec3::new(
            h.x * th.sin() * ph.cos(),
            h.y * th.sin() * ph.sin(),
            h.z * th.cos(),
        ))
    };
    for i in 0..rings {
        for j in 0..segments {
            let (a, bb, c, d) = (p(i, j), p(i + 1, j), p(i + 1, j + 1), p(i, j + 1));
            if i > 0 {
                push_tri(out, a, bb, d, color, material::PLAIN);
            }
            if i + 1 < rings {
                push_tri(out, bb, c, d, color, material::PLAIN);
            }
        }
    }
}

fn room_mesh(room: &WorldBox, colors: &RoomColors, out: &mut Mesh) {
    let (lo, hi) = room.bounds();
    let c = |x: f32, y: f32, z: f32| Vec3::new(x, y, z);
    // Faces point inward.
    push_quad(
        out,
        [
            c(lo.x, lo.y, lo.z),
            c(hi.x, lo.y, lo.z),
            c(hi.x, hi.y, lo.z),
            c(lo.x, hi.y, lo.z),
        ],
        colors.floor,
        material::FLOOR,
    );
    push_quad(
        out,
        [
            c(lo.x, hi.y, hi.z),
            c(hi.x, hi.y, hi.z),
            c(hi.x, lo.y, hi.z),
            c(lo.x, lo.y, hi.z),
        ],
        colors.ceiling,
        material::CEILING,
    );
    let walls = [
        (
            [
                c(lo.x, lo.y, lo.z),
                c(lo.x, hi.y, lo.z),
                c(lo.x, hi.y, hi.z),
                c(lo.x, lo.y, hi.z),
            ],
            colors.walls[0],
        ),
        (
            [
                c(hi.x, hi.y, lo.z),
                c(hi.x, lo.y, lo.z),
                c(hi.x, lo.y, hi.z),
                c(hi.x, hi.y, hi.z),
            ],
            colors.walls[1],
        ),
        (
            [
                c(hi.x, lo.y, lo.z),
                c(lo.x, lo.y, lo.z),
                c(lo.x, lo.y, hi.z),
                c(hi.x, lo.y, hi.z),
            ],
            colors.walls[2],
        ),
        (
            [
                c(lo.x, hi.y, lo.z),
                c(hi.x, hi.y, lo.z),
                c(hi.x, hi.y, hi.z),
                c(lo.x, hi.y, hi.z),
            ],
            colors.walls[3],
        ),
    ];
    for (q, col) in walls {
        push_quad(out, q, col, material::WALL);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distractors_are_seeded_and_never_move_gates() {
        let gates = vec![Gate::upright([3.0, 0.0, 2.0], 0.0)];
        let cfg = DistractorConfig {
            blue_boxes: 10,
            random_objects: 10,
            seed: 4,
        };
        let a = Scene::new(gates.clone()).with_distractors(&cfg);
        let b = Scene::new(gates.clone()).with_distractors(&cfg);
        assert_eq!(a, b);
        assert_eq!(a.gates, gates);
        assert_eq!(a.distractors.len(), 20);
        let c = Scene::new(gates).with_distractors(&DistractorConfig { seed: 5, ..cfg });
        assert_ne!(a.distractors, c.distractors);
    }

    #[test]
    fn a_box_blocks_a_segment_through_it_only() {
        let b = OrientedBox {
            pose: Pose::IDENTITY,
            half_extents: Vec3::splat(0.5),
        };
        assert!(b.blocks_segment(Vec3::new(-2.0, 0.0, 0.0), Vec3::new(2.0, 0.0, 0.0), 0.0));
        assert!(!b.blocks_segment(Vec3::new(-2.0, 1.0, 0.0), Vec3::new(2.0, 1.0, 0.0), 0.0));
        assert!(!b.blocks_segment(Vec3::new(-3.0, 0.0, 0.0), Vec3::new(-1.0, 0.0, 0.0), 0.0));
    }
}
