//! The viewport's wgpu renderer, run inside egui's paint callback.
//!
//! egui's render pass has no depth buffer, so each frame goes in two steps: in `prepare` the scene
//! is drawn into the renderer's own 4x-multisampled colour + depth target (resolved into a plain
//! texture), then in `paint` a full-viewport triangle copies that texture into egui's pass inside
//! the viewport's rectangle. Markers, joints, the head and camera centres are one instanced draw of
//! a unit sphere mesh; bones and body segments one of a unit cylinder; grid, axes, frusta and rays
//! one line list. Shaders: `shaders/scene.wgsl`, `shaders/composite.wgsl`.

use eframe::egui_wgpu::{self, wgpu, CallbackResources, CallbackTrait};
use glam::{Mat4, Vec3};
use wgpu::util::DeviceExt;

use crate::gui::viewport::scene::{CylinderInstance, LineVertex, SceneInstances, SphereInstance};

pub const SCENE_WGSL: &str = include_str!("../../../shaders/scene.wgsl");
pub const COMPOSITE_WGSL: &str = include_str!("../../../shaders/composite.wgsl");

const SAMPLES: u32 = 4;
const COLOUR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8UnormSrgb;
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Globals {
    clip_from_world: [[f32; 4]; 4],
    eye_position: [f32; 4],
    light_direction: [f32; 4],
}

/// What one frame of the viewport needs on the GPU side.
pub struct ViewportFrame {
    pub instances: SceneInstances,
    pub clip_from_world: Mat4,
    pub eye_position: Vec3,
    /// The viewport's size in physical pixels.
    pub size_px: [u32; 2],
    /// Linear RGBA.
    pub background: [f64; 4],
}

/// The paint callback handed to egui each frame.
pub struct ViewportCallback(pub ViewportFrame);

impl CallbackTrait for ViewportCallback {
    fn prepare(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        _screen: &egui_wgpu::ScreenDescriptor,
        encoder: &mut wgpu::CommandEncoder,
        resources: &mut CallbackResources,
    ) -> Vec<wgpu::CommandBuffer> {
        if let Some(renderer) = resources.get_mut::<ViewportRenderer>() {
            renderer.prepare(device, queue, encoder, &self.0);
        }
        Vec::new()
    }

    fn paint(&self, _info: egui::PaintCallbackInfo, pass: &mut wgpu::RenderPass<'static>, resources: &CallbackResources) {
        if let Some(renderer) = resources.get::<ViewportRenderer>() {
            renderer.paint(pass);
        }
    }
}

struct Mesh {
    vertices: wgpu::Buffer,
    indices: wgpu::Buffer,
    index_count: u32,
}

/// A vertex buffer that grows to fit the largest frame seen.
struct InstanceBuffer {
    buffer: wgpu::Buffer,
    capacity: u64,
    count: u32,
    label: &'static str,
}

impl InstanceBuffer {
    fn new(device: &wgpu::Device, label: &'static str) -> Self {
        let capacity = 4096;
        let buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: capacity,
            usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        Self { buffer, capacity, count: 0, label }
    }

    fn upload<T: bytemuck::Pod>(&mut self, device: &wgpu::Device, queue: &wgpu::Queue, items: &[T]) {
        let bytes: &[u8] = bytemuck::cast_slice(items);
        if bytes.len() as u64 > self.capacity {
            self.capacity = (bytes.len() as u64).next_power_of_two();
            self.buffer = device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(self.label),
                size: self.capacity,
                usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
        }
        if !bytes.is_empty() {
            queue.write_buffer(&self.buffer, 0, bytes);
        }
        self.count = items.len() as u32;
    }
}

struct Target {
    size: [u32; 2],
    multisampled: wgpu::TextureView,
    depth: wgpu::TextureView,
    resolved: wgpu::TextureView,
    composite: wgpu::BindGroup,
}

