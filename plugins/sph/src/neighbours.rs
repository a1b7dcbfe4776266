//! Per-substep neighbour lists for the DFSPH solves (CPU backend).
//!
//! The solves iterate: every iteration walks each particle's neighbourhood twice, (a) and
//! (b) in `cpu.rs`. Through the grid that walk visits the 27 cells around the particle,
//! about 6 candidates for every neighbour within the support radius, and evaluates the
//! kernel gradient afresh. Positions do not move during the solves (only velocities do), so
//! the neighbours and their kernel gradients ∇W_ij hold for all of a substep's iterations:
//! they are found once after the density pass and kept here, in compressed rows (the row
//! of particle i is `start[i]..start[i + 1]`), in the order the grid walk visits them, so
//! sums over a row add in the same order as sums over the walk.
//!
//! PBF (`cpu/pbf.rs`) keeps the rows of the predicted positions for all its iterations, but
//! its positions move between them: [`NeighbourLists::refresh`] re-evaluates ∇W_ij and
//! W_ij of every pair at the new positions, once per iteration, for both of its passes.
//!
//! Memory: 20 bytes per neighbour pair (index, gradient and kernel value), about 750 bytes
//! per fluid particle at rest density (~33 fluid neighbours and, near walls, boundary
//! neighbours), half as much again as headroom. The buffers grow when a substep has more
//! pairs than they hold and never shrink.

use crate::boundary::BoundarySet;
use crate::grid::UniformGrid;
use crate::kernels::KernelConstants;
use glam::{Vec3, Vec4};
use rayon::prelude::*;

/// One set of rows: the neighbours of each particle in one particle set (fluid or
/// boundary) and ∇W_ij and W_ij (cubic spline) for each.
#[derive(Default)]
pub(crate) struct Rows {
    /// n + 1 offsets.
    start: Vec<u32>,
    index: Vec<u32>,
    grad: Vec<Vec3>,
    value: Vec<f32>,
}

impl Rows {
    /// Particle i's neighbours (slots in their set) and gradients ∇W(x_i − x_j).
    #[inline]
    pub(crate) fn row(&self, i: usize) -> (&[u32], &[Vec3]) {
        let r = self.start[i] as usize..self.start[i + 1] as usize;
        (&self.index[r.clone()], &self.grad[r])
    }

    /// The row of particle i with the kernel values: (neighbours, ∇W_ij, W_ij).
    #[inline]
    pub(crate) fn row_with_values(&self, i: usize) -> (&[u32], &[Vec3], &[f32]) {
        let r = self.start[i] as usize..self.start[i + 1] as usize;
        (
            &self.index[r.clone()],
            &self.grad[r.clone()],
            &self.value[r],
        )
    }

    pub(crate) fn bytes(&self) -> usize {
        self.start.capacity() * 4
            + self.index.capacity() * 4
            + self.grad.capacity() * 12
            + self.value.capacity() * 4
    }

    /// ∇W_ij and W_ij of every pair again, for particles at `pos` and neighbours at `set`.
    fn refresh(&mut self, pos: &[Vec4], set: &[Vec4], kc: &KernelConstants) {
        let rows = RowWriter::new(&mut self.index, &mut self.grad, &mut self.value);
        let start = &self.start;
        pos.par_iter().enumerate().for_each(|(i, x)| {
            let (lo, hi) = (start[i] as usize, start[i + 1] as usize);
            // SAFETY: rows of distinct particles are disjoint ranges of the buffers (the
            // offsets increase), and each particle's row is taken once.
            let (index, grad, value) = unsafe { rows.row(lo..hi) };
            let xi = x.truncate();
            for k in 0..index.len() {
                let d = xi - set[index[k] as usize].truncate();
                let r = d.length();
                grad[k] = kc.cubic_grad(d, r);
                value[k] = kc.cubic(r);
            }
        });
    }

