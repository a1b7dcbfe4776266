//! The GPU context (wgpu 30) as a resource, and GPU pass timing.
//!
//! Created on demand by the first plugin that needs it ([`GpuContext::require`]), so a
//! scene with only CPU work never opens a device. Without a hardware GPU it uses the
//! software Vulkan adapter (Mesa lavapipe).

use bevy_app::App;
use bevy_ecs::prelude::*;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    #[error(
        "no usable GPU adapter (wgpu found none for backends {backends}). On a machine without \
         a GPU install Mesa's software Vulkan driver: `apt-get install mesa-vulkan-drivers` \
         (Debian/Ubuntu), then check with `vulkaninfo --summary`. WGPU_BACKEND selects \
         backends (vulkan, gl)."
    )]
    NoAdapter { backends: String },
    #[error("the GPU adapter `{adapter}` refused a device: {source}")]
    Device {
        adapter: String,
        source: wgpu::RequestDeviceError,
    },
}

/// Instance, adapter, device and queue, shared by every GPU plugin.
#[derive(Resource, Clone)]
pub struct GpuContext {
    pub instance: wgpu::Instance,
    pub adapter: wgpu::Adapter,
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    pub profiler: Arc<Mutex<GpuProfiler>>,
    /// What went to and came back from this device, and how often the CPU waited for it.
    pub counters: Arc<GpuCounters>,
    /// Set by wgpu's device-lost callback (a driver reset, a GPU hang, an unplugged GPU).
    lost: Arc<Mutex<Option<String>>>,
}

/// Transfers and waits on one device, counted where they happen: every blocking readback
/// goes through [`GpuContext::read_buffer`], [`GpuContext::read_buffers`],
/// [`GpuContext::with_mapped`] or [`GpuContext::wait`]; uploads through
/// [`GpuContext::write`]; compute dispatches are counted by the passes that record them.
/// The engine turns them into per-frame figures (`gpu.*` in `--stats`), and a test holds
/// the frame loop to zero blocking waits.
#[derive(Debug, Default)]
pub struct GpuCounters {
    blocking_waits: AtomicU64,
    readback_bytes: AtomicU64,
    output_readbacks: AtomicU64,
    timer_readbacks: AtomicU64,
    async_readback_bytes: AtomicU64,
    upload_bytes: AtomicU64,
    dispatches: AtomicU64,
}

/// A snapshot of [`GpuCounters`] (totals since the device opened).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GpuCounts {
    /// Times the CPU waited for the GPU to finish work (simulation and effects).
    pub blocking_waits: u64,
    /// Bytes those waits brought back.
    pub readback_bytes: u64,
    /// Rendered frames read back to be written out (headless PNG/video: the output itself).
    pub output_readbacks: u64,
    /// Readbacks of the GPU pass timers (only while `--stats` asks for GPU times).
    pub timer_readbacks: u64,
    /// Bytes read back without waiting ([`AsyncReadback`]: reports, statistics, forces).
    pub async_readback_bytes: u64,
    pub upload_bytes: u64,
    pub dispatches: u64,
}

impl std::ops::Sub for GpuCounts {
    type Output = GpuCounts;
    fn sub(self, o: GpuCounts) -> GpuCounts {
        GpuCounts {
            blocking_waits: self.blocking_waits - o.blocking_waits,
            readback_bytes: self.readback_bytes - o.readback_bytes,
            output_readbacks: self.output_readbacks - o.output_readbacks,
            timer_readbacks: self.timer_readbacks - o.timer_readbacks,
            async_readback_bytes: self.async_readback_bytes - o.async_readback_bytes,
            upload_bytes: self.upload_bytes - o.upload_bytes,
            dispatches: self.dispatches - o.dispatches,
        }
    }
}

impl GpuCounters {
    pub fn counts(&self) -> GpuCounts {
        let get = |a: &AtomicU64| a.load(Ordering::Relaxed);
        GpuCounts {
            blocking_waits: get(&self.blocking_waits),
            readback_bytes: get(&self.readback_bytes),
            output_readbacks: get(&self.output_readbacks),
            timer_readbacks: get(&self.timer_readbacks),
            async_readback_bytes: get(&self.async_readback_bytes),
            upload_bytes: get(&self.upload_bytes),
            dispatches: get(&self.dispatches),
        }
    }

