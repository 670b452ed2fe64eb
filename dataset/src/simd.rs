//! Runtime choice of the instruction set, shared by every crate of bico that ships an AVX2
//! build of a hot loop (the generator's sensor row loops, the estimator's solver kernel).
//!
//! [`avx2`] says whether a caller may take its AVX2 path: the CPU has AVX2 (x86-64 only,
//! detected once per process and cached) and no [`on_baseline`] call is in progress. A caller
//! checks it and then calls its own `#[target_feature(enable = "avx2")]` function in an
//! `unsafe` block whose SAFETY comment relies on that check; this module itself has no unsafe
//! code and never runs a kernel.
//!
//! Callers promise that both paths compute the same bits; [`on_baseline`] lets their tests run
//! the baseline path on an AVX2 CPU and compare. This module must never change which path a
//! run takes except through [`on_baseline`].

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::OnceLock;

/// How many [`on_baseline`] calls are in progress, process-wide; [`avx2`] is false while it
/// is not 0.
static FORCED_BASELINE: AtomicUsize = AtomicUsize::new(0);

/// Whether the CPU supports AVX2, detected on the first call and cached (always false off
/// x86-64). Unlike [`avx2`], this ignores [`on_baseline`]: tests use it to decide whether
/// there are two paths to compare.
#[inline]
pub fn cpu_has_avx2() -> bool {
    static DETECTED: OnceLock<bool> = OnceLock::new();
    *DETECTED.get_or_init(detect_avx2)
}

#[cfg(target_arch = "x86_64")]
fn detect_avx2() -> bool {
    std::arch::is_x86_feature_detected!("avx2")
}

#[cfg(not(target_arch = "x86_64"))]
fn detect_avx2() -> bool {
    false
}

/// Whether to take the AVX2 path now: the CPU supports AVX2 ([`cpu_has_avx2`]) and no
/// [`on_baseline`] call is in progress. When it returns true, calling a
/// `#[target_feature(enable = "avx2")]` function is sound.
#[inline]
pub fn avx2() -> bool {
    FORCED_BASELINE.load(Ordering::Relaxed) == 0 && cpu_has_avx2()
}

/// Runs `f` with [`avx2`] returning false, so that every caller of [`avx2`] takes its
/// baseline path meanwhile; for tests that compare the AVX2 and baseline paths bit for bit.
/// The switch is process-wide: code on other threads (a concurrent test, rayon workers) also
/// takes the baseline path until `f` returns, which the callers' promise of bit-identical
/// paths makes harmless. Calls may nest and overlap; the switch stays on until the last one
/// returns (or unwinds).
pub fn on_baseline<R>(f: impl FnOnce() -> R) -> R {
    struct Release;
    impl Drop for Release {
        fn drop(&mut self) {
            FORCED_BASELINE.fetch_sub(1, Ordering::Relaxed);
        }
    }
    FORCED_BASELINE.fetch_add(1, Ordering::Relaxed);
    let _release = Release;
    f()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn on_baseline_turns_avx2_off_until_the_last_call_returns() {
        let cpu = cpu_has_avx2();
        assert_eq!(cpu, cpu_has_avx2(), "the cached answer is stable");
        on_baseline(|| {
            assert!(!avx2());
            on_baseline(|| assert!(!avx2()));
            assert!(!avx2(), "the inner call must not end the outer one");
            assert_eq!(cpu_has_avx2(), cpu, "the CPU's answer ignores the switch");
        });
        let unwound = std::panic::catch_unwind(|| on_baseline(|| panic!("inside")));
        assert!(unwound.is_err());
        assert_eq!(avx2(), cpu, "released after returning and after unwinding");
    }
}
