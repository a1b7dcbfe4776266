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
//! its positions move between them: [`NeighbourLists::sweep`] re-evaluates ∇W_ij and W_ij
//! of every pair at the new positions, once per iteration, for both of its passes, and
//! sums over each chunk's rows while they are in cache. Its loops run compiled for AVX where
//! the CPU has it (`isa.rs`: the same operations, the same bits, 7 % fewer instructions).
//!
//! PBF builds **half rows** instead: particle i's row holds only its neighbours in later
//! slots (j > i; the walk's ranges clipped at i + 1, so it also tests half the candidates),
//! and [`Rows::sweep`] adds each pair's terms to both particles. W_ji = W_ij and
//! ∇W_ji = −∇W_ij, so one kernel evaluation serves both; the self pair (W(0), ∇W = 0) is the
//! caller's to add. Its sums are deterministic: a partition into parts of whole chunks that
//! depends on the particle count alone ([`part_chunks`], not on the threads), each part
//! summing its pairs in row order; a term for a particle
//! past its part's end goes to that part's spill window and is added after all parts, in
//! part order, by a task per part that gathers its particles' terms from the earlier
//! windows into its own sums ([`HalfSums::gather`]: then a pass reads one sum a particle,
//! not one from each window that reaches it; 4.7 % fewer instructions for PBF).
//!
//! Storage: the particles (slot order) are split into chunks of [`CHUNK`]; each chunk keeps
//! its rows in buffers of its own, filled in one grid walk by one task (no counting walk
//! first, and no shared buffer to split). 21 bytes per neighbour pair (the index, the row
//! it belongs to, then gradient and kernel value in one `Vec4`): ~33 fluid neighbours at
//! rest density and, near walls, boundary neighbours. A chunk's buffers are sized with
//! headroom at the first build (at least [`FLUID_ROW`] and [`BOUNDARY_ROW`] pairs per
//! particle, about 1.5 kB), grow when a substep has more pairs than they hold, and never
//! shrink.

use crate::boundary::BoundarySet;
use crate::grid::UniformGrid;
use crate::isa::Form;
use crate::kernels::KernelConstants;
use crate::pairs::{self, Columns};
use glam::{Mat3, Vec4};
use rayon::prelude::*;

/// Particles per chunk: the unit of storage and of parallel work.
const CHUNK: usize = 128;
// A pair's row within its chunk is a `u8` (`Chunk::owner`).
const _: () = assert!(CHUNK <= 256);

/// Chunks per part of a half-row sweep over `chunks` chunks: the unit one task sums in
/// order. A function of the particle count, so that the sums do not depend on the threads.
/// At least [`PARTS`] parts (one per chunk below that many chunks), so that two threads
/// share the work evenly even while another process (the renderer) holds a core: with 4
/// parts of 1,024 particles, `scenes/default.toml`'s 3,380 particles took 12–13 ms a frame
/// on 2 threads against the whole rows' 10. At most 8 chunks, and as long as that allows
/// against the slot distance of two neighbours (a few layers of cells), so that most terms
/// stay in their part.
fn part_chunks(chunks: usize) -> usize {
    (chunks / PARTS).clamp(1, 8)
}

/// The least parts a sweep aims at (see [`part_chunks`]).
const PARTS: usize = 12;

/// The rows of one chunk of particles: row k is `start[k]..start[k + 1]`.
#[derive(Default)]
struct Chunk {
    start: Vec<u32>,
    index: Vec<u32>,
    /// The row of each pair (its particle i, counted from the chunk's first), so that the
    /// kernels of all the chunk's pairs are one call of [`pairs::pair_kernels`].
    owner: Vec<u8>,
    /// (∇W_ij, W_ij) per pair.
    kernel: Vec<Vec4>,
    /// One past the largest neighbour slot of any row (0 if none): every `index` is under
    /// it, and under the length of the set the rows were found in (`Rows::build`).
    end: u32,
}

impl Chunk {
    #[inline]
    fn range(&self, k: usize) -> std::ops::Range<usize> {
        self.start[k] as usize..self.start[k + 1] as usize
    }

    fn bytes(&self) -> usize {
        self.start.capacity() * 4
            + self.index.capacity() * 4
            + self.owner.capacity()
            + self.kernel.capacity() * 16
    }
}

