//! The per-pair loops the neighbour rows spend their time in, a group of pairs at a time:
//! the distance test of the grid walk ([`within`]) and the cubic kernel of a chunk's rows
//! ([`pair_kernels`]). On x86_64 they take eight pairs at a time with AVX where the CPU has
//! it (detected at run time), four with SSE2 (part of the x86_64 baseline) for runs shorter
//! than eight and where it has not, and the scalar form for runs shorter than four and on
//! other targets. All forms do the same operations in the same order (no fused
//! multiply-add), and IEEE arithmetic rounds each the same at any width, so they give the
//! same bits (`the_wide_forms_equal_the_scalar_ones`,
//! `the_eight_wide_forms_equal_the_four_wide_ones`).
//!
//! Measure a change here by the instructions it executes (`bench/ab.sh --instructions`):
//! this machine's wall and user times wander by more than such a change moves them.
//!
//! Positions are `Vec4` (xyz, w ignored). Four of them load as the rows of a 4×4 matrix;
//! its transpose gives x, y and z of four pairs in three registers.

#[cfg(target_arch = "x86_64")]
use crate::isa::has_avx;
use crate::kernels::KernelConstants;
use glam::{Vec3, Vec4};

/// (∇W_ij, W_ij) of the cubic spline (Monaghan 1992) for d = x_i − x_j, r² = |d|²:
/// [`KernelConstants::cubic_pair`], whose operations the four-wide form repeats in order.
#[inline]
fn kernel(kc: &KernelConstants, d: Vec3, r2: f32) -> Vec4 {
    let (w, g) = kc.cubic_pair(d, r2.sqrt());
    g.extend(w)
}

/// `out[k]` = (∇W_ij, W_ij) for pair k: the particle at `xs[owner[k]]` with `set[index[k]]`.
/// One call takes all the rows of a chunk of particles (`xs` its particles, `owner` the row
/// of each pair), so that the wide forms run over its pairs end to end: a half row holds
/// ~16 pairs and a wall row often none or a few, and row by row the calls and each row's
/// overlapping last group cost a fifth of the kernels' instructions.
///
/// No bounds test: the neighbour rows' builder knows their bounds (`neighbours.rs`). Two
/// tests per pair, and what they kept the compiler from doing around them, were 5.8 % of a
/// PBF substep's instructions; one pass over each call's indices for its largest took a
/// tenth of the kernels' time.
///
/// # Safety
///
/// Every `owner[k]` is less than `xs.len()` and every `index[k]` less than `set.len()`.
pub(crate) unsafe fn pair_kernels(
    kc: &KernelConstants,
    xs: &[Vec4],
    owner: &[u8],
    set: &[Vec4],
    index: &[u32],
    out: &mut [Vec4],
) {
    assert_eq!(index.len(), out.len());
    assert_eq!(index.len(), owner.len());
    // SAFETY: SSE2 is part of the x86_64 baseline (module docs of `sse`), and the AVX form
    // runs only where the CPU has AVX; its pairs lie in their sets (this function's
    // contract).
    #[cfg(target_arch = "x86_64")]
    let done = unsafe {
        if has_avx() {
            avx::pair_kernels(kc, xs, owner, set, index, out)
        } else {
            sse::pair_kernels(kc, xs, owner, set, index, out)
        }
    };
    #[cfg(not(target_arch = "x86_64"))]
    let done = 0;
    for ((o, &j), &i) in out[done..]
        .iter_mut()
        .zip(&index[done..])
        .zip(&owner[done..])
    {
        let d = xs[i as usize].truncate() - set[j as usize].truncate();
        *o = kernel(kc, d, d.length_squared());
    }
}

/// A particle set's positions as three columns (x, y, z), for the grid walk's distance
/// test: four consecutive candidates load as one register per axis. Kept between substeps,
/// so refilling it allocates nothing once the set has stopped growing.
#[derive(Default)]
pub(crate) struct Columns {
    x: Vec<f32>,
    y: Vec<f32>,
    z: Vec<f32>,
}

impl Columns {
    pub(crate) fn fill(&mut self, set: &[Vec4]) {
        for c in [&mut self.x, &mut self.y, &mut self.z] {
            c.clear();
        }
        self.x.extend(set.iter().map(|p| p.x));
        self.y.extend(set.iter().map(|p| p.y));
        self.z.extend(set.iter().map(|p| p.z));
    }

