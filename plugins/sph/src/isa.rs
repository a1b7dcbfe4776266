//! The instruction sets the CPU loops may use beyond the target's baseline, detected at run
//! time: a binary built for plain x86_64 runs on any x86_64 CPU, and uses AVX where there is
//! AVX.
//!
//! Two ways to use it: the explicitly wide forms of `pairs.rs` (eight lanes at a time), and
//! [`Form::run`], which compiles a loop of ordinary code a second time for AVX. The second
//! changes only the encoding: the same SSE operations in VEX form, whose three operands need
//! none of the register copies of the two-operand SSE forms. Rust never contracts a product
//! and a sum into a fused multiply-add (and FMA is not enabled here anyway), so each
//! operation rounds as before and the results keep their bits.

/// Whether this CPU has AVX (the standard library caches the answer).
#[cfg(target_arch = "x86_64")]
#[inline]
pub(crate) fn has_avx() -> bool {
    std::arch::is_x86_feature_detected!("avx")
}

/// Which compilation of a loop [`Form::run`] runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Form {
    /// As the target's baseline compiles it.
    Baseline,
    /// Compiled for AVX (module docs); only where the CPU has it.
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    Avx,
}

impl Form {
    /// The best this CPU runs.
    #[inline]
    pub(crate) fn best() -> Self {
        #[cfg(target_arch = "x86_64")]
        if has_avx() {
            return Form::Avx;
        }
        Form::Baseline
    }

    /// Runs `f` in this form (`Avx` falls back to the baseline on a CPU without it). Only
    /// what inlines into the AVX twin takes its form: mark the closure `#[inline(always)]`
    /// (at the tests' opt-level 1 it is a jump to the baseline code otherwise) and give it
    /// the hot loop itself, a function `#[inline(always)]` too, not a call of one. The
    /// reference dam break's PBF executed 7 % fewer instructions with its sweeps' loops so.
    #[inline(always)]
    pub(crate) fn run<R>(self, f: impl FnOnce() -> R) -> R {
        #[cfg(target_arch = "x86_64")]
        if self == Form::Avx && has_avx() {
            // SAFETY: the CPU has AVX.
            return unsafe { in_avx(f) };
        }
        f()
    }
}

/// `f()` with AVX enabled: `f` inlines into it (its one caller), and takes its features.
///
/// # Safety
///
/// The CPU has AVX.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn in_avx<R>(f: impl FnOnce() -> R) -> R {
    f()
}
