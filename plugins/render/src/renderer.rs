//! GPU resources and the two passes: splats into HDR, tone-map into the target.

use bytemuck::{Pod, Zeroable};
use noctiluca_engine::bevy_ecs::prelude::*;
use noctiluca_engine::frame::FrameImage;
use noctiluca_engine::glam::{self, Vec3, Vec4};
use noctiluca_engine::gpu::{GpuContext, bind_buffers, buffer_entry};
use noctiluca_engine::scene::Tank;
use noctiluca_engine::wgpu;
use noctiluca_signals::Emission;
use noctiluca_sph::{ParticleData, Water};

const HDR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba16Float;
/// sRGB storage: the tone-mapped linear colour is encoded once, by the hardware.
pub const OUTPUT_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8UnormSrgb;

/// What the splats show: the visitor's view, or an operator's debug view.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum View {
    Glow,
    Speed,
    Density,
    Index,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    pub eye: Vec3,
    pub target: Vec3,
    pub fov_y_deg: f32,
}

impl Camera {
    /// World → clip space for a frame of `aspect` (width / height); wgpu's clip space is
    /// y up with depth in [0, 1], as Direct3D's.
    pub fn view_proj(&self, aspect: f32) -> glam::Mat4 {
        let view = glam::camera::rh::view::look_at_mat4(self.eye, self.target, Vec3::Y);
        let proj = glam::camera::rh::proj::directx::perspective(
            self.fov_y_deg.to_radians(),
            aspect,
            0.01,
            100.0,
        );
        proj * view
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct RenderSettings {
    pub camera: Camera,
    /// Splat radius in metres.
    pub splat_radius: f32,
    pub exposure: f32,
    /// Flow speed (m/s) at which a particle glows fully (until the glow plugin exists).
    pub glow_speed: f32,
    /// Flow speed (m/s) below which a particle does not glow.
    pub glow_threshold: f32,
    /// Glare around bright glow (0 = none) and the HDR level above which light glares.
    pub bloom: f32,
    pub bloom_threshold: f32,
    pub view: View,
    /// For the density view (kg/m³).
    pub rest_density: f32,
    /// Brightness of still water, so the operator sees the fluid; 0 for pure darkness.
    pub water_light: f32,
    /// Brightness of the props' surfaces (dim splats on their surface points); 0: not drawn.
    pub prop_light: f32,
    /// Emission colour: Noctiluca's light peaks near 472–475 nm (docs/glow.md).
    pub glow_color: Vec3,
    pub water_color: Vec3,
    pub fullscreen: bool,
    pub vsync: bool,
}

/// How much of the frame the default camera's view of the tank's front face fills.
pub const FRAME_FILL: f32 = 0.75;

impl RenderSettings {
    /// A view from the front and a little above, the tank's front face filling
    /// [`FRAME_FILL`] of a frame of `aspect` (width / height) in its tighter direction.
    pub fn for_tank(tank: &Tank, aspect: f32) -> Self {
        let c = tank.center();
        let s = tank.size();
        let fov_y_deg = 45.0f32;
        let t = (0.5 * fov_y_deg).to_radians().tan();
        // Distance of the front face for its half height, or half width, to fill the frame.
        let front =
            (0.5 * s.y / (FRAME_FILL * t)).max(0.5 * s.x / (FRAME_FILL * t * aspect.max(0.1)));
        let dist = front + 0.5 * s.z;
        RenderSettings {
            camera: Camera {
                eye: c + Vec3::new(0.0, s.y * 0.35, dist),
                target: c,
                fov_y_deg,
            },
            splat_radius: 0.02,
            exposure: 1.0,
            glow_speed: 1.5,
            glow_threshold: 0.3,
            bloom: 0.8,
            bloom_threshold: 0.15,
            view: View::Glow,
            rest_density: 1000.0,
            water_light: 0.04,
            prop_light: 0.05,
            glow_color: Vec3::new(0.05, 0.55, 1.0),
            water_color: Vec3::new(0.2, 0.45, 0.6),
            fullscreen: false,
            vsync: true,
        }
    }
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct CameraUniform {
    view_proj: [[f32; 4]; 4],
    right: [f32; 4],
    up: [f32; 4],
    params: [f32; 4],
    params2: [f32; 4],
    glow_color: [f32; 4],
    water_color: [f32; 4],
    tank_min: [f32; 4],
    tank_max: [f32; 4],
}

struct PostBindGroups {
    tone: wgpu::BindGroup,
    /// Bright pass (from HDR), horizontal blur, vertical blur.
    bloom: [wgpu::BindGroup; 3],
}

fn wgsl(device: &wgpu::Device, label: &str, source: &str) -> wgpu::ShaderModule {
    device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(label),
        source: wgpu::ShaderSource::Wgsl(source.into()),
    })
}

/// A render pass into `view` that starts from black.
fn clear_pass<'a>(
    enc: &'a mut wgpu::CommandEncoder,
    label: &str,
    view: &wgpu::TextureView,
    timestamp_writes: Option<wgpu::RenderPassTimestampWrites<'_>>,
) -> wgpu::RenderPass<'a> {
    enc.begin_render_pass(&wgpu::RenderPassDescriptor {
        label: Some(label),
        color_attachments: &[Some(wgpu::RenderPassColorAttachment {
            view,
            depth_slice: None,
            resolve_target: None,
            ops: wgpu::Operations {
                load: wgpu::LoadOp::Clear(wgpu::Color::BLACK),
                store: wgpu::StoreOp::Store,
            },
        })],
        depth_stencil_attachment: None,
        timestamp_writes,
        occlusion_query_set: None,
        multiview_mask: None,
    })
}

