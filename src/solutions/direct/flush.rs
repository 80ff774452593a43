//! Subnormal numbers flushed to zero while an implicit method runs.
//!
//! A kick at one mass of a long chain leaves most of the state exponentially small ahead of
//! the wave: within a few hundred steps half of the 2n entries of y, of its differences and
//! of the Newton corrections fall below 1e-200 and a fifth below f64::MIN_POSITIVE
//! (2.2e-308), where x86 arithmetic on subnormal operands takes ~100 cycles instead of a
//! few. Every O(n) operation of a step (the products by J and the mass, the LU solves, the
//! error norms, the predictor) then runs 5-30× slower: at 20 000 DOF the BDF stage took
//! 25 s instead of 4-5 s (docs/model.md §7.6).
//!
//! [`FlushSubnormals`] sets the SSE control register's flush-to-zero (FTZ) and
//! denormals-are-zero (DAZ) bits for the current thread and restores the caller's register
//! when dropped. Only magnitudes below 2.2e-308 change (they become ±0): the error weights
//! are atol + rtol |y| with a normal atol ≥ 2.2e-308 (the guard is not taken otherwise), so
//! no accepted step, error norm or sample changes beyond that. LLVM assumes the default
//! floating-point environment when it folds constants, so a folded expression may keep a
//! subnormal that the hardware would flush: the same sub-2.2e-308 difference, no other.
//! On other architectures the guard does nothing (arithmetic is only slower there).

/// FTZ (bit 15) and DAZ (bit 6) of MXCSR.
#[cfg(target_arch = "x86_64")]
const FTZ_DAZ: u32 = 0x8040;

/// While alive, subnormal results and operands are taken as zero on this thread.
pub(super) struct FlushSubnormals {
    #[cfg(target_arch = "x86_64")]
    saved: u32,
}

impl FlushSubnormals {
    /// Set FTZ and DAZ, keeping the current control register to restore on drop.
    pub(super) fn new() -> FlushSubnormals {
        #[cfg(target_arch = "x86_64")]
        {
            let saved = read_mxcsr();
            write_mxcsr(saved | FTZ_DAZ);
            FlushSubnormals { saved }
        }
        #[cfg(not(target_arch = "x86_64"))]
        FlushSubnormals {}
    }
}

impl Drop for FlushSubnormals {
    fn drop(&mut self) {
        #[cfg(target_arch = "x86_64")]
        write_mxcsr(self.saved);
    }
}

#[cfg(target_arch = "x86_64")]
fn read_mxcsr() -> u32 {
    let mut csr: u32 = 0;
    // SAFETY: STMXCSR stores the 32-bit control/status register into `csr`, a valid,
    // aligned, writable u32; it touches no other memory and no flags.
    unsafe {
        std::arch::asm!("stmxcsr [{}]", in(reg) &mut csr, options(nostack, preserves_flags));
    }
    csr
}

#[cfg(target_arch = "x86_64")]
fn write_mxcsr(csr: u32) {
    // SAFETY: LDMXCSR loads the control/status register from `csr`, a valid aligned u32.
    // The values written are the register read before with at most the FTZ and DAZ bits
    // set (no reserved bit, so no #GP), and the exact value read back on drop.
    unsafe {
        std::arch::asm!("ldmxcsr [{}]", in(reg) &csr, options(nostack, preserves_flags, readonly));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::hint::black_box;

    #[test]
    fn subnormals_flush_inside_the_guard_and_not_after() {
        let tiny = black_box(f64::MIN_POSITIVE);
        let before = black_box(tiny) / black_box(4.0);
        assert!(before > 0.0 && before.is_subnormal());
        {
            let _guard = FlushSubnormals::new();
            let inside = black_box(tiny) / black_box(4.0);
            #[cfg(target_arch = "x86_64")]
            assert_eq!(inside, 0.0);
            // Normal numbers are untouched.
            assert_eq!(black_box(3.0f64) / black_box(4.0), 0.75);
        }
        let after = black_box(tiny) / black_box(4.0);
        assert_eq!(after, before);
    }
}
