//! Per-substep neighbour lists for the DFSPH solves (CPU backend).
//!
//! The solves iterate: every iteration walks each particle's neighbourhood twice, (a) and
//! (b) in `cpu.rs`. Through the grid that walk visits the 27 cells around the particle,
//! about 6 candidates for every neighbour within the support radius, and evaluates the
//! kernel gradient afresh. Positions do not move during the solves (only velocities do), so
//! the neighbours and their kernel gradients ∇W_ij hold for all of a substep's iterations:
//! they are found once after the density pass and kept here, one row per particle, in the
//! order the grid walk visits them, so sums over a row add in the same order as sums over
//! the walk.
//!
//! PBF (`cpu/pbf.rs`) keeps the rows of the predicted positions for all its iterations, but
//! its positions move between them: [`NeighbourLists::map`] re-evaluates ∇W_ij and W_ij
//! of every pair at the new positions, once per iteration, for both of its passes, and
//! hands each row on while it is in cache.
//!
//! Storage: the particles (slot order) are split into chunks of [`CHUNK`]; each chunk keeps
//! its rows in buffers of its own, filled in one grid walk by one task (no counting walk
//! first, and no shared buffer to split). 20 bytes per neighbour pair (the index, then
//! gradient and kernel value in one `Vec4`): ~33 fluid neighbours at rest density and,
//! near walls, boundary neighbours. A chunk's buffers are sized with headroom at the first
//! build (at least [`FLUID_ROW`] and [`BOUNDARY_ROW`] pairs per particle, about 1.4 kB),
//! grow when a substep has more pairs than they hold, and never shrink.

use crate::boundary::BoundarySet;
use crate::grid::UniformGrid;
use crate::kernels::KernelConstants;
use crate::pairs::{self, Columns};
use glam::Vec4;
use rayon::prelude::*;

/// Particles per chunk: the unit of storage and of parallel work.
const CHUNK: usize = 128;

/// The rows of one chunk of particles: row k is `start[k]..start[k + 1]`.
#[derive(Default)]
struct Chunk {
    start: Vec<u32>,
    index: Vec<u32>,
    /// (∇W_ij, W_ij) per pair.
    kernel: Vec<Vec4>,
}

impl Chunk {
    #[inline]
    fn range(&self, k: usize) -> std::ops::Range<usize> {
        self.start[k] as usize..self.start[k + 1] as usize
    }

    fn bytes(&self) -> usize {
        self.start.capacity() * 4 + self.index.capacity() * 4 + self.kernel.capacity() * 16
    }
}

/// One set of rows: the neighbours of each particle in one particle set (fluid or
/// boundary) and, for each, ∇W_ij (xyz) and W_ij (w) of the cubic spline.
#[derive(Default)]
pub(crate) struct Rows {
    chunks: Vec<Chunk>,
}

impl Rows {
    /// Particle i's neighbours (slots in their set) and (∇W(x_i − x_j), W(|x_i − x_j|)).
    #[inline]
    pub(crate) fn row(&self, i: usize) -> (&[u32], &[Vec4]) {
        let c = &self.chunks[i / CHUNK];
        let r = c.range(i % CHUNK);
        (&c.index[r.clone()], &c.kernel[r])
    }

    pub(crate) fn bytes(&self) -> usize {
        self.chunks.capacity() * std::mem::size_of::<Chunk>()
            + self.chunks.iter().map(Chunk::bytes).sum::<usize>()
    }

    /// The kernel of every pair again, for particles at `pos` and neighbours at `set`.
    fn refresh(&mut self, pos: &[Vec4], set: &[Vec4], kc: &KernelConstants) {
        // A Vec of () allocates nothing.
        self.map(pos, set, kc, true, &mut vec![(); pos.len()], |_, _, _| ());
    }

    /// For every particle i (at `pos`, slot order): its row's kernel re-evaluated first when
    /// `refresh`, then `out[i] = f(i, neighbours, kernel)` while the row is in cache.
    fn map<T: Send>(
        &mut self,
        pos: &[Vec4],
        set: &[Vec4],
        kc: &KernelConstants,
        refresh: bool,
        out: &mut [T],
        f: impl Fn(usize, &[u32], &[Vec4]) -> T + Sync,
    ) {
        self.chunks
            .par_iter_mut()
            .zip(pos.par_chunks(CHUNK))
            .zip(out.par_chunks_mut(CHUNK))
            .enumerate()
            .for_each(|(ci, ((c, xs), os))| {
                for (k, (x, o)) in xs.iter().zip(os).enumerate() {
                    let r = c.range(k);
                    if refresh {
                        let (index, kernel) = (&c.index[r.clone()], &mut c.kernel[r.clone()]);
                        pairs::row_kernels(kc, x.truncate(), set, index, kernel);
                    }
                    *o = f(ci * CHUNK + k, &c.index[r.clone()], &c.kernel[r]);
                }
            });
    }

