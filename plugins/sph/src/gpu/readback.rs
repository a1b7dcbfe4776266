//! Readback: the step state's asynchronous report (the engine's `AsyncReadback`, mapped
//! when the GPU gets there and read a frame late), and blocking reads of the particle
//! buffers for tests, tools and consumers that ask.

use super::GpuSolver;
use super::uniforms::StepState;
use crate::cpu::{FlowStats, StepReport};
use bytemuck::Pod;
use glam::Vec4;
use noctiluca_engine::gpu::{AsyncReadback, GpuContext};
use noctiluca_engine::wgpu;

/// Bytes of the step state, what each frame's report reads back.
pub const STEP_SIZE: u64 = std::mem::size_of::<StepState>() as u64;

/// Where the frame's two timestamps follow the step state in a report (8-byte aligned).
pub const TICKS_OFFSET: u64 = STEP_SIZE.div_ceil(8) * 8;

/// Reports in flight at most (a frame that finds both in flight is not reported).
pub const REPORT_SLOTS: usize = 2;

/// The readback of each frame's step state and its two timestamps.
pub fn report_readback(ctx: &GpuContext) -> AsyncReadback {
    AsyncReadback::new(ctx, "sph step readback", TICKS_OFFSET + 16, REPORT_SLOTS)
}

/// Two timestamps a frame, where the adapter has them: one at the start of the frame's
/// passes, one at their end. They travel with the frame's report, so the GPU's time for the
/// water arrives a frame late without a wait (the frame budget's cost on this backend).
pub struct FrameTimer {
    queries: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    period_ns: f64,
}

impl FrameTimer {
    /// None where the device has no timestamp queries.
    pub fn new(ctx: &GpuContext) -> Option<Self> {
        let device = &ctx.device;
        if !device.features().contains(wgpu::Features::TIMESTAMP_QUERY) {
            return None;
        }
        Some(FrameTimer {
            queries: device.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("sph frame timestamps"),
                ty: wgpu::QueryType::Timestamp,
                count: 2,
            }),
            resolve: device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("sph frame timestamps resolve"),
                size: 16,
                usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            }),
            period_ns: ctx.queue.get_timestamp_period() as f64,
        })
    }

    /// An empty pass that writes the start (`end` false) or the end timestamp. The frame's
    /// own pass keeps its timestamp writes for the engine's profiler.
    pub fn mark(&self, enc: &mut wgpu::CommandEncoder, end: bool) {
        let k = end as u32;
        enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some(if end {
                "sph frame end"
            } else {
                "sph frame start"
            }),
            timestamp_writes: Some(wgpu::ComputePassTimestampWrites {
                query_set: &self.queries,
                beginning_of_pass_write_index: (!end).then_some(k),
                end_of_pass_write_index: end.then_some(k),
            }),
        });
    }

    /// Resolves the frame's timestamps into the report's readback buffer `dst`.
    pub fn copy_to(&self, enc: &mut wgpu::CommandEncoder, dst: &wgpu::Buffer) {
        enc.resolve_query_set(&self.queries, 0..2, &self.resolve, 0);
        enc.copy_buffer_to_buffer(&self.resolve, 0, dst, TICKS_OFFSET, 16);
    }

    /// The seconds between the two timestamps of a report's bytes (None if they do not
    /// make an interval: a frame not yet timed, or a counter that wrapped).
    pub fn seconds(&self, report: &[u8]) -> Option<f32> {
        let at = TICKS_OFFSET as usize;
        let ticks = report.get(at..at + 16)?;
        let tick =
            |k: usize| u64::from_le_bytes(ticks[8 * k..8 * k + 8].try_into().expect("8 bytes"));
        let (a, b) = (tick(0), tick(1));
        (b > a).then(|| ((b - a) as f64 * self.period_ns * 1e-9) as f32)
    }
}

