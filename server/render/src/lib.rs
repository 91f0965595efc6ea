//! Offscreen snapshots of the twin with wgpu (Vulkan or GL, e.g. Mesa's lavapipe on a CPU):
//! the scene posed at given joint angles, lit by a directional sun and sky ambient, with a
//! depth buffer and 4× multisampling, plus overlays — the contact-force arrow at the tool,
//! the commanded target, and the joystick's stiffness as a coloured gauge — from a camera
//! preset; read back and encoded as PNG. No adapter is a [`RenderError`], never a panic.

mod camera;
mod overlays;
mod shader;

pub use camera::Camera;
use camera::camera;
pub use overlays::{Overlays, StreamedState};

use hydrotwin_scene::mesh::Mesh;
use hydrotwin_scene::{MATERIALS, Model, environment, material};
use nalgebra::{Isometry3, Matrix4, Point3, Vector3};

/// Why a snapshot could not be made.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// No GPU or software adapter (install Mesa's `mesa-vulkan-drivers` for lavapipe).
    #[error("no graphics adapter: {0}")]
    NoAdapter(String),
    /// The device could not be created or lost.
    #[error("graphics device: {0}")]
    Device(String),
    /// A size outside 16…4096 px, or beyond the adapter's limit.
    #[error("size {width}×{height}: expected 16 to {max} px each way")]
    Size {
        /// Asked width.
        width: u32,
        /// Asked height.
        height: u32,
        /// Largest side.
        max: u32,
    },
    /// Reading the image back or encoding it failed.
    #[error("readback: {0}")]
    Readback(String),
}

/// What a snapshot shows.
#[derive(Clone, Debug)]
pub struct View<'a> {
    /// The machine's scene.
    pub model: &'a Model,
    /// Its base height above the ground, m.
    pub base_height_m: f64,
    /// Joint angles, rad.
    pub joints_rad: &'a [f64],
    /// The world (ground, rocks, trees), if any.
    pub world: Option<&'a control_core::sim::Environment>,
    /// The camera.
    pub camera: Camera,
    /// Overlays.
    pub overlays: Overlays,
}

/// A vertex as the shader takes it: position, normal, colour, `[metallic, roughness]`
/// (roughness < 0: unlit).
const VERTEX_BYTES: u64 = 48;

#[derive(Default)]
struct Geometry {
    bytes: Vec<u8>,
    indices: Vec<u32>,
    vertices: u32,
}

impl Geometry {
    fn push(&mut self, mesh: &Mesh, pose: &Isometry3<f64>, color: [f32; 4], params: [f32; 2]) {
        for (p, n) in mesh.positions.iter().zip(&mesh.normals) {
            let w = pose * Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            let m = pose.rotation * Vector3::new(f64::from(n[0]), f64::from(n[1]), f64::from(n[2]));
            for v in [
                w.x as f32, w.y as f32, w.z as f32, m.x as f32, m.y as f32, m.z as f32,
            ] {
                self.bytes.extend_from_slice(&v.to_le_bytes());
            }
            for v in color.iter().chain(params.iter()) {
                self.bytes.extend_from_slice(&v.to_le_bytes());
            }
        }
        self.indices
            .extend(mesh.indices.iter().map(|i| i + self.vertices));
        self.vertices += mesh.positions.len() as u32;
    }

    fn material(&mut self, mesh: &Mesh, pose: &Isometry3<f64>, index: usize) {
        let m = MATERIALS[index.min(MATERIALS.len() - 1)];
        self.push(mesh, pose, m.base_color, [m.metallic, m.roughness]);
    }
}

/// The renderer: one device, its pipelines, reused across snapshots.
pub struct Renderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    scene: wgpu::RenderPipeline,
    overlay: wgpu::RenderPipeline,
    layout: wgpu::BindGroupLayout,
    max_side: u32,
    /// What the adapter is, e.g. `llvmpipe (LLVM 15.0.6, 256 bits) (Vulkan)`.
    pub adapter: String,
}

const COLOR: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8UnormSrgb;
const DEPTH: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;
const SAMPLES: u32 = 4;
/// The sky behind the scene (linear).
const SKY: wgpu::Color = wgpu::Color {
    r: 0.55,
    g: 0.68,
    b: 0.85,
    a: 1.0,
};