    /// Finds the rows of the particles at `pos` (slot order) among `set` through its `grid`,
    /// one walk per chunk. At the first build each chunk reserves half as much again as it
    /// found, and at least `min_row` pairs per particle: a falling column packs its
    /// neighbourhoods closer at the floor, and a surface chunk may later lie in the bulk or
    /// at a wall.
    fn build(
        &mut self,
        pos: &[Vec4],
        grid: &UniformGrid,
        set: &[Vec4],
        cols: &Columns,
        kc: &KernelConstants,
        min_row: usize,
    ) {
        let chunks = pos.len().div_ceil(CHUNK);
        if self.chunks.len() != chunks {
            self.chunks.resize_with(chunks, Chunk::default);
        }
        self.chunks
            .par_iter_mut()
            .zip(pos.par_chunks(CHUNK))
            .for_each(|(c, xs)| {
                let first = c.start.capacity() == 0;
                c.start.clear();
                c.index.clear();
                c.start.push(0);
                for x in xs {
                    let xi = x.truncate();
                    grid.for_each_candidate_range(xi, |range| {
                        pairs::within(xi, cols, range, kc.h2, &mut c.index)
                    });
                    c.start.push(c.index.len() as u32);
                }
                let n_pairs = c.index.len();
                if first {
                    let want = (n_pairs + n_pairs / 2).max(xs.len() * min_row);
                    c.start.reserve(CHUNK + 1 - c.start.len());
                    c.index.reserve(want - n_pairs);
                    c.kernel.reserve(want);
                }
                c.kernel.resize(n_pairs, Vec4::ZERO);
                for (k, x) in xs.iter().enumerate() {
                    let r = c.range(k);
                    pairs::row_kernels(
                        kc,
                        x.truncate(),
                        set,
                        &c.index[r.clone()],
                        &mut c.kernel[r],
                    );
                }
            });
    }
}

/// The least pairs per particle a chunk reserves for its fluid rows: ~33 neighbours at rest
/// density and room for compression.
const FLUID_ROW: usize = 48;
/// The same for the boundary rows: a particle in a corner of the tank sees about 24 wall
/// particles.
const BOUNDARY_ROW: usize = 24;

/// The fluid and boundary neighbours of every fluid particle for the current substep.
#[derive(Default)]
pub(crate) struct NeighbourLists {
    pub fluid: Rows,
    pub boundary: Rows,
    /// The positions of both sets as columns, for the walk.
    fluid_cols: Columns,
    boundary_cols: Columns,
}

impl NeighbourLists {
    /// The rows of the fluid particles at `pos` (slot order of `grid`), against the fluid
    /// and against the walls and bodies of `b`.
    pub(crate) fn build(
        &mut self,
        pos: &[Vec4],
        grid: &UniformGrid,
        b: &BoundarySet,
        kc: &KernelConstants,
    ) {
        self.fluid_cols.fill(pos);
        self.boundary_cols.fill(&b.positions);
        let cols = &self.fluid_cols;
        self.fluid.build(pos, grid, pos, cols, kc, FLUID_ROW);
        let cols = &self.boundary_cols;
        self.boundary
            .build(pos, &b.grid, &b.positions, cols, kc, BOUNDARY_ROW);
    }

    /// `out[i] = f(i, fluid row, boundary row)` for every fluid particle i at `pos`, with
    /// the kernel of both rows re-evaluated there first when `refresh` (PBF's iterations:
    /// the fluid row is summed while it is in cache).
    pub(crate) fn map<T: Send>(
        &mut self,
        pos: &[Vec4],
        b: &BoundarySet,
        kc: &KernelConstants,
        refresh: bool,
        out: &mut [T],
        f: impl Fn(usize, (&[u32], &[Vec4]), (&[u32], &[Vec4])) -> T + Sync,
    ) {
        if refresh {
            self.boundary.refresh(pos, &b.positions, kc);
        }
        let walls = &self.boundary;
        self.fluid.map(pos, pos, kc, refresh, out, |i, js, gs| {
            f(i, (js, gs), walls.row(i))
        });
    }

    pub(crate) fn bytes(&self) -> usize {
        self.fluid.bytes()
            + self.boundary.bytes()
            + self.fluid_cols.bytes()
            + self.boundary_cols.bytes()
    }
}