/// GPU state of the viewport; lives in egui-wgpu's callback resources.
pub struct ViewportRenderer {
    spheres: wgpu::RenderPipeline,
    translucent_spheres: wgpu::RenderPipeline,
    cylinders: wgpu::RenderPipeline,
    translucent_cylinders: wgpu::RenderPipeline,
    lines: wgpu::RenderPipeline,
    composite: wgpu::RenderPipeline,
    composite_layout: wgpu::BindGroupLayout,
    composite_uniform: wgpu::Buffer,
    sampler: wgpu::Sampler,
    globals: wgpu::Buffer,
    globals_group: wgpu::BindGroup,
    sphere_mesh: Mesh,
    cylinder_mesh: Mesh,
    sphere_instances: InstanceBuffer,
    translucent_sphere_instances: InstanceBuffer,
    cylinder_instances: InstanceBuffer,
    translucent_cylinder_instances: InstanceBuffer,
    line_vertices: InstanceBuffer,
    target: Option<Target>,
}

impl ViewportRenderer {
    /// Create the renderer and store it in the render state's callback resources.
    pub fn install(render_state: &egui_wgpu::RenderState) {
        let renderer = Self::new(&render_state.device, render_state.target_format);
        render_state.renderer.write().callback_resources.insert(renderer);
    }

