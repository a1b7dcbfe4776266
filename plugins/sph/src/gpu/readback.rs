//! Readback: the step state's asynchronous report (two staging buffers, mapped when the
//! GPU gets there and read a frame late), and blocking reads of the particle buffers for
//! tests, tools and consumers that ask.

use super::GpuSolver;
use super::uniforms::StepState;
use crate::cpu::{FlowStats, StepReport};
use bytemuck::Pod;
use glam::Vec4;
use noctiluca_engine::gpu::{GpuContext, GpuCounters};
use noctiluca_engine::wgpu;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

struct Readback {
    buffer: wgpu::Buffer,
    ready: Arc<AtomicBool>,
    pending: bool,
}

/// Two readbacks of the step state, used in turn.
pub struct Readbacks {
    slots: [Readback; 2],
    next: usize,
    counters: Arc<GpuCounters>,
}

const STEP_SIZE: u64 = std::mem::size_of::<StepState>() as u64;

impl Readbacks {
    pub fn new(ctx: &GpuContext) -> Self {
        let device = &ctx.device;
        let readback = || Readback {
            buffer: device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("sph step readback"),
                size: STEP_SIZE,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }),
            ready: Arc::new(AtomicBool::new(false)),
            pending: false,
        };
        Readbacks {
            slots: [readback(), readback()],
            next: 0,
            counters: ctx.counters.clone(),
        }
    }

    /// Copies the step state into the next slot unless that slot's last copy is still
    /// pending; returns the slot to [`Readbacks::map`] once the frame is submitted.
    pub fn record(&mut self, enc: &mut wgpu::CommandEncoder, step: &wgpu::Buffer) -> Option<usize> {
        let k = self.next;
        self.next = 1 - k;
        let rb = &self.slots[k];
        if rb.pending {
            return None;
        }
        enc.copy_buffer_to_buffer(step, 0, &rb.buffer, 0, STEP_SIZE);
        Some(k)
    }

    /// Maps slot `k` after the submission that copied into it.
    pub fn map(&mut self, k: usize) {
        self.counters.read_async(STEP_SIZE);
        let rb = &mut self.slots[k];
        rb.pending = true;
        let ready = rb.ready.clone();
        rb.buffer
            .slice(..)
            .map_async(wgpu::MapMode::Read, move |r| {
                if r.is_ok() {
                    ready.store(true, Ordering::Release);
                }
            });
    }

    pub fn any_pending(&self) -> bool {
        self.slots.iter().any(|r| r.pending)
    }

    /// The states that have arrived, oldest first (the readback submitted earlier was
    /// recorded into the other slot than the next).
    pub fn take_arrived(&mut self) -> [Option<StepState>; 2] {
        [self.next, 1 - self.next].map(|k| {
            let rb = &mut self.slots[k];
            if !(rb.pending && rb.ready.load(Ordering::Acquire)) {
                return None;
            }
            let state: StepState = {
                let view = rb.buffer.slice(..).get_mapped_range().expect("mapped");
                *bytemuck::from_bytes(&view[..std::mem::size_of::<StepState>()])
            };
            rb.buffer.unmap();
            rb.pending = false;
            rb.ready.store(false, Ordering::Release);
            Some(state)
        })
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
        }
    }
}

impl GpuSolver {
    pub(super) fn poll_reports(&mut self) {
        let _ = self.ctx.device.poll(wgpu::PollType::Poll);
        for state in self.readbacks.take_arrived().into_iter().flatten() {
            let rep = state.report(self.n);
            super::plan::update_estimates(
                &rep,
                &self.params,
                &mut self.dt_estimate,
                &mut self.iterations_estimate,
            );
            self.report = rep;
        }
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