/// One set of rows: the neighbours of each particle in one particle set (fluid or
/// boundary) and, for each, ∇W_ij (xyz) and W_ij (w) of the cubic spline.
#[derive(Default)]
pub(crate) struct Rows {
    chunks: Vec<Chunk>,
    /// Built as half rows (the neighbours in later slots only).
    half: bool,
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

    /// Finds the rows of the particles at `pos` (slot order) among `set` through its `grid`,
    /// one walk per chunk. At the first build each chunk reserves half as much again as it
    /// found, and at least `min_row` pairs per particle: a falling column packs its
    /// neighbourhoods closer at the floor, and a surface chunk may later lie in the bulk or
    /// at a wall.
    /// `half`: only the neighbours in later slots (`set` is `pos`; module docs).
    /// `kernels`: evaluate the rows' kernels here (else the first sweep's refresh does).
    #[allow(clippy::too_many_arguments)]
    fn build(
        &mut self,
        pos: &[Vec4],
        grid: &UniformGrid,
        set: &[Vec4],
        cols: &Columns,
        kc: &KernelConstants,
        min_row: usize,
        half: bool,
        kernels: bool,
    ) {
        // The walk's slots index `cols`; the kernels read them from `set`.
        assert_eq!(cols.len(), set.len(), "the columns are those of the set");
        let chunks = pos.len().div_ceil(CHUNK);
        if self.chunks.len() != chunks {
            self.chunks.resize_with(chunks, Chunk::default);
        }
        self.half = half;
        self.chunks
            .par_iter_mut()
            .zip(pos.par_chunks(CHUNK))
            .enumerate()
            .for_each(|(ci, (c, xs))| {
                let first = c.start.capacity() == 0;
                c.start.clear();
                c.index.clear();
                c.owner.clear();
                c.start.push(0);
                c.end = 0;
                for (k, x) in xs.iter().enumerate() {
                    let xi = x.truncate();
                    let from = if half { ci * CHUNK + k + 1 } else { 0 };
                    let ranges = grid.candidate_ranges_from(xi, from);
                    pairs::within(xi, cols, ranges.as_slice(), kc.h2, &mut c.index);
                    // The walk's ranges come in slot order, so a row's last slot is its largest.
                    if c.index.len() > *c.start.last().unwrap() as usize {
                        c.end = c.end.max(c.index[c.index.len() - 1] + 1);
                    }
                    c.start.push(c.index.len() as u32);
                    c.owner.resize(c.index.len(), k as u8);
                }
                let n_pairs = c.index.len();
                if first {
                    let want = (n_pairs + n_pairs / 2).max(xs.len() * min_row);
                    c.start.reserve(CHUNK + 1 - c.start.len());
                    c.index.reserve(want - n_pairs);
                    c.owner.reserve(want - n_pairs);
                    c.kernel.reserve(want);
                }
                c.kernel.resize(n_pairs, Vec4::ZERO);
                if kernels {
                    // SAFETY: `chunk_kernels`' conditions: the rows were just found in `set`.
                    unsafe { chunk_kernels(kc, xs, c, set) };
                }
            });
    }
}

/// The kernels of chunk `c`'s rows: its particles `xs` with their neighbours in `set`.
///
/// # Safety
///
/// `c`'s rows were last built (`Rows::build`) for the particles `xs` against a set of
/// `set.len()` particles or fewer. Then every pair's row is under `xs.len()` (a pair's
/// owner is the row its walk filled) and every neighbour under `c.end` ≤ that set's length
/// (the walk reads every slot it keeps from its columns, whose length is the set's):
/// [`pairs::pair_kernels`]'s conditions. Only `Rows::build` writes a chunk's rows.
unsafe fn chunk_kernels(kc: &KernelConstants, xs: &[Vec4], c: &mut Chunk, set: &[Vec4]) {
    debug_assert!(c.end as usize <= set.len() && c.start.len() <= xs.len() + 1);
    // SAFETY: this function's conditions, which are those of `pair_kernels`.
    unsafe { pairs::pair_kernels(kc, xs, &c.owner, set, &c.index, &mut c.kernel) };
}

/// A value that pair terms add into (`add` associative and commutative, `ZERO` its
/// identity): a sum, or a sum with a maximum in one lane.
pub(crate) trait Acc: Copy + Send + Sync {
    const ZERO: Self;
    fn add(&mut self, other: Self);
}