impl Renderer {
    /// Finds an adapter (Vulkan; GL only where there is no Vulkan adapter; or what
    /// `WGPU_BACKEND` names) and builds the pipelines.
    pub fn new() -> Result<Renderer, RenderError> {
        let tries = wgpu::Backends::from_env().map_or_else(
            || vec![wgpu::Backends::VULKAN, wgpu::Backends::GL],
            |b| vec![b],
        );
        let mut why = String::from("no backend to try");
        let mut found = None;
        for backends in tries {
            let mut descriptor = wgpu::InstanceDescriptor::new_without_display_handle();
            descriptor.backends = backends;
            let instance = wgpu::Instance::new(descriptor);
            match pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
                compatible_surface: None,
                ..Default::default()
            })) {
                Ok(adapter) => {
                    found = Some(adapter);
                    break;
                }
                Err(e) => why = format!("{backends:?}: {e}"),
            }
        }
        let adapter = found.ok_or(RenderError::NoAdapter(why))?;
        let info = adapter.get_info();
        let limits = wgpu::Limits::downlevel_webgl2_defaults().using_resolution(adapter.limits());
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("hydrotwin snapshots"),
            required_limits: limits.clone(),
            ..Default::default()
        }))
        .map_err(|e| RenderError::Device(e.to_string()))?;
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("twin"),
            source: wgpu::ShaderSource::Wgsl(shader::WGSL.into()),
        });
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("uniforms"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            }],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("twin"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let attributes = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x4, 3 => Float32x2];
        let pipeline = |depth_compare, depth_write, label| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(label),
                layout: Some(&pipeline_layout),
                vertex: wgpu::VertexState {
                    module: &module,
                    entry_point: Some("vs"),
                    compilation_options: Default::default(),
                    buffers: &[Some(wgpu::VertexBufferLayout {
                        array_stride: VERTEX_BYTES,
                        step_mode: wgpu::VertexStepMode::Vertex,
                        attributes: &attributes,
                    })],
                },
                primitive: wgpu::PrimitiveState {
                    cull_mode: Some(wgpu::Face::Back),
                    ..Default::default()
                },
                depth_stencil: Some(wgpu::DepthStencilState {
                    format: DEPTH,
                    depth_write_enabled: Some(depth_write),
                    depth_compare: Some(depth_compare),
                    stencil: Default::default(),
                    bias: Default::default(),
                }),
                multisample: wgpu::MultisampleState {
                    count: SAMPLES,
                    ..Default::default()
                },
                fragment: Some(wgpu::FragmentState {
                    module: &module,
                    entry_point: Some("fs"),
                    compilation_options: Default::default(),
                    targets: &[Some(wgpu::ColorTargetState {
                        format: COLOR,
                        blend: Some(wgpu::BlendState::ALPHA_BLENDING),
                        write_mask: wgpu::ColorWrites::ALL,
                    })],
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let scene = pipeline(wgpu::CompareFunction::Less, true, "scene");
        let overlay = pipeline(wgpu::CompareFunction::Always, false, "overlay");
        Ok(Renderer {
            max_side: limits.max_texture_dimension_2d.min(4096),
            device,
            queue,
            scene,
            overlay,
            layout,
            adapter: format!("{} ({:?})", info.name, info.backend),
        })
    }

    /// Renders `view` at `width`×`height` and returns the RGBA8 (sRGB) pixels, row by row.
    pub fn render(&self, view: &View<'_>, width: u32, height: u32) -> Result<Vec<u8>, RenderError> {
        if !(16..=self.max_side).contains(&width) || !(16..=self.max_side).contains(&height) {
            return Err(RenderError::Size {
                width,
                height,
                max: self.max_side,
            });
        }
        let (world, screen, eye, view_proj) = build(view, width, height);
        let scene_uniforms = uniforms(&view_proj, &eye);
        let screen_uniforms = uniforms(&Matrix4::identity(), &eye);
        let d = &self.device;
        let texture = |format, samples, usage| {
            d.create_texture(&wgpu::TextureDescriptor {
                label: None,
                size: wgpu::Extent3d {
                    width,
                    height,
                    depth_or_array_layers: 1,
                },
                mip_level_count: 1,
                sample_count: samples,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        let msaa = texture(COLOR, SAMPLES, wgpu::TextureUsages::RENDER_ATTACHMENT);
        let resolved = texture(
            COLOR,
            1,
            wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
        );
        let depth = texture(DEPTH, SAMPLES, wgpu::TextureUsages::RENDER_ATTACHMENT);
        let buffer = |bytes: &[u8], usage| {
            let b = d.create_buffer(&wgpu::BufferDescriptor {
                label: None,
                size: (bytes.len() as u64).max(16).next_multiple_of(4),
                usage: usage | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            self.queue.write_buffer(&b, 0, bytes);
            b
        };
        let index_bytes =
            |g: &Geometry| -> Vec<u8> { g.indices.iter().flat_map(|i| i.to_le_bytes()).collect() };
        let draws: Vec<(
            &wgpu::RenderPipeline,
            wgpu::Buffer,
            wgpu::Buffer,
            u32,
            wgpu::BindGroup,
        )> = [
            (&self.scene, &world, &scene_uniforms),
            (&self.overlay, &screen, &screen_uniforms),
        ]
        .into_iter()
        .filter(|(_, g, _)| !g.indices.is_empty())
        .map(|(pipeline, g, u)| {
            let ub = buffer(u, wgpu::BufferUsages::UNIFORM);
            let bind = d.create_bind_group(&wgpu::BindGroupDescriptor {
                label: None,
                layout: &self.layout,
                entries: &[wgpu::BindGroupEntry {
                    binding: 0,
                    resource: ub.as_entire_binding(),
                }],
            });
            (
                pipeline,
                buffer(&g.bytes, wgpu::BufferUsages::VERTEX),
                buffer(&index_bytes(g), wgpu::BufferUsages::INDEX),
                g.indices.len() as u32,
                bind,
            )
        })
        .collect();
        let mut encoder = d.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        {
            let msaa_view = msaa.create_view(&Default::default());
            let resolved_view = resolved.create_view(&Default::default());
            let depth_view = depth.create_view(&Default::default());
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("snapshot"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &msaa_view,
                    depth_slice: None,
                    resolve_target: Some(&resolved_view),
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(SKY),
                        store: wgpu::StoreOp::Discard,
                    },
                })],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &depth_view,
                    depth_ops: Some(wgpu::Operations {
                        load: wgpu::LoadOp::Clear(1.0),
                        store: wgpu::StoreOp::Discard,
                    }),
                    stencil_ops: None,
                }),
                ..Default::default()
            });
            for (pipeline, vertices, indices, count, bind) in &draws {
                pass.set_pipeline(pipeline);
                pass.set_bind_group(0, bind, &[]);
                pass.set_vertex_buffer(0, vertices.slice(..));
                pass.set_index_buffer(indices.slice(..), wgpu::IndexFormat::Uint32);
                pass.draw_indexed(0..*count, 0, 0..1);
            }
        }
        self.read_back(encoder, &resolved, width, height)
    }

    /// Copies the resolved `texture` out through `encoder` and returns its RGBA8 rows,
    /// without wgpu's row padding.
    fn read_back(
        &self,
        mut encoder: wgpu::CommandEncoder,
        resolved: &wgpu::Texture,
        width: u32,
        height: u32,
    ) -> Result<Vec<u8>, RenderError> {
        let d = &self.device;
        let padded = (width * 4).next_multiple_of(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT);
        let readback = d.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: u64::from(padded) * u64::from(height),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        encoder.copy_texture_to_buffer(
            wgpu::TexelCopyTextureInfo {
                texture: resolved,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            wgpu::TexelCopyBufferInfo {
                buffer: &readback,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(padded),
                    rows_per_image: Some(height),
                },
            },
            wgpu::Extent3d {
                width,
                height,
                depth_or_array_layers: 1,
            },
        );
        self.queue.submit([encoder.finish()]);
        let slice = readback.slice(..);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        d.poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| RenderError::Readback(e.to_string()))?;
        rx.recv()
            .map_err(|e| RenderError::Readback(e.to_string()))?
            .map_err(|e| RenderError::Readback(e.to_string()))?;
        let mapped = slice
            .get_mapped_range()
            .map_err(|e| RenderError::Readback(e.to_string()))?;
        let mut pixels = Vec::with_capacity((width * height * 4) as usize);
        for row in mapped.chunks(padded as usize).take(height as usize) {
            pixels.extend_from_slice(&row[..(width * 4) as usize]);
        }
        drop(mapped);
        readback.unmap();
        Ok(pixels)
    }
}