    /// A blocking wait that brought `bytes` back.
    pub fn waited(&self, bytes: u64) {
        self.blocking_waits.fetch_add(1, Ordering::Relaxed);
        self.readback_bytes.fetch_add(bytes, Ordering::Relaxed);
    }

    /// `bytes` on their way back without a wait.
    pub fn read_async(&self, bytes: u64) {
        self.async_readback_bytes
            .fetch_add(bytes, Ordering::Relaxed);
    }

    pub fn uploaded(&self, bytes: u64) {
        self.upload_bytes.fetch_add(bytes, Ordering::Relaxed);
    }

    /// A readback of the pass timers.
    pub fn timers_read(&self) {
        self.timer_readbacks.fetch_add(1, Ordering::Relaxed);
    }

    pub fn dispatched(&self, n: u64) {
        self.dispatches.fetch_add(n, Ordering::Relaxed);
    }
}

impl GpuContext {
    /// Opens the best adapter: a hardware one if present, else the software fallback.
    pub fn new() -> Result<Self, GpuError> {
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
        // Vulkan/Metal/DX12 by default (lavapipe where there is no GPU); WGPU_BACKEND=gl
        // selects OpenGL. Probing GL by default only adds EGL noise to the log.
        desc.backends = wgpu::Backends::from_env().unwrap_or(wgpu::Backends::PRIMARY);
        let backends = desc.backends;
        let instance = wgpu::Instance::new(desc);
        let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            force_fallback_adapter: false,
            compatible_surface: None,
            apply_limit_buckets: false,
        }))
        .or_else(|_| {
            pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
                power_preference: wgpu::PowerPreference::HighPerformance,
                force_fallback_adapter: true,
                compatible_surface: None,
                apply_limit_buckets: false,
            }))
        })
        .map_err(|_| GpuError::NoAdapter {
            backends: format!("{backends:?}"),
        })?;
        let info = adapter.get_info();
        // Timestamps are optional: diagnostics report GPU pass times only where they exist.
        // Timestamps inside passes, where there are, time the SPH passes one by one in
        // benchmarks (sph gpu/timing.rs).
        let wanted = wgpu::Features::TIMESTAMP_QUERY;
        let features =
            adapter.features() & (wanted | wgpu::Features::TIMESTAMP_QUERY_INSIDE_PASSES);
        let adapter_limits = adapter.limits();
        let limits = wgpu::Limits {
            max_storage_buffers_per_shader_stage: adapter_limits
                .max_storage_buffers_per_shader_stage
                .min(16),
            max_storage_buffer_binding_size: adapter_limits.max_storage_buffer_binding_size,
            max_buffer_size: adapter_limits.max_buffer_size,
            max_compute_workgroups_per_dimension: adapter_limits
                .max_compute_workgroups_per_dimension,
            ..wgpu::Limits::default()
        };
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("noctiluca"),
            required_features: features,
            required_limits: limits,
            ..Default::default()
        }))
        .map_err(|source| GpuError::Device {
            adapter: info.name.clone(),
            source,
        })?;
        tracing::info!(
            "GPU adapter: {} ({:?}, {:?}, driver {} {}){}",
            info.name,
            info.backend,
            info.device_type,
            info.driver,
            info.driver_info,
            if info.device_type == wgpu::DeviceType::Cpu {
                " — software rendering: timings say nothing about a real GPU"
            } else {
                ""
            }
        );
        // A GPU validation error is a bug of ours, not of the visitor's input: log it with
        // its whole cause chain and keep the installation running (wgpu would panic).
        device.on_uncaptured_error(Arc::new(|e: wgpu::Error| {
            // Display says only "Validation Error"; the description has the cause chain.
            let what = match &e {
                wgpu::Error::Validation { description, .. }
                | wgpu::Error::Internal { description, .. } => description.clone(),
                other => other.to_string(),
            };
            tracing::error!("GPU error: {what}");
        }));
        // A lost device cannot be used again: the callback only records why, and the
        // installation rebuilds the app on a new device (`app::device_lost`).
        let lost: Arc<Mutex<Option<String>>> = Arc::default();
        {
            let lost = lost.clone();
            device.set_device_lost_callback(move |reason, message| {
                let why = if message.is_empty() {
                    format!("{reason:?}")
                } else {
                    format!("{reason:?}: {message}")
                };
                tracing::error!("GPU device lost ({why})");
                *lost.lock().unwrap_or_else(|p| p.into_inner()) = Some(why);
            });
        }
        let profiler = GpuProfiler::new(&device, &queue, features.contains(wanted));
        Ok(GpuContext {
            instance,
            adapter,
            device,
            queue,
            info,
            profiler: Arc::new(Mutex::new(profiler)),
            counters: Arc::default(),
            lost,
        })
    }

    /// Why the device was lost, if it was. Polls the device first without waiting, which
    /// is where wgpu reports a loss (and a [`destroy`](wgpu::Device::destroy)).
    pub fn lost(&self) -> Option<String> {
        let _ = self.device.poll(wgpu::PollType::Poll);
        self.lost.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }

    /// The app's context, created now if no plugin asked before. Plugins call this
    /// in `build`; the error goes up to the installation, which prints it and exits.
    pub fn require(app: &mut App) -> Result<GpuContext, GpuError> {
        if let Some(ctx) = app.world().get_resource::<GpuContext>() {
            return Ok(ctx.clone());
        }
        let ctx = GpuContext::new()?;
        app.insert_resource(ctx.clone());
        Ok(ctx)
    }

    /// Runs `f` (creating shaders, pipelines, buffers) and turns any GPU validation error it
    /// caused into an `Err` naming `what`, so a broken shader fails at start-up with its
    /// message instead of drawing nothing.
    pub fn validated<T>(&self, what: &str, f: impl FnOnce() -> T) -> Result<T, String> {
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let out = f();
        match pollster::block_on(scope.pop()) {
            None => Ok(out),
            Some(e) => Err(format!("{what}: {e}")),
        }
    }

    /// Copies a buffer's bytes back to the CPU (blocking). For tests, diagnostics and
    /// consumers that ask; never on a hot path by default.
    pub fn read_buffer(&self, buffer: &wgpu::Buffer, offset: u64, size: u64) -> Vec<u8> {
        let staging = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = self.device.create_command_encoder(&Default::default());
        enc.copy_buffer_to_buffer(buffer, offset, &staging, 0, size);
        self.queue.submit([enc.finish()]);
        self.counters.waited(size);
        map_blocking(&self.device, &staging)
    }

    /// Writes `data` into `buffer` at `offset` (counted as uploaded).
    pub fn write(&self, buffer: &wgpu::Buffer, offset: u64, data: &[u8]) {
        self.counters.uploaded(data.len() as u64);
        self.queue.write_buffer(buffer, offset, data);
    }

    /// Waits until the GPU has finished the work submitted so far (a blocking wait).
    pub fn wait(&self) {
        self.counters.waited(0);
        let _ = self.device.poll(wgpu::PollType::wait_indefinitely());
    }

    /// [`with_mapped`], counted as a blocking wait.
    pub fn with_mapped<T>(&self, buffer: &wgpu::Buffer, f: impl FnOnce(&[u8]) -> T) -> T {
        self.counters.waited(buffer.size());
        with_mapped(&self.device, buffer, f)
    }

    /// [`with_mapped`] for a rendered frame read back to be written out (counted as output,
    /// not as a wait of the frame loop).
    pub fn with_mapped_output<T>(&self, buffer: &wgpu::Buffer, f: impl FnOnce(&[u8]) -> T) -> T {
        self.counters
            .output_readbacks
            .fetch_add(1, Ordering::Relaxed);
        with_mapped(&self.device, buffer, f)
    }

    /// Several whole-prefix reads `(buffer, bytes)` in one submission and one wait (one
    /// stall instead of one per buffer).
    pub fn read_buffers(&self, reads: &[(&wgpu::Buffer, u64)]) -> Vec<Vec<u8>> {
        // Copy offsets aligned as wgpu requires.
        let align = wgpu::COPY_BUFFER_ALIGNMENT;
        let mut offsets = Vec::with_capacity(reads.len());
        let mut total = 0u64;
        for (_, size) in reads {
            offsets.push(total);
            total += size.div_ceil(align) * align;
        }
        if total == 0 {
            return reads.iter().map(|_| Vec::new()).collect();
        }
        let staging = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: total,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = self.device.create_command_encoder(&Default::default());
        for ((b, size), off) in reads.iter().zip(&offsets) {
            if *size > 0 {
                enc.copy_buffer_to_buffer(b, 0, &staging, *off, *size);
            }
        }
        self.queue.submit([enc.finish()]);
        self.counters.waited(total);
        with_mapped(&self.device, &staging, |bytes| {
            reads
                .iter()
                .zip(&offsets)
                .map(|((_, size), off)| {
                    bytes
                        .get(*off as usize..(*off + *size) as usize)
                        .map(<[u8]>::to_vec)
                        .unwrap_or_default()
                })
                .collect()
        })
    }
}