impl Acc for Vec4 {
    const ZERO: Self = Vec4::ZERO;
    #[inline]
    fn add(&mut self, other: Self) {
        *self += other;
    }
}

impl Acc for Mat3 {
    const ZERO: Self = Mat3::ZERO;
    #[inline]
    fn add(&mut self, other: Self) {
        *self += other;
    }
}

/// The scratch of [`NeighbourLists::sweep`] for one value type: per part, the sums of its
/// particles and of the particles past its end that its rows reach (its window, from its
/// first particle on). Kept between substeps; a window reserves half as much again as it
/// first needs.
pub(crate) struct HalfSums<T> {
    /// Particles per part.
    part_len: usize,
    window: Vec<Vec<T>>,
    /// Per part q: the first part whose window may reach into q.
    first: Vec<u32>,
    /// The windows' elements, for [`Self::gather`] (kept, so that it allocates nothing).
    spans: Vec<Span<T>>,
}

/// A window's elements as a pointer and a length: [`HalfSums::gather`]'s tasks write the
/// head of their own window and read the tails of others, which no borrow of the windows
/// can express.
struct Span<T> {
    ptr: *mut T,
    len: usize,
}

// SAFETY: a span is only used within `HalfSums::gather`, whose tasks touch disjoint elements
// (see there); `T` is `Send + Sync` (`Acc`).
unsafe impl<T: Send> Send for Span<T> {}
unsafe impl<T: Sync> Sync for Span<T> {}

impl<T> Default for HalfSums<T> {
    fn default() -> Self {
        Self {
            part_len: CHUNK,
            window: Vec::new(),
            first: Vec::new(),
            spans: Vec::new(),
        }
    }
}

impl<T> HalfSums<T> {
    pub(crate) fn bytes(&self) -> usize {
        let t = std::mem::size_of::<T>();
        self.first.capacity() * 4
            + self.spans.capacity() * std::mem::size_of::<Span<T>>()
            + self.window.capacity() * std::mem::size_of::<Vec<T>>()
            + self.window.iter().map(|s| s.capacity() * t).sum::<usize>()
    }
}

/// The sums of a sweep, each part's own gathered from the earlier parts' windows that reach
/// it ([`HalfSums::gather`]).
pub(crate) struct Sums<'a, T> {
    h: &'a HalfSums<T>,
}

impl<T: Acc> Sums<'_, T> {
    /// The sum of particle i.
    #[inline]
    pub(crate) fn get(&self, i: usize) -> T {
        let part_len = self.h.part_len;
        let q = i / part_len;
        self.h.window[q][i - q * part_len]
    }
}

impl<T: Acc> HalfSums<T> {
    /// Adds into each of the first `parts` parts' own sums (its window's first `part_len`)
    /// the terms the earlier parts' windows hold for its particles, in part order (the
    /// order the terms of one particle always add in), so that a particle's sum is one read
    /// ([`Sums::get`]). One task per part: it writes its own sums alone, and reads only the
    /// windows' tails (past their first `part_len`), which no task writes.
    fn gather(&mut self, parts: usize) {
        let part_len = self.part_len;
        // Per part q, the first part whose window may reach it: a window that reaches q
        // reaches q − 1 too, so the bound only moves on.
        let mut lo = 0;
        for q in 0..parts {
            while lo < q && lo * part_len + self.window[lo].len() <= q * part_len {
                lo += 1;
            }
            self.first[q] = lo as u32;
        }
        self.spans.clear();
        self.spans
            .extend(self.window[..parts].iter_mut().map(|w| Span {
                ptr: w.as_mut_ptr(),
                len: w.len(),
            }));
        let (spans, first) = (&self.spans[..], &self.first[..]);
        (0..parts).into_par_iter().for_each(|q| {
            let own = spans[q].len.min(part_len);
            // SAFETY: every span is a window's elements, taken through `&mut` above and
            // untouched but through the spans until this loop ends. Task q alone takes part
            // q's first `own` elements (its head); the tails read below lie past part_len in
            // their windows, disjoint from every head, and no task writes them.
            let head = unsafe { std::slice::from_raw_parts_mut(spans[q].ptr, own) };
            let earlier = first[q] as usize..q;
            for (p, span) in earlier.clone().zip(&spans[earlier]) {
                // Particle q·part_len + k is entry (q − p)·part_len + k of part p's window.
                let from = (q - p) * part_len;
                if from >= span.len {
                    continue;
                }
                // SAFETY: from ≥ part_len (p < q): a tail (above), within its window.
                let tail =
                    unsafe { std::slice::from_raw_parts(span.ptr.add(from), span.len - from) };
                for (t, w) in head.iter_mut().zip(tail) {
                    t.add(*w);
                }
            }
        });
        // No pointer outlives the loop it was taken for.
        self.spans.clear();
    }