impl StepState {
    /// The report of the frame this state ends (`n` fluid particles).
    pub fn report(&self, n: u32) -> StepReport {
        let flow = (self.flow_valid != 0).then(|| {
            let n = n.max(1) as f32;
            FlowStats {
                mean_speed: self.flow_speed_sum / n,
                max_speed: self.flow_speed_max,
                mean_kinetic_energy: self.flow_energy_sum / n,
            }
        });
        StepReport {
            substeps: self.substeps,
            dt_min: if self.substeps > 0 { self.dt_min } else { 0.0 },
            dt_max: self.dt_max,
            simulated_time: self.simulated,
            requested_time: self.simulated + self.remaining,
            capped: self.remaining > 0.0,
            max_density_error: self.max_density_error,
            iterations: self.iterations,
            max_iterations_in_substep: self.max_it_substep,
            clamped: self.clamped,
            v_max: f32::from_bits(self.v_max_bits),
            flow,
            gpu_seconds: None,
        }
    }
}

impl GpuSolver {
    pub(super) fn poll_reports(&mut self) {
        let _ = self.ctx.device.poll(wgpu::PollType::Poll);
        // Every report that arrived, oldest first: each one moves the estimates.
        let mut arrived = [None; REPORT_SLOTS];
        let mut n = 0;
        let timer = &self.frame_timer;
        self.readbacks.take_arrived(|_, bytes| {
            if n < REPORT_SLOTS {
                let state = bytemuck::pod_read_unaligned::<StepState>(&bytes[..STEP_SIZE as usize]);
                arrived[n] = Some((state, timer.as_ref().and_then(|t| t.seconds(bytes))));
                n += 1;
            }
        });
        for (state, gpu_seconds) in arrived.into_iter().flatten() {
            let rep = StepReport {
                gpu_seconds,
                ..state.report(self.n)
            };
            super::plan::update_estimates(
                &rep,
                &self.params,
                &mut self.dt_estimate,
                &mut self.iterations_estimate,
            );
            self.report = rep;
        }
    }

    /// Records the copy of the step state and the frame's timestamps into a free report
    /// slot; returns the slot, to map after the submission (None: every slot in flight).
    pub(super) fn record_report(&mut self, enc: &mut wgpu::CommandEncoder) -> Option<usize> {
        let (k, dst) = self.readbacks.slot()?;
        enc.copy_buffer_to_buffer(&self.buffers.step, 0, dst, 0, STEP_SIZE);
        if let Some(t) = &self.frame_timer {
            t.copy_to(enc, dst);
        }
        Some(k)
    }

    /// Submits the report copy that the last frame could not have (see `sync`).
    pub(super) fn report_last_frame(&mut self) {
        let mut enc = self
            .ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("sph late report"),
            });
        let Some(k) = self.record_report(&mut enc) else {
            return;
        };
        self.ctx.queue.submit([enc.finish()]);
        self.readbacks.map(k);
        self.last_reported = true;
    }

    pub(super) fn read<T: Pod>(&self, buffer: &wgpu::Buffer, count: usize) -> Vec<T> {
        let size = (count * std::mem::size_of::<T>()) as u64;
        if size == 0 {
            return Vec::new();
        }
        let bytes = self.ctx.read_buffer(buffer, 0, size);
        bytemuck::cast_slice(&bytes).to_vec()
    }

    /// Positions in slot order (blocking readback).
    pub fn read_positions(&self) -> Vec<Vec4> {
        self.read(&self.buffers.pos[self.current], self.len())
    }

    pub fn read_velocities(&self) -> Vec<Vec4> {
        self.read(&self.buffers.vel[self.current], self.len())
    }

    /// Original particle index of each slot.
    pub fn read_ids(&self) -> Vec<u32> {
        self.read(&self.buffers.id[self.current], self.len())
    }

    /// Densities of the last density pass, slot order.
    pub fn read_densities(&self) -> Vec<f32> {
        self.read::<Vec4>(&self.buffers.scal, self.len())
            .iter()
            .map(|s| s.x)
            .collect()
    }

    /// Speed and shear rate per slot (after a frame with them requested).
    pub fn read_derived(&self) -> (Vec<f32>, Vec<f32>) {
        let aux: Vec<Vec4> = self.read(&self.buffers.aux, self.len());
        (
            aux.iter().map(|a| a.z).collect(),
            aux.iter().map(|a| a.w).collect(),
        )
    }

    /// Fluid force on each boundary particle (boundary order of the CPU backend).
    pub fn read_boundary_forces(&self) -> Vec<Vec4> {
        self.read(&self.buffers.bforce, self.nb as usize)
    }
}
