//! Uniform-grid neighbour search: the seed paper's "bucket" (§3.3), built the way GPUs do it
//! today — cell index per particle, counting sort, exclusive prefix sum.
//!
//! The grid covers the tank AABB expanded by one cell on every side, with cell size h, so a
//! particle's neighbours within h are in its own cell or one of the 26 around it. Particles
//! outside the grid are clamped into the border cells (and counted in [`UniformGrid::clamped`]);
//! clamping each axis is 1-Lipschitz on cell coordinates, so the 27-cell search stays exact
//! even for them — only slower if many pile up there.
//!
//! After [`UniformGrid::build`], `sorted[k]` is the index (in the unsorted input) of the particle
//! that goes to slot k; the solver permutes its arrays with it so that the particles of cell c
//! occupy slots `cell_start[c]..cell_start[c + 1]` and neighbour reads are coherent.

use glam::{UVec3, Vec3, Vec4};
use rayon::prelude::*;

/// A uniform grid over a box, with preallocated buffers for `capacity` particles.
#[derive(Clone, Debug)]
pub struct UniformGrid {
    /// World position of the corner of cell (0,0,0).
    pub origin: Vec3,
    pub cell_size: f32,
    pub inv_cell_size: f32,
    /// Cells per axis.
    pub dims: UVec3,
    /// Linear cell index per particle (input order): x + dims.x·(y + dims.y·z).
    pub particle_cell: Vec<u32>,
    /// Particles per cell (scratch; after the build it holds the scatter cursors' ends).
    pub cell_count: Vec<u32>,
    /// Exclusive prefix sum of the counts; length cells + 1, last entry = particle count.
    pub cell_start: Vec<u32>,
    /// Slot k → input index of the particle placed there.
    pub sorted: Vec<u32>,
    /// Particles found outside the grid at the last build (clamped into border cells).
    pub clamped: u32,
    /// Per cell, whether any particle lies in the 27 cells around it: filled by `build`
    /// once [`UniformGrid::track_blocks`] is called (empty until then), so that a walk
    /// from a cell whose block is empty returns at once. For the walls' grid, which most
    /// fluid particles walk far from any wall.
    block_occupied: Vec<bool>,
    block_scratch: Vec<bool>,
    track_blocks: bool,
}

impl UniformGrid {
    /// A grid over `[min, max]` expanded by one cell, cell size `h`, for up to `capacity`
    /// particles (buffers grow only if a later build has more).
    /// Cells per axis of a grid over `min`…`max` with cells of `h`: one ring of padding
    /// cells around. In f64, so a scene's estimate cannot overflow.
    pub fn dims_for(min: glam::DVec3, max: glam::DVec3, h: f64) -> glam::DVec3 {
        ((max - min) / h).ceil().max(glam::DVec3::ONE) + 2.0
    }

    pub fn new(min: Vec3, max: Vec3, h: f32, capacity: usize) -> Self {
        let origin = min - Vec3::splat(h);
        let dims = Self::dims_for(min.as_dvec3(), max.as_dvec3(), h as f64).as_uvec3();
        let cells = (dims.x * dims.y * dims.z) as usize;
        Self {
            origin,
            cell_size: h,
            inv_cell_size: 1.0 / h,
            dims,
            particle_cell: vec![0; capacity],
            cell_count: vec![0; cells],
            cell_start: vec![0; cells + 1],
            sorted: vec![0; capacity],
            clamped: 0,
            block_occupied: Vec::new(),
            block_scratch: Vec::new(),
            track_blocks: false,
        }
    }

    /// From the next [`UniformGrid::build`] on, keep per cell whether its block of 27 cells
    /// holds any particle, so that walks from empty blocks skip their 9 rows.
    pub fn track_blocks(&mut self) {
        self.track_blocks = true;
    }

