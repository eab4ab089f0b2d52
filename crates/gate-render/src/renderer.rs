//! The batched headless renderer.
//!
//! One long-lived wgpu device. A batch of N camera poses is drawn into an
//! atlas texture, one viewport per view, with a shared depth buffer; all
//! atlases of a batch (more than one only when the batch exceeds the
//! device's texture size) are rendered and copied to one readback buffer in
//! a **single submission**, read back once, and unpacked into a contiguous
//! `[N, H, W, 3]` `u8` buffer. A batch whose atlases exceed the device's
//! buffer size limit is read back in as many submissions as it needs.

use glam::Mat4;
use wgpu::util::DeviceExt;

use crate::camera::{CameraConfig, Pose};
use crate::error::{RenderError, Result};
use crate::image::ImageBatch;
use crate::scene::{MeshObject, Scene, Vertex};
use crate::settings::{BackendPreference, RenderSettings, RendererConfig};

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Globals {
    light: [f32; 4],
    params: [f32; 4],
}

/// Sun-like light from above and to the side, and the shading terms.
const LIGHT_DIR: [f32; 3] = [0.35, 0.25, 0.90];
const AMBIENT: f32 = 0.45;
const DIFFUSE: f32 = 0.55;
const COLOR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

struct Atlas {
    cols: u32,
    rows: u32,
    color_view: wgpu::TextureView,
    _depth: wgpu::Texture,
    depth_view: wgpu::TextureView,
    color: wgpu::Texture,
}

/// A batched headless camera renderer. Create once, render many batches.
pub struct Renderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    adapter_info: wgpu::AdapterInfo,
    camera: CameraConfig,
    /// Without the hue shift (`fs_main`), used when `hue_shift == 0`.
    pipeline: wgpu::RenderPipeline,
    /// With it (`fs_hue`), used otherwise.
    pipeline_hue: wgpu::RenderPipeline,
    layout: wgpu::BindGroupLayout,
    globals: wgpu::Buffer,
    view_stride: u64,
    views: Option<(wgpu::Buffer, wgpu::BindGroup, usize)>,
    mesh: Option<(wgpu::Buffer, wgpu::Buffer, Vec<MeshObject>)>,
    atlas: Option<Atlas>,
    readback: Option<(wgpu::Buffer, u64)>,
    max_side: u32,
    max_readback: u64,
    scene: Scene,
}

impl std::fmt::Debug for Renderer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Renderer")
            .field("adapter", &self.adapter_info.name)
            .field("backend", &self.adapter_info.backend)
            .field("camera", &self.camera)
            .finish_non_exhaustive()
    }
}

fn pick_backends(pref: BackendPreference) -> Result<Vec<wgpu::Backends>> {
    let from_env = std::env::var("GATE_RENDER_BACKEND").ok();
    let pref = match from_env.as_deref().map(str::to_ascii_lowercase).as_deref() {
        None | Some("") | Some("auto") => pref,
        Some("vulkan") => BackendPreference::Vulkan,
        Some("gl") | Some("gles") | Some("egl") => BackendPreference::Gl,
        Some(other) => {
            return Err(RenderError::InvalidConfig {
                field: "GATE_RENDER_BACKEND",
                reason: format!("`{other}` is not one of auto, vulkan, gl"),
            });
        }
    };
    Ok(match pref {
        // Native APIs first; GL/EGL only if none of them has an adapter.
        BackendPreference::Auto => vec![
            wgpu::Backends::VULKAN | wgpu::Backends::METAL | wgpu::Backends::DX12,
            wgpu::Backends::GL,
        ],
        BackendPreference::Vulkan => vec![wgpu::Backends::VULKAN],
        BackendPreference::Gl => vec![wgpu::Backends::GL],
    })
}

fn request_adapter(backends: wgpu::Backends) -> std::result::Result<wgpu::Adapter, String> {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    desc.backends = backends;
    let instance = wgpu::Instance::new(desc);
    pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
        power_preference: wgpu::PowerPreference::HighPerformance,
        force_fallback_adapter: false,
        compatible_surface: None,
        apply_limit_buckets: false,
    }))
    .map_err(|e| format!("{backends:?}: {e}"))
}

