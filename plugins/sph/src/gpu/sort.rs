//! The counting sort (`shaders/sph/sort.wgsl`; grid.rs): clear the cell counts, count and
//! rank each item in its cell, an exclusive scan of the counts (per block, then the block
//! sums, then added back), the scatter. The same pipelines sort the fluid every substep and
//! the boundary particles of moving bodies (with the boundary's params copy in group 0).

use super::buffers::Buffers;
use super::dispatch;
use super::pass::{self, Bind, PassSetup};
use super::shader::{self, SCAN_BLOCK, SCAN_WG, WG};
use noctiluca_engine::wgpu;

const SOURCE: &str = include_str!("../../../../shaders/sph/sort.wgsl");

pub fn source() -> String {
    shader::compose(&[SOURCE])
}

/// The items a sort permutes and its scratch, in `sort.wgsl`'s binding order.
pub struct SortBuffers<'a> {
    pub src_pos: &'a wgpu::Buffer,
    pub src_vel: &'a wgpu::Buffer,
    pub src_id: &'a wgpu::Buffer,
    pub dst_pos: &'a wgpu::Buffer,
    pub dst_vel: &'a wgpu::Buffer,
    pub dst_id: &'a wgpu::Buffer,
    pub cell_of: &'a wgpu::Buffer,
    pub rank: &'a wgpu::Buffer,
    pub cell_count: &'a wgpu::Buffer,
    pub cell_start: &'a wgpu::Buffer,
    pub block_sums: &'a wgpu::Buffer,
}

impl<'a> SortBuffers<'a> {
    /// The sources are read; the rest written.
    fn binds(&self) -> [Bind<'a>; 11] {
        use Bind::{Read, Write};
        [
            Read(self.src_pos),
            Read(self.src_vel),
            Read(self.src_id),
            Write(self.dst_pos),
            Write(self.dst_vel),
            Write(self.dst_id),
            Write(self.cell_of),
            Write(self.rank),
            Write(self.cell_count),
            Write(self.cell_start),
            Write(self.block_sums),
        ]
    }
}

pub struct SortPass {
    layout: wgpu::BindGroupLayout,
    clear_counts: wgpu::ComputePipeline,
    grid_count: wgpu::ComputePipeline,
    scan_blocks: wgpu::ComputePipeline,
    scan_block_sums: wgpu::ComputePipeline,
    scan_add: wgpu::ComputePipeline,
    reorder: wgpu::ComputePipeline,
    reorder_always: wgpu::ComputePipeline,
    /// The fluid's group 1 by the set it reads: set s to set 1 − s.
    pub fluid: [wgpu::BindGroup; 2],
}

impl SortPass {
    pub fn new(device: &wgpu::Device, shared: &wgpu::BindGroupLayout, b: &Buffers) -> Self {
        let fluid = |s: usize| {
            let d = 1 - s;
            SortBuffers {
                src_pos: &b.pos[s],
                src_vel: &b.vel[s],
                src_id: &b.id[s],
                dst_pos: &b.pos[d],
                dst_vel: &b.vel[d],
                dst_id: &b.id[d],
                cell_of: &b.cell_of,
                rank: &b.rank,
                cell_count: &b.cell_count,
                cell_start: &b.cell_start,
                block_sums: &b.block_sums,
            }
        };
        let setup = PassSetup::new(
            device,
            shared,
            "sph sort",
            "sph/sort.wgsl",
            &source(),
            &fluid(0).binds(),
        );
        SortPass {
            clear_counts: setup.pipeline("clear_counts"),
            grid_count: setup.pipeline("grid_count"),
            scan_blocks: setup.pipeline("scan_blocks"),
            scan_block_sums: setup.pipeline("scan_block_sums"),
            scan_add: setup.pipeline("scan_add"),
            reorder: setup.pipeline("reorder"),
            reorder_always: setup.pipeline("reorder_always"),
            fluid: [0, 1].map(|s| setup.group(&fluid(s).binds())),
            layout: setup
                .own_layout()
                .expect("the sort binds its own group")
                .clone(),
        }
    }

    /// A group 1 for another sort (the boundary of moving bodies).
    pub fn bind(&self, device: &wgpu::Device, label: &str, b: SortBuffers<'_>) -> wgpu::BindGroup {
        pass::group(device, &self.layout, label, &b.binds())
    }

    /// Sorts `items` into `cells` cells; `always` sorts even after a plan with no time left.
    pub fn record(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        shared: &wgpu::BindGroup,
        group: &wgpu::BindGroup,
        items: u32,
        cells: u32,
        always: bool,
    ) {
        let n = items.div_ceil(WG);
        let own = Some(group);
        dispatch(
            pass,
            &self.clear_counts,
            shared,
            own,
            cells.div_ceil(SCAN_WG),
        );
        dispatch(pass, &self.grid_count, shared, own, n);
        dispatch(
            pass,
            &self.scan_blocks,
            shared,
            own,
            cells.div_ceil(SCAN_BLOCK),
        );
        dispatch(pass, &self.scan_block_sums, shared, own, 1);
        dispatch(
            pass,
            &self.scan_add,
            shared,
            own,
            (cells + 1).div_ceil(SCAN_WG),
        );
        let reorder = if always {
            &self.reorder_always
        } else {
            &self.reorder
        };
        dispatch(pass, reorder, shared, own, n);
    }
}