/// Draws the water; owns its targets and pipelines.
#[derive(Resource)]
pub struct Renderer {
    pub settings: RenderSettings,
    tank: Tank,
    width: u32,
    height: u32,
    camera_buf: wgpu::Buffer,
    scene_layout: wgpu::BindGroupLayout,
    tonemap_layout: wgpu::BindGroupLayout,
    bloom_layout: wgpu::BindGroupLayout,
    /// Bright pass, horizontal blur, vertical blur.
    bloom_pipelines: [wgpu::RenderPipeline; 3],
    /// Half-resolution ping-pong targets of the glare.
    bloom_views: [wgpu::TextureView; 2],
    post_buf: wgpu::Buffer,
    /// Bind groups of the post passes (rebuilt with the targets, not per frame).
    post: PostBindGroups,
    /// Splat bind groups for the particle buffers seen so far (the GPU backend alternates
    /// between two sets), so none is created per frame.
    scene_bgs: Vec<([wgpu::Buffer; 4], wgpu::BindGroup)>,
    /// HUD text overlay (full resolution, RGBA8), shown when `hud_visible`.
    overlay: wgpu::Texture,
    overlay_view: wgpu::TextureView,
    pub hud_visible: bool,
    hud_lines: Vec<String>,
    hud_pixels: Vec<u8>,
    splat: wgpu::RenderPipeline,
    /// The props' surface points (`vs_prop`).
    prop_splat: wgpu::RenderPipeline,
    tank_lines: wgpu::RenderPipeline,
    tonemap_pipeline_layout: wgpu::PipelineLayout,
    tonemap_module: wgpu::ShaderModule,
    tonemaps: Vec<(wgpu::TextureFormat, wgpu::RenderPipeline)>,
    hdr_view: wgpu::TextureView,
    output: wgpu::Texture,
    output_view: wgpu::TextureView,
    // CPU-backend uploads, grown on demand (never per frame).
    upload_pos: Option<wgpu::Buffer>,
    upload_vel: Option<wgpu::Buffer>,
    upload_scal: Option<wgpu::Buffer>,
    /// The glow's emission (CPU backend), or black when the scene has no glow.
    upload_emission: Option<wgpu::Buffer>,
    no_emission: wgpu::Buffer,
    /// CPU densities as vec4 for the density view (reused, not per frame).
    scal_scratch: Vec<Vec4>,
    upload_capacity: u64,
    /// The props' surface points (xyz, w = brightness), grown on demand.
    props_buf: Option<wgpu::Buffer>,
    props_capacity: u64,
    props_scratch: Vec<Vec4>,
    readback: wgpu::Buffer,
    padded_row: u32,
}