    pub fn new(device: &wgpu::Device, target_format: wgpu::TextureFormat) -> Self {
        let scene = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("scene.wgsl"),
            source: wgpu::ShaderSource::Wgsl(SCENE_WGSL.into()),
        });
        let composite_module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("composite.wgsl"),
            source: wgpu::ShaderSource::Wgsl(COMPOSITE_WGSL.into()),
        });
        let globals_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("viewport globals"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
                ty: wgpu::BindingType::Buffer { ty: wgpu::BufferBindingType::Uniform, has_dynamic_offset: false, min_binding_size: None },
                count: None,
            }],
        });
        let globals = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("viewport globals"),
            size: std::mem::size_of::<Globals>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let globals_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("viewport globals"),
            layout: &globals_layout,
            entries: &[wgpu::BindGroupEntry { binding: 0, resource: globals.as_entire_binding() }],
        });
        let scene_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("viewport scene"),
            bind_group_layouts: &[Some(&globals_layout)],
            immediate_size: 0,
        });
        let mesh_layout = wgpu::VertexBufferLayout {
            array_stride: 24,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3],
        };
        let sphere_layout = wgpu::VertexBufferLayout {
            array_stride: std::mem::size_of::<SphereInstance>() as u64,
            step_mode: wgpu::VertexStepMode::Instance,
            attributes: &wgpu::vertex_attr_array![2 => Float32x4, 3 => Float32x4],
        };
        let cylinder_layout = wgpu::VertexBufferLayout {
            array_stride: std::mem::size_of::<CylinderInstance>() as u64,
            step_mode: wgpu::VertexStepMode::Instance,
            attributes: &wgpu::vertex_attr_array![2 => Float32x4, 3 => Float32x4, 4 => Float32x4],
        };
        let line_layout = wgpu::VertexBufferLayout {
            array_stride: std::mem::size_of::<LineVertex>() as u64,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x4],
        };
        let pipeline = |label: &str,
                        vertex_entry: &str,
                        fragment_entry: &str,
                        buffers: &[Option<wgpu::VertexBufferLayout>],
                        topology: wgpu::PrimitiveTopology,
                        translucent: bool| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(label),
                layout: Some(&scene_layout),
                vertex: wgpu::VertexState {
                    module: &scene,
                    entry_point: Some(vertex_entry),
                    buffers,
                    compilation_options: Default::default(),
                },
                primitive: wgpu::PrimitiveState { topology, cull_mode: None, ..Default::default() },
                depth_stencil: Some(wgpu::DepthStencilState {
                    format: DEPTH_FORMAT,
                    depth_write_enabled: Some(!translucent),
                    depth_compare: Some(wgpu::CompareFunction::Less),
                    stencil: Default::default(),
                    bias: Default::default(),
                }),
                multisample: wgpu::MultisampleState { count: SAMPLES, mask: !0, alpha_to_coverage_enabled: false },
                fragment: Some(wgpu::FragmentState {
                    module: &scene,
                    entry_point: Some(fragment_entry),
                    targets: &[Some(wgpu::ColorTargetState {
                        format: COLOUR_FORMAT,
                        blend: Some(if translucent { wgpu::BlendState::ALPHA_BLENDING } else { wgpu::BlendState::REPLACE }),
                        write_mask: wgpu::ColorWrites::ALL,
                    })],
                    compilation_options: Default::default(),
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let triangles = wgpu::PrimitiveTopology::TriangleList;
        let sphere_buffers = [Some(mesh_layout.clone()), Some(sphere_layout)];
        let cylinder_buffers = [Some(mesh_layout), Some(cylinder_layout)];
        let spheres = pipeline("spheres", "vs_sphere", "fs_shaded", &sphere_buffers, triangles, false);
        let translucent_spheres = pipeline("translucent spheres", "vs_sphere", "fs_shaded", &sphere_buffers, triangles, true);
        let cylinders = pipeline("cylinders", "vs_cylinder", "fs_shaded", &cylinder_buffers, triangles, false);
        let translucent_cylinders = pipeline("translucent cylinders", "vs_cylinder", "fs_shaded", &cylinder_buffers, triangles, true);
        let lines = pipeline("lines", "vs_line", "fs_line", &[Some(line_layout)], wgpu::PrimitiveTopology::LineList, false);

        let composite_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("viewport composite"),
            entries: &[
                wgpu::BindGroupLayoutEntry {
                    binding: 0,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Texture {
                        multisampled: false,
                        sample_type: wgpu::TextureSampleType::Float { filterable: true },
                        view_dimension: wgpu::TextureViewDimension::D2,
                    },
                    count: None,
                },
                wgpu::BindGroupLayoutEntry {
                    binding: 1,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
                    count: None,
                },
                wgpu::BindGroupLayoutEntry {
                    binding: 2,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Uniform,
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                    count: None,
                },
            ],
        });
        let composite_pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("viewport composite"),
            bind_group_layouts: &[Some(&composite_layout)],
            immediate_size: 0,
        });
        let composite = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("viewport composite"),
            layout: Some(&composite_pipeline_layout),
            vertex: wgpu::VertexState {
                module: &composite_module,
                entry_point: Some("vs_fullscreen"),
                buffers: &[],
                compilation_options: Default::default(),
            },
            primitive: Default::default(),
            depth_stencil: None,
            // egui's pass: eframe and kittest both run it single-sampled (NativeOptions::multisampling 0).
            multisample: Default::default(),
            fragment: Some(wgpu::FragmentState {
                module: &composite_module,
                entry_point: Some("fs_composite"),
                targets: &[Some(wgpu::ColorTargetState { format: target_format, blend: None, write_mask: wgpu::ColorWrites::ALL })],
                compilation_options: Default::default(),
            }),
            multiview_mask: None,
            cache: None,
        });
        let encode = if target_format.is_srgb() { 0.0f32 } else { 1.0 };
        let composite_uniform = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("viewport composite flags"),
            contents: bytemuck::cast_slice(&[encode, 0.0, 0.0, 0.0]),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("viewport composite"),
            mag_filter: wgpu::FilterMode::Nearest,
            min_filter: wgpu::FilterMode::Nearest,
            ..Default::default()
        });
        let (sphere_vertices, sphere_indices) = sphere_mesh(16, 10);
        let (cylinder_vertices, cylinder_indices) = cylinder_mesh(16);
        Self {
            spheres,
            translucent_spheres,
            cylinders,
            translucent_cylinders,
            lines,
            composite,
            composite_layout,
            composite_uniform,
            sampler,
            globals,
            globals_group,
            sphere_mesh: upload_mesh(device, "sphere mesh", &sphere_vertices, &sphere_indices),
            cylinder_mesh: upload_mesh(device, "cylinder mesh", &cylinder_vertices, &cylinder_indices),
            sphere_instances: InstanceBuffer::new(device, "sphere instances"),
            translucent_sphere_instances: InstanceBuffer::new(device, "translucent sphere instances"),
            cylinder_instances: InstanceBuffer::new(device, "cylinder instances"),
            translucent_cylinder_instances: InstanceBuffer::new(device, "translucent cylinder instances"),
            line_vertices: InstanceBuffer::new(device, "line vertices"),
            target: None,
        }
    }

    fn ensure_target(&mut self, device: &wgpu::Device, size: [u32; 2]) {
        if self.target.as_ref().is_some_and(|t| t.size == size) {
            return;
        }
        let texture = |label: &str, format, samples, usage| {
            device
                .create_texture(&wgpu::TextureDescriptor {
                    label: Some(label),
                    size: wgpu::Extent3d { width: size[0], height: size[1], depth_or_array_layers: 1 },
                    mip_level_count: 1,
                    sample_count: samples,
                    dimension: wgpu::TextureDimension::D2,
                    format,
                    usage,
                    view_formats: &[],
                })
                .create_view(&Default::default())
        };
        let attachment = wgpu::TextureUsages::RENDER_ATTACHMENT;
        let multisampled = texture("viewport colour (msaa)", COLOUR_FORMAT, SAMPLES, attachment);
        let depth = texture("viewport depth", DEPTH_FORMAT, SAMPLES, attachment);
        let resolved = texture("viewport colour", COLOUR_FORMAT, 1, attachment | wgpu::TextureUsages::TEXTURE_BINDING);
        let composite = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("viewport composite"),
            layout: &self.composite_layout,
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: wgpu::BindingResource::TextureView(&resolved) },
                wgpu::BindGroupEntry { binding: 1, resource: wgpu::BindingResource::Sampler(&self.sampler) },
                wgpu::BindGroupEntry { binding: 2, resource: self.composite_uniform.as_entire_binding() },
            ],
        });
        self.target = Some(Target { size, multisampled, depth, resolved, composite });
    }

    /// Upload the frame and draw it into the renderer's own target.
    pub fn prepare(&mut self, device: &wgpu::Device, queue: &wgpu::Queue, encoder: &mut wgpu::CommandEncoder, frame: &ViewportFrame) {
        let size = [frame.size_px[0].clamp(1, 8192), frame.size_px[1].clamp(1, 8192)];
        self.ensure_target(device, size);
        let eye = frame.eye_position;
        let globals = Globals {
            clip_from_world: frame.clip_from_world.to_cols_array_2d(),
            eye_position: eye.extend(1.0).into(),
            // A head-light from slightly above the eye.
            light_direction: (-(eye + Vec3::Z * 0.3 * eye.length())).normalize_or(Vec3::NEG_Z).extend(0.0).into(),
        };
        queue.write_buffer(&self.globals, 0, bytemuck::bytes_of(&globals));
        let i = &frame.instances;
        self.sphere_instances.upload(device, queue, &i.spheres);
        self.translucent_sphere_instances.upload(device, queue, &i.translucent_spheres);
        self.cylinder_instances.upload(device, queue, &i.cylinders);
        self.translucent_cylinder_instances.upload(device, queue, &i.translucent_cylinders);
        self.line_vertices.upload(device, queue, &i.lines);
        let Some(target) = &self.target else { return };
        let [r, g, b, a] = frame.background;
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("viewport scene"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: &target.multisampled,
                resolve_target: Some(&target.resolved),
                ops: wgpu::Operations { load: wgpu::LoadOp::Clear(wgpu::Color { r, g, b, a }), store: wgpu::StoreOp::Discard },
                depth_slice: None,
            })],
            depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                view: &target.depth,
                depth_ops: Some(wgpu::Operations { load: wgpu::LoadOp::Clear(1.0), store: wgpu::StoreOp::Discard }),
                stencil_ops: None,
            }),
            ..Default::default()
        });
        pass.set_bind_group(0, &self.globals_group, &[]);
        if self.line_vertices.count > 0 {
            pass.set_pipeline(&self.lines);
            pass.set_vertex_buffer(0, self.line_vertices.buffer.slice(..));
            pass.draw(0..self.line_vertices.count, 0..1);
        }
        draw_instanced(&mut pass, &self.spheres, &self.sphere_mesh, &self.sphere_instances);
        draw_instanced(&mut pass, &self.cylinders, &self.cylinder_mesh, &self.cylinder_instances);
        // Translucent last, over the finished depth buffer, without writing it.
        draw_instanced(&mut pass, &self.translucent_cylinders, &self.cylinder_mesh, &self.translucent_cylinder_instances);
        draw_instanced(&mut pass, &self.translucent_spheres, &self.sphere_mesh, &self.translucent_sphere_instances);
    }

    /// Copy the finished image into egui's pass (the viewport is already set to the rectangle).
    pub fn paint(&self, pass: &mut wgpu::RenderPass<'static>) {
        let Some(target) = &self.target else { return };
        pass.set_pipeline(&self.composite);
        pass.set_bind_group(0, &target.composite, &[]);
        pass.draw(0..3, 0..1);
    }
}

