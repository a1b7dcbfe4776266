//! Rigid bodies (props, `shaders/sph/bodies.wgsl`): their boundary particles are moved and
//! re-sorted on the GPU every substep, with the same counting-sort pipelines as the fluid
//! and a params copy whose grid and count are the boundary's; the fluid's force on them is
//! summed into impulses that [`GpuSolver::body_forces`] reads back.

use super::buffers::{BodyBuffers, Buffers};
use super::pass::{Bind, PassSetup};
use super::shader::{self, WG};
use super::sort::{SortBuffers, SortPass};
use super::uniforms::{BodyGpu, Params};
use super::{GpuSolver, dispatch, shared_group};
use crate::boundary::BoundarySet;
use glam::Vec4;
use noctiluca_engine::wgpu;

const SOURCE: &str = include_str!("../../../../shaders/sph/bodies.wgsl");

pub fn source() -> String {
    shader::compose(&[SOURCE])
}

pub struct Bodies {
    /// CPU bookkeeping (sources, motions, per-body sums), as in the CPU backend.
    pub boundary: BoundarySet,
    pub motions: Vec<BodyGpu>,
    pub buffers: BodyBuffers,
    /// The boundary sort's shared group: its params copy and the step state.
    sort_shared: wgpu::BindGroup,
    sort_group: wgpu::BindGroup,
    group: wgpu::BindGroup,
    move_bodies: wgpu::ComputePipeline,
    accumulate: wgpu::ComputePipeline,
    /// Boundary particles and the boundary grid's cells.
    count: u32,
    cells: u32,
}

impl Bodies {
    pub fn new(
        device: &wgpu::Device,
        shared: &wgpu::BindGroupLayout,
        b: &Buffers,
        sort: &SortPass,
        boundary: &BoundarySet,
        params: &Params,
    ) -> Self {
        let sort_params = params.for_boundary_sort();
        let motions: Vec<BodyGpu> = boundary
            .motions()
            .map(|(m, t)| BodyGpu::new(m, t))
            .collect();
        let bb = BodyBuffers::new(device, boundary, &sort_params, &motions);
        use Bind::{Read, Write};
        let own = [
            Read(&bb.sources),
            Read(&bb.source_body),
            Read(&bb.bodies),
            Write(&bb.world),
            Write(&bb.world_vel),
            Read(&b.bforce),
            Read(&bb.slot_source),
            Write(&bb.impulse),
            Write(&bb.angular),
        ];
        let setup = PassSetup::new(
            device,
            shared,
            "sph bodies",
            "sph/bodies.wgsl",
            &source(),
            &own,
        );
        let group = setup.group(&own);
        let sort_group = sort.bind(
            device,
            "sph boundary sort",
            SortBuffers {
                src_pos: &bb.world,
                src_vel: &bb.world_vel,
                src_id: &bb.source_ids,
                dst_pos: &b.bpos,
                dst_vel: &b.bvel,
                dst_id: &bb.slot_source,
                cell_of: &bb.cell_of,
                rank: &bb.rank,
                cell_count: &bb.cell_count,
                cell_start: &b.bcell_start,
                block_sums: &bb.block_sums,
            },
        );
        let sort_shared = shared_group(
            device,
            shared,
            "sph boundary sort common",
            &bb.params,
            &b.step,
        );
        Bodies {
            move_bodies: setup.pipeline("move_bodies"),
            accumulate: setup.pipeline("accumulate_impulses"),
            boundary: boundary.clone(),
            motions,
            buffers: bb,
            sort_shared,
            sort_group,
            group,
            count: sort_params.counts.fluid,
            cells: sort_params.grid.cells,
        }
    }

    /// Moves the bodies' boundary particles to the time reached and re-sorts them.
    pub fn record_move(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        shared: &wgpu::BindGroup,
        sort: &SortPass,
    ) {
        let nbw = self.count.div_ceil(WG);
        dispatch(pass, &self.move_bodies, shared, Some(&self.group), nbw);
        sort.record(
            pass,
            &self.sort_shared,
            &self.sort_group,
            self.count,
            self.cells,
            true,
        );
    }

    /// The substep's fluid force on each body particle times dt, into the impulses.
    pub fn record_accumulate(&self, pass: &mut wgpu::ComputePass<'_>, shared: &wgpu::BindGroup) {
        let nbw = self.count.div_ceil(WG);
        dispatch(pass, &self.accumulate, shared, Some(&self.group), nbw);
    }
}

impl GpuSolver {
    /// Sets a body's motion for the coming frame (see [`crate::BodyMotion`]).
    pub fn set_body_motion(&mut self, body: crate::BodyHandle, motion: crate::BodyMotion) {
        let Some(b) = &mut self.bodies else { return };
        let i = body.0 as usize;
        if i >= b.motions.len() {
            return;
        }
        b.boundary.set_body_motion(body, motion);
        b.motions[i] = BodyGpu::new(motion, 0.0);
        self.ctx.write(
            &b.buffers.bodies,
            (i * std::mem::size_of::<BodyGpu>()) as u64,
            bytemuck::bytes_of(&b.motions[i]),
        );
    }

    /// The fluid's mean force and torque on each body over the last `advance` or `step`
    /// (as [`crate::CpuSolver::body_forces`]). Waits for the GPU and reads the impulses back:
    /// a consumer that asks pays for it.
    pub fn body_forces(&mut self) -> Vec<crate::BodyForce> {
        let rep = self.sync();
        let Some(b) = &self.bodies else {
            return Vec::new();
        };
        let impulse: Vec<Vec4> = self.read(&b.buffers.impulse, self.nb as usize);
        let angular: Vec<Vec4> = self.read(&b.buffers.angular, self.nb as usize);
        let (_, _, src_body) = b.boundary.sources();
        let mut out = vec![crate::BodyForce::default(); b.boundary.body_count()];
        for ((i, a), &body) in impulse.iter().zip(&angular).zip(src_body) {
            if let Some(o) = out.get_mut(body as usize) {
                o.force += i.truncate();
                o.torque += a.truncate();
                o.wetted += i.w;
            }
        }
        let d = rep.simulated_time.max(f32::MIN_POSITIVE);
        for (o, n) in out.iter_mut().zip(b.boundary.body_particle_counts()) {
            o.force /= d;
            o.torque /= d;
            o.wetted /= d * n.max(1) as f32;
        }
        out
    }

    /// The bodies' clocks at the next frame start (the GPU reads them from `angular.w`).
    pub(super) fn advance_body_clocks(&mut self, dt: f32) {
        let Some(b) = &mut self.bodies else { return };
        b.boundary.advance_clocks(dt);
        for m in &mut b.motions {
            m.angular[3] += dt;
        }
        self.ctx
            .write(&b.buffers.bodies, 0, bytemuck::cast_slice(&b.motions));
    }
}