/// A pass's uniforms: the clip-from-world matrix, the eye and the sun's direction, as f32.
fn uniforms(m: &Matrix4<f64>, eye: &Point3<f64>) -> Vec<u8> {
    let light = Vector3::new(-0.45, 0.35, -0.82).normalize();
    let mut bytes = Vec::with_capacity(96);
    for v in m.as_slice() {
        bytes.extend_from_slice(&(*v as f32).to_le_bytes());
    }
    for v in [eye.x, eye.y, eye.z, 1.0, light.x, light.y, light.z, 0.0] {
        bytes.extend_from_slice(&(v as f32).to_le_bytes());
    }
    bytes
}

/// Encodes RGBA8 pixels as PNG.
pub fn png(pixels: &[u8], width: u32, height: u32) -> Result<Vec<u8>, RenderError> {
    let mut out = Vec::new();
    {
        let mut encoder = png::Encoder::new(&mut out, width, height);
        encoder.set_color(png::ColorType::Rgba);
        encoder.set_depth(png::BitDepth::Eight);
        let mut writer = encoder
            .write_header()
            .map_err(|e| RenderError::Readback(e.to_string()))?;
        writer
            .write_image_data(pixels)
            .map_err(|e| RenderError::Readback(e.to_string()))?;
    }
    Ok(out)
}