fn draw_instanced(pass: &mut wgpu::RenderPass<'_>, pipeline: &wgpu::RenderPipeline, mesh: &Mesh, instances: &InstanceBuffer) {
    if instances.count == 0 {
        return;
    }
    pass.set_pipeline(pipeline);
    pass.set_vertex_buffer(0, mesh.vertices.slice(..));
    pass.set_vertex_buffer(1, instances.buffer.slice(..));
    pass.set_index_buffer(mesh.indices.slice(..), wgpu::IndexFormat::Uint16);
    pass.draw_indexed(0..mesh.index_count, 0, 0..instances.count);
}

fn upload_mesh(device: &wgpu::Device, label: &str, vertices: &[[f32; 6]], indices: &[u16]) -> Mesh {
    let vertices = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some(label),
        contents: bytemuck::cast_slice(vertices),
        usage: wgpu::BufferUsages::VERTEX,
    });
    let index_buffer = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some(label),
        contents: bytemuck::cast_slice(indices),
        usage: wgpu::BufferUsages::INDEX,
    });
    Mesh { vertices, indices: index_buffer, index_count: indices.len() as u32 }
}

/// A unit UV sphere: `[x, y, z, nx, ny, nz]` vertices and triangle indices.
pub fn sphere_mesh(around: u16, rings: u16) -> (Vec<[f32; 6]>, Vec<u16>) {
    let mut vertices = Vec::new();
    for r in 0..=rings {
        let polar = std::f32::consts::PI * r as f32 / rings as f32;
        for a in 0..=around {
            let azimuth = std::f32::consts::TAU * a as f32 / around as f32;
            let p = [polar.sin() * azimuth.cos(), polar.sin() * azimuth.sin(), polar.cos()];
            vertices.push([p[0], p[1], p[2], p[0], p[1], p[2]]);
        }
    }
    let mut indices = Vec::new();
    let row = around + 1;
    for r in 0..rings {
        for a in 0..around {
            let (i0, i1) = (r * row + a, (r + 1) * row + a);
            indices.extend_from_slice(&[i0, i1, i0 + 1, i0 + 1, i1, i1 + 1]);
        }
    }
    (vertices, indices)
}

/// A unit open cylinder of radius 1 around +Z from z = 0 to 1.
pub fn cylinder_mesh(around: u16) -> (Vec<[f32; 6]>, Vec<u16>) {
    let mut vertices = Vec::new();
    for a in 0..=around {
        let azimuth = std::f32::consts::TAU * a as f32 / around as f32;
        let (s, c) = azimuth.sin_cos();
        vertices.push([c, s, 0.0, c, s, 0.0]);
        vertices.push([c, s, 1.0, c, s, 0.0]);
    }
    let mut indices = Vec::new();
    for a in 0..around {
        let i = 2 * a;
        indices.extend_from_slice(&[i, i + 2, i + 1, i + 1, i + 2, i + 3]);
    }
    (vertices, indices)
}
