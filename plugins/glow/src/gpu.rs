//! The glow model on the GPU (`shaders/glow.wgsl`), reading the SPH solver's own buffers.
use glam::Vec4;
use noctiluca_engine::gpu::{
    AsyncReadback, GpuContext, bind_buffers, buffer_entry, compute_storage,
};
use noctiluca_signals::LightStats;

use noctiluca_glow_model::model::{FlashState, GlowUniform, MAX_TOUCHES, TouchSphere};

const WG: u32 = 64;

/// The SPH buffers one frame reads (they alternate with the solver's ping-pong).
#[derive(Clone, PartialEq)]
pub struct WaterBuffers {
    pub ids: wgpu::Buffer,
    pub positions: wgpu::Buffer,
    pub aux: wgpu::Buffer,
}

/// Per-particle glow state and emission on the GPU.
pub struct GlowGpu {
    ctx: GpuContext,
    n: u32,
    uniform: wgpu::Buffer,
    touches: wgpu::Buffer,
    state: wgpu::Buffer,
    emission: wgpu::Buffer,
    hook_colours: wgpu::Buffer,
    own_bg: wgpu::BindGroup,
    water_layout: wgpu::BindGroupLayout,
    water_bgs: Vec<(WaterBuffers, wgpu::BindGroup)>,
    update: wgpu::ComputePipeline,
    apply_hook: wgpu::ComputePipeline,
    level_partials: wgpu::ComputePipeline,
    level_finish: wgpu::ComputePipeline,
    level_stats: wgpu::Buffer,
    stats_readback: AsyncReadback,
    touch_scratch: Vec<Vec4>,
}

impl GlowGpu {
    pub fn new(ctx: &GpuContext, n: usize) -> Result<Self, String> {
        ctx.validated("glow pipelines", || Self::build(ctx, n))
    }