    pub(crate) fn bytes(&self) -> usize {
        (self.x.capacity() + self.y.capacity() + self.z.capacity()) * 4
    }

    /// The positions the columns hold.
    pub(crate) fn len(&self) -> usize {
        self.x.len()
    }

    #[inline]
    fn at(&self, s: usize) -> Vec3 {
        Vec3::new(self.x[s], self.y[s], self.z[s])
    }
}

/// Appends to `out`, in order, the slots s of `ranges` (in order) with |p − set[s]|² < `r2`.
/// One call for all the ranges of a neighbour search: its dispatch and its reservation are
/// per particle, not per range.
pub(crate) fn within(
    p: Vec3,
    set: &Columns,
    ranges: &[std::ops::Range<usize>],
    r2: f32,
    out: &mut Vec<u32>,
) {
    #[cfg(target_arch = "x86_64")]
    if has_avx() {
        // SAFETY: the CPU has AVX.
        unsafe { avx::within(p, set, ranges, r2, out) };
        return;
    }
    for range in ranges {
        // SAFETY: SSE2 is part of the x86_64 baseline (module docs of `sse`).
        #[cfg(target_arch = "x86_64")]
        let done = unsafe { sse::within(p, set, range.clone(), r2, out) };
        #[cfg(not(target_arch = "x86_64"))]
        let done = 0;
        for s in range.start + done..range.end {
            if (p - set.at(s)).length_squared() < r2 {
                out.push(s as u32);
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod sse {
    //! Every function here is `#[target_feature(enable = "sse2")]`, so the intrinsics are
    //! safe to call inside; SSE2 is part of the x86_64 baseline, so calling the two entry
    //! points is sound on every x86_64 target.
    use super::*;
    use std::arch::x86_64::*;

    /// For a 4-bit mask of hits, the lanes that hit, in order (then padding): four u32, so
    /// that a group's hits are one vector add and one store.
    pub(super) const LANES: [[u32; 4]; 16] = {
        let mut t = [[0u32; 4]; 16];
        let mut m = 0;
        while m < 16 {
            let mut n = 0;
            let mut lane = 0;
            while lane < 4 {
                if m & (1 << lane) != 0 {
                    t[m][n] = lane as u32;
                    n += 1;
                }
                lane += 1;
            }
            m += 1;
        }
        t
    };

    /// The number of hits of each 4-bit mask.
    pub(super) const HITS: [u8; 16] = [0, 1, 1, 2, 1, 2, 2, 3, 1, 2, 2, 3, 2, 3, 3, 4];

    /// The 4×4 transpose of rows a, b, c, d (Intel's `_MM_TRANSPOSE4_PS`).
    #[inline]
    #[target_feature(enable = "sse2")]
    fn transpose(a: __m128, b: __m128, c: __m128, d: __m128) -> [__m128; 4] {
        let t0 = _mm_unpacklo_ps(a, b);
        let t1 = _mm_unpacklo_ps(c, d);
        let t2 = _mm_unpackhi_ps(a, b);
        let t3 = _mm_unpackhi_ps(c, d);
        [
            _mm_movelh_ps(t0, t1),
            _mm_movehl_ps(t1, t0),
            _mm_movelh_ps(t2, t3),
            _mm_movehl_ps(t3, t2),
        ]
    }

    #[inline]
    #[target_feature(enable = "sse2")]
    fn select(mask: __m128, a: __m128, b: __m128) -> __m128 {
        _mm_or_ps(_mm_and_ps(mask, a), _mm_andnot_ps(mask, b))
    }

    /// d = xi − x_j of four pairs as x, y, z registers, and r².
    #[inline]
    #[target_feature(enable = "sse2")]
    fn differences(xi: [__m128; 3], x: [Vec4; 4]) -> ([__m128; 3], __m128) {
        let [px, py, pz, _] = transpose(x[0].into(), x[1].into(), x[2].into(), x[3].into());
        let dx = _mm_sub_ps(xi[0], px);
        let dy = _mm_sub_ps(xi[1], py);
        let dz = _mm_sub_ps(xi[2], pz);
        let r2 = _mm_add_ps(
            _mm_add_ps(_mm_mul_ps(dx, dx), _mm_mul_ps(dy, dy)),
            _mm_mul_ps(dz, dz),
        );
        ([dx, dy, dz], r2)
    }

    #[inline]
    #[target_feature(enable = "sse2")]
    fn splat3(v: Vec3) -> [__m128; 3] {
        [_mm_set1_ps(v.x), _mm_set1_ps(v.y), _mm_set1_ps(v.z)]
    }

    /// (∇W_ij, W_ij) of four pairs, the particles at `xi` with those at `x`.
    #[inline]
    #[target_feature(enable = "sse2")]
    fn kernels4(kc: &KernelConstants, xi: [Vec4; 4], x: [Vec4; 4]) -> [__m128; 4] {
        let one = _mm_set1_ps(1.0);
        let two = _mm_set1_ps(2.0);
        let six = _mm_set1_ps(6.0);
        let inv_h = _mm_set1_ps(kc.inv_h);
        let zero = _mm_setzero_ps();
        let [ix, iy, iz, _] = transpose(xi[0].into(), xi[1].into(), xi[2].into(), xi[3].into());
        let ([dx, dy, dz], r2) = differences([ix, iy, iz], x);
        let r = _mm_sqrt_ps(r2);
        let q = _mm_mul_ps(r, inv_h);
        let f = _mm_max_ps(_mm_sub_ps(one, q), zero);
        let q2 = _mm_mul_ps(q, q);
        let inner = _mm_cmple_ps(q, _mm_set1_ps(0.5));
        let six_q2 = _mm_mul_ps(six, q2);
        let w_in = _mm_add_ps(_mm_sub_ps(_mm_mul_ps(six_q2, q), six_q2), one);
        let w_out = _mm_mul_ps(_mm_mul_ps(_mm_mul_ps(two, f), f), f);
        let g_in = _mm_mul_ps(
            _mm_mul_ps(_mm_sub_ps(_mm_mul_ps(_mm_set1_ps(3.0), q), two), inv_h),
            inv_h,
        );
        let neg_f = _mm_xor_ps(f, _mm_set1_ps(-0.0));
        let g_out = _mm_div_ps(
            _mm_mul_ps(_mm_mul_ps(neg_f, f), inv_h),
            _mm_max_ps(r, _mm_set1_ps(f32::MIN_POSITIVE)),
        );
        let g = _mm_mul_ps(_mm_set1_ps(kc.cubic_l), select(inner, g_in, g_out));
        let w = _mm_mul_ps(_mm_set1_ps(kc.cubic_k), select(inner, w_in, w_out));
        transpose(_mm_mul_ps(dx, g), _mm_mul_ps(dy, g), _mm_mul_ps(dz, g), w)
    }

    /// The four-wide [`super::pair_kernels`]; returns how many pairs it did (all of them
    /// from four on). A length that is not a multiple of four ends with the group of the
    /// last four pairs, which overlaps the one before and writes the same values again;
    /// under four pairs are left to the scalar form.
    #[target_feature(enable = "sse2")]
    pub(super) fn pair_kernels(
        kc: &KernelConstants,
        xs: &[Vec4],
        owner: &[u8],
        set: &[Vec4],
        index: &[u32],
        out: &mut [Vec4],
    ) -> usize {
        let n = index.len();
        if n < 4 {
            return 0;
        }
        let put = |os: &mut [Vec4; 4], is: &[u8; 4], js: &[u32; 4]| {
            let v = kernels4(kc, is.map(|i| xs[i as usize]), js.map(|j| set[j as usize]));
            for (o, r) in os.iter_mut().zip(v) {
                *o = Vec4::from(r);
            }
        };
        // The whole groups, by chunks of four: no bounds test per pair of the three arrays.
        let (groups, _) = index.as_chunks::<4>();
        let (owners, _) = owner.as_chunks::<4>();
        let (outs, _) = out.as_chunks_mut::<4>();
        for ((js, is), os) in groups.iter().zip(owners).zip(outs) {
            put(os, is, js);
        }
        if !n.is_multiple_of(4) {
            let (js, is) = (index.last_chunk::<4>(), owner.last_chunk::<4>());
            put(
                out.last_chunk_mut::<4>().expect("n ≥ 4"),
                is.expect("n ≥ 4"),
                js.expect("n ≥ 4"),
            );
        }
        n
    }

    /// The four-wide [`super::within`] over the candidates in `range`; returns how many it
    /// tested (all, unless a short range lies at the very start of `set`). A range whose
    /// length is not a multiple of four ends with the group of its last four slots, the
    /// lanes tested before masked out.
    #[target_feature(enable = "sse2")]
    pub(super) fn within(
        p: Vec3,
        set: &Columns,
        range: std::ops::Range<usize>,
        r2: f32,
        out: &mut Vec<u32>,
    ) -> usize {
        let [px, py, pz] = splat3(p);
        let lim = _mm_set1_ps(r2);
        let (start, end) = (range.start, range.end);
        let (xs, ys, zs) = (&set.x[..end], &set.y[..end], &set.z[..end]);
        let load = |c: &[f32], s: usize| {
            let c: &[f32; 4] = c[s..s + 4].try_into().expect("four lanes");
            // SAFETY: `c` is four f32 in bounds; `_mm_loadu_ps` needs no alignment.
            unsafe { _mm_loadu_ps(c.as_ptr()) }
        };
        let test = |s: usize| {
            let dx = _mm_sub_ps(px, load(xs, s));
            let dy = _mm_sub_ps(py, load(ys, s));
            let dz = _mm_sub_ps(pz, load(zs, s));
            let d2 = _mm_add_ps(
                _mm_add_ps(_mm_mul_ps(dx, dx), _mm_mul_ps(dy, dy)),
                _mm_mul_ps(dz, dz),
            );
            _mm_movemask_ps(_mm_cmplt_ps(d2, lim)) as usize & 15
        };
        // Compaction without a branch per hit: all four lanes are written, in the order of
        // the hits (`LANES`), and the count advances by the number of hits. They are written
        // straight into `out`'s spare capacity, reserved for every candidate and a group's
        // four lanes more.
        out.reserve(end - start + 4);
        let dst = out.spare_capacity_mut().as_mut_ptr();
        let mut n = 0;
        let emit = |n: &mut usize, base: usize, m: usize| {
            // SAFETY: `LANES[m]` is four u32, an unaligned load's 16 bytes; n ≤ the
            // candidates tested before this group, so the four u32 stored at n lie within
            // the end − start + 4 elements reserved (`_mm_storeu_si128` needs no alignment).
            unsafe {
                let lanes = _mm_loadu_si128(LANES[m].as_ptr().cast());
                let slots = _mm_add_epi32(_mm_set1_epi32(base as i32), lanes);
                _mm_storeu_si128(dst.add(*n).cast(), slots);
            }
            *n += HITS[m] as usize;
        };
        let mut s = start;
        while s + 4 <= end {
            emit(&mut n, s, test(s));
            s += 4;
        }
        let mut tested = s - start;
        if s < end && end >= 4 {
            // Lanes t < 4 − rem were tested above (or lie before the range).
            let rem = end - s;
            let m = test(end - 4) & (0xF << (4 - rem)) & 0xF;
            emit(&mut n, end - 4, m);
            tested = end - start;
        }
        // SAFETY: `emit` wrote the first n (≤ the candidates tested) spare elements.
        unsafe { out.set_len(out.len() + n) };
        tested
    }
}

#[cfg(target_arch = "x86_64")]
mod avx {
    //! The eight-wide forms: every function here is `#[target_feature(enable = "avx")]`, so
    //! the intrinsics are safe to call inside; callers check [`crate::isa::has_avx`] first.
    //! Each 256-bit register holds two groups of four pairs, one per 128-bit half, and every
    //! step of [`super::sse`] runs on both halves at once (AVX's shuffles act within each
    //! half), so a pair's value comes out of the same operations in the same order.
    use super::*;
    use std::arch::x86_64::*;

    /// The 4×4 transposes of rows a, b, c, d within each 128-bit half.
    #[inline]
    #[target_feature(enable = "avx")]
    fn transpose(a: __m256, b: __m256, c: __m256, d: __m256) -> [__m256; 4] {
        let t0 = _mm256_unpacklo_ps(a, b);
        let t1 = _mm256_unpacklo_ps(c, d);
        let t2 = _mm256_unpackhi_ps(a, b);
        let t3 = _mm256_unpackhi_ps(c, d);
        // `_mm_movelh_ps(t0, t1)` and `_mm_movehl_ps(t1, t0)` of each half.
        [
            _mm256_shuffle_ps::<0x44>(t0, t1),
            _mm256_shuffle_ps::<0xEE>(t0, t1),
            _mm256_shuffle_ps::<0x44>(t2, t3),
            _mm256_shuffle_ps::<0xEE>(t2, t3),
        ]
    }

    #[inline]
    #[target_feature(enable = "avx")]
    fn select(mask: __m256, a: __m256, b: __m256) -> __m256 {
        _mm256_or_ps(_mm256_and_ps(mask, a), _mm256_andnot_ps(mask, b))
    }

    /// Pairs k and k + 4 of `x` in the low and high half of one register.
    #[inline]
    #[target_feature(enable = "avx")]
    fn halves(x: &[Vec4; 8], k: usize) -> __m256 {
        _mm256_set_m128(x[k + 4].into(), x[k].into())
    }

    #[inline]
    #[target_feature(enable = "avx")]
    fn splat3(v: Vec3) -> [__m256; 3] {
        [
            _mm256_set1_ps(v.x),
            _mm256_set1_ps(v.y),
            _mm256_set1_ps(v.z),
        ]
    }

    /// (∇W_ij, W_ij) of eight pairs, the particles at `xi` with those at `x`: the steps of
    /// `sse::kernels4`. Register k holds pair k in its low half and pair k + 4 in its high
    /// half.
    #[inline]
    #[target_feature(enable = "avx")]
    fn kernels8(kc: &KernelConstants, xi: [Vec4; 8], x: [Vec4; 8]) -> [__m256; 4] {
        let one = _mm256_set1_ps(1.0);
        let two = _mm256_set1_ps(2.0);
        let six = _mm256_set1_ps(6.0);
        let inv_h = _mm256_set1_ps(kc.inv_h);
        let zero = _mm256_setzero_ps();
        let [ix, iy, iz, _] = transpose(
            halves(&xi, 0),
            halves(&xi, 1),
            halves(&xi, 2),
            halves(&xi, 3),
        );
        let [px, py, pz, _] = transpose(halves(&x, 0), halves(&x, 1), halves(&x, 2), halves(&x, 3));
        let dx = _mm256_sub_ps(ix, px);
        let dy = _mm256_sub_ps(iy, py);
        let dz = _mm256_sub_ps(iz, pz);
        let r2 = _mm256_add_ps(
            _mm256_add_ps(_mm256_mul_ps(dx, dx), _mm256_mul_ps(dy, dy)),
            _mm256_mul_ps(dz, dz),
        );
        let r = _mm256_sqrt_ps(r2);
        let q = _mm256_mul_ps(r, inv_h);
        let f = _mm256_max_ps(_mm256_sub_ps(one, q), zero);
        let q2 = _mm256_mul_ps(q, q);
        let inner = _mm256_cmp_ps::<_CMP_LE_OS>(q, _mm256_set1_ps(0.5));
        let six_q2 = _mm256_mul_ps(six, q2);
        let w_in = _mm256_add_ps(_mm256_sub_ps(_mm256_mul_ps(six_q2, q), six_q2), one);
        let w_out = _mm256_mul_ps(_mm256_mul_ps(_mm256_mul_ps(two, f), f), f);
        let g_in = _mm256_mul_ps(
            _mm256_mul_ps(
                _mm256_sub_ps(_mm256_mul_ps(_mm256_set1_ps(3.0), q), two),
                inv_h,
            ),
            inv_h,
        );
        let neg_f = _mm256_xor_ps(f, _mm256_set1_ps(-0.0));
        let g_out = _mm256_div_ps(
            _mm256_mul_ps(_mm256_mul_ps(neg_f, f), inv_h),
            _mm256_max_ps(r, _mm256_set1_ps(f32::MIN_POSITIVE)),
        );
        let g = _mm256_mul_ps(_mm256_set1_ps(kc.cubic_l), select(inner, g_in, g_out));
        let w = _mm256_mul_ps(_mm256_set1_ps(kc.cubic_k), select(inner, w_in, w_out));
        transpose(
            _mm256_mul_ps(dx, g),
            _mm256_mul_ps(dy, g),
            _mm256_mul_ps(dz, g),
            w,
        )
    }

    /// The eight-wide [`super::pair_kernels`]; returns how many pairs it did. From eight
    /// pairs on, all: a length that is not a multiple of eight ends with the group of the
    /// last eight, which overlaps the one before and writes the same values again; fewer go
    /// to `sse::pair_kernels`.
    ///
    /// # Safety
    ///
    /// The CPU has AVX, and every `owner[k]` is less than `xs.len()` and every `index[k]`
    /// less than `set.len()`.
    #[target_feature(enable = "avx")]
    pub(super) unsafe fn pair_kernels(
        kc: &KernelConstants,
        xs: &[Vec4],
        owner: &[u8],
        set: &[Vec4],
        index: &[u32],
        out: &mut [Vec4],
    ) -> usize {
        let n = index.len();
        if n < 8 {
            // AVX implies SSE2, so the four-wide form is safe to call here.
            return sse::pair_kernels(kc, xs, owner, set, index, out);
        }
        let put = |os: &mut [Vec4; 8], is: &[u8; 8], js: &[u32; 8]| {
            // SAFETY: every owner is less than xs.len() and every index less than
            // set.len() (this function's contract).
            let (xi, xj) = unsafe {
                (
                    is.map(|i| *xs.get_unchecked(i as usize)),
                    js.map(|j| *set.get_unchecked(j as usize)),
                )
            };
            let v = kernels8(kc, xi, xj);
            for (k, r) in v.into_iter().enumerate() {
                os[k] = Vec4::from(_mm256_castps256_ps128(r));
                os[k + 4] = Vec4::from(_mm256_extractf128_ps::<1>(r));
            }
        };
        let (groups, _) = index.as_chunks::<8>();
        let (owners, _) = owner.as_chunks::<8>();
        let (outs, _) = out.as_chunks_mut::<8>();
        for ((js, is), os) in groups.iter().zip(owners).zip(outs) {
            put(os, is, js);
        }
        if !n.is_multiple_of(8) {
            let (js, is) = (index.last_chunk::<8>(), owner.last_chunk::<8>());
            put(
                out.last_chunk_mut::<8>().expect("n ≥ 8"),
                is.expect("n ≥ 8"),
                js.expect("n ≥ 8"),
            );
        }
        n
    }

    /// The eight-wide [`super::within`] over all of `ranges`. A range whose length is not a
    /// multiple of eight ends with the group of its last eight slots, the lanes before the
    /// range or tested before masked out; a range within the set's first eight slots is
    /// tested one slot at a time.
    #[target_feature(enable = "avx")]
    pub(super) fn within(
        p: Vec3,
        set: &Columns,
        ranges: &[std::ops::Range<usize>],
        r2: f32,
        out: &mut Vec<u32>,
    ) {
        let [px, py, pz] = splat3(p);
        let lim = _mm256_set1_ps(r2);
        let (xs, ys, zs) = (&set.x[..], &set.y[..], &set.z[..]);
        // Every range lies in the columns: tested once per call, not for every eight
        // candidates of each column.
        let len = xs.len();
        assert!(
            ys.len() == len
                && zs.len() == len
                && ranges.iter().all(|r| r.start <= r.end && r.end <= len),
            "candidate ranges {ranges:?} outside the {len} positions"
        );
        let load = |c: &[f32], s: usize| {
            // SAFETY: the loads below read c[s..s + 8] with s + 8 ≤ the end of a range ≤
            // `len` = c.len() (asserted above); `_mm256_loadu_ps` needs no alignment.
            unsafe { _mm256_loadu_ps(c.as_ptr().add(s)) }
        };
        let test = |s: usize| {
            let dx = _mm256_sub_ps(px, load(xs, s));
            let dy = _mm256_sub_ps(py, load(ys, s));
            let dz = _mm256_sub_ps(pz, load(zs, s));
            let d2 = _mm256_add_ps(
                _mm256_add_ps(_mm256_mul_ps(dx, dx), _mm256_mul_ps(dy, dy)),
                _mm256_mul_ps(dz, dz),
            );
            _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LT_OS>(d2, lim)) as usize & 0xFF
        };
        // Each half's hits compacted as in `sse::within`, into the spare capacity reserved
        // for every candidate and four lanes more.
        let total: usize = ranges.iter().map(|r| r.len()).sum();
        out.reserve(total + 4);
        let dst = out.spare_capacity_mut().as_mut_ptr();
        let mut n = 0;
        let emit = |n: &mut usize, base: usize, m: usize| {
            for (half, m) in [m & 15, m >> 4].into_iter().enumerate() {
                // SAFETY: as in `sse::within`: n ≤ the candidates tested before this half,
                // so its four u32 lie within the total + 4 reserved.
                unsafe {
                    let lanes = _mm_loadu_si128(sse::LANES[m].as_ptr().cast());
                    let slots = _mm_add_epi32(_mm_set1_epi32((base + 4 * half) as i32), lanes);
                    _mm_storeu_si128(dst.add(*n).cast(), slots);
                }
                *n += sse::HITS[m] as usize;
            }
        };
        for range in ranges {
            let (start, end) = (range.start, range.end);
            if end < 8 {
                for s in start..end {
                    if (p - set.at(s)).length_squared() < r2 {
                        // SAFETY: n < the candidates tested so far ≤ total reserved.
                        unsafe { dst.add(n).write(std::mem::MaybeUninit::new(s as u32)) };
                        n += 1;
                    }
                }
                continue;
            }
            let mut s = start;
            while s + 8 <= end {
                emit(&mut n, s, test(s));
                s += 8;
            }
            if s < end {
                // Lanes t < 8 − rem lie before s: tested above, or before the range.
                let rem = end - s;
                emit(&mut n, end - 8, test(end - 8) & (0xFF << (8 - rem)) & 0xFF);
            }
        }
        // SAFETY: the loop wrote the first n (≤ the candidates tested) spare elements.
        unsafe { out.set_len(out.len() + n) };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn points(n: usize, seed: u64, scale: f32) -> Vec<Vec4> {
        let mut s = seed;
        let mut f = move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 40) as f32 / (1u64 << 24) as f32
        };
        (0..n)
            .map(|_| Vec4::new(f() * scale, f() * scale, f() * scale, f()))
            .collect()
    }

    #[test]
    fn the_wide_forms_equal_the_scalar_ones() {
        let kc = KernelConstants::new(0.05);
        let mut set = points(203, 7, 0.12);
        let mut cols = Columns::default();
        cols.fill(&set);
        let xi = Vec3::new(0.06, 0.05, 0.07);
        // Ranges of every length mod 4, short ones, and ones at both ends of the set.
        for range in [
            3..200,
            0..203,
            0..2,
            0..3,
            1..4,
            5..6,
            199..203,
            201..203,
            10..10,
            17..42,
        ] {
            let mut found = vec![7];
            within(xi, &cols, std::slice::from_ref(&range), kc.h2, &mut found);
            let expect: Vec<u32> = std::iter::once(7)
                .chain(range.clone().map(|s| s as u32))
                .skip(1)
                .filter(|&s| (xi - set[s as usize].truncate()).length_squared() < kc.h2)
                .collect();
            assert_eq!(&found[1..], &expect[..], "{range:?}");
            assert_eq!(found[0], 7, "appends");
        }
        // Several ranges in one call: their hits in order, as one call per range gives.
        let several = [0..3, 5..6, 17..42, 60..61, 100..203];
        let mut found = Vec::new();
        within(xi, &cols, &several, kc.h2, &mut found);
        let mut one_by_one = Vec::new();
        for r in &several {
            within(xi, &cols, std::slice::from_ref(r), kc.h2, &mut one_by_one);
        }
        assert_eq!(found, one_by_one);
        let mut found = Vec::new();
        within(
            xi,
            &cols,
            std::slice::from_ref(&(0..203)),
            kc.h2,
            &mut found,
        );
        assert!(
            found.len() > 12,
            "the test needs neighbours: {}",
            found.len()
        );
        // The particle itself (r = 0) is among the pairs.
        set.push(xi.extend(0.0));
        found.insert(5, set.len() as u32 - 1);
        // Three rows' pairs end to end, as a chunk holds them: the rows of xi and of two
        // particles near it, each pair with its own first particle.
        let xs = [xi.extend(0.0), set[0], set[1]];
        let index: Vec<u32> = found.iter().chain(&found[..9]).copied().collect();
        let owner: Vec<u8> = (0..index.len())
            .map(|k| {
                if k < found.len() {
                    0
                } else {
                    1 + (k % 2) as u8
                }
            })
            .collect();
        for len in (0..=17).chain([found.len(), index.len()]) {
            let mut out = vec![Vec4::NAN; len];
            // SAFETY: the owners are 0–2 of three particles, the indices found in `set`.
            unsafe { pair_kernels(&kc, &xs, &owner[..len], &set, &index[..len], &mut out) };
            for ((o, &j), &i) in out.iter().zip(&index).zip(&owner) {
                let d = xs[i as usize].truncate() - set[j as usize].truncate();
                assert_eq!(
                    *o,
                    kernel(&kc, d, d.length_squared()),
                    "pair of {i} with {j} among {len}"
                );
            }
        }
        let mut out = vec![Vec4::NAN; 6];
        // SAFETY: as above.
        unsafe { pair_kernels(&kc, &xs, &owner[..6], &set, &found[..6], &mut out) };
        assert_eq!(out[5], Vec4::new(0.0, 0.0, 0.0, kc.cubic_k));
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn the_eight_wide_forms_equal_the_four_wide_ones() {
        if !has_avx() {
            eprintln!("this CPU has no AVX: nothing to compare");
            return;
        }
        let kc = KernelConstants::new(0.05);
        let set = points(300, 11, 0.1);
        let mut cols = Columns::default();
        cols.fill(&set);
        let xi = Vec3::new(0.05, 0.05, 0.05);
        // Every length mod 8 near both ends of the set, and long ones; one at a time, and
        // all in one call.
        let ranges: Vec<_> = (0..20)
            .flat_map(|len| [0..len, 3..3 + len, 300 - len..300])
            .chain([0..300, 5..290])
            .collect();
        // The four-wide form and the scalar rest, as `within` runs without AVX.
        let four_wide = |ranges: &[std::ops::Range<usize>], out: &mut Vec<u32>| {
            for r in ranges {
                // SAFETY: SSE2 is the x86_64 baseline.
                let done = unsafe { sse::within(xi, &cols, r.clone(), kc.h2, out) };
                for s in r.start + done..r.end {
                    if (xi - cols.at(s)).length_squared() < kc.h2 {
                        out.push(s as u32);
                    }
                }
            }
        };
        let mut n_hits = 0;
        for range in &ranges {
            let (mut a, mut b) = (vec![1], vec![1]);
            // SAFETY: the CPU has AVX (checked above).
            unsafe { avx::within(xi, &cols, std::slice::from_ref(range), kc.h2, &mut a) };
            four_wide(std::slice::from_ref(range), &mut b);
            assert_eq!(a, b, "{range:?}");
            n_hits = n_hits.max(a.len() - 1);
        }
        let (mut a, mut b) = (Vec::new(), Vec::new());
        // SAFETY: as above.
        unsafe { avx::within(xi, &cols, &ranges, kc.h2, &mut a) };
        four_wide(&ranges, &mut b);
        assert_eq!(a, b, "all ranges in one call");
        assert!(n_hits > 20, "the test needs neighbours: {n_hits}");
        let index: Vec<u32> = (0..300).rev().step_by(3).collect();
        // Pairs of four particles, the first particle changing within groups of eight.
        let xs = [xi.extend(0.0), set[10], set[20], set[30]];
        let owner: Vec<u8> = (0..index.len()).map(|k| (k * 7 % 11 % 4) as u8).collect();
        for len in (0..=33).chain([index.len()]) {
            let (index, owner) = (&index[..len], &owner[..len]);
            // Each form and the scalar rest after it, as `pair_kernels` runs them.
            let run = |wide: &dyn Fn(&mut [Vec4]) -> usize| {
                let mut out = vec![Vec4::NAN; len];
                let done = wide(&mut out);
                for k in done..len {
                    let d = xs[owner[k] as usize].truncate() - set[index[k] as usize].truncate();
                    out[k] = kernel(&kc, d, d.length_squared());
                }
                (done, out)
            };
            // SAFETY: the CPU has AVX (checked above); SSE2 is the x86_64 baseline.
            let (done8, a) =
                run(&|out| unsafe { avx::pair_kernels(&kc, &xs, owner, &set, index, out) });
            let (done4, b) =
                run(&|out| unsafe { sse::pair_kernels(&kc, &xs, owner, &set, index, out) });
            assert_eq!(done8, if len < 4 { 0 } else { len }, "a run of {len}");
            assert_eq!(done4, done8, "a run of {len}");
            // Bits, so that NaN (none expected) or −0 differences count too.
            let bits = |v: &[Vec4]| -> Vec<[u32; 4]> {
                v.iter().map(|o| o.to_array().map(f32::to_bits)).collect()
            };
            assert_eq!(bits(&a), bits(&b), "a run of {len}");
            assert!(
                a.iter().any(|o| o.w > 0.0) || len < 8,
                "a run of {len} has pairs in the support"
            );
        }
    }

    /// The unchecked loads of the wide distance test rest on its bounds test per call: a
    /// range outside the columns is refused, never read.
    #[test]
    fn a_range_outside_the_columns_is_refused() {
        let mut cols = Columns::default();
        cols.fill(&points(40, 5, 0.1));
        let p = Vec3::splat(0.05);
        let walk = |ranges: &[std::ops::Range<usize>]| {
            std::panic::catch_unwind(|| within(p, &cols, ranges, 0.01, &mut Vec::new())).is_err()
        };
        assert!(!walk(&[0..40, 8..16]));
        assert!(walk(&[0..40, 30..41]), "a range past the end");
    }
}