/// A PNG of `machine` at `joints_rad` (its home pose where they are not one per joint) with
/// `overlays`, in `world`, from `camera`, `width × height`: what `hydrotwin snapshot` and
/// `GET /api/sessions/{id}/snapshot.png` both render.
pub fn snapshot(
    renderer: &Renderer,
    machine: &control_core::machine::Machine,
    joints_rad: &[f64],
    overlays: Overlays,
    world: Option<&control_core::sim::Environment>,
    camera: Camera,
    (width, height): (u32, u32),
) -> Result<Vec<u8>, RenderError> {
    let model = Model::build(machine);
    let joints = if joints_rad.len() == machine.joints.len() {
        joints_rad
    } else {
        &model.home_rad
    };
    let view = View {
        model: &model,
        base_height_m: machine.undercarriage.base_height_m,
        joints_rad: joints,
        world,
        camera,
        overlays,
    };
    let pixels = renderer.render(&view, width, height)?;
    png(&pixels, width, height)
}

/// The world geometry (scene, environment, force arrow, target), the screen-space overlays
/// (the stiffness gauge and joystick), the camera's eye and its projection × view.
fn build(
    view: &View<'_>,
    width: u32,
    height: u32,
) -> (Geometry, Geometry, Point3<f64>, Matrix4<f64>) {
    let model = view.model;
    let posed = model.pose(view.joints_rad);
    let mut world = Geometry::default();
    for (node, pose) in model.nodes.iter().zip(&posed.nodes) {
        for (m, mesh) in &node.meshes {
            world.material(mesh, pose, *m);
        }
    }
    for (piece, pose) in model.pieces.iter().zip(&posed.pieces) {
        world.material(&piece.mesh.1, pose, piece.mesh.0);
    }
    let lift = Isometry3::translation(0.0, 0.0, view.base_height_m);
    let tool = model
        .joint_nodes
        .len()
        .checked_sub(1)
        .and_then(|j| model.mount_pose(&posed, j))
        .unwrap_or(lift);
    if let Some(w) = view.world {
        let meshes = environment(w, view.base_height_m, 25.0);
        for (m, mesh) in &meshes.fixed {
            world.material(mesh, &Isometry3::identity(), *m);
        }
        for tree in &meshes.trees {
            let [x, y, z] = tree.foot_m;
            let at = Isometry3::translation(x, y, z);
            for (m, mesh) in &tree.parts {
                world.material(mesh, &at, *m);
            }
        }
    }
    // Without a world, still a plate to stand on (the machine's tracks are on it).
    if view.world.is_none() {
        let plate = Mesh::cuboid([-25.0, -25.0, -0.05], [25.0, 25.0, 0.0]);
        world.material(&plate, &Isometry3::identity(), material::GROUND);
    }
    if let Some(arrow) = view.overlays.force_arrow() {
        use hydrotwin_scene::overlays::ForceArrow as A;
        let (dir, length) = (arrow.direction.into_inner(), arrow.length_m);
        let start = Point3::from(tool.translation.vector);
        let shaft_end = start + dir * (length * A::SHAFT_SHARE);
        let mut mesh = Mesh::cylinder(start, shaft_end, A::SHAFT_RADIUS_M, 16);
        mesh.append(&Mesh::cone(
            shaft_end,
            start + dir * length,
            A::HEAD_RADIUS_M,
            16,
        ));
        world.push(&mesh, &Isometry3::identity(), A::COLOR, [0.0, -1.0]);
    }
    if let Some(t) = view
        .overlays
        .target_m
        .filter(|t| t.iter().all(|v| v.is_finite()))
    {
        let centre = lift * t;
        let mut ghost = Mesh::sphere(centre, hydrotwin_scene::overlays::GHOST_RADIUS_M, 10, 16);
        for axis in [Vector3::x(), Vector3::y(), Vector3::z()] {
            ghost.append(&Mesh::cylinder(
                centre - axis * 0.4,
                centre + axis * 0.4,
                0.025,
                8,
            ));
        }
        world.push(
            &ghost,
            &Isometry3::identity(),
            hydrotwin_scene::overlays::GHOST_COLOR,
            [0.0, -1.0],
        );
    }
    let aspect = f64::from(width) / f64::from(height);
    let screen = view
        .overlays
        .stiffness
        .filter(|k| k.is_finite())
        .map_or_else(Geometry::default, |k| gauge(k, aspect));
    let (eye, view_proj) = camera(view, &posed, &world, aspect);
    (world, screen, eye, view_proj)
}