    /// Per cell: whether its block of 27 cells (3 × 3 × 3, clipped at the grid's faces)
    /// holds a particle, by one dilation along each axis of the occupied cells (neighbours
    /// along x, y and z are 1, dims.x and dims.x·dims.y cells apart). Reuses its buffers.
    fn mark_blocks(&mut self) {
        let n = [
            self.dims.x as usize,
            self.dims.y as usize,
            self.dims.z as usize,
        ];
        let cells = n[0] * n[1] * n[2];
        let mut a = std::mem::take(&mut self.block_occupied);
        let mut b = std::mem::take(&mut self.block_scratch);
        a.clear();
        a.extend((0..cells).map(|c| self.cell_start[c + 1] > self.cell_start[c]));
        b.clear();
        b.resize(cells, false);
        for (axis, stride) in [1, n[0], n[0] * n[1]].into_iter().enumerate() {
            for c in 0..cells {
                let k = c / stride % n[axis];
                b[c] = a[c] || (k > 0 && a[c - stride]) || (k + 1 < n[axis] && a[c + stride]);
            }
            std::mem::swap(&mut a, &mut b);
        }
        (self.block_occupied, self.block_scratch) = (a, b);
    }

    /// Number of cells.
    pub fn cell_count_total(&self) -> usize {
        self.cell_count.len()
    }

    /// Integer cell coordinates of `p`, clamped into the grid; the flag says if it was clamped.
    #[inline]
    pub fn cell_coord(&self, p: Vec3) -> (UVec3, bool) {
        let f = (p - self.origin) * self.inv_cell_size;
        let max = (self.dims - UVec3::ONE).as_vec3();
        // ⌊f⌋ clamped into [0, max] is f clamped into [0, max] and truncated: no `floor`,
        // which x86_64's baseline has no instruction for (a libm call per axis). NaN compares
        // false: `clamp` would keep it, so map it to 0 explicitly; it counts as clamped, as
        // does any f whose ⌊f⌋ lies outside [0, max].
        let inside = (f.cmpge(Vec3::ZERO) & f.cmplt(max + Vec3::ONE)).all();
        let fin = Vec3::select(f.cmpeq(f), f, Vec3::ZERO);
        (fin.clamp(Vec3::ZERO, max).as_uvec3(), !inside)
    }

    #[inline]
    pub fn linear(&self, c: UVec3) -> u32 {
        c.x + self.dims.x * (c.y + self.dims.y * c.z)
    }

    /// Rebuild from positions (xyz used). Allocation-free when `positions.len()` ≤ capacity.
    pub fn build(&mut self, positions: &[Vec4]) {
        let n = positions.len();
        if self.sorted.len() < n {
            self.sorted.resize(n, 0);
            self.particle_cell.resize(n, 0);
        }
        // Pass 1: cell per particle (GPU: one thread per particle), in parallel.
        let mut cells = std::mem::take(&mut self.particle_cell);
        self.clamped = positions
            .par_iter()
            .zip(cells[..n].par_iter_mut())
            .map(|(p, cell)| {
                let (c, was_clamped) = self.cell_coord(p.truncate());
                *cell = self.linear(c);
                was_clamped as u32
            })
            .sum();
        self.particle_cell = cells;
        // Pass 2: counts (GPU: atomicAdd).
        self.cell_count.fill(0);
        for &c in &self.particle_cell[..n] {
            self.cell_count[c as usize] += 1;
        }
        // Pass 3: exclusive prefix sum.
        let mut acc = 0u32;
        for (c, &k) in self.cell_count.iter().enumerate() {
            self.cell_start[c] = acc;
            acc += k;
        }
        let cells = self.cell_count.len();
        self.cell_start[cells] = acc;
        // Pass 4: scatter (stable here; on the GPU the order inside a cell is arbitrary).
        // `cell_count` is reused as the running cursor.
        self.cell_count.copy_from_slice(&self.cell_start[..cells]);
        for i in 0..n {
            let c = self.particle_cell[i] as usize;
            let slot = self.cell_count[c];
            self.cell_count[c] += 1;
            self.sorted[slot as usize] = i as u32;
        }
        if self.track_blocks {
            self.mark_blocks();
        }
    }