    /// The sums of the last sweep.
    pub(crate) fn sums(&self) -> Sums<'_, T> {
        Sums { h: self }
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
    /// The positions of both sets as columns, for the walk; the walls' refilled only when
    /// their set's [`BoundarySet::version`] moves (a static tank's never does).
    fluid_cols: Columns,
    boundary_cols: Columns,
    boundary_version: Option<u64>,
    /// Per particle, Σ_b ψ_b (∇W_ib, W_ib) over its wall row: what the walls add to every
    /// PBF sum, summed by each refreshing sweep while the row is in cache ([`Self::walls`]).
    walls: Vec<Vec4>,
    /// Whether the rows' kernels and `walls` belong to the rows' positions: a half build
    /// leaves them to the first sweep's refresh.
    fresh: bool,
}

/// What one part of a sweep ([`sweep_part`]) is given besides its chunks.
struct Part<'a> {
    /// The part's first particle.
    start: usize,
    /// The particles of the last build.
    n: usize,
    /// The positions to re-evaluate the kernels at (the fluid's, slot order), the walls and
    /// the kernel.
    refresh: Option<(&'a [Vec4], &'a BoundarySet, &'a KernelConstants)>,
}

/// One part of [`NeighbourLists::sweep`], one task: its chunks' kernels re-evaluated (with
/// a refresh), then its rows' terms summed into `acc`, its window: the sums of its particles
/// and of the later ones its rows reach.
///
/// `pair` arrives by value, the task's own copy of what it captures (references and
/// numbers), so that the compiler keeps those in registers through the rows: read through
/// a shared closure, they are loaded again after every store to `acc`, which might be
/// theirs for all it can tell.
///
/// `wall_sums` holds a sum for each of the part's particles (an index test guards it).
///
/// # Safety
///
/// `cs` and `ws` are the part's chunks of half fluid rows and of wall rows, both last built
/// for the particles from `part.start` on. A refresh's sets are those of the last build:
/// its positions are `part.n`, its walls as many as that build's.
#[inline(always)]
unsafe fn sweep_part<T: Acc>(
    part: &Part,
    cs: &mut [Chunk],
    ws: &mut [Chunk],
    wall_sums: &mut [Vec4],
    acc: &mut Vec<T>,
    pair: impl Fn(usize, usize, Vec4) -> (T, T) + Copy,
) {
    let (s, n) = (part.start, part.n);
    let rows: usize = cs.iter().map(|c| c.start.len().saturating_sub(1)).sum();
    let end = cs.iter().map(|c| c.end as usize).max().unwrap_or(0);
    let len = end.max(s + rows) - s;
    if acc.capacity() == 0 {
        acc.reserve(len + len / 2);
    }
    acc.clear();
    acc.resize(len, T::ZERO);
    // A slice: its pointer stays in a register (the `Vec`'s would be read again after every
    // store through it, as `pair`'s captures would).
    let acc = &mut acc[..];
    for (ck, (c, wc)) in cs.iter_mut().zip(ws.iter_mut()).enumerate() {
        let (first, n_rows) = (s + ck * CHUNK, c.start.len().saturating_sub(1));
        if let Some((pos, b, kc)) = part.refresh {
            // The chunk's kernels, fluid and walls, then its rows' wall sums.
            let xs = &pos[first..first + n_rows];
            let set = b.positions();
            // SAFETY: both rows were built for these particles (`xs` are the chunk's, as
            // many as its rows) against the sets of the last build (this function's
            // contract), which `pos` and `set` are.
            unsafe {
                chunk_kernels(kc, xs, c, pos);
                chunk_kernels(kc, xs, wc, set);
            }
            for k in 0..n_rows {
                let rb = wc.range(k);
                wall_sums[first - s + k] = wc.index[rb.clone()]
                    .iter()
                    .zip(&wc.kernel[rb])
                    .fold(Vec4::ZERO, |acc, (&j, g)| acc + *g * b.psi[j as usize]);
            }
        }
        for k in 0..n_rows {
            let i = first + k;
            let r = c.range(k);
            let mut sum = T::ZERO;
            for (&j, &g) in c.index[r.clone()].iter().zip(&c.kernel[r]) {
                let j = j as usize;
                let (a, b) = pair(i, j, g);
                sum.add(a);
                // j < n: the walk that found j read its position from the fluid's columns
                // (`pairs::within` keeps only slots of ranges it asserts lie within them).
                debug_assert!(j > i && j < end && j < n);
                // SAFETY: the rows are half rows (this function's contract), so the row of
                // i holds slots j with i < j < `c.end` ≤ `end` (`build`), and s ≤ i, so
                // 0 < j − s < len.
                unsafe { acc.get_unchecked_mut(j - s) }.add(b);
            }
            acc[i - s].add(sum);
        }
    }
}

