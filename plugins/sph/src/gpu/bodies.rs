//! Rigid bodies (props, `shaders/sph/bodies.wgsl`): their boundary particles are moved and
//! re-sorted on the GPU every substep, with the same counting-sort pipelines as the fluid
//! and a params copy whose grid and count are the boundary's; the fluid's force on them is
//! summed into impulses that [`GpuSolver::body_forces`] reads back.

use super::buffers::{BodyBuffers, Buffers};
use super::pass::{Bind, PassSetup};
use super::shader::{self, WG};
use super::sort::{SortBuffers, SortPass};
use super::uniforms::{BodyGpu, Params, StepState};
use super::{GpuSolver, dispatch, shared_group};
use crate::boundary::BoundarySet;
use glam::Vec4;
use noctiluca_engine::gpu::{AsyncReadback, GpuContext};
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
    reduce: wgpu::ComputePipeline,
    /// Each frame's per-body sums and its step state, read back without waiting.
    readback: AsyncReadback,
    /// Serial of the last frame's copy, and of the forces held in `forces`.
    expected: u64,
    taken: u64,
    forces: Vec<crate::BodyForce>,
    /// The fastest particle at the end of the frame `forces` are from.
    v_max: f32,
    /// Boundary particles and the boundary grid's cells.
    count: u32,
    cells: u32,
}

impl Bodies {
    pub fn new(
        ctx: &GpuContext,
        shared: &wgpu::BindGroupLayout,
        b: &Buffers,
        sort: &SortPass,
        boundary: &BoundarySet,
        params: &Params,
    ) -> Self {
        let device = &ctx.device;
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
            Read(&bb.body_range),
            Write(&bb.body_sums),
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
            reduce: setup.pipeline("reduce_bodies"),
            readback: AsyncReadback::new(
                ctx,
                "sph body forces readback",
                boundary.body_count() as u64 * 32 + std::mem::size_of::<StepState>() as u64,
                3,
            ),
            expected: 0,
            taken: 0,
            forces: vec![crate::BodyForce::default(); boundary.body_count()],
            v_max: 0.0,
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

    /// After the frame's substeps: its impulses summed per body (a workgroup per body).
    pub fn record_reduce(&self, pass: &mut wgpu::ComputePass<'_>, shared: &wgpu::BindGroup) {
        let n = self.boundary.body_count() as u32;
        if n > 0 {
            dispatch(pass, &self.reduce, shared, Some(&self.group), n);
        }
    }

    /// Copies the frame's per-body sums and `step` into a free readback slot (after the
    /// frame's passes); returns the slot to [`Bodies::map_readback`] after the submission.
    /// Every frame gets one, so the last frame's forces can always be had: with every slot
    /// still in flight (frames stepped without reading forces), the arrived ones are taken,
    /// and if none has arrived this waits (counted).
    pub fn record_readback(
        &mut self,
        ctx: &GpuContext,
        enc: &mut wgpu::CommandEncoder,
        step: &wgpu::Buffer,
    ) -> Option<usize> {
        self.take_until(ctx, |b| b.readback.slot_free().is_some());
        let sums = self.boundary.body_count() as u64 * 32;
        let (k, dst) = self.readback.slot()?;
        if sums > 0 {
            enc.copy_buffer_to_buffer(&self.buffers.body_sums, 0, dst, 0, sums);
        }
        enc.copy_buffer_to_buffer(step, 0, dst, sums, std::mem::size_of::<StepState>() as u64);
        Some(k)
    }

    pub fn map_readback(&mut self, k: usize) {
        self.expected = self.readback.map(k);
    }

    /// Takes what has come back until `done`: first without waiting, then waiting (each
    /// wait counted) as often as it takes, boundedly. As in [`super::GpuSolver::sync`], a
    /// map callback can run in a later poll than the wait that saw its submission finish.
    fn take_until(&mut self, ctx: &GpuContext, done: impl Fn(&Self) -> bool) {
        if done(self) {
            return;
        }
        let _ = ctx.device.poll(wgpu::PollType::Poll);
        self.take_forces();
        for _ in 0..1000 {
            if done(self) {
                return;
            }
            ctx.wait();
            self.take_forces();
        }
    }

    /// The forces of the newest frame that has come back, into `forces` (in place).
    fn take_forces(&mut self) {
        let (boundary, forces, v_max) = (&self.boundary, &mut self.forces, &mut self.v_max);
        let Some((serial, ())) = self.readback.take_newest(|bytes| {
            let sums = forces.len() * 32;
            let state: StepState =
                bytemuck::pod_read_unaligned(&bytes[sums..sums + std::mem::size_of::<StepState>()]);
            // A frame within the water's lead took no substep: keep the last forces.
            if state.simulated <= 0.0 {
                return;
            }
            let d = state.simulated;
            *v_max = f32::from_bits(state.v_max_bits);
            let counts = boundary.body_particle_counts();
            for (b, (f, n)) in forces.iter_mut().zip(counts).enumerate() {
                let v: [Vec4; 2] = bytemuck::pod_read_unaligned(&bytes[b * 32..b * 32 + 32]);
                *f = crate::BodyForce {
                    force: v[0].truncate() / d,
                    torque: v[1].truncate() / d,
                    wetted: v[0].w / (d * n.max(1) as f32),
                };
            }
        }) else {
            return;
        };
        self.taken = serial;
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
        // The GPU adds the water's lead (`step.lead`, plan.wgsl) to the clock itself.
        b.boundary.set_body_motion(body, motion, 0.0);
        b.motions[i] = BodyGpu::new(motion, 0.0);
        self.ctx.write(
            &b.buffers.bodies,
            (i * std::mem::size_of::<BodyGpu>()) as u64,
            bytemuck::bytes_of(&b.motions[i]),
        );
    }

    /// The fluid's mean force and torque on each body over the last `advance` or `step`, and
    /// the fastest particle at its end (as [`crate::CpuSolver::body_forces`]). Summed per
    /// body on the GPU and read back without waiting, with the frame's step state (so the
    /// speed is the same frame's): when the GPU has kept up, the last frame's have arrived
    /// by now; when it is a frame behind, this waits for them (a blocking wait, counted), so
    /// the coupling always sees the last frame's forces.
    pub fn body_forces(&mut self) -> crate::BodyForces {
        let ctx = self.ctx.clone();
        let Some(b) = &mut self.bodies else {
            return crate::BodyForces::default();
        };
        b.take_until(&ctx, |b| b.taken >= b.expected);
        crate::BodyForces {
            bodies: b.forces.clone(),
            v_max: b.v_max,
        }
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