/// A buffer entry of a bind-group layout (explicit layouts, as wgpu's examples write them).
pub fn buffer_entry(
    binding: u32,
    visibility: wgpu::ShaderStages,
    ty: wgpu::BufferBindingType,
) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility,
        ty: wgpu::BindingType::Buffer {
            ty,
            has_dynamic_offset: false,
            min_binding_size: None,
        },
        count: None,
    }
}

/// A storage-buffer entry for compute shaders.
pub fn compute_storage(binding: u32, read_only: bool) -> wgpu::BindGroupLayoutEntry {
    buffer_entry(
        binding,
        wgpu::ShaderStages::COMPUTE,
        wgpu::BufferBindingType::Storage { read_only },
    )
}

/// A bind group with `buffers` bound whole at bindings 0, 1, 2, …
pub fn bind_buffers(
    device: &wgpu::Device,
    layout: &wgpu::BindGroupLayout,
    label: &str,
    buffers: &[&wgpu::Buffer],
) -> wgpu::BindGroup {
    let entries: Vec<_> = buffers
        .iter()
        .enumerate()
        .map(|(i, b)| wgpu::BindGroupEntry {
            binding: i as u32,
            resource: b.as_entire_binding(),
        })
        .collect();
    device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some(label),
        layout,
        entries: &entries,
    })
}