impl NeighbourLists {
    /// The rows of the fluid particles at `pos` (slot order of `grid`), against the fluid
    /// (half rows when `half`: module docs) and against the walls and bodies of `b` (always
    /// whole: a wall has no row of its own). Whole rows come with their kernels; half rows
    /// leave them, and the walls' sums, to the first sweep, which must refresh: every sweep
    /// of PBF's first iteration evaluates the kernels of x* anyway, and it does so while the
    /// rows are in cache.
    pub(crate) fn build(
        &mut self,
        pos: &[Vec4],
        grid: &UniformGrid,
        b: &BoundarySet,
        kc: &KernelConstants,
        half: bool,
    ) {
        self.fluid_cols.fill(pos);
        if self.boundary_version != Some(b.version()) {
            self.boundary_cols.fill(b.positions());
            self.boundary_version = Some(b.version());
        }
        let cols = &self.fluid_cols;
        self.fluid
            .build(pos, grid, pos, cols, kc, FLUID_ROW, half, !half);
        let cols = &self.boundary_cols;
        self.boundary.build(
            pos,
            &b.grid,
            b.positions(),
            cols,
            kc,
            BOUNDARY_ROW,
            false,
            !half,
        );
        if half && self.walls.len() != pos.len() {
            self.walls.resize(pos.len(), Vec4::ZERO);
        }
        self.fresh = !half;
    }

    /// The particles of the last build (its columns): every slot a sweep passes is under it.
    pub(crate) fn len(&self) -> usize {
        self.fluid_cols.len()
    }

    /// Σ_b ψ_b (∇W_ib, W_ib) over particle i's wall row (half rows: as of the last
    /// refreshing sweep, the kernels every sweep reads).
    #[inline]
    pub(crate) fn walls(&self, i: usize) -> Vec4 {
        self.walls[i]
    }