    /// Finds the rows of the `n` particles at `pos` (slot order) among `set` through its
    /// `grid`: a counting walk, a prefix sum, and a filling walk.
    fn build(&mut self, pos: &[Vec4], grid: &UniformGrid, set: &[Vec4], kc: &KernelConstants) {
        let n = pos.len();
        let h = kc.h;
        self.start.resize(n + 1, 0);
        self.start[0] = 0;
        self.start[1..]
            .par_iter_mut()
            .zip(pos.par_iter())
            .for_each(|(count, x)| {
                let mut c = 0u32;
                grid.for_each_neighbor(x.truncate(), set, h, |_, _, _| c += 1);
                *count = c;
            });
        for i in 0..n {
            self.start[i + 1] += self.start[i];
        }
        let pairs = self.start[n] as usize;
        if self.index.len() < pairs {
            // Amortised growth: the water rarely holds more pairs than it did before.
            // Half as much again at the first build (the water at rest): a falling column
            // packs its neighbourhoods closer at the floor, and the growth allocates; a
            // quarter more at every later growth.
            let want = if self.index.is_empty() {
                pairs + pairs / 2
            } else {
                pairs + pairs / 4
            };
            self.index.resize(want, 0);
            self.grad.resize(want, Vec3::ZERO);
            self.value.resize(want, 0.0);
        }
        let rows = RowWriter::new(&mut self.index, &mut self.grad, &mut self.value);
        let start = &self.start;
        pos.par_iter().enumerate().for_each(|(i, x)| {
            let (lo, hi) = (start[i] as usize, start[i + 1] as usize);
            // SAFETY: row i is `start[i]..start[i + 1]`; the rows of a prefix sum are
            // disjoint and lie inside the buffers (resized above to at least start[n]), and
            // each row is written by its own particle's task only.
            let (index, grad, value) = unsafe { rows.row(lo..hi) };
            let mut k = 0;
            grid.for_each_neighbor(x.truncate(), set, h, |j, d, r| {
                // The same walk as the count above, so exactly `hi − lo` entries.
                if k < index.len() {
                    index[k] = j as u32;
                    grad[k] = kc.cubic_grad(d, r);
                    value[k] = kc.cubic(r);
                }
                k += 1;
            });
            debug_assert_eq!(k, hi - lo);
        });
    }
}

/// The fluid and boundary neighbours of every fluid particle for the current substep.
#[derive(Default)]
pub(crate) struct NeighbourLists {
    pub fluid: Rows,
    pub boundary: Rows,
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
        self.fluid.build(pos, grid, pos, kc);
        self.boundary.build(pos, &b.grid, &b.positions, kc);
    }

    /// The kernel at the particles' new positions `pos` (same rows; PBF's iterations).
    pub(crate) fn refresh(&mut self, pos: &[Vec4], b: &BoundarySet, kc: &KernelConstants) {
        self.fluid.refresh(pos, pos, kc);
        self.boundary.refresh(pos, &b.positions, kc);
    }

    pub(crate) fn bytes(&self) -> usize {
        self.fluid.bytes() + self.boundary.bytes()
    }
}

/// Disjoint rows of the two buffers of a [`Rows`], written in parallel.
struct RowWriter {
    index: *mut u32,
    grad: *mut Vec3,
    value: *mut f32,
    len: usize,
}

// SAFETY: the writer only hands out rows that its callers keep disjoint (see `row`); the
// buffers outlive it (it is built from `&mut` borrows that last for the filling walk).
unsafe impl Send for RowWriter {}
unsafe impl Sync for RowWriter {}

impl RowWriter {
    fn new(index: &mut [u32], grad: &mut [Vec3], value: &mut [f32]) -> Self {
        assert!(index.len() == grad.len() && index.len() == value.len());
        Self {
            index: index.as_mut_ptr(),
            grad: grad.as_mut_ptr(),
            value: value.as_mut_ptr(),
            len: index.len(),
        }
    }

    /// # Safety
    /// `r` lies inside the buffers and no other live row overlaps it.
    #[allow(clippy::mut_from_ref)]
    unsafe fn row(&self, r: std::ops::Range<usize>) -> (&mut [u32], &mut [Vec3], &mut [f32]) {
        assert!(
            r.start <= r.end && r.end <= self.len,
            "row {r:?} of {}",
            self.len
        );
        // SAFETY: in bounds (checked above) and, by the caller's promise, not aliased.
        unsafe {
            (
                std::slice::from_raw_parts_mut(self.index.add(r.start), r.len()),
                std::slice::from_raw_parts_mut(self.grad.add(r.start), r.len()),
                std::slice::from_raw_parts_mut(self.value.add(r.start), r.len()),
            )
        }
    }
}