/// Maps a MAP_READ buffer, waits, and returns its bytes.
pub fn map_blocking(device: &wgpu::Device, buffer: &wgpu::Buffer) -> Vec<u8> {
    with_mapped(device, buffer, <[u8]>::to_vec)
}

/// Maps a MAP_READ buffer, waits, and hands its bytes to `f` without copying them first
/// (empty if the map failed).
pub fn with_mapped<T>(
    device: &wgpu::Device,
    buffer: &wgpu::Buffer,
    f: impl FnOnce(&[u8]) -> T,
) -> T {
    let slice = buffer.slice(..);
    slice.map_async(wgpu::MapMode::Read, |r| {
        if let Err(e) = r {
            tracing::error!("GPU readback failed: {e}");
        }
    });
    let _ = device.poll(wgpu::PollType::wait_indefinitely());
    let out = match slice.get_mapped_range() {
        Ok(view) => f(&view),
        Err(_) => f(&[]),
    };
    buffer.unmap();
    out
}

const MAX_TIMED_PASSES: u32 = 64;

/// Timestamp queries around compute and render passes, resolved once per frame.
///
/// A plugin asks [`GpuProfiler::compute_pass`] for the timestamp writes of a pass it is
/// about to begin; the engine resolves and reads them back at the end of the frame,
/// only when diagnostics want GPU times (a readback stalls the pipeline).
pub struct GpuProfiler {
    enabled: bool,
    supported: bool,
    period_ns: f32,
    queries: Option<wgpu::QuerySet>,
    resolve: Option<wgpu::Buffer>,
    labels: Vec<&'static str>,
}

