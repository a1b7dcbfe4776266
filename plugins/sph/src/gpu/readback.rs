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

/// Reports in flight at most (a frame that finds both in flight is not reported).
pub const REPORT_SLOTS: usize = 2;

/// The readback of each frame's step state.
pub fn report_readback(ctx: &GpuContext) -> AsyncReadback {
    AsyncReadback::new(ctx, "sph step readback", STEP_SIZE, REPORT_SLOTS)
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
        // Every report that arrived, oldest first: each one moves the estimates.
        let mut arrived = [None; REPORT_SLOTS];
        let mut n = 0;
        self.readbacks.take_arrived(|_, bytes| {
            if n < REPORT_SLOTS {
                arrived[n] = Some(bytemuck::pod_read_unaligned::<StepState>(
                    &bytes[..STEP_SIZE as usize],
                ));
                n += 1;
            }
        });
        for state in arrived.into_iter().flatten() {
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