/// The stiffness gauge in clip space for a `k` of 0…1 (of the axis's range) and the
/// viewport's `aspect`: a bar at the bottom left, its fill coloured green (soft) to red, and
/// above it the joystick, its stick and knob in the same colour (what the hand feels).
fn gauge(k: f64, aspect: f64) -> Geometry {
    let mut screen = Geometry::default();
    let k = k.clamp(0.0, 1.0);
    let (x0, y0, w, h) = (-0.95, -0.93, 0.06 / aspect * 3.0, 0.5);
    let frame = Mesh::cuboid(
        [x0 - 0.01, y0 - 0.01, 0.5],
        [x0 + w + 0.01, y0 + h + 0.01, 0.5],
    );
    screen.push(
        &frame,
        &Isometry3::identity(),
        [0.08, 0.08, 0.08, 0.85],
        [0.0, -1.0],
    );
    let fill = Mesh::cuboid([x0, y0, 0.4], [x0 + w, y0 + h * k.max(0.02), 0.4]);
    let color = [
        (2.0 * k).min(1.0) as f32,
        (2.0 * (1.0 - k)).min(1.0) as f32,
        0.1,
        1.0,
    ];
    screen.push(&fill, &Isometry3::identity(), color, [0.0, -1.0]);
    // The joystick above it, its stick and knob in the same colour: what the hand feels.
    let ellipse = |cx: f64, cy: f64, r: f64| -> Vec<[f64; 2]> {
        (0..24)
            .map(|i| {
                let a = std::f64::consts::TAU * f64::from(i) / 24.0;
                [cx + r * a.cos() / aspect, cy + r * a.sin()]
            })
            .collect()
    };
    let (cx, cy) = (x0 + w / 2.0, y0 + h + 0.1);
    let base = Mesh::extrusion(&ellipse(cx, cy, 0.06), 0.3, 0.3);
    screen.push(
        &base,
        &Isometry3::identity(),
        [0.15, 0.15, 0.15, 0.9],
        [0.0, -1.0],
    );
    let (sx, sy) = (cx + 0.02 / aspect, cy + 0.16);
    let half = 0.012 / aspect;
    let stick = Mesh::extrusion(
        &[
            [cx - half, cy],
            [cx + half, cy],
            [sx + half, sy],
            [sx - half, sy],
        ],
        0.2,
        0.2,
    );
    screen.push(&stick, &Isometry3::identity(), color, [0.0, -1.0]);
    let knob = Mesh::extrusion(&ellipse(sx, sy, 0.035), 0.1, 0.1);
    screen.push(&knob, &Isometry3::identity(), color, [0.0, -1.0]);
    screen
}