    /// Calls `f(range)` for the slot ranges of the 27 cells around `p` (as 9 x-rows: the three
    /// cells of a row are contiguous in slot order). Slots refer to the sorted order.
    #[inline]
    pub fn for_each_candidate_range(&self, p: Vec3, f: impl FnMut(std::ops::Range<usize>)) {
        self.candidate_ranges(p)
            .as_slice()
            .iter()
            .cloned()
            .for_each(f);
    }

    /// The non-empty slot ranges of the 27 cells around `p`, in slot order (as 9 x-rows:
    /// the three cells of a row are contiguous in slot order).
    #[inline]
    pub fn candidate_ranges(&self, p: Vec3) -> CandidateRanges {
        self.candidate_ranges_from(p, 0)
    }

    /// [`Self::candidate_ranges`] clipped to the slots from `from` on (a half row's walk),
    /// the empty ones dropped.
    #[inline]
    pub fn candidate_ranges_from(&self, p: Vec3, from: usize) -> CandidateRanges {
        let (c, _) = self.cell_coord(p);
        let x0 = c.x.saturating_sub(1);
        let x1 = (c.x + 1).min(self.dims.x - 1);
        let y0 = c.y.saturating_sub(1);
        let y1 = (c.y + 1).min(self.dims.y - 1);
        let z0 = c.z.saturating_sub(1);
        let z1 = (c.z + 1).min(self.dims.z - 1);
        let mut out = CandidateRanges::default();
        if self.block_occupied.get(self.linear(c) as usize) == Some(&false) {
            return out;
        }
        for z in z0..=z1 {
            for y in y0..=y1 {
                let a = self.linear(UVec3::new(x0, y, z)) as usize;
                let b = self.linear(UVec3::new(x1, y, z)) as usize;
                out.push((self.cell_start[a] as usize).max(from)..self.cell_start[b + 1] as usize);
            }
        }
        out
    }

    /// Calls `f(j, x_i − x_j, |x_i − x_j|)` for every slot j within distance < `radius` of `p`,
    /// reading `sorted_positions` (positions already permuted into slot order). Includes the
    /// particle itself if it is in the set (distance 0).
    #[inline]
    pub fn for_each_neighbor(
        &self,
        p: Vec3,
        sorted_positions: &[Vec4],
        radius: f32,
        mut f: impl FnMut(usize, Vec3, f32),
    ) {
        let r2 = radius * radius;
        self.for_each_candidate_range(p, |range| {
            for j in range {
                let d = p - sorted_positions[j].truncate();
                let d2 = d.length_squared();
                if d2 < r2 {
                    f(j, d, d2.sqrt());
                }
            }
        });
    }
}

/// The candidates of one neighbour search: up to 9 slot ranges
/// ([`UniformGrid::candidate_ranges`]).
#[derive(Clone, Debug, Default)]
pub struct CandidateRanges {
    ranges: [std::ops::Range<usize>; 9],
    len: usize,
}

impl CandidateRanges {
    /// Appends `r` unless it is empty (at most 9 in all).
    #[inline]
    fn push(&mut self, r: std::ops::Range<usize>) {
        if r.start < r.end {
            self.ranges[self.len] = r;
            self.len += 1;
        }
    }

    #[inline]
    pub fn as_slice(&self) -> &[std::ops::Range<usize>] {
        &self.ranges[..self.len]
    }
}

