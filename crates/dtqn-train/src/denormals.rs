//! Flushing subnormal floats to zero on the training thread (`train.flush_denormals`).
//!
//! Once a network's attention sharpens, float32 values below 1.2·10⁻³⁸ (subnormals) appear in
//! its passes, and every operation on one takes the CPU's slow microcode path: a Memory Cards
//! run at the laptop settings fell from about 130 to 40 steps/s over 50,000 steps, and the same
//! run resumed with flushing on took a fifth of the time (docs/BENCHMARKS.md, "Subnormal
//! floats"). Flush-to-zero and denormals-are-zero (the x86-64 MXCSR bits FTZ and DAZ) turn them
//! into 0. Runs stay deterministic; their numbers can change, as with any change of rounding:
//! the demo preset's CSVs are byte-identical with and without it, Memory Cards seed 1 over 50,000
//! steps too, seed 2 only up to step 36,000. The setting belongs to a thread (on Linux the threads it
//! starts afterwards inherit it): the training loop sets it on its own thread when it is built,
//! so tests, `dtqn parity` and other library users keep IEEE gradual underflow unless they
//! train.

/// Sets flush-to-zero and denormals-are-zero for the calling thread; `false` where the CPU
/// architecture has no such switch here (anything but x86-64), in which case nothing changed.
pub fn flush_on_this_thread() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        let mut csr: u32 = 0;
        // SAFETY: `stmxcsr`/`ldmxcsr` read and write this thread's SSE control register only;
        // setting FTZ (bit 15) and DAZ (bit 6) keeps every other bit as it was.
        unsafe {
            std::arch::asm!("stmxcsr [{}]", in(reg) &mut csr, options(nostack));
            csr |= 0x8040;
            std::arch::asm!("ldmxcsr [{}]", in(reg) &csr, options(nostack, readonly));
        }
        true
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

#[cfg(test)]
mod tests {
    use std::hint::black_box;

    /// The product of two small normal floats is subnormal unless flushed.
    fn tiny_product() -> f32 {
        black_box(1e-30f32) * black_box(1e-10f32)
    }

    #[test]
    #[cfg(target_arch = "x86_64")]
    fn flushing_turns_subnormal_results_and_inputs_into_zero() {
        // Each test runs on its own thread, whose MXCSR starts at the default.
        let before = tiny_product();
        assert!(before != 0.0 && !before.is_normal(), "{before:e} is subnormal by default");
        assert!(super::flush_on_this_thread());
        assert_eq!(tiny_product(), 0.0, "FTZ: a subnormal result becomes 0");
        assert_eq!(black_box(before) * black_box(1.0f32), 0.0, "DAZ: a subnormal input reads as 0");
        assert_eq!(black_box(1e-20f32) * black_box(1e-10f32), 1e-30, "normal floats unchanged");
    }

    #[test]
    #[cfg(all(target_arch = "x86_64", target_os = "linux"))]
    fn threads_started_afterwards_inherit_it() {
        // Linux copies the register into a new thread: whatever the training thread starts
        // after the loop is built computes as it does.
        assert!(super::flush_on_this_thread());
        assert_eq!(std::thread::spawn(tiny_product).join().unwrap(), 0.0);
    }
}