impl GpuProfiler {
    fn new(device: &wgpu::Device, queue: &wgpu::Queue, supported: bool) -> Self {
        let (queries, resolve) = if supported {
            (
                Some(device.create_query_set(&wgpu::QuerySetDescriptor {
                    label: Some("pass timestamps"),
                    ty: wgpu::QueryType::Timestamp,
                    count: MAX_TIMED_PASSES * 2,
                })),
                Some(device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("timestamp resolve"),
                    size: MAX_TIMED_PASSES as u64 * 16,
                    usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                    mapped_at_creation: false,
                })),
            )
        } else {
            (None, None)
        };
        GpuProfiler {
            enabled: false,
            supported,
            period_ns: queue.get_timestamp_period(),
            queries,
            resolve,
            labels: Vec::new(),
        }
    }

    pub fn supported(&self) -> bool {
        self.supported
    }

    pub fn set_enabled(&mut self, on: bool) {
        self.enabled = on && self.supported;
    }

    /// Timestamp writes for a compute pass labelled `label`, if timing is on.
    pub fn compute_pass(
        &mut self,
        label: &'static str,
    ) -> Option<wgpu::ComputePassTimestampWrites<'_>> {
        let i = self.slot(label)?;
        Some(wgpu::ComputePassTimestampWrites {
            query_set: self.queries.as_ref()?,
            beginning_of_pass_write_index: Some(2 * i),
            end_of_pass_write_index: Some(2 * i + 1),
        })
    }

    /// Timestamp writes for a render pass labelled `label`, if timing is on.
    pub fn render_pass(
        &mut self,
        label: &'static str,
    ) -> Option<wgpu::RenderPassTimestampWrites<'_>> {
        let i = self.slot(label)?;
        Some(wgpu::RenderPassTimestampWrites {
            query_set: self.queries.as_ref()?,
            beginning_of_pass_write_index: Some(2 * i),
            end_of_pass_write_index: Some(2 * i + 1),
        })
    }

    fn slot(&mut self, label: &'static str) -> Option<u32> {
        if !self.enabled || self.labels.len() as u32 >= MAX_TIMED_PASSES {
            return None;
        }
        self.labels.push(label);
        Some(self.labels.len() as u32 - 1)
    }

    /// Resolves this frame's timestamps and returns (label, seconds) per pass.
    pub fn collect(
        &mut self,
        ctx_device: &wgpu::Device,
        queue: &wgpu::Queue,
    ) -> Vec<(&'static str, f64)> {
        if self.labels.is_empty() {
            return Vec::new();
        }
        let (Some(qs), Some(resolve)) = (&self.queries, &self.resolve) else {
            return Vec::new();
        };
        let n = self.labels.len() as u32;
        let staging = ctx_device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("timestamp readback"),
            size: n as u64 * 16,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = ctx_device.create_command_encoder(&Default::default());
        enc.resolve_query_set(qs, 0..2 * n, resolve, 0);
        enc.copy_buffer_to_buffer(resolve, 0, &staging, 0, n as u64 * 16);
        queue.submit([enc.finish()]);
        let bytes = map_blocking(ctx_device, &staging);
        let ticks: Vec<u64> = bytes
            .chunks_exact(8)
            .map(|c| u64::from_le_bytes(c.try_into().expect("8 bytes")))
            .collect();

        self.labels
            .drain(..)
            .enumerate()
            .filter_map(|(i, l)| {
                let (a, b) = (*ticks.get(2 * i)?, *ticks.get(2 * i + 1)?);
                Some((l, b.saturating_sub(a) as f64 * self.period_ns as f64 * 1e-9))
            })
            .collect()
    }
}

/// Small buffers read back without waiting: each frame copies its bytes into one of a few
/// staging slots and maps it; a later frame takes what has arrived. The CPU never waits,
/// so what it gets is a frame (or, when the GPU is behind, a few) old.
pub struct AsyncReadback {
    counters: Arc<GpuCounters>,
    slots: Vec<ReadbackSlot>,
    size: u64,
    next: usize,
    /// Submission order of the slot's copy (to take the newest).
    serial: u64,
}

struct ReadbackSlot {
    buffer: wgpu::Buffer,
    ready: Arc<std::sync::atomic::AtomicBool>,
    pending: bool,
    serial: u64,
}