    /// Over the fluid's half rows (module docs): `sum[i] = Σ_j a_ij + Σ_k b_ki` for the pairs
    /// (i, j) of i's row and (k, i) of the rows that hold i, where
    /// `(a_ij, b_ij) = pair(i, j, kernel)` (the pair's terms for i and for j); `pair` is
    /// called with i < j < [`Self::len`] only, which a caller may rely on for safety. With
    /// `refresh` (the fluid's positions, slot order), the kernel of both of i's rows is
    /// re-evaluated there first, in the same task, and the walls' sum of i
    /// ([`Self::walls`]) summed over the new wall row. The first sweep after a build must
    /// refresh.
    pub(crate) fn sweep<'s, T: Acc>(
        &mut self,
        refresh: Option<(&[Vec4], &BoundarySet, &KernelConstants)>,
        scratch: &'s mut HalfSums<T>,
        pair: impl Fn(usize, usize, Vec4) -> (T, T) + Sync + Copy,
    ) -> Sums<'s, T> {
        self.sweep_in(Form::best(), refresh, scratch, pair)
    }

    /// [`Self::sweep`], its loops compiled in `form`.
    fn sweep_in<'s, T: Acc>(
        &mut self,
        form: Form,
        refresh: Option<(&[Vec4], &BoundarySet, &KernelConstants)>,
        scratch: &'s mut HalfSums<T>,
        pair: impl Fn(usize, usize, Vec4) -> (T, T) + Sync + Copy,
    ) -> Sums<'s, T> {
        // The unchecked writes below rely on it.
        assert!(
            self.fluid.half,
            "a sweep needs half rows (`build` with `half`)"
        );
        assert!(
            self.fresh || refresh.is_some(),
            "the first sweep after a build refreshes the kernels"
        );
        self.fresh = true;
        let n = self.len();
        // What the refresh reads the rows' neighbours from holds as many particles as the
        // sets the rows were found in (`chunk_kernels`).
        let walls_len = self.boundary_cols.len();
        if let Some((pos, b, _)) = refresh {
            assert!(
                pos.len() == n && b.positions().len() == walls_len,
                "a refresh reads the sets of the last build: {} and {} particles, not {} and {}",
                n,
                walls_len,
                pos.len(),
                b.positions().len()
            );
        }
        let (fluid, walls) = (&mut self.fluid.chunks, &mut self.boundary.chunks);
        let per_part = part_chunks(fluid.len());
        let parts = fluid.len().div_ceil(per_part);
        if scratch.window.len() < parts {
            scratch.window.resize_with(parts, Vec::new);
            scratch.first.resize(parts, 0);
        }
        let part_len = per_part * CHUNK;
        scratch.part_len = part_len;
        fluid
            .par_chunks_mut(per_part)
            .zip(walls.par_chunks_mut(per_part))
            .zip(self.walls.par_chunks_mut(part_len))
            .zip(scratch.window.par_iter_mut())
            .enumerate()
            .for_each(|(p, (((cs, ws), wall_sums), acc))| {
                let part = Part {
                    start: p * part_len,
                    n,
                    refresh,
                };
                // SAFETY: the rows are half rows, and a refresh's sets are those of the
                // last build (both asserted above); `wall_sums` is this part's slice of
                // `walls`, as `cs` and `ws` are its chunks.
                form.run(
                    #[inline(always)]
                    || unsafe { sweep_part(&part, cs, ws, wall_sums, acc, pair) },
                );
            });
        scratch.gather(parts);
        Sums { h: scratch }
    }

    pub(crate) fn bytes(&self) -> usize {
        self.fluid.bytes()
            + self.boundary.bytes()
            + self.fluid_cols.bytes()
            + self.boundary_cols.bytes()
            + self.walls.capacity() * 16
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    /// 3,000 particles at random in a 0.3 m box (more than two parts of a sweep, so some
    /// terms go through the windows), in the grid's slot order, with a small boundary set.
    fn scene() -> (Vec<Vec4>, UniformGrid, BoundarySet, KernelConstants) {
        let kc = KernelConstants::new(0.05);
        let mut seed = 12345u32;
        let mut rnd = || {
            seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (seed >> 8) as f32 / (1u32 << 24) as f32
        };
        let pts: Vec<Vec4> = (0..3000)
            .map(|_| Vec4::new(rnd(), rnd(), rnd(), 0.0) * 0.3)
            .collect();
        let (min, max) = (Vec3::ZERO, Vec3::splat(0.3));
        let mut grid = UniformGrid::new(min, max, kc.h, pts.len());
        grid.build(&pts);
        let mut sorted = vec![Vec4::ZERO; pts.len()];
        crate::grid::permute(&grid.sorted[..pts.len()], &pts, &mut sorted);
        let walls: Vec<Vec3> = (0..200)
            .map(|k| Vec3::new(k as f32 * 0.0015, 0.0, 0.0))
            .collect();
        let b = BoundarySet::from_points(&walls, &vec![1.0; walls.len()], min, max, kc.h);
        (sorted, grid, b, kc)
    }

    /// The whole and the half rows of the scene's particles.
    fn whole_and_half(
        pos: &[Vec4],
        grid: &UniformGrid,
        b: &BoundarySet,
        kc: &KernelConstants,
    ) -> (NeighbourLists, NeighbourLists) {
        let mut whole = NeighbourLists::default();
        whole.build(pos, grid, b, kc, false);
        let mut half = NeighbourLists::default();
        half.build(pos, grid, b, kc, true);
        (whole, half)
    }

    #[test]
    fn a_sweep_over_half_rows_sums_what_the_whole_rows_sum() {
        let (pos, grid, b, kc) = scene();
        let (whole, mut half) = whole_and_half(&pos, &grid, &b, &kc);
        // A symmetric sum (Σ W_ij, neighbour count) and an antisymmetric one (Σ ∇W_ij), with
        // weights of j, so that a term sent to the wrong particle shows.
        let weight = |j: usize| 1.0 + (j % 7) as f32;
        let mut scratch = HalfSums::<Vec4>::default();
        let sums = half.sweep(Some((&pos, &b, &kc)), &mut scratch, |i, j, g| {
            let (a, b) = (g.truncate() * weight(j), -g.truncate() * weight(i));
            (a.extend(g.w * weight(j)), b.extend(g.w * weight(i)))
        });
        let mut pairs = 0;
        for i in 0..pos.len() {
            let (js, gs) = whole.fluid.row(i);
            pairs += js.len();
            let mut expect = Vec4::ZERO;
            for (&j, g) in js.iter().zip(gs) {
                if j as usize != i {
                    expect += *g * weight(j as usize);
                }
            }
            let got = sums.get(i);
            let scale = expect.abs().max_element().max(1.0);
            assert!(
                (got - expect).abs().max_element() < 1e-4 * scale,
                "particle {i}: {got} against {expect}"
            );
            // The half row holds exactly the later neighbours of the whole row.
            let later: Vec<u32> = js.iter().copied().filter(|&j| j as usize > i).collect();
            assert_eq!(half.fluid.row(i).0, &later[..], "particle {i}");
        }
        assert!(pairs > 20 * pos.len(), "{pairs} pairs");
        // Some part gathers from two earlier windows or more (`HalfSums::gather`).
        let reach = (0..scratch.first.len()).map(|q| q - scratch.first[q] as usize);
        assert!(reach.max().unwrap() >= 2, "no part reached by two windows");
        // The walls' rows stay whole, and the refresh summed them with their weights ψ_b.
        let mut near_walls = 0;
        for i in 0..pos.len() {
            let (bs, gs) = whole.boundary.row(i);
            assert_eq!(half.boundary.row(i).0, bs);
            let expect = bs
                .iter()
                .zip(gs)
                .fold(Vec4::ZERO, |acc, (&j, g)| acc + *g * b.psi[j as usize]);
            assert_eq!(half.walls(i), expect, "particle {i}");
            near_walls += !bs.is_empty() as usize;
        }
        assert!(near_walls > 10, "{near_walls} particles near the walls");
    }

    #[test]
    fn every_pair_holds_the_kernel_of_its_own_two_particles() {
        // A chunk's kernels are one call over all its rows, each pair's first particle found
        // through its row (`Chunk::owner`): a pair given another row's particle shows here.
        let (pos, grid, b, kc) = scene();
        let (whole, mut half) = whole_and_half(&pos, &grid, &b, &kc);
        let mut scratch = HalfSums::<Vec4>::default();
        half.sweep(Some((&pos, &b, &kc)), &mut scratch, |_, _, g| (g, g));
        let mut pairs = 0;
        for lists in [&whole, &half] {
            for (i, xi) in pos.iter().enumerate() {
                for (rows, set) in [(&lists.fluid, &pos[..]), (&lists.boundary, b.positions())] {
                    let (js, gs) = rows.row(i);
                    for (&j, g) in js.iter().zip(gs) {
                        let d = (*xi - set[j as usize]).truncate();
                        let (w, grad) = kc.cubic_pair(d, d.length_squared().sqrt());
                        assert_eq!(*g, grad.extend(w), "particle {i}, neighbour {j}");
                        pairs += 1;
                    }
                }
            }
        }
        assert!(pairs > 30 * pos.len(), "{pairs} pairs");
    }

    #[test]
    fn the_wall_rows_follow_the_walls_when_they_change() {
        let (pos, grid, mut b, kc) = scene();
        let mut lists = NeighbourLists::default();
        lists.build(&pos, &grid, &b, &kc, true);
        // A body among the water: the same lists, rebuilt, find it as fresh ones do.
        let centre = Vec3::splat(0.15);
        b.add_body(&[centre], &[1.0], crate::boundary::BodyMotion::default());
        lists.build(&pos, &grid, &b, &kc, true);
        let mut fresh = NeighbourLists::default();
        fresh.build(&pos, &grid, &b, &kc, true);
        let mut near = 0;
        for (i, x) in pos.iter().enumerate() {
            assert_eq!(
                lists.boundary.row(i).0,
                fresh.boundary.row(i).0,
                "particle {i}"
            );
            near += ((x.truncate() - centre).length() < kc.h) as usize;
        }
        assert!(near > 0, "no particle near the body");
    }

    #[test]
    #[should_panic(expected = "refreshes the kernels")]
    fn the_first_sweep_after_a_half_build_must_refresh() {
        let (pos, grid, b, kc) = scene();
        let mut half = NeighbourLists::default();
        half.build(&pos, &grid, &b, &kc, true);
        let mut scratch = HalfSums::<Vec4>::default();
        half.sweep(None, &mut scratch, |_, _, g| (g, g));
    }

    /// The refresh's unchecked kernels rest on its sets being those of the build: walls
    /// added since are refused, never read past.
    #[test]
    #[should_panic(expected = "the sets of the last build")]
    fn a_refresh_against_other_sets_than_the_builds_is_refused() {
        let (pos, grid, mut b, kc) = scene();
        let mut half = NeighbourLists::default();
        half.build(&pos, &grid, &b, &kc, true);
        b.add_body(
            &[Vec3::splat(0.15)],
            &[1.0],
            crate::boundary::BodyMotion::default(),
        );
        let mut scratch = HalfSums::<Vec4>::default();
        half.sweep(Some((&pos, &b, &kc)), &mut scratch, |_, _, g| (g, g));
    }

    #[test]
    #[should_panic(expected = "half rows")]
    fn a_sweep_over_whole_rows_is_refused() {
        let (pos, grid, b, kc) = scene();
        let mut whole = NeighbourLists::default();
        whole.build(&pos, &grid, &b, &kc, false);
        let mut scratch = HalfSums::<Vec4>::default();
        whole.sweep(None, &mut scratch, |_, _, g| (g, g));
    }

    /// The sweeps' loops compiled for AVX (`isa`) must round every operation as the
    /// baseline's do: pair terms with a square root, a division and products, refreshed
    /// kernels and the walls' sums, bit for bit.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn a_sweep_compiled_for_avx_gives_the_baseline_bits() {
        if !crate::isa::has_avx() {
            eprintln!("this CPU has no AVX: nothing to compare");
            return;
        }
        let (pos, grid, b, kc) = scene();
        let run = |form: Form| {
            let mut lists = NeighbourLists::default();
            lists.build(&pos, &grid, &b, &kc, true);
            let mut scratch = HalfSums::<Vec4>::default();
            let p = &pos[..];
            let sums = lists.sweep_in(form, Some((p, &b, &kc)), &mut scratch, |i, j, g| {
                let d = p[i] - p[j];
                let u = d.dot(g) / (d.length_squared().sqrt() + 1e-3);
                let a = g * u - d * (g.w * 0.5);
                (a, (-a).with_w(u * u))
            });
            let out: Vec<Vec4> = (0..pos.len()).map(|i| sums.get(i)).collect();
            let walls: Vec<Vec4> = (0..pos.len()).map(|i| lists.walls(i)).collect();
            (out, walls)
        };
        let (base, base_walls) = run(Form::Baseline);
        let (avx, avx_walls) = run(Form::Avx);
        assert!(base.iter().any(|s| s.w > 0.0));
        assert!(base_walls.iter().any(|s| s.w > 0.0));
        for i in 0..pos.len() {
            // Bits, not values: NaN and −0 would compare wrongly as floats.
            let bits = |v: Vec4| v.to_array().map(f32::to_bits);
            assert_eq!(bits(base[i]), bits(avx[i]), "particle {i}");
            assert_eq!(
                bits(base_walls[i]),
                bits(avx_walls[i]),
                "particle {i}'s walls"
            );
        }
    }

    #[test]
    fn a_sweep_gives_the_same_bits_on_any_number_of_threads() {
        let (pos, grid, b, kc) = scene();
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let mut lists = NeighbourLists::default();
                lists.build(&pos, &grid, &b, &kc, true);
                let mut scratch = HalfSums::<Vec4>::default();
                let sums = lists.sweep(Some((&pos, &b, &kc)), &mut scratch, |_, _, g| {
                    (g, (-g.truncate()).extend(g.w))
                });
                (0..pos.len()).map(|i| sums.get(i)).collect::<Vec<_>>()
            })
        };
        let one = run(1);
        assert!(one.iter().any(|s| s.w > 0.0));
        for threads in [2, 3, 8] {
            assert!(one == run(threads), "{threads} threads");
        }
    }
}