    fn build(ctx: &GpuContext, n: usize) -> Self {
        let device = &ctx.device;
        let buf = |label: &str, size: u64, usage: wgpu::BufferUsages| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: size.max(16),
                usage,
                mapped_at_creation: false,
            })
        };
        use wgpu::BufferUsages as U;
        let n64 = n as u64;
        let uniform = buf(
            "glow uniform",
            std::mem::size_of::<GlowUniform>() as u64,
            U::UNIFORM | U::COPY_DST,
        );
        let touches = buf(
            "glow touches",
            MAX_TOUCHES as u64 * 32,
            U::STORAGE | U::COPY_DST,
        );
        let state = buf(
            "glow state",
            n64 * 32,
            U::STORAGE | U::COPY_DST | U::COPY_SRC,
        );
        let emission = buf("glow emission", n64 * 16, U::STORAGE | U::COPY_SRC);
        let hook_colours = buf("glow hook colours", n64 * 16, U::STORAGE | U::COPY_DST);
        let level_partials = buf(
            "glow level partials",
            n64.div_ceil(WG as u64) * 16,
            U::STORAGE,
        );
        let level_stats = buf("glow level stats", 16, U::STORAGE | U::COPY_SRC);
        ctx.queue.write_buffer(
            &state,
            0,
            bytemuck::cast_slice(&vec![FlashState::RESTED; n]),
        );
        let own_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("glow own"),
            entries: &[
                buffer_entry(
                    0,
                    wgpu::ShaderStages::COMPUTE,
                    wgpu::BufferBindingType::Uniform,
                ),
                compute_storage(1, true),
                compute_storage(2, false),
                compute_storage(3, false),
                compute_storage(4, true),
                compute_storage(5, false),
                compute_storage(6, false),
            ],
        });
        let water_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("glow water"),
            entries: &[
                compute_storage(0, true),
                compute_storage(1, true),
                compute_storage(2, true),
            ],
        });
        let own_bg = bind_buffers(
            device,
            &own_layout,
            "glow own",
            &[
                &uniform,
                &touches,
                &state,
                &emission,
                &hook_colours,
                &level_partials,
                &level_stats,
            ],
        );
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("glow.wgsl"),
            source: wgpu::ShaderSource::Wgsl(include_str!("../../../shaders/glow.wgsl").into()),
        });
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("glow"),
            bind_group_layouts: &[Some(&own_layout), Some(&water_layout)],
            immediate_size: 0,
        });
        let make = |entry: &str| {
            device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(entry),
                layout: Some(&layout),
                module: &module,
                entry_point: Some(entry),
                compilation_options: Default::default(),
                cache: None,
            })
        };
        GlowGpu {
            ctx: ctx.clone(),
            n: n as u32,
            uniform,
            touches,
            state,
            emission,
            hook_colours,
            own_bg,
            water_layout,
            water_bgs: Vec::new(),
            update: make("update"),
            apply_hook: make("apply_hook_colours"),
            level_partials: make("level_partials_pass"),
            level_finish: make("level_finish"),
            level_stats,
            stats_readback: AsyncReadback::new(ctx, "glow level stats readback", 16, 3),
            touch_scratch: Vec::with_capacity(2 * MAX_TOUCHES),
        }
    }

    /// Per-slot emission (`array<vec4<f32>>`, rgb linear) of the last frame.
    pub fn emission(&self) -> &wgpu::Buffer {
        &self.emission
    }

    fn water_bg(&mut self, w: &WaterBuffers) -> wgpu::BindGroup {
        if let Some((_, bg)) = self.water_bgs.iter().find(|(k, _)| k == w) {
            return bg.clone();
        }
        let bg = bind_buffers(
            &self.ctx.device,
            &self.water_layout,
            "glow water",
            &[&w.ids, &w.positions, &w.aux],
        );
        // The solver alternates two arrangements; anything older is stale.
        if self.water_bgs.len() >= 2 {
            self.water_bgs.remove(0);
        }
        self.water_bgs.push((w.clone(), bg.clone()));
        bg
    }

    /// Advances every particle by one frame (`u.time.z` seconds).
    pub fn update(&mut self, u: &GlowUniform, touches: &[TouchSphere], water: &WaterBuffers) {
        let q = &self.ctx;
        q.write(&self.uniform, 0, bytemuck::bytes_of(u));
        if u.counts[1] > 0 {
            self.touch_scratch.clear();
            for t in touches.iter().take(MAX_TOUCHES) {
                self.touch_scratch.push(t.center.extend(t.radius));
                self.touch_scratch
                    .push(Vec4::new(t.strength, 0.0, 0.0, 0.0));
            }
            q.write(&self.touches, 0, bytemuck::cast_slice(&self.touch_scratch));
        }
        let bg = self.water_bg(water);
        self.dispatch(&self.update, &bg, "glow update");
    }

    /// Reduces the levels to [`LightStats`] at the threshold in `u.time.w` (after
    /// [`GlowGpu::update`]) and starts their readback; [`GlowGpu::take_stats`] collects it.
    pub fn reduce_levels(&mut self, water: &WaterBuffers) {
        if self.n == 0 {
            return;
        }
        let bg = self.water_bg(water);
        let ctx = self.ctx.clone();
        let mut enc = ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("glow level stats"),
            });
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("glow level stats"),
                timestamp_writes: None,
            });
            pass.set_bind_group(0, &self.own_bg, &[]);
            pass.set_bind_group(1, &bg, &[]);
            pass.set_pipeline(&self.level_partials);
            pass.dispatch_workgroups(self.n.div_ceil(WG), 1, 1);
            pass.set_pipeline(&self.level_finish);
            pass.dispatch_workgroups(1, 1, 1);
            ctx.counters.dispatched(2);
        }
        let slot = self.stats_readback.slot().map(|(k, b)| {
            enc.copy_buffer_to_buffer(&self.level_stats, 0, b, 0, 16);
            k
        });
        ctx.queue.submit([enc.finish()]);
        if let Some(k) = slot {
            self.stats_readback.map(k);
        }
    }

    /// The newest level statistics that have come back (never waits).
    pub fn take_stats(&mut self) -> Option<LightStats> {
        let _ = self.ctx.device.poll(wgpu::PollType::Poll);
        let (_, stats) = self.stats_readback.take_newest(|bytes| {
            let v: [f32; 4] = bytemuck::pod_read_unaligned(&bytes[..16]);
            LightStats {
                count: v[0] as u32,
                sum: v[1] as f64,
                peak: v[2],
            }
        })?;
        Some(stats)
    }

    /// Replaces the emission with a hook's colours (rgb per particle id).
    pub fn apply_hook_colours(&mut self, colours: &[Vec4], water: &WaterBuffers) {
        self.ctx
            .write(&self.hook_colours, 0, bytemuck::cast_slice(colours));
        let bg = self.water_bg(water);
        self.dispatch(&self.apply_hook, &bg, "glow hook colours");
    }

    fn dispatch(&self, p: &wgpu::ComputePipeline, water_bg: &wgpu::BindGroup, label: &str) {
        if self.n == 0 {
            return;
        }
        let ctx = &self.ctx;
        let mut profiler = ctx.profiler.lock().expect("profiler");
        let mut enc = ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(label) });
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some(label),
                timestamp_writes: profiler.compute_pass("glow"),
            });
            pass.set_pipeline(p);
            pass.set_bind_group(0, &self.own_bg, &[]);
            pass.set_bind_group(1, water_bg, &[]);
            pass.dispatch_workgroups(self.n.div_ceil(WG), 1, 1);
            self.ctx.counters.dispatched(1);
        }
        drop(profiler);
        ctx.queue.submit([enc.finish()]);
    }

    pub fn context(&self) -> &GpuContext {
        &self.ctx
    }

    /// The state buffer (`array<FlashState>`, by particle id).
    pub fn state_buffer(&self) -> &wgpu::Buffer {
        &self.state
    }

    /// The state of every particle, by id (blocking readback).
    pub fn read_state(&self) -> Vec<FlashState> {
        let bytes = self.ctx.read_buffer(&self.state, 0, self.n as u64 * 32);
        bytemuck::cast_slice(&bytes).to_vec()
    }

    /// The emission of every slot (blocking readback).
    pub fn read_emission(&self) -> Vec<Vec4> {
        let bytes = self.ctx.read_buffer(&self.emission, 0, self.n as u64 * 16);
        bytemuck::cast_slice(&bytes).to_vec()
    }
}