impl AsyncReadback {
    /// `slots` staging buffers of `size` bytes (rounded up to wgpu's copy alignment).
    pub fn new(ctx: &GpuContext, label: &str, size: u64, slots: usize) -> Self {
        let device = &ctx.device;
        let size = size.max(4).div_ceil(wgpu::COPY_BUFFER_ALIGNMENT) * wgpu::COPY_BUFFER_ALIGNMENT;
        AsyncReadback {
            counters: ctx.counters.clone(),
            slots: (0..slots.max(1))
                .map(|_| ReadbackSlot {
                    buffer: device.create_buffer(&wgpu::BufferDescriptor {
                        label: Some(label),
                        size,
                        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                        mapped_at_creation: false,
                    }),
                    ready: Arc::new(std::sync::atomic::AtomicBool::new(false)),
                    pending: false,
                    serial: 0,
                })
                .collect(),
            size,
            next: 0,
            serial: 0,
        }
    }

    /// The slot for this frame's copy, if one is free (else this frame is not read back);
    /// record copies of at most [`AsyncReadback::size`] bytes into its buffer, then
    /// [`AsyncReadback::map`] it after the submission.
    pub fn slot(&mut self) -> Option<(usize, &wgpu::Buffer)> {
        let k = self.slot_free()?;
        self.next = (k + 1) % self.slots.len();
        Some((k, &self.slots[k].buffer))
    }

    /// The slot [`AsyncReadback::slot`] would give, if one is free.
    pub fn slot_free(&self) -> Option<usize> {
        (0..self.slots.len())
            .map(|i| (self.next + i) % self.slots.len())
            .find(|&k| !self.slots[k].pending)
    }

    pub fn size(&self) -> u64 {
        self.size
    }

    /// Maps slot `k` once the GPU gets there (after the submission that copied into it);
    /// returns the copy's serial (1, 2, …: submission order).
    pub fn map(&mut self, k: usize) -> u64 {
        self.serial += 1;
        self.counters.read_async(self.size);
        let s = &mut self.slots[k];
        s.pending = true;
        s.serial = self.serial;
        let ready = s.ready.clone();
        s.buffer.slice(..).map_async(wgpu::MapMode::Read, move |r| {
            if r.is_ok() {
                ready.store(true, Ordering::Release);
            }
        });
        self.serial
    }

    /// Hands the newest arrived copy to `f` (older arrived ones are dropped) and returns
    /// its serial with `f`'s result; `None` if none has arrived. Never waits: call
    /// `device.poll(Poll)` first to run the map callbacks.
    pub fn take_newest<T>(&mut self, f: impl FnOnce(&[u8]) -> T) -> Option<(u64, T)> {
        let mut newest: Option<usize> = None;
        for (k, s) in self.slots.iter().enumerate() {
            if s.pending
                && s.ready.load(Ordering::Acquire)
                && newest.is_none_or(|j| self.slots[j].serial < s.serial)
            {
                newest = Some(k);
            }
        }
        let k = newest?;
        let out = {
            let view = self.slots[k].buffer.slice(..).get_mapped_range().ok()?;
            f(&view)
        };
        // Release every arrived slot at or before the newest.
        let serial = self.slots[k].serial;
        for s in &mut self.slots {
            if s.pending && s.ready.load(Ordering::Acquire) && s.serial <= serial {
                s.buffer.unmap();
                s.pending = false;
                s.ready.store(false, Ordering::Release);
            }
        }
        Some((serial, out))
    }

    /// Hands every arrived copy to `f` with its serial, oldest first, and releases it;
    /// returns how many. Never waits (poll the device first).
    pub fn take_arrived(&mut self, mut f: impl FnMut(u64, &[u8])) -> usize {
        let mut after = 0;
        let mut n = 0;
        while let Some(k) = (0..self.slots.len())
            .filter(|&k| {
                let s = &self.slots[k];
                s.pending && s.ready.load(Ordering::Acquire) && s.serial > after
            })
            .min_by_key(|&k| self.slots[k].serial)
        {
            let s = &mut self.slots[k];
            after = s.serial;
            if let Ok(view) = s.buffer.slice(..).get_mapped_range() {
                f(s.serial, &view);
            }
            s.buffer.unmap();
            s.pending = false;
            s.ready.store(false, Ordering::Release);
            n += 1;
        }
        n
    }

    /// Whether a copy is still on its way.
    pub fn any_pending(&self) -> bool {
        self.slots.iter().any(|s| s.pending)
    }
}