impl Renderer {
    /// Opens a device and builds the pipeline. The scene starts empty; set
    /// it with [`Renderer::set_scene`].
    pub fn new(cfg: RendererConfig) -> Result<Self> {
        cfg.camera.validate()?;
        let mut tried = Vec::new();
        let mut found = None;
        for backends in pick_backends(cfg.backend)? {
            match request_adapter(backends) {
                Ok(a) => {
                    found = Some(a);
                    break;
                }
                Err(e) => tried.push(e),
            }
        }
        let adapter = found.ok_or_else(|| RenderError::NoAdapter {
            details: tried.join("; "),
        })?;
        let adapter_info = adapter.get_info();
        let limits = adapter.limits();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("gate-render"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            ..Default::default()
        }))
        .map_err(|e| RenderError::Gpu(format!("request_device on {}: {e}", adapter_info.name)))?;
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("scene"),
            source: wgpu::ShaderSource::Wgsl(include_str!("shader.wgsl").into()),
        });
        // One view-projection matrix per view in a storage buffer, indexed
        // by the instance index: changing a bind group's dynamic offset per
        // draw costs ~1 ms on lavapipe, an instance range costs nothing.
        let view_stride = std::mem::size_of::<[[f32; 4]; 4]>() as u64;
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("views+globals"),
            entries: &[
                wgpu::BindGroupLayoutEntry {
                    binding: 0,
                    visibility: wgpu::ShaderStages::VERTEX,
                    ty: wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Storage { read_only: true },
                        has_dynamic_offset: false,
                        min_binding_size: wgpu::BufferSize::new(64),
                    },
                    count: None,
                },
                wgpu::BindGroupLayoutEntry {
                    binding: 1,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Uniform,
                        has_dynamic_offset: false,
                        min_binding_size: wgpu::BufferSize::new(
                            std::mem::size_of::<Globals>() as u64
                        ),
                    },
                    count: None,
                },
            ],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("scene"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let attributes =
            wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x3, 3 => Uint32];
        // Two fragment entry points, not one with a branch on the hue:
        // lavapipe (Mesa 22.3) leaked about 0.5 MB of host memory and 2 ms
        // per render call with the branch in the lighting shader (12 GB
        // over a Split-S student training); split out, it leaks nothing and
        // renders faster, with the same bytes
        // (`crates/gate-render/tests/memory.rs`).
        let make_pipeline = |fragment: &str| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some("scene"),
                layout: Some(&pipeline_layout),
                vertex: wgpu::VertexState {
                    module: &shader,
                    entry_point: Some("vs_main"),
                    compilation_options: Default::default(),
                    buffers: &[Some(wgpu::VertexBufferLayout {
                        array_stride: std::mem::size_of::<Vertex>() as u64,
                        step_mode: wgpu::VertexStepMode::Vertex,
                        attributes: &attributes,
                    })],
                },
                primitive: wgpu::PrimitiveState {
                    topology: wgpu::PrimitiveTopology::TriangleList,
                    // Meshes are wound counter-clockwise seen from outside.
                    cull_mode: Some(wgpu::Face::Back),
                    ..Default::default()
                },
                depth_stencil: Some(wgpu::DepthStencilState {
                    format: DEPTH_FORMAT,
                    depth_write_enabled: Some(true),
                    depth_compare: Some(wgpu::CompareFunction::Less),
                    stencil: Default::default(),
                    bias: Default::default(),
                }),
                multisample: Default::default(),
                fragment: Some(wgpu::FragmentState {
                    module: &shader,
                    entry_point: Some(fragment),
                    compilation_options: Default::default(),
                    targets: &[Some(wgpu::ColorTargetState {
                        format: COLOR_FORMAT,
                        blend: None,
                        write_mask: wgpu::ColorWrites::ALL,
                    })],
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let pipeline = make_pipeline("fs_main");
        let pipeline_hue = make_pipeline("fs_hue");
        let globals = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("globals"),
            size: std::mem::size_of::<Globals>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let device_side = limits.max_texture_dimension_2d;
        let max_side = cfg
            .max_atlas_side
            .map_or(device_side, |s| s.min(device_side));
        if max_side < cfg.camera.width.max(cfg.camera.height) {
            return Err(RenderError::InvalidConfig {
                field: "max_atlas_side",
                reason: format!(
                    "{max_side} px cannot hold one {}x{} view",
                    cfg.camera.width, cfg.camera.height
                ),
            });
        }
        let max_readback = cfg
            .max_readback_bytes
            .map_or(limits.max_buffer_size, |b| b.min(limits.max_buffer_size));
        let one_view = row_bytes(cfg.camera.width) * cfg.camera.height as u64;
        if max_readback < one_view {
            return Err(RenderError::InvalidConfig {
                field: "max_readback_bytes",
                reason: format!(
                    "{max_readback} bytes cannot hold one {}x{} view ({one_view} bytes)",
                    cfg.camera.width, cfg.camera.height
                ),
            });
        }
        Ok(Self {
            device,
            queue,
            adapter_info,
            camera: cfg.camera,
            pipeline,
            pipeline_hue,
            layout,
            globals,
            view_stride,
            views: None,
            mesh: None,
            atlas: None,
            readback: None,
            max_side,
            max_readback,
            scene: Scene::default(),
        })
    }

    /// The adapter in use (name, backend, device type).
    pub fn adapter_info(&self) -> &wgpu::AdapterInfo {
        &self.adapter_info
    }

    /// The camera this renderer draws with.
    pub fn camera(&self) -> &CameraConfig {
        &self.camera
    }

    /// The current scene.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// Uploads a scene (gates, room, distractors) as one vertex buffer.
    pub fn set_scene(&mut self, scene: &Scene) -> Result<()> {
        scene.validate()?;
        let mesh = scene.mesh();
        let vb = self
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("scene vertices"),
                contents: bytemuck::cast_slice(&mesh.vertices),
                usage: wgpu::BufferUsages::VERTEX,
            });
        let ib = self
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("scene indices"),
                contents: bytemuck::cast_slice(&mesh.indices),
                usage: wgpu::BufferUsages::INDEX,
            });
        self.mesh = Some((vb, ib, mesh.objects));
        self.scene = scene.clone();
        Ok(())
    }

    /// The readback buffer's size limit in bytes: the device's
    /// `max_buffer_size`, or [`RendererConfig::max_readback_bytes`] when
    /// lower. Batches larger than that are read back in several parts.
    pub fn max_readback_bytes(&self) -> u64 {
        self.max_readback
    }

    /// Views per atlas that fit the texture limit and whose readback fits
    /// the buffer limit: `(cols, rows)`.
    fn grid_for(&self, k: usize) -> (u32, u32) {
        let (w, h) = (self.camera.width, self.camera.height);
        let mut cols_max = (self.max_side / w).max(1);
        while cols_max > 1 && row_bytes(cols_max * w) * h as u64 > self.max_readback {
            cols_max /= 2;
        }
        let rows_fit = self.max_readback / (row_bytes(cols_max * w) * h as u64);
        let rows_max = (self.max_side / h).min(rows_fit as u32).max(1);
        let per = (cols_max * rows_max) as usize;
        let k = k.min(per) as u32;
        let cols = ((k as f64).sqrt().ceil() as u32).clamp(1, cols_max);
        let rows = k.div_ceil(cols).min(rows_max);
        (cols, rows)
    }

    fn ensure_atlas(&mut self, cols: u32, rows: u32) {
        if let Some(a) = &self.atlas
            && a.cols >= cols
            && a.rows >= rows
        {
            return;
        }
        let (cols, rows) = match &self.atlas {
            Some(a) => (a.cols.max(cols), a.rows.max(rows)),
            None => (cols, rows),
        };
        let size = wgpu::Extent3d {
            width: cols * self.camera.width,
            height: rows * self.camera.height,
            depth_or_array_layers: 1,
        };
        let color = self.device.create_texture(&wgpu::TextureDescriptor {
            label: Some("atlas color"),
            size,
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: COLOR_FORMAT,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
            view_formats: &[],
        });
        let depth = self.device.create_texture(&wgpu::TextureDescriptor {
            label: Some("atlas depth"),
            size,
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: DEPTH_FORMAT,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT,
            view_formats: &[],
        });
        self.atlas = Some(Atlas {
            cols,
            rows,
            color_view: color.create_view(&Default::default()),
            depth_view: depth.create_view(&Default::default()),
            _depth: depth,
            color,
        });
    }

    fn ensure_views(&mut self, n: usize) {
        if let Some((_, _, cap)) = &self.views
            && *cap >= n
        {
            return;
        }
        let cap = n.next_power_of_two().max(16);
        let buf = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("view matrices"),
            size: cap as u64 * self.view_stride,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let bg = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("views+globals"),
            layout: &self.layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: buf.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: self.globals.as_entire_binding(),
                },
            ],
        });
        self.views = Some((buf, bg, cap));
    }

    fn ensure_readback(&mut self, size: u64) {
        if let Some((_, cap)) = &self.readback
            && *cap >= size
        {
            return;
        }
        let buf = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        self.readback = Some((buf, size));
    }

    /// Renders one image per body pose; see [`Renderer::render_into`].
    pub fn render(&mut self, body_poses: &[Pose], settings: &RenderSettings) -> Result<ImageBatch> {
        let mut out = ImageBatch::default();
        self.render_into(body_poses, settings, &mut out)?;
        Ok(out)
    }

    /// Renders the scene from the camera of each drone body pose into `out`
    /// (resized to `[N, H, W, 3]`), in one GPU submission and one readback
    /// (several when the batch's atlases exceed
    /// [`Renderer::max_readback_bytes`]).
    pub fn render_into(
        &mut self,
        body_poses: &[Pose],
        settings: &RenderSettings,
        out: &mut ImageBatch,
    ) -> Result<()> {
        let n = body_poses.len();
        if n == 0 {
            return Err(RenderError::EmptyBatch);
        }
        settings.validate()?;
        if let Some(index) = body_poses.iter().position(|p| !p.is_valid()) {
            return Err(RenderError::NonFinitePose { index });
        }
        let (w, h) = (self.camera.width, self.camera.height);
        let (cols, rows) = self.grid_for(n);
        let per_atlas = (cols * rows) as usize;
        let chunks = n.div_ceil(per_atlas);
        self.ensure_atlas(cols, rows);
        self.ensure_views(n);
        let bytes_per_row = row_bytes(cols * w) as u32;
        let chunk_bytes = bytes_per_row as u64 * (rows * h) as u64;
        // Atlases read back per submission: as many as the buffer limit
        // allows (`grid_for` keeps one atlas within it).
        let per_submit = ((self.max_readback / chunk_bytes) as usize).clamp(1, chunks);
        self.ensure_readback(chunk_bytes * per_submit as u64);

        // Upload per-view matrices and the globals.
        let proj = self.camera.projection_matrix();
        let stride = self.view_stride as usize;
        let mut matrices = vec![0u8; n * stride];
        let mut frusta = Vec::with_capacity(n);
        for (i, p) in body_poses.iter().enumerate() {
            let m: Mat4 = proj * self.camera.view_matrix(p);
            matrices[i * stride..i * stride + 64]
                .copy_from_slice(bytemuck::cast_slice(&m.to_cols_array()));
            frusta.push(frustum_planes(&m));
        }
        let (views_buf, bind_group, _) = self
            .views
            .as_ref()
            .ok_or_else(|| RenderError::Gpu("view buffer missing".into()))?;
        self.queue.write_buffer(views_buf, 0, &matrices);
        let l = glam::Vec3::from_array(LIGHT_DIR).normalize();
        let globals = Globals {
            light: [l.x, l.y, l.z, AMBIENT],
            params: [settings.brightness, settings.hue_shift, DIFFUSE, 0.0],
        };
        self.queue
            .write_buffer(&self.globals, 0, bytemuck::bytes_of(&globals));

        let atlas = self
            .atlas
            .as_ref()
            .ok_or_else(|| RenderError::Gpu("atlas missing".into()))?;
        let (readback, _) = self
            .readback
            .as_ref()
            .ok_or_else(|| RenderError::Gpu("readback buffer missing".into()))?;
        let (wu, hu) = (w as usize, h as usize);
        out.n = n;
        out.height = hu;
        out.width = wu;
        out.data.resize(n * hu * wu * 3, 0);
        let img_len = hu * wu * 3;
        for first_chunk in (0..chunks).step_by(per_submit) {
            let last_chunk = (first_chunk + per_submit).min(chunks);
            let mut encoder = self
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("render batch"),
                });
            for c in first_chunk..last_chunk {
                let first = c * per_atlas;
                let last = (first + per_atlas).min(n);
                {
                    let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                        label: Some("atlas"),
                        color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                            view: &atlas.color_view,
                            depth_slice: None,
                            resolve_target: None,
                            ops: wgpu::Operations {
                                load: wgpu::LoadOp::Clear(wgpu::Color::BLACK),
                                store: wgpu::StoreOp::Store,
                            },
                        })],
                        depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                            view: &atlas.depth_view,
                            depth_ops: Some(wgpu::Operations {
                                load: wgpu::LoadOp::Clear(1.0),
                                store: wgpu::StoreOp::Discard,
                            }),
                            stencil_ops: None,
                        }),
                        timestamp_writes: None,
                        occlusion_query_set: None,
                        multiview_mask: None,
                    });
                    if let Some((vb, ib, objects)) = &self.mesh {
                        pass.set_pipeline(if settings.hue_shift == 0.0 {
                            &self.pipeline
                        } else {
                            &self.pipeline_hue
                        });
                        pass.set_vertex_buffer(0, vb.slice(..));
                        pass.set_index_buffer(ib.slice(..), wgpu::IndexFormat::Uint32);
                        pass.set_bind_group(0, bind_group, &[]);
                        for i in first..last {
                            let k = (i - first) as u32;
                            let (x, y) = ((k % cols) * w, (k / cols) * h);
                            pass.set_viewport(x as f32, y as f32, w as f32, h as f32, 0.0, 1.0);
                            pass.set_scissor_rect(x, y, w, h);
                            // Draw the objects whose bounding sphere meets the
                            // view frustum, merging consecutive index ranges.
                            let planes = &frusta[i];
                            let mut run: Option<(u32, u32)> = None;
                            for o in objects {
                                let visible = !o.radius.is_finite()
                                    || planes
                                        .iter()
                                        .all(|pl| pl.dot(o.center.extend(1.0)) >= -o.radius);
                                match (visible, run) {
                                    (true, Some((s, e))) if e == o.first_index => {
                                        run = Some((s, e + o.index_count))
                                    }
                                    (true, _) => {
                                        if let Some((s, e)) = run {
                                            pass.draw_indexed(s..e, 0, i as u32..i as u32 + 1);
                                        }
                                        run = Some((o.first_index, o.first_index + o.index_count));
                                    }
                                    (false, _) => {}
                                }
                            }
                            if let Some((s, e)) = run {
                                pass.draw_indexed(s..e, 0, i as u32..i as u32 + 1);
                            }
                        }
                    }
                }
                encoder.copy_texture_to_buffer(
                    wgpu::TexelCopyTextureInfo {
                        texture: &atlas.color,
                        mip_level: 0,
                        origin: wgpu::Origin3d::ZERO,
                        aspect: wgpu::TextureAspect::All,
                    },
                    wgpu::TexelCopyBufferInfo {
                        buffer: readback,
                        layout: wgpu::TexelCopyBufferLayout {
                            offset: (c - first_chunk) as u64 * chunk_bytes,
                            bytes_per_row: Some(bytes_per_row),
                            rows_per_image: Some(rows * h),
                        },
                    },
                    wgpu::Extent3d {
                        width: cols * w,
                        height: rows * h,
                        depth_or_array_layers: 1,
                    },
                );
            }
            self.queue.submit(Some(encoder.finish()));

            let total = chunk_bytes * (last_chunk - first_chunk) as u64;
            let slice = readback.slice(..total);
            let (tx, rx) = std::sync::mpsc::channel();
            slice.map_async(wgpu::MapMode::Read, move |r| {
                let _ = tx.send(r);
            });
            self.device
                .poll(wgpu::PollType::wait_indefinitely())
                .map_err(|e| RenderError::Gpu(format!("poll: {e}")))?;
            rx.recv()
                .map_err(|e| RenderError::Gpu(format!("map callback dropped: {e}")))?
                .map_err(|e| RenderError::Gpu(format!("map readback: {e}")))?;
            {
                let mapped = slice
                    .get_mapped_range()
                    .map_err(|e| RenderError::Gpu(format!("mapped range: {e}")))?;
                use rayon::prelude::*;
                let first_view = first_chunk * per_atlas;
                let last_view = (last_chunk * per_atlas).min(n);
                out.data[first_view * img_len..last_view * img_len]
                    .par_chunks_mut(img_len)
                    .enumerate()
                    .for_each(|(j, img)| {
                        let c = j / per_atlas;
                        let k = j % per_atlas;
                        let (col, row) = (k % cols as usize, k / cols as usize);
                        let base = c * chunk_bytes as usize;
                        for y in 0..hu {
                            let src = base + (row * hu + y) * bytes_per_row as usize + col * wu * 4;
                            let src = &mapped[src..src + wu * 4];
                            let dst = &mut img[y * wu * 3..(y + 1) * wu * 3];
                            for (d, s) in dst.chunks_exact_mut(3).zip(src.chunks_exact(4)) {
                                d.copy_from_slice(&s[..3]);
                            }
                        }
                    });
            }
            readback.unmap();
        }
        Ok(())
    }
}

/// Bytes of one readback row `width_px` wide (RGBA8), padded to wgpu's
/// copy alignment.
fn row_bytes(width_px: u32) -> u64 {
    ((width_px * 4).next_multiple_of(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT)) as u64
}

/// The five planes (left, right, bottom, top, near) of a view-projection
/// matrix with depth in [0, 1], normalised so `plane · (p, 1)` is the signed
/// distance (positive inside).
fn frustum_planes(m: &Mat4) -> [glam::Vec4; 5] {
    let r = |k: usize| m.row(k);
    let planes = [r(3) + r(0), r(3) - r(0), r(3) + r(1), r(3) - r(1), r(2)];
    planes.map(|p| p / p.truncate().length())
}