/// Permute `src` into `dst` by the grid order: `dst[k] = src[sorted[k]]`.
pub fn permute<T: Copy + Send + Sync>(sorted: &[u32], src: &[T], dst: &mut [T]) {
    use rayon::prelude::*;
    dst.par_iter_mut()
        .zip(sorted.par_iter())
        .for_each(|(d, &s)| *d = src[s as usize]);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small deterministic PRNG (xorshift) so tests need no extra crate.
    struct Rng(u64);
    impl Rng {
        fn f(&mut self) -> f32 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 40) as f32 / (1u64 << 24) as f32
        }
    }

    fn brute(points: &[Vec4], p: Vec3, h: f32) -> Vec<u32> {
        let mut v: Vec<u32> = (0..points.len() as u32)
            .filter(|&j| (p - points[j as usize].truncate()).length_squared() < h * h)
            .collect();
        v.sort();
        v
    }

    fn check(points: &[Vec4], min: Vec3, max: Vec3, h: f32) -> u32 {
        check_with(points, min, max, h, false)
    }

    fn check_with(points: &[Vec4], min: Vec3, max: Vec3, h: f32, blocks: bool) -> u32 {
        let mut g = UniformGrid::new(min, max, h, points.len());
        if blocks {
            g.track_blocks();
        }
        g.build(points);
        let mut sorted_pos = vec![Vec4::ZERO; points.len()];
        permute(&g.sorted[..points.len()], points, &mut sorted_pos);
        // Each cell's slots hold exactly the particles of that cell.
        for c in 0..g.cell_count_total() {
            for k in g.cell_start[c]..g.cell_start[c + 1] {
                assert_eq!(g.particle_cell[g.sorted[k as usize] as usize], c as u32);
            }
        }
        // Sorted is a permutation.
        let mut seen = vec![false; points.len()];
        for &s in &g.sorted[..points.len()] {
            assert!(!seen[s as usize]);
            seen[s as usize] = true;
        }
        for p in points {
            let p = p.truncate();
            let mut got = Vec::new();
            g.for_each_neighbor(p, &sorted_pos, h, |j, d, r| {
                assert!((d.length() - r).abs() < 1e-6);
                got.push(g.sorted[j]);
            });
            got.sort();
            assert_eq!(got, brute(points, p, h), "at {p}");
        }
        g.clamped
    }

    #[test]
    fn matches_brute_force_random() {
        let mut rng = Rng(0x9E3779B97F4A7C15);
        let (min, max, h) = (Vec3::new(-0.3, 0.0, 0.1), Vec3::new(0.5, 0.4, 0.35), 0.07);
        let pts: Vec<Vec4> = (0..1500)
            .map(|_| {
                let u = Vec3::new(rng.f(), rng.f(), rng.f());
                (min + u * (max - min)).extend(0.0)
            })
            .collect();
        assert_eq!(check(&pts, min, max, h), 0);
    }

    #[test]
    fn a_walk_from_an_empty_block_returns_at_once_and_misses_no_neighbour() {
        // A sparse cloud: many cells, and blocks, hold none of its points.
        let (min, max, h) = (Vec3::ZERO, Vec3::new(1.0, 0.6, 0.5), 0.05);
        let mut rng = Rng(0x51F1_5EED);
        let mut pts: Vec<Vec4> = (0..60)
            .map(|_| Vec4::new(rng.f(), rng.f() * 0.6, rng.f() * 0.5, 0.0))
            .collect();
        // The same neighbours as brute force, from probes everywhere.
        assert_eq!(check_with(&pts, min, max, h, true), 0);
        let mut g = UniformGrid::new(min, max, h, pts.len());
        g.track_blocks();
        g.build(&pts);
        let mut empty = 0;
        for k in 0..2000 {
            let p = Vec3::new(rng.f(), rng.f() * 0.6, rng.f() * 0.5);
            let ranges = g.candidate_ranges(p);
            let near = pts.iter().any(|q| (p - q.truncate()).length() < h);
            if ranges.as_slice().is_empty() {
                empty += 1;
                assert!(!near, "probe {k} at {p} has a neighbour but no ranges");
            }
        }
        // Much of the box is more than a cell from every point.
        assert!(empty > 500, "{empty} empty walks");
        // A grid without the tracking walks all 27 cells.
        pts.truncate(1);
        let mut g = UniformGrid::new(min, max, h, 1);
        g.build(&pts);
        let far = Vec3::new(0.9, 0.5, 0.4);
        assert!(g.block_occupied.is_empty() && g.candidate_ranges(far).as_slice().is_empty());
    }

    #[test]
    fn faces_corners_and_outside() {
        let (min, max, h) = (Vec3::ZERO, Vec3::new(0.4, 0.3, 0.2), 0.1);
        let mut pts = Vec::new();
        // Exactly on cell faces (multiples of h), including the tank faces and the grid faces.
        for i in -1..=5 {
            for j in -1..=4 {
                for k in -1..=3 {
                    pts.push(Vec4::new(i as f32 * h, j as f32 * h, k as f32 * h, 0.0));
                }
            }
        }
        // Corner cells of the grid and just outside them; far outside; NaN-free extremes.
        let outside = [
            Vec3::new(-0.1, -0.1, -0.1),
            Vec3::new(-0.15, -0.12, -0.11),
            Vec3::new(0.55, 0.45, 0.35),
            Vec3::new(0.52, 0.41, 0.31),
            Vec3::new(5.0, -3.0, 0.1),
            Vec3::new(5.05, -3.0, 0.1),
            Vec3::new(-1e6, 1e6, 0.0),
        ];
        for p in outside {
            pts.push(p.extend(0.0));
        }
        let clamped = check(&pts, min, max, h);
        // Grid spans [-0.1, 0.5)×[-0.1, 0.4)×[-0.1, 0.3): the face lattice points at
        // i=5 (x=0.5), j=4 (y=0.4), k=3 (z=0.3) lie on the far grid face and are clamped too.
        let on_far_face = pts[..pts.len() - outside.len()]
            .iter()
            .filter(|p| p.x >= 0.5 - 1e-6 || p.y >= 0.4 - 1e-6 || p.z >= 0.3 - 1e-6)
            .count() as u32;
        // The 6 clearly-outside points are clamped; the -0.1 corner point is inside
        // (floor(0) = 0). Far-face points may round either way in f32.
        assert!(
            clamped >= 6 && clamped <= 6 + on_far_face,
            "clamped {clamped}"
        );
    }

    #[test]
    fn cell_coordinates_are_the_clamped_floor_of_the_position() {
        let g = UniformGrid::new(Vec3::ZERO, Vec3::new(0.4, 0.3, 0.2), 0.1, 1);
        let max = (g.dims - UVec3::ONE).as_vec3();
        let floor_rule = |p: Vec3| {
            let f = ((p - g.origin) * g.inv_cell_size).floor();
            let fin = Vec3::select(f.cmpeq(f), f, Vec3::ZERO);
            let c = fin.clamp(Vec3::ZERO, max);
            (c.as_uvec3(), c != f)
        };
        let mut rng = Rng(0x2545F4914F6CDD1D);
        let mut probes: Vec<Vec3> = (0..4000)
            .map(|_| Vec3::new(rng.f(), rng.f(), rng.f()) * 1.2 - Vec3::splat(0.4))
            .collect();
        // Cell faces, the grid's faces, a hair either side, far away, infinite and NaN.
        for k in -3..=8 {
            let x = g.origin.x + k as f32 * g.cell_size;
            for e in [0.0, 1e-6, -1e-6] {
                probes.push(Vec3::new(x + e, 0.05, 0.05));
                probes.push(Vec3::new(0.05, x + e, x - e));
            }
        }
        for v in [1e30, -1e30, f32::INFINITY, f32::NEG_INFINITY, f32::NAN] {
            probes.push(Vec3::new(v, 0.05, 0.05));
            probes.push(Vec3::new(0.05, 0.05, v));
        }
        for p in probes {
            assert_eq!(g.cell_coord(p), floor_rule(p), "at {p}");
        }
    }

    #[test]
    fn nan_position_is_clamped_not_out_of_bounds() {
        let mut g = UniformGrid::new(Vec3::ZERO, Vec3::ONE, 0.25, 2);
        g.build(&[
            Vec4::new(f32::NAN, 0.5, 0.5, 0.0),
            Vec4::new(0.5, 0.5, 0.5, 0.0),
        ]);
        assert_eq!(g.clamped, 1);
        assert_eq!(g.cell_start[g.cell_count_total()], 2);
    }
}
