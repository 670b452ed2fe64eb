//! Runtime choice of the instruction set for the sensor models' row loops. The loops are plain
//! Rust written so that the compiler vectorises them; [`widest`] runs one of them compiled for
//! AVX2 when [`bico_dataset::simd::avx2`] allows it (x86-64 only), and for the baseline
//! instruction set otherwise, so one portable binary gets 8-lane code where it can. The
//! detection and the tests' force-baseline switch ([`bico_dataset::simd::on_baseline`]) live
//! in that shared helper; this module only holds the AVX2 instance of a row loop.
//!
//! Both builds compute the same bits: AVX2 adds wider registers and gathers, not different
//! arithmetic. FMA is deliberately not enabled (a fused multiply-add rounds once where the
//! baseline rounds twice), the loops use no reassociating reductions, and division and square
//! root are exactly rounded on both paths. A test renders every model both ways and compares
//! the outputs bit for bit. This module must never change what a loop computes.

/// Runs `f`, compiled for the widest vector instruction set this module knows and the CPU has.
/// `f` and everything it calls that is `#[inline(always)]` (or small enough to inline) are
/// compiled into that instance; keep the hot helpers of a row loop `#[inline(always)]`.
#[inline(always)]
#[allow(unsafe_code)] // calls the AVX2 instance behind a runtime check
pub(crate) fn widest<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        if bico_dataset::simd::avx2() {
            // SAFETY: `bico_dataset::simd::avx2()` returned true just above, so the CPU supports
            // AVX2, the only requirement of a `target_feature(enable = "avx2")` function.
            return unsafe { with_avx2(f) };
        }
    }
    f()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn with_avx2<R>(f: impl FnOnce() -> R) -> R {
    f()
}