impl Renderer {
    /// The renderer, or the GPU's validation error if a shader or pipeline is invalid.
    pub fn new(
        ctx: &GpuContext,
        settings: RenderSettings,
        tank: Tank,
        width: u32,
        height: u32,
    ) -> Result<Self, String> {
        ctx.validated("renderer", || {
            Self::build(ctx, settings, tank, width, height)
        })
    }

    fn build(
        ctx: &GpuContext,
        settings: RenderSettings,
        tank: Tank,
        width: u32,
        height: u32,
    ) -> Self {
        let device = &ctx.device;
        let camera_buf = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("render camera"),
            size: std::mem::size_of::<CameraUniform>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let storage = |binding| {
            buffer_entry(
                binding,
                wgpu::ShaderStages::VERTEX,
                wgpu::BufferBindingType::Storage { read_only: true },
            )
        };
        let scene_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("render scene"),
            entries: &[
                buffer_entry(
                    0,
                    wgpu::ShaderStages::VERTEX_FRAGMENT,
                    wgpu::BufferBindingType::Uniform,
                ),
                storage(1),
                storage(2),
                storage(3),
                storage(4),
            ],
        });
        let texture_entry = |binding| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::FRAGMENT,
            ty: wgpu::BindingType::Texture {
                sample_type: wgpu::TextureSampleType::Float { filterable: false },
                view_dimension: wgpu::TextureViewDimension::D2,
                multisampled: false,
            },
            count: None,
        };
        let uniform_entry = |binding| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::FRAGMENT,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        };
        // Tone map: the HDR image, the blurred glare, the post-processing parameters.
        let tonemap_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("render tonemap"),
            entries: &[
                texture_entry(0),
                texture_entry(1),
                uniform_entry(2),
                texture_entry(3),
            ],
        });
        // Bloom passes: one source image and the parameters.
        let bloom_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("render bloom"),
            entries: &[texture_entry(0), uniform_entry(1)],
        });
        let post_buf = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("render post"),
            size: 16,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let bloom_module = wgsl(
            device,
            "render_bloom.wgsl",
            include_str!("../../../shaders/render_bloom.wgsl"),
        );
        let bloom_pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("render bloom"),
            bind_group_layouts: &[Some(&bloom_layout)],
            immediate_size: 0,
        });
        let bloom_pipeline = |entry: &str, horizontal: f64| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(entry),
                layout: Some(&bloom_pl),
                vertex: wgpu::VertexState {
                    module: &bloom_module,
                    entry_point: Some("vs_fullscreen"),
                    compilation_options: Default::default(),
                    buffers: &[],
                },
                primitive: Default::default(),
                depth_stencil: None,
                multisample: Default::default(),
                fragment: Some(wgpu::FragmentState {
                    module: &bloom_module,
                    entry_point: Some(entry),
                    compilation_options: wgpu::PipelineCompilationOptions {
                        constants: &[("HORIZONTAL", horizontal)],
                        ..Default::default()
                    },
                    targets: &[Some(HDR_FORMAT.into())],
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let bloom_pipelines = [
            bloom_pipeline("fs_bright", 1.0),
            bloom_pipeline("fs_blur", 1.0),
            bloom_pipeline("fs_blur", 0.0),
        ];
        let splat_module = wgsl(
            device,
            "render_splat.wgsl",
            include_str!("../../../shaders/render_splat.wgsl"),
        );
        let tonemap_module = wgsl(
            device,
            "render_tonemap.wgsl",
            include_str!("../../../shaders/render_tonemap.wgsl"),
        );
        let scene_pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("render scene"),
            bind_group_layouts: &[Some(&scene_layout)],
            immediate_size: 0,
        });
        let additive = wgpu::BlendState {
            color: wgpu::BlendComponent {
                src_factor: wgpu::BlendFactor::One,
                dst_factor: wgpu::BlendFactor::One,
                operation: wgpu::BlendOperation::Add,
            },
            alpha: wgpu::BlendComponent::REPLACE,
        };
        let make = |label, vs, fs, topology| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(label),
                layout: Some(&scene_pl),
                vertex: wgpu::VertexState {
                    module: &splat_module,
                    entry_point: Some(vs),
                    compilation_options: Default::default(),
                    buffers: &[],
                },
                primitive: wgpu::PrimitiveState {
                    topology,
                    ..Default::default()
                },
                depth_stencil: None,
                multisample: Default::default(),
                fragment: Some(wgpu::FragmentState {
                    module: &splat_module,
                    entry_point: Some(fs),
                    compilation_options: Default::default(),
                    targets: &[Some(wgpu::ColorTargetState {
                        format: HDR_FORMAT,
                        blend: Some(additive),
                        write_mask: wgpu::ColorWrites::ALL,
                    })],
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let splat = make(
            "splats",
            "vs_splat",
            "fs_splat",
            wgpu::PrimitiveTopology::TriangleList,
        );
        let prop_splat = make(
            "prop splats",
            "vs_prop",
            "fs_splat",
            wgpu::PrimitiveTopology::TriangleList,
        );
        let tank_lines = make(
            "tank edges",
            "vs_tank",
            "fs_tank",
            wgpu::PrimitiveTopology::LineList,
        );
        let tonemap_pipeline_layout =
            device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some("render tonemap"),
                bind_group_layouts: &[Some(&tonemap_layout)],
                immediate_size: 0,
            });
        let (hdr_view, output, output_view, readback, padded_row) =
            Self::targets(device, width, height);
        let overlay = Self::overlay_target(device, width, height);
        let overlay_view = overlay.create_view(&Default::default());
        let bloom_views = Self::bloom_targets(device, width, height);
        let post = Self::post_bind_groups(
            device,
            &tonemap_layout,
            &bloom_layout,
            &post_buf,
            &hdr_view,
            &bloom_views,
            &overlay_view,
        );
        let mut r = Renderer {
            settings,
            tank,
            width,
            height,
            camera_buf,
            scene_layout,
            tonemap_layout,
            bloom_layout,
            bloom_pipelines,
            post_buf,
            post,
            scene_bgs: Vec::new(),
            no_emission: device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("render no emission"),
                size: 16,
                usage: wgpu::BufferUsages::STORAGE,
                mapped_at_creation: false,
            }),
            upload_emission: None,
            bloom_views,
            overlay_view,
            overlay,
            hud_visible: false,
            hud_lines: Vec::new(),
            hud_pixels: Vec::new(),
            splat,
            prop_splat,
            tank_lines,
            tonemap_pipeline_layout,
            tonemap_module,
            tonemaps: Vec::new(),
            hdr_view,
            output,
            output_view,
            upload_pos: None,
            upload_vel: None,
            upload_scal: None,
            scal_scratch: Vec::new(),
            upload_capacity: 0,
            props_buf: None,
            props_capacity: 0,
            props_scratch: Vec::new(),
            readback,
            padded_row,
        };
        r.tonemap_for(device, OUTPUT_FORMAT);
        r
    }

    #[allow(clippy::type_complexity)]
    fn targets(
        device: &wgpu::Device,
        width: u32,
        height: u32,
    ) -> (
        wgpu::TextureView,
        wgpu::Texture,
        wgpu::TextureView,
        wgpu::Buffer,
        u32,
    ) {
        let tex = |label, format, usage| {
            device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size: wgpu::Extent3d {
                    width,
                    height,
                    depth_or_array_layers: 1,
                },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        let hdr = tex(
            "hdr",
            HDR_FORMAT,
            wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::TEXTURE_BINDING,
        );
        let output = tex(
            "output",
            OUTPUT_FORMAT,
            wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
        );
        // Texture-to-buffer copies need rows padded to 256 bytes.
        let padded_row = (width * 4).div_ceil(256) * 256;
        let readback = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("frame readback"),
            size: padded_row as u64 * height as u64,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let hdr_view = hdr.create_view(&Default::default());
        let output_view = output.create_view(&Default::default());
        (hdr_view, output, output_view, readback, padded_row)
    }

    fn bloom_targets(device: &wgpu::Device, width: u32, height: u32) -> [wgpu::TextureView; 2] {
        [0, 1].map(|_| {
            device
                .create_texture(&wgpu::TextureDescriptor {
                    label: Some("bloom"),
                    size: wgpu::Extent3d {
                        width: (width / 2).max(1),
                        height: (height / 2).max(1),
                        depth_or_array_layers: 1,
                    },
                    mip_level_count: 1,
                    sample_count: 1,
                    dimension: wgpu::TextureDimension::D2,
                    format: HDR_FORMAT,
                    usage: wgpu::TextureUsages::RENDER_ATTACHMENT
                        | wgpu::TextureUsages::TEXTURE_BINDING,
                    view_formats: &[],
                })
                .create_view(&Default::default())
        })
    }

    fn overlay_target(device: &wgpu::Device, width: u32, height: u32) -> wgpu::Texture {
        device.create_texture(&wgpu::TextureDescriptor {
            label: Some("hud overlay"),
            size: wgpu::Extent3d {
                width,
                height,
                depth_or_array_layers: 1,
            },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: wgpu::TextureFormat::Rgba8Unorm,
            usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
            view_formats: &[],
        })
    }

    #[allow(clippy::too_many_arguments)]
    fn post_bind_groups(
        device: &wgpu::Device,
        tonemap_layout: &wgpu::BindGroupLayout,
        bloom_layout: &wgpu::BindGroupLayout,
        post_buf: &wgpu::Buffer,
        hdr: &wgpu::TextureView,
        bloom: &[wgpu::TextureView; 2],
        overlay: &wgpu::TextureView,
    ) -> PostBindGroups {
        let tex = |binding, view| wgpu::BindGroupEntry {
            binding,
            resource: wgpu::BindingResource::TextureView(view),
        };
        let post = |binding| wgpu::BindGroupEntry {
            binding,
            resource: post_buf.as_entire_binding(),
        };
        let tone = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("render tonemap"),
            layout: tonemap_layout,
            entries: &[tex(0, hdr), tex(1, &bloom[0]), post(2), tex(3, overlay)],
        });
        // Bloom chain: HDR → bright (view 0) → blur x (view 1) → blur y (view 0).
        let src = |view| {
            device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("render bloom"),
                layout: bloom_layout,
                entries: &[tex(0, view), post(1)],
            })
        };
        PostBindGroups {
            tone,
            bloom: [src(hdr), src(&bloom[0]), src(&bloom[1])],
        }
    }

    fn scene_bind_group(
        &mut self,
        device: &wgpu::Device,
        pos: &wgpu::Buffer,
        vel: &wgpu::Buffer,
        scal: &wgpu::Buffer,
        emission: &wgpu::Buffer,
    ) -> wgpu::BindGroup {
        let key = [pos.clone(), vel.clone(), scal.clone(), emission.clone()];
        if let Some((_, bg)) = self.scene_bgs.iter().find(|(k, _)| *k == key) {
            return bg.clone();
        }
        let bg = bind_buffers(
            device,
            &self.scene_layout,
            "render scene",
            &[&self.camera_buf, pos, vel, scal, emission],
        );
        // Two sets alternate on the GPU backend; anything older is stale.
        if self.scene_bgs.len() >= 4 {
            self.scene_bgs.remove(0);
        }
        self.scene_bgs.push((key, bg.clone()));
        bg
    }

    /// The HUD's lines for the next frames (drawn while `hud_visible`).
    pub fn set_hud(&mut self, lines: Vec<String>) {
        self.hud_lines = lines;
    }

    /// The HUD's current lines (what the operator reads when it is shown).
    pub fn hud_lines(&self) -> &[String] {
        &self.hud_lines
    }

    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// New target size (a resized window, another output size).
    pub fn resize(&mut self, ctx: &GpuContext, width: u32, height: u32) {
        let (width, height) = (width.max(1), height.max(1));
        if (width, height) == (self.width, self.height) {
            return;
        }
        let (hdr_view, output, output_view, readback, padded_row) =
            Self::targets(&ctx.device, width, height);
        self.hdr_view = hdr_view;
        self.bloom_views = Self::bloom_targets(&ctx.device, width, height);
        self.overlay = Self::overlay_target(&ctx.device, width, height);
        self.overlay_view = self.overlay.create_view(&Default::default());
        self.post = Self::post_bind_groups(
            &ctx.device,
            &self.tonemap_layout,
            &self.bloom_layout,
            &self.post_buf,
            &self.hdr_view,
            &self.bloom_views,
            &self.overlay_view,
        );
        self.output = output;
        self.output_view = output_view;
        self.readback = readback;
        self.padded_row = padded_row;
        self.width = width;
        self.height = height;
    }

    fn tonemap_for(&mut self, device: &wgpu::Device, format: wgpu::TextureFormat) -> usize {
        if let Some(i) = self.tonemaps.iter().position(|(f, _)| *f == format) {
            return i;
        }
        let p = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("tonemap"),
            layout: Some(&self.tonemap_pipeline_layout),
            vertex: wgpu::VertexState {
                module: &self.tonemap_module,
                entry_point: Some("vs_fullscreen"),
                compilation_options: Default::default(),
                buffers: &[],
            },
            primitive: Default::default(),
            depth_stencil: None,
            multisample: Default::default(),
            fragment: Some(wgpu::FragmentState {
                module: &self.tonemap_module,
                entry_point: Some("fs_tonemap"),
                compilation_options: Default::default(),
                targets: &[Some(format.into())],
            }),
            multiview_mask: None,
            cache: None,
        });
        self.tonemaps.push((format, p));
        self.tonemaps.len() - 1
    }

    fn camera_uniform(&self, count: usize) -> CameraUniform {
        let s = &self.settings;
        let aspect = self.width as f32 / self.height as f32;
        let view = glam::camera::rh::view::look_at_mat4(s.camera.eye, s.camera.target, Vec3::Y);
        let inv = view.inverse();
        let v4 = |v: Vec3, w: f32| Vec4::from((v, w)).to_array();
        CameraUniform {
            view_proj: s.camera.view_proj(aspect).to_cols_array_2d(),
            right: v4(inv.x_axis.truncate(), 0.0),
            up: v4(inv.y_axis.truncate(), 0.0),
            params: [s.splat_radius, s.exposure, s.glow_speed, s.water_light],
            params2: [
                s.glow_threshold,
                s.view as u32 as f32,
                s.rest_density,
                count as f32,
            ],
            glow_color: v4(s.glow_color, count as f32),
            water_color: v4(s.water_color, 0.0),
            tank_min: v4(self.tank.min, 0.0),
            tank_max: v4(self.tank.max, 0.0),
        }
    }

    fn ensure_upload(&mut self, device: &wgpu::Device, n: u64) {
        if n <= self.upload_capacity && self.upload_pos.is_some() {
            return;
        }
        let cap = n.max(1).next_power_of_two();
        let make = |label| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: cap * 16,
                usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        };
        self.upload_pos = Some(make("render positions"));
        self.upload_vel = Some(make("render velocities"));
        self.upload_scal = Some(make("render densities"));
        self.upload_emission = Some(make("render emission"));
        self.upload_capacity = cap;
    }

    /// The props' surface points for this frame, as `vs_prop` reads them (none drawn when
    /// `prop_light` is 0).
    fn upload_props(&mut self, ctx: &GpuContext, props: &[Vec3]) -> Option<(wgpu::Buffer, u32)> {
        if props.is_empty() || self.settings.prop_light <= 0.0 {
            return None;
        }
        let n = props.len() as u64;
        if n > self.props_capacity || self.props_buf.is_none() {
            let cap = n.next_power_of_two();
            self.props_buf = Some(ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("render prop points"),
                size: cap * 16,
                usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }));
            self.props_capacity = cap;
        }
        let light = self.settings.prop_light;
        self.props_scratch.clear();
        self.props_scratch
            .extend(props.iter().map(|p| p.extend(light)));
        let b = self.props_buf.clone().expect("prop buffer");
        ctx.write(&b, 0, bytemuck::cast_slice(&self.props_scratch));
        Some((b, props.len() as u32))
    }

    /// Renders the water, and the props' surfaces at `props` (points, m); into `surface`
    /// too when given (a window), else only offscreen. `emission` is the particles' light
    /// ([`Emission::None`]: the flow-speed proxy).
    pub fn draw(
        &mut self,
        ctx: &GpuContext,
        water: &Water,
        emission: &Emission,
        props: &[Vec3],
        surface: Option<(&wgpu::TextureView, wgpu::TextureFormat)>,
    ) {
        let device = &ctx.device;
        let n = water.len();
        let mut cam = self.camera_uniform(n);
        cam.glow_color[3] = !matches!(emission, Emission::None) as u32 as f32;
        ctx.write(&self.camera_buf, 0, bytemuck::bytes_of(&cam));
        let (pos_buf, vel_buf, scal_buf) = match water.particles() {
            ParticleData::Gpu {
                positions,
                velocities,
                scalars,
                ..
            } => (positions.clone(), velocities.clone(), scalars.clone()),
            ParticleData::Cpu {
                positions,
                velocities,
                densities,
                ..
            } => {
                self.ensure_upload(device, n as u64);
                let p = self.upload_pos.clone().expect("upload buffers");
                let v = self.upload_vel.clone().expect("upload buffers");
                let d = self.upload_scal.clone().expect("upload buffers");
                if n > 0 {
                    ctx.write(&p, 0, bytemuck::cast_slice(positions));
                    ctx.write(&v, 0, bytemuck::cast_slice(velocities));
                    if self.settings.view == View::Density {
                        self.scal_scratch.clear();
                        self.scal_scratch
                            .extend(densities.iter().map(|&r| Vec4::new(r, 0.0, 0.0, 0.0)));
                        ctx.write(&d, 0, bytemuck::cast_slice(&self.scal_scratch));
                    }
                }
                (p, v, d)
            }
        };
        let emission_buf = match emission {
            Emission::Gpu(b) => b.clone(),
            Emission::Cpu(e) => {
                self.ensure_upload(device, n as u64);
                let b = self.upload_emission.clone().expect("upload buffers");
                if n > 0 && e.len() == n {
                    ctx.write(&b, 0, bytemuck::cast_slice(e));
                }
                b
            }
            Emission::None => self.no_emission.clone(),
        };
        let scene_bg = self.scene_bind_group(device, &pos_buf, &vel_buf, &scal_buf, &emission_buf);
        let props = self
            .upload_props(ctx, props)
            .map(|(b, m)| (self.scene_bind_group(device, &b, &b, &b, &b), m));
        let out_i = self.tonemap_for(device, OUTPUT_FORMAT);
        let surf_i = surface.map(|(_, f)| self.tonemap_for(device, f));
        ctx.write(
            &self.post_buf,
            0,
            bytemuck::cast_slice(&[
                self.settings.bloom,
                self.settings.bloom_threshold,
                self.hud_visible as u32 as f32,
                0.0,
            ]),
        );
        if self.hud_visible {
            // Big enough to read on an installation screen: 2× the font from 720 lines up.
            let scale = if self.height >= 720 { 2 } else { 1 };
            crate::hud::rasterize(
                &self.hud_lines,
                self.width,
                self.height,
                scale,
                &mut self.hud_pixels,
            );
            ctx.queue.write_texture(
                wgpu::TexelCopyTextureInfo {
                    texture: &self.overlay,
                    mip_level: 0,
                    origin: wgpu::Origin3d::ZERO,
                    aspect: wgpu::TextureAspect::All,
                },
                &self.hud_pixels,
                wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(self.width * 4),
                    rows_per_image: Some(self.height),
                },
                wgpu::Extent3d {
                    width: self.width,
                    height: self.height,
                    depth_or_array_layers: 1,
                },
            );
        }
        let (tone_bg, bloom_bgs) = (self.post.tone.clone(), self.post.bloom.clone());
        let bloom_steps = [
            (&bloom_bgs[0], &self.bloom_views[0]),
            (&bloom_bgs[1], &self.bloom_views[1]),
            (&bloom_bgs[2], &self.bloom_views[0]),
        ];
        let mut profiler = ctx.profiler.lock().expect("profiler");
        let mut enc = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("render"),
        });
        {
            let mut pass = clear_pass(
                &mut enc,
                "splats",
                &self.hdr_view,
                profiler.render_pass("render.splats"),
            );
            pass.set_bind_group(0, &scene_bg, &[]);
            pass.set_pipeline(&self.tank_lines);
            pass.draw(0..24, 0..1);
            if n > 0 {
                pass.set_pipeline(&self.splat);
                pass.draw(0..6, 0..n as u32);
            }
            if let Some((bg, m)) = &props {
                pass.set_bind_group(0, bg, &[]);
                pass.set_pipeline(&self.prop_splat);
                pass.draw(0..6, 0..*m);
            }
        }
        for ((bg, target), pipeline) in bloom_steps.iter().zip(&self.bloom_pipelines) {
            let mut pass = clear_pass(&mut enc, "bloom", target, None);
            pass.set_pipeline(pipeline);
            pass.set_bind_group(0, *bg, &[]);
            pass.draw(0..3, 0..1);
        }
        let targets =
            std::iter::once((&self.output_view, out_i)).chain(surface.map(|(v, _)| v).zip(surf_i));
        for (view, i) in targets {
            let mut pass = clear_pass(&mut enc, "tonemap", view, None);
            pass.set_pipeline(&self.tonemaps[i].1);
            pass.set_bind_group(0, &tone_bg, &[]);
            pass.draw(0..3, 0..1);
        }
        drop(profiler);
        ctx.queue.submit([enc.finish()]);
    }

    /// Copies the last offscreen image into `image` (blocking readback).
    pub fn read_back(&self, ctx: &GpuContext, image: &mut FrameImage, frame: u64) {
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        enc.copy_texture_to_buffer(
            wgpu::TexelCopyTextureInfo {
                texture: &self.output,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            wgpu::TexelCopyBufferInfo {
                buffer: &self.readback,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(self.padded_row),
                    rows_per_image: Some(self.height),
                },
            },
            wgpu::Extent3d {
                width: self.width,
                height: self.height,
                depth_or_array_layers: 1,
            },
        );
        ctx.queue.submit([enc.finish()]);
        let row = (self.width * 4) as usize;
        let padded = self.padded_row as usize;
        image.rgba.clear();
        // Straight from the mapped buffer into the frame image, dropping the row padding.
        ctx.with_mapped_output(&self.readback, |bytes| {
            for line in bytes.chunks(padded).take(self.height as usize) {
                image.rgba.extend_from_slice(&line[..row.min(line.len())]);
            }
        });
        image.width = self.width;
        image.height = self.height;
        // A readback that failed (a lost device) gives no image, not a broken one.
        image.frame = (image.rgba.len() == row * self.height as usize).then_some(frame);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The tank's corners in normalised device coordinates.
    fn corners_ndc(tank: &Tank, aspect: f32) -> Vec<glam::Vec2> {
        let m = RenderSettings::for_tank(tank, aspect)
            .camera
            .view_proj(aspect);
        (0..8)
            .map(|i| {
                let p = Vec3::new(
                    if i & 1 == 0 { tank.min.x } else { tank.max.x },
                    if i & 2 == 0 { tank.min.y } else { tank.max.y },
                    if i & 4 == 0 { tank.min.z } else { tank.max.z },
                );
                let c = m * p.extend(1.0);
                glam::Vec2::new(c.x / c.w, c.y / c.w)
            })
            .collect()
    }

    #[test]
    fn the_default_camera_frames_the_whole_tank_and_fills_most_of_the_frame() {
        let tanks = [
            Tank::new(Vec3::ZERO, Vec3::new(1.2, 0.8, 0.4)), // the shipped scenes'
            Tank::new(Vec3::ZERO, Vec3::new(2.0, 1.5, 0.5)), // the default
            Tank::new(Vec3::ZERO, Vec3::new(0.3, 1.0, 0.3)), // a tall column
            Tank::new(Vec3::ZERO, Vec3::new(3.0, 0.3, 1.0)), // a long trough
        ];
        for tank in &tanks {
            for aspect in [16.0 / 9.0, 1.0, 9.0 / 16.0] {
                let c = corners_ndc(tank, aspect);
                let (lo, hi) = c.iter().fold(
                    (glam::Vec2::splat(f32::MAX), glam::Vec2::splat(f32::MIN)),
                    |(lo, hi), p| (lo.min(*p), hi.max(*p)),
                );
                // All of it in view, with a margin ...
                assert!(
                    lo.cmpge(glam::Vec2::splat(-0.98)).all()
                        && hi.cmple(glam::Vec2::splat(0.98)).all(),
                    "{tank:?} at aspect {aspect}: {lo} … {hi}"
                );
                // ... filling at least 70 % of the frame in its tighter direction.
                let fill = ((hi - lo) / 2.0).max_element();
                assert!(fill >= 0.7, "{tank:?} at aspect {aspect}: fills {fill}");
            }
        }
    }
}
