//! Runtime choice of the instruction set for the sensor models' row loops. The loops are plain
//! Rust written so that the compiler vectorises them; [`widest`] runs one of them compiled for
//! AVX2 when the CPU has it (x86-64 only), and for the baseline instruction set otherwise, so
//! one portable binary gets 8-lane code where it can.
//!
//! Both builds compute the same bits: AVX2 adds wider registers and gathers, not different
//! arithmetic. FMA is deliberately not enabled (a fused multiply-add rounds once where the
//! baseline rounds twice), the loops use no reassociating reductions, and division and square
//! root are exactly rounded on both paths. A test renders every model both ways and compares
//! the outputs bit for bit. This module must never change what a loop computes.

#[cfg(target_arch = "x86_64")]
use std::sync::atomic::{AtomicBool, Ordering};

/// Set by tests to take the baseline path even on an AVX2 CPU.
#[cfg(target_arch = "x86_64")]
static FORCE_BASELINE: AtomicBool = AtomicBool::new(false);

/// Runs `f`, compiled for the widest vector instruction set this module knows and the CPU has.
/// `f` and everything it calls that is `#[inline(always)]` (or small enough to inline) are
/// compiled into that instance; keep the hot helpers of a row loop `#[inline(always)]`.
#[inline(always)]
#[allow(unsafe_code)] // calls the AVX2 instance behind a runtime check
pub(crate) fn widest<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        if has_avx2() {
            // SAFETY: the CPU supports AVX2 (checked just above), the only requirement of a
            // `target_feature(enable = "avx2")` function.
            return unsafe { with_avx2(f) };
        }
    }
    f()
}

/// Whether [`widest`] takes the AVX2 path.
#[inline(always)]
pub(crate) fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        !FORCE_BASELINE.load(Ordering::Relaxed) && std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn with_avx2<R>(f: impl FnOnce() -> R) -> R {
    f()
}

/// Runs `f` with [`widest`] forced to the baseline path (tests only; the flag is global, so
/// concurrent tests may also run baseline code meanwhile, which the bit-identity this module
/// promises makes harmless).
#[cfg(test)]
pub(crate) fn on_baseline<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        struct Reset;
        impl Drop for Reset {
            fn drop(&mut self) {
                FORCE_BASELINE.store(false, Ordering::Relaxed);
            }
        }
        FORCE_BASELINE.store(true, Ordering::Relaxed);
        let _reset = Reset;
        f()
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        f()
    }
}
